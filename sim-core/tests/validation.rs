//! Every validation rule of issue 2, each with the path and the message it reports.

use sim_core::{Feedforward, FeedforwardTable, FieldError, Scenario};

fn errors(s: Scenario) -> Vec<FieldError> {
    s.validate().expect_err("scenario should be rejected")
}

/// Asserts that `s` is rejected with an error at `field` whose message contains `words`.
fn rejects(s: Scenario, field: &str, words: &str) {
    let errs = errors(s);
    assert!(
        errs.iter()
            .any(|e| e.field == field && e.message.contains(words)),
        "no error at {field} containing {words:?}; got {errs:?}"
    );
}

fn with(f: impl FnOnce(&mut Scenario)) -> Scenario {
    let mut s = Scenario::default();
    f(&mut s);
    s
}

#[test]
fn the_defaults_are_valid() {
    Scenario::default().validate().unwrap();
}

#[test]
fn non_finite_numbers() {
    rejects(
        with(|s| s.hydraulics.leakage_coefficient = f64::NAN),
        "hydraulics.leakage_coefficient",
        "must be a finite number",
    );
    rejects(
        with(|s| s.controller.pid.kp = f64::INFINITY),
        "controller.pid.kp",
        "must be a finite number",
    );
    rejects(
        with(|s| s.load.power_kw = vec![[0.0, f64::NAN]]),
        "load.power_kw[0]",
        "finite",
    );
}

#[test]
fn negative_leakage_or_inertia() {
    rejects(
        with(|s| s.hydraulics.leakage_coefficient = -1e-12),
        "hydraulics.leakage_coefficient",
        "must be >= 0",
    );
    rejects(
        with(|s| s.generator.inertia_kgm2 = -0.1),
        "generator.inertia_kgm2",
        "must be >= 0",
    );
    rejects(
        with(|s| s.generator.motor_inertia_kgm2 = -0.1),
        "generator.motor_inertia_kgm2",
        "must be >= 0",
    );
}

#[test]
fn profile_times_decreasing() {
    rejects(
        with(|s| s.engine.n2_rpm = vec![[0.0, 11000.0], [5.0, 12000.0], [4.0, 12000.0]]),
        "engine.n2_rpm[2]",
        "times must not decrease: 4 s comes after 5 s",
    );
    rejects(
        with(|s| s.load.power_kw = vec![[2.0, 10.0], [1.0, 20.0]]),
        "load.power_kw[1]",
        "must not decrease",
    );
}

#[test]
fn an_engine_step_is_rejected_but_a_load_step_is_not() {
    rejects(
        with(|s| s.engine.n2_rpm = vec![[0.0, 11000.0], [5.0, 11000.0], [5.0, 12000.0]]),
        "engine.n2_rpm[2]",
        "write a steep ramp instead",
    );
    with(|s| s.load.power_kw = vec![[0.0, 10.0], [5.0, 10.0], [5.0, 40.0]])
        .validate()
        .unwrap();
}

#[test]
fn empty_profiles() {
    rejects(
        with(|s| s.engine.n2_rpm.clear()),
        "engine.n2_rpm",
        "at least one",
    );
    rejects(
        with(|s| s.load.power_kw.clear()),
        "load.power_kw",
        "at least one",
    );
}

#[test]
fn step_outside_its_range() {
    for step in [5e-8, 2e-3] {
        rejects(
            with(|s| s.solver.step_s = Some(step)),
            "solver.step_s",
            "must be between 0.0000001 and 0.001 s",
        );
    }
}

#[test]
fn duration_outside_its_range() {
    for duration in [0.0, -1.0, 3601.0] {
        rejects(
            with(|s| s.duration_s = duration),
            "duration_s",
            "must be greater than 0 s and at most 3600 s",
        );
    }
    with(|s| {
        s.duration_s = 3600.0;
        s.solver.output_interval_s = 0.01;
    })
    .validate()
    .unwrap();
}

#[test]
fn too_many_trace_samples() {
    // 3600 s at 1 ms would be 3,600,001 rows.
    rejects(
        with(|s| s.duration_s = 3600.0),
        "solver.output_interval_s",
        "at most 2000000",
    );
}

#[test]
fn intervals_that_are_not_whole_steps() {
    let given = |s: &mut Scenario| s.solver.step_s = Some(1e-5);
    rejects(
        with(|s| {
            given(s);
            s.solver.output_interval_s = 1.5e-5;
        }),
        "solver.output_interval_s",
        "whole multiple of solver.step_s",
    );
    rejects(
        with(|s| {
            given(s);
            s.controller.sample_s = 2.5e-5;
        }),
        "controller.sample_s",
        "whole multiple of solver.step_s",
    );
    rejects(
        with(|s| {
            given(s);
            s.duration_s = 1.000005;
        }),
        "duration_s",
        "whole multiple of solver.step_s",
    );
}

#[test]
fn a_chosen_step_divides_the_gcu_period_the_output_interval_and_the_run() {
    // The largest step at most 1e-4 s dividing T_c = 3e-4 s, 2.5e-4 s and 1 s: 5e-5 s
    // (T_c/6); the tolerance's model step at 0.01 Hz is above 1e-4 s.
    let s = with(|s| {
        s.controller.sample_s = 3e-4;
        s.solver.output_interval_s = 2.5e-4;
        s.duration_s = 1.0;
    })
    .validate()
    .unwrap();
    assert!((s.step_s() - 5e-5).abs() < 1e-18, "{}", s.step_s());
    assert_eq!(s.step().source, sim_core::StepSource::Chosen);
    // At the defaults: the GCU period itself.
    assert_eq!(with(|_| {}).validate().unwrap().step_s(), 1e-4);
    // A finer tolerance: the model's step, 1e-4·(1e-5/2.5e-4)^¼ = 4.5e-5 s, rounded
    // down to a divisor of T_c: 1e-4/3.
    let fine = with(|s| s.solver.tolerance_hz = 1e-5).validate().unwrap();
    assert!(
        (fine.step_s() - 1e-4 / 3.0).abs() < 1e-18,
        "{}",
        fine.step_s()
    );
}

#[test]
fn lengths_without_a_common_step_are_refused_at_the_step() {
    // 1e-4 s and 0.7 µs·√2 have no common divisor of at least 1e-7 s.
    rejects(
        with(|s| s.solver.output_interval_s = 7e-7 * std::f64::consts::SQRT_2),
        "solver.step_s",
        "no step between",
    );
}

#[test]
fn tolerances_the_model_cannot_meet_are_refused() {
    for tolerance in [1e-7, 0.0, -0.01, 2.0, f64::NAN] {
        rejects(
            with(|s| s.solver.tolerance_hz = tolerance),
            "solver.tolerance_hz",
            "",
        );
    }
}

#[test]
fn odd_or_zero_pole_count() {
    for poles in [0, 7] {
        rejects(
            with(|s| s.generator.poles = poles),
            "generator.poles",
            "must be an even number above 0",
        );
    }
}

#[test]
fn stroke_not_smaller_than_arm() {
    rejects(
        with(|s| s.actuator.stroke_m = 0.032),
        "actuator.stroke_m",
        "must be smaller than actuator.arm_m",
    );
}

#[test]
fn feedforward_table_not_increasing_in_speed() {
    let table = |points: Vec<[f64; 2]>| {
        with(|s| s.controller.feedforward = Feedforward::Table(FeedforwardTable { table: points }))
    };
    rejects(
        table(vec![[4000.0, 0.001], [6000.0, 0.0], [6000.0, -0.001]]),
        "controller.feedforward.table[2]",
        "input speeds must strictly increase",
    );
    rejects(
        table(vec![[4000.0, 0.01]]),
        "controller.feedforward.table[0]",
        "beyond the stroke",
    );
}

#[test]
fn unreachable_initial_states() {
    // The engine stopped anywhere in the profile.
    rejects(
        with(|s| s.engine.n2_rpm = vec![[0.0, 11000.0], [5.0, 0.0]]),
        "engine.n2_rpm[1]",
        "N2 must be above 0 rpm",
    );
    // Far below the overdrive range, the on-speed plate angle is beyond the stroke.
    rejects(
        with(|s| s.engine.n2_rpm = vec![[0.0, 2000.0]]),
        "engine.n2_rpm[0]",
        "cannot start on speed",
    );
    // A load that needs more than the relief pressure.
    rejects(
        with(|s| s.load.power_kw = vec![[0.0, 120.0]]),
        "load.power_kw[0]",
        "above the relief setting",
    );
}

#[test]
fn every_problem_is_reported_at_once() {
    let errs = errors(with(|s| {
        s.hydraulics.leakage_coefficient = -1.0;
        s.generator.poles = 3;
        s.engine.n2_rpm.clear();
        s.solver.step_s = Some(1.0);
    }));
    let fields: Vec<&str> = errs.iter().map(|e| e.field.as_str()).collect();
    for f in [
        "hydraulics.leakage_coefficient",
        "generator.poles",
        "engine.n2_rpm",
        "solver.step_s",
    ] {
        assert!(fields.contains(&f), "{f} missing from {fields:?}");
    }
}

#[test]
fn partial_json_fills_defaults_and_unknown_fields_are_errors() {
    let s = Scenario::from_json(r#"{"hydraulics": {"leakage_coefficient": 4e-12}}"#).unwrap();
    assert_eq!(s.hydraulics.leakage_coefficient, 4e-12);
    assert_eq!(s.hydraulics.pistons, 9);
    assert_eq!(s.duration_s, 20.0);
    assert_eq!(s.controller.feedforward, Feedforward::Auto);

    let err = Scenario::from_json(r#"{"hydraulics": {"leakage": 4e-12}}"#).unwrap_err();
    assert!(err.to_string().contains("unknown field `leakage`"), "{err}");

    let none = Scenario::from_json(r#"{"controller": {"feedforward": "none"}}"#).unwrap();
    assert_eq!(none.controller.feedforward, Feedforward::None);
    let table =
        Scenario::from_json(r#"{"controller": {"feedforward": {"table": [[4000, 0.001]]}}}"#)
            .unwrap();
    assert_eq!(
        table.controller.feedforward,
        Feedforward::Table(FeedforwardTable {
            table: vec![[4000.0, 0.001]]
        })
    );
}
