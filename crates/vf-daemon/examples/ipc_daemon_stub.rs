//! A stand-in daemon for trying clients (Rust, Python, C) against the real services:
//! it opens the ports of a prefix, publishes a synthetic cycle every millisecond
//! (joint 0 ramps with the cycle index), serves `control` with the daemon's own policy
//! (`vf_daemon::daemon::Session`: the first client to enable holds the lease, `Ping`
//! and `Disable` always served, forces on `servo_cf` in hands-on mode),
//! counts the commands it receives, and stops after the given time.
//!
//! `cargo run --release -p vf-daemon --example ipc_daemon_stub -- [PREFIX] [SECONDS]`
//! (defaults `vf/stub/` and 10). It prints `READY boot_id=<hex>` once the ports are
//! open, and a summary of what it received at the end.

use std::time::{Duration, Instant};

use vf_daemon::daemon::{ForceSource, Mode, Session, SessionLimits, mode_code};
use vf_daemon::ipc::{DaemonOptions, DaemonPorts, monotonic_ns};
use vf_daemon::wire::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let prefix = args.next().unwrap_or_else(|| "vf/stub/".to_owned());
    let seconds: f64 = match args.next() {
        Some(s) => s.parse()?,
        None => 10.0,
    };
    let mut ports = DaemonPorts::open(&prefix, &DaemonOptions::default())?;
    println!("READY boot_id={:x}", ports.boot_id());

    let limits = SessionLimits {
        lease_timeout_ns: 1_000_000_000,
        max_force_n: 20.0,
        max_deflection: 1.0,
        force_source: ForceSource::ServoCf,
    };
    let mut session = Session::new(limits, Mode::HandsOn, 0.002, 0.005, 0.0);
    let (mut forces, mut velocities, mut hands) = (0u64, 0u64, 0u64);
    let mut last_force = ForceCommand::zeroed();
    let end = Instant::now() + Duration::from_secs_f64(seconds);
    let mut seq = 0u64;
    while Instant::now() < end {
        let t = monotonic_ns();
        let intent = *session.intent();
        let op_state = if intent.enabled {
            OperatingStateCode::Enabled.code()
        } else {
            OperatingStateCode::Disabled.code()
        };
        session.observe_operating_state(if intent.enabled {
            OperatingStateCode::Enabled
        } else {
            OperatingStateCode::Disabled
        });
        let mut s = FixtureState::zeroed();
        (s.seq, s.time_ns, s.dof) = (seq, t, 7);
        (s.operating_state, s.mode, s.path_index) = (op_state, mode_code(intent.mode).code(), 0);
        s.commands = intent.commands;
        s.q_measured[0] = seq as f64 * 1e-3;
        s.timing.period_ns = 1_000_000;
        let mut js = JointState::zeroed();
        (js.dof, js.seq, js.time_ns) = (7, seq, t);
        js.position[0] = s.q_measured[0];
        let mut cp = CartesianPose::zeroed();
        (cp.seq, cp.time_ns) = (seq, t);
        let mut os = OperatingStateMsg::zeroed();
        (os.state, os.is_homed, os.seq, os.time_ns) = (op_state, 1, seq, t);
        ports.publish_state(&s, &js, &js, &cp, &os)?;

        ports.drain_force(&mut |c| {
            forces += 1;
            last_force = *c;
        });
        velocities += ports.drain_velocity(&mut |_| {}) as u64;
        hands += ports.drain_hand_force(&mut |_| {}) as u64;
        // The daemon's own request policy (lease, modes, gains, FAULT), not a copy.
        ports.poll_requests(&mut |r| session.on_request(r, monotonic_ns()))?;
        session.tick(monotonic_ns());
        seq += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    println!(
        "DONE cycles={seq} forces={forces} velocities={velocities} hand_forces={hands} \
         last_force_client={:x} last_force_n={:?} requests={}",
        last_force.client_id,
        last_force.force_tool_n,
        ports.stats().requests_served
    );
    Ok(())
}
