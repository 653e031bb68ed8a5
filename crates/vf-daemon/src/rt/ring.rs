//! [`spsc_ring`]: a bounded lock-free single-producer single-consumer ring of `Copy`
//! records, split into a [`Producer`] and a [`Consumer`].
//!
//! The control thread is the producer: it hands one fixed-size record per cycle to
//! the publisher thread (the consumer) and never waits for it. When the publisher
//! falls behind and the ring is full, the new record is refused (not written) and
//! counted, so the daemon can report how many records were lost.
//!
//! # Decisions
//!
//! * **Any capacity ≥ 1, exactly.** The positions are two `u64` counters (records
//!   pushed, records popped) that never wrap in practice (2⁶⁴ records at 4 kHz is
//!   146 million years); each side also keeps its slot index locally and wraps it at
//!   the capacity with a compare, so there is no division and no rounding up to a
//!   power of two: a ring of 1000 holds 1000 records. Full is `pushed - popped ==
//!   capacity`, empty is `pushed == popped`; every slot is usable.
//! * **Refuse the newest when full** (rather than overwrite the oldest): overwriting
//!   would let the producer write a slot the consumer may be reading, which needs a
//!   per-slot sequence and a retry on the consumer side. Refusing keeps both sides
//!   single-owner per slot and the lost records contiguous at the end of a stall.
//!   [`Full`] is returned and the shared dropped counter (readable from both sides)
//!   goes up by one.
//! * **Slots are `UnsafeCell<MaybeUninit<T>>`, allocated once** in [`spsc_ring`];
//!   `T: Copy`, so nothing is ever dropped in a slot. [`Producer::push_ref`] copies
//!   from the caller's record straight into the slot (one `memcpy`, no temporary on
//!   the stack, for ~8 KB records); [`Producer::push`] writes its argument through
//!   the slot pointer. [`Consumer::pop_with`] lends the record in place (for a
//!   publisher that serializes it), [`Consumer::pop`] returns it by value.
//! * **Slots on 64-byte boundaries** (each slot's size rounds up to a multiple of
//!   64): the producer writing one slot and the consumer reading the next never
//!   share a cache line, and a copy between a slot and a 32-byte-aligned record
//!   avoids a 4 KB-aliasing slow path of `memcpy`: on an AMD EPYC with glibc 2.36 an
//!   8 KB copy takes about 4.8 µs instead of 0.16 µs when `dst - src` is 1 to 31
//!   bytes modulo 4096, which an 8-byte-aligned record next to slots 16 bytes into a
//!   page can hit on every copy. Declaring large records `#[repr(C, align(64))]`
//!   makes every copy through the ring aligned. The cost is memory for small
//!   records: a ring of `u64` takes 64 bytes per record.
//! * **Acquire/Release on the counters only.** The producer publishes a slot with a
//!   `Release` store of `pushed` after writing it; the consumer reads `pushed` with
//!   `Acquire` before reading the slot, and releases the slot with a `Release` store
//!   of `popped`, which the producer reads with `Acquire` before reusing it. Each side
//!   caches the other's counter and reloads it only when the ring looks full (or
//!   empty), so a push or pop usually touches no cache line the other side writes.
//! * **Cache-line padding** (128 bytes) of `pushed`, `popped` and the dropped counter,
//!   so the two threads never write the same line.
//! * The producer and consumer are `Send` and not `Clone`; `push` and `pop` take
//!   `&mut self`, so "single producer, single consumer" is enforced by the types.
#![allow(unsafe_code)]

use std::cell::UnsafeCell;
use std::fmt;
use std::mem::MaybeUninit;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use super::RtError;
use super::pad::CachePadded;

/// The ring was full: the record was not written and the dropped counter went up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("ring full: record dropped")]
pub struct Full;

/// The state both halves share.
struct SpscRing<T> {
    /// Records pushed so far (written by the producer only).
    pushed: CachePadded<AtomicU64>,
    /// Records popped so far (written by the consumer only).
    popped: CachePadded<AtomicU64>,
    /// Records refused because the ring was full (written by the producer only).
    dropped: CachePadded<AtomicU64>,
    /// The slots; slot `i` holds record number `n` with `n % capacity == i`.
    slots: Box<[Slot<T>]>,
}

/// One record's place, on a 64-byte boundary (see the module docs).
#[repr(C, align(64))]
struct Slot<T>(UnsafeCell<MaybeUninit<T>>);

// SAFETY: the slots are the only non-`Sync` part. Slot `n % capacity` is written only
// by the single `Producer` while `popped <= n < popped + capacity` and `n >= pushed`
// (not yet published), and read only by the single `Consumer` while
// `popped <= n < pushed` (published, not yet released); the Release/Acquire pairs on
// `pushed` and `popped` order each write before the read and each read before the
// next write of that slot. Neither half is `Clone`, and their slot accesses take
// `&mut self`, so no two threads access one slot at once. `T: Send` because records
// move from the producer's thread to the consumer's.
unsafe impl<T: Copy + Send> Sync for SpscRing<T> {}

/// Creates a ring of `capacity` records and returns its two halves.
///
/// Allocates `capacity * size_of::<T>()` bytes once; the halves never allocate.
///
/// # Errors
/// [`RtError::Capacity`] if `capacity` is 0 or the slots would exceed `isize::MAX`
/// bytes. (A capacity that fits but cannot be allocated aborts, as every Rust
/// allocation does.)
pub fn spsc_ring<T: Copy + Send>(capacity: usize) -> Result<(Producer<T>, Consumer<T>), RtError> {
    let record_bytes = std::mem::size_of::<T>();
    let too_big = capacity
        .checked_mul(std::mem::size_of::<Slot<T>>())
        .is_none_or(|b| b > isize::MAX as usize);
    if capacity == 0 || too_big {
        return Err(RtError::Capacity {
            capacity,
            record_bytes,
        });
    }
    let slots: Box<[Slot<T>]> = (0..capacity)
        .map(|_| Slot(UnsafeCell::new(MaybeUninit::uninit())))
        .collect();
    let ring = Arc::new(SpscRing {
        pushed: CachePadded(AtomicU64::new(0)),
        popped: CachePadded(AtomicU64::new(0)),
        dropped: CachePadded(AtomicU64::new(0)),
        slots,
    });
    let cap = capacity as u64;
    let producer = Producer {
        ring: Arc::clone(&ring),
        capacity,
        capacity_u64: cap,
        pushed: 0,
        slot: 0,
        popped_seen: 0,
    };
    let consumer = Consumer {
        ring,
        capacity,
        popped: 0,
        slot: 0,
        pushed_seen: 0,
    };
    Ok((producer, consumer))
}

/// The writing half of a ring (the control thread's). `Send`, not `Clone`.
pub struct Producer<T> {
    ring: Arc<SpscRing<T>>,
    capacity: usize,
    capacity_u64: u64,
    /// Mirror of `ring.pushed` (this half is its only writer).
    pushed: u64,
    /// `pushed % capacity`.
    slot: usize,
    /// The last value of `ring.popped` read.
    popped_seen: u64,
}

impl<T: Copy + Send> Producer<T> {
    /// Appends `value`; never blocks, never allocates.
    ///
    /// # Errors
    /// [`Full`] if the ring holds `capacity` records: `value` is not written and the
    /// dropped counter goes up by one.
    #[inline]
    pub fn push(&mut self, value: T) -> Result<(), Full> {
        let slot = self.claim()?;
        // SAFETY: `claim` returned the slot of record `pushed`, which the consumer has
        // released (or never held) and which is not published yet, so this half has
        // exclusive access to it; the pointer is valid and aligned for `T`
        // (`MaybeUninit<T>` has `T`'s layout).
        unsafe { slot.write(value) };
        self.publish();
        Ok(())
    }

    /// Appends a copy of `*value`, copied straight into the slot (no temporary on the
    /// stack: for large records). Never blocks, never allocates.
    ///
    /// # Errors
    /// [`Full`], as for [`push`](Self::push).
    #[inline]
    pub fn push_ref(&mut self, value: &T) -> Result<(), Full> {
        let slot = self.claim()?;
        // SAFETY: as in `push`, this half has exclusive access to the slot; `value` is
        // a valid `T` behind a shared reference and cannot overlap the slot, which no
        // reference points into while it is unpublished; `T: Copy`, so a bitwise
        // copy is a valid copy.
        unsafe { std::ptr::copy_nonoverlapping(std::ptr::from_ref(value), slot, 1) };
        self.publish();
        Ok(())
    }

    /// The slot of the next record, or [`Full`] (after counting the drop).
    #[inline]
    fn claim(&mut self) -> Result<*mut T, Full> {
        if self.pushed - self.popped_seen == self.capacity_u64 {
            // Acquire: the consumer's reads of the slots it released happened before.
            self.popped_seen = self.ring.popped.load(Ordering::Acquire);
            if self.pushed - self.popped_seen == self.capacity_u64 {
                // This half is the counter's only writer: no read-modify-write needed.
                let d = self.ring.dropped.load(Ordering::Relaxed);
                self.ring
                    .dropped
                    .store(d.wrapping_add(1), Ordering::Relaxed);
                return Err(Full);
            }
        }
        Ok(self.ring.slots[self.slot].0.get().cast::<T>())
    }

    /// Publishes the record just written.
    #[inline]
    fn publish(&mut self) {
        self.pushed += 1;
        self.slot += 1;
        if self.slot == self.capacity {
            self.slot = 0;
        }
        // Release: the slot's contents are visible to whoever acquires this value.
        self.ring.pushed.store(self.pushed, Ordering::Release);
    }

    /// Records in the ring now (the consumer may be popping concurrently, so this is
    /// an upper bound by the time it returns).
    pub fn len(&self) -> usize {
        let popped = self.ring.popped.load(Ordering::Acquire);
        // At most `capacity`, so the conversion cannot truncate.
        (self.pushed - popped) as usize
    }

    /// Whether the ring is empty now (see [`len`](Self::len)).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The fixed number of records the ring holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Records pushed successfully since the ring was created.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// Records refused because the ring was full, since it was created.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }
}

impl<T> fmt::Debug for Producer<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Producer")
            .field("capacity", &self.capacity)
            .field("pushed", &self.pushed)
            .field("dropped", &self.ring.dropped.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

/// The reading half of a ring (the publisher thread's). `Send`, not `Clone`.
pub struct Consumer<T> {
    ring: Arc<SpscRing<T>>,
    capacity: usize,
    /// Mirror of `ring.popped` (this half is its only writer).
    popped: u64,
    /// `popped % capacity`.
    slot: usize,
    /// The last value of `ring.pushed` read.
    pushed_seen: u64,
}

impl<T: Copy + Send> Consumer<T> {
    /// Removes and returns the oldest record, or `None` if the ring is empty. Never
    /// blocks, never allocates.
    #[inline]
    pub fn pop(&mut self) -> Option<T> {
        let slot = self.ready()?;
        // SAFETY: `ready` returned the slot of record `popped`, which the producer has
        // published (fully written, ordered by the Acquire load of `pushed`) and will
        // not write again until this half releases it, so the read is exclusive and
        // of an initialized `T`.
        let value = unsafe { slot.read() };
        self.release();
        Some(value)
    }

    /// Lends the oldest record in place to `f` and removes it after `f` returns; `None`
    /// (without calling `f`) if the ring is empty. For a consumer that serializes the
    /// record and need not copy it first. If `f` panics, the record stays in the ring.
    #[inline]
    pub fn pop_with<R>(&mut self, f: impl FnOnce(&T) -> R) -> Option<R> {
        let slot = self.ready()?;
        // SAFETY: as in `pop`, the slot holds an initialized `T` that the producer
        // does not write until `release`, which runs only after the borrow given to
        // `f` has ended (the reference cannot escape `f`: `R` does not borrow it).
        let out = f(unsafe { &*slot });
        self.release();
        Some(out)
    }

    /// The slot of the oldest unread record, or `None` if there is none.
    #[inline]
    fn ready(&mut self) -> Option<*const T> {
        if self.popped == self.pushed_seen {
            // Acquire: the producer's writes of the published slots happened before.
            self.pushed_seen = self.ring.pushed.load(Ordering::Acquire);
            if self.popped == self.pushed_seen {
                return None;
            }
        }
        Some(self.ring.slots[self.slot].0.get().cast::<T>().cast_const())
    }

    /// Gives the slot just read back to the producer.
    #[inline]
    fn release(&mut self) {
        self.popped += 1;
        self.slot += 1;
        if self.slot == self.capacity {
            self.slot = 0;
        }
        // Release: this half's read of the slot happened before the producer reuses it.
        self.ring.popped.store(self.popped, Ordering::Release);
    }

    /// Records in the ring now (the producer may be pushing concurrently, so this is
    /// a lower bound by the time it returns).
    pub fn len(&self) -> usize {
        let pushed = self.ring.pushed.load(Ordering::Acquire);
        // At most `capacity`, so the conversion cannot truncate.
        (pushed - self.popped) as usize
    }

    /// Whether the ring is empty now (see [`len`](Self::len)).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The fixed number of records the ring holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Records popped since the ring was created.
    pub fn popped(&self) -> u64 {
        self.popped
    }

    /// Records the producer could not push because the ring was full, since it was
    /// created.
    pub fn dropped(&self) -> u64 {
        self.ring.dropped.load(Ordering::Relaxed)
    }
}

impl<T> fmt::Debug for Consumer<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Consumer")
            .field("capacity", &self.capacity)
            .field("popped", &self.popped)
            .field("dropped", &self.ring.dropped.load(Ordering::Relaxed))
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_capacity_and_overflowing_capacity_are_refused() {
        assert_eq!(
            spsc_ring::<u64>(0).err(),
            Some(RtError::Capacity {
                capacity: 0,
                record_bytes: 8
            })
        );
        assert!(matches!(
            spsc_ring::<[u8; 4096]>(usize::MAX / 1024),
            Err(RtError::Capacity { .. })
        ));
    }

    #[test]
    fn a_capacity_that_is_not_a_power_of_two_is_kept_exactly() {
        let (mut p, mut c) = spsc_ring::<u32>(3).expect("ring");
        for round in 0..5u32 {
            for i in 0..3 {
                assert_eq!(p.push(round * 10 + i), Ok(()));
            }
            assert_eq!(p.push(99), Err(Full));
            assert_eq!(c.len(), 3);
            for i in 0..3 {
                assert_eq!(c.pop(), Some(round * 10 + i));
            }
            assert_eq!(c.pop(), None);
        }
        assert_eq!(p.dropped(), 5);
        assert_eq!(c.dropped(), 5);
        assert_eq!(p.pushed(), 15);
        assert_eq!(c.popped(), 15);
    }

    #[test]
    fn slots_are_on_64_byte_boundaries() {
        let (p, _c) = spsc_ring::<u8>(5).expect("ring");
        assert_eq!(std::mem::size_of::<Slot<u8>>(), 64);
        assert!(p.ring.slots.iter().all(|s| s.0.get().addr() % 64 == 0));
        assert_eq!(std::mem::size_of::<Slot<[u8; 8192]>>(), 8192);
    }

    #[test]
    fn pop_with_lends_the_record_in_place() {
        let (mut p, mut c) = spsc_ring::<[u64; 4]>(2).expect("ring");
        assert_eq!(c.pop_with(|r| r[0]), None);
        p.push_ref(&[1, 2, 3, 4]).expect("room");
        assert_eq!(c.pop_with(|r| r.iter().sum::<u64>()), Some(10));
        assert!(c.is_empty() && p.is_empty());
    }

    /// Small enough for Miri (`cargo +nightly miri test -p vf-daemon --lib rt::`),
    /// which checks the slot accesses for data races and undefined behaviour.
    #[test]
    fn two_threads_hand_over_every_record_or_count_it() {
        const N: u64 = 2_000;
        let (mut p, mut c) = spsc_ring::<[u64; 3]>(7).expect("ring");
        let producer = std::thread::spawn(move || {
            for k in 0..N {
                if p.push([k, !k, k.wrapping_mul(3)]).is_err() {
                    std::thread::yield_now();
                }
            }
            p
        });
        let mut next = 0;
        let mut received = 0;
        let mut check = |r: [u64; 3]| {
            assert_eq!(r, [r[0], !r[0], r[0].wrapping_mul(3)]);
            assert!(r[0] >= next);
            next = r[0] + 1;
            received += 1;
        };
        while !producer.is_finished() {
            match c.pop() {
                Some(r) => check(r),
                None => std::thread::yield_now(),
            }
        }
        let p = producer.join().expect("producer");
        while let Some(r) = c.pop() {
            check(r);
        }
        assert_eq!(received + p.dropped(), N);
        assert_eq!(received, p.pushed());
    }

    #[test]
    fn zero_sized_records_are_counted() {
        let (mut p, mut c) = spsc_ring::<()>(2).expect("ring");
        assert_eq!(p.push(()), Ok(()));
        assert_eq!(p.push(()), Ok(()));
        assert_eq!(p.push(()), Err(Full));
        assert_eq!(c.pop(), Some(()));
        assert_eq!(c.len(), 1);
    }
}
