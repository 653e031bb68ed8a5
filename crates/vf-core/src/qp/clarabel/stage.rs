//! The Clarabel solvers of one row capacity: the first attempt, the retry and the
//! phase-1 LP, with their settings.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DataUpdateError, DefaultSettings, DefaultSettingsBuilder, DefaultSolution, DefaultSolver,
    IPSolver, NonnegativeConeT, SolverStatus,
};

use super::{ClarabelSetupError, ClarabelStats, ScaledQp};

/// Duality-gap and feasibility tolerance of the first attempt (scaled units, see the
/// module docs' Decisions).
pub(super) const FIRST_TOLERANCE: f64 = 1e-10;
/// Tolerance of the retry when the first attempt does not settle.
pub(super) const RETRY_TOLERANCE: f64 = 1e-9;
/// The phase-1 LP's optimal `t` above which the rows are proven infeasible (scaled
/// units: the largest violation that no point can remove, rows of unit length).
const INFEASIBLE_MARGIN: f64 = 1e-8;

/// Settings of one attempt (see the module docs' Decisions): `tol` for the gap and
/// feasibility tolerances; `refine` turns Clarabel's iterative refinement of each KKT
/// solve on (the retry) or off (the first attempt).
fn settings(tol: f64, refine: bool) -> Result<DefaultSettings<f64>, ClarabelSetupError> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .equilibrate_enable(false)
        .max_iter(200)
        .tol_gap_abs(tol)
        .tol_gap_rel(tol)
        .tol_feas(tol)
        .tol_ktratio(tol.sqrt().min(1e-6))
        .iterative_refinement_enable(refine)
        .build()
        .map_err(|e| ClarabelSetupError::Solver(e.to_string()))
}

/// A dense `rows x cols` pattern, column by column, with zero values.
fn dense(rows: usize, cols: usize) -> CscMatrix<f64> {
    let mut colptr = Vec::with_capacity(cols + 1);
    let mut rowval = Vec::with_capacity(rows * cols);
    colptr.push(0);
    for _ in 0..cols {
        rowval.extend(0..rows);
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows, cols, colptr, rowval, vec![0.0; rows * cols])
}

/// The three Clarabel solvers for problems of `n` variables and exactly `rows` rows
/// (the backend pads a smaller problem to the nearest stage's rows).
pub(super) struct Stage {
    /// Row capacity of this stage.
    pub rows: usize,
    /// The scaled problem laid out for this stage's rows.
    pub qp: ScaledQp,
    first: DefaultSolver<f64>,
    retry: DefaultSolver<f64>,
    phase1: DefaultSolver<f64>,
    phase1_a: Vec<f64>,
    phase1_b: Vec<f64>,
}

impl Stage {
    /// Sets up the solvers: `P` the dense upper triangle of `n x n` (identity values),
    /// `A_c` dense `rows x n` (zero rows with `b = 1`), the non-negative orthant.
    pub fn new(n: usize, rows: usize) -> Result<Self, ClarabelSetupError> {
        let mut colptr = Vec::with_capacity(n + 1);
        let mut rowval = Vec::new();
        colptr.push(0);
        for j in 0..n {
            rowval.extend(0..=j);
            colptr.push(rowval.len());
        }
        let mut p_values = vec![0.0; rowval.len()];
        for j in 0..n {
            // The diagonal entry is the last of each column.
            p_values[colptr[j + 1] - 1] = 1.0;
        }
        let p = CscMatrix::new(n, n, colptr, rowval, p_values);
        let a = dense(rows, n);
        let q = vec![0.0; n];
        let b = vec![1.0; rows];
        let cones = [NonnegativeConeT(rows)];
        let build = |tol, refine| {
            DefaultSolver::new(&p, &q, &a, &b, &cones, settings(tol, refine)?)
                .map_err(|e| ClarabelSetupError::Solver(e.to_string()))
        };
        let first = build(FIRST_TOLERANCE, false)?;
        let retry = build(RETRY_TOLERANCE, true)?;
        // Phase 1 (feasibility): variables (y, t), minimise t subject to
        // â_i y + t >= b̂_i for every row and t >= -1; an LP (P = 0), every column of
        // A dense over the rows + 1 rows.
        let p1 = CscMatrix::new(n + 1, n + 1, vec![0; n + 2], vec![], vec![]);
        let a1 = dense(rows + 1, n + 1);
        let mut q1 = vec![0.0; n + 1];
        q1[n] = 1.0;
        let phase1_b = vec![1.0; rows + 1];
        let phase1 = DefaultSolver::new(
            &p1,
            &q1,
            &a1,
            &phase1_b,
            &[NonnegativeConeT(rows + 1)],
            settings(RETRY_TOLERANCE, true)?,
        )
        .map_err(|e| ClarabelSetupError::Solver(e.to_string()))?;
        Ok(Self {
            rows,
            qp: ScaledQp {
                n,
                rows,
                p_values: vec![0.0; n * (n + 1) / 2],
                q_values: vec![0.0; n],
                a_values: vec![0.0; n * rows],
                b_values: vec![1.0; rows],
            },
            first,
            retry,
            phase1,
            phase1_a: vec![0.0; (n + 1) * (rows + 1)],
            phase1_b,
        })
    }

    /// Hands the stage's data to every solver once, so that a configuration that
    /// refuses in-place updates fails at set-up.
    pub fn check_updates(&mut self) -> Result<(), DataUpdateError> {
        push(&mut self.first, &self.qp)?;
        push(&mut self.retry, &self.qp)?;
        self.push_phase1(0)
    }

    /// Runs the first attempt (`retry == false`) or the retry on the stage's data and
    /// returns its solution.
    pub fn attempt(
        &mut self,
        retry: bool,
        stats: &mut ClarabelStats,
    ) -> Result<&DefaultSolution<f64>, DataUpdateError> {
        let s = if retry {
            &mut self.retry
        } else {
            &mut self.first
        };
        push(s, &self.qp)?;
        s.solve();
        stats.retried |= retry;
        stats.iterations += s.solution.iterations as usize;
        Ok(&s.solution)
    }

    /// The solution of the last first attempt (`false`) or retry (`true`).
    pub fn solution(&self, retry: bool) -> &DefaultSolution<f64> {
        if retry {
            &self.retry.solution
        } else {
            &self.first.solution
        }
    }

    /// Fills the phase-1 data from `qp` (`m` real rows; zero and padding rows stay
    /// void) and hands it to the phase-1 solver.
    fn push_phase1(&mut self, m: usize) -> Result<(), DataUpdateError> {
        let qp = &self.qp;
        let (n, mm, rows) = (qp.n, self.rows, self.rows + 1);
        for j in 0..n {
            for i in 0..mm {
                self.phase1_a[j * rows + i] = qp.a_values[j * mm + i];
            }
            self.phase1_a[j * rows + mm] = 0.0;
        }
        for i in 0..mm {
            let real = i < m && (0..n).any(|j| qp.a_values[j * mm + i] != 0.0);
            self.phase1_a[n * rows + i] = if real { -1.0 } else { 0.0 };
            self.phase1_b[i] = qp.b_values[i];
        }
        // -t <= 1.
        self.phase1_a[n * rows + mm] = -1.0;
        self.phase1_b[mm] = 1.0;
        self.phase1.update_A(&self.phase1_a)?;
        self.phase1.update_b(&self.phase1_b)?;
        Ok(())
    }

    /// The feasibility verdict when the QP attempts did not settle: `true` when the
    /// phase-1 LP proves that no point satisfies every row of the stage's data (`m`
    /// real rows; its optimal `t` is above [`INFEASIBLE_MARGIN`]).
    pub fn certify_infeasible(&mut self, m: usize, stats: &mut ClarabelStats) -> bool {
        if self.push_phase1(m).is_err() {
            return false;
        }
        self.phase1.solve();
        let sol = &self.phase1.solution;
        stats.phase1 = true;
        stats.iterations += sol.iterations as usize;
        matches!(
            sol.status,
            SolverStatus::Solved | SolverStatus::AlmostSolved
        ) && sol.x[self.qp.n] > INFEASIBLE_MARGIN
    }
}

/// Hands the scaled data to `s`.
fn push(s: &mut DefaultSolver<f64>, qp: &ScaledQp) -> Result<(), DataUpdateError> {
    s.update_P(&qp.p_values)?;
    s.update_q(&qp.q_values)?;
    s.update_A(&qp.a_values)?;
    s.update_b(&qp.b_values)?;
    Ok(())
}
