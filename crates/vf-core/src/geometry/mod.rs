//! Anatomy meshes, their BVH, and the tool-shaft closest-point pairs (paper section
//! II.B "Tool shaft boundary constraints"; the pairs feed eq. 7).
//!
//! * [`AnatomyMesh`]: an immutable triangle surface in the ROBOT frame, metres, built
//!   from a [`crate::mesh_io::RawMesh`] with a unit scale, the file-to-robot pose and
//!   a safety margin; it owns its BVH.
//! * [`ToolCapsule`]: one tool cylinder (axis segment in the TOOL frame + radius).
//! * [`find_pairs`]: per control cycle, for every sub-segment of every capsule axis
//!   and every mesh, the EXACT closest pair between the sub-segment and the mesh's
//!   triangles, when the clearance is within mesh margin + search distance; at most
//!   `max_pairs` are kept (smallest slack first). The output [`ContactPair`] carries
//!   `P_k`, `P_b` and `n_b` of eq. 7. Allocation-free on a [`PairSearchWorkspace`].
//!
//! Distances are between sub-SEGMENTS and triangles, not between sampled points and
//! triangles: a ridge between two samples cannot be missed.
//!
//! # The BVH
//!
//! Our own (parry's traversal stack can spill to the heap): a binary tree of leaves of
//! at most 4 triangles, split at the median along the principal axis of the
//! centroids (a covariance-tree style split), so the depth is ≤ log2(n) + 1 and the
//! traversal stack is a fixed array of 64 entries. Nodes hold an f32 bounding sphere
//! and an f32 surface-aligned slab (along the mean normal or the smallest covariance
//! eigenvector, whichever is thinner), both rounded outward so the lower bound stays
//! conservative; all triangle math is f64. Traversal is nearest-child-first with
//! pruning `lower_bound > best`.
//!
//! # Temporal coherence
//!
//! Each (sub-segment, mesh) slot caches a list of candidate BVH leaves with a certificate
//! ("every other triangle was at least `d_cut` away"), valid while the sub-segment
//! moves less than a threshold; the distance being 1-Lipschitz in the endpoint
//! displacement keeps the answer exact. The argument is in the docs of the
//! `pairs` source file and in `docs/geometry.md`.
//!
//! # Decisions
//!
//! * **Caches notice a moved or replaced mesh through generation stamps.** Every
//!   [`AnatomyMesh`] carries a process-unique [`AnatomyMesh::generation`], drawn from one
//!   global counter at each construction ([`AnatomyMesh::from_raw`],
//!   [`AnatomyMesh::transformed`]) and kept by `Clone` (same geometry). A
//!   [`PairSearchWorkspace`] records the generation of each mesh whose slots it cached;
//!   [`find_pairs`] compares them and, for a mesh whose generation differs, drops exactly
//!   that mesh's slots (every sub-segment) and searches them afresh
//!   ([`PairSearchStats::invalidations`]). Only structural differences (another number of
//!   meshes, other capsules, another sub-segment length) are a
//!   [`PairSearchError::WorkspaceMismatch`]; a different triangle count is not, since no
//!   buffer depends on it. Why: a workspace warmed on a mesh and then given the same mesh
//!   moved by 0.2-2 mm answered from certificates about the old geometry when it
//!   compared triangle counts only: distances above the certified bound (the unsafe
//!   direction) by 0.23 mm after a 0.5 mm move of TRIDENT's bone toward the tool,
//!   0.93 mm after 2 mm, and pairs within the search radius not reported. Run-time
//!   re-registration ([`crate::scene::Scene::reregister`]) moves every mesh.
//! * **Every consumer checks the stamps, rather than the controller owning the scene.**
//!   The controller keeps taking `&Scene` each cycle, so the daemon can own the scene and
//!   swap or re-register it between cycles; the check is in [`find_pairs`] itself, so
//!   every user of a workspace is protected, not only the controller: its two workspaces,
//!   the simulator's ground truth, the scene report, the sweep, the benches. The path
//!   tracker does the same with [`crate::path::BSplinePath::generation`]. Cost: one
//!   integer compare per mesh per call, no allocation; it replaced the triangle-count
//!   compare, and callgrind counts 0.7-0.9 % fewer instructions per call than before,
//!   i.e. no measurable cost (`docs/geometry.md`).
//! * **Stamps, not content.** Comparing vertices would cost as much as the search the
//!   cache saves; a hash of the content would need to be computed at each call or
//!   trusted. Two meshes built from the same file get two stamps, which costs one extra
//!   search, never a stale answer.
//!
//! ```
//! use nalgebra::Point3;
//! use vf_core::Pose;
//! use vf_core::geometry::{AnatomyMesh, PairSearchSettings, PairSearchWorkspace, ToolCapsule, find_pairs};
//! use vf_core::mesh_io::RawMesh;
//!
//! // A 10 cm square floor at z = 0 (metres), margin 1 mm.
//! let raw = RawMesh {
//!     vertices: vec![[-0.05, -0.05, 0.0], [0.05, -0.05, 0.0], [0.05, 0.05, 0.0], [-0.05, 0.05, 0.0]],
//!     triangles: vec![[0, 1, 2], [0, 2, 3]],
//! };
//! let floor = AnatomyMesh::from_raw("floor", "inline", &raw, 1.0, &Pose::identity(), 0.001).unwrap();
//! let tool = [ToolCapsule { a_tool: Point3::origin(), b_tool: Point3::new(0.0, 0.0, -0.02), radius_m: 0.001 }];
//! let settings = PairSearchSettings::default();
//! let meshes = [floor];
//! let mut ws = PairSearchWorkspace::new(&settings, &tool, &meshes).unwrap();
//! // Tool lying 3 mm above the floor, axis along x.
//! let pose = Pose::new(nalgebra::Vector3::new(0.0, 0.0, 0.003), nalgebra::Vector3::new(0.0, std::f64::consts::FRAC_PI_2, 0.0));
//! let n = find_pairs(&meshes, &tool, &settings, &pose, &mut ws).unwrap();
//! assert_eq!(n, 4); // 4 sub-segments of 5 mm, each 3 mm from the floor
//! let p = ws.pairs()[0];
//! assert!((p.clearance_m - 0.002).abs() < 1e-12 && (p.normal_robot.z - 1.0).abs() < 1e-12);
//! ```

mod bvh;
mod kernel;
mod mesh;
mod pairs;

pub use mesh::{AnatomyMesh, MeshBuildError, PointMeshClosest, SegmentMeshClosest};
pub(crate) use mesh::{RigidPoseError, checked_rigid};
pub use pairs::{
    ContactPair, DEFAULT_RELATIVE_TOLERANCE, DEFAULT_TOLERANCE_M, PairSearchCoherence,
    PairSearchError, PairSearchSettings, PairSearchSetupError, PairSearchStats,
    PairSearchWorkspace, ToolCapsule, find_pairs,
};
