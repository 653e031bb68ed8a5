//! The daemon's iceoryx2 services (CRTK names under one prefix per robot) and the
//! client library. `docs/ipc.md` is the protocol for programs without this crate.
//!
//! | service (after the prefix, default `vf/<robot>/`) | pattern | direction | payload |
//! |---|---|---|---|
//! | `measured_js`, `setpoint_js` | publish-subscribe | daemon -> clients | [`JointState`](crate::wire::JointState) |
//! | `measured_cp` | publish-subscribe | daemon -> clients | [`CartesianPose`](crate::wire::CartesianPose) |
//! | `operating_state` | publish-subscribe | daemon -> clients | [`OperatingStateMsg`](crate::wire::OperatingStateMsg) |
//! | `state` | publish-subscribe | daemon -> clients | [`FixtureState`](crate::wire::FixtureState) |
//! | `state_event` | event | daemon -> clients | id 1 after each `state` |
//! | `servo_cf`, `servo_cv`, `sim/hand_force` | publish-subscribe | clients -> daemon | the commands of [`crate::wire`] |
//! | `control` | request-response | clients -> daemon | [`Request`](crate::wire::Request) -> [`Response`](crate::wire::Response) |
//! | `daemon` | event, created exclusively | (presence) | none; attributes `vf.pid`, `vf.boot_id` |
//!
//! [`DaemonPorts`] is the daemon's side (its IO thread owns it), [`Client`] a client
//! process's. Limits: [`limits`].
//!
//! # Decisions
//!
//! * **Thread-safe ports.** The services are `ipc_threadsafe` (a mutex per port,
//!   uncontended here), so [`DaemonPorts`] and [`Client`] are `Send`: the daemon can
//!   open its ports in `main` (and fail early with [`IpcError::DaemonRunning`]) before
//!   it moves them to the IO thread. On the wire nothing changes: peers that use
//!   plain `ipc` services (Python, C) talk to them.
//! * **Presence by an exclusive service, read without opening.** A second daemon is
//!   refused because `daemon` can be created only once; after a `kill -9` the dead
//!   node's registration is what keeps it, and [`DaemonPorts::open`] first runs
//!   iceoryx2's dead-node cleanup (`Node::blocking_cleanup_dead_nodes`), which removes
//!   it. Clients and tools read its node's liveness and attributes with
//!   `Service::details` and never open it (it admits one node), so a client cannot
//!   keep a dead daemon's presence alive.
//! * **The daemon re-opens what clients kept.** Clients that outlive a killed daemon
//!   keep the other services alive; the next daemon opens them (`open_or_create`
//!   with the same limits) after the cleanup removed the dead publisher and server.
//! * **Clients ask for no limit.** A client opens every service with `open()` and no
//!   requirement, so any limits the daemon chose connect, and a Python client that
//!   sets smaller ones connects too. Only the daemon creates services: a client never
//!   creates one with limits of its own.
//! * **No history on commands.** State services keep the newest record for a late
//!   subscriber; command services keep none, so that a restarted daemon does not act
//!   on its predecessor's last command.
//! * **Never block the IO thread.** Every publisher and the server discard instead of
//!   waiting when a receiver's buffer is full (and the buffers overwrite their oldest
//!   entry), so a stuck client cannot stall the daemon.
//! * **No fire-and-forget requests.** A request whose client stopped waiting is not
//!   delivered to the daemon: a client that reported a timeout did not silently enable
//!   the robot afterwards (a request already taken is still executed).
//! * **Signals are the application's.** The nodes are created with iceoryx2's signal
//!   handling disabled: neither the daemon's nor a client's process gets handlers it
//!   did not ask for.
//!
//! # Heap use after warm-up (the test `ipc_alloc`)
//!
//! Measured with iceoryx2 0.10.0 and a per-thread counting global allocator: one
//! daemon (its own thread, a 1 ms cycle) and one client attached, 200 warm-up cycles,
//! then 1000 cycles; every call of a kind allocated the same:
//!
//! | call | allocations per call | bytes per call |
//! |---|---|---|
//! | [`DaemonPorts::publish_state`] (5 loans, writes and sends, 1 notify) | 5 | 520 |
//! | [`DaemonPorts::receive_force`] (a record waiting, or none) | 0 | 0 |
//! | [`DaemonPorts::poll_requests`], one request served | 2 | 128 |
//! | [`DaemonPorts::poll_requests`], nothing pending | 0 | 0 |
//! | [`Client::wait_state`], [`Client::latest_state`] | 0 | 0 |
//! | [`Client::send_force`] | 1 | 104 |
//! | [`Client::ping`] (send, wait, receive the response) | 1 | 104 |
//!
//! Every loan of a sample allocates its shared state (`ChunkMutSharedState::new`: an
//! `Arc` of 104 bytes with `ipc_threadsafe`; the plain `ipc` flavour allocates an `Rc`
//! there instead, by its source); a response loan adds 24 bytes. Receiving, waiting on
//! an event and notifying allocate nothing. So publishing does allocate a little, as
//! the design assumed: the control thread never calls iceoryx2, its IO thread does.
//! The test asserts these figures, so an iceoryx2 upgrade that changes them shows.

mod client;
mod clock;
mod daemon;
mod error;
pub mod limits;
pub mod names;
mod presence;
mod services;

/// The iceoryx2 service flavour of every port: inter-process, ports `Send`.
pub(crate) type Svc = iceoryx2::service::ipc_threadsafe::Service;

pub use client::{Client, ClientOptions, ClientStats, Gains};

// Both sides move between threads (see the decisions above).
const _: () = {
    const fn assert_send<T: Send>() {}
    assert_send::<DaemonPorts>();
    assert_send::<Client>();
};
pub use clock::{monotonic_ns, random_id};
pub use daemon::{DaemonOptions, DaemonPortStats, DaemonPorts, MAX_DRAIN, MAX_REQUESTS_PER_POLL};
pub use error::IpcError;
pub use names::{ServiceNames, default_prefix, validate_prefix};
pub use presence::{ATTR_BOOT_ID, ATTR_PID, DaemonStatus, daemon_status};
