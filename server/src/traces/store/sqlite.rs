//! The SQLite implementation.

use crate::db::{SqliteDatabase, StoreResult};
use sqlx::{SqliteConnection, SqlitePool};

use super::*;

#[derive(Debug, Clone)]
pub struct TraceStore {
    /// Only reads: the blocks are written in the job store's transaction.
    reader: SqlitePool,
}

/// Writes job `job_id`'s trace in the caller's transaction.
pub async fn insert_blocks(
    connection: &mut SqliteConnection,
    job_id: &str,
    blocks: &[TraceBlock],
) -> sqlx::Result<()> {
    for (index, block) in blocks.iter().enumerate() {
        sqlx::query(
            "INSERT INTO trace_blocks (job_id, block, first_s, last_s, samples, encoding, data) \
             VALUES (?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(job_id)
        .bind(index as i64)
        .bind(block.first_s)
        .bind(block.last_s)
        .bind(block.samples as i64)
        .bind(block.encoding as i64)
        .bind(&block.data)
        .execute(&mut *connection)
        .await?;
    }
    Ok(())
}

impl TraceStore {
    pub fn new(database: &SqliteDatabase) -> TraceStore {
        TraceStore {
            reader: database.reader.clone(),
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
            "SELECT block FROM trace_blocks WHERE job_id = ? AND last_s >= ? AND first_s <= ? \
             ORDER BY block",
        )
        .bind(job_id)
        .bind(from_s)
        .bind(to_s)
        .fetch_all(&self.reader)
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
             WHERE job_id = ? AND last_s >= ? AND first_s <= ? ORDER BY block",
        )
        .bind(job_id)
        .bind(from_s)
        .bind(to_s)
        .fetch_all(&self.reader)
        .await?;
        rows.into_iter().map(|row| row.decode(job_id)).collect()
    }

    /// Block `index` of job `job_id`'s trace, `None` if it is gone (the job was deleted).
    pub async fn block(&self, job_id: &str, index: i64) -> StoreResult<Option<Block>> {
        let row: Option<BlockRow> = sqlx::query_as(
            "SELECT block, samples, encoding, data FROM trace_blocks WHERE job_id = ? AND block = ?",
        )
        .bind(job_id)
        .bind(index)
        .fetch_optional(&self.reader)
        .await?;
        row.map(|row| row.decode(job_id)).transpose()
    }
}
