//! The reference path: a degree-5 interpolating B-spline and its per-cycle closest
//! point and tangent.
//!
//! # What
//! The paper (Li & Taylor, section II.B) guides the tool tip along a desired 3D curve
//! `D` given as a B-spline: "At each control loop, we search the closest point on the
//! B-spline to the current tool-tip position and compute the tangent direction". In
//! its experiments (section III) the curve is "a 5th-degree B-spline" interpolating
//! sample points picked on the CT. The closest point gives `u` (the vector from the tip
//! to the curve) and the unit tangent gives `D` of eq. (3), the preferred direction of
//! the guidance law (`guidance` module).
//!
//! * [`BSplinePath`] is the immutable model: built once with
//!   [`BSplinePath::interpolate`], moved into the robot frame with
//!   [`BSplinePath::transformed`] (e.g. by `T_robot_ct` from [`crate::registration`]).
//! * [`PathTracker`] is the per-cycle state (last parameter, lock) and
//!   [`PathTracker::project`] the allocation-free query returning a [`PathProjection`].
//!
//! # Frames and units
//! Points are in whatever frame the sample points were given in; the controller uses
//! the robot frame. Lengths are metres. The curve parameter `u` is dimensionless,
//! `0 ..= 1` (normalised chord length of the sample points); every query clamps it.
//!
//! # Decisions
//! * **Knots and parameters as scipy.** Parameters are the normalised cumulative chord
//!   lengths of the sample points; the knot vector is the default of
//!   `scipy.interpolate.make_interp_spline(x, y, k=5)` for odd degree: six copies of 0,
//!   the interior sample parameters `x[3..n-3]`, six copies of 1 (scipy's
//!   `_not_a_knot`). An integration test compares knots, control points and
//!   evaluations with a fixture written by `scripts/fixtures/scipy_bspline.py`.
//!   At least 6 points are needed; consecutive duplicates are rejected.
//! * **Arc length** is tabulated at construction: four cells per knot span, each
//!   integrated with 8-point Gauss-Legendre and bisected until the rule agrees with
//!   the sum over the halves (1e-14 of the control polygon length per cell); [`BSplinePath::arc_length_at`] adds one
//!   more quadrature inside a cell, [`BSplinePath::parameter_at_arc_length`] inverts it
//!   by safeguarded Newton.
//! * **Closest point, warm-started, branch-keeping.** Each query samples a window of
//!   `±window_m` of arc length around the last closest point (re-centred, a bounded
//!   number of times, when the best sample is on the window boundary), then refines by
//!   Newton's method on `d/du |C(u) - p|^2 = 0` safeguarded by bisection. A global
//!   re-search over fixed coarse samples (8 per knot span, precomputed; the three
//!   closest local minima of the sampled distance are refined the same way) runs in
//!   every query too; the tracker jumps to a part of the curve
//!   outside its window only if that is closer by more than `relock_distance_m`
//!   (hysteresis), so a curve that comes back near itself (a hairpin) does not make
//!   the closest point flicker between branches.
//! * **The warm start is keyed on the path's generation** ([`BSplinePath::generation`],
//!   drawn at each construction, kept by `Clone`): a query with a path of another
//!   generation than the last one (re-registered, reloaded, replaced) starts with a
//!   global search. It replaced a signature (number of control points, length), which
//!   a moved path keeps: a rigid motion changes neither, so the tracker searched the
//!   window around a parameter found on the old curve, and the hysteresis could keep
//!   it there while another part of the moved curve was up to `relock_distance_m`
//!   closer.
//! * **Ends.** `u` is clamped to `[0, 1]`; beyond an end the closest point is that end
//!   point, `offset` points to it, the tangent is the one-sided end tangent, and
//!   `at_start` / `at_end` are set.
//!
//! # Example
//! ```
//! use nalgebra::Point3;
//! use vf_core::path::{BSplinePath, PathTracker, PathTrackerSettings};
//!
//! let samples: Vec<Point3<f64>> = (0..10)
//!     .map(|i| Point3::new(0.008 * i as f64, 0.002 * (i as f64 * 0.5).sin(), 0.0))
//!     .collect();
//! let path = BSplinePath::interpolate(&samples)?;
//! let mut tracker = PathTracker::new(&path, PathTrackerSettings::default());
//! let proj = tracker.project(&path, &Point3::new(0.03, 0.004, 0.001))?;
//! assert!((proj.tangent.norm() - 1.0).abs() < 1e-12);
//! assert!(proj.offset.dot(&proj.tangent).abs() < 1e-9); // the foot is perpendicular
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod spline;
mod tracker;

pub use spline::{BSplinePath, DEGREE, MIN_POINTS, PathBuildError};
pub use tracker::{
    MAX_WINDOW_SAMPLES, MAX_WINDOW_SHIFTS, PathProjection, PathQueryError, PathTracker,
    PathTrackerSettings, PathTrackerSettingsError,
};
