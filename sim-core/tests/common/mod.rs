//! What the integration tests share: building valid scenarios, reading trace columns, and
//! holding two runs of one scenario to each other within rounding.

#![allow(dead_code)] // each test binary uses its own part

use sim_core::trace::channel_index;
use sim_core::{Outcome, Scenario, SimError, TraceRow, ValidScenario};

pub fn valid(s: Scenario) -> ValidScenario {
    s.validate().expect("scenario is valid")
}

pub fn column(rows: &[TraceRow], name: &str) -> Vec<f64> {
    let i = channel_index(name).expect("channel exists");
    rows.iter().map(|r| r[i]).collect()
}

/// Every number of two JSON values of one shape, with its path; anything else must be
/// equal (the verdicts' names and passes, the disturbances' kinds).
pub fn numbers(
    a: &serde_json::Value,
    b: &serde_json::Value,
    path: String,
    out: &mut Vec<(String, f64, f64)>,
) {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            out.push((path, x.as_f64().unwrap(), y.as_f64().unwrap()))
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: lengths differ");
            for (i, (x, y)) in x.iter().zip(y).enumerate() {
                numbers(x, y, format!("{path}[{i}]"), out);
            }
        }
        (Value::Object(x), Value::Object(y)) => {
            assert_eq!(x.len(), y.len(), "{path}: fields differ");
            for (k, x) in x {
                numbers(x, &y[k], format!("{path}.{k}"), out);
            }
        }
        (x, y) => assert_eq!(x, y, "{path}"),
    }
}

/// Two outcomes of one scenario that may differ by rounding only (another kernel, or a
/// lane of the ensemble): the same verdicts and disturbances, every metric within 1e-9
/// relative (1e-9 absolute near 0), and a time, which the run measures in whole steps,
/// within two steps (a band crossing may move by a step); the accuracy's frequency
/// differences, which are the difference of two runs' frequencies, within a microhertz,
/// as the traces are ([`assert_frequencies_agree`]).
pub fn assert_outcomes_agree(a: &Outcome, b: &Outcome, step_s: f64, name: &str) {
    let (a, b) = (
        serde_json::to_value(a).unwrap(),
        serde_json::to_value(b).unwrap(),
    );
    let mut pairs = Vec::new();
    numbers(&a, &b, name.to_owned(), &mut pairs);
    for (path, a, b) in pairs {
        let tolerance = if path.ends_with("_s") {
            2.0 * step_s + 1e-12
        } else if path.contains(".accuracy.") && path.ends_with("_hz") {
            1e-6
        } else {
            1e-9 * a.abs().max(1.0)
        };
        assert!((a - b).abs() <= tolerance, "{path}: {a} against {b}");
    }
}

/// Two results of one scenario: both the same error (an unstable run's time within two
/// steps), or outcomes that agree as [`assert_outcomes_agree`] says.
pub fn assert_results_agree(
    a: &Result<Outcome, SimError>,
    b: &Result<Outcome, SimError>,
    step_s: f64,
    name: &str,
) {
    match (a, b) {
        (Ok(a), Ok(b)) => assert_outcomes_agree(a, b, step_s, name),
        (
            Err(SimError::Unstable { time_s: t_a, .. }),
            Err(SimError::Unstable { time_s: t_b, .. }),
        ) => assert!(
            (t_a - t_b).abs() <= 2.0 * step_s + 1e-12,
            "{name}: unstable at {t_a} against {t_b} s"
        ),
        (a, b) => assert_eq!(a, b, "{name}"),
    }
}

/// Two frequency traces of one scenario: the same samples, each within a microhertz.
pub fn assert_frequencies_agree(a: &[TraceRow], b: &[TraceRow], name: &str) {
    let [f_a, f_b] = [a, b].map(|t| column(t, "frequency_hz"));
    assert_eq!(f_a.len(), f_b.len(), "{name}: sample counts");
    for (k, (x, y)) in f_a.iter().zip(&f_b).enumerate() {
        assert!(
            (x - y).abs() <= 1e-6,
            "{name}: sample {k}: {x} against {y} Hz"
        );
    }
}
