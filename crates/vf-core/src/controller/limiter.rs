//! Phase 7 of a step: what limited the motion, told truthfully.
//!
//! * A row's weight is its multiplier times its length in the variables scaled by
//!   `diag(H)^(-1/2)` (the dense solver's scaling): the multiplier of the same row
//!   normalised to unit length there, so a joint row (radians) and a boundary row
//!   (metres) compare on one scale.
//! * The tip direction counts as relaxed only when the strict problem was infeasible
//!   **and** the slack exceeds [`super::RELAXATION_TOLERANCE`] of the step. A slack below
//!   that (rounding, or a conflict of picometres) is reported as zero, and the limiter
//!   is the binding row.
//! * When it is relaxed, [`StepReport::binding`](super::StepReport::binding) names the
//!   constraint that forced it: the boundary or joint row with the largest weight in
//!   the strict problem's infeasibility certificate (dense backend), or else the most
//!   binding row of the relaxed solution. With neither, and a tip-direction row
//!   without a joint component, the kinematics forced it: [`Limiter::Singular`].

use super::Controller;
use super::types::{Limiter, MAX_FORCING, RowKind};

impl Controller {
    /// `|D aᵢ|₂` of row `i`, `D = diag(H)^(-1/2)`.
    fn scaled_length(&self, i: usize) -> f64 {
        let p = &self.problem;
        (0..p.n)
            .map(|j| {
                let v = p.a[i][j] / p.h[(j, j)].sqrt();
                v * v
            })
            .sum::<f64>()
            .sqrt()
    }

    /// The limiter a row of the problem stands for (`None` for the tip and slack rows).
    fn row_limiter(&self, i: usize) -> Option<Limiter> {
        match self.rows.kind[i] {
            RowKind::Boundary(idx) => {
                let pr = &self.report.pairs[idx as usize];
                Some(Limiter::Boundary {
                    mesh: pr.mesh,
                    capsule: pr.capsule,
                    clearance_m: pr.clearance_m,
                })
            }
            RowKind::JointLower(j) | RowKind::JointUpper(j) => Some(Limiter::Joint { joint: j }),
            _ => None,
        }
    }

    /// The boundary or joint row with the largest weight among the solution's active
    /// rows; marks the active pairs in the report.
    fn binding_of_solution(&mut self) -> Limiter {
        let mut best = (0.0, Limiter::None);
        for a in 0..self.solution.active_count {
            let k = usize::from(self.solution.active[a]);
            if let RowKind::Boundary(idx) = self.rows.kind[k] {
                self.report.pair_active[idx as usize] = true;
            }
            let weight = self.solution.multipliers[a] * self.scaled_length(k);
            if weight > best.0
                && let Some(l) = self.row_limiter(k)
            {
                best = (weight, l);
            }
        }
        best.1
    }

    /// The dense solver's last infeasibility certificate, its boundary and joint rows
    /// heaviest first, into the report (its weights are on the scaled rows already);
    /// returns the heaviest row.
    pub(super) fn record_forcing_rows(&mut self) -> Option<usize> {
        let (rows, weights) = self.dense.last_certificate();
        let mut picked = [(0usize, 0.0f64); MAX_FORCING];
        let mut k = 0;
        for (&r, &w) in rows.iter().zip(weights) {
            let r = usize::from(r);
            if k < MAX_FORCING && self.row_limiter(r).is_some() {
                picked[k] = (r, w);
                k += 1;
            }
        }
        picked[..k].sort_unstable_by(|a, b| b.1.total_cmp(&a.1));
        for (slot, &(r, _)) in self.report.forcing.iter_mut().zip(&picked[..k]) {
            *slot = self.rows.kind[r];
        }
        self.report.forcing_count = k;
        (k > 0).then_some(picked[0].0)
    }

    /// Fills the limiter, the binding constraint and the slack of the report.
    pub(super) fn report_limiter(&mut self, relaxed: bool, dp_norm: f64) {
        let n = self.n;
        let binding = self.binding_of_solution();
        let slack = self.solution.x[n];
        let used = relaxed && slack > super::RELAXATION_TOLERANCE * dp_norm;
        if !used {
            self.report.slack_m = 0.0;
            self.report.forcing_count = 0;
            self.report.binding = binding;
            self.report.limiter = binding;
            return;
        }
        self.report.slack_m = slack;
        let forced_by = self
            .relaxation_cause
            .and_then(|r| self.row_limiter(r))
            .unwrap_or(binding);
        self.report.binding = forced_by;
        self.report.limiter = if forced_by == Limiter::None && self.tip_row_is_singular() {
            Limiter::Singular
        } else {
            Limiter::TipDirectionRelaxed { slack_m: slack }
        };
    }

    /// Whether the tip-direction row (row 0) has no joint component: its scaled joint
    /// part is below `1e-9` of the slack's (which is `1 / w_s`).
    fn tip_row_is_singular(&self) -> bool {
        let p = &self.problem;
        let n = self.n;
        if self.rows.total == 0 || self.rows.kind[0] != RowKind::TipDirection {
            return false;
        }
        let joints: f64 = (0..n)
            .map(|j| {
                let v = p.a[0][j] / p.h[(j, j)].sqrt();
                v * v
            })
            .sum::<f64>()
            .sqrt();
        joints < 1e-9 / p.h[(n, n)].sqrt()
    }
}
