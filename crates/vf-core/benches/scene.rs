//! Per-cycle geometry on the bundled scenes, along the scene's path at a realistic
//! speed: the tip moves 5 µm per cycle (5 mm/s at 1 kHz) with the shaft through the
//! entry point, the poses of `vf_core::scene::sweep_path` interpolated between its
//! 0.5 mm steps. Each benchmark iteration is the next cycle of that motion (the
//! sequence wraps around at the end, one jump per lap).
//!
//! * `pairs/<scene>`: the pair search alone (all meshes of the scene);
//! * `cycle_geometry/<scene>`: FK + tip Jacobian + the pair search + one point Jacobian
//!   per pair + the path projection: everything the controller needs from this crate;
//! * `step/<scene>`: the whole `Controller::step` (dense backend) in closed loop
//!   (`q += dq`) from the scene's home configuration, the operator pushing 2 N along
//!   the path and, every other 500 cycles, 3 N into the nearest wall (so boundary
//!   constraints are active); restarted at the home configuration at the path's end.
//!   The bench also prints its own median and p99 over 10,000 consecutive steps.
//! * `step_clarabel/<scene>`: the same loop with the Clarabel backend as the primary
//!   solver (the dense solver as its fallback); its own figures over 2,000 steps also
//!   give the median time inside the solver.
//!
//! Run: `cargo bench -p vf-core --bench scene`. The TRIDENT scene needs the data in
//! `../shared/data/trident/`; without it those benchmarks are skipped with a message.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, UnitQuaternion};
use std::time::Instant;
use vf_core::Pose;
use vf_core::geometry::find_pairs;

use vf_core::controller::{ControllerOptions, QpBackend};
use vf_core::path::PathTracker;
use vf_core::robot::{KinematicsWorkspace, PointJacobian, TipJacobian};
use vf_core::scene::{Scene, SceneLoadError, SweepOptions, sweep_path};

/// Cycles per 0.5 mm sweep step: 100 gives 5 µm per cycle.
const CYCLES_PER_STEP: usize = 100;

fn scene_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../assets/scenes/{name}.toml"))
}

fn motion(scene: &Scene) -> Vec<Pose> {
    let sweep = match sweep_path(scene, &SweepOptions::default()) {
        Ok(s) => s,
        Err(e) => panic!("sweep of {}: {e}", scene.name),
    };
    let mut out = Vec::with_capacity(sweep.len() * CYCLES_PER_STEP);
    for w in sweep.windows(2) {
        let (a, b) = (&w[0].t_robot_tool, &w[1].t_robot_tool);
        for k in 0..CYCLES_PER_STEP {
            let f = k as f64 / CYCLES_PER_STEP as f64;
            let t = a.translation.vector.lerp(&b.translation.vector, f);
            let r: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, f);
            out.push(Pose::from_parts(t.into(), r));
        }
    }
    out
}

fn bench_scene(c: &mut Criterion, name: &str) {
    let scene = match Scene::load(scene_path(name)) {
        Ok(s) => s,
        Err(SceneLoadError::MissingData { path, .. }) => {
            println!("SKIPPED {name}: data file {} is absent", path.display());
            return;
        }
        Err(e) => panic!("scene {name}: {e}"),
    };
    let poses = motion(&scene);
    let mut ws = match scene.pair_workspace() {
        Ok(ws) => ws,
        Err(e) => panic!("pair workspace: {e}"),
    };
    let mut k = 0usize;
    c.bench_function(&format!("pairs/{name}"), |b| {
        b.iter(|| {
            let t = &poses[k % poses.len()];
            k += 1;
            black_box(find_pairs(&scene.anatomy, &scene.tool, &scene.pairs, t, &mut ws).ok())
        })
    });

    let robot = &scene.robot;
    let mut kin = KinematicsWorkspace::new(robot);
    let mut jt = TipJacobian::zeros();
    let mut jp = PointJacobian::zeros();
    let mut tracker = PathTracker::new(&scene.path, scene.tracker.clone());
    let q = scene.home_q;
    let mut k = 0usize;
    c.bench_function(&format!("cycle_geometry/{name}"), |b| {
        b.iter(|| {
            let t = &poses[k % poses.len()];
            k += 1;
            let _ = robot.forward_kinematics(&mut kin, black_box(&q));
            robot.tip_jacobian(&kin, &mut jt);
            let _ = find_pairs(&scene.anatomy, &scene.tool, &scene.pairs, t, &mut ws);
            for p in ws.pairs() {
                robot.point_jacobian(&kin, robot.tool_link(), &p.p_tool_robot, &mut jp);
                black_box(&jp);
            }
            let tip: Point3<f64> = t.translation.vector.into();
            black_box(tracker.project(&scene.path, &tip).ok())
        })
    });
    bench_step(c, &scene, QpBackend::Dense);
    bench_step(c, &scene, QpBackend::Clarabel);
}

use vf_testkit::push::PushRun;

fn bench_step(c: &mut Criterion, scene: &Scene, backend: QpBackend) {
    let opts = ControllerOptions {
        backend,
        fallback: true,
    };
    let mut run = match PushRun::new(scene, opts) {
        Ok(r) => r,
        Err(e) => panic!("controller: {e}"),
    };
    let (label, steps) = match backend {
        QpBackend::Dense => ("step", 10_000),
        QpBackend::Clarabel => ("step_clarabel", 2_000),
    };
    let t0 = Instant::now();
    let mut times = Vec::with_capacity(steps);
    let mut solve_times = Vec::with_capacity(steps);
    for _ in 0..steps {
        let r = run.step(scene);
        times.push(r.step_time_s);
        solve_times.push(r.solve_time_s);
    }
    let wall = t0.elapsed().as_secs_f64();
    times.sort_by(f64::total_cmp);
    solve_times.sort_by(f64::total_cmp);
    println!(
        "{label}/{}: {steps} steps, median {:.1} us (solver {:.1} us), p99 {:.1} us, max {:.1} us ({:.1} us per step including the input model)",
        scene.name,
        times[steps / 2] * 1e6,
        solve_times[steps / 2] * 1e6,
        times[steps * 99 / 100] * 1e6,
        times[steps - 1] * 1e6,
        wall / steps as f64 * 1e6
    );
    c.bench_function(&format!("{label}/{}", scene.name), |b| {
        b.iter(|| black_box(run.step(scene).step_time_s))
    });
}

fn benches(c: &mut Criterion) {
    bench_scene(c, "trident");
    bench_scene(c, "nasal_phantom");
}

criterion_group!(scene_benches, benches);
criterion_main!(scene_benches);
