//! The two QP backends on the same problems: the QPs the controller assembles in closed
//! loop on the bundled scenes (`q += dq` from `home_q`, a 2 N hands-on force along the
//! path tangent, in the tool frame). They are captured at start-up, not read from files:
//! windows of `WINDOW` consecutive cycles every `STRIDE` cycles, so that warm starts see
//! the cycle-to-cycle change the controller sees.
//!
//! Each benchmark iteration solves the whole set in order (criterion's throughput is
//! QPs per second; time per QP = iteration time / set size), for each scene
//! (`qp_scene` is the bundled phantom, `qp_trident` the TRIDENT scene, skipped without
//! its data):
//!
//! * `dense_cold`: the dense solver, `reset()` before every solve;
//! * `dense_warm`: the dense solver warm-started from the previous QP;
//! * `clarabel`: the Clarabel backend built for the set's largest `m` (it has no warm
//!   start);
//! * `clarabel_controller_rows`: the Clarabel backend built for the row capacity the
//!   controller gives it (`1 + max_pairs + 2 dof + 2 + 8`), as in `Controller::step`.
//!
//! Before criterion runs, the bench solves each set once with the Clarabel backend in
//! its own loop and prints deterministic counts (interior-point iterations, rows solved
//! including padding, retries, phase-1 solves, polished solutions) and that loop's median per QP. With
//! `VF_BENCH_ONLY=<scene>` only that scene is captured; `--bench nothing` then skips
//! criterion, which leaves the own loop for
//! `valgrind --tool=callgrind --toggle-collect='*ClarabelQpSolver*solve*'`.
//!
//! Run: `cargo bench -p vf-core --bench qp`.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use vf_core::qp::{ClarabelQpSolver, DenseQpSolver, QpProblem, QpSolution, QpSolver};
use vf_core::scene::{Scene, SceneLoadError};

/// Consecutive cycles captured per window.
const WINDOW: usize = 50;
/// Cycles from the start of one window to the next.
const STRIDE: usize = 1000;

/// The closed-loop QPs of `scene` (windows of consecutive cycles).
fn capture(scene: &Scene) -> Vec<QpProblem> {
    vf_testkit::capture::capture_closed_loop_qps(scene, 60_000, |k| k % STRIDE < WINDOW)
}

/// The row capacity `Controller::new` gives its Clarabel backend.
fn controller_rows(scene: &Scene) -> usize {
    1 + scene.pairs.max_pairs + 2 * scene.robot.dof() + 2 + 8
}

/// Solves every QP once with `solver`; prints the work counts and the median per QP.
fn own_loop(label: &str, solver: &mut ClarabelQpSolver, qps: &[QpProblem]) {
    let mut out = QpSolution::default();
    let (mut iterations, mut retries, mut phase1, mut polished, mut failed) = (0, 0, 0, 0, 0);
    let mut stage_rows = 0;
    let mut times = Vec::with_capacity(qps.len());
    for p in qps {
        let t0 = Instant::now();
        let r = solver.solve(black_box(p), &mut out);
        times.push(t0.elapsed().as_secs_f64());
        let s = solver.last_stats();
        iterations += s.iterations;
        stage_rows += s.stage_rows;
        retries += usize::from(s.retried);
        phase1 += usize::from(s.phase1);
        polished += usize::from(s.polished);
        failed += usize::from(r.is_err());
    }
    times.sort_by(f64::total_cmp);
    println!(
        "{label}: {} QPs, {:.2} interior-point iterations per QP, {:.1} rows per solve \
         with padding, {retries} retries, {phase1} phase-1 solves, {polished} polished, \
         {failed} failed; own median {:.1} us",
        qps.len(),
        iterations as f64 / qps.len() as f64,
        stage_rows as f64 / qps.len() as f64,
        times[times.len() / 2] * 1e6
    );
}

fn bench_scene(c: &mut Criterion, name: &str, group_name: &str) {
    if std::env::var("VF_BENCH_ONLY").is_ok_and(|only| only != name) {
        return;
    }
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../assets/scenes/{name}.toml"));
    let scene = match Scene::load(&path) {
        Ok(s) => s,
        Err(SceneLoadError::MissingData { path, .. }) => {
            println!("SKIPPED {name}: data file {} is absent", path.display());
            return;
        }
        Err(e) => panic!("scene {}: {e}", path.display()),
    };
    let qps = capture(&scene);
    if qps.is_empty() {
        panic!("no QPs captured from {}", path.display());
    }
    let n = qps[0].n;
    let m_max = qps.iter().map(|p| p.m).max().unwrap_or(1).max(1);
    let mean_m = qps.iter().map(|p| p.m).sum::<usize>() as f64 / qps.len() as f64;
    println!(
        "qp bench: {} QPs from {} (n = {n}, m mean {mean_m:.1}, max {m_max})",
        qps.len(),
        scene.name
    );
    let mut dense = DenseQpSolver::new(n, m_max);
    let new_clarabel = |rows: usize| match ClarabelQpSolver::new(n, rows) {
        Ok(s) => s,
        Err(e) => panic!("Clarabel set-up: {e}"),
    };
    let mut clarabel = new_clarabel(m_max);
    let rows = controller_rows(&scene);
    let t0 = Instant::now();
    let mut clarabel_ctl = new_clarabel(rows);
    println!(
        "clarabel/{name}: set-up for {rows} rows {:.2} ms",
        t0.elapsed().as_secs_f64() * 1e3
    );
    own_loop(
        &format!("clarabel/{name} (m_max {m_max})"),
        &mut clarabel,
        &qps,
    );
    own_loop(
        &format!("clarabel/{name} (m_max {rows})"),
        &mut clarabel_ctl,
        &qps,
    );
    let mut out = QpSolution::default();
    // The work each dense mode does on the set (deterministic, unlike the timings).
    for warm in [false, true] {
        dense.reset();
        let (mut adds, mut drops, mut scans, mut warm_adds) = (0, 0, 0, 0);
        for p in &qps {
            if !warm {
                dense.reset();
            }
            if let Err(e) = dense.solve(p, &mut out) {
                panic!("dense solve: {e}");
            }
            let s = dense.last_stats();
            adds += s.additions;
            drops += s.removals;
            scans += s.scans;
            warm_adds += s.warm_additions;
        }
        println!(
            "dense {}: {adds} additions ({warm_adds} from the warm start), {drops} removals, \
             {scans} row scans over the set",
            if warm { "warm" } else { "cold" }
        );
    }

    let mut group = c.benchmark_group(group_name);
    group.throughput(Throughput::Elements(qps.len() as u64));
    group.sample_size(20);
    group.bench_function("dense_cold", |b| {
        b.iter(|| {
            for p in &qps {
                dense.reset();
                black_box(dense.solve(black_box(p), &mut out).is_ok());
            }
        })
    });
    dense.reset();
    group.bench_function("dense_warm", |b| {
        b.iter(|| {
            for p in &qps {
                black_box(dense.solve(black_box(p), &mut out).is_ok());
            }
        })
    });
    group.bench_function("clarabel", |b| {
        b.iter(|| {
            for p in &qps {
                black_box(clarabel.solve(black_box(p), &mut out).is_ok());
            }
        })
    });
    group.bench_function("clarabel_controller_rows", |b| {
        b.iter(|| {
            for p in &qps {
                black_box(clarabel_ctl.solve(black_box(p), &mut out).is_ok());
            }
        })
    });
    group.finish();
}

fn bench_qp(c: &mut Criterion) {
    bench_scene(c, "nasal_phantom", "qp_scene");
    bench_scene(c, "trident", "qp_trident");
}

criterion_group!(benches, bench_qp);
criterion_main!(benches);
