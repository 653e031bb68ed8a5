//! Every enumeration on the wire: a `u32` code with a table, and a Rust enum with
//! `code()` / `from_code()` (an unknown code is an [`UnknownCode`] error, never a panic).
//!
//! The tables here are the ones `docs/ipc.md` lists; the test `wire_layout` checks
//! both against each other's numbers.

/// A `u32` on the wire that is not a code of its table (a newer peer, or a corrupt
/// record).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{table}: unknown code {code}")]
pub struct UnknownCode {
    /// The table (the Rust enum's name, as in `docs/ipc.md`).
    pub table: &'static str,
    /// The code that was read.
    pub code: u32,
}

/// Index fields that do not apply (a joint index of a boundary limiter, ...) hold this.
pub const NO_INDEX: u32 = u32::MAX;

/// Flag fields (`u32`): 0 false.
pub const FLAG_FALSE: u32 = 0;
/// Flag fields (`u32`): 1 true (readers treat any nonzero value as true).
pub const FLAG_TRUE: u32 = 1;

/// `true` -> [`FLAG_TRUE`], `false` -> [`FLAG_FALSE`].
pub const fn flag(value: bool) -> u32 {
    if value { FLAG_TRUE } else { FLAG_FALSE }
}

macro_rules! wire_code {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $code:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
        pub enum $name {
            $( $(#[$vmeta])* $variant, )+
        }

        impl $name {
            /// Every value, in code order.
            pub const ALL: &'static [$name] = &[$($name::$variant,)+];

            /// The code on the wire.
            pub const fn code(self) -> u32 {
                match self {
                    $($name::$variant => $code,)+
                }
            }

            /// The value of a wire code; an unknown code is an error.
            pub const fn from_code(code: u32) -> Result<Self, UnknownCode> {
                match code {
                    $($code => Ok($name::$variant),)+
                    _ => Err(UnknownCode { table: stringify!($name), code }),
                }
            }

            /// The variant's name, as in `docs/ipc.md`.
            pub const fn name(self) -> &'static str {
                match self {
                    $($name::$variant => stringify!($variant),)+
                }
            }
        }

        impl TryFrom<u32> for $name {
            type Error = UnknownCode;
            fn try_from(code: u32) -> Result<Self, UnknownCode> {
                Self::from_code(code)
            }
        }

        impl From<$name> for u32 {
            fn from(value: $name) -> u32 {
                value.code()
            }
        }
    };
}

wire_code! {
    /// The operating state (CRTK), `operating_state` fields.
    pub enum OperatingStateCode {
        /// Motion disabled (start-up, or a client disabled).
        Disabled = 0,
        /// Motion allowed.
        Enabled = 1,
        /// Enabled, but motion suspended by the daemon (e.g. a command timeout).
        Paused = 2,
        /// Disabled after faults, until a client re-enables.
        Fault = 3,
    }
}

wire_code! {
    /// The operator's mode, `mode` fields.
    pub enum ModeCode {
        /// Hands-on cooperative control: the handle's force (`servo_cf`) drives the tip.
        HandsOn = 0,
        /// Teleoperation: a joystick deflection (`servo_cv`) drives the tip.
        Teleop = 1,
    }
}

wire_code! {
    /// Which QP of the step produced `dq` (`vf_core::controller::Attempt`).
    pub enum AttemptCode {
        /// The paper's problem.
        Strict = 0,
        /// The tip-direction row relaxed by a penalised slack.
        SlackFree = 1,
        /// The recovery demands given up as well.
        RecoveryRelaxed = 2,
    }
}

wire_code! {
    /// The QP backend that produced `dq`.
    pub enum SolverCode {
        /// No solve ran, or every backend failed.
        None = 0,
        /// The dense active-set solver.
        Dense = 1,
        /// Clarabel.
        Clarabel = 2,
    }
}

wire_code! {
    /// A QP failure (`vf_core::qp::QpError`).
    pub enum QpErrorCode {
        /// No failure.
        None = 0,
        /// The constraints admit no point.
        Infeasible = 1,
        /// The iteration limit was reached.
        MaxIterations = 2,
        /// `H` is not positive definite.
        NotPositiveDefinite = 3,
        /// NaN or infinite problem data.
        NonFinite = 4,
        /// More variables or rows than the solver was built for.
        TooLarge = 5,
        /// Numerical failure.
        Numerical = 6,
    }
}

wire_code! {
    /// What limited a step (`vf_core::controller::Limiter`), `LimiterWire::code`.
    pub enum LimiterCode {
        /// Nothing: the tip moved as asked.
        None = 0,
        /// A boundary pair (`mesh`, `capsule`, `value` = clearance before the step, m).
        Boundary = 1,
        /// A joint position or velocity limit (`joint`).
        Joint = 2,
        /// The tip-direction constraint was relaxed (`value` = its slack, m).
        TipDirectionRelaxed = 3,
        /// A kinematic singularity forced the relaxation.
        Singular = 4,
        /// The step held still (`hold_reason`).
        Hold = 5,
    }
}

wire_code! {
    /// Why a step held still (`vf_core::controller::HoldReason`), `HoldWire::code` and
    /// `LimiterWire::hold_reason`.
    pub enum HoldCode {
        /// The step did not hold.
        None = 0,
        /// No input, or a zero one.
        NoInput = 1,
        /// The robot is disabled.
        Disabled = 2,
        /// The controller is in FAULT.
        Fault = 3,
        /// A joint value is not finite (`joint`).
        NonFiniteJoint = 4,
        /// A joint is outside its limits by more than its range (`joint`, `value`,
        /// `lower`, `upper`).
        JointOutOfRange = 5,
        /// The operator's input is not finite.
        NonFiniteInput = 6,
        /// The operator's input is out of range (`value` = its magnitude).
        InputOutOfRange = 7,
        /// The scene is not the controller's.
        SceneMismatch = 8,
        /// The scene's controller settings do not validate.
        InvalidSettings = 9,
        /// The pair search or the path query failed.
        Geometry = 10,
        /// The QP is infeasible even fully relaxed.
        Infeasible = 11,
        /// Every backend failed (`solver_error`).
        Solver = 12,
        /// The solution violates a linearised row (`row`, `amount`).
        LinearisedViolation = 13,
        /// The true geometry violates a margin (`mesh`, `value` = slack after, m).
        TrueViolation = 14,
    }
}

wire_code! {
    /// What a QP row stands for (`vf_core::controller::RowKind`), `RowWire::kind`.
    pub enum RowKindCode {
        /// No row (an unused entry).
        None = 0,
        /// The tip-direction constraint, eq. (5).
        TipDirection = 1,
        /// The boundary row of the pair `index` of the step's pairs.
        Boundary = 2,
        /// Lower bound of joint `index`.
        JointLower = 3,
        /// Upper bound of joint `index`.
        JointUpper = 4,
        /// `s >= 0`.
        SlackLower = 5,
        /// `s <= 0`.
        SlackUpper = 6,
    }
}

wire_code! {
    /// Why the daemon refused a command record (`servo_cf`, `servo_cv`,
    /// `sim/hand_force`), `CommandStatusWire::last_reject_reason`.
    pub enum CommandRejectCode {
        /// No command was rejected yet.
        None = 0,
        /// The sender does not hold the command lease.
        NotLeaseHolder = 1,
        /// A value is NaN or infinite.
        NotFinite = 2,
        /// The force exceeds the daemon's bound.
        ForceOverBound = 3,
        /// The velocity / deflection exceeds the daemon's bound (or a rotation was
        /// asked).
        VelocityOverBound = 4,
        /// `seq` did not increase (stale, repeated or out of order).
        StaleSeq = 5,
        /// The command does not match the mode (a force in teleoperation, ...).
        WrongMode = 6,
        /// The robot is not enabled.
        Disabled = 7,
        /// `version` is not the daemon's.
        WrongVersion = 8,
    }
}

wire_code! {
    /// The daemon's own safety hold, `FixtureState::safety`.
    pub enum SafetyCode {
        /// No daemon-side hold.
        None = 0,
        /// The lease holder's commands stopped for longer than the watchdog.
        CommandTimeout = 1,
        /// The robot's measurement stopped updating.
        MeasurementStale = 2,
        /// The backend reported a fault.
        BackendFault = 3,
        /// The controller is in FAULT.
        ControllerFault = 4,
        /// The lease holder's newest command was rejected (not finite, over a bound,
        /// wrong mode): the robot holds until a valid one arrives.
        CommandRejected = 5,
        /// Nobody holds the lease: motion is disabled.
        NoLease = 6,
    }
}

wire_code! {
    /// `Request::kind`. Code 0 is no kind, so that a zeroed request does nothing.
    pub enum RequestKind {
        /// Enable motion; the first client to enable takes the command lease. Also
        /// leaves FAULT.
        Enable = 1,
        /// Disable motion and release the lease.
        Disable = 2,
        /// Set the mode (`mode`).
        SetMode = 3,
        /// Select the path (`path_index`).
        SetPath = 4,
        /// Set the gains (`gains`).
        SetGains = 5,
        /// Nothing; the response reports the daemon's state and lease.
        Ping = 6,
    }
}

wire_code! {
    /// `Response::reject_reason`.
    pub enum RejectReason {
        /// Accepted.
        None = 0,
        /// Another client holds the command lease (`detail_u64` = its client id).
        LeaseHeld = 1,
        /// `kind` is not a [`RequestKind`] (`detail_u64` = the kind).
        UnknownKind = 2,
        /// A field is out of range (`field`; `detail_u64` the integer value or
        /// `detail_f64` the real value).
        BadValue = 3,
        /// The daemon is in FAULT: only `Enable`, `Disable` and `Ping` are served.
        FaultNeedsEnable = 4,
        /// `version` is not the daemon's (`detail_u64` = the daemon's version).
        WrongVersion = 5,
        /// The daemon cannot serve it now (try again).
        Busy = 6,
    }
}

wire_code! {
    /// `Response::field`: which request field a `BadValue` reject names.
    pub enum FieldCode {
        /// No field.
        None = 0,
        /// `mode`.
        Mode = 1,
        /// `path_index`.
        PathIndex = 2,
        /// `gains[0]`, the admittance gain.
        AdmittanceGain = 3,
        /// `gains[1]`, the teleoperation speed.
        TeleopSpeed = 4,
        /// `gains[2]`, the path attraction `k_r`.
        PathAttraction = 5,
        /// `gains[3]`, reserved (must be 0 or NaN).
        ReservedGain = 6,
        /// `client_id` (0 is not a client).
        ClientId = 7,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_unknown_codes_are_errors() {
        for v in HoldCode::ALL {
            assert_eq!(HoldCode::from_code(v.code()), Ok(*v));
        }
        assert_eq!(
            HoldCode::from_code(99),
            Err(UnknownCode {
                table: "HoldCode",
                code: 99
            })
        );
        assert!(RequestKind::from_code(0).is_err());
        assert_eq!(
            UnknownCode {
                table: "ModeCode",
                code: 7
            }
            .to_string(),
            "ModeCode: unknown code 7"
        );
    }
}
