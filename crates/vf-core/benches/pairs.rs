//! Pair-search benchmarks (criterion, `harness = false`).
//!
//! (a) `trident_bone_200k`: the bent tool moving a few µm per cycle inside a channel
//!     of `/work/shared/data/trident/bone_200k.stl` (199,998 triangles, mm), skipped
//!     with a message when the file is absent.
//! (b) `cavity/<n>`: the same kind of motion against a generated smooth, doubly-curved
//!     closed cavity (a bumpy elongated ellipsoid) at 10k, 50k, 200k and 1M triangles,
//!     built at run time (never stored).
//!
//! Each criterion iteration is ONE control cycle: the next pose of a trajectory that
//! runs forward and backward (no jumps), so the caches see realistic motion. Besides
//! criterion's estimates, the bench prints its own per-cycle median, p99 and maximum
//! over a few thousand consecutive cycles, and the pairs per cycle.
//!
//! Run: `cargo bench -p vf-core --bench pairs` (set `VF_BENCH_QUICK=1` to skip the
//! 1M-triangle mesh, `VF_BENCH_ONLY=trident` or `VF_BENCH_ONLY=cavity/200k` to run one
//! workload, `VF_RHO_M`, `VF_CANDIDATES` and `VF_REFRESH` to override the coherence knobs,
//! `VF_TOL_M` the distance tolerance).

use std::hint::black_box;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use vf_core::Pose;
use vf_core::geometry::{
    AnatomyMesh, PairSearchCoherence, PairSearchSettings, PairSearchWorkspace, find_pairs,
};
use vf_core::mesh_io::{RawMesh, load_mesh};
use vf_testkit::tool::bent_tool;

const MM: f64 = 1e-3;

fn settings() -> PairSearchSettings {
    PairSearchSettings {
        sub_segment_length_m: 5.0 * MM,
        search_distance_m: 3.0 * MM,
        max_pairs: 32,
        tolerance_m: std::env::var("VF_TOL_M")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(vf_core::geometry::DEFAULT_TOLERANCE_M),
        relative_tolerance: std::env::var("VF_REL_TOL")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(vf_core::geometry::DEFAULT_RELATIVE_TOLERANCE),
    }
}

/// Tool pose from the tip position and the tool frame's z (out of the tip) and x axes
/// (robot frame; re-orthonormalised).
fn tool_pose(tip: Vector3<f64>, z: Vector3<f64>, x: Vector3<f64>) -> Pose {
    let z = z.normalize();
    let x = (x - z * x.dot(&z)).normalize();
    let y = z.cross(&x);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Pose::from_parts(tip.into(), UnitQuaternion::from_rotation_matrix(&rot))
}

/// A trajectory of `n` cycles from `start`: advance `step` (m/cycle) along `along`
/// (robot frame), a lateral sinusoid of amplitude `lateral` (m) along `side`, and a
/// rotation wobble of amplitude `wobble` (rad) about `side` through the tip.
fn trajectory(
    start: &Pose,
    n: usize,
    along: Vector3<f64>,
    side: Vector3<f64>,
    step: f64,
    lateral: f64,
    wobble: f64,
) -> Vec<Pose> {
    (0..n)
        .map(|i| {
            let ph = i as f64 * std::f64::consts::TAU / 300.0;
            let t =
                start.translation.vector + along * (step * i as f64) + side * (lateral * ph.sin());
            let r =
                UnitQuaternion::from_scaled_axis(side.normalize() * (wobble * (0.7 * ph).sin()));
            Pose::from_parts(t.into(), r * start.rotation)
        })
        .collect()
}

/// (a) The TRIDENT workload. The start pose was found by a random search (200k tool
/// poses with the tip inside the mesh's bounding box, tip at least 2 mm from any
/// vertex), keeping the poses whose tip segment and first 55 mm of shaft have most
/// 5 mm samples at 1.5-4 mm axis distance (clearance 0.5-3 mm) and none closer than
/// 1.3 mm, and whose samples are enclosed by bone in every direction around the axis
/// (a channel, not an outer face). The best one lies in the air channel running along
/// +y (the nasal cavity) with the tip pointing into it.
fn trident_workload() -> Option<(Vec<AnatomyMesh>, Vec<Pose>)> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/trident/bone_200k.stl");
    let raw = match load_mesh(&path) {
        Ok(r) => r,
        Err(e) => {
            println!("SKIPPED trident_bone_200k: {e}");
            return None;
        }
    };
    let mesh = AnatomyMesh::from_raw(
        "bone",
        &path.to_string_lossy(),
        &raw,
        MM,
        &Pose::identity(),
        MM,
    )
    .ok()?;
    let start = tool_pose(
        Vector3::new(104.84, 110.55, 61.98) * MM,
        Vector3::new(0.1758, 0.934, 0.3111),
        Vector3::new(0.9829, -0.1488, -0.1087),
    );
    // Advance along the tip direction 5 µm/cycle, lateral ±0.15 mm, wobble ±0.15°.
    let z = start.rotation * Vector3::z();
    let x = start.rotation * Vector3::x();
    let poses = trajectory(
        &start,
        600,
        z,
        z.cross(&x),
        5e-6,
        0.15 * MM,
        0.15f64.to_radians(),
    );
    Some((vec![mesh], poses))
}

/// (b) A closed, smooth, doubly-curved cavity: an ellipsoid with semi-axes
/// (120, 12, 9) mm whose cross-section radius carries a 6 % bump
/// `1 + 0.06 sin(3 θ + x / 15 mm)`, triangulated on a latitude-longitude grid with about
/// `target` triangles of similar size.
fn cavity(target: usize) -> RawMesh {
    let n_phi = ((target as f64 / 0.56).sqrt()).round() as usize;
    let n_th = ((n_phi as f64) * 0.28).round().max(8.0) as usize;
    let (a, b, c) = (120.0 * MM, 12.0 * MM, 9.0 * MM);
    let mut vertices = vec![[-a, 0.0, 0.0]];
    for i in 1..n_phi {
        let phi = std::f64::consts::PI * i as f64 / n_phi as f64;
        let x = -a * phi.cos();
        for j in 0..n_th {
            let th = std::f64::consts::TAU * j as f64 / n_th as f64;
            let f = 1.0 + 0.06 * (3.0 * th + x / (15.0 * MM)).sin();
            vertices.push([
                x,
                b * phi.sin() * th.cos() * f,
                c * phi.sin() * th.sin() * f,
            ]);
        }
    }
    vertices.push([a, 0.0, 0.0]);
    let last = (vertices.len() - 1) as u32;
    let ring = |i: usize, j: usize| (1 + (i - 1) * n_th + j % n_th) as u32;
    let mut triangles = Vec::new();
    for j in 0..n_th {
        triangles.push([0, ring(1, j + 1), ring(1, j)]);
        triangles.push([last, ring(n_phi - 1, j), ring(n_phi - 1, j + 1)]);
    }
    for i in 1..n_phi - 1 {
        for j in 0..n_th {
            triangles.push([ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)]);
            triangles.push([ring(i, j), ring(i + 1, j + 1), ring(i + 1, j)]);
        }
    }
    RawMesh {
        vertices,
        triangles,
    }
}

/// The cavity trajectory (same for every resolution): shaft along +x, 2 mm above the
/// cavity floor's middle, tip rising toward the axis; advance 5 µm/cycle along x,
/// lateral ±0.3 mm along y, wobble ±0.1°.
fn cavity_poses() -> Vec<Pose> {
    let th = 20f64.to_radians();
    let s = Vector3::x(); // shaft direction (bend -> handle)
    let w = Vector3::z();
    let zt = -s * th.cos() + w * th.sin();
    let xt = s * th.sin() + w * th.cos();
    let bend = Vector3::new(-75.0 * MM, 0.0, -5.6 * MM);
    let tip = bend + zt * 15.0 * MM;
    let start = tool_pose(tip, zt, xt);
    trajectory(
        &start,
        600,
        -Vector3::x(),
        Vector3::y(),
        5e-6,
        0.3 * MM,
        0.1f64.to_radians(),
    )
}

/// Runs `cycles` consecutive cycles (ping-pong over `poses`) and prints the
/// per-cycle median, p99, max and pairs per cycle.
fn report(name: &str, meshes: &[AnatomyMesh], poses: &[Pose], cycles: usize) {
    let tool = bent_tool();
    let s = settings();
    let mut ws =
        PairSearchWorkspace::with_coherence(&s, &tool, meshes, coherence()).expect("workspace");
    let mut times = Vec::with_capacity(cycles);
    let mut pairs = 0usize;
    let (mut min_clear, mut band) = (f64::INFINITY, 0usize);
    let mut rebuilds = 0u64;
    let mut refreshes = 0u64;
    let mut per_cycle = Vec::with_capacity(cycles);
    let mut tested = 0u64;
    let (mut expansions, mut nodes) = (0u64, 0u64);
    for i in 0..cycles {
        let pose = &poses[ping_pong(i, poses.len())];
        let t0 = Instant::now();
        let n = find_pairs(meshes, &tool, &s, pose, &mut ws).expect("finite pose");
        times.push(t0.elapsed());
        pairs += n;
        rebuilds += ws.stats().rebuilds;
        refreshes += ws.stats().refreshes;
        if i > 0 {
            per_cycle.push((ws.stats().rebuilds, ws.stats().triangles_tested));
        }
        tested += ws.stats().triangles_tested;
        expansions += ws.stats().expansions;
        nodes += ws.stats().nodes_visited;
        for p in ws.pairs() {
            min_clear = min_clear.min(p.clearance_m);
            band += (p.clearance_m >= 0.5 * MM && p.clearance_m <= 3.0 * MM) as usize;
        }
    }
    // Split by rebuild count: the cached evaluation alone, and with one BVH search.
    let split = |n: u64| {
        let mut v: Vec<Duration> = times
            .iter()
            .zip(std::iter::once(&(0, 0)).chain(per_cycle.iter()))
            .filter(|(_, w)| w.0 == n)
            .map(|(t, _)| *t)
            .collect();
        v.sort();
        (v.len(), v.get(v.len() / 2).copied().unwrap_or_default())
    };
    let ((n0, m0), (n1, m1)) = (split(0), split(1));
    println!(
        "{name}: cycles without a rebuild: {n0}, median {m0:.2?}; with one rebuild: {n1}, median {m1:.2?}"
    );
    println!(
        "{name}: node expansions/cycle {:.1}, BVH nodes visited by rebuilds/cycle {:.1}",
        expansions as f64 / cycles as f64,
        nodes as f64 / cycles as f64
    );
    times.sort();
    // Deterministic work per cycle (unlike the times, not disturbed by the machine).
    let mut rb: Vec<u64> = per_cycle.iter().map(|w| w.0).collect();
    let mut ex: Vec<u64> = per_cycle.iter().map(|w| w.1).collect();
    rb.sort_unstable();
    ex.sort_unstable();
    let wq = |v: &[u64], f: f64| v[((v.len() - 1) as f64 * f) as usize];
    println!(
        "{name}: work per cycle after the first: rebuilds p99 {} max {}; exact tests median {} p99 {} max {}",
        wq(&rb, 0.99),
        rb[rb.len() - 1],
        wq(&ex, 0.5),
        wq(&ex, 0.99),
        ex[ex.len() - 1]
    );
    let q = |f: f64| times[((times.len() - 1) as f64 * f) as usize];
    println!(
        "{name}: {} triangles, {} sub-segments; per cycle over {cycles} cycles: median {:.2?}, p99 {:.2?}, max {:.2?}; pairs/cycle {:.1} ({:.1} with clearance 0.5-3 mm, min clearance {:.2} mm); rebuilds/cycle {:.2} (proactive {:.2}), exact tests/cycle {:.1}",
        meshes.iter().map(|m| m.triangle_count()).sum::<usize>(),
        ws.sub_segment_count(),
        q(0.5),
        q(0.99),
        times[times.len() - 1],
        pairs as f64 / cycles as f64,
        band as f64 / cycles as f64,
        min_clear / MM,
        rebuilds as f64 / cycles as f64,
        refreshes as f64 / cycles as f64,
        tested as f64 / cycles as f64,
    );
    // A cold search (caches reset) for comparison.
    let mut cold = Vec::with_capacity(50);
    for i in 0..50 {
        ws.reset();
        let t0 = Instant::now();
        black_box(find_pairs(meshes, &tool, &s, &poses[i * poses.len() / 50], &mut ws).ok());
        cold.push(t0.elapsed());
    }
    cold.sort();
    let st = ws.stats();
    println!(
        "{name}: cold search (no cache) median {:.2?}; last cold: {} nodes, {} exact tests",
        cold[cold.len() / 2],
        st.nodes_visited,
        st.triangles_tested
    );
}

/// Coherence knobs: the defaults, or `VF_RHO_M` / `VF_CANDIDATES` for tuning runs.
fn coherence() -> PairSearchCoherence {
    let mut c = PairSearchCoherence::default();
    if let Some(r) = std::env::var("VF_RHO_M").ok().and_then(|v| v.parse().ok()) {
        c.rho_m = r;
    }
    if let Some(k) = std::env::var("VF_CANDIDATES")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        c.candidates = k;
    }
    if let Some(k) = std::env::var("VF_REFRESH")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        c.refresh_per_cycle = k;
    }
    if let Some(f) = std::env::var("VF_REFRESH_FRACTION")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        c.refresh_fraction = f;
    }
    c
}

fn ping_pong(i: usize, n: usize) -> usize {
    let period = 2 * (n - 1);
    let k = i % period;
    if k < n { k } else { period - k }
}

fn bench_cycles(c: &mut Criterion, name: &str, meshes: &[AnatomyMesh], poses: &[Pose]) {
    let tool = bent_tool();
    let s = settings();
    let mut ws =
        PairSearchWorkspace::with_coherence(&s, &tool, meshes, coherence()).expect("workspace");
    let mut i = 0usize;
    c.bench_function(name, |b| {
        b.iter(|| {
            let pose = &poses[ping_pong(i, poses.len())];
            i += 1;
            black_box(find_pairs(meshes, &tool, &s, pose, &mut ws).ok())
        })
    });
}

/// `VF_BENCH_ONLY=<substring>` restricts the workloads (e.g. for callgrind runs).
fn wanted(name: &str) -> bool {
    std::env::var("VF_BENCH_ONLY").map_or(true, |f| name.contains(&f))
}

fn benches(c: &mut Criterion) {
    if let Some((meshes, poses)) = wanted("trident").then(trident_workload).flatten() {
        report("trident_bone_200k", &meshes, &poses, 6000);
        bench_cycles(c, "trident_bone_200k", &meshes, &poses);
    }
    let quick = std::env::var_os("VF_BENCH_QUICK").is_some();
    let poses = cavity_poses();
    for (label, n) in [
        ("10k", 10_000),
        ("50k", 50_000),
        ("200k", 200_000),
        ("1M", 1_000_000),
    ] {
        if (quick && n > 200_000) || !wanted(&format!("cavity/{label}")) {
            continue;
        }
        let raw = cavity(n);
        let mesh = AnatomyMesh::from_raw("cavity", "generated", &raw, 1.0, &Pose::identity(), MM)
            .expect("cavity mesh");
        let meshes = [mesh];
        report(&format!("cavity/{label}"), &meshes, &poses, 6000);
        bench_cycles(c, &format!("cavity/{label}"), &meshes, &poses);
    }
}

criterion_group! {
    name = pairs;
    config = Criterion::default().sample_size(30).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    targets = benches
}
criterion_main!(pairs);
