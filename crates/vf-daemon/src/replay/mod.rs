//! `vfd replay`: a recording's cycles run again through the daemon's own control
//! thread, compared with what was recorded bit for bit.
//!
//! ```text
//! FILE.mcap ─► Recording::open: attachments (scene.toml + scene/<key> files),
//!              metadata (vfd: settings; vfd.scene: the registration's bits),
//!              cycle records (CycleInput + FixtureState)
//! SceneFiles::materialize (temp folder) ─► load_scenes(seed) ─► check_scene (bits)
//! ControlThread (the daemon's) on a ReplayBackend
//! per record: load the measurement ─► replay_cycle(tick, intent, input, safety)
//!             ─► StateDiffer: the first differing field, named
//! ```
//!
//! # Decisions
//!
//! * **The same control thread, another backend.** The replay runs
//!   [`ControlThread::replay_cycle`](crate::daemon::ControlThread::replay_cycle): the
//!   same intent, step, fill and hand-off phases as the live cycle, on a
//!   [`ReplayBackend`](crate::daemon::ReplayBackend) that returns the recorded
//!   measurement and accepts (or, where the live robot refused, refuses) the
//!   setpoint. There is no second copy of the loop to drift from the first.
//! * **Decisions are inputs.** Whether a cycle held for a stale command, a lost
//!   lease or a rejected command was decided against the live clock; the recorded
//!   input and safety code are what the replay feeds. The step's own outcomes (the
//!   controller's FAULT, a refused write) are derived again and compared.
//! * **What is compared.** Every field of the fixture state except the live
//!   machine's clock and counters ([`NOT_COMPARED`]): the solver's and the step's
//!   durations, the loop timing, the ages of command and measurement, the ring's
//!   loss counter, the publish-time boot id. Bits, not tolerances: the same code on
//!   the same inputs must give the same floats.
//! * **Streamed, decoded ahead.** The file is read record by record
//!   ([`crate::record::RecordStream`], constant memory: an hour at 1 kHz is tens of
//!   gigabytes of records before compression), on a reader thread that hands them
//!   over in batches of 64, so that the replaying thread runs the controller and the
//!   comparison only and is woken once per batch (its speed is then the controller's:
//!   about 50x real time on TRIDENT here, `BENCHMARKS.md`).
//! * **A lost record ends the replay.** Records carry the loop's own cycle count; a
//!   gap (the recorder's ring overflowed) is [`ReplayError::Gap`], since the cycles
//!   after it start from a controller state the file does not hold.

mod diff;
mod recording;
mod run;

pub use diff::{FieldDifference, NOT_COMPARED, StateDiffer};
pub use recording::Recording;
pub use run::{ReplayOptions, ReplaySink, replay, replay_into};

use std::path::PathBuf;

/// A replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read, or is not a recording of this version (the
    /// reader's own error, naming the file).
    #[error(transparent)]
    Read(#[from] crate::record::ExportError),
    /// The recording's metadata, scene files or a record's codes are not what this
    /// vfd replays.
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The scene could not be rebuilt from the file, or is not the recorded one.
    #[error("{path}: scene: {message}")]
    Scene {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// The sink of the replayed records (the live view) could not be set up.
    #[error("{path}: {message}")]
    Sink {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// Records are missing (the recorder fell behind): the replay cannot go past.
    #[error(
        "{path}: record {index} is cycle {found}, expected cycle {expected}: {} cycle(s) were not recorded, so the controller's state after them is unknown",
        found.saturating_sub(*expected)
    )]
    Gap {
        /// The file.
        path: PathBuf,
        /// The record's index in the file.
        index: usize,
        /// The cycle expected.
        expected: u64,
        /// The cycle found.
        found: u64,
    },
}

/// The first cycle whose replayed state differs.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// The record's index in the file (0-based).
    pub index: usize,
    /// The control cycle (the loop's count, 0-based).
    pub cycle: u64,
    /// The cycle's deadline number (the state's `seq`).
    pub seq: u64,
    /// The cycle's wake-up time (ns, the recorded clock).
    pub time_ns: u64,
    /// The first differing field.
    pub field: FieldDifference,
}

/// What a replay found.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayReport {
    /// Cycles replayed.
    pub cycles: usize,
    /// Cycles in the file.
    pub recorded: usize,
    /// Cycles whose state differed.
    pub differing_cycles: usize,
    /// The first difference, if any.
    pub first: Option<Difference>,
    /// The recorded span, s.
    pub recorded_s: f64,
    /// Rebuilding the scene and the controller, s.
    pub setup_s: f64,
    /// Running the cycles, s.
    pub replay_s: f64,
    /// The file was complete (not cut by a kill).
    pub complete: bool,
}

impl ReplayReport {
    /// Every replayed cycle was bit-identical, and every record was replayed.
    pub fn identical(&self) -> bool {
        self.differing_cycles == 0 && self.cycles == self.recorded
    }

    /// Recorded time per replay time.
    pub fn speed(&self) -> f64 {
        if self.replay_s > 0.0 {
            self.recorded_s / self.replay_s
        } else {
            f64::INFINITY
        }
    }
}
