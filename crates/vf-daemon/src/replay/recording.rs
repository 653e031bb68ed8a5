//! [`Recording`]: a `vfd run --record` file: its scene files and metadata, and its
//! cycle records as a stream.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::record::{
    CycleInput, RUN_METADATA, RecordItem, RecordStream, RecordedRun, SCENE_METADATA, SceneFiles,
    read_cycles,
};
use crate::wire::FixtureState;

use super::ReplayError;

/// A recording, opened: its scene files and metadata (read from the file's start);
/// its cycle records are streamed from the file by [`Recording::cycles`].
#[derive(Clone, Debug)]
pub struct Recording {
    /// The file.
    pub path: PathBuf,
    /// The scene file and the files it references, from the attachments.
    pub scene: SceneFiles,
    /// The run's settings (`vfd` metadata).
    pub run: RecordedRun,
    /// The `vfd` metadata record as written.
    pub run_metadata: BTreeMap<String, String>,
    /// The `vfd.scene` metadata record as written.
    pub scene_metadata: BTreeMap<String, String>,
}

impl Recording {
    /// Opens `path` (a complete file, or one cut by a kill) and reads its scene and
    /// metadata.
    pub fn open(path: &Path) -> Result<Self, ReplayError> {
        let format = |message: String| ReplayError::Format {
            path: path.to_owned(),
            message,
        };
        // Attachments and metadata come first in the file (the recorder writes them
        // before any message): read up to the first cycle record.
        let mut attachments: BTreeMap<String, Vec<u8>> = BTreeMap::new();
        let mut metadata: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
        let mut stream = RecordStream::open(path)?;
        while let Some(item) = stream.next_item() {
            match item? {
                RecordItem::Attachment { name, data } => {
                    attachments.insert(name, data);
                }
                RecordItem::Metadata { name, entries } => {
                    metadata.insert(name, entries);
                }
                RecordItem::Cycle(_) => break,
            }
        }
        let scene = SceneFiles::from_attachments(path, |name| attachments.remove(name))
            .map_err(|e| format(e.to_string()))?;
        let run_metadata = metadata
            .remove(RUN_METADATA)
            .ok_or_else(|| format(format!("no '{RUN_METADATA}' metadata record")))?;
        let scene_metadata = metadata
            .remove(SCENE_METADATA)
            .ok_or_else(|| format(format!("no '{SCENE_METADATA}' metadata record")))?;
        let run = RecordedRun::from_metadata(&run_metadata).map_err(|e| format(e.to_string()))?;
        Ok(Self {
            path: path.to_owned(),
            scene,
            run,
            run_metadata,
            scene_metadata,
        })
    }

    /// The cycle records, streamed from the file in order.
    pub fn cycles(&self) -> Result<RecordStream, ReplayError> {
        Ok(RecordStream::open(&self.path)?)
    }

    /// Every cycle record in memory, and whether the file was complete (for tests
    /// and short files; a long recording is better streamed with [`Self::cycles`]).
    pub fn read_cycles(&self) -> Result<(Vec<(CycleInput, FixtureState)>, bool), ReplayError> {
        Ok(read_cycles(&self.path)?)
    }
}
