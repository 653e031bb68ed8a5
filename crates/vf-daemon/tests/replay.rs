//! `vfd replay`: recordings of real `vfd run` processes (the simulated robot driven by
//! the operator process along the path, constraints active) replayed through the
//! daemon's control thread, bit for bit; a recording with one input bit flipped is
//! caught at that cycle and field; a Clarabel run replays too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use vf_daemon::record::CycleInput;
use vf_daemon::replay::{Recording, ReplayOptions, replay};
use vf_daemon::wire::FixtureState;

const VFD: &str = env!("CARGO_BIN_EXE_vfd");

/// Runs `vfd run` with the operator for `seconds` and records to a temporary file.
fn record_run(name: &str, seconds: f64, extra: &[&str]) -> PathBuf {
    let file = std::env::temp_dir().join(format!("vfd-replay-{name}-{}.mcap", std::process::id()));
    let prefix = format!("vf/t{}-replay-{name}/", std::process::id());
    let out = Command::new(VFD)
        .args(["run", "--no-realtime", "--with-operator", "--duration"])
        .arg(seconds.to_string())
        .args(["--prefix", &prefix, "--record"])
        .arg(&file)
        .args(extra)
        .output()
        .expect("vfd runs");
    assert!(
        out.status.success(),
        "vfd run failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    file
}

/// The 10 s simulated run, recorded once for the tests of this file.
fn sim_run() -> &'static Path {
    static FILE: OnceLock<PathBuf> = OnceLock::new();
    FILE.get_or_init(|| record_run("sim", 10.0, &[]))
}

/// Cycles with at least one active constraint pair.
fn cycles_with_active_constraints(cycles: &[(CycleInput, FixtureState)]) -> usize {
    cycles
        .iter()
        .filter(|(_, s)| {
            s.contacts[..(s.pair_count as usize).min(s.contacts.len())]
                .iter()
                .any(|c| c.active != 0)
        })
        .count()
}

#[test]
fn a_ten_second_simulated_run_with_contacts_replays_bit_identical() {
    let rec = Recording::open(sim_run()).expect("the recording");
    let (cycles, complete) = rec.read_cycles().expect("the cycles");
    assert!(complete, "a finished recording");
    assert!(
        cycles.len() >= 9_900,
        "10 s at 1 kHz recorded: {} cycles",
        cycles.len()
    );
    let active = cycles_with_active_constraints(&cycles);
    assert!(
        active > 1_000,
        "the run must exercise the constraints: {active} cycles with an active pair"
    );
    let moving = cycles
        .iter()
        .filter(|(_, s)| s.dq.iter().any(|x| *x != 0.0))
        .count();
    assert!(moving > 5_000, "the robot moved in {moving} cycles");
    let report = replay(&rec, &ReplayOptions::default(), |_| {}).expect("replays");
    assert_eq!(report.first, None, "{report:?}");
    assert!(report.identical());
    assert_eq!(report.cycles, cycles.len());
    assert!(report.complete);
}

/// Rewrites `src` into `dst` with every record as it was, but `edit` applied to the
/// `/vf/cycle` message of record `index`.
fn rewrite_with(src: &Path, dst: &Path, index: usize, edit: impl Fn(&mut [u8])) {
    let bytes = std::fs::read(src).expect("the recording");
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(
            std::fs::File::create(dst).expect("create"),
        ))
        .expect("writer");
    for record in mcap::read::LinearReader::new(&bytes).expect("linear") {
        match record.expect("record") {
            mcap::records::Record::Attachment { header, data, .. } => w
                .attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .expect("attach"),
            mcap::records::Record::Metadata(m) => w.write_metadata(&m).expect("metadata"),
            _ => {}
        }
    }
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut cycle_index = 0usize;
    for m in mcap::MessageStream::new(&bytes).expect("stream") {
        let m = m.expect("message");
        let id = match channels.get(&m.channel.id) {
            Some(id) => *id,
            None => {
                let schema = match &m.channel.schema {
                    Some(s) => w.add_schema(&s.name, &s.encoding, &s.data).expect("schema"),
                    None => 0,
                };
                let id = w
                    .add_channel(
                        schema,
                        &m.channel.topic,
                        &m.channel.message_encoding,
                        &m.channel.metadata,
                    )
                    .expect("channel");
                channels.insert(m.channel.id, id);
                id
            }
        };
        let mut data = m.data.into_owned();
        if m.channel.topic == "/vf/cycle" {
            if cycle_index == index {
                edit(&mut data);
            }
            cycle_index += 1;
        }
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: m.sequence,
                log_time: m.log_time,
                publish_time: m.publish_time,
            },
            &data,
        )
        .expect("message");
    }
    w.finish().expect("finish");
}

#[test]
fn a_flipped_input_bit_is_named_with_its_cycle() {
    let rec = Recording::open(sim_run()).expect("the recording");
    // A cycle in the middle of the run, while the robot moves.
    let (cycles, _) = rec.read_cycles().expect("the cycles");
    let index = cycles.len() / 2;
    assert!(cycles[index].1.dq.iter().any(|x| *x != 0.0));
    let tampered =
        std::env::temp_dir().join(format!("vfd-replay-flip-{}.mcap", std::process::id()));
    // The lowest mantissa bit of joint 0's measured position.
    let at = std::mem::offset_of!(CycleInput, measured_q);
    rewrite_with(sim_run(), &tampered, index, |data| data[at] ^= 1);

    let out = Command::new(VFD)
        .args(["replay"])
        .arg(&tampered)
        .output()
        .expect("vfd replay runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "differences exit 1: {stdout}");
    let cycle = cycles[index].0.cycle;
    assert!(
        stdout.contains(&format!("the first is cycle {cycle} ")),
        "names cycle {cycle}: {stdout}"
    );
    // The measured position is an output too (copied into the state): the first
    // differing field is that joint.
    assert!(stdout.contains("field q_measured[0]"), "{stdout}");

    // And through the library: the same cycle; nothing before it differs.
    let tampered_rec = Recording::open(&tampered).expect("the tampered recording");
    let report = replay(&tampered_rec, &ReplayOptions::default(), |_| {}).expect("replays");
    let first = report.first.expect("a difference");
    assert_eq!((first.index, first.cycle), (index, cycle));
    assert_eq!(first.field.field, "q_measured[0]");
    let _ = std::fs::remove_file(&tampered);
}

#[test]
fn an_untouched_copy_replays_identical_so_the_rewrite_changes_only_the_bit() {
    let copy = std::env::temp_dir().join(format!("vfd-replay-copy-{}.mcap", std::process::id()));
    rewrite_with(sim_run(), &copy, usize::MAX, |_| {});
    let out = Command::new(VFD)
        .arg("replay")
        .arg(&copy)
        .output()
        .expect("vfd replay runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("bit-identical"), "{stdout}");
    let _ = std::fs::remove_file(&copy);
}

#[test]
fn a_clarabel_run_replays_bit_identical() {
    let file = record_run("clarabel", 3.0, &["--backend", "clarabel"]);
    let rec = Recording::open(&file).expect("the recording");
    assert_eq!(rec.run.qp_backend, vf_core::controller::QpBackend::Clarabel);
    let clarabel = rec
        .read_cycles()
        .expect("the cycles")
        .0
        .iter()
        .filter(|(_, s)| s.solver == vf_daemon::wire::SolverCode::Clarabel.code())
        .count();
    assert!(clarabel > 100, "{clarabel} cycles solved by Clarabel");
    let report = replay(&rec, &ReplayOptions::default(), |_| {}).expect("replays");
    assert_eq!(report.first, None, "{report:?}");
    assert!(report.identical());
    let _ = std::fs::remove_file(&file);
}

#[test]
fn a_recording_replays_after_its_scene_files_are_gone() {
    // The bundled scene's files copied to a folder of their own, with the scene
    // file's relative paths kept; recorded from there; the folder then deleted.
    let root = std::env::temp_dir().join(format!("vfd-replay-gone-{}", std::process::id()));
    let assets = vf_testkit::data::repo_root().join("assets");
    for sub in ["scenes", "robots", "anatomy"] {
        std::fs::create_dir_all(root.join(sub)).expect("folder");
    }
    for rel in [
        "scenes/nasal_phantom.toml",
        "robots/steady_hand_rcm.urdf",
        "anatomy/nasal_phantom.stl",
        "anatomy/nasal_phantom_path.csv",
    ] {
        std::fs::copy(assets.join(rel), root.join(rel)).expect("copy");
    }
    let scene = root.join("scenes/nasal_phantom.toml");
    let file = record_run(
        "gone",
        1.5,
        &["--robot", "kinematic", scene.to_str().expect("utf-8 path")],
    );
    std::fs::remove_dir_all(&root).expect("the originals deleted");

    let rec = Recording::open(&file).expect("the recording");
    let keys: Vec<_> = rec.scene.files.iter().map(|f| f.key.as_str()).collect();
    assert_eq!(keys, ["robot.urdf", "anatomy[0].file", "path.file"]);
    assert_eq!(
        rec.scene.scene,
        std::fs::read(assets.join("scenes/nasal_phantom.toml")).expect("scene"),
        "the scene file embedded byte for byte"
    );
    let report = replay(&rec, &ReplayOptions::default(), |_| {}).expect("replays");
    assert!(report.identical(), "{report:?}");
    let _ = std::fs::remove_file(&file);
}
