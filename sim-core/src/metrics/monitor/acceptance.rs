//! The verdict `csd_acceptance` (MODEL.md §8).

use super::margin::Margins;
use crate::limits::Limits;
use crate::metrics::{VERDICT_MARGIN_UNITS, VERDICT_NAMES, Verdict};
use crate::numerics::compare::larger;

/// Judges `csd_acceptance`: the output speed error within ±2 % of ω_ref at every instant
/// at least the settle allowance (6 s) after the most recent disturbance.
#[derive(Debug, Clone, Copy)]
pub(super) struct Acceptance {
    /// The allowance less the rounding slack of the phase's instants.
    allowance_s: f64,
    /// Whether the check applies in this phase (the allowance has passed).
    accepting: bool,
    /// The largest speed error over the accepting steps. The margin
    /// (band − error)/ω_ref·100 falls with the error, rounding included, so the worst
    /// margin is that of the largest error, computed once at the end; and a margin is
    /// negative exactly when the error exceeds the band.
    max_error: f64,
    margins: Margins,
}

impl Acceptance {
    pub(super) fn new(limits: &Limits) -> Acceptance {
        Acceptance {
            allowance_s: limits.csd_acceptance.settle_allowance_s.value - 1e-9,
            accepting: false,
            max_error: f64::NEG_INFINITY,
            margins: Margins::new(),
        }
    }

    /// Step n's speed error |ω_out − ω_ref| and whether it exceeds the band.
    #[inline(always)]
    pub(super) fn observe(&mut self, n: u64, speed_error: f64, violated: bool) {
        if self.accepting {
            self.max_error = larger(speed_error, self.max_error);
            if violated && self.margins.first_violation.is_none() {
                self.margins.first_violation = Some(n);
            }
        }
    }

    /// Counts the steps of the phase that ends.
    pub(super) fn end_phase(&mut self, steps: u64) {
        if self.accepting {
            self.margins.checked += steps;
        }
    }

    /// Starts a phase `since_s` after the most recent disturbance (infinite before any);
    /// gives the time since at which it ends.
    pub(super) fn start_phase(&mut self, since_s: f64) -> Option<f64> {
        self.accepting = since_s >= self.allowance_s;
        (!self.accepting).then_some(self.allowance_s)
    }

    /// The verdict, the band being `speed_band` rad/s around `omega_ref`.
    pub(super) fn finish(
        mut self,
        limits: &Limits,
        step_s: f64,
        speed_band: f64,
        omega_ref: f64,
    ) -> Verdict {
        self.margins.worst = (speed_band - self.max_error) / omega_ref * 100.0;
        self.margins.verdict(
            step_s,
            VERDICT_NAMES[0],
            VERDICT_MARGIN_UNITS[0],
            self.margins.checked as f64 * step_s,
            &limits.csd_acceptance.description,
        )
    }
}
