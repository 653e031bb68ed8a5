//! [`Recorder`]: the recorder thread and its MCAP writer.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mcap::records::MessageHeader;
use mcap::{Attachment, Compression, WriteOptions, Writer};

use crate::daemon::Published;
use crate::rt::{Consumer, Producer, spsc_ring};
use crate::view::{SceneView, ViewChannels};
use crate::wire::FixtureState;

use super::cycle::CycleInput;
use super::raw::bytes_of;
use super::scene_files::{SCENE_ATTACHMENT, SceneFiles};

/// Records the ring between the IO thread and the recorder holds (about 1 s at 1 kHz).
pub const RECORDER_RING: usize = 1024;

/// Chunk size of the file (bytes before compression): about 0.1 s of cycles at 1 kHz.
const CHUNK_BYTES: u64 = 1 << 20;

/// The cycle channel's topic.
pub const CYCLE_TOPIC: &str = "/vf/cycle";

/// A recording could not be set up or written.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The file could not be created or written.
    #[error("recording {path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

/// What the recorder wrote.
#[derive(Clone, Debug, Default)]
pub struct RecordSummary {
    /// The file.
    pub path: PathBuf,
    /// Cycle records written.
    pub cycles: u64,
    /// Records the IO thread could not hand over (the recorder's ring was full).
    pub dropped: u64,
    /// The first write error, if any (the recording stops there; the run goes on).
    pub error: Option<String>,
    /// Bytes of the finished file.
    pub bytes: u64,
}

/// A running recorder: its thread, its stop flag.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<RecordSummary>>,
}

impl Recorder {
    /// Creates `path` (refused if it exists: a recording is never overwritten), writes
    /// the header, the scene file and every file it references
    /// as attachments and the run's metadata records (name, entries), and starts the
    /// recorder thread; returns it and the producer end the IO thread pushes records
    /// into. With `view`, the file also gets the Foxglove channels of [`crate::view`]
    /// (the scene, the tool and constraints, the frames, the scalars), built on the
    /// recorder thread.
    pub fn start(
        path: &Path,
        scene: &SceneFiles,
        metadata: &[(&str, BTreeMap<String, String>)],
        view: Option<Arc<SceneView>>,
    ) -> Result<(Self, Producer<Published>), RecorderError> {
        let err = |e: &dyn std::fmt::Display| RecorderError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        };
        // Never over an earlier recording: an existing file is an error.
        let file = File::create_new(path).map_err(|e| {
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                err(&"the file exists; a recording is never overwritten (choose another name or remove it)")
            } else {
                err(&e)
            }
        })?;
        let opts = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(CHUNK_BYTES))
            .profile("vfd");
        let mut w = opts.create(BufWriter::new(file)).map_err(|e| err(&e))?;
        attach_scene(&mut w, scene).map_err(|e| err(&e))?;
        for (name, entries) in metadata {
            w.write_metadata(&mcap::records::Metadata {
                name: (*name).to_owned(),
                metadata: entries.clone(),
            })
            .map_err(|e| err(&e))?;
        }
        let schema = w
            .add_schema(
                "vf.RecordedCycle.v1",
                "vf-repr-c-le",
                b"CycleInput (256 bytes) then FixtureState (docs/ipc.md); little-endian #[repr(C)]",
            )
            .map_err(|e| err(&e))?;
        let channel = w
            .add_channel(schema, CYCLE_TOPIC, "vf-repr-c-le", &BTreeMap::new())
            .map_err(|e| err(&e))?;
        // The Foxglove view's channels (src/view).
        let view = view
            .map(|v| ViewChannels::register(&mut w, v))
            .transpose()
            .map_err(|e| err(&e))?;
        let (producer, consumer) = spsc_ring::<Published>(RECORDER_RING).map_err(|e| err(&e))?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let out = path.to_owned();
        let thread = std::thread::Builder::new()
            .name("vfd-record".into())
            .spawn(move || record_main(w, channel, view, consumer, &flag, out))
            .map_err(|e| err(&e))?;
        Ok((
            Self {
                stop,
                thread: Some(thread),
            },
            producer,
        ))
    }

    /// Writes what is left, finishes the file (summary and index) and returns what
    /// was written. Call it after the IO thread has stopped pushing.
    pub fn finish(mut self) -> RecordSummary {
        self.stop.store(true, Ordering::Release);
        self.thread
            .take()
            .and_then(|t| t.join().ok())
            .unwrap_or_default()
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The scene file and every file it references, as attachments (the scene's
/// `SceneFiles` decisions).
fn attach_scene(
    w: &mut Writer<BufWriter<File>>,
    scene: &SceneFiles,
) -> Result<(), mcap::McapError> {
    w.attach(&Attachment {
        log_time: 0,
        create_time: 0,
        name: SCENE_ATTACHMENT.into(),
        media_type: "application/toml".into(),
        data: scene.scene.as_slice().into(),
    })?;
    for f in &scene.files {
        w.attach(&Attachment {
            log_time: 0,
            create_time: 0,
            name: f.attachment_name(),
            media_type: f.media_type().into(),
            data: f.data.as_slice().into(),
        })?;
    }
    Ok(())
}

fn record_main(
    mut w: Writer<BufWriter<File>>,
    channel: u16,
    mut view: Option<ViewChannels>,
    mut records: Consumer<Published>,
    stop: &AtomicBool,
    path: PathBuf,
) -> RecordSummary {
    let mut summary = RecordSummary {
        path: path.clone(),
        ..RecordSummary::default()
    };
    let mut buf = Vec::with_capacity(size_of::<CycleInput>() + size_of::<FixtureState>());
    let mut last_flush = Instant::now();
    loop {
        let stopping = stop.load(Ordering::Acquire);
        let mut wrote = false;
        while let Some(result) = records.pop_with(|r| {
            buf.clear();
            buf.extend_from_slice(bytes_of(&r.input));
            buf.extend_from_slice(bytes_of(&r.state));
            let header = MessageHeader {
                channel_id: channel,
                sequence: r.state.seq as u32,
                log_time: r.state.time_ns,
                publish_time: r.state.time_ns,
            };
            let cycle = w.write_to_known_channel(&header, &buf);
            let view = view.as_mut().map_or(Ok(()), |v| v.write(&mut w, &r.state));
            (cycle, view)
        }) {
            wrote = true;
            let (cycle, view) = result;
            match cycle {
                Ok(()) => summary.cycles += 1,
                Err(e) => {
                    summary.error.get_or_insert(e.to_string());
                }
            }
            if let Err(e) = view {
                summary.error.get_or_insert(format!("view: {e}"));
            }
        }
        summary.dropped = records.dropped();
        if last_flush.elapsed() >= Duration::from_secs(1) {
            // Completes the open chunk and pushes it to the file: a killed daemon
            // loses at most this last second.
            if let Err(e) = w.flush() {
                summary.error.get_or_insert(e.to_string());
            }
            last_flush = Instant::now();
        }
        if stopping {
            break;
        }
        if !wrote {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    if let Err(e) = w.finish() {
        summary.error.get_or_insert(e.to_string());
    }
    drop(w);
    summary.bytes = std::fs::metadata(&path).map_or(0, |m| m.len());
    summary
}
