//! The full fixture state of one control cycle (`state`): [`FixtureState`] and its
//! parts.
//!
//! The parts are `#[repr(C)]` structs of their own (each a multiple of 8 bytes)
//! so that a C or ctypes declaration can nest them as the Rust one does; only
//! [`FixtureState`] travels alone and carries a version.

use iceoryx2::prelude::ZeroCopySend;

use super::{MAX_DOF, MAX_FORCING, MAX_STEP_PAIRS, NO_INDEX};

/// Version of [`FixtureState`].
pub const FIXTURE_STATE_VERSION: u32 = 1;

/// Bins of the lateness and compute histograms of [`LoopTimingWire`].
pub const HISTOGRAM_BINS: usize = 32;

/// The histogram bin of a duration: bin 0 holds `< 1 µs`, bin `k` (1 ≤ k ≤ 30) holds
/// `[2^(k-1), 2^k)` µs, so its upper edge is `2^k` µs, and bin 31 holds everything from
/// `2^30` µs (about 18 minutes) up. Negative durations (an early wake) fall in bin 0.
pub const fn histogram_bin(duration_ns: i64) -> usize {
    if duration_ns < 1_000 {
        return 0;
    }
    let us = (duration_ns / 1_000) as u64; // >= 1
    // us in [2^(k-1), 2^k)  <=>  k = floor(log2(us)) + 1
    let k = (64 - us.leading_zeros()) as usize;
    if k >= HISTOGRAM_BINS - 1 {
        HISTOGRAM_BINS - 1
    } else {
        k
    }
}

/// One QP row (`vf_core::controller::RowKind`): 8 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("vf::RowWire::v1")]
#[repr(C)]
pub struct RowWire {
    /// [`super::RowKindCode`].
    pub kind: u32,
    /// The pair index (`Boundary`), the joint (`JointLower`, `JointUpper`), else
    /// [`NO_INDEX`].
    pub index: u32,
}
const _: () = assert!(size_of::<RowWire>() == 8);

impl RowWire {
    /// No row.
    pub const NONE: Self = Self {
        kind: 0,
        index: NO_INDEX,
    };
}

/// The path projection of the tool tip: 112 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::PathWire::v1")]
#[repr(C)]
pub struct PathWire {
    /// 1 when the fields below hold a projection, 0 when none was computed (then the
    /// reals are NaN).
    pub valid: u32,
    /// Bit 0: the closest point is the path's start (`u = 0`); bit 1: its end
    /// (`u = 1`); bit 2: this query re-acquired the path by global search.
    pub flags: u32,
    /// Curve parameter of the closest point, `0..=1`.
    pub u: f64,
    /// Arc length from the start to the closest point, m.
    pub arc_length_m: f64,
    /// `arc_length_m / length_m`, `0..=1`.
    pub progress: f64,
    /// Length of the selected path, m (written by the daemon, which knows the path).
    pub length_m: f64,
    /// Closest point on the path, m, robot frame.
    pub closest_point_robot_m: [f64; 3],
    /// Unit tangent at the closest point (direction of increasing `u`), robot frame.
    pub tangent_robot: [f64; 3],
    /// From the tip to the closest point, m, robot frame (`|offset| = tip_error_m`).
    pub offset_robot_m: [f64; 3],
}
const _: () = assert!(size_of::<PathWire>() == 112);

/// Bit of [`PathWire::flags`]: the closest point is the path's start.
pub const PATH_AT_START: u32 = 1;
/// Bit of [`PathWire::flags`]: the closest point is the path's end.
pub const PATH_AT_END: u32 = 2;
/// Bit of [`PathWire::flags`]: the query re-acquired the path by global search.
pub const PATH_RELOCKED: u32 = 4;

impl PathWire {
    /// No projection: `valid = 0`, reals NaN.
    pub const NONE: Self = Self {
        valid: 0,
        flags: 0,
        u: f64::NAN,
        arc_length_m: f64::NAN,
        progress: f64::NAN,
        length_m: f64::NAN,
        closest_point_robot_m: [f64::NAN; 3],
        tangent_robot: [f64::NAN; 3],
        offset_robot_m: [f64::NAN; 3],
    };
}

/// What limited (or bound) a step (`vf_core::controller::Limiter`): 32 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::LimiterWire::v1")]
#[repr(C)]
pub struct LimiterWire {
    /// [`super::LimiterCode`].
    pub code: u32,
    /// `Boundary`: the mesh index in the scene; else [`NO_INDEX`].
    pub mesh: u32,
    /// `Boundary`: the tool capsule index; else [`NO_INDEX`].
    pub capsule: u32,
    /// `Joint`: the joint index; else [`NO_INDEX`].
    pub joint: u32,
    /// `Hold`: the [`super::HoldCode`]; else 0.
    pub hold_reason: u32,
    /// Padding, 0.
    pub _pad: u32,
    /// `Boundary`: the clearance before the step, m; `TipDirectionRelaxed`: the slack,
    /// m; else NaN.
    pub value: f64,
}
const _: () = assert!(size_of::<LimiterWire>() == 32);

impl LimiterWire {
    /// Nothing limited the step.
    pub const NONE: Self = Self {
        code: 0,
        mesh: NO_INDEX,
        capsule: NO_INDEX,
        joint: NO_INDEX,
        hold_reason: 0,
        _pad: 0,
        value: f64::NAN,
    };
}

/// Why the step held still (`vf_core::controller::HoldReason`): 56 bytes. All fields
/// that the reason does not use are [`NO_INDEX`] or NaN.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::HoldWire::v1")]
#[repr(C)]
pub struct HoldWire {
    /// [`super::HoldCode`] (0: the step did not hold).
    pub code: u32,
    /// `NonFiniteJoint`, `JointOutOfRange`: the joint.
    pub joint: u32,
    /// `TrueViolation`: the mesh.
    pub mesh: u32,
    /// `Solver`: the [`super::QpErrorCode`]; else 0.
    pub solver_error: u32,
    /// `LinearisedViolation`: the row.
    pub row: RowWire,
    /// `JointOutOfRange`: the joint value (m or rad); `InputOutOfRange`: the input's
    /// magnitude (N or deflection); `TrueViolation`: the slack after the step, m.
    pub value: f64,
    /// `JointOutOfRange`: the lower limit (m or rad).
    pub lower: f64,
    /// `JointOutOfRange`: the upper limit (m or rad).
    pub upper: f64,
    /// `LinearisedViolation`: by how much, in the row's unit (m or rad).
    pub amount: f64,
}
const _: () = assert!(size_of::<HoldWire>() == 56);

impl HoldWire {
    /// The step did not hold.
    pub const NONE: Self = Self {
        code: 0,
        joint: NO_INDEX,
        mesh: NO_INDEX,
        solver_error: 0,
        row: RowWire::NONE,
        value: f64::NAN,
        lower: f64::NAN,
        upper: f64::NAN,
        amount: f64::NAN,
    };
}

/// One contact constraint of the step (a tool-capsule sub-segment against a mesh
/// triangle, paper eq. 7-8): 120 bytes.
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::ConstraintWire::v1")]
#[repr(C)]
pub struct ConstraintWire {
    /// Tool capsule index.
    pub capsule: u32,
    /// Sub-segment index along the capsule axis (0 at its first end point).
    pub sub_segment: u32,
    /// Mesh index in the scene.
    pub mesh: u32,
    /// Triangle index in the mesh.
    pub triangle: u32,
    /// 1 when the constraint is active at the step's solution, else 0.
    pub active: u32,
    /// Padding, 0.
    pub _pad: u32,
    /// Closest point on the tool axis, m, robot frame (`P_k`, eq. 7).
    pub p_axis_robot_m: [f64; 3],
    /// Closest point on the surface, m, robot frame (`P_b`).
    pub p_surface_robot_m: [f64; 3],
    /// Unit normal from the surface toward the axis, robot frame (`n_b`).
    pub normal_robot: [f64; 3],
    /// Distance from the axis to the surface, m.
    pub axis_distance_m: f64,
    /// `axis_distance_m` minus the capsule radius, m (negative: penetration).
    pub clearance_m: f64,
    /// `clearance_m` minus the mesh margin, m (negative: inside the margin).
    pub slack_m: f64,
}
const _: () = assert!(size_of::<ConstraintWire>() == 120);

impl ConstraintWire {
    /// An unused entry: all zero.
    pub const ZERO: Self = Self {
        capsule: 0,
        sub_segment: 0,
        mesh: 0,
        triangle: 0,
        active: 0,
        _pad: 0,
        p_axis_robot_m: [0.0; 3],
        p_surface_robot_m: [0.0; 3],
        normal_robot: [0.0; 3],
        axis_distance_m: 0.0,
        clearance_m: 0.0,
        slack_m: 0.0,
    };
}

/// The control loop's timing (written by the daemon): 560 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("vf::LoopTimingWire::v1")]
#[repr(C)]
pub struct LoopTimingWire {
    /// The loop period, ns (1,000,000 at 1 kHz).
    pub period_ns: u64,
    /// This cycle's wake lateness (wake time minus deadline), ns.
    pub lateness_ns: i64,
    /// This cycle's compute time (wake to hand-off of this record), ns.
    pub compute_ns: u64,
    /// Cycles that missed their deadline since the start.
    pub overruns: u64,
    /// Largest lateness since the start, ns.
    pub worst_lateness_ns: i64,
    /// Largest compute time since the start, ns.
    pub worst_compute_ns: u64,
    /// Cycles per lateness bin since the start (bins: [`histogram_bin`]).
    pub lateness_histogram: [u64; HISTOGRAM_BINS],
    /// Cycles per compute-time bin since the start (same bins).
    pub compute_histogram: [u64; HISTOGRAM_BINS],
}
const _: () = assert!(size_of::<LoopTimingWire>() == 560);

impl LoopTimingWire {
    /// All zero.
    pub const ZERO: Self = Self {
        period_ns: 0,
        lateness_ns: 0,
        compute_ns: 0,
        overruns: 0,
        worst_lateness_ns: 0,
        worst_compute_ns: 0,
        lateness_histogram: [0; HISTOGRAM_BINS],
        compute_histogram: [0; HISTOGRAM_BINS],
    };
}

/// The command path's counters (written by the daemon): 40 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ZeroCopySend)]
#[type_name("vf::CommandStatusWire::v1")]
#[repr(C)]
pub struct CommandStatusWire {
    /// The client id holding the command lease; 0 = none.
    pub lease_holder: u64,
    /// Command records taken since the start.
    pub accepted: u64,
    /// Command records rejected since the start.
    pub rejected: u64,
    /// [`super::CommandRejectCode`] of the last rejected record (0: none yet).
    pub last_reject_reason: u32,
    /// Padding, 0.
    pub _pad: u32,
    /// The client id of the last rejected record (0: none yet).
    pub last_rejected_client: u64,
}
const _: () = assert!(size_of::<CommandStatusWire>() == 40);

impl CommandStatusWire {
    /// All zero.
    pub const ZERO: Self = Self {
        lease_holder: 0,
        accepted: 0,
        rejected: 0,
        last_reject_reason: 0,
        _pad: 0,
        last_rejected_client: 0,
    };
}

/// The full state of one control cycle (`state`): 9152 bytes.
///
/// [`FixtureState::fill_step`] writes the fields a `vf_core::controller::StepReport`
/// holds; the daemon writes the rest (header, operating state and mode, joint values,
/// pose, path length, timing, commands, safety).
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("vf::FixtureState::v1")]
#[repr(C)]
pub struct FixtureState {
    /// [`FIXTURE_STATE_VERSION`].
    pub version: u32,
    /// [`super::OperatingStateCode`] after the step.
    pub operating_state: u32,
    /// The control cycle index (0 at the daemon's start).
    pub seq: u64,
    /// Daemon `CLOCK_MONOTONIC`, ns, at the cycle's wake.
    pub time_ns: u64,
    /// Nonzero id of this daemon run; a new value means the daemon restarted (and
    /// `seq` started again). Stamped by the publisher.
    pub boot_id: u64,
    /// The backend's clock, s (simulated time for the simulator).
    pub backend_time_s: f64,
    /// [`super::ModeCode`].
    pub mode: u32,
    /// Number of meaningful joints (`<= MAX_DOF`).
    pub dof: u32,
    /// Index of the selected path in the scene.
    pub path_index: u32,
    /// [`super::AttemptCode`] of the QP that produced `dq`.
    pub attempt: u32,
    /// [`super::SolverCode`] that produced `dq`.
    pub solver: u32,
    /// [`super::QpErrorCode`] when every backend failed (the hold `Solver`), else 0.
    pub solver_error: u32,
    /// Solver iterations, all attempts.
    pub iterations: u32,
    /// Geometry retries of the step.
    pub retries: u32,
    /// Number of meaningful entries of `contacts`.
    pub pair_count: u32,
    /// Contact pairs the search found but could not keep.
    pub pairs_dropped: u32,
    /// Number of meaningful entries of `forcing`.
    pub forcing_count: u32,
    /// [`super::SafetyCode`]: the daemon's own hold.
    pub safety: u32,
    /// Measured joint positions (encoders), m or rad.
    pub q_measured: [f64; MAX_DOF],
    /// Commanded joint positions after the step, m or rad.
    pub q_setpoint: [f64; MAX_DOF],
    /// This cycle's joint increment, m or rad.
    pub dq: [f64; MAX_DOF],
    /// Tool tip position, m, robot frame (from `q_measured`).
    pub tip_position_robot_m: [f64; 3],
    /// Tool tip orientation in the robot frame, unit quaternion `x, y, z, w`.
    pub tip_orientation_robot_xyzw: [f64; 4],
    /// Distance from the tip to the path, m (NaN when unknown).
    pub tip_error_m: f64,
    /// The desired tip displacement of the step, m, robot frame.
    pub dp_desired_robot_m: [f64; 3],
    /// The fraction of the QP's step that was commanded (1, or less after shortening).
    pub step_scale: f64,
    /// Slack of the tip-direction constraint, m (0 unless relaxed).
    pub tip_slack_m: f64,
    /// Smallest slack over the pairs after the step (true geometry), m (`+inf` with no
    /// pairs).
    pub min_slack_after_m: f64,
    /// Time in the solver(s), ns.
    pub solve_time_ns: u64,
    /// Time of the whole controller step, ns.
    pub step_time_ns: u64,
    /// The tip's path projection.
    pub path: PathWire,
    /// What limited the motion.
    pub limiter: LimiterWire,
    /// The most binding constraint (see `vf_core::controller::StepReport::binding`).
    pub binding: LimiterWire,
    /// The hold reason's details when `limiter` is `Hold`.
    pub hold: HoldWire,
    /// The rows that forced the tip direction's relaxation, heaviest first (first
    /// `forcing_count`).
    pub forcing: [RowWire; MAX_FORCING],
    /// The control loop's timing.
    pub timing: LoopTimingWire,
    /// The command path's lease and counters.
    pub commands: CommandStatusWire,
    /// Age of the newest accepted command at this cycle, ns (`u64::MAX`: none yet).
    pub command_age_ns: u64,
    /// Age of the newest measurement at this cycle, ns (`u64::MAX`: none yet).
    pub measurement_age_ns: u64,
    /// State records the control thread's hand-off to the publisher lost so far.
    pub records_lost: u64,
    /// The step's contact constraints (first `pair_count`; the rest zero).
    pub contacts: [ConstraintWire; MAX_STEP_PAIRS],
}
const _: () = assert!(size_of::<FixtureState>() == 9152);

impl FixtureState {
    /// A record with nothing measured or computed: zeros, `version` set, DISABLED,
    /// the "none" value of every part (NaN reals where 0 would be a value), identity
    /// orientation.
    pub const fn zeroed() -> Self {
        Self {
            version: FIXTURE_STATE_VERSION,
            operating_state: 0,
            seq: 0,
            time_ns: 0,
            boot_id: 0,
            backend_time_s: 0.0,
            mode: 0,
            dof: 0,
            path_index: 0,
            attempt: 0,
            solver: 0,
            solver_error: 0,
            iterations: 0,
            retries: 0,
            pair_count: 0,
            pairs_dropped: 0,
            forcing_count: 0,
            safety: 0,
            q_measured: [0.0; MAX_DOF],
            q_setpoint: [0.0; MAX_DOF],
            dq: [0.0; MAX_DOF],
            tip_position_robot_m: [0.0; 3],
            tip_orientation_robot_xyzw: [0.0, 0.0, 0.0, 1.0],
            tip_error_m: f64::NAN,
            dp_desired_robot_m: [0.0; 3],
            step_scale: 1.0,
            tip_slack_m: 0.0,
            min_slack_after_m: f64::INFINITY,
            solve_time_ns: 0,
            step_time_ns: 0,
            path: PathWire::NONE,
            limiter: LimiterWire::NONE,
            binding: LimiterWire::NONE,
            hold: HoldWire::NONE,
            forcing: [RowWire::NONE; MAX_FORCING],
            timing: LoopTimingWire::ZERO,
            commands: CommandStatusWire::ZERO,
            command_age_ns: u64::MAX,
            measurement_age_ns: u64::MAX,
            records_lost: 0,
            contacts: [ConstraintWire::ZERO; MAX_STEP_PAIRS],
        }
    }

    /// The meaningful contact constraints.
    pub fn contacts(&self) -> &[ConstraintWire] {
        &self.contacts[..(self.pair_count as usize).min(MAX_STEP_PAIRS)]
    }

    /// The meaningful forcing rows.
    pub fn forcing_rows(&self) -> &[RowWire] {
        &self.forcing[..(self.forcing_count as usize).min(MAX_FORCING)]
    }
}
impl_wire_payload!(FixtureState, "vf::FixtureState::v1", FIXTURE_STATE_VERSION);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_bins_have_power_of_two_upper_edges() {
        assert_eq!(histogram_bin(-5), 0);
        assert_eq!(histogram_bin(0), 0);
        assert_eq!(histogram_bin(999), 0);
        assert_eq!(histogram_bin(1_000), 1); // [1, 2) µs
        assert_eq!(histogram_bin(1_999), 1);
        assert_eq!(histogram_bin(2_000), 2); // [2, 4) µs
        assert_eq!(histogram_bin(1_023_999), 10); // 1023 µs < 2^10
        assert_eq!(histogram_bin(1_024_000), 11);
        assert_eq!(histogram_bin((1i64 << 30) * 1_000 - 1), 30);
        assert_eq!(histogram_bin((1i64 << 30) * 1_000), 31);
        assert_eq!(histogram_bin(i64::MAX), 31);
    }
}
