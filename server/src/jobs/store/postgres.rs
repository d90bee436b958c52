//! The PostgreSQL implementation. Many nodes share the database, so what SQLite's single
//! writer made atomic is made so here by row locks (`FOR UPDATE SKIP LOCKED`) and, for
//! the queue's caps, an advisory lock; leases are timed by the database's clock
//! (`csdlab_now_ms()`), the one clock every node shares. Freed space needs no
//! housekeeping: PostgreSQL's autovacuum reuses it (SQLite's WAL checkpoints and
//! incremental vacuum have no counterpart here).

use sqlx::{PgConnection, PgPool};

use super::*;
use crate::db::{PgDatabase, PgRoom, StoreError};
use crate::traces::store::postgres::insert_blocks;

#[derive(Debug, Clone)]
pub struct JobStore {
    pool: PgPool,
    /// The quota new jobs and results are held to.
    room: PgRoom,
}

/// Writes a study member's kept run as a succeeded job, in the caller's transaction (the
/// study store's, which records the member's result in the same one).
pub async fn insert_member_job(
    connection: &mut PgConnection,
    job: MemberJob<'_>,
) -> sqlx::Result<()> {
    sqlx::query(
        "INSERT INTO jobs (id, status, analysis, label, scenario, simulated_s, owner, progress, \
         attempts, started_at, finished_at, duration_s, metrics, verdicts, disturbances, \
         accuracy, study_id, study_member, receipt) \
         VALUES ($1, 'succeeded', 'transient', $2, $3, $4, $5, 1, 1, csdlab_now(), \
         csdlab_now(), $6, $7, $8, $9, $10, $11, $12, $13)",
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
    pub fn new(database: &PgDatabase) -> JobStore {
        JobStore {
            pool: database.pool.clone(),
            room: database.room.clone(),
        }
    }

    /// Inserts a queued job unless the queue is at its caps (jobs, or steps with this
    /// job's) or the owner's idempotency key was seen. The lookup, the cap check and the
    /// insert are one call of `csdlab_enqueue` (migrations/postgres/0002_enqueue.sql),
    /// its own transaction: every node's submissions take one advisory lock in it, so
    /// that each sees every submission before it, and hold it for no round trip to the
    /// node. Claims, cancels and deletes need not take it: they only shrink the queue.
    pub async fn insert(&self, job: NewJob<'_>, caps: QueueCaps) -> StoreResult<Insert> {
        self.room.require(0).await?;
        let key = job.idempotency.map(|i| scoped_key(job.owner, i.key));
        // The job the call names is read after it: a job found by its key may be deleted
        // in between, and the call is then made again, as if it came after the delete.
        for _ in 0..3 {
            let (outcome, seq, queued, queued_steps): (String, i64, i64, f64) = sqlx::query_as(
                "SELECT outcome, coalesce(job_seq, 0), coalesce(queued, 0), \
                 coalesce(queued_steps, 0) FROM csdlab_enqueue(\
                 $1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15)",
            )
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
            .bind(i64::from(caps.jobs))
            .bind(caps.steps as f64)
            .fetch_one(&self.pool)
            .await?;
            if outcome == "full" {
                return Ok(Insert::QueueFull {
                    queued,
                    queued_steps: queued_steps as u64,
                });
            }
            let row: Option<JobRow> = sqlx::query_as(concat!(
                "SELECT ",
                job_columns!(),
                " FROM jobs WHERE seq = $1"
            ))
            .bind(seq)
            .fetch_optional(&self.pool)
            .await?;
            match (outcome.as_str(), row) {
                ("created", Some(row)) => return Ok(Insert::Created(row)),
                (_, Some(row)) => return Ok(Insert::Existing(row)),
                (_, None) => continue,
            }
        }
        Err(StoreError::Database(sqlx::Error::RowNotFound))
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<JobRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            job_columns!(),
            " FROM jobs WHERE id = $1"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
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
            " FROM jobs WHERE ($1::text IS NULL OR status = $1) \
             AND ($2::bigint IS NULL OR seq < $2) \
             AND study_id IS NULL ORDER BY seq DESC LIMIT $3"
        ))
        .bind(status)
        .bind(before_seq)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Takes the oldest queued job for `owner`, with a lease until the database's clock
    /// says `lease_ms` more. The row is locked by `FOR UPDATE SKIP LOCKED`: nodes claiming
    /// at once each lock a different row, so none waits and no job is claimed twice (the
    /// lock re-checks `status = 'queued'` on the row's latest version). A job whose lease
    /// ran out is not taken here: [`JobStore::rescue_expired`] counts its crash and
    /// queues it again.
    pub async fn claim(&self, owner: &str, lease_ms: i64) -> StoreResult<Option<JobRow>> {
        Ok(sqlx::query_as(concat!(
            "UPDATE jobs SET status = 'running', lease_owner = $1, \
             lease_expires_ms = csdlab_now_ms() + $2, attempts = attempts + 1, progress = 0, \
             started_at = csdlab_now() \
             WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1 \
                          FOR UPDATE SKIP LOCKED) \
             RETURNING ",
            job_columns!()
        ))
        .bind(owner)
        .bind(lease_ms)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Records progress and extends the lease (by the database's clock); false if the
    /// lease is no longer ours. One conditional statement: a rescue or cancel that
    /// committed first leaves it nothing to match.
    pub async fn heartbeat(
        &self,
        id: &str,
        lease: Lease<'_>,
        progress: f64,
        lease_ms: i64,
    ) -> StoreResult<bool> {
        let result = sqlx::query(
            "UPDATE jobs SET progress = $1, lease_expires_ms = csdlab_now_ms() + $2 \
             WHERE id = $3 AND lease_owner = $4 AND attempts = $5 AND status = 'running'",
        )
        .bind(progress)
        .bind(lease_ms)
        .bind(id)
        .bind(lease.owner)
        .bind(lease.attempt)
        .execute(&self.pool)
        .await?;
        Ok(result.rows_affected() == 1)
    }

    /// Writes how a run ended — its results (trace blocks included) or its error — in one
    /// transaction, only if `lease` is still the job's: a zombie attempt writes nothing.
    /// False if the lease was lost. The conditional update locks the row until the blocks
    /// are in and the transaction commits, so a rescue skips it and a cancel waits and
    /// then finds it finished. Results that would take the database over its quota, or
    /// that PostgreSQL finds no disk for, are `StoreError::Full` and write nothing.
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
        let mut tx = self.pool.begin().await?;
        let updated = sqlx::query(
            "UPDATE jobs SET status = $1, metrics = $2, verdicts = $3, disturbances = $4, \
             characteristic = $5, error = $6, duration_s = $7, receipt = $10, accuracy = $11, \
             progress = CASE WHEN $1 = 'succeeded' THEN 1 ELSE progress END, \
             finished_at = csdlab_now(), lease_owner = NULL, lease_expires_ms = NULL \
             WHERE id = $8 AND lease_owner = $9 AND attempts = $12 AND status = 'running'",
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
            tx.rollback().await?;
            return Ok(false);
        }
        if let Ok(Results::Transient { trace, .. }) = ended {
            insert_blocks(&mut tx, id, trace).await?;
        }
        tx.commit().await?;
        Ok(true)
    }

    /// Puts an interrupted run back in the queue (shutdown); false if the lease was lost.
    pub async fn requeue(&self, id: &str, lease: Lease<'_>) -> StoreResult<bool> {
        let result = sqlx::query(
            "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL, \
             lease_owner = NULL, lease_expires_ms = NULL \
             WHERE id = $1 AND lease_owner = $2 AND attempts = $3 AND status = 'running'",
        )
        .bind(id)
        .bind(lease.owner)
        .bind(lease.attempt)
        .execute(&self.pool)
        .await?;
        Ok(result.rows_affected() == 1)
    }

    /// On start: only the runs whose lease ran out, as [`JobStore::rescue_expired`] does.
    /// Other nodes share the database, and a `running` row with a live lease is theirs.
    pub async fn recover_running(&self, max_crashes: i64, error: &str) -> StoreResult<Recovered> {
        self.rescue_expired(max_crashes, error).await
    }

    /// Runs whose lease ran out by the database's clock count a crash each; a job at
    /// `max_crashes` fails with `error`, the others go back to the queue, in one
    /// statement. Its rows are locked `FOR UPDATE SKIP LOCKED`, which re-checks the expiry
    /// on each row's latest version: a run another node rescues, or whose worker writes a
    /// heartbeat or its result at that moment, is left to them (a heartbeat that
    /// committed first saves its run), so each expired run is rescued once. No node waits
    /// on another's rows, so rescues cannot deadlock.
    pub async fn rescue_expired(&self, max_crashes: i64, error: &str) -> StoreResult<Recovered> {
        // In SET, the columns are the locked row's before the update; RETURNING's after.
        let rescued: Vec<(String, bool)> = sqlx::query_as(
            "WITH expired AS ( \
                 SELECT seq FROM jobs \
                 WHERE status = 'running' AND lease_expires_ms < csdlab_now_ms() \
                 ORDER BY seq FOR UPDATE SKIP LOCKED) \
             UPDATE jobs SET crashed_runs = crashed_runs + 1, \
                 status = CASE WHEN crashed_runs + 1 >= $1 THEN 'failed' ELSE 'queued' END, \
                 error = CASE WHEN crashed_runs + 1 >= $1 THEN $2 ELSE error END, \
                 finished_at = CASE WHEN crashed_runs + 1 >= $1 THEN csdlab_now() END, \
                 progress = CASE WHEN crashed_runs + 1 >= $1 THEN progress ELSE 0 END, \
                 started_at = CASE WHEN crashed_runs + 1 >= $1 THEN started_at END, \
                 lease_owner = NULL, lease_expires_ms = NULL \
             FROM expired WHERE jobs.seq = expired.seq \
             RETURNING jobs.id, jobs.status = 'failed'",
        )
        .bind(max_crashes)
        .bind(error)
        .fetch_all(&self.pool)
        .await?;
        let failed: Vec<String> = rescued
            .iter()
            .filter(|(_, poison)| *poison)
            .map(|(id, _)| id.clone())
            .collect();
        Ok(Recovered {
            requeued: (rescued.len() - failed.len()) as u64,
            failed,
        })
    }

    /// Cancels a queued or running job (a running one loses its lease, so its worker can
    /// write nothing more). `None` if there is no such job; the row as it is afterwards.
    pub async fn cancel(&self, id: &str) -> StoreResult<Option<JobRow>> {
        sqlx::query(
            "UPDATE jobs SET status = 'cancelled', lease_owner = NULL, lease_expires_ms = NULL, \
             finished_at = csdlab_now() \
             WHERE id = $1 AND status IN ('queued', 'running')",
        )
        .bind(id)
        .execute(&self.pool)
        .await?;
        self.get(id).await
    }

    /// Deletes a job and (by cascade) its trace; false if there was none. Autovacuum
    /// makes the space reusable.
    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        let result = sqlx::query("DELETE FROM jobs WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(result.rows_affected() == 1)
    }

    /// Pins or unpins job `id`; the row as it is afterwards, `None` if there is none.
    pub async fn set_pinned(&self, id: &str, pinned: bool) -> StoreResult<Option<JobRow>> {
        Ok(sqlx::query_as(concat!(
            "UPDATE jobs SET pinned = $1 WHERE id = $2 RETURNING ",
            job_columns!()
        ))
        .bind(pinned)
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Drops the traces (only: the job row, its metrics and verdicts stay) of the jobs
    /// that finished more than `days` days ago and are not pinned, in one transaction; the
    /// ids of the jobs whose traces went. Nodes that run it at once each mark a job once
    /// (the update re-checks `trace_dropped_at IS NULL` on a row another marked first).
    /// Autovacuum makes the space reusable.
    pub async fn drop_traces_older_than(&self, days: u32) -> StoreResult<Vec<String>> {
        let mut tx = self.pool.begin().await?;
        let dropped: Vec<String> = sqlx::query_scalar(
            "UPDATE jobs SET trace_dropped_at = csdlab_now() \
             WHERE analysis = 'transient' AND status = 'succeeded' AND NOT pinned \
             AND trace_dropped_at IS NULL AND finished_at IS NOT NULL \
             AND finished_at::timestamptz < clock_timestamp() - $1 * interval '1 day' \
             RETURNING id",
        )
        .bind(f64::from(days))
        .fetch_all(&mut *tx)
        .await?;
        sqlx::query(
            "DELETE FROM trace_blocks WHERE job_id IN \
             (SELECT id FROM jobs WHERE trace_dropped_at IS NOT NULL)",
        )
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(dropped)
    }

    /// Jobs per status, for `/metrics`.
    pub async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>> {
        Ok(
            sqlx::query_as("SELECT status, count(*) FROM jobs GROUP BY status")
                .fetch_all(&self.pool)
                .await?,
        )
    }

    /// A characteristic job's curves, as the JSON text stored.
    pub async fn characteristic(&self, id: &str) -> StoreResult<Option<String>> {
        Ok(
            sqlx::query_scalar("SELECT characteristic FROM jobs WHERE id = $1")
                .bind(id)
                .fetch_optional(&self.pool)
                .await?
                .flatten(),
        )
    }

    pub async fn running_leases(&self) -> StoreResult<Vec<(String, String)>> {
        Ok(sqlx::query_as(
            "SELECT lease_owner, id FROM jobs WHERE status = 'running' \
             AND lease_owner IS NOT NULL ORDER BY seq",
        )
        .fetch_all(&self.pool)
        .await?)
    }
}
