//! # vf-daemon: the real-time daemon `vfd` and its shared-memory interface
//!
//! The daemon runs vf-core's control loop at a fixed period next to a robot (or its
//! simulation) and shares its state and commands with client processes over iceoryx2
//! shared memory.
//!
//! | module | what |
//! |---|---|
//! | [`rt`] | real-time primitives: the period timer, scheduling, lock-free hand-offs |
//! | [`wire`] | the `#[repr(C)]` payloads of every service, versioned |
//! | [`ipc`] | the iceoryx2 services (CRTK names) and the client library |
//! | [`daemon`] | the control and IO threads, the lease and safety policy, start and stop |
//! | [`operator`] | `vfd operator`: the simulated operator as a client process |
//! | [`record`] | recording every cycle to MCAP, off the control thread |
//! | [`replay`] | `vfd replay`: a recording run again, compared bit for bit |
//! | [`view`] | the Foxglove view: scene, frames and scalars in the recording and live (WebSocket) |

pub mod daemon;
pub mod ipc;
pub mod operator;
pub mod record;
pub mod replay;
pub mod rt;
pub mod view;
pub mod wire;
