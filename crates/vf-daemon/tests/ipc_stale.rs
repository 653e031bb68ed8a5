//! A daemon killed with `kill -9`: the next `DaemonPorts::open` on its prefix removes
//! what it left and succeeds, and a client that was attached to the killed daemon
//! receives the next daemon's states without being rebuilt, whether the next daemon
//! comes fast (the client never notices) or late (the client disconnects, then
//! re-attaches by itself).
//!
//! The killed daemons are this test binary re-executed with `VF_IPC_STUB_PREFIX` set:
//! it then runs only `stub_daemon`, which opens the ports, prints its boot id and
//! publishes until killed.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use vf_daemon::ipc::*;

use common::*;

const STUB_ENV: &str = "VF_IPC_STUB_PREFIX";
const READY: &str = "VF_IPC_STUB_READY boot_id=";

/// The child's side: a daemon that publishes until it is killed (at most 60 s).
#[test]
fn stub_daemon() {
    let Ok(prefix) = std::env::var(STUB_ENV) else {
        return; // not the child: nothing to do
    };
    let ports = DaemonPorts::open(&prefix, &DaemonOptions::default()).expect("stub open");
    println!("{READY}{:x}", ports.boot_id());
    let running = run_daemon(ports, Duration::from_millis(1));
    std::thread::sleep(Duration::from_secs(60));
    running.stop();
}

struct Stub {
    child: Child,
    boot_id: u64,
}

fn spawn_stub(prefix: &str) -> Stub {
    let mut child = Command::new(std::env::current_exe().expect("test binary"))
        .args(["--exact", "stub_daemon", "--nocapture", "--test-threads=1"])
        .env(STUB_ENV, prefix)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn the stub daemon");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            // libtest's "test stub_daemon ... " may stand before it on the line.
            if let Some(at) = line.find(READY) {
                let id = line[at + READY.len()..].trim();
                let _ = tx.send(u64::from_str_radix(id, 16).expect("boot id"));
            }
        }
    });
    match rx.recv_timeout(Duration::from_secs(20)) {
        Ok(boot_id) => Stub { child, boot_id },
        Err(_) => {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the stub daemon did not start");
        }
    }
}

fn kill_9(mut stub: Stub) -> u32 {
    let pid = stub.child.id();
    stub.child.kill().expect("SIGKILL"); // std's kill is SIGKILL on Unix
    stub.child.wait().expect("reap");
    pid
}

/// Waits (bounded) for a state of `boot_id`.
fn wait_for_boot(client: &mut Client, boot_id: u64, within: Duration) {
    let deadline = Instant::now() + within;
    loop {
        if let Ok(s) = client.wait_state(Duration::from_millis(50))
            && s.boot_id == boot_id
        {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "no state of boot {boot_id:x} within {within:?} (client {:?})",
            client
        );
    }
}

#[test]
fn a_killed_daemon_is_replaced_and_its_clients_follow() {
    if std::env::var(STUB_ENV).is_ok() {
        return; // the child runs only `stub_daemon`
    }
    let prefix = unique_prefix("stale");
    let options = ClientOptions {
        attach_timeout: Duration::from_secs(5),
        daemon_timeout: Duration::from_millis(200),
        reconnect_interval: Duration::from_millis(50),
        ..ClientOptions::default()
    };

    // 1. A daemon in another process; a client attached to it.
    let first = spawn_stub(&prefix);
    let child_pid = first.child.id();
    let mut client = Client::attach(&prefix, options.clone()).expect("attach");
    wait_for_boot(&mut client, first.boot_id, Duration::from_secs(5));
    assert_eq!(
        daemon_status(&prefix).unwrap(),
        DaemonStatus::Running {
            pid: Some(child_pid),
            boot_id: Some(first.boot_id)
        }
    );

    // 2. kill -9: its presence is left behind, dead.
    assert_eq!(kill_9(first), child_pid);
    assert_eq!(
        daemon_status(&prefix).unwrap(),
        DaemonStatus::Dead {
            pid: Some(child_pid)
        }
    );

    // 3. A new daemon at once: open cleans up and succeeds; the client follows
    //    without noticing (the new boot id makes the first state newer).
    let ports = DaemonPorts::open(&prefix, &DaemonOptions::default())
        .expect("open after kill -9 (the dead daemon's resources are removed)");
    assert!(ports.stats().dead_nodes_cleaned >= 1, "{:?}", ports.stats());
    let second = run_daemon(ports, Duration::from_millis(1));
    wait_for_boot(&mut client, second.boot_id, Duration::from_secs(5));
    assert!(client.is_connected());
    client
        .enable()
        .expect("the new daemon serves the old client's requests");
    client.send_force([1.0, 0.0, 0.0], [0.0; 3]).expect("force");
    let deadline = Instant::now() + Duration::from_secs(5);
    while second.seen.lock().unwrap().forces.is_empty() {
        assert!(
            Instant::now() < deadline,
            "the force did not reach the new daemon"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
    drop(second.stop());

    // 4. The daemon is gone for longer than the timeout: the client disconnects...
    let deadline = Instant::now() + Duration::from_secs(5);
    while client.is_connected() {
        let _ = client.wait_state(Duration::from_millis(50));
        assert!(Instant::now() < deadline, "the client did not notice");
    }
    let disconnects = client.stats().disconnects;
    assert_eq!(disconnects, 1);

    // 5. ... and re-attaches by itself to the next one, another process.
    let third = spawn_stub(&prefix);
    wait_for_boot(&mut client, third.boot_id, Duration::from_secs(10));
    assert!(client.is_connected());
    let stats = client.stats();
    assert_eq!(stats.reconnects, 1, "{stats:?}");
    assert!(stats.reconnect_attempts >= 1);

    // 6. Killed again while the client is attached, and replaced late: the client sees
    //    the dead node, disconnects, and follows the replacement.
    kill_9(third);
    let deadline = Instant::now() + Duration::from_secs(5);
    while client.is_connected() {
        let _ = client.wait_state(Duration::from_millis(50));
        assert!(
            Instant::now() < deadline,
            "the client did not see the dead node"
        );
    }
    let ports = DaemonPorts::open(&prefix, &DaemonOptions::default()).expect("open again");
    let fourth = run_daemon(ports, Duration::from_millis(1));
    wait_for_boot(&mut client, fourth.boot_id, Duration::from_secs(5));
    assert_eq!(client.stats().reconnects, 2);
    assert_eq!(client.stats().disconnects, 2);
    drop(fourth.stop());
    assert_eq!(daemon_status(&prefix).unwrap(), DaemonStatus::NotRunning);
}
