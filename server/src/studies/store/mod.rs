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

/// The fencing tokens of a claimed group: each member's `attempts` as its claim left it.
/// Only a claim raises a member's attempts, so a worker's writes to a member, conditional
/// on its lease owner and this count, are refused once the lease ran out and another claim
/// (even one under the same owner name) took the member: its result is written once.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Tokens(BTreeMap<i64, i64>);

impl Tokens {
    /// The tokens of the members a claim returned.
    pub fn of(claimed: &[MemberRow]) -> Tokens {
        Tokens(claimed.iter().map(|m| (m.idx, m.attempts)).collect())
    }

    /// Whether member `idx`, found with `attempts`, is still the claim these tokens are of.
    pub fn holds(&self, idx: i64, attempts: i64) -> bool {
        self.0.get(&idx) == Some(&attempts)
    }
}

/// How many of a member's runs may end with their lease lost (the process died, or stopped
/// renewing it) before the member fails, and the error it fails with.
#[derive(Debug, Clone, Copy)]
pub struct Crashes<'a> {
    pub max: i64,
    pub error: &'a str,
}

impl Crashes<'_> {
    /// The result a member that reached [`Crashes::max`] fails with, as stored.
    fn result(&self) -> String {
        serde_json::to_string(&MemberResult::Failed {
            error: self.error.to_string(),
        })
        .expect("a result serialises")
    }
}

/// What [`StudyStore::claim`] took.
#[derive(Debug, Clone, Default)]
pub struct Claimed {
    /// The group claimed for the worker, in index order (empty: nothing was queued).
    pub members: Vec<MemberRow>,
    /// Studies whose members the claim took back from leases that ran out, some failing at
    /// [`Crashes::max`]: such a member may have been its study's last to run, and then
    /// the study is to move on (the same study may be named more than once).
    pub poisoned: Vec<String>,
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
    /// member whose lease ran out counts a crashed run (its process died or stopped
    /// renewing it) and fails at `crashes.max`. A member a dead process held (its
    /// `crashed_runs` above 0) is claimed alone: if it is what takes the process down, the
    /// next crash is counted against it only, not against a whole group.
    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        most: i64,
        share: i64,
        crashes: Crashes<'_>,
    ) -> StoreResult<Claimed> {
        on_backend!(&self.0, store => store.claim(owner, lease_ms, most, share, crashes).await)
    }

    /// Settles, in one transaction, what `owner` holds of a claimed group (the claim
    /// `tokens` are of): records the finished members' results (and their kept runs, as
    /// jobs), renews the lease of the ones still running, and gives back the ones it will
    /// not run. Members `owner` no longer holds by that claim (the study was cancelled or
    /// deleted, or the lease ran out and passed to another claim) are left alone; `held`
    /// says whether it still held all it named.
    pub async fn settle(
        &self,
        study_id: &str,
        owner: &str,
        tokens: &Tokens,
        finished: &[(i64, FinishedMember<'_>)],
        leases: Leases<'_>,
    ) -> StoreResult<Settled> {
        on_backend!(&self.0, store => store.settle(study_id, owner, tokens, finished, leases).await)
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

    /// At start: members a dead process was running go back to the queue, a crashed run
    /// counted, but those at `crashes.max` fail. SQLite: every running member (one
    /// process owns the file); PostgreSQL: those whose lease ran out (the other nodes'
    /// live members are theirs). (requeued, failed)
    pub async fn recover_running(&self, crashes: Crashes<'_>) -> StoreResult<(u64, u64)> {
        on_backend!(&self.0, store => store.recover_running(crashes).await)
    }

    /// Running studies with nothing queued or running: a crash came between a round's last
    /// member and the next round. (Also, for a moment, a study whose last member another
    /// worker has just recorded: moving a study on twice is harmless, `add_round` and
    /// `complete` being conditional.)
    pub async fn stalled(&self) -> StoreResult<Vec<String>> {
        on_backend!(&self.0, store => store.stalled().await)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OWNER: &str = "node/worker-0";
    const CRASHES: Crashes<'static> = Crashes {
        max: 3,
        error: "crashed",
    };

    /// A fresh database of each backend (`db::testing`).
    async fn databases() -> Vec<Database> {
        crate::db::testing::databases("studies::store").await
    }

    /// A new PostgreSQL database.
    async fn postgres() -> Database {
        crate::db::testing::postgres("studies::store", 8).await
    }

    async fn study_in(database: &Database, members: usize) -> (StudyStore, String) {
        let store = StudyStore::new(database);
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

    async fn claim(
        store: &StudyStore,
        owner: &str,
        lease_ms: i64,
        most: i64,
        share: i64,
    ) -> Vec<MemberRow> {
        store
            .claim(owner, lease_ms, most, share, CRASHES)
            .await
            .unwrap()
            .members
    }

    fn claimed(rows: &[MemberRow]) -> Vec<(i64, i64)> {
        rows.iter().map(|m| (m.idx, m.attempts)).collect()
    }

    async fn state(store: &StudyStore, id: &str, idx: i64) -> (String, i64) {
        let m = store.member(id, idx).await.unwrap().unwrap();
        (m.status, m.attempts)
    }

    static FAILED: MemberResult = MemberResult::Failed {
        error: String::new(),
    };

    /// Member `idx` finished, failed.
    fn failed(idx: i64) -> (i64, FinishedMember<'static>) {
        let member = FinishedMember {
            result: &FAILED,
            receipt: None,
            duration_s: 0.5,
            kept: None,
        };
        (idx, member)
    }

    #[tokio::test]
    async fn a_worker_claims_its_share_of_the_queue_and_settles_the_group_in_one_go() {
        for database in databases().await {
            let (store, id) = study_in(&database, 10).await;
            // Two workers share ten members: five each, not all ten to the first.
            let group = claim(&store, OWNER, 10_000, 64, 2).await;
            assert_eq!(claimed(&group), [(0, 1), (1, 1), (2, 1), (3, 1), (4, 1)]);
            let tokens = Tokens::of(&group);
            // No more than `most`, and at least one of a short queue.
            assert_eq!(claim(&store, "other", 10_000, 2, 1).await.len(), 2);
            assert_eq!(claim(&store, "other", 10_000, 64, 8).await.len(), 1);

            let finished = [failed(0)];
            let leases = Leases {
                running: &[1, 2],
                unstarted: &[3],
                interrupted: &[4],
                lease_ms: 10_000,
            };
            let settled = store
                .settle(&id, OWNER, &tokens, &finished, leases)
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
                .settle(&id, "other", &tokens, &finished, Leases::default())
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
    }

    /// A study whose member i succeeded with `peak = values[i]`, or failed (`None`), and
    /// whose last member never ran.
    async fn with_peaks(database: &Database, values: &[Option<f64>]) -> (StudyStore, String) {
        let (store, id) = study_in(database, values.len() + 1).await;
        let group = claim(&store, OWNER, 10_000, 64, 1).await;
        let tokens = Tokens::of(&group);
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
            .iter()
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
        store
            .settle(&id, OWNER, &tokens, &finished, leases)
            .await
            .unwrap();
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
        for database in databases().await {
            let (store, id) = with_peaks(&database, &peaks).await;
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

            // The figures over the members that ran.
            let counts = store.counts(&id).await.unwrap();
            assert_eq!((counts.succeeded, counts.failed, counts.queued), (5, 2, 1));
            let extremes = store.extremes(&id).await.unwrap();
            let peak = &extremes["peak"];
            assert_eq!((peak.min.value, peak.min.member), (1.0, 2));
            assert_eq!((peak.max.value, peak.max.member), (5.0, 6));
            assert_eq!(store.finished(&id).await.unwrap().len(), 7);
            let from = store.members_from(&id, 5, 2).await.unwrap();
            assert_eq!(from.iter().map(|m| m.idx).collect::<Vec<_>>(), [5, 6]);
        }
    }

    #[tokio::test]
    async fn a_member_a_dead_process_held_is_claimed_alone() {
        for database in databases().await {
            let (store, id) = study_in(&database, 6).await;
            // Leases that have run out: the process died.
            assert_eq!(claim(&store, OWNER, -1, 64, 2).await.len(), 3);
            // At the next start its three members are queued again, each with a crashed
            // run counted.
            assert_eq!(store.recover_running(CRASHES).await.unwrap(), (3, 0));
            for _ in 0..3 {
                let group = claim(&store, OWNER, 10_000, 64, 1).await;
                assert_eq!(group.len(), 1, "one at a time: {:?}", claimed(&group));
                let settled = store
                    .settle(
                        &id,
                        OWNER,
                        &Tokens::of(&group),
                        &[failed(group[0].idx)],
                        Leases::default(),
                    )
                    .await
                    .unwrap();
                assert!(settled.held);
            }
            // The rest, never held by a dead process, go as a group again.
            assert_eq!(
                claimed(&claim(&store, OWNER, 10_000, 64, 1).await),
                [(3, 1), (4, 1), (5, 1)]
            );
        }
    }

    #[tokio::test]
    async fn a_lease_that_ran_out_passes_to_the_next_claim_and_its_old_holder_writes_nothing() {
        for database in databases().await {
            let (store, id) = study_in(&database, 2).await;
            let old = claim(&store, "a", -1, 64, 1).await;
            assert_eq!(claimed(&old), [(0, 1), (1, 1)]);
            // Another worker's claim takes both back, a crashed run counted each, and then
            // the first alone.
            let new = claim(&store, "b", 10_000, 64, 1).await;
            assert_eq!(claimed(&new), [(0, 2)]);
            assert_eq!(state(&store, &id, 1).await, ("queued".into(), 1));
            // The old holder's results and renewals are refused.
            let leases = Leases {
                running: &[1],
                lease_ms: 10_000,
                ..Leases::default()
            };
            let settled = store
                .settle(&id, "a", &Tokens::of(&old), &[failed(0)], leases)
                .await
                .unwrap();
            assert_eq!(
                settled,
                Settled {
                    held: false,
                    recorded: 0
                }
            );
            assert_eq!(state(&store, &id, 0).await, ("running".into(), 2));
            assert_eq!(state(&store, &id, 1).await, ("queued".into(), 1));

            // The same owner name claiming again (a worker of a restarted node) is a new
            // claim too: the attempts at the old one fence it.
            let first = claim(&store, "b", -1, 64, 1).await;
            assert_eq!(claimed(&first), [(1, 2)]);
            let second = claim(&store, "b", 10_000, 64, 1).await;
            assert_eq!(claimed(&second), [(1, 3)]);
            let stale = store
                .settle(
                    &id,
                    "b",
                    &Tokens::of(&first),
                    &[failed(1)],
                    Leases::default(),
                )
                .await
                .unwrap();
            assert!(!stale.held);
            let live = store
                .settle(
                    &id,
                    "b",
                    &Tokens::of(&second),
                    &[failed(1)],
                    Leases::default(),
                )
                .await
                .unwrap();
            assert_eq!(
                live,
                Settled {
                    held: true,
                    recorded: 1
                }
            );
            assert_eq!(state(&store, &id, 1).await, ("failed".into(), 3));
        }
    }

    #[tokio::test]
    async fn a_member_whose_lease_runs_out_at_the_most_crashes_fails_and_its_study_is_named() {
        for database in databases().await {
            let (store, id) = study_in(&database, 1).await;
            let crashes = Crashes {
                max: 2,
                error: "lost twice",
            };
            for crashed in 0..2 {
                let claimed = store.claim(OWNER, -1, 64, 1, crashes).await.unwrap();
                assert_eq!(claimed.members.len(), 1, "after {crashed} crashes");
                assert!(claimed.poisoned.is_empty());
            }
            let claimed = store.claim(OWNER, -1, 64, 1, crashes).await.unwrap();
            assert!(claimed.members.is_empty());
            assert_eq!(claimed.poisoned, std::slice::from_ref(&id));
            let member = store.member(&id, 0).await.unwrap().unwrap();
            assert_eq!(member.status, "failed");
            assert!(member.result.unwrap().contains("lost twice"));
            assert!(!store.unfinished(&id).await.unwrap());
            assert_eq!(store.stalled().await.unwrap(), std::slice::from_ref(&id));
        }
    }

    #[tokio::test]
    async fn on_postgres_a_start_leaves_the_other_nodes_live_members_alone() {
        let database = postgres().await;
        let (store, id) = study_in(&database, 4).await;
        let live = claim(&store, "live-node/worker-0", 60_000, 2, 1).await;
        let dead = claim(&store, "dead-node/worker-0", -1, 2, 1).await;
        assert_eq!((live.len(), dead.len()), (2, 2));
        assert_eq!(store.recover_running(CRASHES).await.unwrap(), (2, 0));
        for m in &live {
            assert_eq!(state(&store, &id, m.idx).await, ("running".into(), 1));
        }
        for m in &dead {
            assert_eq!(state(&store, &id, m.idx).await, ("queued".into(), 1));
        }
        assert!(store.stalled().await.unwrap().is_empty());
    }

    #[tokio::test]
    async fn a_boundary_round_computed_twice_at_once_is_added_once() {
        for database in databases().await {
            let (store, id) = study_in(&database, 2).await;
            let group = claim(&store, OWNER, 10_000, 64, 1).await;
            let finished = [failed(0), failed(1)];
            store
                .settle(
                    &id,
                    OWNER,
                    &Tokens::of(&group),
                    &finished,
                    Leases::default(),
                )
                .await
                .unwrap();
            let round: Vec<String> = (0..50).map(|i| format!("[{i}]")).collect();
            let (a, b) = tokio::join!(
                store.add_round(&id, 1, 2, &round),
                store.add_round(&id, 1, 2, &round)
            );
            assert!(a.unwrap() ^ b.unwrap(), "exactly one adds it");
            assert_eq!(store.last_round(&id).await.unwrap(), 1);
            assert_eq!(store.counts(&id).await.unwrap().queued, 50);
            // A stale round (computed before this one was added) is refused.
            assert!(!store.add_round(&id, 1, 2, &round).await.unwrap());
            assert!(store.cancel(&id).await.unwrap());
            assert_eq!(store.counts(&id).await.unwrap().cancelled, 50);
            assert!(store.delete(&id).await.unwrap());
            assert!(store.get(&id).await.unwrap().is_none());
        }
    }

    /// Each kept job's study, member and trace blocks.
    async fn kept(database: &Database) -> Vec<(String, i64, i64)> {
        const SQL: &str = "SELECT study_id, study_member, \
                           (SELECT count(*) FROM trace_blocks b WHERE b.job_id = j.id) \
                           FROM jobs j WHERE status = 'succeeded'";
        match database {
            Backend::Sqlite(db) => sqlx::query_as(SQL).fetch_all(&db.writer).await,
            Backend::Postgres(db) => sqlx::query_as(SQL).fetch_all(&db.pool).await,
        }
        .unwrap()
    }

    #[tokio::test]
    async fn a_kept_run_is_recorded_as_a_job_with_its_trace_beside_the_members_result() {
        let mut blocks = crate::traces::BlockWriter::default();
        for i in 0..10 {
            blocks.push(&[f64::from(i); sim_core::CHANNEL_COUNT]);
        }
        let trace = blocks.finish();
        let scenario = sim_core::Scenario {
            duration_s: 0.01,
            ..sim_core::Scenario::default()
        }
        .validate()
        .unwrap();
        let outcome = sim_core::run(&scenario, &mut sim_core::NullObserver).unwrap();
        let result = MemberResult::of(&Ok(outcome.clone()));
        for database in databases().await {
            let (store, id) = study_in(&database, 1).await;
            let group = claim(&store, OWNER, 10_000, 64, 1).await;
            let job = MemberJob {
                id: "job-of-member-0",
                study_id: &id,
                member: 0,
                label: "groups · member 0",
                scenario: "{}",
                simulated_s: 0.01,
                owner: "tester",
                duration_s: 0.2,
                outcome: &outcome,
                trace: &trace,
                receipt: "receipt",
            };
            let finished = [(
                0,
                FinishedMember {
                    result: &result,
                    receipt: Some("receipt"),
                    duration_s: 0.2,
                    kept: Some(job),
                },
            )];
            let settled = store
                .settle(
                    &id,
                    OWNER,
                    &Tokens::of(&group),
                    &finished,
                    Leases::default(),
                )
                .await
                .unwrap();
            assert_eq!(settled.recorded, 1);
            let member = store.member(&id, 0).await.unwrap().unwrap();
            assert_eq!(member.status, "succeeded");
            assert_eq!(member.job_id.as_deref(), Some("job-of-member-0"));
            assert_eq!(member.receipt.as_deref(), Some("receipt"));
            // The metrics are the sortable values.
            assert!(!store.extremes(&id).await.unwrap().is_empty());
            assert_eq!(
                kept(&database).await,
                [("study-1".to_string(), 0, 1)],
                "the job, of the member, with its block"
            );
            // The study's deletion takes its kept jobs.
            assert!(store.delete(&id).await.unwrap());
            assert!(kept(&database).await.is_empty());
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn on_postgres_two_nodes_claiming_one_study_at_once_claim_each_member_once() {
        let database = postgres().await;
        let (store, id) = study_in(&database, 300).await;
        let node = |owner: &'static str, most: i64| {
            let (store, id) = (store.clone(), id.clone());
            tokio::spawn(async move {
                let mut taken = Vec::new();
                while store.counts(&id).await.unwrap().queued > 0 {
                    taken.extend(
                        claim(&store, owner, 60_000, most, 2)
                            .await
                            .iter()
                            .map(|m| m.idx),
                    );
                }
                taken
            })
        };
        let (a, b) = tokio::join!(node("a/worker-0", 7), node("b/worker-0", 5));
        let (a, b) = (a.unwrap(), b.unwrap());
        eprintln!("a claimed {}, b {}", a.len(), b.len());
        let mut every: Vec<i64> = a.iter().chain(&b).copied().collect();
        every.sort_unstable();
        assert_eq!(every, (0..300).collect::<Vec<i64>>(), "each member once");
        let counts = store.counts(&id).await.unwrap();
        assert_eq!((counts.running, counts.queued), (300, 0));
    }
}
