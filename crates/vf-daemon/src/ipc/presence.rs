//! The daemon's presence: the `daemon` event service it creates exclusively, with its
//! pid and boot id as service attributes, and how anyone reads it without opening it
//! (opening would register the reader's node and keep the service alive).

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::{MessagingPattern, SemanticString, ServiceName};
use iceoryx2::service::Service as _;
use iceoryx2::service::attribute::{AttributeKey, AttributeSet};

use super::names::ServiceNames;
use super::{IpcError, Svc};

/// Attribute key of the daemon's process id (decimal).
pub const ATTR_PID: &str = "vf.pid";
/// Attribute key of the daemon's boot id (hexadecimal, `FixtureState::boot_id`).
pub const ATTR_BOOT_ID: &str = "vf.boot_id";

/// Whether a daemon serves a prefix.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DaemonStatus {
    /// No presence service: no daemon.
    NotRunning,
    /// A daemon is alive.
    Running {
        /// Its process id.
        pid: Option<u32>,
        /// Its boot id (`FixtureState::boot_id`).
        boot_id: Option<u64>,
    },
    /// The presence service exists but its node is not (or not yet, or no longer)
    /// registered: a daemon is starting or stopping.
    Changing {
        /// Its process id.
        pid: Option<u32>,
    },
    /// The daemon was killed and its resources were not cleaned up yet (the next
    /// daemon's start or any node's creation cleans them up).
    Dead {
        /// Its process id.
        pid: Option<u32>,
    },
}

/// A probe's result with the node id (the client compares it across probes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Presence {
    pub(crate) status: DaemonStatus,
    /// The daemon node's id when it is alive.
    pub(crate) node_id: Option<u128>,
}

fn attribute(set: &AttributeSet, key: &str) -> Option<String> {
    let key = AttributeKey::new(key.as_bytes()).ok()?;
    let value = set.key_value(&key, 0)?;
    core::str::from_utf8(value.as_bytes())
        .ok()
        .map(str::to_owned)
}

/// Reads the presence service of `names` without opening it.
pub(crate) fn probe(names: &ServiceNames, config: &Config) -> Result<Presence, IpcError> {
    let service = ServiceName::new(&names.daemon)
        .map_err(|e| IpcError::iceoryx(&names.daemon, "make the service name", e))?;
    let details = Svc::details(&service, config, MessagingPattern::Event)
        .map_err(|e| IpcError::iceoryx(&names.daemon, "read the service details", e))?;
    let Some(details) = details else {
        return Ok(Presence {
            status: DaemonStatus::NotRunning,
            node_id: None,
        });
    };
    let attributes = details.static_details.attributes();
    let pid = attribute(attributes, ATTR_PID).and_then(|v| v.parse::<u32>().ok());
    let boot_id =
        attribute(attributes, ATTR_BOOT_ID).and_then(|v| u64::from_str_radix(&v, 16).ok());
    let nodes = details.dynamic_details.map(|d| d.nodes).unwrap_or_default();
    let mut alive = None;
    let mut dead = false;
    for node in &nodes {
        match node {
            NodeState::Alive(view) => alive = Some(view.id().value()),
            NodeState::Dead(_) => dead = true,
            // Another user's node, or one being torn down: neither alive nor ours.
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => {}
        }
    }
    let status = match (alive, dead) {
        (Some(_), _) => DaemonStatus::Running { pid, boot_id },
        (None, true) => DaemonStatus::Dead { pid },
        (None, false) => DaemonStatus::Changing { pid },
    };
    Ok(Presence {
        status,
        node_id: alive,
    })
}

/// Whether a daemon serves `prefix` (iceoryx2's global configuration), read without
/// attaching to anything.
pub fn daemon_status(prefix: &str) -> Result<DaemonStatus, IpcError> {
    let names = ServiceNames::new(prefix)?;
    Ok(probe(&names, Config::global_config())?.status)
}
