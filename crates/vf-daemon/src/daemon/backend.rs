//! [`DaemonBackend`]: the robots `vfd` drives, behind vf-core's [`RobotBackend`], plus
//! the simulation-only hand.

use nalgebra::{UnitQuaternion, Vector3};
use vf_core::backend::{BackendFault, MeasuredState, RobotBackend};
use vf_core::control_loop::Kinematic;
use vf_core::robot::JointVector;
use vf_sim::backend::{SimBackend, SimInput, SimTruth};

/// The robot of a daemon run. A hardware driver becomes a third variant.
pub enum DaemonBackend {
    /// vf-sim's rapier robot on its own thread (real-time clock).
    Sim(SimBackend),
    /// The ideal robot.
    Kinematic(Kinematic),
    /// A recording's measurements, one per cycle (`vfd replay`).
    Replay(ReplayBackend),
}

/// The robot of a replay: it returns the measurement it was loaded with for the cycle
/// and accepts (or, as recorded, refuses) the setpoint.
#[derive(Clone, Copy, Debug)]
pub struct ReplayBackend {
    dof: usize,
    measurement: Option<MeasuredState>,
    refuse_write: bool,
    time_s: f64,
    last_setpoint: JointVector,
}

impl ReplayBackend {
    /// A replay robot of `dof` joints.
    pub fn new(dof: usize) -> Self {
        Self {
            dof,
            measurement: None,
            refuse_write: false,
            time_s: 0.0,
            last_setpoint: JointVector::zeros(),
        }
    }

    /// Loads the next cycle: its measurement (`None`: the read failed), whether the
    /// setpoint write failed, and the backend clock the cycle saw (s).
    pub fn load(&mut self, measurement: Option<MeasuredState>, refuse_write: bool, time_s: f64) {
        self.measurement = measurement;
        self.refuse_write = refuse_write;
        self.time_s = time_s;
    }

    /// The newest setpoint written (URDF units).
    pub fn last_setpoint(&self) -> &JointVector {
        &self.last_setpoint
    }
}

impl RobotBackend for ReplayBackend {
    fn dof(&self) -> usize {
        self.dof
    }

    fn read(&mut self) -> Result<MeasuredState, BackendFault> {
        self.measurement.ok_or(BackendFault::Stopped)
    }

    fn write_setpoint(&mut self, q: &JointVector) -> Result<(), BackendFault> {
        if self.refuse_write {
            return Err(BackendFault::Stopped);
        }
        self.last_setpoint = *q;
        Ok(())
    }

    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn fault(&self) -> Option<BackendFault> {
        None
    }
}

impl DaemonBackend {
    /// Applies the simulated operator's hand force (robot frame, N) to the handle:
    /// the simulator's hand input; for the ideal robot, its handle sensor reads the
    /// force in the tool frame (`r_robot_tool`: the tool's orientation).
    /// Allocation-free.
    pub fn set_hand_force(
        &mut self,
        force_robot_n: Vector3<f64>,
        r_robot_tool: &UnitQuaternion<f64>,
    ) {
        match self {
            Self::Sim(s) => s.set_input(SimInput {
                hand_force_robot_n: force_robot_n,
                freehand_pose: None,
            }),
            Self::Kinematic(k) => k.set_force_tool_n(Some(r_robot_tool.inverse() * force_robot_n)),
            Self::Replay(_) => {}
        }
    }

    /// The simulator's ground truth (contacts, true tool pose), if simulated.
    pub fn sim_truth(&self) -> Option<SimTruth> {
        match self {
            Self::Sim(s) => Some(s.truth()),
            Self::Kinematic(_) | Self::Replay(_) => None,
        }
    }

    /// Stops the simulator thread, if any.
    pub fn shutdown(self) {
        if let Self::Sim(s) = self {
            let _ = s.shutdown();
        }
    }
}

impl RobotBackend for DaemonBackend {
    fn dof(&self) -> usize {
        match self {
            Self::Sim(s) => s.dof(),
            Self::Kinematic(k) => k.dof(),
            Self::Replay(r) => r.dof(),
        }
    }

    fn read(&mut self) -> Result<MeasuredState, BackendFault> {
        match self {
            Self::Sim(s) => s.read(),
            Self::Kinematic(k) => k.read(),
            Self::Replay(r) => r.read(),
        }
    }

    fn write_setpoint(&mut self, q: &JointVector) -> Result<(), BackendFault> {
        match self {
            Self::Sim(s) => s.write_setpoint(q),
            Self::Kinematic(k) => k.write_setpoint(q),
            Self::Replay(r) => r.write_setpoint(q),
        }
    }

    fn time_s(&self) -> f64 {
        match self {
            Self::Sim(s) => s.time_s(),
            Self::Kinematic(k) => k.time_s(),
            Self::Replay(r) => r.time_s(),
        }
    }

    fn fault(&self) -> Option<BackendFault> {
        match self {
            Self::Sim(s) => s.fault(),
            Self::Kinematic(k) => k.fault(),
            Self::Replay(r) => r.fault(),
        }
    }
}
