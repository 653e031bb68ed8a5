//! Tool-shaft closest-point pairs (paper section II.B, the `P_k`, `P_b`, `n_b` of
//! eq. 7), with temporal coherence.
//!
//! # Exactness of the caches
//!
//! Each (sub-segment, mesh) slot keeps a certificate from the last time it searched
//! the BVH (the "build pose", segment `S0`):
//! * a list of candidate BVH leaves (≤ 4 triangles each), each with a lower bound on
//!   the distance of all its triangles (at build: their smallest exact distance to
//!   `S0`);
//! * a cut distance `d_cut` such that every triangle NOT in a listed leaf has
//!   `d0(T) >= d_cut`.
//!
//! At the current pose (segment `S`), let `delta` be the largest displacement of an
//! endpoint of `S` from `S0`. Every point of `S` is the same-parameter point of `S0`
//! moved by at most `delta` (the displacement is affine in the parameter, so its norm
//! is at most the larger endpoint value), hence for any triangle
//! `d(T) >= d0(T) - delta` (the distance to a fixed set is 1-Lipschitz).
//! So every triangle outside the listed leaves has `d(T) >= d_cut - delta =: lim`.
//! Each listed leaf carries its bound `d_i` from its last evaluation (smallest exact
//! distance of its triangles, or the plane bound of a triangle skipped by it) and a
//! stamp `S_i` of the slot's path length `S` (sum of the per-call endpoint
//! displacements, which bounds the displacement between any two calls by the
//! triangle inequality), so its triangles have `d(T) >= d_i - (S - S_i)`. A leaf also
//! carries a separating plane `(n_i, h_i)`: every vertex `v` of its triangles has
//! `n_i · v <= h_i`, so every point `x` is at least `n_i · x - h_i` from the leaf, a
//! purely geometric bound that holds at every pose (`n_i` is the direction of the
//! leaf's closest pair when it was last evaluated; it makes the bound tight and, unlike
//! the stamp bound, it does not loosen when the tool slides along the surface). A leaf
//! whose stamp bound is not enough is first checked against that plane (two dot
//! products) and re-stamped with it when it suffices. The leaf of
//! the previous closest triangle is evaluated first, then every leaf whose bound is not
//! above the best found (`best`) is evaluated exactly and re-stamped. Then:
//! * `best <= lim`: `best` is the global minimum (exact; the skipped candidates had
//!   bounds above `best`);
//! * `best > lim > r` (`r` = search radius): nothing is within `r` (exact);
//! * otherwise the certificate is too weak: search the BVH again (a "rebuild").
//!
//! A rebuild is a bounded k-nearest search over leaves (capacity `candidates`; every
//! triangle of a reached leaf is evaluated exactly, the leaf's key is the smallest)
//! seeded with the exact distance to the previous closest triangle; its pruning
//! distance is `min(best + 2 rho if best <= r, else min(r + 2 rho_far, best + 2 rho),
//! k-th key when the list is full)` (not below `min(best, r + 2 rho_far)`, since the
//! k-th key is at least the best distance),
//! non-increasing during the search, and its final value is `d_cut`: every triangle
//! outside the listed leaves was in a pruned node (lower bound above the pruning
//! distance at that time), or in a leaf whose key was above it or evicted (key at
//! least the final k-th key), so it is at least the final pruning distance away. With `d_cut = best0 + 2 rho` the next cycles are served from the list while
//! `delta <= rho` (since `best <= best0 + delta <= d_cut - delta`); a slot with nothing
//! near (`best0 > r`) stays valid while `delta < min(2 rho_far, best0 - r + 2 rho)`.
//!
//! # Lazy node entries
//!
//! A rebuild does not descend the whole band: a BVH node reached with a lower bound
//! above the best distance found so far cannot hold the closest triangle, so it is
//! listed WHOLE (a node entry, key = its bound) instead of being split into leaves.
//! The certificate is unchanged (every unlisted triangle is at least `d_cut` away;
//! listed entries carry a lower bound each). A cached evaluation treats a node entry
//! whose stamp bound can beat `min(best, r) - tol` by first computing its fresh BVH
//! bound (sphere, slab and lens, see `bvh.rs`; stored as `min(bound, p)`
//! with `p = min(best, r) - tol + rho`, the level it is valid up to) and, if that is
//! still not enough, replacing it by its two children in place (appended entries
//! are visited by the same sweep). A list that overflows while splitting makes the
//! slot search again. Why: near a wall the band `best + 2 rho` holds a number of
//! triangles proportional to the mesh density (hundreds at 1M triangles), and the
//! rebuild that evaluated all of them was what made the search cost grow with the
//! mesh size; the lazy entries split only the nodes the tool actually approaches.
//!
//!
//! A node entry also carries a separating plane, like a leaf: the supporting plane of
//! the node's lens (the part of its bounding ball on the inner side of its slab, see
//! `bvh.rs`) at the segment's nearest point, or the slab face. A node entry whose
//! stamp bound has expired is first checked against it (two dot products), then by a
//! fresh bound, and split only when both fail. Why: the lens bound is tight for small
//! nodes under a tilted shaft, so the rebuilds keep them whole, and without a plane
//! every such node near the minimum would be re-bounded every cycle (the stamp bound
//! loosens by the whole motion).
//!
//! For a slot with nothing within `r`, entries are compared with `r - tol` (not with
//! an infinite best): an entry that cannot come within `r - tol` cannot be reported.
//!
//! All comparisons subtract [`BOUND_EPS`] (1 pm) on the conservative side, so the
//! result is the brute-force closest pair up to ties within 1 pm.
//!
//! # Certified tolerance
//!
//! With `tol = PairSearchSettings::tolerance_m > 0`, a leaf or triangle is skipped
//! when its lower bound exceeds `best - tol` (instead of `best`), in the cached
//! evaluation, and a cached answer is accepted when `best <= lim + tol`. A rebuild
//! keeps its leaf keys exact (loosening them would lower `d_cut` when the list
//! overflows) but keeps a node whole when its bound exceeds `best - tol`. Every
//! skipped or kept-whole triangle is then more than `best - tol` away and every unlisted one at least `lim >= best - tol`, so
//! `d_true >= best - tol`; `best` is the exact distance of a real triangle, so
//! `d_true <= d_rep = best <= d_true + tol`. The reporting radius is `r + tol`
//! (every slot with `d_true <= r` has `d_rep <= r + tol`; a reported slot has
//! `d_true <= d_rep <= r + tol`), and the slack is reported as
//! `clearance - margin - tol`, which is at most the true slack: a constraint that
//! keeps the reported slack non-negative keeps the true clearance at least the margin.
//!
//! # Proactive refreshes
//!
//! Each slot records its remaining motion budget `ttl` after every call
//! (`(lim + tol - best) / 2` for a slot with a surface within `r`, `lim - r`
//! otherwise: the motion after which the certificate may fail, since `lim` falls and
//! `best` rises by at most the motion) and the budget right after its last search.
//! At the start of a call, up to `refresh_per_cycle` slots whose budget is below
//! `refresh_fraction` of the initial one are marked (lowest budget first) and are
//! re-searched instead of served. A re-search is exact like any other, so the results
//! are unchanged; only the work moves to earlier cycles, which de-synchronises the
//! slots of a rigidly moving tool (all built in the same cycle, they would otherwise
//! all expire in the same cycle again and again). A large jump still invalidates every
//! slot at once, and each is then re-searched exactly.
//!
//! # Generation stamps
//!
//! Everything above assumes the mesh is the one the certificates were computed on. The
//! workspace records each mesh's [`AnatomyMesh::generation`]; at the start of a call a
//! mesh whose generation differs (moved, rebuilt, replaced) has all its slots forgotten,
//! including the seed (the previous closest triangle, whose index means nothing in
//! another mesh), and they are searched afresh in that call, exactly as in a new
//! workspace. One compare per mesh; see the geometry module's "Decisions".

use nalgebra::{Point3, Vector3};

use super::bvh::{BOUND_EPS, Bvh, SegQuery, TraversalStats, Visitor};
use super::kernel::{TriData, plane_lower_bound, segment_triangle};
use super::mesh::AnatomyMesh;

type V = Vector3<f64>;

/// Below this axis-to-surface distance (m) the direction between the two points is
/// meaningless and the oriented face normal is used for `n_b`.
const NORMAL_EPS_M: f64 = 1e-9;

/// A tool cylinder with hemispherical ends: axis from `a_tool` to `b_tool` (TOOL
/// frame, m), radius `radius_m` (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ToolCapsule {
    /// First axis endpoint (tool frame, m).
    pub a_tool: Point3<f64>,
    /// Second axis endpoint (tool frame, m).
    pub b_tool: Point3<f64>,
    /// Radius (m, ≥ 0).
    pub radius_m: f64,
}

/// Settings of the pair search (validated long-lived configuration; TOML table with
/// every field optional).
#[derive(serde::Deserialize, Clone, Debug, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PairSearchSettings {
    /// Each capsule axis is split into `ceil(length / sub_segment_length_m)` equal
    /// sub-segments, each giving at most one pair per mesh (m, > 0; default 0.005).
    pub sub_segment_length_m: f64,
    /// A pair is reported when its clearance is ≤ mesh margin + this (m, ≥ 0;
    /// default 0.003).
    pub search_distance_m: f64,
    /// At most this many pairs are kept per cycle, those with the smallest slack
    /// (≥ 1; default 32).
    pub max_pairs: usize,
    /// Certified tolerance of the reported distance (m, in `0..=1e-5`; default
    /// [`DEFAULT_TOLERANCE_M`]). Each reported pair is a real point pair whose distance
    /// `d_rep` satisfies `d_true <= d_rep <= d_true + tolerance_m` (`d_true`: the exact
    /// minimum over the mesh); every slot with `d_true <= r` is reported and every
    /// reported slot has `d_true <= r + tolerance_m` (`r` = radius + margin +
    /// search distance). The tolerance is folded into the slack
    /// (`slack_m = clearance_m - margin - tolerance_m`), so a constraint keeping
    /// `slack_m >= 0` keeps the TRUE clearance `>= margin`. 0 gives the exact minimum.
    ///
    /// With [`Self::relative_tolerance`] `> 0` the tolerance of a pair grows with its
    /// slack: `tol(d) = tolerance_m + relative_tolerance * max(0, d - radius - margin)`
    /// for an axis distance `d`, and every statement above holds with `tol(d_rep)` in
    /// place of `tolerance_m`.
    pub tolerance_m: f64,
    /// Relative part of the certified tolerance (in `0..=0.05`; default
    /// [`DEFAULT_RELATIVE_TOLERANCE`]): the fraction of a pair's slack (its clearance
    /// beyond the mesh margin) by which its reported distance may exceed the true one.
    /// A pair at the margin is certified to `tolerance_m`; one 3 mm beyond it, whose
    /// constraint is far from binding, to `tolerance_m + 0.01 * 3 mm`. Why: the exact
    /// minimum along a wall that runs parallel to the shaft (a tube around it) is a
    /// near-tie over a strip of triangles, and certifying it to 1 µm means evaluating
    /// every triangle of the strip, a number that grows with the mesh density; a
    /// tolerance proportional to the slack lets whole BVH nodes stand for the strip
    /// where accuracy does not matter. Folded into the slack like `tolerance_m`, so it
    /// never makes the true clearance smaller than the margin. 0 gives the absolute
    /// tolerance alone.
    pub relative_tolerance: f64,
}

/// Default of [`PairSearchSettings::relative_tolerance`].
pub const DEFAULT_RELATIVE_TOLERANCE: f64 = 0.01;

/// Default of [`PairSearchSettings::tolerance_m`] (m).
pub const DEFAULT_TOLERANCE_M: f64 = 1e-6;

impl Default for PairSearchSettings {
    fn default() -> Self {
        Self {
            sub_segment_length_m: 0.005,
            search_distance_m: 0.003,
            max_pairs: 32,
            tolerance_m: DEFAULT_TOLERANCE_M,
            relative_tolerance: DEFAULT_RELATIVE_TOLERANCE,
        }
    }
}

impl PairSearchSettings {
    /// Checks every field; the error names the offending one.
    pub fn validate(&self) -> Result<(), PairSearchSetupError> {
        let bad = |field, reason| Err(PairSearchSetupError::InvalidSetting { field, reason });
        if !(self.sub_segment_length_m.is_finite() && self.sub_segment_length_m > 0.0) {
            return bad("sub_segment_length_m", "must be finite and > 0");
        }
        if !(self.search_distance_m.is_finite() && self.search_distance_m >= 0.0) {
            return bad("search_distance_m", "must be finite and >= 0");
        }
        if self.max_pairs == 0 {
            return bad("max_pairs", "must be >= 1");
        }
        if !(self.tolerance_m >= 0.0 && self.tolerance_m <= 1e-5) {
            return bad("tolerance_m", "must be in 0..=1e-5");
        }
        if !(self.relative_tolerance >= 0.0 && self.relative_tolerance <= 0.05) {
            return bad("relative_tolerance", "must be in 0..=0.05");
        }
        Ok(())
    }
}

/// Knobs of the temporal coherence (see the module docs). The defaults suit a tool
/// moving up to tens of µm per cycle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairSearchCoherence {
    /// Motion (m) a slot with a nearby surface survives without a BVH search.
    /// Default 1e-4. 0 disables the caches except for a tool at rest.
    pub rho_m: f64,
    /// A slot with nothing within the search radius `r` (nearest surface at `d0`)
    /// survives `min(2 rho_far_m, d0 - r + 2 rho_m)` of motion (m). Default 1e-3.
    pub rho_far_m: f64,
    /// Candidate entries (BVH leaves and nodes) kept per (sub-segment, mesh). Default
    /// 512, at least 1: a full list shortens the certificate (more BVH searches); at
    /// 1M triangles 128 entries overflowed in a third of the cycles.
    pub candidates: usize,
    /// Proactive refreshes per call: at most this many slots whose remaining motion
    /// budget has fallen below `refresh_fraction` of its initial value are re-searched
    /// before they expire, lowest remaining budget first, so that ordinary motion never
    /// makes many slots expire in the same cycle (default 1; 0 disables; the results
    /// are unchanged, only the work is moved).
    pub refresh_per_cycle: usize,
    /// See `refresh_per_cycle` (in `0..=1`; default 0.1). The budget is a worst-case
    /// estimate, so a slot often lives longer than it predicts; a small fraction keeps
    /// the extra rebuilds few.
    pub refresh_fraction: f64,
}

impl Default for PairSearchCoherence {
    fn default() -> Self {
        Self {
            rho_m: 1e-4,
            rho_far_m: 1e-3,
            candidates: 512,
            refresh_per_cycle: 1,
            refresh_fraction: 0.1,
        }
    }
}

/// One closest-point pair between a tool sub-segment and a mesh (paper eq. 7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactPair {
    /// Index of the capsule in the tool slice.
    pub capsule: u16,
    /// Index of the sub-segment along the capsule axis (0 at `a_tool`).
    pub sub_segment: u16,
    /// Index of the mesh in the mesh slice.
    pub mesh: u16,
    /// Triangle index in the mesh.
    pub triangle: u32,
    /// Closest point on the capsule AXIS (robot frame, m): `P_k` of eq. 7.
    pub p_tool_robot: Point3<f64>,
    /// The same point in the tool frame (m), for the point Jacobian.
    pub p_tool_tool: Point3<f64>,
    /// Closest point on the surface (robot frame, m): `P_b` of eq. 7.
    pub p_surface_robot: Point3<f64>,
    /// Unit `n_b` of eq. 7 (robot frame), from the surface point toward the tool axis
    /// point; when they coincide (the axis touches or crosses the surface) the face
    /// normal oriented toward the side of the triangle's plane holding most of the
    /// sub-segment.
    pub normal_robot: Vector3<f64>,
    /// Distance from the axis to the surface (m).
    pub axis_distance_m: f64,
    /// `axis_distance_m - radius_m` (m); negative = penetration.
    pub clearance_m: f64,
    /// `clearance_m - mesh margin` (m); negative = inside the margin.
    pub slack_m: f64,
}

/// Counters of the last [`find_pairs`] call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PairSearchStats {
    /// BVH nodes whose bound was evaluated.
    pub nodes_visited: u64,
    /// Exact segment-triangle tests (BVH searches and cache evaluations).
    pub triangles_tested: u64,
    /// (sub-segment, mesh) slots answered from their cache without a BVH search.
    pub cache_hits: u64,
    /// Slots that searched the BVH (including the proactive refreshes).
    pub rebuilds: u64,
    /// Of the rebuilds, those done proactively before the certificate expired
    /// ([`PairSearchCoherence::refresh_per_cycle`]).
    pub refreshes: u64,
    /// Cached BVH nodes split into their children by a cached evaluation (the
    /// lazy part of a search, see the module docs).
    pub expansions: u64,
    /// Cached evaluations that ran out of list capacity while splitting node entries
    /// (each then searched the BVH again; counted in `rebuilds` too).
    pub overflows: u64,
    /// Candidate entries (leaves and nodes) listed by the rebuilds of this call.
    pub rebuild_entries: u64,
    /// Meshes whose [`AnatomyMesh::generation`] differed from the one the workspace
    /// had cached (moved, rebuilt or replaced since the last call): each had all its
    /// slots (every sub-segment) invalidated and searched afresh, so these searches
    /// are counted in `rebuilds` too.
    pub invalidations: u64,
}

/// Per-cycle error of [`find_pairs`] (never allocates).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PairSearchError {
    /// The tool pose has a NaN or infinite component.
    #[error("tool pose is not finite")]
    NonFinitePose,
    /// The workspace was built for other capsules, another sub-segment length or
    /// another number of meshes (a structural difference: its buffers do not fit). A
    /// mesh that was merely moved or replaced is not a mismatch: its generation
    /// changed, and its caches are dropped ([`PairSearchStats::invalidations`]).
    #[error(
        "pair-search workspace was built for other capsules, another sub-segment length or another number of meshes"
    )]
    WorkspaceMismatch,
}

/// Set-up error of the pair search.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PairSearchSetupError {
    /// A [`PairSearchSettings`] field is out of range.
    #[error("pair search setting {field}: {reason}")]
    InvalidSetting {
        /// The field name.
        field: &'static str,
        /// What it must satisfy.
        reason: &'static str,
    },
    /// A capsule is not usable (non-finite point, negative radius).
    #[error("tool capsule {capsule}: {reason}")]
    InvalidCapsule {
        /// Index in the tool slice.
        capsule: usize,
        /// What is wrong.
        reason: &'static str,
    },
    /// A count does not fit the `u16` indices of [`ContactPair`].
    #[error("too many {what}: {count} (at most 65535)")]
    TooMany {
        /// `"capsules"`, `"meshes"` or `"sub-segments of one capsule"`.
        what: &'static str,
        /// The count.
        count: usize,
    },
    /// A [`PairSearchCoherence`] field is out of range.
    #[error("pair search coherence {field}: {reason}")]
    InvalidCoherence {
        /// The field name.
        field: &'static str,
        /// What it must satisfy.
        reason: &'static str,
    },
}

#[derive(Clone, Copy, Debug)]
struct SubSegment {
    capsule: u16,
    index: u16,
    a_tool: Point3<f64>,
    b_tool: Point3<f64>,
    radius_m: f64,
}

/// A candidate of a slot: a BVH leaf (`count > 0`), or an inner BVH node kept whole
/// (`count == 0`, `first` = node index) because its bound was above the best distance
/// when it was reached.
#[derive(Clone, Copy, Debug, Default)]
struct Cand {
    /// Lower bound (m) on the distance of every triangle of the entry at the time of
    /// `stamp`: for a leaf the smallest exact distance of its triangles (or a plane
    /// bound for a triangle skipped by it), for a node its BVH bound.
    d: f64,
    /// The slot's `path` when `d` was computed.
    stamp: f64,
    /// Leaf: first triangle (leaf order). Node entry: the BVH node index.
    first: u32,
    /// Leaf: number of triangles (> 0). Node entry: 0.
    count: u32,
    /// A separating plane of the entry: every point `y` of its triangles has
    /// `sep_n · y <= sep_h` (`|sep_n| <= 1`, or zero with `sep_h = +inf` when
    /// unknown), so any point `x` is at least `sep_n · x - sep_h` from the entry. For
    /// a leaf evaluated exactly, `sep_n` is the direction of its closest pair; for a
    /// node (or a leaf not yet evaluated) the supporting plane of its lens or its slab
    /// face (`Bvh::node_bound`). The bound does not loosen with motion parallel to
    /// the surface (see the module docs).
    sep_n: V,
    /// See `sep_n`.
    sep_h: f64,
}

/// The separating plane of the leaf `first..first + count` along `n` (unit): the
/// largest `n · v` over its vertices. With `n = 0` the plane is unknown (`+inf`).
fn separating_offset(tris: &[TriData], first: u32, count: u32, n: &V) -> f64 {
    if n.norm_squared() == 0.0 {
        return f64::INFINITY;
    }
    let mut h = f64::NEG_INFINITY;
    for k in first..first + count {
        let t = &tris[k as usize];
        let h0 = n.dot(&t.v0);
        h = h.max(h0).max(h0 + n.dot(&t.e1)).max(h0 + n.dot(&t.e2));
    }
    h
}

/// The lower bound from a separating plane on the distance of the segment `a + s d`,
/// `s` in [0, 1]: linear in `s`, so its smaller end value.
#[inline]
fn separating_bound(c: &Cand, a: &V, d: &V) -> f64 {
    let na = c.sep_n.dot(a) - c.sep_h;
    na.min(na + c.sep_n.dot(d))
}

/// The unit direction from the triangle point `q_tri` to the segment point `p_seg`
/// (zero when they touch).
#[inline]
fn pair_direction(p_seg: &V, q_tri: &V) -> V {
    let v = p_seg - q_tri;
    let n2 = v.norm_squared();
    if n2 > 0.0 { v / n2.sqrt() } else { V::zeros() }
}

#[derive(Clone, Copy, Debug)]
struct Slot {
    valid: bool,
    q0: SegQuery,
    d_cut: f64,
    len: usize,
    /// Leaf-order index of the last closest triangle (`u32::MAX`: none).
    last: u32,
    /// The segment of the previous call.
    q_prev: SegQuery,
    /// Remaining motion budget (m) of the certificate after the last call: how far
    /// the sub-segment can still move before the certificate may expire.
    ttl: f64,
    /// The remaining motion budget right after the last re-search (m).
    ttl0: f64,
    /// Re-search this slot in the next call (proactive refresh).
    refresh: bool,
    /// Sum of the per-call displacements since the build (m): bounds the displacement
    /// between any two poses since then (triangle inequality).
    path: f64,
}

/// Scratch and caches of the pair search: every buffer is sized at construction,
/// [`find_pairs`] never allocates.
#[derive(Clone, Debug)]
pub struct PairSearchWorkspace {
    capsules: Vec<ToolCapsule>,
    sub_segment_length_m: f64,
    /// Per mesh, the [`AnatomyMesh::generation`] its slots were cached for.
    mesh_generations: Vec<u64>,
    subsegs: Vec<SubSegment>,
    slots: Vec<Slot>,
    cands: Vec<Cand>,
    coherence: PairSearchCoherence,
    pairs: Vec<ContactPair>,
    dropped: usize,
    stats: PairSearchStats,
}

impl PairSearchWorkspace {
    /// A workspace for this tool and these meshes, default [`PairSearchCoherence`].
    pub fn new(
        settings: &PairSearchSettings,
        tool: &[ToolCapsule],
        meshes: &[AnatomyMesh],
    ) -> Result<Self, PairSearchSetupError> {
        Self::with_coherence(settings, tool, meshes, PairSearchCoherence::default())
    }

    /// A workspace with explicit coherence knobs.
    pub fn with_coherence(
        settings: &PairSearchSettings,
        tool: &[ToolCapsule],
        meshes: &[AnatomyMesh],
        coherence: PairSearchCoherence,
    ) -> Result<Self, PairSearchSetupError> {
        settings.validate()?;
        let bad = |field, reason| Err(PairSearchSetupError::InvalidCoherence { field, reason });
        if !(coherence.rho_m.is_finite() && coherence.rho_m >= 0.0) {
            return bad("rho_m", "must be finite and >= 0");
        }
        if !(coherence.rho_far_m.is_finite() && coherence.rho_far_m >= coherence.rho_m) {
            return bad("rho_far_m", "must be finite and >= rho_m");
        }
        if coherence.candidates == 0 || coherence.candidates > 4096 {
            return bad("candidates", "must be in 1..=4096");
        }
        if !(coherence.refresh_fraction >= 0.0 && coherence.refresh_fraction <= 1.0) {
            return bad("refresh_fraction", "must be in 0..=1");
        }
        if tool.len() > u16::MAX as usize {
            return Err(PairSearchSetupError::TooMany {
                what: "capsules",
                count: tool.len(),
            });
        }
        if meshes.len() > u16::MAX as usize {
            return Err(PairSearchSetupError::TooMany {
                what: "meshes",
                count: meshes.len(),
            });
        }
        let mut subsegs = Vec::new();
        for (c, cap) in tool.iter().enumerate() {
            if !cap
                .a_tool
                .iter()
                .chain(cap.b_tool.iter())
                .all(|x| x.is_finite())
            {
                return Err(PairSearchSetupError::InvalidCapsule {
                    capsule: c,
                    reason: "non-finite endpoint",
                });
            }
            if !(cap.radius_m.is_finite() && cap.radius_m >= 0.0) {
                return Err(PairSearchSetupError::InvalidCapsule {
                    capsule: c,
                    reason: "radius must be finite and >= 0",
                });
            }
            let n = sub_segment_count(cap, settings.sub_segment_length_m);
            if n > u16::MAX as usize {
                return Err(PairSearchSetupError::TooMany {
                    what: "sub-segments of one capsule",
                    count: n,
                });
            }
            for i in 0..n {
                let t0 = i as f64 / n as f64;
                let t1 = (i + 1) as f64 / n as f64;
                subsegs.push(SubSegment {
                    capsule: c as u16,
                    index: i as u16,
                    a_tool: cap.a_tool + (cap.b_tool - cap.a_tool) * t0,
                    b_tool: cap.a_tool + (cap.b_tool - cap.a_tool) * t1,
                    radius_m: cap.radius_m,
                });
            }
        }
        let n_slots = subsegs.len() * meshes.len();
        let empty = Slot {
            valid: false,
            q0: SegQuery::new(V::zeros(), V::zeros()),
            d_cut: 0.0,
            len: 0,
            last: u32::MAX,
            q_prev: SegQuery::new(V::zeros(), V::zeros()),
            path: 0.0,
            ttl: 0.0,
            ttl0: 0.0,
            refresh: false,
        };
        Ok(Self {
            capsules: tool.to_vec(),
            sub_segment_length_m: settings.sub_segment_length_m,
            mesh_generations: meshes.iter().map(AnatomyMesh::generation).collect(),
            subsegs,
            slots: vec![empty; n_slots],
            cands: vec![Cand::default(); n_slots * coherence.candidates],
            coherence,
            pairs: Vec::with_capacity(n_slots),
            dropped: 0,
            stats: PairSearchStats::default(),
        })
    }

    /// The pairs of the last [`find_pairs`] call, ordered by (capsule, sub-segment,
    /// mesh).
    pub fn pairs(&self) -> &[ContactPair] {
        &self.pairs
    }
    /// Pairs found but not kept by the last call because of `max_pairs`.
    pub fn dropped(&self) -> usize {
        self.dropped
    }
    /// Counters of the last call.
    pub fn stats(&self) -> PairSearchStats {
        self.stats
    }
    /// Number of sub-segments over all capsules.
    pub fn sub_segment_count(&self) -> usize {
        self.subsegs.len()
    }
    /// Forgets every cache (the next call searches every slot from scratch).
    pub fn reset(&mut self) {
        for s in &mut self.slots {
            s.forget();
        }
    }

    /// The generation stamps check of [`find_pairs`]: for each mesh whose
    /// [`AnatomyMesh::generation`] is not the one its slots were cached for, forgets
    /// that mesh's slots (every sub-segment; the slots of mesh `mi` are `si * nm + mi`)
    /// and records the new generation. One compare per mesh when nothing changed;
    /// never allocates. Returns the number of meshes invalidated.
    fn forget_other_generations(&mut self, meshes: &[AnatomyMesh]) -> u64 {
        let nm = meshes.len();
        let mut invalidated = 0;
        for (mi, (cached, mesh)) in self.mesh_generations.iter_mut().zip(meshes).enumerate() {
            if *cached == mesh.generation() {
                continue;
            }
            *cached = mesh.generation();
            invalidated += 1;
            for slot in self.slots.iter_mut().skip(mi).step_by(nm) {
                slot.forget();
            }
        }
        invalidated
    }
}

impl Slot {
    /// Drops the certificate and the seed (the previous closest triangle, whose index
    /// means nothing in another mesh): the next call searches this slot afresh.
    fn forget(&mut self) {
        self.valid = false;
        self.last = u32::MAX;
        self.refresh = false;
    }
}

fn sub_segment_count(cap: &ToolCapsule, len: f64) -> usize {
    let l = (cap.b_tool - cap.a_tool).norm();
    ((l / len).ceil() as usize).max(1)
}

/// The certified tolerance of one slot as a function of the axis distance `d` (m):
/// `at(d) = abs + rel * max(0, d - base)`, `base` = capsule radius + mesh margin.
#[derive(Clone, Copy, Debug)]
struct Tol {
    abs: f64,
    rel: f64,
    base: f64,
}

impl Tol {
    #[inline]
    fn at(&self, d: f64) -> f64 {
        self.abs + self.rel * (d - self.base).max(0.0)
    }
    /// `d - at(d)`: a candidate at `d` certifies every triangle beyond this. Strictly
    /// increasing in `d` (`rel < 1`), so it only falls as the best distance falls.
    #[inline]
    fn thr(&self, d: f64) -> f64 {
        if d == f64::INFINITY {
            return d; // no candidate yet: nothing is certified
        }
        d - self.at(d)
    }
    /// The largest `d` with `thr(d) <= r0`: every slot whose true distance is at most
    /// `r0` has a reported distance at most this.
    fn radius_for(&self, r0: f64) -> f64 {
        if r0 <= self.base - self.abs {
            r0 + self.abs
        } else {
            (r0 + self.abs - self.rel * self.base) / (1.0 - self.rel)
        }
    }
}

/// Bounded k-nearest collector of LEAVES used by the rebuilds: every triangle of a
/// reached leaf is evaluated exactly, the leaf's key is its smallest distance.
struct LeafVisitor<'a> {
    bvh: &'a Bvh,
    tris: &'a [TriData],
    q: SegQuery,
    r: f64,
    rho: f64,
    rho_far: f64,
    tol: Tol,
    list: &'a mut [Cand],
    len: usize,
    best_d: f64,
    best_k: u32,
    tested: u64,
}

impl LeafVisitor<'_> {
    fn insert(&mut self, c: Cand) {
        let cap = self.list.len();
        if self.len == cap && c.d >= self.list[cap - 1].d {
            return;
        }
        let mut i = self.len.min(cap - 1);
        while i > 0 && self.list[i - 1].d > c.d {
            self.list[i] = self.list[i - 1];
            i -= 1;
        }
        self.list[i] = c;
        self.len = (self.len + 1).min(cap);
    }
}

impl Visitor for LeafVisitor<'_> {
    /// `min(best + 2 rho (best <= r) or min(r + 2 rho_far, best + 2 rho), k-th key
    /// when full)`; not below `min(best, r + 2 rho_far)` (the k-th key is at least the
    /// smallest key, which is at least the best exact distance), non-increasing.
    #[inline]
    fn prune(&self) -> f64 {
        let base = if self.best_d <= self.r {
            self.best_d + 2.0 * self.rho
        } else {
            // Nothing within r: the same band as a near slot, capped at r + 2 rho_far
            // (the slot then lives for at least 2 rho of motion; an uncapped band from
            // a surface just beyond r would cost a search of width 2 rho_far).
            (self.r + 2.0 * self.rho_far).min(self.best_d + 2.0 * self.rho)
        };
        if self.len == self.list.len() {
            base.min(self.list[self.len - 1].d)
        } else {
            base
        }
    }

    /// Below `thr(best)` a node is descended whatever its exact bound.
    #[inline]
    fn floor(&self) -> f64 {
        self.tol.thr(self.best_d).min(self.prune())
    }

    fn triangle(&mut self, _k: u32) {
        // Unused: `leaf` handles whole leaves.
    }

    /// A node that cannot hold a triangle closer than `best - tol` is kept whole, with
    /// its bound as key, instead of being descended: the cached evaluations split it
    /// only if the tool comes close enough. (`lb <= prune()` here, so `lb` itself is a
    /// lower bound on its triangles, see [`Bvh::node_bound`].) With `tol > 0` this is
    /// what keeps exact ties cheap: a shaft parallel to a flat strip of a wall has the
    /// same distance to every triangle of the strip, and their nodes (whose slab
    /// bound is then exact) are kept whole instead of filling the list with leaves.
    #[inline]
    fn defer(&mut self, node: u32, lb: f64) -> bool {
        if lb <= self.tol.thr(self.best_d) {
            return false;
        }
        let (sep_n, sep_h) = self.bvh.node_plane(&self.q, node);
        self.insert(Cand {
            d: lb,
            stamp: 0.0,
            first: node,
            count: 0,
            sep_n,
            sep_h,
        });
        true
    }

    #[inline]
    fn leaf(&mut self, first: u32, count: u32) {
        let mut key = f64::INFINITY;
        let mut leaf_dir = V::zeros();
        let mut leaf_best = f64::INFINITY;
        for k in first..first + count {
            let t = &self.tris[k as usize];
            // A triangle whose plane is beyond the pruning distance (>= best) can
            // neither be the best nor lower the leaf's key below it: the leaf is
            // kept iff its key is <= the pruning distance, and then the key is
            // the same as with the exact distance of this triangle (>= its plane
            // bound). So the plane bound stands in for it without changing anything.
            let pl = plane_lower_bound(&self.q.a, &self.q.d, t);
            if pl > self.prune() {
                key = key.min(pl);
                continue;
            }
            self.tested += 1;
            let res = segment_triangle(&self.q.a, &self.q.d, self.q.dd, t);
            let d = res.d2.sqrt();
            key = key.min(d);
            if d < leaf_best {
                leaf_best = d;
                leaf_dir = pair_direction(&(self.q.a + self.q.d * res.s), &res.q);
            }
            if d < self.best_d {
                self.best_d = d;
                self.best_k = k;
            }
        }
        if key <= self.prune() {
            let sep_h = separating_offset(self.tris, first, count, &leaf_dir);
            self.insert(Cand {
                d: key,
                stamp: 0.0,
                first,
                count,
                sep_n: leaf_dir,
                sep_h,
            });
        }
    }
}

/// The candidate for BVH node `node` (a leaf entry or a node entry) with its bound at
/// the segment `q` (valid up to `p`, hence `min(bound, p)`; computed tightly above
/// `floor`), stamped `path`, with the node's separating plane from the bound (the
/// lens' supporting plane or the slab face, see [`Bvh::node_bound`]). A leaf entry's
/// triangles are evaluated when the bound requires it, and its plane is then
/// replaced by the one along its closest pair.
fn node_entry(bvh: &Bvh, q: &SegQuery, node: u32, p: f64, floor: f64, path: f64) -> Cand {
    let (first, count) = bvh.node_span(node);
    let (d, sep_n, sep_h) = bvh.node_bound(q, node, p, floor);
    Cand {
        d: d.min(p),
        stamp: path,
        first: if count > 0 { first } else { node },
        count,
        sep_n,
        sep_h,
    }
}

fn pose_is_finite(p: &crate::Pose) -> bool {
    p.translation.vector.iter().all(|x| x.is_finite())
        && p.rotation.coords.iter().all(|x| x.is_finite())
}

/// Finds the closest-point pairs between the tool capsules (posed by `t_robot_tool`,
/// the tool frame in the robot frame) and the meshes: for each (sub-segment, mesh) the
/// exact closest pair between the sub-segment and the mesh's triangles, reported when
/// its clearance is ≤ mesh margin + `search_distance_m`; at most `max_pairs` are kept
/// (smallest slack first), the rest counted in [`PairSearchWorkspace::dropped`].
/// Returns the number of pairs kept; read them with [`PairSearchWorkspace::pairs`].
///
/// `ws` must have been built for the same `tool`, the same number of meshes and the
/// same sub-segment length ([`PairSearchError::WorkspaceMismatch`] otherwise). A mesh
/// that is not the one whose slots `ws` cached (another [`AnatomyMesh::generation`]:
/// moved, rebuilt or replaced, e.g. by [`crate::scene::Scene::reregister`]) has its
/// slots invalidated and searched afresh ([`PairSearchStats::invalidations`]), so a
/// stale cache never answers. Allocation-free. The caches make consecutive calls with
/// small motions cheap; the result is the same as without them (module docs).
pub fn find_pairs(
    meshes: &[AnatomyMesh],
    tool: &[ToolCapsule],
    settings: &PairSearchSettings,
    t_robot_tool: &crate::Pose,
    ws: &mut PairSearchWorkspace,
) -> Result<usize, PairSearchError> {
    if !pose_is_finite(t_robot_tool) {
        return Err(PairSearchError::NonFinitePose);
    }
    if ws.capsules.as_slice() != tool
        || ws.sub_segment_length_m != settings.sub_segment_length_m
        || ws.mesh_generations.len() != meshes.len()
    {
        return Err(PairSearchError::WorkspaceMismatch);
    }
    ws.pairs.clear();
    ws.dropped = 0;
    ws.stats = PairSearchStats::default();
    ws.stats.invalidations = ws.forget_other_generations(meshes);
    let kcap = ws.coherence.candidates;
    let nm = meshes.len();
    // Proactive refreshes: the slots whose remaining motion budget is below
    // `refresh_fraction` of its initial value, lowest remaining budget first (a selection over the slots, no
    // allocation). They are re-searched instead of served; the result is the same.
    let frac = ws.coherence.refresh_fraction;
    for _ in 0..ws.coherence.refresh_per_cycle {
        let mut pick = usize::MAX;
        let mut lowest = f64::INFINITY;
        for (i, s) in ws.slots.iter().enumerate() {
            if s.valid && !s.refresh && s.ttl0 > 0.0 && s.ttl < frac * s.ttl0 && s.ttl < lowest {
                lowest = s.ttl;
                pick = i;
            }
        }
        match ws.slots.get_mut(pick) {
            Some(s) => s.refresh = true,
            None => break,
        }
    }
    let mut trav = TraversalStats::default();
    for (si, sub) in ws.subsegs.iter().enumerate() {
        let a = t_robot_tool * sub.a_tool;
        let b = t_robot_tool * sub.b_tool;
        let q = SegQuery::new(a.coords, b.coords);
        for (mi, mesh) in meshes.iter().enumerate() {
            // Reporting radius: every slot with an exact distance <= r - tol is
            // reported (see `PairSearchSettings::tolerance_m`).
            let tol = Tol {
                abs: settings.tolerance_m,
                rel: settings.relative_tolerance,
                base: sub.radius_m + mesh.margin_m(),
            };
            let r = tol.radius_for(sub.radius_m + mesh.margin_m() + settings.search_distance_m);
            let slot_i = si * nm + mi;
            let slot = &mut ws.slots[slot_i];
            let list = &mut ws.cands[slot_i * kcap..(slot_i + 1) * kcap];
            let tris = &mesh.bvh.tris;
            // (leaf index, s, q, d) of the closest triangle, if within r.
            let mut found: Option<(u32, f64, V, f64)> = None;
            let mut served = false;
            let refresh = slot.refresh;
            slot.refresh = false;
            if slot.valid && !refresh {
                slot.path += q.displacement_from(&slot.q_prev);
                slot.q_prev = q;
                let path = slot.path;
                let delta = q.displacement_from(&slot.q0).min(path);
                let lim = slot.d_cut - delta - BOUND_EPS;
                let mut best = f64::INFINITY;
                let mut best_rec = None;
                let mut len = slot.len;
                let mut overflow = false;
                let rho = ws.coherence.rho_m;
                // Entry i's triangles were all at least list[i].d away when `path` was
                // list[i].stamp and moved by at most path - stamp since. The leaf of
                // the previous best goes first (a good seed), then every entry whose
                // bound can still beat `thr = min(best, r) - tol` is re-evaluated
                // (and re-stamped); a node entry that can is replaced by its
                // children (appended entries are visited by the same sweep).
                // Seed: the previous closest triangle, evaluated exactly (it may sit
                // in a leaf entry or inside a node entry).
                if (slot.last as usize) < tris.len() {
                    let k = slot.last;
                    ws.stats.triangles_tested += 1;
                    let res = segment_triangle(&q.a, &q.d, q.dd, &tris[k as usize]);
                    let d = res.d2.sqrt();
                    best = d;
                    best_rec = Some((k, res.s, res.q, d));
                }
                for i in 0.. {
                    if i >= len {
                        break;
                    }
                    // The entry at i may be split several times in place.
                    loop {
                        let thr = tol.thr(best.min(r));
                        let c = list[i];
                        if c.d - (path - c.stamp) - BOUND_EPS > thr {
                            break;
                        }
                        if c.count == 0 {
                            // The entry's separating plane first (it holds at every
                            // pose), then a fresh BVH bound, valid up to `p`, with a
                            // fresh plane; split when neither can exclude the node.
                            let sep = separating_bound(&c, &q.a, &q.d);
                            if sep - BOUND_EPS > thr {
                                list[i].d = sep;
                                list[i].stamp = path;
                                break;
                            }
                            let p = thr + rho;
                            let (fresh, m, h) = mesh.bvh.node_bound(&q, c.first, p, thr);
                            let fresh = fresh.min(p);
                            if fresh > thr {
                                list[i].d = fresh;
                                list[i].stamp = path;
                                list[i].sep_n = m;
                                list[i].sep_h = h;
                                break;
                            }
                            if len == list.len() {
                                overflow = true;
                                break;
                            }
                            ws.stats.expansions += 1;
                            let (c0, _) = mesh.bvh.node_span(c.first);
                            list[i] = node_entry(&mesh.bvh, &q, c0, p, thr, path);
                            list[len] = node_entry(&mesh.bvh, &q, c0 + 1, p, thr, path);
                            len += 1;
                            continue;
                        }
                        // A fresh bound from the leaf's separating plane: it follows
                        // the surface instead of loosening by the whole motion.
                        let sep = separating_bound(&c, &q.a, &q.d);
                        if sep - BOUND_EPS > thr {
                            list[i].d = sep;
                            list[i].stamp = path;
                            break;
                        }
                        let mut key = f64::INFINITY;
                        let mut leaf_dir = V::zeros();
                        let mut leaf_best = f64::INFINITY;
                        for k in c.first..c.first + c.count {
                            let t = &tris[k as usize];
                            let pl = plane_lower_bound(&q.a, &q.d, t);
                            if pl > tol.thr(best.min(r)) {
                                key = key.min(pl);
                                continue;
                            }
                            ws.stats.triangles_tested += 1;
                            let res = segment_triangle(&q.a, &q.d, q.dd, t);
                            let d = res.d2.sqrt();
                            key = key.min(d);
                            if d < leaf_best {
                                leaf_best = d;
                                leaf_dir = pair_direction(&(q.a + q.d * res.s), &res.q);
                            }
                            if d < best {
                                best = d;
                                best_rec = Some((k, res.s, res.q, d));
                            }
                        }
                        list[i].d = key;
                        list[i].stamp = path;
                        if leaf_best.is_finite() {
                            list[i].sep_n = leaf_dir;
                            list[i].sep_h = separating_offset(tris, c.first, c.count, &leaf_dir);
                        }
                        break;
                    }
                    if overflow {
                        break;
                    }
                }
                slot.len = len;
                // Every skipped entry or triangle had a bound above
                // `min(best, r) - tol`, every unlisted triangle is at least `lim` away.
                if overflow {
                    // The list is full: search again.
                    ws.stats.overflows += 1;
                } else if tol.thr(best) <= lim {
                    served = true;
                    slot.ttl = 0.5 * (lim - tol.thr(best));
                    if best <= r {
                        found = best_rec;
                    }
                } else if lim > r {
                    served = true;
                    slot.ttl = lim - r;
                }
                if served {
                    ws.stats.cache_hits += 1;
                    if let Some((k, ..)) = best_rec {
                        slot.last = k;
                    }
                }
            }
            if !served {
                ws.stats.rebuilds += 1;
                ws.stats.refreshes += refresh as u64;
                let mut v = LeafVisitor {
                    bvh: &mesh.bvh,
                    tris,
                    q,
                    r,
                    rho: ws.coherence.rho_m,
                    rho_far: ws.coherence.rho_far_m,
                    tol,
                    list,
                    len: 0,
                    best_d: f64::INFINITY,
                    best_k: u32::MAX,
                    tested: 0,
                };
                // Seed: the previous closest triangle bounds the search from the start.
                if (slot.last as usize) < tris.len() {
                    let k = slot.last;
                    v.tested += 1;
                    v.best_d = segment_triangle(&q.a, &q.d, q.dd, &tris[k as usize])
                        .d2
                        .sqrt();
                    v.best_k = k;
                }
                mesh.bvh.traverse(&q, &mut v, &mut trav);
                let d_cut = v.prune();
                let (len, best_d, best_k) = (v.len, v.best_d, v.best_k);
                ws.stats.rebuild_entries += len as u64;
                ws.stats.triangles_tested += v.tested;
                if best_d <= r && (best_k as usize) < tris.len() {
                    let res = segment_triangle(&q.a, &q.d, q.dd, &tris[best_k as usize]);
                    found = Some((best_k, res.s, res.q, res.d2.sqrt()));
                }
                slot.valid = true;
                slot.q0 = q;
                slot.q_prev = q;
                slot.path = 0.0;
                slot.d_cut = d_cut;
                slot.ttl = if best_d <= r {
                    0.5 * (d_cut - tol.thr(best_d))
                } else {
                    d_cut - r
                };
                slot.ttl0 = slot.ttl;
                slot.len = len;
                slot.last = best_k;
            }
            if let Some((k, s, p_mesh, d)) = found {
                let tri = &tris[k as usize];
                let p_axis = q.a + q.d * s;
                let diff = p_axis - p_mesh;
                // Normalise by the length of the difference itself (not by `d`, which
                // can differ from it by rounding when both are tiny).
                let diff_len = diff.norm();
                let normal = if diff_len > NORMAL_EPS_M {
                    diff / diff_len
                } else {
                    // Face normal toward the side holding most of the sub-segment:
                    // the sign of (signed distance of a) + (signed distance of b).
                    let da = tri.n.dot(&(q.a - tri.v0));
                    let db = da + tri.n.dot(&q.d);
                    if da + db < 0.0 { -tri.n } else { tri.n }
                };
                let clearance = d - sub.radius_m;
                ws.pairs.push(ContactPair {
                    capsule: sub.capsule,
                    sub_segment: sub.index,
                    mesh: mi as u16,
                    triangle: mesh.bvh.order[k as usize],
                    p_tool_robot: Point3::from(p_axis),
                    p_tool_tool: sub.a_tool + (sub.b_tool - sub.a_tool) * s,
                    p_surface_robot: Point3::from(p_mesh),
                    normal_robot: normal,
                    axis_distance_m: d,
                    clearance_m: clearance,
                    slack_m: clearance - mesh.margin_m() - tol.at(d),
                });
            }
        }
    }
    ws.stats.nodes_visited = trav.nodes;
    let max = settings.max_pairs;
    if ws.pairs.len() > max {
        ws.dropped = ws.pairs.len() - max;
        ws.pairs
            .select_nth_unstable_by(max - 1, |p, q| p.slack_m.total_cmp(&q.slack_m));
        ws.pairs.truncate(max);
        ws.pairs
            .sort_unstable_by_key(|p| (p.capsule, p.sub_segment, p.mesh));
    }
    Ok(ws.pairs.len())
}
