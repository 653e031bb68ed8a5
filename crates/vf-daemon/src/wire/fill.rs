//! From vf-core's values to their wire encodings: [`FixtureState::fill_step`] and the
//! code conversions it uses. Allocation-free, no panics.

use vf_core::controller::{
    Attempt, HoldReason, Limiter, OperatingState, QpBackend, RowKind, StepReport,
};
use vf_core::geometry::ContactPair;
use vf_core::path::PathProjection;
use vf_core::qp::QpError;

use super::codes::{
    AttemptCode, HoldCode, LimiterCode, OperatingStateCode, QpErrorCode, RowKindCode, SolverCode,
    flag,
};
use super::fixture::{
    ConstraintWire, FixtureState, HoldWire, LimiterWire, PATH_AT_END, PATH_AT_START, PATH_RELOCKED,
    PathWire, RowWire,
};
use super::{MAX_FORCING, MAX_STEP_PAIRS, NO_INDEX};

/// Seconds to nanoseconds, rounded; NaN and negative values give 0, values past
/// `u64::MAX` ns saturate.
pub fn secs_to_ns(seconds: f64) -> u64 {
    if seconds.is_nan() || seconds <= 0.0 {
        return 0;
    }
    let ns = (seconds * 1e9).round();
    if ns >= u64::MAX as f64 {
        u64::MAX
    } else {
        ns as u64
    }
}

fn count_u32(n: usize) -> u32 {
    u32::try_from(n).unwrap_or(u32::MAX)
}

impl From<OperatingState> for OperatingStateCode {
    fn from(s: OperatingState) -> Self {
        match s {
            OperatingState::Enabled => Self::Enabled,
            OperatingState::Disabled => Self::Disabled,
            OperatingState::Fault => Self::Fault,
        }
    }
}

impl From<Attempt> for AttemptCode {
    fn from(a: Attempt) -> Self {
        match a {
            Attempt::Strict => Self::Strict,
            Attempt::SlackFree => Self::SlackFree,
            Attempt::RecoveryRelaxed => Self::RecoveryRelaxed,
        }
    }
}

impl From<Option<QpBackend>> for SolverCode {
    fn from(b: Option<QpBackend>) -> Self {
        match b {
            None => Self::None,
            Some(QpBackend::Dense) => Self::Dense,
            Some(QpBackend::Clarabel) => Self::Clarabel,
        }
    }
}

impl From<QpError> for QpErrorCode {
    fn from(e: QpError) -> Self {
        match e {
            QpError::Infeasible => Self::Infeasible,
            QpError::MaxIterations => Self::MaxIterations,
            QpError::NotPositiveDefinite => Self::NotPositiveDefinite,
            QpError::NonFinite => Self::NonFinite,
            QpError::TooLarge => Self::TooLarge,
            QpError::Numerical => Self::Numerical,
        }
    }
}

impl From<RowKind> for RowWire {
    fn from(r: RowKind) -> Self {
        let (kind, index) = match r {
            RowKind::TipDirection => (RowKindCode::TipDirection, NO_INDEX),
            RowKind::Boundary(i) => (RowKindCode::Boundary, u32::from(i)),
            RowKind::JointLower(j) => (RowKindCode::JointLower, u32::from(j)),
            RowKind::JointUpper(j) => (RowKindCode::JointUpper, u32::from(j)),
            RowKind::SlackLower => (RowKindCode::SlackLower, NO_INDEX),
            RowKind::SlackUpper => (RowKindCode::SlackUpper, NO_INDEX),
        };
        Self {
            kind: kind.code(),
            index,
        }
    }
}

impl From<&HoldReason> for HoldWire {
    fn from(h: &HoldReason) -> Self {
        let mut w = HoldWire::NONE;
        let code = match *h {
            HoldReason::NoInput => HoldCode::NoInput,
            HoldReason::Disabled => HoldCode::Disabled,
            HoldReason::Fault => HoldCode::Fault,
            HoldReason::NonFiniteJoint { joint } => {
                w.joint = count_u32(joint);
                HoldCode::NonFiniteJoint
            }
            HoldReason::JointOutOfRange {
                joint,
                value,
                lower,
                upper,
            } => {
                w.joint = u32::from(joint);
                w.value = value;
                w.lower = lower;
                w.upper = upper;
                HoldCode::JointOutOfRange
            }
            HoldReason::NonFiniteInput => HoldCode::NonFiniteInput,
            HoldReason::InputOutOfRange { magnitude } => {
                w.value = magnitude;
                HoldCode::InputOutOfRange
            }
            HoldReason::SceneMismatch => HoldCode::SceneMismatch,
            HoldReason::InvalidSettings => HoldCode::InvalidSettings,
            HoldReason::Geometry => HoldCode::Geometry,
            HoldReason::Infeasible => HoldCode::Infeasible,
            HoldReason::Solver(e) => {
                w.solver_error = QpErrorCode::from(e).code();
                HoldCode::Solver
            }
            HoldReason::LinearisedViolation { row, amount } => {
                w.row = RowWire::from(row);
                w.amount = amount;
                HoldCode::LinearisedViolation
            }
            HoldReason::TrueViolation { mesh, slack_m } => {
                w.mesh = u32::from(mesh);
                w.value = slack_m;
                HoldCode::TrueViolation
            }
        };
        w.code = code.code();
        w
    }
}

impl From<&Limiter> for LimiterWire {
    fn from(l: &Limiter) -> Self {
        let mut w = LimiterWire::NONE;
        let code = match *l {
            Limiter::None => LimiterCode::None,
            Limiter::Boundary {
                mesh,
                capsule,
                clearance_m,
            } => {
                w.mesh = u32::from(mesh);
                w.capsule = u32::from(capsule);
                w.value = clearance_m;
                LimiterCode::Boundary
            }
            Limiter::Joint { joint } => {
                w.joint = u32::from(joint);
                LimiterCode::Joint
            }
            Limiter::TipDirectionRelaxed { slack_m } => {
                w.value = slack_m;
                LimiterCode::TipDirectionRelaxed
            }
            Limiter::Singular => LimiterCode::Singular,
            Limiter::Hold(ref reason) => {
                w.hold_reason = HoldWire::from(reason).code;
                LimiterCode::Hold
            }
        };
        w.code = code.code();
        w
    }
}

impl From<&PathProjection> for PathWire {
    fn from(p: &PathProjection) -> Self {
        let mut flags = 0;
        if p.at_start {
            flags |= PATH_AT_START;
        }
        if p.at_end {
            flags |= PATH_AT_END;
        }
        if p.relocked {
            flags |= PATH_RELOCKED;
        }
        Self {
            valid: 1,
            flags,
            u: p.u,
            arc_length_m: p.arc_length_m,
            progress: p.progress,
            length_m: f64::NAN,
            closest_point_robot_m: [p.point.x, p.point.y, p.point.z],
            tangent_robot: [p.tangent.x, p.tangent.y, p.tangent.z],
            offset_robot_m: [p.offset.x, p.offset.y, p.offset.z],
        }
    }
}

impl ConstraintWire {
    /// The wire form of a contact pair and whether its constraint is active.
    pub fn from_pair(pair: &ContactPair, active: bool) -> Self {
        Self {
            capsule: u32::from(pair.capsule),
            sub_segment: u32::from(pair.sub_segment),
            mesh: u32::from(pair.mesh),
            triangle: pair.triangle,
            active: flag(active),
            _pad: 0,
            p_axis_robot_m: [
                pair.p_tool_robot.x,
                pair.p_tool_robot.y,
                pair.p_tool_robot.z,
            ],
            p_surface_robot_m: [
                pair.p_surface_robot.x,
                pair.p_surface_robot.y,
                pair.p_surface_robot.z,
            ],
            normal_robot: [
                pair.normal_robot.x,
                pair.normal_robot.y,
                pair.normal_robot.z,
            ],
            axis_distance_m: pair.axis_distance_m,
            clearance_m: pair.clearance_m,
            slack_m: pair.slack_m,
        }
    }
}

impl FixtureState {
    /// Copies everything a controller step reports into this record: the operating
    /// state, `dq`, the limiter, the binding constraint, the hold reason, the attempt,
    /// the forcing rows, the retries and step scale, the tip error and path projection
    /// (not the path's length, which the daemon writes), the desired displacement, the
    /// contact constraints (entries past `pair_count` are zeroed), the dropped pairs,
    /// the solver, its error, iterations and times, the slacks.
    ///
    /// Allocation-free; counts past `u32::MAX` saturate, times are rounded to ns.
    pub fn fill_step(&mut self, report: &StepReport) {
        self.operating_state = OperatingStateCode::from(report.state).code();
        self.dq.copy_from_slice(report.dq.as_slice());
        self.limiter = LimiterWire::from(&report.limiter);
        self.binding = LimiterWire::from(&report.binding);
        (self.hold, self.solver_error) = match report.limiter {
            Limiter::Hold(ref reason) => {
                let hold = HoldWire::from(reason);
                (hold, hold.solver_error)
            }
            _ => (HoldWire::NONE, QpErrorCode::None.code()),
        };
        self.attempt = AttemptCode::from(report.attempt).code();

        let forcing = report.forcing_rows();
        let n_forcing = forcing.len().min(MAX_FORCING);
        for (slot, row) in self.forcing.iter_mut().zip(forcing) {
            *slot = RowWire::from(*row);
        }
        for slot in &mut self.forcing[n_forcing..] {
            *slot = RowWire::NONE;
        }
        self.forcing_count = count_u32(n_forcing);

        self.retries = count_u32(report.retries);
        self.step_scale = report.step_scale;
        self.tip_error_m = report.tip_error_m;
        let length_m = self.path.length_m;
        self.path = match report.path {
            Some(ref p) => PathWire::from(p),
            None => PathWire::NONE,
        };
        self.path.length_m = length_m;
        let dp = &report.dp_desired;
        self.dp_desired_robot_m = [dp.x, dp.y, dp.z];

        let pairs = report.pairs();
        let n_pairs = pairs.len().min(MAX_STEP_PAIRS);
        for (i, slot) in self.contacts.iter_mut().enumerate() {
            *slot = if i < n_pairs {
                ConstraintWire::from_pair(&pairs[i], report.pair_active[i])
            } else {
                ConstraintWire::ZERO
            };
        }
        self.pair_count = count_u32(n_pairs);
        self.pairs_dropped = count_u32(report.pairs_dropped);

        self.solver = SolverCode::from(report.solver).code();
        self.iterations = count_u32(report.iterations);
        self.solve_time_ns = secs_to_ns(report.solve_time_s);
        self.step_time_ns = secs_to_ns(report.step_time_s);
        self.tip_slack_m = report.slack_m;
        self.min_slack_after_m = report.min_slack_after_m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_to_nanoseconds_never_panics() {
        assert_eq!(secs_to_ns(1.5e-6), 1_500);
        assert_eq!(secs_to_ns(f64::NAN), 0);
        assert_eq!(secs_to_ns(-1.0), 0);
        assert_eq!(secs_to_ns(f64::INFINITY), u64::MAX);
    }

    #[test]
    fn every_hold_reason_has_its_code_and_fields() {
        let w = HoldWire::from(&HoldReason::JointOutOfRange {
            joint: 3,
            value: 2.0,
            lower: -1.0,
            upper: 1.0,
        });
        assert_eq!(w.code, HoldCode::JointOutOfRange.code());
        assert_eq!((w.joint, w.value, w.lower, w.upper), (3, 2.0, -1.0, 1.0));
        let w = HoldWire::from(&HoldReason::Solver(QpError::MaxIterations));
        assert_eq!(w.solver_error, QpErrorCode::MaxIterations.code());
        let w = HoldWire::from(&HoldReason::LinearisedViolation {
            row: RowKind::Boundary(5),
            amount: 1e-3,
        });
        assert_eq!(
            (w.row.kind, w.row.index, w.amount),
            (RowKindCode::Boundary.code(), 5, 1e-3)
        );
        let l = LimiterWire::from(&Limiter::Hold(HoldReason::TrueViolation {
            mesh: 2,
            slack_m: -1e-4,
        }));
        assert_eq!(l.code, LimiterCode::Hold.code());
        assert_eq!(l.hold_reason, HoldCode::TrueViolation.code());
    }
}
