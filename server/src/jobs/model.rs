//! The job as stored and as served.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::input::stored_json;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, ToSchema)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub fn is_finished(self) -> bool {
        matches!(
            self,
            JobStatus::Succeeded | JobStatus::Failed | JobStatus::Cancelled
        )
    }

    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    pub const ALL: [JobStatus; 5] = [
        JobStatus::Queued,
        JobStatus::Running,
        JobStatus::Succeeded,
        JobStatus::Failed,
        JobStatus::Cancelled,
    ];
}

/// The analysis names as stored (sim-core's serde names).
pub fn analysis_name(analysis: sim_core::Analysis) -> &'static str {
    match analysis {
        sim_core::Analysis::Transient => "transient",
        sim_core::Analysis::Characteristic => "characteristic",
    }
}

/// A row of the `jobs` table.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct JobRow {
    pub seq: i64,
    pub id: String,
    pub status: JobStatus,
    pub analysis: String,
    pub label: Option<String>,
    pub scenario: String,
    pub scenario_id: Option<String>,
    pub scenario_version: Option<i64>,
    pub progress: f64,
    pub attempts: i64,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub duration_s: Option<f64>,
    pub error: Option<String>,
    pub metrics: Option<String>,
    pub verdicts: Option<String>,
    pub disturbances: Option<String>,
}

/// The columns of [`JobRow`], for `SELECT` and `RETURNING` lists (a macro so that
/// `concat!` can build static SQL from it).
macro_rules! job_columns {
    () => {
        "seq, id, status, analysis, label, scenario, scenario_id, scenario_version, progress, \
         attempts, created_at, started_at, finished_at, duration_s, error, metrics, verdicts, \
         disturbances"
    };
}
pub(crate) use job_columns;

/// A simulation job.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobResource {
    pub id: String,
    pub status: JobStatus,
    /// Fraction of the run done, in [0, 1].
    pub progress: f64,
    #[schema(value_type = String, example = "transient")]
    pub analysis: String,
    pub label: Option<String>,
    /// RFC 3339 UTC timestamps.
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// Wall time of the run that finished the job, s.
    pub duration_s: Option<f64>,
    /// Runs started, interrupted ones included.
    pub attempts: i64,
    /// Why the job failed.
    pub error: Option<String>,
    /// The full resolved scenario (every default filled in) that was run.
    pub scenario: serde_json::Value,
    pub scenario_id: Option<String>,
    pub scenario_version: Option<i64>,
    /// Transient jobs that succeeded: MODEL.md §8 metrics.
    pub metrics: Option<serde_json::Value>,
    pub verdicts: Option<serde_json::Value>,
    pub disturbances: Option<serde_json::Value>,
}

impl From<&JobRow> for JobResource {
    fn from(row: &JobRow) -> Self {
        JobResource {
            id: row.id.clone(),
            status: row.status,
            progress: row.progress,
            analysis: row.analysis.clone(),
            label: row.label.clone(),
            created_at: row.created_at.clone(),
            started_at: row.started_at.clone(),
            finished_at: row.finished_at.clone(),
            duration_s: row.duration_s,
            attempts: row.attempts,
            error: row.error.clone(),
            scenario: stored_json(&row.scenario),
            scenario_id: row.scenario_id.clone(),
            scenario_version: row.scenario_version,
            metrics: row.metrics.as_deref().map(stored_json),
            verdicts: row.verdicts.as_deref().map(stored_json),
            disturbances: row.disturbances.as_deref().map(stored_json),
        }
    }
}

/// `POST /api/v1/jobs`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SubmitJob {
    /// A (partial) scenario document; defaults fill the rest.
    #[schema(value_type = Option<Object>)]
    pub scenario: Option<serde_json::Value>,
    /// An archived scenario instead of a document.
    pub scenario_id: Option<String>,
    /// The archived version; the latest if absent.
    pub version: Option<i64>,
    #[serde(default)]
    #[schema(value_type = Option<String>, example = "transient")]
    pub analysis: sim_core::Analysis,
    /// A name for the job in lists, up to 200 characters.
    #[schema(max_length = 200)]
    pub label: Option<String>,
}

/// A page of jobs, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobPage {
    pub items: Vec<JobResource>,
    /// Pass as `cursor` for the next page; null on the last page.
    pub next_cursor: Option<String>,
}
