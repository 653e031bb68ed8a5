//! The CRTK-style state records: `measured_js`, `setpoint_js`, `measured_cp`,
//! `operating_state`.

use iceoryx2::prelude::ZeroCopySend;

use super::MAX_DOF;

/// Version of [`JointState`] (its `version` field and the `v1` of its type name).
pub const JOINT_STATE_VERSION: u32 = 1;
/// Version of [`CartesianPose`].
pub const CARTESIAN_POSE_VERSION: u32 = 1;
/// Version of [`OperatingStateMsg`].
pub const OPERATING_STATE_VERSION: u32 = 1;

/// Joint positions, velocities and efforts (`measured_js`, `setpoint_js`): 312 bytes.
///
/// Joint order: the URDF chain's independent joints (as `vf_core::robot`); the first
/// `dof` entries are meaningful, the rest 0. Units: m (prismatic) or rad (revolute),
/// per second for velocities, N or N·m for efforts.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::JointState::v1")]
#[repr(C)]
pub struct JointState {
    /// [`JOINT_STATE_VERSION`].
    pub version: u32,
    /// Number of meaningful joints (`<= MAX_DOF`).
    pub dof: u32,
    /// Sequence number: the control cycle index (the same as the `state` record's).
    pub seq: u64,
    /// Daemon `CLOCK_MONOTONIC`, ns, when the values were taken.
    pub time_ns: u64,
    /// Positions, m or rad.
    pub position: [f64; MAX_DOF],
    /// Velocities, m/s or rad/s: for `measured_js` the difference of the last two
    /// measurements over their time step; for `setpoint_js` the commanded `dq / dt`.
    pub velocity: [f64; MAX_DOF],
    /// Efforts, N or N·m; 0 when unknown (the simulated and the paper's robot have no
    /// joint torque sensors).
    pub effort: [f64; MAX_DOF],
}
const _: () = assert!(size_of::<JointState>() == 312);

impl JointState {
    /// All zero but `version`.
    pub const fn zeroed() -> Self {
        Self {
            version: JOINT_STATE_VERSION,
            dof: 0,
            seq: 0,
            time_ns: 0,
            position: [0.0; MAX_DOF],
            velocity: [0.0; MAX_DOF],
            effort: [0.0; MAX_DOF],
        }
    }
}

impl_wire_payload!(JointState, "vf::JointState::v1", JOINT_STATE_VERSION);

/// The tool tip's pose in the robot frame (`measured_cp`), from the encoders through
/// forward kinematics: 80 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::CartesianPose::v1")]
#[repr(C)]
pub struct CartesianPose {
    /// [`CARTESIAN_POSE_VERSION`].
    pub version: u32,
    /// Padding, 0.
    pub _pad: u32,
    /// The control cycle index.
    pub seq: u64,
    /// Daemon `CLOCK_MONOTONIC`, ns.
    pub time_ns: u64,
    /// Tool tip position, m, robot frame (URDF base link).
    pub position_m: [f64; 3],
    /// Tool tip orientation (tool frame in the robot frame), unit quaternion
    /// `x, y, z, w`.
    pub orientation_xyzw: [f64; 4],
}
const _: () = assert!(size_of::<CartesianPose>() == 80);

impl CartesianPose {
    /// All zero but `version` and `w = 1` (the identity).
    pub const fn zeroed() -> Self {
        Self {
            version: CARTESIAN_POSE_VERSION,
            _pad: 0,
            seq: 0,
            time_ns: 0,
            position_m: [0.0; 3],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

impl_wire_payload!(
    CartesianPose,
    "vf::CartesianPose::v1",
    CARTESIAN_POSE_VERSION
);

/// The operating state (`operating_state`, CRTK): 32 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("vf::OperatingState::v1")]
#[repr(C)]
pub struct OperatingStateMsg {
    /// [`OPERATING_STATE_VERSION`].
    pub version: u32,
    /// [`super::OperatingStateCode`]: 0 DISABLED, 1 ENABLED, 2 PAUSED, 3 FAULT.
    pub state: u32,
    /// 1 when the robot is homed (its encoders are referenced), else 0. The simulator
    /// is always homed.
    pub is_homed: u32,
    /// 1 while the daemon is executing a request (e.g. switching paths), else 0.
    pub is_busy: u32,
    /// The control cycle index.
    pub seq: u64,
    /// Daemon `CLOCK_MONOTONIC`, ns.
    pub time_ns: u64,
}
const _: () = assert!(size_of::<OperatingStateMsg>() == 32);

impl OperatingStateMsg {
    /// All zero (DISABLED, not homed) but `version`.
    pub const fn zeroed() -> Self {
        Self {
            version: OPERATING_STATE_VERSION,
            state: 0,
            is_homed: 0,
            is_busy: 0,
            seq: 0,
            time_ns: 0,
        }
    }
}

impl_wire_payload!(
    OperatingStateMsg,
    "vf::OperatingState::v1",
    OPERATING_STATE_VERSION
);
