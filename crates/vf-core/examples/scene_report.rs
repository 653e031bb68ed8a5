//! Loads a scene and prints what a user needs to trust it: the load warnings (unusual
//! values, a spline that strays from its points or comes too close to the anatomy),
//! the meshes and their BVH build times, the registration, the path, the clearance of the tool shaft from every
//! mesh along the whole path (tip on the path, shaft through the entry point), and the
//! per-cycle query times.
//!
//! ```text
//! cargo run --release -p vf-core --example scene_report [-- path/to/scene.toml]
//! ```
//!
//! Wall-clock timings printed here come from one pass on a possibly busy machine; the
//! criterion benchmarks (`cargo bench -p vf-core`) are the reference figures.

use std::process::ExitCode;
use std::time::{Duration, Instant};

use vf_core::geometry::find_pairs;
use vf_core::path::PathTracker;
use vf_core::robot::{KinematicsWorkspace, PointJacobian, TipJacobian};
use vf_core::scene::{Scene, SceneReport, SweepOptions, sweep_path};

fn main() -> ExitCode {
    let default = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/scenes/nasal_phantom.toml"
    );
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| default.to_owned());
    match run(&path) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => {
            eprintln!("scene_report: the tool does not keep its margin along the whole path");
            ExitCode::from(2)
        }
        Err(e) => {
            eprintln!("scene_report: {e}");
            ExitCode::FAILURE
        }
    }
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

fn percentile(sorted: &[Duration], q: f64) -> Duration {
    if sorted.is_empty() {
        return Duration::ZERO;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn run(path: &str) -> Result<bool, Box<dyn std::error::Error>> {
    let t0 = Instant::now();
    let scene = Scene::load(path)?;
    println!("loaded in {:.1} ms", t0.elapsed().as_secs_f64() * 1e3);
    let report = SceneReport::new(&scene)?;
    print!("{report}");
    let ok = report.ok();
    let sweep = sweep_path(&scene, &SweepOptions::default())?;

    // Per-cycle timings along the sweep (one pass, wall clock).
    let mut ws = scene.pair_workspace()?;
    let mut times = Vec::with_capacity(sweep.len());
    for s in &sweep {
        let t = Instant::now();
        let _ = find_pairs(
            &scene.anatomy,
            &scene.tool,
            &scene.pairs,
            &s.t_robot_tool,
            &mut ws,
        );
        times.push(t.elapsed());
    }
    times.sort();

    let mut kin = KinematicsWorkspace::new(&scene.robot);
    let mut jt = TipJacobian::zeros();
    let mut jp = PointJacobian::zeros();
    let reps = 2000;
    let t = Instant::now();
    for _ in 0..reps {
        scene.robot.forward_kinematics(&mut kin, &scene.home_q)?;
        scene.robot.tip_jacobian(&kin, &mut jt);
        let p = kin.tool_pose().translation.vector.into();
        scene
            .robot
            .point_jacobian(&kin, scene.robot.tool_link(), &p, &mut jp);
    }
    let fk = t.elapsed() / reps;

    let mut tracker = PathTracker::new(&scene.path, scene.tracker.clone());
    let mut ptimes = Vec::with_capacity(sweep.len());
    for s in &sweep {
        let tip = s.t_robot_tool.translation.vector.into();
        let t = Instant::now();
        let _ = tracker.project(&scene.path, &tip)?;
        ptimes.push(t.elapsed());
    }
    ptimes.sort();

    println!("\nquery timing (wall clock, one pass; see BENCHMARKS.md for criterion figures):");
    println!(
        "  pair search along the sweep: median {:.1} us, p99 {:.1} us, max {:.1} us",
        us(percentile(&times, 0.5)),
        us(percentile(&times, 0.99)),
        us(percentile(&times, 1.0))
    );
    println!("  FK + tip Jacobian + 1 point Jacobian: {:.2} us", us(fk));
    println!(
        "  path closest point (warm-started): median {:.2} us",
        us(percentile(&ptimes, 0.5))
    );
    Ok(ok)
}
