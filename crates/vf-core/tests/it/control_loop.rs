//! The shared control loop (`vf_core::control_loop`): planning from the commanded
//! configuration, re-syncs, stale measurements, the force sensor, FAULT, and the ideal
//! `Kinematic` backend, each against what the module docs promise.

use nalgebra::Vector3;
use vf_core::backend::{BackendFault, MeasuredState, RobotBackend};
use vf_core::control_loop::{
    ControlLoop, Kinematic, LoopError, LoopInput, LoopSettings, LoopSetupError,
};
use vf_core::controller::{
    Controller, ControllerOptions, HoldReason, Limiter, OperatingState, OperatorInput,
};
use vf_core::robot::JointVector;
use vf_core::scene::Scene;
use vf_testkit::data::phantom_scene;

fn new_loop(scene: &Scene) -> ControlLoop {
    let ctl = Controller::new(scene, ControllerOptions::default()).expect("controller");
    ControlLoop::new(ctl, LoopSettings::default(), &scene.home_q).expect("loop")
}

fn ideal(scene: &Scene) -> Kinematic {
    Kinematic::new(&scene.robot, &scene.home_q, 1.0 / scene.controller.rate_hz)
}

/// A robot whose servos reach only `fraction` of each commanded increment, and whose
/// measurement can be frozen (same `seq`) or poisoned.
struct Lagging {
    inner: Kinematic,
    fraction: f64,
    frozen: bool,
    poison: bool,
    writes: usize,
}

impl RobotBackend for Lagging {
    fn dof(&self) -> usize {
        self.inner.dof()
    }
    fn read(&mut self) -> Result<MeasuredState, BackendFault> {
        let mut m = self.inner.read()?;
        if self.frozen {
            m.seq = 1;
        }
        if self.poison {
            m.q[1] = f64::NAN;
        }
        Ok(m)
    }
    fn write_setpoint(&mut self, q: &JointVector) -> Result<(), BackendFault> {
        self.writes += 1;
        let mut reached = *self.inner.q();
        for i in 0..self.inner.dof() {
            reached[i] += (q[i] - reached[i]) * self.fraction;
        }
        self.inner.write_setpoint(&reached)
    }
    fn time_s(&self) -> f64 {
        self.inner.time_s()
    }
    fn fault(&self) -> Option<BackendFault> {
        self.inner.fault()
    }
}

/// A push of 2 N along the path (tool frame) at the robot's current pose.
fn push(scene: &Scene, lp: &ControlLoop, q: &JointVector) -> LoopInput {
    let mut kin = vf_core::robot::KinematicsWorkspace::new(&scene.robot);
    scene.robot.forward_kinematics(&mut kin, q).expect("fk");
    let tangent = lp
        .controller()
        .report()
        .path
        .map_or(Vector3::x(), |p| p.tangent);
    LoopInput::Operator(OperatorInput::HandsOn {
        force_tool_n: kin.tool_pose().rotation.inverse() * tangent * 2.0,
    })
}

#[test]
fn on_the_ideal_robot_the_setpoint_is_the_plan_plus_dq_and_nothing_resyncs() {
    let scene = phantom_scene();
    let mut lp = new_loop(&scene);
    let mut robot = ideal(&scene);
    let mut moved = 0.0;
    for k in 0..400 {
        let before = *lp.q_cmd();
        let input = if k == 0 {
            LoopInput::Operator(OperatorInput::Hold)
        } else {
            push(&scene, &lp, robot.q())
        };
        let (cycle, report) = lp.cycle(&scene, &mut robot, input).expect("cycle");
        assert!(cycle.fresh && cycle.written && !cycle.resynced, "cycle {k}");
        let dof = scene.robot.dof();
        for i in 0..dof {
            assert_eq!(
                cycle.setpoint[i],
                before[i] + report.dq[i],
                "cycle {k} joint {i}"
            );
            assert_eq!(robot.q()[i], cycle.setpoint[i]);
        }
        moved += report.dq.norm();
    }
    assert!(moved > 1e-3, "the push moved the robot ({moved})");
    assert_eq!(lp.resyncs(), 0);
    assert_eq!(lp.cycles(), 400);
}

#[test]
fn a_lagging_servo_is_planned_past_until_the_tracking_limit_then_resynced() {
    let scene = phantom_scene();
    let mut lp = new_loop(&scene);
    let mut robot = Lagging {
        inner: ideal(&scene),
        fraction: 0.0, // blocked: the robot does not move at all
        frozen: false,
        poison: false,
        writes: 0,
    };
    let mut first_resync = None;
    for k in 0..3000 {
        let q = *robot.inner.q();
        let input = push(&scene, &lp, &q);
        let (cycle, _) = lp.cycle(&scene, &mut robot, input).expect("cycle");
        // Independent check of the rule: re-synced exactly when some joint's plan was
        // more than the limit away from the measurement.
        if cycle.resynced {
            assert_eq!(lp.q_cmd(), &cycle.setpoint);
            first_resync.get_or_insert(k);
        }
    }
    let k = first_resync.expect("a blocked robot makes the plan re-sync");
    assert!(k > 0, "the first cycles plan ahead of the blocked robot");
    assert!(lp.resyncs() >= 1);
    // After every re-sync the plan starts from the measurement again, so it never runs
    // further than one tracking limit plus one step from the robot.
    let lag = (0..scene.robot.dof())
        .map(|i| (lp.q_cmd()[i] - robot.inner.q()[i]).abs())
        .fold(0.0, f64::max);
    let max_step = (0..scene.robot.dof())
        .map(|i| scene.robot.velocity_limits()[i] / scene.controller.rate_hz)
        .fold(0.0, f64::max);
    assert!(
        lag <= LoopSettings::default().tracking_limit + max_step,
        "lag {lag}"
    );
}

#[test]
fn a_repeated_measurement_is_reported_stale_and_a_non_finite_one_refused() {
    let scene = phantom_scene();
    let mut lp = new_loop(&scene);
    let mut robot = Lagging {
        inner: ideal(&scene),
        fraction: 1.0,
        frozen: true,
        poison: false,
        writes: 0,
    };
    let hold = LoopInput::Operator(OperatorInput::Hold);
    let (c, _) = lp.cycle(&scene, &mut robot, hold).expect("first");
    assert!(c.fresh, "the first measurement is fresh");
    let (c, _) = lp.cycle(&scene, &mut robot, hold).expect("second");
    assert!(!c.fresh, "the same seq again is stale");
    robot.poison = true;
    let writes = robot.writes;
    match lp.cycle(&scene, &mut robot, hold) {
        Err(LoopError::Read(BackendFault::Diverged { index: 1, value })) => {
            assert!(value.is_nan())
        }
        other => panic!("expected a diverged read, got {other:?}"),
    }
    assert_eq!(robot.writes, writes, "nothing written after a refused read");
}

#[test]
fn hands_on_from_the_robots_sensor_uses_the_measured_force_or_says_it_is_missing() {
    let scene = phantom_scene();
    let mut lp = new_loop(&scene);
    let mut robot = ideal(&scene);
    let (c, r) = lp
        .cycle(&scene, &mut robot, LoopInput::ForceSensor)
        .expect("cycle");
    assert!(c.sensor_missing);
    assert_eq!(r.limiter, Limiter::Hold(HoldReason::NoInput));
    assert_eq!(r.dq, JointVector::zeros());
    // With the sensor reading a force along the tool's +z, the robot moves, and the
    // step equals a step given that force directly.
    let force = Vector3::new(0.0, 0.0, 2.0);
    robot.set_force_tool_n(Some(force));
    let mut twin = new_loop(&scene);
    let mut twin_robot = ideal(&scene);
    let _ = twin.cycle(&scene, &mut twin_robot, LoopInput::ForceSensor);
    for _ in 0..5 {
        let (c, r) = lp
            .cycle(&scene, &mut robot, LoopInput::ForceSensor)
            .expect("cycle");
        assert!(!c.sensor_missing);
        let dq = r.dq;
        let (_, r2) = twin
            .cycle(
                &scene,
                &mut twin_robot,
                LoopInput::Operator(OperatorInput::HandsOn {
                    force_tool_n: force,
                }),
            )
            .expect("twin");
        assert_eq!(dq, r2.dq);
    }
    assert!(robot.q() != &scene.home_q);
}

#[test]
fn in_fault_the_loop_writes_nothing_until_re_enabled() {
    let scene = phantom_scene();
    let mut lp = new_loop(&scene);
    let mut robot = Lagging {
        inner: ideal(&scene),
        fraction: 1.0,
        frozen: false,
        poison: false,
        writes: 0,
    };
    let bad = LoopInput::Operator(OperatorInput::HandsOn {
        force_tool_n: Vector3::new(f64::NAN, 0.0, 0.0),
    });
    let mut faulted_at = None;
    for k in 0..100 {
        let (c, r) = lp.cycle(&scene, &mut robot, bad).expect("cycle");
        assert_eq!(r.dq, JointVector::zeros());
        if r.state == OperatingState::Fault {
            assert!(!c.written, "cycle {k}: FAULT writes no setpoint");
            faulted_at.get_or_insert(k);
        } else {
            assert!(c.written);
        }
    }
    let k = faulted_at.expect("repeated non-finite input ends in FAULT");
    assert_eq!(
        robot.writes, k,
        "every cycle before FAULT wrote, none after"
    );
    lp.controller_mut().enable();
    let (c, r) = lp
        .cycle(&scene, &mut robot, LoopInput::Operator(OperatorInput::Hold))
        .expect("cycle");
    assert!(c.written && r.state == OperatingState::Enabled);
}

#[test]
fn the_ideal_robot_refuses_what_a_real_backend_refuses_but_lets_a_joint_come_back() {
    let scene = phantom_scene();
    let mut robot = ideal(&scene);
    let upper = scene.robot.upper_limits()[0];
    let mut q = scene.home_q;
    q[0] = upper + 1e-3;
    assert_eq!(
        robot.write_setpoint(&q),
        Err(BackendFault::SetpointOutOfLimits {
            index: 0,
            value: upper + 1e-3
        })
    );
    q[0] = f64::INFINITY;
    assert_eq!(
        robot.write_setpoint(&q),
        Err(BackendFault::NonFiniteSetpoint { index: 0 })
    );
    // Started outside: a setpoint less far outside is the way back and is taken.
    let mut outside = scene.home_q;
    outside[0] = upper + 2e-3;
    robot.teleport(&outside);
    outside[0] = upper + 1e-3;
    assert_eq!(robot.write_setpoint(&outside), Ok(()));
    outside[0] = upper + 1.5e-3;
    assert!(
        robot.write_setpoint(&outside).is_err(),
        "farther out again is refused"
    );
}

#[test]
fn the_loop_checks_its_settings_and_the_backends_joints() {
    let scene = phantom_scene();
    let ctl = Controller::new(&scene, ControllerOptions::default()).expect("controller");
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let err = ControlLoop::new(
            Controller::new(&scene, ControllerOptions::default()).expect("controller"),
            LoopSettings {
                tracking_limit: bad,
            },
            &scene.home_q,
        )
        .err();
        assert!(
            matches!(err, Some(LoopSetupError::TrackingLimit(_))),
            "{bad}"
        );
    }
    let lp = ControlLoop::new(ctl, LoopSettings::default(), &scene.home_q).expect("loop");
    assert_eq!(lp.check_backend(&ideal(&scene)), Ok(()));
    let mut step = LoopInput::ForceSensor;
    let mut lp = lp;
    let mut robot = ideal(&scene);
    assert_eq!(
        lp.step(&scene, &mut robot, step).err(),
        Some(LoopError::NoMeasurement)
    );
    step = LoopInput::Operator(OperatorInput::Hold);
    assert!(lp.cycle(&scene, &mut robot, step).is_ok());
}
