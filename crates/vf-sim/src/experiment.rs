//! The paper's experiment, in simulation: subjects x trials x modes on one or more
//! scenes, every trial a closed loop of a simulated operator, the controller and the
//! rapier robot, measured in robot context (encoders and kinematics against the
//! registered path) and in tracker context (a noisy optical tracker against the true
//! path).
//!
//! # Ground truth and registration
//!
//! A scene file's `T_robot_ct` is taken as the TRUE placement of the anatomy: the
//! simulator's colliders and the tracker-context path use it. The controller gets a
//! second scene whose `T_robot_ct` comes from a simulated fiducial registration
//! ([`crate::tracker::simulate_registration`]: five fiducials measured with a
//! localisation error chosen so that the expected FRE is the paper's 0.473 mm). A scene
//! without fiducials (TRIDENT) gets five: the bone mesh's extreme vertices along
//! `±x, ±y, +z` of the CT frame, i.e. spread over the skull like the paper's.
//!
//! # One trial
//!
//! Every control period (the scene's `rate_hz`): read the simulator's measurement;
//! the operator observes the tool (robot modes: the encoder pose, as the paper's display
//! showed it; freehand: the true pose) against the registered path and acts; hands-on
//! applies its force to the handle and the controller reads the force sensor,
//! teleoperation feeds the deflection to the controller, freehand moves the tool
//! directly; the setpoint `q_measured + dq` goes to the servos and the simulator
//! advances one period (lockstep on its own thread, so runs are exactly reproducible).
//! Every `sample_period_s` a [`ProfileSample`] is taken, and the true clearance of the
//! true tool pose from the true anatomy is computed with vf-core's pair search. The
//! trial ends when the operator says it reached the path's end
//! ([`TrialEnd::Completed`]), at the time limit, or on a fault (simulation diverged,
//! controller FAULT state), which is recorded with its reason; nothing computed before
//! is lost.
//!
//! Decisions:
//! * The cycle is vf-core's [`ControlLoop`], the loop the daemon runs too: it plans
//!   from the COMMANDED configuration (setpoint `q_cmd + dq`), re-syncs to the encoders
//!   when a servo lags by more than 2 mm or 2 mrad and writes nothing in FAULT (see
//!   [`vf_core::control_loop`]). The trial reads the measurement (phase 1), lets the
//!   operator act on it, then steps (phase 2); a freehand trial only holds the robot.
//! * Execution time runs from the start to the operator's "done"; the robot-context
//!   error of a freehand trial is `None`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Point3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::Pose;
use vf_core::control_loop::{ControlLoop, LoopError, LoopInput, LoopSettings};
use vf_core::controller::{
    Controller, ControllerOptions, OperatingState, OperatorInput, StepReport,
};
use vf_core::geometry::find_pairs;
use vf_core::path::PathTracker;
use vf_core::robot::{JointVector, KinematicsWorkspace, TipJacobian};
use vf_core::scene::{EntryPose, Scene, SceneFile, TransformEntry};

use crate::backend::{SimBackend, SimClock, SimInput};
use crate::operator::{
    FreehandOperator, HandsOnOperator, Operator, OperatorAction, OperatorObservation,
    SubjectParams, TeleopOperator,
};
use crate::physics::{SimSettings, Simulator, ToolMount};
use crate::record::{Mode, ProfileSample, TrialEnd, TrialRecord};
use crate::tracker::{OpticalTracker, SimulatedRegistration, fle_for_fre, simulate_registration};

/// Settings of an experiment run (SI units).
#[derive(Clone, Debug)]
pub struct ExperimentConfig {
    /// Simulated subjects (paper: 10), novice to expert.
    pub subjects: u32,
    /// Trials per subject and mode (paper: 5).
    pub trials: u32,
    /// The modes to run (paper: all three).
    pub modes: Vec<Mode>,
    /// Master seed: every trial's seed derives from it.
    pub seed: u64,
    /// A trial that has not finished after this long stops as timed out (s).
    pub time_limit_s: f64,
    /// Period of the profile samples (s).
    pub sample_period_s: f64,
    /// Optical tracker noise, RMS length of the 3-D error (m; paper: < 0.2 mm).
    pub tracker_noise_rms_m: f64,
    /// Expected fiducial registration error of the simulated registration (m; paper:
    /// 0.473 mm); the fiducial localisation error follows from it.
    pub fre_rms_m: f64,
    /// The simulator's settings (its seed is replaced per trial).
    pub sim: SimSettings,
    /// Worker threads (each trial also uses one simulator thread, in lockstep).
    pub workers: usize,
    /// The controller's rate for every scene (Hz; the paper's is 100), replacing the
    /// scenes' `controller.rate_hz`; `None` keeps each scene's. The physics keeps its
    /// own rate ([`SimSettings::physics_rate_hz`]), which must be a whole multiple of
    /// it: the simulator advances whole physics steps per control period.
    pub control_rate_hz: Option<f64>,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self {
            subjects: 10,
            trials: 5,
            modes: Mode::ALL.to_vec(),
            seed: 2005,
            time_limit_s: 120.0,
            sample_period_s: 0.01,
            tracker_noise_rms_m: crate::tracker::OPTOTRAK_NOISE_RMS_M,
            fre_rms_m: crate::tracker::PAPER_FRE_RMS_M,
            sim: SimSettings::default(),
            workers: std::thread::available_parallelism().map_or(2, |n| n.get()),
            control_rate_hz: None,
        }
    }
}

/// Set-up error of the experiment (names the scene file or the field).
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    /// The scene file could not be read or parsed.
    #[error("scene {path}: {message}")]
    Scene {
        /// The scene file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The scene file, or a file it names, did not load (the source says which file
    /// and field; an unreadable file keeps its `std::io::Error` in the chain).
    #[error("scene {path}: {source}")]
    Load {
        /// The scene file.
        path: PathBuf,
        /// The loader's error.
        #[source]
        source: Box<vf_core::scene::SceneLoadError>,
    },
    /// A configuration value is out of range.
    #[error("experiment setting {field} = {value}: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Its value.
        value: f64,
        /// What it must satisfy.
        reason: &'static str,
    },
}

impl ExperimentConfig {
    /// Checks the fields; the error names the one that failed.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let bad = |field, value: f64, reason| {
            Err(ExperimentError::Config {
                field,
                value,
                reason,
            })
        };
        if self.subjects == 0 {
            return bad("subjects", 0.0, "must be >= 1");
        }
        if self.trials == 0 {
            return bad("trials", 0.0, "must be >= 1");
        }
        if !(self.time_limit_s.is_finite() && self.time_limit_s > 0.0) {
            return bad("time_limit_s", self.time_limit_s, "must be finite and > 0");
        }
        if !(self.sample_period_s.is_finite() && self.sample_period_s > 0.0) {
            return bad(
                "sample_period_s",
                self.sample_period_s,
                "must be finite and > 0",
            );
        }
        if !(self.tracker_noise_rms_m.is_finite() && self.tracker_noise_rms_m >= 0.0) {
            return bad(
                "tracker_noise_rms_m",
                self.tracker_noise_rms_m,
                "must be >= 0",
            );
        }
        if !(self.fre_rms_m.is_finite() && self.fre_rms_m >= 0.0) {
            return bad("fre_rms_m", self.fre_rms_m, "must be >= 0");
        }
        if self.workers == 0 {
            return bad("workers", 0.0, "must be >= 1");
        }
        if let Some(rate) = self.control_rate_hz {
            let physics = self.sim.physics_rate_hz;
            let ratio = physics / rate;
            if !(rate.is_finite() && rate > 0.0 && rate <= physics) {
                return bad(
                    "control_rate_hz",
                    rate,
                    "must be > 0 and at most the physics rate (sim.physics_rate_hz)",
                );
            }
            if (ratio - ratio.round()).abs() > 1e-9 * ratio {
                return bad(
                    "control_rate_hz",
                    rate,
                    "must divide the physics rate (sim.physics_rate_hz) a whole number of times",
                );
            }
        }
        self.sim.validate().map_err(|e| ExperimentError::Scene {
            path: PathBuf::from("<sim settings>"),
            message: e.to_string(),
        })
    }
}

/// One scene of the experiment: the truth and the controller's registered copy.
#[derive(Debug)]
pub struct ExperimentScene {
    /// The scene's name.
    pub name: String,
    /// The scene as its file places it: the ground truth (simulator, tracker context).
    pub truth: Scene,
    /// The same scene with `T_robot_ct` from the simulated registration (controller,
    /// robot context, the operator's display).
    pub control: Scene,
    /// The simulated registration.
    pub registration: SimulatedRegistration,
    /// The fiducials used (CT frame, m).
    pub fiducials_ct: Vec<Point3<f64>>,
}

/// Five fiducials for a scene without them: the extreme vertices of the first mesh
/// along `-x, +x, -y, +y, +z` of the CT frame (robot-frame vertices mapped back).
fn synthetic_fiducials(scene: &Scene) -> Vec<Point3<f64>> {
    let inv = scene.t_robot_ct.inverse();
    let verts: Vec<Point3<f64>> = scene.anatomy[0]
        .vertices()
        .iter()
        .map(|v| inv * v)
        .collect();
    let pick = |key: &dyn Fn(&Point3<f64>) -> f64| {
        verts
            .iter()
            .copied()
            .max_by(|a, b| key(a).total_cmp(&key(b)))
            .unwrap_or_else(Point3::origin)
    };
    vec![
        pick(&|p| -p.x),
        pick(&|p| p.x),
        pick(&|p| -p.y),
        pick(&|p| p.y),
        pick(&|p| p.z),
    ]
}

/// The seed of the simulated registration of the experiment's `index`-th scene (the
/// rule of the `experiment` binary; the Python bindings use it too, so that one scene
/// run from either gets the same registration).
pub fn registration_seed(config: &ExperimentConfig, index: usize) -> u64 {
    config.seed ^ (index as u64 + 1)
}

/// Loads a scene file as ground truth and builds the controller's registered copy
/// (`seed` draws the fiducial localisation errors).
pub fn prepare_scene(
    path: &Path,
    config: &ExperimentConfig,
    seed: u64,
) -> Result<ExperimentScene, ExperimentError> {
    let file = SceneFile::read(path).map_err(|e| ExperimentError::Load {
        path: path.to_owned(),
        source: Box::new(e),
    })?;
    prepare_scene_from_file(file, path, config, seed)
}

/// [`prepare_scene`] from an already parsed (and possibly edited) scene file; `path`
/// is the file's path (relative data paths resolve against its folder).
pub fn prepare_scene_from_file(
    file: SceneFile,
    path: &Path,
    config: &ExperimentConfig,
    seed: u64,
) -> Result<ExperimentScene, ExperimentError> {
    let err = |message: String| ExperimentError::Scene {
        path: path.to_owned(),
        message,
    };
    let load_err = |e: vf_core::scene::SceneLoadError| ExperimentError::Load {
        path: path.to_owned(),
        source: Box::new(e),
    };
    let mut truth = Scene::from_file(file.clone(), path).map_err(load_err)?;
    set_control_rate(&mut truth, config, path)?;
    if truth.anatomy.is_empty() {
        return Err(err("the experiment needs at least one anatomy mesh".into()));
    }
    let fiducials_ct = if truth.fiducials_ct.len() >= 3 {
        truth.fiducials_ct.clone()
    } else {
        synthetic_fiducials(&truth)
    };
    let fle = fle_for_fre(config.fre_rms_m, fiducials_ct.len());
    let registration = simulate_registration(
        &fiducials_ct,
        &truth.t_robot_ct,
        fle,
        &truth.path_points_ct,
        seed,
    )
    .map_err(|e| err(format!("simulated registration: {e}")))?;
    // The controller's copy: the same file with the registered transform (file unit).
    let unit = file.unit.to_metres();
    let t = &registration.t_robot_ct;
    let r = t.rotation.to_rotation_matrix();
    let m = r.matrix();
    let mut control_file = file;
    control_file.registration.fiducials = None;
    control_file.registration.transform = Some(TransformEntry {
        rpy_deg: None,
        rotation: Some([
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ]),
        translation: [
            t.translation.x / unit,
            t.translation.y / unit,
            t.translation.z / unit,
        ],
    });
    let mut control = Scene::from_file(control_file, path).map_err(load_err)?;
    set_control_rate(&mut control, config, path)?;
    Ok(ExperimentScene {
        name: truth.name.clone(),
        truth,
        control,
        registration,
        fiducials_ct,
    })
}

/// Gives `scene` the experiment's controller rate, when it sets one.
fn set_control_rate(
    scene: &mut Scene,
    config: &ExperimentConfig,
    path: &Path,
) -> Result<(), ExperimentError> {
    if let Some(rate) = config.control_rate_hz {
        scene.controller.rate_hz = rate;
        scene
            .controller
            .validate()
            .map_err(|e| ExperimentError::Scene {
                path: path.to_owned(),
                message: format!("with control_rate_hz = {rate}: {e}"),
            })?;
    }
    Ok(())
}

/// What identifies one trial.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrialSpec {
    /// Index into the experiment's scenes.
    pub scene: usize,
    /// Subject (0 = most novice).
    pub subject: u32,
    /// Trial of this subject in this mode.
    pub trial: u32,
    /// Mode.
    pub mode: Mode,
    /// The trial's seed.
    pub seed: u64,
}

/// A well-mixed 64-bit hash (SplitMix64 finaliser) for deriving seeds.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Every trial of the experiment, in a fixed order (scene, subject, trial, mode), with
/// seeds derived from the master seed.
pub fn trial_specs(config: &ExperimentConfig, scenes: usize) -> Vec<TrialSpec> {
    let mut out = Vec::new();
    for scene in 0..scenes {
        for subject in 0..config.subjects {
            for trial in 0..config.trials {
                for &mode in &config.modes {
                    let key = ((scene as u64) << 48)
                        ^ ((subject as u64) << 32)
                        ^ ((trial as u64) << 16)
                        ^ mode as u64;
                    out.push(TrialSpec {
                        scene,
                        subject,
                        trial,
                        mode,
                        seed: mix(config.seed ^ mix(key)),
                    });
                }
            }
        }
    }
    out
}

/// The subject's parameters for a scene (the same person in every mode and trial).
pub fn subject_params(config: &ExperimentConfig, subject: u32) -> SubjectParams {
    SubjectParams::draw(subject, config.subjects, mix(config.seed ^ 0x005B_1EC7))
}

/// Runs one trial. Never panics on a simulation or controller failure: the record
/// then ends with [`TrialEnd::Faulted`] and keeps what was measured until then.
pub fn run_trial(
    scene: &ExperimentScene,
    params: &SubjectParams,
    spec: &TrialSpec,
    config: &ExperimentConfig,
) -> TrialRecord {
    run_trial_observed(scene, params, spec, config, &mut |_| {})
}

/// [`run_trial`], calling `observer` with every controller step report (robot modes),
/// e.g. to collect what limited the motion and the step timing.
pub fn run_trial_observed(
    scene: &ExperimentScene,
    params: &SubjectParams,
    spec: &TrialSpec,
    config: &ExperimentConfig,
    observer: &mut dyn FnMut(&StepReport),
) -> TrialRecord {
    let mut rec = TrialRecord {
        scene: scene.name.clone(),
        subject: spec.subject,
        trial: spec.trial,
        mode: spec.mode,
        seed: spec.seed,
        avg_error_robot_mm: None,
        avg_error_tracker_mm: f64::NAN,
        max_error_tracker_mm: f64::NAN,
        execution_time_s: 0.0,
        contacts: 0,
        max_penetration_mm: 0.0,
        min_clearance_mm: f64::INFINITY,
        resyncs: 0,
        end: TrialEnd::TimedOut {
            limit_s: config.time_limit_s,
        },
        profile: Vec::new(),
    };
    if let Err(reason) = trial_loop(scene, params, spec, config, &mut rec, observer) {
        rec.end = TrialEnd::Faulted { reason };
    }
    let n = rec.profile.len().max(1) as f64;
    rec.avg_error_tracker_mm = rec.profile.iter().map(|s| s.error_tracker_mm).sum::<f64>() / n;
    rec.max_error_tracker_mm = rec
        .profile
        .iter()
        .map(|s| s.error_tracker_mm)
        .fold(0.0, f64::max);
    if spec.mode.uses_robot() {
        rec.avg_error_robot_mm =
            Some(rec.profile.iter().map(|s| s.error_robot_mm).sum::<f64>() / n);
    }
    rec
}

const MM: f64 = 1e3;

/// The backend's own words for a loop error.
fn fault_text(e: LoopError) -> String {
    match e {
        LoopError::Read(f) | LoopError::Write(f) => f.to_string(),
        other => other.to_string(),
    }
}

fn trial_loop(
    scene: &ExperimentScene,
    params: &SubjectParams,
    spec: &TrialSpec,
    config: &ExperimentConfig,
    rec: &mut TrialRecord,
    observer: &mut dyn FnMut(&StepReport),
) -> Result<(), String> {
    let truth = &scene.truth;
    let control = &scene.control;
    let dt = 1.0 / control.controller.rate_hz;
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let mut sim_settings = config.sim.clone();
    sim_settings.seed = rng.random();
    let mount = if spec.mode.uses_robot() {
        ToolMount::Robot
    } else {
        ToolMount::Freehand
    };
    let mut sim = Simulator::new(truth, &sim_settings, mount).map_err(|e| e.to_string())?;
    let home = control.home_q;
    sim.reset(&home)
        .map_err(|e| format!("simulator reset: {e}"))?;
    let mut backend = SimBackend::spawn(
        sim,
        SimClock::Lockstep {
            control_period_s: dt,
        },
    )
    .map_err(|e| e.to_string())?;
    let op_seed: u64 = rng.random();
    let mut operator: Box<dyn Operator> = match spec.mode {
        Mode::HandsOn => {
            Box::new(HandsOnOperator::new(params, dt, op_seed).map_err(|e| e.to_string())?)
        }
        Mode::Teleop => {
            Box::new(TeleopOperator::new(params, dt, op_seed).map_err(|e| e.to_string())?)
        }
        Mode::Freehand => {
            let shape = EntryPose::from_tool(&control.tool).ok_or("the tool has no capsule")?;
            Box::new(FreehandOperator::new(params, dt, op_seed, &shape).map_err(|e| e.to_string())?)
        }
    };
    let entry = control
        .entry_robot
        .or_else(|| {
            control
                .path_points_ct
                .first()
                .map(|p| control.t_robot_ct * p)
        })
        .ok_or("the scene has no entry point")?;
    let controller = Controller::new(control, ControllerOptions::default())
        .map_err(|e| format!("controller: {e}"))?;
    let mut cycle = ControlLoop::new(controller, LoopSettings::default(), &home)
        .map_err(|e| format!("control loop: {e}"))?;
    let mut tracker =
        OpticalTracker::new(config.tracker_noise_rms_m, rng.random()).map_err(|e| e.to_string())?;
    let mut kin = KinematicsWorkspace::new(&control.robot);
    let mut jac = TipJacobian::zeros();
    let mut track_robot = PathTracker::new(&control.path, control.tracker.clone());
    let mut track_true = PathTracker::new(&truth.path, truth.tracker.clone());
    let mut track_progress = PathTracker::new(&truth.path, truth.tracker.clone());
    let mut pairs_truth = truth.pair_workspace().map_err(|e| e.to_string())?;
    let dof = control.robot.dof();
    let sample_every = ((config.sample_period_s / dt).round() as usize).max(1);
    let max_cycles = (config.time_limit_s / dt).ceil() as usize;
    let mut last_dq = JointVector::zeros();
    let mut outcome = Ok(());
    for k in 0..max_cycles {
        let t = k as f64 * dt;
        let meas = match cycle.read(&mut backend) {
            Ok(m) => m,
            Err(e) => {
                outcome = Err(format!("simulator at {t:.3} s: {}", fault_text(e)));
                break;
            }
        };
        let sim_truth = backend.truth();
        let q = meas.q;
        control
            .robot
            .forward_kinematics(&mut kin, &q)
            .map_err(|e| format!("kinematics at {t:.3} s: {e}"))?;
        let encoder_pose: Pose = *kin.tool_pose();
        let seen = if spec.mode.uses_robot() {
            encoder_pose
        } else {
            sim_truth.t_robot_tool
        };
        if k % sample_every == 0 {
            let true_tip = Point3::from(sim_truth.t_robot_tool.translation.vector);
            let tracked = tracker.measure(&true_tip);
            let e_tracker = track_true
                .project(&truth.path, &tracked)
                .map_err(|e| format!("tracker projection at {t:.3} s: {e:?}"))?;
            let progress = track_progress
                .project(&truth.path, &true_tip)
                .map_err(|e| format!("progress at {t:.3} s: {e:?}"))?;
            let e_robot = if spec.mode.uses_robot() {
                let tip = Point3::from(encoder_pose.translation.vector);
                track_robot
                    .project(&control.path, &tip)
                    .map_err(|e| format!("robot projection at {t:.3} s: {e:?}"))?
                    .distance_m
                    * MM
            } else {
                f64::NAN
            };
            let mut joint_speed = [0.0; vf_core::robot::MAX_DOF];
            for i in 0..dof {
                joint_speed[i] = last_dq[i].abs() / dt;
            }
            control.robot.tip_jacobian(&kin, &mut jac);
            let v: Vector3<f64> = jac.fixed_rows::<3>(0) * last_dq;
            if let Ok(n) = find_pairs(
                &truth.anatomy,
                &truth.tool,
                &truth.pairs,
                &sim_truth.t_robot_tool,
                &mut pairs_truth,
            ) {
                for p in &pairs_truth.pairs()[..n.min(pairs_truth.pairs().len())] {
                    rec.min_clearance_mm = rec.min_clearance_mm.min(p.clearance_m * MM);
                }
            }
            rec.profile.push(ProfileSample {
                time_s: t,
                progress_mm: progress.arc_length_m * MM,
                error_robot_mm: e_robot,
                error_tracker_mm: e_tracker.distance_m * MM,
                joint_speed,
                tip_speed_mm_s: v.norm() / dt * MM,
            });
        }
        rec.contacts = sim_truth.contacts.events;
        rec.max_penetration_mm = sim_truth.contacts.max_penetration_m * MM;
        rec.execution_time_s = t;
        if operator.finished() {
            rec.end = TrialEnd::Completed;
            break;
        }
        let obs = OperatorObservation {
            time_s: t,
            t_robot_tool: seen,
            path: &control.path,
            entry_robot: entry,
        };
        let action = operator.act(&obs);
        let (input, sim_input) = match action {
            OperatorAction::HandForce { force_robot_n } => (
                LoopInput::ForceSensor,
                SimInput {
                    hand_force_robot_n: force_robot_n,
                    freehand_pose: None,
                },
            ),
            OperatorAction::Deflection { deflection_tool } => (
                LoopInput::Operator(OperatorInput::Teleop { deflection_tool }),
                SimInput {
                    hand_force_robot_n: Vector3::zeros(),
                    freehand_pose: None,
                },
            ),
            OperatorAction::ToolPose { t_robot_tool } => (
                LoopInput::Operator(OperatorInput::Hold),
                SimInput {
                    hand_force_robot_n: Vector3::zeros(),
                    freehand_pose: Some(t_robot_tool),
                },
            ),
        };
        // The hand acts during the next period, whatever the controller does.
        backend.set_input(sim_input);
        let written = if spec.mode.uses_robot() {
            match cycle.step(control, &mut backend, input) {
                Ok((_, report)) => {
                    observer(report);
                    if report.state == OperatingState::Fault {
                        outcome = Err(format!(
                            "controller FAULT at {t:.3} s (limiter {:?})",
                            report.limiter
                        ));
                        break;
                    }
                    last_dq = report.dq;
                    Ok(())
                }
                Err(e) => Err(e),
            }
        } else {
            cycle.hold(&mut backend)
        };
        rec.resyncs = u32::try_from(cycle.resyncs()).unwrap_or(u32::MAX);
        if let Err(e) = written {
            outcome = Err(format!("setpoint at {t:.3} s: {}", fault_text(e)));
            break;
        }
    }
    let _ = backend.shutdown();
    outcome
}

/// Runs every trial of `specs` on `config.workers` threads; `progress` is called after
/// each trial with the number done. The records come back in the order of `specs`.
pub fn run_trials(
    scenes: &[ExperimentScene],
    specs: &[TrialSpec],
    config: &ExperimentConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Vec<TrialRecord> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<TrialRecord>>> = Mutex::new(vec![None; specs.len()]);
    std::thread::scope(|s| {
        for _ in 0..config.workers.min(specs.len()).max(1) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(spec) = specs.get(i) else {
                        break;
                    };
                    let params = subject_params(config, spec.subject);
                    let rec = run_trial(&scenes[spec.scene], &params, spec, config);
                    if let Ok(mut r) = results.lock() {
                        r[i] = Some(rec);
                    }
                    progress(done.fetch_add(1, Ordering::Relaxed) + 1);
                }
            });
        }
    });
    results
        .into_inner()
        .unwrap_or_default()
        .into_iter()
        .flatten()
        .collect()
}
