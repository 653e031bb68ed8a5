//! The controller in closed loop (paper section II.C, eq. 3-11, and the safety order of
//! docs ARCHITECTURE "Safety order"): the joint values are integrated kinematically
//! (`q += dq`) from the scene's `home_q` while a simulated operator pushes the handle.
//!
//! Every cycle is checked against oracles that do not use the controller's own data:
//!
//! * **Clearance**: the exact distance from the WHOLE axis of every tool capsule to
//!   every mesh (`AnatomyMesh::closest_to_segment`, not the controller's
//!   sub-segment pairs), minus the capsule radius and the mesh margin, must never be
//!   below `-MARGIN_TOL_M` (and the clearance itself never below zero).
//! * **Joints**: `robot.is_within_limits(q, 1e-12)` after every step; every `|dq_i|`
//!   within `velocity_limit_i * dt`.
//! * **Path**: the tip's distance to a dense polyline of the path (brute force over
//!   its segments), not the controller's path tracker.
//! * **Reports**: every step says what limited it, consistently with what happened
//!   (see `check_report`).
//!
//! `MARGIN_TOL_M` = 5 µm: the controller enforces the boundary rows (eq. 7) on the
//! linearisation at `q` and rejects any step whose true slack at `q + dq` falls more
//! than `linearisation_tolerance` (2 µm) below `min(0, slack before)`; between the
//! pairs it checks (sub-segments) and the whole axis the oracle sees, the closest
//! point can only be the same (the sub-segments cover the axis). 5 µm allows the
//! controller's 2 µm plus the same again for the second-order error of one 1 kHz step
//! of at most 20 µm (`|ΔP| <= 2 mm/s/N * 10 N * 1 ms`), with margin; it is 0.5 % of the
//! 1 mm margin.

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::Pose;
use vf_core::controller::{
    Attempt, Controller, ControllerOptions, HoldReason, Limiter, OperatingState, OperatorInput,
    QpBackend, StepReport,
};
use vf_core::robot::{JointKind, JointVector, KinematicsWorkspace, RobotModel};
use vf_core::scene::{Scene, SceneFile, SceneLoadError};

/// Linearisation tolerance of the clearance oracle, m (justified in the module docs).
const MARGIN_TOL_M: f64 = 5e-6;

/// Tolerance of the tip-direction check of an unlimited step, as a fraction of
/// `|ΔP_des|` on top of eq. (5)'s `epsilon`: the QP meets eq. (5) on the linearised
/// tip motion; the true (FK) displacement differs by the second-order term, which for
/// a 20 µm step on a 150 mm lever is below 1e-3 of the step.
const TIP_DIRECTION_TOL: f64 = 1e-3;

/// Bound of the tip's distance to the path pushing forward with 4 N, bundled scene, m
/// (measured 0.039 mm: the shaft rides on the wall for most of the path).
const BUNDLED_TIP_ERROR_M: f64 = 0.05e-3;

/// The same on TRIDENT, m (measured 0.248 mm, where the shaft's bone margin binds).
const TRIDENT_TIP_ERROR_M: f64 = 0.3e-3;

/// Largest joint difference (m or rad) between the two QP backends over 2000 cycles.
const BACKEND_JOINT_AGREEMENT: f64 = 1e-5;

/// Largest tip-position difference between the two QP backends over 2000 cycles, m.
const BACKEND_TIP_AGREEMENT_M: f64 = 1e-6;

// ---------------------------------------------------------------------------------
// Scenes and variants.

fn scene_path(rel: &str) -> std::path::PathBuf {
    crate::repo_root().join(rel)
}

/// Loads a scene; `None` (after printing `SKIPPED:`) when its data is outside the
/// project and absent.
fn load(rel: &str) -> Option<Scene> {
    match Scene::load(scene_path(rel)) {
        Ok(s) => Some(s),
        Err(SceneLoadError::MissingData { path, field, .. }) => {
            println!(
                "SKIPPED: {rel}: `{field}` names {} which is absent (data outside the project)",
                path.display()
            );
            None
        }
        Err(e) => panic!("{rel}: {e}"),
    }
}

const BUNDLED: &str = "assets/scenes/nasal_phantom.toml";
const TRIDENT: &str = "assets/scenes/trident.toml";

fn bundled() -> Scene {
    load(BUNDLED).expect("the bundled scene is part of the project")
}

/// The bundled scene with every mesh margin replaced by `margin_m` (same geometry).
fn bundled_with_margin(margin_m: f64) -> Scene {
    let path = scene_path(BUNDLED);
    let text = std::fs::read_to_string(&path).expect("read the bundled scene");
    let mut file: SceneFile = toml::from_str(&text).expect("parse the bundled scene");
    for a in &mut file.anatomy {
        a.margin = margin_m * 1e3; // the file is in mm
    }
    Scene::from_file(file, &path).expect("variant loads")
}

/// `scene.robot` rebuilt from its URDF with joint `i`'s position limits replaced by
/// `limits(i, lower, upper)`.
fn with_limits(scene: &mut Scene, limits: impl Fn(usize, f64, f64) -> (f64, f64)) {
    let urdf = crate::repo_root().join("assets/robots/steady_hand_rcm.urdf");
    let mut xml = std::fs::read_to_string(&urdf).expect("read the URDF");
    for (i, j) in scene.robot.joints().iter().enumerate() {
        let (lo, hi) = limits(
            i,
            scene.robot.lower_limits()[i],
            scene.robot.upper_limits()[i],
        );
        let start = xml
            .find(&format!("<joint name=\"{}\"", j.name))
            .expect("joint in the URDF");
        let lim = start + xml[start..].find("<limit ").expect("limit tag");
        let end = lim + xml[lim..].find("velocity=").expect("velocity attribute");
        xml.replace_range(
            lim..end,
            &format!("<limit lower=\"{lo:e}\" upper=\"{hi:e}\" "),
        );
    }
    scene.robot = RobotModel::from_urdf_str(&xml, "variant", "base", "pointer_tip")
        .expect("variant URDF loads");
}

fn controller(scene: &Scene) -> Controller {
    Controller::new(scene, ControllerOptions::default()).expect("controller")
}

// ---------------------------------------------------------------------------------
// Oracles.

/// The true clearance of the tool at one `q`, from the whole capsule axes.
#[derive(Clone, Copy, Debug)]
struct Clearance {
    /// Smallest `distance - radius - margin` over capsules and meshes, m.
    min_slack_m: f64,
    /// Smallest `distance - radius` over capsules, per mesh, m.
    min_clearance_m: [f64; 8],
    /// Unit vector from the closest surface point toward the axis, robot frame, for
    /// the smallest slack (zero if the axis touches the surface).
    normal_robot: Vector3<f64>,
    /// The capsule of the smallest slack.
    capsule: usize,
}

struct Oracle {
    kin: KinematicsWorkspace,
    polyline: Vec<Point3<f64>>,
    /// Arc length of the polyline at each vertex, m.
    arc: Vec<f64>,
}

impl Oracle {
    fn new(scene: &Scene) -> Self {
        let n = 4000;
        let polyline = (0..=n)
            .map(|i| scene.path.point(i as f64 / n as f64))
            .collect::<Vec<_>>();
        let mut arc = vec![0.0];
        for w in polyline.windows(2) {
            arc.push(arc[arc.len() - 1] + (w[1] - w[0]).norm());
        }
        Self {
            kin: KinematicsWorkspace::new(&scene.robot),
            polyline,
            arc,
        }
    }

    fn pose(&mut self, scene: &Scene, q: &JointVector) -> Pose {
        scene
            .robot
            .forward_kinematics(&mut self.kin, q)
            .expect("finite q");
        *self.kin.tool_pose()
    }

    fn clearance(&mut self, scene: &Scene, q: &JointVector) -> Clearance {
        let pose = self.pose(scene, q);
        let mut c = Clearance {
            min_slack_m: f64::INFINITY,
            min_clearance_m: [f64::INFINITY; 8],
            normal_robot: Vector3::zeros(),
            capsule: 0,
        };
        for (ci, cap) in scene.tool.iter().enumerate() {
            let a = pose * cap.a_tool;
            let b = pose * cap.b_tool;
            for (mi, mesh) in scene.anatomy.iter().enumerate() {
                let Some(hit) = mesh.closest_to_segment(&a, &b, 1.0) else {
                    continue;
                };
                let clearance = hit.distance_m - cap.radius_m;
                c.min_clearance_m[mi] = c.min_clearance_m[mi].min(clearance);
                let slack = clearance - mesh.margin_m();
                if slack < c.min_slack_m {
                    c.min_slack_m = slack;
                    c.capsule = ci;
                    c.normal_robot = (hit.p_segment - hit.p_mesh)
                        .try_normalize(1e-12)
                        .unwrap_or_else(Vector3::zeros);
                }
            }
        }
        c
    }

    /// Distance from `p` to the dense polyline of the path, and the arc length to the
    /// closest point as a fraction of the polyline's length (progress, `0..=1`).
    fn path_distance(&self, p: &Point3<f64>) -> (f64, f64) {
        let mut best = (f64::INFINITY, 0.0);
        let n = self.polyline.len() - 1;
        for i in 0..n {
            let a = self.polyline[i];
            let d = self.polyline[i + 1] - a;
            let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
            let dist = (a + d * t - p).norm();
            if dist < best.0 {
                let along = self.arc[i] + t * (self.arc[i + 1] - self.arc[i]);
                best = (dist, along / self.arc[n]);
            }
        }
        best
    }
}

// ---------------------------------------------------------------------------------
// Report consistency (safety order item: every step reports what limited it).

/// Checks one step's report against what it did. `q` is the joint vector before the
/// step; returns the true tip displacement.
fn check_report(
    scene: &Scene,
    oracle: &mut Oracle,
    q: &JointVector,
    r: &StepReport,
    k: usize,
) -> Vector3<f64> {
    let s = &scene.controller;
    let dt = 1.0 / s.rate_hz;
    let n = scene.robot.dof();
    for i in 0..n {
        assert!(r.dq[i].is_finite(), "cycle {k}: dq[{i}] not finite");
        let v = scene.robot.velocity_limits()[i] * dt;
        assert!(
            r.dq[i].abs() <= v * (1.0 + 1e-9) + 1e-15,
            "cycle {k}: |dq[{i}]| = {} above the velocity limit step {v}",
            r.dq[i].abs()
        );
    }
    for i in n..r.dq.len() {
        assert_eq!(r.dq[i], 0.0, "cycle {k}: dq beyond dof");
    }
    let p0 = oracle.pose(scene, q).translation.vector;
    let p1 = oracle.pose(scene, &(q + r.dq)).translation.vector;
    let moved = p1 - p0;
    match r.limiter {
        Limiter::Hold(_) => assert_eq!(r.dq, JointVector::zeros(), "cycle {k}: hold moved"),
        Limiter::TipDirectionRelaxed { slack_m } => {
            assert!(slack_m > 0.0 && slack_m == r.slack_m, "cycle {k}: {r:?}");
            assert!(
                !matches!(r.binding, Limiter::None),
                "cycle {k}: relaxed by no constraint"
            );
        }
        Limiter::Singular => panic!("cycle {k}: a singular configuration"),
        Limiter::Boundary {
            mesh,
            capsule,
            clearance_m,
        } => {
            let found = r.pairs().iter().zip(r.pair_active.iter()).any(|(p, &a)| {
                a && p.mesh == mesh && p.capsule == capsule && p.clearance_m == clearance_m
            });
            assert!(found, "cycle {k}: limiting pair not among the active ones");
        }
        Limiter::Joint { joint } => {
            let j = joint as usize;
            assert!(j < n, "cycle {k}: joint {j}");
            let v = scene.robot.velocity_limits()[j] * dt;
            let qn = q[j] + r.dq[j];
            let at_bound = r.dq[j].abs() >= v * (1.0 - 1e-6)
                || (qn - scene.robot.lower_limits()[j]).abs() < 1e-9
                || (qn - scene.robot.upper_limits()[j]).abs() < 1e-9;
            assert!(
                at_bound,
                "cycle {k}: joint {j} reported limiting but not at a bound"
            );
        }
        Limiter::None => {}
    }
    // A step that did not move the tip (true FK) as asked (eq. 5) must say why.
    let dp = r.dp_desired;
    if dp.norm() > 0.0 && !matches!(r.limiter, Limiter::Hold(_)) {
        let along = moved.dot(&dp.normalize());
        let asked = (1.0 - s.tip_direction_eps - TIP_DIRECTION_TOL) * dp.norm();
        if along < asked - 1e-12 {
            assert!(
                !matches!(r.limiter, Limiter::None),
                "cycle {k}: tip moved {along} of {} along the desired direction, limiter None",
                dp.norm()
            );
        }
    }
    moved
}

// ---------------------------------------------------------------------------------
// The closed loop.

/// What the operator sees at the start of a cycle.
struct Ctx<'a> {
    k: usize,
    pose: Pose,
    clearance: Clearance,
    /// The last report (its path projection is the tip's before this cycle's step).
    last: &'a StepReport,
}

impl Ctx<'_> {
    /// A force given in the robot frame, as the handle's sensor measures it (tool frame).
    fn hands_on(&self, f_robot: Vector3<f64>) -> OperatorInput {
        OperatorInput::HandsOn {
            force_tool_n: self.pose.rotation.inverse() * f_robot,
        }
    }
    /// The path tangent at the tip's closest point (robot frame), or `fallback`.
    fn tangent(&self, fallback: Vector3<f64>) -> Vector3<f64> {
        self.last.path.map(|p| p.tangent).unwrap_or(fallback)
    }
}

#[derive(Debug, Default)]
struct Stats {
    cycles: usize,
    min_slack_m: f64,
    min_clearance_m: [f64; 8],
    max_tip_error_m: f64,
    max_progress: f64,
    end_at: Option<usize>,
    limiters: BTreeMap<String, usize>,
    /// Largest |controller's min slack after - oracle's| where both are defined, m.
    max_pair_vs_oracle_m: f64,
    q: JointVector,
    q_trace: Vec<JointVector>,
    slack_trace: Vec<f64>,
    last_limiter: Option<Limiter>,
    /// Steps commanded shortened (`step_scale < 1`).
    shortened: usize,
}

impl Stats {
    fn count(&self, prefix: &str) -> usize {
        self.limiters
            .iter()
            .filter(|(k, _)| k.starts_with(prefix))
            .map(|(_, v)| v)
            .sum()
    }
}

fn limiter_key(l: &Limiter) -> String {
    match l {
        Limiter::None => "none".into(),
        Limiter::Boundary { mesh, .. } => format!("boundary {mesh}"),
        Limiter::Joint { joint } => format!("joint {joint}"),
        Limiter::TipDirectionRelaxed { .. } => "relaxed".into(),
        Limiter::Singular => "singular".into(),
        Limiter::Hold(h) => format!("hold {h:?}"),
    }
}

/// Runs `cycles` closed-loop cycles from `q0` and checks the invariants every cycle.
/// `input` chooses the operator's input; the loop stops early at the path's end when
/// `stop_at_end`.
fn run(
    scene: &Scene,
    ctl: &mut Controller,
    q0: JointVector,
    cycles: usize,
    stop_at_end: bool,
    slack_floor_m: f64,
    mut input: impl FnMut(&Ctx) -> OperatorInput,
) -> Stats {
    let mut oracle = Oracle::new(scene);
    let mut q = q0;
    let search = scene.pairs.search_distance_m;
    let mut st = Stats {
        min_slack_m: f64::INFINITY,
        min_clearance_m: [f64::INFINITY; 8],
        ..Default::default()
    };
    let mut clearance = oracle.clearance(scene, &q);
    let mut last = ctl.report().clone();
    for k in 0..cycles {
        let pose = oracle.pose(scene, &q);
        let ctx = Ctx {
            k,
            pose,
            clearance,
            last: &last,
        };
        let inp = input(&ctx);
        let r = ctl.step(scene, &q, &inp).clone();
        check_report(scene, &mut oracle, &q, &r, k);
        q += r.dq;
        assert!(
            scene.robot.is_within_limits(&q, 1e-12),
            "cycle {k}: joint limits exceeded: {:?}",
            q.fixed_rows::<7>(0)
        );
        clearance = oracle.clearance(scene, &q);
        assert!(
            clearance.min_slack_m >= slack_floor_m,
            "cycle {k}: true slack {:.6e} m below the margin ({:?})",
            clearance.min_slack_m,
            r.limiter
        );
        for (mi, c) in clearance.min_clearance_m.iter().enumerate() {
            assert!(*c >= 0.0, "cycle {k}: tool touches mesh {mi}");
        }
        if r.min_slack_after_m.is_finite()
            && clearance.min_slack_m < search - 1e-4
            && !matches!(r.limiter, Limiter::Hold(_))
        {
            let d = (r.min_slack_after_m - clearance.min_slack_m).abs();
            st.max_pair_vs_oracle_m = st.max_pair_vs_oracle_m.max(d);
        }
        st.min_slack_m = st.min_slack_m.min(clearance.min_slack_m);
        for (a, b) in st.min_clearance_m.iter_mut().zip(clearance.min_clearance_m) {
            *a = a.min(b);
        }
        let tip: Point3<f64> = oracle.pose(scene, &q).translation.vector.into();
        let (err, progress) = oracle.path_distance(&tip);
        if k > 0 {
            st.max_tip_error_m = st.max_tip_error_m.max(err);
        }
        st.max_progress = st.max_progress.max(progress);
        *st.limiters.entry(limiter_key(&r.limiter)).or_default() += 1;
        st.shortened += usize::from(r.step_scale < 1.0);
        st.cycles = k + 1;
        st.q_trace.push(q);
        st.slack_trace.push(clearance.min_slack_m);
        st.last_limiter = Some(r.limiter);
        if r.path.is_some_and(|p| p.at_end) && st.end_at.is_none() {
            st.end_at = Some(k);
            if stop_at_end {
                break;
            }
        }
        last = r;
    }
    st.q = q;
    st
}

fn print_stats(name: &str, st: &Stats) {
    println!(
        "{name}: {} cycles, min slack {:.4} mm, min clearance {:.4} mm, max tip error {:.4} mm, \
         max progress {:.4}, end at {:?}, pair search vs oracle {:.2e} m, limiters {:?}",
        st.cycles,
        st.min_slack_m * 1e3,
        st.min_clearance_m[0] * 1e3,
        st.max_tip_error_m * 1e3,
        st.max_progress,
        st.end_at,
        st.max_pair_vs_oracle_m,
        st.limiters
    );
}

/// A random unit vector.
fn random_unit(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v / n;
        }
    }
}

/// A unit vector perpendicular to `t`.
fn perpendicular(t: &Vector3<f64>, hint: &Vector3<f64>) -> Vector3<f64> {
    let p = hint - t * t.dot(hint);
    p.try_normalize(1e-9)
        .unwrap_or_else(|| t.cross(&Vector3::x()).normalize())
}

// ---------------------------------------------------------------------------------
// 1. Closed-loop invariants.

/// (a) Random forces up to 10 N in the tool frame, a new one every 50 cycles, with
/// eq. (4)'s admittance ratio `k_r` (the paper's 0, and 1 to let the forces drive the
/// tool into the walls).
fn random_forces(scene: &mut Scene, seed: u64, k_r: f64) -> Stats {
    scene.controller.k_r = k_r;
    let mut ctl = controller(scene);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut f = Vector3::zeros();
    let st = run(
        scene,
        &mut ctl,
        scene.home_q,
        10_000,
        false,
        -MARGIN_TOL_M,
        |c| {
            if c.k % 50 == 0 {
                f = random_unit(&mut rng) * rng.random_range(0.0..10.0);
            }
            OperatorInput::HandsOn { force_tool_n: f }
        },
    );
    print_stats(&format!("random k_r={k_r}, {}", scene.name), &st);
    assert_eq!(st.cycles, 10_000);
    assert_eq!(st.count("hold"), 0, "{:?}", st.limiters);
    st
}

#[test]
fn random_forces_keep_every_margin_and_limit_bundled() {
    let mut scene = bundled();
    random_forces(&mut scene, 1, 0.0);
    let st = random_forces(&mut scene, 3, 1.0);
    // With the whole force passed, the walls were reached and held the tool.
    assert!(
        st.count("boundary") + st.count("relaxed") > 0,
        "{:?}",
        st.limiters
    );
}

#[test]
fn random_forces_keep_every_margin_and_limit_trident() {
    let Some(mut scene) = load(TRIDENT) else {
        return;
    };
    random_forces(&mut scene, 2, 0.0);
    random_forces(&mut scene, 4, 1.0);
}

/// (b) The adversarial operators, pushing with 10 N: `wall` straight into the nearest
/// wall (minus the oracle's normal), `lateral` far to one side of the path for the
/// whole run (which also drives the joints toward their limits), `backward` back past
/// the start of the path, `across` sideways across the path (switching side every 2 s).
/// `k_r` is eq. (4)'s admittance ratio: the paper's 0 lets the tip move only along the
/// preferred direction; 1 lets the whole force through, so the tool really is driven
/// into the walls and the constraints alone must stop it.
fn adversarial(scene: &mut Scene, kind: &str, k_r: f64, cycles: usize) -> Stats {
    scene.controller.k_r = k_r;
    let mut ctl = controller(scene);
    let t0 = scene.path.derivative(0.0, 1).normalize();
    let side = perpendicular(&t0, &Vector3::z());
    let f = 10.0;
    let st = run(
        scene,
        &mut ctl,
        scene.home_q,
        cycles,
        false,
        -MARGIN_TOL_M,
        |c| {
            let fr = match kind {
                "wall" => -c.clearance.normal_robot * f,
                "lateral" => side * f,
                "backward" => -c.tangent(t0) * f,
                "across" => {
                    let s = perpendicular(&c.tangent(t0), &side);
                    if (c.k / 2000) % 2 == 0 { s * f } else { -s * f }
                }
                other => panic!("unknown operator {other}"),
            };
            c.hands_on(fr)
        },
    );
    print_stats(&format!("{kind} k_r={k_r}, {}", scene.name), &st);
    st
}

#[test]
fn pushing_into_the_nearest_wall_keeps_the_margin_bundled() {
    let mut scene = bundled();
    for k_r in [0.0, 1.0] {
        let st = adversarial(&mut scene, "wall", k_r, 10_000);
        if k_r == 1.0 {
            // The tool reached the wall and was held at its margin by the constraints.
            assert!(
                st.count("boundary") + st.count("relaxed") > 1000,
                "{:?}",
                st.limiters
            );
            assert!(st.min_slack_m < 1e-4, "never came near the wall");
        }
    }
}

#[test]
fn pushing_laterally_for_long_keeps_margins_and_joint_limits_bundled() {
    let mut scene = bundled();
    for k_r in [0.0, 1.0] {
        adversarial(&mut scene, "lateral", k_r, 10_000);
    }
}

#[test]
fn pushing_against_squeezed_joint_limits_stops_at_them() {
    // Joint limits a few mm (0.05 rad) around home: the lateral push reaches them
    // before any wall; the controller must stop there, report the joint, and never
    // exceed them.
    let mut scene = bundled();
    let home = scene.home_q;
    let prismatic: Vec<bool> = (scene.robot.joints().iter())
        .map(|j| j.kind == JointKind::Prismatic)
        .collect();
    with_limits(&mut scene, |i, lo, hi| {
        let w = if prismatic[i] { 0.002 } else { 0.05 };
        ((home[i] - w).max(lo), (home[i] + w).min(hi))
    });
    let st = adversarial(&mut scene, "lateral", 1.0, 10_000);
    // While the push lasts the joints at their limits make the tip direction
    // infeasible: relaxed (safety order 2), or reported as the joint.
    assert!(st.count("joint") > 0, "{:?}", st.limiters);
    assert!(
        st.count("joint") + st.count("relaxed") > 9000,
        "{:?}",
        st.limiters
    );
    let q = st.q;
    let at_limit = (0..scene.robot.dof()).any(|i| {
        (q[i] - scene.robot.lower_limits()[i]).abs() < 1e-9
            || (q[i] - scene.robot.upper_limits()[i]).abs() < 1e-9
    });
    assert!(at_limit, "no joint at its limit after a long push");
}

#[test]
fn pushing_backward_past_the_start_stays_at_the_start_bundled() {
    let mut scene = bundled();
    for k_r in [0.0, 1.0] {
        let st = adversarial(&mut scene, "backward", k_r, 10_000);
        if k_r == 0.0 {
            // Eq. (4) with the path-end rule: no motion back past the start.
            assert!(st.max_progress < 0.01, "{}", st.max_progress);
        }
    }
}

#[test]
fn pushing_across_the_path_keeps_the_margin_bundled() {
    let mut scene = bundled();
    for k_r in [0.0, 1.0] {
        adversarial(&mut scene, "across", k_r, 10_000);
    }
}

#[test]
fn adversarial_forces_keep_every_margin_trident() {
    let Some(mut scene) = load(TRIDENT) else {
        return;
    };
    for kind in ["wall", "lateral", "backward", "across"] {
        adversarial(&mut scene, kind, 1.0, 2_500);
    }
}

/// (c) Pushing forward along the path tangent with `force_n`, until the end.
fn forward(scene: &Scene, force_n: f64, backend: QpBackend, cycles: usize) -> Stats {
    let mut ctl = Controller::new(
        scene,
        ControllerOptions {
            backend,
            fallback: false,
        },
    )
    .expect("controller");
    let t0 = scene.path.derivative(0.0, 1).normalize();
    let st = run(
        scene,
        &mut ctl,
        scene.home_q,
        cycles,
        true,
        -MARGIN_TOL_M,
        |c| c.hands_on(c.tangent(t0) * force_n),
    );
    print_stats(
        &format!("forward {force_n} N {backend:?}, {}", scene.name),
        &st,
    );
    st
}

#[test]
fn pushing_forward_reaches_the_end_bundled() {
    let scene = bundled();
    let st = forward(&scene, 4.0, QpBackend::Dense, 30_000);
    assert!(
        st.end_at.is_some(),
        "never reached the end: {:?}",
        st.limiters
    );
    assert!(st.max_progress > 0.999, "progress {}", st.max_progress);
    assert!(
        st.max_tip_error_m < BUNDLED_TIP_ERROR_M,
        "{}",
        st.max_tip_error_m
    );
}

#[test]
fn pushing_forward_goes_the_whole_path_without_touching_bone_trident() {
    let Some(scene) = load(TRIDENT) else { return };
    let st = forward(&scene, 4.0, QpBackend::Dense, 30_000);
    assert!(
        st.end_at.is_some(),
        "never reached the end: {:?}",
        st.limiters
    );
    assert!(st.max_progress > 0.999, "progress {}", st.max_progress);
    assert!(
        st.max_tip_error_m < TRIDENT_TIP_ERROR_M,
        "{}",
        st.max_tip_error_m
    );
    // Bone is mesh 0; its margin (and every other) is checked every cycle by `run`.
    assert!(st.min_clearance_m[0] > scene.anatomy[0].margin_m() - MARGIN_TOL_M);
}

// ---------------------------------------------------------------------------------
// 2. Safety order.

#[test]
fn a_tip_direction_into_a_wall_is_relaxed_and_the_margin_holds() {
    // k_r = 1 passes the whole force: pushing straight into the nearest wall asks the
    // tip to move into the margin, which the boundary rows forbid (eq. 5 vs eq. 7).
    let mut scene = bundled();
    let st = adversarial(&mut scene, "wall", 1.0, 3_000);
    let last = st.last_limiter.expect("steps ran");
    assert!(
        matches!(
            last,
            Limiter::TipDirectionRelaxed { .. } | Limiter::Boundary { .. }
        ),
        "pressed against the wall, the last step was limited by {last:?}"
    );
    assert!(st.count("relaxed") > 0, "{:?}", st.limiters);
    // Pressed against it: within 0.1 mm of the margin, never inside.
    let end = *st.slack_trace.last().expect("trace");
    assert!((-MARGIN_TOL_M..1e-4).contains(&end), "final slack {end}");
}

/// The bundled scene with its margin enlarged so that `home_q` is `depth_m` inside it.
fn penetrating_scene(depth_m: f64) -> Scene {
    let scene = bundled();
    let c = Oracle::new(&scene).clearance(&scene, &scene.home_q);
    let clearance = c.min_clearance_m[0];
    let s = bundled_with_margin(clearance + depth_m);
    let c2 = Oracle::new(&s).clearance(&s, &s.home_q);
    assert!((c2.min_slack_m + depth_m).abs() < 1e-9, "{c2:?}");
    s
}

#[test]
fn a_tool_inside_the_margin_only_moves_out() {
    let depth = 3e-4;
    let mut scene = penetrating_scene(depth);
    for (kind, k_r) in [
        ("wall", 1.0),
        ("wall", 0.0),
        ("across", 1.0),
        ("backward", 0.0),
    ] {
        scene.controller.k_r = k_r;
        let mut ctl = controller(&scene);
        let t0 = scene.path.derivative(0.0, 1).normalize();
        let side = perpendicular(&t0, &Vector3::z());
        let st = run(
            &scene,
            &mut ctl,
            scene.home_q,
            2_000,
            false,
            -depth - 1e-9,
            |c| {
                let f = match kind {
                    "wall" => -c.clearance.normal_robot * 10.0,
                    "across" => side * 10.0,
                    _ => -c.tangent(t0) * 10.0,
                };
                c.hands_on(f)
            },
        );
        print_stats(&format!("inside the margin, {kind} k_r={k_r}"), &st);
        // Never further in: the smallest true slack never decreases while inside.
        let mut prev = -depth;
        let mut worst_drop: f64 = 0.0;
        for &s in &st.slack_trace {
            if prev < 0.0 {
                worst_drop = worst_drop.max(prev - s);
            }
            prev = s;
        }
        println!("  largest decrease while inside: {worst_drop:.3e} m");
        assert!(worst_drop <= 1e-9, "moved further in by {worst_drop} m");
        // And out at the recovery speed while the operator pushes: 0.3 mm at 1 mm/s.
        let out = st.slack_trace.iter().position(|&s| s >= -MARGIN_TOL_M);
        println!("  out of the margin after {out:?} cycles");
        // The rows demand at least `recovery_speed * dt` out per step.
        let bound = (depth * scene.controller.rate_hz / scene.controller.recovery_speed).ceil();
        assert!(
            out.is_some_and(|k| k as f64 <= bound + 10.0),
            "out after {out:?}"
        );
    }
}

#[test]
fn inside_the_margin_with_every_joint_frozen_the_robot_stays_without_faulting() {
    // Inside the margin (the boundary rows demand motion out) with every joint frozen
    // within 1 nm of its value: no dq meets the recovery demand, even with the slack
    // free. The first version held `Infeasible` and faulted; now the last attempt
    // gives the demand up (never further in), so the robot stays and nothing faults.
    let mut scene = penetrating_scene(3e-4);
    let home = scene.home_q;
    with_limits(&mut scene, |i, _, _| (home[i] - 1e-9, home[i] + 1e-9));
    let mut ctl = controller(&scene);
    let mut oracle = Oracle::new(&scene);
    let before = oracle.clearance(&scene, &home).min_slack_m;
    let limit = scene.controller.fault_limit as usize;
    let push = OperatorInput::HandsOn {
        force_tool_n: Vector3::new(0.0, 0.0, -2.0),
    };
    let mut q = home;
    for k in 0..3 * limit {
        let r = ctl.step(&scene, &q, &push).clone();
        assert!(
            !matches!(r.limiter, Limiter::Hold(_)),
            "step {k}: {:?}",
            r.limiter
        );
        assert_eq!(r.attempt, Attempt::RecoveryRelaxed, "step {k}");
        assert_eq!(r.state, OperatingState::Enabled, "step {k}");
        q += r.dq;
        assert!(scene.robot.is_within_limits(&q, 1e-15), "step {k}");
        let after = oracle.clearance(&scene, &q).min_slack_m;
        assert!(
            after >= before - 1e-12,
            "step {k}: further in, {after} < {before}"
        );
    }
}

/// The testers' state: a joint 1e-9 beyond its limit and the tool axis inside the
/// margin, here made a real conflict: moving the joint back (the first version's rows
/// forced it) pushes the tool further in, and every other joint is frozen, or all but
/// one that can move the tool out. The first version held `Infeasible` forever. Now the
/// joint moves back or stays, never further out; the tool moves out or stays, never
/// further in; nothing holds or faults; and with a free joint both recover.
#[test]
fn from_outside_a_joint_limit_while_inside_the_margin_the_robot_can_move() {
    let depth = 3e-4;
    let base = penetrating_scene(depth);
    let home = base.home_q;
    let t0 = base.path.derivative(0.0, 1).normalize();
    // The most violated boundary row's coefficients at home.
    let (coef, push) = {
        let mut ctl = controller(&base);
        let mut kin = KinematicsWorkspace::new(&base.robot);
        base.robot.forward_kinematics(&mut kin, &home).expect("fk");
        let push = OperatorInput::HandsOn {
            force_tool_n: kin.tool_pose().rotation.inverse() * t0 * 2.0,
        };
        ctl.step(&base, &home, &push);
        let mut p = ctl.last_problem().clone();
        let kinds = ctl.last_problem_as(Attempt::Strict, &mut p).to_vec();
        let k = (0..p.m)
            .filter(|&k| matches!(kinds[k], vf_core::controller::RowKind::Boundary(_)))
            .max_by(|&a, &b| p.b[a].total_cmp(&p.b[b]))
            .expect("a boundary row");
        assert!(p.b[k] > 0.0, "inside the margin");
        (p.a[k], push)
    };
    let joint = 1;
    // The out-of-limit side is the one from which moving back pushes the tool in.
    let moves_out_up = coef[joint] > 0.0;
    let helper = (0..7)
        .filter(|&j| j != joint)
        .max_by(|&a, &b| coef[a].abs().total_cmp(&coef[b].abs()))
        .unwrap();
    for free_helper in [false, true] {
        let mut scene = penetrating_scene(depth);
        with_limits(&mut scene, |i, lo, hi| {
            if i == joint {
                if moves_out_up {
                    (lo, home[i] - 1e-9)
                } else {
                    (home[i] + 1e-9, hi)
                }
            } else if free_helper && i == helper {
                (lo, hi)
            } else {
                (home[i] - 1e-9, home[i] + 1e-9)
            }
        });
        let outside = |q: &JointVector| {
            (scene.robot.lower_limits()[joint] - q[joint])
                .max(q[joint] - scene.robot.upper_limits()[joint])
        };
        let mut ctl = controller(&scene);
        let mut oracle = Oracle::new(&scene);
        let mut q = home;
        let mut slack = oracle.clearance(&scene, &q).min_slack_m;
        let mut attempts = BTreeMap::new();
        let mut recovered = None;
        for k in 0..2000 {
            let r = ctl.step(&scene, &q, &push).clone();
            check_report(&scene, &mut oracle, &q, &r, k);
            assert!(
                !matches!(r.limiter, Limiter::Hold(_)),
                "step {k}: {:?}",
                r.limiter
            );
            assert_eq!(r.state, OperatingState::Enabled);
            *attempts.entry(format!("{:?}", r.attempt)).or_insert(0) += 1;
            let out_before = outside(&q);
            q += r.dq;
            if out_before > 0.0 {
                assert!(outside(&q) <= out_before + 1e-18, "step {k}: further out");
            }
            let s = oracle.clearance(&scene, &q).min_slack_m;
            if slack < 0.0 {
                assert!(s >= slack - 1e-12, "step {k}: further in ({s} < {slack})");
            }
            slack = s;
            if recovered.is_none() && outside(&q) <= 0.0 && s >= -MARGIN_TOL_M {
                recovered = Some(k);
            }
        }
        println!(
            "helper joint {helper} free: {free_helper}; recovered after {recovered:?} steps; attempts {attempts:?}"
        );
        if free_helper {
            // The free joint moves the tool out, and the joint back in.
            assert!(recovered.is_some(), "never recovered");
        } else {
            // The conflict: only the last attempt is feasible, and the robot stays.
            assert_eq!(attempts.get("RecoveryRelaxed"), Some(&2000), "{attempts:?}");
        }
    }
}

/// A joint value far outside its range holds with a reason that names the joint.
#[test]
fn a_joint_far_outside_its_range_holds_naming_the_joint() {
    let scene = bundled();
    let mut ctl = controller(&scene);
    let push = OperatorInput::HandsOn {
        force_tool_n: Vector3::new(0.0, 0.0, -2.0),
    };
    for (joint, value) in [(0usize, 1e300), (3, -1e300), (6, 40.0)] {
        let mut q = scene.home_q;
        q[joint] = value;
        let r = ctl.step(&scene, &q, &push);
        match r.limiter {
            Limiter::Hold(HoldReason::JointOutOfRange {
                joint: j,
                value: v,
                lower,
                upper,
            }) => {
                assert_eq!((j as usize, v), (joint, value));
                assert_eq!(lower, scene.robot.lower_limits()[joint]);
                assert_eq!(upper, scene.robot.upper_limits()[joint]);
            }
            other => panic!("joint {joint} = {value}: {other:?}"),
        }
    }
    // Slightly outside (less than the range) is recovered from, not refused.
    let mut q = scene.home_q;
    q[2] = scene.robot.upper_limits()[2] + 1e-6;
    let r = ctl.step(&scene, &q, &push);
    assert!(!matches!(r.limiter, Limiter::Hold(_)), "{:?}", r.limiter);
}

#[test]
fn repeated_bad_input_faults_and_motion_resumes_only_after_enable() {
    let scene = bundled();
    let mut ctl = controller(&scene);
    let q = scene.home_q;
    let limit = scene.controller.fault_limit as usize;
    let t0 = scene.path.derivative(0.0, 1).normalize();
    let mut kin = KinematicsWorkspace::new(&scene.robot);
    scene.robot.forward_kinematics(&mut kin, &q).expect("fk");
    let good = OperatorInput::HandsOn {
        force_tool_n: kin.tool_pose().rotation.inverse() * t0 * 2.0,
    };
    let bad = OperatorInput::HandsOn {
        force_tool_n: Vector3::new(f64::NAN, 0.0, 0.0),
    };
    // Faults must be consecutive: a good step in between clears the count.
    for _ in 0..3 {
        for _ in 0..limit - 1 {
            ctl.step(&scene, &q, &bad);
        }
        let r = ctl.step(&scene, &q, &good);
        assert!(!matches!(r.limiter, Limiter::Hold(_)), "{:?}", r.limiter);
        assert_eq!(r.state, OperatingState::Enabled);
    }
    for _ in 0..limit {
        ctl.step(&scene, &q, &bad);
    }
    assert_eq!(ctl.state(), OperatingState::Fault);
    for _ in 0..50 {
        let r = ctl.step(&scene, &q, &good);
        assert_eq!(r.limiter, Limiter::Hold(HoldReason::Fault));
        assert_eq!(r.dq, JointVector::zeros());
    }
    ctl.enable();
    let r = ctl.step(&scene, &q, &good);
    assert_eq!(r.state, OperatingState::Enabled);
    assert!(r.dq.norm() > 0.0, "{:?}", r.limiter);
}

// ---------------------------------------------------------------------------------
// 3. Bad input.

#[test]
fn bad_input_holds_with_the_right_reason() {
    let scene = bundled();
    let mut ctl = controller(&scene);
    let home = scene.home_q;
    let f = |x: f64, y: f64, z: f64| OperatorInput::HandsOn {
        force_tool_n: Vector3::new(x, y, z),
    };
    let ok = f(0.0, 0.0, -1.0);
    let check = |ctl: &mut Controller, q: &JointVector, inp: OperatorInput, want: HoldReason| {
        let r = ctl.step(&scene, q, &inp);
        assert_eq!(r.limiter, Limiter::Hold(want), "{inp:?}");
        assert_eq!(r.dq, JointVector::zeros());
        ctl.enable(); // keep the fault count from reaching FAULT
    };
    for (j, v) in [(3, f64::NAN), (0, f64::INFINITY), (6, f64::NEG_INFINITY)] {
        let mut q = home;
        q[j] = v;
        check(&mut ctl, &q, ok, HoldReason::NonFiniteJoint { joint: j });
    }
    check(
        &mut ctl,
        &home,
        f(f64::NAN, 0.0, 0.0),
        HoldReason::NonFiniteInput,
    );
    check(
        &mut ctl,
        &home,
        f(0.0, f64::INFINITY, 0.0),
        HoldReason::NonFiniteInput,
    );
    check(
        &mut ctl,
        &home,
        OperatorInput::Teleop {
            deflection_tool: Vector3::new(0.0, 0.0, f64::NAN),
        },
        HoldReason::NonFiniteInput,
    );
    let max = scene.controller.max_force;
    check(
        &mut ctl,
        &home,
        f(0.0, 0.0, max * 1.2),
        HoldReason::InputOutOfRange {
            magnitude: max * 1.2,
        },
    );
    check(
        &mut ctl,
        &home,
        OperatorInput::Teleop {
            deflection_tool: Vector3::new(2.0, 0.0, 0.0),
        },
        HoldReason::InputOutOfRange { magnitude: 2.0 },
    );
    check(&mut ctl, &home, OperatorInput::Hold, HoldReason::NoInput);
    check(&mut ctl, &home, f(0.0, 0.0, 0.0), HoldReason::NoInput);
    // Disabled: holds with `Disabled` until enabled.
    ctl.disable();
    for _ in 0..3 {
        let r = ctl.step(&scene, &home, &ok);
        assert_eq!(r.limiter, Limiter::Hold(HoldReason::Disabled));
        assert_eq!(r.state, OperatingState::Disabled);
        assert_eq!(r.dq, JointVector::zeros());
    }
    ctl.enable();
    let r = ctl.step(&scene, &home, &ok);
    assert!(!matches!(r.limiter, Limiter::Hold(_)), "{:?}", r.limiter);
}

#[test]
fn teleoperation_moves_like_hands_on() {
    // Eq. (4) with the joystick deflection for f and the teleoperation gain for k: a
    // deflection d moves exactly like a force d * teleop_gain / admittance_gain.
    let scene = bundled();
    let t0 = scene.path.derivative(0.0, 1).normalize();
    let deflection = 0.8;
    let force = deflection * scene.controller.teleop_gain / scene.controller.admittance_gain;
    let cycles = 500;
    let mut a = controller(&scene);
    let tele = run(
        &scene,
        &mut a,
        scene.home_q,
        cycles,
        false,
        -MARGIN_TOL_M,
        |c| OperatorInput::Teleop {
            deflection_tool: c.pose.rotation.inverse() * c.tangent(t0) * deflection,
        },
    );
    let mut b = controller(&scene);
    let hands = run(
        &scene,
        &mut b,
        scene.home_q,
        cycles,
        false,
        -MARGIN_TOL_M,
        |c| c.hands_on(c.tangent(t0) * force),
    );
    let diff = tele
        .q_trace
        .iter()
        .zip(&hands.q_trace)
        .map(|(x, y)| (x - y).amax())
        .fold(0.0, f64::max);
    println!("teleop vs hands-on: largest joint difference {diff:.3e}");
    assert!(diff < 1e-12);
    // Forward along the path at deflection * teleop_gain.
    let expected =
        deflection * scene.controller.teleop_gain * cycles as f64 / scene.controller.rate_hz;
    let moved = tele.max_progress * scene.path.length_m();
    println!(
        "teleop: moved {:.4} mm of {:.4} mm asked",
        moved * 1e3,
        expected * 1e3
    );
    assert!(moved > 0.9 * expected && moved < 1.1 * expected);
}

// ---------------------------------------------------------------------------------
// 4. Backends agree.

#[test]
fn dense_and_clarabel_agree_in_closed_loop() {
    let scene = bundled();
    let d = forward(&scene, 4.0, QpBackend::Dense, 2_000);
    let c = forward(&scene, 4.0, QpBackend::Clarabel, 2_000);
    assert_eq!(d.q_trace.len(), c.q_trace.len());
    let diff = d
        .q_trace
        .iter()
        .zip(&c.q_trace)
        .map(|(x, y)| (x - y).amax())
        .fold(0.0, f64::max);
    let mut kin = KinematicsWorkspace::new(&scene.robot);
    let mut tip = |q: &JointVector| {
        scene.robot.forward_kinematics(&mut kin, q).expect("fk");
        kin.tool_pose().translation.vector
    };
    let tip_diff = d
        .q_trace
        .iter()
        .zip(&c.q_trace)
        .map(|(x, y)| (tip(x) - tip(y)).norm())
        .fold(0.0, f64::max);
    println!(
        "dense vs clarabel over 2000 cycles: largest joint difference {diff:.3e}, \
         largest tip difference {tip_diff:.3e} m"
    );
    assert!(diff < BACKEND_JOINT_AGREEMENT);
    assert!(tip_diff < BACKEND_TIP_AGREEMENT_M);
}

/// Regression: pushed sideways (10 N, paper's `k_r = 0`) the shaft slides into a crease
/// of the cavity wall where the closest triangle of its sub-segment alternates between
/// two faces. Each step's constraint on one face let it sink toward the other, and the
/// true-geometry check allowed `linearisation_tolerance` below the previous slack on
/// every step, so the slack ratcheted down (-5.6 µm after 320 cycles, unbounded);
/// holding instead would fault the robot. Now the step is re-solved with the missed
/// pair added and the tool stays within the tolerance, without holding.
#[test]
fn sliding_into_a_crease_neither_sinks_into_the_margin_nor_faults() {
    let mut scene = bundled();
    let tol = scene.controller.linearisation_tolerance;
    let st = adversarial(&mut scene, "lateral", 0.0, 1_000);
    assert!(st.min_slack_m >= -tol - 1e-12, "slack {}", st.min_slack_m);
    assert_eq!(st.count("hold"), 0, "{:?}", st.limiters);
    assert!(
        st.count("relaxed") + st.count("boundary") > 0,
        "never reached the wall"
    );
}

#[test]
fn a_joint_outside_its_limits_only_moves_back() {
    // Stage z's limits moved 0.5 mm above its home value: at home it is outside them.
    // The rows of eq. (9) then demand motion back at the velocity limit; the joint
    // never moves further out and is inside after 0.5 mm / (v dt) steps.
    let mut scene = bundled();
    let home = scene.home_q;
    with_limits(&mut scene, |i, lo, hi| {
        if i == 2 {
            (home[2] + 0.5e-3, home[2] + 3e-3)
        } else {
            (lo, hi)
        }
    });
    let v_dt = scene.robot.velocity_limits()[2] / scene.controller.rate_hz;
    let mut ctl = controller(&scene);
    let mut oracle = Oracle::new(&scene);
    let mut q = home;
    let t0 = scene.path.derivative(0.0, 1).normalize();
    let mut inside_at = None;
    for k in 0..200 {
        let pose = oracle.pose(&scene, &q);
        let inp = OperatorInput::HandsOn {
            force_tool_n: pose.rotation.inverse() * t0 * 2.0,
        };
        let r = ctl.step(&scene, &q, &inp).clone();
        check_report(&scene, &mut oracle, &q, &r, k);
        assert!(
            !matches!(r.limiter, Limiter::Hold(_)),
            "step {k}: {:?}",
            r.limiter
        );
        let outside = scene.robot.lower_limits()[2] - q[2];
        if outside > 0.0 {
            assert!(
                (r.dq[2] - v_dt.min(outside)).abs() < 1e-12,
                "step {k}: dq = {} while {outside} m below the limit",
                r.dq[2]
            );
        }
        q += r.dq;
        let c = oracle.clearance(&scene, &q);
        assert!(
            c.min_slack_m >= -MARGIN_TOL_M,
            "step {k}: slack {}",
            c.min_slack_m
        );
        if inside_at.is_none() && scene.robot.is_within_limits(&q, 1e-12) {
            inside_at = Some(k);
        }
        if inside_at.is_some() {
            assert!(
                scene.robot.is_within_limits(&q, 1e-12),
                "step {k}: left the limits"
            );
        }
    }
    let steps = (0.5e-3 / v_dt).ceil() as usize;
    println!("outside the limits: inside after {inside_at:?} steps (expected {steps})");
    assert_eq!(inside_at, Some(steps - 1));
}

/// A state found by the adversarial soak (TRIDENT, `k_r = 1`, a 7.6 N push): the tip
/// capsule slides over a faceted bump of the bone, and each geometry retry finds the
/// next triangle (three in a row; the first version's two retries left the step 2.8 µm
/// inside the margin and held, and the operator pushing on, faulted). Now the step is
/// verified on the true geometry, after more retries or shortened, and never holds.
#[test]
fn a_faceted_bump_that_the_retries_cannot_settle_does_not_hold() {
    let Some(mut scene) = load(TRIDENT) else {
        return;
    };
    scene.controller.k_r = 1.0;
    let qv = [
        -0.023318136479462435,
        0.00038288990779224353,
        -0.009782912646000858,
        0.19914800312450107,
        -0.4376652831276429,
        -0.014864431096370737,
        -0.0645029948414804,
    ];
    let mut q = JointVector::zeros();
    for (i, v) in qv.iter().enumerate() {
        q[i] = *v;
    }
    let f = Vector3::new(-2.2960027705556296, -7.255176081361606, 7.38584644774979);
    let mut ctl = controller(&scene);
    let mut oracle = Oracle::new(&scene);
    for k in 0..200 {
        let r = ctl
            .step(&scene, &q, &OperatorInput::HandsOn { force_tool_n: f })
            .clone();
        if k == 0 {
            println!(
                "first step: retries {}, step scale {}, limiter {:?}",
                r.retries, r.step_scale, r.limiter
            );
            assert!(r.retries > 0, "the state needs the geometry retries");
        }
        assert!(
            !matches!(r.limiter, Limiter::Hold(_)),
            "step {k}: {:?}",
            r.limiter
        );
        check_report(&scene, &mut oracle, &q, &r, k);
        q += r.dq;
        let c = oracle.clearance(&scene, &q);
        assert!(
            c.min_slack_m >= -MARGIN_TOL_M,
            "step {k}: slack {}",
            c.min_slack_m
        );
    }
}

/// With a linearisation tolerance of 0.1 nm (no boundary epsilon, exact pairs) the true
/// geometry at the full step often misses it: the second-order error of a 20 µm step
/// along a curved wall (the tool rotates) is about 1 nm, which no retry can remove (the
/// rows are already there). Such steps are shortened (an eighth of the step has 1/64 of
/// the error), never held, and the true slack stays within the tolerance.
#[test]
fn steps_the_linearisation_cannot_verify_are_shortened_not_held() {
    let mut scene = bundled();
    scene.controller.k_r = 1.0;
    scene.controller.linearisation_tolerance = 1e-10;
    scene.controller.boundary_eps = 0.0;
    // Exact pairs: the check compares slacks, each certified to the pair search's
    // tolerance, which must stay below the linearisation tolerance.
    scene.pairs.tolerance_m = 0.0;
    scene.pairs.relative_tolerance = 0.0;
    let mut ctl = controller(&scene);
    // The oracle (whole axes) and the pair search (sub-segments) agree to about 1 pm.
    let st = run(
        &scene,
        &mut ctl,
        scene.home_q,
        3000,
        false,
        -1e-10 - 1e-11,
        |c| c.hands_on(-c.clearance.normal_robot * 10.0 + c.tangent(Vector3::x()) * 2.0),
    );
    print_stats("0.1 nm tolerance", &st);
    println!("  {} steps shortened", st.shortened);
    assert_eq!(st.count("hold"), 0, "{:?}", st.limiters);
    assert!(st.min_slack_m < 1e-6, "never reached the wall");
    assert!(st.shortened > 0, "no step needed shortening");
}

/// A scene of another shape holds with `SceneMismatch` (never a panic): another robot
/// (other joint count; the same joint count with more links), other pair settings,
/// other tool capsules, another number of meshes. A scene with moved meshes is not a
/// mismatch (`stale_cache`).
#[test]
fn a_scene_of_another_shape_holds_with_scene_mismatch() {
    let scene = bundled();
    let push = OperatorInput::HandsOn {
        force_tool_n: Vector3::new(0.0, 0.0, -2.0),
    };
    let mismatch = |other: &Scene, what: &str| {
        let mut ctl = controller(&scene);
        let r = ctl.step(other, &scene.home_q, &push);
        assert_eq!(
            r.limiter,
            Limiter::Hold(HoldReason::SceneMismatch),
            "{what}"
        );
        // And the right scene still works with the same controller.
        let r = ctl.step(&scene, &scene.home_q, &push);
        assert!(
            !matches!(r.limiter, Limiter::Hold(_)),
            "{what}: {:?}",
            r.limiter
        );
    };
    // More links, same joints: a fixed link hung on the tool.
    let urdf = crate::repo_root().join("assets/robots/steady_hand_rcm.urdf");
    let xml = std::fs::read_to_string(&urdf).expect("read the URDF");
    let extra = r#"<link name="extra_marker"/>
  <joint name="extra_fixed" type="fixed"><parent link="pointer_tip"/><child link="extra_marker"/></joint>
</robot>"#;
    let xml = xml.replace("</robot>", extra);
    let mut other = bundled();
    other.robot = RobotModel::from_urdf_str(&xml, "variant", "base", "pointer_tip")
        .expect("variant URDF loads");
    assert_eq!(other.robot.dof(), scene.robot.dof());
    mismatch(&other, "more links");
    let mut other = bundled();
    other.pairs.max_pairs += 1;
    mismatch(&other, "pair settings");
    let mut other = bundled();
    other.tool[0].radius_m *= 1.5;
    mismatch(&other, "tool capsules");
    let mut other = bundled();
    other.anatomy.push(other.anatomy[0].clone());
    mismatch(&other, "mesh count");
}
