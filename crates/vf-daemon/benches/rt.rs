//! The control thread's per-cycle hand-offs: a push and a pop of an 8 KB record
//! through the SPSC ring (by value and in place), a store and a load of the
//! latest-value cell (16 B and 8 KB), and a histogram record. Single-threaded: this
//! measures the cost of the calls themselves (copies, atomics), not cross-core
//! cache-line transfers, which depend on the machine's topology.
//!
//! Copies dominate for 8 KB: `push_ref` + `pop_with` make one copy; `push` + `pop`
//! by value make several, and with an 8-byte-aligned record some of them can land on
//! the 4 KB-aliasing slow path of `memcpy` described in the ring's docs (the
//! `align(64)` case shows the difference).
//!
//! `cargo bench -p vf-daemon --bench rt`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use vf_daemon::rt::{CycleStats, LatenessHistogram, PeriodicTimer, latest_cell, spsc_ring};

/// 8 KB, the size of the daemon's largest record.
#[derive(Clone, Copy)]
#[repr(C)]
struct Record {
    index: u64,
    words: [u64; 1023],
}

/// The same, 64-byte aligned (see the ring's docs: copies between 32-byte-aligned
/// buffers avoid a 4 KB-aliasing slow path of `memcpy`).
#[derive(Clone, Copy)]
#[repr(C, align(64))]
struct AlignedRecord {
    index: u64,
    words: [u64; 1023],
}

fn ring(c: &mut Criterion) {
    let (mut producer, mut consumer) = spsc_ring::<Record>(64).expect("ring");
    let mut record = Record {
        index: 0,
        words: [3; 1023],
    };
    c.bench_function("ring push+pop 8 KB (by value)", |b| {
        b.iter(|| {
            record.index += 1;
            let _ = producer.push(black_box(record));
            black_box(consumer.pop())
        });
    });
    c.bench_function("ring push_ref+pop_with 8 KB (in place)", |b| {
        b.iter(|| {
            record.index += 1;
            let _ = producer.push_ref(black_box(&record));
            black_box(consumer.pop_with(|r| r.words[17] ^ r.index))
        });
    });
    let (mut producer, mut consumer) = spsc_ring::<AlignedRecord>(64).expect("ring");
    let mut aligned = AlignedRecord {
        index: 0,
        words: [3; 1023],
    };
    c.bench_function("ring push+pop 8 KB align(64) (by value)", |b| {
        b.iter(|| {
            aligned.index += 1;
            let _ = producer.push(black_box(aligned));
            black_box(consumer.pop())
        });
    });
    let (mut full, _keep) = spsc_ring::<Record>(1).expect("ring");
    let _ = full.push(record);
    c.bench_function("ring push refused (full) 8 KB", |b| {
        b.iter(|| black_box(full.push_ref(black_box(&record))));
    });
}

fn cell(c: &mut Criterion) {
    let (mut writer, mut reader) = latest_cell([0.0f64; 2]);
    let mut k = 0.0;
    c.bench_function("cell store+load 16 B", |b| {
        b.iter(|| {
            k += 1.0;
            writer.store(black_box([k, -k]));
            black_box(reader.load())
        });
    });
    c.bench_function("cell load 16 B (nothing new)", |b| {
        b.iter(|| black_box(reader.load()));
    });
    let (mut writer, mut reader) = latest_cell(Record {
        index: 0,
        words: [1; 1023],
    });
    let mut record = Record {
        index: 0,
        words: [5; 1023],
    };
    c.bench_function("cell store+latest 8 KB", |b| {
        b.iter(|| {
            record.index += 1;
            writer.store(black_box(record));
            let (r, version) = reader.latest();
            black_box(r.words[100] ^ version)
        });
    });
}

fn stats(c: &mut Criterion) {
    let mut hist = LatenessHistogram::new();
    let mut x = 12_345u64;
    c.bench_function("histogram record", |b| {
        b.iter(|| {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            hist.record(black_box(x >> 40));
        });
    });
    let mut timer = PeriodicTimer::new(1_000_000).expect("period");
    let tick = timer.wait();
    let mut cycle = CycleStats::new(timer.period_ns(), 50_000);
    c.bench_function("cycle stats record", |b| {
        b.iter(|| cycle.record(black_box(&tick), black_box(tick.woke_ns + 80_000)));
    });
}

criterion_group!(benches, ring, cell, stats);
criterion_main!(benches);
