//! The daemon: a real-time control thread running vf-core's
//! [`ControlLoop`](vf_core::control_loop::ControlLoop) on a
//! robot, an IO thread owning the shared-memory ports, and the policy between clients
//! and the robot.
//!
//! ```text
//!  clients ──iceoryx2──► [IO thread]  Session: lease, request and command checks
//!                          │  Intent, InputSample, HandSample (latest-value cells)
//!                          ▼
//!                       [control thread]  PeriodicTimer (absolute deadlines)
//!                          │  ControlLoop::read ─► safety ─► ControlLoop::step
//!                          │  Published records (SPSC ring, pushed in place)
//!                          ▼
//!  clients ◄─iceoryx2── [IO thread]  publish_state + state_event
//!                       [main thread]  status line and summary (Summary cell)
//!  robot: DaemonBackend (vf-sim's SimBackend on its own thread, or the ideal robot)
//! ```
//!
//! # Decisions
//!
//! * **The control thread never touches iceoryx2.** Publishing allocates (5 small
//!   allocations per cycle's records, measured in [`crate::ipc`]), so the control
//!   thread hands fixed-size records over a lock-free ring and reads commands from
//!   lock-free cells; only the IO thread calls iceoryx2. The control thread holds no
//!   lock a non-real-time thread can take and does no IO.
//! * **Two watchdogs.** The command timeout (0.1 s) makes the robot hold when the
//!   lease holder falls silent or its command ages; the lease timeout (1 s) then frees
//!   the lease and disables, so that another client can take over. Measurements whose
//!   `seq` has not increased for the measurement timeout (20 ms) hold the robot too.
//! * **Holding is the controller's hold.** Every daemon-side hold feeds the loop the
//!   input `Hold` (the controller reports `Hold(NoInput)` or `Hold(Disabled)`), and the
//!   daemon's reason is the state's `safety` code; the robot's setpoint stays the last
//!   checked one.
//! * **A ControlLoop, not a copy of it.** The cycle is vf-core's loop, with the same
//!   planning from the commanded configuration as the simulator's experiment.
//! * **Registration.** `vfd run` drives the simulator with the scene as ground truth
//!   and the controller with a simulated fiducial registration of it (the paper's FRE,
//!   seeded by `--seed`), as the experiment does; `vfd operator` prepares the same
//!   registered scene from the same seed to see the path the controller follows.

mod backend;
mod config;
mod control;
mod harness;
mod io;
mod run;
mod session;

pub use backend::{DaemonBackend, ReplayBackend};
pub use config::{
    BackendKind, ConfigError, DaemonConfig, ForceSource, Mode, qp_backend_from_word,
    qp_backend_word,
};
pub use control::{
    ControlPorts, ControlThread, HOLD_CODES, LIMITER_CODES, Published, SAFETY_CODES, SUMMARY_EVERY,
    Summary,
};
pub use harness::{HARNESS_CLIENT, Harness};
pub use io::{IO_POLL, IoPorts, IoSummary, run_io};
pub use run::{
    Daemon, DaemonError, RING_RECORDS, RunOutcome, SceneInfo, load_scenes, scene_prefix,
};
pub use session::{
    CommandOutcome, HandSample, InputKind, InputSample, Intent, Session, SessionLimits, mode_code,
};
