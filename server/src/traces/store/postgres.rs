//! The PostgreSQL implementation: one `bytea` row per block, as on SQLite.

use sqlx::{PgConnection, PgPool};

use super::*;
use crate::db::PgDatabase;

#[derive(Debug, Clone)]
pub struct TraceStore {
    /// Only reads: the blocks are written in the job store's transaction.
    pool: PgPool,
}

/// Writes job `job_id`'s trace in the caller's transaction, every block in one statement
/// (one round trip to the server, however many blocks).
pub async fn insert_blocks(
    connection: &mut PgConnection,
    job_id: &str,
    blocks: &[TraceBlock],
) -> sqlx::Result<()> {
    if blocks.is_empty() {
        return Ok(());
    }
    let indices: Vec<i64> = (0..blocks.len() as i64).collect();
    let first_s: Vec<f64> = blocks.iter().map(|block| block.first_s).collect();
    let last_s: Vec<f64> = blocks.iter().map(|block| block.last_s).collect();
    let samples: Vec<i64> = blocks.iter().map(|block| block.samples as i64).collect();
    let encodings: Vec<i64> = blocks.iter().map(|block| block.encoding as i64).collect();
    let data: Vec<&[u8]> = blocks.iter().map(|block| block.data.as_slice()).collect();
    sqlx::query(
        "INSERT INTO trace_blocks (job_id, block, first_s, last_s, samples, encoding, data) \
         SELECT $1, * FROM UNNEST($2::bigint[], $3::float8[], $4::float8[], $5::bigint[], \
                                  $6::bigint[], $7::bytea[])",
    )
    .bind(job_id)
    .bind(indices)
    .bind(first_s)
    .bind(last_s)
    .bind(samples)
    .bind(encodings)
    .bind(data)
    .execute(&mut *connection)
    .await?;
    Ok(())
}

impl TraceStore {
    pub fn new(database: &PgDatabase) -> TraceStore {
        TraceStore {
            pool: database.pool.clone(),
        }
    }

    /// The indices of job `job_id`'s blocks that overlap `[from_s, to_s]`, in order.
    pub async fn block_indices(
        &self,
        job_id: &str,
        from_s: f64,
        to_s: f64,
    ) -> StoreResult<Vec<i64>> {
        Ok(sqlx::query_scalar(
            "SELECT block FROM trace_blocks WHERE job_id = $1 AND last_s >= $2 AND first_s <= $3 \
             ORDER BY block",
        )
        .bind(job_id)
        .bind(from_s)
        .bind(to_s)
        .fetch_all(&self.pool)
        .await?)
    }

    /// The blocks that overlap `[from_s, to_s]`, in order, in one read.
    pub async fn blocks_within(
        &self,
        job_id: &str,
        from_s: f64,
        to_s: f64,
    ) -> StoreResult<Vec<Block>> {
        let rows: Vec<BlockRow> = sqlx::query_as(
            "SELECT block, samples, encoding, data FROM trace_blocks \
             WHERE job_id = $1 AND last_s >= $2 AND first_s <= $3 ORDER BY block",
        )
        .bind(job_id)
        .bind(from_s)
        .bind(to_s)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter().map(|row| row.decode(job_id)).collect()
    }

    /// Block `index` of job `job_id`'s trace, `None` if it is gone (the job was deleted).
    pub async fn block(&self, job_id: &str, index: i64) -> StoreResult<Option<Block>> {
        let row: Option<BlockRow> = sqlx::query_as(
            "SELECT block, samples, encoding, data FROM trace_blocks \
             WHERE job_id = $1 AND block = $2",
        )
        .bind(job_id)
        .bind(index)
        .fetch_optional(&self.pool)
        .await?;
        row.map(|row| row.decode(job_id)).transpose()
    }
}
