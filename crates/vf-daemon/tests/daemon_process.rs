//! `vfd` as processes: `vfd run` and `vfd operator` started from the built binary,
//! talked to over shared memory by a `Client` in the test, stopped by signals.
//!
//! * A simulated operator in its own process drives the tip to the path's end (hands-on
//!   and teleoperation); SIGTERM then ends the daemon with a summary that says so and
//!   reports no contact of the simulator's ground truth.
//! * The operator killed mid-path: the robot holds once the lease holder has been
//!   silent for the command timeout, and the lease is freed after the lease timeout.
//! * The daemon killed with `kill -9` under a client holding the lease: a new daemon
//!   starts on the prefix and the same client follows it and enables again.
//! * Commands that fail a check or come from a client without the lease are rejected
//!   with their reason and hold the robot; requests of another client are refused
//!   with the holder's id; anyone's `disable` stops the robot.
//! * A client that takes the lease right after another's last command is not moved by
//!   that command.
//! * A second daemon on a prefix refuses to start and names the first one's pid.
//! * SIGINT stops a daemon cleanly.
//!
//! Every child is killed by a guard when its test ends (even by a panic), and runs
//! with a `--duration` / `--time-limit` of its own, so that nothing outlives a test
//! run that was killed. Every wait is bounded; the bounds are generous margins for a
//! loaded machine, and what is asserted is behaviour (codes, counts, the daemon's own
//! clock in its records), never speed.

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use vf_daemon::ipc::{Client, ClientOptions, DaemonStatus, IpcError, daemon_status};
use vf_daemon::wire::{
    CommandRejectCode, FixtureState, ModeCode, OperatingStateCode, RejectReason, SafetyCode,
};

const VFD: &str = env!("CARGO_BIN_EXE_vfd");

/// A child's own end: a daemon or an operator left behind by a killed test run stops
/// by itself after this long (s).
const CHILD_LIFETIME_S: &str = "300";

/// The longest any single wait of these tests lasts before it fails (a margin for a
/// loaded machine, not an expectation).
const LONG: Duration = Duration::from_secs(60);

/// A prefix no other test (or test process) uses: `vf/t<pid>-<n>-<name>/`.
fn unique_prefix(name: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "vf/t{}-{}-{name}/",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// A child process of the test, killed (SIGKILL) and reaped when dropped; its stdout
/// and stderr are collected by two threads.
struct Proc {
    name: String,
    child: Child,
    status: Option<ExitStatus>,
    stdout: Arc<Mutex<String>>,
    stderr: Arc<Mutex<String>>,
    readers: Vec<JoinHandle<()>>,
}

fn collect(mut from: impl Read + Send + 'static, into: Arc<Mutex<String>>) -> JoinHandle<()> {
    std::thread::spawn(move || {
        let mut reader = BufReader::new(&mut from);
        let mut line = String::new();
        while let Ok(n) = reader.read_line(&mut line) {
            if n == 0 {
                break;
            }
            into.lock().unwrap().push_str(&line);
            line.clear();
        }
    })
}

fn tail(s: &str, n: usize) -> &str {
    let mut at = s.len().saturating_sub(n);
    while !s.is_char_boundary(at) {
        at += 1;
    }
    &s[at..]
}

impl Proc {
    /// Starts `vfd <args>`.
    fn vfd(name: &str, args: &[&str]) -> Self {
        let mut child = Command::new(VFD)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {VFD}: {e}"));
        let stdout = Arc::new(Mutex::new(String::new()));
        let stderr = Arc::new(Mutex::new(String::new()));
        let readers = vec![
            collect(child.stdout.take().expect("stdout"), Arc::clone(&stdout)),
            collect(child.stderr.take().expect("stderr"), Arc::clone(&stderr)),
        ];
        Self {
            name: format!("{name} (pid {})", child.id()),
            child,
            status: None,
            stdout,
            stderr,
            readers,
        }
    }

    /// `vfd run --prefix <prefix> <args>`, returned once it serves the prefix (its
    /// header is printed after the services are open and the threads run).
    fn daemon(prefix: &str, args: &[&str]) -> Self {
        let mut all = vec![
            "run",
            "--no-record",
            "--prefix",
            prefix,
            "--duration",
            CHILD_LIFETIME_S,
        ];
        all.extend_from_slice(args);
        let mut d = Self::vfd("vfd run", &all);
        d.wait_stdout(&format!("services under '{prefix}'"), LONG);
        d
    }

    /// `vfd operator --prefix <prefix> --mode <mode>`.
    fn operator(prefix: &str, mode: &str) -> Self {
        Self::vfd(
            "vfd operator",
            &[
                "operator",
                "--prefix",
                prefix,
                "--mode",
                mode,
                "--time-limit",
                CHILD_LIFETIME_S,
            ],
        )
    }

    fn pid(&self) -> u32 {
        self.child.id()
    }

    fn stdout(&self) -> String {
        self.stdout.lock().unwrap().clone()
    }

    fn stderr(&self) -> String {
        self.stderr.lock().unwrap().clone()
    }

    /// What it printed, for failure messages.
    fn report(&self) -> String {
        format!(
            "{}:\n--- stdout (end) ---\n{}\n--- stderr (end) ---\n{}",
            self.name,
            tail(&self.stdout(), 3000),
            tail(&self.stderr(), 3000)
        )
    }

    /// The exit status, if it has exited (reaped).
    fn exited(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().expect("try_wait");
        }
        self.status
    }

    /// Waits until `needle` is on its stdout; fails when it exits first or after
    /// `within`.
    fn wait_stdout(&mut self, needle: &str, within: Duration) {
        let deadline = Instant::now() + within;
        while !self.stdout().contains(needle) {
            if let Some(s) = self.exited() {
                self.finish_output();
                panic!("exited ({s}) before printing '{needle}'; {}", self.report());
            }
            assert!(
                Instant::now() < deadline,
                "'{needle}' not printed within {within:?}; {}",
                self.report()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Sends `signal`.
    fn signal(&self, signal: libc::c_int) {
        let pid = libc::pid_t::try_from(self.pid()).expect("pid");
        // SAFETY: kill(2) has no memory effects; the pid is our unreaped child's, so
        // it cannot name another process.
        #[allow(unsafe_code)]
        let r = unsafe { libc::kill(pid, signal) };
        assert_eq!(
            r,
            0,
            "kill({pid}, {signal}): {}",
            std::io::Error::last_os_error()
        );
    }

    /// SIGKILL, then reaps it.
    fn kill_9(&mut self) {
        self.child.kill().expect("SIGKILL"); // std's kill is SIGKILL on Unix
        self.status = Some(self.child.wait().expect("reap"));
    }

    /// Waits for its exit (reaped, every line read); fails after `within`.
    fn wait_exit(&mut self, within: Duration) -> ExitStatus {
        let deadline = Instant::now() + within;
        loop {
            if let Some(s) = self.exited() {
                self.finish_output();
                return s;
            }
            assert!(
                Instant::now() < deadline,
                "did not exit within {within:?}; {}",
                self.report()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// After the exit: lets the readers take the rest of the pipes (bounded: a
    /// grandchild could hold them open).
    fn finish_output(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(5);
        while self.readers.iter().any(|r| !r.is_finished()) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.exited().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A client of `prefix` (waits for the daemon up to [`LONG`]).
fn attach(prefix: &str) -> Client {
    // As `vfd` does: no warning that iceoryx2 found no config file (it uses its
    // defaults, as the daemon does); IOX2_LOG_LEVEL still overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    Client::attach(
        prefix,
        ClientOptions {
            attach_timeout: LONG,
            ..ClientOptions::default()
        },
    )
    .unwrap_or_else(|e| panic!("attach to {prefix}: {e}"))
}

/// Calls `act` with the newest state (before every wait), then waits for the next
/// state, until `done` holds for one (returned); fails after `within`.
fn until(
    observer: &mut Client,
    within: Duration,
    what: &str,
    mut act: impl FnMut(&FixtureState),
    mut done: impl FnMut(&FixtureState) -> bool,
) -> FixtureState {
    let deadline = Instant::now() + within;
    let mut last = observer.latest_state().copied();
    loop {
        if let Some(s) = &last {
            act(s);
        }
        match observer.wait_state(Duration::from_millis(100)) {
            Ok(s) => {
                if done(s) {
                    return *s;
                }
                last = Some(*s);
            }
            Err(IpcError::Timeout { .. } | IpcError::Disconnected { .. }) => {}
            Err(e) => panic!("waiting for {what}: {e}"),
        }
        assert!(
            Instant::now() < deadline,
            "{what}: not within {within:?}; last state: {}",
            last.as_ref().map_or("none".to_owned(), describe)
        );
    }
}

/// Waits (without acting) for a state that satisfies `done`.
fn wait_for(
    observer: &mut Client,
    what: &str,
    done: impl FnMut(&FixtureState) -> bool,
) -> FixtureState {
    until(observer, LONG, what, |_| {}, done)
}

fn still(s: &FixtureState) -> bool {
    s.dq[..s.dof as usize].iter().all(|x| *x == 0.0)
}

fn safety(s: &FixtureState) -> SafetyCode {
    SafetyCode::from_code(s.safety).expect("a known safety code")
}

fn last_reject(s: &FixtureState) -> CommandRejectCode {
    CommandRejectCode::from_code(s.commands.last_reject_reason).expect("a known reject code")
}

fn describe(s: &FixtureState) -> String {
    format!(
        "boot {:x} seq {} state {} safety {:?} lease {:#x} accepted {} rejected {} last reject {:?} from {:#x} command age {} ns progress {} dq[0..3] {:?}",
        s.boot_id,
        s.seq,
        s.operating_state,
        SafetyCode::from_code(s.safety),
        s.commands.lease_holder,
        s.commands.accepted,
        s.commands.rejected,
        CommandRejectCode::from_code(s.commands.last_reject_reason),
        s.commands.last_rejected_client,
        s.command_age_ns,
        s.path.progress,
        &s.dq[..3]
    )
}

/// Half a deflection along the path's tangent at the tip, in the tool frame (what an
/// operator looking at the display would push); along the tool's z before the first
/// projection.
fn along_the_path(s: &FixtureState) -> [f64; 3] {
    let t = Vector3::from(s.path.tangent_robot);
    let [x, y, z, w] = s.tip_orientation_robot_xyzw;
    if s.path.valid == 0 || !t.iter().chain(&[x, y, z, w]).all(|v| v.is_finite()) {
        return [0.0, 0.0, 0.5];
    }
    let r = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let d = r.inverse() * t.normalize() * 0.5;
    [d.x, d.y, d.z]
}

/// Stops a daemon with `signal` and returns its stdout; it must exit 0 with a
/// summary.
fn stop_daemon(mut daemon: Proc, signal: libc::c_int) -> String {
    daemon.signal(signal);
    let status = daemon.wait_exit(LONG);
    assert_eq!(
        status.code(),
        Some(0),
        "the daemon's exit after signal {signal}: {status}; {}",
        daemon.report()
    );
    let out = daemon.stdout();
    assert!(
        out.contains("\nsummary after ") && out.contains("  IO: "),
        "no summary; {}",
        daemon.report()
    );
    out
}

/// The operator process drives the tip to the path's end in `mode`, watched by a
/// read-only client; SIGTERM then stops the daemon, whose summary says the tip reached
/// the end and the simulator saw no contact.
fn operator_drives_the_tip_to_the_end(mode: &str) {
    let prefix = unique_prefix(&format!("end-{mode}"));
    let daemon = Proc::daemon(&prefix, &["--mode", mode]);
    let mut watcher = attach(&prefix);
    let boot = watcher
        .wait_state(LONG)
        .unwrap_or_else(|e| panic!("no state: {e}; {}", daemon.report()))
        .boot_id;

    let mut operator = Proc::operator(&prefix, mode);
    let mut max_progress = 0.0f64;
    let mut holder = 0u64;
    let mut moved = false;
    let deadline = Instant::now() + Duration::from_secs(240);
    let status = loop {
        if let Some(s) = operator.exited() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the operator did not finish (largest progress {max_progress}); {}\n{}",
            operator.report(),
            daemon.report()
        );
        if let Ok(s) = watcher.wait_state(Duration::from_millis(100)) {
            assert_eq!(s.boot_id, boot, "the daemon restarted");
            if s.path.valid != 0 && s.path.progress.is_finite() {
                max_progress = max_progress.max(s.path.progress);
            }
            if s.commands.lease_holder != 0 {
                holder = s.commands.lease_holder;
            }
            moved |= !still(s);
        }
    };
    operator.finish_output();
    assert!(
        status.success(),
        "the operator's exit: {status}; {}",
        operator.report()
    );
    assert!(
        operator.stdout().contains("operator: finished"),
        "{}",
        operator.report()
    );
    assert!(moved, "no state showed the robot moving");
    assert!(
        max_progress >= 0.99,
        "the states' largest path progress is {max_progress}"
    );
    assert_ne!(holder, 0, "no state showed the operator's lease");
    assert_ne!(holder, watcher.client_id(), "the watcher took the lease");
    // The operator gave the lease back when it finished.
    let s = wait_for(&mut watcher, "the lease given back", |s| {
        s.commands.lease_holder == 0
    });
    assert_eq!(s.operating_state, OperatingStateCode::Disabled.code());
    assert_eq!(safety(&s), SafetyCode::NoLease);
    assert_ne!(
        s.commands.last_rejected_client,
        watcher.client_id(),
        "the watcher sent nothing"
    );

    let out = stop_daemon(daemon, libc::SIGTERM);
    assert!(
        out.contains("  path: the tip reached the end"),
        "summary: {}",
        tail(&out, 3000)
    );
    assert!(
        out.contains("simulator (ground truth): 0 contacts,"),
        "summary: {}",
        tail(&out, 3000)
    );
    assert_eq!(daemon_status(&prefix).unwrap(), DaemonStatus::NotRunning);
}

#[test]
fn an_operator_process_drives_the_tip_to_the_end_hands_on_and_sigterm_reports_no_contact() {
    operator_drives_the_tip_to_the_end("hands-on");
}

#[test]
fn an_operator_process_drives_the_tip_to_the_end_in_teleoperation_and_sigterm_reports_no_contact() {
    operator_drives_the_tip_to_the_end("teleop");
}

#[test]
fn a_killed_operator_makes_the_robot_hold_after_the_command_timeout_then_loses_the_lease() {
    const COMMAND_TIMEOUT_NS: u64 = 100_000_000;
    let prefix = unique_prefix("killed-operator");
    let daemon = Proc::daemon(
        &prefix,
        &["--command-timeout", "0.1", "--lease-timeout", "0.5"],
    );
    let mut watcher = attach(&prefix);
    let mut operator = Proc::operator(&prefix, "hands-on");

    // In the middle of the path, moving, the operator holding the lease.
    let moving = wait_for(&mut watcher, "the operator a fifth along the path", |s| {
        s.commands.lease_holder != 0 && s.path.valid != 0 && s.path.progress > 0.2 && !still(s)
    });
    assert!(moving.path.progress < 0.9, "{}", describe(&moving));
    let holder = moving.commands.lease_holder;
    assert!(operator.exited().is_none(), "{}", operator.report());
    operator.kill_9();

    // Every state: once the holder has been silent for longer than the command
    // timeout (the daemon's own clock, `command_age_ns`), the robot holds; first
    // `CommandTimeout` with the lease still held, then `NoLease` without it. (A
    // measurement that a loaded machine delays holds too, as `MeasurementStale`.)
    let mut held_at_seq = None;
    let mut timeouts = 0u64;
    let freed = wait_for(&mut watcher, "the lease freed", |s| {
        let silent = s.command_age_ns > COMMAND_TIMEOUT_NS;
        if s.commands.lease_holder == holder && silent {
            assert_ne!(safety(s), SafetyCode::None, "{}", describe(s));
            assert!(still(s), "moving while timed out: {}", describe(s));
            held_at_seq.get_or_insert(s.seq);
            timeouts += u64::from(safety(s) == SafetyCode::CommandTimeout);
        }
        if held_at_seq.is_some() {
            assert!(still(s), "moving after the hold: {}", describe(s));
        }
        s.commands.lease_holder == 0
    });
    assert!(
        timeouts > 0,
        "no CommandTimeout state was seen before the lease was freed"
    );
    assert!(freed.seq > held_at_seq.unwrap());
    assert_eq!(safety(&freed), SafetyCode::NoLease, "{}", describe(&freed));
    assert_eq!(freed.operating_state, OperatingStateCode::Disabled.code());
    assert!(still(&freed));
    assert!(freed.command_age_ns > COMMAND_TIMEOUT_NS);
    // ... and stays so: nobody moves the robot.
    for _ in 0..5 {
        let s = *watcher.wait_state(LONG).expect("a state");
        assert_eq!(safety(&s), SafetyCode::NoLease, "{}", describe(&s));
        assert!(
            still(&s) && s.commands.lease_holder == 0,
            "{}",
            describe(&s)
        );
    }

    let out = stop_daemon(daemon, libc::SIGTERM);
    assert!(out.contains(" 1 leases expired"), "{}", tail(&out, 3000));
    assert!(
        out.contains("daemon safety CommandTimeout"),
        "{}",
        tail(&out, 3000)
    );
}

#[test]
fn a_lease_holding_client_follows_a_daemon_restarted_after_kill_9_and_enables_again() {
    let prefix = unique_prefix("restart");
    let mut first = Proc::daemon(&prefix, &["--robot", "kinematic"]);
    let first_pid = first.pid();
    let mut client = attach(&prefix);
    let id = client.client_id();
    let first_boot = client.wait_state(LONG).expect("a state").boot_id;
    let r = client.enable().expect("enable");
    assert_eq!(r.lease_holder, id);
    wait_for(&mut client, "the lease in the state", |s| {
        s.commands.lease_holder == id && s.operating_state == OperatingStateCode::Enabled.code()
    });

    first.kill_9();
    // Dead, or already cleaned up by a node created since (other tests run in
    // parallel): not running, in any case.
    match daemon_status(&prefix).unwrap() {
        DaemonStatus::Dead { pid } => assert_eq!(pid, Some(first_pid)),
        DaemonStatus::NotRunning => {}
        other => panic!("after kill -9: {other:?}"),
    }

    let second = Proc::daemon(&prefix, &["--robot", "kinematic"]);
    assert!(
        !second.stderr().contains("another daemon"),
        "{}",
        second.report()
    );
    let DaemonStatus::Running {
        pid,
        boot_id: Some(second_boot),
    } = daemon_status(&prefix).unwrap()
    else {
        panic!("the second daemon is not running; {}", second.report());
    };
    assert_eq!(pid, Some(second.pid()));
    assert_ne!(second_boot, first_boot);

    // The same client, not rebuilt: the new daemon's states, a new lease.
    let s = wait_for(&mut client, "a state of the new daemon", |s| {
        s.boot_id != first_boot
    });
    assert_eq!(s.boot_id, second_boot);
    assert_eq!(
        s.commands.lease_holder, 0,
        "a new daemon starts without a lease"
    );
    assert_eq!(client.client_id(), id);
    let r = client
        .enable()
        .unwrap_or_else(|e| panic!("enable on the new daemon: {e}; {}", second.report()));
    assert_eq!(r.lease_holder, id);
    let s = wait_for(&mut client, "the new lease in the state", |s| {
        s.commands.lease_holder == id
    });
    assert_eq!(s.boot_id, second_boot);
    assert_eq!(s.operating_state, OperatingStateCode::Enabled.code());
    client.disable().expect("disable");
    stop_daemon(second, libc::SIGTERM);
}

#[test]
fn bad_and_foreign_commands_are_rejected_with_their_reason_and_anyone_can_disable() {
    let prefix = unique_prefix("rejects");
    // A long lease: A stays the holder while B's commands are looked at.
    let daemon = Proc::daemon(
        &prefix,
        &[
            "--mode",
            "teleop",
            "--robot",
            "kinematic",
            "--max-deflection",
            "1",
            "--lease-timeout",
            "30",
        ],
    );
    let mut obs = attach(&prefix);
    let mut a = attach(&prefix);
    let mut b = attach(&prefix);
    let (a_id, b_id) = (a.client_id(), b.client_id());
    obs.wait_state(LONG).expect("a state");
    assert_eq!(a.enable().expect("A enables").lease_holder, a_id);
    let within = LONG;

    // A NaN deflection from the holder: rejected, and the robot holds at once.
    let s = until(
        &mut obs,
        within,
        "A's NaN deflection rejected",
        |_| a.send_velocity([f64::NAN, 0.0, 0.0]).expect("send"),
        |s| last_reject(s) == CommandRejectCode::NotFinite,
    );
    assert_eq!(s.commands.last_rejected_client, a_id);
    assert_eq!(s.commands.lease_holder, a_id);
    let s = until(
        &mut obs,
        within,
        "the hold after A's NaN deflection",
        |_| a.send_velocity([f64::NAN, 0.0, 0.0]).expect("send"),
        |s| safety(s) == SafetyCode::CommandRejected,
    );
    assert_eq!(last_reject(&s), CommandRejectCode::NotFinite);
    assert!(still(&s), "{}", describe(&s));

    // A deflection over `--max-deflection`.
    let s = until(
        &mut obs,
        within,
        "A's oversized deflection rejected",
        |_| a.send_velocity([5.0, 0.0, 0.0]).expect("send"),
        |s| {
            last_reject(s) == CommandRejectCode::VelocityOverBound
                && safety(s) == SafetyCode::CommandRejected
        },
    );
    assert_eq!(s.commands.last_rejected_client, a_id);
    assert!(still(&s), "{}", describe(&s));

    // B's commands: not the lease holder; counted, and they move nothing.
    let s = until(
        &mut obs,
        within,
        "B's deflection rejected",
        |_| b.send_velocity([0.5, 0.0, 0.0]).expect("send"),
        |s| last_reject(s) == CommandRejectCode::NotLeaseHolder,
    );
    assert_eq!(s.commands.last_rejected_client, b_id);
    assert_eq!(s.commands.lease_holder, a_id);
    let rejected = s.commands.rejected;
    let s = until(
        &mut obs,
        within,
        "more of B's deflections counted",
        |_| b.send_velocity([0.5, 0.0, 0.0]).expect("send"),
        |s| s.commands.rejected > rejected,
    );
    assert_eq!(last_reject(&s), CommandRejectCode::NotLeaseHolder);
    assert_eq!(s.commands.last_rejected_client, b_id);
    assert!(
        still(&s),
        "B's deflection moved the robot: {}",
        describe(&s)
    );
    assert_ne!(safety(&s), SafetyCode::None, "{}", describe(&s));

    // B's requests that need the lease: refused with A's id.
    for (what, result) in [
        ("enable", b.enable()),
        ("set_mode", b.set_mode(ModeCode::HandsOn)),
    ] {
        match result {
            Err(IpcError::Rejected { reason, detail }) => {
                assert_eq!(reason, RejectReason::LeaseHeld, "B's {what}");
                assert_eq!(detail.detail_u64, a_id, "B's {what}");
                assert_eq!(detail.lease_holder, a_id, "B's {what}");
            }
            other => panic!("B's {what}: {other:?}"),
        }
    }

    // A force in teleoperation: the wrong mode, and a hold.
    let s = until(
        &mut obs,
        within,
        "A's servo_cf force in teleoperation rejected",
        |_| a.send_force([1.0, 0.0, 0.0], [0.0; 3]).expect("send"),
        |s| last_reject(s) == CommandRejectCode::WrongMode,
    );
    assert_eq!(s.commands.last_rejected_client, a_id);
    let s = until(
        &mut obs,
        within,
        "the hold after A's force in teleoperation",
        |_| a.send_force([1.0, 0.0, 0.0], [0.0; 3]).expect("send"),
        |s| {
            last_reject(s) == CommandRejectCode::WrongMode
                && s.commands.last_rejected_client == a_id
                && s.command_age_ns < 50_000_000
        },
    );
    assert_eq!(
        safety(&s),
        SafetyCode::CommandRejected,
        "the holder's wrong-mode command: {}",
        describe(&s)
    );
    assert!(still(&s), "{}", describe(&s));

    // Anyone can stop the robot: B's disable is served and frees the lease.
    let r = b.disable().expect("B's disable");
    assert_eq!(r.lease_holder, 0);
    let s = wait_for(&mut obs, "disabled by B", |s| {
        s.commands.lease_holder == 0 && s.operating_state == OperatingStateCode::Disabled.code()
    });
    assert!(still(&s));
    let s = until(
        &mut obs,
        within,
        "A's deflection without a lease rejected",
        |_| a.send_velocity([0.5, 0.0, 0.0]).expect("send"),
        |s| last_reject(s) == CommandRejectCode::Disabled,
    );
    assert_eq!(s.commands.last_rejected_client, a_id);
    assert_eq!(safety(&s), SafetyCode::NoLease);
    assert!(still(&s));

    // A enables again; a valid deflection moves the robot.
    assert_eq!(a.enable().expect("A enables again").lease_holder, a_id);
    let accepted = s.commands.accepted;
    let s = until(
        &mut obs,
        within,
        "A's valid deflection moving the robot",
        |s| a.send_velocity(along_the_path(s)).expect("send"),
        |s| !still(s),
    );
    assert_eq!(safety(&s), SafetyCode::None, "{}", describe(&s));
    assert_eq!(s.commands.lease_holder, a_id);
    assert_eq!(s.operating_state, OperatingStateCode::Enabled.code());
    assert!(s.commands.accepted > accepted, "{}", describe(&s));
    a.disable().expect("disable");

    let out = stop_daemon(daemon, libc::SIGTERM);
    assert!(out.contains("daemon safety CommandRejected"), "{out}");
}

#[test]
fn a_new_lease_holder_is_not_moved_by_the_previous_holders_last_command() {
    let prefix = unique_prefix("takeover");
    // A command timeout long enough that B takes over well within it.
    let daemon = Proc::daemon(
        &prefix,
        &[
            "--mode",
            "teleop",
            "--robot",
            "kinematic",
            "--command-timeout",
            "0.5",
            "--lease-timeout",
            "30",
        ],
    );
    let mut obs = attach(&prefix);
    let mut a = attach(&prefix);
    let mut b = attach(&prefix);
    let b_id = b.client_id();
    obs.wait_state(LONG).expect("a state");
    a.enable().expect("A enables");
    until(
        &mut obs,
        LONG,
        "A moving the robot",
        |s| a.send_velocity(along_the_path(s)).expect("send"),
        |s| !still(s),
    );

    // A stops; B stops the robot and takes the lease at once, and sends nothing.
    b.disable().expect("B's disable");
    assert_eq!(b.enable().expect("B enables").lease_holder, b_id);
    let mut under_b = 0u64;
    wait_for(&mut obs, "B's lease past the command timeout", |s| {
        if s.commands.lease_holder == b_id {
            under_b += 1;
            assert!(
                still(s),
                "moved under B's lease by A's last command: {}",
                describe(s)
            );
            assert_ne!(safety(s), SafetyCode::None, "{}", describe(s));
        }
        s.commands.lease_holder == b_id && s.command_age_ns > 600_000_000
    });
    assert!(under_b > 0);
    b.disable().expect("disable");
    stop_daemon(daemon, libc::SIGTERM);
}

#[test]
fn a_second_daemon_on_the_same_prefix_refuses_to_start_and_names_the_first_pid() {
    let prefix = unique_prefix("second");
    let first = Proc::daemon(&prefix, &["--robot", "kinematic"]);
    let mut watcher = attach(&prefix);
    let boot = watcher.wait_state(LONG).expect("a state").boot_id;

    let mut second = Proc::vfd(
        "second vfd run",
        &[
            "run",
            "--no-record",
            "--prefix",
            &prefix,
            "--robot",
            "kinematic",
            "--duration",
            CHILD_LIFETIME_S,
        ],
    );
    let status = second.wait_exit(LONG);
    assert!(
        !status.success(),
        "the second daemon started; {}",
        second.report()
    );
    let err = second.stderr();
    assert!(err.contains("another daemon"), "{}", second.report());
    assert!(
        err.contains(&format!("pid {}", first.pid())),
        "the first daemon's pid is not named; {}",
        second.report()
    );

    // The first one still serves, unchanged.
    let s = *watcher
        .wait_state(LONG)
        .expect("a state of the first daemon");
    assert_eq!(s.boot_id, boot);
    assert_eq!(
        daemon_status(&prefix).unwrap(),
        DaemonStatus::Running {
            pid: Some(first.pid()),
            boot_id: Some(boot)
        }
    );
    stop_daemon(first, libc::SIGTERM);
}

#[test]
fn sigint_stops_a_daemon_with_exit_0_a_summary_and_no_presence_left() {
    let prefix = unique_prefix("sigint");
    let daemon = Proc::daemon(&prefix, &["--robot", "kinematic"]);
    let mut watcher = attach(&prefix);
    let first = *watcher.wait_state(LONG).expect("a state");
    // A few cycles run before the signal.
    wait_for(&mut watcher, "later states", |s| s.seq >= first.seq + 10);
    let out = stop_daemon(daemon, libc::SIGINT);
    assert!(out.contains(" cycles:\n"), "{out}");
    assert!(out.contains("states published (0 failed)"), "{out}");
    assert_eq!(daemon_status(&prefix).unwrap(), DaemonStatus::NotRunning);
}

/// The short form of the 10-minute run of BENCHMARKS.md: a teleoperated daemon on the
/// simulated robot with a client commanding on every state for about 20 s; the
/// resident memory the daemon samples once a second must not grow (a leak of one
/// allocation per cycle or per command would add megabytes over 20,000 cycles).
#[test]
fn the_daemons_resident_memory_does_not_grow_while_a_client_commands_every_cycle() {
    let prefix = unique_prefix("memory");
    let daemon = Proc::daemon(&prefix, &["--mode", "teleop"]);
    let mut client = attach(&prefix);
    client.enable().expect("enable");
    let start = std::time::Instant::now();
    let mut sent = 0u64;
    while start.elapsed() < Duration::from_secs(20) {
        if client.wait_state(Duration::from_millis(200)).is_ok() {
            client.send_velocity([0.0; 3]).expect("send");
            sent += 1;
        }
    }
    let _ = client.disable();
    let out = stop_daemon(daemon, libc::SIGINT);
    let line = out
        .lines()
        .find(|l| l.contains("resident memory:"))
        .unwrap_or_else(|| panic!("no resident memory line: {out}"));
    // "resident memory: A MiB at the first sample, B MiB at the end, C MiB at most (N samples)"
    let mib: Vec<f64> = line
        .split_whitespace()
        .filter_map(|w| w.parse::<f64>().ok())
        .collect();
    assert!(mib.len() >= 3, "{line}");
    let (first, end, max) = (mib[0], mib[1], mib[2]);
    println!("{sent} commands; {line}");
    assert!(sent > 5_000, "the client commanded {sent} times");
    assert!(
        max - first < 4.0 && end - first < 4.0,
        "the resident memory grew: {line}"
    );
}
