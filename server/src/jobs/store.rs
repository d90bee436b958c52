//! The SQL of the job queue. Every state change is one statement or one transaction, and
//! a worker's writes are conditional on still holding the job's lease.

use sqlx::SqlitePool;

use super::model::{JobRow, JobStatus, job_columns};
use crate::trace::EncodedChunk;

/// Now as Unix milliseconds (lease expiry times).
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// A job to insert.
pub struct NewJob<'a> {
    pub id: &'a str,
    pub analysis: &'a str,
    pub label: Option<&'a str>,
    pub scenario: &'a str,
    /// The archived scenario and version it runs, if it came from the archive.
    pub scenario_id: Option<&'a str>,
    pub scenario_version: Option<i64>,
    pub idempotency_key: Option<&'a str>,
}

pub enum Insert {
    Created(JobRow),
    /// A job with the same idempotency key exists already.
    Existing(JobRow),
    QueueFull {
        queued: i64,
    },
}

/// Inserts a queued job unless the queue holds `queue_cap` jobs or the idempotency key
/// was seen. `BEGIN IMMEDIATE` makes the cap check and the insert one step.
pub async fn insert(pool: &SqlitePool, job: NewJob<'_>, queue_cap: u32) -> sqlx::Result<Insert> {
    let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
    if let Some(key) = job.idempotency_key {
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
    let queued: i64 = sqlx::query_scalar("SELECT count(*) FROM jobs WHERE status = 'queued'")
        .fetch_one(&mut *tx)
        .await?;
    if queued >= i64::from(queue_cap) {
        return Ok(Insert::QueueFull { queued });
    }
    let row: JobRow = sqlx::query_as(concat!(
        "INSERT INTO jobs (id, status, analysis, label, scenario, scenario_id, \
         scenario_version, idempotency_key) VALUES (?, 'queued', ?, ?, ?, ?, ?, ?) RETURNING ",
        job_columns!()
    ))
    .bind(job.id)
    .bind(job.analysis)
    .bind(job.label)
    .bind(job.scenario)
    .bind(job.scenario_id)
    .bind(job.scenario_version)
    .bind(job.idempotency_key)
    .fetch_one(&mut *tx)
    .await?;
    tx.commit().await?;
    Ok(Insert::Created(row))
}

pub async fn get(pool: &SqlitePool, id: &str) -> sqlx::Result<Option<JobRow>> {
    sqlx::query_as(concat!(
        "SELECT ",
        job_columns!(),
        " FROM jobs WHERE id = ?"
    ))
    .bind(id)
    .fetch_optional(pool)
    .await
}

/// Newest first, strictly older than `before_seq`.
pub async fn list(
    pool: &SqlitePool,
    status: Option<JobStatus>,
    before_seq: Option<i64>,
    limit: i64,
) -> sqlx::Result<Vec<JobRow>> {
    sqlx::query_as(concat!(
        "SELECT ",
        job_columns!(),
        " FROM jobs WHERE (?1 IS NULL OR status = ?1) AND (?2 IS NULL OR seq < ?2) \
         ORDER BY seq DESC LIMIT ?3"
    ))
    .bind(status)
    .bind(before_seq)
    .bind(limit)
    .fetch_all(pool)
    .await
}

/// Takes the oldest queued job (or one whose lease ran out) for `owner`, atomically.
pub async fn claim(pool: &SqlitePool, owner: &str, lease_ms: i64) -> sqlx::Result<Option<JobRow>> {
    let now = now_ms();
    sqlx::query_as(concat!(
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
    .fetch_optional(pool)
    .await
}

/// Records progress and extends the lease; false if the lease is no longer ours.
pub async fn heartbeat(
    pool: &SqlitePool,
    id: &str,
    owner: &str,
    progress: f64,
    lease_ms: i64,
) -> sqlx::Result<bool> {
    let result = sqlx::query(
        "UPDATE jobs SET progress = ?, lease_expires_ms = ? \
         WHERE id = ? AND lease_owner = ? AND status = 'running'",
    )
    .bind(progress)
    .bind(now_ms() + lease_ms)
    .bind(id)
    .bind(owner)
    .execute(pool)
    .await?;
    Ok(result.rows_affected() == 1)
}

/// What a run ends with: its results as JSON text and its trace as blocks, or its error.
pub enum Finish {
    Transient {
        metrics: String,
        verdicts: String,
        disturbances: String,
        chunks: Vec<EncodedChunk>,
    },
    Characteristic {
        characteristic: String,
    },
    Failed {
        error: String,
    },
}

/// Writes a run's results (trace blocks included) in one transaction, only if `owner`
/// still holds the lease: a zombie attempt writes nothing. False if the lease was lost.
pub async fn finish(
    pool: &SqlitePool,
    id: &str,
    owner: &str,
    duration_s: f64,
    outcome: &Finish,
) -> sqlx::Result<bool> {
    let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
    let (status, metrics, verdicts, disturbances, characteristic, error) = match outcome {
        Finish::Transient {
            metrics,
            verdicts,
            disturbances,
            ..
        } => (
            "succeeded",
            Some(metrics.as_str()),
            Some(verdicts.as_str()),
            Some(disturbances.as_str()),
            None,
            None,
        ),
        Finish::Characteristic { characteristic } => (
            "succeeded",
            None,
            None,
            None,
            Some(characteristic.as_str()),
            None,
        ),
        Finish::Failed { error } => ("failed", None, None, None, None, Some(error.as_str())),
    };
    let updated = sqlx::query(
        "UPDATE jobs SET status = ?, metrics = ?, verdicts = ?, disturbances = ?, \
         characteristic = ?, error = ?, duration_s = ?, \
         progress = CASE WHEN ? = 'succeeded' THEN 1 ELSE progress END, \
         finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), \
         lease_owner = NULL, lease_expires_ms = NULL \
         WHERE id = ? AND lease_owner = ? AND status = 'running'",
    )
    .bind(status)
    .bind(metrics)
    .bind(verdicts)
    .bind(disturbances)
    .bind(characteristic)
    .bind(error)
    .bind(duration_s)
    .bind(status)
    .bind(id)
    .bind(owner)
    .execute(&mut *tx)
    .await?;
    if updated.rows_affected() != 1 {
        return Ok(false);
    }
    if let Finish::Transient { chunks, .. } = outcome {
        for (index, chunk) in chunks.iter().enumerate() {
            sqlx::query(
                "INSERT INTO trace_blocks (job_id, block, first_s, last_s, samples, data) \
                 VALUES (?, ?, ?, ?, ?, ?)",
            )
            .bind(id)
            .bind(index as i64)
            .bind(chunk.first_s)
            .bind(chunk.last_s)
            .bind(chunk.samples as i64)
            .bind(&chunk.data)
            .execute(&mut *tx)
            .await?;
        }
    }
    tx.commit().await?;
    Ok(true)
}

/// Puts an interrupted run back in the queue (shutdown); false if the lease was lost.
pub async fn requeue(pool: &SqlitePool, id: &str, owner: &str) -> sqlx::Result<bool> {
    let result = sqlx::query(
        "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL, \
         lease_owner = NULL, lease_expires_ms = NULL \
         WHERE id = ? AND lease_owner = ? AND status = 'running'",
    )
    .bind(id)
    .bind(owner)
    .execute(pool)
    .await?;
    Ok(result.rows_affected() == 1)
}

/// On start: runs that a killed process left behind go back to the queue. One server
/// owns a database file, so any `running` row at start-up belongs to a dead process.
pub async fn requeue_all_running(pool: &SqlitePool) -> sqlx::Result<u64> {
    let result = sqlx::query(
        "UPDATE jobs SET status = 'queued', progress = 0, started_at = NULL, \
         lease_owner = NULL, lease_expires_ms = NULL WHERE status = 'running'",
    )
    .execute(pool)
    .await?;
    Ok(result.rows_affected())
}

/// Cancels a queued or running job (a running one loses its lease, so its worker can
/// write nothing more). `None` if there is no such job; the row as it is afterwards.
pub async fn cancel(pool: &SqlitePool, id: &str) -> sqlx::Result<Option<JobRow>> {
    sqlx::query(
        "UPDATE jobs SET status = 'cancelled', lease_owner = NULL, lease_expires_ms = NULL, \
         finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') \
         WHERE id = ? AND status IN ('queued', 'running')",
    )
    .bind(id)
    .execute(pool)
    .await?;
    get(pool, id).await
}

/// Deletes a job and (by cascade) its trace; false if there was none.
pub async fn delete(pool: &SqlitePool, id: &str) -> sqlx::Result<bool> {
    let result = sqlx::query("DELETE FROM jobs WHERE id = ?")
        .bind(id)
        .execute(pool)
        .await?;
    Ok(result.rows_affected() == 1)
}

/// Jobs per status, for `/metrics`.
pub async fn count_by_status(pool: &SqlitePool) -> sqlx::Result<Vec<(JobStatus, i64)>> {
    sqlx::query_as("SELECT status, count(*) FROM jobs GROUP BY status")
        .fetch_all(pool)
        .await
}

pub async fn characteristic(pool: &SqlitePool, id: &str) -> sqlx::Result<Option<String>> {
    sqlx::query_scalar("SELECT characteristic FROM jobs WHERE id = ?")
        .bind(id)
        .fetch_optional(pool)
        .await
        .map(Option::flatten)
}

/// One stored trace block: its index and contents.
#[derive(sqlx::FromRow)]
pub struct ChunkRow {
    pub block: i64,
    pub samples: i64,
    pub data: Vec<u8>,
}

/// The indices of the trace blocks that overlap `[from_s, to_s]`, in order.
pub async fn chunk_indices(
    pool: &SqlitePool,
    id: &str,
    from_s: f64,
    to_s: f64,
) -> sqlx::Result<Vec<i64>> {
    sqlx::query_scalar(
        "SELECT block FROM trace_blocks WHERE job_id = ? AND last_s >= ? AND first_s <= ? \
         ORDER BY block",
    )
    .bind(id)
    .bind(from_s)
    .bind(to_s)
    .fetch_all(pool)
    .await
}

/// The trace blocks that overlap `[from_s, to_s]`, in order, in one read.
pub async fn chunks_within(
    pool: &SqlitePool,
    id: &str,
    from_s: f64,
    to_s: f64,
) -> sqlx::Result<Vec<ChunkRow>> {
    sqlx::query_as(
        "SELECT block, samples, data FROM trace_blocks \
         WHERE job_id = ? AND last_s >= ? AND first_s <= ? ORDER BY block",
    )
    .bind(id)
    .bind(from_s)
    .bind(to_s)
    .fetch_all(pool)
    .await
}

pub async fn chunk(pool: &SqlitePool, id: &str, index: i64) -> sqlx::Result<Option<ChunkRow>> {
    sqlx::query_as("SELECT block, samples, data FROM trace_blocks WHERE job_id = ? AND block = ?")
        .bind(id)
        .bind(index)
        .fetch_optional(pool)
        .await
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trace::TraceBlocks;

    async fn database() -> SqlitePool {
        let pool = sqlx::sqlite::SqlitePoolOptions::new()
            .max_connections(1)
            .connect("sqlite::memory:")
            .await
            .unwrap();
        sqlx::migrate!("../migrations").run(&pool).await.unwrap();
        pool
    }

    fn trace() -> Vec<EncodedChunk> {
        let mut blocks = TraceBlocks::default();
        for i in 0..10 {
            blocks.push(&[f64::from(i); sim_core::CHANNEL_COUNT]);
        }
        blocks.finish()
    }

    async fn finish_transient(pool: &SqlitePool, owner: &str) -> bool {
        let outcome = Finish::Transient {
            metrics: "{}".to_string(),
            verdicts: "[]".to_string(),
            disturbances: "[]".to_string(),
            chunks: trace(),
        };
        finish(pool, "job-1", owner, 1.0, &outcome).await.unwrap()
    }

    #[tokio::test]
    async fn an_attempt_that_lost_its_lease_writes_nothing() {
        let pool = database().await;
        let job = NewJob {
            id: "job-1",
            analysis: "transient",
            label: None,
            scenario: "{}",
            scenario_id: None,
            scenario_version: None,
            idempotency_key: None,
        };
        assert!(matches!(
            insert(&pool, job, 10).await.unwrap(),
            Insert::Created(_)
        ));
        // The first attempt's lease has already run out when the second claims the job.
        let first = claim(&pool, "zombie", -1).await.unwrap().unwrap();
        let second = claim(&pool, "live", 60_000).await.unwrap().unwrap();
        assert_eq!((first.attempts, second.attempts), (1, 2));
        assert!(
            !heartbeat(&pool, "job-1", "zombie", 0.5, 60_000)
                .await
                .unwrap()
        );

        assert!(
            !finish_transient(&pool, "zombie").await,
            "the zombie writes nothing"
        );
        assert!(finish_transient(&pool, "live").await);
        assert!(
            !finish_transient(&pool, "live").await,
            "a job has one result"
        );
        let blocks: i64 = sqlx::query_scalar("SELECT count(*) FROM trace_blocks")
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(blocks, 1);
        let row = get(&pool, "job-1").await.unwrap().unwrap();
        assert_eq!((row.status, row.attempts), (JobStatus::Succeeded, 2));
    }
}
