//! # vf-testkit: the fixtures that the tests, benchmarks and examples share
//!
//! Not published. One place for what was written several times over:
//!
//! | module | what |
//! |---|---|
//! | [`alloc`] | the counting global allocator of the zero-allocation tests |
//! | [`tool`] | the bent pointer of the paper, parametrised |
//! | [`data`] | the repository's scenes and the TRIDENT data (skipped, with a printed reason, where absent) |
//! | [`push`] | the closed-loop push protocol on vf-core's `ControlLoop` and the ideal `Kinematic` robot |
//! | [`capture`] | the controller's QPs captured in closed loop |
//! | [`phantom`] | the deterministic generator of the bundled nasal phantom |
//!
//! Everything here panics on a broken fixture (a test helper's failure is the test's
//! failure); nothing here is for the control path.

pub mod alloc;
pub mod capture;
pub mod data;
pub mod phantom;
pub mod push;
pub mod tool;
