//! Caches that notice: a moved or replaced mesh is never answered from a stale cache
//! (generation stamps, `AnatomyMesh::generation`), for a warm pair-search workspace, a
//! warm controller, and a scene re-registered mid-run (`Scene::reregister`).
//!
//! Oracles: a fresh workspace or controller built after the move, and brute force over
//! all triangles (parry's distances through `geometry::oracle_distance`, every triangle
//! of the mesh, skipped only when the distance from the segment to the triangle's
//! bounding sphere already exceeds the best distance found), or, for the later calls
//! of a case, `AnatomyMesh::closest_to_segment` (an exact BVH search, no caches).
//!
//! The warm workspaces are warmed by 300 calls along the scene's sweep (tip on the path,
//! shaft through the entry point, 5 µm per call) where the moved mesh is nearest, so
//! that nearly every slot is served from its cache when the mesh moves.

use nalgebra::{Point3, Translation3, Unit, UnitQuaternion, Vector3};
use vf_core::Pose;
use vf_core::controller::{Controller, ControllerOptions, OperatorInput, StepReport};
use vf_core::geometry::{
    AnatomyMesh, ContactPair, MeshBuildError, PairSearchSettings, PairSearchWorkspace, ToolCapsule,
    find_pairs,
};
use vf_core::mesh_io::RawMesh;
use vf_core::robot::KinematicsWorkspace;
use vf_core::scene::reregister::ReregisterError;
use vf_core::scene::{Scene, SceneFile, SweepOptions, SweepStep, TransformEntry, sweep_path};

use crate::geometry::oracle_distance;

use vf_testkit::push::PushRun;

const MM: f64 = 1e-3;

/// Two answers that must be the same agree in distance to this (m).
const SAME_M: f64 = 1e-12;

/// Calls of a warm-up (5 µm apart).
const WARM_CALLS: usize = 300;

/// Calls checked after each move (the first is the one that must notice).
const CALLS_AFTER: usize = 6;

// ---------------------------------------------------------------------------------
// Sub-segments, poses and motions.

/// One sub-segment of a capsule axis, as the pair search splits it (tool frame, m).
struct Sub {
    capsule: u16,
    index: u16,
    a_tool: Point3<f64>,
    b_tool: Point3<f64>,
    radius_m: f64,
}

/// The split of the pair search's contract: `ceil(length / sub_segment_length)` equal
/// parts per capsule.
fn sub_segments(tool: &[ToolCapsule], s: &PairSearchSettings) -> Vec<Sub> {
    let mut out = Vec::new();
    for (c, cap) in tool.iter().enumerate() {
        let len = (cap.b_tool - cap.a_tool).norm();
        let n = ((len / s.sub_segment_length_m).ceil() as usize).max(1);
        let at = |k: usize| cap.a_tool + (cap.b_tool - cap.a_tool) * (k as f64 / n as f64);
        for i in 0..n {
            out.push(Sub {
                capsule: c as u16,
                index: i as u16,
                a_tool: at(i),
                b_tool: at(i + 1),
                radius_m: cap.radius_m,
            });
        }
    }
    out
}

fn lerp_pose(a: &Pose, b: &Pose, f: f64) -> Pose {
    let t = a.translation.vector.lerp(&b.translation.vector, f);
    let r: UnitQuaternion<f64> = a.rotation.slerp(&b.rotation, f);
    Pose::from_parts(t.into(), r)
}

/// `n` poses from sweep step `i` toward step `i + 1` (0.5 mm apart: 5 µm per pose
/// for `n = 100`).
fn poses_between(steps: &[SweepStep], i: usize, n: usize) -> Vec<Pose> {
    (0..n)
        .map(|k| {
            lerp_pose(
                &steps[i].t_robot_tool,
                &steps[i + 1].t_robot_tool,
                k as f64 / n as f64,
            )
        })
        .collect()
}

/// The sweep step (with 4 steps after it) where mesh `mi` is nearest the tool; `None`
/// when it is never within the search distance along the path.
fn nearest_step(steps: &[SweepStep], mi: usize) -> Option<usize> {
    (0..steps.len().saturating_sub(4))
        .filter(|&k| steps[k].min_clearance_m[mi].is_finite())
        .min_by(|&a, &b| steps[a].min_clearance_m[mi].total_cmp(&steps[b].min_clearance_m[mi]))
}

fn translation(v: Vector3<f64>) -> Pose {
    Pose::from_parts(Translation3::from(v), UnitQuaternion::identity())
}

/// The rotation by `deg` degrees about the axis through `p` along `axis`.
fn rotation_about(p: &Point3<f64>, axis: &Unit<Vector3<f64>>, deg: f64) -> Pose {
    let r = UnitQuaternion::from_axis_angle(axis, deg.to_radians());
    Pose::from_parts(Translation3::from(p.coords - r * p.coords), r)
}

fn centre(mesh: &AnatomyMesh) -> Point3<f64> {
    let (lo, hi) = mesh.aabb();
    nalgebra::center(&lo, &hi)
}

/// Unit direction from the mesh's point nearest the tool to the tool (exact, over the
/// sub-segments at `pose`): moving the mesh along it brings the surface closer.
fn toward_tool(mesh: &AnatomyMesh, subs: &[Sub], pose: &Pose) -> Vector3<f64> {
    subs.iter()
        .filter_map(|s| mesh.closest_to_segment(&(pose * s.a_tool), &(pose * s.b_tool), 1.0))
        .min_by(|a, b| a.distance_m.total_cmp(&b.distance_m))
        .map(|c| (c.p_segment - c.p_mesh).normalize())
        .expect("the mesh is within 1 m of the tool")
}

/// The rigid motions applied to a mesh (robot frame): translations of 0.2 to 2 mm
/// (toward the tool, away from it, along the axes) and rotations of 0.1° to 90° about
/// an axis through the mesh's centre and about one 70 mm away from it.
fn motions(mesh: &AnatomyMesh, toward: &Vector3<f64>) -> Vec<(String, Pose)> {
    let mut out = Vec::new();
    for d in [0.2, 0.5, 1.0, 2.0] {
        out.push((
            format!("{d} mm toward the tool"),
            translation(toward * d * MM),
        ));
    }
    out.push(("1 mm away from the tool".into(), translation(-toward * MM)));
    for (name, dir) in [
        ("x", Vector3::x()),
        ("y", Vector3::y()),
        ("z", Vector3::z()),
    ] {
        out.push((format!("0.5 mm along {name}"), translation(dir * 0.5 * MM)));
    }
    let axis = Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
    let c = centre(mesh);
    for deg in [0.1, 1.0, 20.0, 90.0] {
        out.push((
            format!("{deg} deg about an axis through the mesh centre"),
            rotation_about(&c, &axis, deg),
        ));
    }
    let away = c + Vector3::new(0.05, 0.03, -0.04);
    for deg in [0.1, 1.0, 20.0] {
        out.push((
            format!("{deg} deg about an axis 70 mm from the mesh centre"),
            rotation_about(&away, &axis, deg),
        ));
    }
    out
}

// ---------------------------------------------------------------------------------
// Oracles.

/// Every triangle's bounding sphere (centre, radius, m), for the brute force's exact
/// skip test.
type Spheres = Vec<(Point3<f64>, f64)>;

fn spheres(mesh: &AnatomyMesh) -> Spheres {
    (0..mesh.triangle_count())
        .map(|t| {
            let v = mesh.triangle(t);
            let c = Point3::from((v[0].coords + v[1].coords + v[2].coords) / 3.0);
            let r = v.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
            (c, r)
        })
        .collect()
}

fn segment_point_distance(a: &Point3<f64>, b: &Point3<f64>, p: &Point3<f64>) -> f64 {
    let d = b - a;
    let dd = d.norm_squared();
    let t = if dd > 0.0 {
        ((p - a).dot(&d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).norm()
}

/// Brute force: the smallest parry distance over EVERY triangle of `mesh`; a triangle
/// is skipped only when its bounding sphere is already farther than the best.
fn brute_distance(
    mesh: &AnatomyMesh,
    spheres: &[(Point3<f64>, f64)],
    a: &Point3<f64>,
    b: &Point3<f64>,
) -> f64 {
    let mut best = f64::INFINITY;
    for (t, (c, r)) in spheres.iter().enumerate() {
        if segment_point_distance(a, b, c) - r > best {
            continue;
        }
        best = best.min(oracle_distance(a, b, &mesh.triangle(t)));
    }
    best
}

/// The true distance of every slot (`si * meshes + mi`) at `pose`: brute force when
/// `spheres` are given, else the exact BVH search without caches.
fn true_distances(
    meshes: &[AnatomyMesh],
    spheres: Option<&[Spheres]>,
    subs: &[Sub],
    pose: &Pose,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(subs.len() * meshes.len());
    for s in subs {
        let (a, b) = (pose * s.a_tool, pose * s.b_tool);
        for (mi, mesh) in meshes.iter().enumerate() {
            out.push(match spheres {
                Some(sp) => brute_distance(mesh, &sp[mi], &a, &b),
                None => {
                    mesh.closest_to_segment(&a, &b, f64::INFINITY)
                        .expect("finite segment")
                        .distance_m
                }
            });
        }
    }
    out
}

/// The certified tolerance of a slot at axis distance `d` (the settings' contract,
/// written out independently of the implementation).
fn tol_at(s: &PairSearchSettings, base: f64, d: f64) -> f64 {
    s.tolerance_m + s.relative_tolerance * (d - base).max(0.0)
}

/// What a check found: breaches of the contract, with the largest excess of a
/// reported distance over `d_true + tol` (m, the unsafe direction).
struct Findings {
    failures: Vec<String>,
    worst_excess_m: f64,
    answers: usize,
}

impl Default for Findings {
    fn default() -> Self {
        Self {
            failures: Vec::new(),
            worst_excess_m: f64::NEG_INFINITY,
            answers: 0,
        }
    }
}

impl Findings {
    fn fail(&mut self, msg: String) {
        if self.failures.len() < 20 {
            self.failures.push(msg);
        } else if self.failures.len() == 20 {
            self.failures.push("...".into());
        }
    }
}

/// Checks the workspace's pairs at `pose` against the true distances: every reported
/// distance within `[d_true, d_true + tol]` and realised by its triangle, every slot
/// with `d_true <= r` reported (`max_pairs` holds every slot, nothing is dropped).
#[allow(clippy::too_many_arguments)]
fn check_contract(
    case: &str,
    ws: &PairSearchWorkspace,
    meshes: &[AnatomyMesh],
    subs: &[Sub],
    s: &PairSearchSettings,
    pose: &Pose,
    truth: &[f64],
    out: &mut Findings,
) {
    let nm = meshes.len();
    if ws.dropped() != 0 {
        out.fail(format!("{case}: {} pairs dropped", ws.dropped()));
    }
    let slot_of = |p: &ContactPair| {
        let si = subs
            .iter()
            .position(|x| (x.capsule, x.index) == (p.capsule, p.sub_segment))
            .expect("sub-segment exists");
        si * nm + p.mesh as usize
    };
    let mut reported = vec![false; truth.len()];
    for p in ws.pairs() {
        out.answers += 1;
        let slot = slot_of(p);
        reported[slot] = true;
        let sub = &subs[slot / nm];
        let mesh = &meshes[p.mesh as usize];
        let base = sub.radius_m + mesh.margin_m();
        let d_true = truth[slot];
        let d = p.axis_distance_m;
        let excess = d - d_true - tol_at(s, base, d);
        out.worst_excess_m = out.worst_excess_m.max(excess);
        if d < d_true - SAME_M || excess > SAME_M {
            out.fail(format!(
                "{case}: slot {:?} mesh {}: reported {:.6} mm, true {:.6} mm (excess {:.6} mm)",
                (p.capsule, p.sub_segment),
                p.mesh,
                d / MM,
                d_true / MM,
                excess / MM
            ));
        }
        let (a, b) = (pose * sub.a_tool, pose * sub.b_tool);
        let d_tri = oracle_distance(&a, &b, &mesh.triangle(p.triangle as usize));
        if (d_tri - d).abs() > 1e-11 {
            out.fail(format!(
                "{case}: slot {:?} mesh {}: triangle {} is {:.6} mm away, reported {:.6} mm",
                (p.capsule, p.sub_segment),
                p.mesh,
                p.triangle,
                d_tri / MM,
                d / MM
            ));
        }
    }
    for (slot, &d_true) in truth.iter().enumerate() {
        let sub = &subs[slot / nm];
        let mesh = &meshes[slot % nm];
        let r = sub.radius_m + mesh.margin_m() + s.search_distance_m;
        if d_true <= r - SAME_M && !reported[slot] {
            out.fail(format!(
                "{case}: slot {:?} mesh {}: true distance {:.6} mm within the search radius, not reported",
                (sub.capsule, sub.index),
                slot % nm,
                d_true / MM
            ));
        }
    }
}

/// Pairs that must be the same answer: same slots, triangles, and distances to
/// [`SAME_M`] (only the pairs `keep` selects).
fn same_pairs(
    case: &str,
    a: &[ContactPair],
    b: &[ContactPair],
    keep: impl Fn(&ContactPair) -> bool,
    out: &mut Findings,
) {
    let a: Vec<&ContactPair> = a.iter().filter(|p| keep(p)).collect();
    let b: Vec<&ContactPair> = b.iter().filter(|p| keep(p)).collect();
    if a.len() != b.len() {
        out.fail(format!(
            "{case}: {} pairs against {} from a fresh workspace",
            a.len(),
            b.len()
        ));
        return;
    }
    for (p, q) in a.iter().zip(&b) {
        let key = |p: &ContactPair| (p.capsule, p.sub_segment, p.mesh, p.triangle);
        if key(p) != key(q) || (p.axis_distance_m - q.axis_distance_m).abs() > SAME_M {
            out.fail(format!(
                "{case}: (capsule, sub-segment, mesh, triangle) {:?} at {:.6} mm against {:?} at {:.6} mm from a fresh workspace",
                key(p),
                p.axis_distance_m / MM,
                key(q),
                q.axis_distance_m / MM
            ));
        }
    }
}

// ---------------------------------------------------------------------------------
// Warm workspaces, moved meshes.

/// The scene's settings with room for every slot (no `max_pairs` selection, so that
/// every slot is compared).
fn all_slots_settings(scene: &Scene, subs: usize) -> PairSearchSettings {
    PairSearchSettings {
        max_pairs: subs * scene.anatomy.len(),
        ..scene.pairs.clone()
    }
}

/// A workspace warmed by [`WARM_CALLS`] calls from sweep step `i0` on, and the poses
/// that follow (the tool keeps moving 5 µm per call).
fn warm_up(
    scene: &Scene,
    s: &PairSearchSettings,
    steps: &[SweepStep],
    i0: usize,
) -> (PairSearchWorkspace, Vec<Pose>) {
    let mut ws = PairSearchWorkspace::new(s, &scene.tool, &scene.anatomy).expect("workspace");
    let per_step = 100;
    let mut poses = Vec::new();
    for i in i0..i0 + WARM_CALLS / per_step + 1 {
        poses.extend(poses_between(steps, i, per_step));
    }
    let (warm, after) = poses.split_at(WARM_CALLS);
    for p in warm {
        find_pairs(&scene.anatomy, &scene.tool, s, p, &mut ws).expect("finite pose");
    }
    (ws, after[..CALLS_AFTER].to_vec())
}

/// One case: `meshes` (some moved, `moved[mi]`) queried by a copy of the warm
/// workspace along `after`; each answer against a fresh workspace built at the move and
/// against the truth (brute force at the first call, the exact BVH search after).
#[allow(clippy::too_many_arguments)]
fn run_case(
    case: &str,
    scene: &Scene,
    warm: &PairSearchWorkspace,
    meshes: &[AnatomyMesh],
    moved: &[bool],
    subs: &[Sub],
    s: &PairSearchSettings,
    after: &[Pose],
    out: &mut Findings,
) {
    let mut ws = warm.clone();
    let mut fresh = PairSearchWorkspace::new(s, &scene.tool, meshes).expect("workspace");
    let all_moved = moved.iter().all(|&m| m);
    let n_moved = moved.iter().filter(|&&m| m).count() as u64;
    let sp: Vec<Spheres> = meshes.iter().map(spheres).collect();
    for (k, pose) in after.iter().enumerate() {
        let case = format!("{case}, call {k} after the move");
        find_pairs(meshes, &scene.tool, s, pose, &mut ws).expect("finite pose");
        find_pairs(meshes, &scene.tool, s, pose, &mut fresh).expect("finite pose");
        let expect_invalidations = if k == 0 { n_moved } else { 0 };
        if ws.stats().invalidations != expect_invalidations {
            out.fail(format!(
                "{case}: {} meshes invalidated, expected {expect_invalidations}",
                ws.stats().invalidations
            ));
        }
        // The moved meshes' slots were all searched afresh at the first call, as in
        // the fresh workspace; with every mesh moved the two stay identical.
        if k == 0 || all_moved {
            same_pairs(
                &case,
                ws.pairs(),
                fresh.pairs(),
                |p| moved[p.mesh as usize],
                out,
            );
        }
        let truth = true_distances(meshes, (k == 0).then_some(sp.as_slice()), subs, pose);
        check_contract(&case, &ws, meshes, subs, s, pose, &truth, out);
    }
}

/// Every motion of [`motions`] applied to each mesh alone (and, with several meshes,
/// to all meshes at once, the motions of the first) under a warm workspace.
fn moved_meshes_are_searched_afresh(scene: &Scene, label: &str) {
    let subs = sub_segments(&scene.tool, &scene.pairs);
    let s = all_slots_settings(scene, subs.len());
    let nm = scene.anatomy.len();
    let steps = sweep_path(scene, &SweepOptions::default()).expect("sweep");
    let mut out = Findings::default();
    let mut cases = 0;
    let mut moved_pairs = 0;
    for mi in 0..nm {
        let name = scene.anatomy[mi].name();
        let i0 = match nearest_step(&steps, mi) {
            Some(i) => i,
            None => {
                assert!(mi > 0, "{label}: the first mesh must come near the tool");
                println!(
                    "{label}: `{name}` is never within the search distance along the path; its moves are checked where the first mesh is nearest"
                );
                nearest_step(&steps, 0).expect("the first mesh comes near")
            }
        };
        let (warm, after) = warm_up(scene, &s, &steps, i0);
        assert!(
            warm.stats().cache_hits as usize * 10 >= subs.len() * nm * 8,
            "{label}: the warm-up must end with most slots cached ({:?})",
            warm.stats()
        );
        let toward = toward_tool(&scene.anatomy[mi], &subs, &after[0]);
        for (motion, t) in motions(&scene.anatomy[mi], &toward) {
            let moved_mesh = scene.anatomy[mi].transformed(&t).expect("rigid motion");
            let meshes: Vec<AnatomyMesh> = (0..nm)
                .map(|j| {
                    if j == mi {
                        moved_mesh.clone()
                    } else {
                        scene.anatomy[j].clone()
                    }
                })
                .collect();
            let moved: Vec<bool> = (0..nm).map(|j| j == mi).collect();
            let case = format!("{label}: `{name}` moved {motion}");
            let before = out.answers;
            run_case(
                &case, scene, &warm, &meshes, &moved, &subs, &s, &after, &mut out,
            );
            moved_pairs += out.answers - before;
            cases += 1;
            if mi == 0 && nm > 1 {
                let all: Vec<AnatomyMesh> = (0..nm)
                    .map(|j| {
                        if j == 0 {
                            moved_mesh.clone()
                        } else {
                            scene.anatomy[j].transformed(&t).expect("rigid motion")
                        }
                    })
                    .collect();
                let case = format!("{label}: every mesh moved {motion}");
                run_case(
                    &case,
                    scene,
                    &warm,
                    &all,
                    &vec![true; nm],
                    &subs,
                    &s,
                    &after,
                    &mut out,
                );
                cases += 1;
            }
        }
    }
    println!(
        "{label}: {cases} cases, {} answers checked, largest excess over the certified bound {:.3e} mm",
        out.answers,
        out.worst_excess_m / MM
    );
    assert!(moved_pairs > 0, "{label}: the cases must report pairs");
    assert!(
        out.failures.is_empty(),
        "{label}: {} stale or wrong answers (largest excess {:.4} mm):\n{}",
        out.failures.len(),
        out.worst_excess_m / MM,
        out.failures.join("\n")
    );
}

/// Bundled scene. Before the generation stamps (the workspace compared triangle counts
/// only), this test failed, measured once: 331 failed checks over the 15 motions; a
/// reported distance 0.45 mm above the certified bound after a 2 mm translation toward
/// the tool (0.16 mm after 1 deg about an axis 70 mm away, 3.4 mm after 20 deg), and
/// slots within the search radius not reported at all (0.5 mm along y, 1 and 2 mm
/// toward the tool): the unsafe direction.
#[test]
fn warm_workspace_answers_moved_meshes_like_a_fresh_one_bundled() {
    let scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    moved_meshes_are_searched_afresh(&scene, "bundled");
}

/// TRIDENT (bone, carotids, optic nerves). Before the generation stamps, measured
/// once: 641 failed checks over the 60 cases; for the bone, reported distances above
/// the certified bound by 0.23 mm after 0.5 mm toward the tool, 0.21 mm after 1 mm,
/// 0.93 mm after 2 mm, 0.11 mm after 1 mm away, 0.09 mm after 0.1 deg about an axis
/// 70 mm away, 3.8 mm after 20 deg (the testers' report: up to 0.32 mm).
#[test]
fn warm_workspace_answers_moved_meshes_like_a_fresh_one_trident() {
    let Some(scene) = crate::trident_scene() else {
        return;
    };
    moved_meshes_are_searched_afresh(&scene, "TRIDENT");
}

// ---------------------------------------------------------------------------------
// The controller.

fn controller(scene: &Scene) -> Controller {
    Controller::new(scene, ControllerOptions::default()).expect("controller")
}

/// Runs the closed-loop push protocol (`vf_testkit::push`, the ideal robot) from
/// `home_q` for `cycles` cycles, and on until the last report has pairs (the tool near
/// a wall); returns the controller and `q`.
fn run_closed_loop(
    scene: &Scene,
    ctl: Controller,
    cycles: usize,
) -> (Controller, vf_core::robot::JointVector) {
    let mut run = PushRun::with_controller(scene, ctl);
    let mut k = 0;
    while k < cycles || run.controller().report().pair_count == 0 {
        assert!(k < cycles + 5000, "the closed loop never came near a wall");
        run.step(scene);
        k += 1;
    }
    let q = *run.q();
    (run.into_controller(), q)
}

/// The operator's input of the compared step: 2 N along the path tangent of the
/// last report (tool frame).
fn push_input(scene: &Scene, q: &vf_core::robot::JointVector, last: &StepReport) -> OperatorInput {
    let mut kin = KinematicsWorkspace::new(&scene.robot);
    scene
        .robot
        .forward_kinematics(&mut kin, q)
        .expect("finite q");
    let tangent = last.path.map(|p| p.tangent).unwrap_or_else(Vector3::x);
    OperatorInput::HandsOn {
        force_tool_n: kin.tool_pose().rotation.inverse() * (tangent * 2.0),
    }
}

fn warm_controller_sees_moved_meshes(mut scene: Scene, label: &str) {
    let original = scene.anatomy.clone();
    let mut out = Findings::default();
    let motions = |scene: &Scene, report: &StepReport| {
        let nearest = report
            .pairs()
            .iter()
            .min_by(|a, b| a.slack_m.total_cmp(&b.slack_m))
            .expect("the warm-up ends near a wall");
        let n = nearest.normal_robot;
        let axis = Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8));
        vec![
            ("0.3 mm toward the tool", translation(n * 0.3 * MM)),
            ("1 mm toward the tool", translation(n * MM)),
            ("0.5 mm along x", translation(Vector3::x() * 0.5 * MM)),
            (
                "1 deg about the first mesh's centre",
                rotation_about(&centre(&scene.anatomy[0]), &axis, 1.0),
            ),
        ]
    };
    let (ctl, _) = run_closed_loop(&scene, controller(&scene), 300);
    let list = motions(&scene, ctl.report());
    for (name, t) in list {
        scene.anatomy = original.clone(); // the same generations as at load
        let (mut ctl, q) = run_closed_loop(&scene, controller(&scene), 300);
        let input = push_input(&scene, &q, ctl.report());
        scene.anatomy = original
            .iter()
            .map(|m| m.transformed(&t).expect("rigid motion"))
            .collect();
        let warm = ctl.step(&scene, &q, &input).clone();
        let fresh = controller(&scene).step(&scene, &q, &input).clone();
        if name.contains("toward") {
            assert!(
                fresh.pair_count > 0,
                "{label} {name}: the compared step has pairs"
            );
        }
        let case = format!("{label}: controller, meshes moved {name}");
        same_pairs(&case, warm.pairs(), fresh.pairs(), |_| true, &mut out);
    }
    assert!(
        out.failures.is_empty(),
        "{label}: the warm controller answered from stale caches:\n{}",
        out.failures.join("\n")
    );
}

/// Before the generation stamps, measured once: after 0.3 mm toward the tool the warm
/// controller's first pair was triangle 3149 at 3.7096 mm where a fresh controller
/// found triangle 3349 at 3.6910 mm (19 µm closer); after 1 mm it reported 3 pairs
/// instead of 5. On TRIDENT, after 1 deg about the bone's centre, 0 pairs instead of 1.
#[test]
fn warm_controller_after_the_meshes_moved_equals_a_fresh_one_bundled() {
    let scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    warm_controller_sees_moved_meshes(scene, "bundled");
}

#[test]
fn warm_controller_after_the_meshes_moved_equals_a_fresh_one_trident() {
    let Some(scene) = crate::trident_scene() else {
        return;
    };
    warm_controller_sees_moved_meshes(scene, "TRIDENT");
}

// ---------------------------------------------------------------------------------
// Re-registration mid-run.

/// The scene file `rel` loaded with `[registration.transform]` = `t_robot_ct` (written
/// as a rotation matrix and a translation in the file's unit).
fn scene_with_transform(path: &std::path::Path, t_robot_ct: &Pose) -> Scene {
    let text = std::fs::read_to_string(path).expect("read the scene");
    let mut file: SceneFile = toml::from_str(&text).expect("parse the scene");
    let unit = file.unit.to_metres();
    let m = t_robot_ct.rotation.to_rotation_matrix().into_inner();
    let tr = t_robot_ct.translation.vector / unit;
    file.registration.fiducials = None;
    file.registration.transform = Some(TransformEntry {
        rpy_deg: None,
        rotation: Some([
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ]),
        translation: [tr.x, tr.y, tr.z],
    });
    Scene::from_file(file, path).expect("the re-registered scene loads")
}

fn generations(scene: &Scene) -> Vec<u64> {
    scene
        .anatomy
        .iter()
        .map(AnatomyMesh::generation)
        .chain([scene.path.generation()])
        .collect()
}

/// Closed loop for 300 cycles, re-registration (0.8 mm and 0.5° about an axis through
/// the entry point, a typical correction), then the next step: its pairs and path
/// projection must be those of a fresh controller on the scene loaded with the new
/// transform.
fn reregister_mid_run(path: &std::path::Path, label: &str) {
    let mut scene = Scene::load(path).expect("scene");
    let (mut ctl, q) = run_closed_loop(&scene, controller(&scene), 300);
    let input = push_input(&scene, &q, ctl.report());
    let entry = scene.entry_robot.expect("the scene has an entry point");
    let axis = Unit::new_normalize(Vector3::new(0.2, 0.9, -0.4));
    let correction =
        translation(Vector3::new(0.5, -0.4, 0.48) * MM) * rotation_about(&entry, &axis, 0.5);
    let fresh_scene = scene_with_transform(path, &(correction * scene.t_robot_ct));
    let before = generations(&scene);
    let path_points_ct = scene.path_points_ct.clone();
    scene
        .reregister(fresh_scene.t_robot_ct)
        .expect("a rigid pose");
    // The scene: new stamps everywhere, the fit dropped, CT data unchanged, the
    // robot-frame geometry that of the fresh load.
    let after = generations(&scene);
    assert!(
        before.iter().zip(&after).all(|(a, b)| a != b),
        "{label}: new stamps"
    );
    assert!(scene.registration.is_none());
    assert_eq!(scene.path_points_ct, path_points_ct);
    assert!(
        (scene.t_robot_ct.to_homogeneous() - fresh_scene.t_robot_ct.to_homogeneous()).norm()
            < 1e-15
    );
    let e = fresh_scene.entry_robot.expect("entry");
    assert!((scene.entry_robot.expect("entry") - e).norm() < 1e-12);
    for (a, b) in scene.anatomy.iter().zip(&fresh_scene.anatomy) {
        assert_eq!(a.triangle_count(), b.triangle_count());
        let worst = a
            .vertices()
            .iter()
            .zip(b.vertices())
            .map(|(p, q)| (p - q).norm())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-12,
            "{label}: `{}` vertices off by {worst} m",
            a.name()
        );
    }
    // The next step against a fresh controller on the fresh load.
    let warm = ctl.step(&scene, &q, &input).clone();
    let fresh = controller(&fresh_scene)
        .step(&fresh_scene, &q, &input)
        .clone();
    assert!(fresh.pair_count > 0, "{label}: the compared step has pairs");
    let mut out = Findings::default();
    same_pairs(
        &format!("{label}: after re-registration"),
        warm.pairs(),
        fresh.pairs(),
        |_| true,
        &mut out,
    );
    assert!(out.failures.is_empty(), "{}", out.failures.join("\n"));
    for (p, f) in warm.pairs().iter().zip(fresh.pairs()) {
        assert!((p.p_surface_robot - f.p_surface_robot).norm() < 1e-12);
        assert!((p.normal_robot - f.normal_robot).norm() < 1e-9);
    }
    let (pw, pf) = (
        warm.path.expect("projection"),
        fresh.path.expect("projection"),
    );
    assert!(
        pw.relocked && pf.relocked,
        "{label}: a moved path is searched globally"
    );
    assert!(
        (pw.u - pf.u).abs() < 1e-9,
        "{label}: u {} vs {}",
        pw.u,
        pf.u
    );
    assert!((pw.point - pf.point).norm() < 1e-10);
    assert!((pw.distance_m - pf.distance_m).abs() < 1e-10);
    assert!((pw.tangent - pf.tangent).norm() < 1e-9);
}

/// Before the generation stamps, measured once: the step after the re-registration
/// reported triangle 3149 at 3.7336 mm where the fresh load gives triangle 3150 at
/// 3.7316 mm (on TRIDENT: 15527 at 5.0089 mm against 16811 at 4.9666 mm, 42 µm).
#[test]
fn reregistered_mid_run_equals_a_fresh_load_bundled() {
    reregister_mid_run(&crate::bundled_scene(), "bundled");
}

#[test]
fn reregistered_mid_run_equals_a_fresh_load_trident() {
    if crate::trident_dir().is_none() {
        return;
    }
    reregister_mid_run(
        &crate::repo_root().join("assets/scenes/trident.toml"),
        "TRIDENT",
    );
}

// ---------------------------------------------------------------------------------
// The building blocks.

/// A 4 x 4 grid of squares (32 triangles) on z = 0, 4 cm across (m).
fn small_raw() -> RawMesh {
    let mut vertices = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            vertices.push([0.01 * i as f64 - 0.02, 0.01 * j as f64 - 0.02, 0.0]);
        }
    }
    let mut triangles = Vec::new();
    for i in 0..4u32 {
        for j in 0..4u32 {
            let v = |a: u32, b: u32| a * 5 + b;
            triangles.push([v(i, j), v(i + 1, j), v(i + 1, j + 1)]);
            triangles.push([v(i, j), v(i + 1, j + 1), v(i, j + 1)]);
        }
    }
    RawMesh {
        vertices,
        triangles,
    }
}

#[test]
fn mesh_generations_are_unique_kept_by_clone_and_renewed_by_transformed() {
    let raw = small_raw();
    let a =
        AnatomyMesh::from_raw("a", "inline", &raw, 1.0, &Pose::identity(), 0.001).expect("mesh");
    let b =
        AnatomyMesh::from_raw("a", "inline", &raw, 1.0, &Pose::identity(), 0.001).expect("mesh");
    assert_ne!(a.generation(), b.generation());
    assert_eq!(a.clone().generation(), a.generation());
    let t = Pose::from_parts(
        Translation3::new(0.003, -0.002, 0.001),
        UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
    );
    let m = a.transformed(&t).expect("rigid");
    assert_ne!(m.generation(), a.generation());
    assert_eq!(m.triangles(), a.triangles());
    assert_eq!(
        (m.name(), m.source(), m.margin_m()),
        (a.name(), a.source(), a.margin_m())
    );
    for (p, q) in m.vertices().iter().zip(a.vertices()) {
        assert!((p - t * q).norm() < 1e-17);
    }
    // The moved mesh's queries are those of its triangles (brute force).
    let direct = AnatomyMesh::from_raw("d", "inline", &raw, 1.0, &t, 0.001).expect("mesh");
    let sp = spheres(&direct);
    for k in 0..20 {
        let f = k as f64 / 19.0;
        let (pa, pb) = (
            Point3::new(-0.03 + 0.06 * f, 0.01, 0.004 - 0.01 * f),
            Point3::new(0.01, -0.02 + 0.03 * f, 0.006),
        );
        let got = m.closest_to_segment(&pa, &pb, 1.0).expect("within 1 m");
        let want = brute_distance(&direct, &sp, &pa, &pb);
        assert!(
            (got.distance_m - want).abs() < 1e-12,
            "{} vs {want}",
            got.distance_m
        );
    }
}

#[test]
fn transformed_refuses_a_pose_that_is_not_rigid() {
    let a = AnatomyMesh::from_raw("a", "inline", &small_raw(), 1.0, &Pose::identity(), 0.0)
        .expect("mesh");
    let mut nan = Pose::identity();
    nan.translation.vector.y = f64::NAN;
    let scaled = Pose::from_parts(
        Translation3::identity(),
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(1.01, 0.0, 0.0, 0.0)),
    );
    for (t, what) in [(nan, "non-finite"), (scaled, "scaling")] {
        match a.transformed(&t) {
            Err(MeshBuildError::InvalidParameter {
                parameter, name, ..
            }) => {
                assert_eq!((parameter, name.as_str()), ("t", "a"), "{what}");
            }
            other => panic!("{what}: {other:?}"),
        }
    }
}

/// The pair search with a REPLACED mesh (another triangle count, another generation)
/// searches it afresh instead of refusing: the buffers do not depend on the mesh.
/// (Before the stamps: `WorkspaceMismatch`, from the triangle count.)
#[test]
fn a_replaced_mesh_is_searched_afresh_not_refused() {
    let raw = small_raw();
    let floor =
        AnatomyMesh::from_raw("f", "inline", &raw, 1.0, &Pose::identity(), 0.001).expect("mesh");
    let tool = [ToolCapsule {
        a_tool: Point3::origin(),
        b_tool: Point3::new(0.0, 0.0, -0.02),
        radius_m: 0.001,
    }];
    let s = PairSearchSettings::default();
    let pose = Pose::from_parts(
        Translation3::new(0.0, 0.0, 0.003),
        UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0),
    );
    let mut ws = PairSearchWorkspace::new(&s, &tool, std::slice::from_ref(&floor)).expect("ws");
    for _ in 0..5 {
        find_pairs(std::slice::from_ref(&floor), &tool, &s, &pose, &mut ws).expect("pose");
    }
    assert_eq!(ws.stats().rebuilds, 0, "at rest: served from the caches");
    // The floor 1 mm higher, half of it: 16 triangles.
    let half = RawMesh {
        vertices: raw.vertices.clone(),
        triangles: raw.triangles[..16].to_vec(),
    };
    let up = translation(Vector3::new(0.0, 0.0, 0.001));
    let other = AnatomyMesh::from_raw("f", "inline", &half, 1.0, &up, 0.001).expect("mesh");
    let n = find_pairs(std::slice::from_ref(&other), &tool, &s, &pose, &mut ws).expect("pose");
    assert_eq!(ws.stats().invalidations, 1);
    let mut fresh = PairSearchWorkspace::new(&s, &tool, std::slice::from_ref(&other)).expect("ws");
    find_pairs(std::slice::from_ref(&other), &tool, &s, &pose, &mut fresh).expect("pose");
    assert!(n > 0);
    assert_eq!(ws.pairs(), fresh.pairs());
    for p in ws.pairs() {
        assert!((p.axis_distance_m - 0.002).abs() < 1e-12, "{p:?}");
    }
    // The same mesh again (a clone: same generation) is served from the caches.
    let again = other.clone();
    find_pairs(std::slice::from_ref(&again), &tool, &s, &pose, &mut ws).expect("pose");
    assert_eq!((ws.stats().invalidations, ws.stats().rebuilds), (0, 0));
}

#[test]
fn reregister_refuses_bad_poses_and_leaves_the_scene_unchanged() {
    let mut scene = Scene::load(crate::bundled_scene()).expect("bundled scene");
    let before = generations(&scene);
    let t0 = scene.t_robot_ct;
    let mut nan = t0;
    nan.translation.vector.z = f64::INFINITY;
    assert!(matches!(
        scene.reregister(nan),
        Err(ReregisterError::NonFinitePose {
            component: "translation[2]",
            ..
        })
    ));
    let q = t0.rotation.into_inner() * 1.001;
    let scaled = Pose::from_parts(t0.translation, UnitQuaternion::new_unchecked(q));
    assert!(matches!(
        scene.reregister(scaled),
        Err(ReregisterError::NotOrthonormal { error }) if error > 1e-3
    ));
    let far = translation(Vector3::new(10.0, 0.0, 0.0)) * t0;
    let e = scene.reregister(far).expect_err("10 m away");
    assert!(
        matches!(&e, ReregisterError::AnatomyTooFar { mesh, distance_m, .. } if mesh == "cavity_wall" && *distance_m > 5.0),
        "{e}"
    );
    assert!(e.to_string().contains("cavity_wall"), "{e}");
    assert_eq!(generations(&scene), before, "refused: nothing rebuilt");
    assert_eq!(scene.t_robot_ct, t0);
    assert!(scene.registration.is_some(), "refused: the fit is kept");
}
