//! Zero heap allocation on the daemon's control thread: 10,000 cycles of
//! `ControlThread::run_cycle` (intent and command reception from the latest-value
//! cells, the safety checks, vf-core's ControlLoop on the ideal robot, filling the
//! state records, the hand-off into the ring, the summary cell) with contacts active,
//! counted by a counting global allocator (its own test binary: a binary has one).
//!
//! The `Harness` plays the IO thread in the same thread (it stores the intent and the
//! commands and pops the records between cycles, none of which allocates), so every
//! allocation of the thread is counted.

use vf_daemon::daemon::{Harness, Mode};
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

#[test]
fn the_allocator_counts_this_threads_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![0u8; 64]);
    assert_eq!(allocations() - before, 1);
    drop(v);
}
