//! Reading recordings back: the raw cycle records of a `vfd run --record` file
//! ([`read_cycles`], [`RecordStream`]) and `vfd export --csv` ([`export_csv`]): one CSV file per channel
//! group, for pandas and spreadsheets.
//!
//! * `cycles.csv`: one row per cycle: seq, time, operating state, mode, safety,
//!   limiter, hold reason, attempt, solver, iterations, tip error, path progress,
//!   smallest clearance, pair count, step and solve time, cycle compute and lateness,
//!   the input code and vector, and every joint's measured value, setpoint and `dq`.
//! * `constraints.csv`: one row per contact pair per cycle: seq, index, mesh, capsule,
//!   sub-segment, triangle, active, clearance, slack, the tool-axis and surface points
//!   and the normal (robot frame, m).
//! * `events.csv`: one row per change of the clients' intent (enabled, mode, gains)
//!   and of the operating state and the daemon's safety code.
//!
//! Codes are written by name (`Enabled`, `CommandTimeout`, ...), lengths in metres,
//! times in nanoseconds, as in the wire records.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use crate::wire::{
    FixtureState, HoldCode, LimiterCode, ModeCode, OperatingStateCode, SafetyCode, SolverCode,
};

use super::cycle::CycleInput;
use super::stream::RecordStream;

/// A recording could not be read or exported.
#[derive(Clone, Debug, thiserror::Error)]
pub enum ExportError {
    /// The file could not be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The file is not a recording of this version.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// Every cycle record of the file, in order, and whether the file was complete (a
/// file from a killed daemon has no footer; its records up to the last complete
/// chunk are returned). Holds them all in memory: for long recordings iterate a
/// [`RecordStream`] instead.
pub fn read_cycles(path: &Path) -> Result<(Vec<(CycleInput, FixtureState)>, bool), ExportError> {
    let mut stream = RecordStream::open(path)?;
    let mut out = Vec::new();
    while let Some(c) = stream.next_cycle() {
        out.push(*c?);
    }
    Ok((out, stream.complete()))
}

/// Text the CSV writers buffer before writing to their files, bytes.
const CSV_FLUSH_BYTES: usize = 1 << 20;

/// Rows written by [`export_csv`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ExportCounts {
    /// Rows of `cycles.csv`.
    pub cycles: usize,
    /// Rows of `constraints.csv`.
    pub constraints: usize,
    /// Rows of `events.csv`.
    pub events: usize,
    /// The recording was complete (not cut by a killed daemon).
    pub complete: bool,
}

/// The name of a wire code (`Enabled`, `CommandTimeout`), or `unknown(N)` for a code
/// this build does not know.
pub fn code_name<T: Copy>(
    code: u32,
    from: fn(u32) -> Result<T, crate::wire::UnknownCode>,
    n: fn(T) -> &'static str,
) -> String {
    from(code).map_or_else(|_| format!("unknown({code})"), |c| n(c).to_owned())
}

/// Writes `cycles.csv`, `constraints.csv` and `events.csv` of the recording into `dir`
/// (created if needed).
pub fn export_csv(recording: &Path, dir: &Path) -> Result<ExportCounts, ExportError> {
    let mut stream = RecordStream::open(recording)?;
    std::fs::create_dir_all(dir).map_err(|e| ExportError::Io {
        path: dir.to_owned(),
        message: e.to_string(),
    })?;
    let first = stream.next_cycle().transpose()?;
    let dof = first.as_ref().map_or(0, |b| b.1.dof as usize);
    let mut files = Vec::new();
    for name in ["cycles.csv", "constraints.csv", "events.csv"] {
        let path = dir.join(name);
        let f = std::fs::File::create(&path).map_err(|err| ExportError::Io {
            path: path.clone(),
            message: err.to_string(),
        })?;
        files.push((path, std::io::BufWriter::new(f)));
    }
    let flush = |texts: [&mut String; 3],
                 files: &mut Vec<(PathBuf, std::io::BufWriter<std::fs::File>)>| {
        for (text, (path, f)) in texts.into_iter().zip(files.iter_mut()) {
            f.write_all(text.as_bytes())
                .map_err(|err| ExportError::Io {
                    path: path.clone(),
                    message: err.to_string(),
                })?;
            text.clear();
        }
        Ok::<(), ExportError>(())
    };
    let mut c = String::new();
    let mut k = String::new();
    let mut e = String::new();
    c.push_str("seq,time_ns,operating_state,mode,safety,limiter,hold,attempt,solver,iterations,tip_error_m,progress,min_clearance_m,pairs,step_time_ns,solve_time_ns,compute_ns,lateness_ns,input_code,input_x,input_y,input_z");
    for j in 0..dof {
        let _ = write!(c, ",q{j},setpoint{j},dq{j}");
    }
    c.push('\n');
    k.push_str("seq,index,mesh,capsule,sub_segment,triangle,active,clearance_m,slack_m,axis_x,axis_y,axis_z,surface_x,surface_y,surface_z,normal_x,normal_y,normal_z\n");
    e.push_str("seq,time_ns,what,value\n");
    let mut constraints = 0;
    let mut events = 0;
    let mut last: Option<EventKey> = None;
    let mut cycles = 0usize;
    let mut next = first;
    while let Some(record) = next {
        let (input, s) = &*record;
        cycles += 1;
        let clearance = s
            .contacts()
            .iter()
            .map(|p| p.clearance_m)
            .fold(f64::INFINITY, f64::min);
        let _ = write!(
            c,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.seq,
            s.time_ns,
            code_name(
                s.operating_state,
                OperatingStateCode::from_code,
                OperatingStateCode::name
            ),
            code_name(s.mode, ModeCode::from_code, ModeCode::name),
            code_name(s.safety, SafetyCode::from_code, SafetyCode::name),
            code_name(s.limiter.code, LimiterCode::from_code, LimiterCode::name),
            code_name(s.hold.code, HoldCode::from_code, HoldCode::name),
            s.attempt,
            code_name(s.solver, SolverCode::from_code, SolverCode::name),
            s.iterations,
            s.tip_error_m,
            s.path.progress,
            clearance,
            s.pair_count,
            s.step_time_ns,
            s.solve_time_ns,
            s.timing.compute_ns,
            s.timing.lateness_ns,
            input.input_code,
            input.input[0],
            input.input[1],
            input.input[2],
        );
        for j in 0..dof {
            let _ = write!(c, ",{},{},{}", s.q_measured[j], s.q_setpoint[j], s.dq[j]);
        }
        c.push('\n');
        for (i, p) in s.contacts().iter().enumerate() {
            let _ = writeln!(
                k,
                "{},{i},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                s.seq,
                p.mesh,
                p.capsule,
                p.sub_segment,
                p.triangle,
                p.active,
                p.clearance_m,
                p.slack_m,
                p.p_axis_robot_m[0],
                p.p_axis_robot_m[1],
                p.p_axis_robot_m[2],
                p.p_surface_robot_m[0],
                p.p_surface_robot_m[1],
                p.p_surface_robot_m[2],
                p.normal_robot[0],
                p.normal_robot[1],
                p.normal_robot[2],
            );
            constraints += 1;
        }
        cycle_events(&mut last, input, s, &mut |what, value| {
            let _ = writeln!(e, "{},{},{what},{value}", s.seq, s.time_ns);
            events += 1;
        });
        if c.len() + k.len() + e.len() > CSV_FLUSH_BYTES {
            flush([&mut c, &mut k, &mut e], &mut files)?;
        }
        next = stream.next_cycle().transpose()?;
    }
    flush([&mut c, &mut k, &mut e], &mut files)?;
    for (path, f) in &mut files {
        f.flush().map_err(|err| ExportError::Io {
            path: path.clone(),
            message: err.to_string(),
        })?;
    }
    Ok(ExportCounts {
        cycles,
        constraints,
        events,
        complete: stream.complete(),
    })
}

/// What `events.csv` compares between cycles: the clients' intent (enabled, mode,
/// enable and gains epochs) and the daemon's operating state and safety code.
pub type EventKey = (u32, u32, u64, u64, u32, u32);

/// Calls `event(what, value)` for each change of the clients' intent and of the
/// operating state and safety code since `last` (every one for the first cycle), the
/// rows of `events.csv`, and updates `last`.
pub fn cycle_events(
    last: &mut Option<EventKey>,
    input: &CycleInput,
    s: &FixtureState,
    event: &mut dyn FnMut(&'static str, String),
) {
    let now = (
        input.enabled,
        input.mode,
        input.enable_epoch,
        input.gains_epoch,
        s.operating_state,
        s.safety,
    );
    let before = last.unwrap_or((u32::MAX, u32::MAX, u64::MAX, u64::MAX, u32::MAX, u32::MAX));
    if now.0 != before.0 || now.2 != before.2 {
        event("enabled", (input.enabled != 0).to_string());
    }
    if now.1 != before.1 {
        event(
            "mode",
            code_name(input.mode, ModeCode::from_code, ModeCode::name),
        );
    }
    if now.3 != before.3 {
        event(
            "gains",
            format!("{} {} {}", input.gains[0], input.gains[1], input.gains[2]),
        );
    }
    if now.4 != before.4 {
        event(
            "operating_state",
            code_name(
                s.operating_state,
                OperatingStateCode::from_code,
                OperatingStateCode::name,
            ),
        );
    }
    if now.5 != before.5 {
        event(
            "safety",
            code_name(s.safety, SafetyCode::from_code, SafetyCode::name),
        );
    }
    *last = Some(now);
}
