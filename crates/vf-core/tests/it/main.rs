//! Integration tests of vf-core (one binary; one module per area).

mod alloc;
mod control_loop;
mod controller;
mod geometry;
mod mesh_io;
mod path;
mod phantom;
mod qp_cross;
mod qp_dense;
mod qp_oracle;
mod qp_verdicts;
mod registration;
mod robot;
mod scene;
mod soak;
mod stale_cache;

// One global allocator per binary: the counting one, for `alloc` (it counts per
// thread, so the other tests do not disturb its counts).
#[global_allocator]
static ALLOCATOR: vf_testkit::alloc::CountingAllocator = vf_testkit::alloc::CountingAllocator;

pub use vf_testkit::data::{bundled_scene, repo_root, trident_dir, trident_scene};
