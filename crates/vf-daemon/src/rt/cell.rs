//! [`latest_cell`]: a wait-free latest-value cell (a triple buffer) with one
//! [`CellWriter`] and one [`CellReader`].
//!
//! The IO thread stores the newest command (a setpoint, a mode request) and the
//! control thread loads whatever is newest at the start of its cycle; values in
//! between are overwritten, never queued. Each value carries a version (the number of
//! stores so far, 0 for the initial value) so the reader can tell a new value from
//! one it has seen.
//!
//! # Decisions
//!
//! * **A triple buffer, not a seqlock.** Three slots: the writer owns one (the back),
//!   the reader owns one (the front), and the third (the middle) is named by one
//!   atomic byte together with a "fresh" bit. A store writes the back slot and swaps
//!   it with the middle; a load, if the fresh bit is set, swaps its front with the
//!   middle. Both sides finish in a bounded number of steps (**wait-free on both
//!   sides**), and neither can make the other wait. A seqlock's reader retries while
//!   a write is in progress, which is the wrong way round here: the reader is the
//!   real-time control thread and the writer is a non-real-time thread that can be
//!   preempted in the middle of a write, so the control thread could spin for as long
//!   as the IO thread is off its CPU.
//! * **Sound for every `T: Copy`.** A slot is never read while it is written (each
//!   slot has one owner at a time), so a torn value cannot exist, and no `T` is
//!   assembled from bytes. A seqlock that copies a possibly torn `T` and discards it
//!   after a version check is undefined behaviour for types with invalid bit patterns
//!   (`bool`, enums, `char`, references) and, with plain (non-atomic) reads, a data
//!   race for every type; making it sound needs atomic word copies and a marker trait
//!   for padding-free plain data. The triple buffer needs neither.
//! * **One writer, one reader**, enforced by the types: neither half is `Clone`, and
//!   [`CellWriter::store`] and [`CellReader::load`] take `&mut self`. A value that
//!   several threads read gets one cell per reader (the writer stores into each); the
//!   cost is one copy of `T` per extra reader. Several writers are not supported:
//!   serializing them would need a lock, and the cell is for one source of commands.
//! * **Versions never go backwards** for the reader: the middle slot is always the
//!   newest stored, and the reader only ever trades its front for it.
//! * Memory: three slots of `T` plus its version, each on its own cache lines (so the
//!   writer's and the reader's slots never share a line), allocated once in
//!   [`latest_cell`]. A store copies `T` once into the back slot; a load returns a copy
//!   ([`CellReader::load`]) or lends the front slot in place ([`CellReader::latest`]).
#![allow(unsafe_code)]

use std::cell::UnsafeCell;
use std::fmt;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use super::pad::CachePadded;

/// The bits of the middle word that name the slot.
const INDEX_MASK: u8 = 0b011;
/// Set by a store, cleared by the load that takes the middle slot.
const FRESH: u8 = 0b100;

/// A value and the number of stores that produced it.
#[derive(Clone, Copy)]
struct Slot<T> {
    value: T,
    version: u64,
}

/// The state both halves share.
struct Shared<T> {
    /// The middle slot's index (bits 0-1) and [`FRESH`].
    middle: CachePadded<AtomicU8>,
    slots: [CachePadded<UnsafeCell<Slot<T>>>; 3],
}

// SAFETY: each slot has exactly one owner at any time: the writer's back slot, the
// reader's front slot, or the middle slot (accessed by no one until an atomic swap
// hands it to one side). Ownership changes only through `swap(AcqRel)` on `middle`:
// the Release half publishes what the giver wrote (the writer) or orders what it read
// (the reader) before the taker's Acquire half. Neither half is `Clone` and both
// access slots through `&mut self`, so no slot is accessed by two threads at once.
// `T: Send` because values move from the writer's thread to the reader's.
unsafe impl<T: Copy + Send> Sync for Shared<T> {}

/// Creates a cell holding `initial` (version 0) and returns its two halves.
///
/// Allocates the three slots once; the halves never allocate. (The slots are built on
/// the stack before they move to the heap: for values of more than a few hundred KB,
/// send a smaller handle instead.)
pub fn latest_cell<T: Copy + Send>(initial: T) -> (CellWriter<T>, CellReader<T>) {
    let slot = || {
        CachePadded(UnsafeCell::new(Slot {
            value: initial,
            version: 0,
        }))
    };
    let shared = Arc::new(Shared {
        middle: CachePadded(AtomicU8::new(1)),
        slots: [slot(), slot(), slot()],
    });
    let writer = CellWriter {
        shared: Arc::clone(&shared),
        back: 0,
        version: 0,
    };
    let reader = CellReader { shared, front: 2 };
    (writer, reader)
}

/// The writing half of a [`latest_cell`]. `Send`, not `Clone`.
pub struct CellWriter<T> {
    shared: Arc<Shared<T>>,
    /// The slot this half owns.
    back: u8,
    /// Stores so far.
    version: u64,
}

impl<T: Copy + Send> CellWriter<T> {
    /// Makes `value` the newest value, with version [`version`](Self::version) + 1.
    /// Wait-free (one copy of `T`, one atomic swap); never allocates.
    #[inline]
    pub fn store(&mut self, value: T) {
        self.version += 1;
        let slot = self.shared.slots[usize::from(self.back)].get();
        // SAFETY: the back slot is owned by this half alone (see `Shared`'s Sync
        // impl), so this write is exclusive; the pointer is valid and aligned.
        unsafe {
            slot.write(Slot {
                value,
                version: self.version,
            });
        }
        // Release: the write above is visible to the reader that takes this slot.
        // Acquire: the reader's last read of the slot we get back happened before.
        let prev = self.shared.middle.swap(self.back | FRESH, Ordering::AcqRel);
        self.back = prev & INDEX_MASK;
    }

    /// Stores so far (the version of the newest value; 0 if none).
    pub fn version(&self) -> u64 {
        self.version
    }
}

impl<T> fmt::Debug for CellWriter<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CellWriter")
            .field("version", &self.version)
            .finish_non_exhaustive()
    }
}

/// The reading half of a [`latest_cell`]. `Send`, not `Clone` (one cell per reader).
pub struct CellReader<T> {
    shared: Arc<Shared<T>>,
    /// The slot this half owns.
    front: u8,
}

impl<T: Copy + Send> CellReader<T> {
    /// The newest value and its version (0: the initial value, never stored). Versions
    /// returned by successive calls never decrease. Wait-free; never allocates.
    #[inline]
    pub fn load(&mut self) -> (T, u64) {
        let (value, version) = self.latest();
        (*value, version)
    }

    /// As [`load`](Self::load), but lends the value in place instead of copying it.
    #[inline]
    pub fn latest(&mut self) -> (&T, u64) {
        // Relaxed: a stale "not fresh" only delays the new value to the next call; the
        // swap below is what synchronizes.
        if self.shared.middle.load(Ordering::Relaxed) & FRESH != 0 {
            // Acquire: the writer's write of the slot we take happened before.
            // Release: our reads of the slot we give back happen before its next write.
            let prev = self.shared.middle.swap(self.front, Ordering::AcqRel);
            self.front = prev & INDEX_MASK;
        }
        let slot = self.shared.slots[usize::from(self.front)].get();
        // SAFETY: the front slot is owned by this half alone, and stays so while the
        // returned reference lives (it borrows `self` mutably, so no swap can happen);
        // every slot holds an initialized `Slot<T>` from construction on.
        let slot = unsafe { &*slot };
        (&slot.value, slot.version)
    }

    /// Whether a value newer than the last one loaded is waiting.
    pub fn has_new(&self) -> bool {
        self.shared.middle.load(Ordering::Relaxed) & FRESH != 0
    }
}

impl<T> fmt::Debug for CellReader<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CellReader").finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_initial_value_has_version_zero_and_stores_count_up() {
        let (mut w, mut r) = latest_cell(7u32);
        assert_eq!(r.load(), (7, 0));
        assert!(!r.has_new());
        w.store(8);
        assert!(r.has_new());
        w.store(9);
        assert_eq!(w.version(), 2);
        assert_eq!(r.load(), (9, 2));
        assert_eq!(r.load(), (9, 2), "a second load sees the same value");
        w.store(10);
        assert_eq!(r.latest(), (&10, 3));
    }

    /// Small enough for Miri (`cargo +nightly miri test -p vf-daemon --lib rt::`).
    #[test]
    fn a_reader_under_a_writer_sees_whole_values_in_order() {
        const N: u64 = 2_000;
        let (mut w, mut r) = latest_cell([0u64; 4]);
        let writer = std::thread::spawn(move || {
            for k in 1..=N {
                w.store([k; 4]);
            }
        });
        let mut last = 0;
        while last < N {
            let (v, version) = r.load();
            assert_eq!(v, [version; 4]);
            assert!(version >= last);
            last = version;
            std::thread::yield_now();
        }
        writer.join().expect("writer");
    }

    #[test]
    fn types_with_invalid_bit_patterns_are_fine() {
        #[derive(Clone, Copy, Debug, PartialEq)]
        enum Mode {
            Hold,
            Follow(bool),
        }
        let (mut w, mut r) = latest_cell(Mode::Hold);
        for k in 0..100u32 {
            w.store(Mode::Follow(k.is_multiple_of(2)));
        }
        assert_eq!(r.load(), (Mode::Follow(false), 100));
    }
}
