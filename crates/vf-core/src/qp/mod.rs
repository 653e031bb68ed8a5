//! Small dense convex quadratic programs: the problem the controller solves every cycle
//! (paper eq. 10-11) and the solver interface with its backends.
//!
//! # The problem
//!
//! ```text
//! minimise    ½ xᵀ H x + gᵀ x
//! subject to  A x ≥ b          (m rows)
//! ```
//!
//! with `n ≤ MAX_QP_VARS` variables (the joint increments `dq`, plus one slack on the
//! tip-direction constraint) and `m ≤ MAX_QP_ROWS` inequality rows (tip direction,
//! boundary pairs, joint position and velocity limits). `H` must be symmetric positive
//! definite on the first `n` variables (the paper's joint-motion weight `w_joints > 0`
//! guarantees it). Only the leading `n x n` block of `h`, the first `n` entries of `g`
//! and the first `m` rows (first `n` columns) of `a` and entries of `b` are read.
//!
//! A [`QpProblem`] is allocated once at its largest size and refilled every cycle;
//! solvers ([`QpSolver`]) are built once and solve without allocating (except where a
//! backend documents otherwise).

pub mod clarabel;

pub use clarabel::{ClarabelQpSolver, ClarabelSetupError, ClarabelStats};

use nalgebra::{SMatrix, SVector};

pub mod dense;

pub use dense::DenseQpSolver;

use crate::robot::MAX_DOF;

/// Largest number of QP variables: every joint plus one slack.
pub const MAX_QP_VARS: usize = MAX_DOF + 1;

/// Largest number of inequality rows: 1 tip-direction row, up to 64 boundary pairs, and
/// lower and upper rows for the joint positions and joint velocities of every joint,
/// and one slack bound, with room to spare.
pub const MAX_QP_ROWS: usize = 1 + 64 + 4 * MAX_DOF + 1 + 14;

/// A vector of QP variables (entries `>= n` unused, kept 0).
pub type QpVector = SVector<f64, MAX_QP_VARS>;

/// The Hessian (leading `n x n` block used).
pub type QpHessian = SMatrix<f64, MAX_QP_VARS, MAX_QP_VARS>;

/// One inequality row `a · x >= b` (first `n` entries used).
pub type QpRow = [f64; MAX_QP_VARS];

/// A QP of fixed capacity, refilled in place every cycle.
#[derive(Clone, Debug)]
pub struct QpProblem {
    /// Number of variables, `1..=MAX_QP_VARS`.
    pub n: usize,
    /// Number of inequality rows, `0..=MAX_QP_ROWS`.
    pub m: usize,
    /// Hessian `H` (symmetric positive definite on the leading `n x n` block).
    pub h: QpHessian,
    /// Linear term `g`.
    pub g: QpVector,
    /// Rows of `A` (the first `m` are used). Boxed: 16 KiB.
    pub a: Box<[QpRow; MAX_QP_ROWS]>,
    /// Right-hand sides `b` (the first `m` are used).
    pub b: Box<[f64; MAX_QP_ROWS]>,
}

impl QpProblem {
    /// An empty problem with `n` variables and no rows (all data zero).
    ///
    /// # Panics
    /// If `n` is 0 or above [`MAX_QP_VARS`] (a programming error, not input).
    pub fn new(n: usize) -> Self {
        assert!(
            (1..=MAX_QP_VARS).contains(&n),
            "QP variable count {n} outside 1..={MAX_QP_VARS}"
        );
        Self {
            n,
            m: 0,
            h: QpHessian::zeros(),
            g: QpVector::zeros(),
            a: Box::new([[0.0; MAX_QP_VARS]; MAX_QP_ROWS]),
            b: Box::new([0.0; MAX_QP_ROWS]),
        }
    }

    /// Removes every row (keeps `H`, `g`).
    pub fn clear_rows(&mut self) {
        self.m = 0;
    }

    /// Appends the row `a · x >= b`; returns its index, or `None` when the problem is
    /// full (the row is not added).
    pub fn push_row(&mut self, a: &[f64], b: f64) -> Option<usize> {
        if self.m >= MAX_QP_ROWS {
            return None;
        }
        let row = &mut self.a[self.m];
        let k = a.len().min(self.n);
        row[..k].copy_from_slice(&a[..k]);
        row[k..].iter_mut().for_each(|v| *v = 0.0);
        self.b[self.m] = b;
        self.m += 1;
        Some(self.m - 1)
    }

    /// The objective `½ xᵀ H x + gᵀ x` at `x`.
    pub fn objective(&self, x: &QpVector) -> f64 {
        let n = self.n;
        let mut v = 0.0;
        for i in 0..n {
            let mut hx = 0.0;
            for j in 0..n {
                hx += self.h[(i, j)] * x[j];
            }
            v += 0.5 * x[i] * hx + self.g[i] * x[i];
        }
        v
    }

    /// The largest violation `b_i - a_i · x > 0` over the rows and its row; `(0.0,
    /// None)` when `x` satisfies every row.
    pub fn max_violation(&self, x: &QpVector) -> (f64, Option<usize>) {
        let mut worst = (0.0, None);
        for i in 0..self.m {
            let ax: f64 = (0..self.n).map(|j| self.a[i][j] * x[j]).sum();
            let v = self.b[i] - ax;
            if v > worst.0 {
                worst = (v, Some(i));
            }
        }
        worst
    }
}

/// The largest active set a solution reports.
pub const MAX_ACTIVE: usize = MAX_QP_VARS;

/// A solution and what the solver did.
#[derive(Clone, Copy, Debug)]
pub struct QpSolution {
    /// The minimiser (first `n` entries).
    pub x: QpVector,
    /// Indices of the rows active at the solution (first `active_count` used).
    pub active: [u16; MAX_ACTIVE],
    /// Number of active rows reported.
    pub active_count: usize,
    /// Lagrange multipliers of the active rows, aligned with `active` (>= 0).
    pub multipliers: [f64; MAX_ACTIVE],
    /// Iterations (active-set changes or interior-point steps).
    pub iterations: usize,
    /// Objective value.
    pub objective: f64,
}

impl Default for QpSolution {
    fn default() -> Self {
        Self {
            x: QpVector::zeros(),
            active: [0; MAX_ACTIVE],
            active_count: 0,
            multipliers: [0.0; MAX_ACTIVE],
            iterations: 0,
            objective: 0.0,
        }
    }
}

/// Why a QP was not solved (hot path: `Copy`, never allocates).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum QpError {
    /// The constraints admit no point (certified by the solver).
    #[error("the QP is infeasible")]
    Infeasible,
    /// The iteration limit was reached.
    #[error("the QP solver reached its iteration limit")]
    MaxIterations,
    /// `H` is not positive definite on the variables.
    #[error("the QP Hessian is not positive definite")]
    NotPositiveDefinite,
    /// A NaN or infinite value in the problem data.
    #[error("the QP data is not finite")]
    NonFinite,
    /// The problem has more variables or rows than the solver was built for.
    #[error("the QP is larger than the solver was built for")]
    TooLarge,
    /// The backend failed for another reason (numerical trouble).
    #[error("the QP solver failed numerically")]
    Numerical,
}

/// A QP backend: built once at its largest size, then `solve` every cycle.
pub trait QpSolver {
    /// Solves `problem` into `out`. Warm-starting from the previous call is allowed
    /// (the problem's size may change between calls).
    fn solve(&mut self, problem: &QpProblem, out: &mut QpSolution) -> Result<(), QpError>;

    /// Forgets any warm start.
    fn reset(&mut self);

    /// A short name for reports ("dense", "clarabel").
    fn name(&self) -> &'static str;
}
