//! `vfd operator`: vf-sim's simulated operator as a separate process, attached to a
//! daemon over shared memory.
//!
//! It sees what the surgeon's display shows: the tool tip's pose from the daemon's
//! `state` (encoders, robot context) against the registered path, which it prepares
//! from the same scene file and seed as the daemon. It acts as a person would: in
//! hands-on mode its hand pushes on the simulated handle (`sim/hand_force`, robot
//! frame), and the daemon reads the robot's force sensor; in teleoperation it
//! publishes the joystick deflection (`servo_cv`). It takes the lease (`enable`)
//! first and gives it back (`disable`) when it believes the tip reached the path's end.
//!
//! # Decisions
//!
//! * **One action per state.** The operator acts once per new state it receives, with
//!   the daemon's period as its time step; a state it misses (the machine was busy)
//!   makes its own time run slower than the daemon's, never faster.
//! * **A daemon that restarts** is followed by the client library (it re-attaches);
//!   the operator then enables again (a new daemon has no lease).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use nalgebra::{Point3, Quaternion, Translation3, UnitQuaternion};
use vf_core::Pose;
use vf_sim::experiment::{ExperimentConfig, subject_params};
use vf_sim::operator::{
    HandsOnOperator, Operator, OperatorAction, OperatorObservation, TeleopOperator,
};

use crate::daemon::{Mode, load_scenes, mode_code, scene_prefix};
use crate::ipc::{Client, ClientOptions, IpcError};
use crate::wire::{FixtureState, OperatingStateCode};

/// Settings of `vfd operator`.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorConfig {
    /// The scene file (the same as the daemon's).
    pub scene: PathBuf,
    /// The seed of the daemon's simulated registration (the same as the daemon's).
    pub seed: u64,
    /// The daemon's control rate, Hz.
    pub rate_hz: f64,
    /// The mode.
    pub mode: Mode,
    /// The simulated subject, 0 (novice) ..= 9 (expert) of ten.
    pub subject: u32,
    /// The service prefix; `None`: the scene robot's default.
    pub prefix: Option<String>,
    /// Give up after this long (s).
    pub time_limit_s: f64,
}

/// How an operator run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatorOutcome {
    /// The operator believed it reached the path's end.
    pub finished: bool,
    /// States received.
    pub states: u64,
    /// Time from the first state to the end (s).
    pub elapsed_s: f64,
    /// Re-attachments to a restarted daemon.
    pub reconnects: u64,
    /// The daemon's path progress in the last state.
    pub progress: f64,
}

/// Why the operator stopped early.
#[derive(Debug, thiserror::Error)]
pub enum OperatorError {
    /// The scene could not be prepared.
    #[error("{0}")]
    Scene(String),
    /// The simulated operator could not be set up.
    #[error("operator: {0}")]
    Setup(String),
    /// The daemon could not be reached or refused the operator.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The time limit passed.
    #[error("the operator did not finish within {0} s")]
    TimedOut(f64),
}

fn pose_of(state: &FixtureState) -> Pose {
    let p = state.tip_position_robot_m;
    let q = state.tip_orientation_robot_xyzw;
    Pose::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

/// Runs the simulated operator against the daemon on the prefix until it finishes.
pub fn run_operator(config: &OperatorConfig) -> Result<OperatorOutcome, OperatorError> {
    let scenes =
        load_scenes(&config.scene, config.seed).map_err(|e| OperatorError::Scene(e.to_string()))?;
    let control = &scenes.control;
    let prefix = match &config.prefix {
        Some(p) => p.clone(),
        None => scene_prefix(control)?,
    };
    let dt = 1.0 / config.rate_hz;
    let params = subject_params(&ExperimentConfig::default(), config.subject);
    let op_seed = config.seed ^ u64::from(config.subject).rotate_left(17);
    let mut operator: Box<dyn Operator> = match config.mode {
        Mode::HandsOn => Box::new(
            HandsOnOperator::new(&params, dt, op_seed)
                .map_err(|e| OperatorError::Setup(e.to_string()))?,
        ),
        Mode::Teleop => Box::new(
            TeleopOperator::new(&params, dt, op_seed)
                .map_err(|e| OperatorError::Setup(e.to_string()))?,
        ),
    };
    let entry: Point3<f64> = control
        .entry_robot
        .or_else(|| {
            control
                .path_points_ct
                .first()
                .map(|p| control.t_robot_ct * p)
        })
        .ok_or_else(|| OperatorError::Scene("the scene has no entry point".into()))?;
    let mut client = Client::attach(
        &prefix,
        ClientOptions {
            attach_timeout: Duration::from_secs(10),
            ..ClientOptions::default()
        },
    )?;
    let start = Instant::now();
    let mut states = 0u64;
    let mut boot = 0u64;
    let mut last_enable: Option<Instant> = None;
    let mut progress;
    loop {
        if start.elapsed().as_secs_f64() > config.time_limit_s {
            let _ = client.disable();
            return Err(OperatorError::TimedOut(config.time_limit_s));
        }
        let state = match client.wait_state(Duration::from_millis(200)) {
            Ok(s) => *s,
            Err(IpcError::Timeout { .. } | IpcError::Disconnected { .. }) => continue,
            Err(e) => return Err(e.into()),
        };
        // A new daemon (or the first state): take the lease in our mode.
        let enabled = state.operating_state == OperatingStateCode::Enabled.code()
            && state.commands.lease_holder == client.client_id();
        let settle = last_enable.is_none_or(|t| t.elapsed() > Duration::from_millis(500));
        if state.boot_id != boot || (!enabled && settle) {
            boot = state.boot_id;
            client.set_mode(mode_code(config.mode))?;
            client.enable()?;
            last_enable = Some(Instant::now());
        }
        states += 1;
        progress = state.path.progress;
        let obs = OperatorObservation {
            time_s: states as f64 * dt,
            t_robot_tool: pose_of(&state),
            path: &control.path,
            entry_robot: entry,
        };
        match operator.act(&obs) {
            OperatorAction::HandForce { force_robot_n } => {
                client.send_hand_force([force_robot_n.x, force_robot_n.y, force_robot_n.z])?
            }
            OperatorAction::Deflection { deflection_tool } => {
                client.send_velocity([deflection_tool.x, deflection_tool.y, deflection_tool.z])?
            }
            OperatorAction::ToolPose { .. } => {}
        }
        if operator.finished() {
            break;
        }
    }
    let _ = client.disable();
    Ok(OperatorOutcome {
        finished: true,
        states,
        elapsed_s: start.elapsed().as_secs_f64(),
        reconnects: client.stats().reconnects,
        progress,
    })
}
