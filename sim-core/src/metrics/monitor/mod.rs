//! The per-step monitor: the phase bookkeeping that drives the small judges of MODEL.md
//! §8 (settling, acceptance, transient envelope, steady-state windows, stops), held to a
//! plain reference judge by `metrics/judges.rs`.

mod acceptance;
mod margin;
mod settling;
mod steady;
mod stops;
mod transient;

use acceptance::Acceptance;
use settling::Settling;
use steady::SteadyState;
use stops::{AtStop, CommandSaturated};
use transient::Transient;

use super::{Disturbance, Energy, Metrics, Schedule, Stats, Verdict};
use crate::actuator::Servo;
use crate::limits::{Limits, limits};

/// The per-step observer of the run that produces [`Metrics`], disturbances and verdicts.
///
/// Which disturbance is current, which verdicts apply, which window is open and with
/// which bounds change only at a few steps of the run, all known in advance. The judges
/// work them out at those steps ([`Monitor::change_phase`]) and keep them in fields, so
/// the common step is a compare against `next_change` and each judge's running sums and
/// extremes.
pub struct Monitor {
    step_s: f64,
    total_steps: u64,
    f_ref: f64,
    omega_ref: f64,
    servo: Servo,
    limits: &'static Limits,
    /// The acceptance band: 2 % of ω_ref, rad/s.
    speed_band: f64,

    schedule: Schedule,
    next_disturbance: usize,
    current: Option<usize>,
    /// The first step at which the phase may change, and the step it began.
    next_change: u64,
    phase_start: u64,

    settling: Settling,
    acceptance: Acceptance,
    transient: Transient,
    steady: SteadyState,
    at_stop: AtStop,
    saturated: CommandSaturated,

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
        // Limits scaled from their 400 Hz nominal to f_ref.
        let scale = f_ref / limits.nominal_hz.value;
        Monitor {
            step_s: h,
            total_steps: schedule.total_steps,
            f_ref,
            omega_ref,
            servo,
            limits,
            speed_band: limits.csd_acceptance.speed_tolerance_pct.value / 100.0 * omega_ref,
            next_disturbance: 0,
            current: None,
            // The phase is worked out at the first step.
            next_change: 0,
            phase_start: 0,
            settling: Settling::new(h, schedule.disturbances.len()),
            acceptance: Acceptance::new(limits),
            transient: Transient::new(limits, scale),
            steady: SteadyState::new(limits, &schedule, scale),
            at_stop: AtStop::new(servo),
            saturated: CommandSaturated::new(),
            schedule,
            stored_start,
        }
    }

    /// Whether the GCU's command lies beyond the stroke from step n on (called at each
    /// tick: the command holds until the next one).
    #[inline(always)]
    pub fn command_saturated(&mut self, n: u64, saturated: bool) {
        self.saturated.observe(n, saturated);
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
        self.at_stop.observe(x);
        let speed_error = (omega_out - self.omega_ref).abs();
        let violated = speed_error > self.speed_band;
        self.settling.observe(n, violated);
        self.acceptance.observe(n, speed_error, violated);
        self.transient.observe(n, frequency, error.abs());
        self.steady.observe(frequency);
    }

    /// Brings the phase up to step n, where something may change: a disturbance starts, a
    /// window ends, the settle allowance or an envelope step runs out, or the run ends.
    /// Works out the step of the next such change.
    #[inline(never)]
    fn change_phase(&mut self, n: u64) {
        self.end_phase(n);
        let disturbances = &self.schedule.disturbances;
        while let Some(&(step, time_s, _)) = disturbances.get(self.next_disturbance)
            && step <= n
        {
            self.settling.disturbance(time_s);
            self.current = Some(self.next_disturbance);
            self.next_disturbance += 1;
        }
        let mut next = u64::MAX;
        if let Some(&(step, _, _)) = disturbances.get(self.next_disturbance) {
            next = next.min(step);
        }
        if let Some(end) = self.steady.start_phase(n) {
            next = next.min(end);
        }
        if let Some(end) = self.at_stop.start_phase(n, self.total_steps) {
            next = next.min(end);
        }

        // The time since the current disturbance decides the verdicts' phase; it only
        // grows, so each phase lasts until `since` reaches the threshold that ends it.
        let t = n as f64 * self.step_s;
        let current = self.current.map(|d| disturbances[d].1);
        let since = current.map(|t_d| t - t_d).unwrap_or(f64::INFINITY);
        let ends = [
            self.acceptance.start_phase(since),
            self.transient.start_phase(self.limits, since),
        ];
        // Before any disturbance `since` is infinite and no phase of theirs ends.
        if let Some(t_d) = current {
            for threshold in ends.into_iter().flatten() {
                next = next.min(self.first_step_since(t_d, threshold, n));
            }
        }
        self.next_change = next.max(n + 1);
    }

    /// Counts the steps of the phase that ends before step n.
    fn end_phase(&mut self, n: u64) {
        let steps = n - self.phase_start;
        self.acceptance.end_phase(steps);
        self.transient.end_phase(steps);
        self.steady.end_phase(steps);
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

    /// The metrics, disturbances and verdicts once every step 0..=total_steps has been
    /// observed (the counts of checked steps and the mean are derived from that).
    pub fn finish(
        mut self,
        stats: &Stats,
        stored_end: f64,
    ) -> (Metrics, Vec<Disturbance>, Vec<Verdict>) {
        let total = self.total_steps;
        self.end_phase(total + 1);
        let h = self.step_s;
        let l = self.limits;
        let verdicts = vec![
            self.acceptance
                .finish(l, h, self.speed_band, self.omega_ref),
            self.steady.finish(l, h),
            self.transient.finish(l, h),
        ];
        let disturbances = self.settling.finish(&self.schedule.disturbances);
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
            actuator_at_stop_s: self.at_stop.finish(h),
            command_saturated_s: self.saturated.finish(total, h),
            energy,
        };
        (metrics, disturbances, verdicts)
    }
}
