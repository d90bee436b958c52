//! `POST /api/v1/jobs/{id}/verify`: how a re-run of a job's stored scenario compares with
//! what the job stored — to the bit, and if not, by how much.

use serde::Serialize;
use serde_json::Value;
use utoipa::ToSchema;

use crate::receipt::Receipt;

/// A job held to a fresh run of its stored scenario.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Verification {
    /// True if every metric and every trace value of the re-run has the same bits as the
    /// stored ones.
    pub identical: bool,
    /// The job's stored receipt (null for a job from before receipts).
    #[schema(value_type = Option<Receipt>)]
    pub receipt: Option<Value>,
    /// The re-run's receipt.
    pub rerun: Receipt,
    pub metrics: MetricsComparison,
    pub trace: TraceComparison,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct MetricsComparison {
    /// Largest |stored − re-run| over the numeric metrics; 0 when they agree.
    pub max_abs_difference: f64,
    /// The metrics (dotted paths, `energy.input_kj`) whose values differ in any bit.
    pub differing: Vec<String>,
}

#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct TraceComparison {
    /// Same number of samples and every value the same bits.
    pub identical: bool,
    /// What was compared: `samples`, the stored trace value by value, or `sha256`, the
    /// stored receipt's trace hash (the trace retention dropped the trace itself).
    pub by: TraceCompared,
    /// Largest |stored − re-run| over the samples both have, any channel; 0 when equal,
    /// null when compared by hash.
    pub max_abs_difference: Option<f64>,
    /// The stored time of the first sample that differs (or the first one only one of
    /// the two traces has); null when identical or compared by hash.
    pub first_differing_time_s: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum TraceCompared {
    Samples,
    Sha256,
}

/// Compares a re-run's trace hash with the stored receipt's, for a trace no longer kept.
pub fn compare_trace_hashes(stored: &str, rerun: &str) -> TraceComparison {
    TraceComparison {
        identical: stored == rerun,
        by: TraceCompared::Sha256,
        max_abs_difference: None,
        first_differing_time_s: None,
    }
}

/// Compares stored metrics (JSON) with a re-run's, leaf by leaf.
pub fn compare_metrics(stored: &Value, rerun: &Value) -> MetricsComparison {
    let mut comparison = MetricsComparison {
        max_abs_difference: 0.0,
        differing: Vec::new(),
    };
    walk(stored, rerun, String::new(), &mut comparison);
    comparison
}

fn walk(stored: &Value, rerun: &Value, path: String, out: &mut MetricsComparison) {
    match (stored, rerun) {
        (Value::Object(a), Value::Object(b)) => {
            let mut names: Vec<&String> = a.keys().chain(b.keys()).collect();
            names.sort();
            names.dedup();
            for name in names {
                let child = if path.is_empty() {
                    name.clone()
                } else {
                    format!("{path}.{name}")
                };
                walk(
                    a.get(name).unwrap_or(&Value::Null),
                    b.get(name).unwrap_or(&Value::Null),
                    child,
                    out,
                );
            }
        }
        (Value::Number(a), Value::Number(b)) => {
            let (a, b) = (
                a.as_f64().unwrap_or(f64::NAN),
                b.as_f64().unwrap_or(f64::NAN),
            );
            if a.to_bits() != b.to_bits() {
                out.differing.push(path);
                out.max_abs_difference = out.max_abs_difference.max((a - b).abs());
            }
        }
        (a, b) if a != b => out.differing.push(path),
        _ => {}
    }
}

/// Compares two traces given as columns in channel order (time first).
pub fn compare_traces(stored: &[Vec<f64>], rerun: &[Vec<f64>]) -> TraceComparison {
    let samples = |columns: &[Vec<f64>]| columns.first().map_or(0, Vec::len);
    let (n_stored, n_rerun) = (samples(stored), samples(rerun));
    let mut max_abs_difference: f64 = 0.0;
    let mut first: Option<usize> = None;
    for (a, b) in stored.iter().zip(rerun) {
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            if x.to_bits() != y.to_bits() {
                max_abs_difference = max_abs_difference.max((x - y).abs());
                first = Some(first.map_or(k, |f| f.min(k)));
            }
        }
    }
    if n_stored != n_rerun || stored.len() != rerun.len() {
        first = Some(first.map_or(n_stored.min(n_rerun), |f| f.min(n_stored.min(n_rerun))));
    }
    let time_at = |k: usize| {
        stored
            .first()
            .and_then(|t| t.get(k))
            .or_else(|| rerun.first().and_then(|t| t.get(k)))
            .copied()
    };
    TraceComparison {
        identical: first.is_none(),
        by: TraceCompared::Samples,
        max_abs_difference: Some(max_abs_difference),
        first_differing_time_s: first.and_then(time_at),
    }
}

#[cfg(test)]
mod tests {
    use serde_json::json;

    use super::*;

    #[test]
    fn metrics_that_differ_in_one_bit_are_named_with_their_difference() {
        let a = json!({"f": 400.0, "energy": {"input_kj": 1.5, "output_kj": 2.0}});
        let next = f64::from_bits(2.0f64.to_bits() + 1);
        let b = json!({"f": 400.0, "energy": {"input_kj": 1.25, "output_kj": next}});
        let c = compare_metrics(&a, &b);
        assert_eq!(c.differing, ["energy.input_kj", "energy.output_kj"]);
        assert_eq!(c.max_abs_difference, 0.25);
        let same = compare_metrics(&a, &a);
        assert!(same.differing.is_empty());
        assert_eq!(same.max_abs_difference, 0.0);
    }

    #[test]
    fn traces_compare_by_bits_and_say_where_they_part() {
        let stored = vec![vec![0.0, 0.1, 0.2], vec![1.0, 2.0, 3.0]];
        assert!(compare_traces(&stored, &stored).identical);
        let mut changed = stored.clone();
        changed[1][1] = 2.5;
        let c = compare_traces(&stored, &changed);
        assert!(!c.identical);
        assert_eq!(c.by, TraceCompared::Samples);
        assert_eq!(c.max_abs_difference, Some(0.5));
        assert_eq!(c.first_differing_time_s, Some(0.1));
        let shorter: Vec<Vec<f64>> = stored.iter().map(|c| c[..2].to_vec()).collect();
        let c = compare_traces(&stored, &shorter);
        assert!(!c.identical);
        assert_eq!(c.max_abs_difference, Some(0.0));
        assert_eq!(c.first_differing_time_s, Some(0.2));
        let by_hash = compare_trace_hashes("ab", "ab");
        assert!(by_hash.identical && by_hash.by == TraceCompared::Sha256);
        assert!(!compare_trace_hashes("ab", "ac").identical);
    }
}
