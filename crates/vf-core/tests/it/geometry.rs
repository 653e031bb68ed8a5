//! `geometry`: AnatomyMesh, the BVH queries and the pair search against brute force
//! with parry3d-f64 as the independent distance oracle.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use parry3d_f64::math::{Pose as PPose, Vector as PV};
use parry3d_f64::query::{self, PointQuery};
use parry3d_f64::shape::{Segment, Triangle};
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::Pose;
use vf_core::geometry::*;
use vf_core::mesh_io::RawMesh;

fn pv(p: &Point3<f64>) -> PV {
    PV::new(p.x, p.y, p.z)
}

/// The oracle, from parry: when both endpoints lie strictly on one side of the
/// triangle's plane the minimum is at an endpoint (parry's closed-form point-triangle
/// projection) or on an edge (parry's segment-segment distance); otherwise parry's
/// segment-triangle distance. (That one is iterative and was found off by 1.4 µm at a
/// 2 mm distance for a segment nearly parallel to a small triangle, too coarse for
/// the tolerance tests.) Also the brute-force oracle of `stale_cache`.
pub(crate) fn oracle_distance(a: &Point3<f64>, b: &Point3<f64>, t: &[Point3<f64>; 3]) -> f64 {
    let s = Segment::new(pv(a), pv(b));
    let tri = Triangle::new(pv(&t[0]), pv(&t[1]), pv(&t[2]));
    let nrm = (t[1] - t[0]).cross(&(t[2] - t[0]));
    let (sa, sb) = (nrm.dot(&(a - t[0])), nrm.dot(&(b - t[0])));
    if sa * sb > 0.0 {
        let pt = |p: &Point3<f64>| tri.distance_to_point(&PPose::IDENTITY, pv(p), true);
        let edge = |u: &Point3<f64>, v: &Point3<f64>| {
            query::distance(
                &PPose::IDENTITY,
                &s,
                &PPose::IDENTITY,
                &Segment::new(pv(u), pv(v)),
            )
            .expect("segment-segment supported")
            .distance
        };
        return pt(a)
            .min(pt(b))
            .min(edge(&t[0], &t[1]))
            .min(edge(&t[1], &t[2]))
            .min(edge(&t[2], &t[0]));
    }
    query::distance(&PPose::IDENTITY, &s, &PPose::IDENTITY, &tri)
        .expect("segment-triangle supported")
        .distance
}

/// A bumpy height-field patch (metres, about 6 cm square) plus a few loose triangles:
/// many near-ties, ridges, and islands.
/// The two triangles of every cell of a `rows` x `cols` grid of quads, with `id(i, j)`
/// the vertex at grid corner `(i, j)` (`0..=rows`, `0..=cols`).
fn grid_triangles(rows: usize, cols: usize, id: impl Fn(usize, usize) -> u32) -> Vec<[u32; 3]> {
    let mut triangles = Vec::with_capacity(2 * rows * cols);
    for i in 0..rows {
        for j in 0..cols {
            triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    triangles
}

fn random_mesh(rng: &mut ChaCha8Rng, n: usize, loose: usize) -> RawMesh {
    let mut vertices = Vec::new();
    let (f1, f2, amp) = (
        rng.random_range(20.0..120.0),
        rng.random_range(20.0..120.0),
        rng.random_range(0.0..0.01),
    );
    for i in 0..=n {
        for j in 0..=n {
            let x = -0.03 + 0.06 * i as f64 / n as f64;
            let y = -0.03 + 0.06 * j as f64 / n as f64;
            let z = amp * (f1 * x).sin() * (f2 * y).cos() + rng.random_range(-2e-4..2e-4);
            vertices.push([x, y, z]);
        }
    }
    let mut triangles = grid_triangles(n, n, |i, j| (i * (n + 1) + j) as u32);
    for _ in 0..loose {
        let c = [
            rng.random_range(-0.03..0.03),
            rng.random_range(-0.03..0.03),
            rng.random_range(-0.01..0.02),
        ];
        let base = vertices.len() as u32;
        for _ in 0..3 {
            vertices.push([
                c[0] + rng.random_range(-0.004..0.004),
                c[1] + rng.random_range(-0.004..0.004),
                c[2] + rng.random_range(-0.004..0.004),
            ]);
        }
        triangles.push([base, base + 1, base + 2]);
    }
    RawMesh {
        vertices,
        triangles,
    }
}

/// The bent tool at `scale`: 15 mm tip, 30 mm shaft bent 20 degrees, radii 1 and
/// 1.5 mm at scale 1.
fn bent_tool(scale: f64) -> Vec<ToolCapsule> {
    vf_testkit::tool::BentTool {
        tip_m: 0.015 * scale,
        shaft_m: 0.03 * scale,
        bend_deg: 20.0,
        tip_radius_m: 0.001,
        shaft_radius_m: 0.0015,
    }
    .capsules()
}

fn random_pose(rng: &mut ChaCha8Rng) -> Pose {
    // Tip near the surface (z in [-3 mm, 8 mm]), random orientation; often touching or
    // penetrating.
    let t = Vector3::new(
        rng.random_range(-0.02..0.02),
        rng.random_range(-0.02..0.02),
        rng.random_range(-0.003..0.008),
    );
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let angle = rng.random_range(0.0..std::f64::consts::PI);
    let rot = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
    Pose::from_parts(t.into(), rot)
}

struct Expected {
    capsule: u16,
    sub: u16,
    mesh: u16,
    distance: f64,
    slack: f64,
    r: f64,
    /// Capsule radius + mesh margin: the base of the relative tolerance.
    base: f64,
}

impl Expected {
    /// The slot's certified tolerance at axis distance `d` (the settings' contract,
    /// written out here independently of the implementation).
    fn tol_at(&self, s: &PairSearchSettings, d: f64) -> f64 {
        s.tolerance_m + s.relative_tolerance * (d - self.base).max(0.0)
    }
    /// The largest reported distance a slot with true distance `<= r` may have:
    /// `d - tol_at(d) = r` solved for `d`.
    fn r_rep(&self, s: &PairSearchSettings) -> f64 {
        let mut d = self.r + s.tolerance_m;
        for _ in 0..60 {
            d = self.r + self.tol_at(s, d);
        }
        d
    }
}

/// Brute force over all triangles with the parry oracle: every (sub-segment, mesh)
/// closest distance, and whether it is reported.
fn brute_force(
    meshes: &[AnatomyMesh],
    tool: &[ToolCapsule],
    s: &PairSearchSettings,
    pose: &Pose,
) -> Vec<Expected> {
    let mut out = Vec::new();
    for (c, cap) in tool.iter().enumerate() {
        let len = (cap.b_tool - cap.a_tool).norm();
        let n = ((len / s.sub_segment_length_m).ceil() as usize).max(1);
        for i in 0..n {
            let a = pose * (cap.a_tool + (cap.b_tool - cap.a_tool) * (i as f64 / n as f64));
            let b = pose * (cap.a_tool + (cap.b_tool - cap.a_tool) * ((i + 1) as f64 / n as f64));
            for (m, mesh) in meshes.iter().enumerate() {
                let d = (0..mesh.triangle_count())
                    .map(|t| oracle_distance(&a, &b, &mesh.triangle(t)))
                    .fold(f64::INFINITY, f64::min);
                let r = cap.radius_m + mesh.margin_m() + s.search_distance_m;
                out.push(Expected {
                    capsule: c as u16,
                    sub: i as u16,
                    mesh: m as u16,
                    distance: d,
                    slack: d - cap.radius_m - mesh.margin_m(),
                    r,
                    base: cap.radius_m + mesh.margin_m(),
                });
            }
        }
    }
    out
}

const TOL: f64 = 1e-9;

/// Checks the workspace's pairs against brute force, including `max_pairs`, under the
/// contract of `s.tolerance_m` (`tol`): each reported distance `d_rep` satisfies
/// `d_true <= d_rep <= d_true + tol`; every slot with `d_true <= r` is found (kept or
/// dropped), every found slot has `d_true <= r + tol`; `slack_m` includes `- tol`.
fn check(
    ws: &PairSearchWorkspace,
    meshes: &[AnatomyMesh],
    tool: &[ToolCapsule],
    s: &PairSearchSettings,
    pose: &Pose,
) {
    let expected = brute_force(meshes, tool, s, pose);
    let within: Vec<&Expected> = expected.iter().filter(|e| e.distance <= e.r).collect();
    let ambiguous = expected
        .iter()
        .any(|e| e.distance >= e.r - TOL && e.distance <= e.r_rep(s) + TOL);
    let pairs = ws.pairs();
    // Each reported pair realises the brute-force minimum of its slot.
    for p in pairs {
        let e = expected
            .iter()
            .find(|e| (e.capsule, e.sub, e.mesh) == (p.capsule, p.sub_segment, p.mesh))
            .expect("slot exists");
        let tol = e.tol_at(s, p.axis_distance_m);
        assert!(
            p.axis_distance_m >= e.distance - TOL && p.axis_distance_m <= e.distance + tol + TOL,
            "slot {:?}: {} vs brute {} (tolerance {tol})",
            (p.capsule, p.sub_segment),
            p.axis_distance_m,
            e.distance
        );
        assert!(p.axis_distance_m <= e.r_rep(s) + TOL);
        assert!(e.distance <= e.r_rep(s) + TOL);
        let mesh = &meshes[p.mesh as usize];
        let tri = mesh.triangle(p.triangle as usize);
        // The reported triangle is at the reported distance, and the reported points
        // are on the tool axis / triangle at that distance.
        let cap = &tool[p.capsule as usize];
        let a_rob = pose * cap.a_tool;
        let b_rob = pose * cap.b_tool;
        let dt = oracle_distance(&p.p_tool_robot, &p.p_tool_robot, &tri);
        assert!(
            dt <= p.axis_distance_m + TOL,
            "surface point's triangle farther than reported"
        );
        let tri_pt = Triangle::new(pv(&tri[0]), pv(&tri[1]), pv(&tri[2]));
        assert!(tri_pt.distance_to_point(&PPose::IDENTITY, pv(&p.p_surface_robot), true) < TOL);
        let seg = Segment::new(pv(&a_rob), pv(&b_rob));
        assert!(seg.distance_to_point(&PPose::IDENTITY, pv(&p.p_tool_robot), true) < TOL);
        assert!((pose * p.p_tool_tool - p.p_tool_robot).norm() < TOL);
        assert!(((p.p_tool_robot - p.p_surface_robot).norm() - p.axis_distance_m).abs() < TOL);
        // Normal: unit, from surface to tool.
        assert!((p.normal_robot.norm() - 1.0).abs() < 1e-12);
        if p.axis_distance_m > 1e-7 {
            let dir = (p.p_tool_robot - p.p_surface_robot) / p.axis_distance_m;
            assert!((dir - p.normal_robot).norm() < 1e-6);
        } else if (p.p_tool_robot - p.p_surface_robot).norm() < 0.99e-9 {
            // Axis touching the surface: the face normal, oriented.
            let fnorm = mesh.face_normal(p.triangle as usize);
            assert!(p.normal_robot.dot(&fnorm).abs() > 1.0 - 1e-9);
        } else {
            // Tiny but resolvable difference (possible with a tolerance, where the
            // reported triangle need not be the closest): still from surface to tool.
            assert!(p.normal_robot.dot(&(p.p_tool_robot - p.p_surface_robot)) >= 0.0);
        }
        assert!((p.clearance_m - (p.axis_distance_m - cap.radius_m)).abs() < 1e-15);
        assert!((p.slack_m - (p.clearance_m - mesh.margin_m() - tol)).abs() < 1e-15);
        // Safety of the folded tolerance: slack >= 0 implies true clearance >= margin.
        assert!(p.slack_m <= e.slack + TOL);
    }
    // Every slot within r is found; every found slot is within r + tol.
    let found = pairs.len() + ws.dropped();
    let must = expected.iter().filter(|e| e.distance <= e.r - TOL).count();
    let may = expected
        .iter()
        .filter(|e| e.distance <= e.r_rep(s) + TOL)
        .count();
    assert!(
        must <= found && found <= may,
        "found {found}, expected {must}..={may}"
    );
    if ambiguous {
        return;
    }
    // Counts and max_pairs selection.
    assert_eq!(pairs.len() + ws.dropped(), within.len(), "found pairs");
    assert_eq!(pairs.len(), within.len().min(s.max_pairs));
    if ws.dropped() > 0 {
        let mut slacks: Vec<f64> = within.iter().map(|e| e.slack).collect();
        slacks.sort_by(f64::total_cmp);
        let threshold = slacks[s.max_pairs - 1];
        for p in pairs {
            assert!(
                p.slack_m <= threshold + TOL,
                "kept a pair that is not among the smallest slacks"
            );
        }
    }
    // Ordered by (capsule, sub-segment, mesh).
    for w in pairs.windows(2) {
        assert!(
            (w[0].capsule, w[0].sub_segment, w[0].mesh)
                < (w[1].capsule, w[1].sub_segment, w[1].mesh)
        );
    }
}

fn build(rng: &mut ChaCha8Rng) -> Vec<AnatomyMesh> {
    // Coarse grids (triangles of 4-20 mm, larger than the 5 mm sub-segments) and, in a
    // third of the cases, fine ones (1.3-2 mm), whose BVH nodes are small enough for
    // the lens bound (`bvh.rs`) to be used.
    let n = if rng.random_range(0..3) == 0 {
        rng.random_range(30..46)
    } else {
        rng.random_range(3..14)
    };
    let loose = rng.random_range(0..20);
    let raw_a = random_mesh(rng, n, loose);
    let raw_b = random_mesh(rng, 4, 10);
    let flip = Pose::from_parts(
        Vector3::new(0.0, 0.0, 0.012).into(),
        UnitQuaternion::from_scaled_axis(Vector3::x() * std::f64::consts::PI),
    );
    vec![
        AnatomyMesh::from_raw("a", "random", &raw_a, 1.0, &Pose::identity(), 0.001).unwrap(),
        AnatomyMesh::from_raw("b", "random", &raw_b, 1.0, &flip, 0.0005).unwrap(),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn find_pairs_matches_brute_force(seed in any::<u64>(), max_pairs in 1usize..12) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let meshes = build(&mut rng);
        let tool = bent_tool(1.0);
        let tolerance_m = [0.0, 1e-7, 1e-6, 1e-5][rng.random_range(0..4)];
        let relative_tolerance = [0.0, 0.01, 0.05][rng.random_range(0..3)];
        let settings = PairSearchSettings { max_pairs, tolerance_m, relative_tolerance, ..PairSearchSettings::default() };
        let coherence = PairSearchCoherence {
            rho_m: rng.random_range(0.0..5e-4),
            rho_far_m: 5e-4 + rng.random_range(0.0..3e-3),
            candidates: rng.random_range(1..6),
            refresh_per_cycle: rng.random_range(0..4),
            refresh_fraction: rng.random_range(0.0..1.0),
        };
        let mut ws = PairSearchWorkspace::with_coherence(&settings, &tool, &meshes, coherence).unwrap();
        for _ in 0..3 {
            let pose = random_pose(&mut rng);
            find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
            check(&ws, &meshes, &tool, &settings, &pose);
        }
    }

    #[test]
    fn temporal_coherence_stays_exact(seed in any::<u64>()) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let meshes = build(&mut rng);
        let tool = bent_tool(1.0);
        let tolerance_m = [0.0, 1e-7, 1e-6, 1e-5][rng.random_range(0..4)];
        let relative_tolerance = [0.0, 0.01, 0.05][rng.random_range(0..3)];
        let settings = PairSearchSettings { max_pairs: 6, tolerance_m, relative_tolerance, ..PairSearchSettings::default() };
        let coherence = PairSearchCoherence {
            rho_m: rng.random_range(1e-6..3e-4),
            rho_far_m: 1e-3,
            candidates: rng.random_range(1..30),
            refresh_per_cycle: rng.random_range(0..4),
            refresh_fraction: rng.random_range(0.0..1.0),
        };
        let mut ws = PairSearchWorkspace::with_coherence(&settings, &tool, &meshes, coherence).unwrap();
        let mut pose = random_pose(&mut rng);
        let mut hits = 0;
        let mut refreshes = 0;
        for step in 0..40 {
            if step % 13 == 12 {
                pose = random_pose(&mut rng); // sudden jump
            } else {
                // a few µm of translation and a few µrad of rotation per cycle
                let dt = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)) * 2e-5;
                let dr = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)) * 3e-4;
                pose = Pose::from_parts((pose.translation.vector + dt).into(), UnitQuaternion::from_scaled_axis(dr) * pose.rotation);
            }
            find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
            hits += ws.stats().cache_hits;
            refreshes += ws.stats().refreshes;
            check(&ws, &meshes, &tool, &settings, &pose);
        }
        prop_assert!(hits > 0, "the caches never served a slot");
        prop_assert!(refreshes == 0 || coherence.refresh_per_cycle > 0);
    }
}

/// Slow steady motion: with proactive refreshes the rebuilds are spread over the
/// cycles (the largest per-cycle count after the first expiry wave is at most the one
/// without), some refreshes happen, and every cycle still matches brute force.
#[test]
fn proactive_refreshes_spread_rebuilds_and_stay_exact() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let meshes = build(&mut rng);
    let tool = bent_tool(1.0);
    let settings = PairSearchSettings::default();
    let start = Pose::from_parts(
        Vector3::new(0.0, 0.0, 0.004).into(),
        UnitQuaternion::from_scaled_axis(Vector3::y() * 1.4),
    );
    let mut worst = [0u64; 2];
    let mut refreshes = [0u64; 2];
    for (run, budget) in [0usize, 2].into_iter().enumerate() {
        let coherence = PairSearchCoherence {
            refresh_per_cycle: budget,
            ..PairSearchCoherence::default()
        };
        let mut ws =
            PairSearchWorkspace::with_coherence(&settings, &tool, &meshes, coherence).unwrap();
        for step in 0..300 {
            // 3 µm per cycle along x, a slow rotation about z.
            let pose = Pose::from_parts(
                (start.translation.vector + Vector3::x() * 3e-6 * step as f64).into(),
                UnitQuaternion::from_scaled_axis(Vector3::z() * 2e-5 * step as f64)
                    * start.rotation,
            );
            find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
            if step >= 100 {
                worst[run] = worst[run].max(ws.stats().rebuilds);
            }
            refreshes[run] += ws.stats().refreshes;
            if step % 10 == 0 {
                check(&ws, &meshes, &tool, &settings, &pose);
            }
        }
    }
    assert_eq!(refreshes[0], 0);
    assert!(refreshes[1] > 0, "no proactive refresh");
    assert!(
        worst[1] <= worst[0],
        "worst rebuilds per cycle: {} with refreshes, {} without",
        worst[1],
        worst[0]
    );
}

#[test]
fn pose_at_rest_is_served_from_cache_with_same_result() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let meshes = build(&mut rng);
    let tool = bent_tool(1.0);
    let settings = PairSearchSettings::default();
    let mut ws = PairSearchWorkspace::new(&settings, &tool, &meshes).unwrap();
    let pose = Pose::from_parts(
        Vector3::new(0.0, 0.0, 0.004).into(),
        UnitQuaternion::from_scaled_axis(Vector3::y() * 1.4),
    );
    find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
    let first: Vec<ContactPair> = ws.pairs().to_vec();
    assert!(!first.is_empty());
    find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
    assert_eq!(ws.stats().rebuilds, 0);
    assert_eq!(ws.pairs(), first.as_slice());
}

#[test]
fn crossing_axis_gets_oriented_face_normal() {
    // Floor at z = 0 with normal +z; a vertical capsule crossing it with 4 mm above
    // and 1 mm below: n_b = +z. Flip the capsule depth: n_b = -z.
    let raw = RawMesh {
        vertices: vec![
            [-0.05, -0.05, 0.0],
            [0.05, -0.05, 0.0],
            [0.05, 0.05, 0.0],
            [-0.05, 0.05, 0.0],
        ],
        triangles: vec![[0, 1, 2], [0, 2, 3]],
    };
    let meshes =
        [AnatomyMesh::from_raw("floor", "inline", &raw, 1.0, &Pose::identity(), 0.0).unwrap()];
    let tool = [ToolCapsule {
        a_tool: Point3::new(0.01, 0.0, -0.001),
        b_tool: Point3::new(0.01, 0.0, 0.004),
        radius_m: 0.001,
    }];
    let settings = PairSearchSettings::default();
    let mut ws = PairSearchWorkspace::new(&settings, &tool, &meshes).unwrap();
    find_pairs(&meshes, &tool, &settings, &Pose::identity(), &mut ws).unwrap();
    let p = ws.pairs()[0];
    assert_eq!(p.axis_distance_m, 0.0);
    assert!((p.normal_robot - Vector3::z()).norm() < 1e-12);
    assert!((p.clearance_m + 0.001).abs() < 1e-15);
    let flip = Pose::from_parts(
        Vector3::new(0.0, 0.0, 0.003).into(),
        UnitQuaternion::identity(),
    );
    let tool2 = [ToolCapsule {
        a_tool: Point3::new(0.01, 0.0, -0.007),
        b_tool: Point3::new(0.01, 0.0, -0.002),
        radius_m: 0.001,
    }];
    let mut ws2 = PairSearchWorkspace::new(&settings, &tool2, &meshes).unwrap();
    find_pairs(&meshes, &tool2, &settings, &flip, &mut ws2).unwrap();
    assert!((ws2.pairs()[0].normal_robot + Vector3::z()).norm() < 1e-12);
}

#[test]
fn errors_of_the_pair_search() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let meshes = build(&mut rng);
    let tool = bent_tool(1.0);
    let settings = PairSearchSettings::default();
    let mut ws = PairSearchWorkspace::new(&settings, &tool, &meshes).unwrap();
    let mut bad = Pose::identity();
    bad.translation.vector.x = f64::NAN;
    assert_eq!(
        find_pairs(&meshes, &tool, &settings, &bad, &mut ws),
        Err(PairSearchError::NonFinitePose)
    );
    assert_eq!(
        find_pairs(&meshes[..1], &tool, &settings, &Pose::identity(), &mut ws),
        Err(PairSearchError::WorkspaceMismatch)
    );
    let s = PairSearchSettings {
        sub_segment_length_m: 0.0,
        ..settings.clone()
    };
    assert!(matches!(
        s.validate(),
        Err(PairSearchSetupError::InvalidSetting {
            field: "sub_segment_length_m",
            ..
        })
    ));
    let s = PairSearchSettings {
        max_pairs: 0,
        ..settings.clone()
    };
    assert!(matches!(
        PairSearchWorkspace::new(&s, &tool, &meshes),
        Err(PairSearchSetupError::InvalidSetting {
            field: "max_pairs",
            ..
        })
    ));
    let bad_tool = [ToolCapsule {
        a_tool: Point3::origin(),
        b_tool: Point3::origin(),
        radius_m: -1.0,
    }];
    assert!(matches!(
        PairSearchWorkspace::new(&settings, &bad_tool, &meshes),
        Err(PairSearchSetupError::InvalidCapsule { capsule: 0, .. })
    ));
    // Settings from TOML: defaults, partial tables, unknown fields rejected.
    let s: PairSearchSettings = toml::from_str("max_pairs = 8").unwrap();
    assert_eq!(
        s,
        PairSearchSettings {
            max_pairs: 8,
            ..PairSearchSettings::default()
        }
    );
    assert!(toml::from_str::<PairSearchSettings>("max_pair = 8").is_err());
    let s: PairSearchSettings = toml::from_str("tolerance_m = 1e-6").unwrap();
    assert_eq!(s.tolerance_m, 1e-6);
    for bad in [-1e-9, 2e-5, f64::NAN, f64::INFINITY] {
        let s = PairSearchSettings {
            tolerance_m: bad,
            ..settings.clone()
        };
        assert!(matches!(
            s.validate(),
            Err(PairSearchSetupError::InvalidSetting {
                field: "tolerance_m",
                ..
            })
        ));
    }
    for bad in [-1e-3, 0.2, f64::NAN] {
        let s = PairSearchSettings {
            relative_tolerance: bad,
            ..settings.clone()
        };
        assert!(matches!(
            s.validate(),
            Err(PairSearchSetupError::InvalidSetting {
                field: "relative_tolerance",
                ..
            })
        ));
    }
}

#[test]
fn mesh_build_errors_and_degenerate_triangles() {
    let v = vec![
        [0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [2.0, 0.0, 0.0],
    ];
    let id = Pose::identity();
    // Repeated index and collinear (zero-area) triangles are dropped and counted.
    let raw = RawMesh {
        vertices: v.clone(),
        triangles: vec![[0, 1, 2], [0, 0, 1], [0, 1, 3], [2, 1, 0]],
    };
    let m = AnatomyMesh::from_raw("m", "file.stl", &raw, 0.001, &id, 0.0).unwrap();
    assert_eq!(m.triangle_count(), 2);
    assert_eq!(m.dropped_degenerate(), 2);
    assert_eq!(m.vertex_count(), 4);
    // Scaled to metres.
    assert_eq!(m.triangle(0)[1], Point3::new(0.001, 0.0, 0.0));
    assert!((m.face_normal(0) - Vector3::z()).norm() < 1e-15);
    assert!((m.face_normal(1) + Vector3::z()).norm() < 1e-15);
    let only_bad = RawMesh {
        vertices: v.clone(),
        triangles: vec![[0, 1, 3]],
    };
    let e = AnatomyMesh::from_raw("m", "file.stl", &only_bad, 1.0, &id, 0.0).unwrap_err();
    assert!(
        matches!(&e, MeshBuildError::Empty { dropped: 1, source_name, .. } if source_name == "file.stl")
    );
    assert!(e.to_string().contains("file.stl"));
    let oob = RawMesh {
        vertices: v.clone(),
        triangles: vec![[0, 1, 9]],
    };
    assert!(matches!(
        AnatomyMesh::from_raw("m", "f", &oob, 1.0, &id, 0.0),
        Err(MeshBuildError::IndexOutOfRange {
            triangle: 0,
            index: 9,
            vertex_count: 4,
            ..
        })
    ));
    let mut nan = v.clone();
    nan[2][1] = f64::NAN;
    let r = RawMesh {
        vertices: nan,
        triangles: vec![[0, 1, 2]],
    };
    assert!(matches!(
        AnatomyMesh::from_raw("m", "f", &r, 1.0, &id, 0.0),
        Err(MeshBuildError::NonFiniteVertex { vertex: 2, .. })
    ));
    let r = RawMesh {
        vertices: v.clone(),
        triangles: vec![[0, 1, 2]],
    };
    assert!(matches!(
        AnatomyMesh::from_raw("m", "f", &r, 0.0, &id, 0.0),
        Err(MeshBuildError::InvalidParameter {
            parameter: "scale_to_m",
            ..
        })
    ));
    assert!(matches!(
        AnatomyMesh::from_raw("m", "f", &r, 1.0, &id, -1.0),
        Err(MeshBuildError::InvalidParameter {
            parameter: "margin_m",
            ..
        })
    ));
    // Overflow to infinity by the scale is caught.
    let big = RawMesh {
        vertices: vec![[1e300, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        triangles: vec![[0, 1, 2]],
    };
    assert!(matches!(
        AnatomyMesh::from_raw("m", "f", &big, 1e10, &id, 0.0),
        Err(MeshBuildError::NonFiniteVertex { vertex: 0, .. })
    ));
}

#[test]
fn one_shot_queries_match_parry() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let raw = random_mesh(&mut rng, 30, 40);
    let t = Pose::from_parts(
        Vector3::new(0.1, -0.2, 0.3).into(),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -1.0, 0.2)),
    );
    let mesh = AnatomyMesh::from_raw("m", "random", &raw, 1.0, &t, 0.0).unwrap();
    assert!(mesh.bvh_depth() <= 64);
    let parry = mesh.to_parry().unwrap();
    let (lo, hi) = mesh.aabb();
    for _ in 0..300 {
        let p = Point3::from(
            lo.coords
                + (hi - lo).component_mul(&Vector3::new(
                    rng.random_range(-0.2..1.2),
                    rng.random_range(-0.2..1.2),
                    rng.random_range(-0.2..1.2),
                )),
        );
        let q = Point3::from(
            p.coords
                + Vector3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                ),
        );
        let proj = parry.project_point(&PPose::IDENTITY, pv(&p), false);
        let d_ref = (pv(&p) - proj.point).length();
        let c = mesh.closest_to_point(&p, 1.0).unwrap();
        assert!((c.distance_m - d_ref).abs() < TOL);
        assert!((c.p_mesh - p).norm() - c.distance_m < TOL);
        // Limited search radius: None exactly when nothing is within it.
        let lim = d_ref * 0.999;
        assert!(mesh.closest_to_point(&p, lim).is_none());
        // Segment: brute force over triangles with the oracle.
        let d_seg = (0..mesh.triangle_count())
            .map(|i| oracle_distance(&p, &q, &mesh.triangle(i)))
            .fold(f64::INFINITY, f64::min);
        let c = mesh.closest_to_segment(&p, &q, 1.0).unwrap();
        assert!(
            (c.distance_m - d_seg).abs() < TOL,
            "{} vs {}",
            c.distance_m,
            d_seg
        );
        assert!(
            (oracle_distance(
                &c.p_segment,
                &c.p_segment,
                &mesh.triangle(c.triangle as usize)
            ) - c.distance_m)
                .abs()
                < TOL
        );
    }
}

/// Near-ties at the µm scale, where the tolerance matters: a fine, gently curved
/// trough (radius 20 mm across, 400 mm along) with a straight capsule lying 2 mm above
/// its floor and sliding along it a few µm per cycle with a small wobble, so that many
/// triangles are within a few µm of each sub-segment's minimum. Every cycle is checked
/// against brute force under the tolerance contract, for several tolerances.
#[test]
fn tolerance_contract_on_near_tangent_dense_surface() {
    let n = 60;
    let mut vertices = Vec::new();
    for i in 0..=n {
        for j in 0..=n {
            let x = -0.02 + 0.04 * i as f64 / n as f64;
            let y = -0.006 + 0.012 * j as f64 / n as f64;
            vertices.push([x, y, y * y / 0.04 + x * x / 0.8]);
        }
    }
    let triangles = grid_triangles(n, n, |i, j| (i * (n + 1) + j) as u32);
    let raw = RawMesh {
        vertices,
        triangles,
    };
    let meshes = [
        AnatomyMesh::from_raw("trough", "generated", &raw, 1.0, &Pose::identity(), 5e-4).unwrap(),
    ];
    let tool = [ToolCapsule {
        a_tool: Point3::new(-0.012, 0.0, 0.0),
        b_tool: Point3::new(0.012, 0.0, 0.0),
        radius_m: 1e-3,
    }];
    for (tolerance_m, relative_tolerance) in [(0.0, 0.0), (1e-6, 0.0), (1e-5, 0.0), (1e-6, 0.01)] {
        let settings = PairSearchSettings {
            sub_segment_length_m: 0.004,
            tolerance_m,
            relative_tolerance,
            ..PairSearchSettings::default()
        };
        let mut ws = PairSearchWorkspace::new(&settings, &tool, &meshes).unwrap();
        for step in 0..60 {
            let t = step as f64;
            let pose = Pose::from_parts(
                Vector3::new(4e-6 * t, 2e-4 * (0.1 * t).sin(), 2e-3).into(),
                UnitQuaternion::from_scaled_axis(Vector3::y() * 2e-3 * (0.07 * t).sin()),
            );
            find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
            assert!(!ws.pairs().is_empty());
            check(&ws, &meshes, &tool, &settings, &pose);
        }
    }
}

/// The case the lens bound (`bvh.rs`) was made for: a fine tube wall (radius 4 mm,
/// 0.3 mm triangles, like the bundled phantom resampled at 1M triangles) with a
/// bent tool inside it, the shaft tilted a few degrees from the tube's axis and
/// offset toward the wall, moving a few µm per cycle with jumps between random
/// offsets and tilts. Every cycle is checked against brute force under the tolerance
/// contract; the lens decides many node bounds here (a 1 % inflation of it fails).
#[test]
fn fine_tube_wall_with_a_tilted_shaft_matches_brute_force() {
    let (radius, length, ring, rows) = (4e-3, 0.03, 84, 100);
    let mut vertices = Vec::new();
    for i in 0..=rows {
        for j in 0..ring {
            let th = std::f64::consts::TAU * j as f64 / ring as f64;
            // A slight waviness so that the wall is not exactly a cylinder.
            let r = radius * (1.0 + 0.02 * (3.0 * th).sin());
            vertices.push([length * i as f64 / rows as f64, r * th.cos(), r * th.sin()]);
        }
    }
    let triangles = grid_triangles(rows, ring, |i, j| (i * ring + j % ring) as u32);
    let raw = RawMesh {
        vertices,
        triangles,
    };
    let meshes =
        [AnatomyMesh::from_raw("tube", "generated", &raw, 1.0, &Pose::identity(), 1e-3).unwrap()];
    // Tip segment 5 mm, shaft 15 mm, radius 1 mm: 4 sub-segments, along +x.
    let tool = [
        ToolCapsule {
            a_tool: Point3::origin(),
            b_tool: Point3::new(-0.005, 0.0, 0.0),
            radius_m: 1e-3,
        },
        ToolCapsule {
            a_tool: Point3::new(-0.005, 0.0, 0.0),
            b_tool: Point3::new(-0.02, 0.0015, 0.0),
            radius_m: 1e-3,
        },
    ];
    // Exact (a wrong bound cannot hide in the tolerance), then the defaults.
    for (tolerance_m, relative_tolerance) in [
        (0.0, 0.0),
        (DEFAULT_TOLERANCE_M, DEFAULT_RELATIVE_TOLERANCE),
    ] {
        let settings = PairSearchSettings {
            tolerance_m,
            relative_tolerance,
            ..PairSearchSettings::default()
        };
        let mut ws = PairSearchWorkspace::new(&settings, &tool, &meshes).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut reported = 0;
        for jump in 0..6 {
            let offset = rng.random_range(0.2e-3..1.6e-3);
            let phase = rng.random_range(0.0..std::f64::consts::TAU);
            let tilt = rng.random_range(0.01..0.08);
            for step in 0..15 {
                let t = (jump * 15 + step) as f64;
                let pose = Pose::from_parts(
                    Vector3::new(0.024 + 5e-6 * t, offset * phase.cos(), offset * phase.sin())
                        .into(),
                    UnitQuaternion::from_scaled_axis(
                        Vector3::new(0.0, phase.cos(), phase.sin()) * tilt,
                    ),
                );
                if step % 5 == 4 {
                    ws.reset(); // a cold search: no seed from the previous cycle
                }
                find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
                reported += ws.pairs().len();
                check(&ws, &meshes, &tool, &settings, &pose);
            }
        }
        assert!(
            reported > 0,
            "the wall was never within the search distance"
        );
    }
}
