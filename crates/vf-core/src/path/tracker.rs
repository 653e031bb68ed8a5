//! Per-cycle closest-point tracking on a [`BSplinePath`]: [`PathTracker`].

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use super::spline::{BSplinePath, clamp_unit};

/// Most local-window samples [`PathTrackerSettings::window_samples`] may ask for.
pub const MAX_WINDOW_SAMPLES: usize = 256;

/// Most window re-centrings [`PathTrackerSettings::max_window_shifts`] may ask for.
pub const MAX_WINDOW_SHIFTS: usize = 64;

/// Convergence of the closest-point refinement: the Newton step in `u` (dimensionless;
/// 1e-13 of the parameter range is ~1e-14 m along an 80 mm curve).
const PARAMETER_TOLERANCE: f64 = 1e-13;

/// Iteration cap of the one-dimensional closest-point refinement.
const MAX_REFINE_ITERATIONS: usize = 60;

/// Settings of a [`PathTracker`] (long-lived configuration, validated once at load).
///
/// Deserialised with serde; every field has a default (`#[serde(default)]`) and
/// unknown fields are rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathTrackerSettings {
    /// Half-width of the local search window, metres of arc length along the curve, on
    /// each side of the last closest point. The tracker searches only this stretch of
    /// the curve in the ordinary case, so it stays on the branch it follows; keep it
    /// shorter than the arc-length separation of two parts of the curve that come
    /// close in space. Default `0.005` (5 mm). Must be finite and `> 0`.
    pub window_m: f64,
    /// Hysteresis of the global re-search, metres: the tracker jumps to a part of the
    /// curve outside the local window only when that part is closer to the query
    /// point than the locally tracked closest point by more than this distance.
    /// Default `0.002` (2 mm). Must be finite and `>= 0`.
    pub relock_distance_m: f64,
    /// Number of evenly spaced samples (in parameter) of the local window, the seed of
    /// the refinement. Default `16`; `3 ..= 256`.
    pub window_samples: usize,
    /// How often one query may re-centre the window when the closest point lies on
    /// its boundary (the query point moved faster than the window per cycle). Default
    /// `8`; `0 ..= 64`.
    pub max_window_shifts: usize,
}

impl Default for PathTrackerSettings {
    fn default() -> Self {
        PathTrackerSettings {
            window_m: 0.005,
            relock_distance_m: 0.002,
            window_samples: 16,
            max_window_shifts: 8,
        }
    }
}

/// A [`PathTrackerSettings`] field out of range (set-up time).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("path tracker field `{field}` = {value} {requirement}")]
pub struct PathTrackerSettingsError {
    /// The field's Rust name (`window_m`, `relock_distance_m`, `window_samples`,
    /// `max_window_shifts`).
    pub field: &'static str,
    /// The rejected value (SI: metres for the `_m` fields).
    pub value: f64,
    /// What the field must satisfy, with its unit.
    pub requirement: String,
}

impl PathTrackerSettings {
    /// Checks every field.
    ///
    /// # Errors
    /// The first invalid field, its value and the accepted range.
    pub fn validate(&self) -> Result<(), PathTrackerSettingsError> {
        let bad = |field, value, requirement: String| {
            Err(PathTrackerSettingsError {
                field,
                value,
                requirement,
            })
        };
        if !(self.window_m.is_finite() && self.window_m > 0.0) {
            return bad(
                "window_m",
                self.window_m,
                "must be finite and > 0 (metres)".into(),
            );
        }
        if !(self.relock_distance_m.is_finite() && self.relock_distance_m >= 0.0) {
            return bad(
                "relock_distance_m",
                self.relock_distance_m,
                "must be finite and >= 0 (metres)".into(),
            );
        }
        if !(3..=MAX_WINDOW_SAMPLES).contains(&self.window_samples) {
            return bad(
                "window_samples",
                self.window_samples as f64,
                format!("must be in 3..={MAX_WINDOW_SAMPLES}"),
            );
        }
        if self.max_window_shifts > MAX_WINDOW_SHIFTS {
            return bad(
                "max_window_shifts",
                self.max_window_shifts as f64,
                format!("must be in 0..={MAX_WINDOW_SHIFTS}"),
            );
        }
        Ok(())
    }

    /// A copy with every out-of-range field replaced by a usable value (the default
    /// for non-finite or non-positive distances, the nearest bound for counts), so that
    /// the hot path never works with an unchecked value.
    fn sanitised(&self) -> Self {
        let d = PathTrackerSettings::default();
        PathTrackerSettings {
            window_m: if self.window_m.is_finite() && self.window_m > 0.0 {
                self.window_m
            } else {
                d.window_m
            },
            relock_distance_m: if self.relock_distance_m.is_finite()
                && self.relock_distance_m >= 0.0
            {
                self.relock_distance_m
            } else {
                d.relock_distance_m
            },
            window_samples: self.window_samples.clamp(3, MAX_WINDOW_SAMPLES),
            max_window_shifts: self.max_window_shifts.min(MAX_WINDOW_SHIFTS),
        }
    }
}

/// Why a per-cycle [`PathTracker::project`] query failed (hot path, `Copy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PathQueryError {
    /// The query point has a NaN or infinite coordinate; the tracker state is unchanged.
    #[error("path query point has a non-finite coordinate")]
    NonFinitePoint,
}

/// The result of one closest-point query: the foot point on the reference curve and
/// the quantities the guidance law needs (paper, eq. 3).
#[derive(Clone, Copy, Debug)]
pub struct PathProjection {
    /// Curve parameter of the closest point, `0 ..= 1`.
    pub u: f64,
    /// Closest point on the curve, robot frame, metres.
    pub point: Point3<f64>,
    /// Unit tangent at the closest point in the direction of increasing `u`: `D` in
    /// eq. (3). Robot frame, dimensionless. Defined at the ends too (one-sided).
    pub tangent: Vector3<f64>,
    /// `point - p`: from the query point to the closest point, robot frame, metres; `u`
    /// in eq. (3). Beyond an end of the curve it points at that end point (and is then
    /// not perpendicular to the tangent).
    pub offset: Vector3<f64>,
    /// `|offset|`, metres.
    pub distance_m: f64,
    /// Arc length from the start of the curve to the closest point, metres.
    pub arc_length_m: f64,
    /// `arc_length_m / length`, `0 ..= 1`.
    pub progress: f64,
    /// The closest point is the first point of the curve (`u == 0`): the query point is
    /// at or before the start.
    pub at_start: bool,
    /// The closest point is the last point of the curve (`u == 1`): the query point is
    /// at or beyond the end.
    pub at_end: bool,
    /// This query (re)acquired the curve by global search: the first query after
    /// [`PathTracker::new`] or [`PathTracker::reset`] (or with a path of another
    /// [`BSplinePath::generation`] than the last query's), or a
    /// jump to a far part of the curve that was closer by more than
    /// [`PathTrackerSettings::relock_distance_m`].
    pub relocked: bool,
}

/// Closest-point state carried from one control cycle to the next (paper, section II.B:
/// "At each control loop, we search the closest point on the B-spline to the current
/// tool-tip position and compute the tangent direction").
///
/// The workspace of [`BSplinePath`] queries: [`Self::project`] does no heap allocation.
#[derive(Debug, Clone)]
pub struct PathTracker {
    settings: PathTrackerSettings,
    last_u: f64,
    locked: bool,
    /// [`BSplinePath::generation`] of the path last used: a query with a path of
    /// another generation (moved, rebuilt, replaced) starts with a global search.
    path_generation: u64,
}

impl PathTracker {
    /// A tracker for `path` with `settings` (call [`PathTrackerSettings::validate`] at
    /// load time; out-of-range values are replaced here by usable ones rather than
    /// trusted). The first [`Self::project`] does a global search.
    pub fn new(path: &BSplinePath, settings: PathTrackerSettings) -> Self {
        PathTracker {
            settings: settings.sanitised(),
            last_u: 0.0,
            locked: false,
            path_generation: path.generation(),
        }
    }

    /// Forgets the last closest point: the next query does a global search.
    pub fn reset(&mut self) {
        self.locked = false;
    }

    /// The settings in use (after sanitising).
    pub fn settings(&self) -> &PathTrackerSettings {
        &self.settings
    }

    /// The parameter of the last closest point, `None` before the first query or after
    /// [`Self::reset`].
    pub fn last_parameter(&self) -> Option<f64> {
        self.locked.then_some(self.last_u)
    }

    /// The closest point on `path` to the tool tip `p_robot` (robot frame, metres) and
    /// the tangent there.
    ///
    /// Warm-started: the curve is searched in a window of `±window_m` of arc length
    /// around the last closest point (samples, then a safeguarded Newton iteration on
    /// the squared distance). In the same call a global re-search over the path's
    /// fixed set of coarse samples (8 per knot span; branch and bound over the pieces
    /// between samples, see `global_candidate`) looks for a far part of the curve
    /// that is closer by more than `relock_distance_m`; only then does the tracker jump
    /// there. Allocation free.
    ///
    /// # Errors
    /// [`PathQueryError::NonFinitePoint`] when `p_robot` is not finite (state unchanged).
    pub fn project(
        &mut self,
        path: &BSplinePath,
        p_robot: &Point3<f64>,
    ) -> Result<PathProjection, PathQueryError> {
        if !p_robot.coords.iter().all(|c| c.is_finite()) {
            return Err(PathQueryError::NonFinitePoint);
        }
        if path.generation() != self.path_generation {
            self.path_generation = path.generation();
            self.locked = false;
        }
        let p = p_robot;
        let (u, relocked) = if self.locked {
            let u_local = self.local_search(path, p, self.last_u);
            let d2_local = (path.point(u_local) - p).norm_squared();
            let s_local = path.approx_arc_length_at(u_local);
            // Hysteresis: a far part of the curve must be closer by relock_distance_m.
            let must_beat = d2_local.sqrt() - self.settings.relock_distance_m;
            match global_candidate(path, p, Some((s_local, self.settings.window_m)), must_beat) {
                Some((u_far, _)) => (u_far, true),
                None => (u_local, false),
            }
        } else {
            match global_candidate(path, p, None, f64::INFINITY) {
                Some((u, _)) => (u, true),
                None => (0.0, true),
            }
        };
        self.last_u = u;
        self.locked = true;
        Ok(make_projection(path, p, u, relocked))
    }

    /// Best closest point within the window around `u_center`, re-centring the window
    /// (bounded) when the best sample is on its boundary.
    fn local_search(&self, path: &BSplinePath, p: &Point3<f64>, u_center: f64) -> f64 {
        let k = self.settings.window_samples;
        let mut center = u_center;
        let mut best_u = u_center;
        for _ in 0..=self.settings.max_window_shifts {
            let s_c = path.approx_arc_length_at(center);
            let lo = path.approx_parameter_at_arc_length(s_c - self.settings.window_m);
            let hi = path.approx_parameter_at_arc_length(s_c + self.settings.window_m);
            let step = (hi - lo) / (k - 1) as f64;
            let (mut best_i, mut best_d2) = (0, f64::INFINITY);
            for i in 0..k {
                let u = if i == k - 1 { hi } else { lo + step * i as f64 };
                let d2 = (path.point(u) - p).norm_squared();
                if d2 < best_d2 {
                    best_i = i;
                    best_d2 = d2;
                }
            }
            let grid = |i: usize| if i == k - 1 { hi } else { lo + step * i as f64 };
            let a = grid(best_i.saturating_sub(1));
            let b = grid((best_i + 1).min(k - 1));
            best_u = refine(path, p, a, b, grid(best_i));
            let on_low_edge = best_i == 0 && lo > 0.0;
            let on_high_edge = best_i == k - 1 && hi < 1.0;
            if !(on_low_edge || on_high_edge) || step <= 0.0 {
                break;
            }
            center = if on_low_edge { lo } else { hi };
        }
        best_u
    }
}

/// Global re-search over the coarse samples, by branch and bound on sample intervals.
///
/// On the curve piece between samples `j` and `j + 1` (arc length `l`), a point at arc
/// distance `t` from sample `j` is at least `max(d_j - t, d_(j+1) - (l - t))` from `p`,
/// so the whole piece is at least `(d_j + d_(j+1) - l) / 2` away. Pieces are refined in
/// increasing order of that lower bound until it reaches the best distance found (or
/// `must_beat_m`): no piece that could hold a closer point is skipped. Pieces with a
/// sample within `exclude = (s_m, half_width_m)` of arc length are skipped, as are
/// refined results there. Returns the best `(u, squared distance)` closer than
/// `must_beat_m`, if any. Allocation-free: the next piece is found by a scan, so the
/// cost is one scan per refined piece (a few in the ordinary case).
fn global_candidate(
    path: &BSplinePath,
    p: &Point3<f64>,
    exclude: Option<(f64, f64)>,
    must_beat_m: f64,
) -> Option<(f64, f64)> {
    let (us, ss, pts) = path.coarse_samples();
    let m = us.len();
    let excluded = |s: f64| exclude.is_some_and(|(s0, w)| (s - s0).abs() <= w);
    let dist = |i: usize| {
        if excluded(ss[i]) {
            f64::INFINITY
        } else {
            (pts[i] - p).norm()
        }
    };
    let lower_bound = |j: usize| 0.5 * (dist(j) + dist(j + 1) - (ss[j + 1] - ss[j]));
    let mut best: Option<(f64, f64)> = None;
    let mut bound_m = must_beat_m;
    // Pieces already refined are those ordered before `last` in (bound, index) order.
    let mut last: Option<(f64, usize)> = None;
    for _ in 0..m.saturating_sub(1) {
        let mut next: Option<(f64, usize)> = None;
        for j in 0..m - 1 {
            let lb = lower_bound(j);
            if !lb.is_finite() || lb >= bound_m {
                continue;
            }
            let after_last = last.is_none_or(|(l, k)| lb > l || (lb == l && j > k));
            let before_next = next.is_none_or(|(n, k)| lb < n || (lb == n && j < k));
            if after_last && before_next {
                next = Some((lb, j));
            }
        }
        let Some((lb, j)) = next else {
            break;
        };
        last = Some((lb, j));
        let x0 = if dist(j) <= dist(j + 1) {
            us[j]
        } else {
            us[j + 1]
        };
        let u = refine(path, p, us[j], us[j + 1], x0);
        if exclude.is_some() && excluded(path.approx_arc_length_at(u)) {
            continue;
        }
        let d2 = (path.point(u) - p).norm_squared();
        if d2.sqrt() < bound_m && best.is_none_or(|(_, b)| d2 < b) {
            best = Some((u, d2));
            bound_m = d2.sqrt();
        }
    }
    best
}

/// Sub-brackets [`refine`] scans for sign changes of `f'` on its interval.
const REFINE_SUBDIVISIONS: usize = 8;

/// Minimises `f(u) = |C(u) - p|^2 / 2` on `[a, b]`: `f' = (C - p) . C'` is evaluated at
/// `REFINE_SUBDIVISIONS + 1` points, every sub-bracket where it changes sign from
/// negative to positive (a local minimum) is refined by safeguarded Newton with
/// bisection, and the best of those minima, the sampled points and `x0` is returned.
/// Scanning the sub-brackets matters: on a piece whose distance has a minimum and then
/// a maximum inside, `f'` has the same sign at both ends. Never worse than `x0`.
fn refine(path: &BSplinePath, p: &Point3<f64>, a: f64, b: f64, x0: f64) -> f64 {
    let f = |u: f64| (path.point(u) - p).norm_squared();
    let g = |u: f64| {
        let (c, d1, _) = path.eval2(u);
        (c - p).dot(&d1)
    };
    let (a, b) = (clamp_unit(a.min(b)), clamp_unit(a.max(b)));
    let x0 = x0.clamp(a, b);
    let (mut best_u, mut best_f) = (x0, f(x0));
    let consider = |u: f64, best_u: &mut f64, best_f: &mut f64| {
        let fu = f(u);
        if fu < *best_f {
            *best_u = u;
            *best_f = fu;
        }
    };
    consider(a, &mut best_u, &mut best_f);
    let (mut ul, mut gl) = (a, g(a));
    for k in 1..=REFINE_SUBDIVISIONS {
        let ur = if k == REFINE_SUBDIVISIONS {
            b
        } else {
            a + (b - a) * k as f64 / REFINE_SUBDIVISIONS as f64
        };
        let gr = g(ur);
        consider(ur, &mut best_u, &mut best_f);
        if gl < 0.0 && gr > 0.0 {
            let u = newton_in_bracket(path, p, ul, ur);
            consider(u, &mut best_u, &mut best_f);
        }
        (ul, gl) = (ur, gr);
    }
    best_u
}

/// A root of `f' = (C - p) . C'` in `[a, b]` with `f'(a) < 0 < f'(b)`: safeguarded
/// Newton, bisection whenever Newton leaves the bracket or `f'' <= 0`.
fn newton_in_bracket(path: &BSplinePath, p: &Point3<f64>, a: f64, b: f64) -> f64 {
    let (mut a, mut b) = (a, b);
    let mut x = 0.5 * (a + b);
    for _ in 0..MAX_REFINE_ITERATIONS {
        let (c, d1, d2) = path.eval2(x);
        let r = c - p;
        let gx = r.dot(&d1);
        if gx == 0.0 {
            break;
        }
        if gx > 0.0 {
            b = x;
        } else {
            a = x;
        }
        let h = d1.norm_squared() + r.dot(&d2);
        let newton = x - gx / h;
        if h > 0.0 && (newton - x).abs() <= PARAMETER_TOLERANCE {
            x = newton.clamp(a, b);
            break;
        }
        x = if h > 0.0 && newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        if b - a <= 2.0 * f64::EPSILON {
            break;
        }
    }
    x
}

fn make_projection(path: &BSplinePath, p: &Point3<f64>, u: f64, relocked: bool) -> PathProjection {
    let (point, d1, d2) = path.eval2(u);
    let offset = point - p;
    let length = path.length_m();
    let arc = path.arc_length_at(u);
    PathProjection {
        u,
        point,
        tangent: unit_tangent(path, d1, d2),
        offset,
        distance_m: offset.norm(),
        arc_length_m: arc,
        progress: if length > 0.0 {
            (arc / length).clamp(0.0, 1.0)
        } else {
            0.0
        },
        at_start: u <= 0.0,
        at_end: u >= 1.0,
        relocked,
    }
}

/// `C'/|C'|`; at a (degenerate) stationary point the direction of `C''`, and failing
/// that the chord from the first to the last curve point.
fn unit_tangent(path: &BSplinePath, d1: Vector3<f64>, d2: Vector3<f64>) -> Vector3<f64> {
    let scale = path.length_m().max(f64::MIN_POSITIVE);
    if let Some(t) = d1.try_normalize(1e-12 * scale) {
        return t;
    }
    if let Some(t) = d2.try_normalize(1e-12 * scale) {
        return t;
    }
    (path.point(1.0) - path.point(0.0))
        .try_normalize(0.0)
        .unwrap_or_else(Vector3::x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_settings_are_valid_and_each_bad_field_is_named() {
        assert_eq!(PathTrackerSettings::default().validate(), Ok(()));
        let bad = [
            (
                PathTrackerSettings {
                    window_m: 0.0,
                    ..Default::default()
                },
                "window_m",
            ),
            (
                PathTrackerSettings {
                    relock_distance_m: f64::NAN,
                    ..Default::default()
                },
                "relock_distance_m",
            ),
            (
                PathTrackerSettings {
                    window_samples: 2,
                    ..Default::default()
                },
                "window_samples",
            ),
            (
                PathTrackerSettings {
                    max_window_shifts: 1000,
                    ..Default::default()
                },
                "max_window_shifts",
            ),
        ];
        for (s, field) in bad {
            let e = s.validate().expect_err("invalid settings");
            assert_eq!(e.field, field);
            assert!(e.to_string().contains(field), "{e}");
            assert_eq!(s.sanitised().validate(), Ok(()));
        }
    }

    #[test]
    fn settings_deserialise_with_defaults_and_reject_unknown_fields() {
        let s: PathTrackerSettings = toml::from_str("window_m = 0.01").expect("valid toml");
        assert_eq!(s.window_m, 0.01);
        assert_eq!(
            s.relock_distance_m,
            PathTrackerSettings::default().relock_distance_m
        );
        assert!(toml::from_str::<PathTrackerSettings>("window = 0.01").is_err());
    }
}
