//! Checks of the reference path at load: repeated points, a spline that strays from
//! the points it interpolates, a tip path that comes too close to the anatomy.
//!
//! The degree-5 interpolating spline ([`BSplinePath`]) is smooth through evenly spaced
//! points and rings (overshoots between points, along the whole path) when two points
//! are much closer than the others: on the TRIDENT path (3.5 mm spacing) one point
//! inserted 0.1 mm beside another moves the spline 3.9 mm off the designed corridor.
//! Hence three checks:
//!
//! * points closer than [`PATH_POINT_MIN_SPACING_FRACTION`] of the mean spacing of
//!   consecutive points, adjacent or not (a repeated point, or a path that loops back
//!   onto itself), are an error;
//! * a spline farther than [`PATH_DEVIATION_FRACTION`] of a segment's length from the
//!   straight segment between two consecutive points is a warning;
//! * a spline closer to an anatomy mesh than that mesh's margin plus the tip's radius
//!   is a warning: the tip following it exactly would be inside the margin (a
//!   necessary condition only: the rest of the tool is checked by
//!   [`super::sweep_path`], which needs the entry point and is not run at load).
//!
//! Both spline checks sample the spline by arc length with a step `h` of at most
//! [`PATH_CHECK_STEP_M`]. The distance from a moving point to a fixed set changes no
//! faster than the point moves, so between two samples the distance differs from the
//! nearer sample's by at most `h / 2`. Each check adds `h / 2` on the side of warning:
//! no crossing of a bound is missed, and a warning may come from a spline that stays
//! within `h / 2` on the safe side of the bound.

use nalgebra::Point3;

use super::warning::{num, with_unit};
use crate::geometry::{AnatomyMesh, ToolCapsule};
use crate::path::BSplinePath;

/// Two path points closer than this fraction of the mean distance between consecutive
/// points are an error, whether they are consecutive or not.
///
/// Why a tenth: on the TRIDENT path, a point inserted up to 0.1 mm (1/35 of the
/// spacing) beside another makes the spline leave the corridor by about 4 mm, and one
/// inserted 0.3 mm (a tenth) away still by 3.6 mm: closer than a tenth, a point is a
/// mistake (a repeated or mistyped point, a path that loops back), not a design. Paths
/// with uneven but deliberate spacing stay well above it; what is left between a tenth
/// and evenly spaced is the deviation warning's job.
pub const PATH_POINT_MIN_SPACING_FRACTION: f64 = 0.1;

/// The spline between two consecutive path points is warned about when it strays
/// farther than this fraction of their distance from the straight segment joining
/// them.
///
/// Why a tenth: a circular arc bulges from its chord by `tan(θ/4) / 2` of the chord
/// when it turns by `θ`; a tenth is a turn of 45° between two points, coarser than a
/// path is sampled when the points are meant to pin down the curve the tool follows.
/// Smooth designs stay far below it (the bundled paths: under 1 %, also with a point
/// added halfway along a segment), while the ringing of uneven spacing exceeds it: on
/// the bundled path a point 0.5 mm beside another (just beyond the near-duplicate
/// limit) makes the spline stray 1 mm, 24 % of a segment; on TRIDENT, a point 0.1 mm
/// beside another (rejected as a near-duplicate), 110 %.
pub const PATH_DEVIATION_FRACTION: f64 = 0.1;

/// Largest arc-length step `h` of the spline samples of the load's path checks, metres
/// (0.05 mm).
///
/// * **Deviation** ([`PATH_DEVIATION_FRACTION`]): each segment's spline is sampled at
///   `min(h, segment / 20)` of arc length (at most 4000 samples per segment; a spline
///   ringing wildly gets a coarser step and a wider margin); the distance of each
///   sample from the straight segment is measured.
/// * **Anatomy**: the whole spline is sampled at `h` (at most 40 000 samples: the
///   longest accepted path); at each sample, one BVH query per mesh asks whether the
///   mesh is within its margin plus the tip radius plus `h / 2`. The tip radius is the
///   largest radius of the capsules whose body contains the tool-frame origin (the
///   point that follows the path), 0 if none does.
///
/// The distance from a moving point to a fixed set changes no faster than the point
/// moves, so between two samples it differs from the nearer sample's by at most
/// `h / 2`. Both checks add `h / 2` on the side of warning: no crossing of a bound is
/// missed, and a warning may come from a spline that stays within `h / 2` on the safe
/// side of it.
pub const PATH_CHECK_STEP_M: f64 = 5e-5;

/// Most samples per segment of the deviation check (a spline ringing wildly between
/// two points has a huge arc length; the step grows, and so does the `h / 2` margin).
const MAX_DEVIATION_SAMPLES_PER_SEGMENT: usize = 4000;

/// Most samples of the whole path in the clearance check (2 m, the longest accepted
/// path, at [`PATH_CHECK_STEP_M`]).
const MAX_CLEARANCE_SAMPLES: usize = 40_000;

/// Two path points closer than [`PATH_POINT_MIN_SPACING_FRACTION`] of the mean spacing
/// of consecutive points (the closest such pair), as the scene file names them.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error(
    "`{first_key}` and `{second_key}` are {} apart, closer than {} ({} of the mean spacing of consecutive points, {}){}: a repeated point or a path that loops back onto itself; the spline through such points swings far from them",
    with_unit(*.distance, .unit),
    with_unit(*.limit, .unit),
    num(PATH_POINT_MIN_SPACING_FRACTION),
    with_unit(*.mean_spacing, .unit),
    if *.others > 0 { format!(" ({} other pairs too)", .others) } else { String::new() }
)]
pub struct ClosePathPoints {
    /// Zero-based index of the earlier point (in the file's order).
    pub first: usize,
    /// Zero-based index of the later point.
    pub second: usize,
    /// The earlier point as the file names it (`path.points[3]`, `path.file line 5`).
    pub first_key: String,
    /// The later point as the file names it.
    pub second_key: String,
    /// Their distance, file unit.
    pub distance: f64,
    /// The smallest accepted distance, file unit.
    pub limit: f64,
    /// The mean distance between consecutive points, file unit.
    pub mean_spacing: f64,
    /// Further pairs closer than `limit`.
    pub others: usize,
    /// The file unit (`"mm"`, `"m"`).
    pub unit: &'static str,
}

/// The closest pair of path points closer than the limit, and how many such pairs
/// there are.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct TooClose {
    /// The earlier point (index in the file's order).
    pub first: usize,
    /// The later point.
    pub second: usize,
    /// Their distance, m.
    pub distance_m: f64,
    /// [`PATH_POINT_MIN_SPACING_FRACTION`] times the mean spacing, m.
    pub limit_m: f64,
    /// Mean distance between consecutive points, m.
    pub mean_spacing_m: f64,
    /// Further pairs closer than the limit.
    pub others: usize,
}

/// The closest pair of points closer than [`PATH_POINT_MIN_SPACING_FRACTION`] of the
/// mean spacing (sort-and-sweep along the axis of the points' largest extent:
/// `O(n log n)` plus the pairs within the limit along that axis).
pub(super) fn closest_pair_too_close(points: &[Point3<f64>]) -> Option<TooClose> {
    if points.len() < 2 {
        return None;
    }
    let chord: f64 = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let mean_spacing_m = chord / (points.len() - 1) as f64;
    let limit_m = PATH_POINT_MIN_SPACING_FRACTION * mean_spacing_m;
    let (lo, hi) = points
        .iter()
        .fold((points[0].coords, points[0].coords), |(lo, hi), p| {
            (lo.inf(&p.coords), hi.sup(&p.coords))
        });
    let axis = (hi - lo).iamax();
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.sort_by(|&a, &b| points[a][axis].total_cmp(&points[b][axis]));
    let mut best: Option<TooClose> = None;
    let mut count = 0usize;
    for (k, &a) in order.iter().enumerate() {
        for &b in &order[k + 1..] {
            if points[b][axis] - points[a][axis] > limit_m {
                break;
            }
            let d = (points[b] - points[a]).norm();
            if d < limit_m || d == 0.0 {
                count += 1;
                if best.is_none_or(|t| d < t.distance_m) {
                    best = Some(TooClose {
                        first: a.min(b),
                        second: a.max(b),
                        distance_m: d,
                        limit_m,
                        mean_spacing_m,
                        others: 0,
                    });
                }
            }
        }
    }
    best.map(|t| TooClose {
        others: count - 1,
        ..t
    })
}

/// The segment whose spline strays farthest (relative to its length) beyond
/// [`PATH_DEVIATION_FRACTION`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Deviation {
    /// The segment from point `segment` to point `segment + 1`.
    pub segment: usize,
    /// Largest sampled distance of the spline from the segment, m.
    pub deviation_m: f64,
    /// The segment's length, m.
    pub chord_m: f64,
    /// Sampling step in this segment, m (the deviation may be up to half of it more).
    pub step_m: f64,
    /// Further segments beyond the bound.
    pub others: usize,
}

/// The spline's largest excursion from the polyline of `points` (the points it
/// interpolates, same frame), if some segment's exceeds the bound (see the module
/// docs for the sampling).
pub(super) fn polyline_deviation(path: &BSplinePath, points: &[Point3<f64>]) -> Option<Deviation> {
    let u = path.sample_parameters();
    let mut worst: Option<(f64, Deviation)> = None;
    let mut over = 0usize;
    for (i, w) in points.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        let chord_m = (b - a).norm();
        let s0 = path.arc_length_at(u[i]);
        let len = path.arc_length_at(u[i + 1]) - s0;
        let target = PATH_CHECK_STEP_M.min(chord_m / 20.0);
        let n = ((len / target).ceil() as usize).clamp(1, MAX_DEVIATION_SAMPLES_PER_SEGMENT);
        let step_m = len / n as f64;
        let mut dev = 0.0_f64;
        for k in 1..n {
            let p = path.point(path.parameter_at_arc_length(s0 + step_m * k as f64));
            dev = dev.max(segment_distance(&p, &a, &b));
        }
        let bound = PATH_DEVIATION_FRACTION * chord_m;
        if dev + 0.5 * step_m > bound {
            over += 1;
            let ratio = (dev + 0.5 * step_m) / chord_m;
            if worst.is_none_or(|(r, _)| ratio > r) {
                worst = Some((
                    ratio,
                    Deviation {
                        segment: i,
                        deviation_m: dev,
                        chord_m,
                        step_m,
                        others: 0,
                    },
                ));
            }
        }
    }
    worst.map(|(_, d)| Deviation {
        others: over - 1,
        ..d
    })
}

/// Distance from `p` to the segment `[a, b]`.
fn segment_distance(p: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let d = b - a;
    let dd = d.norm_squared();
    let t = if dd > 0.0 {
        ((p - a).dot(&d) / dd).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + d * t)).norm()
}

/// Radius of the tool at its tip (the tool-frame origin, the point that follows the
/// path): the largest radius of the capsules whose body contains the origin; 0 if
/// none does.
pub(super) fn tip_radius_m(tool: &[ToolCapsule]) -> f64 {
    tool.iter()
        .filter(|c| segment_distance(&Point3::origin(), &c.a_tool, &c.b_tool) <= c.radius_m)
        .map(|c| c.radius_m)
        .fold(0.0, f64::max)
}

/// Where the spline comes closer to one mesh than the mesh's margin plus the tip
/// radius.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct NearAnatomy {
    /// Index of the mesh.
    pub mesh: usize,
    /// Smallest sampled distance from the spline to the mesh, m.
    pub distance_m: f64,
    /// The mesh's margin plus the tip radius, m.
    pub required_m: f64,
    /// Arc length of the closest sample from the path's start, m.
    pub arc_length_m: f64,
    /// The segment (between path points `segment` and `segment + 1`) holding it.
    pub segment: usize,
    /// Length of the path whose samples are below `required_m + step_m / 2`, m.
    pub length_below_m: f64,
    /// Sampling step along the path, m.
    pub step_m: f64,
}

/// Per mesh, where the tip following `path` would come closer than the mesh's margin
/// plus `tip_radius_m` (see the module docs for the sampling). Each sample is one BVH
/// query bounded by that distance, so the cost is a few microseconds per sample and
/// mesh, whatever the mesh's size.
pub(super) fn near_anatomy(
    path: &BSplinePath,
    meshes: &[AnatomyMesh],
    tip_radius_m: f64,
) -> Vec<NearAnatomy> {
    let length = path.length_m();
    let n = ((length / PATH_CHECK_STEP_M).ceil() as usize).clamp(1, MAX_CLEARANCE_SAMPLES);
    let step_m = length / n as f64;
    let mut found: Vec<Option<NearAnatomy>> = vec![None; meshes.len()];
    for k in 0..=n {
        let s = step_m * k as f64;
        let u = path.parameter_at_arc_length(s);
        let p = path.point(u);
        for (m, mesh) in meshes.iter().enumerate() {
            let required_m = mesh.margin_m() + tip_radius_m;
            let Some(c) = mesh.closest_to_point(&p, required_m + 0.5 * step_m) else {
                continue;
            };
            let segment = path
                .sample_parameters()
                .partition_point(|&x| x <= u)
                .saturating_sub(1)
                .min(path.sample_parameters().len().saturating_sub(2));
            let entry = found[m].get_or_insert(NearAnatomy {
                mesh: m,
                distance_m: f64::INFINITY,
                required_m,
                arc_length_m: s,
                segment,
                length_below_m: 0.0,
                step_m,
            });
            entry.length_below_m += step_m;
            if c.distance_m < entry.distance_m {
                entry.distance_m = c.distance_m;
                entry.arc_length_m = s;
                entry.segment = segment;
            }
        }
    }
    found.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, spacing: f64) -> Vec<Point3<f64>> {
        (0..n)
            .map(|i| Point3::new(0.0, spacing * i as f64, 0.0))
            .collect()
    }

    #[test]
    fn close_pairs_are_found_adjacent_or_not_by_brute_force() {
        // Pseudo-random points with a few planted close pairs; the brute-force
        // closest pair below the limit must be what the sweep reports.
        let mut pts = line(40, 0.003);
        let mut x = 0.37_f64;
        for p in &mut pts {
            x = (x * 3.9 * (1.0 - x)).fract();
            p.x += 0.002 * x;
        }
        pts[30] = pts[7] + nalgebra::Vector3::new(1e-5, 0.0, 0.0);
        pts[12] = pts[11] + nalgebra::Vector3::new(0.0, 0.0, 2e-5);
        let t = closest_pair_too_close(&pts).expect("planted pairs");
        let chord: f64 = pts.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        let limit = PATH_POINT_MIN_SPACING_FRACTION * chord / 39.0;
        let mut brute = Vec::new();
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                let d = (pts[j] - pts[i]).norm();
                if d < limit {
                    brute.push((d, i, j));
                }
            }
        }
        brute.sort_by(|a, b| a.0.total_cmp(&b.0));
        assert_eq!((t.first, t.second), (brute[0].1, brute[0].2));
        assert_eq!(t.others, brute.len() - 1);
        assert!((t.distance_m - 1e-5).abs() < 1e-12);
        assert!(closest_pair_too_close(&line(10, 0.003)).is_none());
    }

    #[test]
    fn a_straight_evenly_spaced_path_does_not_deviate() {
        let pts = line(10, 0.003);
        let path = BSplinePath::interpolate(&pts).unwrap();
        assert!(polyline_deviation(&path, &pts).is_none());
    }

    #[test]
    fn the_tip_radius_is_the_radius_of_the_capsule_at_the_origin() {
        let c = |a: [f64; 3], b: [f64; 3], r| ToolCapsule {
            a_tool: Point3::from(a),
            b_tool: Point3::from(b),
            radius_m: r,
        };
        let tool = [
            c([0.0, 0.0, 0.0], [0.0, 0.0, -0.01], 0.001),
            c([0.0, 0.0, -0.01], [0.0, 0.0, -0.1], 0.003),
        ];
        assert_eq!(tip_radius_m(&tool), 0.001);
        assert_eq!(tip_radius_m(&tool[1..]), 0.0);
    }
}
