//! Zero heap allocation on the daemon's control thread: 10,000 cycles of
//! `ControlThread::run_cycle` (intent and command reception from the latest-value
//! cells, the safety checks, vf-core's ControlLoop on the ideal robot, filling the
//! state records, the hand-off into the ring, the summary cell) with contacts active,
//! counted by a counting global allocator (its own test binary: a binary has one).
//!
//! With recording on, the harness also hands each record to a real recorder (MCAP
//! file with the Foxglove channels) as the IO thread does; the recorder's own thread
//! is not counted (it allocates, off the real-time path).
//!
//! The `Harness` plays the IO thread in the same thread (it stores the intent and the
//! commands and pops the records between cycles, none of which allocates), so every
//! allocation of the thread is counted.

use std::collections::BTreeMap;
use std::sync::Arc;

use vf_daemon::daemon::{Harness, Mode};
use vf_daemon::record::{Recorder, SceneFiles};
use vf_daemon::view::SceneView;
use vf_daemon::wire::SafetyCode;
use vf_testkit::alloc::{CountingAllocator, allocations};
use vf_testkit::data::bundled_scene;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const CYCLES: u64 = 10_000;
const WARM_UP: u64 = 300;

/// (allocations after warm-up, cycles with an active boundary, cycles that moved)
fn run(mode: Mode) -> (u64, u64, u64) {
    let mut h = Harness::new(&bundled_scene(), mode, 1000.0, 2005).expect("harness");
    for _ in 0..WARM_UP {
        h.cycle();
    }
    let moved_before = h.summary().moving_cycles;
    let mut active = 0;
    let before = allocations();
    for k in 0..CYCLES {
        let r = h.cycle();
        assert_eq!(r.state.safety, SafetyCode::None.code(), "cycle {k}");
        if r.state.contacts().iter().any(|c| c.active != 0) {
            active += 1;
        }
    }
    let allocated = allocations() - before;
    (allocated, active, h.summary().moving_cycles - moved_before)
}

#[test]
fn ten_thousand_hands_on_daemon_cycles_with_contacts_allocate_nothing() {
    let (allocated, active, moved) = run(Mode::HandsOn);
    println!(
        "hands-on: {allocated} allocations, {active} cycles with an active boundary, {moved} moving"
    );
    assert!(active > 1000, "contacts were active in {active} cycles");
    assert!(moved > 5000, "the robot moved in {moved} cycles");
    assert_eq!(allocated, 0);
}

#[test]
fn ten_thousand_teleoperated_daemon_cycles_with_contacts_allocate_nothing() {
    let (allocated, active, moved) = run(Mode::Teleop);
    println!(
        "teleop: {allocated} allocations, {active} cycles with an active boundary, {moved} moving"
    );
    assert!(active > 1000, "contacts were active in {active} cycles");
    assert!(moved > 5000, "the robot moved in {moved} cycles");
    assert_eq!(allocated, 0);
}

/// Recording on: the harness (the control thread's cycle, and the IO thread's copy of
/// each record into the recorder's ring) still allocates nothing; the recorder
/// thread writes the file (with the Foxglove view's channels) on its own thread.
#[test]
fn ten_thousand_cycles_with_recording_on_allocate_nothing_before_the_recorder() {
    let mut h = Harness::new(&bundled_scene(), Mode::HandsOn, 1000.0, 2005).expect("harness");
    let file = std::env::temp_dir().join(format!("vfd-alloc-record-{}.mcap", std::process::id()));
    let files = SceneFiles::collect(&bundled_scene()).expect("scene files");
    let view = Arc::new(SceneView::new(h.scene()).expect("view"));
    let (recorder, producer) =
        Recorder::start(&file, &files, &[("vfd", BTreeMap::new())], Some(view)).expect("recorder");
    h.record_into(producer);
    for _ in 0..WARM_UP {
        h.cycle();
    }
    let mut active = 0;
    let before = allocations();
    for _ in 0..CYCLES {
        let r = h.cycle();
        if r.state.contacts().iter().any(|c| c.active != 0) {
            active += 1;
        }
        // About the real rate on average, so that the recorder keeps up as it does
        // in a run (a 1 kHz run hands it one record a millisecond).
        if r.state.seq.is_multiple_of(64) {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    }
    let allocated = allocations() - before;
    let summary = recorder.finish();
    println!(
        "recording: {allocated} allocations, {active} cycles with an active boundary, {} recorded, {} dropped",
        summary.cycles, summary.dropped
    );
    assert!(active > 1000, "contacts were active in {active} cycles");
    assert_eq!(summary.error, None);
    assert_eq!(summary.cycles + summary.dropped, WARM_UP + CYCLES);
    assert!(summary.cycles > CYCLES / 2, "{summary:?}");
    assert_eq!(allocated, 0);
    let _ = std::fs::remove_file(&file);
}

#[test]
fn the_allocator_counts_this_threads_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![0u8; 64]);
    assert_eq!(allocations() - before, 1);
    drop(v);
}
