//! `Client`: a Python process's attachment to a running `vfd`, over shared memory,
//! built on the daemon's own Rust client (`vf_daemon::ipc::Client`: the same
//! reconnection, lease and version rules), and `State`, one `FixtureState` record.

use core::time::Duration;

use numpy::PyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vf_daemon::ipc::{ClientOptions, DaemonStatus, Gains, IpcError};
use vf_daemon::wire::{
    FixtureState, HoldCode, LimiterCode, ModeCode, OperatingStateCode, PATH_AT_END, RejectReason,
    Response, SafetyCode, SolverCode,
};

use vf_daemon::record::code_name;

use crate::convert::{array, points_array, typed_array, vec3};
use crate::errors::{Attr, Kind, raise, raise_with};

/// The default prefix of the bundled robot (`vfd run` without `--prefix`).
const DEFAULT_PREFIX: &str = "vf/steady_hand_rcm/";

fn operating_state_text(code: u32) -> String {
    code_name(
        code,
        OperatingStateCode::from_code,
        OperatingStateCode::name,
    )
    .to_uppercase()
}

fn mode_text(code: u32) -> String {
    match ModeCode::from_code(code) {
        Ok(ModeCode::HandsOn) => "hands_on".into(),
        Ok(ModeCode::Teleop) => "teleop".into(),
        Err(_) => format!("unknown({code})"),
    }
}

/// An `IpcError` as the matching exception of `vfixtures.errors`.
fn ipc_error(e: IpcError) -> PyErr {
    let text = crate::errors::chain_text(&e);
    match &e {
        IpcError::NoDaemon { .. } | IpcError::Disconnected { .. } => {
            raise(Kind::DaemonNotRunning, text)
        }
        IpcError::Timeout { .. } => raise(Kind::DaemonTimeout, text),
        IpcError::InvalidPrefix { .. } => raise(Kind::Setting, text),
        IpcError::Rejected {
            reason: RejectReason::LeaseHeld,
            detail,
        } => raise_with(
            Kind::LeaseHeld,
            text,
            &[("holder", Attr::Int(detail.detail_u64))],
        ),
        IpcError::Rejected { reason, .. } => raise_with(
            Kind::RequestRejected,
            text,
            &[("reason", Attr::Str(reason.name().to_owned()))],
        ),
        _ => raise(Kind::Daemon, text),
    }
}

fn response_dict<'py>(py: Python<'py>, r: &Response) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("operating_state", operating_state_text(r.operating_state))?;
    d.set_item("mode", mode_text(r.mode))?;
    d.set_item("path_index", r.path_index)?;
    d.set_item("lease_holder", r.lease_holder)?;
    d.set_item("client_id", r.client_id)?;
    d.set_item("request_seq", r.request_seq)?;
    d.set_item("time_ns", r.time_ns)?;
    Ok(d)
}

/// Whether a daemon serves `prefix`: `"running"`, `"not_running"`, `"changing"`
/// (starting or stopping) or `"dead"` (killed, not cleaned up yet).
#[pyfunction]
#[pyo3(signature = (prefix=DEFAULT_PREFIX))]
pub(crate) fn daemon_status(py: Python<'_>, prefix: &str) -> PyResult<&'static str> {
    let prefix = prefix.to_owned();
    let status = py
        .detach(move || vf_daemon::ipc::daemon_status(&prefix))
        .map_err(ipc_error)?;
    Ok(match status {
        DaemonStatus::NotRunning => "not_running",
        DaemonStatus::Running { .. } => "running",
        DaemonStatus::Changing { .. } => "changing",
        DaemonStatus::Dead { .. } => "dead",
    })
}

/// A client of the daemon `vfd` serving `prefix` (see `docs/ipc.md`): reads its
/// state records and sends commands and requests.
///
/// The constructor attaches (waiting up to `attach_timeout` s for a daemon) and
/// raises DaemonNotRunning when none serves the prefix. Motion needs the command
/// lease: `enable()` takes it when no other client holds it (else LeaseHeld);
/// `disable()` releases it. Commands (`servo_cf`, `servo_cv`) from a client without
/// the lease are counted and ignored by the daemon. The client survives a daemon
/// restart (it re-attaches on the next call).
#[pyclass(module = "vfixtures._native", unsendable)]
pub struct Client {
    inner: Option<vf_daemon::ipc::Client>,
    prefix: String,
}

/// The error of a call on a closed client.
fn closed(prefix: &str) -> PyErr {
    raise(
        Kind::DaemonNotRunning,
        format!("the client of '{prefix}' was closed"),
    )
}

impl Client {
    fn client(&mut self) -> PyResult<&mut vf_daemon::ipc::Client> {
        self.inner.as_mut().ok_or_else(|| closed(&self.prefix))
    }

    /// Runs `f` on the client without the GIL (a request waits for the daemon's
    /// response, a `wait_state` for a state); the client moves into the call and back.
    fn detached<T: Send>(
        &mut self,
        py: Python<'_>,
        f: impl FnOnce(&mut vf_daemon::ipc::Client) -> T + Send,
    ) -> PyResult<T> {
        let mut c = Detached(self.inner.take().ok_or_else(|| closed(&self.prefix))?);
        let (c, r) = py.detach(move || {
            let r = f(&mut c.0);
            (c, r)
        });
        self.inner = Some(c.0);
        Ok(r)
    }
}

#[pymethods]
impl Client {
    #[new]
    #[pyo3(signature = (prefix=DEFAULT_PREFIX, *, attach_timeout=0.0, request_timeout=1.0, daemon_timeout=0.5, name="vf-py-client"))]
    fn new(
        py: Python<'_>,
        prefix: &str,
        attach_timeout: f64,
        request_timeout: f64,
        daemon_timeout: f64,
        name: &str,
    ) -> PyResult<Self> {
        let secs = |what: &str, s: f64| {
            if s.is_finite() && s >= 0.0 {
                Ok(Duration::from_secs_f64(s))
            } else {
                Err(raise(
                    Kind::Range,
                    format!("{what} = {s}: seconds, finite and >= 0"),
                ))
            }
        };
        let options = ClientOptions {
            attach_timeout: secs("attach_timeout", attach_timeout)?,
            request_timeout: secs("request_timeout", request_timeout)?,
            daemon_timeout: secs("daemon_timeout", daemon_timeout)?,
            node_name: name.to_owned(),
            ..ClientOptions::default()
        };
        let p = prefix.to_owned();
        let inner = py
            .detach(move || vf_daemon::ipc::Client::attach(&p, options).map(Detached))
            .map_err(ipc_error)?
            .0;
        Ok(Self {
            inner: Some(inner),
            prefix: prefix.to_owned(),
        })
    }

    /// The service prefix.
    #[getter]
    fn prefix(&self) -> &str {
        &self.prefix
    }

    /// This client's id (in every command and request it sends; the lease holder's
    /// id in the states).
    #[getter]
    fn client_id(&mut self) -> PyResult<u64> {
        Ok(self.client()?.client_id())
    }

    /// Whether the client is attached to a live daemon.
    #[getter]
    fn is_connected(&self) -> bool {
        self.inner.as_ref().is_some_and(|c| c.is_connected())
    }

    /// The client's counters.
    #[getter]
    fn stats<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.client()?.stats();
        let d = PyDict::new(py);
        d.set_item("reconnect_attempts", s.reconnect_attempts)?;
        d.set_item("reconnects", s.reconnects)?;
        d.set_item("disconnects", s.disconnects)?;
        d.set_item("states_received", s.states_received)?;
        d.set_item("wrong_version_records", s.wrong_version_records)?;
        d.set_item("receive_failures", s.receive_failures)?;
        d.set_item("commands_sent", s.commands_sent)?;
        d.set_item("requests_sent", s.requests_sent)?;
        Ok(d)
    }

    /// Requests ENABLE and takes the command lease. Raises LeaseHeld when another
    /// client holds it, DaemonNotRunning without a daemon.
    fn enable<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = self.detached(py, |c| c.enable())?.map_err(ipc_error)?;
        response_dict(py, &r)
    }

    /// Requests DISABLE and releases the lease.
    fn disable<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = self.detached(py, |c| c.disable())?.map_err(ipc_error)?;
        response_dict(py, &r)
    }

    /// Selects the operator mode: `"hands_on"` (servo_cf drives the tip) or
    /// `"teleop"` (servo_cv).
    fn set_mode<'py>(&mut self, py: Python<'py>, mode: &str) -> PyResult<Bound<'py, PyDict>> {
        let m = match mode {
            "hands_on" => ModeCode::HandsOn,
            "teleop" => ModeCode::Teleop,
            other => {
                return Err(raise(
                    Kind::Setting,
                    format!("mode {other:?}: expected \"hands_on\" or \"teleop\""),
                ));
            }
        };
        let r = self
            .detached(py, move |c| c.set_mode(m))?
            .map_err(ipc_error)?;
        response_dict(py, &r)
    }

    /// Sets gains (None leaves one unchanged): `admittance` (m/(N s), eq. 4's `k`),
    /// `teleop_speed` (m/s at full deflection), `k_r` (eq. 4, 0..1).
    #[pyo3(signature = (*, admittance=None, teleop_speed=None, k_r=None))]
    fn set_gains<'py>(
        &mut self,
        py: Python<'py>,
        admittance: Option<f64>,
        teleop_speed: Option<f64>,
        k_r: Option<f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let g = Gains {
            admittance_m_per_ns: admittance.unwrap_or(f64::NAN),
            teleop_speed_m_per_s: teleop_speed.unwrap_or(f64::NAN),
            path_attraction_per_s: k_r.unwrap_or(f64::NAN),
        };
        let r = self
            .detached(py, move |c| c.set_gains(g))?
            .map_err(ipc_error)?;
        response_dict(py, &r)
    }

    /// Asks the daemon for its state and lease holder.
    fn ping<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let r = self.detached(py, |c| c.ping())?.map_err(ipc_error)?;
        response_dict(py, &r)
    }

    /// Publishes a hands-on command on `servo_cf`: the handle force in the tool frame
    /// (N, `(3,)`) and optionally a torque (N m).
    #[pyo3(signature = (force, torque=None))]
    fn servo_cf(
        &mut self,
        force: &Bound<'_, PyAny>,
        torque: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let f: [f64; 3] = vec3(force, "force")?.into();
        let t: [f64; 3] = match torque {
            Some(t) => vec3(t, "torque")?.into(),
            None => [0.0; 3],
        };
        self.client()?.send_force(f, t).map_err(ipc_error)
    }

    /// Publishes a teleoperation command on `servo_cv`: the deflection in the tool
    /// frame (`(3,)`, full deflection 1 per axis).
    fn servo_cv(&mut self, deflection: &Bound<'_, PyAny>) -> PyResult<()> {
        let d: [f64; 3] = vec3(deflection, "deflection")?.into();
        self.client()?.send_velocity(d).map_err(ipc_error)
    }

    /// Publishes the simulated hand's force on the handle (`sim/hand_force`, N, robot
    /// frame; `vfd run --force-source sim` only).
    fn send_hand_force(&mut self, force: &Bound<'_, PyAny>) -> PyResult<()> {
        let f: [f64; 3] = vec3(force, "force")?.into();
        self.client()?.send_hand_force(f).map_err(ipc_error)
    }

    /// The newest state record, or None before the first.
    fn latest_state(&mut self) -> PyResult<Option<State>> {
        Ok(self.client()?.latest_state().map(|s| State {
            inner: Box::new(*s),
        }))
    }

    /// Waits up to `timeout` s (without the GIL) for a state newer than the last one
    /// returned. Raises DaemonTimeout when none came, DaemonNotRunning when the daemon
    /// is gone.
    #[pyo3(signature = (timeout=1.0))]
    fn wait_state(&mut self, py: Python<'_>, timeout: f64) -> PyResult<State> {
        if !(timeout.is_finite() && timeout >= 0.0) {
            return Err(raise(
                Kind::Range,
                format!("timeout = {timeout}: seconds, finite and >= 0"),
            ));
        }
        let t = Duration::from_secs_f64(timeout);
        let result = self.detached(py, move |c| c.wait_state(t).map(|s| Box::new(*s)))?;
        result.map(|inner| State { inner }).map_err(ipc_error)
    }

    /// The daemon's newest operating state (`"DISABLED"`, `"ENABLED"`, `"PAUSED"`,
    /// `"FAULT"`), or None before its first record.
    #[getter]
    fn operating_state(&mut self) -> PyResult<Option<String>> {
        Ok(self
            .client()?
            .latest_operating_state()
            .map(|s| operating_state_text(s.state)))
    }

    /// Detaches from the daemon (the lease, if held, is released by the daemon's
    /// lease timeout; call `disable()` first to release it at once).
    fn close(&mut self) {
        self.inner = None;
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    #[pyo3(signature = (*_args))]
    fn __exit__(&mut self, _args: &Bound<'_, pyo3::types::PyTuple>) {
        self.close();
    }

    fn __repr__(&self) -> String {
        format!(
            "Client(prefix={:?}, connected={})",
            self.prefix,
            self.is_connected()
        )
    }
}

/// A value moved across `Python::detach` on the thread that owns it (see
/// [`Client::wait_state`]).
struct Detached(vf_daemon::ipc::Client);

/// One state record of the daemon (`FixtureState`, `docs/ipc.md`): every cycle's
/// measurement, command, step result and timing. Robot frame, metres, radians,
/// nanoseconds.
#[pyclass(module = "vfixtures._native", frozen)]
pub struct State {
    inner: Box<FixtureState>,
}

impl State {
    fn joints<'py>(&self, py: Python<'py>, v: &[f64]) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let d = (self.inner.dof as usize).min(v.len());
        array(py, v[..d].to_vec(), &[d])
    }
}

#[pymethods]
impl State {
    /// The control cycle index.
    #[getter]
    fn seq(&self) -> u64 {
        self.inner.seq
    }

    /// The daemon's monotonic clock at the cycle's wake, ns.
    #[getter]
    fn time_ns(&self) -> u64 {
        self.inner.time_ns
    }

    /// The daemon run's id (changes when it restarts).
    #[getter]
    fn boot_id(&self) -> u64 {
        self.inner.boot_id
    }

    /// The backend's clock (simulated time), s.
    #[getter]
    fn backend_time_s(&self) -> f64 {
        self.inner.backend_time_s
    }

    /// `"DISABLED"`, `"ENABLED"`, `"PAUSED"` or `"FAULT"`.
    #[getter]
    fn operating_state(&self) -> String {
        operating_state_text(self.inner.operating_state)
    }

    /// `"hands_on"` or `"teleop"`.
    #[getter]
    fn mode(&self) -> String {
        mode_text(self.inner.mode)
    }

    /// The daemon's own safety hold (`None`, `CommandTimeout`, ...).
    #[getter]
    fn safety(&self) -> String {
        code_name(self.inner.safety, SafetyCode::from_code, SafetyCode::name)
    }

    /// Number of joints.
    #[getter]
    fn dof(&self) -> u32 {
        self.inner.dof
    }

    /// Measured joint positions, `(dof,)`.
    #[getter]
    fn q_measured<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.joints(py, &self.inner.q_measured)
    }

    /// Commanded joint positions after the step, `(dof,)`.
    #[getter]
    fn q_setpoint<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.joints(py, &self.inner.q_setpoint)
    }

    /// The cycle's joint increment, `(dof,)`.
    #[getter]
    fn dq<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.joints(py, &self.inner.dq)
    }

    /// Tool tip position, `(3,)` m.
    #[getter]
    fn tip_position<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(py, self.inner.tip_position_robot_m.to_vec(), &[3])
    }

    /// Tool tip orientation, unit quaternion `(x, y, z, w)`.
    #[getter]
    fn tip_orientation_xyzw<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        array(py, self.inner.tip_orientation_robot_xyzw.to_vec(), &[4])
    }

    /// Distance from the tip to the path, m (NaN when unknown).
    #[getter]
    fn tip_error_m(&self) -> f64 {
        self.inner.tip_error_m
    }

    /// Path progress `0..1` (NaN when the projection is not valid).
    #[getter]
    fn progress(&self) -> f64 {
        if self.inner.path.valid != 0 {
            self.inner.path.progress
        } else {
            f64::NAN
        }
    }

    /// Path parameter of the tip's closest point (NaN when not valid).
    #[getter]
    fn path_u(&self) -> f64 {
        if self.inner.path.valid != 0 {
            self.inner.path.u
        } else {
            f64::NAN
        }
    }

    /// The path's length, m.
    #[getter]
    fn path_length_m(&self) -> f64 {
        self.inner.path.length_m
    }

    /// Unit tangent of the path at the tip's closest point, `(3,)` robot frame (NaN
    /// when the projection is not valid).
    #[getter]
    fn path_tangent<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let t = if self.inner.path.valid != 0 {
            self.inner.path.tangent_robot
        } else {
            [f64::NAN; 3]
        };
        array(py, t.to_vec(), &[3])
    }

    /// The tip's closest path point, `(3,)` m, robot frame (NaN when not valid).
    #[getter]
    fn path_point<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let p = if self.inner.path.valid != 0 {
            self.inner.path.closest_point_robot_m
        } else {
            [f64::NAN; 3]
        };
        array(py, p.to_vec(), &[3])
    }

    /// Whether the tip's closest path point is the end of the path.
    #[getter]
    fn at_end(&self) -> bool {
        self.inner.path.valid != 0 && self.inner.path.flags & PATH_AT_END != 0
    }

    /// What limited the motion (`None`, `Boundary`, `Joint`, `Hold`, ...).
    #[getter]
    fn limiter(&self) -> String {
        code_name(
            self.inner.limiter.code,
            LimiterCode::from_code,
            LimiterCode::name,
        )
    }

    /// The hold reason when `limiter` is `Hold` (`NoInput`, `Disabled`, ...).
    #[getter]
    fn hold(&self) -> String {
        code_name(self.inner.hold.code, HoldCode::from_code, HoldCode::name)
    }

    /// The backend that produced `dq` (`None`, `Dense`, `Clarabel`).
    #[getter]
    fn solver(&self) -> String {
        code_name(self.inner.solver, SolverCode::from_code, SolverCode::name)
    }

    /// Solver iterations.
    #[getter]
    fn iterations(&self) -> u32 {
        self.inner.iterations
    }

    /// Time of the controller step, ns.
    #[getter]
    fn step_time_ns(&self) -> u64 {
        self.inner.step_time_ns
    }

    /// The command lease holder's client id (0: none).
    #[getter]
    fn lease_holder(&self) -> u64 {
        self.inner.commands.lease_holder
    }

    /// Commands the daemon accepted so far.
    #[getter]
    fn commands_accepted(&self) -> u64 {
        self.inner.commands.accepted
    }

    /// Commands the daemon rejected so far.
    #[getter]
    fn commands_rejected(&self) -> u64 {
        self.inner.commands.rejected
    }

    /// Smallest clearance over the step's pairs, m (inf without pairs).
    #[getter]
    fn min_clearance_m(&self) -> f64 {
        self.inner
            .contacts()
            .iter()
            .map(|c| c.clearance_m)
            .fold(f64::INFINITY, f64::min)
    }

    /// The step's contact constraints: dict of arrays (`mesh`, `capsule`,
    /// `sub_segment`, `triangle`, `active`, `clearance_m`, `slack_m`, `p_tool`,
    /// `p_surface`, `normal`).
    #[getter]
    fn constraints<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.inner.contacts();
        let n = c.len();
        let d = PyDict::new(py);
        let ints = |f: fn(&vf_daemon::wire::ConstraintWire) -> u32| {
            typed_array(py, c.iter().map(|x| i64::from(f(x))).collect(), &[n])
        };
        d.set_item("mesh", ints(|x| x.mesh)?)?;
        d.set_item("capsule", ints(|x| x.capsule)?)?;
        d.set_item("sub_segment", ints(|x| x.sub_segment)?)?;
        d.set_item("triangle", ints(|x| x.triangle)?)?;
        d.set_item(
            "active",
            typed_array(py, c.iter().map(|x| x.active != 0).collect(), &[n])?,
        )?;
        d.set_item(
            "clearance_m",
            array(py, c.iter().map(|x| x.clearance_m).collect(), &[n])?,
        )?;
        d.set_item(
            "slack_m",
            array(py, c.iter().map(|x| x.slack_m).collect(), &[n])?,
        )?;
        d.set_item(
            "p_tool",
            points_array(py, c.iter().map(|x| x.p_axis_robot_m))?,
        )?;
        d.set_item(
            "p_surface",
            points_array(py, c.iter().map(|x| x.p_surface_robot_m))?,
        )?;
        d.set_item(
            "normal",
            points_array(py, c.iter().map(|x| x.normal_robot))?,
        )?;
        Ok(d)
    }

    /// The control loop's timing: `period_ns`, `lateness_ns`, `compute_ns`,
    /// `overruns`, `worst_lateness_ns`, `worst_compute_ns`.
    #[getter]
    fn timing<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let t = &self.inner.timing;
        let d = PyDict::new(py);
        d.set_item("period_ns", t.period_ns)?;
        d.set_item("lateness_ns", t.lateness_ns)?;
        d.set_item("compute_ns", t.compute_ns)?;
        d.set_item("overruns", t.overruns)?;
        d.set_item("worst_lateness_ns", t.worst_lateness_ns)?;
        d.set_item("worst_compute_ns", t.worst_compute_ns)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "State(seq={}, operating_state={}, mode={}, progress={:.4}, tip_error_m={:.6})",
            self.inner.seq,
            operating_state_text(self.inner.operating_state),
            mode_text(self.inner.mode),
            self.progress(),
            self.inner.tip_error_m
        )
    }
}
