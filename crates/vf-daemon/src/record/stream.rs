//! [`RecordStream`]: a recording read record by record from the file, in constant
//! memory (a 1 kHz recording holds about 10 KB per cycle before compression: an hour
//! would not fit in memory whole).
//!
//! It yields the attachments and metadata (written first) and every `/vf/cycle`
//! record, decoded, in file order; the Foxglove view channels are skipped. A file
//! cut by a kill ends at its last complete record: the stream then ends, and
//! [`RecordStream::complete`] is false with the reason in
//! [`RecordStream::tail`].

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader};

use crate::wire::{FIXTURE_STATE_VERSION, FixtureState};

use super::cycle::{CYCLE_INPUT_VERSION, CycleInput};
use super::export::ExportError;
use super::raw::from_bytes;
use super::writer::CYCLE_TOPIC;

/// One item of a recording.
#[derive(Clone, Debug)]
pub enum RecordItem {
    /// An attachment: its name and bytes.
    Attachment {
        /// The attachment's name (`scene.toml`, `scene/robot.urdf`, ...).
        name: String,
        /// Its bytes.
        data: Vec<u8>,
    },
    /// A metadata record.
    Metadata {
        /// The record's name (`vfd`, `vfd.scene`).
        name: String,
        /// Its entries.
        entries: BTreeMap<String, String>,
    },
    /// A cycle record.
    Cycle(Box<(CycleInput, FixtureState)>),
}

/// A recording, streamed from its file.
pub struct RecordStream {
    path: PathBuf,
    file: File,
    reader: LinearReader,
    cycle_channels: BTreeSet<u16>,
    ended: bool,
    complete: bool,
    tail: Option<String>,
    cycles: u64,
}

impl RecordStream {
    /// Opens `path`.
    pub fn open(path: &Path) -> Result<Self, ExportError> {
        let file = File::open(path).map_err(|e| ExportError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        Ok(Self {
            path: path.to_owned(),
            file,
            reader: LinearReader::new(),
            cycle_channels: BTreeSet::new(),
            ended: false,
            complete: false,
            tail: None,
            cycles: 0,
        })
    }

    /// The file ended with its footer (false: cut by a kill, or not read to the end).
    pub fn complete(&self) -> bool {
        self.complete
    }

    /// Why the stream ended early (a cut file's unfinished tail), if it did.
    pub fn tail(&self) -> Option<&str> {
        self.tail.as_deref()
    }

    /// Cycle records yielded so far.
    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    fn format(&self, message: String) -> ExportError {
        ExportError::Format {
            path: self.path.clone(),
            message,
        }
    }

    /// The next item, `None` at the end (complete or cut).
    pub fn next_item(&mut self) -> Option<Result<RecordItem, ExportError>> {
        self.next_record(true)
    }

    /// The next item; attachments and metadata only when `all` (else skipped
    /// without copying them: the scene's meshes are megabytes).
    fn next_record(&mut self, all: bool) -> Option<Result<RecordItem, ExportError>> {
        while !self.ended {
            let event = match self.reader.next_event() {
                None => {
                    self.ended = true;
                    return None;
                }
                Some(Err(e)) => {
                    // The unfinished tail of a killed run (or a damaged file): what
                    // came before stands.
                    self.ended = true;
                    self.tail = Some(e.to_string());
                    return None;
                }
                Some(Ok(e)) => e,
            };
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    let buf = self.reader.insert(n);
                    let read = match self.file.read(buf) {
                        Ok(r) => r,
                        Err(e) => {
                            return Some(Err(ExportError::Io {
                                path: self.path.clone(),
                                message: e.to_string(),
                            }));
                        }
                    };
                    self.reader.notify_read(read);
                }
                LinearReadEvent::Record { data, opcode } => {
                    let record = match mcap::parse_record(opcode, data) {
                        Ok(r) => r,
                        Err(e) => {
                            self.ended = true;
                            self.tail = Some(e.to_string());
                            return None;
                        }
                    };
                    match record {
                        Record::Footer(_) => self.complete = true,
                        Record::Channel(c) if c.topic == CYCLE_TOPIC => {
                            self.cycle_channels.insert(c.id);
                        }
                        Record::Attachment { header, data, .. } if all => {
                            return Some(Ok(RecordItem::Attachment {
                                name: header.name,
                                data: data.into_owned(),
                            }));
                        }
                        Record::Metadata(m) if all => {
                            return Some(Ok(RecordItem::Metadata {
                                name: m.name,
                                entries: m.metadata,
                            }));
                        }
                        Record::Message { header, data }
                            if self.cycle_channels.contains(&header.channel_id) =>
                        {
                            let cycle = decode_cycle(&data).map_err(|m| self.format(m));
                            if cycle.is_ok() {
                                self.cycles += 1;
                            }
                            return Some(cycle.map(RecordItem::Cycle));
                        }
                        _ => {}
                    }
                }
            }
        }
        None
    }

    /// The next cycle record, skipping attachments and metadata.
    pub fn next_cycle(&mut self) -> Option<Result<Box<(CycleInput, FixtureState)>, ExportError>> {
        loop {
            match self.next_record(false)? {
                Ok(RecordItem::Cycle(c)) => return Some(Ok(c)),
                Ok(_) => {}
                Err(e) => return Some(Err(e)),
            }
        }
    }
}

/// A `/vf/cycle` message's records, checked for size and versions.
fn decode_cycle(data: &[u8]) -> Result<Box<(CycleInput, FixtureState)>, String> {
    let want = size_of::<CycleInput>() + size_of::<FixtureState>();
    if data.len() != want {
        return Err(format!(
            "a {CYCLE_TOPIC} message of {} bytes, expected {want}",
            data.len()
        ));
    }
    let (a, b) = data.split_at(size_of::<CycleInput>());
    let input = from_bytes(a, CycleInput::zeroed());
    let state = from_bytes(b, FixtureState::zeroed());
    if input.version != CYCLE_INPUT_VERSION || state.version != FIXTURE_STATE_VERSION {
        return Err(format!(
            "record versions {} / {}, this vfd reads {CYCLE_INPUT_VERSION} / {FIXTURE_STATE_VERSION}",
            input.version, state.version
        ));
    }
    Ok(Box::new((input, state)))
}
