//! A counting global allocator for the zero-allocation tests. A binary has one global
//! allocator, so each test binary that counts declares it:
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: vf_testkit::alloc::CountingAllocator = vf_testkit::alloc::CountingAllocator;
//! ```
//!
//! and reads [`allocations`]. It counts per thread, so tests of the same binary running
//! in parallel do not disturb one another's count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting the calling thread's allocations.
pub struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn bump() {
    // `try_with` so that allocations during thread teardown are not a problem.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

#[allow(unsafe_code)]
// SAFETY: forwards every call unchanged to the system allocator; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        bump();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Heap allocations (`alloc`, `alloc_zeroed`, `realloc`) made by the calling thread so
/// far; always 0 in a binary that does not declare [`CountingAllocator`] global.
pub fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}
