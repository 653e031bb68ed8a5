//! Zero heap allocation on the control thread's per-cycle calls of `vf_daemon::rt`,
//! proved with a counting global allocator (its own test binary: a binary has one
//! global allocator).
//!
//! The allocator counts per thread, so the other threads of a test (a consumer, a
//! writer) and the other tests running in parallel do not disturb the count. After
//! construction and one warm-up iteration, 10,000 iterations of every per-cycle call
//! must allocate nothing.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use vf_daemon::rt::{CycleStats, LatenessHistogram, PeriodicTimer, latest_cell, now_ns, spsc_ring};

use vf_testkit::alloc::{CountingAllocator, allocations};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const ITERATIONS: u64 = 10_000;

#[test]
fn the_allocator_counts() {
    let before = allocations();
    drop(std::hint::black_box(vec![1u8; 16]));
    assert_eq!(allocations() - before, 1);
}

/// An 8 KB record, the size of the daemon's largest.
#[derive(Clone, Copy)]
#[repr(C)]
struct Record {
    index: u64,
    words: [u64; 1023],
}

#[derive(Clone, Copy)]
struct Command {
    gain: f64,
    mode: Option<u8>,
}

#[test]
fn every_per_cycle_call_allocates_nothing_on_one_thread() {
    let (mut producer, mut consumer) = spsc_ring::<Record>(16).expect("ring");
    let (mut small_tx, mut small_rx) = spsc_ring::<u64>(3).expect("ring");
    let (mut writer, mut reader) = latest_cell(Command {
        gain: 0.0,
        mode: None,
    });
    let mut timer = PeriodicTimer::new(20_000).expect("period");
    let mut stats = CycleStats::new(timer.period_ns(), 10_000);
    let mut hist = LatenessHistogram::new();
    let mut record = Record {
        index: 0,
        words: [7; 1023],
    };
    let mut checksum = 0u64;

    let mut cycle = |k: u64, checksum: &mut u64| {
        let tick = timer.wait();
        writer.store(Command {
            gain: k as f64,
            mode: Some((k % 3) as u8),
        });
        let (command, version) = reader.load();
        let (lent, _) = reader.latest();
        let mode = u64::from(command.mode.unwrap_or(9));
        *checksum = checksum.wrapping_add(version ^ mode ^ command.gain as u64 ^ lent.gain as u64);
        record.index = k;
        record.words[(k % 1023) as usize] = tick.index;
        let _ = producer.push_ref(&record);
        let _ = producer.push(record);
        if let Some(r) = consumer.pop() {
            *checksum = checksum.wrapping_add(r.index);
        }
        if let Some(w) = consumer.pop_with(|r| r.words[(k % 1023) as usize]) {
            *checksum = checksum.wrapping_add(w);
        }
        // A ring that is full most of the time: refusals allocate nothing either.
        for _ in 0..4 {
            let _ = small_tx.push(k);
        }
        while let Some(x) = small_rx.pop() {
            *checksum = checksum.wrapping_add(x);
        }
        *checksum = checksum.wrapping_add(small_tx.dropped() + producer.len() as u64);
        hist.record(tick.lateness_ns);
        *checksum = checksum.wrapping_add(hist.quantile_ns(0.99).unwrap_or(0));
        stats.record(&tick, now_ns());
    };

    cycle(0, &mut checksum); // warm-up
    let before = allocations();
    for k in 1..=ITERATIONS {
        cycle(k, &mut checksum);
    }
    let allocated = allocations() - before;
    assert_eq!(
        allocated, 0,
        "{allocated} allocations in {ITERATIONS} cycles"
    );
    assert_eq!(stats.cycles(), ITERATIONS + 1);
    assert_eq!(small_tx.dropped(), ITERATIONS + 1, "3 of 4 pushes fit");
    std::hint::black_box(checksum);
}

#[test]
fn the_control_side_allocates_nothing_with_its_counterparts_running() {
    let (mut to_publisher, mut publisher) = spsc_ring::<Record>(64).expect("ring");
    let (mut io, mut commands) = latest_cell(0u64);
    let stop = Arc::new(AtomicBool::new(false));
    let stop_publisher = Arc::clone(&stop);
    let publisher = std::thread::spawn(move || {
        let mut received = 0u64;
        while !stop_publisher.load(Ordering::Acquire) {
            match publisher.pop() {
                Some(_) => received += 1,
                None => std::thread::yield_now(),
            }
        }
        received
    });
    let stop_io = Arc::clone(&stop);
    let io = std::thread::spawn(move || {
        let mut k = 0u64;
        while !stop_io.load(Ordering::Acquire) {
            k += 1;
            io.store(k);
            std::thread::yield_now();
        }
    });

    let mut timer = PeriodicTimer::new(20_000).expect("period");
    let mut stats = CycleStats::new(timer.period_ns(), 10_000);
    let mut record = Record {
        index: 0,
        words: [0; 1023],
    };
    let mut cycle = |record: &mut Record| {
        let tick = timer.wait();
        let (command, _version) = commands.load();
        record.index = tick.index;
        record.words[0] = command;
        let _ = to_publisher.push_ref(record);
        stats.record(&tick, now_ns());
    };
    cycle(&mut record);
    let before = allocations();
    for _ in 0..ITERATIONS {
        cycle(&mut record);
    }
    let allocated = allocations() - before;
    stop.store(true, Ordering::Release);
    let received = publisher.join().expect("publisher");
    io.join().expect("io");
    assert_eq!(
        allocated, 0,
        "{allocated} allocations in {ITERATIONS} cycles"
    );
    assert!(received + to_publisher.dropped() <= ITERATIONS + 1);
}
