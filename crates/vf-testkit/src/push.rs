//! The closed-loop push protocol of the benchmarks, the zero-allocation tests and the
//! cache tests: the operator pushes 2 N along the path tangent and, every other 500
//! cycles, also 3 N into the nearest wall (against the least-slack pair's normal), so
//! that boundary constraints are active. It runs on vf-core's [`ControlLoop`] with the
//! ideal [`Kinematic`] robot (`q += dq`); at the path's end the robot is put back at
//! the home configuration (a jump that every cache must survive, and that the loop
//! sees as a re-sync).

use nalgebra::Vector3;
use vf_core::control_loop::{ControlLoop, Kinematic, LoopInput, LoopSettings};
use vf_core::controller::{
    Controller, ControllerOptions, ControllerSetupError, OperatorInput, StepReport,
};
use vf_core::robot::{JointVector, KinematicsWorkspace};
use vf_core::scene::Scene;

/// The protocol's state: the loop, the ideal robot and a kinematics workspace for the
/// operator's view of the tool.
pub struct PushRun {
    cycle: ControlLoop,
    robot: Kinematic,
    kin: KinematicsWorkspace,
    home: JointVector,
    k: usize,
}

impl PushRun {
    /// A run on `scene` from its `home_q` with a new controller.
    pub fn new(scene: &Scene, options: ControllerOptions) -> Result<Self, ControllerSetupError> {
        Ok(Self::with_controller(
            scene,
            Controller::new(scene, options)?,
        ))
    }

    /// A run on `scene` from its `home_q` with `controller`.
    pub fn with_controller(scene: &Scene, controller: Controller) -> Self {
        let home = scene.home_q;
        let dt = 1.0 / scene.controller.rate_hz;
        let cycle = ControlLoop::new(controller, LoopSettings::default(), &home)
            .unwrap_or_else(|e| panic!("control loop: {e}"));
        Self {
            cycle,
            robot: Kinematic::new(&scene.robot, &home, dt),
            kin: KinematicsWorkspace::new(&scene.robot),
            home,
            k: 0,
        }
    }

    /// One cycle of the protocol; returns the controller's report. Panics when the
    /// ideal robot refuses the setpoint (a controller bug).
    pub fn step(&mut self, scene: &Scene) -> &StepReport {
        let k = self.k;
        self.k += 1;
        let input = push_input(
            scene,
            &mut self.kin,
            self.robot.q(),
            self.cycle.controller().report(),
            k,
        );
        let report = match self
            .cycle
            .cycle(scene, &mut self.robot, LoopInput::Operator(input))
        {
            Ok((_, r)) => r,
            Err(e) => panic!("cycle {k}: {e}"),
        };
        if report.path.is_some_and(|p| p.at_end) {
            self.robot.teleport(&self.home);
        }
        self.cycle.controller().report()
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        self.cycle.controller()
    }

    /// The controller, to change it between cycles.
    pub fn controller_mut(&mut self) -> &mut Controller {
        self.cycle.controller_mut()
    }

    /// The robot's joint values (m or rad).
    pub fn q(&self) -> &JointVector {
        self.robot.q()
    }

    /// The loop (its re-sync count, its commanded configuration).
    pub fn control_loop(&self) -> &ControlLoop {
        &self.cycle
    }

    /// Gives the controller back.
    pub fn into_controller(self) -> Controller {
        self.cycle.into_controller()
    }
}

/// The operator's input of cycle `k` at joint values `q`, from the previous report's
/// path tangent and least-slack pair (hands-on force, tool frame, N).
pub fn push_input(
    scene: &Scene,
    kin: &mut KinematicsWorkspace,
    q: &JointVector,
    last: &StepReport,
    k: usize,
) -> OperatorInput {
    // A finite q is kept by the controller (it never commands a non-finite dq), so FK
    // cannot fail here; if it did, the previous pose is used, which is harmless.
    let _ = scene.robot.forward_kinematics(kin, q);
    let rot = kin.tool_pose().rotation;
    let tangent = last.path.map(|p| p.tangent).unwrap_or_else(Vector3::zeros);
    let nearest = last
        .pairs()
        .iter()
        .min_by(|a, b| a.slack_m.total_cmp(&b.slack_m))
        .map(|p| p.normal_robot)
        .unwrap_or_else(Vector3::zeros);
    let push = if (k / 500) % 2 == 1 {
        -nearest * 3.0
    } else {
        Vector3::zeros()
    };
    OperatorInput::HandsOn {
        force_tool_n: rot.inverse() * (tangent * 2.0 + push),
    }
}
