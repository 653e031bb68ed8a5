//! Scenes: the bundled ones load and are feasible; bad files give errors that name the
//! file and the field.

use std::path::Path;

use vf_core::scene::{Scene, SceneLoadError, SweepOptions, sweep_path};

/// Every mesh keeps its margin along the whole path with the tool through the entry.
fn assert_feasible(scene: &Scene) {
    let sweep = sweep_path(scene, &SweepOptions::default()).expect("sweep");
    assert!(sweep.len() > 50, "sweep too short: {}", sweep.len());
    for (i, m) in scene.anatomy.iter().enumerate() {
        let worst = sweep
            .iter()
            .map(|s| s.min_clearance_m[i])
            .fold(f64::INFINITY, f64::min);
        println!(
            "{}: smallest clearance {:.3} mm (margin {:.3} mm)",
            m.name(),
            worst * 1e3,
            m.margin_m() * 1e3
        );
        assert!(
            worst >= m.margin_m(),
            "{}: clearance {worst} below margin {}",
            m.name(),
            m.margin_m()
        );
    }
    // The robot reaches every pose within its joint limits.
    let reached = sweep.iter().filter(|s| s.q.is_some()).count();
    assert_eq!(reached, sweep.len(), "poses the robot cannot reach");
    // The start configuration puts the tip at the start of the path.
    let mut kin = vf_core::robot::KinematicsWorkspace::new(&scene.robot);
    scene
        .robot
        .forward_kinematics(&mut kin, &scene.home_q)
        .unwrap();
    let start = scene.path.point(0.0);
    let err = (kin.tool_pose().translation.vector - start.coords).norm();
    assert!(
        err < 1e-5,
        "home_q puts the tip {err} m from the path start"
    );
    // Contacts must actually be near: a scene whose path never comes close to the
    // anatomy would not exercise the constraints.
    let near = sweep.iter().filter(|s| s.pairs > 0).count();
    assert!(
        near * 2 > sweep.len(),
        "pairs at only {near} of {} poses",
        sweep.len()
    );
}

#[test]
fn bundled_scene_loads_and_keeps_every_margin_along_the_path() {
    let scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    assert_eq!(scene.robot.dof(), 7);
    assert_eq!(scene.tool.len(), 2);
    let reg = scene
        .registration
        .as_ref()
        .expect("bundled scene registers by fiducials");
    assert_eq!(reg.fre_m.len(), 5);
    // The robot-side fiducials carry simulated localisation noise of the declared FLE:
    // FRE must be of that order, neither zero nor far above it.
    let fle = scene.fle_rms_m.expect("declared FLE");
    assert!(
        reg.fre_rms_m > 0.1 * fle && reg.fre_rms_m < 2.0 * fle,
        "FRE {} vs FLE {fle}",
        reg.fre_rms_m
    );
    assert_feasible(&scene);
}

#[test]
fn trident_scene_keeps_every_margin_along_the_path() {
    let Some(scene) = crate::trident_scene() else {
        return;
    };
    assert_eq!(scene.anatomy.len(), 3);
    assert!(scene.anatomy[0].triangle_count() > 190_000);
    assert!(
        scene.anatomy[1].margin_m() > scene.anatomy[0].margin_m(),
        "critical structures get a larger margin"
    );
    assert_feasible(&scene);
}

fn write_variant(dir: &Path, edit: impl Fn(&str) -> String) -> std::path::PathBuf {
    let src = std::fs::read_to_string(crate::bundled_scene()).unwrap();
    let text = edit(&src);
    // Keep relative paths valid: the variant sits in the same folder layout.
    let scenes = dir.join("assets/scenes");
    std::fs::create_dir_all(&scenes).unwrap();
    let p = scenes.join("variant.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn temp_repo(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("vf-scene-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // Link the assets the scene refers to.
    let root = crate::repo_root();
    std::fs::create_dir_all(dir.join("assets")).unwrap();
    for sub in ["robots", "anatomy"] {
        let dst = dir.join("assets").join(sub);
        std::fs::create_dir_all(&dst).unwrap();
        for e in std::fs::read_dir(root.join("assets").join(sub)).unwrap() {
            let e = e.unwrap();
            std::fs::copy(e.path(), dst.join(e.file_name())).unwrap();
        }
    }
    dir
}

#[test]
fn scene_errors_name_the_file_and_the_field() {
    let dir = temp_repo("errors");

    let missing = dir.join("assets/scenes/none.toml");
    let e = Scene::load(&missing).unwrap_err();
    assert!(matches!(e, SceneLoadError::Io { .. }), "{e}");
    assert!(e.to_string().contains("none.toml"), "{e}");

    let p = write_variant(&dir, |s| s.replacen("margin = ", "margin = -", 1));
    let e = Scene::load(&p).unwrap_err();
    assert!(e.to_string().contains("anatomy[0].margin"), "{e}");
    assert!(e.to_string().contains("variant.toml"), "{e}");

    let p = write_variant(&dir, |s| format!("{s}\n[surprise]\nx = 1\n"));
    let e = Scene::load(&p).unwrap_err();
    assert!(matches!(e, SceneLoadError::Parse { .. }), "{e}");
    assert!(e.to_string().contains("surprise"), "{e}");

    let p = write_variant(&dir, |s| s.replace("nasal_phantom.stl", "no_such_mesh.stl"));
    let e = Scene::load(&p).unwrap_err();
    assert!(matches!(e, SceneLoadError::MissingData { .. }), "{e}");
    assert!(e.to_string().contains("anatomy[0].file"), "{e}");

    let p = write_variant(&dir, |s| s.replace("k_d = 0.2", "k_d = 1.5"));
    let e = Scene::load(&p).unwrap_err();
    assert!(e.to_string().contains("controller.k_d"), "{e}");

    let p = write_variant(&dir, |s| s.replace("unit = \"mm\"", "unit = \"furlong\""));
    let e = Scene::load(&p).unwrap_err();
    assert!(matches!(e, SceneLoadError::Parse { .. }), "{e}");

    let _ = std::fs::remove_dir_all(&dir);
}

// ---------------------------------------------------------------------------------
// Validation: plausibility against the declared unit, home_q, names, path points, the
// spline against its points and the anatomy, error messages.

use nalgebra::{Point3, Vector3};
use vf_core::path::BSplinePath;
use vf_core::scene::{
    LengthUnit, PATH_DEVIATION_FRACTION, SceneFile, SceneWarning, SceneWarningKind,
    SettingsFieldError, TransformEntry,
};

fn bundled_file() -> (SceneFile, std::path::PathBuf) {
    let path = crate::bundled_scene();
    let text = std::fs::read_to_string(&path).unwrap();
    (toml::from_str(&text).expect("bundled scene parses"), path)
}

/// The bundled scene with `edit` applied to its parsed file.
fn bundled_with(edit: impl FnOnce(&mut SceneFile)) -> Result<Scene, SceneLoadError> {
    let (mut file, path) = bundled_file();
    edit(&mut file);
    Scene::from_file(file, &path)
}

/// The TRIDENT scene file, if its data is present.
fn trident_file() -> Option<(SceneFile, std::path::PathBuf)> {
    crate::trident_dir()?;
    let path = crate::repo_root().join("assets/scenes/trident.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    Some((toml::from_str(&text).expect("TRIDENT scene parses"), path))
}

/// The bundled path's points (mm, CT frame), read from its CSV here.
fn phantom_points_mm() -> Vec<[f64; 3]> {
    let text =
        std::fs::read_to_string(crate::repo_root().join("assets/anatomy/nasal_phantom_path.csv"))
            .unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().unwrap()).collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

fn set_points(file: &mut SceneFile, points: Vec<[f64; 3]>) {
    file.path.points = Some(points);
    file.path.file = None;
}

fn field_error(r: Result<Scene, SceneLoadError>) -> SettingsFieldError {
    match r {
        Err(SceneLoadError::Field { error, .. }) => error,
        Err(other) => panic!("expected a field error, got {other}"),
        Ok(_) => panic!("expected a field error, the scene loaded"),
    }
}

fn warnings_of(scene: &Scene, kind: SceneWarningKind) -> Vec<&SceneWarning> {
    scene.warnings.iter().filter(|w| w.kind == kind).collect()
}

fn polyline_length(points: &[[f64; 3]]) -> f64 {
    points
        .windows(2)
        .map(|w| (Vector3::from(w[1]) - Vector3::from(w[0])).norm())
        .sum()
}

fn segment_distance(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
    (p - (a + d * t)).norm()
}

/// Oracle of the deviation check, by uniform sampling in the spline parameter
/// (not by arc length, as the loader does): per segment, the largest distance of the
/// spline from the straight segment between its two points, divided by the segment's
/// length. Points in mm; returns (segment, deviation mm, ratio) of the worst ratio.
fn deviation_oracle(points_mm: &[[f64; 3]]) -> (usize, f64, f64) {
    let pts: Vec<Point3<f64>> = points_mm.iter().map(|p| Point3::from(*p)).collect();
    let path = BSplinePath::interpolate(&pts).expect("spline");
    let u = path.sample_parameters();
    let mut worst = (0, 0.0, 0.0);
    for i in 0..pts.len() - 1 {
        let chord = (pts[i + 1] - pts[i]).norm();
        let n = 20_000;
        let dev = (0..=n)
            .map(|k| path.point(u[i] + (u[i + 1] - u[i]) * k as f64 / n as f64))
            .map(|p| segment_distance(&p, &pts[i], &pts[i + 1]))
            .fold(0.0, f64::max);
        if dev / chord > worst.2 {
            worst = (i, dev, dev / chord);
        }
    }
    worst
}

#[test]
fn bundled_scenes_load_without_warnings() {
    let scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    for w in &scene.warnings {
        println!("nasal_phantom: {w}");
    }
    assert!(scene.warnings.is_empty());
    if let Some(scene) = crate::trident_scene() {
        for w in &scene.warnings {
            println!("trident: {w}");
        }
        assert!(scene.warnings.is_empty());
    }
}

#[test]
fn a_millimetre_scene_declared_in_metres_is_refused_at_its_tool_radius() {
    // The testers' case: every length 1000 times too large (a 1 m tool radius).
    let e = field_error(bundled_with(|f| f.unit = LengthUnit::Metre));
    println!("{e}");
    assert_eq!(e.field, "tool.capsules[0].radius");
    assert_eq!((e.value, e.unit.as_str()), (Some(1.0), "m"));
    let msg = e.to_string();
    assert!(msg.contains("= 1 m") && msg.contains("impossible"), "{msg}");
    // The reverse mix-up: metres written in a millimetre file (1 µm).
    let e = field_error(bundled_with(|f| {
        for c in &mut f.tool.capsules {
            c.radius = 0.001;
        }
    }));
    assert_eq!(e.field, "tool.capsules[0].radius");
    assert_eq!(e.value, Some(0.001));
}

#[test]
fn unusual_lengths_warn_and_impossible_ones_fail() {
    let is_unusual = |s: &Scene, field: &str, value: f64| {
        warnings_of(s, SceneWarningKind::UnusualValue)
            .iter()
            .any(|w| w.field == field && w.value == Some(value) && w.unit == "mm")
    };
    // Tool radius: 15 mm is possible but unusual.
    let s = bundled_with(|f| f.tool.capsules[1].radius = 15.0).expect("loads");
    assert!(
        is_unusual(&s, "tool.capsules[1].radius", 15.0),
        "{:?}",
        s.warnings
    );
    // Margins: 0 and 50 mm warn, 500 mm fails.
    for margin in [0.0, 50.0] {
        let s = bundled_with(|f| f.anatomy[0].margin = margin).expect("loads");
        assert!(
            is_unusual(&s, "anatomy[0].margin", margin),
            "{:?}",
            s.warnings
        );
    }
    let e = field_error(bundled_with(|f| f.anatomy[0].margin = 500.0));
    assert_eq!(
        (e.field.as_str(), e.value),
        ("anatomy[0].margin", Some(500.0))
    );
    // Path length (the polyline as written): scaled by 1000 (60 m) or by 1/1000
    // (0.06 mm) it fails; scaled to 1/100 (0.6 mm) it warns.
    let pts = phantom_points_mm();
    let length = polyline_length(&pts);
    let scaled = |k: f64| pts.iter().map(|p| p.map(|c| c * k)).collect::<Vec<_>>();
    for k in [1e3, 1e-3] {
        let e = field_error(bundled_with(|f| set_points(f, scaled(k))));
        assert_eq!(e.field, "path.points");
        let v = e.value.expect("the length");
        assert!((v - k * length).abs() < 1e-9 * k * length, "{e}");
    }
    let s = bundled_with(|f| set_points(f, scaled(1e-2))).expect("loads");
    let w = warnings_of(&s, SceneWarningKind::UnusualValue);
    assert!(
        w.iter()
            .any(|w| w.field == "path.points" && (w.value.unwrap() - 1e-2 * length).abs() < 1e-9),
        "{w:?}"
    );
}

#[test]
fn a_robot_base_far_from_the_anatomy_warns_and_then_fails() {
    // Moving the robot-side fiducials moves the anatomy in the robot frame by the same
    // amount (the fit is rigid and exact for a pure translation).
    let shifted = |dx_mm: f64| {
        bundled_with(|f| {
            for p in &mut f.registration.fiducials.as_mut().unwrap().robot {
                p[0] += dx_mm;
            }
        })
    };
    let s = shifted(3000.0).expect("loads");
    let w = warnings_of(&s, SceneWarningKind::UnusualValue);
    let w = w
        .iter()
        .find(|w| w.field == "registration")
        .expect("a warning about the base distance");
    // Oracle: the nearest vertex bounds the distance from above, and from below by at
    // most the longest edge.
    let m = &s.anatomy[0];
    let nearest_vertex = m
        .vertices()
        .iter()
        .map(|v| v.coords.norm())
        .fold(f64::INFINITY, f64::min);
    let longest_edge = (0..m.triangle_count())
        .map(|i| {
            let [a, b, c] = m.triangle(i);
            (b - a).norm().max((c - b).norm()).max((a - c).norm())
        })
        .fold(0.0, f64::max);
    let d_mm = w.value.unwrap();
    assert!(
        d_mm <= nearest_vertex * 1e3 + 1e-9 && d_mm >= (nearest_vertex - longest_edge) * 1e3,
        "{d_mm} mm vs nearest vertex {} mm",
        nearest_vertex * 1e3
    );
    assert!(d_mm > 2000.0, "{w}");
    let e = field_error(shifted(10_000.0));
    assert_eq!(e.field, "registration");
    assert!(
        e.value.unwrap() > 9000.0 && e.to_string().contains("robot base"),
        "{e}"
    );
}

#[test]
fn home_q_of_the_wrong_length_is_an_error() {
    for (q, says) in [
        (vec![], "missing or empty"),
        (vec![0.0; 6], "has 6 values"),
        (vec![0.0; 8], "has 8 values"),
    ] {
        let e = field_error(bundled_with(|f| f.robot.home_q = q));
        println!("{e}");
        assert_eq!((e.field.as_str(), e.value), ("robot.home_q", None));
        assert!(
            e.reason.contains(says) && e.reason.contains("7 independent joints"),
            "{e}"
        );
    }
    // A file without the key is refused the same way (it is not read as zeros).
    let dir = temp_repo("home_q");
    let p = write_variant(&dir, |s| {
        s.lines()
            .filter(|l| !l.starts_with("home_q"))
            .collect::<Vec<_>>()
            .join("\n")
    });
    let e = Scene::load(&p).unwrap_err();
    assert!(
        e.to_string().contains("robot.home_q") && e.to_string().contains("missing"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn anatomy_names_are_unique() {
    let e = field_error(bundled_with(|f| {
        let copy = f.anatomy[0].clone();
        f.anatomy.push(copy);
    }));
    assert_eq!(e.field, "anatomy[1].name");
    assert!(
        e.reason.contains("\"cavity_wall\"") && e.reason.contains("anatomy[0]"),
        "{e}"
    );
    println!("{e}");
    // Tool capsules too.
    let e = field_error(bundled_with(|f| f.tool.capsules[1].name = "tip".into()));
    assert_eq!(e.field, "tool.capsules[1].name");
    assert!(e.reason.contains("tool.capsules[0]"), "{e}");
    // The same mesh under another name loads.
    bundled_with(|f| {
        let mut copy = f.anatomy[0].clone();
        copy.name = "cavity_wall_again".into();
        f.anatomy.push(copy);
    })
    .expect("distinct names load");
}

fn too_close(r: Result<Scene, SceneLoadError>) -> vf_core::scene::ClosePathPoints {
    match r {
        Err(SceneLoadError::PathPointsTooClose { points, .. }) => *points,
        Err(other) => panic!("expected PathPointsTooClose, got {other}"),
        Ok(_) => panic!("expected PathPointsTooClose, the scene loaded"),
    }
}

#[test]
fn a_path_point_repeating_a_non_adjacent_one_is_an_error() {
    // Inline points: point 10 repeats point 3, so the path loops back.
    let mut pts = phantom_points_mm();
    pts[10] = pts[3];
    let t = too_close(bundled_with(|f| set_points(f, pts.clone())));
    println!("{t}");
    assert_eq!((t.first, t.second, t.distance), (3, 10, 0.0));
    assert_eq!(
        (t.first_key.as_str(), t.second_key.as_str()),
        ("path.points[3]", "path.points[10]")
    );
    assert_eq!(t.unit, "mm");
    // The CSV file: a copy of point 3's line after point 10; the error names the lines.
    let dir = temp_repo("loop");
    let csv = dir.join("assets/anatomy/nasal_phantom_path.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    let copy = lines[4]; // header on line 1: point 3 is on line 5
    lines.insert(12, copy); // after point 10 (line 12): the new line 13, point 11
    std::fs::write(&csv, lines.join("\n")).unwrap();
    let p = write_variant(&dir, |s| s.to_owned());
    let e = Scene::load(&p).unwrap_err();
    let msg = e.to_string();
    let SceneLoadError::PathPointsTooClose { points, .. } = e else {
        panic!("{msg}");
    };
    assert_eq!((points.first, points.second), (3, 11));
    assert_eq!(points.first_key, "path.file line 5");
    assert_eq!(points.second_key, "path.file line 13");
    assert!(
        msg.contains("line 5") && msg.contains("line 13") && msg.contains("0 mm"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn near_duplicate_points_are_errors_and_would_have_bent_the_spline() {
    // The bundled scene (always present): a point 0.05 mm beside point 7.
    let mut pts = phantom_points_mm();
    let p = pts[7];
    pts.insert(8, [p[0], p[1] + 0.05, p[2]]);
    let t = too_close(bundled_with(|f| set_points(f, pts)));
    assert_eq!((t.first, t.second), (7, 8));
    assert!((t.distance - 0.05).abs() < 1e-9, "{}", t.distance);

    // The testers' case on TRIDENT: a point inserted 1e-9 mm to 0.1 mm after point 3.
    let Some((file, path)) = trident_file() else {
        return;
    };
    let original = file.path.points.clone().expect("inline points");
    for delta_mm in [1e-9, 1e-6, 1e-3, 1e-2, 0.1] {
        let mut pts = original.clone();
        let p = pts[3];
        pts.insert(4, [p[0] + delta_mm, p[1], p[2]]);
        // Oracle: the spline through these points (where it can be built at all)
        // strays millimetres from the designed polyline.
        let pts_p: Vec<Point3<f64>> = pts.iter().map(|p| Point3::from(*p)).collect();
        if let Ok(spline) = BSplinePath::interpolate(&pts_p) {
            let poly: Vec<Point3<f64>> = original.iter().map(|p| Point3::from(*p)).collect();
            let off = (0..=20_000)
                .map(|k| spline.point(k as f64 / 20_000.0))
                .map(|q| {
                    poly.windows(2)
                        .map(|w| segment_distance(&q, &w[0], &w[1]))
                        .fold(f64::INFINITY, f64::min)
                })
                .fold(0.0, f64::max);
            println!("delta {delta_mm:e} mm: the spline would stray {off:.2} mm from the design");
            assert!(off > 1.0, "delta {delta_mm}: {off} mm");
        }
        let mut f = file.clone();
        f.path.points = Some(pts);
        let t = too_close(Scene::from_file(f, &path));
        assert_eq!((t.first, t.second), (3, 4), "delta {delta_mm}");
        assert!(
            (t.distance - delta_mm).abs() < 1e-6 * delta_mm + 1e-12,
            "delta {delta_mm}: reported {}",
            t.distance
        );
    }
}

#[test]
fn a_spline_that_strays_from_its_points_warns() {
    // A point inserted after point 5, `along` of the way to point 6 and `aside_mm`
    // off the line (y).
    let base = phantom_points_mm();
    let with_point = |along: f64, aside_mm: f64| {
        let mut pts = base.clone();
        let (a, b) = (Vector3::from(base[5]), Vector3::from(base[6]));
        let p = a + (b - a) * along + Vector3::new(0.0, aside_mm, 0.0);
        pts.insert(6, [p.x, p.y, p.z]);
        pts
    };
    // 0.5 mm beside point 5: just beyond the near-duplicate limit (a tenth of the 4 mm
    // spacing), uneven enough to make the spline ring about 1 mm off its segments.
    let pts = with_point(0.0, 0.5);
    let (segment, dev, ratio) = deviation_oracle(&pts);
    println!("oracle: segment {segment}, deviation {dev:.3} mm, ratio {ratio:.3}");
    assert!(
        ratio > 1.5 * PATH_DEVIATION_FRACTION,
        "the case must be clear: {ratio}"
    );
    let s = bundled_with(|f| set_points(f, pts)).expect("loads with a warning");
    let w = warnings_of(&s, SceneWarningKind::PathOffPolyline);
    assert_eq!(w.len(), 1, "{:?}", s.warnings);
    assert_eq!(w[0].field, format!("path.points[{segment}]"));
    let v = w[0].value.unwrap();
    // The loader samples every 0.05 mm of arc length: it finds the oracle's deviation
    // to within half a step.
    assert!(v <= dev + 1e-6 && v >= dev - 0.025, "{v} vs oracle {dev}");
    println!("{}", w[0]);
    // A point halfway along the segment: the spline stays close, no warning.
    let pts = with_point(0.5, 0.0);
    let (_, _, ratio) = deviation_oracle(&pts);
    assert!(ratio < 0.5 * PATH_DEVIATION_FRACTION, "{ratio}");
    let s = bundled_with(|f| set_points(f, pts)).expect("loads");
    assert!(
        warnings_of(&s, SceneWarningKind::PathOffPolyline).is_empty(),
        "{:?}",
        s.warnings
    );
}

#[test]
fn a_path_closer_to_the_anatomy_than_margin_plus_tip_radius_warns() {
    use parry3d_f64::math::{Pose as PPose, Vector as PV};
    use parry3d_f64::query::PointQuery;
    let scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    // Oracle: parry's point-mesh distance along the spline, 20 000 samples in u.
    let mesh = scene.anatomy[0].to_parry().unwrap();
    let d_min_mm = (0..=20_000)
        .map(|k| scene.path.point(k as f64 / 20_000.0))
        .map(|p| {
            let q = PV::new(p.x, p.y, p.z);
            (q - mesh.project_point(&PPose::IDENTITY, q, false).point).length()
        })
        .fold(f64::INFINITY, f64::min)
        * 1e3;
    let (file, _) = bundled_file();
    let tip_radius_mm = file.tool.capsules[0].radius; // the tip capsule holds the origin
    let margin_mm = file.anatomy[0].margin;
    println!(
        "oracle: the spline passes {d_min_mm:.3} mm from the wall (margin {margin_mm} + tip {tip_radius_mm})"
    );
    assert!(
        d_min_mm > margin_mm + tip_radius_mm,
        "the bundled scene itself must be clear"
    );
    // A margin 0.2 mm too large for the tip on the path: warned, at the oracle's
    // distance (within half the 0.05 mm step).
    let s = bundled_with(|f| f.anatomy[0].margin = d_min_mm - tip_radius_mm + 0.2).expect("loads");
    let w = warnings_of(&s, SceneWarningKind::PathNearAnatomy);
    assert_eq!(w.len(), 1, "{:?}", s.warnings);
    let v = w[0].value.unwrap();
    assert!((v - d_min_mm).abs() < 0.03, "{v} vs oracle {d_min_mm}");
    assert!(w[0].message.contains("cavity_wall"), "{}", w[0]);
    println!("{}", w[0]);
    // 0.1 mm to spare: no warning.
    let s = bundled_with(|f| f.anatomy[0].margin = d_min_mm - tip_radius_mm - 0.1).expect("loads");
    assert!(
        warnings_of(&s, SceneWarningKind::PathNearAnatomy).is_empty(),
        "{:?}",
        s.warnings
    );
}

#[test]
fn settings_errors_name_the_key_and_the_value_as_written() {
    let check = |e: SettingsFieldError, field: &str, value: f64, unit: &str| {
        let msg = e.to_string();
        println!("{msg}");
        assert_eq!(e.field, field, "{msg}");
        assert_eq!(e.value, Some(value), "{msg}");
        assert_eq!(e.unit, unit, "{msg}");
        assert!(
            !msg.contains("NaN") && !msg.contains("_m`") && !msg.contains("_m "),
            "{msg}"
        );
        msg
    };
    check(
        field_error(bundled_with(|f| f.pairs.sub_segment_length = Some(-1.0))),
        "pairs.sub_segment_length",
        -1.0,
        "mm",
    );
    let msg = check(
        field_error(bundled_with(|f| f.pairs.tolerance = Some(0.5))),
        "pairs.tolerance",
        0.5,
        "mm",
    );
    assert!(
        msg.contains("0.0005 m"),
        "the SI value of a check in metres: {msg}"
    );
    check(
        field_error(bundled_with(|f| f.pairs.max_pairs = Some(0))),
        "pairs.max_pairs",
        0.0,
        "",
    );
    check(
        field_error(bundled_with(|f| f.path.tracker.window = Some(0.0))),
        "path.tracker.window",
        0.0,
        "mm",
    );
    check(
        field_error(bundled_with(|f| f.path.tracker.window_samples = Some(1))),
        "path.tracker.window_samples",
        1.0,
        "",
    );
    // Controller values as written (-1 mm), not in SI (-0.001 m).
    check(
        field_error(bundled_with(|f| f.controller.boundary_eps = Some(-1.0))),
        "controller.boundary_eps",
        -1.0,
        "mm",
    );
    check(
        field_error(bundled_with(|f| f.controller.admittance_gain = Some(0.0))),
        "controller.admittance_gain",
        0.0,
        "mm/s per N",
    );
}

#[test]
fn rotation_errors_tell_not_orthonormal_from_a_reflection() {
    let with_rotation = |r: [[f64; 3]; 3]| {
        bundled_with(|f| {
            f.registration.fiducials = None;
            f.registration.transform = Some(TransformEntry {
                rpy_deg: None,
                rotation: Some(r),
                translation: [0.0; 3],
            });
        })
    };
    let e = field_error(with_rotation([
        [1.1, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
    ]));
    assert_eq!(e.field, "registration.transform.rotation");
    assert!(
        e.reason.starts_with("not orthonormal") && !e.reason.contains("reflection"),
        "{e}"
    );
    let e = field_error(with_rotation([
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, -1.0],
    ]));
    assert_eq!(e.field, "registration.transform.rotation");
    assert!(
        e.reason.contains("a reflection") && e.reason.contains("-1"),
        "{e}"
    );
    // A mesh's own placement is named by its entry.
    let e = field_error(bundled_with(|f| {
        f.anatomy[0].transform = Some(TransformEntry {
            rpy_deg: None,
            rotation: Some([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
            translation: [0.0; 3],
        });
    }));
    assert_eq!(e.field, "anatomy[0].transform.rotation");
    assert!(e.reason.contains("a reflection"), "{e}");
    let e = field_error(bundled_with(|f| {
        f.anatomy[0].transform = Some(TransformEntry {
            rpy_deg: Some([0.0, 0.0, 0.0]),
            rotation: None,
            translation: [0.0, f64::INFINITY, 0.0],
        });
    }));
    assert_eq!(e.field, "anatomy[0].transform.translation[1]");
    assert_eq!(e.value, Some(f64::INFINITY));
}

#[test]
fn a_nan_vertex_in_an_anatomy_file_is_named_by_its_index_in_the_file() {
    let dir = temp_repo("nan-vertex");
    // Two facets sharing two vertices; the NaN is the file's 6th vertex record, the
    // 4th distinct vertex.
    let stl = "solid s\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 1 1 0\nendloop\nendfacet\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 1 0\nvertex 0 nan 0\nendloop\nendfacet\nendsolid s\n";
    std::fs::write(dir.join("assets/anatomy/nan.stl"), stl).unwrap();
    let p = write_variant(&dir, |s| s.replace("nasal_phantom.stl", "nan.stl"));
    let e = Scene::load(&p).unwrap_err();
    let msg = e.to_string();
    assert!(matches!(e, SceneLoadError::MeshLoad { .. }), "{msg}");
    assert!(
        msg.contains("vertex 5") && msg.contains("line 13") && msg.contains("cavity_wall"),
        "{msg}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
