//! [`ControlLoop`]: the one control loop that the simulator's experiment, the daemon,
//! the examples and the benchmarks all run, on any [`RobotBackend`].
//!
//! One cycle, in two phases so that a caller can decide the operator's input from this
//! cycle's measurement (the experiment's simulated operator looks at the tool first):
//!
//! ```text
//!  read(backend)                      step(scene, backend, input)
//!  ├─ backend.read() ─► MeasuredState ├─ re-sync q_cmd to q when a servo lags
//!  └─ fresh? (seq increased)          ├─ input ─► OperatorInput (the sensor's force)
//!                                     ├─ Controller::step(scene, q_cmd, input)
//!                                     ├─ FAULT: write nothing, report it
//!                                     └─ q_cmd += dq ─► backend.write_setpoint(q_cmd)
//! ```
//!
//! [`ControlLoop::cycle`] is both phases for callers whose input does not depend on
//! the measurement (the daemon takes the newest client command, the benchmarks push).
//! [`Kinematic`] is the ideal backend (the robot is where it was told to be:
//! `q += dq`), for the examples, the benchmarks and tests of the core.
//!
//! # Decisions
//!
//! * **Plan from the commanded configuration.** The controller plans from `q_cmd`, the
//!   last setpoint, and the new setpoint is `q_cmd + dq`: every configuration the
//!   servos are sent to was checked by the controller (linearised and true geometry).
//!   Planning from the encoders instead (`q_measured + dq`) turns a stiff position
//!   servo into a weak velocity source: the setpoint is always only `dq` ahead, the
//!   robot barely moves and a hand force backdrives it. When a joint lags its setpoint
//!   by more than [`LoopSettings::tracking_limit`] (blocked by a contact, say), the plan
//!   re-syncs to the encoders and the re-sync is counted.
//! * **FAULT writes nothing.** In the FAULT state the controller holds (`dq = 0`) and
//!   the loop does not write a setpoint: the servos keep the last one, which the
//!   controller checked. The caller decides whether to stop (the experiment ends the
//!   trial) or to wait for a client to re-enable (the daemon).
//! * **A stale measurement is reported, not judged.** [`Cycle::fresh`] says whether the
//!   measurement's `seq` increased; how long a robot may go without a fresh one is the
//!   caller's policy (the daemon's watchdog), not the loop's.
//! * **Hands-on from the robot's sensor.** [`LoopInput::ForceSensor`] takes the force
//!   from the measurement, as on the hardware; a backend without a sensor gives a zero
//!   force (the controller then holds with `NoInput`) and [`Cycle::sensor_missing`] is
//!   set, so the caller can say why.
//! * **No clock inside.** The loop neither sleeps nor reads the time: the caller paces
//!   it (the daemon's period timer, a lockstep simulator, a benchmark), so the loop is
//!   deterministic and replayable.

mod kinematic;

pub use kinematic::Kinematic;

use nalgebra::Vector3;

use crate::backend::{BackendFault, MeasuredState, RobotBackend};
use crate::controller::{Controller, OperatingState, OperatorInput, StepReport};
use crate::robot::JointVector;
use crate::scene::Scene;

/// Default [`LoopSettings::tracking_limit`]: 2 mm for prismatic, 2 mrad for revolute
/// joints.
pub const TRACKING_LIMIT: f64 = 2e-3;

/// Settings of a [`ControlLoop`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopSettings {
    /// Largest difference between a joint's setpoint and its measurement (m or rad)
    /// before the plan re-syncs to the measurement (see the module docs).
    pub tracking_limit: f64,
}

impl Default for LoopSettings {
    fn default() -> Self {
        Self {
            tracking_limit: TRACKING_LIMIT,
        }
    }
}

/// The operator's input of one cycle, as the loop takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LoopInput {
    /// An input that does not come from the robot: hold, a teleoperation deflection,
    /// or a hands-on force from an external sensor.
    Operator(OperatorInput),
    /// Hands-on cooperative control with the force measured by the robot's own
    /// handle sensor in this cycle's measurement.
    ForceSensor,
}

/// A set-up error of the loop.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LoopSetupError {
    /// `tracking_limit` must be finite and positive.
    #[error("loop setting tracking_limit = {0} must be finite and > 0 (m or rad)")]
    TrackingLimit(f64),
    /// The backend drives another number of joints than the controller's robot.
    #[error("the backend has {backend} joints, the controller's robot {controller}")]
    DofMismatch {
        /// The backend's joints.
        backend: usize,
        /// The controller's joints.
        controller: usize,
    },
}

/// A cycle that could not run (hot path: `Copy`).
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum LoopError {
    /// The backend failed to give a measurement.
    #[error("reading the robot: {0}")]
    Read(BackendFault),
    /// The backend refused the setpoint (it keeps its previous one).
    #[error("writing the setpoint: {0}")]
    Write(BackendFault),
    /// [`ControlLoop::step`] before any [`ControlLoop::read`].
    #[error("no measurement read yet")]
    NoMeasurement,
}

/// What a cycle did besides the controller's [`StepReport`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Cycle {
    /// The measurement the cycle used.
    pub measured: MeasuredState,
    /// Its `seq` increased since the previous read (the first read is fresh).
    pub fresh: bool,
    /// The plan was re-synced to the measurement this cycle.
    pub resynced: bool,
    /// Hands-on from the robot's sensor, but the measurement had no force.
    pub sensor_missing: bool,
    /// The setpoint was written (false in FAULT).
    pub written: bool,
    /// The setpoint of this cycle (the last one when nothing was written).
    pub setpoint: JointVector,
}

/// The control loop: a [`Controller`] and the commanded configuration it plans from.
pub struct ControlLoop {
    controller: Controller,
    settings: LoopSettings,
    dof: usize,
    q_cmd: JointVector,
    measured: Option<MeasuredState>,
    fresh: bool,
    resyncs: u64,
    cycles: u64,
}

impl ControlLoop {
    /// A loop around `controller`, planning from `q_start` (normally the robot's first
    /// measurement, or the scene's `home_q` where the robot starts there).
    pub fn new(
        controller: Controller,
        settings: LoopSettings,
        q_start: &JointVector,
    ) -> Result<Self, LoopSetupError> {
        if !(settings.tracking_limit.is_finite() && settings.tracking_limit > 0.0) {
            return Err(LoopSetupError::TrackingLimit(settings.tracking_limit));
        }
        let dof = controller.dof();
        Ok(Self {
            controller,
            settings,
            dof,
            q_cmd: *q_start,
            measured: None,
            fresh: false,
            resyncs: 0,
            cycles: 0,
        })
    }

    /// Checks that `backend` drives the controller's joints.
    pub fn check_backend(&self, backend: &dyn RobotBackend) -> Result<(), LoopSetupError> {
        if backend.dof() == self.dof {
            Ok(())
        } else {
            Err(LoopSetupError::DofMismatch {
                backend: backend.dof(),
                controller: self.dof,
            })
        }
    }

    /// The controller (its report, state, settings).
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The controller, to enable, disable or reset it.
    pub fn controller_mut(&mut self) -> &mut Controller {
        &mut self.controller
    }

    /// The configuration the controller plans from (the last setpoint; m or rad).
    pub fn q_cmd(&self) -> &JointVector {
        &self.q_cmd
    }

    /// Restarts the plan at `q` (after the robot was moved by other means, e.g. a
    /// simulator reset) and forgets the controller's warm starts.
    pub fn restart_at(&mut self, q: &JointVector) {
        self.q_cmd = *q;
        self.measured = None;
        self.controller.reset();
    }

    /// Gives the controller back.
    pub fn into_controller(self) -> Controller {
        self.controller
    }

    /// Re-syncs counted since the start.
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }

    /// Steps run since the start.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    /// The last measurement read.
    pub fn measured(&self) -> Option<&MeasuredState> {
        self.measured.as_ref()
    }

    /// Phase 1: reads the robot's newest measurement.
    pub fn read(&mut self, backend: &mut dyn RobotBackend) -> Result<MeasuredState, LoopError> {
        let m = backend.read().map_err(LoopError::Read)?;
        if let Some(index) = (0..self.dof).find(|&i| !m.q[i].is_finite()) {
            // The backend contract says a diverged measurement is a fault; a backend
            // that lets one through is treated as if it had said so.
            return Err(LoopError::Read(BackendFault::Diverged {
                index,
                value: m.q[index],
            }));
        }
        self.fresh = self.measured.is_none_or(|prev| m.seq > prev.seq);
        self.measured = Some(m);
        Ok(m)
    }

    /// Phase 2: re-syncs when a servo lags, steps the controller with `input` from
    /// the commanded configuration and writes the new setpoint (not in FAULT). On a
    /// write error the plan keeps its previous setpoint.
    pub fn step(
        &mut self,
        scene: &Scene,
        backend: &mut dyn RobotBackend,
        input: LoopInput,
    ) -> Result<(Cycle, &StepReport), LoopError> {
        let measured = self.measured.ok_or(LoopError::NoMeasurement)?;
        let resynced = self.resync(&measured.q);
        let (input, sensor_missing) = operator_input(input, &measured);
        self.cycles += 1;
        let report = self.controller.step(scene, &self.q_cmd, &input);
        let mut cycle = Cycle {
            measured,
            fresh: self.fresh,
            resynced,
            sensor_missing,
            written: false,
            setpoint: self.q_cmd,
        };
        if report.state != OperatingState::Fault {
            let mut next = self.q_cmd;
            for i in 0..self.dof {
                next[i] += report.dq[i];
            }
            backend.write_setpoint(&next).map_err(LoopError::Write)?;
            self.q_cmd = next;
            cycle.written = true;
            cycle.setpoint = next;
        }
        Ok((cycle, self.controller.report()))
    }

    /// Both phases: [`ControlLoop::read`] then [`ControlLoop::step`].
    pub fn cycle(
        &mut self,
        scene: &Scene,
        backend: &mut dyn RobotBackend,
        input: LoopInput,
    ) -> Result<(Cycle, &StepReport), LoopError> {
        self.read(backend)?;
        self.step(scene, backend, input)
    }

    /// Writes the commanded configuration again without a controller step (a cycle
    /// in which the robot is not under the controller, e.g. a freehand trial).
    pub fn hold(&mut self, backend: &mut dyn RobotBackend) -> Result<(), LoopError> {
        backend
            .write_setpoint(&self.q_cmd)
            .map_err(LoopError::Write)
    }

    /// Re-syncs the plan to `q` when a joint lags by more than the tracking limit.
    fn resync(&mut self, q: &JointVector) -> bool {
        let lag =
            (0..self.dof).any(|i| (self.q_cmd[i] - q[i]).abs() > self.settings.tracking_limit);
        if lag {
            self.q_cmd = *q;
            self.resyncs += 1;
        }
        lag
    }
}

/// The controller's input for `input` with this cycle's measurement, and whether the
/// robot's sensor was asked for but absent.
fn operator_input(input: LoopInput, measured: &MeasuredState) -> (OperatorInput, bool) {
    match input {
        LoopInput::Operator(i) => (i, false),
        LoopInput::ForceSensor => (
            OperatorInput::HandsOn {
                force_tool_n: measured.force_tool_n.unwrap_or_else(Vector3::zeros),
            },
            measured.force_tool_n.is_none(),
        ),
    }
}
