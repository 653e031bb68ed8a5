//! [`IpcError`]: every failure of the daemon's ports and of the client, naming the
//! prefix or service and what failed.

use core::time::Duration;

use crate::wire::{FieldCode, RejectReason, RequestKind, Response, UnknownCode};

/// A failure of [`super::DaemonPorts`], [`super::Client`] or the name checks.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// The prefix is not a valid service prefix.
    #[error("service prefix '{prefix}' is invalid: {reason}")]
    InvalidPrefix {
        /// The prefix given.
        prefix: String,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {op} of '{service}' failed: {source}")]
    Iceoryx {
        /// The full service name (or the node's name).
        service: String,
        /// What was attempted ("create the node", "open the service", "create a
        /// publisher", ...).
        op: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Another daemon is alive on this prefix.
    #[error(
        "another daemon already serves '{prefix}' ({}): its presence service '{prefix}daemon' exists with a live (or starting, or stopping) node; stop it, or wait until it has stopped, or give this daemon another prefix",
        pid_text(*.pid)
    )]
    DaemonRunning {
        /// The prefix.
        prefix: String,
        /// The other daemon's process id, when it could be read.
        pid: Option<u32>,
    },
    /// A dead daemon's presence on this prefix could not be cleaned up.
    #[error(
        "the daemon that served '{prefix}' ({}) died and its resources could not be removed (iceoryx2's dead-node cleanup needs the dead process's permissions: run this daemon as its user) or choose another prefix",
        pid_text(*.pid)
    )]
    StaleDaemon {
        /// The prefix.
        prefix: String,
        /// The dead daemon's process id, when it could be read.
        pid: Option<u32>,
    },
    /// No daemon serves this prefix.
    #[error("no daemon serves '{prefix}' (no live presence service '{prefix}daemon')")]
    NoDaemon {
        /// The prefix.
        prefix: String,
    },
    /// The client lost its daemon and has not re-attached yet (it retries on every
    /// call).
    #[error("the daemon of '{prefix}' is gone; the client re-attaches when one is back")]
    Disconnected {
        /// The prefix.
        prefix: String,
    },
    /// Nothing arrived in time.
    #[error("{what} on '{prefix}': nothing within {waited:?}")]
    Timeout {
        /// The prefix.
        prefix: String,
        /// What was waited for ("a new state", "the control response").
        what: &'static str,
        /// How long.
        waited: Duration,
    },
    /// The daemon rejected a request.
    #[error("{}", rejected_text(*.reason, .detail))]
    Rejected {
        /// Why.
        reason: RejectReason,
        /// The whole response (lease holder, field, detail values).
        detail: Response,
    },
    /// The daemon answered with a code this client does not know.
    #[error("the response on '{prefix}' carries an unknown code: {source}")]
    BadResponse {
        /// The prefix.
        prefix: String,
        /// The unknown code.
        #[source]
        source: UnknownCode,
    },
}

impl IpcError {
    pub(crate) fn iceoryx<E>(service: &str, op: &'static str, source: E) -> Self
    where
        E: std::error::Error + Send + Sync + 'static,
    {
        Self::Iceoryx {
            service: service.to_owned(),
            op,
            source: Box::new(source),
        }
    }
}

fn pid_text(pid: Option<u32>) -> String {
    match pid {
        Some(p) => format!("pid {p}"),
        None => "pid unknown".to_owned(),
    }
}

fn rejected_text(reason: RejectReason, r: &Response) -> String {
    let kind = match RequestKind::from_code(r.kind) {
        Ok(k) => k.name().to_owned(),
        Err(_) => format!("kind {}", r.kind),
    };
    let why = match reason {
        RejectReason::LeaseHeld => {
            format!("client {:#x} holds the command lease", r.detail_u64)
        }
        RejectReason::UnknownKind => format!("unknown request kind {}", r.detail_u64),
        RejectReason::BadValue => {
            let field = match FieldCode::from_code(r.field) {
                Ok(f) => f.name().to_owned(),
                Err(_) => format!("field {}", r.field),
            };
            if r.detail_f64.is_nan() {
                format!("{field} = {} is out of range", r.detail_u64)
            } else {
                format!("{field} = {} is out of range", r.detail_f64)
            }
        }
        RejectReason::FaultNeedsEnable => "the daemon is in FAULT: enable first".to_owned(),
        RejectReason::WrongVersion => {
            format!("wrong version (the daemon's is {})", r.detail_u64)
        }
        RejectReason::Busy => "the daemon is busy".to_owned(),
        RejectReason::None => "no reason given".to_owned(),
    };
    format!("request {kind} (seq {}) rejected: {why}", r.request_seq)
}
