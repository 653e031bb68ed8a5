//! Hand-derived unit tests of the dense solver.
use super::*;

fn problem(n: usize, h_diag: &[f64], g: &[f64]) -> QpProblem {
    let mut p = QpProblem::new(n);
    for i in 0..n {
        p.h[(i, i)] = h_diag[i];
        p.g[i] = g[i];
    }
    p
}

fn solve(p: &QpProblem) -> Result<QpSolution, QpError> {
    let mut s = DenseQpSolver::new(MAX_QP_VARS, MAX_QP_ROWS);
    let mut sol = QpSolution::default();
    s.solve(p, &mut sol).map(|()| sol)
}

#[test]
fn one_dimensional_bounds_by_hand() {
    // min ½x² − 2x: unconstrained x = 2.
    let mut p = problem(1, &[1.0], &[-2.0]);
    let sol = solve(&p).unwrap();
    assert!((sol.x[0] - 2.0).abs() < 1e-15 && sol.active_count == 0);
    // x ≥ 3: x = 3, stationarity 3 − 2 − λ = 0 -> λ = 1.
    p.push_row(&[1.0], 3.0);
    let sol = solve(&p).unwrap();
    assert!((sol.x[0] - 3.0).abs() < 1e-15);
    assert_eq!((sol.active_count, sol.active[0]), (1, 0));
    assert!((sol.multipliers[0] - 1.0).abs() < 1e-15);
    assert!((sol.objective - (4.5 - 6.0)).abs() < 1e-15);
    // x ≤ 1 instead (−x ≥ −1): x = 1, 1 − 2 + λ = 0 -> λ = 1.
    p.clear_rows();
    p.push_row(&[-1.0], -1.0);
    let sol = solve(&p).unwrap();
    assert!((sol.x[0] - 1.0).abs() < 1e-15);
    assert!((sol.multipliers[0] - 1.0).abs() < 1e-15);
}

#[test]
fn two_rows_active_at_a_corner_by_hand() {
    // min ½|x|² − 3x₀ − 3x₁ s.t. x₀ ≤ 1, x₁ ≤ 2, x₀ + x₁ ≥ 0: corner (1, 2),
    // λ = (3 − 1, 3 − 2) = (2, 1) on the two upper bounds.
    let mut p = problem(2, &[1.0, 1.0], &[-3.0, -3.0]);
    p.push_row(&[1.0, 1.0], 0.0);
    p.push_row(&[-1.0, 0.0], -1.0);
    p.push_row(&[0.0, -1.0], -2.0);
    let sol = solve(&p).unwrap();
    assert!((sol.x[0] - 1.0).abs() < 1e-14 && (sol.x[1] - 2.0).abs() < 1e-14);
    assert_eq!(sol.active_count, 2);
    for j in 0..2 {
        let want = if sol.active[j] == 1 { 2.0 } else { 1.0 };
        assert!(sol.active[j] == 1 || sol.active[j] == 2);
        assert!((sol.multipliers[j] - want).abs() < 1e-14);
    }
}

#[test]
fn asymmetric_h_is_read_by_its_symmetric_part() {
    // H = [[2, 1], [-1, 2]] has symmetric part 2 I; min x² + y² − 2x -> (1, 0).
    let mut p = problem(2, &[2.0, 2.0], &[-2.0, 0.0]);
    p.h[(0, 1)] = 1.0;
    p.h[(1, 0)] = -1.0;
    let sol = solve(&p).unwrap();
    assert!((sol.x[0] - 1.0).abs() < 1e-15 && sol.x[1].abs() < 1e-15);
}

#[test]
fn contradicting_rows_are_infeasible() {
    // x₀ ≥ 1 and −x₀ ≥ 0.
    let mut p = problem(2, &[1.0, 1.0], &[0.0, 0.0]);
    p.push_row(&[1.0, 0.0], 1.0);
    p.push_row(&[-1.0, 0.0], 0.0);
    assert_eq!(solve(&p).unwrap_err(), QpError::Infeasible);
    // A zero row with b > 0 is infeasible, with b ≤ 0 it is no constraint.
    let mut p = problem(2, &[1.0, 1.0], &[-1.0, 0.0]);
    p.push_row(&[0.0, 0.0], 0.0);
    p.push_row(&[0.0, 0.0], -1.0);
    let sol = solve(&p).unwrap();
    assert!((sol.x[0] - 1.0).abs() < 1e-15 && sol.active_count == 0);
    p.push_row(&[0.0, 0.0], 1e-300);
    assert_eq!(solve(&p).unwrap_err(), QpError::Infeasible);
}

#[test]
fn zero_variables() {
    let mut p = problem(1, &[1.0], &[0.0]);
    p.n = 0;
    p.push_row(&[], -1.0);
    assert!(solve(&p).unwrap().active_count == 0);
    p.push_row(&[], 1.0);
    assert_eq!(solve(&p).unwrap_err(), QpError::Infeasible);
}

#[test]
fn bad_data_gives_errors() {
    let base = problem(2, &[1.0, 1.0], &[0.0, 0.0]);
    for (i, j) in [(0, 0), (0, 1), (1, 0)] {
        let mut p = base.clone();
        p.h[(i, j)] = f64::NAN;
        assert_eq!(solve(&p).unwrap_err(), QpError::NonFinite);
    }
    let mut p = base.clone();
    p.g[1] = f64::INFINITY;
    assert_eq!(solve(&p).unwrap_err(), QpError::NonFinite);
    let mut p = base.clone();
    p.push_row(&[1.0, f64::NAN], 0.0);
    assert_eq!(solve(&p).unwrap_err(), QpError::NonFinite);
    let mut p = base.clone();
    p.push_row(&[1.0, 0.0], f64::NEG_INFINITY);
    assert_eq!(solve(&p).unwrap_err(), QpError::NonFinite);
    // Entries past n are not read.
    let mut p = base.clone();
    p.h[(2, 2)] = f64::NAN;
    p.push_row(&[1.0, 0.0], 0.0);
    p.a[0][2] = f64::NAN;
    assert!(solve(&p).is_ok());

    // Sizes.
    let mut p = base.clone();
    p.push_row(&[1.0, 0.0], 0.0);
    let mut small = DenseQpSolver::new(2, 0);
    let mut sol = QpSolution::default();
    assert_eq!(small.solve(&p, &mut sol), Err(QpError::TooLarge));
    let mut small = DenseQpSolver::new(1, 10);
    assert_eq!(small.solve(&p, &mut sol), Err(QpError::TooLarge));
    assert_eq!(
        DenseQpSolver::new(100, 10_000).capacity(),
        (MAX_QP_VARS, MAX_QP_ROWS)
    );
    let mut p = base.clone();
    p.n = MAX_QP_VARS + 1;
    assert_eq!(solve(&p).unwrap_err(), QpError::TooLarge);
    let mut p = base.clone();
    p.m = MAX_QP_ROWS + 1;
    assert_eq!(solve(&p).unwrap_err(), QpError::TooLarge);

    // Not positive definite: zero, negative, indefinite, singular.
    for (d, off) in [
        ([0.0, 1.0], 0.0),
        ([-1.0, 1.0], 0.0),
        ([1.0, 1.0], 2.0),
        ([1.0, 1.0], 1.0),
    ] {
        let mut p = problem(2, &d, &[0.0, 0.0]);
        p.h[(0, 1)] = off;
        p.h[(1, 0)] = off;
        assert_eq!(
            solve(&p).unwrap_err(),
            QpError::NotPositiveDefinite,
            "{d:?} {off}"
        );
    }
}

#[test]
fn singular_gauss_newton_hessian_without_joint_weight() {
    // H = JᵀJ for a 6 x 7 Jacobian (w_joints = 0): rank 6, singular.
    let mut p = QpProblem::new(7);
    let mut state = 12345u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let mut jac = [[0.0; 7]; 6];
    for row in jac.iter_mut() {
        for v in row.iter_mut() {
            *v = next();
        }
    }
    for i in 0..7 {
        for j in 0..7 {
            p.h[(i, j)] = (0..6).map(|k| jac[k][i] * jac[k][j]).sum();
        }
    }
    assert_eq!(solve(&p).unwrap_err(), QpError::NotPositiveDefinite);
    // With w_joints = 0.01 it is fine.
    for i in 0..7 {
        p.h[(i, i)] += 1e-4;
    }
    assert!(solve(&p).is_ok());
}

#[test]
fn iteration_limit() {
    let mut p = problem(2, &[1.0, 1.0], &[-3.0, -3.0]);
    p.push_row(&[-1.0, 0.0], -1.0);
    p.push_row(&[0.0, -1.0], -2.0);
    let mut s = DenseQpSolver::new(2, 2).with_iteration_limit(1);
    let mut sol = QpSolution::default();
    assert_eq!(s.solve(&p, &mut sol), Err(QpError::MaxIterations));
    let mut s = DenseQpSolver::new(2, 2).with_iteration_limit(2);
    assert_eq!(s.solve(&p, &mut sol), Ok(()));
    assert_eq!(sol.iterations, 2);
}

#[test]
fn warm_start_reuses_the_active_set() {
    let mut p = problem(2, &[1.0, 1.0], &[-3.0, -3.0]);
    p.push_row(&[-1.0, 0.0], -1.0);
    p.push_row(&[0.0, -1.0], -2.0);
    let mut s = DenseQpSolver::new(2, 2);
    let mut sol = QpSolution::default();
    s.solve(&p, &mut sol).unwrap();
    assert_eq!(s.warm_start_rows().len(), 2);
    p.g[0] = -3.1;
    s.solve(&p, &mut sol).unwrap();
    let st = s.last_stats();
    assert_eq!(
        (st.additions, st.warm_additions, st.removals, st.scans),
        (2, 2, 0, 1)
    );
    assert!((sol.x[0] - 1.0).abs() < 1e-15 && (sol.x[1] - 2.0).abs() < 1e-15);
    s.reset();
    assert!(s.warm_start_rows().is_empty());
    // Fewer rows than the remembered indices: those are skipped.
    p.m = 1;
    s.solve(&p, &mut sol).unwrap();
    assert_eq!(sol.active_count, 1);
}

#[test]
fn extreme_but_finite_data_does_not_panic() {
    let vals = [
        0.0,
        1e-300,
        -1e-300,
        1e300,
        -1e300,
        1.0,
        -1.0,
        f64::MAX,
        f64::MIN_POSITIVE,
    ];
    let mut s = DenseQpSolver::new(MAX_QP_VARS, MAX_QP_ROWS);
    let mut sol = QpSolution::default();
    for (k, &a) in vals.iter().enumerate() {
        for &b in &vals {
            let mut p = problem(3, &[a.abs().max(1e-300), 1.0, b.abs()], &[b, a, 1.0]);
            p.h[(0, 2)] = a;
            p.push_row(&[a, b, 1.0], b);
            p.push_row(&[b, a, -1.0], a);
            p.push_row(&[-a, -b, 0.0], vals[(k + 3) % vals.len()]);
            let r = s.solve(&p, &mut sol);
            if r.is_ok() {
                assert!(sol.x.iter().all(|v| v.is_finite()) && sol.objective.is_finite());
            }
        }
    }
}
