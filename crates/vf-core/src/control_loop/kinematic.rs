//! [`Kinematic`]: the ideal robot backend. The robot is exactly where it was told to
//! be (`q += dq`, no dynamics, no noise), for the examples, the benchmarks and tests
//! of the core.

use nalgebra::Vector3;

use crate::backend::{BackendFault, MeasuredState, RobotBackend};
use crate::robot::{JointVector, RobotModel};

/// An ideal robot: every setpoint is reached at once. Each written setpoint advances
/// its clock by one period and makes a new measurement; its handle sensor reads the
/// force given to [`Kinematic::set_force_tool_n`] (or none).
#[derive(Clone, Debug)]
pub struct Kinematic {
    dof: usize,
    lower: JointVector,
    upper: JointVector,
    period_s: f64,
    q: JointVector,
    seq: u64,
    time_s: f64,
    force_tool_n: Option<Vector3<f64>>,
    fault: Option<BackendFault>,
}

impl Kinematic {
    /// An ideal `robot` at `q`, advancing `period_s` per setpoint. A setpoint outside
    /// the joint limits by more than 1e-9 (m or rad) is refused, as a real backend
    /// would, unless it is no farther outside than the robot already is (the way back
    /// from a start outside the limits, which the controller takes in steps).
    pub fn new(robot: &RobotModel, q: &JointVector, period_s: f64) -> Self {
        Self {
            dof: robot.dof(),
            lower: *robot.lower_limits(),
            upper: *robot.upper_limits(),
            period_s,
            q: *q,
            seq: 0,
            time_s: 0.0,
            force_tool_n: None,
            fault: None,
        }
    }

    /// Sets the handle sensor's reading (tool frame, N); `None`: no sensor.
    pub fn set_force_tool_n(&mut self, force: Option<Vector3<f64>>) {
        self.force_tool_n = force;
    }

    /// Puts the robot at `q` (a teleport: a new session, a test's start) as a new
    /// measurement.
    pub fn teleport(&mut self, q: &JointVector) {
        self.q = *q;
        self.seq += 1;
    }

    /// The robot's joint values (m or rad).
    pub fn q(&self) -> &JointVector {
        &self.q
    }
}

/// Tolerance of the limit check of a setpoint (m or rad): the controller's steps end
/// on a limit up to rounding.
const LIMIT_SLACK: f64 = 1e-9;

impl RobotBackend for Kinematic {
    fn dof(&self) -> usize {
        self.dof
    }

    fn read(&mut self) -> Result<MeasuredState, BackendFault> {
        if let Some(f) = self.fault {
            return Err(f);
        }
        Ok(MeasuredState {
            time_s: self.time_s,
            seq: self.seq,
            q: self.q,
            force_tool_n: self.force_tool_n,
            torque_tool_nm: self.force_tool_n.map(|_| Vector3::zeros()),
        })
    }

    fn write_setpoint(&mut self, q: &JointVector) -> Result<(), BackendFault> {
        if let Some(f) = self.fault {
            return Err(f);
        }
        for i in 0..self.dof {
            let v = q[i];
            if !v.is_finite() {
                return Err(BackendFault::NonFiniteSetpoint { index: i });
            }
            let outside = |x: f64| (self.lower[i] - x).max(x - self.upper[i]);
            if outside(v) > LIMIT_SLACK && outside(v) > outside(self.q[i]) {
                return Err(BackendFault::SetpointOutOfLimits { index: i, value: v });
            }
        }
        self.q = *q;
        self.seq += 1;
        self.time_s += self.period_s;
        Ok(())
    }

    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn fault(&self) -> Option<BackendFault> {
        self.fault
    }
}
