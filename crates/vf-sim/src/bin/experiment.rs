//! The paper's experiment in simulation: 10 subjects x 5 trials x 3 modes on the
//! bundled phantom and on the TRIDENT phantom, with tables, figures, CSV and a
//! Markdown report.
//!
//! ```text
//! cargo run --release -p vf-sim --bin experiment -- [--out DIR] [--subjects N]
//!     [--trials N] [--seed S] [--workers N] [--rate-hz HZ] [--scene FILE.toml]...
//!     [--quick]
//! ```
//!
//! Without `--scene`, both bundled scenes run (`assets/scenes/nasal_phantom.toml` and
//! `assets/scenes/trident.toml`; the second is skipped with a message when the TRIDENT
//! data in `../shared/data/trident/` is absent). `--quick`: 3 subjects x 1 trial.
//! `--rate-hz 100` runs the controller at the paper's 100 Hz instead of the scenes'
//! rate (the physics stays at its own 1 kHz).
//! The output directory (default `experiment_report/`) receives `report.md`,
//! `trials.csv`, `profiles_<scene>.csv` and `fig5/6/7_<scene>.png`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use vf_sim::experiment::{
    ExperimentConfig, ExperimentScene, prepare_scene, registration_seed, run_trials, trial_specs,
};
use vf_sim::record::TrialEnd;
use vf_sim::report::{RunInfo, SceneInfo, write_report};

struct Args {
    out: PathBuf,
    scenes: Vec<PathBuf>,
    config: ExperimentConfig,
}

fn parse_args() -> Result<Args, String> {
    let mut config = ExperimentConfig::default();
    let mut out = PathBuf::from("experiment_report");
    let mut scenes = Vec::new();
    let mut it = std::env::args().skip(1);
    let num = |name: &str, v: Option<String>| -> Result<u64, String> {
        let v = v.ok_or(format!("{name} needs a value"))?;
        v.parse()
            .map_err(|_| format!("{name}: `{v}` is not a non-negative integer"))
    };
    while let Some(a) = it.next() {
        match a.as_str() {
            "--out" => out = PathBuf::from(it.next().ok_or("--out needs a directory")?),
            "--scene" => scenes.push(PathBuf::from(it.next().ok_or("--scene needs a file")?)),
            "--subjects" => config.subjects = num("--subjects", it.next())? as u32,
            "--trials" => config.trials = num("--trials", it.next())? as u32,
            "--seed" => config.seed = num("--seed", it.next())?,
            "--workers" => config.workers = num("--workers", it.next())? as usize,
            "--rate-hz" => {
                let v = it.next().ok_or("--rate-hz needs a value")?;
                let hz: f64 = v
                    .parse()
                    .map_err(|_| format!("--rate-hz: `{v}` is not a number"))?;
                config.control_rate_hz = Some(hz);
            }
            "--quick" => {
                config.subjects = 3;
                config.trials = 1;
            }
            "-h" | "--help" => {
                return Err("usage: experiment [--out DIR] [--subjects N] [--trials N] \
                            [--seed S] [--workers N] [--rate-hz HZ] [--scene FILE.toml]... \
                            [--quick]"
                    .into());
            }
            other => return Err(format!("unknown argument `{other}` (try --help)")),
        }
    }
    config.validate().map_err(|e| e.to_string())?;
    Ok(Args {
        out,
        scenes,
        config,
    })
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("experiment: {e}");
            return ExitCode::from(2);
        }
    };
    let started = Instant::now();
    let assets = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/scenes");
    let (scene_files, defaults) = if args.scenes.is_empty() {
        (
            vec![
                assets.join("nasal_phantom.toml"),
                assets.join("trident.toml"),
            ],
            true,
        )
    } else {
        (args.scenes.clone(), false)
    };
    let mut scenes: Vec<ExperimentScene> = Vec::new();
    for (i, file) in scene_files.iter().enumerate() {
        let t0 = Instant::now();
        match prepare_scene(file, &args.config, registration_seed(&args.config, i)) {
            Ok(s) => {
                println!(
                    "scene {}: {} triangles, path {:.1} mm, registration FRE {:.3} mm, TRE at the path {:.3} mm RMS (loaded in {:.1?})",
                    s.name,
                    s.truth.triangle_count(),
                    s.truth.path.length_m() * 1e3,
                    s.registration.fre_rms_m * 1e3,
                    s.registration.tre_path_rms_m * 1e3,
                    t0.elapsed()
                );
                scenes.push(s);
            }
            // The TRIDENT data lives outside the project: skip it with the reason.
            Err(e) if defaults && i == 1 => println!("SKIPPED TRIDENT scene: {e}"),
            Err(e) => {
                eprintln!("experiment: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let specs = trial_specs(&args.config, scenes.len());
    println!(
        "{} trials ({} scene(s) x {} subjects x {} trials x {} modes) on {} workers",
        specs.len(),
        scenes.len(),
        args.config.subjects,
        args.config.trials,
        args.config.modes.len(),
        args.config.workers
    );
    let bar = ProgressBar::new(specs.len() as u64);
    if let Ok(style) =
        ProgressStyle::with_template("{bar:40} {pos}/{len} trials, {elapsed} elapsed, eta {eta}")
    {
        bar.set_style(style);
    }
    let trials = run_trials(&scenes, &specs, &args.config, &|n| {
        bar.set_position(n as u64)
    });
    bar.finish();
    let wall = started.elapsed().as_secs_f64();
    let faulted = trials
        .iter()
        .filter(|t| matches!(t.end, TrialEnd::Faulted { .. }))
        .count();
    let timed_out = trials
        .iter()
        .filter(|t| matches!(t.end, TrialEnd::TimedOut { .. }))
        .count();
    println!(
        "{} trials in {wall:.1} s ({faulted} faulted, {timed_out} timed out)",
        trials.len()
    );
    let sim = &args.config.sim;
    let info = RunInfo {
        title: "Simulated reproduction of Li and Taylor's virtual-fixture experiment".into(),
        scenes: scenes
            .iter()
            .map(|s| SceneInfo {
                name: s.name.clone(),
                registration_fre_mm: Some(s.registration.fre_rms_m * 1e3),
                registration_tre_mm: Some(s.registration.tre_path_rms_m * 1e3),
                seed: None,
                notes: format!(
                    "{} triangles; path {:.1} mm; {} fiducials; control at {} Hz",
                    s.truth.triangle_count(),
                    s.truth.path.length_m() * 1e3,
                    s.fiducials_ct.len(),
                    s.control.controller.rate_hz
                ),
            })
            .collect(),
        master_seed: args.config.seed,
        settings: vec![
            ("physics rate".into(), format!("{} Hz", sim.physics_rate_hz)),
            (
                "tool compliance".into(),
                format!(
                    "{} N/m, {} N·m/rad",
                    sim.tool_stiffness_n_per_m, sim.tool_rot_stiffness_nm_per_rad
                ),
            ),
            (
                "encoder resolution".into(),
                format!("{} µm", sim.encoder_resolution_m * 1e6),
            ),
            (
                "force sensor noise".into(),
                format!("{} N RMS", sim.ft_noise_n),
            ),
            (
                "tracker noise".into(),
                format!("{:.3} mm RMS", args.config.tracker_noise_rms_m * 1e3),
            ),
            (
                "target FRE".into(),
                format!("{:.3} mm", args.config.fre_rms_m * 1e3),
            ),
            (
                "time limit".into(),
                format!("{} s", args.config.time_limit_s),
            ),
        ],
        robot_compliant: Some(sim.tool_stiffness_n_per_m.is_finite()),
        wall_time_s: wall,
        versions: vec![("vf-sim".into(), env!("CARGO_PKG_VERSION").into())],
        discussion: Some(
            "How these figures compare with the paper's, and why they differ where they \
             do, is discussed in the project's `docs/experiment.md` (written from a run \
             of this command with the default seed)."
                .into(),
        ),
    };
    match write_report(&args.out, &trials, &info) {
        Ok(files) => {
            println!("report: {}", files.report_md.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("experiment: report: {e}");
            ExitCode::FAILURE
        }
    }
}
