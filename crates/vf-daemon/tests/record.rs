//! Recording to MCAP: a short daemon run with `record` set, read back with the `mcap`
//! crate: one `/vf/cycle` message per cycle the daemon ran, in order, each the bytes
//! of a `CycleInput` and a `FixtureState` whose versions and sequence numbers are
//! right; the scene file attached byte for byte; the run's metadata; an index.

use std::path::PathBuf;

use vf_daemon::daemon::{BackendKind, Daemon, DaemonConfig, Mode};
use vf_daemon::record::{CYCLE_INPUT_VERSION, CycleInput};
use vf_daemon::rt::RtSettings;
use vf_daemon::wire::{FIXTURE_STATE_VERSION, FixtureState};
use vf_testkit::data::bundled_scene;

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

#[test]
fn a_recorded_run_has_every_cycle_the_scene_and_an_index() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let file: PathBuf =
        std::env::temp_dir().join(format!("vfd-record-test-{}.mcap", std::process::id()));
    let mut config = DaemonConfig::new(bundled_scene());
    config.backend = BackendKind::Kinematic;
    config.mode = Mode::Teleop;
    config.rt = RtSettings::default();
    config.prefix = Some(format!("vf/t{}-record/", std::process::id()));
    config.duration_s = Some(1.5);
    config.record = Some(file.clone());
    let daemon = Daemon::start(&config).expect("daemon");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while !daemon.finished() {
        assert!(std::time::Instant::now() < deadline, "the run did not end");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let outcome = daemon.stop();
    let rec = outcome.record.expect("a recording");
    assert_eq!(rec.error, None);
    assert_eq!(rec.dropped, 0);
    assert_eq!(rec.cycles, outcome.summary.cycles, "every cycle recorded");

    let bytes = std::fs::read(&file).expect("the file");
    let summary = mcap::Summary::read(&bytes)
        .expect("a readable summary")
        .expect("a summary section (the index)");
    assert!(!summary.chunk_indexes.is_empty(), "chunked with an index");
    let channel = summary
        .channels
        .values()
        .find(|c| c.topic == "/vf/cycle")
        .expect("the cycle channel");
    let schema = channel.schema.as_ref().expect("a schema");
    assert_eq!(schema.name, "vf.RecordedCycle.v1");
    for (topic, schema) in [
        ("/vf/scene", "foxglove.SceneUpdate"),
        ("/vf/fixture", "foxglove.SceneUpdate"),
        ("/tf", "foxglove.FrameTransforms"),
        ("/vf/scalars", "vf.Scalars"),
    ] {
        let c = summary
            .channels
            .values()
            .find(|c| c.topic == topic)
            .unwrap_or_else(|| panic!("the view's channel {topic}"));
        assert_eq!(c.schema.as_ref().map(|s| s.name.as_str()), Some(schema));
    }
    let attachment = summary
        .attachment_indexes
        .iter()
        .find(|a| a.name == "scene.toml")
        .expect("the scene attached");
    let scene = mcap::read::attachment(&bytes, attachment).expect("attachment");
    assert_eq!(
        &scene.data[..],
        &std::fs::read(bundled_scene()).expect("scene file")[..]
    );
    assert!(
        summary.metadata_indexes.iter().any(|m| m.name == "vfd"),
        "the run's metadata"
    );

    let input_len = size_of::<CycleInput>();
    let state_len = size_of::<FixtureState>();
    let mut seq = 0u64;
    let mut n = 0u64;
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        if m.channel.topic != "/vf/cycle" {
            continue; // the Foxglove view's channels (tests/python/test_foxglove.py)
        }
        assert_eq!(m.data.len(), input_len + state_len);
        let (input, state) = m.data.split_at(input_len);
        assert_eq!(u32_at(input, 0), CYCLE_INPUT_VERSION);
        assert_eq!(u32_at(state, 0), FIXTURE_STATE_VERSION);
        let input_seq = u64_at(input, 8);
        let state_seq = u64_at(state, 8);
        assert_eq!(input_seq, state_seq, "input and state of the same cycle");
        assert!(state_seq > seq, "in order");
        seq = state_seq;
        n += 1;
    }
    assert_eq!(n, rec.cycles);
    let _ = std::fs::remove_file(&file);
}

/// `vfd run --record` killed with SIGKILL mid-run: the file has no summary, but every
/// chunk before the last second reads back in order.
#[test]
fn a_recording_killed_with_sigkill_reads_back_to_its_last_complete_chunk() {
    let file: PathBuf =
        std::env::temp_dir().join(format!("vfd-record-kill-{}.mcap", std::process::id()));
    let prefix = format!("vf/t{}-record-kill/", std::process::id());
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_vfd"))
        .args([
            "run",
            "--robot",
            "kinematic",
            "--no-realtime",
            "--duration",
            "120",
        ])
        .args(["--prefix", &prefix, "--record"])
        .arg(&file)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("vfd");
    // About 3.5 s of cycles: three flushes at least.
    std::thread::sleep(std::time::Duration::from_millis(3500));
    let _ = child.kill(); // SIGKILL
    let _ = child.wait();
    let bytes = std::fs::read(&file).expect("the file");
    let mut n = 0u64;
    let mut seq = 0u64;
    for m in mcap::MessageStream::new(&bytes).expect("the header") {
        let Ok(m) = m else {
            break; // the unfinished tail
        };
        if m.channel.topic != "/vf/cycle" {
            continue;
        }
        let state = &m.data[size_of::<CycleInput>()..];
        let s = u64_at(state, 8);
        assert!(s > seq, "in order");
        seq = s;
        n += 1;
    }
    println!("{n} cycles read back after SIGKILL ({} bytes)", bytes.len());
    // Cycles start about a second after launch (scene, BVH); of the rest at most the
    // last second may be lost.
    assert!(n >= 1000, "only {n} cycles read back");
    // What was written replays: every cycle up to the cut, bit for bit.
    let rec = vf_daemon::replay::Recording::open(&file).expect("a cut recording opens");
    let report = vf_daemon::replay::replay(&rec, &Default::default(), |_| {}).expect("it replays");
    assert!(!report.complete);
    assert_eq!(report.recorded as u64, n);
    assert!(report.identical(), "{report:?}");
    let _ = std::fs::remove_file(&file);
}

/// `vfd export --csv`: one `cycles.csv` row per recorded cycle, the constraint rows
/// match the recorded pair counts, the events start with the initial state.
#[test]
fn export_writes_one_csv_row_per_recorded_cycle() {
    let file: PathBuf =
        std::env::temp_dir().join(format!("vfd-record-export-{}.mcap", std::process::id()));
    let dir = std::env::temp_dir().join(format!("vfd-export-{}", std::process::id()));
    let prefix = format!("vf/t{}-record-export/", std::process::id());
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_vfd"))
        .args([
            "run",
            "--robot",
            "kinematic",
            "--no-realtime",
            "--duration",
            "1",
        ])
        .args(["--prefix", &prefix, "--record"])
        .arg(&file)
        .output()
        .expect("vfd run");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let export = std::process::Command::new(env!("CARGO_BIN_EXE_vfd"))
        .arg("export")
        .arg(&file)
        .arg("--csv")
        .arg(&dir)
        .output()
        .expect("vfd export");
    assert!(
        export.status.success(),
        "{}",
        String::from_utf8_lossy(&export.stderr)
    );
    let (cycles, complete) = vf_daemon::record::read_cycles(&file).expect("read");
    assert!(complete);
    let rows = |name: &str| {
        std::fs::read_to_string(dir.join(name))
            .expect("csv")
            .lines()
            .count()
            - 1
    };
    assert_eq!(rows("cycles.csv"), cycles.len());
    let pairs: usize = cycles.iter().map(|(_, s)| s.pair_count as usize).sum();
    assert_eq!(rows("constraints.csv"), pairs);
    let events = std::fs::read_to_string(dir.join("events.csv")).expect("events");
    assert!(
        events
            .lines()
            .nth(1)
            .is_some_and(|l| l.contains(",enabled,false")),
        "{events}"
    );
    let _ = std::fs::remove_file(&file);
    let _ = std::fs::remove_dir_all(&dir);
}

/// An existing file is never overwritten: the daemon refuses to start and says why,
/// and the file keeps its bytes.
#[test]
fn a_recording_never_overwrites_an_existing_file() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let file: PathBuf =
        std::env::temp_dir().join(format!("vfd-record-exists-{}.mcap", std::process::id()));
    std::fs::write(&file, b"an earlier run's data").expect("write");
    let mut config = DaemonConfig::new(bundled_scene());
    config.backend = BackendKind::Kinematic;
    config.rt = RtSettings::default();
    config.prefix = Some(format!("vf/t{}-record-exists/", std::process::id()));
    config.duration_s = Some(0.5);
    config.record = Some(file.clone());
    let err = match Daemon::start(&config) {
        Ok(_) => panic!("a daemon started over an existing recording"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("never overwritten"), "{err}");
    assert!(
        err.contains(&file.display().to_string()),
        "names the file: {err}"
    );
    assert_eq!(
        std::fs::read(&file).expect("read"),
        b"an earlier run's data",
        "the file is untouched"
    );
    let _ = std::fs::remove_file(&file);
}
