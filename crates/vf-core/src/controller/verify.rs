//! Phase 6 of a step (safety order 3): the solution against the linearised rows, then
//! against the true geometry at `q + dq`; the geometry retries; and, when those are
//! used up, the shortened step.

use super::problem::{boundary_rhs, required_axis_change};
use super::types::{HoldReason, MAX_STEP_PAIRS, RowKind};
use super::{Controller, MAX_RETRY_ROWS, STEP_HALVINGS};
use crate::Pose;
use crate::geometry::{ContactPair, find_pairs};
use crate::qp::MAX_QP_VARS;
use crate::robot::JointVector;
use crate::scene::Scene;

/// Relative tolerance of the linearised check (the solver's rows, in their units).
const LINEARISED_TOLERANCE: f64 = 1e-6;

/// What "never further in" allows for rounding, m: the pair search's distances at two
/// poses differ by rounding (1e-18..1e-15 m for robot-frame coordinates of 0.1 m) even
/// when the tool does not move toward the surface; 0.1 nm is far above that and, as a
/// ratchet, at most 0.1 mm per million steps inside a margin (each step also demands
/// motion out).
const ROUNDING_M: f64 = 1e-13;

/// The worst pair after a step, on the true geometry.
#[derive(Clone, Copy, Debug)]
pub(super) struct AfterStep {
    /// Smallest slack over the pairs, m (`+inf` with no pair).
    pub min_slack_m: f64,
    /// Its mesh.
    pub mesh: u16,
}

/// What the verification decided.
pub(super) enum Verified {
    /// Command `scale · dq`.
    Accept {
        /// 1, or the fraction of a shortened step.
        scale: f64,
    },
    /// Rows were added for the pairs the linearisation missed: solve again.
    Retry,
}

impl Controller {
    /// Every row of the problem holds at `x` to `1e-6` of its right-hand side (plus
    /// `1e-12`): a guard against a backend's inaccurate point.
    pub(super) fn check_linearised(&self) -> Result<(), HoldReason> {
        let (viol, worst) = self.problem.max_violation(&self.solution.x);
        if let Some(k) = worst {
            let scale = self.problem.b[k].abs().max(1e-9);
            if viol > LINEARISED_TOLERANCE * scale + 1e-12 {
                return Err(HoldReason::LinearisedViolation {
                    row: self.rows.kind[k],
                    amount: viol,
                });
            }
        }
        Ok(())
    }

    /// Forward kinematics and the pair search at `q + dq` (the check workspaces).
    pub(super) fn true_geometry_after(
        &mut self,
        scene: &Scene,
        q: &JointVector,
        dq: &JointVector,
    ) -> Result<AfterStep, HoldReason> {
        let q_new = q + dq;
        scene
            .robot
            .forward_kinematics(&mut self.kin_check, &q_new)
            .map_err(|_| HoldReason::Geometry)?;
        let pose_new = *self.kin_check.tool_pose();
        find_pairs(
            &scene.anatomy,
            &scene.tool,
            &scene.pairs,
            &pose_new,
            &mut self.pairs_check,
        )
        .map_err(super::pair_error)?;
        let mut after = AfterStep {
            min_slack_m: f64::INFINITY,
            mesh: 0,
        };
        for p in self.pairs_check.pairs() {
            if p.slack_m < after.min_slack_m {
                after = AfterStep {
                    min_slack_m: p.slack_m,
                    mesh: p.mesh,
                };
            }
        }
        Ok(after)
    }

    /// The verification of the solution `dq`: accepted if the true geometry allows it;
    /// otherwise (up to [`GEOMETRY_RETRIES`](super::GEOMETRY_RETRIES) times by default) the pairs inside their margin after
    /// the step are added as rows linearised at `q` and the problem is solved again;
    /// when the retries are used up, the largest `2^-k` of the step
    /// (`k ≤ STEP_HALVINGS`) that the true geometry allows is commanded.
    ///
    /// The true slack after the step may be as low as `−linearisation_tolerance` (the
    /// linearisation's second-order error), never lower; a tool that is already lower
    /// (a start inside the margin) may not go further in (beyond [`ROUNDING_M`]). So
    /// `−linearisation_tolerance` is a floor the slack cannot ratchet below. (Allowing
    /// the tolerance below `min(worst_before, 0)` on every step let the slack ratchet
    /// down by up to the tolerance per step, e.g. while the constraints chattered
    /// between two triangles of a crease. Demanding "never further in" exactly as soon
    /// as the slack was below zero held a tool 0.2 nm inside its margin that slid
    /// along a curved wall: its second-order loss exceeded the recovery asked.) Every
    /// shortened step meets the relaxed rows (never further out, never further in):
    /// they hold at `dq = 0` and at `dq`, hence at every fraction of it.
    pub(super) fn verify(
        &mut self,
        scene: &Scene,
        q: &JointVector,
        pose: &Pose,
        dq: &JointVector,
        worst_before_m: f64,
        retries: usize,
    ) -> Result<Verified, HoldReason> {
        self.check_linearised()?;
        let allowed = (worst_before_m - ROUNDING_M).min(-self.settings.linearisation_tolerance);
        let after = self.true_geometry_after(scene, q, dq)?;
        self.report.min_slack_after_m = after.min_slack_m;
        if after.min_slack_m >= allowed {
            return Ok(Verified::Accept { scale: 1.0 });
        }
        if retries < self.geometry_retries && self.add_retry_rows(scene, pose)? > 0 {
            return Ok(Verified::Retry);
        }
        let violation = HoldReason::TrueViolation {
            mesh: after.mesh,
            slack_m: after.min_slack_m,
        };
        let mut scale = 1.0;
        for _ in 0..STEP_HALVINGS {
            scale *= 0.5;
            let shorter = dq * scale;
            let a = self.true_geometry_after(scene, q, &shorter)?;
            if a.min_slack_m >= allowed {
                self.report.min_slack_after_m = a.min_slack_m;
                return Ok(Verified::Accept { scale });
            }
        }
        Err(violation)
    }

    /// Adds a row for every pair inside its margin after the step (the check
    /// workspace's pairs): a plane through its surface point, linearised at `q`.
    /// Returns how many were added.
    fn add_retry_rows(&mut self, scene: &Scene, pose: &Pose) -> Result<usize, HoldReason> {
        let robot = &scene.robot;
        let s = self.settings;
        let dt = 1.0 / s.rate_hz;
        let n = self.n;
        let nv = n + 1;
        let mut added = 0;
        let mut row = [0.0; MAX_QP_VARS];
        for k in 0..self.pairs_check.pairs().len() {
            let pc = self.pairs_check.pairs()[k];
            let count = self.report.pair_count;
            if pc.slack_m >= 0.0
                || count >= MAX_STEP_PAIRS
                || !self.has_room()
                || self.retry_rows >= MAX_RETRY_ROWS
            {
                continue;
            }
            let p_q = pose * pc.p_tool_tool;
            self.boundary_row(robot, &pc.normal_robot, &p_q, &mut row);
            let d_q = pc.normal_robot.dot(&(p_q - pc.p_surface_robot));
            let need = required_axis_change(&pc, s.boundary_eps, d_q);
            let (forced, relaxed) = boundary_rhs(need, s.recovery_speed * dt);
            self.push_constraint(&row[..nv], forced, relaxed, RowKind::Boundary(count as u16))?;
            let radius = pc.axis_distance_m - pc.clearance_m;
            let margin = pc.clearance_m - pc.slack_m;
            self.report.pairs[count] = ContactPair {
                p_tool_robot: p_q,
                axis_distance_m: d_q,
                clearance_m: d_q - radius,
                slack_m: d_q - radius - margin,
                ..pc
            };
            self.report.pair_active[count] = false;
            self.report.pair_count = count + 1;
            self.retry_rows += 1;
            added += 1;
        }
        Ok(added)
    }
}
