//! Integration tests of `vf_core::robot`: Pinocchio fixtures, finite differences,
//! hand-derived geometry of the bundled robot, and every load error.

use std::path::PathBuf;

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::controller::{Controller, ControllerOptions, ControllerSetupError};
use vf_core::robot::{
    JointKind, JointLimitOverride, JointVector, KinematicsError, KinematicsWorkspace, LimitField,
    MAX_DOF, OptionTable, PointJacobian, RobotLoadOptions, RobotLoadWarning, RobotModel,
    TipJacobian, UrdfLoadError,
};
use vf_core::scene::{JointLimitsEntry, Scene, SceneFile, SceneLoadError};

fn repo_path(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(rel)
}

fn steady_hand() -> RobotModel {
    RobotModel::from_urdf_file(
        repo_path("assets/robots/steady_hand_rcm.urdf"),
        "base",
        "pointer_tip",
    )
    .expect("bundled robot loads")
}

fn skew_arm() -> RobotModel {
    RobotModel::from_urdf_file(
        repo_path("crates/vf-core/tests/fixtures/robot/skew_arm.urdf"),
        "base",
        "tool",
    )
    .expect("test robot loads")
}

fn psm_like(options: &RobotLoadOptions) -> RobotModel {
    RobotModel::from_urdf_file_with(
        repo_path("crates/vf-core/tests/fixtures/robot/psm_like.urdf"),
        "base",
        "tool_tip",
        options,
    )
    .expect("test robot loads")
}

/// A random configuration within the limits (continuous joints in [-2π, 2π]).
fn random_q(model: &RobotModel, rng: &mut ChaCha8Rng) -> JointVector {
    let mut q = JointVector::zeros();
    for (i, j) in model.joints().iter().enumerate() {
        q[i] = match j.kind {
            JointKind::Continuous => {
                rng.random_range(-std::f64::consts::TAU..std::f64::consts::TAU)
            }
            _ => rng.random_range(j.lower..=j.upper),
        };
    }
    q
}

// ------------------------------------------------------------------ Pinocchio fixtures

fn as_f64s(v: &serde_json::Value) -> Vec<f64> {
    fn flat(v: &serde_json::Value, out: &mut Vec<f64>) {
        match v {
            serde_json::Value::Array(a) => a.iter().for_each(|x| flat(x, out)),
            serde_json::Value::Number(n) => out.push(n.as_f64().expect("number")),
            other => panic!("unexpected JSON value {other}"),
        }
    }
    let mut out = Vec::new();
    flat(v, &mut out);
    out
}

fn check_fixture(name: &str) {
    let path = repo_path(&format!("crates/vf-core/tests/fixtures/robot/{name}.json"));
    let text = std::fs::read_to_string(&path).expect("fixture present");
    let fx: serde_json::Value = serde_json::from_str(&text).expect("fixture is JSON");
    let mut options = RobotLoadOptions::default();
    for (joint, v) in fx["off_path_q"].as_object().expect("off_path_q") {
        options
            .off_path_q
            .insert(joint.clone(), v.as_f64().expect("value"));
    }
    let model = RobotModel::from_urdf_file_with(
        repo_path(fx["urdf"].as_str().expect("urdf")),
        fx["base_link"].as_str().expect("base"),
        fx["tool_link"].as_str().expect("tool"),
        &options,
    )
    .expect("fixture robot loads");
    // The same links are posed (the generator applies the documented rule itself).
    let posed: Vec<&str> = fx["posed_links"]
        .as_array()
        .expect("posed_links")
        .iter()
        .map(|n| n.as_str().expect("name"))
        .collect();
    let mut ours: Vec<&str> = model.link_names().iter().map(String::as_str).collect();
    ours.sort_unstable();
    assert_eq!(ours, posed, "{name}: posed links");
    let posed_index: Vec<usize> = posed
        .iter()
        .map(|l| model.link_index(l).expect("posed"))
        .collect();
    let names: Vec<&str> = fx["joint_names"]
        .as_array()
        .expect("joint_names")
        .iter()
        .map(|n| n.as_str().expect("name"))
        .collect();
    let ours: Vec<&str> = model.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(ours, names, "q order");
    let dof = model.dof();
    let mut ws = KinematicsWorkspace::new(&model);
    let mut jt = TipJacobian::zeros();
    let mut jp = PointJacobian::zeros();
    let tol = 1e-10;
    let samples = fx["samples"].as_array().expect("samples");
    assert!(samples.len() >= 20);
    for (s, sample) in samples.iter().enumerate() {
        let qv = as_f64s(&sample["q"]);
        let mut q = JointVector::zeros();
        q.as_mut_slice()[..dof].copy_from_slice(&qv);
        model.forward_kinematics(&mut ws, &q).expect("finite q");
        let check_pose = |pose: &vf_core::Pose, t: &[f64], rf: &[f64], what: &str| {
            for (ours, theirs) in pose.translation.vector.iter().zip(t) {
                assert!(
                    (ours - theirs).abs() < tol,
                    "{name} sample {s}: {what} translation"
                );
            }
            let rot = pose.rotation.to_rotation_matrix();
            for r in 0..3 {
                for c in 0..3 {
                    assert!(
                        (rot[(r, c)] - rf[3 * r + c]).abs() < tol,
                        "{name} sample {s}: {what} rotation"
                    );
                }
            }
        };
        check_pose(
            ws.tool_pose(),
            &as_f64s(&sample["tool_translation"]),
            &as_f64s(&sample["tool_rotation"]),
            "tool",
        );
        let link_poses = sample["link_poses"].as_array().expect("link_poses");
        assert_eq!(link_poses.len(), posed.len());
        for ((l, &link), link_name) in link_poses.iter().zip(&posed_index).zip(&posed) {
            check_pose(
                ws.link_pose(link),
                &as_f64s(&l["translation"]),
                &as_f64s(&l["rotation"]),
                link_name,
            );
        }
        model.tip_jacobian(&ws, &mut jt);
        let jf = as_f64s(&sample["tip_jacobian"]);
        for r in 0..6 {
            for c in 0..MAX_DOF {
                let expected = if c < dof { jf[r * dof + c] } else { 0.0 };
                assert!(
                    (jt[(r, c)] - expected).abs() < tol,
                    "{name} sample {s}: tip Jacobian ({r},{c}) {} vs {expected}",
                    jt[(r, c)]
                );
            }
        }
        for p in sample["points"].as_array().expect("points") {
            let link = model
                .link_index(p["link"].as_str().expect("link"))
                .expect("posed link");
            let pr = as_f64s(&p["p_robot"]);
            model.point_jacobian(&ws, link, &Point3::new(pr[0], pr[1], pr[2]), &mut jp);
            let jf = as_f64s(&p["jacobian"]);
            for r in 0..3 {
                for c in 0..MAX_DOF {
                    let expected = if c < dof { jf[r * dof + c] } else { 0.0 };
                    assert!(
                        (jp[(r, c)] - expected).abs() < tol,
                        "{name} sample {s}: point Jacobian ({r},{c})"
                    );
                }
            }
        }
    }
}

#[test]
fn steady_hand_matches_pinocchio() {
    check_fixture("steady_hand_rcm");
}

#[test]
fn skew_arm_matches_pinocchio() {
    check_fixture("skew_arm");
}

/// Every link of a tree with a parallelogram of mimic joints off the tool path, a
/// mimic of a mimic on and off the path, held off-path joints (one given in the
/// options), a path joint held by an off-path master and a base below the URDF root.
#[test]
fn psm_like_matches_pinocchio() {
    check_fixture("psm_like");
}

// ---------------------------------------------------------------- finite differences

/// The rotation vector (axis * angle, rad) of a unit quaternion, accurate for small
/// angles (atan2 form of the log map).
fn rotation_log(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    let (w, v) = (r.scalar(), r.vector().into_owned());
    let (w, v) = if w < 0.0 { (-w, -v) } else { (w, v) };
    let s = v.norm();
    if s < 1e-300 {
        return Vector3::zeros();
    }
    v * (2.0 * s.atan2(w) / s)
}

/// Central differences of the tool position and orientation (rotation log of
/// R(q+h) R(q-h)^T / 2h), and of attached points, against the analytic Jacobians.
fn check_finite_differences(model: &RobotModel, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ws = KinematicsWorkspace::new(model);
    let mut ws_p = KinematicsWorkspace::new(model);
    let mut ws_m = KinematicsWorkspace::new(model);
    let mut jt = TipJacobian::zeros();
    let mut jp = PointJacobian::zeros();
    let h = 1e-6;
    for _ in 0..25 {
        let q = random_q(model, &mut rng);
        model.forward_kinematics(&mut ws, &q).expect("finite");
        model.tip_jacobian(&ws, &mut jt);
        // A random point on every posed link, in the link frame.
        let points: Vec<(usize, Vector3<f64>)> = (0..model.link_names().len())
            .map(|l| {
                (
                    l,
                    Vector3::new(
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                        rng.random_range(-0.1..0.1),
                    ),
                )
            })
            .collect();
        for c in 0..MAX_DOF {
            let mut qp = q;
            let mut qm = q;
            qp[c] += h;
            qm[c] -= h;
            model.forward_kinematics(&mut ws_p, &qp).expect("finite");
            model.forward_kinematics(&mut ws_m, &qm).expect("finite");
            let (tp, tm) = (ws_p.tool_pose(), ws_m.tool_pose());
            let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
            let w = rotation_log(&(tp.rotation * tm.rotation.inverse())) / (2.0 * h);
            for r in 0..3 {
                assert!(
                    (jt[(r, c)] - v[r]).abs() < 1e-7,
                    "linear ({r},{c}): {} vs {}",
                    jt[(r, c)],
                    v[r]
                );
                assert!(
                    (jt[(r + 3, c)] - w[r]).abs() < 1e-7,
                    "angular ({r},{c}): {} vs {}",
                    jt[(r + 3, c)],
                    w[r]
                );
            }
            for &(l, p_link) in &points {
                let p = ws.link_pose(l) * Point3::from(p_link);
                model.point_jacobian(&ws, l, &p, &mut jp);
                let dp = (ws_p.link_pose(l) * Point3::from(p_link)
                    - ws_m.link_pose(l) * Point3::from(p_link))
                    / (2.0 * h);
                for r in 0..3 {
                    assert!(
                        (jp[(r, c)] - dp[r]).abs() < 1e-7,
                        "point on link {} ({r},{c}): {} vs {}",
                        model.link_names()[l],
                        jp[(r, c)],
                        dp[r]
                    );
                }
            }
        }
    }
}

#[test]
fn steady_hand_jacobians_match_finite_differences() {
    check_finite_differences(&steady_hand(), 1);
}

#[test]
fn skew_arm_jacobians_match_finite_differences() {
    check_finite_differences(&skew_arm(), 2);
}

/// Also the point Jacobians of the branch links (parallelogram, fingers, the cart above
/// the base).
#[test]
fn psm_like_jacobians_match_finite_differences() {
    check_finite_differences(&psm_like(&RobotLoadOptions::default()), 4);
}

// ------------------------------------------------------ the bundled robot, by hand

#[test]
fn steady_hand_structure_and_zero_configuration() {
    let m = steady_hand();
    assert_eq!(m.dof(), 7);
    let names: Vec<&str> = m.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "stage_x",
            "stage_y",
            "stage_z",
            "rcm_yaw",
            "rcm_pitch",
            "insertion",
            "tool_roll"
        ]
    );
    assert_eq!(m.base_link_name(), "base");
    assert_eq!(m.link_names()[m.tool_link()], "pointer_tip");
    let mut ws = KinematicsWorkspace::new(&m);
    m.forward_kinematics(&mut ws, &JointVector::zeros())
        .expect("finite");
    // Shaft from x = -100 mm to +50 mm along +x, then 15 mm at 20° towards -z.
    let (s, c) = 20f64.to_radians().sin_cos();
    let tip = ws.tool_pose();
    let expected = Vector3::new(0.05 + 0.015 * c, 0.0, -0.015 * s);
    assert!(
        (tip.translation.vector - expected).norm() < 1e-12,
        "{}",
        tip.translation.vector
    );
    let z = tip.rotation * Vector3::z();
    assert!((z - Vector3::new(c, 0.0, -s)).norm() < 1e-12);
    let shaft = ws.link_pose(m.link_index("pointer_shaft").expect("posed"));
    assert!((shaft.translation.vector - Vector3::new(-0.1, 0.0, 0.0)).norm() < 1e-12);
    assert!((shaft.rotation * Vector3::z() - Vector3::x()).norm() < 1e-12);
    // Two collision cylinders: shaft 150 mm and tip 15 mm, both radius 1 mm.
    let cyl = m.collision_cylinders();
    assert_eq!(cyl.len(), 2);
    assert!((cyl[0].length - 0.150).abs() < 1e-15 && (cyl[0].radius - 0.001).abs() < 1e-15);
    assert!((cyl[1].length - 0.015).abs() < 1e-15 && (cyl[1].radius - 0.001).abs() < 1e-15);
}

/// The remote centre of motion: with the stage fixed, the shaft point that sits at the
/// RCM (100 mm - insertion from the holder) stays at the stage position for any yaw,
/// pitch and roll.
#[test]
fn steady_hand_rcm_point_is_fixed() {
    let m = steady_hand();
    let shaft = m.link_index("pointer_shaft").expect("posed");
    let mut ws = KinematicsWorkspace::new(&m);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..50 {
        let q = random_q(&m, &mut rng);
        m.forward_kinematics(&mut ws, &q).expect("finite");
        let rcm = ws.link_pose(shaft) * Point3::new(0.0, 0.0, 0.1 - q[5]);
        assert!((rcm.coords - Vector3::new(q[0], q[1], q[2])).norm() < 1e-12);
    }
}

#[test]
fn limits_and_clamping() {
    let m = steady_hand();
    let deg30 = 30f64.to_radians();
    assert!((m.upper_limits()[3] - deg30).abs() < 1e-15);
    assert!((m.lower_limits()[0] + 0.05).abs() < 1e-15);
    assert!((m.velocity_limits()[0] - 0.02).abs() < 1e-15);
    assert_eq!(m.velocity_limits()[7], 0.0);
    let mut q = JointVector::zeros();
    assert!(m.is_within_limits(&q, 0.0));
    q[0] = 0.06;
    q[3] = -1.0;
    q[9] = 5.0;
    assert!(!m.is_within_limits(&q, 0.0));
    assert!(m.is_within_limits(&q, 1.0));
    let c = m.clamp_to_limits(&q);
    assert_eq!((c[0], c[3], c[9]), (0.05, -deg30, 0.0));
    assert!(m.is_within_limits(&c, 0.0));
    q[1] = f64::NAN;
    assert!(!m.is_within_limits(&q, 1.0));

    let arm = skew_arm();
    let j4 = arm.joint_index("j4").expect("independent");
    assert_eq!(arm.joints()[j4].kind, JointKind::Continuous);
    assert_eq!(arm.lower_limits()[j4], f64::NEG_INFINITY);
    assert_eq!(arm.upper_limits()[j4], f64::INFINITY);
    assert_eq!(arm.velocity_limits()[j4], f64::INFINITY);
}

#[test]
fn skew_arm_structure() {
    let m = skew_arm();
    let names: Vec<&str> = m.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(names, ["j1", "j2", "j3", "j4", "j5", "j6"]);
    // Posed: every link, the root above the base through its fixed joint too. The
    // chain links (path and fixed to it) come first, then the moving branch.
    assert_eq!(m.link_names().len(), 16);
    let chain = m.chain_link_count();
    for on_chain in [
        "base",
        "l2m",
        "l3f",
        "tool",
        "camera",
        "camera_optical",
        "world",
    ] {
        assert!(
            m.link_index(on_chain).expect(on_chain) < chain,
            "{on_chain}"
        );
    }
    for branch in ["branch_link", "branch_child"] {
        assert!(m.link_index(branch).expect(branch) >= chain, "{branch}");
    }
    assert_eq!(m.link_names()[m.tool_link()], "tool");
    // The branch joint is held at 0 (inside its limits [-1, 1]).
    assert_eq!(m.held_joints().len(), 1);
    assert_eq!(
        (m.held_joints()[0].name.as_str(), m.held_joints()[0].value),
        ("branch_j", 0.0)
    );
}

#[test]
fn non_finite_joint_is_an_error_not_a_panic() {
    let m = skew_arm();
    let mut ws = KinematicsWorkspace::new(&m);
    let mut q = JointVector::zeros();
    q[1] = 0.3;
    m.forward_kinematics(&mut ws, &q).expect("finite");
    let before = *ws.tool_pose();
    for (index, bad) in [(2, f64::NAN), (0, f64::INFINITY), (5, f64::NEG_INFINITY)] {
        let mut qb = q;
        qb[index] = bad;
        let err = m.forward_kinematics(&mut ws, &qb).expect_err("non-finite");
        assert_eq!(err, KinematicsError::NonFiniteJoint { index });
        assert!(err.to_string().contains(&format!("q[{index}]")));
        assert_eq!(*ws.tool_pose(), before, "workspace unchanged");
    }
    // Entries beyond dof() are not used.
    q[MAX_DOF - 1] = f64::NAN;
    assert!(m.forward_kinematics(&mut ws, &q).is_ok());
}

// ----------------------------------------------------------------------- load errors

const SRC: &str = "inline-test.urdf";

/// A two-link robot `a -> b` with joint `j` of the given body.
fn one_joint(joint_body: &str) -> String {
    format!(
        r#"<robot name="t"><link name="a"/><link name="b"/>
           <joint name="j" {joint_body}<parent link="a"/><child link="b"/></joint></robot>"#
    )
}

fn load(xml: &str, base: &str, tool: &str) -> UrdfLoadError {
    RobotModel::from_urdf_str(xml, SRC, base, tool).expect_err("must fail")
}

fn assert_names(err: &UrdfLoadError, what: &[&str]) {
    let msg = err.to_string();
    assert!(
        msg.contains(SRC) || msg.contains("missing.urdf"),
        "source in '{msg}'"
    );
    for w in what {
        assert!(msg.contains(w), "'{w}' in '{msg}'");
    }
}

#[test]
fn io_error() {
    let err =
        RobotModel::from_urdf_file("/nonexistent/missing.urdf", "a", "b").expect_err("no file");
    assert!(matches!(err, UrdfLoadError::Io { .. }));
    assert_names(&err, &["/nonexistent/missing.urdf"]);
}

#[test]
fn parse_error() {
    let err = load("<robot name='t'><link name='a'></robot>", "a", "b");
    assert!(matches!(err, UrdfLoadError::Parse { .. }), "{err:?}");
    assert_names(&err, &["parse"]);
    let err = load(
        &one_joint(r#"type="revolute"><limit lower="x" upper="1" velocity="1"/>"#),
        "a",
        "b",
    );
    assert!(matches!(err, UrdfLoadError::Parse { .. }), "{err:?}");
}

#[test]
fn unknown_link() {
    let ok = one_joint(r#"type="fixed">"#);
    let err = load(&ok, "nope", "b");
    assert!(matches!(&err, UrdfLoadError::UnknownLink { link, .. } if link == "nope"));
    assert_names(&err, &["nope", "base_link"]);
    let err = load(&ok, "a", "tip");
    assert_names(&err, &["tip", "tool_link"]);
    let dangling = r#"<robot name="t"><link name="a"/>
        <joint name="jx" type="fixed"><parent link="a"/><child link="ghost"/></joint></robot>"#;
    let err = load(dangling, "a", "a");
    assert!(matches!(&err, UrdfLoadError::UnknownLink { link, .. } if link == "ghost"));
    assert_names(&err, &["ghost", "jx"]);
}

#[test]
fn not_a_tree() {
    let twice = r#"<robot name="t"><link name="a"/><link name="b"/><link name="c"/>
        <joint name="j1" type="fixed"><parent link="a"/><child link="b"/></joint>
        <joint name="j2" type="fixed"><parent link="c"/><child link="b"/></joint></robot>"#;
    let err = load(twice, "a", "b");
    assert!(matches!(err, UrdfLoadError::NotATree { .. }), "{err:?}");
    assert_names(&err, &["'b'", "j1", "j2"]);
    let cycle = r#"<robot name="t"><link name="a"/><link name="b"/><link name="c"/>
        <joint name="j1" type="fixed"><parent link="c"/><child link="b"/></joint>
        <joint name="j2" type="fixed"><parent link="b"/><child link="c"/></joint></robot>"#;
    let err = load(cycle, "a", "b");
    assert!(matches!(err, UrdfLoadError::NotATree { .. }), "{err:?}");
    assert_names(&err, &["cycle"]);
}

#[test]
fn no_path_to_tool() {
    let xml = one_joint(r#"type="fixed">"#);
    let err = load(&xml, "b", "a"); // reversed
    assert!(matches!(err, UrdfLoadError::NoPathToTool { .. }), "{err:?}");
    assert_names(&err, &["'b'", "'a'"]);
    let err = load(&xml, "a", "a");
    assert!(matches!(err, UrdfLoadError::NoPathToTool { .. }));
}

#[test]
fn unsupported_joint() {
    for kind in ["floating", "planar"] {
        let err = load(&one_joint(&format!(r#"type="{kind}">"#)), "a", "b");
        assert!(
            matches!(&err, UrdfLoadError::UnsupportedJoint { joint, .. } if joint == "j"),
            "{err:?}"
        );
        assert_names(&err, &["'j'", kind]);
    }
}

#[test]
fn missing_limit() {
    for kind in ["revolute", "prismatic"] {
        let err = load(
            &one_joint(&format!(r#"type="{kind}"><axis xyz="0 0 1"/>"#)),
            "a",
            "b",
        );
        assert!(
            matches!(&err, UrdfLoadError::MissingLimit { joint, field: "limit", .. } if joint == "j"),
            "{err:?}"
        );
        assert_names(&err, &["'j'", "limit"]);
    }
    // URDF 1.2: omitted attributes mean "unbounded", which an actuated joint may not be.
    let xml = r#"<robot name="t" version="1.2"><link name="a"/><link name="b"/>
        <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
        <limit lower="-1" velocity="1"/></joint></robot>"#;
    let err = load(xml, "a", "b");
    assert!(
        matches!(
            err,
            UrdfLoadError::MissingLimit {
                field: "limit upper",
                ..
            }
        ),
        "{err:?}"
    );
    // A continuous joint may omit <limit>.
    assert!(RobotModel::from_urdf_str(&one_joint(r#"type="continuous">"#), SRC, "a", "b").is_ok());
    // URDF 1.2 without a velocity (nor an effort): loads, with a warning for each.
    let xml = r#"<robot name="t" version="1.2"><link name="a"/><link name="b"/>
        <joint name="j" type="prismatic"><parent link="a"/><child link="b"/>
        <limit lower="-1" upper="1"/></joint></robot>"#;
    let m = RobotModel::from_urdf_str(xml, SRC, "a", "b").expect("loads");
    assert_eq!(m.velocity_limits()[0], f64::INFINITY);
    let fields: Vec<(LimitField, Option<f64>)> = (m.load_warnings().iter())
        .map(|w| match w {
            RobotLoadWarning::UnusableLimit { field, value, .. } => (*field, *value),
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(
        fields,
        [(LimitField::Velocity, None), (LimitField::Effort, None)]
    );
    assert!(m.load_warnings()[0].to_string().contains("is not given"));
}

#[test]
fn too_many_joints() {
    let mut xml = String::from(r#"<robot name="t"><link name="l0"/>"#);
    for i in 1..=MAX_DOF + 1 {
        xml.push_str(&format!(
            r#"<link name="l{i}"/><joint name="p{i}" type="prismatic"><parent link="l{}"/>
               <child link="l{i}"/><axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1"/></joint>"#,
            i - 1
        ));
    }
    xml.push_str("</robot>");
    let tool = format!("l{}", MAX_DOF + 1);
    let err = load(&xml, "l0", &tool);
    assert!(
        matches!(
            err,
            UrdfLoadError::TooManyJoints {
                count: 13,
                max: MAX_DOF,
                ..
            }
        ),
        "{err:?}"
    );
    assert_names(&err, &[&tool, "13"]);
    // Exactly MAX_DOF is fine.
    let m = RobotModel::from_urdf_str(&xml, SRC, "l0", &format!("l{MAX_DOF}")).expect("12 joints");
    assert_eq!(m.dof(), MAX_DOF);
}

#[test]
fn bad_mimic() {
    let chain = |mimic_of: &str| {
        format!(
            r#"<robot name="t"><link name="a"/><link name="b"/><link name="c"/><link name="off"/>
            <link name="d"/><joint name="m" type="revolute"><parent link="a"/><child link="b"/>
              <limit lower="-1" upper="1" velocity="1" effort="1"/></joint>
            <joint name="s" type="revolute"><parent link="b"/><child link="c"/>
              <limit lower="-1" upper="1" velocity="1"/><mimic joint="{mimic_of}" multiplier="2"/></joint>
            <joint name="offpath" type="revolute"><parent link="a"/><child link="off"/>
              <limit lower="0.25" upper="1" velocity="1"/></joint>
            <joint name="mount" type="fixed"><parent link="c"/><child link="d"/></joint></robot>"#
        )
    };
    for (master, reason) in [("nosuch", "no joint"), ("mount", "fixed"), ("s", "cycle")] {
        let err = load(&chain(master), "a", "c");
        assert!(
            matches!(&err, UrdfLoadError::BadMimic { joint, .. } if joint == "s"),
            "{err:?}"
        );
        assert_names(&err, &["'s'", master, reason]);
    }
    let m = RobotModel::from_urdf_str(&chain("m"), SRC, "a", "c").expect("valid mimic");
    assert_eq!(m.dof(), 1);
    // A path joint mimicking an off-path joint is held by the master's value (0 clamped
    // into [0.25, 1]) and does not move: `m` is the only joint.
    let m = RobotModel::from_urdf_str(&chain("offpath"), SRC, "a", "c").expect("held mimic");
    assert_eq!(m.dof(), 1);
    match m.load_warnings() {
        [
            RobotLoadWarning::HeldPathJoint {
                joint,
                master,
                value,
                ..
            },
        ] => {
            assert_eq!(
                (joint.as_str(), master.as_str(), *value),
                ("s", "offpath", 0.5)
            );
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn invalid_value() {
    let cases = [
        (
            r#"type="revolute"><axis xyz="0 0 0"/><limit lower="-1" upper="1" velocity="1"/>"#,
            "axis xyz",
        ),
        (
            r#"type="revolute"><origin xyz="nan 0 0"/><limit lower="-1" upper="1" velocity="1"/>"#,
            "origin xyz",
        ),
        (
            r#"type="revolute"><origin rpy="0 inf 0"/><limit lower="-1" upper="1" velocity="1"/>"#,
            "origin rpy",
        ),
        (
            r#"type="revolute"><limit lower="1" upper="-1" velocity="1"/>"#,
            "limit lower",
        ),
        (
            r#"type="prismatic"><limit lower="-1" upper="1" velocity="-2"/>"#,
            "limit velocity",
        ),
        (
            r#"type="revolute"><limit lower="nan" upper="1" velocity="1"/>"#,
            "limit lower",
        ),
        (
            r#"type="revolute"><limit lower="-1" upper="1" velocity="1" effort="-3"/>"#,
            "limit effort",
        ),
        (
            r#"type="continuous"><limit velocity="nan"/>"#,
            "limit velocity",
        ),
    ];
    for (body, field) in cases {
        let err = load(&one_joint(body), "a", "b");
        assert!(
            matches!(&err, UrdfLoadError::InvalidValue { joint, field: f, .. } if joint == "j" && *f == field),
            "{body}: {err:?}"
        );
        assert_names(&err, &["'j'", field]);
    }
}

#[test]
fn mimic_columns_add_to_master() {
    // b rotates by q about z, c (mimic, multiplier 2, offset 0.1) by 2q + 0.1 about z:
    // the tip at distance 1 from c's axis rotates by 3q + 0.1 in total.
    let xml = r#"<robot name="t"><link name="a"/><link name="b"/><link name="c"/><link name="tip"/>
        <joint name="m" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
          <limit lower="-1" upper="1" velocity="1"/></joint>
        <joint name="s" type="revolute"><parent link="b"/><child link="c"/><axis xyz="0 0 1"/>
          <mimic joint="m" multiplier="2" offset="0.1"/></joint>
        <joint name="f" type="fixed"><parent link="c"/><child link="tip"/><origin xyz="1 0 0"/></joint>
        </robot>"#;
    let m = RobotModel::from_urdf_str(xml, SRC, "a", "tip").expect("loads");
    assert_eq!(m.dof(), 1);
    let mut ws = KinematicsWorkspace::new(&m);
    let mut q = JointVector::zeros();
    q[0] = 0.2;
    m.forward_kinematics(&mut ws, &q).expect("finite");
    let phi: f64 = 3.0 * 0.2 + 0.1;
    let p = ws.tool_pose().translation.vector;
    assert!((p - Vector3::new(phi.cos(), phi.sin(), 0.0)).norm() < 1e-14);
    let mut j = TipJacobian::zeros();
    m.tip_jacobian(&ws, &mut j);
    // d/dq (cos 3q, sin 3q) = 3 (-sin, cos); angular rate 3 about z.
    assert!((j[(0, 0)] + 3.0 * phi.sin()).abs() < 1e-14);
    assert!((j[(1, 0)] - 3.0 * phi.cos()).abs() < 1e-14);
    assert!((j[(5, 0)] - 3.0).abs() < 1e-14);
}

#[test]
fn invalid_geometry() {
    for (cyl, field) in [
        (r#"<cylinder radius="0" length="0.1"/>"#, "radius"),
        (r#"<cylinder radius="0.001" length="nan"/>"#, "length"),
    ] {
        let xml = format!(
            r#"<robot name="t"><link name="a"/><link name="b"><collision><geometry>{cyl}</geometry>
               </collision></link><joint name="j" type="fixed"><parent link="a"/><child link="b"/>
               </joint></robot>"#
        );
        let err = load(&xml, "a", "b");
        assert!(
            matches!(&err, UrdfLoadError::InvalidGeometry { link, field: f, .. } if link == "b" && *f == field),
            "{err:?}"
        );
        assert_names(&err, &["'b'", field]);
    }
}

// ------------------------------------------- URDFs as they come: limits, trees, options

const PSM: &str = "psm_like.urdf";

/// The test robot's limits as its URDF writes them: zero and absent velocity and effort
/// limits load, each with a warning naming the file, the joint and the field.
#[test]
fn zero_and_absent_rate_limits_load_with_warnings() {
    let m = psm_like(&RobotLoadOptions::default());
    let names: Vec<&str> = m.joints().iter().map(|j| j.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "outer_yaw",
            "outer_pitch",
            "outer_insertion",
            "outer_roll",
            "wrist_pitch"
        ]
    );
    let v = m.velocity_limits();
    assert_eq!(
        [v[0], v[1], v[2], v[3], v[4]],
        [0.0, 1.0, 0.0, f64::INFINITY, 2.0]
    );
    assert_eq!(m.joints()[1].effort_limit, 0.0);
    assert_eq!(m.joints()[3].effort_limit, f64::INFINITY);
    let mut limits: Vec<(String, LimitField, Option<f64>)> = Vec::new();
    for w in m.load_warnings() {
        let text = w.to_string();
        assert!(text.contains(PSM) && text.contains(w.joint()), "{text}");
        assert!(w.file().ends_with(PSM));
        match w {
            RobotLoadWarning::UnusableLimit {
                joint,
                field,
                value,
                ..
            } => {
                assert!(text.contains(&format!("limit {}", field.name())), "{text}");
                if *field == LimitField::Velocity {
                    assert!(
                        text.contains(&format!("robot.joint_limits.{joint}.velocity")),
                        "{text}"
                    );
                }
                limits.push((joint.clone(), *field, *value));
            }
            RobotLoadWarning::HeldPathJoint {
                joint,
                master,
                value,
                ..
            } => {
                // tool_adapter = 0.02 * jaw + 0.001, jaw held at 0 clamped into [0.2, 1.2].
                assert_eq!((joint.as_str(), master.as_str()), ("tool_adapter", "jaw"));
                assert!((value - 0.005).abs() < 1e-15, "{value}");
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    limits.sort_by(|a, b| a.0.cmp(&b.0));
    let expected = [
        ("outer_insertion", LimitField::Velocity, Some(0.0)),
        ("outer_pitch", LimitField::Effort, Some(0.0)),
        ("outer_roll", LimitField::Velocity, None),
        ("outer_roll", LimitField::Effort, None),
        ("outer_yaw", LimitField::Velocity, Some(0.0)),
    ];
    let got: Vec<(&str, LimitField, Option<f64>)> = limits
        .iter()
        .map(|(j, f, v)| (j.as_str(), *f, *v))
        .collect();
    assert_eq!(got, expected);
    assert_eq!(m.load_warnings().len(), 6);
    // Mimic and off-path joints' limits are not read: no warnings for them.
    assert!(m.load_warnings().iter().all(|w| w.joint() != "jaw"));
}

/// Every link below the base is posed, and the base's ancestor through a fixed joint
/// with what is fixed to it; the arm behind a moving joint above the base is not.
#[test]
fn psm_like_poses_every_link_of_the_robot() {
    let m = psm_like(&RobotLoadOptions::default());
    assert_eq!(m.link_names().len(), 19);
    assert!(m.link_index("other_arm").is_none());
    let chain = m.chain_link_count();
    for l in [
        "world",
        "cart",
        "tool_tip",
        "insertion_link",
        "adapter_link",
    ] {
        assert!(m.link_index(l).expect(l) < chain, "{l}");
    }
    for l in [
        "pitch_front_link",
        "pitch_top_link",
        "jaw_link",
        "finger_right_pad",
    ] {
        assert!(m.link_index(l).expect(l) >= chain, "{l}");
    }
    // Held: the counterweight at 0 (inside [-0.02, 0.04]), the jaw at its lower limit.
    let held: Vec<(&str, f64)> = (m.held_joints().iter())
        .map(|h| (h.name.as_str(), h.value))
        .collect();
    assert_eq!(held, [("counterweight", 0.0), ("jaw", 0.2)]);
    // The collision cylinder of a finger is reported with the finger's link index.
    let cyl = m.collision_cylinders();
    assert_eq!(cyl.len(), 2);
    assert!(cyl.iter().any(|c| m.link_names()[c.link] == "finger_left"));

    // The parallelogram keeps its shape: pitch_top turns by -pitch + 0.05 relative to
    // pitch_front, which turns with pitch; so pitch_top's orientation relative to
    // yaw_link is a constant rotation (0.05 about the shared axis) for any q.
    let mut ws = KinematicsWorkspace::new(&m);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (yaw, top) = (
        m.link_index("yaw_link").expect("posed"),
        m.link_index("pitch_top_link").expect("posed"),
    );
    let mut first = None;
    for _ in 0..10 {
        let q = random_q(&m, &mut rng);
        m.forward_kinematics(&mut ws, &q).expect("finite");
        let rel = ws.link_pose(yaw).rotation.inverse() * ws.link_pose(top).rotation;
        let first = *first.get_or_insert(rel);
        assert!(rel.angle_to(&first) < 1e-12);
    }
}

/// An off-path value given in the options moves the links behind that joint, and the
/// path joint that mimics it (so the tool): by hand, the adapter slides 0.02 m per
/// radian of jaw along the wrist's x axis.
#[test]
fn off_path_values_pose_the_branches_and_the_held_path_joint() {
    let base = psm_like(&RobotLoadOptions::default());
    let mut options = RobotLoadOptions::default();
    options.off_path_q.insert("jaw".into(), 1.0);
    let open = psm_like(&options);
    let q = random_q(&base, &mut ChaCha8Rng::seed_from_u64(6));
    let mut ws0 = KinematicsWorkspace::new(&base);
    let mut ws1 = KinematicsWorkspace::new(&open);
    base.forward_kinematics(&mut ws0, &q).expect("finite");
    open.forward_kinematics(&mut ws1, &q).expect("finite");
    let wrist = base.link_index("wrist_link").expect("posed");
    let x_wrist = ws0.link_pose(wrist).rotation * Vector3::x();
    let shift = ws1.tool_pose().translation.vector - ws0.tool_pose().translation.vector;
    assert!(
        (shift - x_wrist * (0.02 * (1.0 - 0.2))).norm() < 1e-14,
        "{shift}"
    );
    // The left finger turns by half the jaw's change about the wrist's z axis.
    let f = base.link_index("finger_left").expect("posed");
    let turn = ws0.link_pose(f).rotation.inverse() * ws1.link_pose(f).rotation;
    assert!((turn.angle() - 0.4).abs() < 1e-14);
    // Links not behind the jaw do not move.
    let c = base.link_index("counterweight_link").expect("posed");
    assert_eq!(ws0.link_pose(c), ws1.link_pose(c));
}

#[test]
fn joint_limit_overrides_replace_the_urdf_values() {
    let mut options = RobotLoadOptions::default();
    let limits = &mut options.joint_limits;
    limits.insert(
        "outer_yaw".into(),
        JointLimitOverride {
            velocity: Some(0.5),
            ..Default::default()
        },
    );
    limits.insert(
        "outer_pitch".into(),
        JointLimitOverride {
            lower: Some(-0.5),
            effort: Some(3.0),
            ..Default::default()
        },
    );
    limits.insert(
        "outer_insertion".into(),
        JointLimitOverride {
            velocity: Some(0.05),
            ..Default::default()
        },
    );
    limits.insert(
        "outer_roll".into(),
        JointLimitOverride {
            velocity: Some(1.5),
            effort: Some(0.2),
            ..Default::default()
        },
    );
    let m = psm_like(&options);
    let v = m.velocity_limits();
    assert_eq!([v[0], v[1], v[2], v[3], v[4]], [0.5, 1.0, 0.05, 1.5, 2.0]);
    assert_eq!((m.lower_limits()[1], m.upper_limits()[1]), (-0.5, 0.8));
    assert_eq!(m.joints()[1].effort_limit, 3.0);
    // Only the held path joint is left to warn about.
    assert!(
        matches!(m.load_warnings(), [RobotLoadWarning::HeldPathJoint { .. }]),
        "{:?}",
        m.load_warnings()
    );

    // An override can supply the limits a URDF lacks altogether.
    let xml = one_joint(r#"type="revolute"><axis xyz="0 0 1"/>"#);
    let mut options = RobotLoadOptions::default();
    options.joint_limits.insert(
        "j".into(),
        JointLimitOverride {
            lower: Some(-1.0),
            upper: Some(2.0),
            velocity: Some(0.3),
            effort: Some(1.0),
        },
    );
    let m = RobotModel::from_urdf_str_with(&xml, SRC, "a", "b", &options).expect("overridden");
    assert_eq!((m.lower_limits()[0], m.upper_limits()[0]), (-1.0, 2.0));
    assert_eq!(m.velocity_limits()[0], 0.3);
    assert!(m.load_warnings().is_empty());
}

fn option_error(options: &RobotLoadOptions) -> UrdfLoadError {
    RobotModel::from_urdf_file_with(
        repo_path("crates/vf-core/tests/fixtures/robot/psm_like.urdf"),
        "base",
        "tool_tip",
        options,
    )
    .expect_err("must fail")
}

#[test]
fn unusable_options_are_errors_naming_the_entry() {
    let limit = |joint: &str, o: JointLimitOverride| {
        let mut options = RobotLoadOptions::default();
        options.joint_limits.insert(joint.into(), o);
        options
    };
    let velocity = |v| JointLimitOverride {
        velocity: Some(v),
        ..Default::default()
    };
    let cases = [
        (
            limit("foo", velocity(1.0)),
            "foo",
            None,
            "no joint of that name",
        ),
        (
            limit("outer_pitch_bottom", velocity(1.0)),
            "outer_pitch_bottom",
            None,
            "mimics 'outer_pitch'",
        ),
        (limit("jaw", velocity(1.0)), "jaw", None, "off the path"),
        (
            limit("tip_mount", velocity(1.0)),
            "tip_mount",
            None,
            "fixed",
        ),
        (
            limit("outer_yaw", velocity(0.0)),
            "outer_yaw",
            Some("velocity"),
            "> 0",
        ),
        (
            limit("outer_yaw", velocity(f64::INFINITY)),
            "outer_yaw",
            Some("velocity"),
            "finite",
        ),
        (
            limit(
                "outer_pitch",
                JointLimitOverride {
                    lower: Some(0.9),
                    ..Default::default()
                },
            ),
            "outer_pitch",
            Some("lower"),
            "greater than the upper limit 0.8",
        ),
        (
            limit(
                "outer_roll",
                JointLimitOverride {
                    upper: Some(1.0),
                    ..Default::default()
                },
            ),
            "outer_roll",
            Some("upper"),
            "continuous",
        ),
    ];
    for (options, joint, field, reason) in cases {
        let err = option_error(&options);
        match &err {
            UrdfLoadError::BadOption {
                table: OptionTable::JointLimits,
                joint: j,
                field: f,
                ..
            } => assert_eq!((j.as_str(), *f), (joint, field), "{err}"),
            other => panic!("{other:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains(PSM) && msg.contains(joint) && msg.contains(reason),
            "{msg}"
        );
    }
    let held = |joint: &str, v: f64| {
        let mut options = RobotLoadOptions::default();
        options.off_path_q.insert(joint.into(), v);
        options
    };
    for (options, joint, reason) in [
        (held("nosuch", 0.0), "nosuch", "no joint of that name"),
        (held("outer_yaw", 0.0), "outer_yaw", "q[0]"),
        (
            held("finger_left_joint", 0.0),
            "finger_left_joint",
            "mimics",
        ),
        (
            held("jaw", 1.5),
            "jaw",
            "within the joint's limits [0.2, 1.2]",
        ),
        (held("jaw", f64::NAN), "jaw", "finite"),
    ] {
        let err = option_error(&options);
        assert!(
            matches!(&err, UrdfLoadError::BadOption { table: OptionTable::OffPathQ, joint: j, .. } if j == joint),
            "{err:?}"
        );
        let msg = err.to_string();
        assert!(msg.contains(joint) && msg.contains(reason), "{msg}");
    }
}

/// Mimic chains are resolved for every posed joint, off the path too: a cycle and a
/// missing master are errors naming the joint.
#[test]
fn bad_mimics_off_the_path_are_errors() {
    let tree = |extra: &str| {
        format!(
            r#"<robot name="t"><link name="a"/><link name="b"/><link name="x"/><link name="y"/>
            <joint name="m" type="revolute"><parent link="a"/><child link="b"/>
              <limit lower="-1" upper="1" velocity="1"/></joint>
            {extra}</robot>"#
        )
    };
    let cycle = tree(
        r#"<joint name="p" type="revolute"><parent link="b"/><child link="x"/>
             <mimic joint="r"/></joint>
           <joint name="r" type="revolute"><parent link="x"/><child link="y"/>
             <mimic joint="p" multiplier="-1"/></joint>"#,
    );
    let err = load(&cycle, "a", "b");
    assert!(
        matches!(&err, UrdfLoadError::BadMimic { joint, .. } if joint == "p"),
        "{err:?}"
    );
    assert_names(&err, &["'p'", "cycle"]);
    let missing = tree(
        r#"<joint name="p" type="revolute"><parent link="b"/><child link="x"/>
             <mimic joint="m"/></joint>
           <joint name="r" type="revolute"><parent link="x"/><child link="y"/>
             <mimic joint="ghost"/></joint>"#,
    );
    let err = load(&missing, "a", "b");
    assert!(
        matches!(&err, UrdfLoadError::BadMimic { joint, master, .. } if joint == "r" && master == "ghost"),
        "{err:?}"
    );
    assert_names(&err, &["'r'", "ghost", "no joint"]);
    // A floating joint off the path poses its child at the joint origin, with a warning.
    let floating = tree(
        r#"<joint name="free" type="floating"><parent link="b"/><child link="x"/>
             <origin xyz="0 0 0.5"/></joint>"#,
    );
    let m = RobotModel::from_urdf_str(&floating, SRC, "a", "b").expect("loads");
    let ws = KinematicsWorkspace::new(&m);
    let x = m.link_index("x").expect("posed");
    assert_eq!(
        ws.link_pose(x).translation.vector,
        Vector3::new(0.0, 0.0, 0.5)
    );
    assert!(
        matches!(
            m.load_warnings(),
            [RobotLoadWarning::UnusableLimit { .. }, RobotLoadWarning::MultiDofJointAtOrigin { joint, .. }] if joint == "free"
        ),
        "{:?}",
        m.load_warnings()
    );
}

// -------------------------------------------- the scene's overrides and the controller

/// The bundled scene with its robot replaced by the PSM-like test robot.
fn psm_scene_file() -> SceneFile {
    let text = std::fs::read_to_string(crate::bundled_scene()).expect("bundled scene");
    let mut file: SceneFile = toml::from_str(&text).expect("bundled scene parses");
    file.robot.urdf = repo_path("crates/vf-core/tests/fixtures/robot/psm_like.urdf");
    file.robot.base_link = "base".into();
    file.robot.tool_link = "tool_tip".into();
    // One value per independent joint (home_q is required), all within the limits.
    file.robot.home_q = vec![0.0; 5];
    file
}

fn velocity_entry(v: f64) -> JointLimitsEntry {
    JointLimitsEntry {
        velocity: Some(v),
        ..Default::default()
    }
}

/// The URDF with zero velocities loads in a scene with warnings naming each joint; the
/// controller refuses it, naming the first joint without a usable limit, until the
/// scene gives every one.
#[test]
fn zero_velocity_robot_needs_scene_overrides_for_the_controller() {
    let source = crate::bundled_scene();
    let scene = Scene::from_file(psm_scene_file(), &source).expect("scene loads");
    let warned: Vec<&str> = (scene.robot.load_warnings().iter())
        .filter(|w| {
            matches!(
                w,
                RobotLoadWarning::UnusableLimit {
                    field: LimitField::Velocity,
                    ..
                }
            )
        })
        .map(|w| w.joint())
        .collect();
    assert_eq!(warned, ["outer_yaw", "outer_insertion", "outer_roll"]);
    let expect_refused = |scene: &Scene, joint: &str| {
        let err = Controller::new(scene, ControllerOptions::default()).expect_err("refused");
        assert!(
            matches!(&err, ControllerSetupError::NoVelocityLimit { joint: j, .. } if j == joint),
            "{err:?}"
        );
        let msg = err.to_string();
        assert!(
            msg.contains(&format!("robot.joint_limits.{joint}.velocity")),
            "{msg}"
        );
    };
    expect_refused(&scene, "outer_yaw");

    let mut file = psm_scene_file();
    for (joint, v) in [("outer_yaw", 0.4), ("outer_insertion", 0.03)] {
        file.robot
            .joint_limits
            .insert(joint.into(), velocity_entry(v));
    }
    let scene = Scene::from_file(file.clone(), &source).expect("scene loads");
    // `+inf` (no limit given) is not usable either.
    expect_refused(&scene, "outer_roll");

    file.robot
        .joint_limits
        .insert("outer_roll".into(), velocity_entry(1.2));
    let scene = Scene::from_file(file, &source).expect("scene loads");
    let v = scene.robot.velocity_limits();
    assert_eq!([v[0], v[2], v[3]], [0.4, 0.03, 1.2]);
    assert!((scene.robot.load_warnings().iter()).all(|w| !matches!(
        w,
        RobotLoadWarning::UnusableLimit {
            field: LimitField::Velocity,
            ..
        }
    )));
    Controller::new(&scene, ControllerOptions::default()).expect("controller accepts it");
}

/// The tables as written in a scene file; an entry that cannot be used names its key.
#[test]
fn scene_joint_limit_and_off_path_tables() {
    let text = std::fs::read_to_string(crate::bundled_scene()).expect("bundled scene");
    let (head, tail) = text.split_at(text.find("[[tool.capsules]]").expect("tool section"));
    let with = |tables: &str| -> Result<Scene, SceneLoadError> {
        let file: SceneFile =
            toml::from_str(&format!("{head}{tables}\n{tail}")).expect("variant parses");
        Scene::from_file(file, &crate::bundled_scene())
    };
    let scene = with("[robot.joint_limits.stage_x]\nvelocity = 0.01\nlower = -0.04\n")
        .expect("override loads");
    assert_eq!(scene.robot.velocity_limits()[0], 0.01);
    assert_eq!(scene.robot.lower_limits()[0], -0.04);
    for (tables, key) in [
        (
            "[robot.joint_limits.foo]\nvelocity = 1.0\n",
            "`robot.joint_limits.foo`",
        ),
        (
            "[robot.joint_limits.\"a.b\"]\nvelocity = 1.0\n",
            "`robot.joint_limits.\"a.b\"`",
        ),
        (
            "[robot.joint_limits.stage_x]\nvelocity = -1.0\n",
            "`robot.joint_limits.stage_x.velocity`",
        ),
        (
            "[robot.off_path_q]\nnosuch = 0.1\n",
            "`robot.off_path_q.nosuch`",
        ),
    ] {
        let err = with(tables).expect_err("must fail");
        assert!(matches!(err, SceneLoadError::Field { .. }), "{err:?}");
        let msg = err.to_string();
        assert!(
            msg.contains(key) && msg.contains("steady_hand_rcm.urdf"),
            "{msg}"
        );
    }
}
