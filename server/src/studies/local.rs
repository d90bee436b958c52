//! A study run in this process, on all cores, without a server: `csdlab study`. The same
//! definition gives the same members and, on the same kernel, the same results as the
//! server, which expands and judges with the same code.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

use serde::Serialize;
use serde_json::Value;
use sim_core::{FieldError, NullObserver, ValidScenario};

use super::boundary::{self, CurvePoint};
use super::definition::{Design, StudyPlan};
use super::design::{Expansion, Member, expand};
use super::members::{base_document, check_members, check_paths, runnable};
use super::results::{Counts, MemberResult, Tally};

/// Members handed to sim-core's `run_many` at once: the ensemble kernel's lane count on
/// this CPU (4 with AVX2, 8 with AVX-512, 2 elsewhere), so that its lanes are full and a
/// queued single job waits for one batch at most.
pub fn batch_members() -> usize {
    sim_core::sim::lanes_for(sim_core::sim::Kernel::detect())
}

/// A finished member of a local study.
#[derive(Debug, Clone, PartialEq)]
pub struct Finished {
    pub member: Member,
    pub result: MemberResult,
}

/// What `csdlab study` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub name: String,
    pub members_total: u64,
    pub counts: Counts,
    #[serde(flatten)]
    pub tally: Tally,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub boundary: Option<Vec<CurvePoint>>,
}

/// A local study's members, in index order, and their summary.
pub struct LocalStudy {
    pub columns: Vec<String>,
    pub members: Vec<Finished>,
    pub summary: Summary,
}

/// Runs every member of `plan` on `workers` threads; `progress` hears (done, known total).
pub fn run_study(
    plan: &StudyPlan,
    workers: usize,
    max_members: u32,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<LocalStudy, Vec<FieldError>> {
    let base = base_document(&plan.base)?;
    check_paths(plan, &base)?;
    let (columns, members, boundary) = match &plan.design {
        Design::Boundary(spec) => {
            let columns = boundary::columns(spec);
            let probes = spec.probes.unwrap_or(workers as u32);
            let mut finished: Vec<Finished> = Vec::new();
            let findings = loop {
                let pairs: Vec<(Vec<Option<Value>>, MemberResult)> = finished
                    .iter()
                    .map(|f| (f.member.values.clone(), f.result.clone()))
                    .collect();
                let round = boundary::next_round(spec, probes, max_members, &pairs);
                if round.members.is_empty() {
                    break round.findings.into_iter().flatten().collect::<Vec<_>>();
                }
                let expansion = Expansion {
                    columns: columns.clone(),
                    members: round
                        .members
                        .into_iter()
                        .enumerate()
                        .map(|(k, values)| Member {
                            index: (finished.len() + k) as u32,
                            values,
                        })
                        .collect(),
                };
                // A probe that does not validate (with that much leakage the drive cannot
                // start, say) fails the verdict; only a first round of which no probe
                // validates is refused, as it would be at creation.
                let outcomes = probe_scenarios(&base, &expansion);
                if finished.is_empty() && outcomes.iter().all(Result::is_err) {
                    check_members(&base, &expansion, None)?;
                }
                let runnable: Vec<ValidScenario> = outcomes
                    .iter()
                    .filter_map(|o| o.as_ref().ok().cloned())
                    .collect();
                let done = finished.len();
                let total = outcomes.len();
                let mut results =
                    run_members(&runnable, workers, &|n| progress(done + n, done + total))
                        .into_iter();
                let results: Vec<MemberResult> = outcomes
                    .into_iter()
                    .map(|o| match o {
                        Ok(_) => results.next().expect("a result per runnable member"),
                        Err(error) => MemberResult::Failed { error },
                    })
                    .collect();
                finished.extend(
                    expansion
                        .members
                        .into_iter()
                        .zip(results)
                        .map(|(member, result)| Finished { member, result }),
                );
            };
            (columns, finished, Some(findings))
        }
        _ => {
            let expansion = expand(plan, max_members)?;
            let scenarios = check_members(&base, &expansion, None)?;
            let total = scenarios.len();
            let results = run_members(&scenarios, workers, &|n| progress(n, total));
            let finished = expansion
                .members
                .into_iter()
                .zip(results)
                .map(|(member, result)| Finished { member, result })
                .collect();
            (expansion.columns, finished, None)
        }
    };
    let mut counts = Counts::default();
    let mut tally = Tally::default();
    for f in &members {
        match f.result {
            MemberResult::Succeeded { .. } => counts.succeeded += 1,
            MemberResult::Failed { .. } => counts.failed += 1,
        }
        tally.add(f.member.index, &f.result);
    }
    let summary = Summary {
        name: plan.name.clone(),
        members_total: members.len() as u64,
        counts,
        tally,
        boundary,
    };
    Ok(LocalStudy {
        columns,
        members,
        summary,
    })
}

/// Each probe's scenario, or why it does not validate, in words.
pub fn probe_scenarios(base: &Value, expansion: &Expansion) -> Vec<Result<ValidScenario, String>> {
    expansion
        .members
        .iter()
        .map(|m| runnable(base, &expansion.columns, &m.values))
        .collect()
}

/// Runs the scenarios on `workers` threads, [`batch_members`] at a time; results in order.
fn run_members(
    scenarios: &[ValidScenario],
    workers: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Vec<MemberResult> {
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let batch_size = batch_members();
    let results: Mutex<Vec<Option<MemberResult>>> = Mutex::new(vec![None; scenarios.len()]);
    std::thread::scope(|scope| {
        for _ in 0..workers.max(1).min(scenarios.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let start = next.fetch_add(batch_size, Ordering::Relaxed);
                    if start >= scenarios.len() {
                        break;
                    }
                    let batch: Vec<&ValidScenario> = scenarios
                        [start..(start + batch_size).min(scenarios.len())]
                        .iter()
                        .collect();
                    let mut observers: Vec<NullObserver> =
                        batch.iter().map(|_| NullObserver).collect();
                    let outcomes = sim_core::run_many(&batch, &mut observers);
                    let mut results = results.lock().expect("no thread panics holding it");
                    for (k, outcome) in outcomes.iter().enumerate() {
                        results[start + k] = Some(MemberResult::of(outcome));
                    }
                    drop(results);
                    progress(done.fetch_add(batch.len(), Ordering::Relaxed) + batch.len());
                }
            });
        }
    });
    results
        .into_inner()
        .expect("no thread panicked")
        .into_iter()
        .map(|r| r.expect("every member ran"))
        .collect()
}
