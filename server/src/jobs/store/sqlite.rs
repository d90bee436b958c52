//! The SQLite implementation.

use crate::db::{Room, SqliteDatabase, StoreResult, checkpoint, now_ms, reclaim_free_pages};
use crate::receipt::Receipt;
use crate::run::Results;
use crate::traces::store::sqlite::insert_blocks;
use sqlx::SqlitePool;

use super::*;

#[derive(Debug, Clone)]
pub struct JobStore {
    /// Writes, and reads inside a write transaction.
    writer: SqlitePool,
    /// Plain reads.
    reader: SqlitePool,
    /// The quota new jobs and results are held to.
    room: Room,
}

/// A write of results this large is followed by a WAL checkpoint, so that the WAL file
/// goes back to nothing rather than staying as large as the largest trace.
const CHECKPOINT_AFTER_BYTES: u64 = 4 << 20;

/// Writes a study member's kept run as a succeeded job, in the caller's transaction (the
/// study store's, which records the member's result in the same one).
pub async fn insert_member_job(
    connection: &mut sqlx::SqliteConnection,
    job: MemberJob<'_>,
) -> sqlx::Result<()> {
    sqlx::query(
        "INSERT INTO jobs (id, status, analysis, label, scenario, simulated_s, owner, progress, \
         attempts, started_at, finished_at, duration_s, metrics, verdicts, disturbances, \
         accuracy, study_id, study_member, receipt) \
         VALUES (?, 'succeeded', 'transient', ?, ?, ?, ?, 1, 1, \
         strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), \
         ?, ?, ?, ?, ?, ?, ?, ?)",
    )
    .bind(job.id)
    .bind(job.label)
    .bind(job.scenario)
    .bind(job.simulated_s)
    .bind(job.owner)
    .bind(job.duration_s)
    .bind(to_json(&job.outcome.metrics))
    .bind(to_json(&job.outcome.verdicts))
    .bind(to_json(&job.outcome.disturbances))
    .bind(job.outcome.accuracy.as_ref().map(to_json))
    .bind(job.study_id)
    .bind(job.member)
    .bind(job.receipt)
    .execute(&mut *connection)
    .await?;
    insert_blocks(connection, job.id, job.trace).await
}

impl JobStore {
    pub fn new(database: &SqliteDatabase) -> JobStore {
        JobStore {
            writer: database.writer.clone(),
            reader: database.reader.clone(),
            room: database.room.clone(),
        }
    }

    /// Inserts a queued job unless the queue is at its caps (jobs, or steps with this
    /// job's) or the owner's idempotency key was seen. `BEGIN IMMEDIATE` makes the cap
    /// check and the insert one step.
    pub async fn insert(&self, job: NewJob<'_>, caps: QueueCaps) -> StoreResult<Insert> {
        self.room.require(0).await?;
        let key = job.idempotency.map(|i| scoped_key(job.owner, i.key));
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        if let Some(key) = &key {
            let existing: Option<JobRow> = sqlx::query_as(concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE idempotency_key = ?"
            ))
            .bind(key)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(row) = existing {
                return Ok(Insert::Existing(row));
            }
        }
        // total() is a float: a sum of huge costs cannot overflow.
        let (queued, queued_steps): (i64, f64) =
            sqlx::query_as("SELECT count(*), total(cost_steps) FROM jobs WHERE status = 'queued'")
                .fetch_one(&mut *tx)
                .await?;
        let over_steps = queued > 0 && queued_steps + job.cost_steps as f64 > caps.steps as f64;
        if queued >= i64::from(caps.jobs) || over_steps {
            return Ok(Insert::QueueFull {
                queued,
                queued_steps: queued_steps as u64,
            });
        }
        let row: JobRow = sqlx::query_as(concat!(
            "INSERT INTO jobs (id, status, analysis, label, scenario, simulated_s, scenario_id, \
             scenario_version, owner, idempotency_key, idempotency_sha256, cost_steps, \
             rerun_of_study, rerun_of_member) \
             VALUES (?, 'queued', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING ",
            job_columns!()
        ))
        .bind(job.id)
        .bind(job.analysis)
        .bind(job.label)
        .bind(job.scenario)
        .bind(job.simulated_s)
        .bind(job.scenario_id)
        .bind(job.scenario_version)
        .bind(job.owner)
        .bind(&key)
        .bind(job.idempotency.map(|i| i.body_sha256))
        .bind(i64::try_from(job.cost_steps).unwrap_or(i64::MAX))
        .bind(job.rerun_of.map(|(study, _)| study))
        .bind(job.rerun_of.map(|(_, member)| member))
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Insert::Created(row))
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<JobRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            job_columns!(),
            " FROM jobs WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.reader)
        .await?)
    }

    /// Newest first, strictly older than `before_seq`: their summaries, which read no
    /// scenario document.
    pub async fn list(
        &self,
        status: Option<JobStatus>,
        before_seq: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<JobSummaryRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            job_summary_columns!(),
            " FROM jobs WHERE (?1 IS NULL OR status = ?1) AND (?2 IS NULL OR seq < ?2) \
             AND study_id IS NULL ORDER BY seq DESC LIMIT ?3"
        ))
        .bind(status)
        .bind(before_seq)
        .bind(limit)
        .fetch_all(&self.reader)
        .await?)
    }

    /// Takes the oldest queued job (or one whose lease ran out) for `owner`, atomically:
    /// one statement, and SQLite has one writer.
    pub async fn claim(&self, owner: &str, lease_ms: i64) -> StoreResult<Option<JobRow>> {
        let now = now_ms();
        Ok(sqlx::query_as(concat!(
            "UPDATE jobs SET status = 'running', lease_owner = ?1, lease_expires_ms = ?2, \
             attempts = attempts + 1, progress = 0, \
             started_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' \
                          OR (status = 'running' AND lease_expires_ms < ?3) ORDER BY seq LIMIT 1) \
             RETURNING ",
            job_columns!()
        ))
        .bind(owner)
        .bind(now + lease_ms)
        .bind(now)
        .fetch_optional(&self.writer)
        .await?)
    }

    /// Records progress and extends the lease; false if the lease is no longer ours.
    pub async fn heartbeat(
        &self,
        id: &str,
        lease: Lease<'_>,
        progress: f64,
        lease_ms: i64,
    ) -> StoreResult<bool> {
        let result = sqlx::query(
            "UPDATE jobs SET progress = ?, lease_expires_ms = ? \
             WHERE id = ? AND lease_owner = ? AND attempts = ? AND status = 'running'",
        )
        .bind(progress)
        .bind(now_ms() + lease_ms)
        .bind(id)
        .bind(lease.owner)
        .bind(lease.attempt)
        .execute(&self.writer)
        .await?;
        Ok(result.rows_affected() == 1)
    }

    /// Writes how a run ended — its results (trace blocks included) or its error — in one
    /// transaction, only if `lease` is still the job's: a zombie attempt writes nothing.
    /// False if the lease was lost. Results that would take the database over its quota,
    /// or that SQLite finds no room for, are `StoreError::Full` and write nothing.
    pub async fn finish(
        &self,
        id: &str,
        lease: Lease<'_>,
        duration_s: f64,
        ended: Result<(&Results, &Receipt), (&str, &Receipt)>,
    ) -> StoreResult<bool> {
        // A failed run has a receipt too (no trace hash): what build, kernel and scenario
        // it failed on.
        let receipt = match ended {
            Ok((_, receipt)) | Err((_, receipt)) => receipt.to_text(),
        };
        let ended = ended
            .map(|(results, _)| results)
            .map_err(|(error, _)| error);
        let (status, metrics, verdicts, disturbances, characteristic, error) = match ended {
            Ok(Results::Transient { outcome, .. }) => (
                JobStatus::Succeeded,
                Some(to_json(&outcome.metrics)),
                Some(to_json(&outcome.verdicts)),
                Some(to_json(&outcome.disturbances)),
                None,
                None,
            ),
            Ok(Results::Characteristic(characteristic)) => (
                JobStatus::Succeeded,
                None,
                None,
                None,
                Some(to_json(characteristic)),
                None,
            ),
            Err(error) => (JobStatus::Failed, None, None, None, None, Some(error)),
        };
        let accuracy = match ended {
            Ok(Results::Transient { outcome, .. }) => outcome.accuracy.as_ref().map(to_json),
            _ => None,
        };
        let trace_bytes: u64 = match ended {
            Ok(Results::Transient { trace, .. }) => {
                trace.iter().map(|block| block.data.len() as u64).sum()
            }
            _ => 0,
        };
        if ended.is_ok() {
            self.room.require(trace_bytes).await?;
        }
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let updated = sqlx::query(
            "UPDATE jobs SET status = ?1, metrics = ?2, verdicts = ?3, disturbances = ?4, \
             characteristic = ?5, error = ?6, duration_s = ?7, receipt = ?10, accuracy = ?11, \
             progress = CASE WHEN ?1 = 'succeeded' THEN 1 ELSE progress END, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), \
             lease_owner = NULL, lease_expires_ms = NULL \
             WHERE id = ?8 AND lease_owner = ?9 AND attempts = ?12 AND status = 'running'",
        )
        .bind(status)
        .bind(metrics)
        .bind(verdicts)
        .bind(disturbances)
        .bind(characteristic)
        .bind(error)
        .bind(duration_s)
        .bind(id)
        .bind(lease.owner)
        .bind(receipt)
        .bind(accuracy)
        .bind(lease.attempt)
        .execute(&mut *tx)
        .await?;
        if updated.rows_affected() != 1 {
            return Ok(false);
        }
        if let Ok(Results::Transient { trace, .. }) = ended {
            insert_blocks(&mut tx, id, trace).await?;
        }
        tx.commit().await?;
        if trace_bytes >= CHECKPOINT_AFTER_BYTES
            && let Err(error) = checkpoint(&self.writer).await
        {
            tracing::warn!(job = %id, %error, "a checkpoint after storing a trace failed");
        }
        Ok(true)
    }

    /// Puts an interrupted run back in the queue (shutdown); false if the lease was lost.
    pub async fn requeue(&self, id: &str, lease: Lease<'_>) -> StoreResult<bool> {
        let result = sqlx::query(
            "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL, \
             lease_owner = NULL, lease_expires_ms = NULL \
             WHERE id = ? AND lease_owner = ? AND attempts = ? AND status = 'running'",
        )
        .bind(id)
        .bind(lease.owner)
        .bind(lease.attempt)
        .execute(&self.writer)
        .await?;
        Ok(result.rows_affected() == 1)
    }

    /// On start: runs that a killed process left behind count a crash each; a job at
    /// `max_crashes` fails with `error`, the others go back to the queue. One server owns
    /// a database file, so any `running` row at start-up belongs to a dead process.
    pub async fn recover_running(&self, max_crashes: i64, error: &str) -> StoreResult<Recovered> {
        self.recover(max_crashes, error, None).await
    }

    /// Runs whose lease ran out count a crash each; a job at `max_crashes` fails with
    /// `error`, the others go back to the queue.
    pub async fn rescue_expired(&self, max_crashes: i64, error: &str) -> StoreResult<Recovered> {
        self.recover(max_crashes, error, Some(now_ms())).await
    }

    /// Recovers, in one transaction, the runs whose lease expires before `expired_before`
    /// (Unix ms), or every run if `None`.
    async fn recover(
        &self,
        max_crashes: i64,
        error: &str,
        expired_before: Option<i64>,
    ) -> StoreResult<Recovered> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let failed: Vec<String> = sqlx::query_scalar(
            "UPDATE jobs SET status = 'failed', error = ?1, crashed_runs = crashed_runs + 1, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), \
             lease_owner = NULL, lease_expires_ms = NULL \
             WHERE status = 'running' AND (?3 IS NULL OR lease_expires_ms < ?3) \
             AND crashed_runs + 1 >= ?2 RETURNING id",
        )
        .bind(error)
        .bind(max_crashes)
        .bind(expired_before)
        .fetch_all(&mut *tx)
        .await?;
        let requeued = sqlx::query(
            "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL, \
             crashed_runs = crashed_runs + 1, lease_owner = NULL, lease_expires_ms = NULL \
             WHERE status = 'running' AND (?1 IS NULL OR lease_expires_ms < ?1)",
        )
        .bind(expired_before)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        tx.commit().await?;
        Ok(Recovered { requeued, failed })
    }

    /// Cancels a queued or running job (a running one loses its lease, so its worker can
    /// write nothing more). `None` if there is no such job; the row as it is afterwards.
    pub async fn cancel(&self, id: &str) -> StoreResult<Option<JobRow>> {
        sqlx::query(
            "UPDATE jobs SET status = 'cancelled', lease_owner = NULL, lease_expires_ms = NULL, \
             finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             WHERE id = ? AND status IN ('queued', 'running')",
        )
        .bind(id)
        .execute(&self.writer)
        .await?;
        self.get(id).await
    }

    /// Deletes a job and (by cascade) its trace, then gives the freed pages back to the
    /// file system; false if there was none.
    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        let result = sqlx::query("DELETE FROM jobs WHERE id = ?")
            .bind(id)
            .execute(&self.writer)
            .await?;
        let deleted = result.rows_affected() == 1;
        if deleted && let Err(error) = reclaim_free_pages(&self.writer).await {
            tracing::warn!(job = %id, %error, "reclaiming the deleted job's pages failed");
        }
        Ok(deleted)
    }

    /// Pins or unpins job `id`; the row as it is afterwards, `None` if there is none.
    pub async fn set_pinned(&self, id: &str, pinned: bool) -> StoreResult<Option<JobRow>> {
        Ok(sqlx::query_as(concat!(
            "UPDATE jobs SET pinned = ? WHERE id = ? RETURNING ",
            job_columns!()
        ))
        .bind(pinned)
        .bind(id)
        .fetch_optional(&self.writer)
        .await?)
    }

    /// Drops the traces (only: the job row, its metrics and verdicts stay) of the jobs
    /// that finished more than `days` days ago and are not pinned, in one transaction,
    /// then gives the pages back; the ids of the jobs whose traces went.
    pub async fn drop_traces_older_than(&self, days: u32) -> StoreResult<Vec<String>> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let dropped: Vec<String> = sqlx::query_scalar(
            "UPDATE jobs SET trace_dropped_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
             WHERE analysis = 'transient' AND status = 'succeeded' AND NOT pinned \
             AND trace_dropped_at IS NULL AND finished_at IS NOT NULL \
             AND finished_at < strftime('%Y-%m-%dT%H:%M:%fZ', 'now', '-' || ? || ' days') \
             RETURNING id",
        )
        .bind(i64::from(days))
        .fetch_all(&mut *tx)
        .await?;
        sqlx::query(
            "DELETE FROM trace_blocks WHERE job_id IN \
             (SELECT id FROM jobs WHERE trace_dropped_at IS NOT NULL)",
        )
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        if !dropped.is_empty()
            && let Err(error) = reclaim_free_pages(&self.writer).await
        {
            tracing::warn!(%error, "reclaiming dropped traces' pages failed");
        }
        Ok(dropped)
    }

    /// Jobs per status, for `/metrics`.
    pub async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>> {
        Ok(
            sqlx::query_as("SELECT status, count(*) FROM jobs GROUP BY status")
                .fetch_all(&self.reader)
                .await?,
        )
    }

    /// A characteristic job's curves, as the JSON text stored.
    pub async fn characteristic(&self, id: &str) -> StoreResult<Option<String>> {
        Ok(
            sqlx::query_scalar("SELECT characteristic FROM jobs WHERE id = ?")
                .bind(id)
                .fetch_optional(&self.reader)
                .await?
                .flatten(),
        )
    }

    pub async fn running_leases(&self) -> StoreResult<Vec<(String, String)>> {
        Ok(sqlx::query_as(
            "SELECT lease_owner, id FROM jobs WHERE status = 'running' \
             AND lease_owner IS NOT NULL ORDER BY seq",
        )
        .fetch_all(&self.reader)
        .await?)
    }
}
