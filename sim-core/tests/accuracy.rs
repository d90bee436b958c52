//! Issue 19: the estimated error every result reports is honest. Against the error
//! measured from a run at a step ten times finer (the largest |Δf| over the trace
//! samples), the estimate is never below it and at most ten times above it: on every
//! transient preset at its chosen step, and on generated scenarios.

mod common;

use common::{column, valid};
use proptest::prelude::*;
use sim_core::{Accuracy, Analysis, Scenario, StepSource, TraceRecorder, preset, presets};

/// The run's accuracy, and its frequency error measured against a run at h/10.
fn measured(scenario: &Scenario) -> (Accuracy, f64) {
    let run = valid(scenario.clone());
    let mut trace = TraceRecorder::default();
    let outcome = sim_core::run(&run, &mut trace).expect("the run succeeds");
    let accuracy = outcome.accuracy.expect("a run reports its accuracy");
    let mut fine = scenario.clone();
    fine.solver.step_s = Some(accuracy.step_s / 10.0);
    let mut reference = TraceRecorder::default();
    sim_core::run(&valid(fine), &mut reference).expect("the reference succeeds");
    let [f, f_ref] = [&trace.rows, &reference.rows].map(|rows| column(rows, "frequency_hz"));
    assert_eq!(f.len(), f_ref.len());
    let error = f
        .iter()
        .zip(&f_ref)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    (accuracy, error)
}

/// The estimate within [1, 10] times the measured error. Below the rounding floor the
/// measured error is the rounding of the run ten times finer (with the ripple off, a run
/// at 1e-4 s can be within 1e-10 Hz of it), which no step's estimate can follow: there the
/// estimate is still never below it, and at most three floors (2·d + floor with d below
/// the floor).
fn assert_honest(name: &str, accuracy: &Accuracy, error: f64) {
    let estimate = accuracy.estimated_error_hz;
    let floor = sim_core::accuracy::ROUNDING_FLOOR_HZ;
    let above = if error >= floor {
        estimate <= 10.0 * error
    } else {
        estimate <= 3.0 * floor
    };
    assert!(
        estimate >= error && above,
        "{name}: estimate {estimate:.3e} Hz against a measured {error:.3e} Hz at {} s \
         (ratio {:.2})",
        accuracy.step_s,
        estimate / error
    );
}

#[test]
fn the_estimate_is_honest_on_every_preset() {
    for p in presets()
        .into_iter()
        .filter(|p| p.analysis == Analysis::Transient)
    {
        let (accuracy, error) = measured(&p.scenario);
        assert_eq!(accuracy.step_source, StepSource::Chosen, "{}", p.name);
        assert!(accuracy.within_tolerance, "{}: {accuracy:?}", p.name);
        assert!(accuracy.estimated_error_hz <= accuracy.tolerance_hz);
        assert_honest(p.name, &accuracy, error);
    }
}

#[test]
fn a_given_step_is_kept_and_its_error_estimated() {
    // b737-mission's first 10 s at a given 5e-5 s: the run keeps it, and says so.
    let mut s = preset("b737-mission").unwrap().scenario;
    s.duration_s = 10.0;
    s.solver.step_s = Some(5e-5);
    let (accuracy, error) = measured(&s);
    assert_eq!(accuracy.step_s, 5e-5);
    assert_eq!(accuracy.step_source, StepSource::Given);
    assert_eq!(accuracy.companion_step_s, 2.5e-5);
    assert_eq!(accuracy.why, "given as solver.step_s");
    assert_honest("b737-mission at 5e-5 s", &accuracy, error);
}

#[test]
fn a_tolerance_the_first_step_misses_is_met_by_halving_it() {
    // pid-disconnect with a quarter of its leakage: the hydraulic mode, barely damped,
    // rings when the PID cuts out, and the error at a step is some 20 times the preset's.
    // Asked for 2e-4 Hz, the model's first step is 1e-4·(2e-4/2.5e-4)^¼ = 9.5e-5 s,
    // rounded down to T_c/2 = 5e-5 s; its estimate (3.7e-3 Hz measured) misses, and so
    // does 2.5e-5 s's; 1.25e-5 s meets it. The result lists what it tried.
    let mut s = preset("pid-disconnect").unwrap().scenario;
    s.hydraulics.leakage_coefficient /= 4.0;
    s.solver.tolerance_hz = 2e-4;
    let (accuracy, error) = measured(&s);
    assert!(accuracy.within_tolerance, "{accuracy:?}");
    assert!(accuracy.estimated_error_hz <= 2e-4);
    assert_eq!(accuracy.rejected.first().map(|t| t.step_s), Some(5e-5));
    assert!(!accuracy.rejected.is_empty(), "{accuracy:?}");
    for pair in accuracy.rejected.windows(2) {
        assert_eq!(pair[1].step_s, pair[0].step_s / 2.0);
    }
    let last = accuracy.rejected.last().unwrap();
    assert_eq!(accuracy.step_s, last.step_s / 2.0);
    assert!(
        accuracy
            .rejected
            .iter()
            .all(|t| t.estimated_error_hz > 2e-4)
    );
    assert!(accuracy.why.contains("halved after"), "{}", accuracy.why);
    assert_honest("pid-disconnect, leakage/4, at 2e-4 Hz", &accuracy, error);
}

#[test]
fn a_trace_kept_by_the_observer_is_the_final_steps() {
    // The halved run's observer forgets the first try's rows: one row per sample of the
    // final run, at its own clock.
    let mut s = preset("pid-disconnect").unwrap().scenario;
    s.hydraulics.leakage_coefficient /= 4.0;
    s.solver.tolerance_hz = 2e-4;
    let samples = (s.duration_s / s.solver.output_interval_s).round() as usize + 1;
    let run = valid(s);
    let mut trace = TraceRecorder::default();
    let outcome = sim_core::run(&run, &mut trace).unwrap();
    let accuracy = outcome.accuracy.unwrap();
    assert!(!accuracy.rejected.is_empty(), "{accuracy:?}");
    assert_eq!(trace.rows.len(), samples);
    let times = column(&trace.rows, "time_s");
    assert!(times.windows(2).all(|w| w[1] > w[0]));
}

/// Scenarios of 1–3 s on the test stand: leakage, gains, a load step and an N2 ramp of
/// their own, ripple on or off, the default tolerance or a finer one.
fn scenarios() -> impl Strategy<Value = Scenario> {
    (
        (0.5f64..3.0, 0.3f64..2.0, 0.0f64..2.0, any::<bool>()),
        (0.0f64..60.0, 0.0f64..60.0, 0.2f64..0.8),
        (8_000.0f64..13_000.0, 8_000.0f64..13_000.0, 0.1f64..0.6),
        (1u32..4, prop_oneof![Just(0.01), Just(1e-3), Just(1e-4)]),
    )
        .prop_map(
            |(
                (leakage, kp, ki, ripple),
                (load_a, load_b, load_at),
                (n2_a, n2_b, ramp_at),
                (seconds, tolerance),
            )| {
                let mut s = preset("test-stand").unwrap().scenario;
                s.duration_s = f64::from(seconds);
                s.hydraulics.leakage_coefficient *= leakage;
                s.hydraulics.ripple = ripple;
                s.controller.pid.kp *= kp;
                s.controller.pid.ki *= ki;
                s.load.power_kw = vec![[0.0, load_a], [load_at, load_a], [load_at, load_b]];
                s.engine.n2_rpm = vec![[0.0, n2_a], [ramp_at, n2_a], [ramp_at + 0.3, n2_b]];
                s.solver.tolerance_hz = tolerance;
                s
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 24,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn the_estimate_is_honest_on_generated_scenarios(s in scenarios()) {
        let (accuracy, error) = measured(&s);
        prop_assert!(accuracy.within_tolerance, "{:?}", accuracy);
        assert_honest("generated", &accuracy, error);
    }
}
