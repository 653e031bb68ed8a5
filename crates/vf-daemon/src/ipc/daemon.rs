//! [`DaemonPorts`]: every iceoryx2 port of the daemon, owned by its IO thread.

use core::time::Duration;
use std::mem::MaybeUninit;

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::event_id::EventId;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::SemanticString;
use iceoryx2::prelude::{BackpressureStrategy, NodeName, SignalHandlingMode};
use iceoryx2::service::attribute::{AttributeKey, AttributeSpecifier, AttributeValue};

use super::clock::random_id;
use super::limits::{STATE_EVENT_ID, STATE_PUBLISHER_MAX_LOANED};
use super::names::ServiceNames;
use super::presence::{ATTR_BOOT_ID, ATTR_PID, DaemonStatus, probe};
use super::services::{
    Event, PresenceCreateError, create_command, create_control, create_presence, create_state,
    create_state_event,
};
use super::{IpcError, Svc};
use crate::wire::{
    CartesianPose, FixtureState, ForceCommand, HandForce, JointState, OperatingStateMsg, Request,
    Response, VelocityCommand, WirePayload,
};

/// Most records one `drain_*` call takes from a command service (the buffers hold at
/// most 8 per client; the bound keeps a flooding client from holding the IO thread).
pub const MAX_DRAIN: usize = 256;

/// Most requests one [`DaemonPorts::poll_requests`] call serves.
pub const MAX_REQUESTS_PER_POLL: usize = 64;

/// Options of [`DaemonPorts::open`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DaemonOptions {
    /// The iceoryx2 node's name (shown by iceoryx2's tools; not unique).
    pub node_name: String,
    /// How long `open` waits for another process that is cleaning up the same dead
    /// node (a killed daemon) before it gives up on that node.
    pub cleanup_timeout: Duration,
}

impl Default for DaemonOptions {
    fn default() -> Self {
        Self {
            node_name: "vfd".to_owned(),
            cleanup_timeout: Duration::from_millis(500),
        }
    }
}

/// Counters of a [`DaemonPorts`] (for the daemon's logs and tests).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DaemonPortStats {
    /// Dead nodes (killed processes) whose resources `open` removed.
    pub dead_nodes_cleaned: u64,
    /// Dead nodes `open` could not clean up (another user's, or busy).
    pub dead_nodes_not_cleaned: u64,
    /// `publish_state` calls that published every record.
    pub states_published: u64,
    /// Records that could not be loaned or sent.
    pub publish_failures: u64,
    /// `state_event` notifications that failed.
    pub notify_failures: u64,
    /// Command records received.
    pub commands_received: u64,
    /// Receive calls that failed (the call then returns what it had).
    pub receive_failures: u64,
    /// Requests served.
    pub requests_served: u64,
    /// Responses that could not be sent (the client gave up, or its buffer failed).
    pub response_failures: u64,
}

/// Every iceoryx2 port of the daemon on one prefix: publishers of the state services
/// (history 1), the `state_event` notifier, subscribers of the command services, the
/// `control` server, and the exclusive presence service. See the module docs of
/// [`super`] for the protocol.
///
/// Not for the control thread: publishing allocates a little (see the measurements in
/// [`super`]), so the daemon's IO thread owns this and the control thread hands it
/// records.
pub struct DaemonPorts {
    names: ServiceNames,
    boot_id: u64,
    stats: DaemonPortStats,
    // Ports first: fields drop in declaration order, and the presence service and the
    // node must outlive the ports.
    measured_js: Publisher<Svc, JointState, ()>,
    setpoint_js: Publisher<Svc, JointState, ()>,
    measured_cp: Publisher<Svc, CartesianPose, ()>,
    operating_state: Publisher<Svc, OperatingStateMsg, ()>,
    state: Publisher<Svc, FixtureState, ()>,
    state_event: Notifier<Svc>,
    servo_cf: Subscriber<Svc, ForceCommand, ()>,
    servo_cv: Subscriber<Svc, VelocityCommand, ()>,
    hand_force: Subscriber<Svc, HandForce, ()>,
    control: Server<Svc, Request, (), Response, ()>,
    _presence: Event,
    _node: Node<Svc>,
}

impl core::fmt::Debug for DaemonPorts {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DaemonPorts")
            .field("prefix", &self.names.prefix)
            .field("boot_id", &self.boot_id)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

fn attributes(pid: u32, boot_id: u64, service: &str) -> Result<AttributeSpecifier, IpcError> {
    let key = |k: &str| {
        AttributeKey::new(k.as_bytes())
            .map_err(|e| IpcError::iceoryx(service, "make an attribute key", e))
    };
    let value = |v: &str| {
        AttributeValue::new(v.as_bytes())
            .map_err(|e| IpcError::iceoryx(service, "make an attribute value", e))
    };
    let (pid_key, pid_value) = (key(ATTR_PID)?, value(&pid.to_string())?);
    let (boot_key, boot_value) = (key(ATTR_BOOT_ID)?, value(&format!("{boot_id:x}"))?);
    AttributeSpecifier::new()
        .define(&pid_key, &pid_value)
        .and_then(|s| s.define(&boot_key, &boot_value))
        .map_err(|e| IpcError::iceoryx(service, "define the presence attributes", e))
}

fn running_error(names: &ServiceNames, status: DaemonStatus) -> Option<IpcError> {
    let prefix = names.prefix.clone();
    match status {
        DaemonStatus::NotRunning => None,
        DaemonStatus::Running { pid, .. } | DaemonStatus::Changing { pid } => {
            Some(IpcError::DaemonRunning { prefix, pid })
        }
        DaemonStatus::Dead { pid } => Some(IpcError::StaleDaemon { prefix, pid }),
    }
}

impl DaemonPorts {
    /// Opens every service of `prefix` for a daemon.
    ///
    /// First removes the resources of dead nodes (processes killed without cleaning
    /// up, such as a daemon after `kill -9`), then refuses with
    /// [`IpcError::DaemonRunning`] when another daemon is alive on the prefix, then
    /// creates the presence service exclusively (a daemon starting at the same moment
    /// loses the race with the same error), then creates or re-opens the other
    /// services (clients that outlived a killed daemon keep them alive) and its ports.
    ///
    /// Call it from the thread that will own the ports; they are `Send`, so it may
    /// also be opened at start-up and moved to the IO thread.
    pub fn open(prefix: &str, options: &DaemonOptions) -> Result<Self, IpcError> {
        let names = ServiceNames::new(prefix)?;
        let node_name = NodeName::new(&options.node_name)
            .map_err(|e| IpcError::iceoryx(&options.node_name, "make the node name", e))?;
        // The cleanup runs explicitly below (bounded, counted), not inside the node's
        // creation, which would hide what it removed.
        let mut config = Config::global_config().clone();
        config.global.node.cleanup_dead_nodes_on_creation = false;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| IpcError::iceoryx(&options.node_name, "create the node", e))?;

        let cleanup = node.blocking_cleanup_dead_nodes(options.cleanup_timeout);
        let stats = DaemonPortStats {
            dead_nodes_cleaned: cleanup.cleanups,
            dead_nodes_not_cleaned: cleanup.failed_cleanups,
            ..DaemonPortStats::default()
        };

        if let Some(e) = running_error(&names, probe(&names, node.config())?.status) {
            return Err(e);
        }
        let boot_id = random_id();
        let attrs = attributes(std::process::id(), boot_id, &names.daemon)?;
        let presence = match create_presence(&node, &names.daemon, &attrs) {
            Ok(p) => p,
            Err(PresenceCreateError::Exists) => {
                let status = probe(&names, node.config())?.status;
                return Err(
                    running_error(&names, status).unwrap_or(IpcError::DaemonRunning {
                        prefix: names.prefix.clone(),
                        pid: None,
                    }),
                );
            }
            Err(PresenceCreateError::Other(e)) => return Err(e),
        };

        let publisher = |e, n: &str| IpcError::iceoryx(n, "create the publisher", e);
        let subscriber = |e, n: &str| IpcError::iceoryx(n, "create the subscriber", e);
        macro_rules! state_publisher {
            ($t:ty, $name:expr) => {
                create_state::<$t>(&node, $name)?
                    .publisher_builder()
                    .max_loaned_samples(STATE_PUBLISHER_MAX_LOANED)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
                    .map_err(|e| publisher(e, $name))?
            };
        }
        macro_rules! command_subscriber {
            ($t:ty, $name:expr) => {
                create_command::<$t>(&node, $name)?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| subscriber(e, $name))?
            };
        }
        let measured_js = state_publisher!(JointState, &names.measured_js);
        let setpoint_js = state_publisher!(JointState, &names.setpoint_js);
        let measured_cp = state_publisher!(CartesianPose, &names.measured_cp);
        let operating_state = state_publisher!(OperatingStateMsg, &names.operating_state);
        let state = state_publisher!(FixtureState, &names.state);
        let state_event = create_state_event(&node, &names.state_event)?
            .notifier_builder()
            .default_event_id(EventId::new(STATE_EVENT_ID))
            .create()
            .map_err(|e| IpcError::iceoryx(&names.state_event, "create the notifier", e))?;
        let servo_cf = command_subscriber!(ForceCommand, &names.servo_cf);
        let servo_cv = command_subscriber!(VelocityCommand, &names.servo_cv);
        let hand_force = command_subscriber!(HandForce, &names.sim_hand_force);
        let control = create_control(&node, &names.control)?
            .server_builder()
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| IpcError::iceoryx(&names.control, "create the server", e))?;

        Ok(Self {
            names,
            boot_id,
            stats,
            measured_js,
            setpoint_js,
            measured_cp,
            operating_state,
            state,
            state_event,
            servo_cf,
            servo_cv,
            hand_force,
            control,
            _presence: presence,
            _node: node,
        })
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.names.prefix
    }

    /// The full service names.
    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    /// This run's boot id (stamped into every published `state` record).
    pub fn boot_id(&self) -> u64 {
        self.boot_id
    }

    /// The counters.
    pub fn stats(&self) -> DaemonPortStats {
        self.stats
    }

    /// Publishes one cycle: `measured_js`, `setpoint_js`, `measured_cp`,
    /// `operating_state`, then `state` (its `boot_id` stamped with [`Self::boot_id`]),
    /// then notifies `state_event`, so that a client woken by the event finds all five.
    /// Each record is written once, straight into its shared-memory sample.
    ///
    /// Every record is attempted even when one fails; the first failure is returned
    /// (and every one counted in [`DaemonPortStats::publish_failures`]).
    pub fn publish_state(
        &mut self,
        state: &FixtureState,
        measured: &JointState,
        setpoint: &JointState,
        pose: &CartesianPose,
        operating_state: &OperatingStateMsg,
    ) -> Result<(), IpcError> {
        let mut first: Option<IpcError> = None;
        let names = &self.names;
        let mut note =
            |r: Result<(), PublishFailure>, service: &str, stats: &mut DaemonPortStats| {
                if let Err(e) = r {
                    stats.publish_failures += 1;
                    if first.is_none() {
                        first = Some(e.into_error(service));
                    }
                }
            };
        let stats = &mut self.stats;
        note(
            publish(&self.measured_js, measured, |_| {}),
            &names.measured_js,
            stats,
        );
        note(
            publish(&self.setpoint_js, setpoint, |_| {}),
            &names.setpoint_js,
            stats,
        );
        note(
            publish(&self.measured_cp, pose, |_| {}),
            &names.measured_cp,
            stats,
        );
        note(
            publish(&self.operating_state, operating_state, |_| {}),
            &names.operating_state,
            stats,
        );
        let boot_id = self.boot_id;
        note(
            publish(&self.state, state, |s| s.boot_id = boot_id),
            &names.state,
            stats,
        );
        if let Err(e) = self.state_event.notify() {
            stats.notify_failures += 1;
            if first.is_none() {
                first = Some(IpcError::iceoryx(&names.state_event, "notify", e));
            }
        }
        match first {
            None => {
                self.stats.states_published += 1;
                Ok(())
            }
            Some(e) => Err(e),
        }
    }

    /// The newest `servo_cf` record (every other one received is dropped; see
    /// [`Self::drain_force`] to see them all).
    pub fn receive_force(&mut self) -> Option<ForceCommand> {
        let mut newest = None;
        self.drain_force(&mut |c| newest = Some(*c));
        newest
    }

    /// The newest `servo_cv` record.
    pub fn receive_velocity(&mut self) -> Option<VelocityCommand> {
        let mut newest = None;
        self.drain_velocity(&mut |c| newest = Some(*c));
        newest
    }

    /// The newest `sim/hand_force` record.
    pub fn receive_hand_force(&mut self) -> Option<HandForce> {
        let mut newest = None;
        self.drain_hand_force(&mut |c| newest = Some(*c));
        newest
    }

    /// Hands every `servo_cf` record received since the last call (at most
    /// [`MAX_DRAIN`]) to `f`, oldest first per client; returns how many. The lease
    /// policy uses this to count the records of other clients as rejected.
    pub fn drain_force(&mut self, f: &mut dyn FnMut(&ForceCommand)) -> usize {
        drain(&self.servo_cf, &mut self.stats, f)
    }

    /// As [`Self::drain_force`], for `servo_cv`.
    pub fn drain_velocity(&mut self, f: &mut dyn FnMut(&VelocityCommand)) -> usize {
        drain(&self.servo_cv, &mut self.stats, f)
    }

    /// As [`Self::drain_force`], for `sim/hand_force`.
    pub fn drain_hand_force(&mut self, f: &mut dyn FnMut(&HandForce)) -> usize {
        drain(&self.hand_force, &mut self.stats, f)
    }

    /// Serves the pending `control` requests (at most [`MAX_REQUESTS_PER_POLL`]): each
    /// is handed to `handler`, whose response is sent back to the requester. Returns
    /// how many were served; a failed receive is an error, a failed response only
    /// counted ([`DaemonPortStats::response_failures`]: the client gave up waiting).
    pub fn poll_requests(
        &mut self,
        handler: &mut dyn FnMut(&Request) -> Response,
    ) -> Result<usize, IpcError> {
        let mut served = 0;
        while served < MAX_REQUESTS_PER_POLL {
            let active = match self.control.receive() {
                Ok(Some(a)) => a,
                Ok(None) => break,
                Err(e) => {
                    self.stats.receive_failures += 1;
                    return Err(IpcError::iceoryx(
                        &self.names.control,
                        "receive a request",
                        e,
                    ));
                }
            };
            let response = handler(active.payload());
            if active.send_copy(response).is_err() {
                self.stats.response_failures += 1;
            }
            served += 1;
            self.stats.requests_served += 1;
        }
        Ok(served)
    }
}

/// Why one record was not published.
enum PublishFailure {
    Loan(iceoryx2::port::LoanError),
    Send(iceoryx2::port::SendError),
}

impl PublishFailure {
    fn into_error(self, service: &str) -> IpcError {
        match self {
            Self::Loan(e) => IpcError::iceoryx(service, "loan a sample", e),
            Self::Send(e) => IpcError::iceoryx(service, "send a sample", e),
        }
    }
}

/// Loans a sample, copies `value` into it once, lets `stamp` adjust it in place, sends.
fn publish<T: WirePayload>(
    publisher: &Publisher<Svc, T, ()>,
    value: &T,
    stamp: impl FnOnce(&mut T),
) -> Result<(), PublishFailure> {
    let mut sample = publisher.loan_uninit().map_err(PublishFailure::Loan)?;
    let slot: &mut MaybeUninit<T> = sample.payload_mut();
    stamp(slot.write(*value));
    // SAFETY: `MaybeUninit::write` above initialised the whole payload (`T` is `Copy`
    // plain data without padding), which is all `assume_init` requires.
    #[allow(unsafe_code)]
    let sample = unsafe { sample.assume_init() };
    sample.send().map(|_| ()).map_err(PublishFailure::Send)
}

fn drain<T: WirePayload>(
    subscriber: &Subscriber<Svc, T, ()>,
    stats: &mut DaemonPortStats,
    f: &mut dyn FnMut(&T),
) -> usize {
    let mut n = 0;
    while n < MAX_DRAIN {
        match subscriber.receive() {
            Ok(Some(sample)) => {
                f(sample.payload());
                n += 1;
            }
            Ok(None) => break,
            Err(_) => {
                stats.receive_failures += 1;
                break;
            }
        }
    }
    stats.commands_received += n as u64;
    n
}
