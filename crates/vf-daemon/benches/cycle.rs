//! The daemon's control-thread cycle (`ControlThread::run_cycle`: cells, safety,
//! vf-core's ControlLoop on the ideal robot, the records, the ring hand-off), in the
//! calling thread through `vf_daemon::daemon::Harness`, on the bundled phantom and on
//! TRIDENT (`bone_200k`, skipped with a printed reason when its data is absent), in
//! hands-on mode with the push protocol (contacts active).
//!
//! ```text
//! cargo bench -p vf-daemon --bench cycle
//! ```

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use vf_daemon::daemon::{Harness, Mode};
use vf_testkit::data::{bundled_scene, scene_file, trident_dir};

fn bench_scene(c: &mut Criterion, name: &str, path: std::path::PathBuf) {
    let mut h = match Harness::new(&path, Mode::HandsOn, 1000.0, 2005) {
        Ok(h) => h,
        Err(e) => panic!("{name}: {e}"),
    };
    for _ in 0..500 {
        h.cycle();
    }
    c.bench_function(&format!("daemon_cycle/{name}"), |b| {
        b.iter(|| black_box(h.cycle().state.seq))
    });
}

fn benches(c: &mut Criterion) {
    bench_scene(c, "nasal_phantom", bundled_scene());
    if trident_dir().is_some() {
        bench_scene(c, "trident", scene_file("trident"));
    }
}

criterion_group!(cycle, benches);
criterion_main!(cycle);
