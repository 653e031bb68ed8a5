//! Zero heap allocation on the daemon's control thread: 10,000 cycles of
//! `ControlThread::run_cycle` (intent and command reception from the latest-value
//! cells, the safety checks, vf-core's ControlLoop on the ideal robot, filling the
//! state records, the hand-off into the ring, the summary cell) with contacts active,
//! counted by a counting global allocator (its own test binary: a binary has one).
//!
//! The test thread plays the IO thread too (it stores the intent and the commands and
//! pops the records between cycles; none of which allocates), so every allocation of
//! the thread is counted.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use vf_core::control_loop::{ControlLoop, Kinematic, LoopSettings};
use vf_core::controller::{Controller, ControllerOptions};
use vf_core::robot::KinematicsWorkspace;
use vf_daemon::daemon::{
    ControlPorts, ControlThread, DaemonBackend, DaemonConfig, ForceSource, HandSample, InputKind,
    InputSample, Intent, Mode, Published, Summary, load_scenes,
};
use vf_daemon::rt::{Tick, latest_cell, now_ns, spsc_ring};
use vf_daemon::wire::{CommandStatusWire, SafetyCode};
use vf_testkit::alloc::{CountingAllocator, allocations};
use vf_testkit::data::bundled_scene;

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

const CYCLES: u64 = 10_000;
const WARM_UP: u64 = 300;

fn run(mode: Mode) -> (u64, u64, u64) {
    let mut config = DaemonConfig::new(bundled_scene());
    config.mode = mode;
    config.force_source = ForceSource::RobotSensor;
    let scenes = load_scenes(&config.scene, config.seed).expect("scene");
    let mut scene = scenes.control;
    scene.controller.rate_hz = config.rate_hz;
    let ctl = Controller::new(&scene, ControllerOptions::default()).expect("controller");
    let home = scene.home_q;
    let cycle = ControlLoop::new(ctl, LoopSettings::default(), &home).expect("loop");
    let backend = DaemonBackend::Kinematic(Kinematic::new(&scene.robot, &home, 1e-3));
    let robot = scene.robot.clone();
    let path = scene.path.clone();
    let holder = 42;
    let intent0 = Intent {
        enabled: true,
        enable_epoch: 1,
        mode,
        admittance_gain: scene.controller.admittance_gain,
        teleop_gain: scene.controller.teleop_gain,
        k_r: scene.controller.k_r,
        gains_epoch: 0,
        lease_holder: holder,
        holder_seen_ns: now_ns(),
        commands: CommandStatusWire::ZERO,
    };
    let (mut intent_w, intent_r) = latest_cell(intent0);
    let (mut input_w, input_r) = latest_cell(InputSample::NONE);
    let (mut hand_w, hand_r) = latest_cell(HandSample::NONE);
    let (out_p, mut out_c) = spsc_ring::<Published>(16).expect("ring");
    let (summary_w, mut summary_r) = latest_cell(Summary::new(config.period_ns()));
    let ports = ControlPorts {
        intent: intent_r,
        input: input_r,
        hand: hand_r,
        out: out_p,
        summary: summary_w,
        io_thread: Some(std::thread::current()),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let mut thread = ControlThread::new(cycle, scene, backend, ports, &config, stop);
    let mut kin = KinematicsWorkspace::new(&robot);
    let mut tracker = vf_core::path::PathTracker::new(&path, Default::default());
    let mut active_cycles = 0u64;
    let mut count_from = 0u64;
    for k in 0..WARM_UP + CYCLES {
        if k == WARM_UP {
            count_from = allocations();
        }
        let now = now_ns();
        // The IO thread's part: the holder is heard; its hand (hands-on) or its
        // joystick (teleop) pushes along the path and, every other 500 cycles, into
        // the nearest wall.
        let mut intent = intent0;
        intent.holder_seen_ns = now;
        intent_w.store(intent);
        let q = *thread.q_cmd();
        let _ = robot.forward_kinematics(&mut kin, &q);
        let pose = *kin.tool_pose();
        let tip = pose.translation.vector.into();
        let tangent = tracker
            .project(&path, &tip)
            .map(|p| p.tangent)
            .unwrap_or_default();
        let record = out_c.pop();
        let nearest = record
            .as_ref()
            .and_then(|r| {
                let s = &r.state;
                s.contacts()
                    .iter()
                    .min_by(|a, b| a.slack_m.total_cmp(&b.slack_m))
                    .map(|c| nalgebra::Vector3::from(c.normal_robot))
            })
            .unwrap_or_default();
        if let Some(r) = &record
            && r.state.contacts().iter().any(|c| c.active != 0)
        {
            active_cycles += 1;
        }
        if let Some(r) = &record {
            assert_eq!(r.state.safety, SafetyCode::None.code(), "cycle {k}");
        }
        let push = if (k / 500) % 2 == 1 {
            -nearest * 3.0
        } else {
            nalgebra::Vector3::zeros()
        };
        let force_robot = tangent * 2.0 + push;
        let serial = k + 1;
        match mode {
            Mode::HandsOn => hand_w.store(HandSample {
                serial,
                force_robot_n: force_robot.into(),
                received_ns: now,
            }),
            Mode::Teleop => {
                let d = pose.rotation.inverse() * (force_robot / 4.0);
                input_w.store(InputSample {
                    serial,
                    value: [
                        d.x.clamp(-1.0, 1.0),
                        d.y.clamp(-1.0, 1.0),
                        d.z.clamp(-1.0, 1.0),
                    ],
                    kind: InputKind::Velocity,
                    valid: true,
                    received_ns: now,
                });
            }
        }
        let tick = Tick {
            index: k + 1,
            deadline_ns: now,
            woke_ns: now_ns(),
            lateness_ns: 0,
            missed: 0,
        };
        thread.run_cycle(&tick);
        if k < WARM_UP {
            active_cycles = 0;
        }
    }
    let allocated = allocations() - count_from;
    let summary = *summary_r.latest().0;
    let moved = summary.moving_cycles;
    let _ = thread.finish();
    (allocated, active_cycles, moved)
}

#[test]
fn ten_thousand_hands_on_daemon_cycles_with_contacts_allocate_nothing() {
    let (allocated, active, moved) = run(Mode::HandsOn);
    println!(
        "hands-on: {allocated} allocations, {active} cycles with an active boundary, {moved} moving"
    );
    assert!(active > 1000, "contacts were active in {active} cycles");
    assert!(moved > 5000, "the robot moved in {moved} cycles");
    assert_eq!(allocated, 0);
}

#[test]
fn ten_thousand_teleoperated_daemon_cycles_with_contacts_allocate_nothing() {
    let (allocated, active, moved) = run(Mode::Teleop);
    println!(
        "teleop: {allocated} allocations, {active} cycles with an active boundary, {moved} moving"
    );
    assert!(active > 1000, "contacts were active in {active} cycles");
    assert!(moved > 5000, "the robot moved in {moved} cycles");
    assert_eq!(allocated, 0);
}

#[test]
fn the_allocator_counts_this_threads_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![0u8; 64]);
    assert_eq!(allocations() - before, 1);
    drop(v);
}
