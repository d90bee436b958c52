//! The job as stored, as asked for and as served.

use serde::{Deserialize, Serialize};
use sim_core::{Checker, FieldError, ValidScenario};
use utoipa::{IntoParams, ToSchema};

use crate::input::stored_json;
use crate::pagination::PageRequest;

/// Longest accepted label, characters.
pub const MAX_LABEL_CHARS: usize = 200;
const DEFAULT_PAGE: i64 = 50;
const MAX_PAGE: i64 = 500;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, sqlx::Type, ToSchema)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
#[sqlx(type_name = "text")]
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

/// What a job computes, as stored: sim-core's analyses by their serde names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, sqlx::Type, ToSchema)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
#[sqlx(type_name = "text")]
pub enum JobAnalysis {
    Transient,
    Characteristic,
}

impl JobAnalysis {
    pub fn as_str(self) -> &'static str {
        match self {
            JobAnalysis::Transient => "transient",
            JobAnalysis::Characteristic => "characteristic",
        }
    }
}

impl From<sim_core::Analysis> for JobAnalysis {
    fn from(analysis: sim_core::Analysis) -> Self {
        match analysis {
            sim_core::Analysis::Transient => JobAnalysis::Transient,
            sim_core::Analysis::Characteristic => JobAnalysis::Characteristic,
        }
    }
}

impl From<JobAnalysis> for sim_core::Analysis {
    fn from(analysis: JobAnalysis) -> Self {
        match analysis {
            JobAnalysis::Transient => sim_core::Analysis::Transient,
            JobAnalysis::Characteristic => sim_core::Analysis::Characteristic,
        }
    }
}

/// A row of the `jobs` table.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct JobRow {
    pub seq: i64,
    pub id: String,
    pub status: JobStatus,
    pub analysis: JobAnalysis,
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
    pub accuracy: Option<String>,
    /// The submitter; `None` for a job from before accounts (admins manage it).
    pub owner: Option<String>,
    pub idempotency_sha256: Option<String>,
    /// Kept whatever the trace retention.
    pub pinned: bool,
    /// When retention dropped the trace (RFC 3339 UTC); its metrics and verdicts stay.
    pub trace_dropped_at: Option<String>,
    /// The run's reproducibility receipt (`receipt::Receipt`), JSON; set when it ended (a
    /// failed run's has no trace hash).
    pub receipt: Option<String>,
    /// The study and member this job re-runs, if it is a member's re-run.
    pub rerun_of_study: Option<String>,
    pub rerun_of_member: Option<i64>,
}

/// The columns of [`JobRow`], for `SELECT` and `RETURNING` lists (a macro so that
/// `concat!` can build static SQL from it).
macro_rules! job_columns {
    () => {
        "seq, id, status, analysis, label, scenario, scenario_id, scenario_version, progress, \
         attempts, created_at, started_at, finished_at, duration_s, error, metrics, verdicts, \
         disturbances, accuracy, owner, idempotency_sha256, pinned, trace_dropped_at, receipt, \
         rerun_of_study, rerun_of_member"
    };
}
pub(crate) use job_columns;

/// A simulation job.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobResource {
    pub id: String,
    /// Who submitted it: they (and admins) may cancel and delete it.
    pub owner: Option<String>,
    pub status: JobStatus,
    /// Fraction of the run done, in [0, 1].
    pub progress: f64,
    pub analysis: JobAnalysis,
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
    /// Transient jobs that succeeded: how accurate the result is and why it ran at its
    /// step (issue 19). Null for a characteristic and for jobs from before.
    #[schema(value_type = Option<sim_core::Accuracy>)]
    pub accuracy: Option<serde_json::Value>,
    /// A pinned job keeps its trace whatever `--trace-retention-days` says.
    pub pinned: bool,
    /// True once retention dropped the trace: its metrics and verdicts are still here,
    /// and reading the trace answers 410 Gone.
    pub trace_dropped: bool,
    /// What ran and what it produced, once the job ended (a failed run's has no trace
    /// hash); `POST /api/v1/jobs/{id}/verify` runs a succeeded job again and holds the new
    /// run to it.
    #[schema(value_type = Option<crate::receipt::Receipt>)]
    pub receipt: Option<serde_json::Value>,
    /// The study member this job re-runs with its trace, if it is such a re-run.
    pub rerun_of: Option<RerunOf>,
}

/// A study member a job re-runs.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct RerunOf {
    pub study_id: String,
    /// The member's index in the study.
    pub member: i64,
}

impl From<&JobRow> for JobResource {
    fn from(row: &JobRow) -> Self {
        JobResource {
            id: row.id.clone(),
            owner: row.owner.clone(),
            status: row.status,
            progress: row.progress,
            analysis: row.analysis,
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
            accuracy: row.accuracy.as_deref().map(stored_json),
            pinned: row.pinned,
            trace_dropped: row.trace_dropped_at.is_some(),
            receipt: row.receipt.as_deref().map(stored_json),
            rerun_of: match (&row.rerun_of_study, row.rerun_of_member) {
                (Some(study_id), Some(member)) => Some(RerunOf {
                    study_id: study_id.clone(),
                    member,
                }),
                _ => None,
            },
        }
    }
}

/// The columns a job list reads: no scenario document, no disturbance list.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct JobSummaryRow {
    pub seq: i64,
    pub id: String,
    pub owner: Option<String>,
    pub status: JobStatus,
    pub progress: f64,
    pub analysis: JobAnalysis,
    pub label: Option<String>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub duration_s: Option<f64>,
    pub attempts: i64,
    pub error: Option<String>,
    pub scenario_id: Option<String>,
    pub scenario_version: Option<i64>,
    pub simulated_s: Option<f64>,
    pub metrics: Option<String>,
    pub verdicts: Option<String>,
    pub accuracy: Option<String>,
    pub pinned: bool,
    pub trace_dropped_at: Option<String>,
}

/// The columns of [`JobSummaryRow`], as [`job_columns`] is for [`JobRow`].
macro_rules! job_summary_columns {
    () => {
        "seq, id, owner, status, progress, analysis, label, created_at, started_at, \
         finished_at, duration_s, attempts, error, scenario_id, scenario_version, simulated_s, \
         metrics, verdicts, accuracy, pinned, trace_dropped_at"
    };
}
pub(crate) use job_summary_columns;

/// What a job list shows of a result's accuracy.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct AccuracySummary {
    pub step_s: f64,
    pub step_source: String,
    pub tolerance_hz: f64,
    pub estimated_error_hz: f64,
    pub within_tolerance: bool,
}

/// The metrics a job list shows, out of MODEL.md §8's.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct HeadlineMetrics {
    pub frequency_min_hz: f64,
    pub frequency_max_hz: f64,
    pub frequency_mean_hz: f64,
    /// Largest |f − f_ref| as a percentage of f_ref.
    pub max_deviation_pct: f64,
    pub peak_pressure_mpa: f64,
}

/// A verdict as a job list shows it: whether it passed, and by how much.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct VerdictOutcome {
    pub name: String,
    pub passed: bool,
    /// The smallest distance to the limit (negative: violated); null if nothing was checked.
    pub worst_margin: Option<f64>,
    pub margin_unit: String,
}

/// A job as a list shows it: its state, times and headline results, without the scenario
/// document or the disturbance list (`GET /api/v1/jobs/{id}` has those), so that a page
/// of jobs stays small whatever the jobs hold.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobSummary {
    pub id: String,
    pub owner: Option<String>,
    pub status: JobStatus,
    /// Fraction of the run done, in [0, 1].
    pub progress: f64,
    pub analysis: JobAnalysis,
    pub label: Option<String>,
    /// RFC 3339 UTC timestamps.
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// Wall time of the run that finished the job, s.
    pub duration_s: Option<f64>,
    /// Runs started, interrupted ones included.
    pub attempts: i64,
    pub error: Option<String>,
    pub scenario_id: Option<String>,
    pub scenario_version: Option<i64>,
    /// The scenario's `duration_s`: the simulated time, s.
    pub simulated_s: Option<f64>,
    /// Transient jobs that succeeded.
    pub headline_metrics: Option<HeadlineMetrics>,
    pub verdict_outcomes: Option<Vec<VerdictOutcome>>,
    /// Transient jobs that succeeded: the step and the estimated frequency error.
    pub accuracy: Option<AccuracySummary>,
    /// A pinned job keeps its trace whatever `--trace-retention-days` says.
    pub pinned: bool,
    /// The trace retention dropped this job's trace (its metrics stay).
    pub trace_dropped: bool,
}

impl From<JobSummaryRow> for JobSummary {
    fn from(row: JobSummaryRow) -> Self {
        // Results the server wrote read back; text that does not (a database edited by
        // hand) is shown as no results rather than failing the whole list.
        fn parsed<T: serde::de::DeserializeOwned>(text: Option<&str>) -> Option<T> {
            text.and_then(|text| serde_json::from_str(text).ok())
        }
        JobSummary {
            headline_metrics: parsed(row.metrics.as_deref()),
            verdict_outcomes: parsed(row.verdicts.as_deref()),
            accuracy: parsed(row.accuracy.as_deref()),
            id: row.id,
            owner: row.owner,
            status: row.status,
            progress: row.progress,
            analysis: row.analysis,
            label: row.label,
            created_at: row.created_at,
            started_at: row.started_at,
            finished_at: row.finished_at,
            duration_s: row.duration_s,
            attempts: row.attempts,
            error: row.error,
            scenario_id: row.scenario_id,
            scenario_version: row.scenario_version,
            simulated_s: row.simulated_s,
            pinned: row.pinned,
            trace_dropped: row.trace_dropped_at.is_some(),
        }
    }
}

/// `POST /api/v1/jobs`, as sent.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({
    "scenario": {"duration_s": 0.5, "hydraulics": {"leakage_coefficient": 8e-12}},
    "label": "worn pump"
}))]
pub struct SubmitJob {
    /// A (partial) scenario document; defaults fill the rest.
    #[schema(value_type = Option<sim_core::Scenario>)]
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

/// What a job runs: a document given with it, or a version of an archived scenario.
#[derive(Debug, Clone)]
pub enum JobSource {
    Document(Box<ValidScenario>),
    Archived {
        scenario_id: String,
        /// `None`: the latest.
        version: Option<i64>,
    },
}

/// A submission, checked.
#[derive(Debug, Clone)]
pub struct JobRequest {
    pub source: JobSource,
    pub analysis: JobAnalysis,
    pub label: Option<String>,
}

impl SubmitJob {
    /// The request, or every problem with it (scenario fields by their path in the
    /// scenario). Whether an archived version exists is the service's to find out.
    pub fn parse(self) -> Result<JobRequest, Vec<FieldError>> {
        let mut c = Checker::new();
        if let Some(label) = &self.label {
            crate::text::check_line(&mut c, "label", label, MAX_LABEL_CHARS);
        }
        if self.version.is_some() && self.scenario_id.is_none() {
            c.push("version", "only with scenario_id");
        }
        let source = match (self.scenario, self.scenario_id) {
            (Some(document), None) => match crate::input::scenario(document) {
                Ok(valid) => Some(JobSource::Document(Box::new(valid))),
                Err(errors) => {
                    c.extend(errors);
                    None
                }
            },
            (None, Some(scenario_id)) => Some(JobSource::Archived {
                scenario_id,
                version: self.version,
            }),
            (Some(_), Some(_)) => {
                c.push(
                    "scenario_id",
                    "give either scenario or scenario_id, not both",
                );
                None
            }
            (None, None) => {
                c.push("scenario", "required: the scenario document to run");
                None
            }
        };
        let source = c
            .into_result(source)?
            .expect("a source when nothing was reported");
        Ok(JobRequest {
            source,
            analysis: self.analysis.into(),
            label: self.label,
        })
    }
}

/// `GET /api/v1/jobs`, as sent.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Only jobs in this status: queued, running, succeeded, failed or cancelled.
    #[param(value_type = Option<JobStatus>)]
    status: Option<String>,
    /// Page size, 1 to 500 (default 50).
    #[param(value_type = Option<i64>, minimum = 1, maximum = 500)]
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    #[param(pattern = r"^-?[0-9]{1,18}$")]
    cursor: Option<String>,
}

/// A job listing, checked.
#[derive(Debug, Clone, Copy)]
pub struct JobList {
    pub status: Option<JobStatus>,
    pub page: PageRequest,
}

impl ListQuery {
    pub fn parse(&self) -> Result<JobList, Vec<FieldError>> {
        let mut c = Checker::new();
        let status = self.status.as_deref().and_then(|s| {
            let found = JobStatus::ALL
                .into_iter()
                .find(|status| status.as_str() == s);
            if found.is_none() {
                c.push("status", format!("unknown status {s:?}"));
            }
            found
        });
        let page = PageRequest::parse(
            self.limit.as_deref(),
            self.cursor.as_deref(),
            DEFAULT_PAGE,
            MAX_PAGE,
            &mut c,
        );
        c.into_result(JobList { status, page })
    }
}

/// A page of jobs, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobPage {
    pub items: Vec<JobSummary>,
    /// Pass as `cursor` for the next page; null on the last page.
    pub next_cursor: Option<String>,
}
