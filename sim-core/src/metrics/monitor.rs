//! The per-step monitor: the phase machine that judges the verdicts and times the
//! disturbances' recoveries (MODEL.md §8), held to a plain reference judge by
//! `metrics/judges.rs`.

use super::{
    Disturbance, Energy, Metrics, Schedule, Stats, VERDICT_MARGIN_UNITS, VERDICT_NAMES, Verdict,
};
use crate::actuator::Servo;
use crate::limits::{Limits, limits};
use crate::numerics::compare::{larger, smaller};

/// Tracks the worst margin and the first violation of one verdict.
#[derive(Debug, Clone, Copy)]
struct Judge {
    worst: f64,
    /// The step of the first violation (its time is computed once, at the end).
    first_violation: Option<u64>,
    checked_steps: u64,
}

impl Judge {
    fn new() -> Judge {
        Judge {
            worst: f64::INFINITY,
            first_violation: None,
            checked_steps: 0,
        }
    }

    /// Judges one margin at step n (or at the window starting at step n).
    #[inline(always)]
    fn check(&mut self, margin: f64, n: u64) {
        self.checked_steps += 1;
        self.check_uncounted(margin, n);
    }

    /// [`Judge::check`] for the step loop, which counts the checked steps by phase.
    #[inline(always)]
    fn check_uncounted(&mut self, margin: f64, n: u64) {
        if margin < self.worst {
            self.worst = margin;
        }
        if margin < 0.0 && self.first_violation.is_none() {
            self.first_violation = Some(n);
        }
    }

    fn verdict(
        &self,
        step_s: f64,
        name: &str,
        unit: &str,
        checked_s: f64,
        description: &str,
    ) -> Verdict {
        Verdict {
            name: name.to_owned(),
            passed: self.first_violation.is_none(),
            first_violation_s: self.first_violation.map(|n| n as f64 * step_s),
            worst_margin: (self.checked_steps > 0).then_some(self.worst),
            margin_unit: unit.to_owned(),
            checked_s,
            description: description.to_owned(),
        }
    }
}

/// What the transient verdict holds the frequency to in the current phase.
#[derive(Debug, Clone, Copy)]
enum TransientBound {
    /// Within an envelope step after a disturbance: |f − f_ref| at most this many Hz.
    Envelope(f64),
    /// Past the envelope, or before any disturbance: the steady-state band.
    Band,
}

/// The per-step observer of the run that produces [`Metrics`], disturbances and verdicts.
///
/// Which disturbance is current, which verdicts apply, which window is open and with
/// which bounds change only at a few steps of the run, all known in advance. They are
/// worked out at those steps ([`Monitor::change_phase`]) and kept in fields, so the
/// common step is a compare against `next_change` and the running sums and extremes.
pub struct Monitor {
    step_s: f64,
    total_steps: u64,
    f_ref: f64,
    omega_ref: f64,
    servo: Servo,
    limits: &'static Limits,
    /// Limits scaled from their 400 Hz nominal to f_ref.
    scale: f64,
    speed_band: f64,
    /// The steady-state band after the transient envelope, scaled to f_ref.
    band_low: f64,
    band_high: f64,

    schedule: Schedule,
    next_disturbance: usize,
    current: Option<usize>,
    last_violation_step: Option<u64>,
    violated_now: bool,
    /// (settling time, settled) per closed disturbance; preallocated, so the step loop
    /// does not allocate.
    recoveries: Vec<(f64, bool)>,

    /// The first step at which the phase below may change, and the step it began.
    next_change: u64,
    phase_start: u64,
    /// Whether the stop and saturation times count this step (all but the last point).
    counting: bool,
    /// Whether the acceptance check applies (the settle allowance has passed).
    accepting: bool,
    /// The largest speed error over the accepting steps. The acceptance margin
    /// (band − error)/ω_ref·100 falls with the error, rounding included, so the worst
    /// margin is that of the largest error, computed once at the end; and a margin is
    /// negative exactly when the error exceeds the band, which is `violated_now`.
    accept_max_error: f64,
    transient_bound: TransientBound,
    /// Whether a steady-state window is open.
    in_window: bool,

    stop_steps: u64,
    saturated_steps: u64,
    /// The step since which the GCU's command has been beyond the stroke, if it is.
    saturated_since: Option<u64>,

    acceptance: Judge,
    transient: Judge,
    steady: Judge,
    steady_checked_windows: u64,
    window_boundaries: Vec<u64>,
    window_skipped: Vec<bool>,
    window: usize,
    window_sum: f64,
    window_count: u64,

    stored_start: f64,
}

impl Monitor {
    pub fn new(
        schedule: Schedule,
        f_ref: f64,
        omega_ref: f64,
        servo: Servo,
        stored_start: f64,
    ) -> Monitor {
        let limits = limits();
        let h = schedule.step_s;
        let duration = schedule.total_steps as f64 * h;
        let window_s = limits.mil_std_704f_steady_state.window_s.value;
        // Whole windows only: a partial last window is dropped.
        let windows = ((duration + 1e-9) / window_s).floor() as usize;
        let window_boundaries: Vec<u64> = (0..=windows)
            .map(|k| (k as f64 * window_s / h).round() as u64)
            .collect();
        let window_skipped = (0..windows)
            .map(|k| {
                let (a, b) = (window_boundaries[k], window_boundaries[k + 1]);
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
        let disturbance_count = schedule.disturbances.len();
        let scale = f_ref / limits.nominal_hz.value;
        let transient = &limits.mil_std_704_transient;
        Monitor {
            step_s: h,
            total_steps: schedule.total_steps,
            f_ref,
            omega_ref,
            servo,
            limits,
            scale,
            speed_band: limits.csd_acceptance.speed_tolerance_pct.value / 100.0 * omega_ref,
            band_low: transient.after_low_hz.value * scale,
            band_high: transient.after_high_hz.value * scale,
            schedule,
            next_disturbance: 0,
            current: None,
            last_violation_step: None,
            violated_now: false,
            recoveries: Vec::with_capacity(disturbance_count),
            // The phase is worked out at the first step.
            next_change: 0,
            phase_start: 0,
            counting: false,
            accepting: false,
            accept_max_error: f64::NEG_INFINITY,
            transient_bound: TransientBound::Band,
            in_window: false,
            stop_steps: 0,
            saturated_steps: 0,
            saturated_since: None,
            acceptance: Judge::new(),
            transient: Judge::new(),
            steady: Judge::new(),
            steady_checked_windows: 0,
            window_boundaries,
            window_skipped,
            window: 0,
            window_sum: 0.0,
            window_count: 0,
            stored_start,
        }
    }

    /// Whether the GCU's command lies beyond the stroke from step n on (called at each
    /// tick: the command holds until the next one).
    #[inline]
    pub fn command_saturated(&mut self, n: u64, saturated: bool) {
        if let Some(since) = self.saturated_since.take() {
            self.saturated_steps += n - since;
        }
        if saturated {
            self.saturated_since = Some(n);
        }
    }

    /// Observes the state at step n (after the GCU tick of that step, if any); n goes
    /// from 0 to total_steps, up by one per call. `error` is frequency − f_ref; the
    /// statistics that do not depend on the phase are [`Stats::observe`]'s. Inline
    /// always: it runs every step, and the compiler would otherwise call it from the run
    /// compiled for FMA.
    #[inline(always)]
    pub fn observe(&mut self, n: u64, omega_out: f64, frequency: f64, error: f64, x: f64) {
        if n == self.next_change {
            self.change_phase(n);
        }
        let abs_error = error.abs();
        if self.counting {
            self.stop_steps += u64::from(self.servo.at_stop(x));
        }

        // Settling after the current disturbance.
        let speed_error = (omega_out - self.omega_ref).abs();
        self.violated_now = speed_error > self.speed_band;
        if self.violated_now && self.current.is_some() {
            self.last_violation_step = Some(n);
        }

        // Verdicts that restart at each disturbance.
        if self.accepting {
            self.accept_max_error = larger(speed_error, self.accept_max_error);
            if self.violated_now && self.acceptance.first_violation.is_none() {
                self.acceptance.first_violation = Some(n);
            }
        }
        let transient_margin = match self.transient_bound {
            TransientBound::Envelope(deviation) => deviation - abs_error,
            TransientBound::Band => smaller(frequency - self.band_low, self.band_high - frequency),
        };
        self.transient.check_uncounted(transient_margin, n);

        // Steady-state windows.
        if self.in_window {
            self.window_sum += frequency;
        }
    }

    /// Brings the phase up to step n, where something may change: a disturbance starts, a
    /// window ends, the settle allowance or an envelope step runs out, or the run ends.
    /// Works out the step of the next such change.
    #[inline(never)]
    fn change_phase(&mut self, n: u64) {
        self.count_phase(n);
        while self.next_disturbance < self.schedule.disturbances.len()
            && self.schedule.disturbances[self.next_disturbance].0 <= n
        {
            self.close_disturbance();
            self.current = Some(self.next_disturbance);
            self.next_disturbance += 1;
        }
        let disturbances = &self.schedule.disturbances;
        let mut next = u64::MAX;
        if let Some(&(step, _, _)) = disturbances.get(self.next_disturbance) {
            next = next.min(step);
        }

        if self.window + 1 < self.window_boundaries.len()
            && n >= self.window_boundaries[self.window + 1]
        {
            self.close_window();
        }
        self.in_window = self.window + 1 < self.window_boundaries.len();
        if self.in_window {
            next = next.min(self.window_boundaries[self.window + 1]);
        }

        self.counting = n < self.total_steps;
        if self.counting {
            next = next.min(self.total_steps);
        }

        // The time since the current disturbance decides the verdicts' phase; it only
        // grows, so each phase lasts until `since` reaches the threshold that ends it.
        let t = n as f64 * self.step_s;
        let current = self.current.map(|d| self.schedule.disturbances[d].1);
        let since = current.map(|t_d| t - t_d).unwrap_or(f64::INFINITY);
        let allowance = self.limits.csd_acceptance.settle_allowance_s.value - 1e-9;
        self.accepting = since >= allowance;
        let envelope = &self.limits.mil_std_704_transient.envelope;
        // The same rounding slack as the allowance's: a time since that computes to
        // 0.9999999999999999 s has reached 1 s.
        let step = envelope.iter().find(|e| since < e.until_s - 1e-9);
        self.transient_bound = match step {
            Some(e) => TransientBound::Envelope(e.deviation_hz * self.scale),
            None => TransientBound::Band,
        };
        if let Some(t_d) = current {
            if !self.accepting {
                next = next.min(self.first_step_since(t_d, allowance, n));
            }
            if let Some(e) = step {
                next = next.min(self.first_step_since(t_d, e.until_s - 1e-9, n));
            }
        }
        self.next_change = next.max(n + 1);
    }

    /// Counts the steps of the phase that ends before step n.
    fn count_phase(&mut self, n: u64) {
        let steps = n - self.phase_start;
        if self.accepting {
            self.acceptance.checked_steps += steps;
        }
        if self.in_window {
            self.window_count += steps;
        }
        self.transient.checked_steps += steps;
        self.phase_start = n;
    }

    /// The first step after n at which `since` (step time − t_d, exactly as the phase
    /// computes it) reaches `threshold`, or total_steps + 1 if none in the run does.
    fn first_step_since(&self, t_d: f64, threshold: f64, n: u64) -> u64 {
        let reached = |m: u64| m as f64 * self.step_s - t_d >= threshold;
        // An estimate (`as` saturates), then exact steps: `since` never decreases with m.
        let estimate = ((t_d + threshold) / self.step_s).ceil() as u64;
        let mut m = estimate.clamp(n + 1, self.total_steps + 1);
        while m > n + 1 && reached(m - 1) {
            m -= 1;
        }
        while m <= self.total_steps && !reached(m) {
            m += 1;
        }
        m
    }

    fn close_window(&mut self) {
        let k = self.window;
        if !self.window_skipped[k] && self.window_count > 0 {
            let mean = self.window_sum / self.window_count as f64;
            let band = &self.limits.mil_std_704f_steady_state;
            let margin =
                (mean - band.low_hz.value * self.scale).min(band.high_hz.value * self.scale - mean);
            self.steady.check(margin, self.window_boundaries[k]);
            self.steady_checked_windows += 1;
        }
        self.window += 1;
        self.window_sum = 0.0;
        self.window_count = 0;
    }

    fn close_disturbance(&mut self) {
        if let Some(d) = self.current {
            let t_d = self.schedule.disturbances[d].1;
            let settling = self
                .last_violation_step
                .map_or(0.0, |m| (m as f64 * self.step_s - t_d).max(0.0));
            self.recoveries.push((settling, !self.violated_now));
        }
        self.last_violation_step = None;
    }

    /// The metrics, disturbances and verdicts once every step 0..=total_steps has been
    /// observed (the counts of checked steps and the mean are derived from that).
    pub fn finish(
        mut self,
        stats: &Stats,
        stored_end: f64,
    ) -> (Metrics, Vec<Disturbance>, Vec<Verdict>) {
        let total = self.total_steps;
        self.count_phase(total + 1);
        self.command_saturated(total, false);
        self.acceptance.worst = (self.speed_band - self.accept_max_error) / self.omega_ref * 100.0;
        self.close_disturbance();
        let disturbances = self
            .schedule
            .disturbances
            .iter()
            .zip(&self.recoveries)
            .map(|((_, time_s, causes), &(settling, settled))| Disturbance {
                time_s: *time_s,
                causes: causes.clone(),
                settling_time_s: settled.then_some(settling),
                settled,
            })
            .collect();
        let h = self.step_s;
        let e = stats.energy.to_flows();
        let (input, output, losses) = (e.input, e.output, e.losses());
        let stored_change = stored_end - self.stored_start;
        let kj = 1e-3;
        let energy = Energy {
            input_kj: input * kj,
            output_kj: output * kj,
            leakage_kj: e.leakage * kj,
            relief_kj: e.relief * kj,
            viscous_kj: e.viscous * kj,
            windage_kj: e.windage * kj,
            losses_kj: losses * kj,
            stored_change_kj: stored_change * kj,
            residual_kj: (input - output - losses - stored_change) * kj,
            efficiency: if input != 0.0 { output / input } else { 0.0 },
        };
        let count = (total + 1) as f64;
        let ([f_max, neg_f_min], [f_sum, err_sq_sum], [max_abs_dev, peak_p]) = (
            stats.extremes.to_array(),
            stats.sums.to_array(),
            stats.peaks.to_array(),
        );
        let metrics = Metrics {
            frequency_min_hz: -neg_f_min,
            frequency_max_hz: f_max,
            frequency_mean_hz: f_sum / count,
            frequency_rms_error_hz: (err_sq_sum / count).sqrt(),
            max_deviation_pct: max_abs_dev / self.f_ref * 100.0,
            peak_pressure_mpa: peak_p * 1e-6,
            max_swashplate_deg: self.servo.angle_deg(stats.max_abs_x),
            actuator_at_stop_s: self.stop_steps as f64 * h,
            command_saturated_s: self.saturated_steps as f64 * h,
            energy,
        };
        let l = self.limits;
        let window_s = l.mil_std_704f_steady_state.window_s.value;
        let verdicts = vec![
            self.acceptance.verdict(
                h,
                VERDICT_NAMES[0],
                VERDICT_MARGIN_UNITS[0],
                self.acceptance.checked_steps as f64 * h,
                &l.csd_acceptance.description,
            ),
            self.steady.verdict(
                h,
                VERDICT_NAMES[1],
                VERDICT_MARGIN_UNITS[1],
                self.steady_checked_windows as f64 * window_s,
                &l.mil_std_704f_steady_state.description,
            ),
            self.transient.verdict(
                h,
                VERDICT_NAMES[2],
                VERDICT_MARGIN_UNITS[2],
                self.transient.checked_steps as f64 * h,
                &l.mil_std_704_transient.description,
            ),
        ];
        (metrics, disturbances, verdicts)
    }
}
