//! The simulated operators driving simple kinematic stand-ins of the controller.
//!
//! Oracles: a DFT of the produced force (tremor band), a cross-correlation against an
//! injected disturbance (reaction delay), the kinematics of a straight path (speed,
//! end), the device's own definition (deadband, quantisation, range) and the entry
//! geometry (shaft line through the entry point).

use nalgebra::{Point3, Rotation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::Pose;
use vf_core::path::BSplinePath;
use vf_core::scene::{EntryPose, EntryPoseOptions, entry_pose};
use vf_sim::{
    FreehandOperator, HandsOnOperator, Operator, OperatorAction, OperatorObservation,
    OperatorSetupError, SubjectParams, TeleopOperator,
};
use vf_testkit::tool::bent_tool;

const DT: f64 = 1e-3;
/// The scene's admittance gain, 2 mm/s per N.
const K_ADMITTANCE: f64 = 2e-3;
/// The scene's teleoperation gain, 5 mm/s at full deflection.
const K_TELEOP: f64 = 5e-3;

/// A straight path along +x from `x0` to `x1` at height `z` (robot frame, m).
fn straight_path(x0: f64, x1: f64, z: f64) -> BSplinePath {
    let n = 13;
    let pts: Vec<Point3<f64>> = (0..n)
        .map(|i| Point3::new(x0 + (x1 - x0) * i as f64 / (n - 1) as f64, 0.0, z))
        .collect();
    BSplinePath::interpolate(&pts).unwrap()
}

fn obs<'a>(t: f64, pose: Pose, path: &'a BSplinePath) -> OperatorObservation<'a> {
    OperatorObservation {
        time_s: t,
        t_robot_tool: pose,
        path,
        entry_robot: Point3::origin(),
    }
}

fn force(a: OperatorAction) -> Vector3<f64> {
    match a {
        OperatorAction::HandForce { force_robot_n } => force_robot_n,
        other => panic!("expected a hand force, got {other:?}"),
    }
}

fn deflection(a: OperatorAction) -> Vector3<f64> {
    match a {
        OperatorAction::Deflection { deflection_tool } => deflection_tool,
        other => panic!("expected a deflection, got {other:?}"),
    }
}

fn tool_pose(a: OperatorAction) -> Pose {
    match a {
        OperatorAction::ToolPose { t_robot_tool } => t_robot_tool,
        other => panic!("expected a tool pose, got {other:?}"),
    }
}

/// The kinematic stand-in of the controller on a straight path along +x with k_r = 0:
/// only the input's x component moves the tip, `v = gain * f_x`, and not beyond the
/// path's ends. `disturb_y(t)` is added to the tip's y coordinate (an external push).
struct StandIn {
    x: f64,
    x0: f64,
    x1: f64,
    gain: f64,
    rotation: UnitQuaternion<f64>,
}

impl StandIn {
    fn new(x0: f64, x1: f64, gain: f64) -> Self {
        StandIn {
            x: x0,
            x0,
            x1,
            gain,
            rotation: UnitQuaternion::identity(),
        }
    }
    fn pose(&self, y: f64) -> Pose {
        Pose::from_parts(Point3::new(self.x, y, 0.0).into(), self.rotation)
    }
    /// Moves by the input along x (robot frame); returns the tip velocity, m/s.
    fn step(&mut self, input_x: f64) -> f64 {
        let v = self.gain * input_x;
        let x = (self.x + v * DT).clamp(self.x0, self.x1);
        let v = (x - self.x) / DT;
        self.x = x;
        v
    }
}

/// Runs a hands-on operator on the stand-in; returns (forces, tip velocities, time at
/// which the operator finished).
fn run_hands_on(
    p: &SubjectParams,
    seed: u64,
    gain: f64,
    disturb: &dyn Fn(usize) -> f64,
    steps: usize,
) -> (Vec<Vector3<f64>>, Vec<f64>, Option<f64>, f64) {
    let path = straight_path(0.0, 0.06, 0.0);
    let mut op = HandsOnOperator::new(p, DT, seed).unwrap();
    let mut robot = StandIn::new(0.0, 0.06, gain);
    let mut forces = Vec::with_capacity(steps);
    let mut vel = Vec::with_capacity(steps);
    let mut done = None;
    for i in 0..steps {
        let t = i as f64 * DT;
        let f = force(op.act(&obs(t, robot.pose(disturb(i)), &path)));
        forces.push(f);
        vel.push(robot.step(f.x));
        if done.is_none() && op.finished() {
            done = Some(t);
        }
    }
    (forces, vel, done, robot.x)
}

/// |DFT|^2 of `x` at frequency `f` (Hz), sampled every DT.
fn power_at(x: &[f64], f: f64) -> f64 {
    let w = std::f64::consts::TAU * f * DT;
    let (mut re, mut im) = (0.0, 0.0);
    for (i, v) in x.iter().enumerate() {
        re += v * (w * i as f64).cos();
        im -= v * (w * i as f64).sin();
    }
    re * re + im * im
}

#[test]
fn hands_on_tremor_spectrum_peaks_in_the_physiological_band() {
    for (subject, seed) in [(0u32, 11u64), (5, 12), (9, 13)] {
        let p = SubjectParams::draw(subject, 10, seed);
        let (forces, _, _, _) = run_hands_on(&p, seed, K_ADMITTANCE, &|_| 0.0, 6000);
        // The lateral (y) component over seconds 2-6: pull settled, no motion across.
        let y: Vec<f64> = forces[2000..6000].iter().map(|f| f.y).collect();
        let mean = y.iter().sum::<f64>() / y.len() as f64;
        let y: Vec<f64> = y.iter().map(|v| v - mean).collect();
        // Search 3-40 Hz in 0.25 Hz steps (the DFT resolution of 4 s).
        let (mut best_f, mut best_p) = (0.0, 0.0);
        let mut band = 0.0;
        let mut outside = 0.0;
        let mut f = 3.0;
        while f <= 40.0 {
            let pw = power_at(&y, f);
            if pw > best_p {
                best_p = pw;
                best_f = f;
            }
            if (8.0..=12.0).contains(&f) {
                band += pw;
            } else if f >= 16.0 {
                outside += pw;
            }
            f += 0.25;
        }
        assert!(
            (8.0..=12.0).contains(&best_f) && (best_f - p.tremor_freq_hz).abs() <= 1.5,
            "subject {subject}: peak at {best_f} Hz, tremor {} Hz",
            p.tremor_freq_hz
        );
        assert!(
            band > 5.0 * outside,
            "8-12 Hz power {band} vs 16-40 Hz {outside}"
        );
    }
}

#[test]
fn hands_on_reaction_delay_matches_cross_correlation() {
    let mut p = SubjectParams::draw(4, 10, 21);
    for delay in [0.15, 0.22] {
        p.reaction_delay_s = delay;
        // A random lateral push of the tip: Gauss-Markov, 0.5 mm RMS, 30 ms.
        let n = 8000;
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let phi = (-DT / 0.03f64).exp();
        let mut d = vec![0.0; n];
        let mut x = 0.0;
        for v in d.iter_mut() {
            let e: f64 = rng.random_range(-1.0..1.0) * 3f64.sqrt();
            x = phi * x + 0.5e-3 * (1.0 - phi * phi).sqrt() * e;
            *v = x;
        }
        let dd = d.clone();
        let (forces, _, _, _) = run_hands_on(&p, 5, K_ADMITTANCE, &move |i| dd[i], n);
        // Cross-correlation of the lateral force with the negated push, lags 0-400 ms,
        // over seconds 1-7 (the tip still well before the end).
        let (mut best_lag, mut best_c) = (0, f64::NEG_INFINITY);
        for lag in 0..400 {
            let c: f64 = (1000..7000).map(|i| forces[i + lag].y * -d[i]).sum();
            if c > best_c {
                best_c = c;
                best_lag = lag;
            }
        }
        let measured = best_lag as f64 * DT;
        assert!(
            (measured - delay).abs() <= 0.003,
            "delay {delay} s, cross-correlation peak at {measured} s"
        );
    }
}

#[test]
fn hands_on_reaches_its_preferred_speed_and_the_end_whatever_the_gain() {
    for (subject, seed, gain) in [
        (0u32, 31u64, K_ADMITTANCE),
        (9, 32, K_ADMITTANCE),
        (5, 33, 2.0 * K_ADMITTANCE),
    ] {
        let p = SubjectParams::draw(subject, 10, seed);
        let (forces, vel, done, x_end) = run_hands_on(&p, seed, gain, &|_| 0.0, 60_000);
        let done = done.unwrap_or_else(|| panic!("subject {subject} never finished"));
        assert!(x_end >= 0.06 - 0.5e-3, "tip at {x_end} m when finished");
        // Mean speed over the middle of the path (10 mm .. 45 mm of 60 mm).
        let path_x: Vec<f64> = vel
            .iter()
            .scan(0.0, |x, v| {
                *x += v * DT;
                Some(*x)
            })
            .collect();
        let mid: Vec<f64> = vel
            .iter()
            .zip(&path_x)
            .filter(|(_, x)| (0.01..0.045).contains(*x))
            .map(|(v, _)| *v)
            .collect();
        let mean = mid.iter().sum::<f64>() / mid.len() as f64;
        assert!(
            (mean / p.preferred_speed_m_s - 1.0).abs() < 0.1,
            "subject {subject}: mean speed {mean} vs preferred {}",
            p.preferred_speed_m_s
        );
        // The expected time: 60 mm at the preferred speed plus the slowdown and the
        // start-up; well under twice that.
        let nominal = 0.06 / p.preferred_speed_m_s;
        assert!(
            done > 0.8 * nominal && done < 1.6 * nominal,
            "finished at {done} s, nominal {nominal}"
        );
        // After finishing the hand lets go.
        assert_eq!(forces.last().copied(), Some(Vector3::zeros()));
        // Over-push: the force across the path exceeds the pull along it by about the
        // factor (the press is along the tool's z, across the path here).
        let along: f64 = forces[5000..10000].iter().map(|f| f.x).sum::<f64>() / 5000.0;
        let across: f64 = forces[5000..10000].iter().map(|f| f.z).sum::<f64>() / 5000.0;
        let want = (p.over_push_factor - 1.0) * along;
        assert!(
            (across - want).abs() < 0.1 * want.max(0.05),
            "press {across} N, expected {want} N"
        );
    }
}

/// Runs a teleoperator on the stand-in (tool frame = robot frame here); returns the
/// deflections and tip velocities.
fn run_teleop(p: &SubjectParams, seed: u64, steps: usize) -> (Vec<Vector3<f64>>, Vec<f64>, bool) {
    let path = straight_path(0.0, 0.06, 0.0);
    let mut op = TeleopOperator::new(p, DT, seed).unwrap();
    let mut robot = StandIn::new(0.0, 0.06, K_TELEOP);
    let mut defl = Vec::with_capacity(steps);
    let mut vel = Vec::with_capacity(steps);
    for i in 0..steps {
        let d = deflection(op.act(&obs(i as f64 * DT, robot.pose(0.0), &path)));
        defl.push(d);
        vel.push(robot.step(d.x));
    }
    (defl, vel, op.finished())
}

/// Total variation per second of the 100 ms moving average of `v` (which removes the
/// 8-12 Hz tremor band), over its mean: how often and how much the commanded speed
/// changes at the frequencies a person controls.
fn roughness(v: &[f64]) -> f64 {
    let w = 100;
    let smooth: Vec<f64> = v
        .windows(w)
        .map(|s| s.iter().sum::<f64>() / w as f64)
        .collect();
    let tv: f64 = smooth.windows(2).map(|p| (p[1] - p[0]).abs()).sum();
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    tv / (smooth.len() as f64 * DT) / mean
}

#[test]
fn teleop_respects_the_device_and_is_rougher_than_hands_on() {
    for (subject, seed) in [(1u32, 41u64), (8, 42)] {
        let p = SubjectParams::draw(subject, 10, seed);
        let (defl, vel, finished) = run_teleop(&p, seed, 60_000);
        assert!(finished, "subject {subject} did not finish");
        let mut nonzero = 0;
        for d in &defl {
            for &c in d.iter() {
                assert!((-1.0..=1.0).contains(&c), "deflection {c} out of range");
                if c != 0.0 {
                    nonzero += 1;
                    assert!(c.abs() >= p.teleop_deadband, "{c} inside the deadband");
                    let k = c / p.teleop_quantum;
                    assert!(
                        (k - k.round()).abs() < 1e-9,
                        "{c} is not a multiple of the quantum"
                    );
                }
            }
        }
        assert!(nonzero > 1000);
        // Sample-and-hold at the device rate: the value changes at most at that rate.
        let changes = defl.windows(2).filter(|w| w[0] != w[1]).count();
        let secs = defl.len() as f64 * DT;
        assert!(changes as f64 <= p.teleop_update_hz * secs + 1.0);
        // Compare with the same subject hands-on, on their moving parts.
        let (_, vel_h, _, _) = run_hands_on(&p, seed, K_ADMITTANCE, &|_| 0.0, 60_000);
        let moving = |v: &[f64]| -> Vec<f64> {
            let end = v.iter().rposition(|x| *x > 0.0).unwrap_or(0);
            v[1000..end.max(1001)].to_vec()
        };
        let r_tele = roughness(&moving(&vel));
        let r_hands = roughness(&moving(&vel_h));
        eprintln!("subject {subject}: roughness teleop {r_tele} /s, hands-on {r_hands} /s");
        assert!(
            r_tele > 1.5 * r_hands,
            "teleop roughness {r_tele} /s vs hands-on {r_hands} /s"
        );
        // Which mode is faster is an outcome of the model, reported, not required.
        let t_tele = vel.iter().rposition(|x| *x > 0.0).unwrap_or(0);
        let t_hands = vel_h.iter().rposition(|x| *x > 0.0).unwrap_or(0);
        eprintln!("subject {subject}: last motion teleop {t_tele} ms, hands-on {t_hands} ms");
    }
}

struct FreehandRun {
    /// Distance of the entry point from the shaft line, m, per cycle.
    entry_dist: Vec<f64>,
    /// Distance of the tip from the (straight) path, m, per cycle.
    path_err: Vec<f64>,
    finished: bool,
    poses: Vec<Pose>,
}

fn run_freehand(p: &SubjectParams, seed: u64, steps: usize) -> FreehandRun {
    // The path 20-70 mm deep, 10 mm below the entry (the nostril at the origin).
    let z = -0.01;
    let path = straight_path(0.02, 0.07, z);
    let tool = bent_tool();
    let shape = EntryPose::from_tool(&tool).unwrap();
    let entry = Point3::origin();
    let mut pose = entry_pose(
        &shape,
        &Point3::new(0.02, 0.0, z),
        &entry,
        EntryPoseOptions { roll_rad: 0.0 },
    )
    .unwrap();
    let mut op = FreehandOperator::new(p, DT, seed, &shape).unwrap();
    let mut run = FreehandRun {
        entry_dist: Vec::with_capacity(steps),
        path_err: Vec::with_capacity(steps),
        finished: false,
        poses: Vec::with_capacity(steps),
    };
    for i in 0..steps {
        let o = OperatorObservation {
            time_s: i as f64 * DT,
            t_robot_tool: pose,
            path: &path,
            entry_robot: entry,
        };
        pose = tool_pose(op.act(&o));
        let a = pose * tool[1].a_tool;
        let b = pose * tool[1].b_tool;
        let u = (b - a).normalize();
        let ap = entry - a;
        run.entry_dist.push((ap - u * ap.dot(&u)).norm());
        let tip = pose * Point3::origin();
        let x = tip.x.clamp(0.02, 0.07);
        run.path_err.push((tip - Point3::new(x, 0.0, z)).norm());
        run.poses.push(pose);
        if op.finished() {
            run.finished = true;
            break;
        }
    }
    run
}

fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

#[test]
fn freehand_keeps_the_shaft_at_the_entry_and_follows_the_path() {
    for (subject, seed) in [(0u32, 51u64), (9, 52)] {
        let p = SubjectParams::draw(subject, 10, seed);
        let run = run_freehand(&p, seed, 80_000);
        assert!(run.finished, "subject {subject} did not reach the end");
        let max_entry = run.entry_dist.iter().cloned().fold(0.0, f64::max);
        // The pivot error bounds the offset of the pivot; tremor shakes the whole tool
        // (5 sigma of its RMS length), the orientation lag adds a little.
        let bound = p.freehand_pivot_error_m + 5.0 * p.tremor_displacement_rms_m;
        assert!(
            max_entry < bound,
            "shaft {max_entry} m from the entry (bound {bound} m)"
        );
        let err = rms(&run.path_err);
        eprintln!(
            "subject {subject}: freehand path error {err} m, shaft to entry max {max_entry} m"
        );
        assert!(err.is_finite() && err > 0.0, "path error {err} m");
    }
}

#[test]
fn freehand_visual_correction_removes_most_of_a_large_drift() {
    // A drift that dominates every other error source (5 mm RMS, against sub-mm
    // tremor, pivot and lag errors), so the tip error is the drift the visual loop
    // leaves. The loop is a leaky integrator of the perceived error: for a
    // Gauss-Markov drift of rate a = 1/tau and a gain K the undelayed residual is
    // sqrt(a / (a + K)) of the drift; the delay makes it somewhat worse, never better
    // than that, and without correction (K = 0) the drift stays.
    let mut p = SubjectParams::draw(5, 10, 63);
    p.freehand_drift_rms_m = 5e-3;
    p.freehand_correction_gain_per_s = 1.5;
    p.reaction_delay_s = 0.15;
    let mut off = p;
    off.freehand_correction_gain_per_s = 0.0;
    let (mut on_sq, mut off_sq) = (0.0, 0.0);
    let seeds = 0..6;
    for s in seeds.clone() {
        on_sq += rms(&run_freehand(&p, 400 + s, 40_000).path_err).powi(2);
        off_sq += rms(&run_freehand(&off, 400 + s, 40_000).path_err).powi(2);
    }
    let n = seeds.count() as f64;
    let (on, off_err) = ((on_sq / n).sqrt(), (off_sq / n).sqrt());
    let a = 1.0 / p.freehand_drift_time_s;
    let floor = (a / (a + p.freehand_correction_gain_per_s)).sqrt();
    eprintln!(
        "freehand with 5 mm drift: corrected {on} m, uncorrected {off_err} m, undelayed residual ratio {floor}"
    );
    assert!(
        on < 0.8 * off_err,
        "corrected {on} m vs uncorrected {off_err} m"
    );
    // The tip error is measured to the path's nearest point (the along-path part of
    // the drift does not count), so compare ratios, not the drift's full RMS.
    assert!(
        on / off_err > 0.7 * floor,
        "residual ratio {} below the undelayed loop's {floor}",
        on / off_err
    );
}

#[test]
fn freehand_error_grows_with_drift_and_tremor() {
    let base = SubjectParams::draw(5, 10, 61);
    let mut errs = Vec::new();
    for scale in [0.25, 1.0, 3.0] {
        let mut p = base;
        p.freehand_drift_rms_m *= scale;
        p.tremor_displacement_rms_m *= scale;
        // Same seeds: only the amplitudes differ.
        let e: f64 = (0..3)
            .map(|s| rms(&run_freehand(&p, 70 + s, 30_000).path_err))
            .sum::<f64>()
            / 3.0;
        errs.push(e);
    }
    assert!(errs[0] < errs[1] && errs[1] < errs[2], "errors {errs:?}");
}

#[test]
fn same_seed_same_actions_different_seed_different_actions() {
    let p = SubjectParams::draw(3, 10, 81);
    let hands = |seed| run_hands_on(&p, seed, K_ADMITTANCE, &|_| 0.0, 3000).0;
    assert_eq!(hands(1), hands(1));
    assert_ne!(hands(1), hands(2));
    let tele = |seed| run_teleop(&p, seed, 3000).0;
    assert_eq!(tele(1), tele(1));
    assert_ne!(tele(1), tele(2));
    let free = |seed| run_freehand(&p, seed, 3000).poses;
    assert_eq!(free(1), free(1));
    assert_ne!(free(1), free(2));
}

#[test]
fn bad_parameters_are_refused_naming_the_field() {
    let good = SubjectParams::draw(2, 10, 91);
    let shape = EntryPose::from_tool(&bent_tool()).unwrap();
    type Spoil = fn(&mut SubjectParams);
    let cases: [(&str, Spoil); 6] = [
        ("reaction_delay_s", |p| p.reaction_delay_s = -0.1),
        ("preferred_speed_m_s", |p| p.preferred_speed_m_s = f64::NAN),
        ("tremor_force_rms_n", |p| p.tremor_force_rms_n = -1.0),
        ("teleop_deadband", |p| p.teleop_deadband = 1.5),
        ("over_push_factor", |p| p.over_push_factor = 0.5),
        ("freehand_pivot_error_m", |p| {
            p.freehand_pivot_error_m = f64::INFINITY
        }),
    ];
    for (name, spoil) in cases {
        let mut p = good;
        spoil(&mut p);
        let check = |e: OperatorSetupError| match e {
            OperatorSetupError::InvalidParameter { field, .. } => assert_eq!(field, name),
            other => panic!("{name}: unexpected {other:?}"),
        };
        check(HandsOnOperator::new(&p, DT, 0).unwrap_err());
        check(TeleopOperator::new(&p, DT, 0).unwrap_err());
        check(FreehandOperator::new(&p, DT, 0, &shape).unwrap_err());
        assert!(p.validate().unwrap_err().to_string().contains(name));
    }
    for dt in [0.0, -1e-3, f64::NAN, 0.1] {
        assert!(matches!(
            HandsOnOperator::new(&good, dt, 0),
            Err(OperatorSetupError::InvalidTimeStep { .. })
        ));
    }
    let bad_shape = EntryPose {
        shaft_point_tool: Point3::new(f64::NAN, 0.0, 0.0),
        shaft_dir_tool: nalgebra::Unit::new_normalize(Vector3::z()),
    };
    assert_eq!(
        FreehandOperator::new(&good, DT, 0, &bad_shape).unwrap_err(),
        OperatorSetupError::InvalidShape
    );
}

#[test]
fn non_finite_observations_give_a_zero_input() {
    let p = SubjectParams::draw(2, 10, 92);
    let path = straight_path(0.0, 0.06, 0.0);
    let bad = Pose::from_parts(
        Point3::new(f64::NAN, 0.0, 0.0).into(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::identity()),
    );
    let mut h = HandsOnOperator::new(&p, DT, 0).unwrap();
    assert_eq!(force(h.act(&obs(0.0, bad, &path))), Vector3::zeros());
    let mut t = TeleopOperator::new(&p, DT, 0).unwrap();
    assert_eq!(deflection(t.act(&obs(0.0, bad, &path))), Vector3::zeros());
}

// ---------------------------------------------------------------------------------
// On the bundled phantom: the operators driving the guidance law of vf-core as a
// kinematic stand-in of the robot (no QP, no constraints), and the free hand with the
// scene's tool through the scene's nostril.

use vf_core::geometry::find_pairs;
use vf_core::guidance::{GuidanceInput, GuidanceSettings, desired_tip_velocity};
use vf_core::path::PathTracker;
use vf_core::scene::{Scene, SweepOptions, sweep_path};

fn phantom() -> Scene {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/scenes/nasal_phantom.toml"
    );
    Scene::load(file).expect("bundled scene loads")
}

/// Runs `op` with the tip moved by eq. (3)-(4) at `gain` (input in the robot frame,
/// rotated from the tool frame for a deflection), the orientation held; returns the
/// time at which the operator finished, s.
fn run_guided(scene: &Scene, start: Pose, op: &mut dyn Operator, gain: f64) -> Option<f64> {
    let entry = scene.entry_robot.expect("the phantom has an entry point");
    let settings = GuidanceSettings {
        gain,
        k_d: scene.controller.k_d,
        k_r: scene.controller.k_r,
        length_scale_m: 1e-3,
    };
    let mut tracker = PathTracker::new(&scene.path, scene.tracker.clone());
    let mut pose = start;
    for i in 0..80_000 {
        let o = OperatorObservation {
            time_s: i as f64 * DT,
            t_robot_tool: pose,
            path: &scene.path,
            entry_robot: entry,
        };
        let f_robot = match op.act(&o) {
            OperatorAction::HandForce { force_robot_n } => force_robot_n,
            OperatorAction::Deflection { deflection_tool } => pose.rotation * deflection_tool,
            other => panic!("unexpected {other:?}"),
        };
        if op.finished() {
            return Some(i as f64 * DT);
        }
        let tip = Point3::from(pose.translation.vector);
        let proj = tracker.project(&scene.path, &tip).unwrap();
        let v = desired_tip_velocity(&settings, &GuidanceInput { f_robot }, &proj)
            .unwrap()
            .v_tip_desired;
        pose.translation.vector += v * DT;
    }
    None
}

fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = x.iter().map(|t| (t - m).powi(2)).sum::<f64>() / (n - 1.0);
    (m, v.sqrt())
}

/// Prints the phantom figures per mode for the report; asserts only that every
/// operator reaches the end (the operators wait for the tip, so they must). Which
/// mode is faster or more accurate is the outcome of the model, compared with the
/// paper in the report, never required here.
#[test]
fn on_the_phantom_hands_on_and_teleop_reach_the_end() {
    let scene = phantom();
    let start = sweep_path(&scene, &SweepOptions::default()).unwrap()[0].t_robot_tool;
    let (mut t_hands, mut t_tele) = (Vec::new(), Vec::new());
    for s in 0..10 {
        let p = SubjectParams::draw(s, 10, 2026);
        let mut h = HandsOnOperator::new(&p, DT, 100 + u64::from(s)).unwrap();
        let mut t = TeleopOperator::new(&p, DT, 200 + u64::from(s)).unwrap();
        let gain_h = scene.controller.admittance_gain;
        let gain_t = scene.controller.teleop_gain;
        t_hands.push(run_guided(&scene, start, &mut h, gain_h).expect("hands-on finishes"));
        t_tele.push(run_guided(&scene, start, &mut t, gain_t).expect("teleop finishes"));
    }
    let (mh, sh) = mean_sd(&t_hands);
    let (mt, st) = mean_sd(&t_tele);
    let faster = t_hands.iter().zip(&t_tele).filter(|(a, b)| a < b).count();
    eprintln!(
        "phantom: hands-on {mh:.2} ± {sh:.2} s, teleop {mt:.2} ± {st:.2} s; hands-on faster for {faster} of 10"
    );
    eprintln!("phantom: hands-on times {t_hands:.2?}");
    eprintln!("phantom: teleop times {t_tele:.2?}");
}

#[test]
fn on_the_phantom_the_free_hand_finishes_and_may_touch_the_walls() {
    let scene = phantom();
    let entry = scene.entry_robot.expect("the phantom has an entry point");
    let start = sweep_path(&scene, &SweepOptions::default()).unwrap()[0].t_robot_tool;
    let shape = EntryPose::from_tool(&scene.tool).unwrap();
    let mut ws = scene.pair_workspace().unwrap();
    let mut times = Vec::new();
    let mut errs = Vec::new();
    let mut min_slack = f64::INFINITY;
    let mut min_shaft_slack = f64::INFINITY;
    let (mut checks, mut touching, mut shaft_touching) = (0usize, 0usize, 0usize);
    for s in 0..10 {
        let p = SubjectParams::draw(s, 10, 2026);
        let mut op = FreehandOperator::new(&p, DT, 300 + u64::from(s), &shape).unwrap();
        let mut tracker = PathTracker::new(&scene.path, scene.tracker.clone());
        let mut pose = start;
        let mut sq = 0.0;
        let mut n = 0usize;
        let mut done = None;
        for i in 0..90_000 {
            let o = OperatorObservation {
                time_s: i as f64 * DT,
                t_robot_tool: pose,
                path: &scene.path,
                entry_robot: entry,
            };
            pose = tool_pose(op.act(&o));
            let tip = Point3::from(pose.translation.vector);
            let d = tracker.project(&scene.path, &tip).unwrap().distance_m;
            sq += d * d;
            n += 1;
            if i % 20 == 0 {
                find_pairs(&scene.anatomy, &scene.tool, &scene.pairs, &pose, &mut ws).unwrap();
                checks += 1;
                let mut touch = false;
                let mut shaft_touch = false;
                for pair in ws.pairs() {
                    min_slack = min_slack.min(pair.slack_m);
                    if pair.capsule != 0 {
                        min_shaft_slack = min_shaft_slack.min(pair.slack_m);
                    }
                    if pair.clearance_m < 0.0 {
                        touch = true;
                        shaft_touch |= pair.capsule != 0;
                    }
                }
                touching += usize::from(touch);
                shaft_touching += usize::from(shaft_touch);
            }
            if op.finished() {
                done = Some(i as f64 * DT);
                break;
            }
        }
        times.push(done.expect("the free hand reaches the end"));
        errs.push((sq / n as f64).sqrt());
    }
    let (mt, st) = mean_sd(&times);
    let (me, se) = mean_sd(&errs);
    eprintln!(
        "phantom freehand: {mt:.2} ± {st:.2} s, RMS path error {:.3} ± {:.3} mm, smallest slack {:.3} mm",
        me * 1e3,
        se * 1e3,
        min_slack * 1e3
    );
    eprintln!(
        "phantom freehand: tool touching the wall in {:.1} % of the checks ({:.1} % the shaft), smallest shaft slack {:.3} mm",
        100.0 * touching as f64 / checks as f64,
        100.0 * shaft_touching as f64 / checks as f64,
        min_shaft_slack * 1e3
    );
    // Every subject reached the end (asserted above); the error is an outcome.
    assert!(
        errs.iter().all(|e| e.is_finite() && *e > 0.0),
        "errors {errs:?}"
    );
}
