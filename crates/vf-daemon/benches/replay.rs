//! `vfd replay`'s speed: a recording of a real `vfd run` (the simulated robot, the
//! operator process driving the path hands-on, constraints active) replayed through
//! the daemon's control thread and compared bit for bit, per recorded second. On the
//! bundled phantom and on TRIDENT (`bone_200k`, skipped with a printed reason when its
//! data is absent). The recording is made once, before the measurement (5 s each).
//!
//! ```text
//! cargo bench -p vf-daemon --bench replay
//! ```
//!
//! The figure to read: time per iteration (the cycles only; the scene's rebuild is
//! not in it) / recorded seconds = the replay's share of real time (its inverse is
//! the "x real time" of BENCHMARKS.md).

use std::path::{Path, PathBuf};
use std::process::Command;

use criterion::{Criterion, criterion_group, criterion_main};
use vf_daemon::replay::{Recording, ReplayOptions, replay};
use vf_testkit::data::{bundled_scene, scene_file, trident_dir};

fn record(name: &str, scene: &Path) -> PathBuf {
    let file = std::env::temp_dir().join(format!(
        "vfd-bench-replay-{name}-{}.mcap",
        std::process::id()
    ));
    let out = Command::new(env!("CARGO_BIN_EXE_vfd"))
        .arg("run")
        .arg(scene)
        .args(["--no-realtime", "--with-operator", "--duration", "5"])
        .arg("--prefix")
        .arg(format!("vf/bench-replay-{name}-{}/", std::process::id()))
        .arg("--record")
        .arg(&file)
        .output()
        .expect("vfd runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    file
}

fn bench_scene(c: &mut Criterion, name: &str, scene: &Path) {
    let file = record(name, scene);
    let rec = Recording::open(&file).expect("the recording");
    let first = replay(&rec, &ReplayOptions::default(), |_| {}).expect("replays");
    println!(
        "replay/{name}: {} cycles, {:.2} s recorded, {:.0}x real time in the first pass",
        first.cycles,
        first.recorded_s,
        first.speed()
    );
    c.bench_function(&format!("replay/{name}"), |b| {
        // The cycles only: rebuilding the scene (the BVH of a large mesh) is timed
        // apart, in the report's `setup_s`.
        b.iter_custom(|iters| {
            let mut total = std::time::Duration::ZERO;
            for _ in 0..iters {
                let r = replay(&rec, &ReplayOptions::default(), |_| {}).expect("replays");
                assert!(r.identical(), "{r:?}");
                total += std::time::Duration::from_secs_f64(r.replay_s);
            }
            total
        })
    });
    let _ = std::fs::remove_file(&file);
}

fn benches(c: &mut Criterion) {
    bench_scene(c, "nasal_phantom", &bundled_scene());
    if trident_dir().is_some() {
        bench_scene(c, "trident", &scene_file("trident"));
    } else {
        println!("replay/trident: skipped, the TRIDENT data is absent");
    }
}

criterion_group! {
    name = replay_speed;
    config = Criterion::default().sample_size(10);
    targets = benches
}
criterion_main!(replay_speed);
