//! [`Harness`]: the control thread's cycle without threads or shared memory, for the
//! zero-allocation test and the benchmark of the cycle.
//!
//! The harness plays the IO thread and the clock: each [`Harness::cycle`] stores the
//! intent (the lease holder heard now) and the operator's input (the push protocol of
//! vf-core's tests: 2 N along the path tangent and, every other 500 cycles, 3 N into
//! the nearest wall; as the simulated hand in hands-on mode, as a joystick deflection
//! in teleoperation), takes the previous cycle's record from the ring, and runs
//! [`ControlThread::run_cycle`] with a tick of the current time. Nothing of it
//! allocates after [`Harness::new`].

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use nalgebra::Vector3;
use vf_core::control_loop::{ControlLoop, Kinematic, LoopSettings};
use vf_core::controller::{Controller, ControllerOptions};
use vf_core::path::{BSplinePath, PathTracker};
use vf_core::robot::{KinematicsWorkspace, RobotModel};

use crate::rt::{CellReader, CellWriter, Consumer, Producer, Tick, latest_cell, now_ns, spsc_ring};
use crate::wire::CommandStatusWire;

use super::backend::DaemonBackend;
use super::config::{DaemonConfig, ForceSource, Mode};
use super::control::{ControlPorts, ControlThread, Published, Summary};
use super::run::{DaemonError, load_scenes};
use super::session::{HandSample, InputKind, InputSample, Intent};

/// The lease holder's id in the harness.
pub const HARNESS_CLIENT: u64 = 42;

/// A control thread on the ideal robot, driven in the calling thread.
pub struct Harness {
    thread: ControlThread,
    mode: Mode,
    intent: Intent,
    intent_w: CellWriter<Intent>,
    input_w: CellWriter<InputSample>,
    hand_w: CellWriter<HandSample>,
    records: Consumer<Published>,
    summary: CellReader<Summary>,
    robot: RobotModel,
    path: BSplinePath,
    kin: KinematicsWorkspace,
    tracker: PathTracker,
    last: Option<Published>,
    k: u64,
    recorder: Option<Producer<Published>>,
}

impl Harness {
    /// A harness on `scene` (prepared as `vfd run` does: the simulated registration of
    /// `seed`), in `mode`, at `rate_hz`, the hands-on force from the robot's sensor.
    pub fn new(scene: &Path, mode: Mode, rate_hz: f64, seed: u64) -> Result<Self, DaemonError> {
        let mut config = DaemonConfig::new(scene);
        config.mode = mode;
        config.rate_hz = rate_hz;
        config.seed = seed;
        config.force_source = ForceSource::RobotSensor;
        config.validate()?;
        let mut scene = load_scenes(&config.scene, config.seed)?.control;
        scene.controller.rate_hz = rate_hz;
        let ctl = Controller::new(&scene, ControllerOptions::default())
            .map_err(|e| DaemonError::Controller(e.to_string()))?;
        let home = scene.home_q;
        let cycle = ControlLoop::new(ctl, LoopSettings::default(), &home)
            .map_err(|e| DaemonError::Controller(e.to_string()))?;
        let backend = DaemonBackend::Kinematic(Kinematic::new(&scene.robot, &home, 1.0 / rate_hz));
        let robot = scene.robot.clone();
        let path = scene.path.clone();
        let tracker = PathTracker::new(&path, scene.tracker.clone());
        let intent = Intent {
            enabled: true,
            enable_epoch: 1,
            mode,
            admittance_gain: scene.controller.admittance_gain,
            teleop_gain: scene.controller.teleop_gain,
            k_r: scene.controller.k_r,
            gains_epoch: 0,
            lease_holder: HARNESS_CLIENT,
            lease_start_serial: 0,
            holder_seen_ns: now_ns(),
            commands: CommandStatusWire::ZERO,
        };
        let (intent_w, intent_r) = latest_cell(intent);
        let (input_w, input_r) = latest_cell(InputSample::NONE);
        let (hand_w, hand_r) = latest_cell(HandSample::NONE);
        let (out, records) =
            spsc_ring::<Published>(4).map_err(|e| DaemonError::Controller(e.to_string()))?;
        let (summary_w, summary) = latest_cell(Summary::new(config.period_ns()));
        let ports = ControlPorts {
            intent: intent_r,
            input: input_r,
            hand: hand_r,
            out,
            summary: summary_w,
            io_thread: None,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let kin = KinematicsWorkspace::new(&robot);
        Ok(Self {
            thread: ControlThread::new(cycle, scene, backend, ports, &config, stop),
            mode,
            intent,
            intent_w,
            input_w,
            hand_w,
            records,
            summary,
            robot,
            path,
            kin,
            tracker,
            last: None,
            k: 0,
            recorder: None,
        })
    }

    /// One cycle (see the module docs); returns this cycle's record.
    pub fn cycle(&mut self) -> &Published {
        let k = self.k;
        self.k += 1;
        let now = now_ns();
        self.intent.holder_seen_ns = now;
        self.intent_w.store(self.intent);
        let q = *self.thread.q_cmd();
        let _ = self.robot.forward_kinematics(&mut self.kin, &q);
        let pose = *self.kin.tool_pose();
        let tip = pose.translation.vector.into();
        let tangent = self
            .tracker
            .project(&self.path, &tip)
            .map(|p| p.tangent)
            .unwrap_or_default();
        let nearest = self
            .last
            .as_ref()
            .and_then(|r| {
                r.state
                    .contacts()
                    .iter()
                    .min_by(|a, b| a.slack_m.total_cmp(&b.slack_m))
                    .map(|c| Vector3::from(c.normal_robot))
            })
            .unwrap_or_default();
        let push = if (k / 500) % 2 == 1 {
            -nearest * 3.0
        } else {
            Vector3::zeros()
        };
        let force_robot = tangent * 2.0 + push;
        match self.mode {
            Mode::HandsOn => self.hand_w.store(HandSample {
                serial: k + 1,
                force_robot_n: force_robot.into(),
                received_ns: now,
            }),
            Mode::Teleop => {
                let d = pose.rotation.inverse() * (force_robot / 4.0);
                self.input_w.store(InputSample {
                    serial: k + 1,
                    value: [
                        d.x.clamp(-1.0, 1.0),
                        d.y.clamp(-1.0, 1.0),
                        d.z.clamp(-1.0, 1.0),
                    ],
                    kind: InputKind::Velocity,
                    valid: true,
                    received_ns: now,
                });
            }
        }
        let woke = now_ns();
        let tick = Tick {
            index: k + 1,
            deadline_ns: woke,
            woke_ns: woke,
            lateness_ns: 0,
            missed: 0,
        };
        self.thread.run_cycle(&tick);
        self.last = self.records.pop();
        if let (Some(out), Some(r)) = (&mut self.recorder, &self.last) {
            // As the IO thread does: a copy into the recorder's ring, never waiting.
            let _ = out.push_ref(r);
        }
        self.last.as_ref().unwrap_or(&EMPTY)
    }

    /// Hands a copy of every record to a recorder from now on, as the IO thread does
    /// when recording (the producer of [`crate::record::Recorder::start`]).
    pub fn record_into(&mut self, recorder: Producer<Published>) {
        self.recorder = Some(recorder);
    }

    /// The controller's scene.
    pub fn scene(&self) -> &vf_core::scene::Scene {
        self.thread.scene()
    }

    /// The control thread's summary.
    pub fn summary(&mut self) -> Summary {
        *self.thread.summary()
    }

    /// The summary as the main thread would read it (stored every
    /// [`super::control::SUMMARY_EVERY`] cycles).
    pub fn published_summary(&mut self) -> Summary {
        *self.summary.latest().0
    }
}

static EMPTY: Published = Published::zeroed();
