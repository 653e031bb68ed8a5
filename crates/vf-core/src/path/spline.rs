//! The degree-5 interpolating B-spline [`BSplinePath`] and its arc-length table.

use nalgebra::{DMatrix, Point3, Vector3};

use crate::Pose;

/// Polynomial degree of every [`BSplinePath`] (the paper, section III: "5th degree").
pub const DEGREE: usize = 5;

/// Number of basis functions that are non-zero on one knot span (`DEGREE + 1`).
const ORDER: usize = DEGREE + 1;

/// Fewest sample points [`BSplinePath::interpolate`] accepts (`DEGREE + 1`).
pub const MIN_POINTS: usize = DEGREE + 1;

/// Initial cells per knot span in the arc-length table (8-point Gauss-Legendre each);
/// cells are then bisected adaptively.
const ARC_SUBDIVISIONS: usize = 4;

/// Accepted quadrature error estimate per arc-length table cell, as a fraction of the
/// control polygon length.
const ARC_CELL_TOLERANCE: f64 = 1e-14;

/// Most bisections of one initial arc-length table cell.
const ARC_MAX_DEPTH: usize = 10;

/// Coarse samples per knot span kept for the tracker's global re-search.
pub(crate) const COARSE_SAMPLES_PER_SPAN: usize = 8;

/// Two consecutive sample points closer than this fraction of the total chord length
/// count as a repeated point.
const REPEATED_POINT_RELATIVE: f64 = 1e-12;

/// Smallest accepted ratio of the smallest to the largest LU pivot of the collocation
/// matrix; below it the interpolation problem is reported as singular.
const MIN_PIVOT_RATIO: f64 = 1e-13;

/// 8-point Gauss-Legendre nodes on [-1, 1] (numpy `leggauss(8)`).
const GL_NODES: [f64; 8] = [
    -0.960_289_856_497_536_2,
    -0.796_666_477_413_626_7,
    -0.525_532_409_916_329,
    -0.183_434_642_495_649_78,
    0.183_434_642_495_649_78,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_2,
];

/// 8-point Gauss-Legendre weights on [-1, 1] (numpy `leggauss(8)`).
const GL_WEIGHTS: [f64; 8] = [
    0.101_228_536_290_377_06,
    0.222_381_034_453_374_43,
    0.313_706_645_877_886_9,
    0.362_683_783_378_361_66,
    0.362_683_783_378_361_66,
    0.313_706_645_877_886_9,
    0.222_381_034_453_374_43,
    0.101_228_536_290_377_06,
];

/// Why a [`BSplinePath`] could not be built from sample points.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathBuildError {
    /// Fewer sample points than a degree-5 interpolating spline needs.
    #[error(
        "path has {count} sample points, a degree-5 interpolating B-spline needs at least {required}"
    )]
    TooFewPoints {
        /// Number of points given.
        count: usize,
        /// Minimum number of points ([`MIN_POINTS`]).
        required: usize,
    },
    /// A sample point has a NaN or infinite coordinate.
    #[error("path sample point {index} has a non-finite coordinate")]
    NonFinitePoint {
        /// Zero-based index of the offending point.
        index: usize,
    },
    /// A sample point coincides with the one before it (chord length zero, or below
    /// 1e-12 of the total chord length), so the chord-length parameters would repeat.
    #[error("path sample point {index} repeats sample point {} (consecutive duplicates are not allowed)", .index - 1)]
    RepeatedPoint {
        /// Zero-based index of the second of the two coincident points.
        index: usize,
    },
    /// The collocation matrix is numerically singular (very uneven point spacing).
    #[error(
        "path interpolation is numerically singular (smallest/largest LU pivot {pivot_ratio:.2e} < {MIN_PIVOT_RATIO:.0e}); the sample points are too unevenly spaced"
    )]
    Singular {
        /// Ratio of the smallest to the largest absolute LU pivot (0 when exactly singular).
        pivot_ratio: f64,
    },
}

/// A degree-5 interpolating B-spline curve: the reference path `D` of the paper
/// (section II.B), in the robot frame, metres.
///
/// The curve passes through every sample point; the sample point `i` sits at the
/// normalised chord-length parameter `sample_parameters()[i]` (0 for the first point,
/// 1 for the last). The knot vector is the one `scipy.interpolate.make_interp_spline(x,
/// y, k=5)` chooses by default: six-fold end knots and the interior sample parameters
/// `x[3..n-3]` ("not-a-knot"). The model is immutable after construction; per-cycle
/// queries go through [`super::PathTracker`].
///
/// Each construction ([`Self::interpolate`], [`Self::transformed`]) draws a new
/// process-unique [`Self::generation`]; a `Clone` keeps it. The tracker's warm start is
/// keyed on it. Equality (`==`) compares the curve's data and ignores the generation.
#[derive(Debug, Clone)]
pub struct BSplinePath {
    generation: u64,
    knots: Vec<f64>,
    control_points: Vec<Point3<f64>>,
    sample_parameters: Vec<f64>,
    /// Per knot span `l` (index `l - DEGREE`): `C(u) = sum_m a_m (u - t_l)^m`, the
    /// power (Taylor) form used for fast per-cycle evaluation.
    taylor: Vec<[Vector3<f64>; ORDER]>,
    /// Parameters of the arc-length table breakpoints (increasing, 0 ..= 1).
    arc_u: Vec<f64>,
    /// Arc length in metres from `u = 0` to each `arc_u` breakpoint.
    arc_s: Vec<f64>,
    /// Parameters of the coarse samples used by the tracker's global re-search.
    coarse_u: Vec<f64>,
    /// Arc length in metres at each coarse sample.
    coarse_s: Vec<f64>,
    /// Curve points (robot frame, metres) at each coarse sample.
    coarse_points: Vec<Point3<f64>>,
}

impl BSplinePath {
    /// Builds the degree-5 B-spline that interpolates `points` (robot frame, metres) at
    /// normalised chord-length parameters.
    ///
    /// Set-up only: allocates, and solves the `n x n` collocation system with a dense LU
    /// factorisation (`O(n^3)`; a few hundred points take milliseconds).
    ///
    /// # Errors
    /// [`PathBuildError::TooFewPoints`] for fewer than [`MIN_POINTS`] points,
    /// [`PathBuildError::NonFinitePoint`], [`PathBuildError::RepeatedPoint`] for
    /// consecutive duplicates and [`PathBuildError::Singular`] when the collocation
    /// matrix is numerically singular.
    pub fn interpolate(points: &[Point3<f64>]) -> Result<Self, PathBuildError> {
        let n = points.len();
        if n < MIN_POINTS {
            return Err(PathBuildError::TooFewPoints {
                count: n,
                required: MIN_POINTS,
            });
        }
        if let Some(index) = points
            .iter()
            .position(|p| !p.coords.iter().all(|c| c.is_finite()))
        {
            return Err(PathBuildError::NonFinitePoint { index });
        }
        let sample_parameters = chord_length_parameters(points)?;
        let knots = not_a_knot_knots(&sample_parameters);

        // Collocation matrix: row i holds the basis functions at x_i.
        let mut a = DMatrix::<f64>::zeros(n, n);
        let mut rhs = DMatrix::<f64>::zeros(n, 3);
        for (i, (&x, p)) in sample_parameters.iter().zip(points).enumerate() {
            let span = find_span(&knots, n, x);
            let ders = basis_derivatives(&knots, span, x, 0);
            for (j, &b) in ders[0].iter().enumerate() {
                a[(i, span - DEGREE + j)] = b;
            }
            for c in 0..3 {
                rhs[(i, c)] = p[c];
            }
        }
        let lu = a.lu();
        let u = lu.u();
        let (mut min_pivot, mut max_pivot) = (f64::INFINITY, 0.0_f64);
        for i in 0..n {
            let v = u[(i, i)].abs();
            min_pivot = min_pivot.min(v);
            max_pivot = max_pivot.max(v);
        }
        let pivot_ratio = if max_pivot > 0.0 && min_pivot.is_finite() {
            min_pivot / max_pivot
        } else {
            0.0
        };
        if pivot_ratio.is_nan() || pivot_ratio < MIN_PIVOT_RATIO {
            return Err(PathBuildError::Singular { pivot_ratio });
        }
        let coeffs = lu
            .solve(&rhs)
            .ok_or(PathBuildError::Singular { pivot_ratio: 0.0 })?;
        if !coeffs.iter().all(|c| c.is_finite()) {
            return Err(PathBuildError::Singular { pivot_ratio });
        }
        let control_points = (0..n)
            .map(|i| Point3::new(coeffs[(i, 0)], coeffs[(i, 1)], coeffs[(i, 2)]))
            .collect();

        let mut path = BSplinePath {
            generation: crate::generation::next(),
            knots,
            control_points,
            sample_parameters,
            taylor: Vec::new(),
            arc_u: Vec::new(),
            arc_s: Vec::new(),
            coarse_u: Vec::new(),
            coarse_s: Vec::new(),
            coarse_points: Vec::new(),
        };
        path.build_taylor();
        path.build_tables();
        Ok(path)
    }

    /// Fills the arc-length table and the coarse samples (construction only).
    fn build_tables(&mut self) {
        let n = self.control_points.len();
        // Absolute tolerance per table cell: a fraction of the control polygon length
        // (an upper bound of the curve length).
        let polygon: f64 = self
            .control_points
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum();
        let tol = ARC_CELL_TOLERANCE * polygon;
        let mut arc_u = vec![0.0];
        let mut arc_s = vec![0.0];
        let mut s = 0.0;
        for span in DEGREE..n {
            let (t0, t1) = (self.knots[span], self.knots[span + 1]);
            if t1 <= t0 {
                continue;
            }
            for k in 0..ARC_SUBDIVISIONS {
                let a = t0 + (t1 - t0) * k as f64 / ARC_SUBDIVISIONS as f64;
                let b = if k + 1 == ARC_SUBDIVISIONS {
                    t1
                } else {
                    t0 + (t1 - t0) * (k + 1) as f64 / ARC_SUBDIVISIONS as f64
                };
                self.adaptive_cells(a, b, tol, ARC_MAX_DEPTH, &mut s, &mut arc_u, &mut arc_s);
            }
        }
        self.arc_u = arc_u;
        self.arc_s = arc_s;

        let mut coarse_u = Vec::new();
        for span in DEGREE..n {
            let (t0, t1) = (self.knots[span], self.knots[span + 1]);
            if t1 <= t0 {
                continue;
            }
            for k in 0..COARSE_SAMPLES_PER_SPAN {
                coarse_u.push(t0 + (t1 - t0) * k as f64 / COARSE_SAMPLES_PER_SPAN as f64);
            }
        }
        coarse_u.push(1.0);
        self.coarse_s = coarse_u.iter().map(|&u| self.arc_length_at(u)).collect();
        self.coarse_points = coarse_u.iter().map(|&u| self.point(u)).collect();
        self.coarse_u = coarse_u;
    }

    /// The path's generation stamp: process-unique, drawn at construction
    /// ([`Self::interpolate`], [`Self::transformed`]) and kept by `Clone`. A
    /// [`super::PathTracker`] given a path of another generation than its last one
    /// forgets its warm start (global search).
    pub fn generation(&self) -> u64 {
        self.generation
    }

    /// Polynomial degree (always [`DEGREE`] = 5).
    pub fn degree(&self) -> usize {
        DEGREE
    }

    /// The clamped knot vector (dimensionless parameter, `n + 6` entries for `n` sample
    /// points; six zeros, the interior sample parameters `x[3..n-3]`, six ones).
    pub fn knots(&self) -> &[f64] {
        &self.knots
    }

    /// The `n` control points (de Boor points), robot frame, metres.
    pub fn control_points(&self) -> &[Point3<f64>] {
        &self.control_points
    }

    /// The normalised chord-length parameter of each sample point (0 ..= 1, increasing).
    pub fn sample_parameters(&self) -> &[f64] {
        &self.sample_parameters
    }

    /// The curve point `C(u)` (robot frame, metres); `u` is clamped to `[0, 1]` (NaN
    /// reads as 0).
    pub fn point(&self, u: f64) -> Point3<f64> {
        let u = clamp_unit(u);
        let (a, x) = self.local(u);
        let mut v = a[DEGREE];
        for m in (0..DEGREE).rev() {
            v = v * x + a[m];
        }
        Point3::from(v)
    }

    /// The derivative `d^order C / du^order` at `u` (robot frame, metres per unit
    /// parameter^order); `u` is clamped to `[0, 1]`. `order = 0` returns the position
    /// as a vector; orders above 5 are identically zero. At the ends the one-sided
    /// derivative is returned; at an interior knot, the one of the span to its right.
    pub fn derivative(&self, u: f64, order: usize) -> Vector3<f64> {
        if order > DEGREE {
            return Vector3::zeros();
        }
        let u = clamp_unit(u);
        let (a, x) = self.local(u);
        // d^order/dx^order of sum_m a_m x^m = sum_{m >= order} a_m m!/(m-order)! x^(m-order).
        let falling = |m: usize| ((m - order + 1)..=m).product::<usize>() as f64;
        let mut v = a[DEGREE] * falling(DEGREE);
        for m in (order..DEGREE).rev() {
            v = v * x + a[m] * falling(m);
        }
        v
    }

    /// `C'(u)` for `u` already clamped (the arc-length integrand), one Horner pass.
    fn first_derivative(&self, u: f64) -> Vector3<f64> {
        let (a, x) = self.local(u);
        let mut v = a[DEGREE] * DEGREE as f64;
        for m in (1..DEGREE).rev() {
            v = v * x + a[m] * m as f64;
        }
        v
    }

    /// Position, first and second derivative at `u` (already clamped), one span
    /// lookup and one Horner pass.
    pub(crate) fn eval2(&self, u: f64) -> (Point3<f64>, Vector3<f64>, Vector3<f64>) {
        let (a, x) = self.local(u);
        let mut p = a[DEGREE];
        let mut d1 = Vector3::zeros();
        let mut d2 = Vector3::zeros();
        for m in (0..DEGREE).rev() {
            d2 = d2 * x + d1 * 2.0;
            d1 = d1 * x + p;
            p = p * x + a[m];
        }
        (Point3::from(p), d1, d2)
    }

    /// The Taylor coefficients of the span holding `u` and the local coordinate
    /// `u - t_span`.
    fn local(&self, u: f64) -> (&[Vector3<f64>; ORDER], f64) {
        let span = find_span(&self.knots, self.control_points.len(), u);
        (&self.taylor[span - DEGREE], u - self.knots[span])
    }

    /// Sum of the control points of `span` weighted by `basis` (construction, tests).
    fn combine(&self, span: usize, basis: &[f64; ORDER]) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for (j, &b) in basis.iter().enumerate() {
            v += self.control_points[span - DEGREE + j].coords * b;
        }
        v
    }

    /// Per-span Taylor coefficients `C^(m)(t_l) / m!` from the B-spline basis.
    fn build_taylor(&mut self) {
        let n = self.control_points.len();
        let mut taylor = Vec::with_capacity(n - DEGREE);
        for span in DEGREE..n {
            let t0 = self.knots[span];
            let ders = basis_derivatives(&self.knots, span, t0, DEGREE);
            let mut a = [Vector3::zeros(); ORDER];
            let mut factorial = 1.0;
            for (m, am) in a.iter_mut().enumerate() {
                if m > 0 {
                    factorial *= m as f64;
                }
                *am = self.combine(span, &ders[m]) / factorial;
            }
            taylor.push(a);
        }
        self.taylor = taylor;
    }

    /// Appends table cells covering `[a, b]`: bisects until one 8-point
    /// Gauss-Legendre rule over the cell agrees with the sum over its halves within
    /// `tol` metres (or `depth` runs out).
    #[allow(clippy::too_many_arguments)]
    fn adaptive_cells(
        &self,
        a: f64,
        b: f64,
        tol: f64,
        depth: usize,
        s: &mut f64,
        arc_u: &mut Vec<f64>,
        arc_s: &mut Vec<f64>,
    ) {
        let m = 0.5 * (a + b);
        let whole = self.speed_integral(a, b);
        let halves = self.speed_integral(a, m) + self.speed_integral(m, b);
        if depth == 0 || (whole - halves).abs() <= tol {
            *s += whole;
            arc_u.push(b);
            arc_s.push(*s);
        } else {
            self.adaptive_cells(a, m, tol, depth - 1, s, arc_u, arc_s);
            self.adaptive_cells(m, b, tol, depth - 1, s, arc_u, arc_s);
        }
    }

    /// `integral_a^b |C'(u)| du` with 8-point Gauss-Legendre (a, b in one table cell).
    fn speed_integral(&self, a: f64, b: f64) -> f64 {
        let half = 0.5 * (b - a);
        let mid = 0.5 * (a + b);
        let mut sum = 0.0;
        for (x, w) in GL_NODES.iter().zip(GL_WEIGHTS.iter()) {
            sum += w * self.first_derivative(mid + half * x).norm();
        }
        sum * half
    }

    /// Total arc length of the curve, metres.
    pub fn length_m(&self) -> f64 {
        self.arc_s.last().copied().unwrap_or(0.0)
    }

    /// Index `i` of the arc-length table cell `[arc_u[i], arc_u[i+1]]` holding `u`.
    fn arc_cell(&self, u: f64) -> usize {
        let i = self.arc_u.partition_point(|&x| x <= u);
        i.saturating_sub(1).min(self.arc_u.len().saturating_sub(2))
    }

    /// Arc length from `u = 0` to `u` (metres); `u` is clamped to `[0, 1]`.
    ///
    /// Table lookup plus one 8-point Gauss-Legendre integral inside the table cell
    /// (the table has at least four cells per knot span). Allocation free.
    pub fn arc_length_at(&self, u: f64) -> f64 {
        let u = clamp_unit(u);
        let i = self.arc_cell(u);
        self.arc_s[i] + self.speed_integral(self.arc_u[i], u)
    }

    /// The parameter `u` at arc length `s_m` (metres) from the start: the inverse of
    /// [`Self::arc_length_at`]. `s_m` is clamped to `[0, length_m()]` (NaN reads as 0).
    /// Safeguarded Newton iteration inside one table cell; allocation free.
    pub fn parameter_at_arc_length(&self, s_m: f64) -> f64 {
        let total = self.length_m();
        let s = if s_m.is_nan() {
            0.0
        } else {
            s_m.clamp(0.0, total)
        };
        let i = self
            .arc_s
            .partition_point(|&x| x <= s)
            .saturating_sub(1)
            .min(self.arc_s.len().saturating_sub(2));
        let (mut a, mut b) = (self.arc_u[i], self.arc_u[i + 1]);
        let (sa, sb) = (self.arc_s[i], self.arc_s[i + 1]);
        if sb <= sa {
            return a;
        }
        let mut u = a + (b - a) * (s - sa) / (sb - sa);
        for _ in 0..50 {
            let f = sa + self.speed_integral(self.arc_u[i], u) - s;
            if f.abs() <= 1e-14 * total.max(1e-3) {
                break;
            }
            if f > 0.0 {
                b = u;
            } else {
                a = u;
            }
            let speed = self.first_derivative(u).norm();
            let newton = u - f / speed;
            u = if speed > 0.0 && newton > a && newton < b {
                newton
            } else {
                0.5 * (a + b)
            };
            if b - a <= 4.0 * f64::EPSILON {
                break;
            }
        }
        u
    }

    /// Fast approximate arc length (linear interpolation in the table), metres.
    pub(crate) fn approx_arc_length_at(&self, u: f64) -> f64 {
        let i = self.arc_cell(u);
        let (u0, u1) = (self.arc_u[i], self.arc_u[i + 1]);
        let w = if u1 > u0 { (u - u0) / (u1 - u0) } else { 0.0 };
        self.arc_s[i] + w * (self.arc_s[i + 1] - self.arc_s[i])
    }

    /// Fast approximate inverse of the arc length (linear interpolation in the table).
    pub(crate) fn approx_parameter_at_arc_length(&self, s: f64) -> f64 {
        let s = s.clamp(0.0, self.length_m());
        let i = self
            .arc_s
            .partition_point(|&x| x <= s)
            .saturating_sub(1)
            .min(self.arc_s.len().saturating_sub(2));
        let (s0, s1) = (self.arc_s[i], self.arc_s[i + 1]);
        let w = if s1 > s0 { (s - s0) / (s1 - s0) } else { 0.0 };
        self.arc_u[i] + w * (self.arc_u[i + 1] - self.arc_u[i])
    }

    /// Coarse samples for the global re-search: (parameters, arc lengths in metres,
    /// points in the robot frame), all the same length.
    pub(crate) fn coarse_samples(&self) -> (&[f64], &[f64], &[Point3<f64>]) {
        (&self.coarse_u, &self.coarse_s, &self.coarse_points)
    }

    /// The same curve moved by the rigid transform `t` (e.g. `T_robot_ct` from the
    /// registration): every control point is mapped by `t` (and the derivative
    /// coefficients are rotated).
    ///
    /// B-splines are affine invariant and a rigid motion keeps every chord length, so
    /// the result equals re-interpolating the moved sample points (same knots, same
    /// sample parameters, same arc-length table) up to rounding. It gets a new
    /// [`Self::generation`].
    pub fn transformed(&self, t: &Pose) -> Self {
        BSplinePath {
            generation: crate::generation::next(),
            knots: self.knots.clone(),
            control_points: self.control_points.iter().map(|p| t * p).collect(),
            sample_parameters: self.sample_parameters.clone(),
            taylor: self
                .taylor
                .iter()
                .map(|a| {
                    let mut b = a.map(|v| t.rotation * v);
                    b[0] = (t * Point3::from(a[0])).coords;
                    b
                })
                .collect(),
            arc_u: self.arc_u.clone(),
            arc_s: self.arc_s.clone(),
            coarse_u: self.coarse_u.clone(),
            coarse_s: self.coarse_s.clone(),
            coarse_points: self.coarse_points.iter().map(|p| t * p).collect(),
        }
    }
}

/// The curve's data, not its generation: two paths built from the same points are
/// equal (a cache still treats them as different, which costs one search).
impl PartialEq for BSplinePath {
    fn eq(&self, other: &Self) -> bool {
        let BSplinePath {
            generation: _,
            knots,
            control_points,
            sample_parameters,
            taylor,
            arc_u,
            arc_s,
            coarse_u,
            coarse_s,
            coarse_points,
        } = self;
        *knots == other.knots
            && *control_points == other.control_points
            && *sample_parameters == other.sample_parameters
            && *taylor == other.taylor
            && *arc_u == other.arc_u
            && *arc_s == other.arc_s
            && *coarse_u == other.coarse_u
            && *coarse_s == other.coarse_s
            && *coarse_points == other.coarse_points
    }
}

/// Clamps a parameter to `[0, 1]`, NaN to 0.
pub(crate) fn clamp_unit(u: f64) -> f64 {
    if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) }
}

/// Normalised chord-length parameters: `x_0 = 0`, `x_i = sum_{j<=i} |P_j - P_{j-1}| /
/// total`, summed left to right (the fixture script sums the same way).
fn chord_length_parameters(points: &[Point3<f64>]) -> Result<Vec<f64>, PathBuildError> {
    let mut cum = Vec::with_capacity(points.len());
    cum.push(0.0);
    let mut acc = 0.0;
    for w in points.windows(2) {
        acc += (w[1] - w[0]).norm();
        cum.push(acc);
    }
    let total = acc;
    for (i, w) in cum.windows(2).enumerate() {
        let d = w[1] - w[0];
        if d <= REPEATED_POINT_RELATIVE * total {
            return Err(PathBuildError::RepeatedPoint { index: i + 1 });
        }
    }
    Ok(cum.iter().map(|c| c / total).collect())
}

/// scipy's default knot vector for odd degree `k` (`_not_a_knot`): `k + 1` copies of
/// `x[0]`, the interior sites `x[(k+1)/2 .. n-(k+1)/2]`, `k + 1` copies of `x[n-1]`.
fn not_a_knot_knots(x: &[f64]) -> Vec<f64> {
    let n = x.len();
    let half = ORDER / 2;
    let mut t = Vec::with_capacity(n + ORDER);
    t.extend(std::iter::repeat_n(x[0], ORDER));
    t.extend_from_slice(&x[half..n - half]);
    t.extend(std::iter::repeat_n(x[n - 1], ORDER));
    t
}

/// Knot span index `l` with `t[l] <= u < t[l+1]`, `DEGREE <= l <= n - 1` (`u = 1` maps
/// to the last non-empty span). `n` is the number of control points.
fn find_span(knots: &[f64], n: usize, u: f64) -> usize {
    if u >= knots[n] {
        return n - 1;
    }
    if u <= knots[DEGREE] {
        return DEGREE;
    }
    // Largest l in [DEGREE, n-1] with knots[l] <= u.
    let l = knots[DEGREE..n].partition_point(|&t| t <= u) + DEGREE - 1;
    l.clamp(DEGREE, n - 1)
}

/// The non-zero basis functions and their derivatives up to `nd` (<= DEGREE) at `u` on
/// knot span `span`: `ders[d][j]` is the d-th derivative of `N_{span-DEGREE+j}`
/// (The NURBS Book, algorithm A2.3). Rows above `nd` are zero.
fn basis_derivatives(knots: &[f64], span: usize, u: f64, nd: usize) -> [[f64; ORDER]; ORDER] {
    let p = DEGREE;
    let nd = nd.min(p);
    let mut ndu = [[0.0_f64; ORDER]; ORDER];
    let mut left = [0.0_f64; ORDER];
    let mut right = [0.0_f64; ORDER];
    ndu[0][0] = 1.0;
    for j in 1..=p {
        left[j] = u - knots[span + 1 - j];
        right[j] = knots[span + j] - u;
        let mut saved = 0.0;
        for r in 0..j {
            ndu[j][r] = right[r + 1] + left[j - r];
            let temp = ndu[r][j - 1] / ndu[j][r];
            ndu[r][j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j][j] = saved;
    }
    let mut ders = [[0.0_f64; ORDER]; ORDER];
    for j in 0..=p {
        ders[0][j] = ndu[j][p];
    }
    let mut a = [[0.0_f64; ORDER]; 2];
    for r in 0..=p {
        let (mut s1, mut s2) = (0usize, 1usize);
        a[0][0] = 1.0;
        for k in 1..=nd {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = p - k;
            if r >= k {
                let rk = rk as usize;
                a[s2][0] = a[s1][0] / ndu[pk + 1][rk];
                d = a[s2][0] * ndu[rk][pk];
            }
            let j1: usize = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2: usize = if r as isize - 1 <= pk as isize {
                k - 1
            } else {
                p - r
            };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                d += a[s2][j] * ndu[idx][pk];
            }
            if r <= pk {
                a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                d += a[s2][k] * ndu[r][pk];
            }
            ders[k][r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut factor = p as f64;
    for (k, row) in ders.iter_mut().enumerate().take(nd + 1).skip(1) {
        for v in row.iter_mut() {
            *v *= factor;
        }
        factor *= (p - k) as f64;
    }
    ders
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_points() -> Vec<Point3<f64>> {
        (0..9)
            .map(|i| {
                let s = i as f64 / 8.0;
                Point3::new(0.05 * s, 0.01 * (3.0 * s).sin(), 0.004 * s * s)
            })
            .collect()
    }

    #[test]
    fn interpolates_the_sample_points() {
        let pts = sample_points();
        let path = BSplinePath::interpolate(&pts).expect("valid points");
        for (p, &u) in pts.iter().zip(path.sample_parameters()) {
            assert!((path.point(u) - p).norm() < 1e-13);
        }
    }

    #[test]
    fn basis_is_a_partition_of_unity_with_zero_derivative_sums() {
        let path = BSplinePath::interpolate(&sample_points()).expect("valid points");
        let n = path.control_points().len();
        for k in 0..=40 {
            let u = k as f64 / 40.0;
            let span = find_span(path.knots(), n, u);
            let d = basis_derivatives(path.knots(), span, u, 3);
            assert!((d[0].iter().sum::<f64>() - 1.0).abs() < 1e-14);
            for row in &d[1..=3] {
                assert!(row.iter().sum::<f64>().abs() < 1e-8);
            }
            assert!(d[0].iter().all(|&b| b >= -1e-15));
        }
    }

    /// De Boor's triangular scheme on the six active control points: an evaluation
    /// independent of both the basis functions and the Taylor form.
    fn point_de_boor(path: &BSplinePath, u: f64) -> Vector3<f64> {
        let t = path.knots();
        let span = find_span(t, path.control_points().len(), u);
        let mut d = [Vector3::zeros(); ORDER];
        for (j, dj) in d.iter_mut().enumerate() {
            *dj = path.control_points()[span - DEGREE + j].coords;
        }
        for r in 1..=DEGREE {
            for j in (r..=DEGREE).rev() {
                let i = span - DEGREE + j;
                let (t0, t1) = (t[i], t[i + 1 + DEGREE - r]);
                let alpha = (u - t0) / (t1 - t0);
                d[j] = d[j - 1] * (1.0 - alpha) + d[j] * alpha;
            }
        }
        d[DEGREE]
    }

    #[test]
    fn taylor_form_matches_de_boor_and_basis_derivatives() {
        let path = BSplinePath::interpolate(&sample_points()).expect("valid points");
        let n = path.control_points().len();
        for k in 0..=333 {
            let u = k as f64 / 333.0;
            let scale = path.length_m();
            assert!(
                (path.point(u).coords - point_de_boor(&path, u)).norm()
                    < 1e-15 * scale.max(1.0) * 10.0
            );
            let span = find_span(path.knots(), n, u);
            let ders = basis_derivatives(path.knots(), span, u, DEGREE);
            for (order, row) in ders.iter().enumerate() {
                let expected = path.combine(span, row);
                let got = path.derivative(u, order);
                assert!(
                    (got - expected).norm() <= 1e-11 * expected.norm().max(1.0),
                    "order {order} at {u}"
                );
            }
            let (p, d1, d2) = path.eval2(u);
            assert!((p.coords - path.combine(span, &ders[0])).norm() < 1e-15);
            assert!((d1 - path.combine(span, &ders[1])).norm() < 1e-12 * d1.norm().max(1.0));
            assert!((d2 - path.combine(span, &ders[2])).norm() < 1e-11 * d2.norm().max(1.0));
        }
    }

    #[test]
    fn knot_vector_has_the_scipy_shape() {
        let path = BSplinePath::interpolate(&sample_points()).expect("valid points");
        let t = path.knots();
        let x = path.sample_parameters();
        assert_eq!(t.len(), x.len() + DEGREE + 1);
        assert!(t[..6].iter().all(|&v| v == 0.0));
        assert!(t[t.len() - 6..].iter().all(|&v| v == 1.0));
        assert_eq!(&t[6..t.len() - 6], &x[3..x.len() - 3]);
    }

    #[test]
    fn approximate_arc_inverse_is_consistent() {
        let path = BSplinePath::interpolate(&sample_points()).expect("valid points");
        for k in 0..=20 {
            let u = k as f64 / 20.0;
            let s = path.approx_arc_length_at(u);
            assert!((path.approx_parameter_at_arc_length(s) - u).abs() < 1e-12);
            assert!((s - path.arc_length_at(u)).abs() < 1e-3 * path.length_m());
        }
    }
    /// Very uneven spacing (10 mm legs, 1.9 mm turn): the quintic oscillates and its
    /// speed varies a lot inside one knot span; the adaptive table still matches a
    /// dense polyline.
    #[test]
    fn arc_length_of_an_oscillating_interpolant_matches_a_polyline() {
        let mut pts = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.010, 0.0, 0.0),
            Point3::new(0.020, 0.0, 0.0),
            Point3::new(0.030, 0.0, 0.0),
        ];
        for j in 1..5 {
            let a = -0.5 * std::f64::consts::PI + std::f64::consts::PI * j as f64 / 5.0;
            pts.push(Point3::new(
                0.030 + 0.003 * a.cos(),
                0.003 + 0.003 * a.sin(),
                0.0,
            ));
        }
        for x in [0.030, 0.020, 0.010, 0.0] {
            pts.push(Point3::new(x, 0.006, 0.0));
        }
        let path = BSplinePath::interpolate(&pts).expect("valid points");
        let n = 200_000;
        let mut poly = 0.0;
        let mut prev = path.point(0.0);
        for i in 1..=n {
            let q = path.point(i as f64 / n as f64);
            poly += (q - prev).norm();
            prev = q;
            if i == 26_000 {
                let s = path.arc_length_at(0.13);
                assert!((s - poly).abs() < 1e-9 * poly, "{s} vs {poly}");
            }
        }
        assert!((path.length_m() - poly).abs() < 1e-9 * poly);
    }

    #[test]
    fn nearly_coincident_sites_are_singular() {
        // Two consecutive gaps of 1e-11 of the total: each above the repeated-point
        // threshold, but three nearly equal collocation rows (second differences of
        // order 1e-22) make the LU pivots collapse.
        let pts: Vec<Point3<f64>> = [0.0_f64, 6e-11, 1.2e-10, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
            .iter()
            .map(|&x| Point3::new(x, (x * 0.3).sin(), 0.0))
            .collect();
        match BSplinePath::interpolate(&pts) {
            Err(PathBuildError::Singular { pivot_ratio }) => assert!(pivot_ratio < MIN_PIVOT_RATIO),
            other => panic!("expected Singular, got {other:?}"),
        }
    }
}
