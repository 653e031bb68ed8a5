//! Independent oracles for the verdicts and the contract of the dense QP solver
//! (`docs/qp.md`, "What a result means"), written here without the solver's code:
//!
//! * [`scaled`]: the problem scaled as the contract states it (variables by
//!   `diag(H)^(-1/2)`, rows to unit length), with the unconstrained minimum (nalgebra
//!   Cholesky) and the problem scale `σ`;
//! * [`contract_violation`]: the worst row violation of a returned point in units of
//!   the contract's tolerance (`≤ ACCEPT` holds the contract);
//! * [`kkt_residual`]: stationarity, sign and complementarity of a returned point and
//!   its multipliers, relative to the size of their terms (a convex QP's certificate of
//!   optimality);
//! * [`feasibility_margin`]: the largest `t` such that some `y` meets every scaled row
//!   with `t` to spare (`âᵢ·y ≥ b̂ᵢ + t σ`), optionally within a box around the
//!   unconstrained minimum: a linear program solved by Clarabel (a fresh, equilibrated
//!   solver per problem). `t > 0` by a band: feasible; `t < 0` by a band: infeasible.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{DMatrix, DVector};
use vf_core::qp::QpProblem;
use vf_core::qp::QpSolution;
use vf_core::qp::dense::{FEASIBILITY_TOLERANCE, ROUNDING_TOLERANCE};

/// Relative margin below which a problem counts as borderline: the two verdicts are
/// both accepted there. Far above the dense solver's tolerances (`1e-11` of the terms)
/// and the oracle LP's accuracy (`1e-10` of `σ`).
pub const VERDICT_BAND: f64 = 1e-7;

/// A problem scaled as the contract states it.
pub struct Scaled {
    pub n: usize,
    /// Variable scales `dⱼ = Hⱼⱼ^(-1/2)`.
    pub d: DVector<f64>,
    /// Unit rows `âᵢ` (zero rows kept as zero) and their right-hand sides `b̂ᵢ`.
    pub a: Vec<DVector<f64>>,
    pub b: Vec<f64>,
    /// The unconstrained minimum in scaled variables.
    pub y_u: DVector<f64>,
    /// `σ = max(‖y_u‖∞, max b̂ᵢ⁺)`.
    pub sigma: f64,
}

pub fn scaled(p: &QpProblem) -> Scaled {
    let n = p.n;
    let d = DVector::from_fn(n, |j, _| 1.0 / p.h[(j, j)].sqrt());
    let h = DMatrix::from_fn(n, n, |i, j| 0.5 * (p.h[(i, j)] + p.h[(j, i)]) * d[i] * d[j]);
    let g = DVector::from_fn(n, |j, _| p.g[j] * d[j]);
    let y_u = -h.cholesky().expect("positive definite").solve(&g);
    let mut a = Vec::with_capacity(p.m);
    let mut b = Vec::with_capacity(p.m);
    for i in 0..p.m {
        let row = DVector::from_fn(n, |j, _| p.a[i][j] * d[j]);
        let norm = row.norm();
        if norm > 0.0 && (p.b[i] / norm).is_finite() {
            a.push(row / norm);
            b.push(p.b[i] / norm);
        } else {
            a.push(DVector::zeros(n));
            b.push(if p.b[i] > 0.0 { f64::INFINITY } else { 0.0 });
        }
    }
    let push = b.iter().fold(0.0f64, |acc, &v| acc.max(v));
    let sigma = y_u.amax().max(push).max(f64::MIN_POSITIVE);
    Scaled {
        n,
        d,
        a,
        b,
        y_u,
        sigma,
    }
}

/// The worst violation of `x` over the rows, in units of the contract's tolerance
/// `ε_f (|b̂ᵢ| + Σⱼ|âᵢⱼ yⱼ|) + ε_u ‖y‖₂`: `≤ ACCEPT` (100) meets the contract.
pub fn contract_violation(s: &Scaled, x: &[f64]) -> f64 {
    let y = DVector::from_fn(s.n, |j, _| x[j] / s.d[j]);
    let y_norm = y.norm();
    let mut worst = 0.0f64;
    for (a, &b) in s.a.iter().zip(&s.b) {
        let ay = a.dot(&y);
        let mag: f64 = a.iter().zip(y.iter()).map(|(u, v)| (u * v).abs()).sum();
        let tol = FEASIBILITY_TOLERANCE * (b.abs() + mag) + ROUNDING_TOLERANCE * y_norm;
        let v = b - ay;
        if v > 0.0 {
            worst = worst.max(if tol > 0.0 { v / tol } else { f64::INFINITY });
        }
    }
    worst
}

/// The worst relative KKT residual of `sol` (original units): stationarity
/// `H x + g − Σ uⱼ aⱼ` relative to `|H||x| + |g| + Σ uⱼ |aⱼ|`, and complementarity
/// `uⱼ (aⱼ·x − bⱼ)` relative to `uⱼ (|bⱼ| + |aⱼ||x|)`. Negative multipliers are
/// reported as infinite.
pub fn kkt_residual(p: &QpProblem, sol: &QpSolution) -> f64 {
    let n = p.n;
    let x = DVector::from_fn(n, |j, _| sol.x[j]);
    let h = DMatrix::from_fn(n, n, |i, j| p.h[(i, j)]);
    let mut res = &h * &x + DVector::from_fn(n, |j, _| p.g[j]);
    let mut scale = h.abs() * x.abs() + DVector::from_fn(n, |j, _| p.g[j].abs());
    let mut worst = 0.0f64;
    for k in 0..sol.active_count {
        let i = usize::from(sol.active[k]);
        let u = sol.multipliers[k];
        if u.is_nan() || u < 0.0 || i >= p.m {
            return f64::INFINITY;
        }
        let a = DVector::from_fn(n, |j, _| p.a[i][j]);
        res -= &a * u;
        scale += a.abs() * u;
        let slack = a.dot(&x) - p.b[i];
        // The row's terms, and the size of x seen through a (the scale of the rounding a
        // solve leaves in x).
        let s_scale = p.b[i].abs() + a.abs().dot(&x.abs()) + a.norm() * x.norm();
        if s_scale > 0.0 {
            let c = (u * slack).abs() / (u * s_scale).max(f64::MIN_POSITIVE);
            if c > 1e-8 && std::env::var("KKTDBG").is_ok() {
                println!("KKT compl row {i}: u {u:e} slack {slack:e} scale {s_scale:e}");
            }
            worst = worst.max(c);
        }
    }
    for j in 0..n {
        if scale[j] > 0.0 {
            if res[j].abs() / scale[j] > 1e-8 && std::env::var("KKTDBG").is_ok() {
                println!("KKT stat var {j}: res {:e} scale {:e}", res[j], scale[j]);
            }
            worst = worst.max(res[j].abs() / scale[j]);
        } else if res[j] != 0.0 {
            worst = f64::INFINITY;
        }
    }
    worst
}

/// The largest margin `t` (in units of `σ`, at most 1) with which some `y` meets every
/// scaled row, `âᵢ·y ≥ b̂ᵢ + t σ`; with `box_half_width = Some(w)` only `y` within
/// `|yⱼ − y_uⱼ| ≤ w σ` count. `None` when the oracle LP did not solve.
pub fn feasibility_margin(s: &Scaled, box_half_width: Option<f64>) -> Option<f64> {
    if s.b.contains(&f64::INFINITY) {
        return Some(f64::NEG_INFINITY);
    }
    let n = s.n;
    let nv = n + 1; // (y / σ, t)
    let mut a_rows: Vec<Vec<f64>> = Vec::new();
    let mut rhs: Vec<f64> = Vec::new();
    for (a, &b) in s.a.iter().zip(&s.b) {
        if a.iter().all(|v| *v == 0.0) {
            continue;
        }
        // −â·y' + t ≤ −b̂/σ
        let mut row: Vec<f64> = a.iter().map(|v| -v).collect();
        row.push(1.0);
        a_rows.push(row);
        rhs.push(-b / s.sigma);
    }
    let mut t_row = vec![0.0; nv];
    t_row[n] = 1.0;
    a_rows.push(t_row);
    rhs.push(1.0);
    if let Some(w) = box_half_width {
        for j in 0..n {
            let c = s.y_u[j] / s.sigma;
            let mut up = vec![0.0; nv];
            up[j] = 1.0;
            a_rows.push(up);
            rhs.push(c + w);
            let mut down = vec![0.0; nv];
            down[j] = -1.0;
            a_rows.push(down);
            rhs.push(w - c);
        }
    }
    let p = CscMatrix::<f64>::zeros((nv, nv));
    let mut q = vec![0.0; nv];
    q[n] = -1.0;
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .tol_gap_abs(1e-12)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .expect("Clarabel settings");
    let cones = [NonnegativeConeT(a_rows.len())];
    let mut solver =
        DefaultSolver::new(&p, &q, &CscMatrix::from(&a_rows), &rhs, &cones, settings).ok()?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Some(solver.solution.x[n]),
        other => {
            println!("oracle LP: {other:?}");
            None
        }
    }
}
