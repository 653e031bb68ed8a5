//! The control cycle: from the joint values and the operator's input to the joint
//! increment `dq` (paper section II.C, eq. 5-11), on a workspace built once.
//!
//! # One step
//!
//! 1. Validate the input: finite, bounded, the robot enabled. Otherwise hold (`dq = 0`)
//!    and report why (safety order 1).
//! 2. Kinematics: FK, the tip Jacobian; the tool-shaft contact pairs (`find_pairs`); the
//!    closest point on the path.
//! 3. Guidance (eq. 3, 4): the desired tip velocity; `ΔP_tip-des = (v Δt, 0)`.
//! 4. Assemble the QP in `x = (dq, s)`:
//!    * objective (eq. 10): `|W_tip (J_tip dq - ΔP_des)|² + Σ_k |w_k J_k dq|² +
//!      |w_joints dq|² + w_s² s² + ρ s`, with `W_tip = diag(w_tip I₃, w_tip_angular I₃)`;
//!    * tip direction (eq. 5, 6), normalised: `d̂ᵀ J_tip,lin dq + s ≥ (1 - ε)|ΔP_des|`
//!      (only when the input asks for motion);
//!    * boundary (eq. 7, 8) per pair: `n_bᵀ J_k dq ≥ r + margin + ε_b - d_axis`; a pair
//!      already inside its margin must instead move out at `recovery_speed` at most
//!      (never further in);
//!    * joint positions (eq. 9) and velocities: `max(q_min - q, -v Δt) ≤ dq ≤
//!      min(q_max - q, v Δt)`;
//!    * the slack: `s ≥ 0`, and `s ≤ 0` in the first attempt.
//! 5. Solve with the primary backend (the dense solver by default); a backend failure
//!    (not infeasibility) retries with the fallback (Clarabel). Infeasible: solve again
//!    with the slack free (safety order 2). Still infeasible: hold.
//! 6. Verify the result against the linearised rows and against the true geometry at
//!    `q + dq` (FK and the pair search again). From outside the margin a step may end
//!    at most `linearisation_tolerance` inside it; from inside, never further in. A
//!    true violation the linearisation missed (a surface point that was not the
//!    closest of its sub-segment at `q`) is solved again with the pairs inside their
//!    margin after the step added as rows linearised at `q` (at most twice); a
//!    violation that remains holds and reports the constraint (safety order 3).
//! 7. Count faulty cycles; `fault_limit` in a row puts the controller in FAULT until a
//!    client re-enables it (safety order 4).
//!
//! Nothing allocates after [`Controller::new`] with the dense backend (the integration
//! test `alloc` proves it); Clarabel, when used, allocates once per solve.

use std::time::Instant;

use nalgebra::{Point3, Vector3};

use crate::geometry::{ContactPair, PairSearchError, PairSearchWorkspace, find_pairs};
use crate::guidance::{GuidanceInput, GuidanceSettings, desired_tip_velocity};
use crate::path::{PathProjection, PathTracker};
use crate::qp::{
    ClarabelQpSolver, DenseQpSolver, MAX_QP_ROWS, MAX_QP_VARS, QpError, QpProblem, QpSolution,
    QpSolver,
};
use crate::robot::{JointVector, KinematicsWorkspace, MAX_DOF, PointJacobian, TipJacobian};
use crate::scene::{ControllerSettings, Scene};

/// Most contact pairs a step reports (and constrains).
pub const MAX_STEP_PAIRS: usize = 64;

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

/// Options of [`Controller::new`].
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
        /// The joint.
        joint: usize,
    },
    /// The operator's input is NaN or infinite.
    NonFiniteInput,
    /// The operator's input exceeds the accepted range.
    InputOutOfRange {
        /// Its magnitude (N or deflection).
        magnitude: f64,
    },
    /// The pair search or the path query failed (non-finite pose).
    Geometry,
    /// The QP is infeasible even with the tip-direction constraint relaxed.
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
    /// At `q + dq` the true geometry violates a margin beyond tolerance.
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
    /// Slack `s <= 0` (first attempt only).
    SlackUpper,
}

/// What limited the motion of a step (the most binding active constraint).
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
    /// The tip-direction constraint had to be relaxed (safety order 2); its slack, m.
    TipDirectionRelaxed {
        /// The slack, m.
        slack_m: f64,
    },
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
    /// The most binding boundary or joint constraint at the solution (`None` when no
    /// such row is active). Equals `limiter` except when the tip direction was relaxed
    /// or the step held: then it names the constraint that forced the relaxation.
    pub binding: Limiter,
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
    /// Solver iterations (both attempts).
    pub iterations: usize,
    /// Time spent in the solver(s), s.
    pub solve_time_s: f64,
    /// Time of the whole step, s.
    pub step_time_s: f64,
    /// Slack of the tip-direction constraint, m (0 unless relaxed).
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
    fn new() -> Self {
        Self {
            dq: JointVector::zeros(),
            limiter: Limiter::None,
            binding: Limiter::None,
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

    /// The pairs of this step.
    pub fn pairs(&self) -> &[ContactPair] {
        &self.pairs[..self.pair_count]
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
    /// The Clarabel backend could not be set up.
    #[error("Clarabel: {0}")]
    Clarabel(#[from] crate::qp::ClarabelSetupError),
}

/// The controller: workspace, solvers and state, built once per scene.
pub struct Controller {
    settings: ControllerSettings,
    options: ControllerOptions,
    n: usize,
    m_max: usize,
    kin: KinematicsWorkspace,
    kin_check: KinematicsWorkspace,
    pairs: PairSearchWorkspace,
    pairs_check: PairSearchWorkspace,
    tracker: PathTracker,
    problem: QpProblem,
    rows: [RowKind; MAX_QP_ROWS],
    dense: DenseQpSolver,
    clarabel: Option<ClarabelQpSolver>,
    solution: QpSolution,
    jt: TipJacobian,
    jp: PointJacobian,
    report: StepReport,
    state: OperatingState,
    faults: u32,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("options", &self.options)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

/// Re-solves after a true-geometry violation, each adding the pairs the
/// linearisation missed (step 6).
const GEOMETRY_RETRIES: usize = 2;

/// Most boundary rows the retries of one step add.
const MAX_RETRY_ROWS: usize = 8;

/// Rows the controller can need: tip direction, pairs, 2 per joint, 2 slack rows, and
/// the rows the geometry retries add.
fn max_rows(n: usize, max_pairs: usize) -> usize {
    1 + max_pairs + 2 * n + 2 + MAX_RETRY_ROWS
}

impl Controller {
    /// Builds the workspace and the solvers for `scene`.
    pub fn new(scene: &Scene, options: ControllerOptions) -> Result<Self, ControllerSetupError> {
        scene.controller.validate()?;
        let v_max = scene.robot.velocity_limits();
        if let Some((i, j)) = (scene.robot.joints().iter().enumerate())
            .find(|&(i, _)| !(v_max[i].is_finite() && v_max[i] > 0.0))
        {
            return Err(ControllerSetupError::NoVelocityLimit {
                joint: j.name.clone(),
                value: v_max[i],
            });
        }
        let n = scene.robot.dof();
        if n + 1 > MAX_QP_VARS {
            return Err(ControllerSetupError::TooManyJoints(n));
        }
        if scene.pairs.max_pairs > MAX_STEP_PAIRS {
            return Err(ControllerSetupError::TooManyPairs(scene.pairs.max_pairs));
        }
        let m_max = max_rows(n, scene.pairs.max_pairs);
        let needs_clarabel = options.backend == QpBackend::Clarabel || options.fallback;
        let clarabel = if needs_clarabel {
            Some(ClarabelQpSolver::new(n + 1, m_max)?)
        } else {
            None
        };
        Ok(Self {
            settings: scene.controller,
            options,
            n,
            m_max,
            kin: KinematicsWorkspace::new(&scene.robot),
            kin_check: KinematicsWorkspace::new(&scene.robot),
            pairs: scene.pair_workspace()?,
            pairs_check: scene.pair_workspace()?,
            tracker: PathTracker::new(&scene.path, scene.tracker.clone()),
            problem: QpProblem::new(n + 1),
            rows: [RowKind::SlackLower; MAX_QP_ROWS],
            dense: DenseQpSolver::new(n + 1, m_max),
            clarabel,
            solution: QpSolution::default(),
            jt: TipJacobian::zeros(),
            jp: PointJacobian::zeros(),
            report: StepReport::new(),
            state: OperatingState::Enabled,
            faults: 0,
        })
    }

    /// The operating state.
    pub fn state(&self) -> OperatingState {
        self.state
    }

    /// Enables motion (also clears FAULT and the fault count).
    pub fn enable(&mut self) {
        self.state = OperatingState::Enabled;
        self.faults = 0;
    }

    /// Disables motion: every step holds.
    pub fn disable(&mut self) {
        self.state = OperatingState::Disabled;
    }

    /// The last step's report.
    pub fn report(&self) -> &StepReport {
        &self.report
    }

    /// The QP of the last step that got as far as assembling one (for inspection,
    /// logging and cross-checks of the backends).
    pub fn last_problem(&self) -> &QpProblem {
        &self.problem
    }

    /// The kind of each row of [`Controller::last_problem`] (first `m`).
    pub fn last_row_kinds(&self) -> &[RowKind] {
        &self.rows[..self.problem.m]
    }

    /// Forgets the path tracker's warm start and the solvers' active sets (after a jump
    /// of the robot, e.g. a new session).
    pub fn reset(&mut self) {
        self.tracker.reset();
        self.dense.reset();
        if let Some(c) = &mut self.clarabel {
            c.reset();
        }
    }

    /// One control cycle at joint values `q` with the operator's `input`; `scene` must
    /// be the scene the controller was built for. Returns the report (also kept in
    /// [`Controller::report`]). Never panics on bad input; never allocates with the
    /// dense backend.
    pub fn step(&mut self, scene: &Scene, q: &JointVector, input: &OperatorInput) -> &StepReport {
        let t0 = Instant::now();
        let r = &mut self.report;
        r.dq = JointVector::zeros();
        r.limiter = Limiter::None;
        r.binding = Limiter::None;
        r.tip_error_m = f64::NAN;
        r.path = None;
        r.dp_desired = Vector3::zeros();
        r.pair_count = 0;
        r.pairs_dropped = 0;
        r.solver = None;
        r.iterations = 0;
        r.solve_time_s = 0.0;
        r.slack_m = 0.0;
        r.min_slack_after_m = f64::INFINITY;
        let outcome = self.step_inner(scene, q, input);
        let fault = match outcome {
            Ok(()) => false,
            Err(reason) => {
                self.report.dq = JointVector::zeros();
                self.report.limiter = Limiter::Hold(reason);
                !matches!(
                    reason,
                    HoldReason::NoInput | HoldReason::Disabled | HoldReason::Fault
                )
            }
        };
        if fault {
            self.faults = self.faults.saturating_add(1);
            if self.faults >= self.settings.fault_limit {
                self.state = OperatingState::Fault;
            }
        } else if matches!(self.report.limiter, Limiter::Hold(_)) {
            // Holding on purpose neither adds nor clears faults.
        } else {
            self.faults = 0;
        }
        self.report.state = self.state;
        self.report.step_time_s = t0.elapsed().as_secs_f64();
        &self.report
    }

    fn step_inner(
        &mut self,
        scene: &Scene,
        q: &JointVector,
        input: &OperatorInput,
    ) -> Result<(), HoldReason> {
        let n = self.n;
        let s = self.settings;
        let robot = &scene.robot;
        // 1. Input.
        if let Some(joint) = (0..n).find(|&i| !q[i].is_finite()) {
            return Err(HoldReason::NonFiniteJoint { joint });
        }
        let (f_tool, gain) = match input {
            OperatorInput::Hold => (Vector3::zeros(), 0.0),
            OperatorInput::HandsOn { force_tool_n } => (*force_tool_n, s.admittance_gain),
            OperatorInput::Teleop { deflection_tool } => (*deflection_tool, s.teleop_gain),
        };
        if !f_tool.iter().all(|v| v.is_finite()) {
            return Err(HoldReason::NonFiniteInput);
        }
        let limit = match input {
            OperatorInput::Teleop { .. } => 3f64.sqrt(),
            _ => s.max_force,
        };
        if f_tool.norm() > limit {
            return Err(HoldReason::InputOutOfRange {
                magnitude: f_tool.norm(),
            });
        }
        // 2. Kinematics, pairs, path (also computed while holding, for the report).
        robot
            .forward_kinematics(&mut self.kin, q)
            .map_err(|_| HoldReason::NonFiniteJoint { joint: 0 })?;
        let pose = *self.kin.tool_pose();
        let count = find_pairs(
            &scene.anatomy,
            &scene.tool,
            &scene.pairs,
            &pose,
            &mut self.pairs,
        )
        .map_err(|_: PairSearchError| HoldReason::Geometry)?;
        let count = count.min(MAX_STEP_PAIRS);
        self.report.pairs[..count].copy_from_slice(&self.pairs.pairs()[..count]);
        self.report.pair_count = count;
        self.report.pairs_dropped = self.pairs.dropped();
        self.report.pair_active[..count]
            .iter_mut()
            .for_each(|a| *a = false);
        let tip: Point3<f64> = pose.translation.vector.into();
        let proj = self
            .tracker
            .project(&scene.path, &tip)
            .map_err(|_| HoldReason::Geometry)?;
        self.report.path = Some(proj);
        self.report.tip_error_m = proj.distance_m;
        match self.state {
            OperatingState::Enabled => {}
            OperatingState::Disabled => return Err(HoldReason::Disabled),
            OperatingState::Fault => return Err(HoldReason::Fault),
        }
        if gain == 0.0 || f_tool.norm() == 0.0 {
            return Err(HoldReason::NoInput);
        }

        // 3. Guidance.
        let dt = 1.0 / s.rate_hz;
        let g = GuidanceSettings {
            gain,
            k_d: s.k_d,
            k_r: s.k_r,
            length_scale_m: 1e-3,
        };
        let f_robot = GuidanceInput::rotate(&f_tool, &pose.rotation);
        let out =
            desired_tip_velocity(&g, &f_robot, &proj).map_err(|_| HoldReason::NonFiniteInput)?;
        let dp = out.v_tip_desired * dt;
        self.report.dp_desired = dp;

        // 4. The QP.
        robot.tip_jacobian(&self.kin, &mut self.jt);
        let nv = n + 1; // dq and the slack
        let p = &mut self.problem;
        p.h = crate::qp::QpHessian::zeros();
        p.g = crate::qp::QpVector::zeros();
        p.clear_rows();
        // Tip objective: rows 0..3 linear (weight w_tip), 3..6 angular.
        for row in 0..6 {
            let w = if row < 3 { s.w_tip } else { s.w_tip_angular };
            let target = if row < 3 { dp[row] } else { 0.0 };
            let w2 = w * w;
            for i in 0..n {
                let ji = self.jt[(row, i)];
                p.g[i] -= w2 * ji * target;
                for j in 0..n {
                    p.h[(i, j)] += w2 * ji * self.jt[(row, j)];
                }
            }
        }
        // Joint-motion objective, eq. (9), and the slack's penalty.
        for i in 0..n {
            p.h[(i, i)] += s.w_joints * s.w_joints;
        }
        p.h[(n, n)] = s.w_slack * s.w_slack;
        p.g[n] = s.slack_linear_penalty;
        let mut row = [0.0; MAX_QP_VARS];
        // Tip direction, eq. (5)/(6), normalised by |ΔP_des|.
        let dp_norm = dp.norm();
        if dp_norm > 0.0 {
            let d = dp / dp_norm;
            for i in 0..n {
                row[i] = (0..3).map(|k| d[k] * self.jt[(k, i)]).sum();
            }
            row[n] = 1.0;
            if let Some(k) = p.push_row(&row[..nv], (1.0 - s.tip_direction_eps) * dp_norm) {
                self.rows[k] = RowKind::TipDirection;
            }
        }
        // Boundary constraints, eq. (7)/(8), and their objective.
        let wk2 = s.w_boundary * s.w_boundary;
        for (idx, pair) in self.pairs.pairs()[..count].iter().enumerate() {
            robot.point_jacobian(
                &self.kin,
                robot.tool_link(),
                &pair.p_tool_robot,
                &mut self.jp,
            );
            let nb = pair.normal_robot;
            for i in 0..n {
                row[i] = (0..3).map(|k| nb[k] * self.jp[(k, i)]).sum();
                for j in 0..n {
                    let jij: f64 = (0..3).map(|k| self.jp[(k, i)] * self.jp[(k, j)]).sum();
                    p.h[(i, j)] += wk2 * jij;
                }
            }
            row[n] = 0.0;
            // Required axis-distance change: reach r + margin + eps from d_axis.
            let radius = pair.axis_distance_m - pair.clearance_m;
            let margin = pair.clearance_m - pair.slack_m;
            let need = radius + margin + s.boundary_eps - pair.axis_distance_m;
            let rhs = if need > 0.0 {
                // Inside the margin: move out, at most at the recovery speed.
                need.min(s.recovery_speed * dt)
            } else {
                need
            };
            if let Some(k) = p.push_row(&row[..nv], rhs) {
                self.rows[k] = RowKind::Boundary(idx as u16);
            }
        }
        // Joint position and velocity limits, eq. (9).
        for i in 0..n {
            let v = robot.velocity_limits()[i] * dt;
            let lo_pos = robot.lower_limits()[i] - q[i];
            let hi_pos = robot.upper_limits()[i] - q[i];
            let mut lo = lo_pos.max(-v);
            let mut hi = hi_pos.min(v);
            if lo > hi {
                // Outside the limits by more than a step: move back at full speed.
                if lo_pos > 0.0 {
                    lo = v.min(lo_pos);
                    hi = lo;
                } else {
                    hi = (-v).max(hi_pos);
                    lo = hi;
                }
            }
            row[..nv].iter_mut().for_each(|x| *x = 0.0);
            row[i] = 1.0;
            if let Some(k) = p.push_row(&row[..nv], lo) {
                self.rows[k] = RowKind::JointLower(i as u16);
            }
            row[i] = -1.0;
            if let Some(k) = p.push_row(&row[..nv], -hi) {
                self.rows[k] = RowKind::JointUpper(i as u16);
            }
            row[i] = 0.0;
        }
        // Slack bounds: s >= 0, and s <= 0 in the first attempt.
        row[..nv].iter_mut().for_each(|x| *x = 0.0);
        row[n] = 1.0;
        if let Some(k) = p.push_row(&row[..nv], 0.0) {
            self.rows[k] = RowKind::SlackLower;
        }
        row[n] = -1.0;
        let slack_upper = p.push_row(&row[..nv], 0.0);
        if let Some(k) = slack_upper {
            self.rows[k] = RowKind::SlackUpper;
        }

        // 5. Solve; relax the tip direction if infeasible. 6. Verify: linearised rows,
        // then the true geometry at q + dq. A true violation the linearisation missed
        // (a surface point that was not the closest of its sub-segment at q, e.g. the
        // other side of a crease) adds that pair's row, linearised at q, and solves
        // again, at most `GEOMETRY_RETRIES` times; then it holds.
        let worst_before = self.pairs.pairs()[..count]
            .iter()
            .map(|p| p.slack_m)
            .fold(f64::INFINITY, f64::min);
        let mut relaxed = false;
        let mut retries = 0;
        let mut count = count;
        let (x, dq) = loop {
            let t_solve = Instant::now();
            let mut result = self.solve_once();
            if result == Err(QpError::Infeasible) && !relaxed {
                if let Some(k) = slack_upper {
                    // Free the slack: s <= large (on the scale of the step).
                    self.problem.b[k] = -(dp_norm * 10.0 + 1.0);
                }
                relaxed = true;
                result = self.solve_once();
            }
            self.report.solve_time_s += t_solve.elapsed().as_secs_f64();
            match result {
                Ok(backend) => self.report.solver = Some(backend),
                Err(QpError::Infeasible) => return Err(HoldReason::Infeasible),
                Err(e) => return Err(HoldReason::Solver(e)),
            }
            let x = self.solution.x;
            let (viol, worst) = self.problem.max_violation(&x);
            if let Some(k) = worst {
                let scale = self.problem.b[k].abs().max(1e-9);
                if viol > 1e-6 * scale + 1e-12 {
                    return Err(HoldReason::LinearisedViolation {
                        row: self.rows[k],
                        amount: viol,
                    });
                }
            }
            let mut dq = JointVector::zeros();
            for i in 0..n {
                dq[i] = x[i];
            }
            let q_new = q + dq;
            robot
                .forward_kinematics(&mut self.kin_check, &q_new)
                .map_err(|_| HoldReason::Geometry)?;
            let pose_new = *self.kin_check.tool_pose();
            find_pairs(
                &scene.anatomy,
                &scene.tool,
                &scene.pairs,
                &pose_new,
                &mut self.pairs_check,
            )
            .map_err(|_| HoldReason::Geometry)?;
            let mut min_after = f64::INFINITY;
            let mut min_mesh = 0;
            for p in self.pairs_check.pairs() {
                if p.slack_m < min_after {
                    min_after = p.slack_m;
                    min_mesh = p.mesh;
                }
            }
            self.report.min_slack_after_m = min_after;
            // From outside the margin, the linearisation error may take the tool at
            // most `linearisation_tolerance` into it; a tool already inside may not go
            // further in. (Allowing the tolerance below `min(worst_before, 0)` on every
            // step let the slack ratchet down by up to the tolerance per step, e.g.
            // while the constraints chattered between two triangles of a crease.)
            let allowed = if worst_before < 0.0 {
                worst_before
            } else {
                -s.linearisation_tolerance
            };
            if min_after >= allowed {
                break (x, dq);
            }
            let violation = HoldReason::TrueViolation {
                mesh: min_mesh,
                slack_m: min_after,
            };
            if retries == GEOMETRY_RETRIES {
                return Err(violation);
            }
            retries += 1;
            // Add every pair inside its margin after the step, as a plane through its
            // surface point, linearised at q.
            let mut added = 0;
            for pc in self.pairs_check.pairs() {
                if pc.slack_m >= 0.0 || count >= MAX_STEP_PAIRS || self.problem.m >= self.m_max {
                    continue;
                }
                let p_q = pose * pc.p_tool_tool;
                robot.point_jacobian(&self.kin, robot.tool_link(), &p_q, &mut self.jp);
                let nb = pc.normal_robot;
                let d_q = nb.dot(&(p_q - pc.p_surface_robot));
                let radius = pc.axis_distance_m - pc.clearance_m;
                let margin = pc.clearance_m - pc.slack_m;
                let need = radius + margin + s.boundary_eps - d_q;
                let rhs = if need > 0.0 {
                    need.min(s.recovery_speed * dt)
                } else {
                    need
                };
                for i in 0..n {
                    row[i] = (0..3).map(|k| nb[k] * self.jp[(k, i)]).sum();
                }
                row[n] = 0.0;
                let Some(k) = self.problem.push_row(&row[..nv], rhs) else {
                    break;
                };
                self.rows[k] = RowKind::Boundary(count as u16);
                self.report.pairs[count] = ContactPair {
                    p_tool_robot: p_q,
                    axis_distance_m: d_q,
                    clearance_m: d_q - radius,
                    slack_m: d_q - radius - margin,
                    ..*pc
                };
                self.report.pair_active[count] = false;
                count += 1;
                added += 1;
            }
            self.report.pair_count = count;
            if added == 0 {
                return Err(violation);
            }
        };

        // Report: dq, slack, active pairs, the limiter.
        self.report.dq = dq;
        self.report.slack_m = x[n].max(0.0);
        let mut limiter = Limiter::None;
        let mut best_mult = 0.0;
        for a in 0..self.solution.active_count {
            let k = self.solution.active[a] as usize;
            let mult = self.solution.multipliers[a];
            let kind = self.rows[k];
            if let RowKind::Boundary(idx) = kind {
                self.report.pair_active[idx as usize] = true;
            }
            if mult > best_mult {
                let l = match kind {
                    RowKind::Boundary(idx) => {
                        let pr = &self.report.pairs[idx as usize];
                        Some(Limiter::Boundary {
                            mesh: pr.mesh,
                            capsule: pr.capsule,
                            clearance_m: pr.clearance_m,
                        })
                    }
                    RowKind::JointLower(j) | RowKind::JointUpper(j) => {
                        Some(Limiter::Joint { joint: j })
                    }
                    _ => None,
                };
                if let Some(l) = l {
                    limiter = l;
                    best_mult = mult;
                }
            }
        }
        self.report.binding = limiter;
        if self.report.slack_m > 0.0 {
            limiter = Limiter::TipDirectionRelaxed {
                slack_m: self.report.slack_m,
            };
        }
        self.report.limiter = limiter;
        Ok(())
    }

    /// Solves `self.problem` with the primary backend, falling back to the other one on
    /// a failure that is not infeasibility.
    fn solve_once(&mut self) -> Result<QpBackend, QpError> {
        let primary = self.options.backend;
        let first = self.solve_with(primary);
        match first {
            Ok(()) => {
                self.report.iterations += self.solution.iterations;
                Ok(primary)
            }
            Err(QpError::Infeasible) => Err(QpError::Infeasible),
            Err(e) if self.options.fallback => {
                let other = match primary {
                    QpBackend::Dense => QpBackend::Clarabel,
                    QpBackend::Clarabel => QpBackend::Dense,
                };
                self.solve_with(other)
                    .map(|()| {
                        self.report.iterations += self.solution.iterations;
                        other
                    })
                    .map_err(|e2| if e2 == QpError::Infeasible { e2 } else { e })
            }
            Err(e) => Err(e),
        }
    }

    fn solve_with(&mut self, backend: QpBackend) -> Result<(), QpError> {
        match backend {
            QpBackend::Dense => self.dense.solve(&self.problem, &mut self.solution),
            QpBackend::Clarabel => match &mut self.clarabel {
                Some(c) => c.solve(&self.problem, &mut self.solution),
                None => Err(QpError::Numerical),
            },
        }
    }
}
