//! The service limits the daemon creates its services with (`docs/ipc.md`, "Service
//! limits").
//!
//! A peer that opens a service may ask for limits of its own: iceoryx2 treats them as
//! minimum requirements, so asking for less than these (or for nothing, as this
//! crate's [`super::Client`] does) always connects; asking for more fails with a
//! `DoesNotSupportRequested...` error.

/// Client processes that can be attached at once (each one iceoryx2 node with one port
/// per service).
pub const MAX_CLIENTS: usize = 16;

/// Nodes per service: the daemon, [`MAX_CLIENTS`] clients, and room for nodes of
/// killed processes that were not cleaned up yet.
pub const MAX_NODES: usize = 2 * MAX_CLIENTS + 2;

/// State services (`measured_js`, `setpoint_js`, `measured_cp`, `operating_state`,
/// `state`): publishers. One: only the daemon publishes state, and a second publisher
/// (a second daemon, a stray client) fails to create its port.
pub const STATE_MAX_PUBLISHERS: usize = 1;
/// State services: subscribers (one per client, tools included).
pub const STATE_MAX_SUBSCRIBERS: usize = MAX_CLIENTS;
/// State services: history, so that a late subscriber gets the newest record at once.
pub const STATE_HISTORY: usize = 1;
/// State services: the most a subscriber's buffer may hold (the oldest record is
/// overwritten when it is full: safe overflow).
pub const STATE_SUBSCRIBER_MAX_BUFFER: usize = 4;
/// State services: samples a subscriber may hold at once.
pub const STATE_SUBSCRIBER_MAX_BORROWED: usize = 2;
/// State services: samples the daemon's publisher may loan at once.
pub const STATE_PUBLISHER_MAX_LOANED: usize = 1;

/// Command services (`servo_cf`, `servo_cv`, `sim/hand_force`): publishers (one per
/// client).
pub const COMMAND_MAX_PUBLISHERS: usize = MAX_CLIENTS;
/// Command services: subscribers (the daemon, and recorders).
pub const COMMAND_MAX_SUBSCRIBERS: usize = 4;
/// Command services: history: none, so that a new daemon never acts on a command that
/// was sent to its predecessor.
pub const COMMAND_HISTORY: usize = 0;
/// Command services: the most a subscriber's buffer may hold per publisher.
pub const COMMAND_SUBSCRIBER_MAX_BUFFER: usize = 8;
/// Command services: samples a subscriber may hold at once.
pub const COMMAND_SUBSCRIBER_MAX_BORROWED: usize = 2;

/// `control`: servers (the daemon).
pub const CONTROL_MAX_SERVERS: usize = 1;
/// `control`: clients.
pub const CONTROL_MAX_CLIENTS: usize = MAX_CLIENTS;
/// `control`: requests a client may have in flight.
pub const CONTROL_MAX_ACTIVE_REQUESTS: usize = 4;
/// `control`: responses buffered per request.
pub const CONTROL_MAX_RESPONSE_BUFFER: usize = 2;
/// `control`: requests a client may loan at once.
pub const CONTROL_MAX_LOANED_REQUESTS: usize = 2;

/// `state_event`: notifiers (the daemon).
pub const EVENT_MAX_NOTIFIERS: usize = 1;
/// `state_event`: listeners (one per client).
pub const EVENT_MAX_LISTENERS: usize = MAX_CLIENTS;
/// `state_event`: the largest event id (the daemon notifies with [`STATE_EVENT_ID`]).
pub const EVENT_ID_MAX: usize = 15;
/// The event id of "a new `state` record was published".
pub const STATE_EVENT_ID: usize = 1;

/// `daemon` (presence): one node, one notifier, one listener: only the daemon opens it;
/// any other opener fails, which keeps a client from keeping it alive.
pub const PRESENCE_MAX_NODES: usize = 1;
