//! The worker pool: each worker claims a job, runs sim-core on a blocking thread, keeps
//! its lease alive while it reports progress, and writes the results under that lease.

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use sim_core::{Analysis, Flow, Scenario, SimError};
use tokio::task::JoinHandle;

use super::events::JobEvent;
use super::model::JobRow;
use super::store::{self, Finish};
use crate::app::AppState;
use crate::runner::{self, Report};

/// How long a claimed job stays ours without a heartbeat.
const LEASE_MS: i64 = 10_000;
/// Progress is written and pushed at most this often per job (also the heartbeat).
const PROGRESS_PERIOD: Duration = Duration::from_millis(250);
/// An idle worker looks at the queue at least this often (expired leases).
const IDLE_POLL: Duration = Duration::from_secs(1);

/// Why a run was asked to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StopReason {
    Cancelled = 1,
    Shutdown = 2,
    TimeCap = 3,
    LeaseLost = 4,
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

pub fn spawn(state: &AppState, count: usize) -> Vec<JoinHandle<()>> {
    (0..count)
        .map(|n| {
            let state = state.clone();
            let owner = format!("{}/worker-{n}", state.instance_id);
            tokio::spawn(async move { work(state, owner).await })
        })
        .collect()
}

async fn work(state: AppState, owner: String) {
    tracing::info!(%owner, "worker started");
    while !state.shutdown.is_cancelled() {
        match store::claim(&state.db, &owner, LEASE_MS).await {
            Ok(Some(job)) => run(&state, &owner, job).await,
            Ok(None) => {
                tokio::select! {
                    _ = state.queue.notified() => {}
                    _ = tokio::time::sleep(IDLE_POLL) => {}
                    _ = state.shutdown.cancelled() => {}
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

fn to_json(value: &impl serde::Serialize) -> String {
    serde_json::to_string(value).expect("results serialise")
}

/// Runs sim-core and prepares what to store, all off the async runtime.
fn compute(job: &JobRow, control: &RunControl, fault_injection: bool) -> Result<Finish, String> {
    let scenario: Scenario = serde_json::from_str(&job.scenario)
        .map_err(|e| format!("the stored scenario cannot be read: {e}"))?;
    let analysis: Analysis =
        serde_json::from_value(serde_json::Value::String(job.analysis.clone()))
            .map_err(|e| format!("the stored analysis cannot be read: {e}"))?;
    let scenario = scenario.validate().map_err(|errors| {
        let errors: Vec<String> = errors.iter().map(ToString::to_string).collect();
        format!("the stored scenario is invalid: {}", errors.join("; "))
    })?;
    if fault_injection && job.label.as_deref() == Some("panic") {
        panic!("fault injection: job {} asked to panic", job.id);
    }
    match runner::execute(&scenario, analysis, |fraction| control.report(fraction)) {
        Ok(Report::Transient { outcome, trace }) => Ok(Finish::Transient {
            metrics: to_json(&outcome.metrics),
            verdicts: to_json(&outcome.verdicts),
            disturbances: to_json(&outcome.disturbances),
            chunks: trace,
        }),
        Ok(Report::Characteristic(characteristic)) => Ok(Finish::Characteristic {
            characteristic: to_json(&characteristic),
        }),
        Err(SimError::Cancelled) => Err(String::new()),
        Err(error) => Err(error.to_string()),
    }
}

async fn run(state: &AppState, owner: &str, job: JobRow) {
    let id = job.id.clone();
    tracing::info!(job = %id, attempt = job.attempts, analysis = %job.analysis, "run started");
    let started = Instant::now();
    let control = Arc::new(RunControl::default());
    state.register_run(&id, &control);
    state.publish(JobEvent::status(&job));

    let time_cap = Duration::from_secs_f64(state.config.job_time_cap_s.max(0.0));
    let fault_injection = state.config.fault_injection;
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
            _ = state.shutdown.cancelled(), if control.reason().is_none() => {
                control.stop(StopReason::Shutdown);
            }
            _ = tick.tick() => {
                if started.elapsed() >= time_cap {
                    control.stop(StopReason::TimeCap);
                }
                let progress = control.progress();
                match store::heartbeat(&state.db, &id, owner, progress, LEASE_MS).await {
                    Ok(true) => {}
                    Ok(false) => control.stop(StopReason::LeaseLost),
                    Err(error) => tracing::warn!(job = %id, %error, "heartbeat failed"),
                }
                if progress != reported {
                    reported = progress;
                    state.publish(JobEvent::progress(&id, progress));
                }
            }
        }
    };
    let duration_s = started.elapsed().as_secs_f64();
    state.unregister_run(&id);

    let computed = match joined {
        Ok(result) => result,
        Err(error) => Err(match error.try_into_panic() {
            Ok(payload) => format!(
                "the simulation panicked: {}",
                crate::error::panic_message(payload.as_ref())
            ),
            Err(error) => format!("the simulation thread failed: {error}"),
        }),
    };
    let written = match (computed, control.reason()) {
        (Ok(results), _) => store_results(state, &id, owner, duration_s, results).await,
        (Err(_), Some(StopReason::Shutdown)) => {
            tracing::info!(job = %id, "run interrupted by shutdown; back in the queue");
            store::requeue(&state.db, &id, owner).await
        }
        (Err(_), Some(StopReason::Cancelled | StopReason::LeaseLost)) => Ok(false),
        (Err(_), Some(StopReason::TimeCap)) => {
            let error = format!(
                "the run exceeded the per-job time cap of {} s and was stopped",
                state.config.job_time_cap_s
            );
            fail(state, &id, owner, duration_s, error).await
        }
        (Err(error), None) => fail(state, &id, owner, duration_s, error).await,
    };
    match written {
        Ok(true) => {}
        Ok(false) => {
            tracing::info!(job = %id, "run ended without its lease (cancelled or deleted)")
        }
        Err(error) => tracing::error!(job = %id, %error, "storing the run's outcome failed"),
    }
    state.telemetry.observe_run(duration_s);
    if let Ok(Some(row)) = store::get(&state.db, &id).await {
        tracing::info!(job = %id, status = row.status.as_str(), duration_s, "run ended");
        state.publish(JobEvent::status(&row));
    }
}

async fn fail(
    state: &AppState,
    id: &str,
    owner: &str,
    duration_s: f64,
    error: String,
) -> sqlx::Result<bool> {
    tracing::warn!(job = %id, %error, "run failed");
    store::finish(&state.db, id, owner, duration_s, &Finish::Failed { error }).await
}

async fn store_results(
    state: &AppState,
    id: &str,
    owner: &str,
    duration_s: f64,
    results: Finish,
) -> sqlx::Result<bool> {
    let storing = Instant::now();
    let written = store::finish(&state.db, id, owner, duration_s, &results).await;
    let store_s = storing.elapsed().as_secs_f64();
    state.telemetry.observe_store(store_s);
    tracing::info!(job = %id, compute_s = duration_s, store_s, "results stored");
    written
}
