//! The dual active-set iteration: choosing a violated row, the step directions, the
//! full and partial steps, the Givens updates of `J` and `R` on addition and removal,
//! and the two infeasibility certificates.

use super::linalg::{axpy, column_pair, dot, dot_and_magnitude, givens, magnitude, rotate};
use super::{
    DEPENDENCE_TOLERANCE, DISTANCE_LIMIT, DUAL_TOLERANCE, DenseQpSolver, FEASIBILITY_TOLERANCE, N,
    ROUNDING_TOLERANCE,
};
use crate::qp::QpError;

/// The outcome of one step-direction computation for row `p`.
pub(super) struct Step {
    /// `âₚ` depends on the active rows (`d₂` at its rounding level, no primal
    /// direction).
    pub dependent: bool,
    /// `‖d₂‖²` (= `zᵀ âₚ`).
    pub d2_sq: f64,
    /// An upper bound on the exact `‖d₂‖`: the computed one plus its rounding scale
    /// `ε_d ‖âₚ‖ ‖J₂‖_F`.
    pub d2_bound: f64,
}

/// What to do with a violated row that depends on the active rows.
pub(super) enum DependentRow {
    /// Implied by the active rows within the tolerance: skip it until the active set
    /// changes.
    Implied,
    /// Drop the active row at this position after a dual-only step.
    Drop(usize),
}

impl DenseQpSolver {
    /// `b̂ᵢ − âᵢ·y` (the violation of row `i`, positive when violated) and its
    /// tolerance `ε_f (|b̂ᵢ| + Σⱼ |âᵢⱼ yⱼ|) + ε_u ‖y‖₂`: relative to the terms compared,
    /// each on its own, plus the rounding the solve leaves in `y` (a unit row sees at
    /// most `‖Δy‖₂` of it).
    #[inline]
    pub(super) fn violation(&self, i: usize) -> (f64, f64) {
        let (ay, mag) = dot_and_magnitude(&self.a[i], &self.x);
        let b = self.b[i];
        (
            b - ay,
            FEASIBILITY_TOLERANCE * (b.abs() + mag) + ROUNDING_TOLERANCE * self.x_norm,
        )
    }

    /// The violation of row `i` when it exceeds the row's tolerance (see
    /// [`Self::violation`]), weighted for the choice of the row to add; `None` when the
    /// row holds. A row that holds to `ε_u ‖y‖₂` costs one dot product.
    #[inline(always)]
    pub(super) fn violated(&self, i: usize) -> Option<f64> {
        let v = self.b[i] - dot(&self.a[i], &self.x);
        let floor = ROUNDING_TOLERANCE * self.x_norm;
        if v <= floor {
            return None;
        }
        let mag = magnitude(&self.a[i], &self.x);
        let tol = FEASIBILITY_TOLERANCE * (self.b[i].abs() + mag) + floor;
        (v > tol).then_some(v * self.choice_weight[i])
    }

    /// Updates `‖y‖₂` after `y` changed.
    #[inline]
    pub(super) fn update_x_norm(&mut self) {
        self.x_norm = dot(&self.x, &self.x).sqrt();
    }

    /// The next row to add, and whether it came from the warm start; `None` when `y`
    /// satisfies every row within its tolerance.
    pub(super) fn choose(&mut self, m: usize, warm_cursor: &mut usize) -> Option<(usize, bool)> {
        while *warm_cursor < self.warm_count {
            let i = usize::from(self.warm[*warm_cursor]);
            *warm_cursor += 1;
            if i < m
                && !self.is_active[i]
                && self.skip_epoch[i] != self.epoch
                && self.violated(i).is_some()
            {
                return Some((i, true));
            }
        }
        self.stats.scans += 1;
        let mut best: Option<(usize, f64)> = None;
        for i in 0..m {
            if self.is_active[i] || self.skip_epoch[i] == self.epoch {
                continue;
            }
            if let Some(v) = self.violated(i)
                && best.is_none_or(|(_, bv)| v > bv)
            {
                best = Some((i, v));
            }
        }
        best.map(|(i, _)| (i, false))
    }

    /// `d = Jᵀ âₚ`, the dependence test, and (when independent) `z = J₂ d₂`; then
    /// `r = R⁻¹ d₁`.
    pub(super) fn step_direction(&mut self, row: usize, n: usize) -> Result<Step, QpError> {
        let q = self.q;
        let a = &self.a[row];
        let a_sq = dot(a, a);
        let (mut d2_sq, mut j2_sq) = (0.0, 0.0);
        for k in 0..n {
            let col = &self.jc[k];
            let s = dot(col, a);
            self.d[k] = s;
            if k >= q {
                d2_sq += s * s;
                j2_sq += dot(col, col);
            }
        }
        // NaN counts as dependent (no primal step is taken with it).
        let threshold = DEPENDENCE_TOLERANCE * DEPENDENCE_TOLERANCE * a_sq * j2_sq;
        let dependent = d2_sq <= threshold || d2_sq.is_nan();
        self.z = [0.0; N];
        if !dependent {
            for k in q..n {
                axpy(&mut self.z, self.d[k], &self.jc[k], n);
            }
        }
        // Back substitution R r = d₁.
        for i in (0..q).rev() {
            let mut s = self.d[i];
            for k in i + 1..q {
                s -= self.rc[k][i] * self.r[k];
            }
            let rii = self.rc[i][i];
            if rii == 0.0 {
                return Err(QpError::Numerical);
            }
            self.r[i] = s / rii;
        }
        let d2_bound = d2_sq.sqrt() + threshold.sqrt();
        Ok(Step {
            dependent,
            d2_sq,
            d2_bound,
        })
    }

    /// The partial step `t₁ = min uⱼ / rⱼ` over `rⱼ > ε_r ‖r‖∞`, and the position of
    /// the row whose multiplier reaches zero first.
    pub(super) fn partial_step(&self) -> (f64, Option<usize>) {
        let q = self.q;
        let r_max = self.r[..q].iter().fold(0.0f64, |acc, v| acc.max(v.abs()));
        let mut t1 = f64::INFINITY;
        let mut drop_k = None;
        for j in 0..q {
            if self.r[j] > DUAL_TOLERANCE * r_max {
                let t = self.u[j].max(0.0) / self.r[j];
                if t < t1 {
                    t1 = t;
                    drop_k = Some(j);
                }
            }
        }
        (t1, drop_k)
    }

    /// A violated row `p` with `âₚ = Σ rⱼ âⱼ` over the active rows (within rounding).
    /// On the active rows taken as equalities, row `p` reads `0 ≥ gap = b̂ₚ − Σ rⱼ b̂ⱼ`.
    ///
    /// * `gap` within the tolerance of the terms it sums (`ε_f (|b̂ₚ| + Σ |rⱼ b̂ⱼ|)`):
    ///   the row is implied and its violation at `y` is rounding.
    /// * Otherwise, some `rⱼ > 0`: a dual step drops that row.
    /// * Otherwise no drop is possible, and either certificate settles it:
    ///   1. (Farkas) the weights `w = (1, −r) ≥ 0`: every `y` that meets the rows has
    ///      `δ·y ≥ gap` for the residual `δ = âₚ − Σ rⱼ âⱼ`, and `|δ·y| ≤ ‖d₂‖ ‖y‖_H̃`
    ///      (`‖d₂‖` at most its bound `β`): impossible in the contract's ball when
    ///      `gap − tol > β (‖y_u‖_H̃ + R σ)`;
    ///   2. (distance) in exact arithmetic the step would add `p` with a full step
    ///      (no multiplier can reach zero), raising `‖y − y_u‖²_H̃` by
    ///      `violation² / ‖d₂‖² ≥ violation² / β²`; when that takes it beyond `(R σ)²`,
    ///      no point meeting the rows is in the ball (the objective only rises).
    ///
    ///   Infeasible if either holds; otherwise the row's near-dependence makes the
    ///   verdict undecidable at this precision: [`QpError::Numerical`].
    pub(super) fn dependent_row(
        &mut self,
        row: usize,
        step: &Step,
        drop_k: Option<usize>,
        n: usize,
    ) -> Result<DependentRow, QpError> {
        let q = self.q;
        let mut gap = self.b[row];
        let mut magnitude = self.b[row].abs();
        for j in 0..q {
            let rb = self.r[j] * self.b[self.act[j]];
            gap -= rb;
            magnitude += rb.abs();
        }
        let tol = FEASIBILITY_TOLERANCE * magnitude;
        if gap <= tol || gap.is_nan() {
            return Ok(DependentRow::Implied);
        }
        if let Some(k) = drop_k {
            return Ok(DependentRow::Drop(k));
        }
        let limit = DISTANCE_LIMIT * self.sigma;
        let reach = step.d2_bound * (self.unconstrained_norm_h + limit);
        let (violation, _) = self.violation(row);
        let rise = violation / step.d2_bound;
        if gap - tol > reach {
            self.record_certificate(Some((row, 1.0)), |s, j| -s.r[j]);
            return Err(QpError::Infeasible);
        }
        if self.distance_sq_h(n) + rise * rise > limit * limit {
            self.record_certificate(Some((row, 1.0)), |s, j| s.u[j].max(0.0));
            return Err(QpError::Infeasible);
        }
        Err(QpError::Numerical)
    }

    /// Stores the certificate: `extra` and the active rows with `weight(self, j)`.
    pub(super) fn record_certificate(
        &mut self,
        extra: Option<(usize, f64)>,
        weight: impl Fn(&Self, usize) -> f64,
    ) {
        let mut k = 0;
        if let Some((row, w)) = extra {
            self.cert_rows[0] = row as u16;
            self.cert_weights[0] = w;
            k = 1;
        }
        for j in 0..self.q {
            self.cert_rows[k] = self.act[j] as u16;
            self.cert_weights[k] = weight(self, j).max(0.0);
            k += 1;
        }
        self.cert_len = k;
    }

    /// `‖y − y_u‖²` in the metric of `H̃`: `‖Lᵀ (y − y_u)‖²`.
    fn distance_sq_h(&self, n: usize) -> f64 {
        let mut v = [0.0; N];
        for i in 0..n {
            v[i] = self.x[i] - self.unconstrained[i];
        }
        let mut sum = 0.0;
        for j in 0..n {
            // (Lᵀ v)_j = Σ_{i ≥ j} L[i][j] v_i.
            let s: f64 = (j..n).map(|i| self.l[i][j] * v[i]).sum();
            sum += s * s;
        }
        sum
    }

    /// Adds row `p` with multiplier `u_p` (uses `d` of the last step direction).
    pub(super) fn add(&mut self, p: usize, u_p: f64, n: usize) {
        let q = self.q;
        for i in (q + 1..n).rev() {
            let (c, s, h) = givens(self.d[i - 1], self.d[i]);
            if s != 0.0 {
                self.d[i - 1] = h;
                self.d[i] = 0.0;
                let (x, y) = column_pair(&mut self.jc, i - 1);
                rotate(x, y, c, s, n);
            }
        }
        self.rc[q] = [0.0; N];
        self.rc[q][..=q].copy_from_slice(&self.d[..=q]);
        self.act[q] = p;
        self.u[q] = u_p;
        self.is_active[p] = true;
        self.q = q + 1;
        self.epoch += 1;
        self.stats.additions += 1;
    }

    /// Recomputes `y` and `u` from the active set: `y = J₁ R⁻ᵀ b̂_A − J₂ J₂ᵀ g̃` (the
    /// minimiser with the active rows as equalities) and `u = R⁻¹ (R⁻ᵀ b̂_A + J₁ᵀ g̃)`,
    /// so that the rounding of the incremental steps does not accumulate (active rows
    /// drifting off their bound would make their duplicates look violated).
    ///
    /// Also the second certificate: `y` minimises the objective over the active rows
    /// taken as inequalities (the multipliers are `≥ 0`), a relaxation of the problem,
    /// so every point that meets all rows costs at least `f(y)`, and lies at least `√(2 (that − f(y_u)))` from `y_u` in the
    /// metric of `H̃`, where `f(y) − f(y_u) = ½ ‖R⁻ᵀ b̂_A + J₁ᵀ g̃‖²`. Beyond `R σ`:
    /// [`QpError::Infeasible`] (no point within the distance limit).
    pub(super) fn refresh_primal_dual(&mut self, n: usize) -> Result<(), QpError> {
        let q = self.q;
        let mut w = [0.0; N];
        let mut jg = [0.0; N];
        for (jgk, col) in jg[..n].iter_mut().zip(&self.jc[..n]) {
            *jgk = dot(col, &self.g);
        }
        // Rᵀ w₁ = b̂_A (R[k][i] = rc[i][k]).
        for i in 0..q {
            let s = self.b[self.act[i]] - dot(&self.rc[i], &w);
            let rii = self.rc[i][i];
            if rii == 0.0 {
                return Err(QpError::Numerical);
            }
            w[i] = s / rii;
        }
        let mut rise_sq = 0.0;
        let mut v = [0.0; N];
        for i in 0..q {
            v[i] = w[i] + jg[i];
            rise_sq += v[i] * v[i];
        }
        for k in q..n {
            w[k] = -jg[k];
        }
        self.x = [0.0; N];
        for (wk, col) in w[..n].iter().zip(&self.jc[..n]) {
            axpy(&mut self.x, *wk, col, n);
        }
        self.update_x_norm();
        // R u = w₁ + J₁ᵀ g̃.
        for i in (0..q).rev() {
            let mut s = v[i];
            for k in i + 1..q {
                s -= self.rc[k][i] * self.u[k];
            }
            self.u[i] = s / self.rc[i][i];
        }
        let limit = DISTANCE_LIMIT * self.sigma;
        if rise_sq > limit * limit {
            self.record_certificate(None, |s, j| s.u[j].max(0.0));
            return Err(QpError::Infeasible);
        }
        Ok(())
    }

    /// Drops the active row at position `k` and restores the triangle of `R`.
    pub(super) fn drop_at(&mut self, k: usize, n: usize) {
        let q_old = self.q;
        self.is_active[self.act[k]] = false;
        for c in k..q_old - 1 {
            self.rc[c] = self.rc[c + 1];
            self.act[c] = self.act[c + 1];
            self.u[c] = self.u[c + 1];
        }
        let q = q_old - 1;
        for c in k..q {
            let (cs, sn, h) = givens(self.rc[c][c], self.rc[c][c + 1]);
            if sn == 0.0 {
                continue;
            }
            self.rc[c][c] = h;
            self.rc[c][c + 1] = 0.0;
            for col in self.rc[c + 1..q].iter_mut() {
                let (a, b) = (col[c], col[c + 1]);
                col[c] = cs * a + sn * b;
                col[c + 1] = cs * b - sn * a;
            }
            let (x, y) = column_pair(&mut self.jc, c);
            rotate(x, y, cs, sn, n);
        }
        self.q = q;
        self.epoch += 1;
        self.stats.removals += 1;
    }
}
