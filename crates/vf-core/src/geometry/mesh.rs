//! [`AnatomyMesh`]: an immutable anatomy surface in the robot frame with its BVH.

use nalgebra::{Point3, Vector3};

use super::bvh::{Bvh, SegQuery, TraversalStats, Visitor};
use super::kernel::{TriData, plane_lower_bound, segment_triangle};
use crate::mesh_io::RawMesh;

type V = Vector3<f64>;

/// Why an [`AnatomyMesh`] could not be built. Every variant names the mesh (`name`)
/// and the file or other origin it came from (`source_name`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshBuildError {
    /// No triangle is left after dropping the degenerate ones.
    #[error(
        "mesh {name} ({source_name}): no non-degenerate triangle ({dropped} degenerate dropped)"
    )]
    Empty {
        /// Mesh name.
        name: String,
        /// Origin (file path).
        source_name: String,
        /// How many degenerate triangles were dropped.
        dropped: usize,
    },
    /// A vertex is NaN or infinite, in the [`RawMesh`] or after scaling and
    /// transforming. (The file loaders of [`crate::mesh_io`] already refuse non-finite
    /// coordinates, naming the vertex by its index and line in the file; from a loaded
    /// file this error means the scale or the placement overflowed.)
    #[error(
        "mesh {name} ({source_name}): vertex {vertex} of the raw mesh{} is not finite after scaling and placement: read as ({}, {}, {})",
        match first_triangle { Some(t) => format!(" (first used by triangle {t})"), None => String::new() },
        raw_position[0], raw_position[1], raw_position[2]
    )]
    NonFiniteVertex {
        /// Mesh name.
        name: String,
        /// Origin (file path).
        source_name: String,
        /// Zero-based index in [`RawMesh::vertices`]: the file's own numbering for OBJ
        /// and PLY; for STL, whose loader merges repeated vertices, the index among
        /// the distinct vertices (see `first_triangle`).
        vertex: usize,
        /// The first raw triangle that uses the vertex, if any: for an STL file, the
        /// facet index in the file.
        first_triangle: Option<usize>,
        /// The vertex as given (file units, file frame).
        raw_position: [f64; 3],
    },
    /// A triangle refers to a vertex that does not exist.
    #[error(
        "mesh {name} ({source_name}): triangle {triangle} refers to vertex {index} of {vertex_count}"
    )]
    IndexOutOfRange {
        /// Mesh name.
        name: String,
        /// Origin (file path).
        source_name: String,
        /// Zero-based triangle index in the raw mesh.
        triangle: usize,
        /// The offending index.
        index: u32,
        /// Number of vertices.
        vertex_count: usize,
    },
    /// A build parameter is out of range.
    #[error("mesh {name} ({source_name}): {parameter} = {value} is invalid: {requirement}")]
    InvalidParameter {
        /// Mesh name.
        name: String,
        /// Origin (file path).
        source_name: String,
        /// Which parameter (`scale_to_m`, `margin_m`, `t_robot_file`).
        parameter: &'static str,
        /// Its value (for the pose: the first non-finite component).
        value: f64,
        /// What it must satisfy.
        requirement: &'static str,
    },
}

/// Why a pose is not a usable rigid transform ([`checked_rigid`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) enum RigidPoseError {
    /// A component is NaN or infinite: `component` names it (`translation[i]`,
    /// `rotation.i|j|k|w` for the quaternion).
    NonFinite { component: &'static str, value: f64 },
    /// The rotation, as a matrix, has `|R^T R - I|` (Frobenius) = `error` at or above
    /// [`crate::scene::ROTATION_ORTHONORMAL_TOLERANCE`] (a quaternion far from unit
    /// length, which would scale as well as rotate).
    NotOrthonormal { error: f64 },
}

/// `t` checked as a rigid transform: finite, its rotation orthonormal within
/// [`crate::scene::ROTATION_ORTHONORMAL_TOLERANCE`] (the scene file's bound for a
/// rotation matrix), and returned with its quaternion renormalised, so that applying it
/// is exactly a rotation (a `UnitQuaternion` built unchecked may be off unit length).
pub(crate) fn checked_rigid(t: &crate::Pose) -> Result<crate::Pose, RigidPoseError> {
    const TRANSLATION: [&str; 3] = ["translation[0]", "translation[1]", "translation[2]"];
    const ROTATION: [&str; 4] = ["rotation.i", "rotation.j", "rotation.k", "rotation.w"];
    let tr = t.translation.vector;
    if let Some(i) = (0..3).find(|&i| !tr[i].is_finite()) {
        return Err(RigidPoseError::NonFinite {
            component: TRANSLATION[i],
            value: tr[i],
        });
    }
    let q = t.rotation.into_inner();
    if let Some(i) = (0..4).find(|&i| !q.coords[i].is_finite()) {
        return Err(RigidPoseError::NonFinite {
            component: ROTATION[i],
            value: q.coords[i],
        });
    }
    let m = t.rotation.to_rotation_matrix().into_inner();
    let error = (m.transpose() * m - nalgebra::Matrix3::identity()).norm();
    // Finite here (every component is), so `>=` also refuses nothing it should accept.
    if error >= crate::scene::ROTATION_ORTHONORMAL_TOLERANCE {
        return Err(RigidPoseError::NotOrthonormal { error });
    }
    Ok(crate::Pose::from_parts(
        t.translation,
        nalgebra::UnitQuaternion::new_normalize(q),
    ))
}

/// The closest pair between a segment and an [`AnatomyMesh`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentMeshClosest {
    /// Triangle index in the mesh (as in [`AnatomyMesh::triangle`]).
    pub triangle: u32,
    /// Closest point on the segment (robot frame, m).
    pub p_segment: Point3<f64>,
    /// Closest point on the mesh (robot frame, m).
    pub p_mesh: Point3<f64>,
    /// Distance between the two (m).
    pub distance_m: f64,
}

/// The closest point of an [`AnatomyMesh`] to a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMeshClosest {
    /// Triangle index in the mesh.
    pub triangle: u32,
    /// Closest point on the mesh (robot frame, m).
    pub p_mesh: Point3<f64>,
    /// Distance (m).
    pub distance_m: f64,
}

/// An anatomy surface: immutable, vertices in the ROBOT frame in metres, owning its
/// BVH (see the module docs of [`crate::geometry`]). Degenerate triangles of the
/// source are dropped at build and counted ([`AnatomyMesh::dropped_degenerate`]).
///
/// Every construction ([`AnatomyMesh::from_raw`], [`AnatomyMesh::transformed`]) draws
/// a new process-unique [`AnatomyMesh::generation`]; a `Clone` keeps it (same
/// geometry). The pair search's caches are keyed on it, so a moved or replaced mesh is
/// never answered from a stale cache.
#[derive(Clone, Debug)]
pub struct AnatomyMesh {
    generation: u64,
    name: String,
    source: String,
    margin_m: f64,
    vertices: Vec<Point3<f64>>,
    triangles: Vec<[u32; 3]>,
    dropped: usize,
    aabb: (Point3<f64>, Point3<f64>),
    pub(crate) bvh: Bvh,
}

/// Best-only visitor for the one-shot queries.
pub(crate) struct BestVisitor<'a> {
    pub tris: &'a [TriData],
    pub q: SegQuery,
    pub best_d: f64,
    pub best: Option<(u32, f64, V)>, // (leaf index, s, q)
    pub tested: u64,
}

impl Visitor for BestVisitor<'_> {
    #[inline]
    fn prune(&self) -> f64 {
        self.best_d
    }
    #[inline]
    fn triangle(&mut self, k: u32) {
        let t = &self.tris[k as usize];
        if plane_lower_bound(&self.q.a, &self.q.d, t) > self.best_d {
            return;
        }
        self.tested += 1;
        let r = segment_triangle(&self.q.a, &self.q.d, self.q.dd, t);
        let d = r.d2.sqrt();
        if d < self.best_d || (self.best.is_none() && d <= self.best_d) {
            self.best_d = d;
            self.best = Some((k, r.s, r.q));
        }
    }
}

impl AnatomyMesh {
    /// Builds a mesh from a file's [`RawMesh`]: each vertex `p` (file units) becomes
    /// `t_robot_file * (scale_to_m * p)` (robot frame, m). `scale_to_m` converts file
    /// units to metres (0.001 for millimetres). `margin_m` (m, ≥ 0) is the safety
    /// margin the pair search subtracts from the clearance (`slack_m`). Triangles with
    /// a repeated index or zero area (after the transform, in f64) are dropped and
    /// counted. `name` and `source` (the file path) appear in errors.
    pub fn from_raw(
        name: &str,
        source: &str,
        raw: &RawMesh,
        scale_to_m: f64,
        t_robot_file: &crate::Pose,
        margin_m: f64,
    ) -> Result<Self, MeshBuildError> {
        let err_param = |parameter, value, requirement| MeshBuildError::InvalidParameter {
            name: name.to_string(),
            source_name: source.to_string(),
            parameter,
            value,
            requirement,
        };
        if !(scale_to_m.is_finite() && scale_to_m > 0.0) {
            return Err(err_param("scale_to_m", scale_to_m, "finite and > 0"));
        }
        if !(margin_m.is_finite() && margin_m >= 0.0) {
            return Err(err_param("margin_m", margin_m, "finite and >= 0"));
        }
        let h = t_robot_file.to_homogeneous();
        if let Some(bad) = h.iter().find(|x| !x.is_finite()) {
            return Err(err_param("t_robot_file", *bad, "finite"));
        }
        let mut vertices = Vec::with_capacity(raw.vertices.len());
        for (i, v) in raw.vertices.iter().enumerate() {
            let p =
                t_robot_file * Point3::new(v[0] * scale_to_m, v[1] * scale_to_m, v[2] * scale_to_m);
            if !p.iter().all(|c| c.is_finite()) {
                return Err(MeshBuildError::NonFiniteVertex {
                    name: name.to_string(),
                    source_name: source.to_string(),
                    vertex: i,
                    first_triangle: raw.triangles.iter().position(|t| t.contains(&(i as u32))),
                    raw_position: *v,
                });
            }
            vertices.push(p);
        }
        for (t, tri) in raw.triangles.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i as usize >= vertices.len()) {
                return Err(MeshBuildError::IndexOutOfRange {
                    name: name.to_string(),
                    source_name: source.to_string(),
                    triangle: t,
                    index,
                    vertex_count: vertices.len(),
                });
            }
        }
        Self::build(name, source, margin_m, vertices, &raw.triangles, 0)
    }

    /// The same surface moved by the rigid transform `t` (applied to the robot-frame
    /// vertices: each `p` becomes `t * p`), with a freshly built BVH and a new
    /// [`Self::generation`]. Name, source, margin and triangle numbering are kept (a
    /// triangle that a rounding of the transform made degenerate would be dropped and
    /// counted, as at load; with a finite rigid `t` this does not happen in practice).
    /// Used by [`crate::scene::Scene::reregister`]; set-up time (allocates, builds the
    /// BVH: about as long as the load's build).
    ///
    /// # Errors
    /// [`MeshBuildError::InvalidParameter`] with `parameter = "t"` when `t` has a
    /// non-finite component (the value) or a rotation that is not orthonormal within
    /// [`crate::scene::ROTATION_ORTHONORMAL_TOLERANCE`] (the value is `|R^T R - I|`);
    /// [`MeshBuildError::NonFiniteVertex`] if a moved vertex overflows (its
    /// `raw_position` is then the robot-frame vertex before the move, in metres, and
    /// `first_triangle` a triangle index of this mesh).
    pub fn transformed(&self, t: &crate::Pose) -> Result<Self, MeshBuildError> {
        let t = checked_rigid(t).map_err(|e| {
            let (value, requirement) = match e {
                RigidPoseError::NonFinite { value, .. } => (value, "finite"),
                RigidPoseError::NotOrthonormal { error } => {
                    (error, "a rotation orthonormal within 1e-6 (|R^T R - I|)")
                }
            };
            MeshBuildError::InvalidParameter {
                name: self.name.clone(),
                source_name: self.source.clone(),
                parameter: "t",
                value,
                requirement,
            }
        })?;
        let mut vertices = Vec::with_capacity(self.vertices.len());
        for (i, v) in self.vertices.iter().enumerate() {
            let p = t * v;
            if !p.iter().all(|c| c.is_finite()) {
                return Err(MeshBuildError::NonFiniteVertex {
                    name: self.name.clone(),
                    source_name: self.source.clone(),
                    vertex: i,
                    first_triangle: self.triangles.iter().position(|t| t.contains(&(i as u32))),
                    raw_position: [v.x, v.y, v.z],
                });
            }
            vertices.push(p);
        }
        Self::build(
            &self.name,
            &self.source,
            self.margin_m,
            vertices,
            &self.triangles,
            self.dropped,
        )
    }

    /// The build phase shared by the constructors: `vertices` (robot frame, m, finite)
    /// and `triangles` (indices checked by the caller); drops the degenerate triangles
    /// (repeated index or zero area in f64) and counts them on top of `dropped`,
    /// computes the bounding box and builds the BVH; draws a new generation.
    fn build(
        name: &str,
        source: &str,
        margin_m: f64,
        vertices: Vec<Point3<f64>>,
        raw_triangles: &[[u32; 3]],
        mut dropped: usize,
    ) -> Result<Self, MeshBuildError> {
        let mut triangles = Vec::with_capacity(raw_triangles.len());
        let mut data = Vec::with_capacity(raw_triangles.len());
        for tri in raw_triangles {
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                dropped += 1;
                continue;
            }
            let [p0, p1, p2] = tri.map(|i| vertices[i as usize].coords);
            match TriData::new(p0, p1, p2) {
                Some(d) => {
                    data.push(d);
                    triangles.push(*tri);
                }
                None => dropped += 1,
            }
        }
        if triangles.is_empty() {
            return Err(MeshBuildError::Empty {
                name: name.to_string(),
                source_name: source.to_string(),
                dropped,
            });
        }
        let mut lo = V::repeat(f64::INFINITY);
        let mut hi = V::repeat(f64::NEG_INFINITY);
        for tri in &triangles {
            for &i in tri {
                lo = lo.inf(&vertices[i as usize].coords);
                hi = hi.sup(&vertices[i as usize].coords);
            }
        }
        let bvh = Bvh::build(&data);
        Ok(Self {
            generation: crate::generation::next(),
            name: name.to_string(),
            source: source.to_string(),
            margin_m,
            vertices,
            triangles,
            dropped,
            aabb: (Point3::from(lo), Point3::from(hi)),
            bvh,
        })
    }

    /// The mesh's generation stamp: process-unique, drawn at construction
    /// ([`Self::from_raw`], [`Self::transformed`]) and kept by `Clone`. Two meshes with
    /// the same generation have the same geometry; a cache keyed on it (the pair
    /// search's, [`crate::geometry::PairSearchWorkspace`]) notices a moved or replaced
    /// mesh with one integer compare.
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// The mesh's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// Where the mesh came from (file path), as given to [`AnatomyMesh::from_raw`].
    pub fn source(&self) -> &str {
        &self.source
    }
    /// Safety margin (m) subtracted from the clearance by the pair search.
    pub fn margin_m(&self) -> f64 {
        self.margin_m
    }
    /// Number of (non-degenerate) triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
    /// Number of vertices (including any used only by dropped triangles).
    pub fn vertex_count(&self) -> usize {
        self.vertices.len()
    }
    /// How many degenerate triangles of the source were dropped.
    pub fn dropped_degenerate(&self) -> usize {
        self.dropped
    }
    /// Depth of the BVH (levels; ≤ 64 by construction).
    pub fn bvh_depth(&self) -> usize {
        self.bvh.depth()
    }
    /// Vertices (robot frame, m).
    pub fn vertices(&self) -> &[Point3<f64>] {
        &self.vertices
    }
    /// Triangles as vertex indices, in the order used by every triangle index here.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Triangle `i`'s vertices (robot frame, m). Panics if `i >= triangle_count()`.
    pub fn triangle(&self, i: usize) -> [Point3<f64>; 3] {
        self.triangles[i].map(|k| self.vertices[k as usize])
    }

    /// Unit normal of triangle `i` (robot frame), by the file's winding
    /// (`(v1 - v0) × (v2 - v0)`, normalised). Panics if `i >= triangle_count()`.
    pub fn face_normal(&self, i: usize) -> Vector3<f64> {
        let [a, b, c] = self.triangle(i);
        (b - a).cross(&(c - a)).normalize()
    }

    /// Axis-aligned bounding box `(min, max)` of the triangles (robot frame, m).
    pub fn aabb(&self) -> (Point3<f64>, Point3<f64>) {
        self.aabb
    }

    /// Exact closest pair between the segment `[a, b]` (robot frame, m) and the mesh,
    /// if its distance is ≤ `max_distance_m`. Allocation-free; no temporal coherence
    /// (the pair search keeps its own caches).
    pub fn closest_to_segment(
        &self,
        a: &Point3<f64>,
        b: &Point3<f64>,
        max_distance_m: f64,
    ) -> Option<SegmentMeshClosest> {
        if !(a.iter().chain(b.iter()).all(|x| x.is_finite())) || max_distance_m.is_nan() {
            return None;
        }
        let q = SegQuery::new(a.coords, b.coords);
        let mut v = BestVisitor {
            tris: &self.bvh.tris,
            q,
            best_d: max_distance_m,
            best: None,
            tested: 0,
        };
        self.bvh
            .traverse(&q, &mut v, &mut TraversalStats::default());
        let (k, s, p_mesh) = v.best?;
        Some(SegmentMeshClosest {
            triangle: self.bvh.order[k as usize],
            p_segment: Point3::from(q.a + q.d * s),
            p_mesh: Point3::from(p_mesh),
            distance_m: v.best_d,
        })
    }

    /// Exact closest point of the mesh to `p` (robot frame, m), if within
    /// `max_distance_m`. Allocation-free.
    pub fn closest_to_point(
        &self,
        p: &Point3<f64>,
        max_distance_m: f64,
    ) -> Option<PointMeshClosest> {
        self.closest_to_segment(p, p, max_distance_m)
            .map(|c| PointMeshClosest {
                triangle: c.triangle,
                p_mesh: c.p_mesh,
                distance_m: c.distance_m,
            })
    }

    /// The same surface as a parry `TriMesh` (robot frame, m), for the simulator and as
    /// a test oracle. Fails only if parry rejects the mesh.
    pub fn to_parry(
        &self,
    ) -> Result<parry3d_f64::shape::TriMesh, parry3d_f64::shape::TriMeshBuilderError> {
        let vertices = self
            .vertices
            .iter()
            .map(|p| parry3d_f64::math::Vector::new(p.x, p.y, p.z))
            .collect();
        parry3d_f64::shape::TriMesh::new(vertices, self.triangles.clone())
    }
}
