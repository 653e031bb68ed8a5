//! Time against mesh size on the same surface: the bundled phantom's analytic cavity
//! sampled at about 10k, 50k, 200k and 1M triangles (`make_phantom`'s generator at
//! other resolutions, built at run time, never stored), with the same tool motion and
//! the same operator input at every size.
//!
//! * `scaling_pairs/<n>`: the pair search along the bundled scene's path sweep, 5 µm
//!   per cycle (the poses of `sweep_path` on the committed phantom, interpolated);
//! * `scaling_step/<n>`: `Controller::step` in closed loop (`q += dq`, dense backend)
//!   from the scene's home configuration, pushing 2 N along the path and, every other
//!   500 cycles, 3 N into the nearest wall.
//!
//! Each criterion iteration is one cycle. Besides criterion's estimates the bench
//! prints its own median and p99 over 5,000 consecutive cycles. Run:
//! `cargo bench -p vf-core --bench scaling`; `VF_BENCH_ONLY=1000k` (or `10k`, `50k`,
//! `200k`) runs one size, e.g. under a profiler.

use std::hint::black_box;
use std::time::Instant;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::UnitQuaternion;
use vf_core::Pose;
use vf_core::controller::{ControllerOptions, QpBackend};
use vf_core::geometry::{AnatomyMesh, find_pairs};
use vf_core::mesh_io::RawMesh;
use vf_core::scene::{Scene, SweepOptions, sweep_path};

use vf_testkit::phantom as phantom_gen;
use vf_testkit::push::PushRun;

const SIZES: [usize; 4] = [10_000, 50_000, 200_000, 1_000_000];

fn scene() -> Scene {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/scenes/nasal_phantom.toml"
    );
    match Scene::load(path) {
        Ok(s) => s,
        Err(e) => panic!("bundled scene: {e}"),
    }
}

/// The bundled scene with its cavity resampled at about `triangles` triangles.
fn resampled(triangles: usize) -> Scene {
    let mut s = scene();
    let tris = phantom_gen::triangles_at(phantom_gen::Resolution::for_triangles(triangles));
    let raw = RawMesh {
        vertices: tris.iter().flatten().copied().collect(),
        triangles: (0..tris.len() as u32)
            .map(|i| [3 * i, 3 * i + 1, 3 * i + 2])
            .collect(),
    };
    let margin = s.anatomy[0].margin_m();
    let mesh = AnatomyMesh::from_raw(
        "cavity_wall",
        "generated",
        &raw,
        1e-3,
        &s.t_robot_ct,
        margin,
    );
    s.anatomy[0] = match mesh {
        Ok(m) => m,
        Err(e) => panic!("resampled phantom: {e}"),
    };
    s
}

/// The sweep poses interpolated to 5 µm per cycle.
fn motion(scene: &Scene) -> Vec<Pose> {
    let sweep = match sweep_path(scene, &SweepOptions::default()) {
        Ok(s) => s,
        Err(e) => panic!("sweep: {e}"),
    };
    let mut out = Vec::new();
    for w in sweep.windows(2) {
        let (a, b) = (&w[0].t_robot_tool, &w[1].t_robot_tool);
        for k in 0..100 {
            let f = k as f64 / 100.0;
            let t = a.translation.vector.lerp(&b.translation.vector, f);
            let r: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, f);
            out.push(Pose::from_parts(t.into(), r));
        }
    }
    out
}

fn percentiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() * 99 / 100])
}

fn benches(c: &mut Criterion) {
    let quick = std::env::var_os("VF_BENCH_QUICK").is_some();
    let poses = motion(&scene());
    for &n in &SIZES {
        if quick && n > 200_000 {
            continue;
        }
        let label = format!("{}k", n / 1000);
        if std::env::var("VF_BENCH_ONLY").is_ok_and(|only| only != label) {
            continue;
        }
        let mut s = resampled(n);
        if let Some(t) = std::env::var("VF_TOL_M").ok().and_then(|v| v.parse().ok()) {
            s.pairs.tolerance_m = t;
        }
        if let Some(t) = std::env::var("VF_REL_TOL")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            s.pairs.relative_tolerance = t;
        }
        let mut coh = vf_core::geometry::PairSearchCoherence::default();
        if let Some(k) = std::env::var("VF_CANDIDATES")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            coh.candidates = k;
        }
        if let Some(r) = std::env::var("VF_RHO_M").ok().and_then(|v| v.parse().ok()) {
            coh.rho_m = r;
            coh.rho_far_m = coh.rho_far_m.max(r);
        }
        let mut ws = match vf_core::geometry::PairSearchWorkspace::with_coherence(
            &s.pairs, &s.tool, &s.anatomy, coh,
        ) {
            Ok(w) => w,
            Err(e) => panic!("{e}"),
        };
        // Own percentiles over 5,000 consecutive cycles.
        let mut times = Vec::with_capacity(5000);
        let (mut rebuilds, mut expansions, mut tested, mut overflows, mut entries) =
            (0u64, 0u64, 0u64, 0u64, 0u64);
        let mut split: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
        for p in poses.iter().cycle().take(5000) {
            let t = Instant::now();
            let _ = find_pairs(&s.anatomy, &s.tool, &s.pairs, p, &mut ws);
            let el = t.elapsed().as_secs_f64();
            times.push(el);
            let st = ws.stats();
            split[(st.rebuilds > 0) as usize].push(el);
            rebuilds += st.rebuilds;
            expansions += st.expansions;
            tested += st.triangles_tested;
            overflows += st.overflows;
            entries += st.rebuild_entries;
        }
        let [s0, s1] = split;
        let (n0, n1) = (s0.len(), s1.len());
        let (m0, _) = percentiles(s0);
        let (m1, _) = percentiles(s1);
        println!(
            "scaling_pairs/{label}: cycles without a rebuild {n0} median {:.2} us; with rebuilds {n1} median {:.2} us",
            m0 * 1e6,
            m1 * 1e6
        );
        let (med, p99) = percentiles(times);
        println!(
            "scaling_pairs/{label}: {} triangles, median {:.2} us, p99 {:.2} us; per cycle: {:.2} rebuilds, {:.1} node expansions, {:.1} exact tests, {:.2} overflows, {:.1} entries per rebuild",
            s.anatomy[0].triangle_count(),
            med * 1e6,
            p99 * 1e6,
            rebuilds as f64 / 5000.0,
            expansions as f64 / 5000.0,
            tested as f64 / 5000.0,
            overflows as f64 / 5000.0,
            entries as f64 / rebuilds.max(1) as f64,
        );
        let mut k = 0usize;
        c.bench_function(&format!("scaling_pairs/{label}"), |b| {
            b.iter(|| {
                let p = &poses[k % poses.len()];
                k += 1;
                black_box(find_pairs(&s.anatomy, &s.tool, &s.pairs, p, &mut ws).ok())
            })
        });

        let opts = ControllerOptions {
            backend: QpBackend::Dense,
            fallback: true,
        };
        let mut run = match PushRun::new(&s, opts) {
            Ok(r) => r,
            Err(e) => panic!("{e}"),
        };
        let times: Vec<f64> = (0..5000).map(|_| run.step(&s).step_time_s).collect();
        let (med, p99) = percentiles(times);
        println!(
            "scaling_step/{label}: median {:.2} us, p99 {:.2} us",
            med * 1e6,
            p99 * 1e6
        );
        c.bench_function(&format!("scaling_step/{label}"), |b| {
            b.iter(|| black_box(run.step(&s).step_time_s))
        });
    }
}

criterion_group!(scaling, benches);
criterion_main!(scaling);
