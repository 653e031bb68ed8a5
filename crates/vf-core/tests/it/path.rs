//! Integration tests of `vf_core::path`: scipy fixture, closest point against brute
//! force, tangent and derivatives against finite differences, arc length against a
//! dense polyline, hysteresis on a hairpin, end behaviour and build errors.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;
use vf_core::path::{
    BSplinePath, PathBuildError, PathQueryError, PathTracker, PathTrackerSettings,
};

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/path/scipy_bspline.json"
);

fn fixture() -> Value {
    let text = std::fs::read_to_string(FIXTURE)
        .expect("fixture file (run scripts/fixtures/scipy_bspline.py)");
    serde_json::from_str(&text).expect("fixture is JSON")
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn points(v: &Value) -> Vec<Point3<f64>> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|p| {
            let c = floats(p);
            Point3::new(c[0], c[1], c[2])
        })
        .collect()
}

fn case_points(name: &str) -> Vec<Point3<f64>> {
    let f = fixture();
    let case = f["cases"]
        .as_array()
        .expect("cases")
        .iter()
        .find(|c| c["name"] == name)
        .expect("named case");
    points(&case["points"])
}

fn max_norm(v: &[Point3<f64>]) -> f64 {
    v.iter().map(|p| p.coords.norm()).fold(0.0, f64::max)
}

#[test]
fn matches_scipy_make_interp_spline() {
    let f = fixture();
    assert_eq!(f["degree"], 5);
    let cases = f["cases"].as_array().expect("cases");
    assert!(cases.len() >= 4);
    for case in cases {
        let name = case["name"].as_str().expect("name");
        let path = BSplinePath::interpolate(&points(&case["points"])).expect(name);
        assert_eq!(path.degree(), 5);
        let x = floats(&case["parameters"]);
        assert_eq!(path.sample_parameters().len(), x.len(), "{name}");
        for (a, b) in path.sample_parameters().iter().zip(&x) {
            assert!((a - b).abs() < 1e-15, "{name}: parameter {a} vs {b}");
        }
        let t = floats(&case["knots"]);
        assert_eq!(path.knots().len(), t.len(), "{name}");
        for (a, b) in path.knots().iter().zip(&t) {
            assert!((a - b).abs() < 1e-15, "{name}: knot {a} vs {b}");
        }
        let c = points(&case["coefficients"]);
        assert_eq!(path.control_points().len(), c.len(), "{name}");
        for (a, b) in path.control_points().iter().zip(&c) {
            assert!((a - b).norm() < 1e-10, "{name}: control point {a} vs {b}");
        }
        let u = floats(&case["eval_u"]);
        for (order, key) in ["position", "first_derivative", "second_derivative"]
            .iter()
            .enumerate()
        {
            let expected = points(&case[*key]);
            let scale = max_norm(&expected).max(1.0);
            for (&ui, e) in u.iter().zip(&expected) {
                let got = path.derivative(ui, order);
                assert!(
                    (got - e.coords).norm() < 1e-10 * scale,
                    "{name}: {key} at u = {ui}: {got} vs {e}"
                );
                if order == 0 {
                    assert!((path.point(ui) - e).norm() < 1e-10, "{name}: point at {ui}");
                }
            }
        }
    }
}

/// Brute-force closest point: 20001 samples, then golden-section refinement.
fn brute_force_closest(path: &BSplinePath, p: &Point3<f64>) -> (f64, f64) {
    let n = 20_000;
    let f = |u: f64| (path.point(u) - p).norm_squared();
    let (mut best_i, mut best) = (0usize, f64::INFINITY);
    for i in 0..=n {
        let d = f(i as f64 / n as f64);
        if d < best {
            best = d;
            best_i = i;
        }
    }
    let mut a = (best_i.saturating_sub(1)) as f64 / n as f64;
    let mut b = ((best_i + 1).min(n)) as f64 / n as f64;
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    for _ in 0..200 {
        let c = b - phi * (b - a);
        let d = a + phi * (b - a);
        if f(c) <= f(d) {
            b = d;
        } else {
            a = c;
        }
    }
    let u = 0.5 * (a + b);
    (u, f(u).sqrt())
}

#[test]
fn closest_point_matches_brute_force_cold_and_warm() {
    let path = BSplinePath::interpolate(&case_points("nasal_floor_wire")).expect("path");
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    // Cold queries: a new tracker each time (global search).
    for _ in 0..200 {
        let u0: f64 = rng.random_range(-0.1..1.1);
        let q = path.point(u0)
            + Vector3::new(
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.01..0.01),
                rng.random_range(-0.01..0.01),
            );
        let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
        let proj = tracker.project(&path, &q).expect("finite");
        let (ub, db) = brute_force_closest(&path, &q);
        assert!(proj.relocked);
        assert!(
            (proj.distance_m - db).abs() < 1e-12,
            "cold: {} vs brute force {db} (u {} vs {ub})",
            proj.distance_m,
            proj.u
        );
        assert!((proj.point - path.point(ub)).norm() < 1e-7);
    }
    // Warm: a point wandering slowly along the curve at up to 3 mm from it.
    let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
    for k in 0..400 {
        let u0 = k as f64 / 399.0;
        let wobble = Vector3::new(
            0.0,
            0.003 * (k as f64 * 0.05).sin(),
            0.002 * (k as f64 * 0.03).cos(),
        );
        let q = path.point(u0) + wobble;
        let proj = tracker.project(&path, &q).expect("finite");
        let (_, db) = brute_force_closest(&path, &q);
        assert_eq!(proj.relocked, k == 0, "step {k}");
        assert!((proj.distance_m - db).abs() < 1e-12, "warm step {k}");
        assert!((proj.offset - (proj.point - q)).norm() < 1e-15);
        assert!((proj.offset.norm() - proj.distance_m).abs() < 1e-15);
        if !proj.at_start && !proj.at_end {
            // Interior foot point: the offset is perpendicular to the curve.
            assert!(proj.offset.dot(&proj.tangent).abs() < 1e-9 * proj.distance_m.max(1e-6));
        }
    }
}

#[test]
fn fast_motion_along_the_curve_is_followed_without_relock() {
    let path = BSplinePath::interpolate(&case_points("nasal_floor_wire")).expect("path");
    let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
    tracker.project(&path, &path.point(0.1)).expect("finite");
    // 20 mm along the curve in one cycle: four window widths.
    let s = path.arc_length_at(0.1) + 0.02;
    let target = path.point(path.parameter_at_arc_length(s)) + Vector3::new(0.0, 0.0, 0.001);
    let proj = tracker.project(&path, &target).expect("finite");
    let (_, db) = brute_force_closest(&path, &target);
    assert!(!proj.relocked);
    assert!((proj.distance_m - db).abs() < 1e-12);
}

#[test]
fn tangent_and_derivatives_match_finite_differences() {
    for name in ["nasal_floor_wire", "helix", "hairpin"] {
        let path = BSplinePath::interpolate(&case_points(name)).expect("path");
        let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
        let h = 1e-5;
        for k in 1..40 {
            let u = k as f64 / 40.0;
            let fd1 = (path.point(u + h) - path.point(u - h)) / (2.0 * h);
            let fd2 = (path.point(u + h).coords - 2.0 * path.point(u).coords
                + path.point(u - h).coords)
                / (h * h);
            let d1 = path.derivative(u, 1);
            let d2 = path.derivative(u, 2);
            assert!(
                (d1 - fd1).norm() < 1e-6 * d1.norm().max(1.0),
                "{name} d1 at {u}"
            );
            assert!(
                (d2 - fd2).norm() < 1e-4 * d2.norm().max(1.0),
                "{name} d2 at {u}"
            );
            // Third derivative against a difference of the analytic second derivative.
            let fd3 = (path.derivative(u + h, 2) - path.derivative(u - h, 2)) / (2.0 * h);
            let d3 = path.derivative(u, 3);
            assert!(
                (d3 - fd3).norm() < 1e-5 * d3.norm().max(1.0),
                "{name} d3 at {u}"
            );
            // The tracker's tangent at a point on the curve.
            tracker.reset();
            let proj = tracker.project(&path, &path.point(u)).expect("finite");
            assert!(proj.distance_m < 1e-12, "{name}: on-curve point at {u}");
            let t_fd = fd1.normalize();
            assert!((proj.tangent - t_fd).norm() < 1e-7, "{name} tangent at {u}");
            assert!((proj.tangent.norm() - 1.0).abs() < 1e-14);
        }
        assert_eq!(path.derivative(0.5, 6), Vector3::zeros());
    }
}

#[test]
fn arc_length_matches_dense_polyline_and_inverts() {
    for name in ["nasal_floor_wire", "helix", "hairpin", "minimal_six"] {
        let path = BSplinePath::interpolate(&case_points(name)).expect("path");
        let n = 200_000;
        let mut poly = 0.0;
        let mut prev = path.point(0.0);
        let checkpoints = [0.13, 0.5, 0.77];
        let mut next_check = 0;
        for i in 1..=n {
            let u = i as f64 / n as f64;
            let q = path.point(u);
            poly += (q - prev).norm();
            prev = q;
            if next_check < checkpoints.len()
                && (u - checkpoints[next_check]).abs() < 0.5 / n as f64
            {
                let s = path.arc_length_at(u);
                assert!(
                    (s - poly).abs() < 1e-9 * path.length_m(),
                    "{name}: s({u}) {s} vs {poly}"
                );
                next_check += 1;
            }
        }
        assert_eq!(next_check, checkpoints.len());
        assert!(
            (path.length_m() - poly).abs() < 1e-9 * poly,
            "{name}: {} vs {poly}",
            path.length_m()
        );
        assert_eq!(path.arc_length_at(0.0), 0.0);
        assert!((path.arc_length_at(1.0) - path.length_m()).abs() < 1e-15);
        for k in 0..=50 {
            let u = k as f64 / 50.0;
            let s = path.arc_length_at(u);
            assert!(
                (path.parameter_at_arc_length(s) - u).abs() < 1e-11,
                "{name}: inverse at {u}"
            );
        }
        assert_eq!(path.parameter_at_arc_length(-1.0), 0.0);
        assert_eq!(path.parameter_at_arc_length(1e3), 1.0);
    }
}

#[test]
fn hairpin_keeps_its_branch_and_relocks_with_hysteresis() {
    // Legs at y = 0 (u < 0.5) and y = 6 mm (u > 0.5), 30 mm long, joined at x = 30 mm.
    let path = BSplinePath::interpolate(&case_points("hairpin")).expect("path");
    let settings = PathTrackerSettings::default();
    let relock = settings.relock_distance_m;
    let mut tracker = PathTracker::new(&path, settings.clone());
    let x = 0.012;
    let steps = 600;
    let mut relocks = 0;
    // Across from leg A to leg B, then back.
    for k in 0..=2 * steps {
        let y = if k <= steps {
            0.006 * k as f64 / steps as f64
        } else {
            0.006 * (2 * steps - k) as f64 / steps as f64
        };
        let q = Point3::new(x, y, 0.0005);
        let proj = tracker.project(&path, &q).expect("finite");
        if k > 0 && proj.relocked {
            relocks += 1;
        }
        let on_a = proj.u < 0.5;
        let (d_a, d_b) = (y.hypot(0.0005), (0.006 - y).hypot(0.0005)); // to the two legs
        if k <= steps {
            // Going out: stays on A until B is closer by more than the hysteresis.
            if d_a - d_b < relock - 1e-4 {
                assert!(on_a, "going out, y = {y}: left leg A too early");
                assert!(proj.point.y.abs() < 1e-4);
            } else if d_a - d_b > relock + 1e-4 {
                assert!(!on_a, "going out, y = {y}: did not relock to leg B");
                assert!((proj.point.y - 0.006).abs() < 1e-4);
            }
        } else if d_b - d_a < relock - 1e-4 {
            assert!(!on_a, "coming back, y = {y}: left leg B too early");
        } else if d_b - d_a > relock + 1e-4 {
            assert!(on_a, "coming back, y = {y}: did not relock to leg A");
        }
        // A fresh (cold) tracker takes the nearer leg whatever the history.
        if (d_a - d_b).abs() > 1e-4 {
            let mut cold = PathTracker::new(&path, settings.clone());
            let c = cold.project(&path, &q).expect("finite");
            assert_eq!(c.u < 0.5, d_a < d_b, "cold query at y = {y}");
        }
    }
    assert_eq!(relocks, 2, "one relock out, one back");
}

#[test]
fn ends_are_clamped_with_flags_tangent_and_offset() {
    let path = BSplinePath::interpolate(&case_points("nasal_floor_wire")).expect("path");
    let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
    let t0 = path.derivative(0.0, 1).normalize();
    let t1 = path.derivative(1.0, 1).normalize();
    let side = t0.cross(&Vector3::z()).normalize() * 0.001;
    let before = path.point(0.0) - t0 * 0.004 + side;
    let proj = tracker.project(&path, &before).expect("finite");
    assert_eq!(proj.u, 0.0);
    assert!(proj.at_start && !proj.at_end);
    assert_eq!(proj.progress, 0.0);
    assert_eq!(proj.arc_length_m, 0.0);
    assert!((proj.offset - (path.point(0.0) - before)).norm() < 1e-15);
    assert!((proj.distance_m - (0.004f64.hypot(0.001))).abs() < 1e-12);
    assert!((proj.tangent - t0).norm() < 1e-14);
    // Walk to beyond the far end (warm), the end is reached and held.
    for k in 0..=200 {
        let u = k as f64 / 200.0;
        tracker
            .project(&path, &(path.point(u) + side))
            .expect("finite");
    }
    let beyond = path.point(1.0) + t1 * 0.006 - side;
    let proj = tracker.project(&path, &beyond).expect("finite");
    assert_eq!(proj.u, 1.0);
    assert!(proj.at_end && !proj.at_start && !proj.relocked);
    assert_eq!(proj.progress, 1.0);
    assert!((proj.arc_length_m - path.length_m()).abs() < 1e-15);
    assert!((proj.offset - (path.point(1.0) - beyond)).norm() < 1e-15);
    assert!((proj.tangent - t1).norm() < 1e-14);
    // u outside [0, 1] is clamped by the evaluators.
    assert_eq!(path.point(-0.5), path.point(0.0));
    assert_eq!(path.point(1.5), path.point(1.0));
    assert_eq!(path.arc_length_at(2.0), path.arc_length_at(1.0));
}

#[test]
fn transformed_equals_reinterpolating_the_moved_points() {
    let pts = case_points("nasal_floor_wire");
    let path = BSplinePath::interpolate(&pts).expect("path");
    let t = Isometry3::from_parts(
        Translation3::new(0.3, -0.1, 0.25),
        UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0),
    );
    let moved: Vec<_> = pts.iter().map(|p| t * p).collect();
    let direct = BSplinePath::interpolate(&moved).expect("path");
    let transformed = path.transformed(&t);
    for (a, b) in direct
        .sample_parameters()
        .iter()
        .zip(transformed.sample_parameters())
    {
        assert!((a - b).abs() < 1e-14);
    }
    for (a, b) in direct
        .control_points()
        .iter()
        .zip(transformed.control_points())
    {
        assert!((a - b).norm() < 1e-12);
    }
    assert!((direct.length_m() - transformed.length_m()).abs() < 1e-13);
    // The tracker answers the same on both.
    let mut ta = PathTracker::new(&direct, PathTrackerSettings::default());
    let mut tb = PathTracker::new(&transformed, PathTrackerSettings::default());
    for k in 0..30 {
        let q = t * (path.point(k as f64 / 29.0) + Vector3::new(0.0, 0.002, -0.001));
        let a = ta.project(&direct, &q).expect("finite");
        let b = tb.project(&transformed, &q).expect("finite");
        assert!((a.point - b.point).norm() < 1e-11);
        assert!((a.tangent - b.tangent).norm() < 1e-9);
    }
}

#[test]
fn generations_are_unique_kept_by_clone_and_ignored_by_equality() {
    let pts = case_points("nasal_floor_wire");
    let a = BSplinePath::interpolate(&pts).expect("path");
    let b = BSplinePath::interpolate(&pts).expect("path");
    assert_ne!(a.generation(), b.generation(), "each build draws a stamp");
    assert_eq!(a, b, "equality compares the curve, not the stamp");
    assert_eq!(
        a.clone().generation(),
        a.generation(),
        "a clone is the same curve"
    );
    let moved = a.transformed(&Isometry3::identity());
    assert_ne!(
        moved.generation(),
        a.generation(),
        "transformed is a new curve"
    );
    assert_eq!(moved, a, "the identity moves nothing");
}

/// A path of another generation makes the tracker search globally. The hairpin's legs
/// (A at y = 0 for u < 0.5, B at y = 6 mm) are moved by -3.5 mm in y: from a query
/// point at y = 0.4 mm, B (now at y = 2.5 mm) is the nearer leg, but by less than the
/// 2 mm hysteresis. A tracker locked on A before the move must still answer B, as a
/// cold tracker does. (With the former signature, number of control points and length,
/// which a rigid motion keeps, the warm tracker answered leg A, 1.77 mm farther than
/// B, with `relocked == false`: measured once before the change.)
#[test]
fn a_moved_path_forces_a_global_search() {
    let path = BSplinePath::interpolate(&case_points("hairpin")).expect("path");
    let settings = PathTrackerSettings::default();
    let q = Point3::new(0.012, 0.0004, 0.0005);
    let mut tracker = PathTracker::new(&path, settings.clone());
    for _ in 0..3 {
        let p = tracker.project(&path, &q).expect("finite");
        assert!(p.u < 0.5, "locked on leg A before the move");
    }
    // The same curve with another stamp relocks, to the same point.
    let same = path.transformed(&Isometry3::identity());
    let before = tracker.project(&path, &q).expect("finite");
    let again = tracker.project(&same, &q).expect("finite");
    assert!(again.relocked, "a new generation is a global search");
    assert!((again.point - before.point).norm() < 1e-12);
    // A clone is the same generation: no relock.
    let clone = same.clone();
    assert!(!tracker.project(&clone, &q).expect("finite").relocked);
    // The moved path.
    let shift = Isometry3::from_parts(
        Translation3::new(0.0, -0.0035, 0.0),
        UnitQuaternion::identity(),
    );
    let moved = path.transformed(&shift);
    let warm = tracker.project(&moved, &q).expect("finite");
    let cold = PathTracker::new(&moved, settings)
        .project(&moved, &q)
        .expect("finite");
    assert!(warm.relocked);
    assert!(
        warm.u > 0.5,
        "the warm tracker stayed on the far leg A (u = {})",
        warm.u
    );
    assert!(
        (warm.u - cold.u).abs() < 1e-12,
        "warm {} vs cold {}",
        warm.u,
        cold.u
    );
    assert!((warm.distance_m - cold.distance_m).abs() < 1e-12);
    // Against a dense sampling of the moved curve.
    let brute = (0..=20_000)
        .map(|i| (moved.point(i as f64 / 20_000.0) - q).norm())
        .fold(f64::INFINITY, f64::min);
    assert!(warm.distance_m <= brute + 1e-12 && warm.distance_m > brute - 1e-5);
}

#[test]
fn build_and_query_errors_are_typed() {
    let pts = case_points("nasal_floor_wire");
    assert_eq!(
        BSplinePath::interpolate(&pts[..5]),
        Err(PathBuildError::TooFewPoints {
            count: 5,
            required: 6
        })
    );
    assert_eq!(
        BSplinePath::interpolate(&[]),
        Err(PathBuildError::TooFewPoints {
            count: 0,
            required: 6
        })
    );
    assert!(BSplinePath::interpolate(&pts[..6]).is_ok());
    let mut nan = pts.clone();
    nan[4].y = f64::NAN;
    assert_eq!(
        BSplinePath::interpolate(&nan),
        Err(PathBuildError::NonFinitePoint { index: 4 })
    );
    let mut inf = pts.clone();
    inf[0].z = f64::INFINITY;
    assert_eq!(
        BSplinePath::interpolate(&inf),
        Err(PathBuildError::NonFinitePoint { index: 0 })
    );
    let mut rep = pts.clone();
    rep[7] = rep[6];
    let err = BSplinePath::interpolate(&rep).expect_err("repeated");
    assert_eq!(err, PathBuildError::RepeatedPoint { index: 7 });
    assert!(
        err.to_string().contains("point 7 repeats sample point 6"),
        "{err}"
    );
    // A point repeated non-consecutively (a closed loop) is allowed.
    let mut looped = pts.clone();
    looped.push(pts[0] + Vector3::new(0.0, 0.02, 0.0));
    looped.push(pts[0]);
    assert!(BSplinePath::interpolate(&looped).is_ok());

    let path = BSplinePath::interpolate(&pts).expect("path");
    let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
    assert_eq!(
        tracker
            .project(&path, &Point3::new(f64::NAN, 0.0, 0.0))
            .map(|p| p.u),
        Err(PathQueryError::NonFinitePoint)
    );
    assert_eq!(tracker.last_parameter(), None);
    let ok = tracker.project(&path, &path.point(0.3)).expect("finite");
    assert!(
        tracker
            .project(&path, &Point3::new(0.0, f64::INFINITY, 0.0))
            .is_err()
    );
    assert_eq!(tracker.last_parameter(), Some(ok.u));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Invariants of a cold query anywhere near the helix: the answer is on the curve,
    /// never farther than any of 2001 curve samples, the tangent is a unit vector, and
    /// an interior foot point is perpendicular.
    #[test]
    fn cold_projection_invariants(x in -0.02f64..0.02, y in -0.02f64..0.02, z in -0.01f64..0.04) {
        let path = BSplinePath::interpolate(&case_points("helix")).expect("path");
        let q = Point3::new(x, y, z);
        let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
        let proj = tracker.project(&path, &q).expect("finite");
        prop_assert!((proj.point - path.point(proj.u)).norm() < 1e-15);
        for i in 0..=2000 {
            let d = (path.point(i as f64 / 2000.0) - q).norm();
            prop_assert!(proj.distance_m <= d + 1e-12, "sample {} closer: {} < {}", i, d, proj.distance_m);
        }
        prop_assert!((proj.tangent.norm() - 1.0).abs() < 1e-12);
        if !proj.at_start && !proj.at_end {
            prop_assert!(proj.offset.dot(&proj.tangent).abs() < 1e-9 * proj.distance_m.max(1e-6));
        }
        prop_assert!((0.0..=1.0).contains(&proj.progress));
    }
}
