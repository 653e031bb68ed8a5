//! Shared by the ipc tests: unique prefixes, a stand-in for the daemon's policy, a
//! publishing loop.
#![allow(dead_code)]

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use vf_daemon::ipc::{DaemonPorts, monotonic_ns};
use vf_daemon::wire::*;

/// A prefix no other test (or test process) uses.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "vf/test-{}-{}-{tag}/",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// Paths the stand-in daemon has.
pub const PATHS: u32 = 3;

/// A stand-in for the daemon's request policy: the first client to enable holds the
/// lease; others are refused; a path index past `PATHS` is a bad value.
#[derive(Debug, Default)]
pub struct Policy {
    pub lease_holder: u64,
    pub operating_state: u32,
    pub mode: u32,
    pub path_index: u32,
}

impl Policy {
    pub fn handle(&mut self, r: &Request) -> Response {
        let mut resp = match r.kind() {
            _ if r.version != REQUEST_VERSION => {
                let mut x = Response::reject(r, RejectReason::WrongVersion);
                x.detail_u64 = u64::from(REQUEST_VERSION);
                x
            }
            Err(_) => {
                let mut x = Response::reject(r, RejectReason::UnknownKind);
                x.detail_u64 = u64::from(r.kind);
                x
            }
            Ok(RequestKind::Ping) => Response::accept(r),
            Ok(RequestKind::Disable) => {
                if self.lease_holder == r.client_id {
                    self.lease_holder = 0;
                }
                self.operating_state = OperatingStateCode::Disabled.code();
                Response::accept(r)
            }
            Ok(_) if self.lease_holder != 0 && self.lease_holder != r.client_id => {
                let mut x = Response::reject(r, RejectReason::LeaseHeld);
                x.detail_u64 = self.lease_holder;
                x
            }
            Ok(RequestKind::Enable) => {
                self.lease_holder = r.client_id;
                self.operating_state = OperatingStateCode::Enabled.code();
                Response::accept(r)
            }
            Ok(RequestKind::SetMode) => match ModeCode::from_code(r.mode) {
                Ok(_) => {
                    self.mode = r.mode;
                    Response::accept(r)
                }
                Err(_) => {
                    let mut x = Response::reject(r, RejectReason::BadValue);
                    x.field = FieldCode::Mode.code();
                    x.detail_u64 = u64::from(r.mode);
                    x
                }
            },
            Ok(RequestKind::SetPath) if r.path_index >= PATHS => {
                let mut x = Response::reject(r, RejectReason::BadValue);
                x.field = FieldCode::PathIndex.code();
                x.detail_u64 = u64::from(r.path_index);
                x
            }
            Ok(RequestKind::SetPath) => {
                self.path_index = r.path_index;
                Response::accept(r)
            }
            Ok(RequestKind::SetGains) => {
                let g = r.gains[GAIN_ADMITTANCE];
                if g.is_finite() && g < 0.0 {
                    let mut x = Response::reject(r, RejectReason::BadValue);
                    x.field = FieldCode::AdmittanceGain.code();
                    x.detail_f64 = g;
                    x
                } else {
                    Response::accept(r)
                }
            }
        };
        resp.lease_holder = self.lease_holder;
        resp.operating_state = self.operating_state;
        resp.mode = self.mode;
        resp.path_index = self.path_index;
        resp.time_ns = monotonic_ns();
        resp
    }
}

/// The five records of cycle `seq`.
pub fn cycle_records(
    seq: u64,
    policy: &Policy,
) -> (
    FixtureState,
    JointState,
    JointState,
    CartesianPose,
    OperatingStateMsg,
) {
    let t = monotonic_ns();
    let mut s = FixtureState::zeroed();
    s.seq = seq;
    s.time_ns = t;
    s.dof = 7;
    s.q_measured[0] = seq as f64 * 1e-3;
    s.operating_state = policy.operating_state;
    s.mode = policy.mode;
    s.path_index = policy.path_index;
    s.commands.lease_holder = policy.lease_holder;
    let mut js = JointState::zeroed();
    js.dof = 7;
    js.seq = seq;
    js.time_ns = t;
    js.position[0] = seq as f64 * 1e-3;
    let mut cp = CartesianPose::zeroed();
    cp.seq = seq;
    cp.time_ns = t;
    cp.position_m = [0.1, 0.2, seq as f64 * 1e-6];
    let mut os = OperatingStateMsg::zeroed();
    os.state = policy.operating_state;
    os.seq = seq;
    os.time_ns = t;
    os.is_homed = 1;
    (s, js, js, cp, os)
}

/// What a running stand-in daemon saw.
#[derive(Debug, Default)]
pub struct Seen {
    pub forces: Vec<ForceCommand>,
    pub velocities: Vec<VelocityCommand>,
    pub hand_forces: Vec<HandForce>,
    pub requests: u64,
}

/// A stand-in daemon publishing every `period` on its own thread until `stop`.
pub struct Running {
    pub stop: Arc<AtomicBool>,
    pub seen: Arc<Mutex<Seen>>,
    pub boot_id: u64,
    pub handle: JoinHandle<DaemonPorts>,
}

impl Running {
    pub fn stop(self) -> DaemonPorts {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().expect("the daemon thread panicked")
    }
}

pub fn run_daemon(mut ports: DaemonPorts, period: Duration) -> Running {
    let stop = Arc::new(AtomicBool::new(false));
    let seen = Arc::new(Mutex::new(Seen::default()));
    let boot_id = ports.boot_id();
    let (stop2, seen2) = (stop.clone(), seen.clone());
    let handle = std::thread::spawn(move || {
        let mut policy = Policy::default();
        let mut seq = 0u64;
        // Bounded: a test that forgets to stop it ends after 60 s.
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        while !stop2.load(Ordering::Relaxed) && std::time::Instant::now() < deadline {
            let (s, m, sp, cp, os) = cycle_records(seq, &policy);
            ports
                .publish_state(&s, &m, &sp, &cp, &os)
                .expect("publish_state");
            {
                let mut seen = seen2.lock().unwrap();
                ports.drain_force(&mut |c| seen.forces.push(*c));
                ports.drain_velocity(&mut |c| seen.velocities.push(*c));
                ports.drain_hand_force(&mut |c| seen.hand_forces.push(*c));
                let n = ports
                    .poll_requests(&mut |r| policy.handle(r))
                    .expect("poll_requests");
                seen.requests += n as u64;
            }
            seq += 1;
            std::thread::sleep(period);
        }
        ports
    });
    Running {
        stop,
        seen,
        boot_id,
        handle,
    }
}
