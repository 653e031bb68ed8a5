//! Phase 4 of a step: the QP of eq. (10)-(11) in `x = (dq, s)`, and the bookkeeping
//! that lets the three attempts of safety order 2 reuse it in place.
//!
//! Every row keeps two right-hand sides: the *forced* one (the paper's problem, with
//! the recovery demands: a tool inside its margin must move out, a joint outside its
//! limits must move back) and the *relaxed* one (never further out; `dq = 0` meets
//! it). The slack's upper bound `s ≤ 0` is always the last row, so the relaxed
//! attempts drop it by shortening the problem by one row.

use nalgebra::Vector3;

use super::types::{Attempt, HoldReason, RowKind};
use super::{Controller, MAX_RETRY_ROWS};
use crate::geometry::ContactPair;
use crate::qp::{MAX_QP_ROWS, MAX_QP_VARS, QpHessian, QpVector};
use crate::robot::{JointVector, RobotModel};

/// Per-row data of the step's QP (aligned with the problem's rows).
#[derive(Clone, Debug)]
pub(super) struct RowTable {
    /// What each row stands for.
    pub kind: [RowKind; MAX_QP_ROWS],
    /// The right-hand side with the recovery demands (attempts `Strict`, `SlackFree`).
    pub forced: [f64; MAX_QP_ROWS],
    /// The right-hand side without them (attempt `RecoveryRelaxed`).
    pub relaxed: [f64; MAX_QP_ROWS],
    /// Rows, including the slack's upper bound.
    pub total: usize,
    /// Rows whose forced and relaxed right-hand sides differ.
    pub recovery_rows: usize,
    /// The last row is the slack's upper bound `s ≤ 0`.
    pub slack_upper: bool,
}

impl RowTable {
    pub fn new() -> Self {
        Self {
            kind: [RowKind::SlackLower; MAX_QP_ROWS],
            forced: [0.0; MAX_QP_ROWS],
            relaxed: [0.0; MAX_QP_ROWS],
            total: 0,
            recovery_rows: 0,
            slack_upper: false,
        }
    }
}

/// The right-hand sides of a boundary row (eq. 7/8, the axis distance must change by
/// at least `need` to reach `r + margin + ε_b`): outside the margin both are `need`
/// (`≤ 0`); inside, the forced one moves out at most at the recovery speed and the
/// relaxed one only forbids moving further in.
pub(super) fn boundary_rhs(need: f64, recovery_step_m: f64) -> (f64, f64) {
    if need > 0.0 {
        (need.min(recovery_step_m), 0.0)
    } else {
        (need, need)
    }
}

/// The bounds `lo ≤ dqᵢ ≤ hi` of one joint (eq. 9 and the velocity limit `v = v_max Δt`)
/// as `(lo_forced, lo_relaxed, hi_forced, hi_relaxed)`. Inside its limits both are
/// `max(q_min − q, −v)` and `min(q_max − q, v)`. Outside, the forced bound moves it
/// back (at most `v` per step) and the relaxed one lets it stay; it never moves further
/// out.
pub(super) fn joint_bounds(lo_pos: f64, hi_pos: f64, v: f64) -> (f64, f64, f64, f64) {
    let lo = lo_pos.max(-v);
    let hi = hi_pos.min(v);
    if lo_pos > 0.0 {
        // Below the lower limit.
        let lo_f = lo_pos.min(v);
        (lo_f, 0.0, hi.max(lo_f), hi.max(0.0))
    } else if hi_pos < 0.0 {
        // Above the upper limit.
        let hi_f = hi_pos.max(-v);
        (lo.min(hi_f), lo.min(0.0), hi_f, 0.0)
    } else {
        (lo, lo, hi, hi)
    }
}

impl Controller {
    /// Builds the QP of this step: the objective (eq. 6, 8, 9 and the slack's
    /// penalty), the tip-direction row (eq. 5), one boundary row per pair (eq. 7), the
    /// joint rows (eq. 9) and the slack's bounds. Configured for [`Attempt::Strict`].
    pub(super) fn assemble(
        &mut self,
        robot: &RobotModel,
        q: &JointVector,
        dp: &Vector3<f64>,
        pair_count: usize,
    ) -> Result<(), HoldReason> {
        let n = self.n;
        let s = self.settings;
        let dt = 1.0 / s.rate_hz;
        robot.tip_jacobian(&self.kin, &mut self.jt);
        self.rows.total = 0;
        self.rows.recovery_rows = 0;
        self.rows.slack_upper = false;
        self.problem.clear_rows();
        self.objective(pair_count, robot, dp);

        let nv = n + 1;
        let mut row = [0.0; MAX_QP_VARS];
        // Tip direction, eq. (5)/(6), normalised by |ΔP_des|.
        let dp_norm = dp.norm();
        if dp_norm > 0.0 {
            let d = dp / dp_norm;
            for i in 0..n {
                row[i] = (0..3).map(|k| d[k] * self.jt[(k, i)]).sum();
            }
            row[n] = 1.0;
            let b = (1.0 - s.tip_direction_eps) * dp_norm;
            self.push_constraint(&row[..nv], b, b, RowKind::TipDirection)?;
        }
        // Boundary constraints, eq. (7)/(8).
        for idx in 0..pair_count {
            let pair = self.report.pairs[idx];
            self.boundary_row(robot, &pair.normal_robot, &pair.p_tool_robot, &mut row);
            let need = required_axis_change(&pair, s.boundary_eps, pair.axis_distance_m);
            let (forced, relaxed) = boundary_rhs(need, s.recovery_speed * dt);
            self.push_constraint(&row[..nv], forced, relaxed, RowKind::Boundary(idx as u16))?;
        }
        // Joint position and velocity limits, eq. (9).
        for i in 0..n {
            let v = robot.velocity_limits()[i] * dt;
            let (lo_f, lo_r, hi_f, hi_r) = joint_bounds(
                robot.lower_limits()[i] - q[i],
                robot.upper_limits()[i] - q[i],
                v,
            );
            row[..nv].iter_mut().for_each(|x| *x = 0.0);
            row[i] = 1.0;
            self.push_constraint(&row[..nv], lo_f, lo_r, RowKind::JointLower(i as u16))?;
            row[i] = -1.0;
            self.push_constraint(&row[..nv], -hi_f, -hi_r, RowKind::JointUpper(i as u16))?;
            row[i] = 0.0;
        }
        // Slack bounds: s ≥ 0, and s ≤ 0 (last, dropped by the relaxed attempts).
        row[..nv].iter_mut().for_each(|x| *x = 0.0);
        row[n] = 1.0;
        self.push_constraint(&row[..nv], 0.0, 0.0, RowKind::SlackLower)?;
        row[n] = -1.0;
        self.push_constraint(&row[..nv], 0.0, 0.0, RowKind::SlackUpper)?;
        self.rows.slack_upper = true;
        self.configure(Attempt::Strict);
        Ok(())
    }

    /// `|W_tip (J_tip dq − ΔP_des)|² + Σ_k |w_k J_k dq|² + |w_joints dq|² + w_s² s² + ρ s`
    /// (the ½ of the QP's form absorbs the factor 2).
    fn objective(&mut self, pair_count: usize, robot: &RobotModel, dp: &Vector3<f64>) {
        let n = self.n;
        let s = self.settings;
        let p = &mut self.problem;
        p.h = QpHessian::zeros();
        p.g = QpVector::zeros();
        // Tip objective: rows 0..3 linear (weight w_tip), 3..6 angular.
        for r in 0..6 {
            let w = if r < 3 { s.w_tip } else { s.w_tip_angular };
            let target = if r < 3 { dp[r] } else { 0.0 };
            let w2 = w * w;
            for i in 0..n {
                let ji = self.jt[(r, i)];
                p.g[i] -= w2 * ji * target;
                for j in 0..n {
                    p.h[(i, j)] += w2 * ji * self.jt[(r, j)];
                }
            }
        }
        // Boundary-point motion, eq. (8).
        let wk2 = s.w_boundary * s.w_boundary;
        for idx in 0..pair_count {
            let point = self.report.pairs[idx].p_tool_robot;
            robot.point_jacobian(&self.kin, robot.tool_link(), &point, &mut self.jp);
            let p = &mut self.problem;
            for i in 0..n {
                for j in 0..n {
                    let jij: f64 = (0..3).map(|k| self.jp[(k, i)] * self.jp[(k, j)]).sum();
                    p.h[(i, j)] += wk2 * jij;
                }
            }
        }
        // Joint motion, eq. (9), and the slack's penalty.
        let p = &mut self.problem;
        for i in 0..n {
            p.h[(i, i)] += s.w_joints * s.w_joints;
        }
        p.h[(n, n)] = s.w_slack * s.w_slack;
        p.g[n] = s.slack_linear_penalty;
    }

    /// The row `n_bᵀ J_k dq` for the normal `nb` and the tool point `point` (robot
    /// frame, at `q`), into `row` (the slack's entry 0).
    pub(super) fn boundary_row(
        &mut self,
        robot: &RobotModel,
        nb: &Vector3<f64>,
        point: &nalgebra::Point3<f64>,
        row: &mut [f64; MAX_QP_VARS],
    ) {
        let n = self.n;
        robot.point_jacobian(&self.kin, robot.tool_link(), point, &mut self.jp);
        for i in 0..n {
            row[i] = (0..3).map(|k| nb[k] * self.jp[(k, i)]).sum();
        }
        row[n] = 0.0;
    }

    /// Appends a row with its two right-hand sides; the slack's upper bound stays last.
    /// A full problem is a [`HoldReason::SceneMismatch`] (the capacity is sized for the
    /// scene the controller was built for, so this cannot happen with it).
    pub(super) fn push_constraint(
        &mut self,
        a: &[f64],
        forced: f64,
        relaxed: f64,
        kind: RowKind,
    ) -> Result<usize, HoldReason> {
        let m = self.rows.total;
        if m >= self.m_max {
            return Err(HoldReason::SceneMismatch);
        }
        self.problem.m = m;
        let k = self
            .problem
            .push_row(a, forced)
            .ok_or(HoldReason::SceneMismatch)?;
        let t = &mut self.rows;
        t.kind[k] = kind;
        t.forced[k] = forced;
        t.relaxed[k] = relaxed;
        if forced != relaxed {
            t.recovery_rows += 1;
        }
        t.total = m + 1;
        if t.slack_upper {
            // Keep `s ≤ 0` last: swap it with the new row.
            let last = k - 1;
            self.problem.a.swap(last, k);
            self.problem.b.swap(last, k);
            t.kind.swap(last, k);
            t.forced.swap(last, k);
            t.relaxed.swap(last, k);
            return Ok(last);
        }
        Ok(k)
    }

    /// Sets the right-hand sides and the row count for `attempt`.
    pub(super) fn configure(&mut self, attempt: Attempt) {
        let t = &self.rows;
        let rhs = if attempt == Attempt::RecoveryRelaxed {
            &t.relaxed
        } else {
            &t.forced
        };
        self.problem.b[..t.total].copy_from_slice(&rhs[..t.total]);
        let drop_upper = attempt != Attempt::Strict && t.slack_upper;
        self.problem.m = t.total - usize::from(drop_upper);
    }

    /// Room for another row (the geometry retries add at most [`MAX_RETRY_ROWS`]).
    pub(super) fn has_room(&self) -> bool {
        self.rows.total < self.m_max
    }
}

/// The change of the axis distance a pair needs to reach `r + margin + ε_b`, from
/// `axis_distance_m` (its distance at `q`, robot frame, m).
pub(super) fn required_axis_change(
    pair: &ContactPair,
    boundary_eps: f64,
    axis_distance_m: f64,
) -> f64 {
    let radius = pair.axis_distance_m - pair.clearance_m;
    let margin = pair.clearance_m - pair.slack_m;
    radius + margin + boundary_eps - axis_distance_m
}

const _: () = assert!(MAX_RETRY_ROWS < MAX_QP_ROWS);
