//! A daemon's ports on one thread, clients on another: states, commands, requests,
//! rejects, a second daemon refused, limits, presence. Every wait is bounded.

mod common;

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use vf_daemon::ipc::*;
use vf_daemon::wire::*;

use common::*;

fn options() -> ClientOptions {
    ClientOptions {
        attach_timeout: Duration::from_secs(5),
        ..ClientOptions::default()
    }
}

#[test]
fn a_client_reads_states_sends_commands_and_gets_answers() {
    let prefix = unique_prefix("talk");
    let ports = DaemonPorts::open(&prefix, &DaemonOptions::default()).expect("open");
    assert_eq!(ports.prefix(), prefix);
    let daemon = run_daemon(ports, Duration::from_millis(1));

    let mut a = Client::attach(&prefix, options()).expect("attach");
    let mut b = Client::attach(&prefix, options()).expect("attach a second client");
    assert!(a.is_connected());
    assert_ne!(a.client_id(), 0);
    assert_ne!(a.client_id(), b.client_id());

    // States: newer each time, stamped with the daemon's boot id.
    let s1 = *a.wait_state(Duration::from_secs(5)).expect("a state");
    assert_eq!(s1.version, FIXTURE_STATE_VERSION);
    assert_eq!(s1.boot_id, daemon.boot_id);
    assert_eq!(s1.dof, 7);
    let s2 = *a.wait_state(Duration::from_secs(5)).expect("a newer state");
    assert!(s2.seq > s1.seq);
    assert_eq!(s2.q_measured[0], s2.seq as f64 * 1e-3);
    let js = *a.latest_measured_js().expect("measured_js");
    assert!(js.seq >= s2.seq && js.dof == 7);
    assert!(a.latest_setpoint_js().is_some());
    assert_eq!(
        a.latest_measured_cp().expect("measured_cp").position_m[0],
        0.1
    );
    assert_eq!(
        a.latest_operating_state()
            .expect("operating_state")
            .is_homed,
        1
    );

    // The lease: a enables and holds it; b is refused with a's id.
    let r = a.enable().expect("enable");
    assert!(r.is_accepted());
    assert_eq!(r.lease_holder, a.client_id());
    assert_eq!(r.client_id, a.client_id());
    assert_eq!(r.operating_state, OperatingStateCode::Enabled.code());
    match b.enable() {
        Err(IpcError::Rejected { reason, detail }) => {
            assert_eq!(reason, RejectReason::LeaseHeld);
            assert_eq!(detail.detail_u64, a.client_id());
            let text = IpcError::Rejected { reason, detail }.to_string();
            assert!(text.contains("holds the command lease"), "{text}");
        }
        other => panic!("b's enable: {other:?}"),
    }
    assert_eq!(b.ping().expect("ping").lease_holder, a.client_id());

    // Values: accepted, and rejected with the field and the value.
    assert_eq!(
        a.set_mode(ModeCode::Teleop).expect("mode").mode,
        ModeCode::Teleop.code()
    );
    assert_eq!(a.set_path(2).expect("path").path_index, 2);
    match a.set_path(99) {
        Err(IpcError::Rejected { reason, detail }) => {
            assert_eq!(reason, RejectReason::BadValue);
            assert_eq!(detail.field(), Ok(FieldCode::PathIndex));
            assert_eq!(detail.detail_u64, 99);
        }
        other => panic!("set_path(99): {other:?}"),
    }
    let bad = Gains {
        admittance_m_per_ns: -1.0,
        ..Gains::UNCHANGED
    };
    match a.set_gains(bad) {
        Err(IpcError::Rejected { reason, detail }) => {
            assert_eq!(reason, RejectReason::BadValue);
            assert_eq!(detail.field(), Ok(FieldCode::AdmittanceGain));
            assert_eq!(detail.detail_f64, -1.0);
        }
        other => panic!("set_gains: {other:?}"),
    }
    assert!(a.set_gains(Gains::UNCHANGED).is_ok());
    let unknown = Request {
        kind: 42,
        ..Request::zeroed()
    };
    match a.request(unknown) {
        Err(IpcError::Rejected { reason, detail }) => {
            assert_eq!(reason, RejectReason::UnknownKind);
            assert_eq!(detail.detail_u64, 42);
        }
        other => panic!("kind 42: {other:?}"),
    }
    let old = Request {
        version: 0,
        ..Request::new(RequestKind::Ping)
    };
    assert!(matches!(
        a.request(old),
        Err(IpcError::Rejected {
            reason: RejectReason::WrongVersion,
            ..
        })
    ));

    // Commands: stamped with the client id, an increasing seq, the clock.
    let before = monotonic_ns();
    a.send_force([1.0, 2.0, 3.0], [0.0, 0.0, 0.5])
        .expect("force");
    a.send_force([1.5, 2.0, 3.0], [0.0; 3]).expect("force");
    a.send_velocity([0.0, 1.0, 0.0]).expect("velocity");
    b.send_hand_force([0.0, 0.0, -2.0]).expect("hand force");
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        {
            let seen = daemon.seen.lock().unwrap();
            if seen.forces.len() >= 2 && !seen.velocities.is_empty() && !seen.hand_forces.is_empty()
            {
                let f = &seen.forces;
                assert_eq!(f[0].client_id, a.client_id());
                assert_eq!(f[0].force_tool_n, [1.0, 2.0, 3.0]);
                assert_eq!(f[0].torque_tool_nm, [0.0, 0.0, 0.5]);
                assert!(f[1].seq > f[0].seq);
                assert!(f[0].time_ns >= before);
                let v = &seen.velocities[0];
                assert_eq!((v.linear_tool, v.angular_tool), ([0.0, 1.0, 0.0], [0.0; 3]));
                assert!(v.seq > f[1].seq, "one increasing seq per client");
                let h = &seen.hand_forces[0];
                assert_eq!(
                    (h.client_id, h.force_robot_n),
                    (b.client_id(), [0.0, 0.0, -2.0])
                );
                assert!(seen.requests >= 9);
                break;
            }
        }
        assert!(Instant::now() < deadline, "the commands did not arrive");
        std::thread::sleep(Duration::from_millis(2));
    }

    // A second daemon on the same prefix is refused, naming this process.
    match DaemonPorts::open(&prefix, &DaemonOptions::default()) {
        Err(e @ IpcError::DaemonRunning { .. }) => {
            let IpcError::DaemonRunning { ref pid, .. } = e else {
                unreachable!()
            };
            assert_eq!(*pid, Some(std::process::id()));
            assert!(e.to_string().contains("already serves"), "{e}");
        }
        other => panic!("second daemon: {other:?}"),
    }
    assert_eq!(
        daemon_status(&prefix).expect("status"),
        DaemonStatus::Running {
            pid: Some(std::process::id()),
            boot_id: Some(daemon.boot_id)
        }
    );
    assert_eq!(a.disable().expect("disable").lease_holder, 0);

    // The daemon stops cleanly: its presence goes; the client notices.
    let ports = daemon.stop();
    assert!(ports.stats().states_published > 0);
    assert_eq!(ports.stats().publish_failures, 0);
    drop(ports);
    assert_eq!(
        daemon_status(&prefix).expect("status"),
        DaemonStatus::NotRunning
    );
    let deadline = Instant::now() + Duration::from_secs(5);
    while a.is_connected() {
        let _ = a.wait_state(Duration::from_millis(50));
        assert!(Instant::now() < deadline, "the client did not notice");
    }
    assert!(matches!(
        a.wait_state(Duration::from_millis(10)),
        Err(IpcError::Disconnected { .. })
    ));
    assert!(matches!(a.ping(), Err(IpcError::Disconnected { .. })));
    assert_eq!(a.stats().disconnects, 1);
}

#[test]
fn no_daemon_no_client() {
    let prefix = unique_prefix("none");
    assert_eq!(daemon_status(&prefix).unwrap(), DaemonStatus::NotRunning);
    let t = Instant::now();
    match Client::attach(&prefix, ClientOptions::default()) {
        Err(IpcError::NoDaemon { prefix: p }) => assert_eq!(p, prefix),
        other => panic!("{other:?}"),
    }
    assert!(t.elapsed() < Duration::from_secs(2));
    assert!(matches!(
        Client::attach("no-slash", ClientOptions::default()),
        Err(IpcError::InvalidPrefix { .. })
    ));
    assert!(matches!(
        DaemonPorts::open("vf//", &DaemonOptions::default()),
        Err(IpcError::InvalidPrefix { .. })
    ));
}

fn raw_node() -> Node<ipc::Service> {
    NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("node")
}

#[test]
fn peers_with_other_limits_connect_and_the_presence_admits_no_one() {
    let prefix = unique_prefix("limits");
    let ports = DaemonPorts::open(&prefix, &DaemonOptions::default()).expect("open");
    let names = ports.names().clone();
    let daemon = run_daemon(ports, Duration::from_millis(1));
    let node = raw_node();
    let name = |n: &str| ServiceName::new(n).unwrap();

    // Smaller requirements than the daemon's limits: connects.
    let state = node
        .service_builder(&name(&names.state))
        .publish_subscribe::<FixtureState>()
        .max_subscribers(2)
        .max_publishers(1)
        .subscriber_max_buffer_size(1)
        .history_size(1)
        .open_or_create()
        .expect("a peer asking for less connects");
    let sub = state.subscriber_builder().buffer_size(1).create().unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    let seq = loop {
        if let Some(s) = sub.receive().unwrap() {
            break s.payload().seq;
        }
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(1));
    };
    assert!(seq < u64::MAX);
    assert_eq!(
        state
            .static_config()
            .message_type_details()
            .payload
            .type_name()
            .to_string(),
        FixtureState::TYPE_NAME
    );
    let control = node
        .service_builder(&name(&names.control))
        .request_response::<Request, Response>()
        .max_clients(2)
        .open()
        .expect("control with fewer clients");
    assert_eq!(
        control
            .static_config()
            .request_message_type_details()
            .payload
            .type_name()
            .to_string(),
        Request::TYPE_NAME
    );
    node.service_builder(&name(&names.state_event))
        .event()
        .max_listeners(1)
        .open()
        .expect("event with fewer listeners");

    // More than the daemon's: refused by iceoryx2 (documented limits matter).
    assert!(
        node.service_builder(&name(&names.state))
            .publish_subscribe::<FixtureState>()
            .max_subscribers(limits::STATE_MAX_SUBSCRIBERS + 1)
            .open()
            .is_err()
    );
    // A wrong payload type or size: refused.
    assert!(
        node.service_builder(&name(&names.state))
            .publish_subscribe::<JointState>()
            .open()
            .is_err()
    );
    // A second publisher of state: refused (one publisher only).
    assert!(state.publisher_builder().create().is_err());
    // Nobody but the daemon opens the presence service.
    assert!(
        node.service_builder(&name(&names.daemon))
            .event()
            .open()
            .is_err()
    );
    daemon.stop();
}
