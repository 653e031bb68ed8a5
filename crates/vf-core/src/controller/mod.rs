//! The control cycle: from the joint values and the operator's input to the joint
//! increment `dq` (paper section II.C, eq. 5-11), on a workspace built once.
//!
//! # One step
//!
//! 1. **Input** ([`Controller::step`]): finite, within range, the scene the
//!    controller was built for, the robot enabled. Otherwise hold (`dq = 0`) and say
//!    why (safety order 1). A joint outside its limits by more than its whole range
//!    holds ([`HoldReason::JointOutOfRange`]); one slightly outside is recovered from.
//! 2. **Kinematics**: FK, the tip Jacobian; the tool-shaft contact pairs
//!    (`find_pairs`); the closest point on the path.
//! 3. **Guidance** (eq. 3, 4): the desired tip velocity; `ΔP_tip-des = (v Δt, 0)`.
//! 4. **The QP** (`problem.rs`) in `x = (dq, s)`:
//!    * objective (eq. 10): `|W_tip (J_tip dq - ΔP_des)|² + Σ_k |w_k J_k dq|² +
//!      |w_joints dq|² + w_s² s² + ρ s`, with `W_tip = diag(w_tip I₃, w_tip_angular I₃)`;
//!    * tip direction (eq. 5, 6), normalised: `d̂ᵀ J_tip,lin dq + s ≥ (1 - ε)|ΔP_des|`;
//!    * boundary (eq. 7, 8) per pair: `n_bᵀ J_k dq ≥ r + margin + ε_b - d_axis`; a pair
//!      already inside its margin must instead move out at `recovery_speed` at most;
//!    * joint positions (eq. 9) and velocities: `max(q_min - q, -v Δt) ≤ dq ≤
//!      min(q_max - q, v Δt)`; a joint outside its limits must move back (at most
//!      `v Δt`);
//!    * the slack: `s ≥ 0`, and `s ≤ 0` in the first attempt.
//! 5. **Solve** (safety order 2), each attempt only if the one before is infeasible:
//!    [`Attempt::Strict`] (the paper's problem), [`Attempt::SlackFree`] (the tip
//!    direction relaxed by the penalised slack), [`Attempt::RecoveryRelaxed`] (the
//!    recovery demands given up too: a tool inside its margin, or a joint outside its
//!    limits, may stay but not go further out; `dq = 0` meets every row, so this one is
//!    always feasible). A backend failure that is not infeasibility retries with the
//!    fallback backend (Clarabel).
//! 6. **Verify** (`verify.rs`, safety order 3): against the linearised rows, then the
//!    true geometry at `q + dq` (FK and the pair search again). A true violation the
//!    linearisation missed (a surface point that was not the closest of its
//!    sub-segment at `q`) adds the pairs inside their margin after the step as rows
//!    linearised at `q` and solves again (up to [`GEOMETRY_RETRIES`] times); when that
//!    does not settle it, the step is halved until the true geometry allows it (up to
//!    [`STEP_HALVINGS`] times) before it holds.
//! 7. **Report** (`limiter.rs`): the limiter, the constraint that bound or forced a
//!    relaxation, the attempt, the active pairs. Count faulty cycles; `fault_limit`
//!    in a row put the controller in FAULT until a client re-enables it (safety
//!    order 4).
//!
//! Nothing allocates after [`Controller::new`] with the dense backend (the integration
//! test `alloc` proves it); Clarabel, when used, allocates once per solve.
//!
//! # Decisions
//!
//! * **Three attempts, not two.** With a tool inside its margin (whose row demands
//!   motion out) and a joint outside its limits (whose rows demand motion back), the
//!   demands can contradict each other and the tip direction: the first version held
//!   `Infeasible` forever in that state. Recovery is a wish, not a safety rule: the
//!   safety rule is "never further out", which `dq = 0` meets. So the last attempt
//!   keeps only that rule, and the robot can always move along whatever the rows
//!   allow.
//! * **A truthful limiter.** The first version reported "tip direction relaxed"
//!   whenever the slack came out positive, and the slack of the strict problem is only
//!   zero to rounding (`2e-25` m); and it named no constraint when the certificate of
//!   the conflict was not among the relaxed solution's active rows. Now relaxed means
//!   the strict problem was infeasible and the slack exceeds
//!   [`RELAXATION_TOLERANCE`] of the step, and the constraint named is the one
//!   weighing most in the infeasibility certificate (`limiter.rs`).
//! * **Shortening instead of holding.** Near a faceted bump the closest triangle can
//!   change on every retry (seen on TRIDENT with `k_r = 1`: three triangles in a row,
//!   the last retry still 0.8 µm too deep); the first version then held and, the
//!   operator pushing on, faulted. Every fraction of a verified direction meets the
//!   relaxed rows, so halving the step is safe and the true geometry decides it.
//! * **The scene is read every step, and checked.** The controller keeps taking
//!   `&Scene` (the daemon owns the scene and may re-register it between cycles): moved
//!   or replaced meshes and paths are noticed by the pair search and the path tracker
//!   (generation stamps), changed controller settings are validated and adopted, and a
//!   scene of another shape (robot, tool, pair settings, mesh count) holds with
//!   [`HoldReason::SceneMismatch`].
//! * **The rotation weight.** The paper's `ΔP_tip-des` asks for no rotation, with
//!   per-component weights. A remote-centre-of-motion robot must rotate the shaft to
//!   move the tip, so rotation cannot cost as much as translation in SI units.
//!   `w_tip_angular` (default 0.005 m/rad) keeps the tool from spinning freely while
//!   letting it pivot.

mod limiter;
mod problem;
mod types;
mod verify;

use std::time::Instant;

use nalgebra::{Point3, Vector3};

pub use types::{
    Attempt, ControllerOptions, ControllerSetupError, HoldReason, Limiter, MAX_FORCING,
    MAX_STEP_PAIRS, OperatingState, OperatorInput, QpBackend, RowKind, StepReport,
};

use crate::geometry::{PairSearchError, PairSearchSettings, PairSearchWorkspace, find_pairs};
use crate::guidance::{GuidanceInput, GuidanceSettings, desired_tip_velocity};
use crate::path::PathTracker;
use crate::qp::{
    ClarabelQpSolver, DenseQpSolver, MAX_QP_VARS, QpError, QpProblem, QpSolution, QpSolver,
};
use crate::robot::{JointVector, KinematicsWorkspace, PointJacobian, TipJacobian};
use crate::scene::{ControllerSettings, Scene};
use problem::RowTable;
use verify::Verified;

/// Re-solves after a true-geometry violation, each adding the pairs the linearisation
/// missed (step 6).
pub const GEOMETRY_RETRIES: usize = 8;

/// Halvings of a step whose true geometry still violates a margin after the retries
/// (step 6): down to 1/64 of it before the step holds.
pub const STEP_HALVINGS: usize = 6;

/// The tip direction is reported relaxed only when its slack exceeds this fraction of
/// `|ΔP_des|` (dimensionless; 20 pm of a 20 µm step).
pub const RELAXATION_TOLERANCE: f64 = 1e-6;

/// Most boundary rows the retries of one step add.
const MAX_RETRY_ROWS: usize = 16;

/// Rows the controller can need: tip direction, pairs, 2 per joint, 2 slack rows, and
/// the rows the geometry retries add.
fn max_rows(n: usize, max_pairs: usize) -> usize {
    1 + max_pairs + 2 * n + 2 + MAX_RETRY_ROWS
}

/// The hold reason of a pair-search failure.
fn pair_error(e: PairSearchError) -> HoldReason {
    match e {
        PairSearchError::WorkspaceMismatch => HoldReason::SceneMismatch,
        _ => HoldReason::Geometry,
    }
}

/// The controller: workspace, solvers and state, built once per scene.
pub struct Controller {
    settings: ControllerSettings,
    pair_settings: PairSearchSettings,
    options: ControllerOptions,
    n: usize,
    m_max: usize,
    kin: KinematicsWorkspace,
    kin_check: KinematicsWorkspace,
    pairs: PairSearchWorkspace,
    pairs_check: PairSearchWorkspace,
    tracker: PathTracker,
    problem: QpProblem,
    rows: RowTable,
    dense: DenseQpSolver,
    clarabel: Option<ClarabelQpSolver>,
    solution: QpSolution,
    jt: TipJacobian,
    jp: PointJacobian,
    report: StepReport,
    state: OperatingState,
    faults: u32,
    /// The strict problem's row that forced the relaxation (from the certificate).
    relaxation_cause: Option<usize>,
    /// Rows added by the geometry retries in this step.
    retry_rows: usize,
    /// Geometry retries allowed per step ([`GEOMETRY_RETRIES`] by default).
    geometry_retries: usize,
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("options", &self.options)
            .field("state", &self.state)
            .finish_non_exhaustive()
    }
}

impl Controller {
    /// Builds the workspace and the solvers for `scene`.
    pub fn new(scene: &Scene, options: ControllerOptions) -> Result<Self, ControllerSetupError> {
        scene.controller.validate()?;
        if scene.controller.linearisation_tolerance <= scene.pairs.tolerance_m {
            return Err(ControllerSetupError::ToleranceBelowPairs {
                linearisation_m: scene.controller.linearisation_tolerance,
                pairs_m: scene.pairs.tolerance_m,
            });
        }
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
            pair_settings: scene.pairs.clone(),
            options,
            n,
            m_max,
            kin: KinematicsWorkspace::new(&scene.robot),
            kin_check: KinematicsWorkspace::new(&scene.robot),
            pairs: scene.pair_workspace()?,
            pairs_check: scene.pair_workspace()?,
            tracker: PathTracker::new(&scene.path, scene.tracker.clone()),
            problem: QpProblem::new(n + 1),
            rows: RowTable::new(),
            dense: DenseQpSolver::new(n + 1, m_max),
            clarabel,
            solution: QpSolution::default(),
            jt: TipJacobian::zeros(),
            jp: PointJacobian::zeros(),
            report: StepReport::new(),
            state: OperatingState::Enabled,
            faults: 0,
            relaxation_cause: None,
            retry_rows: 0,
            geometry_retries: GEOMETRY_RETRIES,
        })
    }

    /// Sets how many geometry retries a step may make (default [`GEOMETRY_RETRIES`]);
    /// with fewer, more steps are shortened instead (step 6). For tests and tuning.
    pub fn set_geometry_retries(&mut self, retries: usize) {
        self.geometry_retries = retries;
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

    /// The settings in use (the scene's, as last adopted).
    pub fn settings(&self) -> &ControllerSettings {
        &self.settings
    }

    /// The QP of the last step that got as far as assembling one, as its last attempt
    /// saw it (for inspection, logging and cross-checks of the backends).
    pub fn last_problem(&self) -> &QpProblem {
        &self.problem
    }

    /// The kind of each row of [`Controller::last_problem`] (first `m`).
    pub fn last_row_kinds(&self) -> &[RowKind] {
        &self.rows.kind[..self.problem.m]
    }

    /// The last step's QP as `attempt` saw it (with every row the step assembled,
    /// including those its geometry retries added), written into `out`: the strict
    /// problem of a step that had to relax, for example, to check the verdict with
    /// another solver. Returns the row kinds of `out`.
    pub fn last_problem_as(&self, attempt: Attempt, out: &mut QpProblem) -> &[RowKind] {
        out.clone_from(&self.problem);
        let t = &self.rows;
        let rhs = if attempt == Attempt::RecoveryRelaxed {
            &t.relaxed
        } else {
            &t.forced
        };
        out.b[..t.total].copy_from_slice(&rhs[..t.total]);
        out.m = t.total - usize::from(attempt != Attempt::Strict && t.slack_upper);
        &t.kind[..out.m]
    }

    /// Number of joints of the controller's robot.
    pub fn dof(&self) -> usize {
        self.n
    }

    /// The dense solver's warm-start rows (for replaying a captured solve).
    pub fn dense_warm_start_rows(&self) -> &[u16] {
        self.dense.warm_start_rows()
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
    /// be the scene the controller was built for (its meshes and path may have moved,
    /// its controller settings may have changed; see the module docs). Returns the
    /// report (also kept in [`Controller::report`]). Never panics on bad input; never
    /// allocates with the dense backend.
    pub fn step(&mut self, scene: &Scene, q: &JointVector, input: &OperatorInput) -> &StepReport {
        let t0 = Instant::now();
        self.report.clear();
        self.relaxation_cause = None;
        self.retry_rows = 0;
        let outcome = self.step_inner(scene, q, input);
        self.count_faults(outcome);
        self.report.state = self.state;
        self.report.step_time_s = t0.elapsed().as_secs_f64();
        &self.report
    }

    /// Safety order 4: faulty holds count, `fault_limit` in a row is FAULT; holding on
    /// purpose neither adds nor clears faults; a step that moves clears them.
    fn count_faults(&mut self, outcome: Result<(), HoldReason>) {
        match outcome {
            Ok(()) => self.faults = 0,
            Err(reason) => {
                self.report.dq = JointVector::zeros();
                self.report.limiter = Limiter::Hold(reason);
                let on_purpose = matches!(
                    reason,
                    HoldReason::NoInput | HoldReason::Disabled | HoldReason::Fault
                );
                if !on_purpose {
                    self.faults = self.faults.saturating_add(1);
                    if self.faults >= self.settings.fault_limit {
                        self.state = OperatingState::Fault;
                    }
                }
            }
        }
    }

    fn step_inner(
        &mut self,
        scene: &Scene,
        q: &JointVector,
        input: &OperatorInput,
    ) -> Result<(), HoldReason> {
        // 1. Input.
        self.check_scene(scene)?;
        self.check_joints(scene, q)?;
        let (f_tool, gain) = self.check_input(input)?;
        // 2. Kinematics, pairs, path (also computed while holding, for the report).
        let pose = self.sense(scene, q)?;
        match self.state {
            OperatingState::Enabled => {}
            OperatingState::Disabled => return Err(HoldReason::Disabled),
            OperatingState::Fault => return Err(HoldReason::Fault),
        }
        if gain == 0.0 || f_tool.norm() == 0.0 {
            return Err(HoldReason::NoInput);
        }
        // 3. Guidance.
        let dp = self.guidance(&f_tool, gain, &pose)?;
        // 4. The QP.
        self.assemble(&scene.robot, q, &dp, self.report.pair_count)?;
        // 5, 6. Solve and verify.
        let (dq, scale) = self.solve_and_verify(scene, q, &pose)?;
        // 7. Report.
        self.report.dq = dq * scale;
        self.report.step_scale = scale;
        self.report_limiter(self.report.attempt != Attempt::Strict, dp.norm());
        Ok(())
    }

    /// The scene has the shape the controller was built for; its (validated)
    /// controller settings are adopted.
    fn check_scene(&mut self, scene: &Scene) -> Result<(), HoldReason> {
        if scene.robot.dof() != self.n
            || !self.kin.fits(&scene.robot)
            || !self.kin_check.fits(&scene.robot)
            || scene.pairs != self.pair_settings
        {
            return Err(HoldReason::SceneMismatch);
        }
        if scene.controller != self.settings {
            // Validating allocates only when the new settings are invalid.
            if scene.controller.validate().is_err()
                || scene.controller.linearisation_tolerance <= scene.pairs.tolerance_m
            {
                return Err(HoldReason::InvalidSettings);
            }
            self.settings = scene.controller;
        }
        Ok(())
    }

    /// Every joint finite, and none outside its limits by more than its range.
    fn check_joints(&self, scene: &Scene, q: &JointVector) -> Result<(), HoldReason> {
        let robot = &scene.robot;
        for i in 0..self.n {
            let (lo, hi) = (robot.lower_limits()[i], robot.upper_limits()[i]);
            if !q[i].is_finite() {
                return Err(HoldReason::NonFiniteJoint { joint: i });
            }
            let outside = (lo - q[i]).max(q[i] - hi);
            if outside > 0.0 && outside > hi - lo {
                return Err(HoldReason::JointOutOfRange {
                    joint: i as u16,
                    value: q[i],
                    lower: lo,
                    upper: hi,
                });
            }
        }
        Ok(())
    }

    /// The input as a vector in the tool frame and its gain; finite and within range.
    fn check_input(&self, input: &OperatorInput) -> Result<(Vector3<f64>, f64), HoldReason> {
        let s = &self.settings;
        let (f_tool, gain, limit) = match input {
            OperatorInput::Hold => (Vector3::zeros(), 0.0, f64::INFINITY),
            OperatorInput::HandsOn { force_tool_n } => {
                (*force_tool_n, s.admittance_gain, s.max_force)
            }
            OperatorInput::Teleop { deflection_tool } => {
                (*deflection_tool, s.teleop_gain, 3f64.sqrt())
            }
        };
        if !f_tool.iter().all(|v| v.is_finite()) {
            return Err(HoldReason::NonFiniteInput);
        }
        if f_tool.norm() > limit {
            return Err(HoldReason::InputOutOfRange {
                magnitude: f_tool.norm(),
            });
        }
        Ok((f_tool, gain))
    }

    /// FK, the contact pairs and the path projection at `q`, into the report; returns
    /// the tool pose.
    fn sense(&mut self, scene: &Scene, q: &JointVector) -> Result<crate::Pose, HoldReason> {
        scene
            .robot
            .forward_kinematics(&mut self.kin, q)
            .map_err(|e| match e {
                crate::robot::KinematicsError::NonFiniteJoint { index } => {
                    HoldReason::NonFiniteJoint { joint: index }
                }
            })?;
        let pose = *self.kin.tool_pose();
        let count = find_pairs(
            &scene.anatomy,
            &scene.tool,
            &scene.pairs,
            &pose,
            &mut self.pairs,
        )
        .map_err(pair_error)?;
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
        Ok(pose)
    }

    /// Eq. (3), (4): the desired tip displacement of this step, robot frame, m.
    fn guidance(
        &mut self,
        f_tool: &Vector3<f64>,
        gain: f64,
        pose: &crate::Pose,
    ) -> Result<Vector3<f64>, HoldReason> {
        let s = &self.settings;
        let g = GuidanceSettings {
            gain,
            k_d: s.k_d,
            k_r: s.k_r,
            length_scale_m: 1e-3,
        };
        let proj = self.report.path.ok_or(HoldReason::Geometry)?;
        let f_robot = GuidanceInput::rotate(f_tool, &pose.rotation);
        let out =
            desired_tip_velocity(&g, &f_robot, &proj).map_err(|_| HoldReason::NonFiniteInput)?;
        let dp = out.v_tip_desired / s.rate_hz;
        self.report.dp_desired = dp;
        Ok(dp)
    }

    /// Steps 5 and 6: the attempts in order until one is feasible, each solution
    /// verified; returns the QP's `dq` and the fraction of it to command.
    fn solve_and_verify(
        &mut self,
        scene: &Scene,
        q: &JointVector,
        pose: &crate::Pose,
    ) -> Result<(JointVector, f64), HoldReason> {
        let worst_before = self.report.pairs()[..self.report.pair_count]
            .iter()
            .map(|p| p.slack_m)
            .fold(f64::INFINITY, f64::min);
        let mut attempt = Attempt::Strict;
        let mut retries = 0;
        loop {
            self.configure(attempt);
            self.report.attempt = attempt;
            let t_solve = Instant::now();
            let result = self.solve_once();
            self.report.solve_time_s += t_solve.elapsed().as_secs_f64();
            match result {
                Ok(backend) => self.report.solver = Some(backend),
                Err(QpError::Infeasible) => {
                    if attempt == Attempt::Strict && self.relaxation_cause.is_none() {
                        self.relaxation_cause = self.record_forcing_rows();
                    }
                    attempt = match attempt {
                        Attempt::Strict => Attempt::SlackFree,
                        Attempt::SlackFree if self.rows.recovery_rows > 0 => {
                            Attempt::RecoveryRelaxed
                        }
                        _ => return Err(HoldReason::Infeasible),
                    };
                    continue;
                }
                Err(e) => return Err(HoldReason::Solver(e)),
            }
            let mut dq = JointVector::zeros();
            for i in 0..self.n {
                dq[i] = self.solution.x[i];
            }
            match self.verify(scene, q, pose, &dq, worst_before, retries)? {
                Verified::Accept { scale } => return Ok((dq, scale)),
                Verified::Retry => {
                    retries += 1;
                    self.report.retries = retries;
                }
            }
        }
    }

    /// Solves the problem with the primary backend, falling back to the other one on a
    /// failure that is not infeasibility.
    fn solve_once(&mut self) -> Result<QpBackend, QpError> {
        let primary = self.options.backend;
        match self.solve_with(primary) {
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
