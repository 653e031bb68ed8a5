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
