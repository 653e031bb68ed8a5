//! Recording every cycle to MCAP (issue "vf-daemon, part 2"; this is its first part:
//! the raw cycle records and the scene file, written off the control thread, and
//! `vfd export --csv`).
//!
//! ```text
//! control thread ─► Published { input: CycleInput, state: FixtureState, ... } ─► ring
//! IO thread: publish ─► recorder ring (a copy; full: counted, never waits)
//! recorder thread: MCAP writer (zstd chunks, index) ─► FILE.mcap
//! ```
//!
//! Channels: `/vf/cycle`, schema `vf.RecordedCycle.v1`, message encoding
//! `vf-repr-c-le`: the bytes of [`CycleInput`] followed by those of
//! [`FixtureState`](crate::wire::FixtureState), little-endian, as their `#[repr(C)]`
//! layouts (`docs/ipc.md` for the state; [`CycleInput`] below). Next to it, when the
//! daemon passes a [`SceneView`](crate::view::SceneView), the Foxglove view's channels
//! ([`crate::view`]: `/vf/scene`, `/vf/fixture`, `/tf`, `/vf/scalars`), written by the
//! same recorder thread from the same records, so that the file opens in Foxglove with
//! the anatomy, the tool, the constraints, the frames and plottable scalars.
//! Attachments: the scene file as given (`scene.toml`) and every file it references
//! (`scene/robot.urdf`, `scene/anatomy[i].file`, `scene/path.file`; [`SceneFiles`]),
//! enough to rebuild the scene without the originals. Metadata `vfd`: the run's
//! settings and versions; `vfd.scene`: the controller's registration as built
//! ([`scene_metadata`]).
//!
//! # Decisions
//!
//! * **Raw records for replay.** The cycle channel carries the exact bytes the
//!   control thread produced, so that a replay can compare bit for bit; the Foxglove
//!   channels (scene update, transforms, scalars) are derived views of them
//!   ([`crate::view`]), recomputable from `/vf/cycle` and the scene.
//! * **The IO thread copies, the control thread does not.** The control thread's work
//!   is unchanged with recording on; the IO thread, not real-time, pushes a copy of
//!   each record it publishes into the recorder's ring and never waits on it (a full
//!   ring drops the record and counts it in the recorder's summary).
//! * **Flushed every second.** The file is written through a buffer that is flushed at
//!   least once a second and after every chunk, so that a killed daemon loses at most
//!   the last second (the chunks before are complete and readable).

mod cycle;
mod export;
mod metadata;
mod raw;
mod scene_files;
mod stream;
mod writer;

pub use cycle::{CYCLE_INPUT_VERSION, CycleInput, InputCode};
pub use export::{
    EventKey, ExportCounts, ExportError, code_name, cycle_events, export_csv, read_cycles,
};
pub use metadata::{
    MetadataError, RUN_METADATA, RecordedRun, SCENE_METADATA, check_scene, run_metadata,
    scene_metadata,
};
pub(crate) use raw::bytes_of;
pub use scene_files::{
    ReferencedFile, SCENE_ATTACHMENT, SCENE_FILE_PREFIX, SceneFiles, SceneFilesError,
};
pub use stream::{RecordItem, RecordStream};
pub use writer::{CYCLE_TOPIC, RECORDER_RING, RecordSummary, Recorder, RecorderError};
