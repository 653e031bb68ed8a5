//! The replay driver: the scene rebuilt from the file, the daemon's control thread on
//! a [`ReplayBackend`], one recorded cycle after another.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use vf_core::backend::MeasuredState;
use vf_core::control_loop::{ControlLoop, LoopInput, LoopSettings};
use vf_core::controller::{Controller, ControllerOptions, OperatorInput};
use vf_core::robot::JointVector;
use vf_core::scene::Scene;

use crate::daemon::{
    ControlPorts, ControlThread, DaemonBackend, DaemonConfig, HandSample, InputSample, Intent,
    Mode, Published, ReplayBackend, Summary, load_scenes,
};
use crate::record::{CycleInput, InputCode, check_scene};
use crate::rt::{Tick, latest_cell, spsc_ring};
use crate::wire::{FixtureState, ModeCode, SafetyCode};

use super::diff::StateDiffer;
use super::{Difference, Recording, ReplayError, ReplayReport};

/// How to replay.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ReplayOptions {
    /// Pace the replay at this multiple of the recorded time (1.0: real time); `None`:
    /// as fast as it runs.
    pub speed: Option<f64>,
    /// Stop at the first difference (default: go on and count every differing cycle).
    pub stop_at_first: bool,
}

/// The intent the recorded cycle ran under (the lease bookkeeping from the state).
fn recorded_intent(input: &CycleInput, state: &FixtureState) -> Intent {
    Intent {
        enabled: input.enabled != 0,
        enable_epoch: input.enable_epoch,
        mode: match ModeCode::from_code(input.mode) {
            Ok(ModeCode::Teleop) => Mode::Teleop,
            _ => Mode::HandsOn,
        },
        admittance_gain: input.gains[0],
        teleop_gain: input.gains[1],
        k_r: input.gains[2],
        gains_epoch: input.gains_epoch,
        lease_holder: state.commands.lease_holder,
        holder_seen_ns: 0,
        lease_start_serial: 0,
        commands: state.commands,
    }
}

/// The loop input the recorded cycle stepped with.
fn recorded_input(input: &CycleInput) -> Result<LoopInput, String> {
    let v = Vector3::from(input.input);
    Ok(match InputCode::from_u32(input.input_code) {
        Some(InputCode::Hold) => LoopInput::Operator(OperatorInput::Hold),
        Some(InputCode::ForceSensor) => LoopInput::ForceSensor,
        Some(InputCode::Force) => LoopInput::Operator(OperatorInput::HandsOn { force_tool_n: v }),
        Some(InputCode::Velocity) => {
            LoopInput::Operator(OperatorInput::Teleop { deflection_tool: v })
        }
        None => return Err(format!("input_code {} is unknown", input.input_code)),
    })
}

/// The measurement the recorded cycle read (`None`: the read failed).
fn recorded_measurement(input: &CycleInput) -> Option<MeasuredState> {
    (input.measured_valid != 0).then(|| {
        let has = input.has_force != 0;
        MeasuredState {
            time_s: input.measured_time_s,
            seq: input.measured_seq,
            q: JointVector::from(input.measured_q),
            force_tool_n: has.then(|| Vector3::from(input.force_tool_n)),
            torque_tool_nm: has.then(|| Vector3::from(input.torque_tool_nm)),
        }
    })
}

/// The safety hold the live cycle decided before the step (the step's own outcomes,
/// a refused write and the controller's FAULT, are derived again).
fn decided_safety(state: &FixtureState) -> SafetyCode {
    match SafetyCode::from_code(state.safety) {
        Ok(SafetyCode::ControllerFault | SafetyCode::BackendFault) | Err(_) => SafetyCode::None,
        Ok(s) => s,
    }
}

/// The tick the recorded cycle woke on.
fn recorded_tick(state: &FixtureState) -> Tick {
    let lateness = u64::try_from(state.timing.lateness_ns).unwrap_or(0);
    Tick {
        index: state.seq,
        deadline_ns: state.time_ns.saturating_sub(lateness),
        woke_ns: state.time_ns,
        lateness_ns: lateness,
        missed: 0,
    }
}

/// Where a replay's records go (the live view of `vfd replay --foxglove`).
pub trait ReplaySink {
    /// The rebuilt controller scene, once, before the first cycle; an error stops the
    /// replay ([`ReplayError::Sink`]).
    fn scene(&mut self, _scene: &Scene) -> Result<(), String> {
        Ok(())
    }
    /// Every replayed cycle's record.
    fn cycle(&mut self, record: &Published);
}

impl<F: FnMut(&Published)> ReplaySink for F {
    fn cycle(&mut self, record: &Published) {
        self(record);
    }
}

/// Replays `recording` (see the module docs); `sink` sees every replayed record.
pub fn replay(
    recording: &Recording,
    options: &ReplayOptions,
    mut sink: impl FnMut(&Published),
) -> Result<ReplayReport, ReplayError> {
    replay_into(recording, options, &mut sink)
}

/// [`replay`] into a [`ReplaySink`] that also sees the rebuilt scene.
pub fn replay_into(
    recording: &Recording,
    options: &ReplayOptions,
    sink: &mut dyn ReplaySink,
) -> Result<ReplayReport, ReplayError> {
    let started = Instant::now();
    let mut thread = build(recording)?;
    sink.scene(thread.scene())
        .map_err(|message| ReplayError::Sink {
            path: recording.path.clone(),
            message,
        })?;
    let setup_s = started.elapsed().as_secs_f64();
    let mut report = ReplayReport {
        cycles: 0,
        recorded: 0,
        differing_cycles: 0,
        first: None,
        recorded_s: 0.0,
        setup_s,
        replay_s: 0.0,
        complete: false,
    };
    let mut stream = recording.cycles()?;
    let run_started = Instant::now();
    // A reader thread decompresses and decodes ahead (on another CPU), so that the
    // replaying thread runs the controller only.
    // Batches, so that the replaying thread is woken once per batch, not per cycle.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Vec<CycleResult>>(READ_AHEAD / BATCH);
    let (driven, complete) = std::thread::scope(|scope| {
        let reader = scope.spawn(move || {
            let mut batch = Vec::with_capacity(BATCH);
            while let Some(record) = stream.next_cycle() {
                let failed = record.is_err();
                batch.push(record.map(|b| *b));
                if batch.len() == BATCH || failed {
                    let full = std::mem::replace(&mut batch, Vec::with_capacity(BATCH));
                    if tx.send(full).is_err() || failed {
                        return stream.complete();
                    }
                }
            }
            if !batch.is_empty() {
                let _ = tx.send(batch);
            }
            stream.complete()
        });
        let driven = drive(
            recording,
            options,
            &mut thread,
            &mut report,
            rx,
            run_started,
            sink,
        );
        (driven, reader.join().unwrap_or(false))
    });
    driven?;
    report.complete = complete;
    report.replay_s = run_started.elapsed().as_secs_f64();
    Ok(report)
}

/// Records read ahead by the reader thread.
const READ_AHEAD: usize = 512;
/// Records per hand-over from the reader thread.
const BATCH: usize = 64;

type CycleResult = Result<(CycleInput, FixtureState), crate::record::ExportError>;

/// Replays the records from `records` into `thread`, filling `report`.
fn drive(
    recording: &Recording,
    options: &ReplayOptions,
    thread: &mut ControlThread,
    report: &mut ReplayReport,
    records: std::sync::mpsc::Receiver<Vec<CycleResult>>,
    run_started: Instant,
    sink: &mut dyn ReplaySink,
) -> Result<(), ReplayError> {
    let mut r = Replayer {
        recording,
        options,
        thread,
        report,
        run_started,
        sink,
        differ: StateDiffer::new(),
        t0_ns: None,
        stopped: false,
    };
    // By reference: a record is about 9 KB, not worth a copy per cycle.
    for batch in records {
        for record in &batch {
            let (input, state) = record.as_ref().map_err(|e| ReplayError::Read(e.clone()))?;
            r.record(input, state)?;
        }
    }
    Ok(())
}

/// The replay's state between records.
struct Replayer<'a> {
    recording: &'a Recording,
    options: &'a ReplayOptions,
    thread: &'a mut ControlThread,
    report: &'a mut ReplayReport,
    run_started: Instant,
    sink: &'a mut dyn ReplaySink,
    differ: StateDiffer,
    t0_ns: Option<u64>,
    stopped: bool,
}

impl Replayer<'_> {
    /// One record: checked, loaded, replayed, compared.
    fn record(&mut self, input: &CycleInput, state: &FixtureState) -> Result<(), ReplayError> {
        let index = self.report.recorded;
        self.report.recorded += 1;
        let t0 = *self.t0_ns.get_or_insert(state.time_ns);
        self.report.recorded_s = state.time_ns.saturating_sub(t0) as f64 * 1e-9;
        if self.stopped {
            return Ok(()); // counting the rest of the file
        }
        let expected_cycle = index as u64;
        if input.cycle != expected_cycle {
            return Err(ReplayError::Gap {
                path: self.recording.path.clone(),
                index,
                expected: expected_cycle,
                found: input.cycle,
            });
        }
        if let Some(speed) = self.options.speed {
            pace(self.run_started, state.time_ns.saturating_sub(t0), speed);
        }
        let loop_input = recorded_input(input).map_err(|message| ReplayError::Format {
            path: self.recording.path.clone(),
            message: format!("record {index} (cycle {}): {message}", input.cycle),
        })?;
        if let DaemonBackend::Replay(b) = self.thread.backend_mut() {
            b.load(
                recorded_measurement(input),
                input.write_failed != 0,
                state.backend_time_s,
            );
        }
        let intent = recorded_intent(input, state);
        self.thread.replay_cycle(
            &recorded_tick(state),
            &intent,
            loop_input,
            decided_safety(state),
        );
        self.report.cycles += 1;
        let replayed = self.thread.record();
        self.sink.cycle(replayed);
        if let Some(d) = self.differ.first_difference(state, &replayed.state) {
            self.report.differing_cycles += 1;
            if self.report.first.is_none() {
                self.report.first = Some(Difference {
                    index,
                    cycle: input.cycle,
                    seq: state.seq,
                    time_ns: state.time_ns,
                    field: d,
                });
            }
            self.stopped = self.options.stop_at_first;
        }
        Ok(())
    }
}

/// Sleeps until `offset_ns` of recorded time, at `speed`, has passed since `start`.
fn pace(start: Instant, offset_ns: u64, speed: f64) {
    if !(speed.is_finite() && speed > 0.0) {
        return;
    }
    let due = Duration::from_secs_f64(offset_ns as f64 * 1e-9 / speed);
    let now = start.elapsed();
    if due > now {
        std::thread::sleep(due - now);
    }
}

/// The control thread of the recorded run, rebuilt from the file.
fn build(recording: &Recording) -> Result<ControlThread, ReplayError> {
    let scene_err = |message: String| ReplayError::Scene {
        path: recording.path.clone(),
        message,
    };
    let dir = std::env::temp_dir().join(format!(
        "vfd-replay-{}-{:x}",
        std::process::id(),
        crate::rt::now_ns()
    ));
    let scene_path = recording
        .scene
        .materialize(&dir)
        .map_err(|e| scene_err(e.to_string()))?;
    let run = &recording.run;
    let loaded = load_scenes(&scene_path, run.seed);
    let _ = std::fs::remove_dir_all(&dir);
    let mut control = loaded.map_err(|e| scene_err(e.to_string()))?.control;
    control.controller.rate_hz = run.rate_hz;
    check_scene(&recording.scene_metadata, &control).map_err(|e| scene_err(e.to_string()))?;
    let controller = Controller::new(
        &control,
        ControllerOptions {
            backend: run.qp_backend,
            fallback: true,
        },
    )
    .map_err(|e| scene_err(format!("controller: {e}")))?;
    let cycle = ControlLoop::new(controller, LoopSettings::default(), &control.home_q)
        .map_err(|e| scene_err(format!("controller: {e}")))?;
    let mut config = DaemonConfig::new(scene_path);
    config.rate_hz = run.rate_hz;
    config.mode = run.mode;
    config.force_source = run.force_source;
    config.qp_backend = run.qp_backend;
    let backend = DaemonBackend::Replay(ReplayBackend::new(control.robot.dof()));
    let (_intent_w, intent) = latest_cell(recorded_intent(
        &CycleInput::zeroed(),
        &FixtureState::zeroed(),
    ));
    let (_input_w, input) = latest_cell(InputSample::NONE);
    let (_hand_w, hand) = latest_cell(HandSample::NONE);
    // The records also stay in the thread (`ControlThread::record`); the ring's
    // refusals once full are harmless here.
    let (out, _records) = spsc_ring::<Published>(2).map_err(|e| scene_err(format!("ring: {e}")))?;
    let (summary, _summary_r) = latest_cell(Summary::new(config.period_ns()));
    let ports = ControlPorts {
        intent,
        input,
        hand,
        out,
        summary,
        io_thread: None,
    };
    Ok(ControlThread::new(
        cycle,
        control,
        backend,
        ports,
        &config,
        Arc::new(AtomicBool::new(false)),
    ))
}
