//! The command lease and the request and command policy, as the IO thread applies it.
//!
//! Pure logic on the wire records and a clock value passed in (ns, `CLOCK_MONOTONIC`),
//! so that it is tested without shared memory and replayed exactly. The IO thread
//! hands its result to the control thread as an [`Intent`] (what the clients want:
//! enabled or not, the mode, the gains, who holds the lease and when it was last
//! heard) and [`InputSample`]s (the lease holder's newest command, valid or not).
//!
//! # Decisions
//!
//! * **One commanding client.** The first client to `enable` takes the command lease;
//!   it keeps it until it disables, or until it has sent nothing (no command, no hand
//!   force, no request) for `lease_timeout`. Then the lease is free and motion is
//!   disabled: the next client to enable takes over. Another client's `enable`,
//!   `mode`, `path` and `gains` requests are rejected with `LeaseHeld` (the holder's
//!   id in `detail_u64`), its commands are rejected and counted (`NotLeaseHolder`,
//!   its id in the state's `last_rejected_client`). `ping` is answered for everybody
//!   and keeps a holder's lease alive. `disable` is served for everybody: any client
//!   can stop the robot (and the lease is then free).
//! * **FAULT.** In FAULT only `enable` (which leaves it), `disable` and `ping` are
//!   served; `mode`, `path` and `gains` are answered `FaultNeedsEnable`.
//! * **No lease, no motion.** Commands while nobody holds the lease are rejected
//!   (`Disabled`); so are commands from the holder in the wrong mode (`servo_cv` in
//!   hands-on mode, `servo_cf` in teleoperation or when the hands-on force comes from
//!   the robot's own sensor).
//! * **A bad command holds at once.** A holder's command that is not finite or over a
//!   bound is rejected and also handed to the control thread as an invalid sample, so
//!   the robot holds (`SafetyCode::CommandRejected`) instead of continuing on the
//!   previous command until the watchdog.
//! * **Sequence numbers.** A holder's command whose `seq` is not above the last
//!   accepted one of its kind is rejected (`StaleSeq`): a delayed duplicate never
//!   overrides a newer command. A new lease starts the count afresh, and without a
//!   command: the previous holder's last one (still fresh after a quick take-over) is
//!   not applied under the new lease ([`Intent::lease_start_serial`]).
//! * **The simulated hand is the world, not a command.** `sim/hand_force` records are
//!   accepted from the lease holder only (the operator process that enabled), bounded
//!   like `servo_cf`; a hand that falls silent for `command_timeout` lets go (zero
//!   force).
//! * **Gains.** Admittance `k` in `(0, 0.1]` m/(N·s), teleoperation speed in
//!   `(0, 0.1]` m/s, `k_r` in `[0, 1]` (dimensionless, eq. 4); NaN leaves a gain as it
//!   is. Only path 0 exists (a scene has one path).

use crate::wire::{
    CommandRejectCode, CommandStatusWire, FieldCode, ForceCommand, GAIN_ADMITTANCE,
    GAIN_PATH_ATTRACTION, GAIN_TELEOP_SPEED, HandForce, ModeCode, OperatingStateCode,
    REQUEST_VERSION, RejectReason, Request, RequestKind, Response, VelocityCommand,
};

use super::config::{DaemonConfig, ForceSource, Mode};

/// What the clients want, as the IO thread hands it to the control thread.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intent {
    /// A client holds the lease and motion is enabled.
    pub enabled: bool,
    /// Increases with every accepted `enable` (the control thread re-enables the
    /// controller, out of FAULT too, when it changes).
    pub enable_epoch: u64,
    /// The mode.
    pub mode: Mode,
    /// Admittance `k`, m/(N·s).
    pub admittance_gain: f64,
    /// Teleoperation speed at full deflection, m/s.
    pub teleop_gain: f64,
    /// `k_r` of eq. (4), dimensionless.
    pub k_r: f64,
    /// Increases when a gain changes.
    pub gains_epoch: u64,
    /// The lease holder (0: none).
    pub lease_holder: u64,
    /// When the holder was last heard (ns, daemon clock).
    pub holder_seen_ns: u64,
    /// The newest [`InputSample::serial`] when the current lease began: samples up to
    /// it are an earlier lease's, not this holder's.
    pub lease_start_serial: u64,
    /// The command counters for the state record.
    pub commands: CommandStatusWire,
}

/// The lease holder's newest command, as the control thread takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InputSample {
    /// 0: nothing yet; increases with every sample.
    pub serial: u64,
    /// `servo_cf` force (tool frame, N) or `servo_cv` deflection (tool frame).
    pub value: [f64; 3],
    /// The sample is a command of this kind.
    pub kind: InputKind,
    /// False: the holder's newest command was rejected (hold).
    pub valid: bool,
    /// When the IO thread received it (ns, daemon clock).
    pub received_ns: u64,
}

/// The kind of an [`InputSample`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    /// No command yet.
    None,
    /// `servo_cf`: a hands-on force from an external sensor.
    Force,
    /// `servo_cv`: a teleoperation deflection.
    Velocity,
}

impl InputSample {
    /// Nothing received.
    pub const NONE: Self = Self {
        serial: 0,
        value: [0.0; 3],
        kind: InputKind::None,
        valid: false,
        received_ns: 0,
    };
}

/// The simulated hand's newest force (robot frame, N).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandSample {
    /// 0: nothing yet.
    pub serial: u64,
    /// Force on the handle, robot frame, N.
    pub force_robot_n: [f64; 3],
    /// When the IO thread received it (ns, daemon clock).
    pub received_ns: u64,
}

impl HandSample {
    /// No hand.
    pub const NONE: Self = Self {
        serial: 0,
        force_robot_n: [0.0; 3],
        received_ns: 0,
    };
}

/// The limits the session checks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SessionLimits {
    /// A silent holder loses the lease after this long (ns).
    pub lease_timeout_ns: u64,
    /// Largest accepted force, N (norm).
    pub max_force_n: f64,
    /// Largest accepted deflection per axis.
    pub max_deflection: f64,
    /// Where the hands-on force comes from.
    pub force_source: ForceSource,
}

impl SessionLimits {
    /// The limits of `config`.
    pub fn from_config(config: &DaemonConfig) -> Self {
        Self {
            lease_timeout_ns: (config.lease_timeout_s * 1e9) as u64,
            max_force_n: config.max_force_n,
            max_deflection: config.max_deflection,
            force_source: config.force_source,
        }
    }
}

/// The session: the lease, the mode and gains, the command counters.
#[derive(Clone, Debug)]
pub struct Session {
    limits: SessionLimits,
    intent: Intent,
    last_force_seq: u64,
    last_velocity_seq: u64,
    last_hand_seq: u64,
    serial: u64,
    operating_state: OperatingStateCode,
    leases_expired: u64,
}

/// What a command record did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CommandOutcome {
    /// Taken: hand this sample to the control thread.
    Accepted(InputSample),
    /// Rejected from the holder: hand this invalid sample to the control thread
    /// (hold).
    RejectedHolder(InputSample),
    /// Rejected from someone else (or with no lease): counted only.
    Rejected,
}

impl Session {
    /// A session with no lease, in `mode`, with the scene's gains.
    pub fn new(limits: SessionLimits, mode: Mode, admittance: f64, teleop: f64, k_r: f64) -> Self {
        Self {
            limits,
            intent: Intent {
                enabled: false,
                enable_epoch: 0,
                mode,
                admittance_gain: admittance,
                teleop_gain: teleop,
                k_r,
                gains_epoch: 0,
                lease_holder: 0,
                holder_seen_ns: 0,
                lease_start_serial: 0,
                commands: CommandStatusWire::ZERO,
            },
            last_force_seq: 0,
            last_velocity_seq: 0,
            last_hand_seq: 0,
            serial: 0,
            operating_state: OperatingStateCode::Disabled,
            leases_expired: 0,
        }
    }

    /// The intent to hand to the control thread.
    pub fn intent(&self) -> &Intent {
        &self.intent
    }

    /// Leases that ended because their holder fell silent.
    pub fn leases_expired(&self) -> u64 {
        self.leases_expired
    }

    /// Tells the session the operating state the control thread last published
    /// (echoed in responses).
    pub fn observe_operating_state(&mut self, state: OperatingStateCode) {
        self.operating_state = state;
    }

    /// The lease watchdog: a holder silent for the lease timeout loses the lease and
    /// motion is disabled. Returns true when it expired now.
    pub fn tick(&mut self, now_ns: u64) -> bool {
        let i = &mut self.intent;
        if i.lease_holder != 0
            && now_ns.saturating_sub(i.holder_seen_ns) > self.limits.lease_timeout_ns
        {
            i.lease_holder = 0;
            i.enabled = false;
            i.commands.lease_holder = 0;
            self.leases_expired += 1;
            return true;
        }
        false
    }

    fn heard(&mut self, client: u64, now_ns: u64) {
        if client != 0 && client == self.intent.lease_holder {
            self.intent.holder_seen_ns = now_ns;
        }
    }

    fn response(&self, mut r: Response, now_ns: u64) -> Response {
        r.operating_state = self.operating_state.code();
        r.mode = mode_code(self.intent.mode).code();
        r.path_index = 0;
        r.lease_holder = self.intent.lease_holder;
        r.time_ns = now_ns;
        r
    }

    fn reject(&self, req: &Request, reason: RejectReason, now_ns: u64) -> Response {
        let mut r = Response::reject(req, reason);
        if reason == RejectReason::LeaseHeld {
            r.detail_u64 = self.intent.lease_holder;
        }
        self.response(r, now_ns)
    }

    fn bad_value(&self, req: &Request, field: FieldCode, value: f64, now_ns: u64) -> Response {
        let mut r = Response::reject(req, RejectReason::BadValue);
        r.field = field.code();
        r.detail_f64 = value;
        self.response(r, now_ns)
    }

    /// Answers one `control` request.
    pub fn on_request(&mut self, req: &Request, now_ns: u64) -> Response {
        if req.version != REQUEST_VERSION {
            let mut r = self.reject(req, RejectReason::WrongVersion, now_ns);
            r.detail_u64 = u64::from(REQUEST_VERSION);
            return r;
        }
        if req.client_id == 0 {
            return self.bad_value(req, FieldCode::ClientId, 0.0, now_ns);
        }
        self.heard(req.client_id, now_ns);
        let Ok(kind) = req.kind() else {
            let mut r = self.reject(req, RejectReason::UnknownKind, now_ns);
            r.detail_u64 = u64::from(req.kind);
            return r;
        };
        let holder = self.intent.lease_holder;
        let other_holds = holder != 0 && holder != req.client_id;
        let in_fault = self.operating_state == OperatingStateCode::Fault;
        match kind {
            RequestKind::Ping => self.response(Response::accept(req), now_ns),
            // Any client can stop the robot.
            RequestKind::Disable => {
                let i = &mut self.intent;
                i.lease_holder = 0;
                i.commands.lease_holder = 0;
                i.enabled = false;
                self.response(Response::accept(req), now_ns)
            }
            _ if other_holds => self.reject(req, RejectReason::LeaseHeld, now_ns),
            RequestKind::SetMode | RequestKind::SetPath | RequestKind::SetGains if in_fault => {
                self.reject(req, RejectReason::FaultNeedsEnable, now_ns)
            }
            RequestKind::Enable => {
                let i = &mut self.intent;
                if i.lease_holder != req.client_id {
                    // A new lease: its commands count their sequence afresh, and the
                    // previous lease's last command is not the new holder's.
                    self.last_force_seq = 0;
                    self.last_velocity_seq = 0;
                    self.last_hand_seq = 0;
                    i.lease_start_serial = self.serial;
                }
                i.lease_holder = req.client_id;
                i.commands.lease_holder = req.client_id;
                i.holder_seen_ns = now_ns;
                i.enabled = true;
                i.enable_epoch += 1;
                self.response(Response::accept(req), now_ns)
            }
            RequestKind::SetMode => match ModeCode::from_code(req.mode) {
                Ok(m) => {
                    self.intent.mode = match m {
                        ModeCode::HandsOn => Mode::HandsOn,
                        ModeCode::Teleop => Mode::Teleop,
                    };
                    self.response(Response::accept(req), now_ns)
                }
                Err(_) => self.bad_value(req, FieldCode::Mode, f64::from(req.mode), now_ns),
            },
            RequestKind::SetPath => {
                if req.path_index == 0 {
                    self.response(Response::accept(req), now_ns)
                } else {
                    self.bad_value(req, FieldCode::PathIndex, f64::from(req.path_index), now_ns)
                }
            }
            RequestKind::SetGains => self.set_gains(req, now_ns),
        }
    }

    fn set_gains(&mut self, req: &Request, now_ns: u64) -> Response {
        let g = req.gains;
        let checks = [
            (GAIN_ADMITTANCE, FieldCode::AdmittanceGain, 0.0, 0.1, false),
            (GAIN_TELEOP_SPEED, FieldCode::TeleopSpeed, 0.0, 0.1, false),
            (
                GAIN_PATH_ATTRACTION,
                FieldCode::PathAttraction,
                0.0,
                1.0,
                true,
            ),
        ];
        for (index, field, lo, hi, lo_inclusive) in checks {
            let v = g[index];
            if v.is_nan() {
                continue;
            }
            let above_lo = if lo_inclusive { v >= lo } else { v > lo };
            if !(v.is_finite() && above_lo && v <= hi) {
                return self.bad_value(req, field, v, now_ns);
            }
        }
        let i = &mut self.intent;
        let mut changed = false;
        for (slot, v) in [
            (&mut i.admittance_gain, g[GAIN_ADMITTANCE]),
            (&mut i.teleop_gain, g[GAIN_TELEOP_SPEED]),
            (&mut i.k_r, g[GAIN_PATH_ATTRACTION]),
        ] {
            if !v.is_nan() && *slot != v {
                *slot = v;
                changed = true;
            }
        }
        if changed {
            i.gains_epoch += 1;
        }
        self.response(Response::accept(req), now_ns)
    }

    fn count_reject(&mut self, client: u64, why: CommandRejectCode) {
        let c = &mut self.intent.commands;
        c.rejected += 1;
        c.last_reject_reason = why.code();
        c.last_rejected_client = client;
    }

    /// The common checks of a command record: version, lease, mode, seq. `Ok` when it
    /// may be validated further.
    fn admit(
        &mut self,
        version_ok: bool,
        client: u64,
        seq: u64,
        last_seq: u64,
        mode_ok: bool,
        now_ns: u64,
    ) -> Result<(), (CommandRejectCode, bool)> {
        let holder = self.intent.lease_holder;
        let is_holder = holder != 0 && client == holder;
        self.heard(client, now_ns);
        if !version_ok {
            return Err((CommandRejectCode::WrongVersion, is_holder));
        }
        if holder == 0 {
            return Err((CommandRejectCode::Disabled, false));
        }
        if !is_holder {
            return Err((CommandRejectCode::NotLeaseHolder, false));
        }
        if !mode_ok {
            return Err((CommandRejectCode::WrongMode, true));
        }
        if seq <= last_seq {
            // A stale duplicate is dropped without holding: a newer command is in.
            return Err((CommandRejectCode::StaleSeq, false));
        }
        Ok(())
    }

    fn outcome(
        &mut self,
        client: u64,
        result: Result<[f64; 3], (CommandRejectCode, bool)>,
        kind: InputKind,
        now_ns: u64,
    ) -> CommandOutcome {
        self.serial += 1;
        let mut sample = InputSample {
            serial: self.serial,
            value: [0.0; 3],
            kind,
            valid: false,
            received_ns: now_ns,
        };
        match result {
            Ok(v) => {
                self.intent.commands.accepted += 1;
                sample.value = v;
                sample.valid = true;
                CommandOutcome::Accepted(sample)
            }
            Err((why, holder)) => {
                self.count_reject(client, why);
                if holder {
                    CommandOutcome::RejectedHolder(sample)
                } else {
                    CommandOutcome::Rejected
                }
            }
        }
    }

    /// A `servo_cf` record.
    pub fn on_force(&mut self, c: &ForceCommand, now_ns: u64) -> CommandOutcome {
        let mode_ok =
            self.intent.mode == Mode::HandsOn && self.limits.force_source == ForceSource::ServoCf;
        let admitted = self.admit(
            c.version == crate::wire::FORCE_COMMAND_VERSION,
            c.client_id,
            c.seq,
            self.last_force_seq,
            mode_ok,
            now_ns,
        );
        let result = admitted.and_then(|()| {
            let all = c.force_tool_n.iter().chain(&c.torque_tool_nm);
            if !all.clone().all(|x| x.is_finite()) {
                return Err((CommandRejectCode::NotFinite, true));
            }
            if norm(&c.force_tool_n) > self.limits.max_force_n {
                return Err((CommandRejectCode::ForceOverBound, true));
            }
            Ok(c.force_tool_n)
        });
        if result.is_ok() {
            self.last_force_seq = c.seq;
        }
        self.outcome(c.client_id, result, InputKind::Force, now_ns)
    }

    /// A `servo_cv` record.
    pub fn on_velocity(&mut self, c: &VelocityCommand, now_ns: u64) -> CommandOutcome {
        let mode_ok = self.intent.mode == Mode::Teleop;
        let admitted = self.admit(
            c.version == crate::wire::VELOCITY_COMMAND_VERSION,
            c.client_id,
            c.seq,
            self.last_velocity_seq,
            mode_ok,
            now_ns,
        );
        let result = admitted.and_then(|()| {
            let all = c.linear_tool.iter().chain(&c.angular_tool);
            if !all.clone().all(|x| x.is_finite()) {
                return Err((CommandRejectCode::NotFinite, true));
            }
            let over = c
                .linear_tool
                .iter()
                .any(|x| x.abs() > self.limits.max_deflection);
            let rotates = c.angular_tool.iter().any(|x| *x != 0.0);
            if over || rotates {
                return Err((CommandRejectCode::VelocityOverBound, true));
            }
            Ok(c.linear_tool)
        });
        if result.is_ok() {
            self.last_velocity_seq = c.seq;
        }
        self.outcome(c.client_id, result, InputKind::Velocity, now_ns)
    }

    /// A `sim/hand_force` record: `Some` with the hand's new force when taken. A
    /// rejected one from the holder lets go (zero force) and is counted.
    pub fn on_hand_force(&mut self, c: &HandForce, now_ns: u64) -> Option<HandSample> {
        let admitted = self.admit(
            c.version == crate::wire::HAND_FORCE_VERSION,
            c.client_id,
            c.seq,
            self.last_hand_seq,
            true,
            now_ns,
        );
        let result = admitted.and_then(|()| {
            if !c.force_robot_n.iter().all(|x| x.is_finite()) {
                return Err((CommandRejectCode::NotFinite, true));
            }
            if norm(&c.force_robot_n) > self.limits.max_force_n {
                return Err((CommandRejectCode::ForceOverBound, true));
            }
            Ok(c.force_robot_n)
        });
        self.serial += 1;
        match result {
            Ok(f) => {
                self.last_hand_seq = c.seq;
                Some(HandSample {
                    serial: self.serial,
                    force_robot_n: f,
                    received_ns: now_ns,
                })
            }
            Err((why, holder)) => {
                self.count_reject(c.client_id, why);
                holder.then_some(HandSample {
                    serial: self.serial,
                    force_robot_n: [0.0; 3],
                    received_ns: now_ns,
                })
            }
        }
    }
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The wire code of a mode.
pub fn mode_code(mode: Mode) -> ModeCode {
    match mode {
        Mode::HandsOn => ModeCode::HandsOn,
        Mode::Teleop => ModeCode::Teleop,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{ForceCommand, HandForce, VelocityCommand};

    const MS: u64 = 1_000_000;

    fn limits() -> SessionLimits {
        SessionLimits {
            lease_timeout_ns: 1000 * MS,
            max_force_n: 20.0,
            max_deflection: 1.0,
            force_source: ForceSource::RobotSensor,
        }
    }

    fn session(mode: Mode) -> Session {
        Session::new(limits(), mode, 0.002, 0.005, 0.0)
    }

    fn request(kind: RequestKind, client: u64) -> Request {
        let mut r = Request::new(kind);
        r.client_id = client;
        r.request_seq = 1;
        r
    }

    fn velocity(client: u64, seq: u64, v: [f64; 3]) -> VelocityCommand {
        let mut c = VelocityCommand::zeroed();
        c.client_id = client;
        c.seq = seq;
        c.linear_tool = v;
        c
    }

    fn reason(r: &Response) -> RejectReason {
        r.reason().expect("known reason")
    }

    #[test]
    fn the_first_client_to_enable_holds_the_lease_and_others_are_refused() {
        let mut s = session(Mode::Teleop);
        let r = s.on_request(&request(RequestKind::Enable, 7), 0);
        assert!(r.is_accepted());
        assert_eq!((r.lease_holder, s.intent().enabled), (7, true));
        let r = s.on_request(&request(RequestKind::Enable, 9), MS);
        assert_eq!(reason(&r), RejectReason::LeaseHeld);
        assert_eq!(r.detail_u64, 7);
        for kind in [
            RequestKind::SetMode,
            RequestKind::SetGains,
            RequestKind::SetPath,
        ] {
            let r = s.on_request(&request(kind, 9), MS);
            assert_eq!(reason(&r), RejectReason::LeaseHeld, "{kind:?}");
        }
        assert!(
            s.on_request(&request(RequestKind::Ping, 9), MS)
                .is_accepted()
        );
        // Any client can stop the robot.
        let r = s.on_request(&request(RequestKind::Disable, 9), MS);
        assert!(r.is_accepted());
        assert_eq!((s.intent().lease_holder, s.intent().enabled), (0, false));
        // Then the other client can take over.
        assert!(
            s.on_request(&request(RequestKind::Enable, 9), MS)
                .is_accepted()
        );
        assert_eq!(s.intent().lease_holder, 9);
    }

    #[test]
    fn commands_are_checked_and_counted_with_their_reason() {
        let mut s = session(Mode::Teleop);
        // No lease yet.
        assert_eq!(
            s.on_velocity(&velocity(7, 1, [0.1, 0.0, 0.0]), 0),
            CommandOutcome::Rejected
        );
        assert_eq!(
            s.intent().commands.last_reject_reason,
            CommandRejectCode::Disabled.code()
        );
        s.on_request(&request(RequestKind::Enable, 7), 0);
        let ok = s.on_velocity(&velocity(7, 1, [0.1, 0.0, 0.0]), MS);
        assert!(matches!(ok, CommandOutcome::Accepted(x) if x.valid && x.value == [0.1, 0.0, 0.0]));
        // Not finite, over the bound, rotation: rejected from the holder => hold.
        for (seq, v, why) in [
            (2, [f64::NAN, 0.0, 0.0], CommandRejectCode::NotFinite),
            (3, [1.5, 0.0, 0.0], CommandRejectCode::VelocityOverBound),
        ] {
            let out = s.on_velocity(&velocity(7, seq, v), MS);
            assert!(
                matches!(out, CommandOutcome::RejectedHolder(x) if !x.valid),
                "{why:?}"
            );
            assert_eq!(s.intent().commands.last_reject_reason, why.code());
            assert_eq!(s.intent().commands.last_rejected_client, 7);
        }
        let mut rot = velocity(7, 4, [0.1, 0.0, 0.0]);
        rot.angular_tool = [0.0, 0.1, 0.0];
        assert!(matches!(
            s.on_velocity(&rot, MS),
            CommandOutcome::RejectedHolder(_)
        ));
        // A stale sequence number is dropped without a hold.
        assert_eq!(
            s.on_velocity(&velocity(7, 1, [0.1, 0.0, 0.0]), MS),
            CommandOutcome::Rejected
        );
        assert_eq!(
            s.intent().commands.last_reject_reason,
            CommandRejectCode::StaleSeq.code()
        );
        // Another client.
        assert_eq!(
            s.on_velocity(&velocity(9, 10, [0.1, 0.0, 0.0]), MS),
            CommandOutcome::Rejected
        );
        let c = s.intent().commands;
        assert_eq!(
            (c.last_reject_reason, c.last_rejected_client),
            (CommandRejectCode::NotLeaseHolder.code(), 9)
        );
        // A force in teleoperation is the wrong mode.
        let mut f = ForceCommand::zeroed();
        f.client_id = 7;
        f.seq = 1;
        assert!(matches!(
            s.on_force(&f, MS),
            CommandOutcome::RejectedHolder(_)
        ));
        assert_eq!(
            s.intent().commands.last_reject_reason,
            CommandRejectCode::WrongMode.code()
        );
        assert_eq!(s.intent().commands.accepted, 1);
        assert_eq!(s.intent().commands.rejected, 7);
    }

    #[test]
    fn a_silent_holder_loses_the_lease_and_a_heard_one_keeps_it() {
        let mut s = session(Mode::HandsOn);
        s.on_request(&request(RequestKind::Enable, 7), 0);
        let mut h = HandForce::zeroed();
        h.client_id = 7;
        for k in 1..20u64 {
            h.seq = k;
            assert!(s.on_hand_force(&h, k * 100 * MS).is_some());
            assert!(!s.tick(k * 100 * MS));
        }
        assert_eq!(s.intent().holder_seen_ns, 1900 * MS);
        assert!(!s.tick(2900 * MS));
        assert!(s.tick(2901 * MS), "silent for more than the lease timeout");
        assert_eq!((s.intent().lease_holder, s.intent().enabled), (0, false));
        assert_eq!(s.leases_expired(), 1);
        // An oversized hand force lets go.
        s.on_request(&request(RequestKind::Enable, 7), 3000 * MS);
        h.seq = 1;
        h.force_robot_n = [30.0, 0.0, 0.0];
        let let_go = s
            .on_hand_force(&h, 3000 * MS)
            .expect("the holder's hand lets go");
        assert_eq!(let_go.force_robot_n, [0.0; 3]);
    }

    #[test]
    fn gains_and_modes_are_validated_with_the_field_and_value() {
        let mut s = session(Mode::HandsOn);
        s.on_request(&request(RequestKind::Enable, 7), 0);
        let mut g = request(RequestKind::SetGains, 7);
        g.gains = [f64::NAN, f64::NAN, 1.5, f64::NAN];
        let r = s.on_request(&g, 0);
        assert_eq!(reason(&r), RejectReason::BadValue);
        assert_eq!(
            (r.field().expect("field"), r.detail_f64),
            (FieldCode::PathAttraction, 1.5)
        );
        g.gains = [0.004, f64::NAN, 0.5, f64::NAN];
        assert!(s.on_request(&g, 0).is_accepted());
        let i = s.intent();
        assert_eq!(
            (i.admittance_gain, i.teleop_gain, i.k_r, i.gains_epoch),
            (0.004, 0.005, 0.5, 1)
        );
        let mut m = request(RequestKind::SetMode, 7);
        m.mode = 5;
        assert_eq!(reason(&s.on_request(&m, 0)), RejectReason::BadValue);
        m.mode = ModeCode::Teleop.code();
        assert!(s.on_request(&m, 0).is_accepted());
        assert_eq!(s.intent().mode, Mode::Teleop);
        let mut p = request(RequestKind::SetPath, 7);
        p.path_index = 1;
        assert_eq!(reason(&s.on_request(&p, 0)), RejectReason::BadValue);
        // In FAULT only enable, disable and ping.
        s.observe_operating_state(OperatingStateCode::Fault);
        assert_eq!(reason(&s.on_request(&m, 0)), RejectReason::FaultNeedsEnable);
        assert!(
            s.on_request(&request(RequestKind::Enable, 7), 0)
                .is_accepted()
        );
        let mut v = request(RequestKind::Ping, 7);
        v.version = 99;
        assert_eq!(reason(&s.on_request(&v, 0)), RejectReason::WrongVersion);
    }
}
