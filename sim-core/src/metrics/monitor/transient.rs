//! The verdict `mil_std_704_transient` (MODEL.md §8).

use super::margin::Margins;
use crate::limits::Limits;
use crate::metrics::{VERDICT_MARGIN_UNITS, VERDICT_NAMES, Verdict};
use crate::numerics::compare::smaller;

/// What the frequency is held to in the current phase.
#[derive(Debug, Clone, Copy)]
enum Bound {
    /// Within an envelope step after a disturbance: |f − f_ref| at most this many Hz.
    Envelope(f64),
    /// Past the envelope, or before any disturbance: the steady-state band.
    Band,
}

/// Judges `mil_std_704_transient`: the instantaneous frequency inside the envelope
/// restarted at each disturbance (±25 Hz for 1 s, ±20 Hz to 5 s, ±10 Hz to 10 s, scaled
/// to f_ref), then inside the band, which also holds before the first disturbance.
#[derive(Debug, Clone, Copy)]
pub(super) struct Transient {
    /// Limits scaled from their 400 Hz nominal to f_ref.
    scale: f64,
    band_low: f64,
    band_high: f64,
    bound: Bound,
    margins: Margins,
}

impl Transient {
    pub(super) fn new(limits: &Limits, scale: f64) -> Transient {
        let transient = &limits.mil_std_704_transient;
        Transient {
            scale,
            band_low: transient.after_low_hz.value * scale,
            band_high: transient.after_high_hz.value * scale,
            bound: Bound::Band,
            margins: Margins::new(),
        }
    }

    /// Step n's frequency and its error |f − f_ref|.
    #[inline(always)]
    pub(super) fn observe(&mut self, n: u64, frequency: f64, abs_error: f64) {
        let margin = match self.bound {
            Bound::Envelope(deviation) => deviation - abs_error,
            Bound::Band => smaller(frequency - self.band_low, self.band_high - frequency),
        };
        self.margins.check(margin, n);
    }

    /// Counts the steps of the phase that ends.
    pub(super) fn end_phase(&mut self, steps: u64) {
        self.margins.checked += steps;
    }

    /// Starts a phase `since_s` after the most recent disturbance (infinite before any);
    /// gives the time since at which it ends.
    pub(super) fn start_phase(&mut self, limits: &Limits, since_s: f64) -> Option<f64> {
        // The same rounding slack as the allowance's: a time since that computes to
        // 0.9999999999999999 s has reached 1 s.
        let step = limits
            .mil_std_704_transient
            .envelope
            .iter()
            .find(|e| since_s < e.until_s - 1e-9);
        self.bound = match step {
            Some(e) => Bound::Envelope(e.deviation_hz * self.scale),
            None => Bound::Band,
        };
        step.map(|e| e.until_s - 1e-9)
    }

    pub(super) fn finish(&self, limits: &Limits, step_s: f64) -> Verdict {
        self.margins.verdict(
            step_s,
            VERDICT_NAMES[2],
            VERDICT_MARGIN_UNITS[2],
            self.margins.checked as f64 * step_s,
            &limits.mil_std_704_transient.description,
        )
    }
}
