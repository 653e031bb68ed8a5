//! The simulated robot against independent oracles: a second-order servo model,
//! encoder quantisation, the compliance `F / k`, sensor statistics, contacts with the
//! bundled phantom, determinism, faults, and the threaded backend in both clocks.
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use vf_core::Pose;
use vf_core::backend::{BackendFault, RobotBackend};
use vf_core::robot::{JointKind, JointVector, KinematicsWorkspace};
use vf_core::scene::Scene;
use vf_sim::{SimBackend, SimClock, SimFault, SimInput, SimSettings, Simulator, ToolMount};

fn phantom() -> Scene {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/scenes/nasal_phantom.toml"
    );
    Scene::load(file).expect("bundled scene loads")
}

fn fk_tool(scene: &Scene, q: &JointVector) -> Pose {
    let mut ws = KinematicsWorkspace::new(&scene.robot);
    scene
        .robot
        .forward_kinematics(&mut ws, q)
        .expect("finite q");
    *ws.tool_pose()
}

/// The unit step response of `m x'' + c x' + k x = k u` (underdamped), from rest.
fn second_order_step(m: f64, k: f64, c: f64, t: f64) -> f64 {
    let wn = (k / m).sqrt();
    let zeta = c / (2.0 * (k * m).sqrt());
    assert!(zeta < 1.0, "oracle written for the underdamped case");
    let wd = wn * (1.0 - zeta * zeta).sqrt();
    1.0 - (-zeta * wn * t).exp() * ((wd * t).cos() + zeta * wn / wd * (wd * t).sin())
}

#[test]
fn servo_step_follows_the_second_order_model_of_its_gains() {
    let scene = phantom();
    // A stiff tool mount so that the chain behaves as one rigid load; 5 kHz physics so
    // that the integrator's own damping is small against the model's.
    let settings = SimSettings {
        physics_rate_hz: 5000.0,
        tool_stiffness_n_per_m: 1e8,
        tool_rot_stiffness_nm_per_rad: 1e6,
        ..SimSettings::default()
    };
    let mut sim = Simulator::new(&scene, &settings, ToolMount::Robot).expect("builds");
    // The bundled URDF has no inertias: every body (7 joint bodies + the tool) gets
    // the placeholder mass. The x stage (first joint, prismatic) carries all of them.
    assert_eq!(sim.placeholder_bodies(), 8);
    let m = 8.0 * settings.missing_inertia_mass_kg;
    let step = 1e-3;
    let q0 = sim.true_q();
    let mut sp = q0;
    sp[0] += step;
    sim.set_setpoint(&sp).expect("within limits");
    let mut worst = 0.0f64;
    for _ in 0..500 {
        sim.step().expect("healthy");
        let model = second_order_step(
            m,
            settings.servo_stiffness,
            settings.servo_damping,
            sim.time_s(),
        );
        let got = (sim.true_q()[0] - q0[0]) / step;
        worst = worst.max((got - model).abs());
    }
    // Tolerance: 4 % of the step (implicit-Euler servo at dt·ωn = 0.05, and the
    // coupling to the other servo-held joints).
    assert!(worst < 0.04, "worst deviation from the model: {worst}");
    assert!(
        (sim.true_q()[0] - sp[0]).abs() < 1e-6,
        "settles on the setpoint"
    );
}

#[test]
fn encoders_are_multiples_of_the_resolution_within_half_a_step() {
    let scene = phantom();
    let settings = SimSettings::default();
    let mut sim = Simulator::new(&scene, &settings, ToolMount::Robot).expect("builds");
    let home = scene.home_q;
    let mut checked = 0;
    for i in 0..300 {
        let mut sp = home;
        let s = (i as f64 * 0.02).sin();
        sp[0] += 0.002 * s;
        sp[4] += 0.01 * s;
        sp[6] += 0.05 * s;
        sim.set_setpoint(&sp).expect("within limits");
        sim.step().expect("healthy");
        let meas = sim.measured();
        let truth = sim.true_q();
        for (k, j) in scene.robot.joints().iter().enumerate() {
            let res = match j.kind {
                JointKind::Prismatic => settings.encoder_resolution_m,
                _ => settings.encoder_resolution_rad,
            };
            let n = meas.q[k] / res;
            assert!(
                (n - n.round()).abs() < 1e-6,
                "joint {k}: {} not a multiple",
                meas.q[k]
            );
            assert!(
                (meas.q[k] - truth[k]).abs() <= 0.5 * res * (1.0 + 1e-9),
                "joint {k}: {} vs true {}",
                meas.q[k],
                truth[k]
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 300 * 7);
}

#[test]
fn a_static_hand_force_deflects_the_tip_by_f_over_k_unseen_by_the_encoders() {
    // Without the anatomy: a wall touched by the deflected tool would add its force.
    let mut scene = phantom();
    scene.anatomy.clear();
    let settings = SimSettings::default();
    let mut sim = Simulator::new(&scene, &settings, ToolMount::Robot).expect("builds");
    let q_rest = sim.true_q();
    let force = Vector3::new(3.0, -2.0, 4.0);
    sim.set_hand_force(force);
    sim.advance(1.0).expect("healthy");
    // Undeflected tool: forward kinematics of the true joint positions.
    let q = sim.true_q();
    let tip_rigid = fk_tool(&scene, &q).translation.vector;
    let tip_true = sim.true_tool_pose().translation.vector;
    let expected = force / settings.tool_stiffness_n_per_m;
    let err = (tip_true - tip_rigid - expected).norm() / expected.norm();
    assert!(
        err < 0.03,
        "deflection {:?} vs F/k {:?}",
        tip_true - tip_rigid,
        expected
    );
    // The encoders moved only by the servos' own compliance under the load: at most
    // |F| / k for a prismatic joint, |F| r / k for a revolute one (r <= 0.3 m, the
    // handle's distance from any axis of this robot).
    let meas = sim.measured().q;
    for (k, j) in scene.robot.joints().iter().enumerate() {
        let bound = match j.kind {
            JointKind::Prismatic => force.norm() / settings.servo_stiffness,
            _ => force.norm() * 0.3 / settings.servo_rot_stiffness,
        } + settings.encoder_resolution_m;
        assert!(
            (meas[k] - q_rest[k]).abs() <= bound,
            "joint {k} moved {} > {bound}",
            meas[k] - q_rest[k]
        );
    }
}

#[test]
fn force_sensor_mean_and_sd_are_applied_plus_bias_and_noise() {
    let scene = phantom();
    let settings = SimSettings {
        ft_noise_n: 0.2,
        ft_bias_n: [0.5, -0.3, 0.1],
        seed: 11,
        ..SimSettings::default()
    };
    let mut sim = Simulator::new(&scene, &settings, ToolMount::Robot).expect("builds");
    let force = Vector3::new(1.0, 2.0, -1.5);
    sim.set_hand_force(force);
    sim.advance(0.3).expect("settles");
    let n = 4000;
    let mut sum = Vector3::zeros();
    let mut sum_sq = Vector3::zeros();
    for _ in 0..n {
        sim.step().expect("healthy");
        let meas = sim.measured().force_tool_n.expect("robot has a sensor");
        let truth =
            sim.true_tool_pose().rotation.inverse() * force + Vector3::from(settings.ft_bias_n);
        let e = meas - truth;
        sum += e;
        sum_sq += e.component_mul(&e);
    }
    let mean = sum / n as f64;
    let var = sum_sq / n as f64 - mean.component_mul(&mean);
    let se = settings.ft_noise_n / (n as f64).sqrt();
    for a in 0..3 {
        assert!(mean[a].abs() < 4.0 * se, "axis {a}: mean error {}", mean[a]);
        let sd = var[a].sqrt();
        // The sd of a normal sample's sd is about sigma / sqrt(2n) (1.1 % here).
        assert!(
            (sd / settings.ft_noise_n - 1.0).abs() < 0.05,
            "axis {a}: sd {sd}"
        );
    }
}

/// Ramps joint `j` by `delta` over `ramp` steps and holds for `hold` steps.
fn ramp(sim: &mut Simulator, home: &JointVector, j: usize, delta: f64, ramp: usize, hold: usize) {
    for i in 0..ramp + hold {
        let mut sp = *home;
        sp[j] += delta * ((i + 1) as f64 / ramp as f64).min(1.0);
        sim.set_setpoint(&sp).expect("within limits");
        sim.step().expect("healthy");
    }
}

#[test]
fn pushing_into_the_wall_counts_contacts_and_free_motion_none() {
    let scene = phantom();
    let settings = SimSettings::default();
    let mut sim = Simulator::new(&scene, &settings, ToolMount::Robot).expect("builds");
    // Lowering the z stage by 4 mm presses the shaft onto the floor of the nostril.
    ramp(&mut sim, &scene.home_q, 2, -0.004, 300, 100);
    let c = sim.contacts();
    assert!(c.events >= 1 && c.touching, "{c:?}");
    assert!(c.max_penetration_m > 0.0, "{c:?}");
    // Moving the x stage by 4 mm (along the cavity) touches nothing.
    sim.reset(&scene.home_q).expect("finite");
    ramp(&mut sim, &scene.home_q, 0, 0.004, 300, 100);
    let c = sim.contacts();
    assert_eq!((c.events, c.touching, c.max_penetration_m), (0, false, 0.0));
}

#[test]
fn freehand_tool_follows_the_hand_poses() {
    let scene = phantom();
    let mut sim =
        Simulator::new(&scene, &SimSettings::default(), ToolMount::Freehand).expect("builds");
    let start = fk_tool(&scene, &scene.home_q);
    assert!((sim.true_tool_pose().translation.vector - start.translation.vector).norm() < 1e-12);
    for i in 1..=200 {
        let t = i as f64 * 1e-3;
        let pose = Pose::from_parts(
            Translation3::from(start.translation.vector + Vector3::new(0.002 * t, -0.001 * t, 0.0)),
            start.rotation * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1 * t),
        );
        sim.set_freehand_pose(&pose);
        sim.step().expect("healthy");
        let got = sim.true_tool_pose();
        assert!((got.translation.vector - pose.translation.vector).norm() < 1e-12);
        assert!(got.rotation.angle_to(&pose.rotation) < 1e-9);
    }
    let m = sim.measured();
    assert!(m.force_tool_n.is_none() && m.q == JointVector::zeros());
}

fn run_trajectory(settings: &SimSettings) -> Vec<(JointVector, Vector3<f64>, Pose)> {
    let scene = phantom();
    let mut sim = Simulator::new(&scene, settings, ToolMount::Robot).expect("builds");
    let mut out = Vec::new();
    for i in 0..300 {
        let mut sp = scene.home_q;
        sp[0] += 0.001 * (i as f64 * 0.03).sin();
        sp[3] += 0.01 * (i as f64 * 0.02).sin();
        sim.set_setpoint(&sp).expect("within limits");
        sim.set_hand_force(Vector3::new(0.5, -1.0, 0.2) * (i as f64 * 0.01).cos());
        sim.step().expect("healthy");
        let m = sim.measured();
        out.push((m.q, m.force_tool_n.expect("sensor"), sim.true_tool_pose()));
    }
    out
}

#[test]
fn same_seed_same_trajectory_different_seed_different_noise() {
    let a = run_trajectory(&SimSettings {
        seed: 5,
        ..SimSettings::default()
    });
    let b = run_trajectory(&SimSettings {
        seed: 5,
        ..SimSettings::default()
    });
    assert_eq!(a, b, "bit-identical for one seed");
    let c = run_trajectory(&SimSettings {
        seed: 6,
        ..SimSettings::default()
    });
    let differing = a.iter().zip(&c).filter(|(x, y)| x.1 != y.1).count();
    assert_eq!(
        differing,
        a.len(),
        "every force sample differs with another seed"
    );
    // The noise does not act on the dynamics: the motion is the same.
    assert!(a.iter().zip(&c).all(|(x, y)| x.0 == y.0 && x.2 == y.2));
}

#[test]
fn a_robot_at_rest_for_ten_seconds_still_follows_a_new_setpoint() {
    let scene = phantom();
    let mut sim =
        Simulator::new(&scene, &SimSettings::default(), ToolMount::Robot).expect("builds");
    sim.advance(10.0).expect("healthy");
    assert!((sim.time_s() - 10.0).abs() < 1e-9);
    let mut sp = scene.home_q;
    sp[1] += 0.002;
    sim.set_setpoint(&sp).expect("within limits");
    sim.advance(0.2).expect("healthy");
    assert!(
        (sim.true_q()[1] - sp[1]).abs() < 1e-5,
        "moved to {}",
        sim.true_q()[1]
    );
}

#[test]
fn absurd_gains_are_a_typed_divergence_naming_the_joint() {
    let scene = phantom();
    let settings = SimSettings {
        servo_stiffness: 1e12,
        servo_max_force: 1e12,
        ..SimSettings::default()
    };
    let mut sim = Simulator::new(&scene, &settings, ToolMount::Robot).expect("valid numbers");
    let mut sp = scene.home_q;
    sp[0] += 0.01;
    sim.set_setpoint(&sp).expect("within limits");
    let fault = sim.advance(0.1).expect_err("must diverge");
    match fault {
        SimFault::Diverged { index, value } => {
            assert_eq!(index, 0, "the x stage");
            assert!(
                value.abs() > 100.0 * scene.robot.velocity_limits()[0],
                "{value}"
            );
        }
        other => panic!("{other:?}"),
    }
    // Sticky, and nothing non-finite leaks into the measurement.
    assert_eq!(sim.step(), Err(fault));
    let m = sim.measured();
    assert!(m.q.iter().all(|v| v.is_finite()));
    assert!(
        m.force_tool_n
            .expect("sensor")
            .iter()
            .all(|v| v.is_finite())
    );
    // A reset clears it.
    sim.reset(&scene.home_q).expect("finite");
    assert_eq!(sim.fault(), None);
}

#[test]
fn bad_setpoints_and_inputs_are_typed_errors() {
    let scene = phantom();
    let mut sim =
        Simulator::new(&scene, &SimSettings::default(), ToolMount::Robot).expect("builds");
    let mut q = scene.home_q;
    q[3] = f64::NAN;
    assert_eq!(
        sim.set_setpoint(&q),
        Err(BackendFault::NonFiniteSetpoint { index: 3 })
    );
    let mut q = scene.home_q;
    q[0] = 1.0;
    assert_eq!(
        sim.set_setpoint(&q),
        Err(BackendFault::SetpointOutOfLimits {
            index: 0,
            value: 1.0
        })
    );
    assert_eq!(sim.setpoint(), &scene.home_q, "previous setpoint kept");
    let mut q = scene.home_q;
    q[2] = f64::INFINITY;
    assert_eq!(sim.reset(&q), Err(SimFault::NonFiniteJoint { index: 2 }));
    sim.set_hand_force(Vector3::new(f64::NAN, 0.0, 0.0));
    assert_eq!(
        sim.step(),
        Err(SimFault::NonFiniteInput { what: "hand force" })
    );
    assert_eq!(sim.step(), Ok(()), "not sticky");
    assert_eq!(sim.hand_force_robot_n(), Vector3::zeros());
    let bad = SimSettings {
        physics_rate_hz: 0.0,
        ..SimSettings::default()
    };
    assert!(matches!(
        Simulator::new(&scene, &bad, ToolMount::Robot),
        Err(vf_sim::SimSetupError::Field {
            field: "physics_rate_hz",
            ..
        })
    ));
}

#[test]
fn lockstep_backend_matches_the_simulator_stepped_directly() {
    let scene = phantom();
    let settings = SimSettings {
        seed: 3,
        ..SimSettings::default()
    };
    let period = 0.002; // two physics steps per control period
    let setpoint = |i: usize| {
        let mut sp = scene.home_q;
        sp[0] += 0.001 * (i as f64 * 0.05).sin();
        sp
    };
    let force = |i: usize| Vector3::new(0.0, 1.0, 0.0) * (i as f64 * 0.02).sin();

    let mut direct = Simulator::new(&scene, &settings, ToolMount::Robot).expect("builds");
    let mut expected = Vec::new();
    for i in 0..200 {
        direct.set_hand_force(force(i));
        direct.set_setpoint(&setpoint(i)).expect("within limits");
        direct.advance(period).expect("healthy");
        expected.push(direct.measured());
    }

    let sim = Simulator::new(&scene, &settings, ToolMount::Robot).expect("builds");
    let mut backend = SimBackend::spawn(
        sim,
        SimClock::Lockstep {
            control_period_s: period,
        },
    )
    .expect("spawns");
    assert_eq!(backend.dof(), 7);
    let first = backend.read().expect("initial measurement");
    assert_eq!(first.seq, 0);
    for (i, want) in expected.iter().enumerate() {
        backend.set_input(SimInput {
            hand_force_robot_n: force(i),
            freehand_pose: None,
        });
        backend.write_setpoint(&setpoint(i)).expect("accepted");
        let got = backend.read().expect("advanced");
        assert_eq!(&got, want, "period {i}");
    }
    assert!((backend.time_s() - 0.4).abs() < 1e-9);
    assert!((backend.truth().time_s - 0.4).abs() < 1e-9);
    let mut bad = scene.home_q;
    bad[1] = f64::NAN;
    assert_eq!(
        backend.write_setpoint(&bad),
        Err(BackendFault::NonFiniteSetpoint { index: 1 })
    );
    let sim = backend.shutdown().expect("healthy");
    assert!((sim.time_s() - 0.4).abs() < 1e-9);
}

#[test]
fn realtime_backend_runs_on_the_wall_clock_and_follows_setpoints() {
    let scene = phantom();
    let sim = Simulator::new(&scene, &SimSettings::default(), ToolMount::Robot).expect("builds");
    let wall = std::time::Instant::now();
    let mut backend = SimBackend::spawn(sim, SimClock::RealTime).expect("spawns");
    let mut sp = scene.home_q;
    sp[0] += 0.002;
    backend.write_setpoint(&sp).expect("accepted");
    std::thread::sleep(std::time::Duration::from_millis(400));
    let m = backend.read().expect("running");
    let elapsed = wall.elapsed().as_secs_f64();
    // Paced by the wall clock: never ahead of it (one step of slack).
    assert!(
        m.time_s <= elapsed + 0.002,
        "sim {} ahead of wall {elapsed}",
        m.time_s
    );
    // A step costs well under its 1 ms period, so the thread keeps up with the wall
    // clock even on a loaded machine; the 2 mm move settles in about 30 ms.
    assert!(m.time_s > 0.15, "the thread steps ({} s)", m.time_s);
    assert!(m.seq > 0);
    let m2 = backend.read().expect("running");
    assert!(m2.seq >= m.seq);
    assert!(
        (m.q[0] - sp[0]).abs() < 5e-5,
        "followed the setpoint: {}",
        m.q[0]
    );
    assert_eq!(backend.fault(), None);
    backend.shutdown().expect("healthy");
}

// --- the control side of the backend does not allocate --------------------------------

use vf_testkit::alloc::allocations;

#[test]
fn backend_control_side_does_not_allocate() {
    let scene = phantom();
    for clock in [
        SimClock::RealTime,
        SimClock::Lockstep {
            control_period_s: 0.001,
        },
    ] {
        let sim =
            Simulator::new(&scene, &SimSettings::default(), ToolMount::Robot).expect("builds");
        let mut backend = SimBackend::spawn(sim, clock).expect("spawns");
        // Warm-up.
        backend.write_setpoint(&scene.home_q).expect("accepted");
        backend.read().expect("running");
        let before = allocations();
        for i in 0..2000 {
            let mut sp = scene.home_q;
            sp[0] += 1e-4 * (i as f64 * 0.01).sin();
            backend.set_input(SimInput {
                hand_force_robot_n: Vector3::new(0.1, 0.0, 0.0),
                freehand_pose: None,
            });
            backend.write_setpoint(&sp).expect("accepted");
            let m = backend.read().expect("running");
            assert!(m.time_s >= 0.0);
            let _ = backend.truth();
            let _ = backend.time_s();
            let _ = backend.fault();
        }
        assert_eq!(allocations() - before, 0, "{clock:?}");
        backend.shutdown().expect("healthy");
    }
}
