//! vf-sim integration tests: one binary, one submodule per area.

mod experiment;
mod operator;
mod physics;
mod report;
mod tracker;

// One global allocator per binary: the counting one, for the zero-allocation test of
// the backend (it counts per thread, so the other tests do not disturb its counts).
#[global_allocator]
static ALLOCATOR: vf_testkit::alloc::CountingAllocator = vf_testkit::alloc::CountingAllocator;
