//! Cross-check of the two QP backends, the dense Goldfarb-Idnani solver and Clarabel,
//! on seeded random problems whose answer is known by construction, and on the QPs the
//! controller assembles in closed loop on the bundled scenes.
//!
//! Oracles (none of them is either solver):
//! * the verdict is known by construction: problems built around an interior point
//!   `x0` (or a KKT point `x*`) are feasible, problems that carry an infeasibility
//!   certificate (rows whose non-negative combination reads `0 ≥ γ > 0`) are not;
//! * for the KKT-constructed problems the minimiser `x*` itself is known (`H` is
//!   positive definite, so it is unique);
//! * each returned point is checked for primal feasibility row by row, and the
//!   objectives are compared (the dense optimum can be no worse than Clarabel's
//!   interior point, up to rounding);
//! * the dense solver's own `(x, active rows, multipliers)` is checked as a KKT
//!   certificate (stationarity, sign, complementarity), which proves optimality of a
//!   convex QP without reference to Clarabel.
//!
//! Run with `cargo test --release -p vf-core --test it qp_cross -- --nocapture` to see
//! the per-class counts and worst figures (reported in `docs/qp-crosscheck.md`).

use std::fmt;

use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::qp::{
    ClarabelQpSolver, DenseQpSolver, MAX_QP_VARS, QpError, QpProblem, QpSolution, QpSolver,
    QpVector,
};
use vf_core::scene::{Scene, SceneLoadError};

/// Rows of the random problems: `m` is drawn in `0..=MAX_RANDOM_ROWS`.
const MAX_RANDOM_ROWS: usize = 40;

/// Agreement tolerance of the two solutions (relative, see [`x_disagreement`]).
const X_TOL: f64 = 1e-6;

/// Primal feasibility tolerance of a returned point (relative to the row's terms).
const FEAS_TOL: f64 = 1e-8;

/// How much lower than the dense objective Clarabel's may be (relative to the size of
/// the objective's terms): Clarabel's point may violate rows by its tolerance.
const OBJ_ORDER_TOL: f64 = 1e-9;

/// The problem classes of the random cross-check.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
enum Class {
    /// Built around an interior point, condition number of `H` in `1..1e6`.
    Feasible,
    /// As `Feasible`, condition number in `1e6..1e10` (agreement reported only).
    IllConditioned,
    /// KKT-constructed: `x*` known, `k ≤ n` active rows with positive multipliers.
    KnownOptimum,
    /// KKT-constructed with more active rows than variables (`n < k ≤ 2n + 2`) and
    /// some zero multipliers (weakly active rows).
    ManyActive,
    /// Feasible rows plus exact copies and positive multiples of some of them.
    DuplicateRows,
    /// Feasible rows plus zero rows `0 ≥ b` with `b ≤ 0` (some `b = 0` exactly).
    ZeroRows,
    /// A row and a contradicting (scaled, negated, shifted) copy.
    InfeasiblePair,
    /// Rows whose non-negative combination reads `0 ≥ γ > 0`, among feasible rows.
    InfeasibleCertificate,
    /// A zero row `0 ≥ b` with `b > 0` among feasible rows.
    InfeasibleZeroRow,
}

impl Class {
    const ALL: [Class; 9] = [
        Class::Feasible,
        Class::IllConditioned,
        Class::KnownOptimum,
        Class::ManyActive,
        Class::DuplicateRows,
        Class::ZeroRows,
        Class::InfeasiblePair,
        Class::InfeasibleCertificate,
        Class::InfeasibleZeroRow,
    ];

    /// How many cases of the class the random cross-check runs.
    fn count(self) -> usize {
        match self {
            Class::Feasible => 3000,
            Class::IllConditioned => 800,
            Class::KnownOptimum => 1500,
            Class::ManyActive => 1500,
            Class::DuplicateRows => 1000,
            Class::ZeroRows => 700,
            Class::InfeasiblePair => 800,
            Class::InfeasibleCertificate => 1000,
            Class::InfeasibleZeroRow => 300,
        }
    }

    fn feasible(self) -> bool {
        !matches!(
            self,
            Class::InfeasiblePair | Class::InfeasibleCertificate | Class::InfeasibleZeroRow
        )
    }

    /// Whether the 1e-6 agreement of the solutions is asserted (well-conditioned `H`).
    fn asserts_agreement(self) -> bool {
        self.feasible() && self != Class::IllConditioned
    }
}

/// One generated case: the problem, what is known about it, and how it was made.
struct Case {
    class: Class,
    problem: QpProblem,
    /// The variables' scale (1, or 1e-6..1e-4 like the controller's increments).
    scale: f64,
    /// The condition number `H` was built with.
    kappa: f64,
    /// The minimiser, when known by construction.
    x_star: Option<QpVector>,
    /// Infeasible classes: the certificate's margin `γ` relative to its rows' size.
    margin: f64,
}

impl fmt::Display for Case {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:?} n={} m={} scale={:.1e} kappa={:.1e}",
            self.class, self.problem.n, self.problem.m, self.scale, self.kappa
        )?;
        if !self.class.feasible() {
            write!(f, " margin={:.1e}", self.margin)?;
        }
        Ok(())
    }
}

fn uniform_vec(rng: &mut ChaCha8Rng, n: usize, half_width: f64) -> Vec<f64> {
    (0..n)
        .map(|_| rng.random_range(-half_width..half_width))
        .collect()
}

fn log_uniform(rng: &mut ChaCha8Rng, lo_exp: f64, hi_exp: f64) -> f64 {
    10f64.powf(rng.random_range(lo_exp..hi_exp))
}

/// `H = Q Λ Qᵀ` with a random orthogonal `Q` and eigenvalues from `λ₀` to `λ₀ κ`
/// (log-spaced at random in between), symmetrised exactly.
fn random_spd(rng: &mut ChaCha8Rng, p: &mut QpProblem, kappa: f64, lambda0: f64) {
    let n = p.n;
    let g = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
    let q = g.qr().q();
    let mut lam = vec![0.0; n];
    for (i, l) in lam.iter_mut().enumerate() {
        let t = match i {
            0 => 0.0,
            1 => 1.0,
            _ => rng.random_range(0.0..1.0),
        };
        *l = lambda0 * kappa.powf(t);
    }
    for i in 0..n {
        for j in 0..=i {
            let v: f64 = (0..n).map(|k| q[(i, k)] * lam[k] * q[(j, k)]).sum();
            p.h[(i, j)] = v;
            p.h[(j, i)] = v;
        }
    }
}

/// A random row with a random norm (0.1 .. 10).
fn random_row(rng: &mut ChaCha8Rng, n: usize) -> Vec<f64> {
    let norm = log_uniform(rng, -1.0, 1.0);
    let mut a = uniform_vec(rng, n, 1.0);
    let len = a.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-3);
    a.iter_mut().for_each(|v| *v *= norm / len);
    a
}

fn dot(a: &[f64], x: &[f64]) -> f64 {
    a.iter().zip(x).map(|(a, x)| a * x).sum()
}

fn norm1(a: &[f64]) -> f64 {
    a.iter().map(|v| v.abs()).sum()
}

/// A row satisfied at `x0`: `b = a·x0 − offset`, the offset zero (active at `x0`) with
/// probability 0.3, else up to the row's size times the scale.
fn row_feasible_at(rng: &mut ChaCha8Rng, x0: &[f64], scale: f64) -> (Vec<f64>, f64) {
    let a = random_row(rng, x0.len());
    let offset = if rng.random_bool(0.3) {
        0.0
    } else {
        rng.random_range(0.0..1.0) * scale * norm1(&a)
    };
    let b = dot(&a, x0) - offset;
    (a, b)
}

/// Inserts the rows in a random order.
fn push_shuffled(rng: &mut ChaCha8Rng, p: &mut QpProblem, mut rows: Vec<(Vec<f64>, f64)>) {
    for i in (1..rows.len()).rev() {
        let j = rng.random_range(0..=i);
        rows.swap(i, j);
    }
    for (a, b) in rows {
        p.push_row(&a, b).expect("room for the row");
    }
}

/// The objective's linear term `g = −H x_u` for an unconstrained minimiser `x_u`
/// placed away from the feasible point, so that rows become active.
fn set_g_for_minimiser(p: &mut QpProblem, x_u: &[f64]) {
    let n = p.n;
    for i in 0..n {
        p.g[i] = -(0..n).map(|j| p.h[(i, j)] * x_u[j]).sum::<f64>();
    }
}

fn generate(class: Class, seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = rng.random_range(2..=8usize);
    let scale = if rng.random_bool(0.5) {
        1.0
    } else {
        log_uniform(&mut rng, -6.0, -4.0)
    };
    let kappa = match class {
        Class::IllConditioned => log_uniform(&mut rng, 6.0, 10.0),
        _ => log_uniform(&mut rng, 0.0, 6.0),
    };
    let lambda0 = log_uniform(&mut rng, -2.0, 2.0);
    let mut p = QpProblem::new(n);
    random_spd(&mut rng, &mut p, kappa, lambda0);
    let x0 = uniform_vec(&mut rng, n, scale);
    let x_u: Vec<f64> = uniform_vec(&mut rng, n, 3.0 * scale)
        .iter()
        .zip(&x0)
        .map(|(d, x)| x + d)
        .collect();
    let mut x_star = None;
    let mut margin = 0.0;
    let mut rows: Vec<(Vec<f64>, f64)> = Vec::new();
    match class {
        Class::Feasible | Class::IllConditioned => {
            let m = rng.random_range(0..=MAX_RANDOM_ROWS);
            rows.extend((0..m).map(|_| row_feasible_at(&mut rng, &x0, scale)));
            set_g_for_minimiser(&mut p, &x_u);
        }
        Class::KnownOptimum | Class::ManyActive => {
            // KKT point x* = x0: k rows tight at x0 with multipliers u ≥ 0, the others
            // strictly satisfied, g = −H x* + Σ uᵢ aᵢ.
            let (k, zero_mult_p) = if class == Class::KnownOptimum {
                (rng.random_range(0..=n), 0.0)
            } else {
                (rng.random_range(n + 1..=2 * n + 2), 0.25)
            };
            let m = rng.random_range(k..=MAX_RANDOM_ROWS.max(k));
            let mult_scale = lambda0 * kappa.sqrt() * scale;
            let mut stationarity = vec![0.0; n];
            for i in 0..m {
                let a = random_row(&mut rng, n);
                if i < k {
                    let u = if rng.random_bool(zero_mult_p) {
                        0.0
                    } else {
                        mult_scale * log_uniform(&mut rng, -2.0, 0.0)
                    };
                    for (s, ai) in stationarity.iter_mut().zip(&a) {
                        *s += u * ai;
                    }
                    let b = dot(&a, &x0);
                    rows.push((a, b));
                } else {
                    let off = scale * norm1(&a) * log_uniform(&mut rng, -3.0, 0.0);
                    let b = dot(&a, &x0) - off;
                    rows.push((a, b));
                }
            }
            set_g_for_minimiser(&mut p, &x0);
            for i in 0..n {
                p.g[i] += stationarity[i];
            }
            let mut xs = QpVector::zeros();
            xs.as_mut_slice()[..n].copy_from_slice(&x0);
            x_star = Some(xs);
        }
        Class::DuplicateRows => {
            let m0 = rng.random_range(1..=MAX_RANDOM_ROWS / 2);
            rows.extend((0..m0).map(|_| row_feasible_at(&mut rng, &x0, scale)));
            let extra = rng.random_range(1..=MAX_RANDOM_ROWS - m0);
            for _ in 0..extra {
                let (a, b) = rows[rng.random_range(0..m0)].clone();
                let c = if rng.random_bool(0.5) {
                    1.0
                } else {
                    log_uniform(&mut rng, -2.0, 2.0)
                };
                rows.push((a.iter().map(|v| v * c).collect(), b * c));
            }
            set_g_for_minimiser(&mut p, &x_u);
        }
        Class::ZeroRows => {
            let m0 = rng.random_range(0..=MAX_RANDOM_ROWS - 1);
            rows.extend((0..m0).map(|_| row_feasible_at(&mut rng, &x0, scale)));
            let zeros = rng.random_range(1..=(MAX_RANDOM_ROWS - m0).min(5));
            for _ in 0..zeros {
                let b = if rng.random_bool(0.5) {
                    0.0
                } else {
                    -scale * rng.random_range(0.0..1.0)
                };
                rows.push((vec![0.0; n], b));
            }
            set_g_for_minimiser(&mut p, &x_u);
        }
        Class::InfeasiblePair => {
            let m0 = rng.random_range(0..=MAX_RANDOM_ROWS - 2);
            rows.extend((0..m0).map(|_| row_feasible_at(&mut rng, &x0, scale)));
            let (a, b) = row_feasible_at(&mut rng, &x0, scale);
            // a·x ≥ b and c (−a)·x ≥ c (−b + γ): a·x ≤ b − γ < b.
            margin = log_uniform(&mut rng, -6.0, 0.0);
            let gamma = scale * norm1(&a) * margin;
            let c = log_uniform(&mut rng, -2.0, 2.0);
            rows.push((a.iter().map(|v| -c * v).collect(), c * (gamma - b)));
            rows.push((a, b));
            set_g_for_minimiser(&mut p, &x_u);
        }
        Class::InfeasibleCertificate => {
            let k = rng.random_range(2..=(n + 2).min(MAX_RANDOM_ROWS - 1));
            let m0 = rng.random_range(0..=MAX_RANDOM_ROWS - k - 1);
            rows.extend((0..m0).map(|_| row_feasible_at(&mut rng, &x0, scale)));
            // k rows feasible at x0, multipliers λ > 0, and the row
            // −Σ λᵢ aᵢ · x ≥ −Σ λᵢ bᵢ + γ: the sum of λᵢ (row i) and the last row reads
            // 0 ≥ γ > 0.
            let mut a_last = vec![0.0; n];
            let mut b_last = 0.0;
            let mut size = 0.0;
            for _ in 0..k {
                let (a, b) = row_feasible_at(&mut rng, &x0, scale);
                let lam = rng.random_range(0.1..2.0);
                for (al, ai) in a_last.iter_mut().zip(&a) {
                    *al -= lam * ai;
                }
                b_last -= lam * b;
                size += lam * norm1(&a);
                rows.push((a, b));
            }
            margin = log_uniform(&mut rng, -6.0, 0.0);
            b_last += scale * size * margin;
            rows.push((a_last, b_last));
            set_g_for_minimiser(&mut p, &x_u);
        }
        Class::InfeasibleZeroRow => {
            let m0 = rng.random_range(0..=MAX_RANDOM_ROWS - 1);
            rows.extend((0..m0).map(|_| row_feasible_at(&mut rng, &x0, scale)));
            margin = log_uniform(&mut rng, -6.0, 0.0);
            rows.push((vec![0.0; n], scale * margin));
            set_g_for_minimiser(&mut p, &x_u);
        }
    }
    push_shuffled(&mut rng, &mut p, rows);
    Case {
        class,
        problem: p,
        scale,
        kappa,
        x_star,
        margin,
    }
}

/// `|x − y|∞ / (scale + |y|∞)`: the relative disagreement of `x` from the reference
/// `y` (with `scale = 1` this is the brief's `|x_d − x_c| ≤ 1e-6 (1 + |x_d|)`).
fn x_disagreement(n: usize, x: &QpVector, y: &QpVector, scale: f64) -> f64 {
    let mut diff: f64 = 0.0;
    let mut size: f64 = 0.0;
    for i in 0..n {
        diff = diff.max((x[i] - y[i]).abs());
        size = size.max(y[i].abs());
    }
    diff / (scale + size)
}

/// The largest row violation relative to the row's terms, `(b − a·x)⁺ /
/// (|b| + ‖a‖₁ (‖x‖∞ + scale))`.
fn relative_violation(p: &QpProblem, x: &QpVector, scale: f64) -> f64 {
    let n = p.n;
    let x_inf = (0..n).map(|i| x[i].abs()).fold(0.0, f64::max);
    let mut worst: f64 = 0.0;
    for i in 0..p.m {
        let a = &p.a[i][..n];
        let v = p.b[i] - dot(a, &x.as_slice()[..n]);
        if v > 0.0 {
            let s = p.b[i].abs() + norm1(a) * (x_inf + scale);
            worst = worst.max(if s > 0.0 { v / s } else { f64::INFINITY });
        }
    }
    worst
}

/// The size of the objective's terms at `x`: `½ |x|ᵀ |H| |x| + |g|ᵀ |x|`.
fn objective_scale(p: &QpProblem, x: &QpVector) -> f64 {
    let n = p.n;
    let mut s = 0.0;
    for i in 0..n {
        for j in 0..n {
            s += 0.5 * (x[i] * p.h[(i, j)] * x[j]).abs();
        }
        s += (p.g[i] * x[i]).abs();
    }
    s
}

/// The KKT residual of the dense solution, relative: stationarity
/// `|H x + g − Σ uⱼ aⱼ|∞ / (|H||x| + |g| + Σ uⱼ |aⱼ|)∞` and complementarity of the
/// reported active rows `|aⱼ·x − bⱼ| / (|bⱼ| + ‖aⱼ‖₁ (‖x‖∞ + scale))`; the larger one.
fn kkt_residual(p: &QpProblem, s: &QpSolution, scale: f64) -> f64 {
    let n = p.n;
    let x = &s.x;
    let x_inf = (0..n).map(|i| x[i].abs()).fold(0.0, f64::max);
    let mut res = [0.0; MAX_QP_VARS];
    let mut size = [0.0; MAX_QP_VARS];
    for i in 0..n {
        for j in 0..n {
            res[i] += p.h[(i, j)] * x[j];
            size[i] += (p.h[(i, j)] * x[j]).abs();
        }
        res[i] += p.g[i];
        size[i] += p.g[i].abs();
    }
    let mut comp: f64 = 0.0;
    for k in 0..s.active_count {
        let row = s.active[k] as usize;
        let u = s.multipliers[k];
        assert!(u >= 0.0, "negative multiplier {u}");
        let a = &p.a[row][..n];
        for i in 0..n {
            res[i] -= u * a[i];
            size[i] += (u * a[i]).abs();
        }
        let gap = (dot(a, &x.as_slice()[..n]) - p.b[row]).abs();
        comp = comp.max(gap / (p.b[row].abs() + norm1(a) * (x_inf + scale)));
    }
    let res_inf = res[..n].iter().fold(0.0, |a: f64, v| a.max(v.abs()));
    let size_inf = size[..n].iter().fold(0.0, |a: f64, v| a.max(*v));
    let stat = if size_inf > 0.0 {
        res_inf / size_inf
    } else {
        res_inf
    };
    stat.max(comp)
}

type Outcome = Result<QpSolution, QpError>;

fn solve_with(s: &mut dyn QpSolver, p: &QpProblem) -> Outcome {
    let mut out = QpSolution::default();
    s.solve(p, &mut out).map(|()| out)
}

/// A reference Clarabel solve that shares nothing with the backend but the library: a
/// fresh solver built from this problem's own data, so that Clarabel's equilibration
/// (Ruiz scaling, which the in-place backend must turn off) is computed from it; the
/// backend's tolerances and its `x = σ y` scaling. `AlmostSolved` counts as solved, as
/// in the backend (the checks then judge the point).
fn reference_clarabel(p: &QpProblem) -> Outcome {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{
        DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
    };
    let (n, m) = (p.n, p.m);
    let mut sigma: f64 = 0.0;
    for i in 0..m {
        sigma = sigma.max(p.b[i].abs());
    }
    for j in 0..n {
        sigma = sigma.max(p.g[j].abs() / p.h[(j, j)]);
    }
    let sigma = if sigma > 1e-300 { sigma } else { 1.0 };
    let rows = m.max(1); // Clarabel needs a row: a zero row 0 ≤ 1 when m = 0.
    let p_dense: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if j >= i { p.h[(i, j)] } else { 0.0 })
                .collect()
        })
        .collect();
    let a_dense: Vec<Vec<f64>> = (0..rows)
        .map(|i| {
            (0..n)
                .map(|j| if i < m { -p.a[i][j] } else { 0.0 })
                .collect()
        })
        .collect();
    let q: Vec<f64> = (0..n).map(|j| p.g[j] / sigma).collect();
    let b: Vec<f64> = (0..rows)
        .map(|i| if i < m { -p.b[i] / sigma } else { 1.0 })
        .collect();
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(100)
        .tol_gap_abs(1e-11)
        .tol_gap_rel(1e-11)
        .tol_feas(1e-11)
        .tol_ktratio(1e-9)
        .build()
        .expect("Clarabel settings");
    let mut solver = DefaultSolver::new(
        &CscMatrix::from(&p_dense),
        &q,
        &CscMatrix::from(&a_dense),
        &b,
        &[NonnegativeConeT(rows)],
        settings,
    )
    .map_err(|_| QpError::Numerical)?;
    solver.solve();
    let sol = &solver.solution;
    match sol.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            return Err(QpError::Infeasible);
        }
        SolverStatus::MaxIterations => return Err(QpError::MaxIterations),
        _ => return Err(QpError::Numerical),
    }
    let mut out = QpSolution::default();
    for j in 0..n {
        out.x[j] = sol.x[j] * sigma;
    }
    out.objective = p.objective(&out.x);
    out.iterations = sol.iterations as usize;
    Ok(out)
}

/// How much lower than the dense optimum another point's objective can be by violating
/// rows: for convex `f` and the dense KKT pair `(x_d, u)`,
/// `f(x) ≥ f(x_d) − Σ uⱼ (bⱼ − aⱼ·x)` over the active rows, so a point that violates
/// active rows may undercut `f(x_d)` by `Σ uⱼ (bⱼ − aⱼ·x)⁺`.
fn violation_allowance(p: &QpProblem, d: &QpSolution, x: &QpVector) -> f64 {
    let n = p.n;
    (0..d.active_count)
        .map(|k| {
            let row = d.active[k] as usize;
            let v = p.b[row] - dot(&p.a[row][..n], &x.as_slice()[..n]);
            d.multipliers[k] * v.max(0.0)
        })
        .sum()
}

/// The backend on a pre-scaled copy of the problem (the fix suggested in
/// docs/qp-crosscheck.md, tried here without touching the backend): variables
/// `x = D y` with `D = diag(H)^-½`, rows normalised to unit length (`a D / ‖a D‖`,
/// `b / ‖a D‖`; zero rows kept). The same minimiser, and data of order one.
fn scaled_backend(s: &mut ClarabelQpSolver, p: &QpProblem, scaled: &mut QpProblem) -> Outcome {
    let n = p.n;
    let mut d = [1.0; MAX_QP_VARS];
    for j in 0..n {
        if p.h[(j, j)] > 0.0 {
            d[j] = 1.0 / p.h[(j, j)].sqrt();
        }
    }
    scaled.h = p.h;
    scaled.g = p.g;
    for i in 0..n {
        for j in 0..n {
            scaled.h[(i, j)] = p.h[(i, j)] * d[i] * d[j];
        }
        scaled.g[i] = p.g[i] * d[i];
    }
    scaled.clear_rows();
    let mut row = [0.0; MAX_QP_VARS];
    for i in 0..p.m {
        for j in 0..n {
            row[j] = p.a[i][j] * d[j];
        }
        let len = row[..n].iter().map(|v| v * v).sum::<f64>().sqrt();
        let f = if len > 0.0 { 1.0 / len } else { 1.0 };
        row[..n].iter_mut().for_each(|v| *v *= f);
        scaled
            .push_row(&row[..n], p.b[i] * f)
            .expect("same capacity");
    }
    let mut out = solve_with(s, scaled)?;
    for j in 0..n {
        out.x[j] *= d[j];
    }
    out.objective = p.objective(&out.x);
    Ok(out)
}

/// The dense solver against the construction's oracles, per class.
#[derive(Default, Clone)]
struct DenseTally {
    cases: usize,
    ok: usize,
    infeasible: usize,
    worst_x_star: f64,
    worst_viol: f64,
    worst_kkt: f64,
    worst_warm: f64,
    max_active: usize,
}

/// One Clarabel configuration against the dense solver, per class.
#[derive(Default, Clone)]
struct PairTally {
    agree_ok: usize,
    agree_infeasible: usize,
    verdict_differs: usize,
    /// Of `verdict_differs`: ill-conditioned feasible problems the other solver
    /// reported unsolved (not asserted).
    unsolved_ill_conditioned: usize,
    /// Cases with any failed assertion.
    failed: usize,
    worst_x: f64,
    worst_x_case: String,
    worst_x_star: f64,
    worst_obj: f64,
    worst_viol: f64,
}

fn verdict(o: &Outcome) -> String {
    match o {
        Ok(_) => "Ok".into(),
        Err(e) => format!("{e:?}"),
    }
}

/// The dense solver (cold, and warm-started from the previous unrelated problem)
/// against the construction: the verdict, primal feasibility, its KKT certificate, the
/// known `x*`, and warm = cold.
fn check_dense(case: &Case, dense: &Outcome, warm: &Outcome, t: &mut DenseTally) -> Vec<String> {
    let p = &case.problem;
    let n = p.n;
    let mut fails = Vec::new();
    t.cases += 1;
    match (dense, case.class.feasible()) {
        (Ok(d), true) => {
            t.ok += 1;
            t.max_active = t.max_active.max(d.active_count);
            let v = relative_violation(p, &d.x, case.scale);
            t.worst_viol = t.worst_viol.max(v);
            if v > FEAS_TOL {
                fails.push(format!("dense point violates a row by {v:.2e} (relative)"));
            }
            let kkt = kkt_residual(p, d, case.scale);
            t.worst_kkt = t.worst_kkt.max(kkt);
            if kkt > 1e-8 {
                fails.push(format!("dense KKT residual {kkt:.2e}"));
            }
            if let Some(xs) = &case.x_star {
                let e = x_disagreement(n, &d.x, xs, case.scale);
                t.worst_x_star = t.worst_x_star.max(e);
                if e > X_TOL {
                    fails.push(format!("dense misses the known x* by {e:.2e}"));
                }
            }
        }
        (Err(QpError::Infeasible), false) => t.infeasible += 1,
        (o, feasible) => fails.push(format!(
            "dense verdict {} on a {} problem",
            verdict(o),
            if feasible { "feasible" } else { "infeasible" }
        )),
    }
    match (dense, warm) {
        (Ok(d), Ok(w)) => {
            let e = x_disagreement(n, &w.x, &d.x, case.scale);
            t.worst_warm = t.worst_warm.max(e);
            if e > X_TOL {
                fails.push(format!("warm-started dense differs from cold by {e:.2e}"));
            }
        }
        (Err(a), Err(b)) if a == b => {}
        (a, b) => fails.push(format!(
            "warm-started dense verdict {} differs from cold {}",
            verdict(b),
            verdict(a)
        )),
    }
    fails
}

/// A Clarabel outcome against the dense one: the same verdict; for feasible problems
/// Clarabel's point is feasible, no better than the dense optimum beyond rounding, and
/// (well-conditioned classes) within `X_TOL` of it and of the known `x*`.
fn check_pair(case: &Case, dense: &Outcome, other: &Outcome, t: &mut PairTally) -> Vec<String> {
    let p = &case.problem;
    let n = p.n;
    let mut fails = Vec::new();
    match (dense, other) {
        (Ok(d), Ok(c)) => {
            t.agree_ok += 1;
            let xd = x_disagreement(n, &c.x, &d.x, case.scale);
            if xd > t.worst_x {
                t.worst_x = xd;
                t.worst_x_case = case.to_string();
            }
            let vc = relative_violation(p, &c.x, case.scale);
            t.worst_viol = t.worst_viol.max(vc);
            if vc > FEAS_TOL {
                fails.push(format!("Clarabel point violates a row by {vc:.2e}"));
            }
            let fscale = objective_scale(p, &d.x).max(objective_scale(p, &c.x));
            let (fd, fc) = (p.objective(&d.x), p.objective(&c.x));
            let allowance = violation_allowance(p, d, &c.x);
            if fd > fc + OBJ_ORDER_TOL * fscale + allowance {
                fails.push(format!(
                    "dense objective {fd:.12e} above Clarabel's {fc:.12e} (scale {fscale:.2e})"
                ));
            }
            let obj = if fscale > 0.0 {
                (fd - fc).abs() / fscale
            } else {
                0.0
            };
            t.worst_obj = t.worst_obj.max(obj);
            if case.class.asserts_agreement() {
                if xd > X_TOL {
                    fails.push(format!("solutions disagree by {xd:.2e} (relative)"));
                }
                if obj > X_TOL {
                    fails.push(format!("objectives disagree by {obj:.2e} (relative)"));
                }
            }
            if let Some(xs) = &case.x_star {
                let e = x_disagreement(n, &c.x, xs, case.scale);
                t.worst_x_star = t.worst_x_star.max(e);
                if e > X_TOL {
                    fails.push(format!("Clarabel misses the known x* by {e:.2e}"));
                }
            }
        }
        (Err(QpError::Infeasible), Err(QpError::Infeasible)) => t.agree_infeasible += 1,
        // An ill-conditioned problem (cond(H) 1e6..1e10) that the other solver does
        // not solve (a failure reported as such, not a wrong verdict): counted, not a
        // failure. The brief asks for agreement where the problem is well
        // conditioned; a wrong verdict (infeasible, or solved when infeasible) still
        // fails below.
        (Ok(_), Err(QpError::Numerical | QpError::MaxIterations))
            if case.class == Class::IllConditioned =>
        {
            t.verdict_differs += 1;
            t.unsolved_ill_conditioned += 1;
            return fails;
        }
        (d, c) => {
            t.verdict_differs += 1;
            fails.push(format!(
                "verdicts differ: dense {}, Clarabel {}",
                verdict(d),
                verdict(c)
            ));
        }
    }
    if !fails.is_empty() {
        t.failed += 1;
    }
    fails
}

const SEED_BASE: u64 = 0x5EED_0000;

fn seed_of(class: Class, index: usize) -> u64 {
    SEED_BASE + 1_000_000 * class as u64 + index as u64
}

/// The failures of the random cross-check, by who failed.
struct RandomRun {
    total: usize,
    dense: Vec<String>,
    reference: Vec<String>,
    backend: Vec<String>,
    /// The backend on pre-scaled data ([`scaled_backend`]).
    scaled: Vec<String>,
}

/// Runs every class; prints one table per comparison.
fn run_random_cross_check() -> RandomRun {
    let mut dense_cold = DenseQpSolver::new(MAX_QP_VARS, MAX_RANDOM_ROWS);
    let mut dense_warm = DenseQpSolver::new(MAX_QP_VARS, MAX_RANDOM_ROWS);
    // The backend is built for an exact n: one per variable count.
    let mut backend: Vec<ClarabelQpSolver> = (1..=MAX_QP_VARS)
        .map(|n| ClarabelQpSolver::new(n, MAX_RANDOM_ROWS).expect("Clarabel set-up"))
        .collect();
    let mut run = RandomRun {
        total: 0,
        dense: Vec::new(),
        reference: Vec::new(),
        backend: Vec::new(),
        scaled: Vec::new(),
    };
    let mut scratch: Vec<QpProblem> = (1..=MAX_QP_VARS).map(QpProblem::new).collect();
    let mut tallies = Vec::new();
    // The backend's work: retries, phase-1 solves, polished and solved problems.
    let mut work = [0usize; 4];
    for class in Class::ALL {
        let (mut td, mut tr, mut tb, mut ts) = (
            DenseTally::default(),
            PairTally::default(),
            PairTally::default(),
            PairTally::default(),
        );
        for i in 0..class.count() {
            let seed = seed_of(class, i);
            let case = generate(class, seed);
            let p = &case.problem;
            dense_cold.reset();
            let d = solve_with(&mut dense_cold, p);
            let w = solve_with(&mut dense_warm, p);
            let r = reference_clarabel(p);
            let b = solve_with(&mut backend[p.n - 1], p);
            let st = backend[p.n - 1].last_stats();
            work[0] += usize::from(st.retried);
            work[1] += usize::from(st.phase1);
            work[2] += usize::from(st.polished);
            work[3] += usize::from(b.is_ok());
            let sb = scaled_backend(&mut backend[p.n - 1], p, &mut scratch[p.n - 1]);
            let tag = format!("seed {seed:#x} ({case})");
            for f in check_dense(&case, &d, &w, &mut td) {
                run.dense.push(format!("{tag}: {f}"));
            }
            for f in check_pair(&case, &d, &r, &mut tr) {
                run.reference.push(format!("{tag}: {f}"));
            }
            for f in check_pair(&case, &d, &b, &mut tb) {
                run.backend.push(format!("{tag}: {f}"));
            }
            for f in check_pair(&case, &d, &sb, &mut ts) {
                run.scaled.push(format!("{tag}: {f}"));
            }
        }
        run.total += td.cases;
        tallies.push((class, td, tr, tb, ts));
    }
    println!(
        "dense vs construction:\n{:<22} {:>5} {:>5} {:>5} {:>9} {:>9} {:>9} {:>9} {:>4}",
        "class", "cases", "ok", "inf", "x* err", "viol", "kkt", "warm", "act"
    );
    for (class, t, _, _, _) in &tallies {
        println!(
            "{:<22} {:>5} {:>5} {:>5} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e} {:>4}",
            format!("{class:?}"),
            t.cases,
            t.ok,
            t.infeasible,
            t.worst_x_star,
            t.worst_viol,
            t.worst_kkt,
            t.worst_warm,
            t.max_active
        );
    }
    for (label, pick) in [
        ("reference Clarabel (fresh, equilibrated)", 0),
        ("ClarabelQpSolver backend", 1),
        ("ClarabelQpSolver backend on pre-scaled data", 2),
    ] {
        println!(
            "{label} vs dense:\n{:<22} {:>5} {:>5} {:>5} {:>5} {:>9} {:>9} {:>9} {:>9}",
            "class", "ok", "inf", "verd", "fail", "worst dx", "x* err", "obj gap", "viol"
        );
        for (class, _, tr, tb, ts) in &tallies {
            let t = [tr, tb, ts][pick];
            println!(
                "{:<22} {:>5} {:>5} {:>5} {:>5} {:>9.2e} {:>9.2e} {:>9.2e} {:>9.2e}",
                format!("{class:?}"),
                t.agree_ok,
                t.agree_infeasible,
                t.verdict_differs,
                t.failed,
                t.worst_x,
                t.worst_x_star,
                t.worst_obj,
                t.worst_viol
            );
            if !t.worst_x_case.is_empty() {
                println!("    worst dx at {}", t.worst_x_case);
            }
            if t.unsolved_ill_conditioned > 0 {
                println!(
                    "    unsolved ill-conditioned (reported, not asserted): {}",
                    t.unsolved_ill_conditioned
                );
            }
        }
    }
    println!(
        "ClarabelQpSolver backend work: {} retries, {} phase-1 solves, {} of {} solutions \
         polished",
        work[0], work[1], work[2], work[3]
    );
    println!(
        "total cases: {}; failed assertions: dense {}, reference Clarabel {}, backend {}, \
         backend on pre-scaled data {}",
        run.total,
        run.dense.len(),
        run.reference.len(),
        run.backend.len(),
        run.scaled.len()
    );
    run
}

/// The random cross-check (10,600 seeded problems in nine classes): the dense solver
/// meets every construction oracle (verdict, feasibility, KKT certificate, known `x*`,
/// warm = cold). The Clarabel comparisons are printed here and asserted by the two
/// ignored tests below.
#[test]
fn random_problems_dense_meets_oracles() {
    let run = run_random_cross_check();
    for f in &run.dense {
        println!("FAIL {f}");
    }
    assert!(run.total >= 10_000);
    assert!(run.dense.is_empty(), "{} dense failures", run.dense.len());
}

/// The same cases against a reference Clarabel solve (fresh solver, equilibrated).
///
/// KNOWN FAILURE (see docs/qp-crosscheck.md): 168 of 10,600 cases. Clarabel at its
/// tolerances (1e-11) lands up to 1e-4 (relative) from the dense optimum and from the
/// known `x*` (where the dense solver's own KKT certificate and `x*` hold to 1e-8),
/// stops at its iteration limit on 55 slightly infeasible problems (margin ≤ 1e-4),
/// and gives up (`Numerical`) on 10. Ignored so that CI
/// stays meaningful; run with `--ignored` to reproduce (every failure prints its seed).
#[test]
#[ignore = "known Clarabel accuracy limits, see docs/qp-crosscheck.md"]
fn random_problems_dense_vs_reference_clarabel() {
    let run = run_random_cross_check();
    for f in &run.reference {
        println!("FAIL {f}");
    }
    assert!(
        run.reference.is_empty(),
        "{} reference Clarabel failures",
        run.reference.len()
    );
}

/// The same cases against the in-place `ClarabelQpSolver` backend (scaled data,
/// polishing, phase-1 verdict): the same verdict on every problem, and solutions and
/// objectives within 1e-6 on every well-conditioned feasible one. Ill-conditioned
/// problems (cond(H) 1e6..1e10) that Clarabel reports unsolved are counted and
/// printed, not failed (two of 800, cond(H) 5e9 and 9e9; see docs/qp-crosscheck.md).
#[test]
fn random_problems_dense_vs_clarabel_backend() {
    let run = run_random_cross_check();
    for f in &run.backend {
        println!("FAIL {f}");
    }
    assert!(
        run.backend.is_empty(),
        "{} backend failures",
        run.backend.len()
    );
}

/// The generator builds what it claims, checked on the data without a solver: the
/// KKT-constructed optimum satisfies every row, and the
/// zero-row class carries a row `0 ≥ b > 0`.
#[test]
fn generator_builds_what_it_claims() {
    for class in Class::ALL {
        for i in 0..50 {
            let case = generate(class, seed_of(class, i));
            let p = &case.problem;
            assert!(p.m <= MAX_RANDOM_ROWS, "{case}");
            if let Some(xs) = &case.x_star {
                assert!(relative_violation(p, xs, case.scale) < 1e-14, "{case}");
            }
            if class == Class::InfeasibleZeroRow {
                let zero_positive =
                    (0..p.m).any(|r| p.a[r][..p.n].iter().all(|v| *v == 0.0) && p.b[r] > 0.0);
                assert!(zero_positive, "{case}");
            }
        }
    }
}

// ---------------------------------------------------------------------------------
// The controller's QPs on the real scenes.
// ---------------------------------------------------------------------------------

/// The controller's closed-loop QPs on `scene` (2 N along the path, see
/// `vf_testkit::capture`): every `every`-th assembled cycle.
fn capture_scene_qps(scene: &Scene, every: usize, max_cycles: usize) -> Vec<QpProblem> {
    vf_testkit::capture::capture_closed_loop_qps(scene, max_cycles, |k| k % every == 0)
}

/// The condition number of the leading `n x n` block of `H` (symmetric eigenvalues).
fn condition_number(p: &QpProblem) -> f64 {
    let n = p.n;
    let h = DMatrix::from_fn(n, n, |i, j| p.h[(i, j)]);
    let ev = h.symmetric_eigenvalues();
    let max = ev.iter().fold(0.0, |a: f64, v| a.max(v.abs()));
    let min = ev.iter().fold(f64::INFINITY, |a: f64, v| a.min(v.abs()));
    max / min
}

/// One Clarabel configuration against the dense solver on a scene's QPs.
#[derive(Default)]
struct SceneTally {
    both_ok: usize,
    both_infeasible: usize,
    worst_x: f64,
    over_tol: usize,
    worst_viol: f64,
    worst_obj: f64,
    /// Verdict, feasibility and objective-order failures.
    failures: Vec<String>,
    /// Solutions further apart than `X_TOL` (relative to `max(|x|, 1e-6 m)`).
    x_failures: Vec<String>,
}

impl SceneTally {
    fn check(&mut self, i: usize, p: &QpProblem, d: &Outcome, c: &Outcome) {
        let n = p.n;
        match (d, c) {
            (Ok(d), Ok(c)) => {
                self.both_ok += 1;
                // |x_d − x_c|∞ / max(|x_d|∞, 1e-6 m).
                let mut diff: f64 = 0.0;
                let mut size: f64 = 0.0;
                for j in 0..n {
                    diff = diff.max((d.x[j] - c.x[j]).abs());
                    size = size.max(d.x[j].abs());
                }
                let e = diff / size.max(1e-6);
                self.worst_x = self.worst_x.max(e);
                if e > X_TOL {
                    self.over_tol += 1;
                    self.x_failures
                        .push(format!("QP {i} (m={}): x disagree by {e:.2e}", p.m));
                }
                let vc = relative_violation(p, &c.x, 1e-6);
                self.worst_viol = self.worst_viol.max(vc);
                if vc > FEAS_TOL {
                    self.failures
                        .push(format!("QP {i}: Clarabel violates a row by {vc:.2e}"));
                }
                let fscale = objective_scale(p, &d.x).max(objective_scale(p, &c.x));
                let (fd, fc) = (p.objective(&d.x), p.objective(&c.x));
                if fscale > 0.0 {
                    self.worst_obj = self.worst_obj.max((fd - fc).abs() / fscale);
                }
                if fd > fc + OBJ_ORDER_TOL * fscale + violation_allowance(p, d, &c.x) {
                    self.failures
                        .push(format!("QP {i}: dense objective {fd:e} above {fc:e}"));
                }
            }
            (Err(QpError::Infeasible), Err(QpError::Infeasible)) => self.both_infeasible += 1,
            (d, c) => self.failures.push(format!(
                "QP {i} (m={}): verdicts differ: dense {}, Clarabel {}",
                p.m,
                verdict(d),
                verdict(c)
            )),
        }
    }

    fn print(&self, name: &str, label: &str) {
        println!(
            "  {name} {label} vs dense: {} both solved, {} both infeasible, {} verdicts \
             differ; worst |dx| / max(|x|, 1e-6) {:.2e} ({} above {X_TOL:e}), worst \
             objective gap {:.2e}, worst row violation {:.2e}",
            self.both_ok,
            self.both_infeasible,
            self.failures
                .iter()
                .filter(|f| f.contains("verdicts"))
                .count(),
            self.worst_x,
            self.over_tol,
            self.worst_obj,
            self.worst_viol
        );
    }
}

/// The results of one scene: the dense solver's own failures and the two Clarabel
/// comparisons (`None` when the scene's data is absent).
struct SceneRun {
    dense_failures: Vec<String>,
    reference: SceneTally,
    backend: SceneTally,
}

fn cross_check_scene(name: &str) -> Option<SceneRun> {
    let path = crate::repo_root().join(format!("assets/scenes/{name}.toml"));
    let scene = match Scene::load(&path) {
        Ok(s) => s,
        Err(SceneLoadError::MissingData { path, field, .. }) => {
            println!(
                "SKIPPED: scene {name}: data file {} (field `{field}`) is absent",
                path.display()
            );
            return None;
        }
        Err(e) => panic!("scene {name}: {e}"),
    };
    let qps = capture_scene_qps(&scene, 20, 20_000);
    assert!(qps.len() >= 20, "{name}: only {} QPs captured", qps.len());
    let n = qps[0].n;
    let m_max = qps.iter().map(|p| p.m).max().unwrap_or(1).max(1);
    let mut dense = DenseQpSolver::new(n, m_max);
    let mut backend = ClarabelQpSolver::new(n, m_max).expect("Clarabel set-up");
    let mut run = SceneRun {
        dense_failures: Vec::new(),
        reference: SceneTally::default(),
        backend: SceneTally::default(),
    };
    let (mut worst_kappa, mut worst_kkt, mut worst_viol): (f64, f64, f64) = (0.0, 0.0, 0.0);
    // The backend's work: retries, phase-1 solves, polished solutions, iterations.
    let mut work = [0usize; 4];
    for (i, p) in qps.iter().enumerate() {
        worst_kappa = worst_kappa.max(condition_number(p));
        let d = solve_with(&mut dense, p);
        match &d {
            Ok(sol) => {
                let kkt = kkt_residual(p, sol, 1e-6);
                let v = relative_violation(p, &sol.x, 1e-6);
                worst_kkt = worst_kkt.max(kkt);
                worst_viol = worst_viol.max(v);
                if kkt > 1e-8 || v > FEAS_TOL {
                    run.dense_failures
                        .push(format!("QP {i}: dense KKT {kkt:.2e}, violation {v:.2e}"));
                }
            }
            Err(e) => run.dense_failures.push(format!("QP {i}: dense {e:?}")),
        }
        run.reference.check(i, p, &d, &reference_clarabel(p));
        run.backend.check(i, p, &d, &solve_with(&mut backend, p));
        let st = backend.last_stats();
        work[0] += usize::from(st.retried);
        work[1] += usize::from(st.phase1);
        work[2] += usize::from(st.polished);
        work[3] += st.iterations;
    }
    println!(
        "scene {name}: {} QPs (n = {n}, m up to {m_max}, cond(H) up to {worst_kappa:.1e}); \
         dense: worst KKT residual {worst_kkt:.2e}, worst row violation {worst_viol:.2e}",
        qps.len()
    );
    run.reference.print(name, "reference Clarabel");
    run.backend.print(name, "ClarabelQpSolver");
    println!(
        "  {name} ClarabelQpSolver work: {} retries, {} phase-1 solves, {} polished, {:.2} \
         interior-point iterations per QP",
        work[0],
        work[1],
        work[2],
        work[3] as f64 / qps.len() as f64
    );
    for f in &run.dense_failures {
        println!("FAIL {name} dense: {f}");
    }
    Some(run)
}

/// The checks that hold on a scene: the dense solution is KKT-certified and feasible;
/// both Clarabel configurations reach the same verdicts, return feasible points and do
/// not undercut the dense optimum.
fn assert_scene_run(run: &SceneRun) {
    for f in run.reference.failures.iter().chain(&run.backend.failures) {
        println!("FAIL {f}");
    }
    assert!(run.dense_failures.is_empty(), "{:?}", run.dense_failures);
    assert!(run.reference.failures.is_empty(), "reference Clarabel");
    assert!(run.backend.failures.is_empty(), "Clarabel backend");
}

/// The backend's solutions agree with the dense ones to `X_TOL` relative to
/// `max(|x|, 1e-6 m)` (the brief's criterion). The reference solve (a fresh Clarabel at
/// its defaults, no polishing) is printed only: it stops at a duality gap that leaves
/// `x` loose along the weak directions of these cond(H) ~ 1e8 problems.
fn assert_scene_agreement(run: &SceneRun) {
    for f in &run.reference.x_failures {
        println!("reference (not asserted): {f}");
    }
    for f in &run.backend.x_failures {
        println!("FAIL {f}");
    }
    assert!(run.backend.x_failures.is_empty(), "Clarabel backend");
}

/// The bundled phantom scene's closed-loop QPs.
#[test]
fn nasal_phantom_qps() {
    if let Some(run) = cross_check_scene("nasal_phantom") {
        assert_scene_run(&run);
    }
}

/// The TRIDENT scene's closed-loop QPs (needs the data outside the project).
#[test]
fn trident_qps() {
    if let Some(run) = cross_check_scene("trident") {
        assert_scene_run(&run);
    }
}

/// The backend (with its polishing step) agrees with the dense solver to 1e-6 on every
/// closed-loop QP of both scenes (TRIDENT skipped without its data).
#[test]
fn scene_solutions_agree_to_1e6() {
    for name in ["nasal_phantom", "trident"] {
        if let Some(run) = cross_check_scene(name) {
            assert_scene_agreement(&run);
        }
    }
}

/// The same cases against the backend on pre-scaled data ([`scaled_backend`], the fix
/// suggested in docs/qp-crosscheck.md).
///
/// KNOWN FAILURE: 198 of 10,600 cases, of the reference solve's kinds (`x` misses on
/// KKT-constructed problems, slightly infeasible problems not certified); every
/// feasible problem is solved, with objective gaps ≤ 3e-10. Run with `--ignored`.
#[test]
#[ignore = "known Clarabel accuracy limits, see docs/qp-crosscheck.md"]
fn random_problems_dense_vs_scaled_backend() {
    let run = run_random_cross_check();
    for f in &run.scaled {
        println!("FAIL {f}");
    }
    assert!(
        run.scaled.is_empty(),
        "{} pre-scaled backend failures",
        run.scaled.len()
    );
}
