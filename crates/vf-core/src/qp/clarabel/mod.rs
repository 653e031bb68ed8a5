//! The Clarabel backend: an interior-point solver, set up once for a range of problem
//! sizes and updated in place every cycle.
//!
//! Clarabel solves `min ½xᵀPx + qᵀx  s.t.  A_c x + s = b_c, s ∈ K`. Our rows `A x ≥ b`
//! become `A_c = -A`, `b_c = -b` with `K` the non-negative orthant. The sparsity
//! pattern is fixed at construction: `P` is the dense upper triangle of `n x n`, `A_c`
//! is dense `rows x n`. Since Clarabel cannot change its row count after set-up, the
//! backend keeps one set of solvers (a *stage*, `stage.rs`) for every multiple of
//! [`ROW_STEP`] rows up to `m_max` (and `m_max` itself), and solves a problem of `m`
//! rows on the smallest stage that holds it. The stage's rows beyond `m` are padded
//! with zero rows whose right-hand side is on the data's scale (the largest `|b_i|` of
//! the real rows, at least 1 in the scaled units), so they are inactive and do not
//! disturb the interior point's scaling.
//!
//! The problem is scaled before it is handed over, since Clarabel's own equilibration is
//! off: the variables by `diag(H)^(-1/2)` (a unit-diagonal Hessian), each row to unit
//! length in the scaled variables, and everything by the data's magnitude `sigma`
//! (Clarabel's tolerances are absolute, while joint increments are 1e-6 to 1e-3 m or
//! rad). The result and the multipliers are scaled back.
//!
//! Attempts (`stage.rs`): a first attempt at tolerance 1e-10 without iterative
//! refinement; when it does not settle, a retry at 1e-9 with refinement. Clarabel's
//! `AlmostSolved` (reduced accuracy) is accepted only when polishing turns it into a
//! verified KKT point; otherwise it goes to the retry, and after the retry it is a
//! [`QpError::Numerical`].
//!
//! Polishing (`polish.rs`): an interior point stops at a small duality gap, which
//! leaves `x` loose along weakly curved directions (the controller's Hessian has a
//! condition number of about 1e8: the paper's small joint-motion weight against the tip
//! weight). After a `Solved` (or `AlmostSolved`), the rows with `z > s` are taken as the active set and the
//! equality-constrained minimiser on them is computed exactly (range-space method,
//! fixed-size Cholesky factors); it replaces the interior point only when its
//! multipliers are non-negative and every row holds, i.e. when it is the KKT point of
//! the problem. Otherwise (degenerate or mis-identified active set) the interior point
//! is kept. [`ClarabelQpSolver::last_polished`] tells which.
//!
//! Feasibility verdict: when neither the first attempt nor the retry settles (an
//! interior point converges slowly on a problem that is infeasible by a small margin),
//! a phase-1 LP (`min t` subject to `â_i y + t >= b̂_i`, `t >= -1`; always feasible
//! and bounded) decides: an optimal `t > 1e-8` proves infeasibility
//! ([`QpError::Infeasible`]); otherwise the failure is reported as it was.
//!
//! Settings that make in-place updates legal and results repeatable: presolve off,
//! structural zeros kept (`input_sparse_dropzeros = false`), equilibration off (it is
//! computed once from the set-up data and would be stale for later data), verbose off.
//! A refused update is a [`QpError::Numerical`] at solve time; [`ClarabelQpSolver::new`]
//! performs one update on every solver at set-up so that a configuration that refuses
//! updates fails at start-up, not in the loop.
//!
//! Allocation: Clarabel 0.11 allocates inside `solve()` (its timers); the project does
//! not patch or vendor it. The count per solve is measured by the integration test
//! `alloc::clarabel_allocations_per_solve` and reported in `BENCHMARKS.md`. That is why
//! the dense solver is the default on the real-time path and Clarabel its fallback.
//!
//! # Decisions
//!
//! * **Tolerances 1e-10 (first attempt), 1e-9 (retry), on the scaled problem** (they
//!   were 1e-13 and 1e-11). The controller needs primal feasibility on its rows' scale,
//!   not 1e-13: it accepts a result whose worst row violation is within `1e-6 |b_k| +
//!   1e-12` (relative, with an absolute floor) and then checks the true geometry to
//!   the µm. In the scaled units every row has unit length and the largest `|b̂_i|` or
//!   `|ĝ_j|` is 1, so Clarabel's feasibility tolerance bounds row `i`'s violation by
//!   `1e-10 r_i sigma` in its own units: 1e-10 of the problem's largest right-hand side
//!   (millimetres and milliradians for the controller's distance and velocity-limited
//!   joint rows; of order 1 once the tip-direction slack is freed, whose bound row has
//!   `b = -(10 |dp| + 1)`), four orders below the relative 1e-6. That is the interior point; the
//!   result is normally the polished point, exact up to rounding, and the interior
//!   point only has to tell active from inactive rows (`z > s`). Only when polishing
//!   fails is the interior point returned; on a row with `b = 0` its violation can then
//!   exceed the controller's 1e-12 floor, and the controller holds (a safe outcome; on
//!   the 1,322 scene QPs of the benchmark and the 1,257 of the cross-check polishing
//!   never failed). Measured on the cross-check (`tests/it/qp_cross.rs`, see
//!   `docs/qp-crosscheck.md`): at 1e-10 every scene tally is as it was at 1e-13; at
//!   1e-9 the interior points that polishing cannot improve (degenerate random
//!   problems) drift to 5e-7 from the known optimum; at 1e-8 one random problem fails
//!   the 1e-6 agreement. 1e-10 takes about 12 iterations where 1e-13 took about 15.
//! * **No iterative refinement in the first attempt.** Each KKT solve was refined to
//!   Clarabel's 1e-13 relative residual (a KKT product and a second triangular solve
//!   per KKT solve on these problems): a third of the instructions of a solve, for
//!   steps whose extra digits do not change which rows come out active. The retry keeps
//!   refinement on: it is the careful attempt for problems the first could not settle.
//! * **`AlmostSolved` is accepted when polishing verifies the KKT point.** Clarabel's
//!   reduced-accuracy status is a failure on its own (the point may violate rows by
//!   1e-4), but a polished point is checked against every row and every multiplier,
//!   which proves it the optimum of the convex QP whatever the interior point's status.
//!   Without this, a well-conditioned random problem (seed 0x5f0b89b1) ended
//!   `Numerical` on the 8-row stage; the retry and the phase-1 LP ran 0 times on the
//!   10,600 random problems after the change.
//! * **Stages of [`ROW_STEP`] rows instead of one solver padded to `m_max`.** The
//!   controller sizes the backend for its worst case (57 rows for the bundled robot and
//!   32 pairs) while its QPs have 20-30 rows; every padding row costs a KKT row in each
//!   factorisation and solve (the TRIDENT QPs took 1.7x the instructions padded to 57
//!   rows as at their own 28). With stages of 8 rows at most 7 padding rows remain.
//!   The price is paid at set-up: three Clarabel solvers per stage (24 for 57 rows),
//!   built in about 0.8 ms instead of 0.14 ms (`--bench qp` prints it); a solve
//!   allocates nothing beyond Clarabel's own.
//! * Not changed: Clarabel's static and dynamic regularisation (they keep the
//!   quasi-definite factorisation safe; not measured separately), the direct solver
//!   QDLDL (faer needs Clarabel's optional `faer-sparse` feature; not tried), and
//!   Clarabel's timers (7 % of a solve now, and they allocate; they cannot be switched
//!   off in 0.11).

mod polish;
mod stage;

use clarabel::solver::SolverStatus;

use super::{MAX_ACTIVE, MAX_QP_ROWS, MAX_QP_VARS, QpError, QpProblem, QpSolution, QpSolver};
use stage::Stage;

/// Row capacities of the stages step by this many rows (see the Decisions).
pub const ROW_STEP: usize = 8;

/// What the last [`ClarabelQpSolver`] solve did (deterministic work counts, for
/// benchmarks and reports).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ClarabelStats {
    /// Interior-point iterations over every attempt that ran (first attempt, retry,
    /// phase 1).
    pub iterations: usize,
    /// Whether the retry ran (the first attempt did not settle).
    pub retried: bool,
    /// Whether the phase-1 LP ran (neither attempt settled).
    pub phase1: bool,
    /// Whether the solution returned is the polished one.
    pub polished: bool,
    /// Row capacity of the stage that solved (the problem's rows plus padding).
    pub stage_rows: usize,
}

/// Set-up error of the Clarabel backend.
#[derive(Debug, thiserror::Error)]
pub enum ClarabelSetupError {
    /// Sizes outside `1..=MAX_QP_VARS` variables or `1..=MAX_QP_ROWS` rows.
    #[error("Clarabel QP size n = {n}, m = {m} outside 1..={MAX_QP_VARS}, 1..={MAX_QP_ROWS}")]
    Size {
        /// Variables.
        n: usize,
        /// Rows.
        m: usize,
    },
    /// Clarabel rejected the set-up.
    #[error("Clarabel set-up failed: {0}")]
    Solver(String),
    /// Clarabel refused an in-place data update at set-up.
    #[error("Clarabel refuses in-place data updates: {0}")]
    UpdateRefused(String),
}

/// The scaled problem as handed to Clarabel (see the module docs), laid out for one
/// stage's row capacity `rows`: `P` (upper triangle, column-major), `q`, `A_c`
/// (`rows x n`, column-major), `b_c`.
struct ScaledQp {
    n: usize,
    rows: usize,
    p_values: Vec<f64>,
    q_values: Vec<f64>,
    a_values: Vec<f64>,
    b_values: Vec<f64>,
}

/// Interior-point backend (see the module docs).
pub struct ClarabelQpSolver {
    n: usize,
    m_max: usize,
    /// By increasing row capacity; the last holds `m_max` rows.
    stages: Vec<Stage>,
    row_scale: Vec<f64>,
    stats: ClarabelStats,
}

impl std::fmt::Debug for ClarabelQpSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClarabelQpSolver")
            .field("n", &self.n)
            .field("m_max", &self.m_max)
            .field("stages", &self.stages.len())
            .finish_non_exhaustive()
    }
}

/// The variable scaling `d = diag(H)^(-1/2)` and the data's magnitude `sigma`, with
/// each row's length in the scaled variables written to `row_scale` (1 for a zero
/// row). Errors: non-finite data; a zero row `0 >= b > 0` (infeasible).
fn scaling(p: &QpProblem, row_scale: &mut [f64]) -> Result<([f64; MAX_QP_VARS], f64), QpError> {
    let n = p.n;
    let mut d = [1.0; MAX_QP_VARS];
    for j in 0..n {
        let hjj = p.h[(j, j)];
        if !(p.g[j].is_finite() && hjj.is_finite()) {
            return Err(QpError::NonFinite);
        }
        if hjj > 0.0 {
            d[j] = 1.0 / hjj.sqrt();
        }
    }
    let mut sigma: f64 = 0.0;
    for i in 0..p.m {
        if !p.b[i].is_finite() {
            return Err(QpError::NonFinite);
        }
        let mut r2 = 0.0;
        for j in 0..n {
            let v = p.a[i][j] * d[j];
            if !v.is_finite() {
                return Err(QpError::NonFinite);
            }
            r2 += v * v;
        }
        if r2 == 0.0 {
            // A zero row reads 0 >= b: infeasible when b > 0, void otherwise (an
            // interior-point method can only certify the first slowly).
            if p.b[i] > 0.0 {
                return Err(QpError::Infeasible);
            }
            row_scale[i] = 1.0;
            continue;
        }
        let r = r2.sqrt();
        row_scale[i] = r;
        sigma = sigma.max(p.b[i].abs() / r);
    }
    for j in 0..n {
        sigma = sigma.max((p.g[j] * d[j]).abs());
    }
    let sigma = if sigma > 1e-300 { sigma } else { 1.0 };
    Ok((d, sigma))
}

impl ScaledQp {
    /// `P = D H D`, `q = D g / sigma`, `A_c = -A D / r`, `b_c = -b / (r sigma)`; the
    /// rows from `m` on, and zero rows (void, see [`scaling`]), are
    /// padding rows `0 y <= pad` with `pad` the largest `|b_c|` (at least 1): inactive,
    /// on the data's scale.
    fn fill(
        &mut self,
        p: &QpProblem,
        d: &[f64; MAX_QP_VARS],
        sigma: f64,
        row_scale: &[f64],
    ) -> Result<(), QpError> {
        let (n, m, rows) = (self.n, p.m, self.rows);
        let mut k = 0;
        for j in 0..n {
            for i in 0..=j {
                let v = 0.5 * (p.h[(i, j)] + p.h[(j, i)]) * d[i] * d[j];
                if !v.is_finite() {
                    return Err(QpError::NonFinite);
                }
                self.p_values[k] = v;
                k += 1;
            }
            self.q_values[j] = p.g[j] * d[j] / sigma;
        }
        let mut pad: f64 = 1.0;
        for i in 0..m {
            pad = pad.max(p.b[i].abs() / (row_scale[i] * sigma));
        }
        for j in 0..n {
            for i in 0..rows {
                self.a_values[j * rows + i] = if i < m {
                    -p.a[i][j] * d[j] / row_scale[i]
                } else {
                    0.0
                };
            }
        }
        let is_zero = |i: usize| p.a[i][..n].iter().all(|v| *v == 0.0);
        for i in 0..rows {
            self.b_values[i] = if i < m && !is_zero(i) {
                -p.b[i] / (row_scale[i] * sigma)
            } else {
                pad
            };
        }
        Ok(())
    }
}

impl ClarabelQpSolver {
    /// A solver for exactly `n` variables and up to `m_max` rows.
    pub fn new(n: usize, m_max: usize) -> Result<Self, ClarabelSetupError> {
        if !(1..=MAX_QP_VARS).contains(&n) || !(1..=MAX_QP_ROWS).contains(&m_max) {
            return Err(ClarabelSetupError::Size { n, m: m_max });
        }
        let mut stages = Vec::with_capacity(m_max.div_ceil(ROW_STEP));
        let mut rows = ROW_STEP.min(m_max);
        loop {
            stages.push(Stage::new(n, rows)?);
            if rows == m_max {
                break;
            }
            rows = (rows + ROW_STEP).min(m_max);
        }
        for stage in &mut stages {
            stage
                .check_updates()
                .map_err(|e| ClarabelSetupError::UpdateRefused(e.to_string()))?;
        }
        Ok(Self {
            n,
            m_max,
            stages,
            row_scale: vec![1.0; m_max],
            stats: ClarabelStats::default(),
        })
    }

    /// Whether the last successful solve was polished (see the module docs).
    pub fn last_polished(&self) -> bool {
        self.stats.polished
    }

    /// The work counts of the last solve (see [`ClarabelStats`]).
    pub fn last_stats(&self) -> ClarabelStats {
        self.stats
    }

    /// The row capacities of the stages, smallest first (see the module docs).
    pub fn stage_rows(&self) -> impl Iterator<Item = usize> + '_ {
        self.stages.iter().map(|s| s.rows)
    }
}

/// A solution in the scaled units: `y`, the active rows `w[..nw]` and their
/// multipliers `u`.
struct Scaled {
    y: super::QpVector,
    w: [usize; MAX_ACTIVE],
    u: [f64; MAX_ACTIVE],
    nw: usize,
    polished: bool,
}

/// The interior point of `stage`'s last attempt (`retry`), polished when polishing
/// yields the KKT point (see the module docs).
fn extract(stage: &Stage, retry: bool, m: usize) -> Scaled {
    let sol = stage.solution(retry);
    // Active rows: at an interior-point solution an active row has its slack near
    // zero and its multiplier positive, an inactive one the reverse; `z > s` tells
    // them apart (strict complementarity). At most MAX_ACTIVE, in row order.
    let mut s = Scaled {
        y: super::QpVector::zeros(),
        w: [0; MAX_ACTIVE],
        u: [0.0; MAX_ACTIVE],
        nw: 0,
        polished: false,
    };
    for j in 0..stage.qp.n {
        s.y[j] = sol.x[j];
    }
    for i in 0..m {
        if sol.z[i] > sol.s[i] && s.nw < MAX_ACTIVE {
            s.w[s.nw] = i;
            s.u[s.nw] = sol.z[i];
            s.nw += 1;
        }
    }
    if let Some(k) = stage.qp.polish(m, &mut s.w, s.nw, &mut s.y, &mut s.u) {
        s.nw = k;
        s.polished = true;
    }
    s
}

/// The backend's verdict on a Clarabel status other than `Solved` or `AlmostSolved`.
fn failure(status: SolverStatus) -> QpError {
    match status {
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            QpError::Infeasible
        }
        SolverStatus::MaxIterations | SolverStatus::MaxTime => QpError::MaxIterations,
        _ => QpError::Numerical,
    }
}

impl ClarabelQpSolver {
    /// The attempts on stage `k`, whose data is filled (`m` real rows): the first
    /// attempt; when it does not settle, the retry; when that does not settle either,
    /// the phase-1 verdict (see the module docs).
    ///
    /// `Solved` is accepted, polished or not. `AlmostSolved` (Clarabel's reduced
    /// accuracy) is accepted only when polishing turns it into the KKT point, which
    /// polishing verifies (multipliers non-negative, every row holding); otherwise it
    /// leads to the retry, and after the retry to [`QpError::Numerical`]: reduced
    /// accuracy is not good enough for a robot next to a patient.
    fn attempts(&mut self, k: usize, m: usize) -> Result<(Scaled, usize), QpError> {
        let stage = &mut self.stages[k];
        let mut last = SolverStatus::Unsolved;
        for retry in [false, true] {
            let sol = stage
                .attempt(retry, &mut self.stats)
                .map_err(|_| QpError::Numerical)?;
            let (status, iterations) = (sol.status, sol.iterations as usize);
            last = status;
            match status {
                SolverStatus::Solved => return Ok((extract(stage, retry, m), iterations)),
                SolverStatus::AlmostSolved => {
                    let s = extract(stage, retry, m);
                    if s.polished {
                        return Ok((s, iterations));
                    }
                }
                SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                    return Err(QpError::Infeasible);
                }
                // The first attempt's tolerances could not be met (typically a problem
                // that is infeasible by a small margin, or badly conditioned): once
                // more, looser and with iterative refinement.
                _ => {}
            }
        }
        // Neither settled (typically infeasible by a small margin): decide
        // feasibility with the phase-1 LP, which is always feasible and bounded.
        if stage.certify_infeasible(m, &mut self.stats) {
            return Err(QpError::Infeasible);
        }
        Err(failure(last))
    }
}

impl QpSolver for ClarabelQpSolver {
    fn solve(&mut self, p: &QpProblem, out: &mut QpSolution) -> Result<(), QpError> {
        self.stats = ClarabelStats::default();
        let (n, m) = (p.n, p.m);
        if n != self.n || m > self.m_max {
            return Err(QpError::TooLarge);
        }
        // Scaling (Clarabel's own equilibration is off, see the module docs):
        // x = sigma D y with D = diag(H)^(-1/2) (unit diagonal Hessian), each row divided
        // by its length in the scaled variables, and sigma the data's magnitude so that
        // y is of order one against Clarabel's absolute tolerances. Same minimiser;
        // multipliers are mapped back below.
        let (d, sigma) = scaling(p, &mut self.row_scale)?;
        // The smallest stage that holds m rows (the last holds m_max >= m).
        let k = self
            .stages
            .iter()
            .position(|s| s.rows >= m)
            .unwrap_or(self.stages.len() - 1);
        self.stats.stage_rows = self.stages[k].rows;
        self.stages[k].qp.fill(p, &d, sigma, &self.row_scale)?;
        let (s, iterations) = self.attempts(k, m)?;
        self.stats.polished = s.polished;
        out.x = super::QpVector::zeros();
        for j in 0..n {
            out.x[j] = s.y[j] * sigma * d[j];
        }
        out.active_count = s.nw.min(MAX_ACTIVE);
        for k in 0..out.active_count {
            out.active[k] = s.w[k] as u16;
            out.multipliers[k] = s.u[k] * sigma / self.row_scale[s.w[k]];
        }
        out.iterations = iterations;
        out.objective = p.objective(&out.x);
        Ok(())
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "clarabel"
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // index loops read like the formulas
mod tests {
    use super::*;
    use crate::qp::QpVector;

    /// min ½|x - c|² (H = I, g = -c) with the rows given.
    fn projection(n: usize, c: &[f64], rows: &[(&[f64], f64)]) -> QpProblem {
        let mut p = QpProblem::new(n);
        for i in 0..n {
            p.h[(i, i)] = 1.0;
            p.g[i] = -c[i];
        }
        for (a, b) in rows {
            p.push_row(a, *b).unwrap();
        }
        p
    }

    #[test]
    fn projection_onto_the_positive_orthant() {
        // Hand-derived: the minimiser is max(c, 0) componentwise; the rows of the
        // negative components are the active ones.
        let c = [0.3, -0.2, 1e-5, -4e-5];
        let rows: Vec<([f64; 4], f64)> = (0..4)
            .map(|i| {
                let mut a = [0.0; 4];
                a[i] = 1.0;
                (a, 0.0)
            })
            .collect();
        let rows: Vec<(&[f64], f64)> = rows.iter().map(|(a, b)| (&a[..], *b)).collect();
        let p = projection(4, &c, &rows);
        let mut s = ClarabelQpSolver::new(4, 10).unwrap();
        let mut out = QpSolution::default();
        s.solve(&p, &mut out).unwrap();
        for i in 0..4 {
            assert!(
                (out.x[i] - c[i].max(0.0)).abs() < 1e-8,
                "x[{i}] = {}",
                out.x[i]
            );
        }
        let mut active: Vec<u16> = out.active[..out.active_count].to_vec();
        active.sort_unstable();
        assert_eq!(active, vec![1, 3]);
    }

    #[test]
    fn projection_onto_a_half_space_at_millimetre_scale() {
        // min ½|x|² s.t. a·x >= beta: x = beta a / |a|², multiplier beta / |a|².
        let a = [0.3, -1.2, 0.5];
        let beta = 2e-4;
        let p = projection(3, &[0.0; 3], &[(&a, beta)]);
        let mut s = ClarabelQpSolver::new(3, 40).unwrap();
        let mut out = QpSolution::default();
        s.solve(&p, &mut out).unwrap();
        let a2: f64 = a.iter().map(|v| v * v).sum();
        for i in 0..3 {
            let want = beta * a[i] / a2;
            assert!((out.x[i] - want).abs() < 1e-10 * beta.max(1.0), "x[{i}]");
        }
        assert_eq!(out.active_count, 1);
        assert!((out.multipliers[0] - beta / a2).abs() < 1e-8);
    }

    #[test]
    fn infeasible_rows_are_reported() {
        let p = projection(2, &[0.0, 0.0], &[(&[1.0, 0.0], 1.0), (&[-1.0, 0.0], 0.0)]);
        let mut s = ClarabelQpSolver::new(2, 8).unwrap();
        let mut out = QpSolution::default();
        assert_eq!(s.solve(&p, &mut out), Err(QpError::Infeasible));
    }

    #[test]
    fn bad_data_and_sizes_are_errors_not_panics() {
        let mut s = ClarabelQpSolver::new(2, 4).unwrap();
        let mut out = QpSolution::default();
        let mut p = projection(2, &[f64::NAN, 0.0], &[]);
        assert_eq!(s.solve(&p, &mut out), Err(QpError::NonFinite));
        p.g[0] = 0.0;
        for _ in 0..5 {
            p.push_row(&[1.0, 0.0], 0.0).unwrap();
        }
        assert_eq!(s.solve(&p, &mut out), Err(QpError::TooLarge));
        let p3 = projection(3, &[0.0; 3], &[]);
        assert_eq!(s.solve(&p3, &mut out), Err(QpError::TooLarge));
        assert!(ClarabelQpSolver::new(0, 4).is_err());
        assert!(ClarabelQpSolver::new(2, MAX_QP_ROWS + 1).is_err());
    }

    #[test]
    fn in_place_updates_follow_changing_problems() {
        // The same solver answers a sequence of different projections exactly.
        let mut s = ClarabelQpSolver::new(2, 6).unwrap();
        let mut out = QpSolution::default();
        for k in 0..20 {
            let c = [0.513 - 0.05 * k as f64, 0.2];
            let rows: Vec<(&[f64], f64)> = if k % 2 == 0 {
                vec![(&[1.0, 0.0], 0.0)]
            } else {
                vec![]
            };
            let p = projection(2, &c, &rows);
            s.solve(&p, &mut out).unwrap();
            let want = if k % 2 == 0 { c[0].max(0.0) } else { c[0] };
            assert!(
                (out.x[0] - want).abs() < 1e-8,
                "step {k}: {} vs {want}",
                out.x[0]
            );
            assert!((out.x[1] - 0.2).abs() < 1e-8);
            let _ = QpVector::zeros();
        }
    }

    #[test]
    fn every_row_count_is_solved_on_the_smallest_stage_that_holds_it() {
        // Rows x_(i mod 3) >= -0.1 i / m (each variable's tightest bound is its first
        // row's), with c = (-1, 0.4, -2): hand-derived minimiser x_j = max(c_j,
        // tightest bound of j), or c_j without a row on j. Row counts
        // 0..=20 cross the stage boundaries 8 and 16 of a solver built for 20 rows.
        let c = [-1.0, 0.4, -2.0];
        let mut s = ClarabelQpSolver::new(3, 20).unwrap();
        assert_eq!(s.stage_rows().collect::<Vec<_>>(), vec![8, 16, 20]);
        let mut out = QpSolution::default();
        for m in 0..=20 {
            let rows: Vec<([f64; 3], f64)> = (0..m)
                .map(|i| {
                    let mut a = [0.0; 3];
                    a[i % 3] = 1.0;
                    (a, -0.1 * i as f64 / m as f64)
                })
                .collect();
            let rows: Vec<(&[f64], f64)> = rows.iter().map(|(a, b)| (&a[..], *b)).collect();
            let p = projection(3, &c, &rows);
            s.solve(&p, &mut out).unwrap();
            let want_stage = if m <= 8 {
                8
            } else if m <= 16 {
                16
            } else {
                20
            };
            assert_eq!(s.last_stats().stage_rows, want_stage, "m = {m}");
            for j in 0..3 {
                let tightest = (0..m)
                    .filter(|i| i % 3 == j)
                    .map(|i| -0.1 * i as f64 / m as f64)
                    .fold(f64::NEG_INFINITY, f64::max);
                let want = c[j].max(tightest);
                assert!(
                    (out.x[j] - want).abs() < 1e-9,
                    "m = {m}, x[{j}] = {} vs {want}",
                    out.x[j]
                );
            }
        }
    }
}
