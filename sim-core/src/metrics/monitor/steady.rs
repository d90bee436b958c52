//! The verdict `mil_std_704f_steady_state` (MODEL.md §8).

use super::margin::Margins;
use crate::limits::Limits;
use crate::metrics::{Schedule, VERDICT_MARGIN_UNITS, VERDICT_NAMES, Verdict};

/// Judges `mil_std_704f_steady_state`: the mean frequency over each whole window
/// [k, k + 1) s inside the steady-state band (scaled to f_ref); a partial last window is
/// dropped, and windows that contain a disturbance or any part of a PID cut-out are
/// skipped.
#[derive(Debug, Clone)]
pub(super) struct SteadyState {
    /// The band, scaled to f_ref.
    low_hz: f64,
    high_hz: f64,
    /// The windows' first steps, and the step after the last window.
    boundaries: Vec<u64>,
    skipped: Vec<bool>,
    /// The window the step loop is in, and whether it is open (not past the last).
    window: usize,
    in_window: bool,
    sum: f64,
    count: u64,
    margins: Margins,
}

impl SteadyState {
    pub(super) fn new(limits: &Limits, schedule: &Schedule, scale: f64) -> SteadyState {
        let h = schedule.step_s;
        let duration = schedule.total_steps as f64 * h;
        let band = &limits.mil_std_704f_steady_state;
        let window_s = band.window_s.value;
        // Whole windows only: a partial last window is dropped.
        let windows = ((duration + 1e-9) / window_s).floor() as usize;
        let boundaries: Vec<u64> = (0..=windows)
            .map(|k| (k as f64 * window_s / h).round() as u64)
            .collect();
        let skipped = (0..windows)
            .map(|k| {
                let (a, b) = (boundaries[k], boundaries[k + 1]);
                // The window that contains the disturbance's time (not its first step,
                // which may be the next window's); a time on a boundary opens the window.
                let disturbed = schedule
                    .disturbances
                    .iter()
                    .any(|(_, t_d, _)| ((t_d / window_s) + 1e-9).floor() as usize == k);
                let cut_out = schedule.cutouts.iter().any(|&(s, e)| s < b && e > a);
                disturbed || cut_out
            })
            .collect();
        SteadyState {
            low_hz: band.low_hz.value * scale,
            high_hz: band.high_hz.value * scale,
            boundaries,
            skipped,
            window: 0,
            // The phase is worked out at the first step.
            in_window: false,
            sum: 0.0,
            count: 0,
            margins: Margins::new(),
        }
    }

    /// Step n's frequency.
    #[inline(always)]
    pub(super) fn observe(&mut self, frequency: f64) {
        if self.in_window {
            self.sum += frequency;
        }
    }

    /// Counts the steps of the phase that ends.
    pub(super) fn end_phase(&mut self, steps: u64) {
        if self.in_window {
            self.count += steps;
        }
    }

    /// Starts a phase at step n, closing the window that ends there; gives the step at
    /// which the open window ends.
    pub(super) fn start_phase(&mut self, n: u64) -> Option<u64> {
        if self.window + 1 < self.boundaries.len() && n >= self.boundaries[self.window + 1] {
            self.close_window();
        }
        self.in_window = self.window + 1 < self.boundaries.len();
        self.in_window.then(|| self.boundaries[self.window + 1])
    }

    fn close_window(&mut self) {
        let k = self.window;
        if !self.skipped[k] && self.count > 0 {
            let mean = self.sum / self.count as f64;
            let margin = (mean - self.low_hz).min(self.high_hz - mean);
            self.margins.check(margin, self.boundaries[k]);
            // Counts windows, not steps.
            self.margins.checked += 1;
        }
        self.window += 1;
        self.sum = 0.0;
        self.count = 0;
    }

    pub(super) fn finish(&self, limits: &Limits, step_s: f64) -> Verdict {
        let band = &limits.mil_std_704f_steady_state;
        self.margins.verdict(
            step_s,
            VERDICT_NAMES[1],
            VERDICT_MARGIN_UNITS[1],
            self.margins.checked as f64 * band.window_s.value,
            &band.description,
        )
    }
}
