//! What a member's run gives, and what a study's members add up to: counts, verdicts,
//! each metric's extremes and the member that reached them, and the table of members.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use serde_json::Value;
use sim_core::{Metrics, Outcome, SimError, VERDICT_NAMES};
use utoipa::ToSchema;

/// One verdict of one member: the judgement without the limit's description.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MemberVerdict {
    pub name: String,
    pub passed: bool,
    pub worst_margin: Option<f64>,
    /// What the margin is measured in (`Hz`, `V`, `s`, …).
    #[serde(default)]
    pub margin_unit: String,
    pub first_violation_s: Option<f64>,
    pub checked_s: f64,
}

/// A finished member: its metrics and verdicts, or why its run failed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum MemberResult {
    Succeeded {
        /// Every metric by its path (`energy.input_kj`).
        #[schema(value_type = Object)]
        metrics: BTreeMap<String, f64>,
        verdicts: Vec<MemberVerdict>,
    },
    Failed {
        error: String,
    },
}

impl MemberResult {
    pub fn of(result: &Result<Outcome, SimError>) -> MemberResult {
        match result {
            Ok(outcome) => MemberResult::Succeeded {
                metrics: member_metrics(outcome),
                verdicts: outcome
                    .verdicts
                    .iter()
                    .map(|v| MemberVerdict {
                        name: v.name.clone(),
                        passed: v.passed,
                        worst_margin: v.worst_margin,
                        margin_unit: v.margin_unit.clone(),
                        first_violation_s: v.first_violation_s,
                        checked_s: v.checked_s,
                    })
                    .collect(),
            },
            Err(error) => MemberResult::Failed {
                error: error.to_string(),
            },
        }
    }

    /// Whether the named verdict passed; a member whose run failed passed nothing.
    pub fn passed(&self, verdict: &str) -> bool {
        match self {
            MemberResult::Succeeded { verdicts, .. } => {
                verdicts.iter().any(|v| v.name == verdict && v.passed)
            }
            MemberResult::Failed { .. } => false,
        }
    }

    /// Whether the member ran and passed every verdict.
    pub fn passed_all(&self) -> bool {
        matches!(self, MemberResult::Succeeded { verdicts, .. } if verdicts.iter().all(|v| v.passed))
    }
}

/// What a member reports of its accuracy (issue 19), beside its metrics and under these
/// names: the step it ran at and its estimated frequency error. The study's extremes then
/// give its least accurate member, and the table a column each.
pub const ACCURACY_METRICS: [&str; 2] = ["accuracy.step_s", "accuracy.estimated_error_hz"];

/// A member's metrics, and its accuracy's ([`ACCURACY_METRICS`]).
fn member_metrics(outcome: &Outcome) -> BTreeMap<String, f64> {
    let mut values = metric_values(&outcome.metrics);
    if let Some(a) = &outcome.accuracy {
        let [step, error] = ACCURACY_METRICS;
        values.insert(step.to_string(), a.step_s);
        values.insert(error.to_string(), a.estimated_error_hz);
    }
    values
}

fn metric_values(metrics: &Metrics) -> BTreeMap<String, f64> {
    metrics
        .values()
        .into_iter()
        .map(|(name, value)| (name.to_string(), value))
        .collect()
}

/// Members by status.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Counts {
    pub queued: u64,
    pub running: u64,
    pub succeeded: u64,
    pub failed: u64,
    pub cancelled: u64,
}

/// How many members passed and failed one verdict (members that ran).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PassFail {
    pub passed: u64,
    pub failed: u64,
}

/// A metric's value at a member.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct At {
    pub value: f64,
    pub member: u32,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Extreme {
    pub min: At,
    pub max: At,
}

/// Verdict tallies and metric extremes over the members that ran.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Tally {
    pub verdicts: BTreeMap<String, PassFail>,
    pub extremes: BTreeMap<String, Extreme>,
}

impl Tally {
    pub fn add(&mut self, member: u32, result: &MemberResult) {
        let MemberResult::Succeeded { metrics, verdicts } = result else {
            return;
        };
        for v in verdicts {
            let tally = self.verdicts.entry(v.name.clone()).or_default();
            if v.passed {
                tally.passed += 1;
            } else {
                tally.failed += 1;
            }
        }
        for (name, &value) in metrics {
            let at = At { value, member };
            self.extremes
                .entry(name.clone())
                .and_modify(|e| {
                    if value < e.min.value {
                        e.min = at;
                    }
                    if value > e.max.value {
                        e.max = at;
                    }
                })
                .or_insert(Extreme { min: at, max: at });
        }
    }
}

/// The members table's header: `index`, one column per parameter path, `status`, every
/// metric, then `<verdict>_passed` and `<verdict>_margin` for every verdict.
pub fn table_header(columns: &[String]) -> Vec<String> {
    let mut header = vec!["index".to_string()];
    header.extend(columns.iter().cloned());
    header.push("status".into());
    header.extend(metric_names().map(str::to_string));
    for name in VERDICT_NAMES {
        header.push(format!("{name}_passed"));
        header.push(format!("{name}_margin"));
    }
    header
}

/// Every metric a member has: sim-core's and its accuracy's.
pub fn metric_names() -> impl Iterator<Item = &'static str> {
    sim_core::METRIC_NAMES.into_iter().chain(ACCURACY_METRICS)
}

/// One member's row, matching [`table_header`]: numbers as the shortest text that reads
/// back to the same f64, other values (a whole profile) as JSON, an unset value empty.
pub fn table_row(
    index: u32,
    values: &[Option<Value>],
    status: &str,
    result: Option<&MemberResult>,
) -> Vec<String> {
    let number = |x: f64| ryu::Buffer::new().format(x).to_string();
    let mut row = vec![index.to_string()];
    row.extend(values.iter().map(|v| match v {
        None => String::new(),
        Some(Value::Number(n)) => n.as_f64().map_or_else(|| n.to_string(), number),
        Some(Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
    }));
    row.push(status.to_string());
    let (metrics, verdicts) = match result {
        Some(MemberResult::Succeeded { metrics, verdicts }) => (Some(metrics), verdicts.as_slice()),
        _ => (None, &[][..]),
    };
    row.extend(metric_names().map(|name| {
        metrics
            .and_then(|m| m.get(name))
            .map_or_else(String::new, |&x| number(x))
    }));
    for name in VERDICT_NAMES {
        let verdict = verdicts.iter().find(|v| v.name == name);
        row.push(verdict.map_or_else(String::new, |v| v.passed.to_string()));
        row.push(
            verdict
                .and_then(|v| v.worst_margin)
                .map_or_else(String::new, number),
        );
    }
    row
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_has_a_column_for_every_parameter_metric_and_verdict() {
        let columns = vec!["hydraulics.leakage_coefficient".to_string()];
        let header = table_header(&columns);
        // index, the parameter, status, 19 metrics and the 2 of the accuracy, 2 per verdict.
        assert_eq!(header.len(), 1 + 1 + 1 + 19 + 2 + 2 * VERDICT_NAMES.len());
        assert!(header.contains(&"accuracy.estimated_error_hz".to_string()));
        assert_eq!(header[1], "hydraulics.leakage_coefficient");
        assert!(header.contains(&"energy.efficiency".to_string()));
        assert!(header.contains(&"csd_acceptance_margin".to_string()));
        let failed = MemberResult::Failed {
            error: "unstable".into(),
        };
        let row = table_row(
            3,
            &[Some(serde_json::json!(2e-12))],
            "failed",
            Some(&failed),
        );
        assert_eq!(row.len(), header.len());
        assert_eq!(row[1], "2e-12");
        assert!(!failed.passed("csd_acceptance"));
    }
}
