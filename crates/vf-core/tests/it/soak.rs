//! The adversarial closed-loop soak: random pushes of up to 20 N into the walls, with
//! `k_r` 0 (the paper's) and 1 (the whole force passed, so the constraints alone stop
//! the tool), on TRIDENT and the bundled phantom; `q += dq`. CI runs 50,000 cycles on
//! TRIDENT and 25,000 on the phantom (`soak_50k`); `soak_million` (ignored) runs
//! 1,000,000 on TRIDENT and 500,000 on the phantom and prints the figures quoted in
//! `docs/controller.md`.
//!
//! Every cycle is checked against oracles that do not use the controller's data:
//!
//! * **safety**: the exact clearance of every capsule's whole axis to every mesh minus
//!   the radius and the margin (`AnatomyMesh::closest_to_segment`) never below
//!   `-MARGIN_TOL_M`, and the joints within their limits;
//! * **no hold, no fault**: the operator pushes all the time, so every hold would be a
//!   failure to move; none may happen (of any reason, solver errors included), and the
//!   dense backend must never need its Clarabel fallback;
//! * **the QPs**: every attempt's QP of every cycle (rebuilt with
//!   `Controller::last_problem_as`) is solved again cold and warm-started, and the
//!   strict one also from the controller's exact warm start, and judged by
//!   `qp_verdicts::judge` (contract, KKT, the feasibility-margin LP);
//! * **the limiter**: a step reported "tip direction relaxed" must have a strict
//!   problem the oracle LP cannot meet with a margin, must name a constraint, and that
//!   constraint must matter: the strict problem without it has a larger margin.
//!   Every tenth step limited by a boundary or joint row is solved by an independent
//!   Clarabel solve, at whose point the named row must be tight.

use std::collections::BTreeMap;

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::controller::{
    Attempt, Controller, ControllerOptions, Limiter, OperatorInput, QpBackend, RowKind,
};
use vf_core::qp::{DenseQpSolver, QpProblem, QpSolution, QpSolver};
use vf_core::robot::KinematicsWorkspace;
use vf_core::scene::Scene;

use crate::qp_oracle::{self, VERDICT_BAND};
use crate::qp_verdicts::{self, Tally};

/// Tolerance of the clearance oracle, m (as in `controller`: the 2 µm linearisation
/// tolerance plus the second-order error of a 20 µm step, with margin).
const MARGIN_TOL_M: f64 = 5e-6;

/// Largest push, N.
const MAX_FORCE_N: f64 = 20.0;

#[derive(Debug, Default)]
struct SoakStats {
    cycles: usize,
    min_slack_m: f64,
    limiters: BTreeMap<String, usize>,
    attempts: BTreeMap<String, usize>,
    holds: usize,
    faults: usize,
    fallbacks: usize,
    shortened: usize,
    qp: Tally,
    replay_mismatches: usize,
    relaxed_checked: usize,
    relaxed_wrong: Vec<String>,
    binding_checked: usize,
    binding_wrong: Vec<String>,
}

impl SoakStats {
    fn print(&self, name: &str) {
        println!(
            "{name}: {} cycles; min true slack {:.4} mm; holds {}, faults {}, fallbacks {}, \
             shortened steps {}; limiters {:?}; attempts {:?}",
            self.cycles,
            self.min_slack_m * 1e3,
            self.holds,
            self.faults,
            self.fallbacks,
            self.shortened,
            self.limiters,
            self.attempts,
        );
        self.qp.print(&format!("{name} QPs"));
        println!(
            "{name}: strict problems replayed from the controller's warm start with another \
             verdict: {}; relaxed steps checked {} (wrong {}); binding rows checked {} (wrong {})",
            self.replay_mismatches,
            self.relaxed_checked,
            self.relaxed_wrong.len(),
            self.binding_checked,
            self.binding_wrong.len()
        );
        for w in self
            .relaxed_wrong
            .iter()
            .take(5)
            .chain(self.binding_wrong.iter().take(5))
        {
            println!("  WRONG: {w}");
        }
    }

    fn assert_clean(&self, name: &str) {
        assert!(
            self.min_slack_m >= -MARGIN_TOL_M,
            "{name}: slack {}",
            self.min_slack_m
        );
        assert_eq!(self.holds, 0, "{name}: {:?}", self.limiters);
        assert_eq!(self.faults, 0, "{name}");
        assert_eq!(self.fallbacks, 0, "{name}: the dense backend failed");
        assert_eq!(self.replay_mismatches, 0, "{name}");
        self.qp.assert_none_wrong(name);
        assert!(
            self.relaxed_wrong.is_empty(),
            "{name}: {:?}",
            self.relaxed_wrong[0]
        );
        assert!(
            self.binding_wrong.is_empty(),
            "{name}: {:?}",
            self.binding_wrong[0]
        );
    }
}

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

/// The true smallest slack of the tool at `q`: every capsule's whole axis against every
/// mesh, minus radius and margin.
fn true_slack(
    scene: &Scene,
    kin: &mut KinematicsWorkspace,
    q: &vf_core::robot::JointVector,
) -> f64 {
    scene.robot.forward_kinematics(kin, q).expect("finite q");
    let pose = *kin.tool_pose();
    let mut worst = f64::INFINITY;
    for cap in &scene.tool {
        let (a, b) = (pose * cap.a_tool, pose * cap.b_tool);
        for mesh in &scene.anatomy {
            if let Some(hit) = mesh.closest_to_segment(&a, &b, 0.01) {
                worst = worst.min(hit.distance_m - cap.radius_m - mesh.margin_m());
            }
        }
    }
    worst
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

/// The rows of `kinds` a limiter names (a joint names both its bounds).
fn named_rows(
    l: &Limiter,
    kinds: &[RowKind],
    report: &vf_core::controller::StepReport,
) -> Vec<usize> {
    (0..kinds.len())
        .filter(|&i| match (l, &kinds[i]) {
            (Limiter::Joint { joint }, RowKind::JointLower(j) | RowKind::JointUpper(j)) => {
                j == joint
            }
            (
                Limiter::Boundary {
                    mesh,
                    capsule,
                    clearance_m,
                },
                RowKind::Boundary(k),
            ) => {
                let p = &report.pairs[*k as usize];
                p.mesh == *mesh && p.capsule == *capsule && p.clearance_m == *clearance_m
            }
            _ => false,
        })
        .collect()
}

/// `p` restricted to the rows `keep`.
fn only_rows(p: &QpProblem, keep: &[usize]) -> QpProblem {
    let mut out = p.clone();
    out.clear_rows();
    for &i in keep {
        out.push_row(&p.a[i][..p.n], p.b[i]).expect("room");
    }
    out
}

/// Checks a step reported relaxed, by the oracle LP alone: the strict problem has no
/// margin; a constraint is named, the first of the reported forcing rows; those rows,
/// with the tip-direction row and the slack's bounds, have no margin either (in the box
/// the solver's ball contains); and the named one matters among them (without it they
/// have a larger margin, unless they are borderline).
fn check_relaxed(
    strict: &QpProblem,
    kinds: &[RowKind],
    r: &vf_core::controller::StepReport,
    st: &mut SoakStats,
    what: &str,
) {
    st.relaxed_checked += 1;
    let margin_of = |p: &QpProblem| qp_oracle::feasibility_margin(&qp_oracle::scaled(p), None);
    let Some(margin) = margin_of(strict) else {
        st.relaxed_wrong.push(format!("{what}: oracle LP failed"));
        return;
    };
    if margin >= VERDICT_BAND {
        st.relaxed_wrong.push(format!(
            "{what}: relaxed, but the strict problem has margin {margin:e}"
        ));
        return;
    }
    let index = |kind: &RowKind| kinds.iter().position(|k| k == kind);
    let named_by_binding = named_rows(&r.binding, kinds, r);
    if named_by_binding.is_empty() {
        st.relaxed_wrong
            .push(format!("{what}: relaxed by {:?}, not a row", r.binding));
        return;
    }
    let mut keep: Vec<usize> = (0..kinds.len())
        .filter(|&i| {
            matches!(
                kinds[i],
                RowKind::TipDirection | RowKind::SlackLower | RowKind::SlackUpper
            )
        })
        .collect();
    let forcing: Vec<usize> = r.forcing_rows().iter().filter_map(index).collect();
    let Some(&named) = forcing.first().filter(|f| named_by_binding.contains(f)) else {
        st.relaxed_wrong.push(format!(
            "{what}: binding {:?} is not the first forcing row {:?}",
            r.binding,
            r.forcing_rows()
        ));
        return;
    };
    keep.extend(&forcing);
    // The dense solver's certificate holds within its ball around the unconstrained
    // minimum (the distance bound, docs/qp.md), so the subsystem is judged in the box
    // the ball contains: no margin there.
    let boxed = |p: &QpProblem| {
        let s = qp_oracle::scaled(p);
        qp_oracle::feasibility_margin(&s, Some(vf_core::qp::dense::DISTANCE_LIMIT / p.n as f64))
    };
    let sub = only_rows(strict, &keep);
    let without: Vec<usize> = keep.iter().copied().filter(|&i| i != named).collect();
    match (boxed(&sub), boxed(&only_rows(strict, &without))) {
        (Some(m_sub), Some(m_without))
            if m_sub < VERDICT_BAND && (m_without > m_sub || m_sub.abs() < VERDICT_BAND) => {}
        other => st.relaxed_wrong.push(format!(
            "{what}: forcing rows {:?}: margins in the box (with, without {:?}) {other:?}, strict {margin:e}",
            r.forcing_rows(),
            kinds[named]
        )),
    }
}

/// A row the limiter names is tight at an independent Clarabel solve of the problem.
fn check_binding(
    p: &QpProblem,
    kinds: &[RowKind],
    r: &vf_core::controller::StepReport,
    st: &mut SoakStats,
    what: &str,
) {
    let rows = named_rows(&r.limiter, kinds, r);
    if rows.is_empty() {
        st.binding_wrong
            .push(format!("{what}: {:?} is not a row", r.limiter));
        return;
    }
    let mut c = vf_core::qp::ClarabelQpSolver::new(p.n, p.m).expect("clarabel");
    let mut sol = QpSolution::default();
    if c.solve(p, &mut sol).is_err() {
        return; // Clarabel's own limits (docs/qp-crosscheck.md); the verdict is judged elsewhere.
    }
    st.binding_checked += 1;
    // Tight relative to the row's terms and to the size of the step seen through the row
    // (a joint at its position limit has b = 0 and x_j = 1e-19 while the step is 1e-5).
    let x_norm = (0..p.n).map(|j| sol.x[j] * sol.x[j]).sum::<f64>().sqrt();
    let tight = rows.iter().any(|&k| {
        let ax: f64 = (0..p.n).map(|j| p.a[k][j] * sol.x[j]).sum();
        let a_norm = (0..p.n).map(|j| p.a[k][j] * p.a[k][j]).sum::<f64>().sqrt();
        let mag: f64 = (0..p.n).map(|j| (p.a[k][j] * sol.x[j]).abs()).sum::<f64>()
            + p.b[k].abs()
            + a_norm * x_norm;
        (ax - p.b[k]).abs() <= 1e-5 * mag
    });
    if !tight {
        let detail: Vec<String> = rows
            .iter()
            .map(|&k| {
                let ax: f64 = (0..p.n).map(|j| p.a[k][j] * sol.x[j]).sum();
                format!("{:?}: a·x {ax:e} b {:e}", kinds[k], p.b[k])
            })
            .collect();
        st.binding_wrong.push(format!(
            "{what}: {:?} not tight at Clarabel's point ({detail:?}; dense dq {:?})",
            r.limiter,
            &r.dq.as_slice()[..p.n - 1]
        ));
    }
}

/// Runs `cycles` adversarial cycles on `scene` with admittance ratio `k_r`.
fn soak(scene: &mut Scene, k_r: f64, seed: u64, cycles: usize, name: &str) -> SoakStats {
    scene.controller.k_r = k_r;
    let opts = ControllerOptions {
        backend: QpBackend::Dense,
        fallback: true,
    };
    let mut ctl = Controller::new(scene, opts).expect("controller");
    let mut kin = KinematicsWorkspace::new(&scene.robot);
    let mut kin_oracle = KinematicsWorkspace::new(&scene.robot);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut warm = DenseQpSolver::new(vf_core::qp::MAX_QP_VARS, vf_core::qp::MAX_QP_ROWS);
    let mut replay = DenseQpSolver::new(vf_core::qp::MAX_QP_VARS, vf_core::qp::MAX_QP_ROWS);
    let mut sol = QpSolution::default();
    let mut attempt_qp = ctl.last_problem().clone();
    let mut q = scene.home_q;
    let mut f_robot = Vector3::zeros();
    let mut until = 0;
    let mut st = SoakStats {
        min_slack_m: f64::INFINITY,
        ..Default::default()
    };
    for k in 0..cycles {
        if k >= until {
            until = k + rng.random_range(20..300);
            let mag = rng.random_range(0.5..MAX_FORCE_N);
            let r = ctl.report();
            let wall = (r.pairs().iter())
                .min_by(|a, b| a.slack_m.total_cmp(&b.slack_m))
                .map(|p| -p.normal_robot);
            let tangent = r.path.map(|p| p.tangent).unwrap_or_else(Vector3::zeros);
            let dir = match (rng.random_range(0..4), wall) {
                (0 | 1, Some(w)) => {
                    w + random_unit(&mut rng) * 0.5 + tangent * rng.random_range(-0.5..1.0)
                }
                (2, _) => tangent + random_unit(&mut rng) * 0.7,
                _ => random_unit(&mut rng),
            };
            f_robot = dir.try_normalize(1e-9).unwrap_or_else(Vector3::x) * mag;
        }
        scene
            .robot
            .forward_kinematics(&mut kin, &q)
            .expect("finite q");
        let f = kin.tool_pose().rotation.inverse() * f_robot;
        let warm_rows: Vec<u16> = ctl.dense_warm_start_rows().to_vec();
        let r = ctl
            .step(scene, &q, &OperatorInput::HandsOn { force_tool_n: f })
            .clone();
        let what = format!("{name} cycle {k}");
        *st.limiters.entry(limiter_key(&r.limiter)).or_default() += 1;
        if matches!(r.limiter, Limiter::Hold(_)) {
            st.holds += 1;
        } else {
            *st.attempts.entry(format!("{:?}", r.attempt)).or_default() += 1;
        }
        if r.state == vf_core::controller::OperatingState::Fault {
            st.faults += 1;
            ctl.enable();
        }
        if r.solver == Some(QpBackend::Clarabel) {
            st.fallbacks += 1;
        }
        if r.step_scale < 1.0 {
            st.shortened += 1;
        }
        if r.solver.is_some() {
            // Every attempt's QP of this step.
            let mut strict_kinds = Vec::new();
            for attempt in [
                Attempt::Strict,
                Attempt::SlackFree,
                Attempt::RecoveryRelaxed,
            ] {
                if attempt > r.attempt {
                    break;
                }
                let kinds = ctl.last_problem_as(attempt, &mut attempt_qp).to_vec();
                qp_verdicts::check_both(
                    &attempt_qp,
                    &mut warm,
                    &mut st.qp,
                    &format!("{what} {attempt:?}"),
                );
                if attempt == Attempt::Strict {
                    strict_kinds = kinds;
                    // Without retries this is the problem the controller solved first,
                    // from the same warm start: the same verdict.
                    if r.retries == 0 {
                        replay.set_warm_start_rows(&warm_rows);
                        let v = replay.solve(&attempt_qp, &mut sol);
                        if v.is_ok() != (r.attempt == Attempt::Strict) {
                            st.replay_mismatches += 1;
                            println!("{what}: replay {v:?}, controller attempt {:?}", r.attempt);
                        }
                    }
                }
            }
            if matches!(r.limiter, Limiter::TipDirectionRelaxed { .. }) {
                ctl.last_problem_as(Attempt::Strict, &mut attempt_qp);
                check_relaxed(&attempt_qp, &strict_kinds, &r, &mut st, &what);
            } else if k % 10 == 0
                && matches!(r.limiter, Limiter::Boundary { .. } | Limiter::Joint { .. })
            {
                let kinds = ctl.last_problem_as(r.attempt, &mut attempt_qp).to_vec();
                if r.step_scale == 1.0 {
                    check_binding(&attempt_qp, &kinds, &r, &mut st, &what);
                }
            }
        }
        q += r.dq;
        assert!(
            scene.robot.is_within_limits(&q, 1e-12),
            "{what}: joint limits exceeded"
        );
        let slack = true_slack(scene, &mut kin_oracle, &q);
        st.min_slack_m = st.min_slack_m.min(slack);
        assert!(
            slack >= -MARGIN_TOL_M,
            "{what}: true slack {slack:e} ({:?})",
            r.limiter
        );
        if r.path.is_some_and(|p| p.at_end) || k % 20_000 == 19_999 {
            q = scene.home_q;
            ctl.reset();
        }
        st.cycles = k + 1;
    }
    st
}

/// Runs the soak: `trident` cycles per `k_r` on TRIDENT (skipped with a printed reason
/// when its data is absent), `phantom` per `k_r` on the bundled phantom.
fn soak_all(trident: usize, phantom: usize) {
    let mut runs = Vec::new();
    if let Some(mut s) = crate::trident_scene() {
        runs.push((
            "TRIDENT k_r=1",
            soak(&mut s, 1.0, 1, trident, "TRIDENT k_r=1"),
        ));
        runs.push((
            "TRIDENT k_r=0",
            soak(&mut s, 0.0, 2, trident, "TRIDENT k_r=0"),
        ));
    }
    let mut b = Scene::load(crate::bundled_scene()).expect("bundled scene");
    runs.push((
        "phantom k_r=1",
        soak(&mut b, 1.0, 3, phantom, "phantom k_r=1"),
    ));
    runs.push((
        "phantom k_r=0",
        soak(&mut b, 0.0, 4, phantom, "phantom k_r=0"),
    ));
    for (name, st) in &runs {
        st.print(name);
    }
    for (name, st) in &runs {
        st.assert_clean(name);
    }
}

/// 50,000 cycles on TRIDENT (2 x 25,000) and 25,000 on the phantom (CI).
#[test]
fn soak_50k() {
    soak_all(25_000, 12_500);
}

/// 1,000,000 cycles on TRIDENT (2 x 500,000) and 500,000 on the phantom: the documented
/// run (`docs/controller.md`).
#[test]
#[ignore = "1.5 million cycles, about 8 minutes; the figures are in docs/controller.md"]
fn soak_million() {
    soak_all(500_000, 250_000);
}
