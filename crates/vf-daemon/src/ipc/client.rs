//! [`Client`]: a process's attachment to a daemon, which survives the daemon.
//!
//! A client owns its own iceoryx2 node and one port per service. It keeps the newest
//! record of each state service, waits on `state_event` instead of polling, sends
//! commands stamped with its id and an increasing `seq`, and sends control requests
//! and waits (bounded) for their responses.
//!
//! # Reconnection
//!
//! When no `state` arrives for [`ClientOptions::daemon_timeout`], the client reads the
//! daemon's presence service (without opening it). A daemon that is gone (no presence
//! service), dead (killed; its node is dead) or replaced (another live node) makes the
//! client drop all its ports and its node ([`Client::is_connected`] turns false);
//! every later call tries to attach again, at most once per
//! [`ClientOptions::reconnect_interval`] (counted in
//! [`ClientStats::reconnect_attempts`] and, when it succeeds,
//! [`ClientStats::reconnects`]). A daemon that restarts faster than the timeout is
//! seen through the records' `boot_id`: its first record counts as newer even though
//! its `seq` started again (iceoryx2 connects the old ports to the new daemon's).

use core::time::Duration;
use std::time::Instant;

use iceoryx2::node::{Node, NodeBuilder};
use iceoryx2::port::client::Client as RequestClient;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{BackpressureStrategy, NodeName, SignalHandlingMode};

use super::clock::{monotonic_ns, random_id};
use super::names::ServiceNames;
use super::presence::{DaemonStatus, probe};
use super::services::{open_control, open_event, open_pubsub};
use super::{IpcError, Svc};
use crate::wire::{
    CartesianPose, FORCE_COMMAND_VERSION, FixtureState, ForceCommand, GAIN_ADMITTANCE,
    GAIN_PATH_ATTRACTION, GAIN_TELEOP_SPEED, HAND_FORCE_VERSION, HandForce, JointState, ModeCode,
    OperatingStateMsg, RESPONSE_VERSION, RejectReason, Request, RequestKind, Response,
    VELOCITY_COMMAND_VERSION, VelocityCommand, WirePayload,
};

/// The longest single wait inside [`Client::wait_state`] before the client checks its
/// connection again.
const WAIT_SLICE: Duration = Duration::from_millis(20);
/// The poll interval while waiting for a response.
const RESPONSE_POLL: Duration = Duration::from_micros(100);
/// Most samples one drain takes from one subscriber.
const MAX_DRAIN: usize = 64;

/// Options of [`Client::attach`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ClientOptions {
    /// How long `attach` waits for a daemon to appear (0: fail at once).
    pub attach_timeout: Duration,
    /// How long a request waits for its response.
    pub request_timeout: Duration,
    /// No `state` for this long makes the client check whether its daemon is alive.
    pub daemon_timeout: Duration,
    /// Least time between two attach attempts while disconnected.
    pub reconnect_interval: Duration,
    /// The iceoryx2 node's name (not unique).
    pub node_name: String,
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self {
            attach_timeout: Duration::ZERO,
            request_timeout: Duration::from_secs(1),
            daemon_timeout: Duration::from_millis(500),
            reconnect_interval: Duration::from_millis(100),
            node_name: "vf-client".to_owned(),
        }
    }
}

/// Counters of a [`Client`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClientStats {
    /// Attach attempts after the first attach (while disconnected).
    pub reconnect_attempts: u64,
    /// Of those, the ones that succeeded.
    pub reconnects: u64,
    /// Times the client found its daemon gone, dead or replaced and dropped its ports.
    pub disconnects: u64,
    /// `state` records received.
    pub states_received: u64,
    /// Records dropped because their `version` is not this client's.
    pub wrong_version_records: u64,
    /// Receive calls that failed.
    pub receive_failures: u64,
    /// Commands sent.
    pub commands_sent: u64,
    /// Requests sent.
    pub requests_sent: u64,
}

/// Gains for [`Client::set_gains`]; NaN leaves a gain unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    /// Admittance, m/(N·s): tip velocity per newton of handle force.
    pub admittance_m_per_ns: f64,
    /// Teleoperation speed at full deflection, m/s.
    pub teleop_speed_m_per_s: f64,
    /// Admittance ratio `k_r` of eq. (4), dimensionless, `0..=1`.
    pub path_attraction_per_s: f64,
}

impl Gains {
    /// Every gain unchanged.
    pub const UNCHANGED: Self = Self {
        admittance_m_per_ns: f64::NAN,
        teleop_speed_m_per_s: f64::NAN,
        path_attraction_per_s: f64::NAN,
    };
}

/// The ports of one attachment (dropped together when the daemon is gone).
struct Ports {
    state: Subscriber<Svc, FixtureState, ()>,
    measured_js: Subscriber<Svc, JointState, ()>,
    setpoint_js: Subscriber<Svc, JointState, ()>,
    measured_cp: Subscriber<Svc, CartesianPose, ()>,
    operating_state: Subscriber<Svc, OperatingStateMsg, ()>,
    listener: Listener<Svc>,
    servo_cf: Publisher<Svc, ForceCommand, ()>,
    servo_cv: Publisher<Svc, VelocityCommand, ()>,
    hand_force: Publisher<Svc, HandForce, ()>,
    control: RequestClient<Svc, Request, (), Response, ()>,
    /// The daemon's node id when attached.
    daemon_node: Option<u128>,
    node: Node<Svc>,
}

impl Ports {
    fn open(names: &ServiceNames, node_name: &str) -> Result<Self, IpcError> {
        let name = NodeName::new(node_name)
            .map_err(|e| IpcError::iceoryx(node_name, "make the node name", e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| IpcError::iceoryx(node_name, "create the node", e))?;
        let presence = probe(names, node.config())?;
        if !matches!(presence.status, DaemonStatus::Running { .. }) {
            return Err(IpcError::NoDaemon {
                prefix: names.prefix.clone(),
            });
        }
        let sub_err = |e, n: &str| IpcError::iceoryx(n, "create the subscriber", e);
        let pub_err = |e, n: &str| IpcError::iceoryx(n, "create the publisher", e);
        macro_rules! subscriber {
            ($t:ty, $name:expr) => {
                open_pubsub::<$t>(&node, $name)?
                    .subscriber_builder()
                    .create()
                    .map_err(|e| sub_err(e, $name))?
            };
        }
        macro_rules! publisher {
            ($t:ty, $name:expr) => {
                open_pubsub::<$t>(&node, $name)?
                    .publisher_builder()
                    .max_loaned_samples(1)
                    .backpressure_strategy(BackpressureStrategy::DiscardData)
                    .create()
                    .map_err(|e| pub_err(e, $name))?
            };
        }
        Ok(Self {
            state: subscriber!(FixtureState, &names.state),
            measured_js: subscriber!(JointState, &names.measured_js),
            setpoint_js: subscriber!(JointState, &names.setpoint_js),
            measured_cp: subscriber!(CartesianPose, &names.measured_cp),
            operating_state: subscriber!(OperatingStateMsg, &names.operating_state),
            listener: open_event(&node, &names.state_event)?
                .listener_builder()
                .create()
                .map_err(|e| IpcError::iceoryx(&names.state_event, "create the listener", e))?,
            servo_cf: publisher!(ForceCommand, &names.servo_cf),
            servo_cv: publisher!(VelocityCommand, &names.servo_cv),
            hand_force: publisher!(HandForce, &names.sim_hand_force),
            control: open_control(&node, &names.control)?
                .client_builder()
                .create()
                .map_err(|e| IpcError::iceoryx(&names.control, "create the client", e))?,
            daemon_node: presence.node_id,
            node,
        })
    }
}

/// Takes every pending sample of `subscriber`, keeps the newest of this client's
/// version in `slot`; returns whether one was kept.
fn drain_newest<T: WirePayload>(
    subscriber: &Subscriber<Svc, T, ()>,
    slot: &mut T,
    stats: &mut ClientStats,
) -> bool {
    let mut newest = None;
    for _ in 0..MAX_DRAIN {
        match subscriber.receive() {
            // Holding the previous sample until the next one replaces it borrows at
            // most two at once, and copies only the newest out.
            Ok(Some(sample)) => {
                if sample.payload().version() == T::VERSION {
                    newest = Some(sample);
                } else {
                    stats.wrong_version_records += 1;
                }
            }
            Ok(None) => break,
            Err(_) => {
                stats.receive_failures += 1;
                break;
            }
        }
    }
    match newest {
        Some(sample) => {
            *slot = *sample.payload();
            true
        }
        None => false,
    }
}

/// One process's attachment to the daemon of a prefix. See the module docs.
pub struct Client {
    names: ServiceNames,
    options: ClientOptions,
    client_id: u64,
    ports: Option<Ports>,
    state: Box<FixtureState>,
    have_state: bool,
    measured_js: Option<JointState>,
    setpoint_js: Option<JointState>,
    measured_cp: Option<CartesianPose>,
    operating_state: Option<OperatingStateMsg>,
    /// `(boot_id, seq)` of the last state returned.
    returned: Option<(u64, u64)>,
    last_state_at: Instant,
    last_probe_at: Instant,
    next_attach_at: Instant,
    command_seq: u64,
    request_seq: u64,
    stats: ClientStats,
}

impl core::fmt::Debug for Client {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Client")
            .field("prefix", &self.names.prefix)
            .field("client_id", &self.client_id)
            .field("connected", &self.ports.is_some())
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl Client {
    /// Attaches to the daemon of `prefix`: its own node, subscribers of the state
    /// services, a listener of `state_event`, publishers of the command services, a
    /// `control` client, and a random nonzero client id. Waits up to
    /// [`ClientOptions::attach_timeout`] for a daemon; fails with
    /// [`IpcError::NoDaemon`] (or the error of the last attempt) after it.
    pub fn attach(prefix: &str, options: ClientOptions) -> Result<Self, IpcError> {
        let names = ServiceNames::new(prefix)?;
        let deadline = Instant::now() + options.attach_timeout;
        let ports = loop {
            match Ports::open(&names, &options.node_name) {
                Ok(p) => break p,
                Err(e @ IpcError::InvalidPrefix { .. }) => return Err(e),
                Err(e) => {
                    if Instant::now() >= deadline {
                        return Err(e);
                    }
                    std::thread::sleep(options.reconnect_interval.min(Duration::from_millis(20)));
                }
            }
        };
        let now = Instant::now();
        Ok(Self {
            names,
            options,
            client_id: random_id(),
            ports: Some(ports),
            state: Box::new(FixtureState::zeroed()),
            have_state: false,
            measured_js: None,
            setpoint_js: None,
            measured_cp: None,
            operating_state: None,
            returned: None,
            last_state_at: now,
            last_probe_at: now,
            next_attach_at: now,
            command_seq: 0,
            request_seq: 0,
            stats: ClientStats::default(),
        })
    }

    /// This client's id (nonzero; in every command and request it sends).
    pub fn client_id(&self) -> u64 {
        self.client_id
    }

    /// The prefix.
    pub fn prefix(&self) -> &str {
        &self.names.prefix
    }

    /// Whether the client has its ports (attached to a daemon it has not found gone).
    pub fn is_connected(&self) -> bool {
        self.ports.is_some()
    }

    /// The counters.
    pub fn stats(&self) -> ClientStats {
        self.stats
    }

    /// The newest `state` record (draining every pending one), or `None` before the
    /// first.
    pub fn latest_state(&mut self) -> Option<&FixtureState> {
        self.poll();
        if !self.have_state {
            return None;
        }
        self.returned = Some((self.state.boot_id, self.state.seq));
        Some(&self.state)
    }

    /// Waits up to `timeout` for a `state` newer than the last one returned (by this
    /// or [`Self::latest_state`]): a higher `seq`, or another `boot_id` (a restarted
    /// daemon). Sleeps on `state_event`; re-attaches on the way when the daemon was
    /// replaced. [`IpcError::Timeout`] when connected, [`IpcError::Disconnected`] when
    /// not.
    pub fn wait_state(&mut self, timeout: Duration) -> Result<&FixtureState, IpcError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.poll();
            if self.has_new_state() {
                break;
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(match self.ports {
                    Some(_) => IpcError::Timeout {
                        prefix: self.names.prefix.clone(),
                        what: "a new state",
                        waited: timeout,
                    },
                    None => self.disconnected(),
                });
            }
            let slice = (deadline - now).min(WAIT_SLICE);
            let waited = match &self.ports {
                Some(p) => p.listener.timed_wait(|_| {}, slice).is_ok(),
                None => false,
            };
            if !waited {
                std::thread::sleep(slice.min(self.options.reconnect_interval));
            }
        }
        self.returned = Some((self.state.boot_id, self.state.seq));
        Ok(&self.state)
    }

    /// The newest `measured_js` record.
    pub fn latest_measured_js(&mut self) -> Option<&JointState> {
        self.poll();
        self.measured_js.as_ref()
    }

    /// The newest `setpoint_js` record.
    pub fn latest_setpoint_js(&mut self) -> Option<&JointState> {
        self.poll();
        self.setpoint_js.as_ref()
    }

    /// The newest `measured_cp` record.
    pub fn latest_measured_cp(&mut self) -> Option<&CartesianPose> {
        self.poll();
        self.measured_cp.as_ref()
    }

    /// The newest `operating_state` record.
    pub fn latest_operating_state(&mut self) -> Option<&OperatingStateMsg> {
        self.poll();
        self.operating_state.as_ref()
    }

    /// Requests `Enable` (takes the command lease when no client holds it).
    pub fn enable(&mut self) -> Result<Response, IpcError> {
        self.request(Request::new(RequestKind::Enable))
    }

    /// Requests `Disable` (releases the lease).
    pub fn disable(&mut self) -> Result<Response, IpcError> {
        self.request(Request::new(RequestKind::Disable))
    }

    /// Requests `SetMode`.
    pub fn set_mode(&mut self, mode: ModeCode) -> Result<Response, IpcError> {
        self.request(Request {
            mode: mode.code(),
            ..Request::new(RequestKind::SetMode)
        })
    }

    /// Requests `SetPath` (the index of a path of the scene).
    pub fn set_path(&mut self, path_index: u32) -> Result<Response, IpcError> {
        self.request(Request {
            path_index,
            ..Request::new(RequestKind::SetPath)
        })
    }

    /// Requests `SetGains` (NaN gains stay unchanged).
    pub fn set_gains(&mut self, gains: Gains) -> Result<Response, IpcError> {
        let mut r = Request::new(RequestKind::SetGains);
        r.gains[GAIN_ADMITTANCE] = gains.admittance_m_per_ns;
        r.gains[GAIN_TELEOP_SPEED] = gains.teleop_speed_m_per_s;
        r.gains[GAIN_PATH_ATTRACTION] = gains.path_attraction_per_s;
        self.request(r)
    }

    /// Requests `Ping` (the response carries the daemon's state and lease holder).
    pub fn ping(&mut self) -> Result<Response, IpcError> {
        self.request(Request::new(RequestKind::Ping))
    }

    /// Sends `request` with this client's id and the next `request_seq` (its other
    /// fields as given) and waits up to [`ClientOptions::request_timeout`] for the
    /// response: `Ok` when accepted, [`IpcError::Rejected`] with the reason and the
    /// whole response when rejected.
    pub fn request(&mut self, mut request: Request) -> Result<Response, IpcError> {
        if !self.ensure_connected() {
            return Err(self.disconnected());
        }
        self.request_seq += 1;
        request.client_id = self.client_id;
        request.request_seq = self.request_seq;
        let Some(ports) = self.ports.as_ref() else {
            return Err(self.disconnected());
        };
        let pending = ports
            .control
            .send_copy(request)
            .map_err(|e| IpcError::iceoryx(&self.names.control, "send a request", e))?;
        self.stats.requests_sent += 1;
        if pending.number_of_server_connections() == 0 {
            drop(pending);
            self.check_daemon(true);
            return Err(if self.ports.is_some() {
                IpcError::NoDaemon {
                    prefix: self.names.prefix.clone(),
                }
            } else {
                self.disconnected()
            });
        }
        let deadline = Instant::now() + self.options.request_timeout;
        let response = loop {
            match pending.receive() {
                Ok(Some(r)) if r.payload().request_seq == request.request_seq => {
                    break *r.payload();
                }
                Ok(_) => {}
                Err(e) => {
                    return Err(IpcError::iceoryx(
                        &self.names.control,
                        "receive the response",
                        e,
                    ));
                }
            }
            if Instant::now() >= deadline {
                return Err(IpcError::Timeout {
                    prefix: self.names.prefix.clone(),
                    what: "the control response",
                    waited: self.options.request_timeout,
                });
            }
            std::thread::sleep(RESPONSE_POLL);
        };
        if response.version != RESPONSE_VERSION {
            return Err(IpcError::Rejected {
                reason: RejectReason::WrongVersion,
                detail: response,
            });
        }
        if response.is_accepted() {
            return Ok(response);
        }
        match response.reason() {
            Ok(reason) => Err(IpcError::Rejected {
                reason,
                detail: response,
            }),
            Err(source) => Err(IpcError::BadResponse {
                prefix: self.names.prefix.clone(),
                source,
            }),
        }
    }

    /// Publishes a hands-on force on `servo_cf` (N and N·m, tool frame).
    pub fn send_force(
        &mut self,
        force_tool_n: [f64; 3],
        torque_tool_nm: [f64; 3],
    ) -> Result<(), IpcError> {
        let (client_id, seq, time_ns) = self.next_command()?;
        let record = ForceCommand {
            version: FORCE_COMMAND_VERSION,
            _pad: 0,
            client_id,
            seq,
            time_ns,
            force_tool_n,
            torque_tool_nm,
        };
        self.send(|p| p.servo_cf.send_copy(record), |n| &n.servo_cf)
    }

    /// Publishes a teleoperation deflection on `servo_cv` (full deflection 1 per axis,
    /// tool frame; the rotation is 0).
    pub fn send_velocity(&mut self, linear_tool: [f64; 3]) -> Result<(), IpcError> {
        let (client_id, seq, time_ns) = self.next_command()?;
        let record = VelocityCommand {
            version: VELOCITY_COMMAND_VERSION,
            _pad: 0,
            client_id,
            seq,
            time_ns,
            linear_tool,
            angular_tool: [0.0; 3],
        };
        self.send(|p| p.servo_cv.send_copy(record), |n| &n.servo_cv)
    }

    /// Publishes the simulated hand's force on `sim/hand_force` (N, robot frame).
    pub fn send_hand_force(&mut self, force_robot_n: [f64; 3]) -> Result<(), IpcError> {
        let (client_id, seq, time_ns) = self.next_command()?;
        let record = HandForce {
            version: HAND_FORCE_VERSION,
            _pad: 0,
            client_id,
            seq,
            time_ns,
            force_robot_n,
        };
        self.send(|p| p.hand_force.send_copy(record), |n| &n.sim_hand_force)
    }

    fn next_command(&mut self) -> Result<(u64, u64, u64), IpcError> {
        if !self.ensure_connected() {
            return Err(self.disconnected());
        }
        self.command_seq += 1;
        Ok((self.client_id, self.command_seq, monotonic_ns()))
    }

    fn send(
        &mut self,
        send: impl FnOnce(&Ports) -> Result<usize, iceoryx2::port::SendError>,
        service: fn(&ServiceNames) -> &String,
    ) -> Result<(), IpcError> {
        let Some(ports) = self.ports.as_ref() else {
            return Err(self.disconnected());
        };
        send(ports).map_err(|e| IpcError::iceoryx(service(&self.names), "send a command", e))?;
        self.stats.commands_sent += 1;
        Ok(())
    }

    fn disconnected(&self) -> IpcError {
        IpcError::Disconnected {
            prefix: self.names.prefix.clone(),
        }
    }

    fn has_new_state(&self) -> bool {
        if !self.have_state {
            return false;
        }
        let now = (self.state.boot_id, self.state.seq);
        match self.returned {
            None => true,
            Some((boot, seq)) => now.0 != boot || now.1 > seq,
        }
    }

    /// Re-attaches when disconnected and due; returns whether ports are open.
    fn ensure_connected(&mut self) -> bool {
        if self.ports.is_some() {
            return true;
        }
        let now = Instant::now();
        if now < self.next_attach_at {
            return false;
        }
        self.next_attach_at = now + self.options.reconnect_interval;
        self.stats.reconnect_attempts += 1;
        match Ports::open(&self.names, &self.options.node_name) {
            Ok(p) => {
                self.ports = Some(p);
                self.stats.reconnects += 1;
                self.last_state_at = now;
                self.last_probe_at = now;
                true
            }
            Err(_) => false,
        }
    }

    /// Drains every subscriber, then checks the daemon when the states stopped.
    fn poll(&mut self) {
        self.ensure_connected();
        let Some(p) = self.ports.as_ref() else {
            return;
        };
        let stats = &mut self.stats;
        if drain_newest(&p.state, &mut *self.state, stats) {
            self.have_state = true;
            stats.states_received += 1;
            self.last_state_at = Instant::now();
        }
        let mut js = self.measured_js.unwrap_or_else(JointState::zeroed);
        if drain_newest(&p.measured_js, &mut js, stats) {
            self.measured_js = Some(js);
        }
        let mut js = self.setpoint_js.unwrap_or_else(JointState::zeroed);
        if drain_newest(&p.setpoint_js, &mut js, stats) {
            self.setpoint_js = Some(js);
        }
        let mut cp = self.measured_cp.unwrap_or_else(CartesianPose::zeroed);
        if drain_newest(&p.measured_cp, &mut cp, stats) {
            self.measured_cp = Some(cp);
        }
        let mut os = self
            .operating_state
            .unwrap_or_else(OperatingStateMsg::zeroed);
        if drain_newest(&p.operating_state, &mut os, stats) {
            self.operating_state = Some(os);
        }
        self.check_daemon(false);
    }

    /// When the states stopped for the daemon timeout (or `now`), reads the presence
    /// service and drops the ports if the daemon is gone, dead or replaced.
    fn check_daemon(&mut self, now: bool) {
        let Some(p) = self.ports.as_ref() else {
            return;
        };
        let t = Instant::now();
        let timeout = self.options.daemon_timeout;
        if !now
            && (t.duration_since(self.last_state_at) < timeout
                || t.duration_since(self.last_probe_at) < timeout)
        {
            return;
        }
        self.last_probe_at = t;
        let gone = match probe(&self.names, p.node.config()) {
            Ok(presence) => match presence.status {
                DaemonStatus::Running { .. } => presence.node_id != p.daemon_node,
                DaemonStatus::NotRunning | DaemonStatus::Dead { .. } => true,
                // Starting or stopping: look again after the next timeout.
                DaemonStatus::Changing { .. } => false,
            },
            Err(_) => false,
        };
        if gone {
            self.ports = None;
            self.stats.disconnects += 1;
            self.next_attach_at = t;
        }
    }
}
