//! The payloads of every iceoryx2 service of the daemon: fixed-size `#[repr(C)]`
//! records that a C, C++ or Python (ctypes) program can declare from `docs/ipc.md`
//! alone.
//!
//! | record | service(s) | bytes |
//! |---|---|---|
//! | [`JointState`] | `measured_js`, `setpoint_js` | 312 |
//! | [`CartesianPose`] | `measured_cp` | 80 |
//! | [`OperatingStateMsg`] | `operating_state` | 32 |
//! | [`FixtureState`] | `state` | 9152 |
//! | [`ForceCommand`] | `servo_cf` | 80 |
//! | [`VelocityCommand`] | `servo_cv` | 80 |
//! | [`HandForce`] | `sim/hand_force` | 56 |
//! | [`Request`] / [`Response`] | `control` | 64 / 80 |
//!
//! Units are SI (m, rad, N, N·m, s; times on the daemon's clock in ns). The robot
//! frame is the URDF base link, the tool frame the tool tip link; names carry the frame
//! (`force_tool_n`, `tip_position_robot_m`). Every enumeration is a `u32` code of a
//! table in [`codes`] (also in `docs/ipc.md`); [`layout`] has every struct's offsets as
//! data.
//!
//! # Decisions
//!
//! * **No implicit padding, no `bool`, no `Option`.** Every struct is `#[repr(C)]`
//!   with its padding written out as `_pad` fields (0), 8-byte aligned, and a size
//!   asserted at compile time; the test `wire_layout` checks each field's offset
//!   against the table of `docs/ipc.md`. Flags are `u32` (0/1): a `bool` read from
//!   another process's bytes is undefined behaviour in Rust for any value but 0 and 1,
//!   and C's and ctypes' `bool` sizes are not pinned. "None" is a `valid` flag, the
//!   index [`NO_INDEX`] (`u32::MAX`) or a NaN real.
//! * **The version twice.** The iceoryx2 type name ends in the layout version
//!   (`vf::FixtureState::v1`), so a peer with another layout cannot even open the
//!   service (iceoryx2 compares name, size and alignment); the `version` field (first,
//!   4 bytes, in every payload) carries the same number so that a recorded or
//!   forwarded record still says what it is, and so that the daemon can reject a
//!   command of another version with a reason instead of misreading it.
//! * **Codes start at "none".** Where a table has a "nothing" value it is 0, so a
//!   zeroed record reads as nothing happened; [`RequestKind`] starts at 1 for the same
//!   reason (a zeroed request must not enable the robot). Unknown codes are
//!   [`UnknownCode`] errors.
//! * **Nested parts.** The path projection, limiter, hold reason, contact constraint,
//!   timing and command counters are structs of their own inside [`FixtureState`]:
//!   the same nesting in C and ctypes, one table each in the docs.
//! * **Capacities from vf-core, pinned.** The arrays use vf-core's `MAX_DOF` (12),
//!   `MAX_STEP_PAIRS` (64) and `MAX_FORCING` (14); a compile-time assert stops the
//!   build if vf-core changes one of them, since that changes the wire (a new version).
//! * **What a contact carries.** The constraint's indices, active flag, axis point,
//!   surface point, normal, distance, clearance and slack; not the axis point in the
//!   tool frame that vf-core keeps for its Jacobian (it follows from the pose).
//! * **`boot_id`.** Not in the brief's header list: a nonzero id per daemon run, so a
//!   client can tell a restarted daemon (whose `seq` starts at 0 again) from an old
//!   record. [`crate::ipc::DaemonPorts::publish_state`] stamps it.
//! * **Times.** Daemon times are integer ns of `CLOCK_MONOTONIC` (exact, comparable
//!   across processes on one machine); the backend's clock stays `f64` seconds as in
//!   vf-core. Quaternions are `x, y, z, w`.

use iceoryx2::prelude::ZeroCopySend;

/// Joints on the wire (`vf_core::robot::MAX_DOF`).
pub const MAX_DOF: usize = vf_core::robot::MAX_DOF;
/// Contact constraints on the wire (`vf_core::controller::MAX_STEP_PAIRS`).
pub const MAX_STEP_PAIRS: usize = vf_core::controller::MAX_STEP_PAIRS;
/// Forcing rows on the wire (`vf_core::controller::MAX_FORCING`).
pub const MAX_FORCING: usize = vf_core::controller::MAX_FORCING;

// The wire's capacities are part of its layout (v1): a change in vf-core must be a new
// wire version, not a silent resize.
const _: () = assert!(MAX_DOF == 12);
const _: () = assert!(MAX_STEP_PAIRS == 64);
const _: () = assert!(MAX_FORCING == 14);

/// What every top-level payload has: its iceoryx2 type name and its version.
pub trait WirePayload: ZeroCopySend + Copy + core::fmt::Debug + Send + 'static {
    /// The iceoryx2 type name (the `#[type_name]` of its `ZeroCopySend` derive); a
    /// peer must declare the same name, size and alignment.
    const TYPE_NAME: &'static str;
    /// The layout version (`v1` of the type name; the value of its `version` field).
    const VERSION: u32;
    /// The record's `version` field.
    fn version(&self) -> u32;
    /// The record with nothing in it (its type's `zeroed()`).
    fn zeroed() -> Self;
}

macro_rules! impl_wire_payload {
    ($t:ty, $name:literal, $version:expr) => {
        impl $crate::wire::WirePayload for $t {
            const TYPE_NAME: &'static str = $name;
            const VERSION: u32 = $version;
            fn version(&self) -> u32 {
                self.version
            }
            fn zeroed() -> Self {
                <$t>::zeroed()
            }
        }
    };
}

pub mod codes;
mod command;
mod control;
mod fill;
mod fixture;
pub mod layout;
mod state;

pub use codes::{
    AttemptCode, CommandRejectCode, FLAG_FALSE, FLAG_TRUE, FieldCode, HoldCode, LimiterCode,
    ModeCode, NO_INDEX, OperatingStateCode, QpErrorCode, RejectReason, RequestKind, RowKindCode,
    SafetyCode, SolverCode, UnknownCode, flag,
};
pub use command::{
    FORCE_COMMAND_VERSION, ForceCommand, HAND_FORCE_VERSION, HandForce, VELOCITY_COMMAND_VERSION,
    VelocityCommand,
};
pub use control::{
    GAIN_ADMITTANCE, GAIN_PATH_ATTRACTION, GAIN_RESERVED, GAIN_TELEOP_SPEED, REQUEST_VERSION,
    RESPONSE_VERSION, Request, Response,
};
pub use fill::secs_to_ns;
pub use fixture::{
    CommandStatusWire, ConstraintWire, FIXTURE_STATE_VERSION, FixtureState, HISTOGRAM_BINS,
    HoldWire, LimiterWire, LoopTimingWire, PATH_AT_END, PATH_AT_START, PATH_RELOCKED, PathWire,
    RowWire, histogram_bin,
};
pub use state::{
    CARTESIAN_POSE_VERSION, CartesianPose, JOINT_STATE_VERSION, JointState,
    OPERATING_STATE_VERSION, OperatingStateMsg,
};

#[cfg(test)]
mod tests {
    use super::*;

    fn declared_name<T: WirePayload>() -> &'static str {
        // SAFETY: `type_name` is unsafe only because an implementor promises a layout
        // by it; calling it reads a `&'static str` and has no other effect.
        #[allow(unsafe_code)]
        unsafe {
            <T as ZeroCopySend>::type_name()
        }
    }

    #[test]
    fn the_derived_type_names_are_the_declared_ones() {
        fn check<T: WirePayload>() {
            assert_eq!(declared_name::<T>(), T::TYPE_NAME);
            assert_eq!(T::zeroed().version(), T::VERSION);
            assert!(T::TYPE_NAME.ends_with(&format!("::v{}", T::VERSION)));
        }
        check::<JointState>();
        check::<CartesianPose>();
        check::<OperatingStateMsg>();
        check::<FixtureState>();
        check::<ForceCommand>();
        check::<VelocityCommand>();
        check::<HandForce>();
        check::<Request>();
        check::<Response>();
    }
}
