//! [`Recording`]: a `vfd run --record` file read whole: its scene files, metadata
//! and cycle records.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::record::{
    CycleInput, RUN_METADATA, RecordedRun, SCENE_METADATA, SceneFiles, read_cycles,
};
use crate::wire::FixtureState;

use super::ReplayError;

/// A recording, read.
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
    /// Every cycle record, in order.
    pub cycles: Vec<(CycleInput, FixtureState)>,
    /// The file has its summary (false: a killed run, read to its last chunk).
    pub complete: bool,
}

impl Recording {
    /// Reads `path` (a complete file, or one cut by a kill to its last complete chunk).
    pub fn open(path: &Path) -> Result<Self, ReplayError> {
        let bytes = std::fs::read(path).map_err(|e| ReplayError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        let format = |message: String| ReplayError::Format {
            path: path.to_owned(),
            message,
        };
        // Attachments and metadata come first in the file (the recorder writes them
        // before any chunk): a linear pass finds them in a cut file too.
        let mut attachments: BTreeMap<String, Vec<u8>> = BTreeMap::new();
        let mut metadata: BTreeMap<String, BTreeMap<String, String>> = BTreeMap::new();
        let reader = mcap::read::LinearReader::new(&bytes).map_err(|e| format(e.to_string()))?;
        for record in reader {
            let Ok(record) = record else { break };
            match record {
                mcap::records::Record::Attachment { header, data, .. } => {
                    attachments.insert(header.name, data.into_owned());
                }
                mcap::records::Record::Metadata(m) => {
                    metadata.insert(m.name, m.metadata);
                }
                _ => {}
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
        let (cycles, complete) = read_cycles(path).map_err(|e| format(e.to_string()))?;
        Ok(Self {
            path: path.to_owned(),
            scene,
            run,
            run_metadata,
            scene_metadata,
            cycles,
            complete,
        })
    }

    /// The recorded span, s (first to last cycle's wake-up).
    pub fn duration_s(&self) -> f64 {
        match (self.cycles.first(), self.cycles.last()) {
            (Some(a), Some(b)) => b.1.time_ns.saturating_sub(a.1.time_ns) as f64 * 1e-9,
            _ => 0.0,
        }
    }
}
