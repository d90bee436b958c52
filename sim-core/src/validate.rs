//! Validation: the one way from a [`Scenario`] to a runnable [`ValidScenario`].
//!
//! Every rule is checked and every problem reported, each with the dotted path of the
//! field it concerns and a sentence a user understands.

use serde::Serialize;

use crate::accuracy;
use crate::drive::{Load, Plant};
use crate::gcu::FeedforwardMap;
use crate::scenario::{Analysis, Breakpoints, Feedforward, Scenario};

/// One problem with one field of a scenario.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct FieldError {
    /// Dotted path, e.g. `hydraulics.leakage_coefficient` or `engine.n2_rpm[2]`.
    pub field: String,
    pub message: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> FieldError {
        FieldError {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// `errors`, each at its path below `path` (`recording` + `csv` = `recording.csv`).
pub fn under(path: &str, errors: Vec<FieldError>) -> Vec<FieldError> {
    let mut c = Checker::new();
    c.at(path).extend(errors);
    c.errors
}

impl std::fmt::Display for FieldError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// A scenario that passed every rule; the only input the simulator accepts.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidScenario {
    scenario: Scenario,
    step: Step,
}

/// The step a run takes, and where it came from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Step {
    /// h, s.
    pub step_s: f64,
    pub source: StepSource,
}

/// Where a run's step came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum StepSource {
    /// `solver.step_s`.
    Given,
    /// Chosen from `solver.tolerance_hz` ([`crate::accuracy::choose_step`]).
    Chosen,
}

/// The finest and the coarsest step `solver.step_s` may give, s.
pub const MIN_STEP_S: f64 = 1e-7;
pub const MAX_STEP_S: f64 = 1e-3;

impl ValidScenario {
    /// The scenario as validated (defaults filled in).
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    pub fn into_scenario(self) -> Scenario {
        self.scenario
    }

    /// The step the run takes, s: `solver.step_s`, or the one chosen from the tolerance.
    pub fn step_s(&self) -> f64 {
        self.step.step_s
    }

    /// The step and where it came from.
    pub fn step(&self) -> Step {
        self.step
    }

    /// This scenario at another step (the accuracy's companion run, or a finer try):
    /// every length stays a whole multiple of it, since h/2^k divides what h divides.
    pub(crate) fn at_step(&self, step: Step) -> ValidScenario {
        ValidScenario {
            scenario: self.scenario.clone(),
            step,
        }
    }

    /// Integration steps `analysis` takes: what running it costs. A transient run is
    /// its steps at h and its accuracy companion's at h/2 ([`crate::accuracy`]): three
    /// times its duration's steps.
    pub fn steps(&self, analysis: Analysis) -> u64 {
        let s = &self.scenario;
        let whole = |v: f64| {
            whole_steps(v, self.step.step_s).expect("validated as a whole multiple of the step")
        };
        match analysis {
            Analysis::Transient => whole(s.duration_s).saturating_mul(accuracy::COST_FACTOR),
            Analysis::Characteristic => self
                .characteristic_runs()
                .saturating_mul(whole(s.characteristic.run_s)),
        }
    }

    /// Simulated seconds of the `characteristic` analysis: `run_s` at every input speed
    /// and every load torque.
    pub fn characteristic_s(&self) -> f64 {
        self.characteristic_runs() as f64 * self.scenario.characteristic.run_s
    }

    /// The characteristic's runs: one per input speed and load torque.
    pub fn characteristic_runs(&self) -> u64 {
        let spec = &self.scenario.characteristic;
        (spec.input_rpm.len() as u64).saturating_mul(spec.load_torque_nm.len() as u64)
    }

    /// Trace rows `analysis` emits (the characteristic emits none).
    pub fn trace_samples(&self, analysis: Analysis) -> u64 {
        match analysis {
            Analysis::Transient => crate::sim::sample_count(self) as u64,
            Analysis::Characteristic => 0,
        }
    }
}

/// The largest number of trace rows one run may produce.
pub const MAX_TRACE_SAMPLES: f64 = 2_000_000.0;
/// Relative tolerance for "a whole multiple of the step" (MODEL.md §4).
const MULTIPLE_TOLERANCE: f64 = 1e-9;

/// Whole steps in `value`, if it is a positive whole multiple of `step` (within 1e-9).
pub(crate) fn whole_steps(value: f64, step: f64) -> Option<u64> {
    let ratio = value / step;
    let n = ratio.round();
    (n >= 1.0 && (ratio - n).abs() <= MULTIPLE_TOLERANCE * n).then_some(n as u64)
}

/// Collects every problem of an input, each at the dotted path of its field.
///
/// Paths are built by scoping, never by hand: `checker.at("versions").index(2)` is a
/// [`Scope`] in which `push("name", …)` reports `versions[2].name`. The scope ends when it
/// is dropped. [`Checker::into_result`] hands back the checked value or every problem.
#[derive(Debug, Default)]
pub struct Checker {
    errors: Vec<FieldError>,
    /// The current scope's path, e.g. `versions[2]`; empty at the root.
    path: String,
}

/// A [`Checker`] narrowed to one field; every check through it is relative to that field.
pub struct Scope<'c> {
    checker: &'c mut Checker,
    /// The parent's path length, restored when the scope ends.
    parent_len: usize,
}

impl std::ops::Deref for Scope<'_> {
    type Target = Checker;

    fn deref(&self) -> &Checker {
        self.checker
    }
}

impl std::ops::DerefMut for Scope<'_> {
    fn deref_mut(&mut self) -> &mut Checker {
        self.checker
    }
}

impl Drop for Scope<'_> {
    fn drop(&mut self) {
        self.checker.path.truncate(self.parent_len);
    }
}

/// `base` and `field` joined as a dotted path: `a` + `b` = `a.b`, `a` + `[2]` = `a[2]`.
fn join(base: &str, field: &str) -> String {
    match (base.is_empty(), field.is_empty()) {
        (true, _) => field.to_string(),
        (_, true) => base.to_string(),
        _ if field.starts_with('[') => format!("{base}{field}"),
        _ => format!("{base}.{field}"),
    }
}

impl Checker {
    pub fn new() -> Checker {
        Checker::default()
    }

    /// The scope of `field` (a name, or a dotted path) below the current one.
    pub fn at(&mut self, field: &str) -> Scope<'_> {
        let parent_len = self.path.len();
        self.path = join(&self.path, field);
        Scope {
            checker: self,
            parent_len,
        }
    }

    /// The scope of item `index` of the current list.
    pub fn index(&mut self, index: usize) -> Scope<'_> {
        let parent_len = self.path.len();
        self.path.push_str(&format!("[{index}]"));
        Scope {
            checker: self,
            parent_len,
        }
    }

    /// The current scope's path (empty at the root).
    pub fn path(&self) -> &str {
        &self.path
    }

    /// A problem with `field`, relative to the current scope (`""`: the scope itself).
    pub fn push(&mut self, field: &str, message: impl Into<String>) {
        let field = join(&self.path, field);
        self.errors.push(FieldError::new(field, message));
    }

    /// Problems found elsewhere (a nested document's validation), their paths taken as
    /// relative to the current scope.
    pub fn extend(&mut self, errors: impl IntoIterator<Item = FieldError>) {
        for error in errors {
            self.push(&error.field, error.message);
        }
    }

    /// Problems so far, in every scope; compare two counts to see whether a part failed.
    pub fn error_count(&self) -> usize {
        self.errors.len()
    }

    pub fn is_clean(&self) -> bool {
        self.errors.is_empty()
    }

    /// `value` if nothing was reported, otherwise every problem.
    pub fn into_result<T>(self, value: T) -> Result<T, Vec<FieldError>> {
        if self.errors.is_empty() {
            Ok(value)
        } else {
            Err(self.errors)
        }
    }

    /// A finite number; false (and reported) otherwise.
    pub fn finite(&mut self, field: &str, value: f64) -> bool {
        if value.is_finite() {
            true
        } else {
            self.push(field, format!("must be a finite number, not {value}"));
            false
        }
    }

    pub fn positive(&mut self, field: &str, value: f64) {
        if self.finite(field, value) && value <= 0.0 {
            self.push(field, format!("must be greater than 0 (got {value})"));
        }
    }

    pub fn non_negative(&mut self, field: &str, value: f64) {
        if self.finite(field, value) && value < 0.0 {
            self.push(field, format!("must be >= 0 (got {value})"));
        }
    }

    pub fn within(&mut self, field: &str, value: f64, low: f64, high: f64, unit: &str) {
        if self.finite(field, value) && !(low..=high).contains(&value) {
            self.push(
                field,
                format!("must be between {low} and {high} {unit} (got {value})"),
            );
        }
    }

    /// Text of at most `max` characters; false (and reported) otherwise.
    pub fn max_chars(&mut self, field: &str, text: &str, max: usize) -> bool {
        if text.chars().count() > max {
            self.push(field, format!("must be at most {max} characters"));
            false
        } else {
            true
        }
    }
}

/// A breakpoint list at `field`: not empty, finite, times non-decreasing; `steps_allowed`
/// says whether two points may share a time. Returns whether the list is usable.
fn check_profile(c: &mut Checker, field: &str, points: &Breakpoints, steps_allowed: bool) -> bool {
    let before = c.error_count();
    let mut list = c.at(field);
    if points.is_empty() {
        list.push("", "must have at least one [time_s, value] point");
    }
    for (i, [t, v]) in points.iter().copied().enumerate() {
        let mut point = list.index(i);
        if !t.is_finite() || !v.is_finite() {
            point.push("", "time and value must be finite numbers");
            continue;
        }
        if t < 0.0 {
            point.push("", format!("time must be >= 0 s (got {t})"));
        }
        if i > 0 {
            let previous = points[i - 1][0];
            if t < previous {
                point.push(
                    "",
                    format!("times must not decrease: {t} s comes after {previous} s"),
                );
            } else if t == previous && !steps_allowed {
                point.push(
                    "",
                    format!(
                        "two points at {t} s make a step; a shaft speed cannot jump, \
                         write a steep ramp instead"
                    ),
                );
            }
        }
    }
    drop(list);
    c.error_count() == before
}

impl Scenario {
    /// Checks every rule of MODEL.md §2–§5 and returns every problem found.
    pub fn validate(self) -> Result<ValidScenario, Vec<FieldError>> {
        let mut c = Checker::new();
        let s = &self;

        if c.finite("duration_s", s.duration_s) && !(s.duration_s > 0.0 && s.duration_s <= 3600.0) {
            c.push(
                "duration_s",
                format!(
                    "must be greater than 0 s and at most 3600 s (got {})",
                    s.duration_s
                ),
            );
        }
        c.positive("solver.output_interval_s", s.solver.output_interval_s);
        c.positive("controller.sample_s", s.controller.sample_s);
        c.within(
            "solver.tolerance_hz",
            s.solver.tolerance_hz,
            accuracy::MIN_TOLERANCE_HZ,
            accuracy::MAX_TOLERANCE_HZ,
            "Hz",
        );
        let step = match s.solver.step_s {
            Some(h) => {
                c.within("solver.step_s", h, MIN_STEP_S, MAX_STEP_S, "s");
                (h.is_finite() && (MIN_STEP_S..=MAX_STEP_S).contains(&h)).then_some(Step {
                    step_s: h,
                    source: StepSource::Given,
                })
            }
            // The choice needs the lengths it divides; each is reported above if bad.
            None if c.is_clean() => match accuracy::choose_step(s) {
                Ok(h) => Some(Step {
                    step_s: h,
                    source: StepSource::Chosen,
                }),
                Err(message) => {
                    c.push("solver.step_s", message);
                    None
                }
            },
            None => None,
        };
        if let Some(step) = step {
            let h = step.step_s;
            let multiples = [
                ("duration_s", s.duration_s),
                ("solver.output_interval_s", s.solver.output_interval_s),
                ("controller.sample_s", s.controller.sample_s),
                ("characteristic.run_s", s.characteristic.run_s),
                ("characteristic.average_s", s.characteristic.average_s),
            ];
            for (field, value) in multiples {
                if value.is_finite() && value > 0.0 && whole_steps(value, h).is_none() {
                    c.push(
                        field,
                        format!("must be a whole multiple of solver.step_s = {h} s (got {value})"),
                    );
                }
            }
        }
        let interval = s.solver.output_interval_s;
        if s.duration_s.is_finite() && interval.is_finite() && interval > 0.0 {
            let samples = (s.duration_s / interval).floor() + 1.0;
            if samples > MAX_TRACE_SAMPLES {
                c.push(
                    "solver.output_interval_s",
                    format!(
                        "gives {samples} trace samples over {} s; at most {MAX_TRACE_SAMPLES} \
                         are kept, so use an interval of at least {} s",
                        s.duration_s,
                        s.duration_s / (MAX_TRACE_SAMPLES - 1.0)
                    ),
                );
            }
        }

        c.positive("engine.gearbox_ratio", s.engine.gearbox_ratio);
        c.positive("engine.n2_rated_rpm", s.engine.n2_rated_rpm);
        let engine_ok = check_profile(&mut c, "engine.n2_rpm", &s.engine.n2_rpm, false);
        if engine_ok {
            let mut n2 = c.at("engine.n2_rpm");
            for (i, [_, rpm]) in s.engine.n2_rpm.iter().enumerate() {
                if *rpm <= 0.0 {
                    n2.index(i).push(
                        "",
                        format!(
                            "N2 must be above 0 rpm everywhere: the drive cannot be on speed \
                             with the engine stopped (got {rpm})"
                        ),
                    );
                }
            }
        }
        if check_profile(&mut c, "load.power_kw", &s.load.power_kw, true) {
            let mut power = c.at("load.power_kw");
            for (i, [_, kw]) in s.load.power_kw.iter().enumerate() {
                if *kw < 0.0 {
                    power
                        .index(i)
                        .push("", format!("load power must be >= 0 kW (got {kw})"));
                }
            }
        }

        c.non_negative("drive.carrier_ratio", s.drive.carrier_ratio);
        c.positive("drive.ring_ratio", s.drive.ring_ratio);
        c.positive("drive.pump_ratio", s.drive.pump_ratio);

        let hy = &s.hydraulics;
        if hy.pistons < 3 {
            c.push(
                "hydraulics.pistons",
                format!("must be at least 3 (got {})", hy.pistons),
            );
        }
        c.positive("hydraulics.piston_area_m2", hy.piston_area_m2);
        c.positive("hydraulics.pitch_radius_m", hy.pitch_radius_m);
        if c.finite("hydraulics.motor_angle_deg", hy.motor_angle_deg)
            && !(hy.motor_angle_deg > 0.0 && hy.motor_angle_deg < 45.0)
        {
            c.push(
                "hydraulics.motor_angle_deg",
                format!(
                    "must be above 0 and below 45 degrees (got {})",
                    hy.motor_angle_deg
                ),
            );
        }
        c.non_negative("hydraulics.leakage_coefficient", hy.leakage_coefficient);
        c.positive("hydraulics.bulk_modulus_pa", hy.bulk_modulus_pa);
        c.positive("hydraulics.loop_volume_m3", hy.loop_volume_m3);
        c.positive("hydraulics.relief_pressure_pa", hy.relief_pressure_pa);
        c.non_negative("hydraulics.relief_coefficient", hy.relief_coefficient);
        c.non_negative("hydraulics.pump_viscous_nms", hy.pump_viscous_nms);
        c.non_negative("hydraulics.motor_viscous_nms", hy.motor_viscous_nms);

        let g = &s.generator;
        if g.poles == 0 || g.poles % 2 == 1 {
            c.push(
                "generator.poles",
                format!(
                    "must be an even number above 0: poles come in pairs (got {})",
                    g.poles
                ),
            );
        }
        c.positive("generator.frequency_hz", g.frequency_hz);
        c.non_negative("generator.inertia_kgm2", g.inertia_kgm2);
        c.non_negative("generator.motor_inertia_kgm2", g.motor_inertia_kgm2);
        if g.inertia_kgm2 == 0.0 && g.motor_inertia_kgm2 == 0.0 {
            c.push(
                "generator.motor_inertia_kgm2",
                "the motor and generator inertias cannot both be 0",
            );
        }
        c.non_negative("generator.windage_nms", g.windage_nms);

        let a = &s.actuator;
        c.positive("actuator.arm_m", a.arm_m);
        c.positive("actuator.stroke_m", a.stroke_m);
        if a.arm_m.is_finite() && a.stroke_m.is_finite() && a.stroke_m >= a.arm_m {
            c.push(
                "actuator.stroke_m",
                format!(
                    "must be smaller than actuator.arm_m = {} m: the swash angle is asin(x/arm) \
                     (got {})",
                    a.arm_m, a.stroke_m
                ),
            );
        }
        c.positive("actuator.time_constant_s", a.time_constant_s);
        c.positive("actuator.max_rate_m_s", a.max_rate_m_s);

        let ctl = &s.controller;
        c.finite("controller.pid.kp", ctl.pid.kp);
        c.finite("controller.pid.ki", ctl.pid.ki);
        c.finite("controller.pid.kd", ctl.pid.kd);
        c.non_negative(
            "controller.pid.derivative_filter_s",
            ctl.pid.derivative_filter_s,
        );
        if let Feedforward::Table(table) = &ctl.feedforward {
            let field = "controller.feedforward.table";
            if table.table.is_empty() {
                c.push(
                    field,
                    "must have at least one [input_rpm, actuator_m] point",
                );
            }
            let mut rows = c.at(field);
            for (i, [rpm, x]) in table.table.iter().copied().enumerate() {
                let mut row = rows.index(i);
                if !rpm.is_finite() || !x.is_finite() {
                    row.push("", "speed and position must be finite numbers");
                    continue;
                }
                if i > 0 && rpm <= table.table[i - 1][0] {
                    row.push(
                        "",
                        format!(
                            "input speeds must strictly increase: {rpm} rpm comes after {} rpm",
                            table.table[i - 1][0]
                        ),
                    );
                }
                if a.stroke_m.is_finite() && x.abs() > a.stroke_m {
                    row.push(
                        "",
                        format!(
                            "actuator position {x} m is beyond the stroke ±{} m",
                            a.stroke_m
                        ),
                    );
                }
            }
        }
        {
            let mut windows = c.at("controller.pid_disconnected");
            for (i, [t0, t1]) in ctl.pid_disconnected.iter().copied().enumerate() {
                if !t0.is_finite() || !t1.is_finite() {
                    windows
                        .index(i)
                        .push("", "window times must be finite numbers");
                } else if t0 < 0.0 || t1 <= t0 {
                    windows.index(i).push(
                        "",
                        format!("a window [t0, t1] needs 0 <= t0 < t1 (got [{t0}, {t1}])"),
                    );
                }
            }
        }

        let ch = &s.characteristic;
        if ch.input_rpm.is_empty() {
            c.push(
                "characteristic.input_rpm",
                "must list at least one input speed",
            );
        }
        for (i, rpm) in ch.input_rpm.iter().enumerate() {
            c.at("characteristic.input_rpm").index(i).positive("", *rpm);
        }
        if ch.load_torque_nm.len() < 2 {
            c.push(
                "characteristic.load_torque_nm",
                "must list at least two load torques to fit a slope",
            );
        }
        for (i, t) in ch.load_torque_nm.iter().enumerate() {
            c.at("characteristic.load_torque_nm")
                .index(i)
                .non_negative("", *t);
        }
        c.positive("characteristic.run_s", ch.run_s);
        c.positive("characteristic.average_s", ch.average_s);
        if ch.average_s > ch.run_s {
            c.push(
                "characteristic.average_s",
                format!("must not exceed characteristic.run_s = {} s", ch.run_s),
            );
        }

        // The on-speed initial state (MODEL.md §5) needs every parameter it reads to be sane.
        if c.is_clean() {
            check_initial_state(&mut c, s);
        }
        c.into_result(())?;
        Ok(ValidScenario {
            step: step.expect("a clean check has a step"),
            scenario: self,
        })
    }
}

/// MODEL.md §5: the drive must be able to start on speed, and the GCU bumplessly.
fn check_initial_state(c: &mut Checker, s: &Scenario) {
    let plant = Plant::new(s);
    let n2_0 = crate::profile::Profile::new(&s.engine.n2_rpm).value(0.0);
    let power_0 = crate::profile::Profile::new(&s.load.power_kw).value(0.0) * 1e3;
    let init = plant.on_speed(plant.input_omega(n2_0), Load::Power(power_0));
    let stroke = s.actuator.stroke_m;
    if !init.actuator_m.is_finite() || init.actuator_m.abs() > stroke {
        c.push(
            "engine.n2_rpm[0]",
            format!(
                "the drive cannot start on speed: at {:.0} input rpm it needs the actuator at \
                 {:.2} mm, beyond the stroke ±{:.2} mm",
                plant.input_rpm(n2_0),
                init.actuator_m * 1e3,
                stroke * 1e3
            ),
        );
        return;
    }
    if init.pressure_pa.abs() > s.hydraulics.relief_pressure_pa {
        c.push(
            "load.power_kw[0]",
            format!(
                "the drive cannot start on speed: carrying the initial load needs {:.1} MPa, \
                 above the relief setting {:.1} MPa",
                init.pressure_pa * 1e-6,
                s.hydraulics.relief_pressure_pa * 1e-6
            ),
        );
        return;
    }
    let feedforward = FeedforwardMap::new(s, &plant);
    let integrator = init.actuator_m - feedforward.position_m(plant.input_rpm(n2_0));
    if integrator.abs() > stroke {
        c.push(
            "controller.feedforward",
            format!(
                "the PID integrator would have to start at {:.2} mm to hold the on-speed \
                 position, beyond the stroke ±{:.2} mm",
                integrator * 1e3,
                stroke * 1e3
            ),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_name_their_fields_by_dotted_path() {
        let mut c = Checker::new();
        c.push("name", "root field");
        {
            let mut versions = c.at("versions");
            versions.index(2).push("name", "in a list item");
            versions.index(3).at("scenario").extend([
                FieldError::new("hydraulics.pistons", "nested"),
                FieldError::new("", "the document itself"),
            ]);
            versions.push("", "the list itself");
        }
        c.at("engine.n2_rpm").index(0).positive("", -1.0);
        c.max_chars("label", "abc", 2);
        let fields: Vec<String> = c
            .into_result(())
            .unwrap_err()
            .into_iter()
            .map(|e| e.field)
            .collect();
        assert_eq!(
            fields,
            [
                "name",
                "versions[2].name",
                "versions[3].scenario.hydraulics.pistons",
                "versions[3].scenario",
                "versions",
                "engine.n2_rpm[0]",
                "label",
            ]
        );
    }

    #[test]
    fn a_run_costs_its_steps() {
        let mut scenario = Scenario {
            duration_s: 3600.0,
            ..Scenario::default()
        };
        scenario.solver.output_interval_s = 0.01;
        scenario.characteristic.run_s = 1.5;
        let valid = scenario.validate().unwrap();
        // At the chosen step of 0.1 ms one hour is 3.6e7 steps, and its companion's at
        // 0.05 ms 7.2e7 (and 360,001 samples at 10 ms); the default characteristic is 6
        // speeds × 9 torques × 1.5 s = 81 s, 8.1e5 steps.
        assert_eq!(valid.step_s(), 1e-4);
        assert_eq!(valid.steps(Analysis::Transient), 108_000_000);
        assert_eq!(valid.trace_samples(Analysis::Transient), 360_001);
        assert_eq!(valid.characteristic_runs(), 54);
        assert_eq!(valid.characteristic_s(), 81.0);
        assert_eq!(valid.steps(Analysis::Characteristic), 810_000);
        assert_eq!(valid.trace_samples(Analysis::Characteristic), 0);
    }

    #[test]
    fn a_clean_checker_hands_back_its_value() {
        let mut c = Checker::new();
        c.within("x", 5.0, 0.0, 10.0, "s");
        assert!(c.at("y").finite("", 1.0));
        assert_eq!(c.path(), "");
        assert_eq!(c.into_result(7), Ok(7));
    }
}
