//! Integration tests of the real-time primitives (`vf_daemon::rt`).
//!
//! Every test is bounded in time by construction (no waiting for a condition that a
//! slow machine might never meet) and asserts orderings and counts, never durations
//! below a bound: these tests run on loaded machines.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_daemon::rt::{
    CycleStats, Full, LatenessHistogram, PeriodicTimer, RtError, RtOutcome, RtSettings,
    apply_to_current_thread, latest_cell, now_ns, spsc_ring,
};

// ---------------------------------------------------------------------------------
// Ring
// ---------------------------------------------------------------------------------

#[test]
fn ring_is_fifo_single_threaded() {
    let (mut p, mut c) = spsc_ring::<u64>(8).expect("ring");
    for round in 0..10u64 {
        for i in 0..5 {
            p.push(round * 100 + i).expect("room");
        }
        assert_eq!(c.len(), 5);
        for i in 0..5 {
            assert_eq!(c.pop(), Some(round * 100 + i));
        }
        assert_eq!(c.pop(), None);
    }
    assert_eq!(p.dropped(), 0);
}

#[test]
fn a_full_ring_refuses_and_counts() {
    let (mut p, mut c) = spsc_ring::<u32>(5).expect("ring");
    for i in 0..5 {
        p.push(i).expect("room");
    }
    for _ in 0..3 {
        assert_eq!(p.push(1000), Err(Full));
    }
    assert_eq!((p.dropped(), c.dropped()), (3, 3));
    assert_eq!(p.len(), 5);
    // The refused records were not written: the ring still holds 0..5.
    assert_eq!(c.pop(), Some(0));
    p.push(5).expect("room after one pop");
    let rest: Vec<u32> = std::iter::from_fn(|| c.pop()).collect();
    assert_eq!(rest, [1, 2, 3, 4, 5]);
    assert_eq!(p.pushed(), 6);
    assert_eq!(c.popped(), 6);
}

/// A record numbered by its producer, with a checksum of its payload.
trait Numbered: Copy + Send + 'static {
    fn make(seq: u64) -> Self;
    fn seq(&self) -> u64;
    /// Whether the payload is the one `make(seq)` wrote (no torn or mixed record).
    fn intact(&self) -> bool;
}

fn word(seq: u64, i: u64) -> u64 {
    (seq ^ 0x9E37_79B9_7F4A_7C15)
        .wrapping_mul(0xBF58_476D_1CE4_E5B9)
        .wrapping_add(i.wrapping_mul(0x94D0_49BB_1331_11EB))
}

fn checksum(words: &[u64]) -> u64 {
    words.iter().fold(0xCBF2_9CE4_8422_2325, |h, w| {
        (h ^ w).wrapping_mul(0x100_0000_01B3)
    })
}

#[derive(Clone, Copy)]
#[repr(C)]
struct Small {
    seq: u64,
    payload: [u64; 2],
    checksum: u64,
}

impl Numbered for Small {
    fn make(seq: u64) -> Self {
        let payload = [word(seq, 0), word(seq, 1)];
        Self {
            seq,
            payload,
            checksum: checksum(&payload),
        }
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn intact(&self) -> bool {
        self.payload == [word(self.seq, 0), word(self.seq, 1)]
            && self.checksum == checksum(&self.payload)
    }
}

/// 4 KB.
#[derive(Clone, Copy)]
#[repr(C)]
struct Big {
    seq: u64,
    payload: [u64; 510],
    checksum: u64,
}

impl Numbered for Big {
    fn make(seq: u64) -> Self {
        let payload = std::array::from_fn(|i| word(seq, i as u64));
        Self {
            seq,
            payload,
            checksum: checksum(&payload),
        }
    }
    fn seq(&self) -> u64 {
        self.seq
    }
    fn intact(&self) -> bool {
        self.checksum == checksum(&self.payload)
            && self
                .payload
                .iter()
                .enumerate()
                .all(|(i, w)| *w == word(self.seq, i as u64))
    }
}

/// How the stress test's producer pushes.
#[derive(Clone, Copy)]
struct Pushing {
    /// `push_ref` instead of `push`.
    by_ref: bool,
    /// Yield the CPU after a refused push (so that most records get through and the
    /// two threads really share the ring), instead of going straight on.
    yield_when_full: bool,
}

/// Pushes `n` numbered records from one thread and pops them on this one; checks
/// order, integrity and that every record was either received or counted as dropped.
fn ring_stress<R: Numbered>(capacity: usize, n: u64, how: Pushing) {
    let (mut p, mut c) = spsc_ring::<R>(capacity).expect("ring");
    let done = Arc::new(AtomicBool::new(false));
    let producer_done = Arc::clone(&done);
    let producer = std::thread::spawn(move || {
        let mut refused = 0u64;
        for seq in 0..n {
            let r = R::make(seq);
            let pushed = if how.by_ref {
                p.push_ref(&r)
            } else {
                p.push(r)
            };
            if pushed.is_err() {
                refused += 1;
                if how.yield_when_full {
                    std::thread::yield_now();
                }
            }
        }
        producer_done.store(true, Ordering::Release);
        (refused, p.dropped(), p.pushed())
    });

    let mut received = 0u64;
    let mut next = 0u64; // the smallest sequence number the next record may have
    let mut gaps = 0u64;
    let mut check = |r: R| {
        assert!(r.intact(), "torn record {}", r.seq());
        assert!(r.seq() >= next, "record {} after {}", r.seq(), next - 1);
        gaps += r.seq() - next;
        next = r.seq() + 1;
        received += 1;
    };
    loop {
        // Read the flag before draining: once it is set, every push is visible, so
        // the drain that follows empties the ring for good.
        let finished = done.load(Ordering::Acquire);
        let mut any = false;
        while let Some(r) = c.pop() {
            check(r);
            any = true;
        }
        if finished {
            break;
        }
        if !any {
            std::thread::yield_now();
        }
    }
    let (refused, dropped, pushed) = producer.join().expect("producer");
    let trailing = n - next; // refused after the last record received
    assert_eq!(refused, dropped, "every refusal counted once");
    assert_eq!(received, pushed, "every record pushed was received");
    assert_eq!(received + dropped, n);
    assert_eq!(
        gaps + trailing,
        dropped,
        "the missing records are the dropped ones"
    );
    assert!(
        received >= capacity as u64,
        "the first `capacity` always fit"
    );
    assert_eq!(c.dropped(), dropped);
    eprintln!(
        "ring stress, {} B records, capacity {capacity}: {received} received, {dropped} dropped",
        std::mem::size_of::<R>()
    );
}

#[test]
fn ring_two_thread_stress_small_records() {
    let how = Pushing {
        by_ref: false,
        yield_when_full: true,
    };
    ring_stress::<Small>(1000, 1_000_000, how);
}

#[test]
fn ring_two_thread_stress_small_records_flat_out() {
    let how = Pushing {
        by_ref: true,
        yield_when_full: false,
    };
    ring_stress::<Small>(7, 1_000_000, how);
}

#[test]
fn ring_two_thread_stress_4kb_records() {
    assert_eq!(std::mem::size_of::<Big>(), 4096);
    let how = Pushing {
        by_ref: true,
        yield_when_full: true,
    };
    ring_stress::<Big>(100, 1_000_000, how);
}

#[test]
fn ring_two_thread_stress_4kb_records_by_value() {
    let how = Pushing {
        by_ref: false,
        yield_when_full: false,
    };
    ring_stress::<Big>(64, 200_000, how);
}

// ---------------------------------------------------------------------------------
// Cell
// ---------------------------------------------------------------------------------

/// Every field equals the counter that wrote it (a bool and a float too: types with
/// invalid bit patterns or NaN-sensitive comparisons).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Command {
    a: u64,
    b: [u32; 7],
    even: bool,
    x: f64,
    c: u16,
}

impl Command {
    fn of(k: u64) -> Self {
        Self {
            a: k,
            b: [k as u32; 7],
            even: k.is_multiple_of(2),
            x: k as f64,
            c: k as u16,
        }
    }
}

#[test]
fn cell_readers_see_whole_values_and_versions_never_go_back() {
    const STORES: u64 = 200_000;
    const READERS: usize = 2;
    let mut writers = Vec::new();
    let mut readers = Vec::new();
    for _ in 0..READERS {
        let (w, r) = latest_cell(Command::of(0));
        writers.push(w);
        readers.push(r);
    }
    let writer = std::thread::spawn(move || {
        for k in 1..=STORES {
            for w in &mut writers {
                w.store(Command::of(k));
            }
        }
    });
    let handles: Vec<_> = readers
        .into_iter()
        .map(|mut r| {
            std::thread::spawn(move || {
                let mut last = 0u64;
                let mut loads = 0u64;
                let mut distinct = 0u64;
                // Bounded: the writer finishes, and its last store is visible to the
                // next load after it.
                while last < STORES {
                    let (value, version) = r.load();
                    assert_eq!(value, Command::of(version), "torn or mismatched value");
                    assert!(version >= last, "version went back: {version} < {last}");
                    if version > last {
                        distinct += 1;
                    }
                    last = version;
                    loads += 1;
                    if loads.is_multiple_of(64) {
                        std::thread::yield_now();
                    }
                }
                (loads, distinct)
            })
        })
        .collect();
    writer.join().expect("writer");
    for h in handles {
        let (loads, distinct) = h.join().expect("reader");
        assert!(distinct >= 1);
        eprintln!("cell reader: {loads} loads, {distinct} distinct versions");
    }
}

// ---------------------------------------------------------------------------------
// Timer
// ---------------------------------------------------------------------------------

#[test]
fn timer_200_ticks_at_1_ms_stay_on_the_grid() {
    let period = 1_000_000;
    let mut timer = PeriodicTimer::new(period).expect("period");
    let start = timer.start_ns();
    let mut prev = 0u64;
    let mut missed = 0u64;
    let mut worst = 0u64;
    for _ in 0..200 {
        let tick = timer.wait();
        assert!(tick.index > prev);
        assert_eq!(tick.index, prev + tick.missed + 1);
        assert_eq!(tick.deadline_ns, start + tick.index * period);
        assert!(tick.woke_ns >= tick.deadline_ns, "lateness >= 0");
        assert_eq!(tick.lateness_ns, tick.woke_ns - tick.deadline_ns);
        prev = tick.index;
        missed += tick.missed;
        worst = worst.max(tick.lateness_ns);
    }
    let elapsed = now_ns() - start;
    assert!(elapsed >= 200 * period, "elapsed {elapsed} ns");
    assert_eq!(prev, 200 + missed);
    eprintln!(
        "timer: 200 ticks in {:.1} ms, {missed} missed, worst lateness {worst} ns",
        elapsed as f64 * 1e-6
    );
}

#[test]
fn timer_an_overrun_is_reported_as_missed_deadlines_and_keeps_phase() {
    let period = 1_000_000;
    let mut timer = PeriodicTimer::new(period).expect("period");
    let mut stats = CycleStats::new(period, 200_000);
    let first = timer.wait();
    // A cycle that takes 3.5 periods.
    std::thread::sleep(Duration::from_nanos(7 * period / 2));
    let end = now_ns();
    stats.record(&first, end);
    let second = timer.wait();
    stats.record(&second, now_ns());
    // At least deadlines first+1 ..= first+3 passed during the sleep.
    assert!(second.missed >= 3, "{second:?}");
    assert_eq!(second.index, first.index + second.missed + 1);
    assert_eq!(
        second.deadline_ns,
        timer.start_ns() + second.index * period,
        "phase kept"
    );
    assert!(
        second.deadline_ns >= end,
        "no deadline that had passed is run"
    );
    assert_eq!(
        stats.overruns(),
        1,
        "the long cycle ended after the next deadline"
    );
    assert_eq!(stats.missed_deadlines(), second.missed);
    assert_eq!(stats.cycles(), 2);
    assert!(stats.worst_compute_ns() >= 7 * period / 2);
}

#[test]
fn timer_restart_moves_the_phase() {
    let mut timer = PeriodicTimer::new(100_000).expect("period");
    std::thread::sleep(Duration::from_millis(2));
    timer.restart();
    let tick = timer.wait();
    // Restarted just before: the first deadline is deadline 1 unless this thread was
    // descheduled between the restart and the wait.
    assert_eq!(tick.index, tick.missed + 1);
    assert!(tick.woke_ns >= tick.deadline_ns);
}

// ---------------------------------------------------------------------------------
// Scheduling
// ---------------------------------------------------------------------------------

#[test]
fn sched_nothing_requested_gives_no_warnings() {
    let report = apply_to_current_thread(&RtSettings::default()).expect("valid");
    assert_eq!(report.warnings().count(), 0);
    assert!(report.all_applied());
    assert_eq!(report.scheduler, RtOutcome::NotRequested);
    assert_eq!(report.affinity, RtOutcome::NotRequested);
    assert_eq!(report.memory_lock, RtOutcome::NotRequested);
}

/// A field of `/proc/thread-self/stat` (1-based, as in proc(5)).
fn thread_stat_field(n: usize) -> Option<i64> {
    let stat = std::fs::read_to_string("/proc/thread-self/stat").ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')')? + 2..];
    rest.split(' ').nth(n - 3)?.parse().ok()
}

#[test]
fn sched_fifo_80_is_applied_or_warned_once() {
    // On a thread of its own, which ends with the test (the policy does not leak).
    let settings = RtSettings {
        priority: Some(80),
        ..RtSettings::default()
    };
    let (report, policy, rt_priority) = std::thread::spawn(move || {
        let report = apply_to_current_thread(&settings).expect("valid");
        (report, thread_stat_field(41), thread_stat_field(40))
    })
    .join()
    .expect("thread");
    let warnings: Vec<String> = report.warnings().collect();
    match report.scheduler {
        RtOutcome::Applied => {
            assert!(warnings.is_empty());
            if let (Some(policy), Some(prio)) = (policy, rt_priority) {
                assert_eq!((policy, prio), (i64::from(libc::SCHED_FIFO), 80));
            }
            eprintln!("SCHED_FIFO 80: applied");
        }
        RtOutcome::Refused { errno } => {
            assert_eq!(warnings.len(), 1, "{warnings:?}");
            assert!(warnings[0].starts_with("SCHED_FIFO priority 80 not "));
            eprintln!("SCHED_FIFO 80: refused (errno {errno}): {}", warnings[0]);
        }
        RtOutcome::NotRequested => panic!("requested"),
    }
}

#[test]
fn sched_pinning_to_cpu_0_is_applied_or_warned_once() {
    let settings = RtSettings {
        cpu: Some(0),
        ..RtSettings::default()
    };
    let report = std::thread::spawn(move || apply_to_current_thread(&settings).expect("valid"))
        .join()
        .expect("thread");
    let warnings: Vec<String> = report.warnings().collect();
    match report.affinity {
        RtOutcome::Applied => assert!(warnings.is_empty()),
        RtOutcome::Refused { .. } => assert_eq!(warnings.len(), 1, "{warnings:?}"),
        RtOutcome::NotRequested => panic!("requested"),
    }
    eprintln!("pin to CPU 0: {:?} {warnings:?}", report.affinity);
}

#[test]
fn sched_invalid_priority_or_cpu_is_an_error() {
    for priority in [0, 100] {
        let settings = RtSettings {
            priority: Some(priority),
            ..RtSettings::default()
        };
        assert_eq!(
            apply_to_current_thread(&settings),
            Err(RtError::Priority { priority })
        );
    }
    let settings = RtSettings {
        cpu: Some(1 << 20),
        ..RtSettings::default()
    };
    assert!(matches!(
        apply_to_current_thread(&settings),
        Err(RtError::Cpu { cpu, .. }) if cpu == 1 << 20
    ));
    // Nothing was applied before the error: a valid part of the request is not half
    // done.
    let settings = RtSettings {
        priority: Some(0),
        cpu: Some(0),
        lock_memory: true,
    };
    assert!(apply_to_current_thread(&settings).is_err());
}

/// Set in the child process of `sched_lock_memory_in_a_child_process`.
const LOCK_CHILD_ENV: &str = "VF_RT_TEST_LOCK_MEMORY_CHILD";

/// `mlockall` is process-wide and `MCL_FUTURE` outlives the test, so it runs in a
/// child process (this test binary again, running only `sched_lock_memory_child`).
#[test]
fn sched_lock_memory_in_a_child_process() {
    let exe = std::env::current_exe().expect("test binary path");
    let out = std::process::Command::new(exe)
        .args([
            "sched_lock_memory_child",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(LOCK_CHILD_ENV, "1")
        .output()
        .expect("child runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "child failed:\n{stdout}\n{stderr}");
    // The harness prints "test <name> ... " on the same line before the outcome.
    let outcome = stdout
        .lines()
        .find_map(|l| l.split_once("lock_memory: ").map(|(_, o)| o))
        .unwrap_or_else(|| panic!("no outcome line in:\n{stdout}"));
    assert!(
        outcome == "applied" || outcome.starts_with("refused: locking memory (mlockall) not "),
        "{outcome}"
    );
    eprintln!("lock_memory: {outcome}");
}

#[test]
fn sched_lock_memory_child() {
    if std::env::var_os(LOCK_CHILD_ENV).is_none() {
        return; // only meaningful in the child process
    }
    let settings = RtSettings {
        lock_memory: true,
        ..RtSettings::default()
    };
    let report = apply_to_current_thread(&settings).expect("valid");
    let warnings: Vec<String> = report.warnings().collect();
    match report.memory_lock {
        RtOutcome::Applied => {
            assert!(warnings.is_empty());
            println!("lock_memory: applied");
        }
        RtOutcome::Refused { .. } => {
            assert_eq!(warnings.len(), 1, "{warnings:?}");
            println!("lock_memory: refused: {}", warnings[0]);
        }
        RtOutcome::NotRequested => panic!("requested"),
    }
}

// ---------------------------------------------------------------------------------
// Histogram
// ---------------------------------------------------------------------------------

/// Log-uniform samples from 0 to about 4 s (ns), with a few exact zeros and bin
/// edges.
fn samples(seed: u64, n: usize) -> Vec<u64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| match i % 50 {
            0 => 0,
            1 => LatenessHistogram::bin_lower_edge_ns(rng.random_range(0..32)),
            _ => {
                let e: f64 = rng.random_range(0.0..32.0);
                (2f64.powf(e) - 1.0) as u64
            }
        })
        .collect()
}

#[test]
fn histogram_quantiles_match_a_sort() {
    for (seed, n) in [(1, 1), (2, 7), (3, 1000), (4, 20_000)] {
        let xs = samples(seed, n);
        let mut h = LatenessHistogram::new();
        for x in &xs {
            h.record(*x);
        }
        let mut sorted = xs.clone();
        sorted.sort_unstable();
        assert_eq!(h.count(), n as u64);
        assert_eq!(h.max_ns(), *sorted.last().expect("n > 0"));
        assert_eq!(h.bins().iter().sum::<u64>(), n as u64);
        for q in [
            0.0, 0.001, 0.01, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 0.999, 1.0,
        ] {
            let rank = ((q * n as f64).ceil() as usize).clamp(1, n);
            let truth = sorted[rank - 1];
            let bin = LatenessHistogram::bin_index(truth);
            let got = h.quantile_ns(q).expect("non-empty");
            assert!(
                LatenessHistogram::bin_lower_edge_ns(bin) <= truth
                    && truth <= got
                    && got <= LatenessHistogram::bin_upper_edge_ns(bin),
                "q {q}: truth {truth} (bin {bin}), got {got}"
            );
            assert_eq!(
                got,
                LatenessHistogram::bin_upper_edge_ns(bin).min(h.max_ns()),
                "q {q}"
            );
        }
    }
}

#[test]
fn histogram_merge_equals_recording_both() {
    let a = samples(10, 5000);
    let b = samples(11, 3000);
    let mut ha = LatenessHistogram::new();
    let mut hb = LatenessHistogram::new();
    let mut both = LatenessHistogram::new();
    for x in &a {
        ha.record(*x);
        both.record(*x);
    }
    for x in &b {
        hb.record(*x);
        both.record(*x);
    }
    ha.merge(&hb);
    assert_eq!(ha, both);
    let mut empty = LatenessHistogram::new();
    empty.merge(&both);
    assert_eq!(empty, both);
}
