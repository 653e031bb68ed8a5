//! The experiment runner on the bundled phantom: every mode runs a whole trial and
//! ends with a recorded reason, runs are reproducible from their seed, and a trial that
//! faults is recorded as such without stopping the others.

use std::path::PathBuf;

use vf_sim::experiment::{
    ExperimentConfig, TrialSpec, prepare_scene, run_trial, run_trials, subject_params, trial_specs,
};
use vf_sim::record::{Mode, TrialEnd};

fn phantom() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/scenes/nasal_phantom.toml")
}

fn config() -> ExperimentConfig {
    ExperimentConfig {
        subjects: 10,
        trials: 1,
        workers: 2,
        ..ExperimentConfig::default()
    }
}

#[test]
fn registration_moves_the_controllers_anatomy_by_the_simulated_error() {
    let cfg = config();
    let es = prepare_scene(&phantom(), &cfg, 7).expect("scene");
    // The controller's placement differs from the truth by the registration, and its
    // path points differ by the reported TRE (recomputed here from the two scenes).
    let mut sq = 0.0;
    for p in &es.truth.path_points_ct {
        let d = (es.control.t_robot_ct * p - es.truth.t_robot_ct * p).norm();
        sq += d * d;
    }
    let tre = (sq / es.truth.path_points_ct.len() as f64).sqrt();
    assert!(
        (tre - es.registration.tre_path_rms_m).abs() < 1e-9,
        "{tre} vs {}",
        es.registration.tre_path_rms_m
    );
    assert!(tre > 0.0 && tre < 3e-3, "TRE {tre} m");
    assert!(es.registration.fre_rms_m > 0.0 && es.registration.fre_rms_m < 2e-3);
    assert_eq!(es.fiducials_ct.len(), 5);
}

#[test]
fn every_mode_runs_a_whole_trial_with_a_recorded_end() {
    let cfg = config();
    let es = prepare_scene(&phantom(), &cfg, 11).expect("scene");
    let params = subject_params(&cfg, 5);
    for mode in Mode::ALL {
        let spec = TrialSpec {
            scene: 0,
            subject: 5,
            trial: 0,
            mode,
            seed: 99,
        };
        let rec = run_trial(&es, &params, &spec, &cfg);
        println!(
            "{mode:?}: {:?} after {:.2} s; error robot {:?} mm, tracker {:.3} mm; contacts {}, penetration {:.3} mm, min clearance {:.3} mm",
            rec.end,
            rec.execution_time_s,
            rec.avg_error_robot_mm,
            rec.avg_error_tracker_mm,
            rec.contacts,
            rec.max_penetration_mm,
            rec.min_clearance_mm
        );
        assert!(
            !matches!(rec.end, TrialEnd::Faulted { .. }),
            "{:?}",
            rec.end
        );
        assert!(!rec.profile.is_empty());
        assert!(rec.avg_error_tracker_mm.is_finite() && rec.avg_error_tracker_mm >= 0.0);
        assert_eq!(rec.avg_error_robot_mm.is_some(), mode.uses_robot());
        // Samples every 10 ms, in time order, progress within the path.
        let len_mm = es.truth.path.length_m() * 1e3;
        for w in rec.profile.windows(2) {
            assert!((w[1].time_s - w[0].time_s - 0.01).abs() < 1e-9);
        }
        for s in &rec.profile {
            assert!(s.progress_mm >= -1e-9 && s.progress_mm <= len_mm + 1e-9);
            assert!(s.error_tracker_mm.is_finite());
        }
        if matches!(rec.end, TrialEnd::Completed) {
            // The operator declared the end: the tip is near the end of the path.
            let last = rec.profile.last().map_or(0.0, |s| s.progress_mm);
            assert!(last > 0.9 * len_mm, "ended at {last} of {len_mm} mm");
        }
    }
}

#[test]
fn a_trial_is_reproducible_from_its_seed() {
    let cfg = ExperimentConfig {
        time_limit_s: 2.0,
        ..config()
    };
    let es = prepare_scene(&phantom(), &cfg, 3).expect("scene");
    let params = subject_params(&cfg, 2);
    let spec = |seed| TrialSpec {
        scene: 0,
        subject: 2,
        trial: 0,
        mode: Mode::HandsOn,
        seed,
    };
    let a = run_trial(&es, &params, &spec(5), &cfg);
    let b = run_trial(&es, &params, &spec(5), &cfg);
    let c = run_trial(&es, &params, &spec(6), &cfg);
    assert_eq!(a, b, "same seed, same trial");
    assert_ne!(a.profile, c.profile, "another seed, other noise");
}

#[test]
fn a_fault_during_a_trial_is_recorded_and_the_run_goes_on() {
    let mut cfg = ExperimentConfig {
        time_limit_s: 5.0,
        modes: vec![Mode::HandsOn],
        subjects: 2,
        ..config()
    };
    // A runaway threshold on the tool mount's deflection far below what a hand force
    // produces: the simulator stops with `Diverged` at the first pull (its detection
    // has its own tests in `physics`; here the runner's handling of it is checked).
    cfg.sim.divergence_deflection = 1e-7;
    let es = prepare_scene(&phantom(), &cfg, 3).expect("scene");
    let specs = trial_specs(&cfg, 1);
    let recs = run_trials(std::slice::from_ref(&es), &specs, &cfg, &|_| {});
    assert_eq!(recs.len(), specs.len(), "every trial comes back");
    for r in &recs {
        match &r.end {
            TrialEnd::Faulted { reason } => {
                assert!(reason.contains("diverged"), "reason: {reason}");
                // What was measured before the fault is kept.
                assert!(!r.profile.is_empty());
            }
            other => panic!("expected a fault, got {other:?}"),
        }
    }
}

#[test]
fn a_trial_that_cannot_be_simulated_is_recorded_with_the_field() {
    let mut cfg = ExperimentConfig {
        modes: vec![Mode::Teleop],
        subjects: 1,
        ..config()
    };
    cfg.sim.divergence_speed_factor = 0.5;
    let es = prepare_scene(&phantom(), &cfg, 3).expect("scene");
    let specs = trial_specs(&cfg, 1);
    let recs = run_trials(std::slice::from_ref(&es), &specs, &cfg, &|_| {});
    assert_eq!(recs.len(), 1);
    match &recs[0].end {
        TrialEnd::Faulted { reason } => {
            assert!(reason.contains("divergence_speed_factor"), "{reason}")
        }
        other => panic!("expected a fault, got {other:?}"),
    }
}

// ---------------------------------------------------------------------------------
// The control loop's move into vf-core (`vf_core::control_loop`) must not change a
// single trial. `tests/fixtures/experiment/pre_loop_digests.json` holds, for a set of
// trials (both robot modes and freehand, novice to expert), the digest of the whole
// record (every field and every profile sample, as exact JSON text) produced by the
// runner BEFORE the move (commit 4f2aedc, its own hand-written loop); the test runs
// the same trials now and compares. Regenerating the file with
// `VF_WRITE_LOOP_FIXTURE=1` from a later commit records that commit's results and no
// longer proves anything about the move: do it only when a change is meant to alter
// the trials, and say so in the commit.

/// FNV-1a, 64 bits.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

#[test]
fn trials_are_bit_identical_to_the_runner_before_the_shared_control_loop() {
    let cfg = ExperimentConfig {
        time_limit_s: 6.0,
        ..config()
    };
    let es = prepare_scene(&phantom(), &cfg, 2005).expect("scene");
    let mut lines = Vec::new();
    for subject in [0, 9] {
        let params = subject_params(&cfg, subject);
        for mode in Mode::ALL {
            let spec = TrialSpec {
                scene: 0,
                subject,
                trial: 0,
                mode,
                seed: 1000 + u64::from(subject),
            };
            let rec = run_trial(&es, &params, &spec, &cfg);
            // serde_json writes every f64 as its shortest round-trip text, so equal
            // text means equal bits.
            let text = serde_json::to_string(&rec).expect("record as JSON");
            lines.push(serde_json::json!({
                "subject": subject,
                "mode": format!("{mode:?}"),
                "end": format!("{:?}", rec.end),
                "execution_time_s": rec.execution_time_s,
                "samples": rec.profile.len(),
                "resyncs": rec.resyncs,
                "digest": format!("{:016x}", fnv1a(text.as_bytes())),
            }));
        }
    }
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/experiment/pre_loop_digests.json");
    let now = serde_json::to_string_pretty(&lines).expect("json");
    if std::env::var_os("VF_WRITE_LOOP_FIXTURE").is_some() {
        std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
        std::fs::write(&path, format!("{now}\n")).expect("write fixture");
        println!("wrote {}", path.display());
        return;
    }
    let before =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let before: serde_json::Value = serde_json::from_str(&before).expect("fixture JSON");
    let now: serde_json::Value = serde_json::from_str(&now).expect("json");
    assert_eq!(before, now, "the trials changed");
}

#[test]
fn the_controller_runs_at_the_experiments_rate_with_the_physics_at_its_own() {
    // The paper's 100 Hz: one controller step per 10 ms of simulated time, whatever the
    // scene's own rate (1 kHz); the simulator still steps its physics at 1 kHz.
    let cfg = ExperimentConfig {
        control_rate_hz: Some(100.0),
        time_limit_s: 2.0,
        ..config()
    };
    cfg.validate().expect("100 Hz divides the 1 kHz physics");
    let es = prepare_scene(&phantom(), &cfg, 3).expect("scene");
    assert_eq!(es.control.controller.rate_hz, 100.0);
    assert_eq!(es.truth.controller.rate_hz, 100.0);
    let params = subject_params(&cfg, 4);
    let spec = TrialSpec {
        scene: 0,
        subject: 4,
        trial: 0,
        mode: Mode::HandsOn,
        seed: 5,
    };
    let mut steps = 0usize;
    let rec = vf_sim::experiment::run_trial_observed(&es, &params, &spec, &cfg, &mut |_| {
        steps += 1;
    });
    // A 2 s limit: the trial times out after exactly 2 s of control periods.
    assert!(
        matches!(rec.end, TrialEnd::TimedOut { .. }),
        "{:?}",
        rec.end
    );
    assert_eq!(steps, 200, "controller steps in 2 s at 100 Hz");
    // Samples every 10 ms: one per control period.
    assert_eq!(rec.profile.len(), 200);
    // The same trial at 1 kHz steps ten times as often, with the same samples.
    let fast = ExperimentConfig {
        control_rate_hz: Some(1000.0),
        ..cfg.clone()
    };
    let es_fast = prepare_scene(&phantom(), &fast, 3).expect("scene");
    let mut fast_steps = 0usize;
    let rec_fast =
        vf_sim::experiment::run_trial_observed(&es_fast, &params, &spec, &fast, &mut |_| {
            fast_steps += 1;
        });
    assert!(
        matches!(rec_fast.end, TrialEnd::TimedOut { .. }),
        "{:?}",
        rec_fast.end
    );
    assert_eq!(fast_steps, 2000, "controller steps in 2 s at 1 kHz");
    assert_eq!(rec_fast.profile.len(), 200);
}

#[test]
fn a_control_rate_the_physics_cannot_step_is_refused() {
    for (rate, why) in [
        (300.0, "divide"),
        (2000.0, "at most"),
        (0.0, "> 0"),
        (f64::NAN, "> 0"),
    ] {
        let cfg = ExperimentConfig {
            control_rate_hz: Some(rate),
            ..config()
        };
        let e = cfg.validate().expect_err("refused").to_string();
        assert!(
            e.contains("control_rate_hz") && e.contains(why),
            "{rate}: {e}"
        );
    }
}
