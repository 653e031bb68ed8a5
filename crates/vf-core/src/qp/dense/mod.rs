//! An allocation-free dense QP solver: the dual active-set method of Goldfarb and
//! Idnani (1983) on the scaled problem, warm-started from the previous cycle's active
//! set.
//!
//! [`DenseQpSolver`] solves the controller's QP (paper eq. 10-11)
//!
//! ```text
//! minimise ½ xᵀ H x + gᵀ x   subject to   aᵢ · x ≥ bᵢ,  i = 0..m
//! ```
//!
//! for a strictly convex `H` (symmetric positive definite). All storage is fixed-size
//! arrays inside the solver (capacity [`MAX_QP_VARS`] variables, [`MAX_QP_ROWS`] rows),
//! so [`QpSolver::solve`] never touches the heap. The design, the tests and the
//! measurements are in `docs/qp.md`.
//!
//! # What a result means (the contract)
//!
//! The solver works on the *scaled* problem: variables `y = D⁻¹ x` with
//! `D = diag(H)^(-1/2)` (so `H̃ = D H D` has a unit diagonal) and every row divided by
//! its length `νᵢ = ‖D aᵢ‖₂`, `âᵢ · y ≥ b̂ᵢ`. Its length scale is
//! `σ = max(‖y_u‖∞, maxᵢ b̂ᵢ⁺)`: the size of the unconstrained minimum `y_u` and the
//! farthest a row pushes the solution from the origin. Scaling changes neither the
//! solution nor the verdict, and it makes the statements below independent of the
//! units of the variables and of the rows.
//!
//! * `Ok(x)`: `x` is the minimiser, and every row holds to
//!   `b̂ᵢ − âᵢ·y ≤ ACCEPT · (ε_f (|b̂ᵢ| + Σⱼ |âᵢⱼ yⱼ|) + ε_u ‖y‖₂)` ([`ACCEPT`] = 100):
//!   relative to the terms the row compares, each on its own (so one large entry of
//!   `y` does not excuse a violation in another), plus the rounding the solve leaves
//!   in `y`. The iteration itself stops only when every row holds to the bound without
//!   the factor; a point that misses the bound with it is never returned
//!   ([`QpError::Numerical`] instead, and the controller asks Clarabel).
//! * `Err(Infeasible)`: no point within `‖y − y_u‖_H̃ ≤ R σ` ([`DISTANCE_LIMIT`]
//!   `R = 1e3`) meets the rows, certified by one of two certificates (below), each
//!   with its own tolerance. A problem that is feasible within the tolerance is not
//!   called infeasible; one whose feasible points all lie farther than `R` problem
//!   scales from the unconstrained minimum is (for the controller such a point would
//!   be a joint step a thousand times larger than the motion asked for, and far
//!   outside its joint-velocity rows).

//! # Algorithm
//!
//! 1. Scale (above); factor `H̃ = L Lᵀ` (Cholesky, once per solve since `H` changes
//!    every cycle); `J = L⁻ᵀ`.
//! 2. The unconstrained minimum `y = −J Jᵀ g̃` is the first iterate, with an empty
//!    active set: a dual-feasible pair, as every later iterate is (`y` minimises the
//!    objective on the active rows taken as equalities, with multipliers `u ≥ 0`).
//! 3. Pick a violated row `p`: warm-start candidates first, in their order, while they
//!    are violated; then the most violated row (`b̂ₚ − âₚ·y`, a distance since rows
//!    are unit length). None violated beyond its tolerance: `y` is optimal.
//! 4. With `d = Jᵀ âₚ` split into the first `q` entries `d₁` (the `q` active rows) and
//!    the rest `d₂`: the primal step direction is `z = J₂ d₂`, the dual direction
//!    `r = R⁻¹ d₁`; the full step `t₂ = (b̂ₚ − âₚ·y) / ‖d₂‖²` makes row `p` tight; the
//!    partial step `t₁ = min uⱼ / rⱼ` over `rⱼ > 0` brings a multiplier to zero.
//!    * `t₂ ≤ t₁`: step, add `p`, then recompute `y` and `u` from the active set
//!      (`O(n²)`) so that rounding does not accumulate over the steps.
//!    * `t₁ < t₂`: step with `t₁`, drop the row whose multiplier reached zero, repeat
//!      4 with the same `p`.
//!    * `d₂ = 0` (to rounding): `âₚ = Σ rⱼ âⱼ`, see [the dependent row](#the-dependent-row).
//!
//! The factorisation `J = L⁻ᵀ Q`, `Qᵀ L⁻¹ N = [R; 0]` (`N`: the active rows as
//! columns, `R` upper triangular) is updated with Givens rotations on addition and
//! removal; nothing is refactored, the updates are orthogonal, and the active rows stay
//! linearly independent.
//!
//! ## The dependent row
//!
//! On the active rows taken as equalities row `p` reads `0 ≥ gap = b̂ₚ − Σ rⱼ b̂ⱼ`.
//! * `gap ≤ ε_f (|b̂ₚ| + Σ |rⱼ b̂ⱼ|)`: the row is implied by the active rows (a
//!   duplicate, the other half of an equality pair, a sum of active rows) and its
//!   violation is rounding; it is skipped until the active set changes.
//! * Otherwise, some `rⱼ > 0`: a dual-only step drops that row.
//! * Otherwise **certificate 1** (Farkas): with `w = (1, −r) ≥ 0`, every `y` meeting
//!   the rows has `δ·y ≥ gap` for the residual `δ = âₚ − Σ rⱼ âⱼ`, and
//!   `|δ·y| ≤ ‖d₂‖ ‖y‖_H̃`. If that is impossible in the ball of the contract, the
//!   problem is infeasible; if the residual is too large to tell, the solve fails
//!   with `Numerical` (a row parallel to the active ones to rounding, but not quite).

//! ## The distance bound (certificate 2)
//!
//! Every iterate minimises the objective over its active rows taken as inequalities,
//! a relaxation of the problem, so the objective never exceeds the optimum's. After
//! each addition `f(y) − f(y_u) = ½ ‖R⁻ᵀ b̂_A + J₁ᵀ g̃‖²` is at hand; once it exceeds
//! `½ (R σ)²`, no point meeting the rows lies within the contract's ball:
//! `Infeasible`.
//!
//! # Decisions
//!
//! * **Why the problem is scaled, and why no tolerance grows with the iterate.** The
//!   first version measured a row's violation relative to `|bᵢ| + ‖aᵢ‖₁ ‖x‖∞`, and
//!   the gap of a dependent row relative to the same terms times `|rⱼ|`. On an
//!   infeasible TRIDENT problem (the tip-direction row nearly opposite to a boundary
//!   row added by the geometry retry, the slack held at zero) the iteration added a
//!   nearly dependent row (`‖d₂‖/‖d‖ = 1e-8`), `x` jumped to `1e11`, and that `‖x‖∞`
//!   then made every violated row, and the gap of the final dependent row (with
//!   `rⱼ` of `1e15`, all `≤ 0`: a valid Farkas certificate), look like rounding: `Ok`
//!   with a point violating a joint bound by `1e11`. Tolerances that scale with the
//!   whole iterate cannot tell a wrong iterate from a large one. Now a row's
//!   tolerance counts each of its own terms, the gap's counts only the right-hand
//!   sides it sums, and the distance bound stops the iteration before such an iterate
//!   is reached (the same problem now ends `Infeasible` at that step).
//! * **Scaling** makes the dependence test, the ratio test and the distance bound
//!   independent of the units: the controller's variables are metres and radians
//!   with Hessian diagonals from `1e-4` to `1e4` (the slack).
//! * **`R = 1e3`.** A row that depends on the active rows to within rounding
//!   (`‖d₂‖ ≤ ε_d ‖J₂‖_F`) has a feasible side that the arithmetic cannot place
//!   beyond about `gap / (ε_d ‖J₂‖_F)`; the ball must stay inside what can be decided.
//!   With `R = 1e6`, 1.5 % of generated nearly antiparallel row pairs (tilt 1e-14 to
//!   1e-12, strip widths 1e-7 to 1e-6 of the scale) could not be decided either way
//!   and failed with `Numerical`; with `1e3` every one is certified
//!   (`tests/it/qp_verdicts.rs`). For the controller the ball is still vast: `σ`
//!   includes the slack's unconstrained value (`ρ / w_s`, 1e-2 in scaled units)
//!   while steps are 1e-5.
//!
//! # Tolerances (documented constants, all dimensionless)
//!
//! | constant | value | meaning |
//! |---|---|---|
//! | [`FEASIBILITY_TOLERANCE`] `ε_f` | 1e-11 | a row is violated when `b̂ᵢ − âᵢ·y > ε_f (|b̂ᵢ| + Σⱼ|âᵢⱼ yⱼ|) + ε_u ‖y‖₂` |
//! | [`ROUNDING_TOLERANCE`] `ε_u` | 1e-14 | the rounding a solve leaves in `y`, relative to `‖y‖₂` |
//! | [`DEPENDENCE_TOLERANCE`] `ε_d` | 1e-12 | `âₚ` depends on the active rows when `‖d₂‖ ≤ ε_d ‖J₂‖_F` |
//! | [`PIVOT_TOLERANCE`] `ε_p` | 1e-12 | a pivot of the unit-diagonal `H̃` at or below `ε_p`: not positive definite |
//! | [`DUAL_TOLERANCE`] `ε_r` | 1e-12 | `rⱼ ≤ ε_r ‖r‖∞` is not positive in the ratio test |
//! | [`DISTANCE_LIMIT`] `R` | 1e3 | the contract's ball, in problem scales |
//! | [`ACCEPT`] | 100 | the returned point's tolerance, in units of the iteration's |
//!
//! Multipliers that end up negative by rounding only are reported as 0.
//!
//! # Singular `H`
//!
//! The method needs `H` strictly positive definite. With `w_joints = 0` and a
//! rank-deficient Jacobian (a redundant robot: 7 joints, 6 task rows), `H = J̃ᵀ W² J̃`
//! is singular and `solve` returns [`QpError::NotPositiveDefinite`]; keep
//! `w_joints > 0` (the paper uses 0.01), which also selects the least joint motion.
//!
//! # Cost
//!
//! Per solve `n³/3` (Cholesky) + `n³/6` (`L⁻¹`) flops, `m n` to scale, copy and check
//! the rows, and per iteration `m n` for a scan of the rows (skipped for the
//! warm-start candidates) plus `O(n²)` for the step, the Givens update and the
//! recomputation of `y` and `u`. An iteration is one addition or one removal; the cap
//! is `4 (n + m)` ([`QpError::MaxIterations`]), lower when set with
//! [`DenseQpSolver::with_iteration_limit`].
//!
//! # Warm start
//!
//! The solver remembers the active set of its last successful solve. The next solve
//! starts cold (unconstrained minimum, empty set: the algorithm's only valid start)
//! but picks those rows first, in order, while each is still violated at the current
//! iterate and still within the problem's rows. When one of them needs a partial step
//! (a drop), or none is violated any more, the ordinary most-violated rule takes over.
//! Every choice is a legal Goldfarb-Idnani step, so the result is the same optimum a
//! cold solve finds; what the warm start saves is the wrong additions (and their
//! drops) and the row scans. [`QpSolver::reset`] forgets the set;
//! [`DenseQpSolver::set_warm_start_rows`] sets it (to replay a captured solve).
//!
//! # Example
//!
//! ```
//! use vf_core::qp::{DenseQpSolver, QpProblem, QpSolution, QpSolver};
//!
//! // min ½(x₀² + x₁²) − x₀ − x₁  s.t.  −x₀ − x₁ ≥ −1   (x₀ + x₁ ≤ 1)
//! let mut p = QpProblem::new(2);
//! p.h[(0, 0)] = 1.0;
//! p.h[(1, 1)] = 1.0;
//! p.g[0] = -1.0;
//! p.g[1] = -1.0;
//! p.push_row(&[-1.0, -1.0], -1.0);
//! let mut solver = DenseQpSolver::new(2, 1);
//! let mut sol = QpSolution::default();
//! solver.solve(&p, &mut sol)?;
//! assert!((sol.x[0] - 0.5).abs() < 1e-12 && (sol.x[1] - 0.5).abs() < 1e-12);
//! assert_eq!(&sol.active[..sol.active_count], &[0]);
//! assert!((sol.multipliers[0] - 0.5).abs() < 1e-12);
//! # Ok::<(), vf_core::qp::QpError>(())
//! ```

mod active_set;
mod linalg;
mod setup;

use active_set::DependentRow;

use super::{MAX_ACTIVE, MAX_QP_ROWS, MAX_QP_VARS, QpError, QpProblem, QpSolution, QpSolver};

const N: usize = MAX_QP_VARS;
const M: usize = MAX_QP_ROWS;

/// `ε_f`: a row counts as violated when `bᵢ − aᵢ·x > ε_f (|bᵢ| + Σⱼ |aᵢⱼ xⱼ|)`
/// (componentwise relative to the terms compared; see the module docs).
pub const FEASIBILITY_TOLERANCE: f64 = 1e-11;

/// `ε_u`: the rounding a solve leaves in the iterate, relative to its size: a row is
/// also allowed `ε_u ‖y‖₂` (scaled variables; see the module docs).
pub const ROUNDING_TOLERANCE: f64 = 1e-14;

/// `ε_d`: a row depends on the active rows when `‖d₂‖ ≤ ε_d ‖âₚ‖ ‖J₂‖_F`, the
/// rounding-error scale of `d₂ = J₂ᵀ âₚ`.
pub const DEPENDENCE_TOLERANCE: f64 = 1e-12;

/// `ε_p`: a Cholesky pivot of the unit-diagonal scaled Hessian at or below `ε_p` means
/// `H` is not (numerically) positive definite.
pub const PIVOT_TOLERANCE: f64 = 1e-12;

/// `ε_r`: dual-direction entries `rⱼ ≤ ε_r ‖r‖∞` are not positive in the ratio test.
pub const DUAL_TOLERANCE: f64 = 1e-12;

/// `R`: the radius, in problem scales `σ` and in the metric of the scaled Hessian,
/// around the unconstrained minimum within which an infeasibility verdict holds.
pub const DISTANCE_LIMIT: f64 = 1e3;

/// The returned point meets every row to `ACCEPT` times the iteration's tolerance, or
/// the solve fails with [`QpError::Numerical`].
pub const ACCEPT: f64 = 100.0;

/// What the last call of [`QpSolver::solve`] did (for tuning and benchmarks).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DenseQpStats {
    /// Rows added to the active set.
    pub additions: usize,
    /// Rows dropped from the active set (partial steps).
    pub removals: usize,
    /// Additions that came from the warm-start candidates.
    pub warm_additions: usize,
    /// Full scans of the rows for the most violated one.
    pub scans: usize,
}

/// Goldfarb-Idnani dual active-set solver for small dense strictly convex QPs (see the
/// [module docs](self)). Built once with its capacity, then `solve` every cycle without
/// heap allocation; warm-starts from the previous active set.
#[derive(Clone, Debug)]
pub struct DenseQpSolver {
    n_max: usize,
    m_max: usize,
    iteration_limit: usize,
    /// Cholesky factor `L` of the scaled Hessian, row-major, lower triangle.
    l: [[f64; N]; N],
    /// `J = L⁻ᵀ Q`, stored by columns (`jc[k]` is column `k`).
    jc: [[f64; N]; N],
    /// `R` (upper triangular, `q x q`), stored by columns (`rc[k][i]`, `i ≤ k`).
    rc: [[f64; N]; N],
    /// The iterate, scaled variables `y = D⁻¹ x`.
    x: [f64; N],
    d: [f64; N],
    z: [f64; N],
    r: [f64; N],
    /// Multipliers of the active rows (aligned with `act`), scaled problem.
    u: [f64; N],
    /// Active row indices in the order of `R`'s columns.
    act: [usize; N],
    q: usize,
    is_active: [bool; M],
    /// The scaled rows `âᵢ` (unit length; first `n` entries, the rest zero).
    a: [[f64; N]; M],
    /// The scaled right-hand sides `b̂ᵢ`.
    b: [f64; M],
    /// Row lengths `νᵢ = ‖D aᵢ‖₂` (0 for a zero row).
    row_scale: [f64; M],
    /// `νᵢ / ‖aᵢ‖₁`: turns a scaled violation into the original row's violation per
    /// unit of its 1-norm, the measure the row choice maximises.
    choice_weight: [f64; M],
    /// Variable scales `dⱼ = Hⱼⱼ^(-1/2)`.
    var_scale: [f64; N],
    /// The scaled linear term `g̃ = D g`.
    g: [f64; N],
    /// The problem's scale `σ`.
    sigma: f64,
    /// `‖y_u‖_H̃ = ‖Jᵀ g̃‖`.
    unconstrained_norm_h: f64,
    /// The unconstrained minimum `y_u`.
    unconstrained: [f64; N],
    /// `‖y‖₂` of the iterate.
    x_norm: f64,
    warm: [u16; N],
    warm_count: usize,
    /// Row `i` is skipped by the row choice while `skip_epoch[i] == epoch` (it is
    /// implied by the active rows).
    skip_epoch: [u32; M],
    /// Counts active-set changes in the current solve.
    epoch: u32,
    stats: DenseQpStats,
    /// The rows and weights of the last infeasibility certificate (scaled rows).
    cert_rows: [u16; N + 1],
    cert_weights: [f64; N + 1],
    cert_len: usize,
}

impl DenseQpSolver {
    /// A solver for problems of up to `n_max` variables and `m_max` rows (each clamped
    /// to [`MAX_QP_VARS`] and [`MAX_QP_ROWS`]; larger problems give
    /// [`QpError::TooLarge`]). All storage is inline fixed-size arrays, about 30 KiB
    /// (box the solver if the stack is small).
    pub fn new(n_max: usize, m_max: usize) -> Self {
        Self {
            n_max: n_max.min(N),
            m_max: m_max.min(M),
            iteration_limit: usize::MAX,
            l: [[0.0; N]; N],
            jc: [[0.0; N]; N],
            rc: [[0.0; N]; N],
            x: [0.0; N],
            d: [0.0; N],
            z: [0.0; N],
            r: [0.0; N],
            u: [0.0; N],
            act: [0; N],
            q: 0,
            is_active: [false; M],
            a: [[0.0; N]; M],
            b: [0.0; M],
            row_scale: [0.0; M],
            choice_weight: [0.0; M],
            var_scale: [0.0; N],
            g: [0.0; N],
            sigma: 0.0,
            unconstrained_norm_h: 0.0,
            unconstrained: [0.0; N],
            x_norm: 0.0,
            warm: [0; N],
            warm_count: 0,
            skip_epoch: [u32::MAX; M],
            epoch: 0,
            stats: DenseQpStats::default(),
            cert_rows: [0; N + 1],
            cert_weights: [0.0; N + 1],
            cert_len: 0,
        }
    }

    /// The same solver with at most `limit` iterations (additions plus removals) per
    /// solve, below the default cap `4 (n + m)`: a bound on the solve time for a
    /// real-time loop ([`QpError::MaxIterations`] past it).
    pub fn with_iteration_limit(mut self, limit: usize) -> Self {
        self.iteration_limit = limit;
        self
    }

    /// The capacity `(n_max, m_max)` the solver was built for.
    pub fn capacity(&self) -> (usize, usize) {
        (self.n_max, self.m_max)
    }

    /// What the last solve did.
    pub fn last_stats(&self) -> DenseQpStats {
        self.stats
    }

    /// The problem scale `σ` of the last solve that got past the set-up (scaled
    /// variables; see the module docs): the unit of its tolerances.
    pub fn last_problem_scale(&self) -> f64 {
        self.sigma
    }

    /// When the last solve ended [`QpError::Infeasible`]: the rows of its certificate
    /// and their non-negative weights on the *scaled* rows (unit length in the scaled
    /// variables, so the weights compare across rows of different units). A zero row
    /// `0 ≥ bᵢ > 0` is its own certificate (weight 1); the Farkas certificate weighs the
    /// violated row 1 and the active rows it depends on `−rⱼ`; the distance bound
    /// weighs the active rows by their multipliers. Empty after any other outcome.
    pub fn last_certificate(&self) -> (&[u16], &[f64]) {
        (
            &self.cert_rows[..self.cert_len],
            &self.cert_weights[..self.cert_len],
        )
    }

    /// The warm-start candidates: the active rows of the last successful solve, in
    /// their order.
    pub fn warm_start_rows(&self) -> &[u16] {
        &self.warm[..self.warm_count]
    }

    /// Sets the warm-start candidates (at most [`MAX_ACTIVE`] of them; the rest are
    /// ignored): with the rows a solve started from (`warm_start_rows` before it), a
    /// captured problem is solved again exactly as it was, step for step.
    pub fn set_warm_start_rows(&mut self, rows: &[u16]) {
        let k = rows.len().min(MAX_ACTIVE);
        self.warm[..k].copy_from_slice(&rows[..k]);
        self.warm_count = k;
    }

    fn solve_impl(&mut self, p: &QpProblem, out: &mut QpSolution) -> Result<(), QpError> {
        self.stats = DenseQpStats::default();
        self.cert_len = 0;
        self.load(p)?;
        self.factor(p)?;
        self.set_problem_scale(p.n, p.m);
        let iterations = self.iterate(p.n, p.m)?;
        self.check_solution(p.n, p.m)?;
        self.write_solution(p, out, iterations)
    }

    /// Steps 3 and 4 until no row is violated; returns the iteration count.
    fn iterate(&mut self, n: usize, m: usize) -> Result<usize, QpError> {
        self.is_active[..m].iter_mut().for_each(|v| *v = false);
        self.skip_epoch[..m].iter_mut().for_each(|v| *v = u32::MAX);
        self.epoch = 0;
        self.q = 0;
        let cap = (4 * (n + m)).min(self.iteration_limit);
        let mut iterations = 0usize;
        let mut warm_cursor = 0usize;
        while let Some((row, from_warm)) = self.choose(m, &mut warm_cursor) {
            self.add_violated_row(row, n, cap, &mut iterations, &mut warm_cursor)?;
            if from_warm && self.is_active[row] {
                self.stats.warm_additions += 1;
            }
        }
        Ok(iterations)
    }

    /// Step 4 for the violated row `row`: partial steps (drops) until it can be added,
    /// or it is found implied (skipped) or the problem infeasible.
    fn add_violated_row(
        &mut self,
        row: usize,
        n: usize,
        cap: usize,
        iterations: &mut usize,
        warm_cursor: &mut usize,
    ) -> Result<(), QpError> {
        let mut u_p = 0.0;
        loop {
            if *iterations >= cap {
                return Err(QpError::MaxIterations);
            }
            let step = self.step_direction(row, n)?;
            let (t1, drop_k) = self.partial_step();
            let q = self.q;
            if step.dependent {
                match self.dependent_row(row, &step, drop_k, n)? {
                    DependentRow::Implied => {
                        if u_p != 0.0 {
                            // Only after dual steps, which exact arithmetic rules out
                            // (a drop makes p independent of the rest).
                            return Err(QpError::Numerical);
                        }
                        self.skip_epoch[row] = self.epoch;
                        return Ok(());
                    }
                    DependentRow::Drop(k) => {
                        for j in 0..q {
                            self.u[j] -= t1 * self.r[j];
                        }
                        u_p += t1;
                        self.drop_at(k, n);
                        *iterations += 1;
                        *warm_cursor = self.warm_count;
                        continue;
                    }
                }
            }
            let (violation, _) = self.violation(row);
            let t2 = violation.max(0.0) / step.d2_sq;
            let t = t1.min(t2);
            if !t.is_finite() {
                return Err(QpError::Numerical);
            }
            for i in 0..n {
                self.x[i] += t * self.z[i];
            }
            self.update_x_norm();
            for j in 0..q {
                self.u[j] -= t * self.r[j];
            }
            u_p += t;
            *iterations += 1;
            match drop_k {
                Some(k) if t1 < t2 => {
                    self.drop_at(k, n);
                    *warm_cursor = self.warm_count;
                }
                _ => {
                    self.add(row, u_p, n);
                    return self.refresh_primal_dual(n);
                }
            }
        }
    }

    /// The contract: every row holds to `ACCEPT` times its tolerance, and `y`, `u` are
    /// finite. A miss (which the iteration should make impossible) fails the solve.
    /// The last row choice scanned every row that is neither active nor skipped at the
    /// final `y` and found it within its tolerance; the active and the skipped rows are
    /// checked here.
    fn check_solution(&self, n: usize, m: usize) -> Result<(), QpError> {
        if self.x[..n].iter().any(|v| !v.is_finite())
            || self.u[..self.q].iter().any(|v| !v.is_finite())
        {
            return Err(QpError::Numerical);
        }
        let within = |i: usize| {
            let (v, tol) = self.violation(i);
            v <= ACCEPT * tol
        };
        let active = self.act[..self.q].iter().all(|&i| within(i));
        let skipped = (0..m)
            .filter(|&i| self.skip_epoch[i] == self.epoch)
            .all(within);
        if active && skipped {
            Ok(())
        } else {
            Err(QpError::Numerical)
        }
    }

    /// Unscales `y` and `u` into `out` and remembers the active set for the warm start.
    fn write_solution(
        &mut self,
        p: &QpProblem,
        out: &mut QpSolution,
        iterations: usize,
    ) -> Result<(), QpError> {
        out.x = super::QpVector::zeros();
        for i in 0..p.n {
            out.x[i] = self.x[i] * self.var_scale[i];
        }
        out.active_count = self.q.min(MAX_ACTIVE);
        out.active = [0; MAX_ACTIVE];
        out.multipliers = [0.0; MAX_ACTIVE];
        for j in 0..out.active_count {
            let row = self.act[j];
            // Row indices are < MAX_QP_ROWS, which fits u16. Active rows have νᵢ > 0.
            out.active[j] = row as u16;
            out.multipliers[j] = self.u[j].max(0.0) / self.row_scale[row];
        }
        out.iterations = iterations;
        out.objective = p.objective(&out.x);
        if !out.objective.is_finite() || out.multipliers.iter().any(|v| !v.is_finite()) {
            return Err(QpError::Numerical);
        }
        self.warm[..out.active_count].copy_from_slice(&out.active[..out.active_count]);
        self.warm_count = out.active_count;
        Ok(())
    }
}

impl QpSolver for DenseQpSolver {
    fn solve(&mut self, problem: &QpProblem, out: &mut QpSolution) -> Result<(), QpError> {
        self.solve_impl(problem, out)
    }

    fn reset(&mut self) {
        self.warm_count = 0;
    }

    fn name(&self) -> &'static str {
        "dense"
    }
}

#[cfg(test)]
mod tests;
