//! Starting and stopping a daemon: the scene, the robot, the ports, the threads.

use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;

use vf_core::control_loop::{ControlLoop, Kinematic, LoopSettings};
use vf_core::controller::{Controller, ControllerOptions};
use vf_core::scene::Scene;
use vf_sim::backend::{SimBackend, SimClock};
use vf_sim::experiment::{ExperimentConfig, ExperimentScene, prepare_scene};
use vf_sim::physics::{SimSettings, Simulator, ToolMount};

use crate::ipc::{DaemonOptions, DaemonPorts, IpcError, default_prefix};
use crate::rt::sched::DEFAULT_STACK_PREFAULT_BYTES;
use crate::rt::{
    CellReader, PeriodicTimer, RtOutcome, apply_to_current_thread, exclude_cpu_from_current_thread,
    latest_cell, prefault_stack, spsc_ring,
};

use crate::record::{
    RUN_METADATA, RecordSummary, Recorder, SCENE_METADATA, SceneFiles, run_metadata, scene_metadata,
};
use crate::view::{LiveSummary, LiveView, SceneView, ViewError};

use super::backend::DaemonBackend;
use super::config::{BackendKind, ConfigError, DaemonConfig};
use super::control::{ControlPorts, ControlThread, Published, Summary};
use super::io::{IoPorts, IoSummary, run_io};
use super::session::{HandSample, InputSample, Session, SessionLimits};

/// Records the ring between the control and the IO thread holds (about 0.25 s at
/// 1 kHz; each is 10 KB).
pub const RING_RECORDS: usize = 256;

/// Why a daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// A configuration value is out of range.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The scene could not be loaded or prepared.
    #[error("{0}")]
    Scene(String),
    /// The controller could not be set up for the scene.
    #[error("controller: {0}")]
    Controller(String),
    /// The simulator could not be set up.
    #[error("simulator: {0}")]
    Simulator(String),
    /// The shared-memory services could not be opened (another daemon on the
    /// prefix, an invalid prefix).
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A thread could not be started.
    #[error("starting the {0} thread failed")]
    Thread(&'static str),
    /// The Foxglove view could not be set up (the live server's address, ...).
    #[error(transparent)]
    View(#[from] ViewError),
}

/// The scene of a daemon run: the ground truth (the simulator's anatomy) and the
/// registered copy the controller uses (a simulated fiducial registration with the
/// paper's FRE, seeded). Also what `vfd operator` loads to see the registered path.
pub fn load_scenes(path: &Path, seed: u64) -> Result<ExperimentScene, DaemonError> {
    let cfg = ExperimentConfig::default();
    prepare_scene(path, &cfg, seed).map_err(|e| DaemonError::Scene(e.to_string()))
}

/// The default service prefix of a scene's robot: `vf/<URDF file stem>/`.
pub fn scene_prefix(scene: &Scene) -> Result<String, IpcError> {
    let stem = Path::new(scene.robot.source_name())
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("robot");
    let name: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "_-.".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    default_prefix(&name)
}

/// What a run did, after it stopped.
#[derive(Debug)]
pub struct RunOutcome {
    /// The control thread's summary.
    pub summary: Summary,
    /// The IO thread's.
    pub io: IoSummary,
    /// Measurement mode: every cycle's compute time, ns (empty otherwise).
    pub compute_ns: Vec<u32>,
    /// What the recorder wrote, when recording.
    pub record: Option<RecordSummary>,
    /// What the live Foxglove view did, when serving one.
    pub live: Option<LiveSummary>,
}

/// A running daemon: its threads and the summary cell.
pub struct Daemon {
    stop: Arc<AtomicBool>,
    control: Option<JoinHandle<(Summary, Vec<u32>)>>,
    io: Option<JoinHandle<IoSummary>>,
    summary: CellReader<Summary>,
    prefix: String,
    rt_warnings: Vec<String>,
    info: SceneInfo,
    recorder: Option<Recorder>,
    live: Option<LiveView>,
}

/// What a run's scene is, for reports.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneInfo {
    /// The scene's name.
    pub name: String,
    /// The registered path's length, m.
    pub path_length_m: f64,
    /// Each mesh's name and triangle count.
    pub meshes: Vec<(String, usize)>,
    /// The simulated registration's FRE, m RMS.
    pub fre_rms_m: f64,
    /// Its TRE along the path, m RMS.
    pub tre_path_rms_m: f64,
    /// The control rate, Hz.
    pub rate_hz: f64,
}

impl Daemon {
    /// Loads the scene, builds the controller and the robot, opens the services
    /// (refusing when another daemon serves the prefix), and starts the IO and the
    /// control thread.
    pub fn start(config: &DaemonConfig) -> Result<Self, DaemonError> {
        config.validate()?;
        let scenes = load_scenes(&config.scene, config.seed)?;
        let ExperimentScene {
            name,
            truth,
            mut control,
            registration,
            ..
        } = scenes;
        control.controller.rate_hz = config.rate_hz;
        let info = SceneInfo {
            name,
            path_length_m: control.path.length_m(),
            meshes: control
                .anatomy
                .iter()
                .map(|m| (m.name().to_owned(), m.triangle_count()))
                .collect(),
            fre_rms_m: registration.fre_rms_m,
            tre_path_rms_m: registration.tre_path_rms_m,
            rate_hz: config.rate_hz,
        };
        let prefix = match &config.prefix {
            Some(p) => p.clone(),
            None => scene_prefix(&control)?,
        };
        let controller = Controller::new(
            &control,
            ControllerOptions {
                backend: config.qp_backend,
                fallback: true,
            },
        )
        .map_err(|e| DaemonError::Controller(e.to_string()))?;
        let home = control.home_q;
        let cycle = ControlLoop::new(controller, LoopSettings::default(), &home)
            .map_err(|e| DaemonError::Controller(e.to_string()))?;
        // Open the ports before the robot starts: a second daemon stops here.
        let ports = DaemonPorts::open(&prefix, &DaemonOptions::default())?;
        // The control thread's CPU stays its own: this thread, and the simulator, the
        // IO thread and any process started from here (they inherit the mask), keep
        // off it.
        let mut early_warnings = Vec::new();
        if let Some(cpu) = config.rt.cpu {
            match exclude_cpu_from_current_thread(cpu) {
                Ok(RtOutcome::Refused { errno }) => early_warnings.push(format!(
                    "could not keep the other threads off CPU {cpu} (error {errno}); the control thread shares it"
                )),
                Ok(_) => {}
                Err(e) => early_warnings.push(format!("CPU {cpu}: {e}")),
            }
        }
        let backend = match config.backend {
            BackendKind::Sim => {
                let settings = SimSettings {
                    seed: config.seed,
                    ..SimSettings::default()
                };
                let mut sim = Simulator::new(&truth, &settings, ToolMount::Robot)
                    .map_err(|e| DaemonError::Simulator(e.to_string()))?;
                sim.reset(&home)
                    .map_err(|e| DaemonError::Simulator(e.to_string()))?;
                DaemonBackend::Sim(
                    SimBackend::spawn(sim, SimClock::RealTime)
                        .map_err(|e| DaemonError::Simulator(e.to_string()))?,
                )
            }
            BackendKind::Kinematic => DaemonBackend::Kinematic(Kinematic::new(
                &control.robot,
                &home,
                1.0 / config.rate_hz,
            )),
        };
        let c = &control.controller;
        let session = Session::new(
            SessionLimits::from_config(config),
            config.mode,
            c.admittance_gain,
            c.teleop_gain,
            c.k_r,
        );
        let (intent_w, intent_r) = latest_cell(*session.intent());
        let (input_w, input_r) = latest_cell(InputSample::NONE);
        let (hand_w, hand_r) = latest_cell(HandSample::NONE);
        let (out_p, out_c) = spsc_ring::<Published>(RING_RECORDS)
            .map_err(|e| DaemonError::Controller(e.to_string()))?;
        let stop = Arc::new(AtomicBool::new(false));
        let control_done = Arc::new(AtomicBool::new(false));
        // The Foxglove view (src/view) of the controller's scene, for the file and
        // the live server.
        let view = if config.record.is_some() || config.foxglove.is_some() {
            Some(Arc::new(SceneView::new(&control)?))
        } else {
            None
        };
        let (recorder, recorder_in) = match &config.record {
            Some(path) => {
                let files = SceneFiles::collect(&config.scene)
                    .map_err(|e| DaemonError::Scene(e.to_string()))?;
                let metadata = [
                    (RUN_METADATA, run_metadata(config, &prefix)),
                    (SCENE_METADATA, scene_metadata(&control)),
                ];
                let (r, p) = Recorder::start(path, &files, &metadata, view.clone())
                    .map_err(|e| DaemonError::Scene(e.to_string()))?;
                (Some(r), Some(p))
            }
            None => (None, None),
        };
        let (live, live_in) = match (config.foxglove, view) {
            (Some(addr), Some(view)) => {
                let (l, p) = LiveView::start(addr, view)?;
                (Some(l), Some(p))
            }
            _ => (None, None),
        };

        let io = {
            let stop = Arc::clone(&stop);
            let done = Arc::clone(&control_done);
            let io_ports = IoPorts {
                intent: intent_w,
                input: input_w,
                hand: hand_w,
                records: out_c,
                recorder: recorder_in,
                live: live_in,
            };
            std::thread::Builder::new()
                .name("vfd-io".into())
                .spawn(move || run_io(ports, session, io_ports, stop, done))
                .map_err(|_| DaemonError::Thread("IO"))?
        };
        let (summary_w, summary_r) = latest_cell(Summary::new(config.period_ns()));
        let ports = ControlPorts {
            intent: intent_r,
            input: input_r,
            hand: hand_r,
            out: out_p,
            summary: summary_w,
            io_thread: Some(io.thread().clone()),
        };
        let thread = ControlThread::new(cycle, control, backend, ports, config, Arc::clone(&stop));
        let (warn_tx, warn_rx) = mpsc::channel::<Vec<String>>();
        let mut rt = config.rt;
        let busy = config.busy_wait;
        if busy && rt.priority.is_some() && rt_throttled() {
            // A spinning SCHED_FIFO thread would be stopped by the kernel's RT
            // throttling for the rest of every throttling period (50 ms a second by
            // default): busy waiting then runs at the normal priority.
            rt.priority = None;
            early_warnings.push(
                "--busy-wait: SCHED_FIFO not asked for, since the kernel's RT throttling (kernel.sched_rt_runtime_us) would stop a spinning FIFO thread for part of every second; set it to -1 to have both".to_owned(),
            );
        }
        let period_ns = config.period_ns();
        let duration_cycles = config
            .duration_s
            .map(|d| (d * config.rate_hz).ceil() as u64);
        let control = {
            let done = Arc::clone(&control_done);
            std::thread::Builder::new()
                .name("vfd-control".into())
                .spawn(move || {
                    control_main(thread, rt, period_ns, duration_cycles, busy, warn_tx, &done)
                })
                .map_err(|_| DaemonError::Thread("control"))?
        };
        let mut rt_warnings = early_warnings;
        rt_warnings.extend(warn_rx.recv().unwrap_or_default());
        Ok(Self {
            stop,
            control: Some(control),
            io: Some(io),
            summary: summary_r,
            prefix,
            rt_warnings,
            info,
            recorder,
            live,
        })
    }

    /// The service prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    /// One line per real-time setting that could not be applied.
    pub fn rt_warnings(&self) -> &[String] {
        &self.rt_warnings
    }

    /// The address the live Foxglove view serves on, when it runs.
    pub fn foxglove_addr(&self) -> Option<SocketAddr> {
        self.live.as_ref().map(LiveView::local_addr)
    }

    /// The scene of the run.
    pub fn info(&self) -> &SceneInfo {
        &self.info
    }

    /// The control thread's newest summary.
    pub fn summary(&mut self) -> Summary {
        *self.summary.latest().0
    }

    /// Whether the control thread has stopped by itself (its `--duration` ran out).
    pub fn finished(&self) -> bool {
        self.control.as_ref().is_none_or(|h| h.is_finished())
    }

    /// The flag that stops the daemon (for signal handlers).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// Stops: the robot holds, the last records are published, the threads end.
    pub fn stop(mut self) -> RunOutcome {
        self.stop.store(true, Ordering::Release);
        let (summary, compute_ns) = self
            .control
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_else(|| (*self.summary.latest().0, Vec::new()));
        let io = self
            .io
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        let record = self.recorder.take().map(Recorder::finish);
        let live = self.live.take().map(LiveView::finish);
        RunOutcome {
            summary,
            io,
            compute_ns,
            record,
            live,
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(h) = self.control.take() {
            let _ = h.join();
        }
        if let Some(h) = self.io.take() {
            let _ = h.join();
        }
    }
}

/// Whether the kernel limits real-time threads' share of a CPU
/// (`kernel.sched_rt_runtime_us` not -1).
fn rt_throttled() -> bool {
    std::fs::read_to_string("/proc/sys/kernel/sched_rt_runtime_us")
        .map_or(true, |s| s.trim() != "-1")
}

/// The control thread: real-time set-up, then one cycle per period until stopped.
fn control_main(
    mut thread: ControlThread,
    rt: crate::rt::RtSettings,
    period_ns: u64,
    duration_cycles: Option<u64>,
    busy_wait: bool,
    warnings: mpsc::Sender<Vec<String>>,
    done: &AtomicBool,
) -> (Summary, Vec<u32>) {
    let lines = match apply_to_current_thread(&rt) {
        Ok(report) => report.warnings().collect(),
        Err(e) => vec![format!("real-time settings: {e}")],
    };
    let _ = warnings.send(lines);
    let _ = prefault_stack(DEFAULT_STACK_PREFAULT_BYTES);
    let Ok(mut timer) = PeriodicTimer::new(period_ns) else {
        done.store(true, Ordering::Release);
        return thread.finish();
    };
    let mut cycles = 0u64;
    while !thread.stopping() && duration_cycles.is_none_or(|n| cycles < n) {
        let tick = if busy_wait {
            timer.wait_busy()
        } else {
            timer.wait()
        };
        thread.run_cycle(&tick);
        cycles += 1;
    }
    let out = thread.finish();
    done.store(true, Ordering::Release);
    out
}
