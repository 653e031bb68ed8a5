//! Small fixed-width vector kernels of the dense solver. Every vector has the fixed
//! width [`MAX_QP_VARS`](crate::qp::MAX_QP_VARS) and is kept zero past the problem's
//! `n` entries, so the full-width loops below are exact and vectorise without bounds
//! checks.

use super::N;

/// A Givens rotation `(c, s, h)` with `c a + s b = h ≥ 0` and `−s a + c b = 0`.
#[inline]
pub(super) fn givens(a: f64, b: f64) -> (f64, f64, f64) {
    let h = (a * a + b * b).sqrt();
    if h == 0.0 {
        (1.0, 0.0, 0.0)
    } else {
        (a / h, b / h, h)
    }
}

/// `a · b` over the full width, with four partial sums.
#[inline]
pub(super) fn dot(a: &[f64; N], b: &[f64; N]) -> f64 {
    let mut acc = [0.0; 4];
    for j in 0..N / 4 {
        for l in 0..4 {
            acc[l] += a[4 * j + l] * b[4 * j + l];
        }
    }
    let mut s = (acc[0] + acc[2]) + (acc[1] + acc[3]);
    for k in 4 * (N / 4)..N {
        s += a[k] * b[k];
    }
    s
}

/// `(a · b, |a| · |b|)`: the product and the sum of the magnitudes of its terms (the
/// scale of its rounding error).
#[inline]
pub(super) fn dot_and_magnitude(a: &[f64; N], b: &[f64; N]) -> (f64, f64) {
    let (mut s, mut m) = ([0.0; 4], [0.0; 4]);
    for j in 0..N / 4 {
        for l in 0..4 {
            let t = a[4 * j + l] * b[4 * j + l];
            s[l] += t;
            m[l] += t.abs();
        }
    }
    let mut dot = (s[0] + s[2]) + (s[1] + s[3]);
    let mut mag = (m[0] + m[2]) + (m[1] + m[3]);
    for k in 4 * (N / 4)..N {
        let t = a[k] * b[k];
        dot += t;
        mag += t.abs();
    }
    (dot, mag)
}

/// `|a| · |b|`: the sum of the magnitudes of the terms of `a · b`.
#[inline]
pub(super) fn magnitude(a: &[f64; N], b: &[f64; N]) -> f64 {
    let mut m = [0.0; 4];
    for j in 0..N / 4 {
        for l in 0..4 {
            m[l] += (a[4 * j + l] * b[4 * j + l]).abs();
        }
    }
    let mut s = (m[0] + m[2]) + (m[1] + m[3]);
    for k in 4 * (N / 4)..N {
        s += (a[k] * b[k]).abs();
    }
    s
}

/// `y += alpha x` over the first `n` entries.
#[inline]
pub(super) fn axpy(y: &mut [f64; N], alpha: f64, x: &[f64; N], n: usize) {
    for (yi, xi) in y[..n].iter_mut().zip(&x[..n]) {
        *yi += alpha * xi;
    }
}

/// Applies a rotation to the vectors `x, y` (first `n` entries): `x ← c x + s y`,
/// `y ← −s x + c y`.
#[inline]
pub(super) fn rotate(x: &mut [f64; N], y: &mut [f64; N], c: f64, s: f64, n: usize) {
    for (xi, yi) in x[..n].iter_mut().zip(y[..n].iter_mut()) {
        let (a, b) = (*xi, *yi);
        *xi = c * a + s * b;
        *yi = c * b - s * a;
    }
}

/// Columns `k` and `k + 1` of a column-stored matrix, both mutable.
#[inline]
pub(super) fn column_pair(cols: &mut [[f64; N]; N], k: usize) -> (&mut [f64; N], &mut [f64; N]) {
    let (lo, hi) = cols.split_at_mut(k + 1);
    (&mut lo[k], &mut hi[0])
}
