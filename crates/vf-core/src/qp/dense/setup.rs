//! The set-up phases of a solve: checking and scaling the data, the factorisation of
//! the scaled Hessian and the unconstrained minimum, and the problem's scale.

use super::linalg::{axpy, dot};
use super::{DenseQpSolver, N, PIVOT_TOLERANCE};
use crate::qp::{QpError, QpProblem};

impl DenseQpSolver {
    /// Checks sizes and finiteness, then scales the problem: the variables by
    /// `dⱼ = Hⱼⱼ^(-1/2)` (the scaled Hessian has a unit diagonal) and each row to unit
    /// Euclidean length in the scaled variables. An exactly zero row with `bᵢ > 0`
    /// reads `0 ≥ bᵢ`: [`QpError::Infeasible`] (certified); with `bᵢ ≤ 0` it is no
    /// constraint and is stored as `0 ≥ 0`.
    pub(super) fn load(&mut self, p: &QpProblem) -> Result<(), QpError> {
        let (n, m) = (p.n, p.m);
        if n > self.n_max || m > self.m_max {
            return Err(QpError::TooLarge);
        }
        for i in 0..n {
            if (0..n).any(|j| !p.h[(i, j)].is_finite()) || !p.g[i].is_finite() {
                return Err(QpError::NonFinite);
            }
        }
        self.var_scale = [0.0; N];
        self.g = [0.0; N];
        for j in 0..n {
            let hjj = p.h[(j, j)];
            // Finite (checked above) and positive.
            if hjj <= 0.0 {
                return Err(QpError::NotPositiveDefinite);
            }
            let d = 1.0 / hjj.sqrt();
            if !(d.is_finite() && d > 0.0) {
                return Err(QpError::Numerical);
            }
            self.var_scale[j] = d;
            self.g[j] = p.g[j] * d;
        }
        let mut infeasible = false;
        for i in 0..m {
            let src = &p.a[i];
            let dst = &mut self.a[i];
            *dst = [0.0; N];
            let mut norm_sq = 0.0;
            for j in 0..n {
                let v = src[j] * self.var_scale[j];
                dst[j] = v;
                norm_sq += v * v;
            }
            // A NaN or an infinity in the row makes the sum of squares non-finite (so
            // does overflow, told apart here).
            if !norm_sq.is_finite() || !p.b[i].is_finite() {
                let bad = !p.b[i].is_finite() || src[..n].iter().any(|v| !v.is_finite());
                return Err(if bad {
                    QpError::NonFinite
                } else {
                    QpError::Numerical
                });
            }
            let norm = norm_sq.sqrt();
            let b = if norm > 0.0 { p.b[i] / norm } else { 0.0 };
            if norm > 0.0 && b.is_finite() {
                let inv = 1.0 / norm;
                dst[..n].iter_mut().for_each(|v| *v *= inv);
                self.b[i] = b;
                self.row_scale[i] = norm;
                let norm1: f64 = src[..n].iter().map(|v| v.abs()).sum();
                self.choice_weight[i] = norm / norm1;
            } else {
                // `0 ≥ bᵢ`, or a row so short that its offset overflows: with `bᵢ > 0`
                // no finite x satisfies it; otherwise every x does.
                if p.b[i] > 0.0 && !infeasible {
                    infeasible = true;
                    self.cert_rows[0] = i as u16;
                    self.cert_weights[0] = 1.0;
                    self.cert_len = 1;
                }
                *dst = [0.0; N];
                self.b[i] = 0.0;
                self.row_scale[i] = 0.0;
                self.choice_weight[i] = 0.0;
            }
        }
        if infeasible {
            return Err(QpError::Infeasible);
        }
        Ok(())
    }

    /// `H̃ = L Lᵀ` for the scaled Hessian `H̃ = D ½(H + Hᵀ) D`, then `J = L⁻ᵀ`, the
    /// unconstrained minimum `y_u = −J Jᵀ g̃` (the first iterate) and `Jᵀ g̃`.
    pub(super) fn factor(&mut self, p: &QpProblem) -> Result<(), QpError> {
        let n = p.n;
        let d = self.var_scale;
        for i in 0..n {
            for j in 0..=i {
                let mut s = 0.5 * (p.h[(i, j)] + p.h[(j, i)]) * d[i] * d[j];
                for k in 0..j {
                    s -= self.l[i][k] * self.l[j][k];
                }
                if !s.is_finite() {
                    return Err(QpError::Numerical);
                }
                if i == j {
                    // The scaled diagonal is 1: a pivot at or below `ε_p` means the
                    // Schur complement vanished relative to the diagonal entry.
                    if s <= PIVOT_TOLERANCE {
                        return Err(QpError::NotPositiveDefinite);
                    }
                    self.l[i][i] = s.sqrt();
                } else {
                    self.l[i][j] = s / self.l[j][j];
                }
            }
        }
        // Column k of J = L⁻ᵀ is row k of L⁻¹ (lower triangular).
        for i in 0..n {
            let inv = 1.0 / self.l[i][i];
            for k in 0..i {
                let mut s = 0.0;
                for pp in k..i {
                    s -= self.l[i][pp] * self.jc[pp][k];
                }
                self.jc[i][k] = s * inv;
            }
            self.jc[i][i] = inv;
            self.jc[i][i + 1..].iter_mut().for_each(|v| *v = 0.0);
        }
        for col in self.jc[n..].iter_mut() {
            *col = [0.0; N];
        }
        self.x = [0.0; N];
        let mut g_h_sq = 0.0;
        for k in 0..n {
            let w = dot(&self.jc[k], &self.g);
            g_h_sq += w * w;
            axpy(&mut self.x, -w, &self.jc[k], n);
        }
        self.update_x_norm();
        self.unconstrained = self.x;
        // ‖y_u‖ in the metric of H̃ is ‖Jᵀ g̃‖.
        self.unconstrained_norm_h = g_h_sq.sqrt();
        if !self.unconstrained_norm_h.is_finite() {
            return Err(QpError::Numerical);
        }
        Ok(())
    }

    /// The problem's length scale `σ` (scaled variables): the larger of the
    /// unconstrained minimum's size `‖y_u‖∞` and the largest distance `b̂ᵢ⁺` by which a
    /// row pushes the solution away from the origin. The infeasibility verdicts hold
    /// within `R σ` of the unconstrained minimum.
    pub(super) fn set_problem_scale(&mut self, n: usize, m: usize) {
        let y_u = self.x[..n].iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        let push = self.b[..m].iter().fold(0.0f64, |acc, &v| acc.max(v));
        self.sigma = y_u.max(push).max(f64::MIN_POSITIVE);
    }
}
