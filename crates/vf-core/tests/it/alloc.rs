//! Zero heap allocation on the per-cycle path, proved with a counting global allocator.
//!
//! The allocator counts per thread, so other tests of this binary running in parallel
//! do not disturb the count. After warm-up, 10,000 cycles of everything the control
//! cycle needs from this crate (FK, the tip Jacobian, the pair search, a point Jacobian
//! for every pair, the path projection) must allocate nothing, with contacts active and
//! with sudden jumps of the tool that invalidate every cache.

use nalgebra::{Point3, UnitQuaternion};
use vf_core::Pose;
use vf_core::geometry::find_pairs;
use vf_core::path::PathTracker;
use vf_core::robot::{JointVector, KinematicsWorkspace, PointJacobian, TipJacobian};
use vf_core::scene::{Scene, SweepOptions, sweep_path};

use vf_testkit::alloc::allocations;

/// Interpolated pose between two sweep poses (`f` in `[0, 1]`).
fn lerp_pose(a: &Pose, b: &Pose, f: f64) -> Pose {
    let t = a.translation.vector.lerp(&b.translation.vector, f);
    let r: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, f);
    Pose::from_parts(t.into(), r)
}

/// Runs `cycles` control-cycle queries on `scene` and returns (allocations, mean pairs).
fn count_cycle_allocations(scene: &Scene, cycles: usize) -> (u64, f64) {
    let sweep = sweep_path(scene, &SweepOptions::default()).expect("scene sweep");
    let poses: Vec<Pose> = sweep.iter().map(|s| s.t_robot_tool).collect();
    let robot = &scene.robot;
    let mut kin = KinematicsWorkspace::new(robot);
    let mut jt = TipJacobian::zeros();
    let mut jp = PointJacobian::zeros();
    let mut pairs_ws = scene.pair_workspace().expect("pair workspace");
    let mut tracker = PathTracker::new(&scene.path, scene.tracker.clone());
    let n = robot.dof();
    let (lo, hi) = (*robot.lower_limits(), *robot.upper_limits());

    let mut total_pairs = 0usize;
    let mut cycle = |k: usize, total_pairs: &mut usize| {
        // Joint motion: a smooth sweep inside the limits.
        let mut q = JointVector::zeros();
        for i in 0..n {
            let (a, b) = (lo[i].max(-3.0), hi[i].min(3.0));
            let phase = (k as f64 * 1e-3 + i as f64).sin() * 0.5 + 0.5;
            q[i] = a + (b - a) * phase;
        }
        robot.forward_kinematics(&mut kin, &q).expect("finite q");
        robot.tip_jacobian(&kin, &mut jt);
        // Tool motion: slow along the sweep (a few µm per cycle), with a jump every
        // 997 cycles that invalidates every temporal cache.
        let slow = (k % 997) as f64 / 997.0 * (poses.len() - 1) as f64;
        let jump = (k / 997 * 7919) % poses.len();
        let i0 = ((slow as usize) + jump) % (poses.len() - 1);
        let t = lerp_pose(&poses[i0], &poses[i0 + 1], slow.fract());
        let count = find_pairs(&scene.anatomy, &scene.tool, &scene.pairs, &t, &mut pairs_ws)
            .expect("finite pose");
        *total_pairs += count;
        for p in pairs_ws.pairs() {
            robot.point_jacobian(&kin, robot.tool_link(), &p.p_tool_robot, &mut jp);
        }
        let tip: Point3<f64> = t.translation.vector.into();
        tracker.project(&scene.path, &tip).expect("finite tip");
    };

    for k in 0..200 {
        cycle(k, &mut total_pairs);
    }
    total_pairs = 0;
    let before = allocations();
    for k in 0..cycles {
        cycle(k, &mut total_pairs);
    }
    let after = allocations();
    (after - before, total_pairs as f64 / cycles as f64)
}

#[test]
fn control_cycle_queries_do_not_allocate_on_the_bundled_scene() {
    let scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    let (allocs, mean_pairs) = count_cycle_allocations(&scene, 10_000);
    println!("bundled scene: {mean_pairs:.1} pairs per cycle, {allocs} allocations");
    assert!(
        mean_pairs > 1.0,
        "the test must exercise active contacts ({mean_pairs})"
    );
    assert_eq!(allocs, 0, "heap allocations in 10,000 cycles");
}

#[test]
fn control_cycle_queries_do_not_allocate_on_trident() {
    let Some(scene) = crate::trident_scene() else {
        return;
    };
    let (allocs, mean_pairs) = count_cycle_allocations(&scene, 10_000);
    println!("TRIDENT: {mean_pairs:.1} pairs per cycle, {allocs} allocations");
    assert!(
        mean_pairs > 1.0,
        "the test must exercise active contacts ({mean_pairs})"
    );
    assert_eq!(allocs, 0, "heap allocations in 10,000 cycles");
}

/// Clarabel 0.11 allocates inside `solve()` (its timers); the project does not patch
/// it. This measures the count per solve on a controller-sized problem (8 variables,
/// 40 rows) after warm-up, so that BENCHMARKS.md can state it and a change in a new
/// Clarabel release is noticed.
#[test]
fn clarabel_allocations_per_solve() {
    use vf_core::qp::{ClarabelQpSolver, QpProblem, QpSolution, QpSolver};
    let n = 8;
    let mut p = QpProblem::new(n);
    for i in 0..n {
        p.h[(i, i)] = 1.0 + i as f64;
        p.g[i] = -1e-4 * (i as f64 - 3.0);
    }
    for r in 0..40 {
        let mut a = [0.0; 8];
        a[r % n] = if r % 2 == 0 { 1.0 } else { -1.0 };
        a[(r + 3) % n] = 0.3;
        p.push_row(&a, -2e-4).unwrap();
    }
    let mut solver = ClarabelQpSolver::new(n, 60).expect("set-up");
    let mut out = QpSolution::default();
    for _ in 0..10 {
        solver.solve(&p, &mut out).expect("solve");
    }
    let solves = 100;
    let before = allocations();
    for k in 0..solves {
        p.g[0] = -1e-4 * (k as f64 * 0.01).sin();
        solver.solve(&p, &mut out).expect("solve");
    }
    let per_solve = (allocations() - before) as f64 / solves as f64;
    println!("Clarabel 0.11: {per_solve} heap allocations per solve (8 variables, 40 rows)");
    // Bounded, not zero: the dense backend is the allocation-free default.
    // Clarabel 0.11.1 makes exactly one; more means a new release: re-measure.
    assert!(
        per_solve <= 1.0,
        "Clarabel allocates {per_solve} times per solve"
    );
}

use vf_testkit::push::PushRun;

/// Runs the controller in closed loop (the push protocol on vf-core's `ControlLoop`
/// and the ideal `Kinematic` robot) and returns (allocations after warm-up, cycles
/// with an active boundary constraint). The loop's read, re-sync, step and setpoint
/// write are all inside the count.
fn count_controller_allocations(scene: &Scene, cycles: usize) -> (u64, usize) {
    use vf_core::controller::{ControllerOptions, QpBackend};
    let mut run = PushRun::new(
        scene,
        ControllerOptions {
            backend: QpBackend::Dense,
            fallback: false,
        },
    )
    .expect("controller");
    let mut active = 0usize;
    let go = |run: &mut PushRun, active: &mut usize| {
        let r = run.step(scene);
        if r.pair_active[..r.pair_count].iter().any(|a| *a) {
            *active += 1;
        }
    };
    for _ in 0..300 {
        go(&mut run, &mut active);
    }
    active = 0;
    let before = allocations();
    for _ in 0..cycles {
        go(&mut run, &mut active);
    }
    (allocations() - before, active)
}

#[test]
fn controller_step_does_not_allocate_on_the_bundled_scene() {
    let scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    let (allocs, active) = count_controller_allocations(&scene, 10_000);
    println!(
        "bundled scene: Controller::step x 10,000: {allocs} allocations, {active} cycles with active boundary constraints"
    );
    assert!(active > 1000, "contacts must be active ({active} cycles)");
    assert_eq!(allocs, 0);
}

#[test]
fn controller_step_does_not_allocate_on_trident() {
    let Some(scene) = crate::trident_scene() else {
        return;
    };
    let (allocs, active) = count_controller_allocations(&scene, 10_000);
    println!(
        "TRIDENT: Controller::step x 10,000: {allocs} allocations, {active} cycles with active boundary constraints"
    );
    assert!(active > 1000, "contacts must be active ({active} cycles)");
    assert_eq!(allocs, 0);
}
