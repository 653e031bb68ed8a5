//! Real-time primitives of the daemon `vfd`: the control thread's period, its
//! scheduling, and the lock-free hand-offs between it and the other threads.
//!
//! ```text
//!  IO thread ──store──► latest_cell (commands) ──load──► control thread
//!                                                         │  RtSettings applied (SCHED_FIFO, one CPU, mlockall)
//!                                                         │  PeriodicTimer::wait → Tick
//!                                                         │  one control step; CycleStats::record
//!                                                         ▼
//!                                     spsc_ring (fixed-size records) ──pop──► publisher thread
//! ```
//!
//! | piece | for |
//! |---|---|
//! | [`spsc_ring`] ([`Producer`], [`Consumer`]) | the control thread hands one `Copy` record per cycle (state, timing) to the publisher; refuses and counts when full |
//! | [`latest_cell`] ([`CellWriter`], [`CellReader`]) | the IO thread leaves the newest command; the control thread takes it at the start of a cycle, with a version to tell new from seen |
//! | [`PeriodicTimer`], [`Tick`], [`now_ns`] | the fixed period (1 to 4 kHz) on absolute `CLOCK_MONOTONIC` deadlines, with lateness and missed deadlines per tick |
//! | [`RtSettings`], [`apply_to_current_thread`], [`RtReport`], [`prefault_stack`] | `SCHED_FIFO`, CPU pinning and locked memory for the control thread, best effort, with one warning line per refusal |
//! | [`LatenessHistogram`], [`CycleStats`] | the loop's timing: overruns, late wake-ups, worst cases, log2 histograms |
//!
//! # Decisions
//!
//! * **The control thread never waits for another thread.** Everything it calls per
//!   cycle is wait-free: [`Producer::push`] (a full ring refuses the record and counts
//!   it), [`CellReader::load`] (a triple buffer: no retry loop a preempted writer
//!   could stretch), [`CycleStats::record`]. No call takes a lock, and the non-real-time
//!   side's calls ([`Consumer::pop`], [`CellWriter::store`]) are wait-free too.
//! * **Nothing allocates after construction.** The ring's slots and the cell's three
//!   slots are allocated once when they are created; the timer, the histograms and
//!   the statistics are plain `Copy` values. The integration test `rt_alloc` proves it
//!   with a counting global allocator over 10,000 iterations of every per-cycle call.
//! * **A queue for records, a cell for commands.** Records (state, timing) are a
//!   stream: losing one must be visible, so the ring counts what it drops. A command
//!   is a state: only the newest matters, so the cell overwrites.
//! * **A stall costs whole periods, not the phase**: the timer skips deadlines that
//!   are already past and reports them as [`Tick::missed`] (see [`timer`]).
//! * **Scheduling is best effort and reported** ([`sched`]): without privileges the
//!   daemon runs with the default scheduler and says so in one line per refusal;
//!   only a value no kernel accepts is an error ([`RtError`]).
//! * **`unsafe` only where it is needed**: the ring's and the cell's slots
//!   (`UnsafeCell`), and the libc calls of the timer and the scheduling; each of those
//!   files allows `unsafe_code` for itself, with a `SAFETY:` comment on every block.
//!   The unit tests, two-thread hand-overs of the ring and the cell included, pass
//!   under Miri (`cargo +nightly miri test -p vf-daemon --lib rt::`, with Stacked
//!   and Tree Borrows and several scheduling seeds).
//! * Linux only (`clock_nanosleep`, `pthread_setaffinity_np`, `mlockall`).
//!
//! # Example
//!
//! ```
//! use vf_daemon::rt::{CycleStats, PeriodicTimer, latest_cell, now_ns, spsc_ring};
//!
//! #[derive(Clone, Copy)]
//! struct Record { index: u64, lateness_ns: u64 }
//!
//! let (mut to_publisher, mut publisher) = spsc_ring::<Record>(1024)?;
//! let (mut io, mut commands) = latest_cell(0.0_f64);
//! let mut timer = PeriodicTimer::new(1_000_000)?; // 1 kHz
//! let mut stats = CycleStats::new(timer.period_ns(), 100_000);
//! io.store(0.25);
//! for _ in 0..3 {
//!     let tick = timer.wait();
//!     let (gain, _version) = commands.load();
//!     assert_eq!(gain, 0.25);
//!     // ... one control step ...
//!     let _ = to_publisher.push(Record { index: tick.index, lateness_ns: tick.lateness_ns });
//!     stats.record(&tick, now_ns());
//! }
//! assert_eq!(stats.cycles(), 3);
//! let mut last = 0;
//! while let Some(r) = publisher.pop() {
//!     assert!(r.index > last);
//!     last = r.index;
//! }
//! # Ok::<(), vf_daemon::rt::RtError>(())
//! ```

pub mod cell;
mod error;
pub mod histogram;
mod pad;
pub mod ring;
pub mod sched;
pub mod timer;

pub use cell::{CellReader, CellWriter, latest_cell};
pub use error::RtError;
pub use histogram::{CycleStats, HISTOGRAM_BINS, LatenessHistogram};
pub use ring::{Consumer, Full, Producer, spsc_ring};
pub use sched::{
    RtOutcome, RtReport, RtSettings, apply_to_current_thread, exclude_cpu_from_current_thread,
    prefault_stack,
};
pub use timer::{PeriodicTimer, Tick, now_ns};
