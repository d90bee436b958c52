//! A plain reference judge for the verdicts, the disturbances' settling and the stop and
//! saturation times, straight from MODEL.md §8 and `limits.json`, and the tests that hold
//! the [`Monitor`] to it: on every preset, on property-generated schedules, and on
//! hand-made series whose expected numbers come from the definitions.
//!
//! The reference walks the steps and works out, at every step, which disturbance is the
//! most recent and what applies: no phase machine, nothing precomputed. Its instants are
//! t_n = n·h; two instants closer than [`INSTANT_S`] are the same instant.

use std::cell::RefCell;

use proptest::prelude::*;

use super::{
    Disturbance, DisturbanceKind, Metrics, Monitor, Schedule, Stats, VERDICT_NAMES, Verdict,
};
use crate::actuator::Servo;
use crate::limits::limits;
use crate::scenario::{Actuator, Scenario};
use crate::{NullObserver, presets};

/// Instants closer than this are one: t_n = n·h and t_d + 6 s are computed in floating
/// point, and "6 s after the disturbance" must not miss its step by a rounding.
const INSTANT_S: f64 = 1e-9;
/// How far the monitor's worst margins may lie from the reference's (Hz, or % of the
/// reference speed): both compute the same formula on the same numbers, so only the
/// order of rounding may differ.
const MARGIN_TOLERANCE: f64 = 1e-9;

/// What the monitor saw at one step.
#[derive(Debug, Clone, Copy)]
pub(crate) struct StepSample {
    pub omega_out: f64,
    pub frequency: f64,
    pub x: f64,
}

/// A run as the judges see it.
#[derive(Debug, Clone, Default)]
pub(crate) struct Series {
    /// Step n's sample at index n, n = 0..=total_steps.
    pub steps: Vec<StepSample>,
    /// The GCU's ticks: (step, whether the command lay beyond the stroke), in step order.
    pub ticks: Vec<(u64, bool)>,
}

thread_local! {
    /// The series of the run on this thread, while a test records one (each test runs on
    /// its own thread).
    static TAP: RefCell<Option<Series>> = const { RefCell::new(None) };
}

/// The run loop's test hook: one step as the monitor observed it.
#[inline]
pub(crate) fn tap_step(omega_out: f64, frequency: f64, x: f64) {
    TAP.with_borrow_mut(|tap| {
        if let Some(series) = tap {
            series.steps.push(StepSample {
                omega_out,
                frequency,
                x,
            });
        }
    });
}

/// The run loop's test hook: one GCU tick as the monitor was told of it.
pub(crate) fn tap_tick(n: u64, saturated: bool) {
    TAP.with_borrow_mut(|tap| {
        if let Some(series) = tap {
            series.ticks.push((n, saturated));
        }
    });
}

/// The run's constants the judges need.
#[derive(Debug, Clone, Copy)]
struct Setting {
    step_s: f64,
    f_ref: f64,
    omega_ref: f64,
    stroke_m: f64,
    /// T_c: events closer than this merge.
    gcu_period_s: f64,
}

impl Setting {
    fn of(s: &Scenario) -> Setting {
        let pole_pairs = f64::from(s.generator.poles) / 2.0;
        Setting {
            step_s: s.clone().validate().expect("a valid scenario").step_s(),
            f_ref: s.generator.frequency_hz,
            omega_ref: 2.0 * std::f64::consts::PI * s.generator.frequency_hz / pole_pairs,
            stroke_m: s.actuator.stroke_m,
            gcu_period_s: s.controller.sample_s,
        }
    }
}

/// One verdict as the reference judges it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Judged {
    passed: bool,
    first_violation_s: Option<f64>,
    worst_margin: Option<f64>,
    /// Judged steps, each standing for its interval [t_n, t_n + h) (the last point, at
    /// the end of the run, for none), or judged windows.
    checked: u64,
}

impl Judged {
    fn new() -> Judged {
        Judged {
            passed: true,
            first_violation_s: None,
            worst_margin: None,
            checked: 0,
        }
    }

    fn judge(&mut self, t: f64, margin: f64) {
        self.worst_margin = Some(self.worst_margin.map_or(margin, |w| w.min(margin)));
        if margin < 0.0 && self.passed {
            self.passed = false;
            self.first_violation_s = Some(t);
        }
    }
}

/// Everything the reference judges, in seconds.
#[derive(Debug, Clone)]
struct Judgement {
    acceptance: Judged,
    /// Checked counts whole windows.
    steady_state: Judged,
    transient: Judged,
    /// (t_d, the settling time if settled).
    disturbances: Vec<(f64, Option<f64>)>,
    stop_s: f64,
    saturated_s: f64,
}

/// The disturbances of MODEL.md §8: the profile events and every start and end of a PID
/// cut-out, strictly inside (0, duration); an event closer than T_c to the disturbance
/// before it merges into that one.
fn disturbance_times(
    setting: &Setting,
    events: &[f64],
    cutouts: &[[f64; 2]],
    duration: f64,
) -> Vec<f64> {
    let mut times: Vec<f64> = events
        .iter()
        .chain(cutouts.iter().flatten())
        .copied()
        .filter(|&t| t > 0.0 && t < duration)
        .collect();
    times.sort_by(f64::total_cmp);
    let mut merged: Vec<f64> = Vec::new();
    for t in times {
        match merged.last() {
            Some(&first) if t - first < setting.gcu_period_s => {}
            _ => merged.push(t),
        }
    }
    merged
}

/// The times inside (0, end) at which a profile's value jumps or its slope changes.
fn profile_events(points: &[[f64; 2]], end: f64) -> Vec<f64> {
    let slope = |a: [f64; 2], b: [f64; 2]| (b[1] - a[1]) / (b[0] - a[0]);
    let mut events = Vec::new();
    for &[t, _] in points {
        if t <= 0.0 || t >= end || events.contains(&t) {
            continue;
        }
        let first = points.iter().position(|p| p[0] == t).unwrap();
        let last = points.iter().rposition(|p| p[0] == t).unwrap();
        let slope_in = if first > 0 {
            slope(points[first - 1], points[first])
        } else {
            0.0
        };
        let slope_out = if last + 1 < points.len() {
            slope(points[last], points[last + 1])
        } else {
            0.0
        };
        if points[first][1] != points[last][1] || slope_in != slope_out {
            events.push(t);
        }
    }
    events
}

/// The reference judge: `events` are the profiles' disturbing instants, `cutouts` the
/// PID cut-out windows [t0, t1), both in seconds as the scenario gives them.
fn judge(setting: &Setting, series: &Series, events: &[f64], cutouts: &[[f64; 2]]) -> Judgement {
    let l = limits();
    let h = setting.step_s;
    let total = series.steps.len() as u64 - 1;
    let duration = total as f64 * h;
    let time = |n: u64| n as f64 * h;
    let (f_ref, omega_ref) = (setting.f_ref, setting.omega_ref);
    let scale = f_ref / l.nominal_hz.value;
    let disturbances = disturbance_times(setting, events, cutouts, duration);
    let most_recent = |t: f64| {
        disturbances
            .iter()
            .rev()
            .find(|&&t_d| t_d <= t + INSTANT_S)
            .copied()
    };
    // MODEL.md §4: a window [t0, t1) covers the steps round(t0/h) ≤ n < round(t1/h).
    let cut_out = |n: u64| {
        cutouts
            .iter()
            .any(|&[t0, t1]| (t0 / h).round() as u64 <= n && n < (t1 / h).round() as u64)
    };
    let speed_band = l.csd_acceptance.speed_tolerance_pct.value / 100.0 * omega_ref;
    let outside_band = |n: u64| (series.steps[n as usize].omega_out - omega_ref).abs() > speed_band;
    let allowance = l.csd_acceptance.settle_allowance_s.value;
    let transient = &l.mil_std_704_transient;
    let (band_low, band_high) = (
        transient.after_low_hz.value * scale,
        transient.after_high_hz.value * scale,
    );

    let mut acceptance = Judged::new();
    let mut transient_judged = Judged::new();
    let (mut stop_steps, mut saturated_steps) = (0u64, 0u64);
    for n in 0..=total {
        let s = series.steps[n as usize];
        let t = time(n);
        // The last point ends the run: it is judged, but stands for no time.
        let counts = u64::from(n < total);
        let since = most_recent(t).map(|t_d| t - t_d);

        if since.is_none_or(|since| since >= allowance - INSTANT_S) {
            let speed_error = (s.omega_out - omega_ref).abs();
            acceptance.judge(t, (speed_band - speed_error) / omega_ref * 100.0);
            acceptance.checked += counts;
        }

        let envelope = since.and_then(|since| {
            transient
                .envelope
                .iter()
                .find(|e| since < e.until_s - INSTANT_S)
        });
        let margin = match envelope {
            Some(e) => e.deviation_hz * scale - (s.frequency - f_ref).abs(),
            None => (s.frequency - band_low).min(band_high - s.frequency),
        };
        transient_judged.judge(t, margin);
        transient_judged.checked += counts;

        // MODEL.md §8: at a stop when |x| ≥ stroke − 1 µm.
        if s.x.abs() >= setting.stroke_m - 1e-6 {
            stop_steps += counts;
        }
        // The command of the latest tick at or before n holds (none: the bumpless start).
        let ticks_so_far = series.ticks.partition_point(|&(m, _)| m <= n);
        if ticks_so_far > 0 && series.ticks[ticks_so_far - 1].1 {
            saturated_steps += counts;
        }
    }

    let steady = &l.mil_std_704f_steady_state;
    let window_s = steady.window_s.value;
    let mut steady_state = Judged::new();
    let windows = ((duration + INSTANT_S) / window_s).floor() as u64;
    for k in 0..windows {
        let (start, end) = (k as f64 * window_s, (k + 1) as f64 * window_s);
        let inside = |t: f64| t >= start - INSTANT_S && t < end - INSTANT_S;
        let steps: Vec<u64> = (0..=total).filter(|&n| inside(time(n))).collect();
        let disturbed = disturbances.iter().any(|&t_d| inside(t_d));
        if disturbed || steps.iter().any(|&n| cut_out(n)) {
            continue;
        }
        let sum: f64 = steps
            .iter()
            .map(|&n| series.steps[n as usize].frequency)
            .sum();
        let mean = sum / steps.len() as f64;
        let margin = (mean - steady.low_hz.value * scale).min(steady.high_hz.value * scale - mean);
        steady_state.judge(start, margin);
        steady_state.checked += 1;
    }

    let mut settling = Vec::new();
    for (i, &t_d) in disturbances.iter().enumerate() {
        // [t_d, t_next), or to the end of the run (inclusive) after the last one.
        let next = disturbances.get(i + 1).copied();
        let in_span =
            |t: f64| t >= t_d - INSTANT_S && next.is_none_or(|t_next| t < t_next - INSTANT_S);
        let span: Vec<u64> = (0..=total).filter(|&n| in_span(time(n))).collect();
        let last_violation = span.iter().rev().find(|&&n| outside_band(n));
        let settled = span.last().is_none_or(|&n| !outside_band(n));
        // An instant within INSTANT_S of t_d is t_d itself: no negative settling.
        let settling_s = last_violation.map_or(0.0, |&n| (time(n) - t_d).max(0.0));
        settling.push((t_d, settled.then_some(settling_s)));
    }

    Judgement {
        acceptance,
        steady_state,
        transient: transient_judged,
        disturbances: settling,
        stop_s: stop_steps as f64 * h,
        saturated_s: saturated_steps as f64 * h,
    }
}

/// Every way the monitor's results differ from the reference's, as readable lines.
fn disagreements(
    reference: &Judgement,
    h: f64,
    verdicts: &[Verdict],
    disturbances: &[Disturbance],
    metrics: &Metrics,
) -> Vec<String> {
    let window_s = limits().mil_std_704f_steady_state.window_s.value;
    let mut out = Vec::new();
    let names: Vec<&str> = verdicts.iter().map(|v| v.name.as_str()).collect();
    if names != VERDICT_NAMES {
        out.push(format!("verdicts {names:?}, expected {VERDICT_NAMES:?}"));
        return out;
    }
    let expected = [
        (
            reference.acceptance,
            reference.acceptance.checked as f64 * h,
        ),
        (
            reference.steady_state,
            reference.steady_state.checked as f64 * window_s,
        ),
        (reference.transient, reference.transient.checked as f64 * h),
    ];
    for (v, (r, checked_s)) in verdicts.iter().zip(expected) {
        if v.passed != r.passed {
            out.push(format!(
                "{}: passed {} (reference {})",
                v.name, v.passed, r.passed
            ));
        }
        // The same instant: the monitor gives a window's start as its first step's time.
        let same_instant = match (v.first_violation_s, r.first_violation_s) {
            (Some(a), Some(b)) => (a - b).abs() <= INSTANT_S,
            (a, b) => a == b,
        };
        if !same_instant {
            out.push(format!(
                "{}: first_violation_s {:?} (reference {:?})",
                v.name, v.first_violation_s, r.first_violation_s
            ));
        }
        let margins_agree = match (v.worst_margin, r.worst_margin) {
            (Some(a), Some(b)) => (a - b).abs() <= MARGIN_TOLERANCE,
            (a, b) => a == b,
        };
        if !margins_agree {
            out.push(format!(
                "{}: worst_margin {:?} (reference {:?})",
                v.name, v.worst_margin, r.worst_margin
            ));
        }
        // The monitor counts the judged points, the reference the time they stand for:
        // they may differ by the last point's step.
        if (v.checked_s - checked_s).abs() > h + INSTANT_S {
            out.push(format!(
                "{}: checked_s {} (reference {checked_s})",
                v.name, v.checked_s
            ));
        }
    }
    let monitored: Vec<(f64, Option<f64>)> = disturbances
        .iter()
        .map(|d| (d.time_s, d.settling_time_s))
        .collect();
    let settling_agree = monitored.len() == reference.disturbances.len()
        && monitored
            .iter()
            .zip(&reference.disturbances)
            .all(|((t, s), (t_r, s_r))| {
                t == t_r
                    && match (s, s_r) {
                        (Some(a), Some(b)) => (a - b).abs() <= INSTANT_S,
                        (a, b) => a == b,
                    }
            });
    if !settling_agree {
        out.push(format!(
            "disturbances (time, settling) {monitored:?} (reference {:?})",
            reference.disturbances
        ));
    }
    for (name, value, expected) in [
        (
            "actuator_at_stop_s",
            metrics.actuator_at_stop_s,
            reference.stop_s,
        ),
        (
            "command_saturated_s",
            metrics.command_saturated_s,
            reference.saturated_s,
        ),
    ] {
        if (value - expected).abs() > INSTANT_S {
            out.push(format!("{name}: {value} (reference {expected})"));
        }
    }
    out
}

/// Runs a valid scenario and gives the outcome and the series its monitor saw.
fn run_recorded(scenario: &Scenario) -> Result<(crate::Outcome, Series), crate::SimError> {
    let valid = scenario.clone().validate().expect("a valid scenario");
    TAP.with_borrow_mut(|tap| *tap = Some(Series::default()));
    // One run at its step, without the accuracy's companion, whose steps the tap would
    // see too.
    let outcome = crate::sim::run_fixed_on(crate::sim::Kernel::detect(), &valid, &mut NullObserver);
    let series = TAP.with_borrow_mut(|tap| tap.take()).expect("recording");
    outcome.map(|outcome| (outcome, series))
}

/// The reference judge's disagreements with a real run of `s`.
fn run_disagreements(s: &Scenario, outcome: &crate::Outcome, series: &Series) -> Vec<String> {
    let setting = Setting::of(s);
    let mut events = profile_events(&s.engine.n2_rpm, s.duration_s);
    events.extend(profile_events(&s.load.power_kw, s.duration_s));
    let reference = judge(&setting, series, &events, &s.controller.pid_disconnected);
    disagreements(
        &reference,
        setting.step_s,
        &outcome.verdicts,
        &outcome.disturbances,
        &outcome.metrics,
    )
}

/// The monitor fed a series by hand, as the run loop feeds it: at each step the tick
/// (if any) first, then the observation. `events` are (time, cause) inside the run.
fn monitored(
    setting: &Setting,
    series: &Series,
    events: &[(f64, DisturbanceKind)],
    cutouts: &[[f64; 2]],
) -> (Metrics, Vec<Disturbance>, Vec<Verdict>) {
    let h = setting.step_s;
    let total = series.steps.len() as u64 - 1;
    let duration = total as f64 * h;
    let mut all = events.to_vec();
    for &[t0, t1] in cutouts {
        for (t, kind) in [
            (t0, DisturbanceKind::PidDisconnect),
            (t1, DisturbanceKind::PidReconnect),
        ] {
            if t > 0.0 && t < duration {
                all.push((t, kind));
            }
        }
    }
    let schedule = Schedule::new(h, total, all, cutouts, setting.gcu_period_s);
    let servo = Servo::new(&Actuator {
        stroke_m: setting.stroke_m,
        ..Actuator::default()
    });
    let mut monitor = Monitor::new(schedule, setting.f_ref, setting.omega_ref, servo, 0.0);
    let mut stats = Stats::new(h);
    let mut ticks = series.ticks.iter().peekable();
    for (n, s) in series.steps.iter().enumerate() {
        let n = n as u64;
        while let Some(&&(m, saturated)) = ticks.peek() {
            if m != n {
                break;
            }
            monitor.command_saturated(n, saturated);
            ticks.next();
        }
        let error = s.frequency - setting.f_ref;
        stats.observe(s.frequency, error, 0.0, s.x);
        monitor.observe(n, s.omega_out, s.frequency, error, s.x);
    }
    monitor.finish(&stats, 0.0)
}

#[test]
fn the_monitor_agrees_with_the_reference_judge_on_every_preset() {
    // The presets run whole: a per-step series is 24 bytes a step, 96 MB for the 40 s
    // presets at the default 10 µs step, which a test can hold.
    let mut judged = 0;
    for preset in presets() {
        if preset.analysis != crate::Analysis::Transient {
            continue;
        }
        let s = &preset.scenario;
        let (outcome, series) = run_recorded(s).expect("the preset runs");
        let total = (s.duration_s / Setting::of(s).step_s).round() as usize;
        assert_eq!(
            series.steps.len(),
            total + 1,
            "{}: one sample a step",
            preset.name
        );
        assert!(
            !outcome.disturbances.is_empty(),
            "{}: the presets all disturb the drive",
            preset.name
        );
        let problems = run_disagreements(s, &outcome, &series);
        assert!(problems.is_empty(), "{}: {problems:#?}", preset.name);
        judged += 1;
    }
    assert_eq!(judged, 6, "every transient preset judged");
}

/// Real runs of 8 s: an engine ramp, load steps and PID cut-outs generated on a 1 ms grid,
/// a worn pump and a short stroke, so that verdicts fail and the actuator may reach its
/// stops (the presets pass every verdict and never touch a stop).
fn real_runs() -> impl Strategy<Value = Scenario> {
    (
        (1u32..6000, 4000.0f64..16000.0),
        prop::collection::vec((1u32..8000, 0.0f64..60.0), 0..4),
        prop::collection::vec((0u32..8000, 1u32..3000), 0..3),
        1.0f64..6.0,
        0.3f64..1.0,
    )
        .prop_map(|((ramp_ms, n2_rpm), mut loads, cutouts, leakage, stroke)| {
            let mut s = crate::preset("load-steps").expect("a preset").scenario;
            s.duration_s = 8.0;
            // From the preset's 10676 rpm to n2_rpm over 1 s.
            let ramp_s = f64::from(ramp_ms) * 1e-3;
            s.engine.n2_rpm = vec![[0.0, 10676.0], [ramp_s, 10676.0], [ramp_s + 1.0, n2_rpm]];
            loads.sort_by_key(|&(ms, _)| ms);
            let mut power_kw = vec![[0.0, 20.0]];
            for (ms, kw) in loads {
                let t = f64::from(ms) * 1e-3;
                let before = power_kw.last().expect("a first point")[1];
                power_kw.extend([[t, before], [t, kw]]);
            }
            s.load.power_kw = power_kw;
            s.controller.pid_disconnected = cutouts
                .into_iter()
                .map(|(start, length)| [f64::from(start) * 1e-3, f64::from(start + length) * 1e-3])
                .collect();
            s.hydraulics.leakage_coefficient *= leakage;
            s.actuator.stroke_m *= stroke;
            s
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn the_monitor_agrees_with_the_reference_judge_on_generated_real_runs(s in real_runs()) {
        prop_assume!(s.clone().validate().is_ok());
        let recorded = run_recorded(&s);
        prop_assume!(recorded.is_ok());
        let (outcome, series) = recorded.expect("checked");
        let problems = run_disagreements(&s, &outcome, &series);
        prop_assert!(problems.is_empty(), "{:#?}", problems);
    }
}

/// A generated run: a schedule, and a series that reacts to it.
#[derive(Debug, Clone)]
struct Case {
    setting: Setting,
    total_steps: u64,
    events: Vec<f64>,
    cutouts: Vec<[f64; 2]>,
    /// The frequency's offset from f_ref, Hz, and its ripple amplitude.
    offset_hz: f64,
    ripple_hz: f64,
    /// Each event's frequency kick (Hz) and decay time (s).
    kicks: Vec<(f64, f64)>,
    /// Actuator position and saturation phases.
    x_phase: f64,
    saturation_phase: f64,
}

impl Case {
    fn series(&self) -> Series {
        let s = &self.setting;
        let h = s.step_s;
        let hz_per_rad = 4.0 / (2.0 * std::f64::consts::PI);
        let steps = (0..=self.total_steps)
            .map(|n| {
                let t = n as f64 * h;
                let kicks: f64 = self
                    .events
                    .iter()
                    .zip(&self.kicks)
                    .filter(|(t_d, _)| **t_d <= t)
                    .map(|(t_d, (kick, tau))| kick * (-(t - t_d) / tau).exp())
                    .sum();
                let ripple = self.ripple_hz * (2.0 * std::f64::consts::PI * 7.3 * t).sin();
                let frequency = s.f_ref + self.offset_hz + kicks + ripple;
                StepSample {
                    omega_out: frequency / hz_per_rad,
                    frequency,
                    x: 1.3 * s.stroke_m * (0.9 * t + self.x_phase).sin(),
                }
            })
            .collect();
        let ticks_per_period = (s.gcu_period_s / h).round() as u64;
        let ticks = (1..=self.total_steps / ticks_per_period)
            .map(|k| {
                let n = k * ticks_per_period;
                let t = n as f64 * h;
                (n, (0.5 * t + self.saturation_phase).sin() > 0.3)
            })
            .collect();
        Series { steps, ticks }
    }
}

/// Steps that are binary fractions of a second (2⁻¹⁰ to 2⁻¹² s): every step time, every
/// time since a disturbance on the grid and every threshold (1, 5, 6, 10 s) is exact, so
/// these runs test the judging alone, free of rounding.
const BINARY_STEPS_S: [f64; 3] = [1.0 / 1024.0, 1.0 / 2048.0, 1.0 / 4096.0];
/// Decimal steps, as scenarios write them: n·h − t_d rounds.
const DECIMAL_STEPS_S: [f64; 3] = [1e-3, 5e-4, 2e-4];

/// Runs of 0.5 to 25 s at one of `steps_s`; the events and cut-out ends land on steps
/// (`on_grid`) or anywhere, with some on whole seconds (the window edges).
fn cases(steps_s: [f64; 3], on_grid: bool) -> impl Strategy<Value = Case> {
    (
        prop::sample::select(steps_s.to_vec()),
        1u64..=10,
        0.5f64..25.0,
        350.0f64..450.0,
        prop::collection::vec(
            (0.0f64..1.0, any::<bool>(), -35.0f64..35.0, 0.05f64..4.0),
            0..8,
        ),
        prop::collection::vec((-0.1f64..1.0, 0.0f64..0.3, any::<bool>()), 0..4),
        (-8.5f64..8.5, 0.0f64..3.0, 0.0f64..6.3, 0.0f64..6.3),
    )
        .prop_map(
            move |(h, ticks_per_period, duration, f_ref, events, cutouts, shape)| {
                let total_steps = (duration / h).round() as u64;
                let duration = total_steps as f64 * h;
                let place = |u: f64, whole_second: bool| {
                    if whole_second {
                        (u * duration).round()
                    } else if on_grid {
                        (u * total_steps as f64).round() * h
                    } else {
                        u * duration
                    }
                };
                let (mut times, mut kicks) = (Vec::new(), Vec::new());
                for (u, whole, kick, tau) in events {
                    let t = place(u, whole);
                    if t > 0.0 && t < duration {
                        times.push(t);
                        kicks.push((kick, tau));
                    }
                }
                let cutouts = cutouts
                    .into_iter()
                    .map(|(u, length, whole)| {
                        let t0 = place(u.max(0.0), whole);
                        [t0, t0 + place(length, false).max(h)]
                    })
                    .collect();
                let (offset_hz, ripple_hz, x_phase, saturation_phase) = shape;
                Case {
                    setting: Setting {
                        step_s: h,
                        f_ref,
                        omega_ref: f_ref * 2.0 * std::f64::consts::PI / 4.0,
                        stroke_m: 0.008,
                        gcu_period_s: ticks_per_period as f64 * h,
                    },
                    total_steps,
                    events: times,
                    cutouts,
                    offset_hz,
                    ripple_hz,
                    kicks,
                    x_phase,
                    saturation_phase,
                }
            },
        )
}

/// The generated case judged both ways.
fn case_disagreements(case: &Case) -> Vec<String> {
    let series = case.series();
    let reference = judge(&case.setting, &series, &case.events, &case.cutouts);
    let events: Vec<(f64, DisturbanceKind)> = case
        .events
        .iter()
        .map(|&t| (t, DisturbanceKind::Load))
        .collect();
    let (metrics, disturbances, verdicts) =
        monitored(&case.setting, &series, &events, &case.cutouts);
    disagreements(
        &reference,
        case.setting.step_s,
        &verdicts,
        &disturbances,
        &metrics,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    /// Disturbances and cut-out ends on the step grid, with steps that never round.
    #[test]
    fn the_monitor_agrees_with_the_reference_judge_on_generated_schedules(
        case in cases(BINARY_STEPS_S, true),
    ) {
        let problems = case_disagreements(&case);
        prop_assert!(problems.is_empty(), "{:#?}", problems);
    }

    /// The same with decimal steps, where a time since a disturbance may round below a
    /// threshold it reaches.
    #[test]
    fn the_monitor_agrees_with_the_reference_judge_on_generated_schedules_with_decimal_steps(
        case in cases(DECIMAL_STEPS_S, true),
    ) {
        let problems = case_disagreements(&case);
        prop_assert!(problems.is_empty(), "{:#?}", problems);
    }

    /// Disturbance times anywhere, as a user's breakpoints may be.
    #[test]
    fn the_monitor_agrees_with_the_reference_judge_off_the_step_grid(
        case in cases(BINARY_STEPS_S, false),
    ) {
        let problems = case_disagreements(&case);
        prop_assert!(problems.is_empty(), "{:#?}", problems);
    }
}

// Direct tests on hand-made series: 10 ms steps, f_ref 400 Hz, 4 pole pairs, a GCU tick
// every 100 ms. Each expected number is worked out from MODEL.md §8 in the comments.

const HAND_STEP_S: f64 = 0.01;

fn hand_setting() -> Setting {
    Setting {
        step_s: HAND_STEP_S,
        f_ref: 400.0,
        omega_ref: 400.0 * 2.0 * std::f64::consts::PI / 4.0,
        stroke_m: 0.008,
        gcu_period_s: 0.1,
    }
}

/// A hand-made run judged by the monitor and by the reference.
struct HandRun {
    metrics: Metrics,
    disturbances: Vec<Disturbance>,
    verdicts: Vec<Verdict>,
    reference: Judgement,
}

impl HandRun {
    /// A run of `duration_s` whose frequency at step n is `frequency(n)`, the actuator at
    /// the centre, no tick saturated; `events` are load steps.
    fn new(
        duration_s: f64,
        frequency: impl Fn(u64) -> f64,
        events: &[f64],
        cutouts: &[[f64; 2]],
    ) -> HandRun {
        let total = (duration_s / HAND_STEP_S).round() as u64;
        let steps = (0..=total)
            .map(|n| StepSample {
                omega_out: frequency(n) * 2.0 * std::f64::consts::PI / 4.0,
                frequency: frequency(n),
                x: 0.0,
            })
            .collect();
        HandRun::of(
            Series {
                steps,
                ticks: Vec::new(),
            },
            events,
            cutouts,
        )
    }

    fn of(series: Series, events: &[f64], cutouts: &[[f64; 2]]) -> HandRun {
        let setting = hand_setting();
        let kinds: Vec<(f64, DisturbanceKind)> =
            events.iter().map(|&t| (t, DisturbanceKind::Load)).collect();
        let (metrics, disturbances, verdicts) = monitored(&setting, &series, &kinds, cutouts);
        let reference = judge(&setting, &series, events, cutouts);
        HandRun {
            metrics,
            disturbances,
            verdicts,
            reference,
        }
    }

    /// The verdict `index` of [`VERDICT_NAMES`] as (passed, first_violation_s,
    /// worst_margin, checked_s), from the monitor and then from the reference.
    fn verdict(&self, index: usize) -> [(bool, Option<f64>, Option<f64>, f64); 2] {
        let v = &self.verdicts[index];
        assert_eq!(v.name, VERDICT_NAMES[index]);
        let r = [
            self.reference.acceptance,
            self.reference.steady_state,
            self.reference.transient,
        ][index];
        let unit_s = if index == STEADY_STATE {
            limits().mil_std_704f_steady_state.window_s.value
        } else {
            HAND_STEP_S
        };
        [
            (v.passed, v.first_violation_s, v.worst_margin, v.checked_s),
            (
                r.passed,
                r.first_violation_s,
                r.worst_margin,
                r.checked as f64 * unit_s,
            ),
        ]
    }
}

const ACCEPTANCE: usize = 0;
const STEADY_STATE: usize = 1;
const TRANSIENT: usize = 2;

/// checked_s as the definition gives it; the monitor counts the run's last point too,
/// which stands for no time, so it may give one step more.
fn assert_checked(checked_s: f64, expected_s: f64) {
    assert!(
        checked_s >= expected_s - 1e-9 && checked_s <= expected_s + HAND_STEP_S + 1e-9,
        "checked_s {checked_s}, expected {expected_s} (to a step)"
    );
}

fn assert_margin(worst: Option<f64>, expected: f64) {
    let worst = worst.expect("something was checked");
    approx::assert_abs_diff_eq!(worst, expected, epsilon = 1e-9);
}

#[test]
fn acceptance_passes_within_two_percent_over_a_quiet_run() {
    // 405 and 395 Hz are 1.25 % off: the margin is 2 − 1.25 = 0.75 %; no disturbance, so
    // every instant of the 10 s is judged.
    let run = HandRun::new(10.0, |n| if n % 2 == 1 { 395.0 } else { 405.0 }, &[], &[]);
    for (passed, first, worst, checked_s) in run.verdict(ACCEPTANCE) {
        assert!(passed);
        assert_eq!(first, None);
        assert_margin(worst, 0.75);
        assert_checked(checked_s, 10.0);
    }
}

#[test]
fn acceptance_fails_at_the_first_instant_beyond_two_percent_after_the_allowance() {
    // A disturbance at 2 s: 410 Hz at 5.0–5.19 s is inside its 6 s allowance, not judged;
    // 409 Hz at 9.0 s (2.25 %, margin −0.25 %) is the first violation; 390 Hz at 10 s
    // (2.5 %) the worst, −0.5 %. Judged: [0, 2) and [8, 12]: 6 s.
    let frequency = |n| match n {
        500..520 => 410.0,
        900 => 409.0,
        1000 => 390.0,
        _ => 400.0,
    };
    let run = HandRun::new(12.0, frequency, &[2.0], &[]);
    for (passed, first, worst, checked_s) in run.verdict(ACCEPTANCE) {
        assert!(!passed);
        assert_eq!(first, Some(9.0));
        assert_margin(worst, -0.5);
        assert_checked(checked_s, 6.0);
    }
}

#[test]
fn acceptance_skips_six_seconds_after_each_disturbance_and_cut_out_end() {
    // A cut-out [3, 4) disturbs at 3 s and 4 s, a load step at 15 s: judged are [0, 3)
    // and [10, 15) — 8 s; [21, 20] is empty. On speed throughout: margin 2 %.
    let run = HandRun::new(20.0, |_| 400.0, &[15.0], &[[3.0, 4.0]]);
    for (passed, first, worst, checked_s) in run.verdict(ACCEPTANCE) {
        assert!(passed);
        assert_eq!(first, None);
        assert_margin(worst, 2.0);
        assert_checked(checked_s, 8.0);
    }
}

#[test]
fn acceptance_checks_nothing_when_every_instant_is_inside_an_allowance() {
    // A disturbance at 1 s in a 5 s run: [0, 1) is judged (1 s), nothing after.
    let run = HandRun::new(5.0, |_| 400.0, &[1.0], &[]);
    for (passed, _, _, checked_s) in run.verdict(ACCEPTANCE) {
        assert!(passed);
        assert_checked(checked_s, 1.0);
    }
    // And one at 0.5 s in a 6 s run: [0, 0.5) only, then the allowance runs past the end.
    let run = HandRun::new(6.0, |n| if n >= 50 { 420.0 } else { 400.0 }, &[0.5], &[]);
    for (passed, first, worst, checked_s) in run.verdict(ACCEPTANCE) {
        assert!(passed);
        assert_eq!(first, None);
        assert_margin(worst, 2.0);
        assert_checked(checked_s, 0.5);
    }
}

/// The window a step lies in (100 steps a window).
fn window(n: u64) -> u64 {
    n / 100
}

#[test]
fn steady_state_passes_when_every_window_mean_is_inside_the_band() {
    // Window means 402, 396 (390 and 402 alternating: instants outside the band, the mean
    // inside) and 405.5 Hz: margins 5, 3 and 1.5 Hz. The point at 3 s starts no window.
    let frequency = |n: u64| match window(n) {
        0 => 402.0,
        1 if n % 2 == 1 => 402.0,
        1 => 390.0,
        2 => 405.5,
        _ => 420.0,
    };
    let run = HandRun::new(3.0, frequency, &[], &[]);
    for (passed, first, worst, checked_s) in run.verdict(STEADY_STATE) {
        assert!(passed);
        assert_eq!(first, None);
        assert_margin(worst, 1.5);
        approx::assert_abs_diff_eq!(checked_s, 3.0, epsilon = 1e-12);
    }
}

#[test]
fn steady_state_fails_at_the_start_of_the_first_window_out_of_band() {
    // Window 3 averages 408 Hz (404 and 412, half each): margin −1 Hz, the first
    // violation at 3 s; window 5 averages 391 Hz: margin −2 Hz, the worst.
    let frequency = |n: u64| match window(n) {
        3 if n % 100 < 50 => 404.0,
        3 => 412.0,
        5 => 391.0,
        _ => 400.0,
    };
    let run = HandRun::new(7.0, frequency, &[], &[]);
    for (passed, first, worst, checked_s) in run.verdict(STEADY_STATE) {
        assert!(!passed);
        assert_eq!(first, Some(3.0));
        assert_margin(worst, -2.0);
        approx::assert_abs_diff_eq!(checked_s, 7.0, epsilon = 1e-12);
    }
}

#[test]
fn steady_state_skips_disturbed_and_cut_out_windows_and_a_partial_last_one() {
    // 7.5 s: a load step at 1.5 s skips window 1; the cut-out [3.9, 5.1) skips windows 3
    // and 5 (its ends disturb them) and 4 (cut out throughout); [7, 7.5) is partial.
    // All of those sit at 420 Hz and are not judged; windows 0, 2 and 6 (401, 403 and
    // 399 Hz: margins 6, 4 and 6 Hz) are: 3 s.
    let frequency = |n: u64| match window(n) {
        0 => 401.0,
        2 => 403.0,
        6 => 399.0,
        _ => 420.0,
    };
    let run = HandRun::new(7.5, frequency, &[1.5], &[[3.9, 5.1]]);
    for (passed, first, worst, checked_s) in run.verdict(STEADY_STATE) {
        assert!(passed);
        assert_eq!(first, None);
        assert_margin(worst, 4.0);
        approx::assert_abs_diff_eq!(checked_s, 3.0, epsilon = 1e-12);
    }
}

#[test]
fn steady_state_checks_nothing_in_a_run_shorter_than_a_window() {
    let run = HandRun::new(0.9, |_| 420.0, &[], &[]);
    for (passed, first, worst, checked_s) in run.verdict(STEADY_STATE) {
        assert!(passed);
        assert_eq!(first, None);
        assert_eq!(worst, None);
        assert_eq!(checked_s, 0.0);
    }
}

#[test]
fn transient_holds_the_band_before_any_disturbance() {
    // 406 and 394 Hz: 1 Hz inside 393–407; every instant of the 5 s judged.
    let run = HandRun::new(5.0, |n| if n % 2 == 1 { 394.0 } else { 406.0 }, &[], &[]);
    for (passed, first, worst, checked_s) in run.verdict(TRANSIENT) {
        assert!(passed);
        assert_eq!(first, None);
        assert_margin(worst, 1.0);
        assert_checked(checked_s, 5.0);
    }
}

#[test]
fn transient_envelope_restarts_at_a_disturbance_and_returns_to_the_band() {
    // A disturbance at 1 s. 376 Hz 0.5 s after it (±25 Hz: margin 1), 419 Hz at 3 s after
    // (±20 Hz: 1), 409 Hz at 8 s after (±10 Hz: 1); then the band: 392.5 Hz at 12 s
    // (−0.5 Hz, the first violation) and 408 Hz at 13 s (−1 Hz, the worst).
    let frequency = |n| match n {
        150 => 376.0,
        400 => 419.0,
        900 => 409.0,
        1200 => 392.5,
        1300 => 408.0,
        _ => 400.0,
    };
    let run = HandRun::new(16.0, frequency, &[1.0], &[]);
    for (passed, first, worst, checked_s) in run.verdict(TRANSIENT) {
        assert!(!passed);
        assert_eq!(first, Some(12.0));
        assert_margin(worst, -1.0);
        assert_checked(checked_s, 16.0);
    }
}

#[test]
fn transient_envelope_narrows_at_exactly_one_and_five_seconds_after() {
    // A disturbance at 1 s: 424 Hz at 1.99 s is inside ±25 Hz (margin 1); 421 Hz at
    // exactly 2 s is under ±20 Hz (margin −1, the first violation); 411 Hz at exactly 6 s
    // is under ±10 Hz (margin −1).
    let frequency = |n| match n {
        199 => 424.0,
        200 => 421.0,
        600 => 411.0,
        _ => 400.0,
    };
    let run = HandRun::new(8.0, frequency, &[1.0], &[]);
    for (passed, first, worst, _) in run.verdict(TRANSIENT) {
        assert!(!passed);
        assert_eq!(first, Some(2.0));
        assert_margin(worst, -1.0);
    }
}

#[test]
fn settling_runs_to_the_last_instant_outside_two_percent() {
    // Disturbances at 1, 2 and 5 s. None leaves the band after 1 s: settling 0. After
    // 2 s, 390 Hz (2.5 % off) until 2.49 s: settling 0.49 s. After 5 s, 390 Hz to the
    // end: not settled.
    let frequency = |n| match n {
        200..250 => 390.0,
        500.. => 390.0,
        _ => 400.0,
    };
    let run = HandRun::new(6.0, frequency, &[1.0, 2.0, 5.0], &[]);
    let monitored: Vec<(f64, Option<f64>, bool)> = run
        .disturbances
        .iter()
        .map(|d| (d.time_s, d.settling_time_s, d.settled))
        .collect();
    let settled = |d: &[(f64, Option<f64>)]| d.iter().map(|(_, s)| s.is_some()).collect::<Vec<_>>();
    assert_eq!(
        monitored.iter().map(|d| d.2).collect::<Vec<_>>(),
        [true, true, false]
    );
    let both = [
        monitored
            .iter()
            .map(|&(t, s, _)| (t, s))
            .collect::<Vec<_>>(),
        run.reference.disturbances.clone(),
    ];
    for disturbances in both {
        assert_eq!(settled(&disturbances), [true, true, false]);
        let times: Vec<f64> = disturbances.iter().map(|d| d.0).collect();
        assert_eq!(times, [1.0, 2.0, 5.0]);
        approx::assert_abs_diff_eq!(disturbances[0].1.unwrap(), 0.0, epsilon = 1e-12);
        approx::assert_abs_diff_eq!(disturbances[1].1.unwrap(), 0.49, epsilon = 1e-9);
    }
}

#[test]
fn stop_and_saturation_times_count_each_step_until_the_next() {
    // 10 s. The actuator rests on a stop (|x| ≥ stroke − 1 µm) over steps 100–149, 150–159
    // (0.5 µm short) and 160–169 (the other stop): 0.7 s; 2 µm short at 170–179 is off
    // the stop, and the last point (at 10 s) stands for no time. The command lies beyond
    // the stroke from the tick at 3 s to the tick at 3.2 s: 0.2 s; from the tick at the
    // very end, for no time.
    let stroke = hand_setting().stroke_m;
    let x = |n| match n {
        100..150 => stroke,
        150..160 => stroke - 0.5e-6,
        160..170 => -stroke,
        170..180 => stroke - 2e-6,
        1000 => stroke,
        _ => 0.0,
    };
    let steps = (0..=1000)
        .map(|n| StepSample {
            omega_out: hand_setting().omega_ref,
            frequency: 400.0,
            x: x(n),
        })
        .collect();
    let ticks = (1..=100)
        .map(|k| (k * 10, matches!(k, 30 | 31 | 100)))
        .collect();
    let run = HandRun::of(Series { steps, ticks }, &[], &[]);
    for (stop_s, saturated_s) in [
        (
            run.metrics.actuator_at_stop_s,
            run.metrics.command_saturated_s,
        ),
        (run.reference.stop_s, run.reference.saturated_s),
    ] {
        approx::assert_abs_diff_eq!(stop_s, 0.7, epsilon = 1e-9);
        approx::assert_abs_diff_eq!(saturated_s, 0.2, epsilon = 1e-9);
    }
}

// A disturbance between two steps: MODEL.md §8 judges each instant against the most recent
// disturbance *before* it, and skips the window that contains t_d.

#[test]
fn transient_judges_the_instant_before_an_off_grid_disturbance_by_the_band() {
    // A load step at 2.004 s; 420 Hz at 2.000 s, an instant before it, where the band
    // 393–407 Hz still applies: margin 407 − 420 = −13 Hz, the first violation at 2 s.
    let run = HandRun::new(4.0, |n| if n == 200 { 420.0 } else { 400.0 }, &[2.004], &[]);
    for (passed, first, worst, _) in run.verdict(TRANSIENT) {
        assert!(!passed);
        assert_eq!(first, Some(2.0));
        assert_margin(worst, -13.0);
    }
}

#[test]
fn steady_state_skips_the_window_that_contains_an_off_grid_disturbance() {
    // A load step at 2.996 s lies in [2, 3): that window (420 Hz) is skipped, [3, 4)
    // (400 Hz, margin 7 Hz) is judged with [0, 1) and [1, 2): 3 s, passed.
    let run = HandRun::new(
        4.0,
        |n| if window(n) == 2 { 420.0 } else { 400.0 },
        &[2.996],
        &[],
    );
    for (passed, first, worst, checked_s) in run.verdict(STEADY_STATE) {
        assert!(passed);
        assert_eq!(first, None);
        assert_margin(worst, 7.0);
        approx::assert_abs_diff_eq!(checked_s, 3.0, epsilon = 1e-12);
    }
}

#[test]
fn transient_envelope_narrows_exactly_one_second_after_a_disturbance_whatever_the_rounding() {
    // A valid step of 1 ms, a load step at 0.025 s, and 421 Hz at step 1025 (t = 1.025 s),
    // exactly 1 s after it: ±20 Hz applies, margin 20 − 21 = −1 Hz, the first violation.
    let setting = Setting {
        step_s: 1e-3,
        ..hand_setting()
    };
    let steps = (0..=2000)
        .map(|n| {
            let frequency = if n == 1025 { 421.0 } else { 400.0 };
            StepSample {
                omega_out: frequency * 2.0 * std::f64::consts::PI / 4.0,
                frequency,
                x: 0.0,
            }
        })
        .collect();
    let series = Series {
        steps,
        ticks: Vec::new(),
    };
    let (_, _, verdicts) = monitored(&setting, &series, &[(0.025, DisturbanceKind::Load)], &[]);
    let reference = judge(&setting, &series, &[0.025], &[]);
    let transient = &verdicts[TRANSIENT];
    for (passed, first, worst) in [
        (
            transient.passed,
            transient.first_violation_s,
            transient.worst_margin,
        ),
        (
            reference.transient.passed,
            reference.transient.first_violation_s,
            reference.transient.worst_margin,
        ),
    ] {
        assert!(!passed);
        assert_eq!(first, Some(1025.0 * 1e-3));
        assert_margin(worst, -1.0);
    }
}

#[test]
fn disturbances_closer_than_the_gcu_period_merge_into_one() {
    // T_c = 0.1 s: load steps at 2.0 and 2.05 s and the cut-out start at 2.08 s all lie
    // within 0.1 s of 2.0 s and make one disturbance there; the cut-out end at 3 s makes
    // another. (Every event here is within T_c of the first, so the reading "closer than
    // T_c to the one it merges into" and "closer than T_c to its neighbour" agree.)
    let run = HandRun::new(5.0, |_| 400.0, &[2.0, 2.05], &[[2.08, 3.0]]);
    let monitored: Vec<(f64, Vec<DisturbanceKind>)> = run
        .disturbances
        .iter()
        .map(|d| (d.time_s, d.causes.clone()))
        .collect();
    assert_eq!(
        monitored,
        [
            (
                2.0,
                vec![DisturbanceKind::Load, DisturbanceKind::PidDisconnect]
            ),
            (3.0, vec![DisturbanceKind::PidReconnect]),
        ]
    );
    let times: Vec<f64> = run.reference.disturbances.iter().map(|d| d.0).collect();
    assert_eq!(times, [2.0, 3.0]);
}
