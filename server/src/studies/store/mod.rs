//! The SQL of `studies`, `study_members` and `study_member_values`. A study and its
//! members are inserted in one transaction; a member's results, and the next boundary
//! round, each in one; a worker's writes are conditional on still holding the lease.

use super::results::{At, Counts, Extreme, MemberResult, PassFail};
use crate::db::{Backend, on_backend};
use crate::db::{Database, StoreResult};
use crate::jobs::store::MemberJob;
use serde_json::Value;
use std::collections::BTreeMap;

/// A study to insert.
pub struct NewStudy<'a> {
    pub id: &'a str,
    pub name: &'a str,
    pub owner: &'a str,
    pub definition: &'a str,
    pub base: &'a str,
    pub columns: &'a str,
    pub scenario_id: Option<&'a str>,
    pub scenario_version: Option<i64>,
    pub keep_traces: &'a str,
    pub probes: Option<u32>,
    /// The saved study (archive id and version) it was created from.
    pub saved: Option<(&'a str, i64)>,
}

/// A study as stored.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct StudyRow {
    pub seq: i64,
    pub id: String,
    pub name: String,
    pub owner: String,
    pub status: String,
    pub definition: String,
    pub base: String,
    pub columns: String,
    pub scenario_id: Option<String>,
    pub scenario_version: Option<i64>,
    pub keep_traces: String,
    pub probes: Option<i64>,
    pub boundary: Option<String>,
    pub created_at: String,
    pub finished_at: Option<String>,
    pub members_total: i64,
    pub saved_id: Option<String>,
    pub saved_version: Option<i64>,
}

/// A member's values as stored: a JSON list in the study's column order, null for a
/// path the member leaves as the base has it.
pub fn values_text(values: &[Option<Value>]) -> String {
    let values: Vec<&Value> = values
        .iter()
        .map(|v| v.as_ref().unwrap_or(&Value::Null))
        .collect();
    serde_json::to_string(&values).expect("values serialise")
}

impl MemberRow {
    /// The member's values, read back from [`values_text`]'s list.
    pub fn values(&self) -> Vec<Option<Value>> {
        serde_json::from_str::<Vec<Value>>(&self.parameters)
            .unwrap_or_default()
            .into_iter()
            .map(|v| (!v.is_null()).then_some(v))
            .collect()
    }
}

impl StudyRow {
    /// The parameter paths, as stored: the members table's columns.
    pub fn columns(&self) -> Vec<String> {
        serde_json::from_str(&self.columns).unwrap_or_default()
    }
}

/// The columns of [`StudyRow`] (a macro, so that queries are `concat!`ed literals).
macro_rules! study_columns {
    () => {
        "seq, id, name, owner, status, definition, base, columns, scenario_id, \
         scenario_version, keep_traces, probes, boundary, created_at, finished_at, \
         (SELECT count(*) FROM study_members m WHERE m.study_id = studies.id) AS members_total, \
         saved_id, saved_version"
    };
}

/// A member as stored.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct MemberRow {
    pub study_id: String,
    pub idx: i64,
    pub round: i64,
    pub parameters: String,
    pub status: String,
    pub attempts: i64,
    pub result: Option<String>,
    pub job_id: Option<String>,
    pub receipt: Option<String>,
    pub duration_s: Option<f64>,
}

/// The columns of [`MemberRow`].
macro_rules! member_columns {
    () => {
        "study_id, idx, round, parameters, status, attempts, result, job_id, receipt, duration_s"
    };
}

/// Which members a page holds and in which order.
#[derive(Debug, Clone, Default)]
pub struct MemberQuery {
    pub status: Option<String>,
    /// Bit of the verdict in `VERDICT_NAMES`, and whether it passed.
    pub verdict: Option<(u32, bool)>,
    /// A metric or `<verdict>_margin` to sort by, and whether descending.
    pub sort: Option<(String, bool)>,
    pub offset: i64,
    pub limit: i64,
}

/// The mask of verdicts a result passed: bit i for `VERDICT_NAMES[i]`.
pub fn passed_mask(result: &MemberResult) -> Option<i64> {
    match result {
        MemberResult::Succeeded { verdicts, .. } => Some(
            sim_core::VERDICT_NAMES
                .iter()
                .enumerate()
                .filter(|(_, name)| verdicts.iter().any(|v| &v.name == *name && v.passed))
                .map(|(i, _)| 1 << i)
                .sum(),
        ),
        MemberResult::Failed { .. } => None,
    }
}

/// The sortable values of a result: every metric by its path, every verdict's worst margin
/// as `<verdict>_margin`.
pub fn sortable_values(result: &MemberResult) -> Vec<(String, f64)> {
    match result {
        MemberResult::Succeeded { metrics, verdicts } => metrics
            .iter()
            .map(|(name, &value)| (name.clone(), value))
            .chain(
                verdicts
                    .iter()
                    .filter_map(|v| Some((format!("{}_margin", v.name), v.worst_margin?))),
            )
            .filter(|(_, value)| value.is_finite())
            .collect(),
        MemberResult::Failed { .. } => Vec::new(),
    }
}

/// A member's run, to record.
pub struct FinishedMember<'a> {
    pub result: &'a MemberResult,
    pub receipt: Option<&'a str>,
    pub duration_s: f64,
    /// The member's run kept as a job, with its trace (`keep_traces`).
    pub kept: Option<MemberJob<'a>>,
}

/// What becomes of the members of a worker's claimed group that have not finished.
#[derive(Debug, Clone, Copy, Default)]
pub struct Leases<'a> {
    /// Members still to run: their lease is renewed by `lease_ms`.
    pub running: &'a [i64],
    /// Members the worker gives back without having started them.
    pub unstarted: &'a [i64],
    /// Members whose run a shutdown stopped.
    pub interrupted: &'a [i64],
    pub lease_ms: i64,
}

/// What [`StudyStore::settle`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Settled {
    /// The worker still held every member it named.
    pub held: bool,
    /// Finished members recorded.
    pub recorded: usize,
}

pub(crate) mod postgres;
pub(crate) mod sqlite;

#[derive(Debug, Clone)]
pub struct StudyStore(Backend<sqlite::StudyStore, postgres::StudyStore>);

impl StudyStore {
    pub fn new(database: &Database) -> StudyStore {
        StudyStore(database.map(sqlite::StudyStore::new, postgres::StudyStore::new))
    }

    /// Inserts the study and its first members (JSON lists of values), all or nothing.
    pub async fn insert(&self, study: NewStudy<'_>, members: &[String]) -> StoreResult<StudyRow> {
        on_backend!(&self.0, store => store.insert(study, members).await)
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<StudyRow>> {
        on_backend!(&self.0, store => store.get(id).await)
    }

    /// Studies newest first, after the cursor's `seq`.
    pub async fn list(&self, before_seq: Option<i64>, fetch: i64) -> StoreResult<Vec<StudyRow>> {
        on_backend!(&self.0, store => store.list(before_seq, fetch).await)
    }

    pub async fn counts(&self, id: &str) -> StoreResult<Counts> {
        on_backend!(&self.0, store => store.counts(id).await)
    }

    /// Passed and failed per verdict, over the members that ran.
    pub async fn verdict_tally(&self, id: &str) -> StoreResult<BTreeMap<String, PassFail>> {
        on_backend!(&self.0, store => store.verdict_tally(id).await)
    }

    /// Each value's smallest and largest, with the member that reached it (the first by
    /// index on a tie), read off the index.
    pub async fn extremes(&self, id: &str) -> StoreResult<BTreeMap<String, Extreme>> {
        on_backend!(&self.0, store => store.extremes(id).await)
    }

    /// One page of members.
    pub async fn members(&self, id: &str, query: &MemberQuery) -> StoreResult<Vec<MemberRow>> {
        on_backend!(&self.0, store => store.members(id, query).await)
    }

    /// Members in index order from `from_idx`, `limit` of them (the CSV streams these).
    pub async fn members_from(
        &self,
        id: &str,
        from_idx: i64,
        limit: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        on_backend!(&self.0, store => store.members_from(id, from_idx, limit).await)
    }

    /// One member, by its index.
    pub async fn member(&self, id: &str, idx: i64) -> StoreResult<Option<MemberRow>> {
        on_backend!(&self.0, store => store.member(id, idx).await)
    }

    /// Points a member at the job that holds its trace (a re-run); false if it is gone.
    pub async fn link_job(&self, id: &str, idx: i64, job_id: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.link_job(id, idx, job_id).await)
    }

    /// Every finished member's values and result (a boundary search's next round follows
    /// from them).
    pub async fn finished(&self, id: &str) -> StoreResult<Vec<MemberRow>> {
        on_backend!(&self.0, store => store.finished(id).await)
    }

    /// Claims a group of queued members (or members whose lease ran out) of the oldest
    /// running study that has any, for `owner`: up to `most`, and no more than a
    /// `share`-th of what the study has queued, so that `share` workers all get some. A
    /// member a dead process held (its `crashed_runs` above 0) is claimed alone: if it is
    /// what takes the process down, the next crash is counted against it only, not
    /// against a whole group.
    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        most: i64,
        share: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        on_backend!(&self.0, store => store.claim(owner, lease_ms, most, share).await)
    }

    /// Settles, in one transaction, what `owner` holds of a claimed group: records the
    /// finished members' results (and their kept runs, as jobs), renews the lease of the
    /// ones still running, and gives back the ones it will not run. Members `owner` no
    /// longer holds (the study was cancelled or deleted, or the lease passed to another
    /// worker) are left alone; `held` says whether it still held all it named.
    pub async fn settle(
        &self,
        study_id: &str,
        owner: &str,
        finished: &[(i64, FinishedMember<'_>)],
        leases: Leases<'_>,
    ) -> StoreResult<Settled> {
        on_backend!(&self.0, store => store.settle(study_id, owner, finished, leases).await)
    }

    /// Whether any member of the study is still queued or running.
    pub async fn unfinished(&self, id: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.unfinished(id).await)
    }

    /// The highest round the study has.
    pub async fn last_round(&self, id: &str) -> StoreResult<i64> {
        on_backend!(&self.0, store => store.last_round(id).await)
    }

    /// Adds boundary round `round` (members numbered after the last) if the study is still
    /// as the round was computed from: `round` − 1 its last round, `finished` members
    /// finished and none queued or running. Otherwise nothing, and false: two workers that
    /// finish a round's last members at once add it once, and one that read the members
    /// before the other added the round (and perhaps ran it) cannot add a stale copy of it.
    pub async fn add_round(
        &self,
        id: &str,
        round: i64,
        finished: usize,
        members: &[String],
    ) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.add_round(id, round, finished, members).await)
    }

    /// Marks a running study finished, with the boundary's findings if it searched one.
    pub async fn complete(&self, id: &str, boundary: Option<&str>) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.complete(id, boundary).await)
    }

    /// Cancels a running study and its unfinished members; false if it was not running.
    pub async fn cancel(&self, id: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.cancel(id).await)
    }

    /// Deletes the study, its members and their values; false if there was none.
    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.delete(id).await)
    }

    /// At start: members a dead process was running go back to the queue, but those whose
    /// runs took the process down `max_crashes` times fail with `error`. (requeued, failed)
    pub async fn recover_running(&self, max_crashes: i64, error: &str) -> StoreResult<(u64, u64)> {
        on_backend!(&self.0, store => store.recover_running(max_crashes, error).await)
    }

    /// Running studies with nothing queued or running: a crash came between a round's last
    /// member and the next round.
    pub async fn stalled(&self) -> StoreResult<Vec<String>> {
        on_backend!(&self.0, store => store.stalled().await)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OWNER: &str = "node/worker-0";

    async fn study_of(members: usize) -> (StudyStore, String) {
        let database = Database::in_memory().await.unwrap();
        let store = StudyStore::new(&database);
        let values: Vec<String> = (0..members).map(|i| format!("[{i}]")).collect();
        let row = store
            .insert(
                NewStudy {
                    id: "study-1",
                    name: "groups",
                    owner: "tester",
                    definition: "{}",
                    base: "{}",
                    columns: r#"["controller.pid.kp"]"#,
                    scenario_id: None,
                    scenario_version: None,
                    keep_traces: "none",
                    probes: None,
                    saved: None,
                },
                &values,
            )
            .await
            .unwrap();
        (store, row.id)
    }

    fn claimed(rows: &[MemberRow]) -> Vec<(i64, i64)> {
        rows.iter().map(|m| (m.idx, m.attempts)).collect()
    }

    async fn state(store: &StudyStore, id: &str, idx: i64) -> (String, i64) {
        let m = store.member(id, idx).await.unwrap().unwrap();
        (m.status, m.attempts)
    }

    #[tokio::test]
    async fn a_worker_claims_its_share_of_the_queue_and_settles_the_group_in_one_go() {
        let (store, id) = study_of(10).await;
        // Two workers share ten members: five each, not all ten to the first.
        let group = store.claim(OWNER, 10_000, 64, 2).await.unwrap();
        assert_eq!(claimed(&group), [(0, 1), (1, 1), (2, 1), (3, 1), (4, 1)]);
        // No more than `most`, and at least one of a short queue.
        assert_eq!(store.claim("other", 10_000, 2, 1).await.unwrap().len(), 2);
        assert_eq!(store.claim("other", 10_000, 64, 8).await.unwrap().len(), 1);

        let failed = MemberResult::Failed {
            error: "boom".into(),
        };
        let finished = [(
            0,
            FinishedMember {
                result: &failed,
                receipt: None,
                duration_s: 0.5,
                kept: None,
            },
        )];
        let settled = store
            .settle(
                &id,
                OWNER,
                &finished,
                Leases {
                    running: &[1, 2],
                    unstarted: &[3],
                    interrupted: &[4],
                    lease_ms: 10_000,
                },
            )
            .await
            .unwrap();
        assert_eq!(
            settled,
            Settled {
                held: true,
                recorded: 1
            }
        );
        assert_eq!(state(&store, &id, 0).await, ("failed".into(), 1));
        assert_eq!(state(&store, &id, 1).await, ("running".into(), 1));
        // Given back unstarted: as if never claimed; stopped by a shutdown: the attempt
        // stays counted.
        assert_eq!(state(&store, &id, 3).await, ("queued".into(), 0));
        assert_eq!(state(&store, &id, 4).await, ("queued".into(), 1));

        // Another worker holds none of these: it writes nothing and is told so.
        let settled = store
            .settle(&id, "other", &finished, Leases::default())
            .await
            .unwrap();
        assert_eq!(
            settled,
            Settled {
                held: false,
                recorded: 0
            }
        );
    }

    /// A study whose member i succeeded with `peak = values[i]`, or failed (`None`), and
    /// whose last member never ran.
    async fn with_peaks(values: &[Option<f64>]) -> (StudyStore, String) {
        let (store, id) = study_of(values.len() + 1).await;
        let group = store
            .claim(OWNER, 10_000, 64, 1)
            .await
            .unwrap()
            .into_iter()
            .take(values.len());
        let results: Vec<MemberResult> = values
            .iter()
            .map(|v| match v {
                Some(peak) => MemberResult::Succeeded {
                    metrics: BTreeMap::from([("peak".to_string(), *peak)]),
                    verdicts: Vec::new(),
                },
                None => MemberResult::Failed { error: "x".into() },
            })
            .collect();
        let finished: Vec<(i64, FinishedMember)> = group
            .zip(&results)
            .map(|(m, result)| {
                let member = FinishedMember {
                    result,
                    receipt: None,
                    duration_s: 0.1,
                    kept: None,
                };
                (m.idx, member)
            })
            .collect();
        let leases = Leases {
            unstarted: &[values.len() as i64],
            ..Leases::default()
        };
        store.settle(&id, OWNER, &finished, leases).await.unwrap();
        (store, id)
    }

    #[tokio::test]
    async fn sorted_pages_give_the_members_with_the_value_in_order_then_the_rest_by_index() {
        let peaks = [
            Some(3.0),
            None,
            Some(1.0),
            Some(3.0),
            Some(2.0),
            None,
            Some(5.0),
        ];
        let (store, id) = with_peaks(&peaks).await;
        let page = |descending: bool, offset: i64, limit: i64, status: Option<&str>| {
            let query = MemberQuery {
                status: status.map(str::to_string),
                verdict: None,
                sort: Some(("peak".to_string(), descending)),
                offset,
                limit,
            };
            let (store, id) = (store.clone(), id.clone());
            async move {
                let rows = store.members(&id, &query).await.unwrap();
                rows.iter().map(|m| m.idx).collect::<Vec<i64>>()
            }
        };
        // Ties go the sort's way by index; no value (failed 1 and 5, queued 7) last.
        assert_eq!(page(true, 0, 100, None).await, [6, 3, 0, 4, 2, 1, 5, 7]);
        assert_eq!(page(false, 0, 100, None).await, [2, 4, 0, 3, 6, 1, 5, 7]);
        // Every page boundary, including pages that straddle the two parts or lie past
        // the first, gives the same sequence.
        for limit in 1..=8 {
            let mut walked = Vec::new();
            let mut offset = 0;
            loop {
                let rows = page(true, offset, limit, None).await;
                if rows.is_empty() {
                    break;
                }
                offset += rows.len() as i64;
                walked.extend(rows);
            }
            assert_eq!(walked, [6, 3, 0, 4, 2, 1, 5, 7], "pages of {limit}");
        }
        assert_eq!(page(true, 0, 100, Some("failed")).await, [1, 5]);
        assert_eq!(page(true, 1, 100, Some("queued")).await, Vec::<i64>::new());
    }

    #[tokio::test]
    async fn a_member_a_dead_process_held_is_claimed_alone() {
        let (store, id) = study_of(6).await;
        assert_eq!(store.claim(OWNER, 10_000, 64, 2).await.unwrap().len(), 3);
        // The process dies: at the next start its three members are queued again, each
        // with a crashed run counted.
        assert_eq!(store.recover_running(3, "crashed").await.unwrap(), (3, 0));
        for _ in 0..3 {
            let group = store.claim(OWNER, 10_000, 64, 1).await.unwrap();
            assert_eq!(group.len(), 1, "one at a time: {:?}", claimed(&group));
            let finished = [(
                group[0].idx,
                FinishedMember {
                    result: &MemberResult::Failed { error: "x".into() },
                    receipt: None,
                    duration_s: 0.1,
                    kept: None,
                },
            )];
            let settled = store
                .settle(&id, OWNER, &finished, Leases::default())
                .await
                .unwrap();
            assert!(settled.held);
        }
        // The rest, never held by a dead process, go as a group again.
        assert_eq!(
            claimed(&store.claim(OWNER, 10_000, 64, 1).await.unwrap()),
            [(3, 1), (4, 1), (5, 1)]
        );
    }
}
