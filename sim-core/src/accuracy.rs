//! Accuracy, not step count (issue 19): a run's step comes from the accuracy asked of it,
//! `solver.tolerance_hz`, and every transient result says how accurate it is.
//!
//! # The estimate
//!
//! Each run at step h has a companion at h/2, the same scenario to the letter. With d the
//! largest |f_h − f_{h/2}| over the trace samples (every `solver.output_interval_s`), the
//! estimated error of the run at h is
//!
//!   E = 2·d + [`ROUNDING_FLOOR_HZ`].
//!
//! Why 2·d: if the error shrinks as h^p with p ≥ 1, the true error e_h satisfies
//! d ≥ e_h − e_{h/2} ≥ e_h·(1 − 2^−p) ≥ e_h/2, so 2·d ≥ e_h; and d ≤ e_h·(1 + 2^−p), so
//! 2·d ≤ 4·e_h in the worst case, 2.1·e_h at RK4's p = 4. An order-corrected d/(2^p − 1)
//! would be tighter but is unsafe wherever the order drops (a kink RK4 straddles: the
//! actuator's rate limit taking hold within a step, the relief valve opening); 2·d is not.
//! The floor covers what no step removes: runs at different steps differ by their
//! rounding, about 1e-8 Hz on the presets' 40-s runs.
//!
//! The tests `the_estimate_is_honest_on_every_preset` and `…_on_generated_scenarios`
//! (`tests/accuracy.rs`) hold E to within [1, 10] times the error measured against a run
//! at a step ten times finer.
//!
//! # The choice
//!
//! When `solver.step_s` is absent, the step is the largest h = `controller.sample_s`/k
//! (k = 1, 2, …) that divides the output interval, the run's length and the
//! characteristic's lengths, and that is at most [`LARGEST_CHOSEN_STEP_S`] and at most
//! what the calibrated error model gives for the tolerance ([`model_step`]). The run then
//! checks itself: if E exceeds the tolerance, it runs again at h/2 (at most
//! [`MAX_HALVINGS`] times), and the result says which steps were tried.
//!
//! What sets the error, measured (BENCHMARKS.md, "The frequency error against the step"):
//! with the ripple's cusps split out of the steps (`Ripple::cusp_within`), RK4 keeps its
//! fourth order; what is left is the ripple's arcs at the run's shaft speeds and the
//! kinks of the actuator's rate limit when the PID is cut out or back in. The worst
//! preset (pid-disconnect) has E = 2.3e-4 Hz at 1e-4 s, b737-mission 1.0e-6 Hz.

use serde::Serialize;

use crate::sim::{Kernel, Outcome, SimError};
use crate::trace::idx;
use crate::validate::{MIN_STEP_S, Step, StepSource, ValidScenario, whole_steps};
use crate::{Flow, Observer, Scenario, TraceRow};

/// `solver.tolerance_hz`'s default: MODEL.md §6's convergence rule, 0.01 Hz.
pub const DEFAULT_TOLERANCE_HZ: f64 = 0.01;
/// The finest tolerance a run can be held to, Hz: 20 times the rounding floor, below which
/// the estimate cannot tell the step's error from rounding at any step.
pub const MIN_TOLERANCE_HZ: f64 = 1e-6;
/// The loosest tolerance accepted, Hz: beyond it the frequency trace is no measurement.
pub const MAX_TOLERANCE_HZ: f64 = 1.0;
/// The largest step the choice takes, s: the largest measured on every preset, and the
/// GCU period at the defaults (a step may not exceed it).
pub const LARGEST_CHOSEN_STEP_S: f64 = 1e-4;
/// The estimate's floor, Hz: what runs at different steps differ by in rounding.
pub const ROUNDING_FLOOR_HZ: f64 = 2e-8;
/// How many times a chosen step is halved when its estimate exceeds the tolerance.
pub const MAX_HALVINGS: usize = 3;
/// What a transient run costs in steps, in steps of its duration at h: the run, and its
/// companion's twice as many.
pub const COST_FACTOR: u64 = 3;

/// The error model's calibration: the largest estimate of the presets at
/// [`CALIBRATION_STEP_S`] (pid-disconnect, 2.3e-4 Hz), rounded up.
const CALIBRATION_ERROR_HZ: f64 = 2.5e-4;
const CALIBRATION_STEP_S: f64 = 1e-4;

/// The step the calibrated model gives for a tolerance, s: E(h) = E_cal·(h/h_cal)⁴, RK4's
/// order, solved for E(h) = tolerance.
pub fn model_step(tolerance_hz: f64) -> f64 {
    CALIBRATION_STEP_S * (tolerance_hz / CALIBRATION_ERROR_HZ).powf(0.25)
}

/// The largest step the choice may take for a tolerance, s: the largest measured, and
/// the model's.
fn step_cap(tolerance_hz: f64) -> f64 {
    LARGEST_CHOSEN_STEP_S.min(model_step(tolerance_hz))
}

/// The chosen step for a scenario without `solver.step_s` (see the module's doc), or a
/// sentence saying why there is none. The lengths it divides must be positive and finite.
pub(crate) fn choose_step(s: &Scenario) -> Result<f64, String> {
    let cap = step_cap(s.solver.tolerance_hz);
    let period = s.controller.sample_s;
    let lengths = [
        s.duration_s,
        s.solver.output_interval_s,
        s.characteristic.run_s,
        s.characteristic.average_s,
    ];
    let first = (period / cap * (1.0 - 1e-12)).ceil().max(1.0) as u64;
    for k in first..first.saturating_add(100_000) {
        let h = period / k as f64;
        if h < MIN_STEP_S {
            break;
        }
        if lengths.iter().all(|&v| whole_steps(v, h).is_some()) {
            return Ok(h);
        }
    }
    Err(format!(
        "no step between {MIN_STEP_S} s and {cap} s divides controller.sample_s = {period} s, \
         solver.output_interval_s = {} s, duration_s = {} s and the characteristic's run_s \
         and average_s; give the step here, or make those lengths multiples of a common step",
        s.solver.output_interval_s, s.duration_s
    ))
}

/// How accurate a transient result is, and why it was computed at its step.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Accuracy {
    /// The step the result was computed at, s.
    pub step_s: f64,
    /// `given` (solver.step_s) or `chosen` (from the tolerance).
    pub step_source: StepSource,
    /// Why this step, in a sentence.
    pub why: String,
    /// `solver.tolerance_hz`.
    pub tolerance_hz: f64,
    /// E = 2·d + floor (2e-8 Hz): the estimated largest error of the frequency trace, Hz.
    pub estimated_error_hz: f64,
    /// Whether E is within the tolerance.
    pub within_tolerance: bool,
    /// The companion run's step, h/2, s.
    pub companion_step_s: f64,
    /// d: the largest |f_h − f_{h/2}| over the trace samples, Hz.
    pub companion_difference_hz: f64,
    /// The chosen steps tried before this one, whose estimates exceeded the tolerance.
    pub rejected: Vec<Trial>,
}

/// A step tried and its estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Trial {
    pub step_s: f64,
    pub estimated_error_hz: f64,
}

/// E from d.
pub fn estimate(difference_hz: f64) -> f64 {
    2.0 * difference_hz + ROUNDING_FLOOR_HZ
}

/// A run's share of the progress it reports: the companion's first, then the run's.
const COMPANION_SHARE: f64 = 2.0 / 3.0;

/// The companion's observer: keeps the frequency of each trace sample and passes progress
/// (and a stop) through, as the first two thirds of the run's.
pub(crate) struct Companion<'a, O: Observer> {
    pub observer: &'a mut O,
    pub frequencies: Vec<f64>,
}

impl<'a, O: Observer> Companion<'a, O> {
    pub fn new(observer: &'a mut O, samples: usize) -> Companion<'a, O> {
        Companion {
            observer,
            frequencies: Vec::with_capacity(samples),
        }
    }
}

impl<O: Observer> Observer for Companion<'_, O> {
    fn sample(&mut self, row: &TraceRow) {
        self.frequencies.push(row[idx::FREQUENCY]);
    }

    fn progress(&mut self, fraction_done: f64) -> Flow {
        self.observer.progress(COMPANION_SHARE * fraction_done)
    }
}

/// The run's observer: passes every row on, and measures d against the companion's
/// frequencies sample by sample.
pub(crate) struct Compared<'a, O: Observer> {
    pub observer: &'a mut O,
    companion: &'a [f64],
    next: usize,
    pub difference_hz: f64,
}

impl<'a, O: Observer> Compared<'a, O> {
    pub fn new(observer: &'a mut O, companion: &'a [f64]) -> Compared<'a, O> {
        Compared {
            observer,
            companion,
            next: 0,
            difference_hz: 0.0,
        }
    }
}

impl<O: Observer> Observer for Compared<'_, O> {
    fn sample(&mut self, row: &TraceRow) {
        // Both runs sample at the same instants, the output interval being a whole
        // multiple of h: sample i of one is sample i of the other.
        if let Some(f) = self.companion.get(self.next) {
            self.difference_hz = self.difference_hz.max((row[idx::FREQUENCY] - f).abs());
        }
        self.next += 1;
        self.observer.sample(row);
    }

    fn progress(&mut self, fraction_done: f64) -> Flow {
        self.observer
            .progress(COMPANION_SHARE + (1.0 - COMPANION_SHARE) * fraction_done)
    }
}

/// What one try at a step gave: the run's outcome and d.
pub(crate) type Tried = Result<(Outcome, f64), SimError>;

/// The accuracy of `outcome`, run at `step` with difference d after `rejected`; or, if its
/// estimate misses the tolerance and the step was chosen and may still be halved, the next
/// step to try.
pub(crate) fn judge(
    scenario: &ValidScenario,
    step: Step,
    difference_hz: f64,
    rejected: &[Trial],
) -> Result<Accuracy, Step> {
    let s = scenario.scenario();
    let tolerance = s.solver.tolerance_hz;
    let estimated = estimate(difference_hz);
    let within = estimated <= tolerance;
    let finer = step.step_s / 2.0;
    if !within
        && step.source == StepSource::Chosen
        && rejected.len() < MAX_HALVINGS
        && finer >= MIN_STEP_S
    {
        return Err(Step {
            step_s: finer,
            source: StepSource::Chosen,
        });
    }
    let why = match step.source {
        StepSource::Given => "given as solver.step_s".to_owned(),
        StepSource::Chosen => {
            let cap = step_cap(tolerance);
            let mut why = format!(
                "chosen: the largest step dividing controller.sample_s ({} s), the output \
                 interval and the run, at most {cap:.3e} s (the largest measured step, 1e-4 s, \
                 and the calibrated error model's step for {tolerance} Hz)",
                s.controller.sample_s
            );
            if !rejected.is_empty() {
                let steps: Vec<String> = rejected
                    .iter()
                    .map(|t| format!("{:e} s ({:.2e} Hz)", t.step_s, t.estimated_error_hz))
                    .collect();
                why.push_str(&format!(
                    ", halved after {} whose estimates exceeded the tolerance",
                    steps.join(", ")
                ));
            }
            if !within {
                why.push_str(
                    "; its estimate still exceeds the tolerance after the halvings allowed: \
                     give a finer solver.step_s or a looser solver.tolerance_hz",
                );
            }
            why
        }
    };
    Ok(Accuracy {
        step_s: step.step_s,
        step_source: step.source,
        why,
        tolerance_hz: tolerance,
        estimated_error_hz: estimated,
        within_tolerance: within,
        companion_step_s: finer,
        companion_difference_hz: difference_hz,
        rejected: rejected.to_vec(),
    })
}

/// The companion of a run at `step`: at h/2, given.
pub(crate) fn companion(scenario: &ValidScenario, step: Step) -> ValidScenario {
    scenario.at_step(Step {
        step_s: step.step_s / 2.0,
        source: StepSource::Given,
    })
}

/// One try at `step`: the companion at h/2, then the run at h compared with it.
pub(crate) fn try_step<O: Observer>(
    kernel: Kernel,
    scenario: &ValidScenario,
    step: Step,
    observer: &mut O,
) -> Tried {
    // The scenario itself at its own step (the first try); a copy only at another.
    let at = if step == scenario.step() {
        std::borrow::Cow::Borrowed(scenario)
    } else {
        std::borrow::Cow::Owned(scenario.at_step(step))
    };
    let mut companion_observer = Companion::new(observer, crate::sim::sample_count(&at));
    crate::sim::run_fixed_on(kernel, &companion(scenario, step), &mut companion_observer)?;
    let frequencies = companion_observer.frequencies;
    let mut compared = Compared::new(observer, &frequencies);
    let outcome = crate::sim::run_fixed_on(kernel, &at, &mut compared)?;
    let difference = compared.difference_hz;
    Ok((outcome, difference))
}

/// Tries steps from `step` on until one is judged (see [`judge`]), restarting the
/// observer before each new try; `first` is a first try already made.
pub(crate) fn settle<O: Observer>(
    kernel: Kernel,
    scenario: &ValidScenario,
    mut step: Step,
    observer: &mut O,
    first: Option<(Outcome, f64)>,
) -> Result<Outcome, SimError> {
    let mut rejected = Vec::new();
    let mut tried = first;
    loop {
        let (mut outcome, difference) = match tried.take() {
            Some(t) => t,
            None => try_step(kernel, scenario, step, observer)?,
        };
        match judge(scenario, step, difference, &rejected) {
            Ok(accuracy) => {
                outcome.accuracy = Some(accuracy);
                return Ok(outcome);
            }
            Err(finer) => {
                rejected.push(Trial {
                    step_s: step.step_s,
                    estimated_error_hz: estimate(difference),
                });
                step = finer;
                observer.restart(step.step_s);
            }
        }
    }
}

/// [`crate::run`] on the given kernel: the tries of [`settle`] from the scenario's step.
pub(crate) fn run_on<O: Observer>(
    kernel: Kernel,
    scenario: &ValidScenario,
    observer: &mut O,
) -> Result<Outcome, SimError> {
    settle(kernel, scenario, scenario.step(), observer, None)
}
