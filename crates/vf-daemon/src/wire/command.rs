//! The command records clients publish: `servo_cf`, `servo_cv`, `sim/hand_force`.
//!
//! Each carries the sender's `client_id` (nonzero), a per-client `seq` that increases
//! by at least one per record, and the sender's `CLOCK_MONOTONIC` time. The daemon
//! takes only the lease holder's records, only with a `seq` above the last one it took
//! from that client; every other record is counted as rejected (see
//! [`super::CommandRejectCode`]).

use iceoryx2::prelude::ZeroCopySend;

/// Version of [`ForceCommand`].
pub const FORCE_COMMAND_VERSION: u32 = 1;
/// Version of [`VelocityCommand`].
pub const VELOCITY_COMMAND_VERSION: u32 = 1;
/// Version of [`HandForce`].
pub const HAND_FORCE_VERSION: u32 = 1;

/// Hands-on mode: the force and torque an external sensor measures on the handle, tool
/// frame (`servo_cf`): 80 bytes. Only the force drives the paper's admittance law; the
/// torque is carried for recording.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::ForceCommand::v1")]
#[repr(C)]
pub struct ForceCommand {
    /// [`FORCE_COMMAND_VERSION`].
    pub version: u32,
    /// Padding, 0.
    pub _pad: u32,
    /// The sender's client id (nonzero).
    pub client_id: u64,
    /// Per-client sequence number, increasing.
    pub seq: u64,
    /// Sender's `CLOCK_MONOTONIC`, ns, when the force was measured.
    pub time_ns: u64,
    /// Force on the handle, N, tool frame (tool tip link).
    pub force_tool_n: [f64; 3],
    /// Torque on the handle, N·m, tool frame.
    pub torque_tool_nm: [f64; 3],
}
const _: () = assert!(size_of::<ForceCommand>() == 80);

impl ForceCommand {
    /// All zero but `version`.
    pub const fn zeroed() -> Self {
        Self {
            version: FORCE_COMMAND_VERSION,
            _pad: 0,
            client_id: 0,
            seq: 0,
            time_ns: 0,
            force_tool_n: [0.0; 3],
            torque_tool_nm: [0.0; 3],
        }
    }
}
impl_wire_payload!(ForceCommand, "vf::ForceCommand::v1", FORCE_COMMAND_VERSION);

/// Teleoperation: a joystick deflection, tool frame (`servo_cv`): 80 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::VelocityCommand::v1")]
#[repr(C)]
pub struct VelocityCommand {
    /// [`VELOCITY_COMMAND_VERSION`].
    pub version: u32,
    /// Padding, 0.
    pub _pad: u32,
    /// The sender's client id (nonzero).
    pub client_id: u64,
    /// Per-client sequence number, increasing.
    pub seq: u64,
    /// Sender's `CLOCK_MONOTONIC`, ns.
    pub time_ns: u64,
    /// Deflection per axis, unitless, full deflection 1, tool frame; the daemon scales
    /// it by the teleoperation speed (m/s).
    pub linear_tool: [f64; 3],
    /// Rotation, must be 0: the paper's robot takes no rotation command (a nonzero
    /// value is rejected as `VelocityOverBound`).
    pub angular_tool: [f64; 3],
}
const _: () = assert!(size_of::<VelocityCommand>() == 80);

impl VelocityCommand {
    /// All zero but `version`.
    pub const fn zeroed() -> Self {
        Self {
            version: VELOCITY_COMMAND_VERSION,
            _pad: 0,
            client_id: 0,
            seq: 0,
            time_ns: 0,
            linear_tool: [0.0; 3],
            angular_tool: [0.0; 3],
        }
    }
}
impl_wire_payload!(
    VelocityCommand,
    "vf::VelocityCommand::v1",
    VELOCITY_COMMAND_VERSION
);

/// Simulation only: the simulated operator's hand on the simulated handle, robot frame
/// (`sim/hand_force`): 56 bytes. The daemon applies it in the simulator and then reads
/// the simulated force sensor, as it reads the real one on hardware.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::HandForce::v1")]
#[repr(C)]
pub struct HandForce {
    /// [`HAND_FORCE_VERSION`].
    pub version: u32,
    /// Padding, 0.
    pub _pad: u32,
    /// The sender's client id (nonzero).
    pub client_id: u64,
    /// Per-client sequence number, increasing.
    pub seq: u64,
    /// Sender's `CLOCK_MONOTONIC`, ns.
    pub time_ns: u64,
    /// Force of the hand on the handle, N, robot frame (URDF base link).
    pub force_robot_n: [f64; 3],
}
const _: () = assert!(size_of::<HandForce>() == 56);

impl HandForce {
    /// All zero but `version`.
    pub const fn zeroed() -> Self {
        Self {
            version: HAND_FORCE_VERSION,
            _pad: 0,
            client_id: 0,
            seq: 0,
            time_ns: 0,
            force_robot_n: [0.0; 3],
        }
    }
}
impl_wire_payload!(HandForce, "vf::HandForce::v1", HAND_FORCE_VERSION);
