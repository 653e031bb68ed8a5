//! The bounding-volume hierarchy over an anatomy mesh's triangles.
//!
//! Binary tree, built top-down like a covariance tree: each node's triangles are split
//! at the median of their centroids projected on the principal axis (largest
//! eigenvector of the centroid covariance). The median split halves the triangle
//! count at every level, so the depth is at most `ceil(log2(n / LEAF_SIZE)) + 1`
//! (≤ 31 for any `u32` count), well within the fixed traversal stack of
//! [`MAX_DEPTH`] entries.
//!
//! Each node stores two bounds in `f32`, rounded outward so that the lower bound they
//! give stays conservative:
//! * a bounding sphere (centre, radius): `dist(segment, centre) - radius`;
//! * a surface-aligned slab `[lo, hi]` along a node normal `n` (`|n| <= 1`): the thinner
//!   of the slabs along the area-weighted mean face normal and along the smallest
//!   eigenvector of the vertex covariance (the covariance tree's local z axis). For a
//!   near-planar patch this bound is the exact plane distance, which is what keeps the
//!   search cheap when a tool shaft runs parallel to a wall.
//!
//! The lower bound of a node combines them: the exact minimum over the segment of
//! the larger of the two gaps, and, for a node whose radius is at most half the
//! segment's length, the distance to its lens (the part of the ball on the inner side
//! of the slab face that faces the segment), bounded from below by tangent lines of
//! that convex distance (`SegQuery::lens_bound`). Minus 1 pm (absorbs the f64
//! rounding of the bound computation so that pruning stays conservative). The bound
//! comes with a separating plane of the node (the lens' supporting plane or the slab
//! face), which the pair search caches to bound the node again at later poses.
//!
//! Traversal is depth-first, nearest child first, with the caller's pruning distance
//! re-read at every pop (it shrinks as better triangles are found). Zero allocation.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use super::kernel::TriData;

type V = Vector3<f64>;

/// Maximum tree depth; the traversal stack is an array of this many entries.
pub(crate) const MAX_DEPTH: usize = 64;
/// Triangles per leaf (at most).
pub(crate) const LEAF_SIZE: usize = 4;
/// The lens bound is tried only for nodes whose radius is at most half the segment's
/// length (this is `(1/4)^2`, compared with `radius^2 / |d|^2`). Why: a larger node
/// under a segment almost always holds triangles near the minimum, where no bound can
/// exclude it, and the evaluations were wasted (TRIDENT, coarse cavities: up to 25 %
/// slower without this limit, the same speed on the dense meshes).
const LENS_RADIUS_SQ: f64 = 0.0625;
/// Cutting-plane steps of the lens bound ([`SegQuery`]'s `lens_bound`).
const LENS_STEPS: usize = 6;
/// Safety margin subtracted from every lower bound (m).
pub(crate) const BOUND_EPS: f64 = 1e-12;

#[derive(Clone, Copy, Debug)]
pub(crate) struct Node {
    center: [f32; 3],
    radius: f32,
    normal: [f32; 3],
    slab_lo: f32,
    slab_hi: f32,
    /// Leaf: first triangle (leaf order). Inner: index of the first child (the second
    /// child follows it).
    first: u32,
    /// Leaf: number of triangles (> 0). Inner: 0.
    count: u32,
}

/// Per-query segment data for the node bounds.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SegQuery {
    pub a: V,
    pub d: V,
    pub dd: f64,
    inv_dd: f64,
}

impl SegQuery {
    pub fn new(a: V, b: V) -> Self {
        let d = b - a;
        let dd = d.norm_squared();
        Self {
            a,
            d,
            dd,
            inv_dd: if dd > 0.0 { 1.0 / dd } else { 0.0 },
        }
    }

    /// Largest distance any point of this segment moved relative to `other` (m): the
    /// segment-to-anything distance is 1-Lipschitz in this quantity.
    pub fn displacement_from(&self, other: &SegQuery) -> f64 {
        let da = (self.a - other.a).norm();
        let db = ((self.a + self.d) - (other.a + other.d)).norm();
        da.max(db)
    }

    /// A lower bound on the distance from this segment to any triangle of node `n`,
    /// valid for the pruning decision at distance `p` (m) and at every smaller one:
    /// when the value exceeds `p' <= p`, every triangle of the node is farther than
    /// `p'` (when the segment lies on one side of the node's slab the value is a lower
    /// bound whatever `p` is).
    ///
    /// Every point `x` is at least `f(x) = |x - centre| - radius` and at least the slab
    /// gap `g(x)` from the node's triangles, so at least `max(f, g)`. Along the
    /// segment `x(t)`, `f` is convex and, for a segment on one side of the slab, `g` is
    /// linear: the minimum of `max(f, g)` is then at the sphere's nearest parameter,
    /// at the end where `g` is smallest, or where the two cross (a quadratic), and it
    /// is computed exactly (at the crossing, `min(f, g)` at the computed root, which is
    /// a lower bound wherever rounding puts the root). This is far tighter than
    /// `max(min f, min g)` for a shaft tilted over a near-planar wall, where the slab
    /// gap alone is the gap at the segment's lowest point even for a node under its
    /// highest one: that looseness left coarse nodes unpruned and made the search cost
    /// grow with the triangle density.
    ///
    /// A segment that crosses the slab keeps the bound `max(min f, min over I of g)`
    /// with `I` the part of the segment inside the ball of radius `radius + p` (a
    /// point outside it is farther than `p` whatever the slab says).
    #[inline]
    fn lower_bound(&self, n: &Node, p: f64, floor: f64) -> f64 {
        self.bound(n, p, floor, floor).0
    }

    /// [`Self::lower_bound`] with a separating plane `(m, h)` of the node (`m · y <= h`
    /// on its triangles, `|m| <= 1`): the lens' supporting plane when the lens bound
    /// was computed, else the slab face that faces the segment.
    #[inline]
    fn bound(&self, n: &Node, p: f64, floor: f64, lens_below: f64) -> (f64, V, f64) {
        let c = V::new(n.center[0] as f64, n.center[1] as f64, n.center[2] as f64);
        let r = n.radius as f64;
        let ac = self.a - c;
        let b = ac.dot(&self.d);
        let tf = (-b * self.inv_dd).clamp(0.0, 1.0);
        let f_at = |t: f64| (ac + self.d * t).norm() - r;
        let f_min = f_at(tf);
        if f_min > p {
            return (f_min - BOUND_EPS, V::zeros(), f64::INFINITY);
        }
        let nn = V::new(n.normal[0] as f64, n.normal[1] as f64, n.normal[2] as f64);
        let (lo, hi) = (n.slab_lo as f64, n.slab_hi as f64);
        let pa = nn.dot(&self.a);
        let pd = nn.dot(&self.d);
        let pb = pa + pd;
        // g(t) = u0 + u1 t when the whole segment is on one side of the slab.
        let side = if pa.min(pb) > hi {
            Some((pa - hi, pd))
        } else if pa.max(pb) < lo {
            Some((lo - pa, -pd))
        } else {
            None
        };
        // The face of the slab that faces the segment (the larger end gap).
        let (u_face, h_face) = facing_face(&nn, lo, hi, pa, pb);
        let lens = |old: f64| -> (f64, V, f64) {
            // The lens lies in the ball, so the segment comes within f_min + 2 r of it:
            // when that is not above `floor` the lens cannot change a decision.
            // (A node without a slab has a zero face, and `lens_bound` declines it.)
            if old > lens_below || f_min + 2.0 * r <= floor || r * r > LENS_RADIUS_SQ * self.dd {
                return (old - BOUND_EPS, u_face, h_face);
            }
            match self.lens_bound(&c, r, &u_face, h_face, tf, p, floor) {
                Some((k, m, h)) if k > old => (k - BOUND_EPS, m, h),
                Some((_, m, h)) => (old - BOUND_EPS, m, h),
                None => (old - BOUND_EPS, u_face, h_face),
            }
        };
        if let Some((u0, u1)) = side {
            let g_at = |t: f64| u0 + u1 * t;
            let g_tf = g_at(tf);
            if g_tf <= f_min {
                return lens(f_min);
            }
            if u1 == 0.0 {
                return lens(g_tf);
            }
            // g decreases toward tg; on [tf, tg] f does not decrease.
            let tg = if u1 > 0.0 { 0.0 } else { 1.0 };
            let (f_tg, g_tg) = (f_at(tg), g_at(tg));
            if g_tg >= f_tg {
                return lens(g_tg);
            }
            // Crossing |x(t) - c| = r + g(t): A t^2 + B t + C = 0.
            let k0 = r + u0;
            let qa = self.dd - u1 * u1;
            let qb = 2.0 * (b - k0 * u1);
            let qc = ac.norm_squared() - k0 * k0;
            let (t_lo, t_hi) = if tf < tg { (tf, tg) } else { (tg, tf) };
            let mut best = g_tg.max(f_min); // always valid (see above)
            let mut try_root = |t: f64| {
                if t.is_finite() && t >= t_lo - 1e-9 && t <= t_hi + 1e-9 {
                    let t = t.clamp(t_lo, t_hi);
                    best = best.max(f_at(t).min(g_at(t)));
                }
            };
            if qa.abs() > 1e-12 * self.dd {
                let disc = qb * qb - 4.0 * qa * qc;
                if disc >= 0.0 {
                    let h = disc.sqrt();
                    try_root((-qb - h) / (2.0 * qa));
                    try_root((-qb + h) / (2.0 * qa));
                }
            } else if qb != 0.0 {
                try_root(-qc / qb);
            }
            return lens(best);
        }
        // I = {t in [0, 1] : |a + t d - c| <= r + p}; non-empty (contains the nearest
        // parameter above). Widened by 1e-9 on each side against root rounding.
        let (t0, t1) = if self.dd > 0.0 && p.is_finite() {
            let rp = r + p;
            let disc = (b * b - self.dd * (ac.norm_squared() - rp * rp)).max(0.0);
            let h = disc.sqrt();
            (
                ((-b - h) * self.inv_dd - 1e-9).max(0.0),
                ((-b + h) * self.inv_dd + 1e-9).min(1.0),
            )
        } else {
            (0.0, 1.0)
        };
        let (p0, p1) = (pa + pd * t0, pa + pd * t1);
        let slab = (lo - p0.max(p1)).max(p0.min(p1) - hi);
        lens(f_min.max(slab))
    }

    /// A lower bound on the distance from this segment to the lens
    /// `K = ball(c, r) ∩ {y : n · y <= h}` (`0 < |n| <= 1`), which holds the node's
    /// triangles, with a supporting plane `(m, h_m)` of `K` (`m · y <= h_m` on `K`,
    /// `m` unit) facing the segment's nearest evaluated point; `None` when the lens is
    /// degenerate (rounding), when the ball lies inside the half-space (the sphere
    /// bound is then the lens bound), or when the segment comes within `floor` of `K`
    /// (the bound cannot exceed `floor`, and the caller keeps its other bounds).
    ///
    /// Why: the sphere and slab bounds each see half of the node's shape, and for a
    /// shaft tilted over a small curved patch their combination is loose by up to the
    /// sphere radius times the tilt (30 to 100 µm for 0.2 mm nodes under the 5 mm
    /// sub-segments of the phantom's resampled tube walls); that looseness filled the
    /// candidate lists with nodes and leaves that could not hold the minimum.
    ///
    /// The distance `k(s) = dist(a + s d, K)` is convex in `s` (distance to a convex
    /// set) and differentiable wherever it is positive, with slope
    /// `d · (x - P(x)) / k` (`P`: the projection onto `K`, in closed form: the ball's
    /// projection when it lies in the half-space, else the plane's projection when it
    /// lies in the ball, else the nearest point of the circle where the plane cuts the
    /// sphere). Every tangent line of a convex function lies below it, so the largest
    /// of the tangent lines at the evaluated parameters is a lower bound over the
    /// whole segment; its minimum over `[0, 1]` is the value returned (cutting planes
    /// in 1D: the tangent at `t0` (the parameter nearest to the centre) and at the end
    /// its slope points to, then at the crossing of the two innermost tangents, at most
    /// [`LENS_STEPS`] times, stopping early when the bound exceeds `p` or is within
    /// 0.1 µm of the smallest evaluated distance).
    #[allow(clippy::too_many_arguments)]
    #[inline]
    fn lens_bound(
        &self,
        c: &V,
        r: f64,
        n: &V,
        h: f64,
        t0: f64,
        p: f64,
        floor: f64,
    ) -> Option<(f64, V, f64)> {
        let len = n.norm();
        if len == 0.0 || !len.is_finite() {
            return None;
        }
        let u = n / len;
        let h = h / len;
        // Plane offset from the centre along u; the plane must cut the ball.
        let off = h - u.dot(c);
        if off <= -r || off >= r {
            return None;
        }
        let cp = c + u * off;
        let rd = (r * r - off * off).sqrt();
        // (distance, slope, x - P(x)) at parameter s; None on a rounding-degenerate
        // point; distance 0 inside K.
        let eval = |s: f64| -> Option<(f64, f64, V, V)> {
            let x = self.a + self.d * s;
            let xc = x - c;
            let lc = xc.norm();
            let g = u.dot(&x) - h;
            let proj = if lc > r && u.dot(&xc) * r <= off * lc {
                c + xc * (r / lc) // the ball's projection lies in the half-space
            } else if lc <= r && g <= 0.0 {
                return Some((0.0, 0.0, V::zeros(), x)); // inside K
            } else {
                let w = (x - cp) - u * g;
                let lat = w.norm();
                if g > 0.0 && lat <= rd {
                    x - u * g // the plane's projection lies in the ball
                } else if lat > 0.0 {
                    cp + w * (rd / lat) // on the circle
                } else {
                    return None;
                }
            };
            let v = x - proj;
            let k = v.norm();
            if k == 0.0 {
                return Some((0.0, 0.0, V::zeros(), x));
            }
            Some((k, self.d.dot(&v) / k, v / k, proj))
        };
        let plane = |m: V, q: V| (m, m.dot(&q));
        let (k, sk, m, q) = eval(t0)?;
        if k <= floor {
            return None;
        }
        let mut best = (k, m, q);
        // The other bracket end: toward decreasing k.
        let (mut tl, mut kl, mut sl, mut tr, mut kr, mut sr);
        if sk >= 0.0 {
            if t0 == 0.0 {
                let (m, h) = plane(m, q);
                return Some((k, m, h)); // non-decreasing from the start
            }
            (tr, kr, sr) = (t0, k, sk);
            let (k0, s0, m0, q0) = eval(0.0)?;
            if k0 <= floor {
                return None;
            }
            if k0 < best.0 {
                best = (k0, m0, q0);
            }
            if s0 >= 0.0 {
                let (m, h) = plane(m0, q0);
                return Some((k0, m, h));
            }
            (tl, kl, sl) = (0.0, k0, s0);
        } else {
            if t0 == 1.0 {
                let (m, h) = plane(m, q);
                return Some((k, m, h));
            }
            (tl, kl, sl) = (t0, k, sk);
            let (k1, s1, m1, q1) = eval(1.0)?;
            if k1 <= floor {
                return None;
            }
            if k1 < best.0 {
                best = (k1, m1, q1);
            }
            if s1 <= 0.0 {
                let (m, h) = plane(m1, q1);
                return Some((k1, m, h));
            }
            (tr, kr, sr) = (1.0, k1, s1);
        }
        let mut lower;
        let mut steps = 0;
        loop {
            // Crossing of the two tangents: kl + sl (t - tl) = kr + sr (t - tr).
            let t = ((kr - kl + sl * tl - sr * tr) / (sl - sr)).clamp(tl, tr);
            lower = (kl + sl * (t - tl)).max(kr + sr * (t - tr)).max(0.0);
            if lower > p || best.0 - lower < 1e-7 || steps == LENS_STEPS {
                break;
            }
            steps += 1;
            let (k, sk, m, q) = eval(t)?;
            if k < best.0 {
                best = (k, m, q);
            }
            if best.0 <= floor {
                return None;
            }
            if sk == 0.0 {
                lower = k;
                break;
            }
            if sk < 0.0 {
                (tl, kl, sl) = (t, k, sk);
            } else {
                (tr, kr, sr) = (t, k, sk);
            }
        }
        let (m, h) = plane(best.1, best.2);
        Some((lower, m, h))
    }
}

/// The face of the slab `lo <= n · y <= hi` that faces a segment whose ends project to
/// `pa`, `pb` on `n` (the side with the larger end gap), as a half-space `m · y <= h`
/// holding the slab; `(0, +inf)` for a node without a slab (zero normal).
#[inline]
fn facing_face(n: &V, lo: f64, hi: f64, pa: f64, pb: f64) -> (V, f64) {
    if n.norm_squared() == 0.0 {
        (V::zeros(), f64::INFINITY)
    } else if pa.min(pb) - hi >= lo - pa.max(pb) {
        (*n, hi)
    } else {
        (-n, -lo)
    }
}

/// What a traversal reports to its caller.
pub(crate) trait Visitor {
    /// Current pruning distance (m): nodes whose lower bound exceeds it are skipped.
    fn prune(&self) -> f64;
    /// The smallest distance (m, `<= prune()`) the caller will compare a node bound
    /// with: a bound that cannot exceed it need not be computed more tightly. By
    /// default `prune()`.
    #[inline]
    fn floor(&self) -> f64 {
        self.prune()
    }
    /// A reached INNER node `node` with lower bound `lb` (m, `lb <= prune()`): return
    /// `true` to take it over instead of descending it (the visitor then answers for
    /// its triangles, e.g. by keeping it in a candidate list). By default `false`.
    #[inline]
    fn defer(&mut self, _node: u32, _lb: f64) -> bool {
        false
    }
    /// A triangle of a reached leaf, by leaf-order index.
    fn triangle(&mut self, k: u32);
    /// A reached leaf: triangles `first..first + count` (leaf order). By default each
    /// is passed to [`Visitor::triangle`].
    #[inline]
    fn leaf(&mut self, first: u32, count: u32) {
        for k in first..first + count {
            self.triangle(k);
        }
    }
}

/// Traversal counters.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct TraversalStats {
    pub nodes: u64,
    pub leaves: u64,
}

#[derive(Clone, Debug)]
pub(crate) struct Bvh {
    nodes: Vec<Node>,
    /// Triangle data in leaf order.
    pub tris: Vec<TriData>,
    /// Leaf order -> triangle index in the mesh.
    pub order: Vec<u32>,
    depth: usize,
}

fn round_down(x: f64) -> f32 {
    let y = x as f32;
    if y as f64 > x { y.next_down() } else { y }
}

fn round_up(x: f64) -> f32 {
    let y = x as f32;
    if (y as f64) < x { y.next_up() } else { y }
}

impl Bvh {
    /// Builds the tree over `tris` (mesh order). `tris` must be non-empty.
    pub fn build(tris: &[TriData]) -> Self {
        let n = tris.len();
        let mut idx: Vec<u32> = (0..n as u32).collect();
        let centroids: Vec<V> = tris.iter().map(|t| t.v0 + (t.e1 + t.e2) / 3.0).collect();
        let mut nodes = Vec::with_capacity(2 * n / LEAF_SIZE + 2);
        nodes.push(Node {
            center: [0.0; 3],
            radius: 0.0,
            normal: [0.0; 3],
            slab_lo: 0.0,
            slab_hi: 0.0,
            first: 0,
            count: 0,
        });
        let mut depth = 0;
        // Explicit work stack: (node index, range start, range end, depth).
        let mut work = vec![(0usize, 0usize, n, 1usize)];
        while let Some((ni, lo, hi, d)) = work.pop() {
            depth = depth.max(d);
            let range = &mut idx[lo..hi];
            nodes[ni] = Self::bounds(tris, range);
            if hi - lo <= LEAF_SIZE || d >= MAX_DEPTH - 1 {
                nodes[ni].first = lo as u32;
                nodes[ni].count = (hi - lo) as u32;
                continue;
            }
            // Principal axis of the centroids.
            let mean = range.iter().map(|&i| centroids[i as usize]).sum::<V>() / range.len() as f64;
            let mut cov = Matrix3::zeros();
            for &i in range.iter() {
                let r = centroids[i as usize] - mean;
                cov += r * r.transpose();
            }
            let eig = SymmetricEigen::new(cov);
            let mut k = 0;
            for j in 1..3 {
                if eig.eigenvalues[j] > eig.eigenvalues[k] {
                    k = j;
                }
            }
            let mut axis: V = eig.eigenvectors.column(k).into_owned();
            if !axis.iter().all(|x| x.is_finite()) || axis.norm_squared() == 0.0 {
                axis = V::x();
            }
            let mid = range.len() / 2;
            range.select_nth_unstable_by(mid, |&p, &q| {
                let kp = centroids[p as usize].dot(&axis);
                let kq = centroids[q as usize].dot(&axis);
                kp.total_cmp(&kq)
            });
            let child = nodes.len();
            nodes[ni].first = child as u32;
            nodes[ni].count = 0;
            let blank = nodes[ni];
            nodes.push(blank);
            nodes.push(blank);
            work.push((child + 1, lo + mid, hi, d + 1));
            work.push((child, lo, lo + mid, d + 1));
        }
        let tris_ordered = idx.iter().map(|&i| tris[i as usize]).collect();
        Self {
            nodes,
            tris: tris_ordered,
            order: idx,
            depth,
        }
    }

    /// Sphere and slab of a set of triangles, rounded outward to f32.
    fn bounds(tris: &[TriData], range: &[u32]) -> Node {
        let verts = || range.iter().flat_map(|&i| tris[i as usize].vertices());
        let mut lo = V::repeat(f64::INFINITY);
        let mut hi = V::repeat(f64::NEG_INFINITY);
        for p in verts() {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        let c = (lo + hi) * 0.5;
        let c32 = [c.x as f32, c.y as f32, c.z as f32];
        let c64 = V::new(c32[0] as f64, c32[1] as f64, c32[2] as f64);
        let r = verts().map(|p| (p - c64).norm()).fold(0.0, f64::max);
        // Radius: outward rounding plus a relative margin for the f64 norm rounding.
        let radius = round_up(r * (1.0 + 1e-12));

        // Slab normal candidates.
        let mut mean_n = V::zeros();
        let mut mean_p = V::zeros();
        let mut count = 0.0;
        for &i in range {
            let t = &tris[i as usize];
            mean_n += t.e1.cross(&t.e2); // area-weighted (x2)
            for p in t.vertices() {
                mean_p += p;
                count += 1.0;
            }
        }
        mean_p /= count;
        let mut cov = Matrix3::zeros();
        for p in verts() {
            let r = p - mean_p;
            cov += r * r.transpose();
        }
        let eig = SymmetricEigen::new(cov);
        let mut k = 0;
        for j in 1..3 {
            if eig.eigenvalues[j] < eig.eigenvalues[k] {
                k = j;
            }
        }
        let cov_n: V = eig.eigenvectors.column(k).into_owned();
        let mut best: Option<([f32; 3], f32, f32)> = None;
        for cand in [mean_n, cov_n] {
            let len = cand.norm();
            if !(len.is_finite() && len > 0.0) {
                continue;
            }
            let u = cand / len * (1.0 - 1e-6);
            let n32 = [u.x as f32, u.y as f32, u.z as f32];
            let n64 = V::new(n32[0] as f64, n32[1] as f64, n32[2] as f64);
            if n64.norm() > 1.0 {
                continue; // cannot happen with the 1e-6 shrink; keeps the bound honest
            }
            let (mut s_lo, mut s_hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for p in verts() {
                let s = n64.dot(&p);
                s_lo = s_lo.min(s);
                s_hi = s_hi.max(s);
            }
            // Outward by a relative 1e-12 of the coordinate size for f64 rounding.
            let pad = 1e-12 * (1.0 + s_lo.abs().max(s_hi.abs()));
            let (l32, h32) = (round_down(s_lo - pad), round_up(s_hi + pad));
            if best.is_none_or(|(_, bl, bh)| (h32 - l32) < (bh - bl)) {
                best = Some((n32, l32, h32));
            }
        }
        // Fallback: a zero normal gives the slab [0, 0], i.e. bound 0 (never prunes).
        let (normal, slab_lo, slab_hi) = best.unwrap_or(([0.0; 3], 0.0, 0.0));
        Node {
            center: c32,
            radius,
            normal,
            slab_lo,
            slab_hi,
            first: 0,
            count: 0,
        }
    }

    /// Tree depth (levels, the root is level 1).
    pub fn depth(&self) -> usize {
        self.depth
    }

    /// Visits every leaf whose lower bound does not exceed `v.prune()`, nearest child
    /// first. Zero allocation; the stack holds at most one deferred sibling per level.
    #[inline]
    pub fn traverse<T: Visitor>(&self, q: &SegQuery, v: &mut T, stats: &mut TraversalStats) {
        let mut stack = [(0u32, 0.0f64); MAX_DEPTH];
        let mut sp = 0usize;
        let mut node = 0usize;
        stats.nodes += 1;
        let mut lb = q.lower_bound(&self.nodes[0], v.prune(), v.floor());
        if lb > v.prune() {
            return;
        }
        loop {
            let n = &self.nodes[node];
            if n.count > 0 {
                stats.leaves += 1;
                v.leaf(n.first, n.count);
            } else if !v.defer(node as u32, lb) {
                let c0 = n.first as usize;
                let prune = v.prune();
                let floor = v.floor();
                let l0 = q.lower_bound(&self.nodes[c0], prune, floor);
                let l1 = q.lower_bound(&self.nodes[c0 + 1], prune, floor);
                stats.nodes += 2;
                let (near, ln, far, lf) = if l0 <= l1 {
                    (c0, l0, c0 + 1, l1)
                } else {
                    (c0 + 1, l1, c0, l0)
                };
                if ln <= prune {
                    if lf <= prune && sp < MAX_DEPTH {
                        stack[sp] = (far as u32, lf);
                        sp += 1;
                    }
                    node = near;
                    lb = ln;
                    continue;
                }
            }
            // Pop the next deferred node still worth visiting.
            loop {
                if sp == 0 {
                    return;
                }
                sp -= 1;
                let (cand, l) = stack[sp];
                if l <= v.prune() {
                    node = cand as usize;
                    lb = l;
                    break;
                }
            }
        }
    }

    /// Lower bound (m) of node `node` for the segment, valid for pruning at `p` and
    /// below (see [`SegQuery`]'s bound; `min(bound, p)` is a lower bound on the
    /// distance of every triangle of the node), computed tightly only above `floor`,
    /// with a separating plane `(m, h)` of the node (`m · y <= h` for every point `y`
    /// of its triangles, `|m| <= 1`; `(0, +inf)` when unknown), which bounds the
    /// distance at every later pose: `m · x - h` for a point `x`.
    #[inline]
    pub fn node_bound(&self, q: &SegQuery, node: u32, p: f64, floor: f64) -> (f64, V, f64) {
        q.bound(&self.nodes[node as usize], p, floor, p)
    }

    /// A separating plane of node `node` for the segment: `(n, h)` with `n · y <= h`
    /// for every vertex `y` of the node's triangles and `|n| <= 1`, so every point `x`
    /// is at least `n · x - h` from them (a bound that holds at every pose). It is
    /// the face of the node's slab that faces the segment (the side giving the larger
    /// bound at the segment's ends); a node without a slab gives `(0, +inf)`.
    #[inline]
    pub fn node_plane(&self, q: &SegQuery, node: u32) -> (V, f64) {
        let n = &self.nodes[node as usize];
        let nn = V::new(n.normal[0] as f64, n.normal[1] as f64, n.normal[2] as f64);
        let pa = nn.dot(&q.a);
        facing_face(
            &nn,
            n.slab_lo as f64,
            n.slab_hi as f64,
            pa,
            pa + nn.dot(&q.d),
        )
    }

    /// `(first, count)` of node `node`: a leaf's triangles `first..first + count`
    /// (leaf order, `count > 0`), or for an inner node (`count == 0`) the index of its
    /// first child (the second is `first + 1`).
    #[inline]
    pub fn node_span(&self, node: u32) -> (u32, u32) {
        let n = &self.nodes[node as usize];
        (n.first, n.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::kernel::segment_triangle;
    use proptest::prelude::*;

    /// A small near-planar patch of `n` triangles (a cluster, like a BVH node's).
    fn patch(c: &[f64], n: usize) -> Vec<TriData> {
        let mut out = Vec::new();
        let (tilt_x, tilt_y, bump) = (c[0], c[1], c[2] * 1e-3);
        let h =
            |x: f64, y: f64| tilt_x * x + tilt_y * y + bump * (40.0 * x).sin() * (30.0 * y).cos();
        let s = 2e-3 * (0.2 + c[3].abs());
        for i in 0..n {
            let (x, y) = ((i % 3) as f64 * s, (i / 3) as f64 * s);
            let p = |dx: f64, dy: f64| V::new(x + dx, y + dy, h(x + dx, y + dy));
            if let Some(t) = TriData::new(p(0.0, 0.0), p(s, 0.0), p(0.0, s)) {
                out.push(t);
            }
        }
        out
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]
        /// The node bound never exceeds the exact distance to the node's triangles
        /// (brute force with the exact kernel), for any pruning level `p` in the sense
        /// of its contract (`min(bound, p) <= d`).
        #[test]
        fn node_bound_is_a_lower_bound(
            c in proptest::collection::vec(-1.0f64..1.0, 10),
            n in 1usize..9,
            p_frac in 0.0f64..3.0,
        ) {
            let tris = patch(&c, n);
            prop_assume!(!tris.is_empty());
            let range: Vec<u32> = (0..tris.len() as u32).collect();
            let node = Bvh::bounds(&tris, &range);
            let scale = 1e-2;
            let a = V::new(c[4], c[5], c[6] * 0.5 + 0.3 * c[6].signum()) * scale;
            let b = a + V::new(c[7], c[8], c[9] * 0.3) * 1e-2;
            let q = SegQuery::new(a, b);
            let d = tris
                .iter()
                .map(|t| segment_triangle(&q.a, &q.d, q.dd, t).d2.sqrt())
                .fold(f64::INFINITY, f64::min);
            let p = d * p_frac;
            let lb = q.lower_bound(&node, p, 0.0);
            prop_assert!(lb.min(p) <= d + 1e-12, "bound {lb} > distance {d} (p = {p})");
            let lb_inf = q.lower_bound(&node, f64::INFINITY, 0.0);
            prop_assert!(lb_inf <= d + 1e-12, "bound {lb_inf} > distance {d} (p = inf)");
        }
    }

    /// The projection of `x` onto `ball(c, r) ∩ {y : u · y <= h}` (`u` unit) by
    /// Dykstra's alternating projections: an oracle independent of the closed form
    /// of `lens_bound` (converges to the projection onto the intersection).
    fn lens_projection(x: V, c: V, r: f64, u: V, h: f64) -> V {
        let proj_ball = |y: V| {
            let v = y - c;
            let l = v.norm();
            if l > r { c + v * (r / l) } else { y }
        };
        let proj_half = |y: V| {
            let g = u.dot(&y) - h;
            if g > 0.0 { y - u * g } else { y }
        };
        let (mut y, mut p, mut q) = (x, V::zeros(), V::zeros());
        for _ in 0..2000 {
            let z = proj_ball(y + p);
            p = y + p - z;
            let y_new = proj_half(z + q);
            q = z + q - y_new;
            if (y_new - y).norm() < 1e-16 {
                y = y_new;
                break;
            }
            y = y_new;
        }
        y
    }

    /// The node's ball and the slab face toward the segment, as `bound` takes them.
    fn lens_of(node: &Node, q: &SegQuery) -> (V, f64, V, f64) {
        let c = V::new(
            node.center[0] as f64,
            node.center[1] as f64,
            node.center[2] as f64,
        );
        let nn = V::new(
            node.normal[0] as f64,
            node.normal[1] as f64,
            node.normal[2] as f64,
        );
        let pa = nn.dot(&q.a);
        let (lo, hi) = (node.slab_lo as f64, node.slab_hi as f64);
        let (n, h) = facing_face(&nn, lo, hi, pa, pa + nn.dot(&q.d));
        (c, node.radius as f64, n, h)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(1000))]
        /// The lens bound against the oracle: never above the segment's distance to
        /// the lens (Dykstra projections, minimised over the segment by sampling and
        /// ternary search on the convex distance), hence never above the distance to
        /// the node's triangles; at most 1 µm below it (it stops at 0.1 µm or after
        /// `LENS_STEPS` steps); and its supporting plane holds every vertex of the
        /// node.
        #[test]
        fn lens_bound_against_dykstra(
            c in proptest::collection::vec(-1.0f64..1.0, 10),
            n in 1usize..9,
            lift in 0.0f64..1.0,
        ) {
            let tris = patch(&c, n);
            prop_assume!(!tris.is_empty());
            let range: Vec<u32> = (0..tris.len() as u32).collect();
            let node = Bvh::bounds(&tris, &range);
            // Segments from grazing to steep, 0.05 to 3 mm above the patch's plane.
            let a = V::new(c[4] * 4e-3, c[5] * 4e-3, (0.05 + 3.0 * lift * lift) * 1e-3 + 2e-3 * (c[0] + c[1]).abs());
            let b = a + V::new(c[7], c[8], c[9] * 0.3) * 1e-2;
            let q = SegQuery::new(a, b);
            let (cen, r, nf, hf) = lens_of(&node, &q);
            let u = nf / nf.norm();
            let hu = hf / nf.norm();
            let k_at = |s: f64| {
                let x = q.a + q.d * s;
                (x - lens_projection(x, cen, r, u, hu)).norm()
            };
            let samples = 200;
            let mut best = (f64::INFINITY, 0.0);
            for i in 0..=samples {
                let s = i as f64 / samples as f64;
                let k = k_at(s);
                if k < best.0 { best = (k, s); }
            }
            let (mut lo, mut hi) = ((best.1 - 1.0 / samples as f64).max(0.0), (best.1 + 1.0 / samples as f64).min(1.0));
            for _ in 0..60 {
                let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
                if k_at(m1) < k_at(m2) { hi = m2; } else { lo = m1; }
            }
            let k_min = best.0.min(k_at(0.5 * (lo + hi)));
            let ac = q.a - cen;
            let tf = (-ac.dot(&q.d) * q.inv_dd).clamp(0.0, 1.0);
            let d = tris
                .iter()
                .map(|t| segment_triangle(&q.a, &q.d, q.dd, t).d2.sqrt())
                .fold(f64::INFINITY, f64::min);
            if let Some((lb, m, h)) = q.lens_bound(&cen, r, &nf, hf, tf, f64::INFINITY, 0.0) {
                prop_assert!(lb <= k_min + 1e-12, "lens bound {lb} above the lens distance {k_min}");
                prop_assert!(lb <= d + 1e-12, "lens bound {lb} above the triangle distance {d}");
                prop_assert!(lb >= k_min - 1e-6, "lens bound {lb} far below the lens distance {k_min}");
                prop_assert!((m.norm() - 1.0).abs() < 1e-9, "plane normal not unit: {}", m.norm());
                for t in &tris {
                    for v in t.vertices() {
                        prop_assert!(m.dot(&v) <= h + 1e-12, "vertex beyond the plane by {}", m.dot(&v) - h);
                    }
                }
            }
            // The full node bound with the lens, for any `p` and `floor`.
            for (p, floor) in [(f64::INFINITY, 0.0), (d, 0.5 * d), (0.5 * d, 0.25 * d), (2.0 * d, d)] {
                let (lb, m, h) = q.bound(&node, p, floor, p);
                prop_assert!(lb.min(p) <= d + 1e-12, "bound {lb} > distance {d} (p = {p})");
                if h.is_finite() {
                    for t in &tris {
                        for v in t.vertices() {
                            prop_assert!(m.dot(&v) <= h + 1e-12);
                        }
                    }
                }
            }
        }
    }

    /// How much tighter the lens is than the sphere-and-slab bound on the case it was
    /// made for: a flat 0.4 mm square patch under a 5 mm sub-segment tilted by 0.1 rad,
    /// about 4 mm above it, the patch under the segment's higher part.
    #[test]
    fn lens_is_tight_under_a_tilted_shaft() {
        let s = 0.1e-3;
        let mut tris = Vec::new();
        for i in 0..4 {
            for j in 0..4 {
                let p = |dx: f64, dy: f64| V::new((i as f64 + dx) * s, (j as f64 + dy) * s, 0.0);
                tris.extend(TriData::new(p(0.0, 0.0), p(1.0, 0.0), p(0.0, 1.0)));
                tris.extend(TriData::new(p(1.0, 0.0), p(1.0, 1.0), p(0.0, 1.0)));
            }
        }
        let range: Vec<u32> = (0..tris.len() as u32).collect();
        let node = Bvh::bounds(&tris, &range);
        let dir = V::new(0.1f64.cos(), 0.0, -0.1f64.sin()) * 5e-3;
        let a = V::new(-1.0e-3, 0.2e-3, 4e-3);
        let q = SegQuery::new(a, a + dir);
        let d = tris
            .iter()
            .map(|t| segment_triangle(&q.a, &q.d, q.dd, t).d2.sqrt())
            .fold(f64::INFINITY, f64::min);
        let with = q.bound(&node, f64::INFINITY, 0.0, f64::INFINITY).0;
        let without = q.bound(&node, f64::INFINITY, 0.0, f64::NEG_INFINITY).0;
        assert!(with <= d + 1e-12 && without <= d + 1e-12);
        // The lens is (nearly) the disk circumscribing the square, radius 0.283 mm
        // against the square's 0.2 mm half-width, so under the tilt it comes closer
        // than the square by several µm; the bound must match the lens distance itself.
        let (cen, r, nf, hf) = lens_of(&node, &q);
        let (u, hu) = (nf / nf.norm(), hf / nf.norm());
        let k_min = (0..=20_000)
            .map(|i| {
                let x = q.a + q.d * (i as f64 / 20_000.0);
                (x - lens_projection(x, cen, r, u, hu)).norm()
            })
            .fold(f64::INFINITY, f64::min);
        println!(
            "distance {d}, lens distance {k_min}, lens bound {with}, sphere and slab {without}"
        );
        assert!(
            with <= k_min + 1e-12 && k_min - with < 1e-7,
            "lens bound {with} vs lens distance {k_min}"
        );
        assert!(
            d - without > 5.0 * (d - with),
            "sphere-and-slab bound {without} was expected to be much looser"
        );
    }
}
