//! Opening and creating every service: the daemon creates (or re-opens) them with the
//! limits of [`super::limits`]; a client only opens them and asks for no limit, so that
//! it connects to whatever limits the daemon chose.

use iceoryx2::node::Node;
use iceoryx2::prelude::ServiceName;
use iceoryx2::service::attribute::AttributeSpecifier;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};

use super::limits::*;
use super::{IpcError, Svc};
use crate::wire::{Request, Response, WirePayload};

/// A publish-subscribe service of `T` (no user header).
pub(crate) type PubSub<T> = publish_subscribe::PortFactory<Svc, T, ()>;
/// An event service.
pub(crate) type Event = event::PortFactory<Svc>;
/// The `control` request-response service.
pub(crate) type Control = request_response::PortFactory<Svc, Request, (), Response, ()>;

pub(crate) fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::iceoryx(name, "make the service name", e))
}

/// Daemon: a state service (one publisher, history 1).
pub(crate) fn create_state<T: WirePayload>(
    node: &Node<Svc>,
    name: &str,
) -> Result<PubSub<T>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .max_publishers(STATE_MAX_PUBLISHERS)
        .max_subscribers(STATE_MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .history_size(STATE_HISTORY)
        .subscriber_max_buffer_size(STATE_SUBSCRIBER_MAX_BUFFER)
        .subscriber_max_borrowed_samples(STATE_SUBSCRIBER_MAX_BORROWED)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(name, "open or create the service", e))
}

/// Daemon: a command service (one publisher per client, no history).
pub(crate) fn create_command<T: WirePayload>(
    node: &Node<Svc>,
    name: &str,
) -> Result<PubSub<T>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .max_publishers(COMMAND_MAX_PUBLISHERS)
        .max_subscribers(COMMAND_MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .history_size(COMMAND_HISTORY)
        .subscriber_max_buffer_size(COMMAND_SUBSCRIBER_MAX_BUFFER)
        .subscriber_max_borrowed_samples(COMMAND_SUBSCRIBER_MAX_BORROWED)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(name, "open or create the service", e))
}

/// Daemon: the `control` service.
pub(crate) fn create_control(node: &Node<Svc>, name: &str) -> Result<Control, IpcError> {
    node.service_builder(&service_name(name)?)
        .request_response::<Request, Response>()
        .max_servers(CONTROL_MAX_SERVERS)
        .max_clients(CONTROL_MAX_CLIENTS)
        .max_nodes(MAX_NODES)
        .max_active_requests_per_client(CONTROL_MAX_ACTIVE_REQUESTS)
        .max_response_buffer_size(CONTROL_MAX_RESPONSE_BUFFER)
        .max_loaned_requests(CONTROL_MAX_LOANED_REQUESTS)
        .enable_safe_overflow_for_requests(true)
        .enable_safe_overflow_for_responses(true)
        .enable_fire_and_forget_requests(false)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(name, "open or create the service", e))
}

/// Daemon: the `state_event` service.
pub(crate) fn create_state_event(node: &Node<Svc>, name: &str) -> Result<Event, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(EVENT_MAX_NOTIFIERS)
        .max_listeners(EVENT_MAX_LISTENERS)
        .max_nodes(MAX_NODES)
        .event_id_max_value(EVENT_ID_MAX)
        .open_or_create()
        .map_err(|e| IpcError::iceoryx(name, "open or create the service", e))
}

/// Why the presence service could not be created.
pub(crate) enum PresenceCreateError {
    /// It exists (another daemon, alive or starting).
    Exists,
    /// Another failure.
    Other(IpcError),
}

/// Daemon: the presence service, created exclusively (never opened).
pub(crate) fn create_presence(
    node: &Node<Svc>,
    name: &str,
    attributes: &AttributeSpecifier,
) -> Result<Event, PresenceCreateError> {
    use iceoryx2::service::builder::event::EventCreateError;
    let service = service_name(name).map_err(PresenceCreateError::Other)?;
    node.service_builder(&service)
        .event()
        .max_nodes(PRESENCE_MAX_NODES)
        .max_notifiers(1)
        .max_listeners(1)
        .create_with_attributes(attributes)
        .map_err(|e| match e {
            EventCreateError::AlreadyExists | EventCreateError::IsBeingCreatedByAnotherInstance => {
                PresenceCreateError::Exists
            }
            e => PresenceCreateError::Other(IpcError::iceoryx(
                name,
                "create the presence service",
                e,
            )),
        })
}

/// Client: opens a publish-subscribe service, asking for no limit.
pub(crate) fn open_pubsub<T: WirePayload>(
    node: &Node<Svc>,
    name: &str,
) -> Result<PubSub<T>, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .open()
        .map_err(|e| IpcError::iceoryx(name, "open the service", e))
}

/// Client: opens an event service, asking for no limit.
pub(crate) fn open_event(node: &Node<Svc>, name: &str) -> Result<Event, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .open()
        .map_err(|e| IpcError::iceoryx(name, "open the service", e))
}

/// Client: opens `control`, asking for no limit.
pub(crate) fn open_control(node: &Node<Svc>, name: &str) -> Result<Control, IpcError> {
    node.service_builder(&service_name(name)?)
        .request_response::<Request, Response>()
        .open()
        .map_err(|e| IpcError::iceoryx(name, "open the service", e))
}
