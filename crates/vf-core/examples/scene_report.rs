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
use vf_core::registration::expected_tre_rms;
use vf_core::robot::{KinematicsWorkspace, PointJacobian, TipJacobian};
use vf_core::scene::{Scene, SweepOptions, sweep_path};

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

fn mm(v: f64) -> String {
    if v.is_finite() {
        format!("{:.3} mm", v * 1e3)
    } else {
        "none within search distance".to_owned()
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
    let load = t0.elapsed();
    println!("scene `{}` ({})", scene.name, scene.source.display());
    println!(
        "  loaded in {:.1} ms (of which {:.1} ms checking the path against its points and the anatomy)",
        load.as_secs_f64() * 1e3,
        scene.path_check_time.as_secs_f64() * 1e3
    );
    if scene.warnings.is_empty() {
        println!("  no load warnings");
    } else {
        println!("  {} load warnings:", scene.warnings.len());
        for w in &scene.warnings {
            println!("    warning: {w}");
        }
    }

    println!("\nrobot: {} independent joints", scene.robot.dof());
    for (i, j) in scene.robot.joints().iter().enumerate() {
        println!(
            "  q{i} {:<14} {:?} limits [{:.4}, {:.4}] velocity limit {:.4}",
            j.name, j.kind, j.lower, j.upper, j.velocity_limit
        );
    }
    println!("tool: {} capsules", scene.tool.len());
    for (c, name) in scene.tool.iter().zip(&scene.tool_names) {
        println!(
            "  {name:<8} length {:.1} mm radius {:.2} mm",
            (c.b_tool - c.a_tool).norm() * 1e3,
            c.radius_m * 1e3
        );
    }

    println!("\nanatomy (robot frame):");
    for (m, info) in scene.anatomy.iter().zip(&scene.anatomy_info) {
        println!(
            "  {:<14} {:>8} triangles ({} degenerate dropped), margin {}, {}read {:.1} ms, transform + BVH build {:.1} ms",
            m.name(),
            m.triangle_count(),
            m.dropped_degenerate(),
            mm(m.margin_m()),
            if info.critical { "critical, " } else { "" },
            info.read_time.as_secs_f64() * 1e3,
            info.build_time.as_secs_f64() * 1e3,
        );
    }

    println!("\nregistration (robot <- CT):");
    match &scene.registration {
        Some(reg) => {
            println!(
                "  {} fiducials, FRE RMS {}",
                reg.fre_m.len(),
                mm(reg.fre_rms_m)
            );
            for (i, f) in reg.fre_m.iter().enumerate() {
                println!("    fiducial {i}: FRE {}", mm(*f));
            }
            if let Some(fle) = scene.fle_rms_m {
                let mut worst: f64 = 0.0;
                for p in &scene.path_points_ct {
                    worst = worst.max(expected_tre_rms(&scene.fiducials_ct, fle, p)?);
                }
                println!(
                    "  declared FLE RMS {}: expected TRE RMS at the path points at most {}",
                    mm(fle),
                    mm(worst)
                );
            }
        }
        None => println!("  given as a transform (no fiducials)"),
    }

    println!(
        "\npath: {} sample points, degree-5 B-spline, length {}",
        scene.path_points_ct.len(),
        mm(scene.path.length_m())
    );

    // Clearance along the path.
    let opts = SweepOptions::default();
    let t1 = Instant::now();
    let sweep = sweep_path(&scene, &opts)?;
    let sweep_time = t1.elapsed();
    println!(
        "\nclearance along the path ({} poses, {} mm steps, tip on the path, shaft through the entry point, best roll; {:.0} ms):",
        sweep.len(),
        opts.step_m * 1e3,
        sweep_time.as_secs_f64() * 1e3
    );
    let mut ok = true;
    for (i, m) in scene.anatomy.iter().enumerate() {
        let (mut worst, mut at) = (f64::INFINITY, 0.0);
        for s in &sweep {
            if s.min_clearance_m[i] < worst {
                worst = s.min_clearance_m[i];
                at = s.arc_length_m;
            }
        }
        let verdict = if worst >= m.margin_m() {
            "keeps its margin"
        } else {
            "VIOLATES its margin"
        };
        ok &= worst >= m.margin_m();
        if worst.is_finite() {
            println!(
                "  {:<14} smallest clearance {} at {:.1} mm along the path (margin {}): {verdict}",
                m.name(),
                mm(worst),
                at * 1e3,
                mm(m.margin_m())
            );
        } else {
            println!("  {:<14} never within the search distance", m.name());
        }
    }
    let min_slack = sweep
        .iter()
        .map(|s| s.min_slack_m)
        .fold(f64::INFINITY, f64::min);
    let pairs: Vec<usize> = sweep.iter().map(|s| s.pairs).collect();
    println!(
        "  smallest slack beyond the margins {}; pairs per pose: mean {:.1}, max {}",
        mm(min_slack),
        pairs.iter().sum::<usize>() as f64 / pairs.len().max(1) as f64,
        pairs.iter().max().copied().unwrap_or(0)
    );

    // Reachability by the robot within its joint limits.
    let reached = sweep.iter().filter(|s| s.q.is_some()).count();
    println!(
        "\nrobot reach: {reached} of {} poses reached by inverse kinematics within the joint limits",
        sweep.len()
    );
    ok &= reached == sweep.len();
    let n = scene.robot.dof();
    if reached > 0 {
        for (i, j) in scene.robot.joints().iter().enumerate() {
            let vals = sweep.iter().filter_map(|s| s.q.map(|q| q[i]));
            let (lo, hi) = vals.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
            println!(
                "  q{i} {:<14} used [{lo:.4}, {hi:.4}] of [{:.4}, {:.4}]",
                j.name, j.lower, j.upper
            );
        }
        if let Some(q) = sweep[0].q {
            let v: Vec<String> = (0..n).map(|i| format!("{:.6}", q[i])).collect();
            println!("  tip at the path start: home_q = [{}]", v.join(", "));
        }
    }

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
    println!(
        "\nverdict: {}",
        if ok {
            "the tool keeps every margin along the whole path"
        } else {
            "MARGIN VIOLATED somewhere along the path"
        }
    );
    Ok(ok)
}
