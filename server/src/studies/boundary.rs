//! Where a verdict flips along one parameter: k-section of a bracket, `probes` points a
//! round, so that with as many workers as probes a round costs one member's run time and
//! narrows the bracket by a factor of probes + 1.
//!
//! The search keeps no state of its own: the next round follows from the probes run so
//! far (their values and verdicts), so a study that restarts continues where it stopped.

use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use utoipa::ToSchema;

use super::definition::{Bound, BoundarySpec};
use super::results::MemberResult;

/// One boundary search along `[low, high]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Search {
    pub low: f64,
    pub high: f64,
    pub tolerance: Bound,
    pub probes: u32,
    /// Most probes in all before the search gives up (the study's member cap).
    pub max_runs: u32,
}

/// A probe that has run: the parameter's value and whether the verdict passed (a run that
/// failed, e.g. unstable, did not pass).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    pub value: f64,
    pub passed: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Next {
    /// Run these values next (one round).
    Probe(Vec<f64>),
    Done(Finding),
}

/// What the search found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Finding {
    /// The passing end of the final bracket (with no crossing: the passing value nearest
    /// the range's end that fails, if any passed).
    pub last_pass: Option<f64>,
    /// Its failing end.
    pub first_fail: Option<f64>,
    /// Probes run.
    pub runs: u32,
    /// Whether the verdict flips inside the range at all.
    pub crossing: bool,
    /// False when the probes, in order of the parameter, flip more than once: the search
    /// narrowed the first flip from `low`, and there are others.
    pub monotone: bool,
    /// False when the member cap stopped the search before the bracket reached the tolerance.
    pub converged: bool,
    /// The finding in words.
    pub summary: String,
}

impl Search {
    /// The next round, or the finding, given every probe run so far (in any order).
    pub fn next(&self, probes: &[Probe]) -> Next {
        if probes.is_empty() {
            // The first round spans the range, both ends included.
            let count = self.probes.max(2);
            return Next::Probe(
                (0..count)
                    .map(|k| lerp(self.low, self.high, k as f64 / (count - 1) as f64))
                    .collect(),
            );
        }
        let mut sorted = probes.to_vec();
        sorted.sort_by(|a, b| a.value.total_cmp(&b.value));
        let runs = probes.len() as u32;
        let flips: Vec<usize> = (0..sorted.len() - 1)
            .filter(|&i| sorted[i].passed != sorted[i + 1].passed)
            .collect();
        let Some(&first) = flips.first() else {
            let passed = sorted[0].passed;
            return Next::Done(Finding {
                last_pass: passed.then_some(self.high),
                first_fail: (!passed).then_some(self.low),
                runs,
                crossing: false,
                monotone: true,
                converged: true,
                summary: format!(
                    "no crossing: the verdict {} at every probe from {:e} to {:e}",
                    if passed { "passed" } else { "failed" },
                    self.low,
                    self.high
                ),
            });
        };
        let (a, b) = (sorted[first], sorted[first + 1]);
        let monotone = flips.len() == 1;
        let (pass, fail) = if a.passed {
            (a.value, b.value)
        } else {
            (b.value, a.value)
        };
        let narrow = match self.tolerance {
            Bound::Relative(r) => b.value - a.value <= r * a.value.abs().max(b.value.abs()),
            Bound::Absolute(x) => b.value - a.value <= x,
        };
        // Points strictly inside the bracket: none left when it is as narrow as floats go.
        let inside: Vec<f64> = (1..=self.probes)
            .map(|k| lerp(a.value, b.value, k as f64 / (self.probes + 1) as f64))
            .filter(|&x| x > a.value && x < b.value)
            .collect();
        let out_of_runs = runs + self.probes > self.max_runs;
        if !(narrow || inside.is_empty() || out_of_runs) {
            return Next::Probe(inside);
        }
        let converged = narrow || inside.is_empty();
        // As many digits as tell the two ends apart, and two more (the values themselves
        // are in `last_pass` and `first_fail` to the bit).
        let width = b.value - a.value;
        let scale = pass.abs().max(fail.abs());
        let digits = if width > 0.0 && scale > 0.0 {
            ((scale / width).log10().ceil() as usize + 2).clamp(3, 17)
        } else {
            17
        };
        let p = digits - 1;
        let mut summary = format!(
            "the verdict passes at {pass:.p$e} and fails at {fail:.p$e} ({width:.3e} wide) \
             after {runs} runs"
        );
        if !converged {
            summary.push_str("; stopped at the member cap before the tolerance");
        }
        if !monotone {
            summary.push_str(&format!(
                "; not monotone: the verdict flips {} times along the probes, this is the \
                 flip nearest the range's low end",
                flips.len()
            ));
        }
        Next::Done(Finding {
            last_pass: Some(pass),
            first_fail: Some(fail),
            runs,
            crossing: true,
            monotone,
            converged,
            summary,
        })
    }
}

/// One point of a boundary curve: the `across` value (if any) and what its search found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct CurvePoint {
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub across: Option<Map<String, Value>>,
    #[serde(flatten)]
    pub finding: Finding,
}

/// A boundary study's state after the members run so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Round {
    /// The next round's members (values in [`columns`] order); empty when every search is done.
    pub members: Vec<Vec<Option<Value>>>,
    /// Each curve's finding, once its search is done.
    pub findings: Vec<Option<CurvePoint>>,
}

/// A boundary study's columns: the parameter searched, then the `across` path if any.
pub fn columns(spec: &BoundarySpec) -> Vec<String> {
    let mut columns = vec![spec.parameter.clone()];
    columns.extend(spec.across.as_ref().map(|(path, _)| path.clone()));
    columns
}

/// The next round of a boundary study (one search per `across` value, or one), given the
/// members that have finished — their values in [`columns`] order and results. A member
/// belongs to the curve of the first `across` value equal to its own.
pub fn next_round(
    spec: &BoundarySpec,
    probes: u32,
    max_members: u32,
    finished: &[(Vec<Option<Value>>, MemberResult)],
) -> Round {
    let curves: Vec<Option<&Value>> = match &spec.across {
        Some((_, values)) => values.iter().map(Some).collect(),
        None => vec![None],
    };
    let search = Search {
        low: spec.low,
        high: spec.high,
        tolerance: spec.tolerance,
        probes,
        max_runs: (max_members / curves.len() as u32).max(2),
    };
    let mut round = Round {
        members: Vec::new(),
        findings: Vec::new(),
    };
    let curve_of = |values: &[Option<Value>]| match &spec.across {
        None => Some(0),
        Some((_, across)) => {
            let value = values.get(1)?.as_ref()?;
            across.iter().position(|a| a == value)
        }
    };
    for (k, across) in curves.iter().enumerate() {
        let probes: Vec<Probe> = finished
            .iter()
            .filter(|(values, _)| curve_of(values) == Some(k))
            .filter_map(|(values, result)| {
                let value = values.first()?.as_ref()?.as_f64()?;
                Some(Probe {
                    value,
                    passed: result.passed(&spec.verdict),
                })
            })
            .collect();
        match search.next(&probes) {
            Next::Probe(values) => {
                round.members.extend(values.into_iter().map(|x| {
                    let mut member = vec![Some(Value::from(x))];
                    member.extend(across.map(|a| Some(a.clone())));
                    member
                }));
                round.findings.push(None);
            }
            Next::Done(finding) => round.findings.push(Some(CurvePoint {
                across: spec
                    .across
                    .as_ref()
                    .zip(*across)
                    .map(|((path, _), value)| Map::from_iter([(path.clone(), value.clone())])),
                finding,
            })),
        }
    }
    round
}

/// The point a fraction `f` of the way from `a` to `b`, both ends exact.
fn lerp(a: f64, b: f64, f: f64) -> f64 {
    if f <= 0.0 {
        a
    } else if f >= 1.0 {
        b
    } else {
        a * (1.0 - f) + b * f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    /// Runs a search against a verdict that passes below `threshold`.
    fn search(search: Search, passes: impl Fn(f64) -> bool) -> (Finding, Vec<usize>) {
        let mut probes = Vec::new();
        let mut rounds = Vec::new();
        loop {
            match search.next(&probes) {
                Next::Probe(values) => {
                    rounds.push(values.len());
                    probes.extend(values.into_iter().map(|value| Probe {
                        value,
                        passed: passes(value),
                    }));
                }
                Next::Done(finding) => return (finding, rounds),
            }
        }
    }

    fn leakage(probes: u32, tolerance: Bound) -> Search {
        Search {
            low: 1e-12,
            high: 2e-11,
            tolerance,
            probes,
            max_runs: 10_000,
        }
    }

    #[test]
    fn the_bracket_closes_on_the_threshold_to_the_tolerance() {
        let threshold = 7.3e-12;
        for probes in [1, 2, 4, 7] {
            let (f, rounds) = search(leakage(probes, Bound::Relative(1e-3)), |x| x < threshold);
            let (pass, fail) = (f.last_pass.unwrap(), f.first_fail.unwrap());
            assert!(pass < threshold && threshold <= fail, "{f:?}");
            assert!(fail - pass <= 1e-3 * fail, "{f:?}");
            assert!(f.crossing && f.monotone && f.converged);
            // Each round after the first narrows the bracket by probes + 1: from 1.9e-11 to
            // 7.3e-15 takes ⌈ln(2600)/ln(probes + 1)⌉ rounds, one more at most for the
            // bracket's position.
            let needed = ((1.9e-11 / (1e-3 * threshold)).ln() / ((probes + 1) as f64).ln()).ceil();
            assert!(
                rounds.len() as f64 - 1.0 <= needed + 1.0,
                "{probes}: {rounds:?}"
            );
            assert!(rounds[1..].iter().all(|&n| n == probes as usize));
            assert_eq!(f.runs as usize, rounds.iter().sum::<usize>());
        }
    }

    #[test]
    fn an_absolute_tolerance_and_a_falling_verdict() {
        let (f, _) = search(leakage(3, Bound::Absolute(1e-14)), |x| x > 5e-12);
        assert!(
            f.first_fail.unwrap() < 5e-12 && f.last_pass.unwrap() >= 5e-12,
            "{f:?}"
        );
        assert!(f.last_pass.unwrap() - f.first_fail.unwrap() <= 1e-14);
    }

    #[test]
    fn a_range_without_a_crossing_says_so() {
        let (f, rounds) = search(leakage(4, Bound::Relative(0.01)), |_| true);
        assert!(!f.crossing);
        assert_eq!(rounds, [4]);
        assert_eq!(f.last_pass, Some(2e-11));
        assert!(f.summary.contains("no crossing"), "{}", f.summary);
    }

    #[test]
    fn a_verdict_that_flips_twice_is_reported_not_monotone() {
        // Passes in [5e-12, 1.5e-11) only.
        let (f, _) = search(leakage(4, Bound::Relative(0.01)), |x| {
            (5e-12..1.5e-11).contains(&x)
        });
        assert!(f.crossing && !f.monotone, "{f:?}");
        assert!(f.summary.contains("not monotone"));
    }

    #[test]
    fn a_boundary_curve_runs_one_search_per_across_value() {
        use crate::studies::results::{MemberResult, MemberVerdict};
        let spec = BoundarySpec {
            parameter: "hydraulics.leakage_coefficient".into(),
            low: 1e-12,
            high: 2e-11,
            verdict: "csd_acceptance".into(),
            tolerance: Bound::Relative(1e-2),
            across: Some((
                "controller.pid.kp".into(),
                vec![json!(1e-6), json!(2e-6), json!(4e-6)],
            )),
            probes: None,
        };
        // The threshold moves with kp: 4e-12 × (kp / 1e-6).
        let judge = |values: &[Option<Value>]| {
            let x = values[0].as_ref().unwrap().as_f64().unwrap();
            let kp = values[1].as_ref().unwrap().as_f64().unwrap();
            MemberResult::Succeeded {
                metrics: Default::default(),
                verdicts: vec![MemberVerdict {
                    name: "csd_acceptance".into(),
                    passed: x < 4e-12 * kp / 1e-6,
                    worst_margin: None,
                    margin_unit: "Hz".into(),
                    first_violation_s: None,
                    checked_s: 1.0,
                }],
            }
        };
        let mut finished = Vec::new();
        let findings = loop {
            let round = next_round(&spec, 3, 10_000, &finished);
            if round.members.is_empty() {
                break round.findings;
            }
            for values in round.members {
                let result = judge(&values);
                finished.push((values, result));
            }
        };
        assert_eq!(
            columns(&spec),
            ["hydraulics.leakage_coefficient", "controller.pid.kp"]
        );
        for (point, kp) in findings.iter().zip([1e-6, 2e-6, 4e-6]) {
            let point = point.as_ref().unwrap();
            let threshold = 4e-12 * kp / 1e-6;
            let f = &point.finding;
            assert!(f.last_pass.unwrap() < threshold && threshold <= f.first_fail.unwrap());
            assert_eq!(
                point.across.as_ref().unwrap()["controller.pid.kp"],
                json!(kp)
            );
        }
    }

    #[test]
    fn the_member_cap_stops_the_search_unconverged() {
        let capped = Search {
            max_runs: 12,
            ..leakage(4, Bound::Relative(1e-9))
        };
        let (f, _) = search(capped, |x| x < 7.3e-12);
        assert!(f.crossing && !f.converged && f.runs <= 12, "{f:?}");
    }
}
