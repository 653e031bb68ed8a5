//! `Controller`: the constrained controller of a scene (paper eq. 3-11), one step per
//! call, and its `StepResult`.

use std::sync::Arc;

use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vf_core::controller::{
    Attempt, ControllerOptions, HoldReason, Limiter, OperatingState, OperatorInput, QpBackend,
    RowKind, StepReport,
};

use crate::convert::{array, joint, vec3};
use crate::errors::{Kind, raise};
use crate::scene::{Contacts, Scene};

/// The name of a QP backend.
pub(crate) fn backend_name(b: QpBackend) -> &'static str {
    match b {
        QpBackend::Dense => "dense",
        QpBackend::Clarabel => "clarabel",
    }
}

/// The name of an operating state (CRTK).
pub(crate) fn state_name(s: OperatingState) -> &'static str {
    match s {
        OperatingState::Enabled => "ENABLED",
        OperatingState::Disabled => "DISABLED",
        OperatingState::Fault => "FAULT",
    }
}

fn attempt_name(a: Attempt) -> &'static str {
    match a {
        Attempt::Strict => "strict",
        Attempt::SlackFree => "slack_free",
        Attempt::RecoveryRelaxed => "recovery_relaxed",
    }
}

fn row_text(r: RowKind) -> String {
    match r {
        RowKind::TipDirection => "tip_direction".into(),
        RowKind::Boundary(i) => format!("boundary[{i}]"),
        RowKind::JointLower(j) => format!("joint_lower[{j}]"),
        RowKind::JointUpper(j) => format!("joint_upper[{j}]"),
        RowKind::SlackLower => "slack_lower".into(),
        RowKind::SlackUpper => "slack_upper".into(),
    }
}

/// The snake-case name of a hold reason.
fn hold_name(h: &HoldReason) -> &'static str {
    match h {
        HoldReason::NoInput => "no_input",
        HoldReason::Disabled => "disabled",
        HoldReason::Fault => "fault",
        HoldReason::NonFiniteJoint { .. } => "non_finite_joint",
        HoldReason::JointOutOfRange { .. } => "joint_out_of_range",
        HoldReason::NonFiniteInput => "non_finite_input",
        HoldReason::InputOutOfRange { .. } => "input_out_of_range",
        HoldReason::SceneMismatch => "scene_mismatch",
        HoldReason::InvalidSettings => "invalid_settings",
        HoldReason::Geometry => "geometry",
        HoldReason::Infeasible => "infeasible",
        HoldReason::Solver(_) => "solver",
        HoldReason::LinearisedViolation { .. } => "linearised_violation",
        HoldReason::TrueViolation { .. } => "true_violation",
    }
}

fn limiter_name(l: &Limiter) -> &'static str {
    match l {
        Limiter::None => "none",
        Limiter::Boundary { .. } => "boundary",
        Limiter::Joint { .. } => "joint",
        Limiter::TipDirectionRelaxed { .. } => "tip_direction_relaxed",
        Limiter::Singular => "singular",
        Limiter::Hold(_) => "hold",
    }
}

/// The limiter's details as a dict (`mesh`, `capsule`, `clearance_m`, `joint`,
/// `slack_m`, or the hold's fields).
fn limiter_info<'py>(py: Python<'py>, l: &Limiter) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    match l {
        Limiter::Boundary {
            mesh,
            capsule,
            clearance_m,
        } => {
            d.set_item("mesh", mesh)?;
            d.set_item("capsule", capsule)?;
            d.set_item("clearance_m", clearance_m)?;
        }
        Limiter::Joint { joint } => d.set_item("joint", joint)?,
        Limiter::TipDirectionRelaxed { slack_m } => d.set_item("slack_m", slack_m)?,
        Limiter::Hold(h) => {
            d.set_item("hold_reason", hold_name(h))?;
            match h {
                HoldReason::NonFiniteJoint { joint } => d.set_item("joint", joint)?,
                HoldReason::JointOutOfRange {
                    joint,
                    value,
                    lower,
                    upper,
                } => {
                    d.set_item("joint", joint)?;
                    d.set_item("value", value)?;
                    d.set_item("lower", lower)?;
                    d.set_item("upper", upper)?;
                }
                HoldReason::InputOutOfRange { magnitude } => d.set_item("magnitude", magnitude)?,
                HoldReason::Solver(e) => d.set_item("solver_error", e.to_string())?,
                HoldReason::LinearisedViolation { row, amount } => {
                    d.set_item("row", row_text(*row))?;
                    d.set_item("amount", amount)?;
                }
                HoldReason::TrueViolation { mesh, slack_m } => {
                    d.set_item("mesh", mesh)?;
                    d.set_item("slack_m", slack_m)?;
                }
                _ => {}
            }
        }
        Limiter::None | Limiter::Singular => {}
    }
    Ok(d)
}

/// The constrained controller of a scene (paper eq. 3-11): every `step` finds the
/// joint increment `dq` that moves the tool tip as close as possible to what the
/// operator asks, guided along the path, while no tool point comes closer to the
/// anatomy than its margin and no joint limit is exceeded.
///
/// `backend` is `"dense"` (the allocation-free active-set solver, default) or
/// `"clarabel"`; with `fallback` the other one is tried when the first fails.
#[pyclass(module = "vfixtures._native", unsendable)]
pub struct Controller {
    scene: Arc<vf_core::scene::Scene>,
    inner: vf_core::controller::Controller,
    backend: QpBackend,
}

#[pymethods]
impl Controller {
    #[new]
    #[pyo3(signature = (scene, backend="dense", fallback=true))]
    fn new(scene: &Scene, backend: &str, fallback: bool) -> PyResult<Self> {
        let backend = match backend {
            "dense" => QpBackend::Dense,
            "clarabel" => QpBackend::Clarabel,
            other => {
                return Err(raise(
                    Kind::Setting,
                    format!("backend = {other:?}: expected \"dense\" or \"clarabel\""),
                ));
            }
        };
        let inner = vf_core::controller::Controller::new(
            &scene.inner,
            ControllerOptions { backend, fallback },
        )
        .map_err(|e| raise(Kind::Controller, format!("scene {}: {e}", scene.inner.name)))?;
        Ok(Self {
            scene: scene.inner.clone(),
            inner,
            backend,
        })
    }

    /// One control step at joint values `q` (`(dof,)`): with `force` (hands-on mode,
    /// the handle force in the tool frame, N, `(3,)`), `deflection` (teleoperation,
    /// the joystick deflection in the tool frame, full deflection 1 per axis), or
    /// neither (hold). Returns the step's result; apply `q + result.dq`.
    ///
    /// Raises ShapeError / NonFiniteError for a bad `q` or input (the controller
    /// itself would hold), ValueError when both inputs are given.
    #[pyo3(signature = (q, force=None, deflection=None))]
    fn step(
        &mut self,
        q: &Bound<'_, PyAny>,
        force: Option<&Bound<'_, PyAny>>,
        deflection: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<StepResult> {
        let dof = self.inner.dof();
        let q = joint(q, "q", dof)?;
        let input = match (force, deflection) {
            (Some(_), Some(_)) => {
                return Err(raise(
                    Kind::Range,
                    "step: give force (hands-on) or deflection (teleoperation), not both",
                ));
            }
            (Some(f), None) => OperatorInput::HandsOn {
                force_tool_n: vec3(f, "force")?,
            },
            (None, Some(d)) => OperatorInput::Teleop {
                deflection_tool: vec3(d, "deflection")?,
            },
            (None, None) => OperatorInput::Hold,
        };
        let report = self.inner.step(&self.scene, &q, &input);
        Ok(StepResult {
            report: Step::of(report),
            dof,
        })
    }

    /// Allows motion again (after `disable` or a FAULT).
    fn enable(&mut self) {
        self.inner.enable();
    }

    /// Holds every later step still until `enable`.
    fn disable(&mut self) {
        self.inner.disable();
    }

    /// Forgets the path tracker's state, the warm starts and the fault count.
    fn reset(&mut self) {
        self.inner.reset();
    }

    /// The operating state: `"ENABLED"`, `"DISABLED"` or `"FAULT"`.
    #[getter]
    fn state(&self) -> &'static str {
        state_name(self.inner.state())
    }

    /// Number of joints.
    #[getter]
    fn dof(&self) -> usize {
        self.inner.dof()
    }

    /// The primary QP backend.
    #[getter]
    fn backend(&self) -> &'static str {
        backend_name(self.backend)
    }

    /// The controller settings in use (SI), as a dict.
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let v = serde_json::to_value(self.inner.settings())
            .map_err(|e| raise(Kind::Setting, e.to_string()))?;
        crate::scene::json_dict(py, &v)
    }

    fn __repr__(&self) -> String {
        format!(
            "Controller(scene={:?}, backend={:?}, state={})",
            self.scene.name,
            backend_name(self.backend),
            state_name(self.inner.state())
        )
    }
}

/// What a `StepResult` keeps of the core's `StepReport`: every field, with the pairs
/// and forcing rows cut to their counts (the report's fixed arrays hold 64 pairs).
struct Step {
    dq: vf_core::robot::JointVector,
    limiter: Limiter,
    binding: Limiter,
    attempt: Attempt,
    forcing: Vec<RowKind>,
    retries: usize,
    step_scale: f64,
    state: OperatingState,
    tip_error_m: f64,
    path: Option<vf_core::path::PathProjection>,
    dp_desired: nalgebra::Vector3<f64>,
    pairs: Vec<vf_core::geometry::ContactPair>,
    pair_active: Vec<bool>,
    pair_count: usize,
    pairs_dropped: usize,
    solver: Option<QpBackend>,
    iterations: usize,
    solve_time_s: f64,
    step_time_s: f64,
    slack_m: f64,
    min_slack_after_m: f64,
}

impl Step {
    fn of(r: &StepReport) -> Self {
        Self {
            dq: r.dq,
            limiter: r.limiter,
            binding: r.binding,
            attempt: r.attempt,
            forcing: r.forcing_rows().to_vec(),
            retries: r.retries,
            step_scale: r.step_scale,
            state: r.state,
            tip_error_m: r.tip_error_m,
            path: r.path,
            dp_desired: r.dp_desired,
            pairs: r.pairs().to_vec(),
            pair_active: r.pair_active[..r.pair_count].to_vec(),
            pair_count: r.pair_count,
            pairs_dropped: r.pairs_dropped,
            solver: r.solver,
            iterations: r.iterations,
            solve_time_s: r.solve_time_s,
            step_time_s: r.step_time_s,
            slack_m: r.slack_m,
            min_slack_after_m: r.min_slack_after_m,
        }
    }

    fn pairs(&self) -> &[vf_core::geometry::ContactPair] {
        &self.pairs
    }

    fn forcing_rows(&self) -> &[RowKind] {
        &self.forcing
    }
}

/// The result of one `Controller.step` (a copy of the core's step report; arrays are
/// made when read). Lengths in m, times in s, robot frame.
#[pyclass(module = "vfixtures._native", frozen)]
pub struct StepResult {
    report: Step,
    dof: usize,
}

#[pymethods]
impl StepResult {
    /// The joint increment to command, `(dof,)` (zero when holding).
    #[getter]
    fn dq<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(
            py,
            self.report.dq.as_slice()[..self.dof].to_vec(),
            &[self.dof],
        )
    }

    /// Distance from the tip to the path before the step, m (NaN when unknown).
    #[getter]
    fn tip_error_m(&self) -> f64 {
        self.report.tip_error_m
    }

    /// Path parameter `u` of the tip's closest path point (None when not computed).
    #[getter]
    fn path_u(&self) -> Option<f64> {
        self.report.path.map(|p| p.u)
    }

    /// Arc length to the tip's closest path point over the path length, `0..1` (None
    /// when not computed).
    #[getter]
    fn path_progress(&self) -> Option<f64> {
        self.report.path.map(|p| p.progress)
    }

    /// The tip's closest path point, `(3,)` m (None when not computed).
    #[getter]
    fn path_point<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyArrayDyn<f64>>>> {
        self.report
            .path
            .map(|p| array(py, p.point.coords.as_slice().to_vec(), &[3]))
            .transpose()
    }

    /// The desired tip displacement of the step (eq. 3, 4), `(3,)` m.
    #[getter]
    fn dp_desired<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(py, self.report.dp_desired.as_slice().to_vec(), &[3])
    }

    /// What limited the motion: `none`, `boundary`, `joint`, `tip_direction_relaxed`,
    /// `singular` or `hold`.
    #[getter]
    fn limiter(&self) -> &'static str {
        limiter_name(&self.report.limiter)
    }

    /// The limiter's details (mesh, capsule, clearance, joint, slack or the hold's
    /// values).
    #[getter]
    fn limiter_info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        limiter_info(py, &self.report.limiter)
    }

    /// Why the step held still (`no_input`, `disabled`, `fault`, `non_finite_joint`,
    /// `infeasible`, ...), or None when it moved.
    #[getter]
    fn hold_reason(&self) -> Option<&'static str> {
        match &self.report.limiter {
            Limiter::Hold(h) => Some(hold_name(h)),
            _ => None,
        }
    }

    /// The most binding boundary or joint constraint (as `limiter`).
    #[getter]
    fn binding(&self) -> &'static str {
        limiter_name(&self.report.binding)
    }

    /// The details of `binding`.
    #[getter]
    fn binding_info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        limiter_info(py, &self.report.binding)
    }

    /// The QP that produced `dq`: `strict`, `slack_free`, `recovery_relaxed`.
    #[getter]
    fn attempt(&self) -> &'static str {
        attempt_name(self.report.attempt)
    }

    /// The rows that forced the relaxation of the tip direction, heaviest first.
    #[getter]
    fn forcing_rows(&self) -> Vec<String> {
        self.report
            .forcing_rows()
            .iter()
            .map(|r| row_text(*r))
            .collect()
    }

    /// The backend that produced `dq` (`dense`, `clarabel`), None when none ran.
    #[getter]
    fn solver(&self) -> Option<&'static str> {
        self.report.solver.map(backend_name)
    }

    /// The solve's outcome: `solved` (a backend produced `dq`), `infeasible` (no
    /// attempt was feasible: the step held), `failed` (every backend failed: the step
    /// held; `limiter_info["solver_error"]` says how), or `not_run` (the step held
    /// before solving: no input, disabled, a bad joint value, ...).
    #[getter]
    fn solver_status(&self) -> &'static str {
        match (&self.report.limiter, self.report.solver) {
            (Limiter::Hold(HoldReason::Infeasible), _) => "infeasible",
            (Limiter::Hold(HoldReason::Solver(_)), _) => "failed",
            (_, Some(_)) => "solved",
            (_, None) => "not_run",
        }
    }

    /// Solver iterations (all attempts).
    #[getter]
    fn iterations(&self) -> usize {
        self.report.iterations
    }

    /// Time in the solver(s), s.
    #[getter]
    fn solve_time_s(&self) -> f64 {
        self.report.solve_time_s
    }

    /// Time of the whole step, s.
    #[getter]
    fn step_time_s(&self) -> f64 {
        self.report.step_time_s
    }

    /// Geometry retries of the step.
    #[getter]
    fn retries(&self) -> usize {
        self.report.retries
    }

    /// The fraction of the QP's step that was commanded (1, or less when shortened).
    #[getter]
    fn step_scale(&self) -> f64 {
        self.report.step_scale
    }

    /// Slack of the tip-direction constraint, m (0 unless relaxed).
    #[getter]
    fn slack_m(&self) -> f64 {
        self.report.slack_m
    }

    /// Smallest slack over the pairs after the step (true geometry), m (inf without
    /// pairs).
    #[getter]
    fn min_slack_after_m(&self) -> f64 {
        self.report.min_slack_after_m
    }

    /// The operating state after the step.
    #[getter]
    fn state(&self) -> &'static str {
        state_name(self.report.state)
    }

    /// The step's contact constraints (pairs before the step, with `active`).
    #[getter]
    fn constraints(&self) -> Contacts {
        let n = self.report.pair_count;
        Contacts {
            pairs: self.report.pairs().to_vec(),
            active: Some(self.report.pair_active[..n].to_vec()),
            dropped: self.report.pairs_dropped,
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "StepResult(limiter={}, state={}, tip_error_m={:.6}, constraints={}, solver={}, iterations={})",
            limiter_name(&self.report.limiter),
            state_name(self.report.state),
            self.report.tip_error_m,
            self.report.pair_count,
            self.report.solver.map_or("None", backend_name),
            self.report.iterations
        )
    }
}

/// Benchmark reference: a fresh controller of `scene` stepped from Rust through the
/// inputs `q` (`(N, dof)`) and `force` (`(N, 3)`, hands-on), the wall time of each
/// `Controller::step` call, s. `scripts/bench_python.py` replays the inputs of a
/// Python loop through it, so both do the same steps.
#[pyfunction]
#[pyo3(name = "_bench_step_loop_s")]
pub(crate) fn bench_step_loop_s(
    py: Python<'_>,
    scene: &Scene,
    q: &Bound<'_, PyAny>,
    force: &Bound<'_, PyAny>,
) -> PyResult<Vec<f64>> {
    use crate::convert::{Batch, joints, points};
    let s = scene.inner.clone();
    let qs = match joints(q, "q", s.robot.dof())? {
        Batch::One(q) => vec![q],
        Batch::Many(v) => v,
    };
    let fs = match points(force, "force")? {
        Batch::One(f) => vec![f],
        Batch::Many(v) => v,
    };
    if fs.len() != qs.len() {
        return Err(raise(
            Kind::Shape,
            format!("q has {} rows, force {}", qs.len(), fs.len()),
        ));
    }
    let mut ctl = vf_core::controller::Controller::new(&s, ControllerOptions::default())
        .map_err(|e| raise(Kind::Controller, e.to_string()))?;
    Ok(py.detach(move || {
        qs.iter()
            .zip(&fs)
            .map(|(q, f)| {
                let input = OperatorInput::HandsOn {
                    force_tool_n: f.coords,
                };
                let t0 = std::time::Instant::now();
                std::hint::black_box(ctl.step(&s, q, &input));
                t0.elapsed().as_secs_f64()
            })
            .collect()
    }))
}
