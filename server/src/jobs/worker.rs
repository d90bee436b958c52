//! The worker pool: each worker claims a job, runs sim-core on a blocking thread, keeps
//! its lease alive while it reports progress, and writes the results under that lease.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use sim_core::{Flow, Scenario, SimError};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use super::events::{Events, JobEvent};
use super::model::{JobRow, JobStatus};
use super::store::{JobStore, Lease};
use crate::db::{StoreError, StoreResult};
use crate::receipt::Receipt;
use crate::run::{self, Results};
use crate::telemetry::{Telemetry, panic_message};
use crate::work::{MoreWork, Wake};

/// Runs of one job that may take the process down before the job fails instead of
/// running again: a poison job must not crash every start for ever.
pub const MAX_CRASHED_RUNS: i64 = 3;

/// What a job fails with whose runs took the server down [`MAX_CRASHED_RUNS`] times.
pub(crate) fn crashed_error() -> String {
    format!("the server stopped during this job's run {MAX_CRASHED_RUNS} times; it is not retried")
}

/// How long a claimed job stays ours without a heartbeat.
const LEASE_MS: i64 = 10_000;
/// Progress is written and pushed at most this often per job (also the heartbeat).
const PROGRESS_PERIOD: Duration = Duration::from_millis(250);
/// How long a run's outcome is retried while the database is away.
const OUTCOME_RETRY: Duration = Duration::from_secs(30);
/// An idle worker looks at the queue at least this often (expired leases).
const IDLE_POLL: Duration = Duration::from_secs(1);
/// Runs whose lease ran out are looked for this often (one indexed query): a dead node's
/// job is queued again at most a second after its lease ran out.
const RESCUE_PERIOD: Duration = Duration::from_secs(1);

/// Why a run was asked to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StopReason {
    Cancelled = 1,
    Shutdown = 2,
    TimeCap = 3,
    LeaseLost = 4,
}

/// Why a run produced no results.
#[derive(Debug, thiserror::Error)]
enum RunFailure {
    /// The run obeyed a stop request; the [`RunControl`] says whose.
    #[error("the run was stopped")]
    Stopped,
    /// The stored job cannot be run (only a database edited by hand holds one).
    #[error("{0}")]
    Unreadable(String),
    #[error("{0}")]
    Simulation(SimError),
    #[error("the simulation panicked: {0}")]
    Panicked(String),
    #[error("the simulation thread failed: {0}")]
    Thread(String),
}

/// Shared between a run's blocking thread and its supervisor: the progress the run
/// reports and the stop request the run obeys.
#[derive(Debug, Default)]
pub struct RunControl {
    progress_bits: AtomicU64,
    stop: AtomicU8,
}

impl RunControl {
    pub fn stop(&self, reason: StopReason) {
        // The first reason wins: a shutdown after a cancel is still a cancel.
        let _ = self
            .stop
            .compare_exchange(0, reason as u8, Ordering::SeqCst, Ordering::SeqCst);
    }

    fn reason(&self) -> Option<StopReason> {
        match self.stop.load(Ordering::SeqCst) {
            1 => Some(StopReason::Cancelled),
            2 => Some(StopReason::Shutdown),
            3 => Some(StopReason::TimeCap),
            4 => Some(StopReason::LeaseLost),
            _ => None,
        }
    }

    fn progress(&self) -> f64 {
        f64::from_bits(self.progress_bits.load(Ordering::Relaxed))
    }

    /// Called by the run: records progress, says whether to go on.
    fn report(&self, fraction_done: f64) -> Flow {
        self.progress_bits
            .store(fraction_done.to_bits(), Ordering::Relaxed);
        if self.stop.load(Ordering::Relaxed) == 0 {
            Flow::Continue
        } else {
            Flow::Stop
        }
    }
}

/// How the pool runs its jobs.
#[derive(Debug, Clone)]
pub struct WorkerSettings {
    pub count: usize,
    /// Wall time one run may take before it is stopped and fails, s.
    pub time_cap_s: f64,
    /// Test hook: a job labelled `panic` panics inside its run.
    pub fault_injection: bool,
}

/// The worker pool of this process: it starts the workers, wakes them when a job is
/// queued, and stops a run that is cancelled or deleted.
#[derive(Clone)]
pub struct Workers {
    inner: Arc<Pool>,
}

struct Pool {
    store: JobStore,
    events: Events,
    settings: WorkerSettings,
    telemetry: Arc<Telemetry>,
    shutdown: CancellationToken,
    /// Names this process's workers in the lease column.
    instance_id: String,
    /// Wakes an idle worker when a job is queued.
    queue: Wake,
    /// The runs in this process, by job id.
    runs: Mutex<HashMap<String, Arc<RunControl>>>,
    /// What a worker runs when no job is queued (study members).
    more: std::sync::OnceLock<Arc<dyn MoreWork>>,
    running: AtomicUsize,
}

/// Started workers; [`Started::stopped`] waits for them to finish after shutdown.
pub struct Started {
    workers: Workers,
    handles: Vec<JoinHandle<()>>,
}

impl Started {
    pub async fn stopped(self) {
        for handle in self.handles {
            let _ = handle.await;
        }
        self.workers.inner.running.store(0, Ordering::SeqCst);
    }
}

impl Workers {
    pub fn new(
        store: JobStore,
        events: Events,
        settings: WorkerSettings,
        telemetry: Arc<Telemetry>,
        shutdown: CancellationToken,
    ) -> Workers {
        Workers {
            inner: Arc::new(Pool {
                store,
                events,
                settings,
                telemetry,
                shutdown,
                instance_id: uuid::Uuid::now_v7().to_string(),
                queue: Wake::default(),
                runs: Mutex::default(),
                more: std::sync::OnceLock::new(),
                running: AtomicUsize::new(0),
            }),
        }
    }

    /// Starts the workers, and the rescue of expired leases beside them; they run until
    /// the shutdown token is cancelled.
    pub fn start(&self) -> Started {
        let count = self.inner.settings.count;
        let mut handles: Vec<JoinHandle<()>> = (0..count)
            .map(|n| {
                let pool = Arc::clone(&self.inner);
                let owner = format!("{}/worker-{n}", pool.instance_id);
                tokio::spawn(async move { pool.work(owner).await })
            })
            .collect();
        let pool = Arc::clone(&self.inner);
        handles.push(tokio::spawn(async move { pool.rescue().await }));
        self.inner.running.store(count, Ordering::SeqCst);
        Started {
            workers: self.clone(),
            handles,
        }
    }

    /// A job was queued: an idle worker takes it now rather than at its next poll, and a
    /// worker running study members takes it after the member it is running.
    pub fn wake(&self) {
        self.inner.queue.job_queued();
    }

    /// Work the workers run when no job is queued; set once, before [`Workers::start`].
    pub fn run_also(&self, more: Arc<dyn MoreWork>) {
        if self.inner.more.set(more).is_err() {
            tracing::warn!("the pool's other work was set twice; the first stays");
        }
    }

    /// What services hold to wake an idle worker.
    pub fn wake_handle(&self) -> Wake {
        self.inner.queue.clone()
    }

    /// Asks the run of job `id`, if one is in this process, to stop.
    pub fn stop_run(&self, id: &str, reason: StopReason) {
        if let Some(control) = self.inner.runs().get(id) {
            control.stop(reason);
        }
    }

    /// This process's name in the lease column (`{id}/worker-{n}`): the node's id.
    pub fn node_id(&self) -> &str {
        &self.inner.instance_id
    }

    /// The pool's size and per-run time cap, s.
    pub fn settings(&self) -> &WorkerSettings {
        &self.inner.settings
    }

    pub fn running(&self) -> usize {
        self.inner.running.load(Ordering::SeqCst)
    }
}

/// Runs sim-core off the async runtime.
fn compute(
    job: &JobRow,
    control: &RunControl,
    fault_injection: bool,
) -> Result<(Results, Receipt), RunFailure> {
    let scenario: Scenario = serde_json::from_str(&job.scenario)
        .map_err(|e| RunFailure::Unreadable(format!("the stored scenario cannot be read: {e}")))?;
    let scenario = scenario.validate().map_err(|errors| {
        let errors: Vec<String> = errors.iter().map(ToString::to_string).collect();
        RunFailure::Unreadable(format!(
            "the stored scenario is invalid: {}",
            errors.join("; ")
        ))
    })?;
    if fault_injection && job.label.as_deref() == Some("panic") {
        panic!("fault injection: job {} asked to panic", job.id);
    }
    let results = run::execute(&scenario, job.analysis.into(), |fraction| {
        control.report(fraction)
    })
    .map_err(|error| match error {
        SimError::Cancelled => RunFailure::Stopped,
        error => RunFailure::Simulation(error),
    })?;
    let receipt = results.receipt(&scenario);
    Ok((results, receipt))
}

impl Pool {
    fn runs(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<RunControl>>> {
        self.runs
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    async fn work(&self, owner: String) {
        tracing::info!(%owner, "worker started");
        while !self.shutdown.is_cancelled() {
            // Read before the claim: a job queued after it stops the members run next.
            let jobs_seen = self.queue.jobs_queued();
            match self.store.claim(&owner, LEASE_MS).await {
                Ok(Some(job)) => self.run(&owner, job).await,
                // Single jobs first: a job queued during a study waits one batch at most.
                Ok(None) if self.run_more(&owner, jobs_seen).await => {}
                Ok(None) => {
                    tokio::select! {
                        _ = self.queue.woken() => {}
                        _ = tokio::time::sleep(IDLE_POLL) => {}
                        _ = self.shutdown.cancelled() => {}
                    }
                }
                Err(error) => {
                    tracing::warn!(%owner, %error, "claiming a job failed; retrying");
                    tokio::time::sleep(IDLE_POLL).await;
                }
            }
        }
        tracing::info!(%owner, "worker stopped");
    }

    /// Every [`RESCUE_PERIOD`]: the runs whose lease ran out, whichever node's, count a
    /// crash and go back to the queue (or fail, at [`MAX_CRASHED_RUNS`]).
    async fn rescue(&self) {
        let error = crashed_error();
        let mut tick =
            tokio::time::interval_at(tokio::time::Instant::now() + RESCUE_PERIOD, RESCUE_PERIOD);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = self.shutdown.cancelled() => return,
            }
            match self.store.rescue_expired(MAX_CRASHED_RUNS, &error).await {
                Ok(rescued) => {
                    for id in &rescued.failed {
                        tracing::error!(job = %id, "{error}");
                    }
                    if rescued.requeued > 0 {
                        tracing::warn!(
                            requeued = rescued.requeued,
                            "runs whose lease ran out returned to the queue"
                        );
                        self.queue.job_queued();
                    }
                }
                Err(error) => tracing::warn!(%error, "rescuing expired leases failed"),
            }
        }
    }

    async fn run_more(&self, owner: &str, jobs_seen: u64) -> bool {
        match self.more.get() {
            Some(more) => more.run_some(owner, jobs_seen).await,
            None => false,
        }
    }

    async fn run(&self, owner: &str, job: JobRow) {
        let id = job.id.clone();
        let lease = Lease::of(owner, &job);
        tracing::info!(job = %id, attempt = job.attempts, analysis = job.analysis.as_str(), "run started");
        let started = Instant::now();
        let control = Arc::new(RunControl::default());
        self.runs().insert(id.clone(), Arc::clone(&control));
        self.events.publish(JobEvent::status(&job));

        let time_cap = Duration::from_secs_f64(self.settings.time_cap_s.max(0.0));
        let fault_injection = self.settings.fault_injection;
        // What a failure is recorded with: the stored scenario's, with no trace.
        let receipt = Receipt::of_document(&job.scenario, None);
        let run_control = Arc::clone(&control);
        let mut handle =
            tokio::task::spawn_blocking(move || compute(&job, &run_control, fault_injection));
        let mut tick = tokio::time::interval_at(
            tokio::time::Instant::now() + PROGRESS_PERIOD,
            PROGRESS_PERIOD,
        );
        let mut reported = 0.0;
        let joined = loop {
            tokio::select! {
                joined = &mut handle => break joined,
                _ = self.shutdown.cancelled(), if control.reason().is_none() => {
                    control.stop(StopReason::Shutdown);
                }
                _ = tick.tick() => {
                    if started.elapsed() >= time_cap {
                        control.stop(StopReason::TimeCap);
                    }
                    let progress = control.progress();
                    match self.store.heartbeat(&id, lease, progress, LEASE_MS).await {
                        Ok(true) => {}
                        Ok(false) => control.stop(StopReason::LeaseLost),
                        Err(error) => tracing::warn!(job = %id, %error, "heartbeat failed"),
                    }
                    if progress != reported {
                        reported = progress;
                        self.events.publish(JobEvent::progress(&id, progress));
                    }
                }
            }
        };
        let duration_s = started.elapsed().as_secs_f64();
        self.runs().remove(&id);

        let computed = joined.unwrap_or_else(|error| {
            Err(match error.try_into_panic() {
                Ok(payload) => RunFailure::Panicked(panic_message(payload.as_ref())),
                Err(error) => RunFailure::Thread(error.to_string()),
            })
        });
        // A stop request explains a run that stopped; a run that failed on its own (a
        // panic, an unstable model) failed, whatever was asked of it meanwhile.
        // A database that is away (PostgreSQL restarting) is waited for: the outcome is
        // written under the lease, which no one else can take until it runs out.
        let reason = control.reason();
        let mut written = self
            .write_outcome(&id, lease, duration_s, &computed, reason, &receipt)
            .await;
        let deadline = Instant::now() + OUTCOME_RETRY;
        let mut cut_off = false;
        while matches!(written, Err(StoreError::Busy(_)))
            && Instant::now() < deadline
            && !self.shutdown.is_cancelled()
        {
            tracing::warn!(job = %id, "the database is away; retrying the run's outcome");
            cut_off = true;
            tokio::time::sleep(IDLE_POLL / 2).await;
            written = self
                .write_outcome(&id, lease, duration_s, &computed, reason, &receipt)
                .await;
        }
        match written {
            Ok(true) => {}
            // A connection lost during COMMIT leaves it unknown whether the commit took; the
            // retry, fenced, finds the run no longer ours. If the job succeeded at our attempt,
            // no one claimed it since, so it was our write that took.
            Ok(false) if cut_off && computed.is_ok() && self.succeeded_at(&id, lease).await => {
                tracing::info!(job = %id, committed_before_cut_off = true, "results stored");
            }
            Ok(false) => {
                tracing::info!(job = %id, "run ended without its lease (cancelled or deleted)")
            }
            Err(error) => tracing::error!(job = %id, %error, "storing the run's outcome failed"),
        }
        self.telemetry.observe_run(duration_s);
        if let Ok(Some(row)) = self.store.get(&id).await {
            tracing::info!(job = %id, status = row.status.as_str(), duration_s, "run ended");
            self.events.publish(JobEvent::status(&row));
        }
    }

    /// Whether the job succeeded at `lease`'s attempt: no one claimed it after us.
    async fn succeeded_at(&self, id: &str, lease: Lease<'_>) -> bool {
        matches!(
            self.store.get(id).await,
            Ok(Some(row)) if row.status == JobStatus::Succeeded && row.attempts == lease.attempt
        )
    }

    /// Writes how the run ended: its results, its failure, or its return to the queue.
    async fn write_outcome(
        &self,
        id: &str,
        lease: Lease<'_>,
        duration_s: f64,
        computed: &Result<(Results, Receipt), RunFailure>,
        reason: Option<StopReason>,
        receipt: &Receipt,
    ) -> StoreResult<bool> {
        match (computed, reason) {
            (Ok((results, receipt)), _) => {
                self.store_results(id, lease, duration_s, results, receipt)
                    .await
            }
            (Err(_), Some(StopReason::Cancelled | StopReason::LeaseLost)) => Ok(false),
            (Err(RunFailure::Stopped), Some(StopReason::Shutdown)) => {
                tracing::info!(job = %id, "run interrupted by shutdown; back in the queue");
                self.store.requeue(id, lease).await
            }
            (Err(RunFailure::Stopped), Some(StopReason::TimeCap)) => {
                let error = format!(
                    "the run exceeded the per-job time cap of {} s and was stopped",
                    self.settings.time_cap_s
                );
                self.fail(id, lease, duration_s, &error, receipt).await
            }
            (Err(failure), _) => {
                self.fail(id, lease, duration_s, &failure.to_string(), receipt)
                    .await
            }
        }
    }

    async fn fail(
        &self,
        id: &str,
        lease: Lease<'_>,
        duration_s: f64,
        error: &str,
        receipt: &Receipt,
    ) -> StoreResult<bool> {
        tracing::warn!(job = %id, %error, "run failed");
        self.store
            .finish(id, lease, duration_s, Err((error, receipt)))
            .await
    }

    async fn store_results(
        &self,
        id: &str,
        lease: Lease<'_>,
        duration_s: f64,
        results: &Results,
        receipt: &Receipt,
    ) -> StoreResult<bool> {
        let storing = Instant::now();
        let written = match self
            .store
            .finish(id, lease, duration_s, Ok((results, receipt)))
            .await
        {
            // No room for the results: the job fails and says why; the rest goes on.
            Err(full @ StoreError::Full(_)) => {
                let receipt = Receipt {
                    trace_sha256: None,
                    ..receipt.clone()
                };
                self.fail(id, lease, duration_s, &full.to_string(), &receipt)
                    .await
            }
            written => written,
        };
        let store_s = storing.elapsed().as_secs_f64();
        self.telemetry.observe_store(store_s);
        if matches!(written, Ok(true)) {
            tracing::info!(job = %id, compute_s = duration_s, store_s, "results stored");
        }
        written
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::Database;
    use crate::jobs::model::{JobAnalysis, JobStatus};
    use crate::jobs::store::{Insert, NewJob, QueueCaps};
    use crate::traces::TraceRequest;
    use crate::traces::TraceService;
    use crate::traces::store::TraceStore;

    /// A hang guard for the run, not a speed requirement.
    const RUN_TIMEOUT: Duration = Duration::from_secs(120);

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_worker_runs_a_queued_job_to_its_results() {
        let database = Database::in_memory().await.unwrap();
        let store = JobStore::new(&database);
        let scenario = sim_core::Scenario {
            duration_s: 0.2,
            ..sim_core::Scenario::default()
        }
        .validate()
        .unwrap();
        let document = crate::input::stored(&scenario);
        let job = NewJob {
            id: "job-1",
            analysis: JobAnalysis::Transient,
            label: None,
            scenario: &document,
            simulated_s: 0.2,
            scenario_id: None,
            scenario_version: None,
            owner: "tester",
            idempotency: None,
            cost_steps: 1000,
            rerun_of: None,
        };
        assert!(matches!(
            store
                .insert(
                    job,
                    QueueCaps {
                        jobs: 10,
                        steps: u64::MAX
                    }
                )
                .await
                .unwrap(),
            Insert::Created(_)
        ));

        let events = Events::default();
        let mut received = events.subscribe();
        let shutdown = CancellationToken::new();
        let settings = WorkerSettings {
            count: 1,
            time_cap_s: 60.0,
            fault_injection: false,
        };
        let workers = Workers::new(
            store.clone(),
            events,
            settings,
            Arc::new(Telemetry::default()),
            shutdown.clone(),
        );
        let started = workers.start();
        assert_eq!(workers.running(), 1);
        let last = tokio::time::timeout(RUN_TIMEOUT, async {
            loop {
                let event = received.recv().await.unwrap();
                if event.is_final() {
                    return event;
                }
            }
        })
        .await
        .expect("the run ends");
        assert_eq!(
            (last.id.as_str(), last.status),
            ("job-1", JobStatus::Succeeded)
        );

        let row = store.get("job-1").await.unwrap().unwrap();
        assert_eq!(
            (row.status, row.attempts, row.progress),
            (JobStatus::Succeeded, 1, 1.0)
        );
        let metrics: serde_json::Value =
            serde_json::from_str(row.metrics.as_deref().unwrap()).unwrap();
        assert!((metrics["frequency_mean_hz"].as_f64().unwrap() - 400.0).abs() < 0.5);
        // The whole trace is stored: 0.2 s at the default 1 ms interval is 201 samples.
        let traces = TraceService::new(TraceStore::new(&database));
        let request = TraceRequest {
            selection: crate::traces::Selection::everything(),
            max_points: None,
        };
        let columns = traces.columns("job-1", &request).await.unwrap();
        assert_eq!(columns.len(), sim_core::CHANNEL_COUNT);
        assert_eq!(columns[0].len(), 201);

        shutdown.cancel();
        started.stopped().await;
        assert_eq!(workers.running(), 0);
    }
}
