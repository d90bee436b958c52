//! The rules of jobs: what may be submitted, cancelled and deleted, and when a job's
//! results may be read. Handlers call this; this calls the stores and the worker pool.

use std::sync::Arc;
use std::time::{Duration, Instant};

use sim_core::{FieldError, Flow, Scenario};
use tokio::sync::Semaphore;

use super::admission::Limits;
use super::events::{Events, JobEvent};
use super::model::{JobAnalysis, JobList, JobRequest, JobRow, JobSource, JobStatus, JobSummaryRow};
use super::store::{Idempotency, Insert, JobStore, NewJob, Recovered};
use super::verify::{Verification, compare_metrics, compare_trace_hashes, compare_traces};
use super::worker::{MAX_CRASHED_RUNS, StopReason, Workers, crashed_error};
use crate::accounts::model::Forbidden;
use crate::accounts::{Principal, Role};
use crate::archive::{ArchiveError, ArchiveService};
use crate::audit::Audit;
use crate::db::StoreError;
use crate::receipt::Receipt;
use crate::traces::{Block, TraceRequest, TraceService, selection::Selection};

/// Longest accepted `Idempotency-Key`, bytes.
pub const MAX_IDEMPOTENCY_KEY_BYTES: usize = 200;

#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("there is no job {0}")]
    NotFound(String),
    #[error("the request has invalid fields")]
    Invalid(Vec<FieldError>),
    #[error("the job queue is full ({queued} jobs of {queued_steps} simulation steps queued)")]
    QueueFull { queued: i64, queued_steps: u64 },
    #[error("job {id} has already finished ({}); it cannot be cancelled", status.as_str())]
    AlreadyFinished { id: String, status: JobStatus },
    #[error("job {id} is a {} analysis; {}", analysis.as_str(), where_results_are(id, *analysis))]
    OtherAnalysis { id: String, analysis: JobAnalysis },
    #[error("job {id} is {}; its {} is available once it has succeeded",
            status.as_str(), results_name(*wanted))]
    NotSucceeded {
        id: String,
        status: JobStatus,
        wanted: JobAnalysis,
    },
    #[error(
        "the trace of job {id} was dropped by the trace retention (--trace-retention-days) \
             on {dropped_at}; its metrics and verdicts are kept"
    )]
    TraceDropped { id: String, dropped_at: String },
    #[error("job {id} cannot be verified: {reason}")]
    Unverifiable { id: String, reason: String },
    #[error(transparent)]
    Forbidden(#[from] Forbidden),
    #[error(transparent)]
    Archive(#[from] ArchiveError),
    #[error(transparent)]
    Store(#[from] StoreError),
}

fn where_results_are(id: &str, analysis: JobAnalysis) -> String {
    match analysis {
        JobAnalysis::Transient => "its results are its trace and metrics".to_string(),
        JobAnalysis::Characteristic => {
            format!("it has no trace; see /api/v1/jobs/{id}/characteristic")
        }
    }
}

fn results_name(analysis: JobAnalysis) -> &'static str {
    match analysis {
        JobAnalysis::Transient => "trace",
        JobAnalysis::Characteristic => "characteristic",
    }
}

/// A submission's answer: the job, and whether this request created it.
pub struct Submitted {
    pub job: JobRow,
    /// False when the idempotency key named a job submitted before.
    pub created: bool,
}

/// What a verification holds a re-run's trace to.
enum Stored {
    /// The stored trace, as columns in channel order.
    Samples(Vec<Vec<f64>>),
    /// The stored receipt's trace hash: the trace itself was dropped.
    Hash(String),
}

#[derive(Clone)]
pub struct JobService {
    store: JobStore,
    archive: ArchiveService,
    events: Events,
    workers: Workers,
    audit: Audit,
    /// What one job may cost and the queue may hold.
    limits: Limits,
    /// Verifications running at once: one per worker at most (a verify runs a job).
    verify_slots: Arc<Semaphore>,
}

/// Ok if `principal` may cancel or delete `job`: its owner, or an admin.
fn require_owner(principal: &Principal, job: &JobRow, to: &str) -> Result<(), Forbidden> {
    let owns = job
        .owner
        .as_deref()
        .is_some_and(|owner| owner.eq_ignore_ascii_case(&principal.user));
    if owns || principal.is_admin() {
        Ok(())
    } else {
        Err(Forbidden(format!(
            "{to} job {} is for its owner ({}) or an admin",
            job.id,
            job.owner.as_deref().unwrap_or("nobody")
        )))
    }
}

impl JobService {
    pub fn new(
        store: JobStore,
        archive: ArchiveService,
        events: Events,
        workers: Workers,
        audit: Audit,
        limits: Limits,
    ) -> JobService {
        let verify_slots = Arc::new(Semaphore::new(workers.settings().count.max(1)));
        JobService {
            store,
            archive,
            events,
            workers,
            audit,
            limits,
            verify_slots,
        }
    }

    /// On start, before the workers: the runs a dead process left behind go back to the
    /// queue, except a job whose runs took the process down [`MAX_CRASHED_RUNS`] times,
    /// which fails.
    pub async fn recover_interrupted(&self) -> Result<Recovered, JobError> {
        let error = crashed_error();
        let recovered = self.store.recover_running(MAX_CRASHED_RUNS, &error).await?;
        for id in &recovered.failed {
            tracing::error!(job = %id, "{error}");
        }
        Ok(recovered)
    }

    /// Queues the job for `principal`, stored before this returns; an idempotency key the
    /// principal used before hands back that key's job instead, if the body is the same.
    pub async fn submit(
        &self,
        principal: &Principal,
        request: JobRequest,
        idempotency: Option<Idempotency<'_>>,
    ) -> Result<Submitted, JobError> {
        principal.require(Role::Editor, "submitting a job")?;
        let idempotency_key = idempotency.map(|i| i.key);
        if let Some(key) = idempotency_key
            && (key.is_empty() || key.len() > MAX_IDEMPOTENCY_KEY_BYTES)
        {
            return Err(JobError::Invalid(vec![FieldError::new(
                "Idempotency-Key",
                format!("must be 1 to {MAX_IDEMPOTENCY_KEY_BYTES} visible ASCII characters"),
            )]));
        }
        let (scenario, archived) = match request.source {
            JobSource::Document(scenario) => (*scenario, None),
            JobSource::Archived {
                scenario_id,
                version,
            } => {
                let (scenario, version) = self
                    .archive
                    .resolve_for_job(principal, &scenario_id, version)
                    .await?;
                (scenario, Some((scenario_id, version)))
            }
        };
        let cost_steps = self
            .limits
            .admit(&scenario, request.analysis.into())
            .map_err(JobError::Invalid)?;
        let document = crate::input::stored(&scenario);
        let id = uuid::Uuid::now_v7().to_string();
        let job = NewJob {
            id: &id,
            analysis: request.analysis,
            label: request.label.as_deref(),
            scenario: &document,
            simulated_s: scenario.scenario().duration_s,
            scenario_id: archived.as_ref().map(|(id, _)| id.as_str()),
            scenario_version: archived.as_ref().map(|(_, version)| *version),
            owner: &principal.user,
            idempotency,
            cost_steps,
            rerun_of: None,
        };
        match self.store.insert(job, self.limits.queue).await? {
            Insert::Created(job) => {
                tracing::info!(job = %job.id, analysis = job.analysis.as_str(), "job queued");
                self.workers.wake();
                self.events.publish(JobEvent::status(&job));
                self.audit
                    .record(principal, "job.submit", Some(&job.id), job.label.as_deref())
                    .await?;
                Ok(Submitted { job, created: true })
            }
            Insert::Existing(job) => {
                let same = idempotency.map(|i| i.body_sha256) == job.idempotency_sha256.as_deref();
                if !same {
                    return Err(JobError::Invalid(vec![FieldError::new(
                        "Idempotency-Key",
                        format!(
                            "was used for job {} with a different body; use a new key for a new \
                             request",
                            job.id
                        ),
                    )]));
                }
                Ok(Submitted {
                    job,
                    created: false,
                })
            }
            Insert::QueueFull {
                queued,
                queued_steps,
            } => Err(JobError::QueueFull {
                queued,
                queued_steps,
            }),
        }
    }

    /// Queues a study member's re-run as a normal job of `principal`'s (editors): listed
    /// like any job, its trace kept like any job's, and saying which member it re-runs.
    pub async fn submit_rerun(
        &self,
        principal: &Principal,
        scenario: &sim_core::ValidScenario,
        label: &str,
        study_id: &str,
        member: i64,
    ) -> Result<JobRow, JobError> {
        principal.require(Role::Editor, "re-running a study member")?;
        let cost_steps = self
            .limits
            .admit(scenario, sim_core::Analysis::Transient)
            .map_err(JobError::Invalid)?;
        let document = crate::input::stored(scenario);
        let id = uuid::Uuid::now_v7().to_string();
        let job = NewJob {
            id: &id,
            analysis: JobAnalysis::Transient,
            label: Some(label),
            scenario: &document,
            simulated_s: scenario.scenario().duration_s,
            scenario_id: None,
            scenario_version: None,
            owner: &principal.user,
            idempotency: None,
            cost_steps,
            rerun_of: Some((study_id, member)),
        };
        match self.store.insert(job, self.limits.queue).await? {
            Insert::Created(job) | Insert::Existing(job) => {
                tracing::info!(job = %job.id, study = %study_id, member, "member re-run queued");
                self.workers.wake();
                self.events.publish(JobEvent::status(&job));
                self.audit
                    .record(principal, "job.submit", Some(&job.id), job.label.as_deref())
                    .await?;
                Ok(job)
            }
            Insert::QueueFull {
                queued,
                queued_steps,
            } => Err(JobError::QueueFull {
                queued,
                queued_steps,
            }),
        }
    }

    pub async fn get(&self, id: &str) -> Result<JobRow, JobError> {
        self.store
            .get(id)
            .await?
            .ok_or_else(|| JobError::NotFound(id.to_string()))
    }

    /// A page of jobs, newest first, and the cursor of the next page.
    pub async fn list(
        &self,
        query: JobList,
    ) -> Result<(Vec<JobSummaryRow>, Option<String>), JobError> {
        let page = query.page;
        let mut rows = self
            .store
            .list(query.status, page.cursor, page.fetch())
            .await?;
        let next_cursor = page.next_cursor(&mut rows, |row| row.seq);
        Ok((rows, next_cursor))
    }

    /// Cancels a queued or running job: its owner or an admin. A running one stops within
    /// a second.
    pub async fn cancel(&self, principal: &Principal, id: &str) -> Result<JobRow, JobError> {
        require_owner(principal, &self.get(id).await?, "cancelling")?;
        let row = self
            .store
            .cancel(id)
            .await?
            .ok_or_else(|| JobError::NotFound(id.to_string()))?;
        self.workers.stop_run(id, StopReason::Cancelled);
        match row.status {
            JobStatus::Cancelled => {
                self.events.publish(JobEvent::status(&row));
                self.audit
                    .record(principal, "job.cancel", Some(id), None)
                    .await?;
                Ok(row)
            }
            status => Err(JobError::AlreadyFinished {
                id: id.to_string(),
                status,
            }),
        }
    }

    /// Deletes a job and its trace: its owner or an admin. A running one is stopped
    /// first.
    pub async fn delete(&self, principal: &Principal, id: &str) -> Result<(), JobError> {
        require_owner(principal, &self.get(id).await?, "deleting")?;
        if !self.store.delete(id).await? {
            return Err(JobError::NotFound(id.to_string()));
        }
        self.workers.stop_run(id, StopReason::Cancelled);
        self.events.publish(JobEvent::deleted(id));
        self.audit
            .record(principal, "job.delete", Some(id), None)
            .await?;
        Ok(())
    }

    /// Pins or unpins a job, so that retention keeps or may drop its trace: the same
    /// rule as deleting it (its owner or an admin).
    pub async fn set_pinned(
        &self,
        principal: &Principal,
        id: &str,
        pinned: bool,
    ) -> Result<JobRow, JobError> {
        require_owner(principal, &self.get(id).await?, "pinning")?;
        let row = self
            .store
            .set_pinned(id, pinned)
            .await?
            .ok_or_else(|| JobError::NotFound(id.to_string()))?;
        let action = if pinned { "job.pin" } else { "job.unpin" };
        self.audit.record(principal, action, Some(id), None).await?;
        Ok(row)
    }

    /// Drops the traces of unpinned jobs finished more than `days` days ago (the
    /// retention task); how many went.
    pub async fn drop_expired_traces(&self, days: u32) -> Result<usize, JobError> {
        let dropped = self.store.drop_traces_older_than(days).await?;
        for id in &dropped {
            tracing::info!(job = %id, days, "trace dropped by retention");
        }
        Ok(dropped.len())
    }

    /// The job, if it ran `analysis` and has succeeded with its trace still kept: only
    /// then are all its results there.
    pub async fn succeeded(&self, id: &str, analysis: JobAnalysis) -> Result<JobRow, JobError> {
        let row = self.succeeded_at_all(id, analysis).await?;
        if let Some(dropped_at) = &row.trace_dropped_at {
            return Err(JobError::TraceDropped {
                id: id.to_string(),
                dropped_at: dropped_at.clone(),
            });
        }
        Ok(row)
    }

    /// The job, if it ran `analysis` and has succeeded, whether or not the trace retention
    /// has dropped its trace since.
    async fn succeeded_at_all(&self, id: &str, analysis: JobAnalysis) -> Result<JobRow, JobError> {
        let row = self.get(id).await?;
        if row.analysis != analysis {
            return Err(JobError::OtherAnalysis {
                id: id.to_string(),
                analysis: row.analysis,
            });
        }
        if row.status != JobStatus::Succeeded {
            return Err(JobError::NotSucceeded {
                id: id.to_string(),
                status: row.status,
                wanted: analysis,
            });
        }
        Ok(row)
    }

    /// A succeeded characteristic job's curves, as the JSON text stored.
    pub async fn characteristic(&self, id: &str) -> Result<String, JobError> {
        self.succeeded(id, JobAnalysis::Characteristic).await?;
        self.store.characteristic(id).await?.ok_or_else(|| {
            StoreError::Corrupt(format!("job {id} succeeded without its curves")).into()
        })
    }

    /// Runs a succeeded transient job's stored scenario again and compares: editors and
    /// admins (it changes nothing stored, but costs a run). At most one verification per
    /// worker runs at once (others wait their turn), off the runtime, under the job time
    /// cap.
    pub async fn verify(
        &self,
        principal: &Principal,
        id: &str,
        traces: &TraceService,
    ) -> Result<Verification, JobError> {
        principal.require(Role::Editor, "verifying a job")?;
        let row = self.succeeded_at_all(id, JobAnalysis::Transient).await?;
        let unverifiable = |reason: String| JobError::Unverifiable {
            id: id.to_string(),
            reason,
        };
        let scenario: Scenario = serde_json::from_str(&row.scenario)
            .map_err(|e| unverifiable(format!("its stored scenario cannot be read: {e}")))?;
        let scenario = scenario.validate().map_err(|errors| {
            let errors: Vec<String> = errors.iter().map(ToString::to_string).collect();
            unverifiable(format!(
                "its stored scenario is invalid: {}",
                errors.join("; ")
            ))
        })?;
        let request = TraceRequest {
            selection: Selection::everything(),
            max_points: None,
        };
        // A trace the retention dropped is held to the hash its receipt keeps.
        let stored_receipt: Option<Receipt> = row
            .receipt
            .as_deref()
            .and_then(|text| serde_json::from_str(text).ok());
        let stored = match (&row.trace_dropped_at, &stored_receipt) {
            (None, _) => {
                Stored::Samples(traces.columns(id, &request).await.map_err(|e| match e {
                    crate::traces::TraceError::Store(e) => JobError::Store(e),
                    e => unverifiable(e.to_string()),
                })?)
            }
            (
                Some(_),
                Some(Receipt {
                    trace_sha256: Some(hash),
                    ..
                }),
            ) => Stored::Hash(hash.clone()),
            (Some(dropped_at), _) => {
                return Err(unverifiable(format!(
                    "the trace retention dropped its trace on {dropped_at}, and it has no \
                     receipt whose trace hash a re-run could be held to"
                )));
            }
        };
        let _slot = self
            .verify_slots
            .acquire()
            .await
            .expect("the verify semaphore is never closed");
        let cap = Duration::from_secs_f64(self.workers.settings().time_cap_s.max(0.0));
        let run_scenario = scenario.clone();
        let ran = tokio::task::spawn_blocking(move || {
            let started = Instant::now();
            crate::run::execute(&run_scenario, sim_core::Analysis::Transient, |_| {
                if started.elapsed() > cap {
                    Flow::Stop
                } else {
                    Flow::Continue
                }
            })
        })
        .await
        .map_err(|e| unverifiable(format!("the re-run failed: {e}")))?
        .map_err(|e| match e {
            sim_core::SimError::Cancelled => unverifiable(format!(
                "the re-run exceeded the per-job time cap of {} s",
                cap.as_secs_f64()
            )),
            e => unverifiable(format!("the re-run failed: {e}")),
        })?;
        let rerun = ran.receipt(&scenario);
        let crate::run::Results::Transient { outcome, trace, .. } = ran else {
            unreachable!("a transient analysis gives a transient result")
        };
        let blocks: Vec<Block> = trace.into_iter().map(Block::from).collect();
        let rerun_columns: Vec<Vec<f64>> = (0..sim_core::CHANNEL_COUNT)
            .map(|c| {
                blocks
                    .iter()
                    .flat_map(|b| b.column(c, 0..b.samples()))
                    .collect()
            })
            .collect();
        let stored_metrics = row
            .metrics
            .as_deref()
            .map(crate::input::stored_json)
            .unwrap_or_default();
        let rerun_metrics = serde_json::to_value(&outcome.metrics).expect("metrics serialise");
        let metrics = compare_metrics(&stored_metrics, &rerun_metrics);
        let trace = match &stored {
            Stored::Samples(stored) => compare_traces(stored, &rerun_columns),
            Stored::Hash(hash) => {
                compare_trace_hashes(hash, rerun.trace_sha256.as_deref().unwrap_or_default())
            }
        };
        let identical = metrics.differing.is_empty() && trace.identical;
        self.audit
            .record(
                principal,
                "job.verify",
                Some(id),
                Some(if identical { "identical" } else { "different" }),
            )
            .await?;
        Ok(Verification {
            identical,
            receipt: row.receipt.as_deref().map(crate::input::stored_json),
            rerun,
            metrics,
            trace,
        })
    }

    /// The job's events from now on (subscribe before reading the job, so that no
    /// change falls between the two).
    pub fn subscribe(&self) -> tokio::sync::broadcast::Receiver<JobEvent> {
        self.events.subscribe()
    }

    pub async fn count_by_status(&self) -> Result<Vec<(JobStatus, i64)>, JobError> {
        Ok(self.store.count_by_status().await?)
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use serde_json::json;
    use tokio_util::sync::CancellationToken;

    use super::*;
    use crate::accounts::AccountService;
    use crate::accounts::store::AccountStore;
    use crate::archive::model::ScenarioBody;
    use crate::archive::store::ArchiveStore;
    use crate::db::Database;
    use crate::jobs::worker::WorkerSettings;
    use crate::telemetry::Telemetry;

    /// A job service over a fresh in-memory database, its pool not started.
    async fn service() -> (JobService, ArchiveService) {
        let database = Database::in_memory().await.unwrap();
        let store = JobStore::new(&database);
        let events = Events::default();
        let settings = WorkerSettings {
            count: 1,
            time_cap_s: 60.0,
            fault_injection: false,
        };
        let workers = Workers::new(
            store.clone(),
            events.clone(),
            settings,
            Arc::new(Telemetry::default()),
            CancellationToken::new(),
        );
        let audit = Audit::new(&database);
        let accounts = AccountService::new(AccountStore::new(&database), audit.clone());
        let archive = ArchiveService::new(ArchiveStore::new(&database), accounts, audit.clone());
        let limits = Limits {
            queue: crate::jobs::store::QueueCaps {
                jobs: 10,
                steps: u64::MAX,
            },
            max_steps_per_run: 360_000_000,
            max_trace_samples: 2_000_000,
            max_characteristic_s: 3600.0,
        };
        let jobs = JobService::new(store, archive.clone(), events, workers, audit, limits);
        (jobs, archive)
    }

    fn body(leakage: f64) -> ScenarioBody {
        serde_json::from_value(json!({
            "name": "worn pump",
            "scenario": {"duration_s": 0.1, "hydraulics": {"leakage_coefficient": leakage}},
        }))
        .unwrap()
    }

    fn archived(scenario_id: &str, version: Option<i64>) -> JobRequest {
        JobRequest {
            source: JobSource::Archived {
                scenario_id: scenario_id.to_string(),
                version,
            },
            analysis: JobAnalysis::Transient,
            label: None,
        }
    }

    #[tokio::test]
    async fn a_job_runs_the_archive_version_it_names_and_cancels() {
        let (jobs, archive) = service().await;
        let alice = Principal::system("alice", Role::Editor);
        let (first, _) = archive
            .create(&alice, body(2e-12).parse("alice", None).unwrap())
            .await
            .unwrap();
        let id = first.scenario_id.clone();
        let (second, _) = archive
            .update(&alice, &id, body(6e-12).parse("alice", None).unwrap())
            .await
            .unwrap();
        assert_eq!((second.version.version, second.changed), (2, true));

        let submitted = jobs
            .submit(&alice, archived(&id, Some(1)), None)
            .await
            .unwrap();
        let job = submitted.job;
        assert!(submitted.created);
        assert_eq!(job.status, JobStatus::Queued);
        assert_eq!(
            (job.scenario_id.as_deref(), job.scenario_version),
            (Some(id.as_str()), Some(1))
        );
        let scenario: serde_json::Value = serde_json::from_str(&job.scenario).unwrap();
        assert_eq!(scenario["hydraulics"]["leakage_coefficient"], 2e-12);
        let latest = jobs
            .submit(&alice, archived(&id, None), None)
            .await
            .unwrap()
            .job;
        assert_eq!(latest.scenario_version, Some(2));

        let viewer = Principal::system("victor", Role::Viewer);
        assert!(matches!(
            jobs.cancel(&viewer, &job.id).await,
            Err(JobError::Forbidden(_))
        ));
        let cancelled = jobs.cancel(&alice, &job.id).await.unwrap();
        assert_eq!(cancelled.status, JobStatus::Cancelled);
        assert_eq!(
            jobs.get(&job.id).await.unwrap().status,
            JobStatus::Cancelled
        );
        assert!(matches!(
            jobs.succeeded(&job.id, JobAnalysis::Transient).await,
            Err(JobError::NotSucceeded {
                status: JobStatus::Cancelled,
                ..
            })
        ));

        match jobs.submit(&alice, archived(&id, Some(3)), None).await {
            Err(JobError::Archive(ArchiveError::Invalid(errors))) => {
                assert_eq!(errors.len(), 1);
                assert_eq!(errors[0].field, "version");
                assert!(
                    errors[0].message.contains("1 to 2"),
                    "{}",
                    errors[0].message
                );
            }
            other => panic!("version 3 does not exist: {:?}", other.map(|s| s.job.id)),
        }
        assert!(matches!(
            jobs.cancel(&alice, "no-such-job").await,
            Err(JobError::NotFound(_))
        ));
    }
}
