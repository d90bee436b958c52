//! Runs study members on the worker pool: a worker with no single job waiting claims a
//! batch of members, hands it to sim-core's `run_many`, records each member's result
//! (and its kept trace, as a job) under its lease, and, when a study's last member is
//! done, adds a boundary search's next round or marks the study finished.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::Value;
use sim_core::{Flow, Observer, TraceRow, ValidScenario};
use tokio_util::sync::CancellationToken;

use super::boundary;
use super::definition::{Design, KeepTraces, StudyDefinition};
use super::events::StudyEvents;
use super::local::BATCH_MEMBERS;
use super::members::runnable;
use super::results::MemberResult;
use super::store::{FinishedMember, MemberRow, StudyRow, StudyStore, values_text};
use crate::db::StoreResult;
use crate::jobs::store::MemberJob;
use crate::receipt::{Receipt, TraceHasher};
use crate::traces::{BlockWriter, TraceBlock};
use crate::work::{MoreWork, Wake};

/// How long a claimed member stays ours without a heartbeat.
const LEASE_MS: i64 = 10_000;
/// Heartbeat period; also how soon a cancelled study's running members stop.
const HEARTBEAT: Duration = Duration::from_millis(250);
/// Starts a member's run may take the process down before it fails.
pub const MAX_CRASHED_RUNS: i64 = 3;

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
}

/// One claimed member, ready to run (or already failed: its scenario does not validate).
struct Claimed {
    row: MemberRow,
    scenario: Result<ValidScenario, String>,
}

/// What a batch's blocking thread hands back per member.
struct Ran {
    result: MemberResult,
    outcome: Option<sim_core::Outcome>,
    trace: Vec<TraceBlock>,
    trace_sha256: Option<String>,
}

impl StudyRunner {
    pub fn new(
        store: StudyStore,
        events: StudyEvents,
        wake: Wake,
        shutdown: CancellationToken,
        max_members: u32,
    ) -> StudyRunner {
        StudyRunner {
            store,
            last: Arc::default(),
            events,
            wake,
            shutdown,
            max_members,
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
        let error = format!(
            "the server stopped during this member's run {MAX_CRASHED_RUNS} times; it is not retried"
        );
        let (requeued, failed) = self.store.recover_running(MAX_CRASHED_RUNS, &error).await?;
        if requeued + failed > 0 {
            tracing::info!(requeued, failed, "study members recovered");
        }
        for id in self.store.stalled().await? {
            self.advance(&id).await?;
        }
        Ok(())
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

    /// Claims and runs one batch for `owner`; false if no member was queued.
    async fn run_batch(&self, owner: &str) -> StoreResult<bool> {
        let rows = self
            .store
            .claim(owner, LEASE_MS, BATCH_MEMBERS as i64)
            .await?;
        let Some(first) = rows.first() else {
            return Ok(false);
        };
        let Some(cached) = self.study(&first.study_id).await? else {
            return Ok(true);
        };
        let (study, base) = (&cached.0, &cached.1);
        let columns = study.columns();
        let claimed: Vec<Claimed> = rows
            .into_iter()
            .map(|row| {
                let scenario = runnable(base, &columns, &row.values());
                Claimed { row, scenario }
            })
            .collect();
        let keep = keep_traces(study);
        let stop = Arc::new(AtomicBool::new(false));
        let started = Instant::now();
        let scenarios: Vec<Option<ValidScenario>> = claimed
            .iter()
            .map(|c| c.scenario.as_ref().ok().cloned())
            .collect();
        let thread_stop = Arc::clone(&stop);
        let mut handle = tokio::task::spawn_blocking(move || {
            run(&scenarios, keep != KeepTraces::None, &thread_stop)
        });
        let idx: Vec<i64> = claimed.iter().map(|c| c.row.idx).collect();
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
                    // A cancelled study takes its members' leases: they stop.
                    match self.store.heartbeat(&study.id, &idx, owner, LEASE_MS).await {
                        Ok(true) => {}
                        Ok(false) => stop.store(true, Ordering::Relaxed),
                        Err(error) => tracing::warn!(study = %study.id, %error, "heartbeat failed"),
                    }
                }
            }
        };
        let duration_s = started.elapsed().as_secs_f64() / claimed.len() as f64;
        let ran = match joined {
            Ok(ran) => ran,
            Err(error) => {
                let message = match error.try_into_panic() {
                    Ok(payload) => format!(
                        "the simulation panicked: {}",
                        crate::telemetry::panic_message(payload.as_ref())
                    ),
                    Err(error) => format!("the simulation thread failed: {error}"),
                };
                claimed
                    .iter()
                    .map(|_| {
                        Some(Ran {
                            result: MemberResult::Failed {
                                error: message.clone(),
                            },
                            outcome: None,
                            trace: Vec::new(),
                            trace_sha256: None,
                        })
                    })
                    .collect()
            }
        };
        if stop.load(Ordering::Relaxed) {
            if interrupted {
                for c in &claimed {
                    self.store.requeue(&study.id, c.row.idx, owner).await?;
                }
            }
            // Cancelled (or the lease lost): nothing of this batch is recorded.
            return Ok(true);
        }
        for (c, ran) in claimed.iter().zip(ran) {
            let ran = match (&c.scenario, ran) {
                (Err(error), _) => Ran {
                    result: MemberResult::Failed {
                        error: error.clone(),
                    },
                    outcome: None,
                    trace: Vec::new(),
                    trace_sha256: None,
                },
                (Ok(_), Some(ran)) => ran,
                (Ok(_), None) => continue,
            };
            self.record(study, c, owner, duration_s, keep, ran).await?;
        }
        if !self.store.unfinished(&study.id).await? {
            self.advance(&study.id).await?;
        }
        self.events.changed(&study.id);
        Ok(true)
    }

    async fn record(
        &self,
        study: &StudyRow,
        c: &Claimed,
        owner: &str,
        duration_s: f64,
        keep: KeepTraces,
        ran: Ran,
    ) -> StoreResult<()> {
        let kept = match keep {
            KeepTraces::All => true,
            KeepTraces::Failed => !ran.result.passed_all(),
            KeepTraces::None => false,
        };
        let job_id = uuid::Uuid::now_v7().to_string();
        let label = format!("{} · member {}", study.name, c.row.idx);
        let document = c.scenario.as_ref().ok().map(crate::input::stored);
        // A member that ran has a receipt; one whose scenario did not validate has none.
        let receipt = match (&ran.outcome, &document) {
            (Some(_), Some(document)) => {
                Some(Receipt::of_document(document, ran.trace_sha256.clone()).to_text())
            }
            _ => None,
        };
        let member_job = match (&ran.outcome, &c.scenario, &document) {
            (Some(outcome), Ok(valid), Some(document)) if kept => Some(MemberJob {
                id: &job_id,
                study_id: &study.id,
                member: c.row.idx,
                label: &label,
                scenario: document,
                simulated_s: valid.scenario().duration_s,
                owner: &study.owner,
                duration_s,
                outcome,
                trace: &ran.trace,
                receipt: receipt.as_deref().unwrap_or_default(),
            }),
            _ => None,
        };
        let recorded = self
            .store
            .finish_member(
                &study.id,
                c.row.idx,
                owner,
                FinishedMember {
                    result: &ran.result,
                    receipt: receipt.as_deref(),
                    duration_s,
                    kept: member_job,
                },
            )
            .await?;
        if !recorded {
            tracing::info!(study = %study.id, member = c.row.idx, "member ended without its lease");
        }
        Ok(())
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
        let finished: Vec<(Vec<Option<Value>>, MemberResult)> = self
            .store
            .finished(id)
            .await?
            .into_iter()
            .filter_map(|m| Some((m.values(), serde_json::from_str(m.result.as_deref()?).ok()?)))
            .collect();
        let probes = study.probes.unwrap_or(1).max(1) as u32;
        let max_round = self.store.last_round(id).await?;
        let round = boundary::next_round(&spec, probes, self.max_members, &finished);
        if round.members.is_empty() {
            let findings: Vec<_> = round.findings.into_iter().flatten().collect();
            let text = serde_json::to_string(&findings).expect("findings serialise");
            self.store.complete(id, Some(&text)).await?;
            tracing::info!(study = %id, "boundary search finished");
            return Ok(());
        }
        let members: Vec<String> = round.members.iter().map(|v| values_text(v)).collect();
        if self.store.add_round(id, max_round + 1, &members).await? {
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

/// Runs a batch on this (blocking) thread; `None` for a member without a scenario.
fn run(
    scenarios: &[Option<ValidScenario>],
    keep: bool,
    stop: &Arc<AtomicBool>,
) -> Vec<Option<Ran>> {
    let runnable: Vec<&ValidScenario> = scenarios.iter().flatten().collect();
    let mut observers: Vec<MemberObserver> = runnable
        .iter()
        .map(|scenario| MemberObserver {
            trace: keep.then(|| BlockWriter::with_step(scenario.scenario().solver.step_s)),
            hash: TraceHasher::default(),
            stop: Arc::clone(stop),
        })
        .collect();
    let outcomes = sim_core::run_many(&runnable, &mut observers);
    let mut ran = outcomes
        .into_iter()
        .zip(observers)
        .map(|(outcome, observer)| Ran {
            result: MemberResult::of(&outcome),
            trace_sha256: outcome.is_ok().then(|| observer.hash.finish()),
            outcome: outcome.ok(),
            trace: observer.trace.map(BlockWriter::finish).unwrap_or_default(),
        });
    scenarios
        .iter()
        .map(|s| s.as_ref().and_then(|_| ran.next()))
        .collect()
}

impl MoreWork for StudyRunner {
    fn run_one<'a>(&'a self, owner: &'a str) -> Pin<Box<dyn Future<Output = bool> + Send + 'a>> {
        Box::pin(async move {
            match self.run_batch(owner).await {
                Ok(ran) => ran,
                Err(error) => {
                    tracing::warn!(%owner, %error, "running study members failed; retrying");
                    false
                }
            }
        })
    }
}
