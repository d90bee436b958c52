//! The SQL of the job queue. Every state change is one statement or one transaction, and
//! a worker's writes are conditional on still holding the job's lease: its owner and the
//! attempt it claimed ([`Lease`]).

use super::model::{
    JobAnalysis, JobRow, JobStatus, JobSummaryRow, job_columns, job_summary_columns,
};
use crate::db::{Backend, on_backend};
use crate::db::{Database, StoreResult};
use crate::receipt::Receipt;
use crate::run::Results;

/// A job to insert.
pub struct NewJob<'a> {
    pub id: &'a str,
    pub analysis: JobAnalysis,
    pub label: Option<&'a str>,
    pub scenario: &'a str,
    /// The scenario's `duration_s`, kept beside it for lists.
    pub simulated_s: f64,
    /// The archived scenario and version it runs, if it came from the archive.
    pub scenario_id: Option<&'a str>,
    pub scenario_version: Option<i64>,
    pub owner: &'a str,
    /// The key and a hash of the body it came with.
    pub idempotency: Option<Idempotency<'a>>,
    /// Integration steps it runs (sim-core's `ValidScenario::steps`).
    pub cost_steps: u64,
    /// The study and member it re-runs, if it is a member's re-run.
    pub rerun_of: Option<(&'a str, i64)>,
}

/// What the queue may hold: jobs, and the steps they run. An empty queue takes any job
/// (the per-run limits bound a single one).
#[derive(Debug, Clone, Copy)]
pub struct QueueCaps {
    pub jobs: u32,
    pub steps: u64,
}

/// An `Idempotency-Key` and what it stands for: one owner's one request body.
#[derive(Debug, Clone, Copy)]
pub struct Idempotency<'a> {
    pub key: &'a str,
    pub body_sha256: &'a str,
}

/// The key column holds the key scoped by its owner: two users' keys never meet.
fn scoped_key(owner: &str, key: &str) -> String {
    format!("{owner}\u{1f}{key}")
}

pub enum Insert {
    Created(JobRow),
    /// A job with the same idempotency key exists already.
    Existing(JobRow),
    QueueFull {
        queued: i64,
        queued_steps: u64,
    },
}

/// Who holds a job's lease, and by which claim: every claim increments the job's
/// `attempts`, so the claimed row's `attempts` is a fencing token. A write conditional on
/// both is refused to an attempt whose lease ran out even if the job was claimed again
/// under the same owner name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lease<'a> {
    pub owner: &'a str,
    /// The claimed row's `attempts`.
    pub attempt: i64,
}

impl<'a> Lease<'a> {
    /// The lease `owner` took with its claim of `job`.
    pub fn of(owner: &'a str, job: &JobRow) -> Lease<'a> {
        Lease {
            owner,
            attempt: job.attempts,
        }
    }
}

/// What a recovery found of the runs whose process died (or whose lease ran out).
#[derive(Debug, Default)]
pub struct Recovered {
    /// Back in the queue.
    pub requeued: u64,
    /// Failed as poison: their runs took the process down too often.
    pub failed: Vec<String>,
}

fn to_json(value: &impl serde::Serialize) -> String {
    serde_json::to_string(value).expect("results serialise")
}

/// A study member's run kept as a job: finished, with its results and trace.
#[derive(Clone, Copy)]
pub struct MemberJob<'a> {
    pub id: &'a str,
    pub study_id: &'a str,
    pub member: i64,
    pub label: &'a str,
    pub scenario: &'a str,
    pub simulated_s: f64,
    pub owner: &'a str,
    pub duration_s: f64,
    pub outcome: &'a sim_core::Outcome,
    pub trace: &'a [crate::traces::TraceBlock],
    pub receipt: &'a str,
}

pub(crate) mod postgres;
pub(crate) mod sqlite;

#[derive(Debug, Clone)]
pub struct JobStore(Backend<sqlite::JobStore, postgres::JobStore>);

impl JobStore {
    pub fn new(database: &Database) -> JobStore {
        JobStore(database.map(sqlite::JobStore::new, postgres::JobStore::new))
    }

    /// Inserts a queued job unless the queue is at its caps (jobs, or steps with this
    /// job's) or the owner's idempotency key was seen. The cap check and the insert are
    /// one step, however many nodes insert at once.
    pub async fn insert(&self, job: NewJob<'_>, caps: QueueCaps) -> StoreResult<Insert> {
        on_backend!(&self.0, store => store.insert(job, caps).await)
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<JobRow>> {
        on_backend!(&self.0, store => store.get(id).await)
    }

    /// Newest first, strictly older than `before_seq`: their summaries, which read no
    /// scenario document.
    pub async fn list(
        &self,
        status: Option<JobStatus>,
        before_seq: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<JobSummaryRow>> {
        on_backend!(&self.0, store => store.list(status, before_seq, limit).await)
    }

    /// Takes the oldest queued job for `owner`, atomically, with a lease of `lease_ms`
    /// (SQLite also takes a job whose lease ran out).
    pub async fn claim(&self, owner: &str, lease_ms: i64) -> StoreResult<Option<JobRow>> {
        on_backend!(&self.0, store => store.claim(owner, lease_ms).await)
    }

    /// Records progress and extends the lease; false if the lease is no longer ours.
    pub async fn heartbeat(
        &self,
        id: &str,
        lease: Lease<'_>,
        progress: f64,
        lease_ms: i64,
    ) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.heartbeat(id, lease, progress, lease_ms).await)
    }

    /// Writes how a run ended — its results (trace blocks included) or its error — in one
    /// transaction, only if `lease` is still the job's: a zombie attempt writes nothing.
    /// False if the lease was lost. Results that would take the database over its quota,
    /// or that the database finds no room for, are `StoreError::Full` and write nothing.
    pub async fn finish(
        &self,
        id: &str,
        lease: Lease<'_>,
        duration_s: f64,
        ended: Result<(&Results, &Receipt), (&str, &Receipt)>,
    ) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.finish(id, lease, duration_s, ended).await)
    }

    /// Puts an interrupted run back in the queue (shutdown); false if the lease was lost.
    pub async fn requeue(&self, id: &str, lease: Lease<'_>) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.requeue(id, lease).await)
    }

    /// On start: runs that a killed process left behind count a crash each; a job at
    /// `max_crashes` fails with `error`, the others go back to the queue. On SQLite one
    /// server owns a database file, so any `running` row at start-up belongs to a dead
    /// process; on PostgreSQL other nodes' runs are alive, and only the runs whose lease
    /// ran out are recovered, as [`JobStore::rescue_expired`] does.
    pub async fn recover_running(&self, max_crashes: i64, error: &str) -> StoreResult<Recovered> {
        on_backend!(&self.0, store => store.recover_running(max_crashes, error).await)
    }

    /// Runs whose lease ran out (their worker died or lost the database) count a crash
    /// each; a job at `max_crashes` fails with `error`, the others go back to the queue.
    /// Any node may call it at any time: each such run is recovered once.
    pub async fn rescue_expired(&self, max_crashes: i64, error: &str) -> StoreResult<Recovered> {
        on_backend!(&self.0, store => store.rescue_expired(max_crashes, error).await)
    }

    /// Cancels a queued or running job (a running one loses its lease, so its worker can
    /// write nothing more). `None` if there is no such job; the row as it is afterwards.
    pub async fn cancel(&self, id: &str) -> StoreResult<Option<JobRow>> {
        on_backend!(&self.0, store => store.cancel(id).await)
    }

    /// Deletes a job and (by cascade) its trace, then (SQLite) gives the freed pages back
    /// to the file system; false if there was none.
    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.delete(id).await)
    }

    /// Pins or unpins job `id`; the row as it is afterwards, `None` if there is none.
    pub async fn set_pinned(&self, id: &str, pinned: bool) -> StoreResult<Option<JobRow>> {
        on_backend!(&self.0, store => store.set_pinned(id, pinned).await)
    }

    /// Drops the traces (only: the job row, its metrics and verdicts stay) of the jobs
    /// that finished more than `days` days ago and are not pinned, in one transaction,
    /// then (SQLite) gives the pages back; the ids of the jobs whose traces went.
    pub async fn drop_traces_older_than(&self, days: u32) -> StoreResult<Vec<String>> {
        on_backend!(&self.0, store => store.drop_traces_older_than(days).await)
    }

    /// Jobs per status, for `/metrics`.
    pub async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>> {
        on_backend!(&self.0, store => store.count_by_status().await)
    }

    /// A characteristic job's curves, as the JSON text stored.
    pub async fn characteristic(&self, id: &str) -> StoreResult<Option<String>> {
        on_backend!(&self.0, store => store.characteristic(id).await)
    }

    /// Every running job's lease owner and id (which node runs what).
    pub async fn running_leases(&self) -> StoreResult<Vec<(String, String)>> {
        on_backend!(&self.0, store => store.running_leases().await)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::Database;
    use crate::db::SqliteDatabase;
    use crate::db::testing;
    use crate::traces::BlockWriter;

    const CAPS: QueueCaps = QueueCaps {
        jobs: 10,
        steps: 1_000_000,
    };

    fn job(id: &str, cost_steps: u64) -> NewJob<'_> {
        NewJob {
            id,
            analysis: JobAnalysis::Transient,
            label: None,
            scenario: "{}",
            simulated_s: 0.01,
            scenario_id: None,
            scenario_version: None,
            owner: "tester",
            idempotency: None,
            cost_steps,
            rerun_of: None,
        }
    }

    static RECEIPT: std::sync::LazyLock<Receipt> =
        std::sync::LazyLock::new(|| Receipt::of_document("{}", None));

    fn results() -> Results {
        let mut blocks = BlockWriter::default();
        for i in 0..10 {
            blocks.push(&[f64::from(i); sim_core::CHANNEL_COUNT]);
        }
        let scenario = sim_core::Scenario {
            duration_s: 0.01,
            ..sim_core::Scenario::default()
        }
        .validate()
        .unwrap();
        Results::Transient {
            outcome: sim_core::run(&scenario, &mut sim_core::NullObserver).unwrap(),
            trace: blocks.finish(),
            trace_sha256: String::new(),
        }
    }

    /// Results with a trace of `samples` samples of noise (incompressible, so that its
    /// size is known: about 8 bytes a value).
    fn noisy_results(samples: usize) -> Results {
        let mut blocks = BlockWriter::with_step(1e-3);
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for k in 0..samples {
            let row = std::array::from_fn(|c| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                if c == 0 {
                    k as f64 * 1e-3
                } else {
                    (x >> 11) as f64 / (1u64 << 53) as f64
                }
            });
            blocks.push(&row);
        }
        let Results::Transient { outcome, .. } = results() else {
            unreachable!()
        };
        Results::Transient {
            outcome,
            trace: blocks.finish(),
            trace_sha256: String::new(),
        }
    }

    async fn file_database(dir: &tempfile::TempDir, max_bytes: Option<u64>) -> Database {
        Backend::Sqlite(
            SqliteDatabase::open(&dir.path().join("jobs.db"), 1)
                .await
                .unwrap(),
        )
        .with_max_bytes(max_bytes)
    }

    /// Inserts, claims and finishes job `id` with `results`.
    async fn run_job(store: &JobStore, id: &str, results: &Results) -> StoreResult<bool> {
        let caps = QueueCaps {
            jobs: 100,
            steps: u64::MAX,
        };
        assert!(matches!(
            store.insert(job(id, 1), caps).await?,
            Insert::Created(_)
        ));
        let claimed = store.claim("w", 60_000).await?.unwrap();
        assert_eq!(claimed.id, id);
        store
            .finish(id, Lease::of("w", &claimed), 1.0, Ok((results, &RECEIPT)))
            .await
    }

    fn file_len(path: &std::path::Path) -> u64 {
        std::fs::metadata(path).map_or(0, |m| m.len())
    }

    #[tokio::test]
    async fn deleting_jobs_shrinks_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let database = file_database(&dir, None).await;
        let store = JobStore::new(&database);
        let results = noisy_results(40_000);
        for id in ["a", "b", "c"] {
            assert!(run_job(&store, id, &results).await.unwrap());
        }
        let mode: i64 = sqlx::query_scalar("PRAGMA auto_vacuum")
            .fetch_one(&database.sqlite().writer)
            .await
            .unwrap();
        assert_eq!(mode, 2, "a new database is INCREMENTAL");
        let db = dir.path().join("jobs.db");
        crate::db::checkpoint(&database.sqlite().writer)
            .await
            .unwrap();
        let full = file_len(&db);
        assert!(full > 12_000_000, "three traces of ~4.9 MB: {full}");
        for id in ["a", "b"] {
            assert!(store.delete(id).await.unwrap());
        }
        let after = file_len(&db);
        assert!(
            after < full / 2,
            "the file shrinks after deletes: {full} -> {after} bytes"
        );
        let free: i64 = sqlx::query_scalar("PRAGMA freelist_count")
            .fetch_one(&database.sqlite().writer)
            .await
            .unwrap();
        assert_eq!(free, 0);
    }

    #[tokio::test]
    async fn the_wal_goes_back_to_nothing_after_a_large_trace() {
        let dir = tempfile::tempdir().unwrap();
        let database = file_database(&dir, None).await;
        let store = JobStore::new(&database);
        let wal = dir.path().join("jobs.db-wal");
        let results = noisy_results(40_000);
        for id in ["a", "b", "c", "d"] {
            assert!(run_job(&store, id, &results).await.unwrap());
            // Each trace is ~4.9 MB; the WAL holds at most what came after it.
            assert!(
                file_len(&wal) < 1 << 20,
                "the WAL after job {id}: {} bytes",
                file_len(&wal)
            );
        }
    }

    #[tokio::test]
    async fn over_the_quota_a_job_is_refused_and_results_are_not_stored_until_space_is_freed() {
        let dir = tempfile::tempdir().unwrap();
        let database = file_database(&dir, Some(12_000_000)).await;
        let store = JobStore::new(&database);
        let results = noisy_results(40_000);
        assert!(run_job(&store, "a", &results).await.unwrap());
        assert!(run_job(&store, "b", &results).await.unwrap());
        // 2 × 4.9 MB stored: a third trace would take the database over 12 MB.
        let caps = QueueCaps {
            jobs: 100,
            steps: u64::MAX,
        };
        assert!(matches!(
            store.insert(job("c", 1), caps).await.unwrap(),
            Insert::Created(_)
        ));
        let lease = Lease::of("w", &store.claim("w", 60_000).await.unwrap().unwrap());
        let full = store
            .finish("c", lease, 1.0, Ok((&results, &RECEIPT)))
            .await
            .unwrap_err();
        assert!(matches!(full, crate::db::StoreError::Full(_)), "{full}");
        let blocks: i64 =
            sqlx::query_scalar("SELECT count(*) FROM trace_blocks WHERE job_id = 'c'")
                .fetch_one(&database.sqlite().reader)
                .await
                .unwrap();
        assert_eq!(blocks, 0, "nothing of c's trace is stored");
        // Its failure is small and is stored.
        assert!(
            store
                .finish("c", lease, 1.0, Err(("storage full", &RECEIPT)))
                .await
                .unwrap()
        );
        // With a quota below what it holds (a restart with a smaller --max-db-bytes), a
        // submission is refused.
        let store = JobStore::new(&database.clone().with_max_bytes(Some(6_000_000)));
        assert!(matches!(
            store.insert(job("e", 1), caps).await,
            Err(crate::db::StoreError::Full(_))
        ));
        // Space freed, it all works again.
        assert!(store.delete("a").await.unwrap());
        assert!(store.delete("b").await.unwrap());
        assert!(run_job(&store, "e", &results).await.unwrap());
    }

    #[tokio::test]
    async fn sqlite_full_is_storage_full_and_a_smaller_write_still_goes_in() {
        let dir = tempfile::tempdir().unwrap();
        let database = file_database(&dir, None).await;
        let store = JobStore::new(&database);
        let results = noisy_results(40_000);
        assert!(run_job(&store, "a", &results).await.unwrap());
        let pages: i64 = sqlx::query_scalar("PRAGMA page_count")
            .fetch_one(&database.sqlite().writer)
            .await
            .unwrap();
        // A real full disk: SQLite may not grow the file by the next trace.
        sqlx::query(sqlx::AssertSqlSafe(format!(
            "PRAGMA max_page_count = {}",
            pages + 100
        )))
        .execute(&database.sqlite().writer)
        .await
        .unwrap();
        let caps = QueueCaps {
            jobs: 100,
            steps: u64::MAX,
        };
        assert!(matches!(
            store.insert(job("b", 1), caps).await.unwrap(),
            Insert::Created(_)
        ));
        let lease = Lease::of("w", &store.claim("w", 60_000).await.unwrap().unwrap());
        let full = store
            .finish("b", lease, 1.0, Ok((&results, &RECEIPT)))
            .await
            .unwrap_err();
        assert!(
            matches!(&full, crate::db::StoreError::Full(m) if m.contains("full")),
            "{full}"
        );
        assert!(
            store
                .finish("b", lease, 1.0, Err(("storage full", &RECEIPT)))
                .await
                .unwrap()
        );
        let row = store.get("b").await.unwrap().unwrap();
        assert_eq!(row.status, JobStatus::Failed);
        assert!(store.delete("a").await.unwrap());
        assert!(run_job(&store, "c", &results).await.unwrap());
    }

    /// Job `id`'s stored trace blocks.
    async fn trace_blocks(database: &Database, id: &str) -> usize {
        crate::traces::store::TraceStore::new(database)
            .block_indices(id, f64::NEG_INFINITY, f64::INFINITY)
            .await
            .unwrap()
            .len()
    }

    #[tokio::test]
    async fn an_attempt_that_lost_its_lease_writes_nothing() {
        for database in testing::databases("an_attempt_that_lost_its_lease").await {
            let store = JobStore::new(&database);
            assert!(matches!(
                store.insert(job("job-1", 1000), CAPS).await.unwrap(),
                Insert::Created(_)
            ));
            // The first attempt's lease runs out at once: a rescue queues the job again,
            // and another worker claims it.
            let first = store.claim("zombie", -1).await.unwrap().unwrap();
            let rescued = store.rescue_expired(3, "crashed").await.unwrap();
            assert_eq!((rescued.requeued, rescued.failed.len()), (1, 0));
            let second = store.claim("live", 60_000).await.unwrap().unwrap();
            assert_eq!((first.attempts, second.attempts), (1, 2));
            let (zombie, live) = (Lease::of("zombie", &first), Lease::of("live", &second));
            // The live owner's name with the first claim's token is no lease either.
            let stale = Lease {
                owner: "live",
                attempt: first.attempts,
            };
            for lost in [zombie, stale] {
                assert!(!store.heartbeat("job-1", lost, 0.5, 60_000).await.unwrap());
            }
            let row = store.get("job-1").await.unwrap().unwrap();
            assert_eq!((row.status, row.progress), (JobStatus::Running, 0.0));
            assert!(store.heartbeat("job-1", live, 0.25, 60_000).await.unwrap());

            let results = results();
            let finish = |lease| store.finish("job-1", lease, 1.0, Ok((&results, &RECEIPT)));
            for lost in [zombie, stale] {
                assert!(!finish(lost).await.unwrap(), "a zombie writes nothing");
                assert!(!store.requeue("job-1", lost).await.unwrap());
            }
            assert_eq!(trace_blocks(&database, "job-1").await, 0);
            assert!(finish(live).await.unwrap());
            assert!(!finish(live).await.unwrap(), "a job has one result");
            assert_eq!(trace_blocks(&database, "job-1").await, 1);
            let row = store.get("job-1").await.unwrap().unwrap();
            assert_eq!((row.status, row.attempts), (JobStatus::Succeeded, 2));
            assert_eq!(row.analysis, JobAnalysis::Transient);
        }
    }

    #[tokio::test]
    async fn sqlite_claims_a_job_whose_lease_ran_out() {
        let database = Database::in_memory().await.unwrap();
        let store = JobStore::new(&database);
        store.insert(job("job-1", 1000), CAPS).await.unwrap();
        let first = store.claim("zombie", -1).await.unwrap().unwrap();
        let second = store.claim("live", 60_000).await.unwrap().unwrap();
        assert_eq!((first.attempts, second.attempts), (1, 2));
        assert!(
            !store
                .heartbeat("job-1", Lease::of("zombie", &first), 0.5, 60_000)
                .await
                .unwrap()
        );
        assert!(store.claim("other", 60_000).await.unwrap().is_none());
    }

    #[tokio::test]
    async fn the_queue_refuses_a_job_past_its_steps_but_an_empty_queue_takes_any() {
        for database in testing::databases("the_queue_refuses_a_job_past_its_steps").await {
            let store = JobStore::new(&database);
            let created = |insert| matches!(insert, Insert::Created(_));
            assert!(created(
                store.insert(job("a", 600_000), CAPS).await.unwrap()
            ));
            assert!(created(
                store.insert(job("b", 400_000), CAPS).await.unwrap()
            ));
            assert!(matches!(
                store.insert(job("c", 1), CAPS).await.unwrap(),
                Insert::QueueFull {
                    queued: 2,
                    queued_steps: 1_000_000
                }
            ));
            // Running jobs are not queued: with both taken, a job above the cap gets in.
            store.claim("worker", 60_000).await.unwrap().unwrap();
            store.claim("worker", 60_000).await.unwrap().unwrap();
            assert!(created(
                store.insert(job("d", 5_000_000), CAPS).await.unwrap()
            ));
            assert!(matches!(
                store.insert(job("e", 1), CAPS).await.unwrap(),
                Insert::QueueFull { queued: 1, .. }
            ));
        }
    }

    #[tokio::test]
    async fn an_idempotency_key_hands_back_its_job_to_its_owner_only() {
        for database in testing::databases("an_idempotency_key").await {
            let store = JobStore::new(&database);
            let keyed = |id, owner| NewJob {
                owner,
                idempotency: Some(Idempotency {
                    key: "k",
                    body_sha256: "sha",
                }),
                ..job(id, 1)
            };
            assert!(matches!(
                store.insert(keyed("a", "ann"), CAPS).await.unwrap(),
                Insert::Created(_)
            ));
            let Insert::Existing(row) = store.insert(keyed("b", "ann"), CAPS).await.unwrap() else {
                panic!("the key's job is handed back");
            };
            assert_eq!(
                (row.id.as_str(), row.idempotency_sha256.as_deref()),
                ("a", Some("sha"))
            );
            assert!(matches!(
                store.insert(keyed("c", "bob"), CAPS).await.unwrap(),
                Insert::Created(_)
            ));
        }
    }

    #[tokio::test]
    async fn a_job_found_running_at_its_third_crash_fails_and_a_graceful_requeue_is_no_crash() {
        for database in testing::databases("a_job_found_running_at_its_third_crash").await {
            let store = JobStore::new(&database);
            store.insert(job("poison", 1000), CAPS).await.unwrap();
            store.insert(job("other", 1000), CAPS).await.unwrap();
            // A dead process's run: its lease runs out (PostgreSQL recovers only those).
            let crash = || async {
                let running = store.claim("worker", -1).await.unwrap().unwrap();
                assert_eq!(running.id, "poison");
                store.recover_running(3, "crashed thrice").await.unwrap()
            };
            for _ in 0..2 {
                let recovered = crash().await;
                assert_eq!((recovered.requeued, recovered.failed.len()), (1, 0));
            }
            let claimed = store.claim("worker", 60_000).await.unwrap().unwrap();
            assert!(
                store
                    .requeue("poison", Lease::of("worker", &claimed))
                    .await
                    .unwrap()
            );
            let recovered = crash().await;
            assert_eq!(
                (recovered.requeued, recovered.failed),
                (0, vec!["poison".to_string()])
            );

            let poison = store.get("poison").await.unwrap().unwrap();
            assert_eq!((poison.status, poison.attempts), (JobStatus::Failed, 4));
            assert_eq!(poison.error.as_deref(), Some("crashed thrice"));
            assert!(poison.finished_at.is_some());
            let other = store.get("other").await.unwrap().unwrap();
            assert_eq!((other.status, other.attempts), (JobStatus::Queued, 0));
            assert_eq!(
                store.claim("worker", 60_000).await.unwrap().unwrap().id,
                "other"
            );
        }
    }

    #[tokio::test]
    async fn a_rescue_takes_only_expired_leases_and_so_does_a_start_on_postgres() {
        for database in testing::databases("a_rescue_takes_only_expired_leases").await {
            let store = JobStore::new(&database);
            for id in ["live", "expired"] {
                store.insert(job(id, 1), CAPS).await.unwrap();
            }
            let live = store.claim("w", 60_000).await.unwrap().unwrap();
            let expired = store.claim("w", -1).await.unwrap().unwrap();
            assert_eq!((live.id.as_str(), expired.id.as_str()), ("live", "expired"));
            let rescued = store.rescue_expired(3, "crashed").await.unwrap();
            assert_eq!((rescued.requeued, rescued.failed.len()), (1, 0));
            let row = store.get("expired").await.unwrap().unwrap();
            assert_eq!((row.status, row.progress), (JobStatus::Queued, 0.0));
            assert!(row.started_at.is_none());
            assert_eq!(
                store.get("live").await.unwrap().unwrap().status,
                JobStatus::Running
            );
            // At start, SQLite's one server finds only dead runs; PostgreSQL's other
            // nodes' runs are alive.
            let recovered = store.recover_running(3, "crashed").await.unwrap();
            let (requeued, status) = match database {
                Backend::Sqlite(_) => (1, JobStatus::Queued),
                Backend::Postgres(_) => (0, JobStatus::Running),
            };
            assert_eq!(recovered.requeued, requeued);
            assert_eq!(store.get("live").await.unwrap().unwrap().status, status);
        }
    }

    #[tokio::test]
    async fn a_job_is_listed_pinned_cancelled_counted_and_deleted() {
        for database in testing::databases("a_job_is_listed_pinned_cancelled").await {
            let store = JobStore::new(&database);
            for id in ["a", "b", "c"] {
                store.insert(job(id, 1), CAPS).await.unwrap();
            }
            let ids = |rows: Vec<JobSummaryRow>| rows.into_iter().map(|r| r.id).collect::<Vec<_>>();
            let all = store.list(None, None, 10).await.unwrap();
            let before_c = all[0].seq;
            assert_eq!(ids(all), ["c", "b", "a"]);
            assert_eq!(
                ids(store.list(None, Some(before_c), 1).await.unwrap()),
                ["b"]
            );
            let claimed = store.claim("w", 60_000).await.unwrap().unwrap();
            let results = results();
            assert!(
                store
                    .finish("a", Lease::of("w", &claimed), 1.0, Ok((&results, &RECEIPT)))
                    .await
                    .unwrap()
            );
            let succeeded = store.list(Some(JobStatus::Succeeded), None, 10).await;
            assert_eq!(ids(succeeded.unwrap()), ["a"]);
            let cancelled = store.cancel("b").await.unwrap().unwrap();
            assert_eq!(cancelled.status, JobStatus::Cancelled);
            assert!(cancelled.finished_at.is_some());
            assert!(store.cancel("nothing").await.unwrap().is_none());
            let mut counts = store.count_by_status().await.unwrap();
            counts.sort_by_key(|(status, _)| status.as_str());
            assert_eq!(
                counts,
                [
                    (JobStatus::Cancelled, 1),
                    (JobStatus::Queued, 1),
                    (JobStatus::Succeeded, 1)
                ]
            );
            assert!(store.characteristic("a").await.unwrap().is_none());

            // Retention drops an unpinned finished trace, once, and keeps the row.
            assert!(store.set_pinned("a", true).await.unwrap().unwrap().pinned);
            assert!(store.set_pinned("nothing", true).await.unwrap().is_none());
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
            assert!(store.drop_traces_older_than(0).await.unwrap().is_empty());
            assert!(!store.set_pinned("a", false).await.unwrap().unwrap().pinned);
            assert!(store.drop_traces_older_than(1).await.unwrap().is_empty());
            assert_eq!(store.drop_traces_older_than(0).await.unwrap(), ["a"]);
            assert!(store.drop_traces_older_than(0).await.unwrap().is_empty());
            assert_eq!(trace_blocks(&database, "a").await, 0);
            let row = store.get("a").await.unwrap().unwrap();
            assert!(row.trace_dropped_at.is_some() && row.metrics.is_some());

            assert!(store.delete("a").await.unwrap());
            assert!(!store.delete("a").await.unwrap());
            assert!(store.get("a").await.unwrap().is_none());
        }
    }

    #[tokio::test]
    async fn a_study_members_kept_run_is_a_succeeded_job_with_its_trace() {
        for database in testing::databases("a_study_members_kept_run").await {
            let study = "INSERT INTO studies (id, name, owner, status, definition, base, \
                         columns, keep_traces) \
                         VALUES ('s', 'study', 'tester', 'running', '{}', '{}', '[]', 'all')";
            let Results::Transient { outcome, trace, .. } = results() else {
                unreachable!()
            };
            let member = MemberJob {
                id: "m",
                study_id: "s",
                member: 7,
                label: "member 7",
                scenario: "{}",
                simulated_s: 0.01,
                owner: "tester",
                duration_s: 0.5,
                outcome: &outcome,
                trace: &trace,
                receipt: "{}",
            };
            match &database {
                Backend::Sqlite(db) => {
                    let mut tx = db.writer.begin().await.unwrap();
                    sqlx::query(study).execute(&mut *tx).await.unwrap();
                    sqlite::insert_member_job(&mut tx, member).await.unwrap();
                    tx.commit().await.unwrap();
                }
                Backend::Postgres(db) => {
                    let mut tx = db.pool.begin().await.unwrap();
                    sqlx::query(study).execute(&mut *tx).await.unwrap();
                    postgres::insert_member_job(&mut tx, member).await.unwrap();
                    tx.commit().await.unwrap();
                }
            }
            let store = JobStore::new(&database);
            let row = store.get("m").await.unwrap().unwrap();
            assert_eq!(
                (row.status, row.attempts, row.progress),
                (JobStatus::Succeeded, 1, 1.0)
            );
            assert_eq!(row.label.as_deref(), Some("member 7"));
            assert!(row.metrics.is_some() && row.finished_at.is_some());
            assert_eq!(trace_blocks(&database, "m").await, 1);
            assert!(
                store.list(None, None, 10).await.unwrap().is_empty(),
                "not in lists"
            );
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn on_postgres_workers_claiming_at_once_claim_every_job_once() {
        let database = testing::postgres("workers_claiming_at_once", 9).await;
        let store = JobStore::new(&database);
        let caps = QueueCaps {
            jobs: 1000,
            steps: u64::MAX,
        };
        for n in 0..200 {
            let id = format!("job-{n:03}");
            let inserted = store.insert(job(&id, 1), caps).await.unwrap();
            assert!(matches!(inserted, Insert::Created(_)));
        }
        let claims = (0..8).map(|w| {
            let store = store.clone();
            tokio::spawn(async move {
                let owner = format!("worker-{w}");
                let mut claimed = Vec::new();
                while let Some(job) = store.claim(&owner, 60_000).await.unwrap() {
                    assert_eq!(job.attempts, 1);
                    claimed.push(job.id);
                }
                claimed
            })
        });
        let mut claimed: Vec<String> = Vec::new();
        for claims in futures_util::future::join_all(claims).await {
            claimed.extend(claims.unwrap());
        }
        claimed.sort();
        let expected: Vec<String> = (0..200).map(|n| format!("job-{n:03}")).collect();
        assert_eq!(claimed, expected, "every job claimed exactly once");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn on_postgres_nodes_inserting_and_rescuing_at_once_keep_the_caps_and_count_once() {
        let database = testing::postgres("nodes_inserting_at_once", 9).await;
        let store = JobStore::new(&database);
        let caps = QueueCaps {
            jobs: 20,
            steps: u64::MAX,
        };
        let inserts = (0..8).map(|node| {
            let store = store.clone();
            tokio::spawn(async move {
                let mut created = 0;
                for n in 0..10 {
                    let id = format!("job-{node}-{n}");
                    if let Insert::Created(_) = store.insert(job(&id, 1), caps).await.unwrap() {
                        created += 1;
                    }
                }
                // The same key from every node: one job.
                let id = format!("keyed-{node}");
                let keyed = NewJob {
                    idempotency: Some(Idempotency {
                        key: "once",
                        body_sha256: "sha",
                    }),
                    ..job(&id, 1)
                };
                let big = QueueCaps {
                    jobs: 1000,
                    steps: u64::MAX,
                };
                match store.insert(keyed, big).await.unwrap() {
                    Insert::Created(_) => (created, 1),
                    _ => (created, 0),
                }
            })
        });
        let (mut created, mut keyed) = (0, 0);
        for counts in futures_util::future::join_all(inserts).await {
            let (c, k) = counts.unwrap();
            created += c;
            keyed += k;
        }
        assert_eq!((created, keyed), (20, 1));

        // Every run's lease runs out; four nodes rescue at once, each run once.
        while store.claim("dead", -1).await.unwrap().is_some() {}
        let rescues = (0..4).map(|_| {
            let store = store.clone();
            tokio::spawn(async move { store.rescue_expired(3, "crashed").await.unwrap() })
        });
        let mut requeued = 0;
        for rescued in futures_util::future::join_all(rescues).await {
            requeued += rescued.unwrap().requeued;
        }
        assert_eq!(requeued, 21);
        let Backend::Postgres(pg) = &database else {
            unreachable!()
        };
        let crashes: Vec<i64> = sqlx::query_scalar("SELECT DISTINCT crashed_runs FROM jobs")
            .fetch_all(&pg.pool)
            .await
            .unwrap();
        assert_eq!(crashes, [1]);
    }

    #[tokio::test]
    async fn over_its_quota_postgres_refuses_a_job_and_results_but_stores_a_failure() {
        let database = testing::postgres("over_its_quota_postgres", 2).await;
        let Backend::Postgres(pg) = &database else {
            unreachable!()
        };
        let used = pg.room.used_bytes().await.unwrap();
        // Room for a job, not for a 4.9 MB trace.
        let store = JobStore::new(&database.clone().with_max_bytes(Some(used + 1_000_000)));
        store.insert(job("a", 1), CAPS).await.unwrap();
        let lease = Lease::of("w", &store.claim("w", 60_000).await.unwrap().unwrap());
        let results = noisy_results(40_000);
        let full = store
            .finish("a", lease, 1.0, Ok((&results, &RECEIPT)))
            .await
            .unwrap_err();
        assert!(matches!(full, crate::db::StoreError::Full(_)), "{full}");
        assert_eq!(trace_blocks(&database, "a").await, 0);
        assert!(
            store
                .finish("a", lease, 1.0, Err(("storage full", &RECEIPT)))
                .await
                .unwrap()
        );
        let small = JobStore::new(&database.clone().with_max_bytes(Some(used / 2)));
        assert!(matches!(
            small.insert(job("b", 1), CAPS).await,
            Err(crate::db::StoreError::Full(_))
        ));
        assert!(
            run_job(&JobStore::new(&database), "c", &results)
                .await
                .unwrap()
        );
        assert!(trace_blocks(&database, "c").await > 1);
    }
}
