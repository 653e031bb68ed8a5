//! The control thread's cycle: the daemon's safety checks around vf-core's
//! [`ControlLoop`], and the records it hands to the IO thread.
//!
//! One cycle, after the period timer's wake-up:
//!
//! ```text
//! intent (cell) ─► enable / disable / gains / mode
//! ControlLoop::read(backend) ─► stale? (seq not increasing for measurement_timeout)
//! input: lease? holder heard within command_timeout? newest command valid and fresh?
//!        ─► LoopInput (hold with the daemon's SafetyCode otherwise)
//! hand (cell, simulation) ─► the simulated handle
//! ControlLoop::step(scene, backend, input) ─► StepReport
//! FixtureState + CRTK records ─► ring (push in place) ─► unpark the IO thread
//! ```
//!
//! Nothing here allocates, locks, or does IO after [`ControlThread::new`] (the test
//! `daemon_alloc` counts it over 10,000 cycles with contacts active).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::Thread;

use nalgebra::Vector3;
use vf_core::backend::{MeasuredState, RobotBackend};
use vf_core::control_loop::{ControlLoop, LoopError, LoopInput};
use vf_core::controller::{Limiter, OperatingState, OperatorInput, StepReport};
use vf_core::robot::{JointVector, KinematicsWorkspace, MAX_DOF};
use vf_core::scene::Scene;

use crate::rt::{CellReader, CellWriter, CycleStats, Producer, Tick, now_ns};
use crate::wire::{
    CartesianPose, FixtureState, HISTOGRAM_BINS, JointState, LimiterCode, OperatingStateCode,
    OperatingStateMsg, SafetyCode, flag,
};

use crate::record::{CycleInput, InputCode};

use super::backend::DaemonBackend;
use super::config::{DaemonConfig, ForceSource, Mode};
use super::session::{HandSample, InputKind, InputSample, Intent, mode_code};

/// One cycle's records, as the IO thread publishes them.
#[derive(Clone, Copy, Debug)]
pub struct Published {
    /// What the cycle consumed (recorded, not published).
    pub input: CycleInput,
    /// The fixture state.
    pub state: FixtureState,
    /// `measured_js`.
    pub measured: JointState,
    /// `setpoint_js`.
    pub setpoint: JointState,
    /// `measured_cp`.
    pub pose: CartesianPose,
    /// `operating_state`.
    pub operating: OperatingStateMsg,
}

impl Published {
    /// All zero.
    pub const fn zeroed() -> Self {
        Self {
            input: CycleInput::zeroed(),
            state: FixtureState::zeroed(),
            measured: JointState::zeroed(),
            setpoint: JointState::zeroed(),
            pose: CartesianPose::zeroed(),
            operating: OperatingStateMsg::zeroed(),
        }
    }
}

/// Counts per code of the limiter, the hold reason and the daemon's safety hold.
pub const LIMITER_CODES: usize = 6;
/// Hold-reason codes.
pub const HOLD_CODES: usize = 15;
/// Safety codes.
pub const SAFETY_CODES: usize = 7;

/// The control thread hands its summary to the main thread every this many cycles.
pub const SUMMARY_EVERY: u64 = 16;

/// What the control thread has done so far (fixed size; read by the main thread for
/// the status line and the summary).
#[derive(Clone, Copy, Debug)]
pub struct Summary {
    /// Cycles run.
    pub cycles: u64,
    /// The newest operating state.
    pub operating_state: OperatingStateCode,
    /// The newest safety code.
    pub safety: SafetyCode,
    /// The newest limiter.
    pub limiter: LimiterCode,
    /// Path progress of the newest cycle, 0..=1 (NaN: unknown).
    pub progress: f64,
    /// Largest progress so far.
    pub max_progress: f64,
    /// The tip reached the path's end (`at_end`) at least once.
    pub reached_end: bool,
    /// Newest tip error, m.
    pub tip_error_m: f64,
    /// Largest tip error while enabled and moving, m.
    pub max_tip_error_m: f64,
    /// Sum of tip errors of moving cycles, m (mean = sum / moving cycles).
    pub sum_tip_error_m: f64,
    /// Cycles that moved (`dq != 0`).
    pub moving_cycles: u64,
    /// Smallest clearance of any pair seen, m (infinite: none).
    pub min_clearance_m: f64,
    /// Newest smallest clearance, m.
    pub clearance_m: f64,
    /// Cycles per limiter code.
    pub limiters: [u64; LIMITER_CODES],
    /// Cycles per hold code.
    pub holds: [u64; HOLD_CODES],
    /// Cycles per safety code.
    pub safety_counts: [u64; SAFETY_CODES],
    /// Re-syncs of the plan to the encoders.
    pub resyncs: u64,
    /// Cycles whose measurement was not new.
    pub stale_reads: u64,
    /// Backend errors (read or write).
    pub backend_errors: u64,
    /// The simulator's contact onsets (ground truth; 0 without a simulator).
    pub sim_contacts: u32,
    /// The simulator's deepest penetration, m.
    pub sim_max_penetration_m: f64,
    /// Loop timing.
    pub timing: CycleStats,
    /// Newest compute time, ns.
    pub compute_ns: u64,
    /// Records the ring refused (the IO thread fell behind).
    pub records_lost: u64,
}

impl Summary {
    /// Nothing done yet, for a loop of period `period_ns`.
    pub fn new(period_ns: u64) -> Self {
        Self {
            cycles: 0,
            operating_state: OperatingStateCode::Disabled,
            safety: SafetyCode::None,
            limiter: LimiterCode::None,
            progress: f64::NAN,
            max_progress: 0.0,
            reached_end: false,
            tip_error_m: f64::NAN,
            max_tip_error_m: 0.0,
            sum_tip_error_m: 0.0,
            moving_cycles: 0,
            min_clearance_m: f64::INFINITY,
            clearance_m: f64::INFINITY,
            limiters: [0; LIMITER_CODES],
            holds: [0; HOLD_CODES],
            safety_counts: [0; SAFETY_CODES],
            resyncs: 0,
            stale_reads: 0,
            backend_errors: 0,
            sim_contacts: 0,
            sim_max_penetration_m: 0.0,
            timing: CycleStats::new(period_ns, period_ns / 2),
            compute_ns: 0,
            records_lost: 0,
        }
    }
}

/// The ends of the hand-offs the control thread owns.
pub struct ControlPorts {
    /// What the clients want.
    pub intent: CellReader<Intent>,
    /// The lease holder's newest command.
    pub input: CellReader<InputSample>,
    /// The simulated hand.
    pub hand: CellReader<HandSample>,
    /// Records to publish.
    pub out: Producer<Published>,
    /// The summary for the main thread.
    pub summary: CellWriter<Summary>,
    /// The IO thread, woken after each record.
    pub io_thread: Option<Thread>,
}

/// The limits the control thread checks (ns).
#[derive(Clone, Copy, Debug)]
struct Timeouts {
    command_ns: u64,
    measurement_ns: u64,
}

/// The control thread's state: the loop, the robot, the hand-offs.
pub struct ControlThread {
    cycle: ControlLoop,
    scene: Scene,
    backend: DaemonBackend,
    ports: ControlPorts,
    timeouts: Timeouts,
    force_source: ForceSource,
    period_ns: u64,
    kin: KinematicsWorkspace,
    record: Box<Published>,
    summary: Summary,
    applied_enable_epoch: u64,
    applied_gains_epoch: u64,
    last_fresh_ns: u64,
    previous: Option<MeasuredState>,
    stop: Arc<AtomicBool>,
    compute_ns: Vec<u32>,
}

impl ControlThread {
    /// The control thread's state (allocates its buffers once).
    pub fn new(
        cycle: ControlLoop,
        scene: Scene,
        backend: DaemonBackend,
        ports: ControlPorts,
        config: &DaemonConfig,
        stop: Arc<AtomicBool>,
    ) -> Self {
        let period_ns = config.period_ns();
        let mut record = Box::new(Published::zeroed());
        record.state.timing.period_ns = period_ns;
        record.state.path.length_m = scene.path.length_m();
        let kin = KinematicsWorkspace::new(&scene.robot);
        Self {
            cycle,
            scene,
            backend,
            ports,
            timeouts: Timeouts {
                command_ns: (config.command_timeout_s * 1e9) as u64,
                measurement_ns: (config.measurement_timeout_s * 1e9) as u64,
            },
            force_source: config.force_source,
            period_ns,
            kin,
            record,
            summary: Summary::new(period_ns),
            applied_enable_epoch: 0,
            applied_gains_epoch: 0,
            last_fresh_ns: now_ns(),
            previous: None,
            stop,
            compute_ns: Vec::with_capacity(config.measure_cycles),
        }
    }

    /// Whether the daemon is stopping.
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    /// The summary so far.
    pub fn summary(&self) -> &Summary {
        &self.summary
    }

    /// Ends the run: the robot holds where it is (the last setpoint, written again),
    /// the simulator stops; returns the summary and, in measurement mode, every
    /// cycle's compute time (ns, in cycle order).
    pub fn finish(mut self) -> (Summary, Vec<u32>) {
        let _ = self.cycle.hold(&mut self.backend);
        if let Some(t) = self.backend.sim_truth() {
            self.summary.sim_contacts = t.contacts.events;
            self.summary.sim_max_penetration_m = t.contacts.max_penetration_m;
        }
        self.backend.shutdown();
        (self.summary, self.compute_ns)
    }

    /// One cycle after the timer's `tick` (see the module docs).
    pub fn run_cycle(&mut self, tick: &Tick) {
        let now = tick.woke_ns;
        let intent = *self.ports.intent.latest().0;
        self.apply_intent(&intent);
        let (measured, safety) = self.read(now);
        let (input, safety) = match safety {
            SafetyCode::None => self.input(&intent, now),
            s => (LoopInput::Operator(OperatorInput::Hold), s),
        };
        self.apply_hand(now, measured.as_ref());
        self.execute(tick, &intent, measured, input, safety);
    }

    /// One recorded cycle again (`vfd replay`): the recorded intent, the measurement
    /// the replay backend was loaded with, and the input and safety hold the live
    /// cycle decided (its timeouts and lease checks are the live clock's and are not
    /// decided again); from there the same phases as [`Self::run_cycle`].
    pub fn replay_cycle(
        &mut self,
        tick: &Tick,
        intent: &Intent,
        input: LoopInput,
        decided: SafetyCode,
    ) {
        self.apply_intent(intent);
        let (measured, read_safety) = self.read(tick.woke_ns);
        let safety = match read_safety {
            SafetyCode::BackendFault => SafetyCode::BackendFault,
            _ => decided,
        };
        self.apply_hand(tick.woke_ns, measured.as_ref());
        self.execute(tick, intent, measured, input, safety);
    }

    /// The phases after the decision: the step, the records, the hand-off.
    fn execute(
        &mut self,
        tick: &Tick,
        intent: &Intent,
        measured: Option<MeasuredState>,
        input: LoopInput,
        safety: SafetyCode,
    ) {
        self.fill_input(tick, intent, measured.as_ref(), &input);
        let stepped = match measured {
            Some(_) => match self.cycle.step(&self.scene, &mut self.backend, input) {
                Ok((c, _)) => {
                    self.summary.resyncs += u64::from(c.resynced);
                    Some(c.setpoint)
                }
                Err(_) => {
                    self.summary.backend_errors += 1;
                    None
                }
            },
            None => None,
        };
        self.record.input.write_failed = flag(measured.is_some() && stepped.is_none());
        let safety = match (stepped, safety) {
            (None, SafetyCode::None) => SafetyCode::BackendFault,
            (_, s) => s,
        };
        let safety = if safety == SafetyCode::None
            && self.cycle.controller().state() == OperatingState::Fault
        {
            SafetyCode::ControllerFault
        } else {
            safety
        };
        self.fill(tick, intent, measured.as_ref(), safety);
        self.hand_off(tick);
    }

    /// Enable, disable, gains, from the clients' intent.
    fn apply_intent(&mut self, intent: &Intent) {
        let ctl = self.cycle.controller_mut();
        if intent.enabled {
            if intent.enable_epoch != self.applied_enable_epoch {
                ctl.enable();
                self.applied_enable_epoch = intent.enable_epoch;
            }
        } else if ctl.state() != OperatingState::Disabled {
            ctl.disable();
        }
        if intent.gains_epoch != self.applied_gains_epoch {
            let c = &mut self.scene.controller;
            c.admittance_gain = intent.admittance_gain;
            c.teleop_gain = intent.teleop_gain;
            c.k_r = intent.k_r;
            self.applied_gains_epoch = intent.gains_epoch;
        }
    }

    /// Reads the robot: the measurement, or the safety code that holds.
    fn read(&mut self, now: u64) -> (Option<MeasuredState>, SafetyCode) {
        match self.cycle.read(&mut self.backend) {
            Ok(m) => {
                let fresh = self.previous.is_none_or(|p| m.seq > p.seq);
                if fresh {
                    self.last_fresh_ns = now;
                } else {
                    self.summary.stale_reads += 1;
                }
                let stale = now.saturating_sub(self.last_fresh_ns) > self.timeouts.measurement_ns;
                (
                    Some(m),
                    if stale {
                        SafetyCode::MeasurementStale
                    } else {
                        SafetyCode::None
                    },
                )
            }
            Err(LoopError::Read(_) | LoopError::Write(_) | LoopError::NoMeasurement) => {
                self.summary.backend_errors += 1;
                (None, SafetyCode::BackendFault)
            }
        }
    }

    /// The loop's input from the intent and the newest command, or a hold and why.
    fn input(&mut self, intent: &Intent, now: u64) -> (LoopInput, SafetyCode) {
        let hold = LoopInput::Operator(OperatorInput::Hold);
        if intent.lease_holder == 0 || !intent.enabled {
            return (hold, SafetyCode::NoLease);
        }
        if now.saturating_sub(intent.holder_seen_ns) > self.timeouts.command_ns {
            return (hold, SafetyCode::CommandTimeout);
        }
        let wanted = match (intent.mode, self.force_source) {
            (Mode::HandsOn, ForceSource::RobotSensor) => {
                return (LoopInput::ForceSensor, SafetyCode::None);
            }
            (Mode::HandsOn, ForceSource::ServoCf) => InputKind::Force,
            (Mode::Teleop, _) => InputKind::Velocity,
        };
        let sample = *self.ports.input.latest().0;
        // Nothing yet, or only an earlier lease's command: no command of this lease.
        if sample.serial <= intent.lease_start_serial {
            return (hold, SafetyCode::CommandTimeout);
        }
        // Before the kind: the holder's command of the wrong kind (a force in
        // teleoperation) is a rejected command too, not a silent holder.
        if !sample.valid {
            return (hold, SafetyCode::CommandRejected);
        }
        if sample.kind != wanted {
            return (hold, SafetyCode::CommandTimeout);
        }
        if now.saturating_sub(sample.received_ns) > self.timeouts.command_ns {
            return (hold, SafetyCode::CommandTimeout);
        }
        let v = Vector3::from(sample.value);
        let input = match wanted {
            InputKind::Force => OperatorInput::HandsOn { force_tool_n: v },
            _ => OperatorInput::Teleop { deflection_tool: v },
        };
        (LoopInput::Operator(input), SafetyCode::None)
    }

    /// The simulated hand: its newest force while fresh, else none.
    fn apply_hand(&mut self, now: u64, measured: Option<&MeasuredState>) {
        let hand = *self.ports.hand.latest().0;
        let fresh =
            hand.serial != 0 && now.saturating_sub(hand.received_ns) <= self.timeouts.command_ns;
        let force = if fresh {
            Vector3::from(hand.force_robot_n)
        } else {
            Vector3::zeros()
        };
        if let Some(m) = measured {
            let _ = self.scene.robot.forward_kinematics(&mut self.kin, &m.q);
        }
        let rotation = self.kin.tool_pose().rotation;
        self.backend.set_hand_force(force, &rotation);
    }

    /// What this cycle consumes, for the recording.
    fn fill_input(
        &mut self,
        tick: &Tick,
        intent: &Intent,
        measured: Option<&MeasuredState>,
        input: &LoopInput,
    ) {
        let r = &mut self.record.input;
        r.seq = tick.index;
        r.cycle = self.summary.cycles;
        r.measured_valid = flag(measured.is_some());
        if let Some(m) = measured {
            r.measured_time_s = m.time_s;
            r.measured_seq = m.seq;
            r.measured_q.copy_from_slice(m.q.as_slice());
            r.has_force = flag(m.force_tool_n.is_some());
            let f = m.force_tool_n.unwrap_or_else(Vector3::zeros);
            let t = m.torque_tool_nm.unwrap_or_else(Vector3::zeros);
            r.force_tool_n = [f.x, f.y, f.z];
            r.torque_tool_nm = [t.x, t.y, t.z];
        }
        let (code, v) = match input {
            LoopInput::ForceSensor => (InputCode::ForceSensor, Vector3::zeros()),
            LoopInput::Operator(OperatorInput::Hold) => (InputCode::Hold, Vector3::zeros()),
            LoopInput::Operator(OperatorInput::HandsOn { force_tool_n }) => {
                (InputCode::Force, *force_tool_n)
            }
            LoopInput::Operator(OperatorInput::Teleop { deflection_tool }) => {
                (InputCode::Velocity, *deflection_tool)
            }
        };
        r.input_code = code as u32;
        r.input = [v.x, v.y, v.z];
        r.enabled = flag(intent.enabled);
        r.mode = mode_code(intent.mode).code();
        r.enable_epoch = intent.enable_epoch;
        r.gains_epoch = intent.gains_epoch;
        r.gains = [intent.admittance_gain, intent.teleop_gain, intent.k_r];
    }

    /// Fills this cycle's records in place.
    fn fill(
        &mut self,
        tick: &Tick,
        intent: &Intent,
        measured: Option<&MeasuredState>,
        safety: SafetyCode,
    ) {
        let report: &StepReport = self.cycle.controller().report();
        let dof = self.scene.robot.dof();
        let r = &mut *self.record;
        let s = &mut r.state;
        s.fill_step(report);
        s.seq = tick.index;
        s.time_ns = tick.woke_ns;
        s.backend_time_s = self.backend.time_s();
        s.mode = mode_code(intent.mode).code();
        s.dof = dof as u32;
        s.path_index = 0;
        s.safety = safety.code();
        s.commands = intent.commands;
        s.command_age_ns = now_ns_since(tick.woke_ns, intent.holder_seen_ns);
        s.measurement_age_ns = tick.woke_ns.saturating_sub(self.last_fresh_ns);
        let q_cmd = *self.cycle.q_cmd();
        let q_meas = measured.map_or(q_cmd, |m| m.q);
        copy_joints(&mut s.q_measured, &q_meas, dof);
        copy_joints(&mut s.q_setpoint, &q_cmd, dof);
        // The tip pose from the encoders (the kinematics ran on them in apply_hand).
        let pose = self.kin.tool_pose();
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        s.tip_position_robot_m = [t.x, t.y, t.z];
        s.tip_orientation_robot_xyzw = [q.i, q.j, q.k, q.w];
        s.records_lost = self.ports.out.dropped();

        let period_s = self.period_ns as f64 * 1e-9;
        r.measured.dof = dof as u32;
        r.measured.seq = tick.index;
        r.measured.time_ns = tick.woke_ns;
        copy_joints(&mut r.measured.position, &q_meas, dof);
        if let (Some(m), Some(p)) = (measured, self.previous) {
            let dt = m.time_s - p.time_s;
            for i in 0..dof {
                r.measured.velocity[i] = if dt > 0.0 {
                    (m.q[i] - p.q[i]) / dt
                } else {
                    0.0
                };
            }
        }
        r.setpoint.dof = dof as u32;
        r.setpoint.seq = tick.index;
        r.setpoint.time_ns = tick.woke_ns;
        copy_joints(&mut r.setpoint.position, &q_cmd, dof);
        for i in 0..dof {
            r.setpoint.velocity[i] = report.dq[i] / period_s;
        }
        r.pose.seq = tick.index;
        r.pose.time_ns = tick.woke_ns;
        r.pose.position_m = s.tip_position_robot_m;
        r.pose.orientation_xyzw = s.tip_orientation_robot_xyzw;
        r.operating.state = s.operating_state;
        r.operating.is_homed = flag(true);
        r.operating.is_busy = flag(false);
        r.operating.seq = tick.index;
        r.operating.time_ns = tick.woke_ns;
        if let Some(m) = measured {
            self.previous = Some(*m);
        }
        Self::tally(&mut self.summary, report, s, safety);
    }

    /// Adds this cycle to the summary.
    fn tally(sum: &mut Summary, report: &StepReport, s: &FixtureState, safety: SafetyCode) {
        sum.cycles += 1;
        sum.operating_state =
            OperatingStateCode::from_code(s.operating_state).unwrap_or(OperatingStateCode::Fault);
        sum.safety = safety;
        sum.limiter = LimiterCode::from_code(s.limiter.code).unwrap_or(LimiterCode::Hold);
        if let Some(slot) = sum.limiters.get_mut(s.limiter.code as usize) {
            *slot += 1;
        }
        if let Limiter::Hold(_) = report.limiter
            && let Some(slot) = sum.holds.get_mut(s.hold.code as usize)
        {
            *slot += 1;
        }
        if let Some(slot) = sum.safety_counts.get_mut(safety.code() as usize) {
            *slot += 1;
        }
        if let Some(p) = report.path {
            sum.progress = p.progress;
            sum.max_progress = sum.max_progress.max(p.progress);
            sum.reached_end |= p.at_end;
        }
        sum.tip_error_m = report.tip_error_m;
        let moving = report.dq.iter().any(|x| *x != 0.0);
        if moving && report.tip_error_m.is_finite() {
            sum.moving_cycles += 1;
            sum.sum_tip_error_m += report.tip_error_m;
            sum.max_tip_error_m = sum.max_tip_error_m.max(report.tip_error_m);
        }
        let clearance = report
            .pairs()
            .iter()
            .map(|p| p.clearance_m)
            .fold(f64::INFINITY, f64::min);
        sum.clearance_m = clearance;
        sum.min_clearance_m = sum.min_clearance_m.min(clearance);
    }

    /// Timing into the record, the record into the ring, the IO thread woken.
    fn hand_off(&mut self, tick: &Tick) {
        if let Some(t) = self.backend.sim_truth() {
            self.summary.sim_contacts = t.contacts.events;
            self.summary.sim_max_penetration_m = t.contacts.max_penetration_m;
        }
        let end = now_ns();
        let timing = &mut self.record.state.timing;
        let stats = &self.summary.timing;
        timing.period_ns = self.period_ns;
        timing.lateness_ns = i64::try_from(tick.lateness_ns).unwrap_or(i64::MAX);
        timing.compute_ns = end.saturating_sub(tick.woke_ns);
        timing.overruns = stats.overruns();
        timing.worst_lateness_ns = i64::try_from(stats.worst_lateness_ns()).unwrap_or(i64::MAX);
        timing.worst_compute_ns = stats.worst_compute_ns();
        copy_bins(&mut timing.lateness_histogram, stats.lateness().bins());
        copy_bins(&mut timing.compute_histogram, stats.compute().bins());
        if self.ports.out.push_ref(&self.record).is_err() {
            self.summary.records_lost = self.ports.out.dropped();
        }
        if let Some(t) = &self.ports.io_thread {
            t.unpark();
        }
        let end = now_ns();
        self.summary.compute_ns = end.saturating_sub(tick.woke_ns);
        if self.compute_ns.len() < self.compute_ns.capacity() {
            // Within the capacity allocated before the loop: no allocation.
            self.compute_ns
                .push(u32::try_from(self.summary.compute_ns).unwrap_or(u32::MAX));
        }
        self.summary.timing.record(tick, end);
        // The main thread reads it for a status line a few times a second: every 16th
        // cycle is plenty, and saves copying a kilobyte every cycle.
        if self.summary.cycles % SUMMARY_EVERY == 1 {
            self.ports.summary.store(self.summary);
        }
    }

    /// The loop (for tests).
    pub fn control_loop(&self) -> &ControlLoop {
        &self.cycle
    }

    /// The backend (for tests).
    pub fn backend(&self) -> &DaemonBackend {
        &self.backend
    }

    /// The controller's scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The backend, to load a replayed measurement.
    pub fn backend_mut(&mut self) -> &mut DaemonBackend {
        &mut self.backend
    }

    /// The record of the newest cycle (as handed to the IO thread).
    pub fn record(&self) -> &Published {
        &self.record
    }

    /// The joint values the controller plans from.
    pub fn q_cmd(&self) -> &JointVector {
        self.cycle.q_cmd()
    }
}

fn now_ns_since(now: u64, then: u64) -> u64 {
    if then == 0 {
        u64::MAX
    } else {
        now.saturating_sub(then)
    }
}

fn copy_joints(out: &mut [f64; MAX_DOF], q: &JointVector, dof: usize) {
    for i in 0..MAX_DOF {
        out[i] = if i < dof { q[i] } else { 0.0 };
    }
}

fn copy_bins(out: &mut [u64; HISTOGRAM_BINS], bins: &[u64; HISTOGRAM_BINS]) {
    out.copy_from_slice(bins);
}
