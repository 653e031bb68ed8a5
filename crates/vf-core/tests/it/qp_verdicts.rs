//! Verdicts of the dense QP solver on near-degenerate problems, against the
//! independent oracles of `qp_oracle` (a feasibility-margin LP solved by Clarabel, the
//! contract's row check and the KKT conditions, all written without the solver's
//! code).
//!
//! Every problem is solved cold and warm-started (from the previous problem of the same
//! class, as the controller does). Each answer must be right:
//!
//! * `Ok`: the point meets the contract (every row within `ACCEPT` tolerances) and the
//!   KKT conditions hold to `1e-8` (a convex QP: optimal);
//! * `Infeasible`: the oracle finds no margin `≥ VERDICT_BAND σ` within the box
//!   `|y − y_u| ≤ R σ / n`, which the contract's ball contains;
//! * anything else (`Numerical`, `MaxIterations`) is a failure unless the oracle puts the
//!   problem inside the band (`|margin| < VERDICT_BAND σ`).
//!
//! The classes are the shapes that broke the first version in closed loop: nearly
//! parallel rows with margins on both sides of zero, right-hand sides at the
//! controller's scale (1e-6), and the tip-direction row against a nearly opposite
//! boundary row with the slack held at zero (margins from 1e-12 to 1e-3 of the step).
//! The captured closed-loop QPs are checked the same way in `soak`.

use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vf_core::qp::dense::{ACCEPT, DISTANCE_LIMIT};
use vf_core::qp::{DenseQpSolver, QpError, QpProblem, QpSolution, QpSolver};

use crate::qp_oracle::{self, VERDICT_BAND};

type Rng = ChaCha8Rng;

/// KKT tolerance of an `Ok` answer (relative to the terms; see `qp_oracle`).
const KKT_TOL: f64 = 1e-8;

/// What one answer was, judged by the oracles.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Judged {
    /// `Ok`, contract and KKT hold.
    Solved,
    /// `Infeasible`, the oracle agrees (margin ≤ −band) or the problem is borderline.
    Infeasible,
    /// A verdict the oracle puts inside the band (either is accepted).
    Borderline,
}

/// Tally of judged answers.
#[derive(Debug, Default)]
pub struct Tally {
    pub solved: usize,
    pub infeasible: usize,
    pub borderline: usize,
    pub wrong: Vec<String>,
    pub worst_contract: f64,
    pub worst_kkt: f64,
}

impl Tally {
    pub fn add(&mut self, judged: Result<Judged, String>) {
        match judged {
            Ok(Judged::Solved) => self.solved += 1,
            Ok(Judged::Infeasible) => self.infeasible += 1,
            Ok(Judged::Borderline) => self.borderline += 1,
            Err(why) => self.wrong.push(why),
        }
    }

    pub fn total(&self) -> usize {
        self.solved + self.infeasible + self.borderline + self.wrong.len()
    }

    pub fn print(&self, name: &str) {
        println!(
            "{name}: {} answers: {} solved (worst contract {:.2} of ACCEPT, worst KKT {:.1e}), \
             {} infeasible (oracle agrees), {} borderline, {} wrong",
            self.total(),
            self.solved,
            self.worst_contract / ACCEPT,
            self.worst_kkt,
            self.infeasible,
            self.borderline,
            self.wrong.len()
        );
        for w in self.wrong.iter().take(10) {
            println!("  WRONG: {w}");
        }
    }

    pub fn assert_none_wrong(&self, name: &str) {
        assert!(
            self.wrong.is_empty(),
            "{name}: {} wrong answers, first: {}",
            self.wrong.len(),
            self.wrong[0]
        );
    }
}

/// Judges one dense answer against the oracles; `tally` keeps the worst figures.
pub fn judge(
    p: &QpProblem,
    answer: &Result<(), QpError>,
    sol: &QpSolution,
    tally: &mut Tally,
    what: &str,
) -> Result<Judged, String> {
    let s = qp_oracle::scaled(p);
    // The verdict the oracle supports: feasible with a margin inside the box (which the
    // contract's ball contains), infeasible with a margin even without a box, or in
    // between (borderline: within the band, or feasible only far outside the box).
    let oracle = || -> Result<Verdict, String> {
        let free = qp_oracle::feasibility_margin(&s, None)
            .ok_or_else(|| format!("{what}: the oracle LP (no box) did not solve"))?;
        if free <= -VERDICT_BAND {
            return Ok(Verdict::Infeasible(free));
        }
        let boxed = qp_oracle::feasibility_margin(&s, Some(DISTANCE_LIMIT / p.n as f64))
            .ok_or_else(|| format!("{what}: the oracle LP (box) did not solve"))?;
        if boxed >= VERDICT_BAND {
            Ok(Verdict::Feasible(boxed))
        } else {
            Ok(Verdict::Borderline(free, boxed))
        }
    };
    match answer {
        Ok(()) => {
            let c = qp_oracle::contract_violation(&s, sol.x.as_slice());
            let k = qp_oracle::kkt_residual(p, sol);
            tally.worst_contract = tally.worst_contract.max(c);
            tally.worst_kkt = tally.worst_kkt.max(k);
            if c > ACCEPT {
                return Err(format!(
                    "{what}: Ok, but a row misses the contract by {c:.3e} tolerances"
                ));
            }
            if k > KKT_TOL {
                return Err(format!("{what}: Ok, but the KKT residual is {k:.3e}"));
            }
            Ok(Judged::Solved)
        }
        Err(QpError::Infeasible) => match oracle()? {
            Verdict::Feasible(t) => Err(format!(
                "{what}: Infeasible, but the oracle meets every row with margin {t:.3e} σ"
            )),
            Verdict::Borderline(..) => Ok(Judged::Borderline),
            Verdict::Infeasible(_) => Ok(Judged::Infeasible),
        },
        Err(e) => match oracle()? {
            Verdict::Borderline(..) => Ok(Judged::Borderline),
            v => Err(format!("{what}: {e:?} (oracle: {v:?})")),
        },
    }
}

/// The oracle's verdict with its margins (units of `σ`; printed in the failure
/// messages).
#[derive(Debug)]
#[allow(dead_code)]
enum Verdict {
    Feasible(f64),
    Infeasible(f64),
    /// Margins without and with the box.
    Borderline(f64, f64),
}

/// Solves `p` cold and with `warm` (kept between calls) and judges both answers.
pub fn check_both(p: &QpProblem, warm: &mut DenseQpSolver, tally: &mut Tally, what: &str) {
    let mut sol = QpSolution::default();
    let mut cold = DenseQpSolver::new(p.n, p.m);
    let rc = cold.solve(p, &mut sol);
    let j = judge(p, &rc, &sol, tally, &format!("{what} cold"));
    tally.add(j);
    let rw = warm.solve(p, &mut sol);
    let j = judge(p, &rw, &sol, tally, &format!("{what} warm"));
    tally.add(j);
}

// ---------------------------------------------------------------------------------
// The regression case.

fn fixture() -> (QpProblem, Vec<u16>) {
    let path =
        crate::repo_root().join("crates/vf-core/tests/fixtures/qp/trident_retry_infeasible.json");
    let text = std::fs::read_to_string(&path).expect("read the QP fixture");
    let v: serde_json::Value = serde_json::from_str(&text).expect("parse the QP fixture");
    let n = v["n"].as_u64().unwrap() as usize;
    let m = v["m"].as_u64().unwrap() as usize;
    let num = |x: &serde_json::Value| x.as_f64().unwrap();
    let mut p = QpProblem::new(n);
    for i in 0..n {
        p.g[i] = num(&v["g"][i]);
        for j in 0..n {
            p.h[(i, j)] = num(&v["h"][i][j]);
        }
    }
    for i in 0..m {
        let row: Vec<f64> = (0..n).map(|j| num(&v["a"][i][j])).collect();
        p.push_row(&row, num(&v["b"][i])).unwrap();
    }
    let warm = v["warm"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_u64().unwrap() as u16)
        .collect();
    (p, warm)
}

/// The captured TRIDENT problem on which the first version, warm-started, returned `Ok`
/// with a point `1e11` outside a joint bound (`docs/qp.md`): now `Infeasible`, warm and
/// cold, as the oracle says.
#[test]
fn captured_infeasible_problem_is_infeasible_warm_and_cold() {
    let (p, warm_rows) = fixture();
    let s = qp_oracle::scaled(&p);
    let margin = qp_oracle::feasibility_margin(&s, None).expect("oracle LP solves");
    println!("oracle margin without a box: {margin:.3e} σ");
    assert!(
        margin < -VERDICT_BAND,
        "the fixture is infeasible: {margin}"
    );
    let mut sol = QpSolution::default();
    let mut cold = DenseQpSolver::new(p.n, p.m);
    assert_eq!(cold.solve(&p, &mut sol), Err(QpError::Infeasible));
    let mut warm = DenseQpSolver::new(p.n, p.m);
    warm.set_warm_start_rows(&warm_rows);
    assert_eq!(warm.solve(&p, &mut sol), Err(QpError::Infeasible));
    // Every warm start drawn from its rows gives the same verdict.
    let mut rng = Rng::seed_from_u64(7);
    for _ in 0..500 {
        let k = rng.random_range(0..=p.n);
        let rows: Vec<u16> = (0..k).map(|_| rng.random_range(0..p.m as u16)).collect();
        warm.set_warm_start_rows(&rows);
        assert_eq!(
            warm.solve(&p, &mut sol),
            Err(QpError::Infeasible),
            "warm {rows:?}"
        );
    }
    // With the slack freed (the controller's second attempt) it solves.
    let mut relaxed = p.clone();
    relaxed.b[25] = -1.0;
    let r = cold.solve(&relaxed, &mut sol);
    let mut t = Tally::default();
    t.add(judge(&relaxed, &r, &sol, &mut Tally::default(), "relaxed"));
    assert_eq!(t.solved, 1, "{t:?}");
}

// ---------------------------------------------------------------------------------
// Generated near-degenerate problems.

fn gauss(rng: &mut Rng) -> f64 {
    let u1: f64 = rng.random_range(1e-12..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn log_uniform(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    10f64.powf(rng.random_range(lo..hi))
}

fn unit(rng: &mut Rng, n: usize) -> DVector<f64> {
    loop {
        let v = DVector::from_fn(n, |_, _| gauss(rng));
        if v.norm() > 1e-3 {
            return v.normalize();
        }
    }
}

/// `H = Q diag(λ) Qᵀ` with `λ` log-spread over `[λ₀, λ₀ κ]`, then a diagonal scaling
/// of the variables by `10^U(−2, 2)` (metres against radians).
fn hessian(rng: &mut Rng, n: usize, kappa: f64) -> DMatrix<f64> {
    let q = DMatrix::from_fn(n, n, |_, _| gauss(rng)).qr().q();
    let lam = DVector::from_fn(n, |i, _| {
        let e = if i == 0 {
            0.0
        } else {
            rng.random_range(0.0..1.0)
        };
        kappa.powf(e)
    });
    let dsc = DVector::from_fn(n, |_, _| log_uniform(rng, -2.0, 2.0));
    let h = &q * DMatrix::from_diagonal(&lam) * q.transpose();
    let h = DMatrix::from_fn(n, n, |i, j| h[(i, j)] * dsc[i] * dsc[j]);
    (&h + h.transpose()) * 0.5
}

fn problem(h: &DMatrix<f64>, g: &DVector<f64>, rows: &[(DVector<f64>, f64)]) -> QpProblem {
    let n = g.len();
    let mut p = QpProblem::new(n);
    for i in 0..n {
        p.g[i] = g[i];
        for j in 0..n {
            p.h[(i, j)] = h[(i, j)];
        }
    }
    for (a, b) in rows {
        p.push_row(a.as_slice(), *b).expect("room");
    }
    p
}

/// Random rows through or around `x0` (a third tight), each scaled by `10^U(−2, 2)`.
fn rows_feasible_at(
    rng: &mut Rng,
    x0: &DVector<f64>,
    count: usize,
    scale: f64,
) -> Vec<(DVector<f64>, f64)> {
    let n = x0.len();
    (0..count)
        .map(|_| {
            let a = unit(rng, n) * log_uniform(rng, -2.0, 2.0);
            let gap = if rng.random_range(0..3) == 0 {
                0.0
            } else {
                rng.random_range(0.0..1.0) * scale * a.norm()
            };
            let b = a.dot(x0) - gap;
            (a, b)
        })
        .collect()
}

#[derive(Clone, Copy, Debug)]
enum Class {
    /// A row and a nearly opposite one (angle 1e-14..1e-4 from antiparallel), their
    /// strip's width from −1 to +1 of the scale (log-uniform from 1e-12, both signs), among rows
    /// feasible at an interior point.
    NearParallelPair,
    /// The controller's scale: steps of 1e-6..1e-4, right-hand sides at 1e-6, many rows
    /// tight at the reference point, duplicates and near-duplicates.
    MicroScale,
    /// The controller's first attempt: `(dq, s)` with the tip row `t·dq + s ≥ c`,
    /// `s ≥ 0`, `−s ≥ 0`, a boundary row nearly opposite to `t` that caps `t·dq` at
    /// `c (1 + γ)`, `γ = ±10^U(−12, −1)`, and box rows on `dq`.
    SlackNearZero,
}

fn generate(class: Class, rng: &mut Rng) -> QpProblem {
    let n = rng.random_range(2..=8usize);
    match class {
        Class::NearParallelPair => {
            let scale = if rng.random_range(0..2) == 0 {
                1.0
            } else {
                1e-5
            };
            let kappa = log_uniform(rng, 0.0, 6.0);
            let h = hessian(rng, n, kappa);
            let x0 = DVector::from_fn(n, |_, _| gauss(rng) * scale);
            let count = rng.random_range(0..12);
            let mut rows = rows_feasible_at(rng, &x0, count, scale);
            let a = unit(rng, n);
            let tilt = log_uniform(rng, -14.0, -4.0);
            let a2 = (-&a + unit(rng, n) * tilt).normalize();
            let width = rng.random_range(-1.0..1.0) * log_uniform(rng, -12.0, 0.0) * scale;
            // a·x ≥ a·x0 and a2·x ≥ −a·x0 + width: the strip is empty for width > 0
            // (up to the tilt's reach).
            let c = rng.random_range(0.1..10.0);
            rows.push((&a * c, a.dot(&x0) * c));
            rows.push((&a2 * c, (-a.dot(&x0) + width) * c));
            let g = -(&h * DVector::from_fn(n, |_, _| gauss(rng) * scale * 3.0));
            problem(&h, &g, &rows)
        }
        Class::MicroScale => {
            let scale = log_uniform(rng, -6.0, -4.0);
            let kappa = log_uniform(rng, 0.0, 8.0);
            let h = hessian(rng, n, kappa);
            let x0 = DVector::from_fn(n, |_, _| gauss(rng) * scale);
            let count = rng.random_range(4..30);
            let mut rows = rows_feasible_at(rng, &x0, count, scale);
            let k = rows.len();
            for _ in 0..rng.random_range(0..6) {
                let (a, b) = rows[rng.random_range(0..k)].clone();
                let f = log_uniform(rng, -2.0, 2.0);
                let e = unit(rng, n) * log_uniform(rng, -15.0, -9.0) * a.norm();
                rows.push(((&a + e) * f, b * f));
            }
            let g = -(&h * DVector::from_fn(n, |_, _| gauss(rng) * scale * 5.0));
            problem(&h, &g, &rows)
        }
        Class::SlackNearZero => {
            let k = n.max(3) - 1; // dq entries, then the slack
            let nv = k + 1;
            let step = log_uniform(rng, -6.0, -4.0);
            let jac = DMatrix::from_fn(3, k, |_, _| gauss(rng));
            let w_joints = 0.01;
            let mut h = DMatrix::zeros(nv, nv);
            h.view_mut((0, 0), (k, k)).copy_from(
                &(jac.transpose() * &jac + DMatrix::identity(k, k) * w_joints * w_joints),
            );
            h[(k, k)] = 1e4;
            let dir = unit(rng, 3);
            let t = jac.transpose() * &dir;
            let mut g = DVector::zeros(nv);
            g.rows_mut(0, k)
                .copy_from(&(-(jac.transpose() * &dir) * step));
            g[k] = 1.0;
            let c = 0.99 * step;
            let mut rows = Vec::new();
            let mut tip = DVector::zeros(nv);
            tip.rows_mut(0, k).copy_from(&t);
            tip[k] = 1.0;
            rows.push((tip, c));
            let gamma = if rng.random_range(0..2) == 0 {
                1.0
            } else {
                -1.0
            } * log_uniform(rng, -12.0, -1.0);
            let tn = t.norm();
            let tilt = log_uniform(rng, -14.0, -6.0);
            let mut v = DVector::zeros(nv);
            let vd = (-&t / tn + unit(rng, k) * tilt).normalize();
            v.rows_mut(0, k).copy_from(&vd);
            // v·dq ≥ −c (1 + γ) / |t| caps t·dq near c (1 + γ): γ < 0 is infeasible.
            rows.push((v, -c * (1.0 + gamma) / tn));
            for j in 0..k {
                let mut e = DVector::zeros(nv);
                e[j] = 1.0;
                rows.push((e.clone(), -step * 20.0));
                rows.push((-e, -step * 20.0));
            }
            let mut s_lo = DVector::zeros(nv);
            s_lo[k] = 1.0;
            rows.push((s_lo.clone(), 0.0));
            rows.push((-s_lo, 0.0));
            problem(&h, &g, &rows)
        }
    }
}

fn run_class(class: Class, count: usize, seed: u64) -> Tally {
    let mut rng = Rng::seed_from_u64(seed);
    let mut warm = DenseQpSolver::new(vf_core::qp::MAX_QP_VARS, vf_core::qp::MAX_QP_ROWS);
    let mut tally = Tally::default();
    for i in 0..count {
        let p = generate(class, &mut rng);
        check_both(
            &p,
            &mut warm,
            &mut tally,
            &format!("{class:?} #{i} (seed {seed})"),
        );
    }
    tally.print(&format!("{class:?}"));
    tally
}

/// 3 x 16,000 generated near-degenerate problems, each solved cold and warm (with the
/// 55,000 closed-loop problems of `soak::soak_50k`, over 100,000 problems).
#[test]
fn near_degenerate_problems_get_the_oracles_verdict() {
    let mut any_wrong = Vec::new();
    let mut counts = Vec::new();
    for (k, class) in [
        Class::NearParallelPair,
        Class::MicroScale,
        Class::SlackNearZero,
    ]
    .into_iter()
    .enumerate()
    {
        let t = run_class(class, 16_000, 0x0DE6_0000 + k as u64);
        counts.push((class, t.solved, t.infeasible));
        any_wrong.extend(t.wrong);
    }
    // The generators really produce both verdicts where they claim to.
    for (class, solved, infeasible) in counts {
        match class {
            Class::NearParallelPair | Class::SlackNearZero => {
                assert!(
                    solved > 16_000 && infeasible > 2_400,
                    "{class:?}: {solved} {infeasible}"
                );
            }
            Class::MicroScale => assert!(solved > 28_000, "{class:?}: {solved}"),
        }
    }
    let all = Tally {
        wrong: any_wrong,
        ..Tally::default()
    };
    all.assert_none_wrong("near-degenerate problems");
}
