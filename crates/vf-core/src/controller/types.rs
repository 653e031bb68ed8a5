//! The controller's inputs, options, reports and errors.

use nalgebra::{Point3, Vector3};

use crate::geometry::ContactPair;
use crate::path::PathProjection;
use crate::qp::QpError;
use crate::robot::{JointVector, MAX_DOF};

/// Most contact pairs a step reports (and constrains).
pub const MAX_STEP_PAIRS: usize = 64;

/// Most rows of an infeasibility certificate a step reports.
pub const MAX_FORCING: usize = crate::qp::MAX_QP_VARS + 1;

/// The operator's input for one cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum OperatorInput {
    /// No input: hold still.
    Hold,
    /// Hands-on cooperative mode: the force on the handle, N, in the tool-tip frame.
    HandsOn {
        /// Force, N, tool frame.
        force_tool_n: Vector3<f64>,
    },
    /// Teleoperation: a 3D joystick deflection (full deflection 1 per axis) in the
    /// tool-tip frame.
    Teleop {
        /// Deflection, unitless, tool frame.
        deflection_tool: Vector3<f64>,
    },
}

/// The controller's operating state (CRTK convention).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OperatingState {
    /// Motion allowed.
    Enabled,
    /// Motion disabled by a client.
    Disabled,
    /// Motion disabled after repeated faults, until a client re-enables.
    Fault,
}

/// Which QP backend.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QpBackend {
    /// The allocation-free dense active-set solver (default).
    Dense,
    /// Clarabel (interior point).
    Clarabel,
}

/// Options of [`super::Controller::new`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ControllerOptions {
    /// The primary backend.
    pub backend: QpBackend,
    /// Fall back to the other backend when the primary one fails (not when the problem
    /// is infeasible).
    pub fallback: bool,
}

impl Default for ControllerOptions {
    fn default() -> Self {
        Self {
            backend: QpBackend::Dense,
            fallback: true,
        }
    }
}

/// Why a step held still (`dq = 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum HoldReason {
    /// The operator gave no input, or a zero one.
    NoInput,
    /// The robot is disabled.
    Disabled,
    /// The controller is in FAULT.
    Fault,
    /// A joint value is NaN or infinite.
    NonFiniteJoint {
        /// The joint (index in `q`).
        joint: usize,
    },
    /// A joint value is outside its limits by more than the joint's whole range (an
    /// encoder fault or a wrong robot, not a start slightly outside the limits, from
    /// which the controller recovers).
    JointOutOfRange {
        /// The joint (index in `q`).
        joint: u16,
        /// Its value (rad or m).
        value: f64,
        /// Its lower limit (rad or m).
        lower: f64,
        /// Its upper limit (rad or m).
        upper: f64,
    },
    /// The operator's input is NaN or infinite.
    NonFiniteInput,
    /// The operator's input exceeds the accepted range.
    InputOutOfRange {
        /// Its magnitude (N or deflection).
        magnitude: f64,
    },
    /// The scene is not the one the controller was built for: another robot (joint or
    /// link count, tool link), other tool capsules, other pair-search settings, or
    /// another number of meshes. Moved or replaced meshes of the same scene are not a mismatch (the pair
    /// search notices them, see [`crate::geometry`]).
    SceneMismatch,
    /// The scene's controller settings changed to values that do not validate.
    InvalidSettings,
    /// The pair search or the path query failed (non-finite pose).
    Geometry,
    /// The QP is infeasible even with the tip-direction constraint relaxed and the
    /// recovery demands given up (which only rounding can cause: `dq = 0` then meets
    /// every row).
    Infeasible,
    /// Every backend failed.
    Solver(QpError),
    /// The solution violates a linearised row beyond tolerance.
    LinearisedViolation {
        /// The row's constraint.
        row: RowKind,
        /// By how much, in the row's unit.
        amount: f64,
    },
    /// At `q + dq` the true geometry violates a margin beyond tolerance, even after the
    /// geometry retries and shortening the step to 1/64.
    TrueViolation {
        /// The mesh.
        mesh: u16,
        /// Slack after the step, m (negative: inside the margin).
        slack_m: f64,
    },
}

/// What a QP row stands for (for reports).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RowKind {
    /// The tip-direction constraint, eq. (5).
    TipDirection,
    /// The boundary constraint of the pair with this index in the step's pairs.
    Boundary(u16),
    /// Lower joint bound (position or velocity) of this joint.
    JointLower(u16),
    /// Upper joint bound (position or velocity) of this joint.
    JointUpper(u16),
    /// Slack `s >= 0`.
    SlackLower,
    /// Slack `s <= 0` (the strict attempt only).
    SlackUpper,
}

/// Which of the step's QPs produced `dq` (safety order 2): each is tried only when the
/// one before is infeasible.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Attempt {
    /// The paper's problem: the tip-direction row with zero slack; a tool inside its
    /// margin must move out (at most at the recovery speed), a joint outside its limits
    /// must move back (at most at its velocity limit).
    Strict,
    /// The tip-direction row relaxed by a penalised slack.
    SlackFree,
    /// The recovery demands given up as well: a tool inside its margin may stay, a
    /// joint outside its limits may stay; neither may go further out. `dq = 0` meets
    /// every row of this problem, so it is always feasible.
    RecoveryRelaxed,
}

/// What limited the motion of a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Limiter {
    /// Nothing: the tip moved as asked (or there was nothing to do).
    None,
    /// A boundary pair: which mesh, its clearance before the step.
    Boundary {
        /// Mesh index in the scene.
        mesh: u16,
        /// Capsule index.
        capsule: u16,
        /// Clearance before the step, m.
        clearance_m: f64,
    },
    /// A joint position or velocity limit.
    Joint {
        /// The joint.
        joint: u16,
    },
    /// The tip-direction constraint had to be relaxed (safety order 2), by more than
    /// [`super::RELAXATION_TOLERANCE`] of the step; its slack, m. The constraint that
    /// forced it is [`StepReport::binding`].
    TipDirectionRelaxed {
        /// The slack, m.
        slack_m: f64,
    },
    /// The tip cannot move along the desired direction at this configuration (the
    /// tip-direction row has no joint component: a kinematic singularity), so the
    /// relaxation was forced by the kinematics, not by a constraint.
    Singular,
    /// The step held still.
    Hold(HoldReason),
}

/// The result of one step.
#[derive(Clone, Debug)]
pub struct StepReport {
    /// The joint increment to command (zero when holding).
    pub dq: JointVector,
    /// What limited the motion.
    pub limiter: Limiter,
    /// The most binding boundary or joint constraint (`None` when no such row binds).
    /// Equals `limiter` except when the tip direction was relaxed or the step held:
    /// then it names the constraint that forced the relaxation (the row of the strict
    /// problem's infeasibility certificate with the largest weight, or else the most
    /// binding row of the relaxed solution).
    pub binding: Limiter,
    /// The QP that produced `dq` ([`Attempt::Strict`] when none ran).
    pub attempt: Attempt,
    /// When the strict problem was infeasible: the boundary and joint rows of its
    /// infeasibility certificate (the dense backend's), heaviest first (first
    /// `forcing_count`). Together with the tip-direction row and `s = 0` they admit no
    /// `dq`: these constraints forced the relaxation.
    pub forcing: [RowKind; MAX_FORCING],
    /// Number of [`StepReport::forcing`] rows.
    pub forcing_count: usize,
    /// Geometry retries of this step (step 6: solves again with rows for the pairs the
    /// linearisation missed).
    pub retries: usize,
    /// The fraction of the QP's step that was commanded: 1, or less when the true
    /// geometry at the full step still violated a margin after the geometry retries
    /// and a shortened step did not (`dq` is then that fraction of the QP's step).
    pub step_scale: f64,
    /// The operating state after the step.
    pub state: OperatingState,
    /// Distance from the tip to the path, m (NaN when unknown).
    pub tip_error_m: f64,
    /// The path projection of the tip (before the step), when computed.
    pub path: Option<PathProjection>,
    /// Desired tip displacement of this step, m, robot frame.
    pub dp_desired: Vector3<f64>,
    /// Contact pairs before the step (first `pair_count`).
    pub pairs: [ContactPair; MAX_STEP_PAIRS],
    /// Number of pairs.
    pub pair_count: usize,
    /// Whether each pair's constraint is active at the solution.
    pub pair_active: [bool; MAX_STEP_PAIRS],
    /// Pairs the search found but could not keep.
    pub pairs_dropped: usize,
    /// The backend that produced `dq` (None when no solve ran or all failed).
    pub solver: Option<QpBackend>,
    /// Solver iterations (all attempts).
    pub iterations: usize,
    /// Time spent in the solver(s), s.
    pub solve_time_s: f64,
    /// Time of the whole step, s.
    pub step_time_s: f64,
    /// Slack of the tip-direction constraint, m (0 unless relaxed by more than the
    /// tolerance).
    pub slack_m: f64,
    /// Smallest slack over all pairs after the step (true geometry), m.
    pub min_slack_after_m: f64,
}

fn empty_pair() -> ContactPair {
    ContactPair {
        capsule: 0,
        sub_segment: 0,
        mesh: 0,
        triangle: 0,
        p_tool_robot: Point3::origin(),
        p_tool_tool: Point3::origin(),
        p_surface_robot: Point3::origin(),
        normal_robot: Vector3::zeros(),
        axis_distance_m: 0.0,
        clearance_m: 0.0,
        slack_m: 0.0,
    }
}

impl StepReport {
    pub(super) fn new() -> Self {
        Self {
            dq: JointVector::zeros(),
            limiter: Limiter::None,
            binding: Limiter::None,
            attempt: Attempt::Strict,
            forcing: [RowKind::SlackLower; MAX_FORCING],
            forcing_count: 0,
            retries: 0,
            step_scale: 1.0,
            state: OperatingState::Enabled,
            tip_error_m: f64::NAN,
            path: None,
            dp_desired: Vector3::zeros(),
            pairs: [empty_pair(); MAX_STEP_PAIRS],
            pair_count: 0,
            pair_active: [false; MAX_STEP_PAIRS],
            pairs_dropped: 0,
            solver: None,
            iterations: 0,
            solve_time_s: 0.0,
            step_time_s: 0.0,
            slack_m: 0.0,
            min_slack_after_m: f64::INFINITY,
        }
    }

    /// Clears what a step fills (keeps the buffers).
    pub(super) fn clear(&mut self) {
        self.dq = JointVector::zeros();
        self.limiter = Limiter::None;
        self.binding = Limiter::None;
        self.attempt = Attempt::Strict;
        self.forcing_count = 0;
        self.retries = 0;
        self.step_scale = 1.0;
        self.tip_error_m = f64::NAN;
        self.path = None;
        self.dp_desired = Vector3::zeros();
        self.pair_count = 0;
        self.pairs_dropped = 0;
        self.solver = None;
        self.iterations = 0;
        self.solve_time_s = 0.0;
        self.slack_m = 0.0;
        self.min_slack_after_m = f64::INFINITY;
    }

    /// The pairs of this step.
    pub fn pairs(&self) -> &[ContactPair] {
        &self.pairs[..self.pair_count]
    }

    /// The rows that forced the relaxation of the tip direction (see
    /// [`StepReport::forcing`]).
    pub fn forcing_rows(&self) -> &[RowKind] {
        &self.forcing[..self.forcing_count]
    }
}

/// Set-up error of the controller.
#[derive(Debug, thiserror::Error)]
pub enum ControllerSetupError {
    /// The scene's settings are out of range.
    #[error("controller settings: {0}")]
    Settings(#[from] crate::scene::SettingsFieldError),
    /// The pair search could not be set up.
    #[error("pair search: {0}")]
    Pairs(#[from] crate::geometry::PairSearchSetupError),
    /// The scene asks for more pairs than a step can hold.
    #[error("pairs.max_pairs = {0} exceeds the controller's {MAX_STEP_PAIRS}")]
    TooManyPairs(usize),
    /// The robot has more joints than the QP can hold.
    #[error("the robot has {0} joints; the controller supports at most {MAX_DOF}")]
    TooManyJoints(usize),
    /// A joint of `q` has no positive finite velocity limit (the URDF writes 0 or none,
    /// and no override gives one): the QP bounds each joint step by `velocity * dt`,
    /// which needs one. `+inf` (no limit) is refused too: it would leave the joint's
    /// step unbounded.
    #[error(
        "joint '{joint}' has no usable velocity limit (velocity = {value}): the controller bounds every joint step by velocity * dt; give a positive velocity limit in the URDF or as `robot.joint_limits.{joint}.velocity` in the scene"
    )]
    NoVelocityLimit {
        /// The joint's URDF name.
        joint: String,
        /// Its velocity limit (rad/s or m/s): 0, `inf` (not given), or not finite.
        value: f64,
    },
    /// `controller.linearisation_tolerance` is not above `pairs.tolerance`: the check
    /// of every step compares slacks that the pair search certifies only to its
    /// tolerance, so a smaller linearisation tolerance would reject steps for the
    /// certificate's slack alone.
    #[error(
        "controller.linearisation_tolerance = {linearisation_m} m must exceed pairs.tolerance = {pairs_m} m (the step check compares slacks certified to the pair tolerance)"
    )]
    ToleranceBelowPairs {
        /// The linearisation tolerance, m.
        linearisation_m: f64,
        /// The pair search's absolute tolerance, m.
        pairs_m: f64,
    },
    /// The Clarabel backend could not be set up.
    #[error("Clarabel: {0}")]
    Clarabel(#[from] crate::qp::ClarabelSetupError),
}
