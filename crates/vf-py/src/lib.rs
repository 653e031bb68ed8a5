//! `vfixtures._native`: the Rust half of the `vfixtures` Python wheel.
//!
//! The wheel is a maturin mixed layout: the pure-Python package `vfixtures`
//! (`crates/vf-py/python/vfixtures`: the exception hierarchy, pandas conversions, the
//! sweep, typing stubs) wraps this module. Everything here is a thin, checked layer
//! over the Rust crates; no algorithm is written twice.
//!
//! ```text
//! Python array/list ──► convert::array (dtype, shape, finiteness: typed errors)
//!        │
//!        ▼
//!   Scene (Arc<vf_core::Scene>) ── fk / jacobians / pairs / distances (batched, GIL free)
//!   Path  (the scene's BSplinePath) ── eval / closest / arc length
//!   register / Registration ── vf_core::registration
//!   Controller (vf_core::Controller + Arc<Scene>) ── step ──► StepResult (lazy arrays)
//!   sim::run_experiment ── vf_sim::experiment (trials on Rust threads, GIL free)
//!   Client (vf_daemon::ipc::Client) ── State (a copy of the wire FixtureState)
//!   read_recording ── vf_daemon::record (column arrays for pandas)
//! ```
//!
//! Decisions:
//! * Frames and units are the core's: robot frame, metres, radians, seconds; poses are
//!   4x4 homogeneous matrices (float64, C order); joint vectors have `dof` entries.
//! * Inputs: float64 arrays are read in place; other real numeric arrays, lists and
//!   tuples are converted with `numpy.asarray(x, dtype=float64)`; bool, complex, object
//!   and string arrays are refused. Every array argument's shape is checked and every
//!   entry must be finite; errors name the argument, the expected shape and the index.
//! * Errors are raised as the classes of `vfixtures.errors` (one hierarchy under
//!   `VfError`, mixing in the matching builtin: `ValueError`, `FileNotFoundError`,
//!   `ConnectionError`, `TimeoutError`), looked up when raised.
//! * Result objects (`StepResult`, `State`) keep a copy of the Rust record and build
//!   numpy arrays when a field is read, so that a step costs little more from Python
//!   than from Rust.
//! * The GIL is released around loading, kinematics batches, trials and every wait
//!   on the daemon; short per-cycle calls (one step, one state) keep it, since
//!   releasing costs about as much as they do.

mod client;
mod controller;
mod convert;
mod errors;
mod kinematics;
mod path;
mod recording;
mod registration;
mod scene;
mod sim;

use pyo3::prelude::*;

/// The native module (see the crate docs).
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // iceoryx2 logs a warning at every client's start when no config file exists (the
    // defaults are what the daemon uses): errors only, unless IOX2_LOG_LEVEL says
    // otherwise, as `vfd` does.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_DOF", vf_core::robot::MAX_DOF)?;
    // The columns of the experiment's trials.csv (and of Experiment.trials).
    m.add("TRIALS_COLUMNS", vf_sim::report::TRIALS_CSV_HEADER.to_vec())?;
    m.add_class::<scene::Scene>()?;
    m.add_class::<scene::Contacts>()?;
    m.add_class::<scene::Distances>()?;
    m.add_class::<path::Path>()?;
    m.add_class::<path::Projection>()?;
    m.add_class::<registration::Registration>()?;
    m.add_function(wrap_pyfunction!(registration::register, m)?)?;
    m.add_function(wrap_pyfunction!(registration::expected_tre_rms, m)?)?;
    m.add_function(wrap_pyfunction!(registration::expected_fre_rms, m)?)?;
    m.add_class::<controller::Controller>()?;
    m.add_class::<controller::StepResult>()?;
    m.add_function(wrap_pyfunction!(controller::bench_step_loop_s, m)?)?;
    m.add_function(wrap_pyfunction!(kinematics::bench_fk_loop_s, m)?)?;
    m.add_function(wrap_pyfunction!(sim::run_experiment, m)?)?;
    m.add_function(wrap_pyfunction!(sim::setting_names, m)?)?;
    m.add_class::<client::Client>()?;
    m.add_class::<client::State>()?;
    m.add_function(wrap_pyfunction!(client::daemon_status, m)?)?;
    m.add_function(wrap_pyfunction!(recording::read_recording, m)?)?;
    Ok(())
}
