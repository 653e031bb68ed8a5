//! The daemon's configuration: what `vfd run` takes on its command line, checked
//! before anything starts.

use std::net::SocketAddr;
use std::path::PathBuf;

use vf_core::controller::QpBackend;

use crate::rt::RtSettings;

/// The operator's mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Hands-on cooperative control: the force on the handle.
    HandsOn,
    /// Teleoperation: a joystick deflection (`servo_cv`).
    Teleop,
}

/// Where the hands-on force comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ForceSource {
    /// The robot's own handle sensor (the simulator's, as on the paper's robot): the
    /// daemon reads it from the measurement; the lease holder must still show that
    /// it is alive (any message: a hand force, a ping).
    RobotSensor,
    /// An external sensor: the lease holder publishes `servo_cf` records.
    ServoCf,
}

/// Which robot the loop drives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackendKind {
    /// vf-sim's rapier robot on its own thread, in real time.
    Sim,
    /// The ideal robot (`q += dq`, no dynamics): for tests of the daemon itself.
    Kinematic,
}

impl Mode {
    /// The word `vfd` takes and writes for it (`--mode`, the recording's metadata).
    pub const fn word(self) -> &'static str {
        match self {
            Self::HandsOn => "hands-on",
            Self::Teleop => "teleop",
        }
    }

    /// The mode a [`Mode::word`] names.
    pub fn from_word(word: &str) -> Option<Self> {
        [Self::HandsOn, Self::Teleop]
            .into_iter()
            .find(|m| m.word() == word)
    }
}

impl ForceSource {
    /// The word `vfd` takes and writes for it (`--force-source`, the metadata).
    pub const fn word(self) -> &'static str {
        match self {
            Self::RobotSensor => "sensor",
            Self::ServoCf => "servo_cf",
        }
    }

    /// The source a [`ForceSource::word`] names.
    pub fn from_word(word: &str) -> Option<Self> {
        [Self::RobotSensor, Self::ServoCf]
            .into_iter()
            .find(|f| f.word() == word)
    }
}

impl BackendKind {
    /// The word `vfd` takes and writes for it (`--robot`, the metadata).
    pub const fn word(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Kinematic => "kinematic",
        }
    }

    /// The robot a [`BackendKind::word`] names.
    pub fn from_word(word: &str) -> Option<Self> {
        [Self::Sim, Self::Kinematic]
            .into_iter()
            .find(|b| b.word() == word)
    }
}

/// The word `vfd` takes and writes for a QP backend (`--backend`, the metadata).
pub const fn qp_backend_word(b: QpBackend) -> &'static str {
    match b {
        QpBackend::Dense => "dense",
        QpBackend::Clarabel => "clarabel",
    }
}

/// The QP backend a [`qp_backend_word`] names.
pub fn qp_backend_from_word(word: &str) -> Option<QpBackend> {
    [QpBackend::Dense, QpBackend::Clarabel]
        .into_iter()
        .find(|b| qp_backend_word(*b) == word)
}

/// Everything `vfd run` needs (SI units).
#[derive(Clone, Debug, PartialEq)]
pub struct DaemonConfig {
    /// The scene file (robot, tool, anatomy, path, settings).
    pub scene: PathBuf,
    /// Control rate, Hz (overrides the scene's `controller.rate_hz`). Default 1000.
    pub rate_hz: f64,
    /// The operator's mode at start-up. Default hands-on.
    pub mode: Mode,
    /// Where the hands-on force comes from. Default the robot's sensor.
    pub force_source: ForceSource,
    /// The QP backend. Default dense.
    pub qp_backend: QpBackend,
    /// The robot. Default the simulator.
    pub backend: BackendKind,
    /// The service prefix; `None`: `vf/<robot name>/`.
    pub prefix: Option<String>,
    /// A lease holder that sends nothing for this long makes the robot hold (s).
    /// Default 0.1.
    pub command_timeout_s: f64,
    /// A lease holder silent for this long loses the lease and the robot is disabled
    /// (s, >= `command_timeout_s`). Default 1.
    pub lease_timeout_s: f64,
    /// A measurement whose `seq` has not increased for this long makes the robot hold
    /// (s). Default 0.02.
    pub measurement_timeout_s: f64,
    /// Largest accepted `servo_cf` and simulated hand force, N. Default 20.
    pub max_force_n: f64,
    /// Largest accepted `servo_cv` deflection per axis (full deflection is 1). Default
    /// 1.
    pub max_deflection: f64,
    /// Real-time scheduling of the control thread. Default: everything asked for
    /// ([`DaemonConfig::realtime_defaults`]); what the system refuses is one warning
    /// line each, and the daemon runs without it.
    pub rt: RtSettings,
    /// Seed of the simulator's noise.
    pub seed: u64,
    /// Stop after this long (s); `None`: until SIGINT/SIGTERM.
    pub duration_s: Option<f64>,
    /// Measurement mode: record every cycle's compute time (wake-up to hand-off, ns)
    /// in a buffer allocated before the loop, for exact percentiles in the summary;
    /// at most this many cycles (0: off).
    pub measure_cycles: usize,
    /// Record every cycle to this MCAP file (`None`: no recording).
    pub record: Option<PathBuf>,
    /// Serve the live Foxglove view (`foxglove.websocket.v1`, [`crate::view`]) on this
    /// address (`None`: no live view; port 0: any free port). `vfd run --foxglove`
    /// alone means [`crate::view::DEFAULT_LIVE_ADDR`].
    pub foxglove: Option<SocketAddr>,
    /// The control thread spins between cycles instead of sleeping (its CPU never
    /// idles): for a CPU of its own, where an idle CPU would lose its caches (on a
    /// virtual machine above all). Default off.
    pub busy_wait: bool,
}

impl DaemonConfig {
    /// The defaults on `scene`.
    pub fn new(scene: impl Into<PathBuf>) -> Self {
        Self {
            scene: scene.into(),
            rate_hz: 1000.0,
            mode: Mode::HandsOn,
            force_source: ForceSource::RobotSensor,
            qp_backend: QpBackend::Dense,
            backend: BackendKind::Sim,
            prefix: None,
            command_timeout_s: 0.1,
            lease_timeout_s: 1.0,
            measurement_timeout_s: 0.02,
            max_force_n: 20.0,
            max_deflection: 1.0,
            rt: Self::realtime_defaults(),
            seed: 2005,
            duration_s: None,
            measure_cycles: 0,
            record: None,
            foxglove: None,
            busy_wait: false,
        }
    }

    /// What the daemon asks for unless told otherwise: `SCHED_FIFO` priority 80, the
    /// control thread pinned to the last CPU (the others keep off it) when there are
    /// two or more, and `mlockall`.
    pub fn realtime_defaults() -> RtSettings {
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        RtSettings {
            priority: Some(80),
            cpu: (cpus >= 2).then(|| cpus - 1),
            lock_memory: true,
        }
    }

    /// Checks every value; the error names the option.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |option: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ConfigError {
                    option,
                    value: value.to_string(),
                    reason: "must be finite and > 0",
                })
            }
        };
        positive("--rate", self.rate_hz)?;
        if !(1.0..=20_000.0).contains(&self.rate_hz) {
            return Err(ConfigError {
                option: "--rate",
                value: self.rate_hz.to_string(),
                reason: "must be within 1 ..= 20000 Hz",
            });
        }
        positive("--command-timeout", self.command_timeout_s)?;
        positive("--lease-timeout", self.lease_timeout_s)?;
        positive("--measurement-timeout", self.measurement_timeout_s)?;
        positive("--max-force", self.max_force_n)?;
        positive("--max-deflection", self.max_deflection)?;
        if self.lease_timeout_s < self.command_timeout_s {
            return Err(ConfigError {
                option: "--lease-timeout",
                value: self.lease_timeout_s.to_string(),
                reason: "must be >= --command-timeout",
            });
        }
        if let Some(d) = self.duration_s {
            positive("--duration", d)?;
        }
        self.rt.validate().map_err(|e| ConfigError {
            option: "--priority/--cpu",
            value: e.to_string(),
            reason: "out of range",
        })
    }

    /// The control period, ns.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// A configuration value out of range.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{option} = {value}: {reason}")]
pub struct ConfigError {
    /// The command-line option.
    pub option: &'static str,
    /// Its value as given.
    pub value: String,
    /// What it must satisfy.
    pub reason: &'static str,
}
