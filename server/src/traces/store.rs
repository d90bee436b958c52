//! The SQL of the `trace_blocks` table. Blocks are written with their job's result, in
//! the job store's transaction ([`insert_blocks`]), and only ever read here afterwards.

use sqlx::{SqliteConnection, SqlitePool};

use super::codec::{Block, Encoding, TraceBlock};
use crate::db::{Database, StoreError, StoreResult};

#[derive(Debug, Clone)]
pub struct TraceStore {
    /// Only reads: the blocks are written in the job store's transaction.
    reader: SqlitePool,
}

/// One stored block as read.
#[derive(sqlx::FromRow)]
struct BlockRow {
    block: i64,
    samples: i64,
    encoding: i64,
    data: Vec<u8>,
}

impl BlockRow {
    fn decode(self, job_id: &str) -> StoreResult<Block> {
        Encoding::from_code(self.encoding)
            .and_then(|encoding| Block::new(self.samples as usize, encoding, self.data))
            .ok_or_else(|| {
                StoreError::Corrupt(format!("trace block {} of job {job_id}", self.block))
            })
    }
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
    pub fn new(database: &Database) -> TraceStore {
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

#[cfg(test)]
mod tests {
    use sim_core::CHANNEL_COUNT;

    use super::*;
    use crate::traces::codec::{BLOCK_SAMPLES, BlockWriter, encode_raw};

    #[tokio::test]
    async fn raw_blocks_of_an_older_database_read_beside_compressed_ones() {
        let dir = tempfile::tempdir().unwrap();
        let database = Database::open(&dir.path().join("t.db"), 1).await.unwrap();
        sqlx::query(
            "INSERT INTO jobs (id, status, analysis, scenario, owner) \
             VALUES ('j', 'succeeded', 'transient', '{}', 'tester')",
        )
        .execute(&database.writer)
        .await
        .unwrap();
        let value = |k: usize, c: usize| (k as f64 * 1e-3).sin() * c as f64 + c as f64;
        let mut writer = BlockWriter::with_step(1e-3);
        for k in 0..BLOCK_SAMPLES + 10 {
            let row = std::array::from_fn(|c| if c == 0 { k as f64 * 1e-3 } else { value(k, c) });
            writer.push(&row);
        }
        let mut blocks = writer.finish();
        // Block 1 as a database before migration 0008 held it: raw, encoding 0 (the
        // column's default, as the migration gives every older row).
        let columns: Vec<Vec<f64>> = (0..CHANNEL_COUNT)
            .map(|c| {
                (BLOCK_SAMPLES..BLOCK_SAMPLES + 10)
                    .map(|k| if c == 0 { k as f64 * 1e-3 } else { value(k, c) })
                    .collect()
            })
            .collect();
        let raw = blocks.pop().unwrap();
        let mut connection = database.writer.acquire().await.unwrap();
        insert_blocks(&mut connection, "j", &blocks).await.unwrap();
        sqlx::query(
            "INSERT INTO trace_blocks (job_id, block, first_s, last_s, samples, data) \
             VALUES ('j', 1, ?, ?, 10, ?)",
        )
        .bind(raw.first_s)
        .bind(raw.last_s)
        .bind(encode_raw(&columns))
        .execute(&mut *connection)
        .await
        .unwrap();
        drop(connection);
        let encodings: Vec<i64> =
            sqlx::query_scalar("SELECT encoding FROM trace_blocks ORDER BY block")
                .fetch_all(&database.reader)
                .await
                .unwrap();
        assert_eq!(encodings, [1, 0]);

        let store = TraceStore::new(&database);
        let read = store.blocks_within("j", 0.0, 1e9).await.unwrap();
        assert_eq!(read.len(), 2);
        for (block, first) in read.iter().zip([0, BLOCK_SAMPLES]) {
            for c in 0..CHANNEL_COUNT {
                for i in [0, block.samples() - 1] {
                    let k = first + i;
                    let expected = if c == 0 { k as f64 * 1e-3 } else { value(k, c) };
                    assert_eq!(block.value(c, i).to_bits(), expected.to_bits());
                }
            }
        }
        // A block whose encoding this build does not know is corrupt, not a panic.
        sqlx::query("UPDATE trace_blocks SET encoding = 7 WHERE block = 1")
            .execute(&database.writer)
            .await
            .unwrap();
        assert!(matches!(
            store.block("j", 1).await,
            Err(StoreError::Corrupt(_))
        ));
    }
}
