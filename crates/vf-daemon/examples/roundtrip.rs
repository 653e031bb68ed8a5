//! Command-to-state round trip through shared memory, measured from a client process.
//!
//! ```text
//! vfd run --mode teleop --prefix vf/bench/ &            # a daemon in teleoperation
//! cargo run --release -p vf-daemon --example roundtrip -- vf/bench/ [samples]
//! ```
//!
//! The client takes the lease and, as soon as it receives a state, publishes a
//! `servo_cv` command (a zero deflection: the robot holds still, the command path is
//! the same), then waits for the first state whose accepted-command count includes
//! it: the state of the cycle that used the command. The time from the publish to that
//! state's arrival is one round trip. Prints the median, p99 and max over `samples`
//! (default 10,000) and the daemon's period.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use vf_daemon::ipc::{Client, ClientOptions};
use vf_daemon::wire::ModeCode;

fn main() -> ExitCode {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let mut args = std::env::args().skip(1);
    let prefix = args.next().unwrap_or_else(|| "vf/steady_hand_rcm/".into());
    let samples: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(10_000);
    match run(&prefix, samples) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("roundtrip: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(prefix: &str, samples: usize) -> Result<(), Box<dyn std::error::Error>> {
    let mut client = Client::attach(prefix, ClientOptions::default())?;
    client.set_mode(ModeCode::Teleop)?;
    client.enable()?;
    let mut rtt_us: Vec<f64> = Vec::with_capacity(samples);
    let mut period_ns = 0;
    // (accepted count that proves the command was used, when it was sent)
    let mut pending: Option<(u64, Instant)> = None;
    let deadline = Instant::now() + Duration::from_secs(60 + samples as u64 / 500);
    while rtt_us.len() < samples {
        if Instant::now() > deadline {
            return Err("timed out waiting for states".into());
        }
        let state = *client.wait_state(Duration::from_millis(500))?;
        period_ns = state.timing.period_ns;
        let accepted = state.commands.accepted;
        if let Some((want, sent)) = pending {
            if accepted < want {
                continue;
            }
            rtt_us.push(sent.elapsed().as_secs_f64() * 1e6);
        }
        let sent = Instant::now();
        client.send_velocity([0.0; 3])?;
        pending = Some((accepted + 1, sent));
    }
    let _ = client.disable();
    rtt_us.sort_by(f64::total_cmp);
    let q = |p: f64| rtt_us[((rtt_us.len() as f64 * p).ceil() as usize).clamp(1, rtt_us.len()) - 1];
    println!(
        "round trip command -> state over {} samples: median {:.1} µs, p99 {:.1} µs, max {:.1} µs (period {:.1} µs)",
        rtt_us.len(),
        q(0.5),
        q(0.99),
        q(1.0),
        period_ns as f64 * 1e-3
    );
    Ok(())
}
