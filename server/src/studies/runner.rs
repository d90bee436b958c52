//! Runs study members on the worker pool: a worker with no single job waiting claims a
//! group of members and hands them to sim-core's `run_many` a batch at a time on a
//! blocking thread. Every heartbeat it records what finished since the last one (and
//! kept traces, as jobs) and renews the rest's lease, in one transaction; a single job
//! queued meanwhile ends the group after the member running, and what was not started
//! goes back to the queue. When a study's last member is done it adds a boundary search's
//! next round or marks the study finished.

use std::collections::BTreeSet;
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;
use sim_core::{Flow, Observer, SimError, TraceRow, ValidScenario};
use tokio_util::sync::CancellationToken;

use super::boundary;
use super::definition::{Design, KeepTraces, StudyDefinition};
use super::events::StudyEvents;
use super::local::batch_members;
use super::members::runnable;
use super::results::MemberResult;
use super::store::{
    Crashes, FinishedMember, Leases, Settled, StudyRow, StudyStore, Tokens, values_text,
};
use crate::db::StoreResult;
use crate::jobs::store::MemberJob;
use crate::receipt::{Receipt, TraceHasher};
use crate::traces::{BlockWriter, TraceBlock};
use crate::work::{MoreWork, Wake};

/// How long a claimed member stays ours without a heartbeat.
const LEASE_MS: i64 = 10_000;
/// Heartbeat period: how often finished members are recorded, and how soon a cancelled
/// study's running members stop.
const HEARTBEAT: Duration = Duration::from_millis(250);
/// Most members a worker claims at once. A claim and the group's last record are two
/// flushed transactions, about 10 ms on this project's machine, beside 64 members of a
/// 2-s test-stand run at 17 ms each; with the heartbeats' records the whole machinery
/// measured 1.5 % (BENCHMARKS "Studies").
const CLAIM_MEMBERS: i64 = 64;
/// Starts a member's run may take the process down (or lose its lease) before it fails.
pub const MAX_CRASHED_RUNS: i64 = 3;
/// How often an idle worker looks for studies a dead node left between a round's last
/// member and the next round (or its completion), as a start does: on many nodes none
/// may start again soon.
const STALLED_PERIOD: Duration = Duration::from_secs(10);

/// What a member fails with after [`MAX_CRASHED_RUNS`].
static CRASHED: std::sync::LazyLock<String> = std::sync::LazyLock::new(|| {
    format!(
        "the server stopped during this member's run {MAX_CRASHED_RUNS} times; it is not retried"
    )
});

fn crashes() -> Crashes<'static> {
    Crashes {
        max: MAX_CRASHED_RUNS,
        error: &CRASHED,
    }
}

/// A study being run and its base, parsed.
type RunningStudy = Arc<(StudyRow, Value)>;

#[derive(Clone)]
pub struct StudyRunner {
    store: StudyStore,
    /// The study whose members ran last, with its base parsed: a worker runs a study's
    /// members one batch after another, and what it reads of the study never changes.
    last: Arc<std::sync::Mutex<Option<RunningStudy>>>,
    events: StudyEvents,
    wake: Wake,
    shutdown: CancellationToken,
    /// Most members a study may have: a boundary search stops there.
    max_members: u32,
    /// The pool's size: a worker claims at most its share of a study's queue.
    workers: usize,
    /// When an idle worker last looked for stalled studies.
    stalled_checked: Arc<std::sync::Mutex<Option<Instant>>>,
}

/// Keeps a member's trace, if it may be kept, and stops the run when asked.
struct MemberObserver {
    trace: Option<BlockWriter>,
    /// Every member's trace is hashed for its receipt, kept or not.
    hash: TraceHasher,
    stop: Arc<AtomicBool>,
}

impl Observer for MemberObserver {
    fn sample(&mut self, row: &TraceRow) {
        if let Some(trace) = &mut self.trace {
            trace.push(row);
        }
        self.hash.push(row);
    }

    fn progress(&mut self, _fraction_done: f64) -> Flow {
        if self.stop.load(Ordering::Relaxed) {
            Flow::Stop
        } else {
            Flow::Continue
        }
    }

    fn restart(&mut self, step_s: f64) {
        if self.trace.is_some() {
            self.trace = Some(BlockWriter::with_step(step_s));
        }
        self.hash = TraceHasher::default();
    }
}

/// A member that has run (or failed without running), waiting to be recorded.
struct Done {
    idx: i64,
    /// `None` for a member whose scenario does not validate.
    scenario: Option<ValidScenario>,
    result: MemberResult,
    outcome: Option<sim_core::Outcome>,
    trace: Vec<TraceBlock>,
    trace_sha256: Option<String>,
    duration_s: f64,
}

impl Done {
    fn failed(idx: i64, scenario: Option<ValidScenario>, error: String, duration_s: f64) -> Done {
        Done {
            idx,
            scenario,
            result: MemberResult::Failed { error },
            outcome: None,
            trace: Vec::new(),
            trace_sha256: None,
            duration_s,
        }
    }
}

/// What a finished member's record is made of, beside the [`Done`] it borrows from.
struct Prepared {
    job_id: String,
    label: String,
    /// The resolved scenario as stored, for a member that validated.
    document: Option<String>,
    receipt: Option<String>,
    /// Its run is kept as a job, with its trace.
    kept: bool,
}

impl Prepared {
    fn of(study: &StudyRow, keep: KeepTraces, done: &Done) -> Prepared {
        let document = done.scenario.as_ref().map(crate::input::stored);
        // A member with a scenario has a receipt (a failed run's has no trace hash); one
        // whose scenario does not validate has none.
        let receipt = document
            .as_ref()
            .map(|document| Receipt::of_document(document, done.trace_sha256.clone()).to_text());
        let kept = done.outcome.is_some()
            && match keep {
                KeepTraces::All => true,
                KeepTraces::Failed => !done.result.passed_all(),
                KeepTraces::None => false,
            };
        Prepared {
            job_id: uuid::Uuid::now_v7().to_string(),
            label: format!("{} · member {}", study.name, done.idx),
            document,
            receipt,
            kept,
        }
    }

    fn member<'a>(&'a self, study: &'a StudyRow, done: &'a Done) -> FinishedMember<'a> {
        let kept = match (&done.outcome, &done.scenario, &self.document) {
            (Some(outcome), Some(valid), Some(document)) if self.kept => Some(MemberJob {
                id: &self.job_id,
                study_id: &study.id,
                member: done.idx,
                label: &self.label,
                scenario: document,
                simulated_s: valid.scenario().duration_s,
                owner: &study.owner,
                duration_s: done.duration_s,
                outcome,
                trace: &done.trace,
                receipt: self.receipt.as_deref().unwrap_or_default(),
            }),
            _ => None,
        };
        FinishedMember {
            result: &done.result,
            receipt: self.receipt.as_deref(),
            duration_s: done.duration_s,
            kept,
        }
    }
}

/// A group's members on the blocking thread: run [`batch_members`] at a time, each
/// handed back as it finishes, until the group is done, a single job is queued, or the
/// supervisor says stop.
struct Members {
    keep: bool,
    stop: Arc<AtomicBool>,
    wake: Wake,
    jobs_seen: u64,
    done: tokio::sync::mpsc::UnboundedSender<Done>,
}

impl Members {
    /// Runs the members; gives back those whose run a stop request ended.
    fn run(self, members: Vec<(i64, ValidScenario)>) -> Vec<i64> {
        let mut stopped = Vec::new();
        let mut members = members.into_iter();
        let batch_size = batch_members();
        // Between batches: a queued job, a cancel or a shutdown ends the group.
        while !self.stop.load(Ordering::Relaxed) && self.wake.jobs_queued() == self.jobs_seen {
            let batch: Vec<(i64, ValidScenario)> = members.by_ref().take(batch_size).collect();
            if batch.is_empty() {
                break;
            }
            let started = Instant::now();
            let ran = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.batch(&batch)));
            let duration_s = started.elapsed().as_secs_f64() / batch.len() as f64;
            let ran = match ran {
                Ok(ran) => ran,
                Err(payload) => {
                    let error = format!(
                        "the simulation panicked: {}",
                        crate::telemetry::panic_message(payload.as_ref())
                    );
                    for (idx, scenario) in batch {
                        let _ = self.done.send(Done::failed(
                            idx,
                            Some(scenario),
                            error.clone(),
                            duration_s,
                        ));
                    }
                    continue;
                }
            };
            for ((idx, scenario), (outcome, observer)) in batch.into_iter().zip(ran) {
                if matches!(outcome, Err(SimError::Cancelled)) && self.stop.load(Ordering::Relaxed)
                {
                    stopped.push(idx);
                    continue;
                }
                let _ = self.done.send(Done {
                    idx,
                    scenario: Some(scenario),
                    result: MemberResult::of(&outcome),
                    trace_sha256: outcome.is_ok().then(|| observer.hash.finish()),
                    outcome: outcome.ok(),
                    trace: observer.trace.map(BlockWriter::finish).unwrap_or_default(),
                    duration_s,
                });
            }
        }
        stopped
    }

    /// One batch through sim-core's `run_many`.
    fn batch(
        &self,
        batch: &[(i64, ValidScenario)],
    ) -> Vec<(Result<sim_core::Outcome, SimError>, MemberObserver)> {
        let scenarios: Vec<&ValidScenario> = batch.iter().map(|(_, s)| s).collect();
        let mut observers: Vec<MemberObserver> = scenarios
            .iter()
            .map(|scenario| MemberObserver {
                trace: self.keep.then(|| BlockWriter::with_step(scenario.step_s())),
                hash: TraceHasher::default(),
                stop: Arc::clone(&self.stop),
            })
            .collect();
        let outcomes = sim_core::run_many(&scenarios, &mut observers);
        outcomes.into_iter().zip(observers).collect()
    }
}

impl StudyRunner {
    pub fn new(
        store: StudyStore,
        events: StudyEvents,
        wake: Wake,
        shutdown: CancellationToken,
        max_members: u32,
        workers: usize,
    ) -> StudyRunner {
        StudyRunner {
            store,
            last: Arc::default(),
            events,
            wake,
            shutdown,
            max_members,
            workers: workers.max(1),
            stalled_checked: Arc::default(),
        }
    }

    pub fn store(&self) -> &StudyStore {
        &self.store
    }

    pub fn events(&self) -> &StudyEvents {
        &self.events
    }

    pub fn wake(&self) -> &Wake {
        &self.wake
    }

    /// At start, before the workers: members a dead process was running go back to the
    /// queue (or fail, after [`MAX_CRASHED_RUNS`]); studies a crash left between a round's
    /// last member and the next round move on.
    pub async fn recover(&self) -> StoreResult<()> {
        let (requeued, failed) = self.store.recover_running(crashes()).await?;
        if requeued + failed > 0 {
            tracing::info!(requeued, failed, "study members recovered");
        }
        self.advance_stalled().await
    }

    /// Moves on every running study with no member queued or running: a boundary search
    /// to its next round, any other study to its end. Safe beside the node that finished
    /// the round itself: a round is added only if none was since, a study completed once.
    async fn advance_stalled(&self) -> StoreResult<()> {
        for id in self.store.stalled().await? {
            tracing::info!(study = %id, "a study left between rounds moves on");
            self.advance(&id).await?;
        }
        Ok(())
    }

    /// [`StudyRunner::advance_stalled`], at most every [`STALLED_PERIOD`] of this node.
    async fn advance_stalled_now_and_then(&self) -> StoreResult<()> {
        {
            let mut checked = self
                .stalled_checked
                .lock()
                .unwrap_or_else(|p| p.into_inner());
            if checked.is_some_and(|at| at.elapsed() < STALLED_PERIOD) {
                return Ok(());
            }
            *checked = Some(Instant::now());
        }
        self.advance_stalled().await
    }

    /// The study `id` and its parsed base, from the one-study cache or the store.
    async fn study(&self, id: &str) -> StoreResult<Option<RunningStudy>> {
        let cached = self.last.lock().unwrap_or_else(|p| p.into_inner()).clone();
        if let Some(cached) = cached.filter(|c| c.0.id == id) {
            return Ok(Some(cached));
        }
        let Some(row) = self.store.get(id).await? else {
            return Ok(None);
        };
        let base = serde_json::from_str(&row.base).unwrap_or(Value::Null);
        let fresh = Arc::new((row, base));
        *self.last.lock().unwrap_or_else(|p| p.into_inner()) = Some(Arc::clone(&fresh));
        Ok(Some(fresh))
    }

    /// Claims a group of members for `owner` and runs it; false if no member was queued.
    async fn run_group(&self, owner: &str, jobs_seen: u64) -> StoreResult<bool> {
        let claimed = self
            .store
            .claim(
                owner,
                LEASE_MS,
                CLAIM_MEMBERS,
                self.workers as i64,
                crashes(),
            )
            .await?;
        // A member whose lease ran out a last time failed: it may have been its study's
        // last to run.
        for id in &claimed.poisoned {
            if !self.store.unfinished(id).await? {
                self.advance(id).await?;
            }
        }
        let rows = claimed.members;
        let tokens = Tokens::of(&rows);
        let Some(first) = rows.first() else {
            return Ok(false);
        };
        let Some(cached) = self.study(&first.study_id).await? else {
            return Ok(true);
        };
        let (study, base) = (&cached.0, &cached.1);
        let columns = study.columns();
        let keep = keep_traces(study);
        // A member whose scenario does not validate is finished at once: failed.
        let mut pending: Vec<Done> = Vec::new();
        let mut to_run: Vec<(i64, ValidScenario)> = Vec::new();
        for row in &rows {
            match runnable(base, &columns, &row.values()) {
                Ok(scenario) => to_run.push((row.idx, scenario)),
                Err(error) => pending.push(Done::failed(row.idx, None, error, 0.0)),
            }
        }
        let mut outstanding: BTreeSet<i64> = to_run.iter().map(|(idx, _)| *idx).collect();

        let stop = Arc::new(AtomicBool::new(false));
        let (sender, mut done) = tokio::sync::mpsc::unbounded_channel();
        let members = Members {
            keep: keep != KeepTraces::None,
            stop: Arc::clone(&stop),
            wake: self.wake.clone(),
            jobs_seen,
            done: sender,
        };
        let mut handle = tokio::task::spawn_blocking(move || members.run(to_run));
        let mut tick = tokio::time::interval_at(tokio::time::Instant::now() + HEARTBEAT, HEARTBEAT);
        let mut interrupted = false;
        let joined = loop {
            tokio::select! {
                joined = &mut handle => break joined,
                _ = self.shutdown.cancelled(), if !interrupted => {
                    interrupted = true;
                    stop.store(true, Ordering::Relaxed);
                }
                _ = tick.tick() => {
                    // What finished since the last tick is recorded, and the rest's leases
                    // renewed, in one transaction; a cancelled study took the leases: stop.
                    while let Ok(member) = done.try_recv() {
                        outstanding.remove(&member.idx);
                        pending.push(member);
                    }
                    let running: Vec<i64> = outstanding.iter().copied().collect();
                    let leases = Leases { running: &running, lease_ms: LEASE_MS, ..Leases::default() };
                    match self.settle(study, owner, &tokens, keep, &pending, leases).await {
                        Ok(settled) => {
                            pending.clear();
                            if !settled.held {
                                stop.store(true, Ordering::Relaxed);
                            }
                            if settled.recorded > 0 {
                                self.events.changed(&study.id);
                            }
                        }
                        // Kept, to record at the next tick.
                        Err(error) => tracing::warn!(study = %study.id, %error, "recording members failed"),
                    }
                }
            }
        };
        while let Ok(member) = done.try_recv() {
            outstanding.remove(&member.idx);
            pending.push(member);
        }
        // A shutdown stopped these members' runs (the thread says which); the rest of the
        // group never started.
        let stopped: Vec<i64> = match joined {
            Ok(stopped) => stopped,
            Err(error) => {
                tracing::error!(study = %study.id, %error, "the members' thread failed");
                Vec::new()
            }
        };
        for idx in &stopped {
            outstanding.remove(idx);
        }
        let unstarted: Vec<i64> = outstanding.into_iter().collect();
        let leases = Leases {
            unstarted: &unstarted,
            interrupted: &stopped,
            ..Leases::default()
        };
        self.settle(study, owner, &tokens, keep, &pending, leases)
            .await?;
        if !self.store.unfinished(&study.id).await? {
            self.advance(&study.id).await?;
        }
        self.events.changed(&study.id);
        Ok(true)
    }

    /// Writes what the worker's group has come to: see [`StudyStore::settle`].
    async fn settle(
        &self,
        study: &StudyRow,
        owner: &str,
        tokens: &Tokens,
        keep: KeepTraces,
        finished: &[Done],
        leases: Leases<'_>,
    ) -> StoreResult<Settled> {
        let prepared: Vec<Prepared> = finished
            .iter()
            .map(|done| Prepared::of(study, keep, done))
            .collect();
        let finished: Vec<(i64, FinishedMember)> = finished
            .iter()
            .zip(&prepared)
            .map(|(done, prepared)| (done.idx, prepared.member(study, done)))
            .collect();
        self.store
            .settle(&study.id, owner, tokens, &finished, leases)
            .await
    }

    /// A study with no member left to run: a boundary search's next round, or done.
    async fn advance(&self, id: &str) -> StoreResult<()> {
        let Some(study) = self.store.get(id).await? else {
            return Ok(());
        };
        if study.status != "running" {
            return Ok(());
        }
        let definition: Option<StudyDefinition> = serde_json::from_str(&study.definition).ok();
        let plan = definition.and_then(|d| d.check().ok());
        let Some(Design::Boundary(spec)) = plan.map(|p| p.design) else {
            self.store.complete(id, None).await?;
            tracing::info!(study = %id, "study finished");
            return Ok(());
        };
        // The last round before the members it is computed from: `add_round` adds the
        // next only if neither has moved since.
        let max_round = self.store.last_round(id).await?;
        let rows = self.store.finished(id).await?;
        let seen = rows.len();
        let finished: Vec<(Vec<Option<Value>>, MemberResult)> = rows
            .into_iter()
            .filter_map(|m| Some((m.values(), serde_json::from_str(m.result.as_deref()?).ok()?)))
            .collect();
        let probes = study.probes.unwrap_or(1).max(1) as u32;
        let round = boundary::next_round(&spec, probes, self.max_members, &finished);
        if round.members.is_empty() {
            let findings: Vec<_> = round.findings.into_iter().flatten().collect();
            let text = serde_json::to_string(&findings).expect("findings serialise");
            self.store.complete(id, Some(&text)).await?;
            tracing::info!(study = %id, "boundary search finished");
            return Ok(());
        }
        let members: Vec<String> = round.members.iter().map(|v| values_text(v)).collect();
        if self
            .store
            .add_round(id, max_round + 1, seen, &members)
            .await?
        {
            self.wake.wake();
        }
        Ok(())
    }
}

fn keep_traces(study: &StudyRow) -> KeepTraces {
    match study.keep_traces.as_str() {
        "all" => KeepTraces::All,
        "none" => KeepTraces::None,
        _ => KeepTraces::Failed,
    }
}

impl MoreWork for StudyRunner {
    fn run_some<'a>(
        &'a self,
        owner: &'a str,
        jobs_seen: u64,
    ) -> Pin<Box<dyn Future<Output = bool> + Send + 'a>> {
        Box::pin(async move {
            if let Err(error) = self.advance_stalled_now_and_then().await {
                tracing::warn!(%error, "moving on stalled studies failed; retrying");
            }
            match self.run_group(owner, jobs_seen).await {
                Ok(ran) => ran,
                Err(error) => {
                    tracing::warn!(%owner, %error, "running study members failed; retrying");
                    false
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::testing;
    use crate::studies::store::NewStudy;

    #[tokio::test]
    async fn an_idle_worker_moves_on_a_study_a_dead_node_left_between_rounds() {
        for database in testing::databases("stalled_study").await {
            let store = StudyStore::new(&database);
            // Running, and no member queued or running: as a node that died between its
            // round's last member and the study's next step leaves it.
            let study = NewStudy {
                id: "study-1",
                name: "stalled",
                owner: "tester",
                definition: "{}",
                base: "{}",
                columns: "[]",
                scenario_id: None,
                scenario_version: None,
                keep_traces: "none",
                probes: None,
                saved: None,
            };
            store.insert(study, &[]).await.unwrap();
            let runner = StudyRunner::new(
                store.clone(),
                StudyEvents::default(),
                Wake::default(),
                CancellationToken::new(),
                100,
                1,
            );
            assert!(
                !runner.run_some("node-b/worker-0", 0).await,
                "no member to run"
            );
            let row = store.get("study-1").await.unwrap().unwrap();
            assert_eq!(row.status, "succeeded");
            assert!(store.stalled().await.unwrap().is_empty());
        }
    }
}
