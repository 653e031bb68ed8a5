//! [`CycleInput`]: what one control cycle consumed, as recorded.

use crate::wire::MAX_DOF;

/// [`CycleInput::version`].
///
/// Version 2 added [`CycleInput::cycle`] (the loop's own count), so that a replay can
/// tell a lost record from a skipped deadline (`seq` jumps on both), and
/// [`CycleInput::write_failed`].
pub const CYCLE_INPUT_VERSION: u32 = 2;

/// What kind of operator input a cycle used ([`CycleInput::input_code`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u32)]
pub enum InputCode {
    /// Hold (no input, or a daemon-side hold).
    Hold = 0,
    /// Hands-on from the robot's own force sensor (the measurement's force).
    ForceSensor = 1,
    /// Hands-on from an external sensor (`servo_cf`, tool frame, N).
    Force = 2,
    /// Teleoperation (`servo_cv`, tool frame, deflection).
    Velocity = 3,
}

impl InputCode {
    /// The code's input kind (`None`: not a code of this version).
    pub const fn from_u32(code: u32) -> Option<Self> {
        match code {
            0 => Some(Self::Hold),
            1 => Some(Self::ForceSensor),
            2 => Some(Self::Force),
            3 => Some(Self::Velocity),
            _ => None,
        }
    }
}

/// The inputs of one control cycle (`#[repr(C)]`, 272 bytes, no implicit padding):
/// the measurement the loop read, the operator input it stepped with, and the
/// clients' intent that was in force.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct CycleInput {
    /// [`CYCLE_INPUT_VERSION`].
    pub version: u32,
    /// 1 when the read succeeded (the fields below `measured_*` are meaningful).
    pub measured_valid: u32,
    /// The control cycle index (the state's `seq`).
    pub seq: u64,
    /// The measurement's backend time, s.
    pub measured_time_s: f64,
    /// The measurement's sequence number.
    pub measured_seq: u64,
    /// Measured joint positions, m or rad (first `dof`).
    pub measured_q: [f64; MAX_DOF],
    /// 1 when the measurement has a force/torque reading.
    pub has_force: u32,
    /// [`InputCode`] of the input stepped with.
    pub input_code: u32,
    /// Handle force (tool frame, N) or torque (N·m), when `has_force`.
    pub force_tool_n: [f64; 3],
    /// Torque (tool frame, N·m), when `has_force`.
    pub torque_tool_nm: [f64; 3],
    /// The input's vector: force (N) or deflection, tool frame; 0 for hold and sensor.
    pub input: [f64; 3],
    /// 1 when the clients' intent was "enabled".
    pub enabled: u32,
    /// The intent's mode ([`crate::wire::ModeCode`]).
    pub mode: u32,
    /// The intent's enable epoch.
    pub enable_epoch: u64,
    /// The intent's gains epoch.
    pub gains_epoch: u64,
    /// Admittance `k` (m/(N·s)), teleoperation speed (m/s), `k_r`.
    pub gains: [f64; 3],
    /// Cycles the control thread ran before this one (0 for the first): consecutive
    /// records differ by exactly 1, so a gap is a lost record.
    pub cycle: u64,
    /// 1 when the backend refused this cycle's setpoint (a write error).
    pub write_failed: u32,
    /// Zero (explicit padding).
    pub reserved: u32,
}

const _: () = assert!(size_of::<CycleInput>() == 272);

impl CycleInput {
    /// All zero but `version`.
    pub const fn zeroed() -> Self {
        Self {
            version: CYCLE_INPUT_VERSION,
            measured_valid: 0,
            seq: 0,
            measured_time_s: 0.0,
            measured_seq: 0,
            measured_q: [0.0; MAX_DOF],
            has_force: 0,
            input_code: 0,
            force_tool_n: [0.0; 3],
            torque_tool_nm: [0.0; 3],
            input: [0.0; 3],
            enabled: 0,
            mode: 0,
            enable_epoch: 0,
            gains_epoch: 0,
            gains: [0.0; 3],
            cycle: 0,
            write_failed: 0,
            reserved: 0,
        }
    }
}
