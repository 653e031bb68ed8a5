//! The controller's QPs captured in closed loop, for the QP benchmark and the backend
//! cross-check.

use nalgebra::Vector3;
use vf_core::control_loop::{ControlLoop, Kinematic, LoopInput, LoopSettings};
use vf_core::controller::{
    Controller, ControllerOptions, HoldReason, Limiter, OperatorInput, QpBackend,
};
use vf_core::qp::QpProblem;
use vf_core::robot::KinematicsWorkspace;
use vf_core::scene::Scene;

/// Runs the controller (dense backend with fallback) on the ideal robot from `home_q`
/// with a hands-on force of 2 N along the path tangent, in the tool frame as a force
/// sensor measures it, until the path's end or `max_cycles`; returns a clone of the QP
/// of every cycle `k > 0` for which `keep(k)` holds and a QP was assembled.
pub fn capture_closed_loop_qps(
    scene: &Scene,
    max_cycles: usize,
    keep: impl Fn(usize) -> bool,
) -> Vec<QpProblem> {
    let opts = ControllerOptions {
        backend: QpBackend::Dense,
        fallback: true,
    };
    let ctl = Controller::new(scene, opts).unwrap_or_else(|e| panic!("controller: {e}"));
    let home = scene.home_q;
    let mut cycle = ControlLoop::new(ctl, LoopSettings::default(), &home)
        .unwrap_or_else(|e| panic!("control loop: {e}"));
    let mut robot = Kinematic::new(&scene.robot, &home, 1.0 / scene.controller.rate_hz);
    let mut kin = KinematicsWorkspace::new(&scene.robot);
    let mut out = Vec::new();
    for k in 0..max_cycles {
        let input = if k == 0 {
            OperatorInput::Hold
        } else {
            let tangent = cycle
                .controller()
                .report()
                .path
                .map(|p| p.tangent)
                .unwrap_or_else(Vector3::zeros);
            if scene.robot.forward_kinematics(&mut kin, robot.q()).is_err() {
                panic!("non-finite joints at cycle {k}");
            }
            OperatorInput::HandsOn {
                force_tool_n: kin.tool_pose().rotation.inverse() * (tangent * 2.0),
            }
        };
        let r = match cycle.cycle(scene, &mut robot, LoopInput::Operator(input)) {
            Ok((_, r)) => r,
            Err(e) => panic!("cycle {k}: {e}"),
        };
        let assembled = r.solver.is_some()
            || matches!(
                r.limiter,
                Limiter::Hold(HoldReason::Infeasible | HoldReason::Solver(_))
            );
        let at_end = r.path.is_some_and(|p| p.at_end);
        if k > 0 && keep(k) && assembled {
            out.push(cycle.controller().last_problem().clone());
        }
        if at_end {
            break;
        }
    }
    out
}
