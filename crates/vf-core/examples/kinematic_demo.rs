//! The controller alone in closed loop: the controller guides the bent pointer along the
//! scene's path while a constant push acts on the handle, on the ideal robot (vf-core's
//! `ControlLoop` with the `Kinematic` backend: `q += dq`, no robot dynamics; the
//! README's demo on the simulated robot is
//! `cargo run --release -p vf-sim --example demo`). Prints the scene, the
//! tracking error, the clearance of the tool from every mesh (checked independently of
//! the controller's own pairs), what limited the motion, and the step timing.
//!
//! ```text
//! cargo run --release -p vf-core --example kinematic_demo [-- [scene.toml] [--backend dense|clarabel]
//!                                                 [--mode hands-on|teleop] [--force N]]
//! ```
//!
//! Hands-on mode pushes `--force` newtons (default 2) along the path tangent, measured
//! in the tool frame like a handle force sensor would; teleoperation deflects the
//! joystick by `--force` (default 0.5) along the tangent, in the tool frame.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::Instant;

use nalgebra::Vector3;
use vf_core::control_loop::{ControlLoop, Kinematic, LoopInput, LoopSettings};
use vf_core::controller::{Controller, ControllerOptions, Limiter, OperatorInput, QpBackend};
use vf_core::robot::KinematicsWorkspace;
use vf_core::scene::Scene;

struct Args {
    scene: String,
    backend: QpBackend,
    teleop: bool,
    force: Option<f64>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        scene: concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/scenes/nasal_phantom.toml"
        )
        .to_owned(),
        backend: QpBackend::Dense,
        teleop: false,
        force: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--backend" => match it.next().as_deref() {
                Some("dense") => a.backend = QpBackend::Dense,
                Some("clarabel") => a.backend = QpBackend::Clarabel,
                other => return Err(format!("--backend dense|clarabel, got {other:?}")),
            },
            "--mode" => match it.next().as_deref() {
                Some("hands-on") => a.teleop = false,
                Some("teleop") => a.teleop = true,
                other => return Err(format!("--mode hands-on|teleop, got {other:?}")),
            },
            "--force" => {
                let v = it.next().ok_or("--force needs a value")?;
                let f: f64 = v
                    .parse()
                    .map_err(|_| format!("--force: `{v}` is not a number"))?;
                if !(f.is_finite() && f > 0.0) {
                    return Err(format!("--force must be > 0, got {f}"));
                }
                a.force = Some(f);
            }
            s if s.starts_with("--") => return Err(format!("unknown option {s}")),
            s => a.scene = s.to_owned(),
        }
    }
    Ok(a)
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("demo: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(3),
        Err(e) => {
            eprintln!("demo: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> Result<bool, Box<dyn std::error::Error>> {
    let t0 = Instant::now();
    let scene = Scene::load(&args.scene)?;
    println!(
        "scene `{}` loaded in {:.0} ms",
        scene.name,
        t0.elapsed().as_secs_f64() * 1e3
    );
    for (m, info) in scene.anatomy.iter().zip(&scene.anatomy_info) {
        println!(
            "  {:<14} {:>7} triangles, margin {:.1} mm, BVH built in {:.1} ms",
            m.name(),
            m.triangle_count(),
            m.margin_m() * 1e3,
            info.build_time.as_secs_f64() * 1e3
        );
    }
    if let Some(reg) = &scene.registration {
        println!(
            "  registration: {} fiducials, FRE RMS {:.3} mm",
            reg.fre_m.len(),
            reg.fre_rms_m * 1e3
        );
    }
    println!(
        "  path: {:.1} mm, {} Hz control",
        scene.path.length_m() * 1e3,
        scene.controller.rate_hz
    );

    let ctl = Controller::new(
        &scene,
        ControllerOptions {
            backend: args.backend,
            fallback: true,
        },
    )?;
    let mut lp = ControlLoop::new(ctl, LoopSettings::default(), &scene.home_q)?;
    let mut robot = Kinematic::new(&scene.robot, &scene.home_q, 1.0 / scene.controller.rate_hz);
    let mut kin = KinematicsWorkspace::new(&scene.robot);
    let magnitude = args.force.unwrap_or(if args.teleop { 0.5 } else { 2.0 });
    let mode = if args.teleop {
        "teleoperation"
    } else {
        "hands-on"
    };
    println!(
        "\nclosed loop ({mode}, {magnitude} {} along the path, {:?} QP backend):",
        if args.teleop { "deflection" } else { "N" },
        args.backend
    );

    let dt = 1.0 / scene.controller.rate_hz;
    let max_cycles = (600.0 / dt) as usize; // 10 simulated minutes at most
    let mut reasons: BTreeMap<String, usize> = BTreeMap::new();
    let mut times = Vec::with_capacity(100_000);
    let (mut err_sum, mut err_sq, mut err_max, mut samples) = (0.0, 0.0, 0.0_f64, 0usize);
    let mut min_clear = vec![f64::INFINITY; scene.anatomy.len()];
    let mut next_print = 0.1;
    let mut reached = None;
    let mut fallbacks = 0usize;
    let mut iterations = 0usize;
    for k in 0..max_cycles {
        scene.robot.forward_kinematics(&mut kin, robot.q())?;
        let pose = *kin.tool_pose();
        // Independent clearance check: exact distance from every capsule axis to every
        // mesh (BVH query, not the controller's pairs), every 10 cycles.
        if k % 10 == 0 {
            for (i, m) in scene.anatomy.iter().enumerate() {
                for c in &scene.tool {
                    let (a, b) = (pose * c.a_tool, pose * c.b_tool);
                    if let Some(hit) = m.closest_to_segment(&a, &b, 0.05) {
                        min_clear[i] = min_clear[i].min(hit.distance_m - c.radius_m);
                    }
                }
            }
        }
        let tangent = lp
            .controller()
            .report()
            .path
            .map(|p| p.tangent)
            .unwrap_or_else(Vector3::zeros);
        let v_tool = pose.rotation.inverse() * (tangent * magnitude);
        let input = if k == 0 {
            OperatorInput::Hold
        } else if args.teleop {
            OperatorInput::Teleop {
                deflection_tool: v_tool,
            }
        } else {
            OperatorInput::HandsOn {
                force_tool_n: v_tool,
            }
        };
        let (_, r) = lp.cycle(&scene, &mut robot, LoopInput::Operator(input))?;
        times.push(r.step_time_s);
        iterations += r.iterations;
        if r.solver.is_some() && r.solver != Some(args.backend) {
            fallbacks += 1;
        }
        let describe = |l: Limiter| match l {
            Limiter::None => "free motion".to_owned(),
            Limiter::Boundary { mesh, capsule, .. } => format!(
                "boundary: {} near the {}",
                scene.anatomy[mesh as usize].name(),
                scene.tool_names[capsule as usize]
            ),
            Limiter::Joint { joint } => {
                format!("joint limit: {}", scene.robot.joints()[joint as usize].name)
            }
            Limiter::TipDirectionRelaxed { .. } => "tip direction relaxed".to_owned(),
            Limiter::Singular => "singular: the tip cannot move that way here".to_owned(),
            Limiter::Hold(h) => format!("hold: {h:?}"),
        };
        let key = match r.limiter {
            Limiter::TipDirectionRelaxed { .. } => {
                format!("tip direction relaxed by {}", describe(r.binding))
            }
            other => describe(other),
        };
        *reasons.entry(key).or_default() += 1;
        if k > 0 && r.tip_error_m.is_finite() {
            err_sum += r.tip_error_m;
            err_sq += r.tip_error_m * r.tip_error_m;
            err_max = err_max.max(r.tip_error_m);
            samples += 1;
        }
        if let Some(p) = r.path {
            if p.progress >= next_print - 1e-9 {
                let nearest = r
                    .pairs()
                    .iter()
                    .map(|p| p.clearance_m)
                    .fold(f64::INFINITY, f64::min);
                println!(
                    "  t = {:6.2} s  progress {:3.0}%  tip error {:.3} mm  nearest wall {:.3} mm",
                    k as f64 * dt,
                    p.progress * 100.0,
                    r.tip_error_m * 1e3,
                    nearest * 1e3
                );
                next_print += 0.1;
            }
            if p.at_end {
                reached = Some(k);
                break;
            }
        }
    }
    let n = times.len();
    times.sort_by(f64::total_cmp);
    println!("\nsummary:");
    match reached {
        Some(k) => println!(
            "  reached the end of the path after {:.2} s ({} cycles)",
            k as f64 * dt,
            k
        ),
        None => println!("  did NOT reach the end of the path in {n} cycles"),
    }
    if samples > 0 {
        println!(
            "  tip error to the path: mean {:.4} mm, RMS {:.4} mm, max {:.4} mm",
            err_sum / samples as f64 * 1e3,
            (err_sq / samples as f64).sqrt() * 1e3,
            err_max * 1e3
        );
    }
    let mut safe = true;
    for (i, m) in scene.anatomy.iter().enumerate() {
        let ok = min_clear[i] >= m.margin_m() - 5e-6;
        safe &= ok;
        if min_clear[i].is_finite() {
            println!(
                "  {:<14} smallest clearance {:.4} mm (margin {:.1} mm): {}",
                m.name(),
                min_clear[i] * 1e3,
                m.margin_m() * 1e3,
                if ok { "kept" } else { "VIOLATED" }
            );
        } else {
            println!("  {:<14} never within 50 mm", m.name());
        }
    }
    println!("  what limited the motion (cycles):");
    for (k, v) in &reasons {
        println!("    {k:<44} {v:>7} ({:.1}%)", *v as f64 / n as f64 * 100.0);
    }
    println!(
        "  step time: median {:.1} us, p99 {:.1} us, max {:.1} us; {:.1} QP iterations per step, {} fallback solves",
        times[n / 2] * 1e6,
        times[n * 99 / 100] * 1e6,
        times[n - 1] * 1e6,
        iterations as f64 / n as f64,
        fallbacks
    );
    Ok(safe && reached.is_some())
}
