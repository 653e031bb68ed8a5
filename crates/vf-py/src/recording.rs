//! Reading a `vfd run` recording (MCAP) into columns for numpy and pandas: the same
//! tables as `vfd export --csv` (cycles, constraints, events; codes by name), plus
//! the per-joint and per-axis values as 2-D arrays and the recording's metadata.

use std::path::PathBuf;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use vf_daemon::record::{CycleInput, EventKey, code_name, cycle_events};
use vf_daemon::wire::{
    FixtureState, HoldCode, LimiterCode, ModeCode, OperatingStateCode, SafetyCode, SolverCode,
};

use crate::convert::{array, typed_array};
use crate::errors::{Kind, chain_text, raise, require_file};

/// Columns of the cycles table.
#[derive(Default)]
struct Cycles {
    n: usize,
    dof: usize,
    seq: Vec<u64>,
    time_ns: Vec<u64>,
    cycle: Vec<u64>,
    operating_state: Vec<String>,
    mode: Vec<String>,
    safety: Vec<String>,
    limiter: Vec<String>,
    hold: Vec<String>,
    attempt: Vec<i64>,
    solver: Vec<String>,
    iterations: Vec<i64>,
    tip_error_m: Vec<f64>,
    progress: Vec<f64>,
    min_clearance_m: Vec<f64>,
    pairs: Vec<i64>,
    step_time_ns: Vec<u64>,
    solve_time_ns: Vec<u64>,
    compute_ns: Vec<u64>,
    lateness_ns: Vec<i64>,
    input_code: Vec<i64>,
    input: Vec<f64>,
    force_tool_n: Vec<f64>,
    measured_valid: Vec<bool>,
    write_failed: Vec<bool>,
    q_measured: Vec<f64>,
    q_setpoint: Vec<f64>,
    dq: Vec<f64>,
    tip_position: Vec<f64>,
}

/// Columns of the constraints table (one row per pair per cycle).
#[derive(Default)]
struct Constraints {
    seq: Vec<u64>,
    index: Vec<i64>,
    mesh: Vec<i64>,
    capsule: Vec<i64>,
    sub_segment: Vec<i64>,
    triangle: Vec<i64>,
    active: Vec<bool>,
    clearance_m: Vec<f64>,
    slack_m: Vec<f64>,
    xyz: [Vec<f64>; 9],
}

/// Columns of the events table.
#[derive(Default)]
struct Events {
    seq: Vec<u64>,
    time_ns: Vec<u64>,
    what: Vec<&'static str>,
    value: Vec<String>,
}

impl Cycles {
    fn push(&mut self, input: &CycleInput, s: &FixtureState) {
        let dof = s.dof as usize;
        if self.n == 0 {
            self.dof = dof;
        }
        self.n += 1;
        self.seq.push(s.seq);
        self.time_ns.push(s.time_ns);
        self.cycle.push(input.cycle);
        self.operating_state.push(code_name(
            s.operating_state,
            OperatingStateCode::from_code,
            OperatingStateCode::name,
        ));
        self.mode
            .push(code_name(s.mode, ModeCode::from_code, ModeCode::name));
        self.safety
            .push(code_name(s.safety, SafetyCode::from_code, SafetyCode::name));
        self.limiter.push(code_name(
            s.limiter.code,
            LimiterCode::from_code,
            LimiterCode::name,
        ));
        self.hold
            .push(code_name(s.hold.code, HoldCode::from_code, HoldCode::name));
        self.attempt.push(i64::from(s.attempt));
        self.solver
            .push(code_name(s.solver, SolverCode::from_code, SolverCode::name));
        self.iterations.push(i64::from(s.iterations));
        self.tip_error_m.push(s.tip_error_m);
        self.progress.push(s.path.progress);
        self.min_clearance_m.push(
            s.contacts()
                .iter()
                .map(|p| p.clearance_m)
                .fold(f64::INFINITY, f64::min),
        );
        self.pairs.push(i64::from(s.pair_count));
        self.step_time_ns.push(s.step_time_ns);
        self.solve_time_ns.push(s.solve_time_ns);
        self.compute_ns.push(s.timing.compute_ns);
        self.lateness_ns.push(s.timing.lateness_ns);
        self.input_code.push(i64::from(input.input_code));
        self.input.extend_from_slice(&input.input);
        self.force_tool_n.extend_from_slice(&input.force_tool_n);
        self.measured_valid.push(input.measured_valid != 0);
        self.write_failed.push(input.write_failed != 0);
        // A record of another dof than the first (never written by one run) is padded
        // or cut to the first's, so that the arrays stay rectangular.
        let d = self.dof;
        let take = |out: &mut Vec<f64>, v: &[f64]| {
            out.extend((0..d).map(|j| if j < dof { v[j] } else { f64::NAN }));
        };
        take(&mut self.q_measured, &s.q_measured);
        take(&mut self.q_setpoint, &s.q_setpoint);
        take(&mut self.dq, &s.dq);
        self.tip_position.extend_from_slice(&s.tip_position_robot_m);
    }

    fn into_dict<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (n, d) = (self.n, self.dof);
        let out = PyDict::new(py);
        out.set_item("seq", typed_array(py, self.seq, &[n])?)?;
        out.set_item("time_ns", typed_array(py, self.time_ns, &[n])?)?;
        out.set_item("cycle", typed_array(py, self.cycle, &[n])?)?;
        out.set_item("operating_state", self.operating_state)?;
        out.set_item("mode", self.mode)?;
        out.set_item("safety", self.safety)?;
        out.set_item("limiter", self.limiter)?;
        out.set_item("hold", self.hold)?;
        out.set_item("attempt", typed_array(py, self.attempt, &[n])?)?;
        out.set_item("solver", self.solver)?;
        out.set_item("iterations", typed_array(py, self.iterations, &[n])?)?;
        out.set_item("tip_error_m", array(py, self.tip_error_m, &[n])?)?;
        out.set_item("progress", array(py, self.progress, &[n])?)?;
        out.set_item("min_clearance_m", array(py, self.min_clearance_m, &[n])?)?;
        out.set_item("pairs", typed_array(py, self.pairs, &[n])?)?;
        out.set_item("step_time_ns", typed_array(py, self.step_time_ns, &[n])?)?;
        out.set_item("solve_time_ns", typed_array(py, self.solve_time_ns, &[n])?)?;
        out.set_item("compute_ns", typed_array(py, self.compute_ns, &[n])?)?;
        out.set_item("lateness_ns", typed_array(py, self.lateness_ns, &[n])?)?;
        out.set_item("input_code", typed_array(py, self.input_code, &[n])?)?;
        out.set_item("input", array(py, self.input, &[n, 3])?)?;
        out.set_item("force_tool_n", array(py, self.force_tool_n, &[n, 3])?)?;
        out.set_item(
            "measured_valid",
            typed_array(py, self.measured_valid, &[n])?,
        )?;
        out.set_item("write_failed", typed_array(py, self.write_failed, &[n])?)?;
        out.set_item("q_measured", array(py, self.q_measured, &[n, d])?)?;
        out.set_item("q_setpoint", array(py, self.q_setpoint, &[n, d])?)?;
        out.set_item("dq", array(py, self.dq, &[n, d])?)?;
        out.set_item("tip_position", array(py, self.tip_position, &[n, 3])?)?;
        Ok(out)
    }
}

impl Constraints {
    fn push(&mut self, s: &FixtureState) {
        for (i, p) in s.contacts().iter().enumerate() {
            self.seq.push(s.seq);
            self.index.push(i as i64);
            self.mesh.push(i64::from(p.mesh));
            self.capsule.push(i64::from(p.capsule));
            self.sub_segment.push(i64::from(p.sub_segment));
            self.triangle.push(i64::from(p.triangle));
            self.active.push(p.active != 0);
            self.clearance_m.push(p.clearance_m);
            self.slack_m.push(p.slack_m);
            let v = [p.p_axis_robot_m, p.p_surface_robot_m, p.normal_robot];
            for (k, col) in self.xyz.iter_mut().enumerate() {
                col.push(v[k / 3][k % 3]);
            }
        }
    }

    fn into_dict<'py>(self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let n = self.seq.len();
        let out = PyDict::new(py);
        out.set_item("seq", typed_array(py, self.seq, &[n])?)?;
        out.set_item("index", typed_array(py, self.index, &[n])?)?;
        out.set_item("mesh", typed_array(py, self.mesh, &[n])?)?;
        out.set_item("capsule", typed_array(py, self.capsule, &[n])?)?;
        out.set_item("sub_segment", typed_array(py, self.sub_segment, &[n])?)?;
        out.set_item("triangle", typed_array(py, self.triangle, &[n])?)?;
        out.set_item("active", typed_array(py, self.active, &[n])?)?;
        out.set_item("clearance_m", array(py, self.clearance_m, &[n])?)?;
        out.set_item("slack_m", array(py, self.slack_m, &[n])?)?;
        let names = [
            "axis_x",
            "axis_y",
            "axis_z",
            "surface_x",
            "surface_y",
            "surface_z",
            "normal_x",
            "normal_y",
            "normal_z",
        ];
        for (name, col) in names.iter().zip(self.xyz) {
            out.set_item(*name, array(py, col, &[n])?)?;
        }
        Ok(out)
    }
}

/// Reads a recording. Returns a dict: `cycles`, `constraints`, `events` (columns),
/// `run_metadata`, `scene_metadata` (dicts of strings), `complete` (False for a
/// file cut by a killed daemon: its records up to the last complete chunk are read).
/// The GIL is released while reading; the whole recording is held in memory.
///
/// Raises MissingFileError for a missing file, RecordingError for a file that is
/// not a recording of this version.
#[pyfunction]
pub(crate) fn read_recording<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    require_file(&path, "recording")?;
    type Read = (
        Cycles,
        Constraints,
        Events,
        bool,
        Vec<(String, String)>,
        Vec<(String, String)>,
    );
    let p = path.clone();
    let read = py.detach(move || -> Result<Read, String> {
        let rec = vf_daemon::replay::Recording::open(&p).map_err(|e| chain_text(&e))?;
        let mut stream = rec.cycles().map_err(|e| chain_text(&e))?;
        let (mut c, mut k, mut e) = (Cycles::default(), Constraints::default(), Events::default());
        let mut last: Option<EventKey> = None;
        while let Some(item) = stream.next_cycle() {
            let record = item.map_err(|e| chain_text(&e))?;
            let (input, s) = &*record;
            c.push(input, s);
            k.push(s);
            cycle_events(&mut last, input, s, &mut |what, value| {
                e.seq.push(s.seq);
                e.time_ns.push(s.time_ns);
                e.what.push(what);
                e.value.push(value);
            });
        }
        let run: Vec<(String, String)> = rec.run_metadata.into_iter().collect();
        let scene: Vec<(String, String)> = rec.scene_metadata.into_iter().collect();
        Ok((c, k, e, stream.complete(), run, scene))
    });
    let (c, k, e, complete, run, scene) = read.map_err(|m| raise(Kind::Recording, m))?;
    let out = PyDict::new(py);
    out.set_item("cycles", c.into_dict(py)?)?;
    out.set_item("constraints", k.into_dict(py)?)?;
    let ev = PyDict::new(py);
    let n = e.seq.len();
    ev.set_item("seq", typed_array(py, e.seq, &[n])?)?;
    ev.set_item("time_ns", typed_array(py, e.time_ns, &[n])?)?;
    ev.set_item("what", e.what)?;
    ev.set_item("value", e.value)?;
    out.set_item("events", ev)?;
    out.set_item("complete", complete)?;
    let meta = |kv: Vec<(String, String)>| -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for (k, v) in kv {
            d.set_item(k, v)?;
        }
        Ok(d)
    };
    out.set_item("run_metadata", meta(run)?)?;
    out.set_item("scene_metadata", meta(scene)?)?;
    Ok(out)
}
