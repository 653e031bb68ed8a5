//! Polishing: the exact equality-constrained minimiser on the interior point's active
//! rows (see the module docs).

use super::ScaledQp;
use crate::qp::{MAX_ACTIVE, MAX_QP_VARS, QpHessian, QpVector};

/// An equality-constrained solve of the polishing step (scaled units).
struct EqualityQp {
    y: QpVector,
    u: QpVector,
    kept: [usize; MAX_ACTIVE],
    nk: usize,
    left: [usize; MAX_ACTIVE],
    nl: usize,
}

impl ScaledQp {
    /// Polishing (see the module docs): the exact minimiser with the rows `w` held as
    /// equalities, on the scaled data last pushed (`P`, `q`, `A_c`, `b_c`), by the
    /// range-space method: `y = P^-1 (Âᵀ u - q)` with `(Â P^-1 Âᵀ) u = b̂ + Â P^-1 q`,
    /// where `Â = -A_c[w]`, `b̂ = -b_c[w]` (rows of unit length). Rows of `w` that are
    /// linearly dependent on earlier ones (Gram-Schmidt in the `P^-1` metric) are left
    /// out of the solve with multiplier 0; a kept row whose multiplier comes out
    /// negative hands it to a left-out opposite twin (`â_j = -â_i`, `b̂_j = -b̂_i`: the
    /// two rows of an equality, like the controller's pinned slack). Accepted, and
    /// written into `w` (the rows with a multiplier), `y` and `u`, only when every
    /// multiplier is non-negative and every one of the `m` rows holds (to 1e-11 in the
    /// scaled units, where rows have unit length and the data is of order one);
    /// otherwise the arguments keep the interior point's values. Returns the new
    /// active count. Allocation-free (fixed-size matrices).
    pub(super) fn polish(
        &self,
        m: usize,
        w: &mut [usize; MAX_ACTIVE],
        nw: usize,
        y: &mut QpVector,
        u: &mut [f64; MAX_ACTIVE],
    ) -> Option<usize> {
        let n = self.n;
        let mut pm = QpHessian::identity();
        let mut k = 0;
        for j in 0..n {
            for i in 0..=j {
                pm[(i, j)] = self.p_values[k];
                pm[(j, i)] = self.p_values[k];
                k += 1;
            }
        }
        let chol = pm.cholesky()?;
        let mut q = QpVector::zeros();
        for j in 0..n {
            q[j] = self.q_values[j];
        }
        let pq = chol.solve(&q); // P^-1 q
        // Working set: the interior point's active rows, corrected by a few primal
        // active-set moves (drop the most negative multiplier, add the most violated
        // row) when its guess was off by a weakly active row.
        let mut cur = *w;
        let mut nc = nw;
        for _ in 0..3 * MAX_ACTIVE {
            let eq = self.equality_qp(&chol, &pq, &cur[..nc])?;
            // Multipliers, a negative one handed to an opposite twin when there is one.
            let mut out_w = [0usize; MAX_ACTIVE];
            let mut out_u = [0.0; MAX_ACTIVE];
            let mut no = 0;
            let mut most_negative: Option<(usize, f64)> = None;
            for c in 0..eq.nk {
                let (i, ui) = (eq.kept[c], eq.u[c]);
                let target = if ui >= -1e-12 {
                    Some((i, ui.max(0.0)))
                } else {
                    let ai = self.scaled_row(i);
                    eq.left[..eq.nl]
                        .iter()
                        .find(|&&j| {
                            (self.scaled_row(j) + ai).norm() <= 1e-9
                                && (self.b_values[j] + self.b_values[i]).abs()
                                    <= 1e-9 * (1.0 + self.b_values[i].abs())
                        })
                        .map(|&j| (j, -ui))
                };
                match target {
                    Some((i, ui)) => {
                        if ui > 0.0 && no < MAX_ACTIVE {
                            out_w[no] = i;
                            out_u[no] = ui;
                            no += 1;
                        }
                    }
                    None => {
                        if most_negative.is_none_or(|(_, v)| ui < v) {
                            most_negative = Some((i, ui));
                        }
                    }
                }
            }
            if let Some((i, _)) = most_negative {
                let pos = cur[..nc].iter().position(|&r| r == i)?;
                cur.copy_within(pos + 1..nc, pos);
                nc -= 1;
                continue;
            }
            let mut most_violated: Option<(usize, f64)> = None;
            for i in 0..m {
                let v = -self.b_values[i] - self.scaled_row(i).dot(&eq.y);
                if v > 1e-11 && most_violated.is_none_or(|(_, w)| v > w) {
                    most_violated = Some((i, v));
                }
            }
            if let Some((i, _)) = most_violated {
                if nc == MAX_ACTIVE || cur[..nc].contains(&i) {
                    return None;
                }
                cur[nc] = i;
                nc += 1;
                continue;
            }
            for j in 0..n {
                y[j] = eq.y[j];
            }
            *w = out_w;
            *u = out_u;
            return Some(no);
        }
        None
    }

    /// Row `i` of the scaled problem as pushed (`â_i = -A_c[i]`, unit length).
    fn scaled_row(&self, i: usize) -> QpVector {
        let mut r = QpVector::zeros();
        for j in 0..self.n {
            r[j] = -self.a_values[j * self.rows + i];
        }
        r
    }

    /// The minimiser of the scaled QP with the rows `ws` held as equalities (range
    /// space: `y = P^-1 (Âᵀ u - q)`, `(Â P^-1 Âᵀ) u = b̂ + Â P^-1 q`), leaving out rows
    /// that are linearly dependent on earlier ones (Gram-Schmidt in the `P^-1`
    /// metric). `None` when the reduced matrix is not positive definite or the result
    /// is not finite.
    fn equality_qp(
        &self,
        chol: &nalgebra::Cholesky<f64, nalgebra::Const<MAX_QP_VARS>>,
        pq: &QpVector,
        ws: &[usize],
    ) -> Option<EqualityQp> {
        let n = self.n;
        let mut eq = EqualityQp {
            y: QpVector::zeros(),
            u: QpVector::zeros(),
            kept: [0; MAX_ACTIVE],
            nk: 0,
            left: [0; MAX_ACTIVE],
            nl: 0,
        };
        let mut basis = QpHessian::zeros();
        for &i in ws {
            let mut v = self.scaled_row(i);
            chol.l().solve_lower_triangular_mut(&mut v);
            let v0 = v.norm();
            for c in 0..eq.nk {
                let e = basis.column(c).into_owned();
                v -= e * e.dot(&v);
            }
            let vn = v.norm();
            if eq.nk < n && vn > 1e-8 * v0 {
                basis.set_column(eq.nk, &(v / vn));
                eq.kept[eq.nk] = i;
                eq.nk += 1;
            } else if eq.nl < MAX_ACTIVE {
                eq.left[eq.nl] = i;
                eq.nl += 1;
            }
        }
        let mut pa = QpHessian::zeros();
        for c in 0..eq.nk {
            pa.set_column(c, &chol.solve(&self.scaled_row(eq.kept[c])));
        }
        let mut sm = QpHessian::identity();
        let mut rhs = QpVector::zeros();
        for r in 0..eq.nk {
            let ai = self.scaled_row(eq.kept[r]);
            for c in 0..eq.nk {
                sm[(r, c)] = ai.dot(&pa.column(c));
            }
            rhs[r] = -self.b_values[eq.kept[r]] + ai.dot(pq);
        }
        eq.u = sm.cholesky()?.solve(&rhs);
        eq.y = -pq;
        for c in 0..eq.nk {
            eq.y += pa.column(c) * eq.u[c];
        }
        eq.y.iter().all(|v| v.is_finite()).then_some(eq)
    }
}
