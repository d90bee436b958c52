//! The SQL of the `trace_blocks` table. Blocks are written with their job's result, in
//! the job store's transaction ([`insert_blocks`]), and only ever read here afterwards.

use super::codec::{Block, Encoding, TraceBlock};
use crate::db::{Backend, on_backend};
use crate::db::{Database, StoreError, StoreResult};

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

pub(crate) mod postgres;
pub(crate) mod sqlite;

#[derive(Debug, Clone)]
pub struct TraceStore(Backend<sqlite::TraceStore, postgres::TraceStore>);

impl TraceStore {
    pub fn new(database: &Database) -> TraceStore {
        TraceStore(database.map(sqlite::TraceStore::new, postgres::TraceStore::new))
    }

    /// The indices of job `job_id`'s blocks that overlap `[from_s, to_s]`, in order.
    pub async fn block_indices(
        &self,
        job_id: &str,
        from_s: f64,
        to_s: f64,
    ) -> StoreResult<Vec<i64>> {
        on_backend!(&self.0, store => store.block_indices(job_id, from_s, to_s).await)
    }

    /// The blocks that overlap `[from_s, to_s]`, in order, in one read.
    pub async fn blocks_within(
        &self,
        job_id: &str,
        from_s: f64,
        to_s: f64,
    ) -> StoreResult<Vec<Block>> {
        on_backend!(&self.0, store => store.blocks_within(job_id, from_s, to_s).await)
    }

    /// Block `index` of job `job_id`'s trace, `None` if it is gone (the job was deleted).
    pub async fn block(&self, job_id: &str, index: i64) -> StoreResult<Option<Block>> {
        on_backend!(&self.0, store => store.block(job_id, index).await)
    }
}

#[cfg(test)]
mod tests {
    use super::sqlite::insert_blocks;
    use crate::db::SqliteDatabase;
    use sim_core::CHANNEL_COUNT;

    use super::*;
    use crate::db::testing;
    use crate::traces::codec::{BLOCK_SAMPLES, BlockWriter, encode_raw};

    /// Writes `blocks` as job `job_id`'s trace, by the backend's own writer.
    async fn write_blocks(database: &Database, job_id: &str, blocks: &[TraceBlock]) {
        match database {
            Backend::Sqlite(db) => {
                let mut connection = db.writer.acquire().await.unwrap();
                insert_blocks(&mut connection, job_id, blocks)
                    .await
                    .unwrap();
            }
            Backend::Postgres(db) => {
                let mut connection = db.pool.acquire().await.unwrap();
                postgres::insert_blocks(&mut connection, job_id, blocks)
                    .await
                    .unwrap();
            }
        }
    }

    /// Runs `sql`, which binds nothing.
    async fn execute(database: &Database, sql: &'static str) {
        match database {
            Backend::Sqlite(db) => sqlx::query(sql).execute(&db.writer).await.map(drop),
            Backend::Postgres(db) => sqlx::query(sql).execute(&db.pool).await.map(drop),
        }
        .unwrap();
    }

    #[tokio::test]
    async fn blocks_read_back_by_time_raw_and_compressed_and_an_unknown_encoding_is_corrupt() {
        for database in testing::databases("blocks_read_back_by_time").await {
            execute(
                &database,
                "INSERT INTO jobs (id, status, analysis, scenario, owner) \
                 VALUES ('j', 'succeeded', 'transient', '{}', 'tester')",
            )
            .await;
            let value = |k: usize, c: usize| (k as f64 * 0.37).cos() * c as f64;
            let row = |k: usize| {
                std::array::from_fn(|c| if c == 0 { k as f64 * 1e-3 } else { value(k, c) })
            };
            let mut writer = BlockWriter::with_step(1e-3);
            for k in 0..2 * BLOCK_SAMPLES {
                writer.push(&row(k));
            }
            let mut blocks = writer.finish();
            assert_eq!(blocks.len(), 2);
            // A third block, raw.
            let columns: Vec<Vec<f64>> = (0..CHANNEL_COUNT)
                .map(|c| {
                    (2 * BLOCK_SAMPLES..2 * BLOCK_SAMPLES + 3)
                        .map(|k| row(k)[c])
                        .collect()
                })
                .collect();
            blocks.push(TraceBlock {
                first_s: columns[0][0],
                last_s: columns[0][2],
                samples: 3,
                encoding: Encoding::Raw,
                data: encode_raw(&columns),
            });
            write_blocks(&database, "j", &blocks).await;

            let store = TraceStore::new(&database);
            let last_s = (2 * BLOCK_SAMPLES + 2) as f64 * 1e-3;
            assert_eq!(
                store.block_indices("j", 0.0, last_s).await.unwrap(),
                [0, 1, 2]
            );
            let second = BLOCK_SAMPLES as f64 * 1e-3;
            assert_eq!(store.block_indices("j", second, second).await.unwrap(), [1]);
            assert!(store.block_indices("j", 1e6, 1e7).await.unwrap().is_empty());
            let read = store.blocks_within("j", second, last_s).await.unwrap();
            assert_eq!(read.len(), 2);
            for (block, first) in read.iter().zip([BLOCK_SAMPLES, 2 * BLOCK_SAMPLES]) {
                for c in 0..CHANNEL_COUNT {
                    for i in [0, block.samples() - 1] {
                        assert_eq!(block.value(c, i).to_bits(), row(first + i)[c].to_bits());
                    }
                }
            }
            assert_eq!(store.block("j", 2).await.unwrap().unwrap().samples(), 3);
            assert!(store.block("j", 3).await.unwrap().is_none());
            execute(
                &database,
                "UPDATE trace_blocks SET encoding = 7 WHERE block = 1",
            )
            .await;
            assert!(matches!(
                store.block("j", 1).await,
                Err(StoreError::Corrupt(_))
            ));
        }
    }

    #[tokio::test]
    async fn raw_blocks_of_an_older_database_read_beside_compressed_ones() {
        let dir = tempfile::tempdir().unwrap();
        let database = Backend::Sqlite(
            SqliteDatabase::open(&dir.path().join("t.db"), 1)
                .await
                .unwrap(),
        );
        sqlx::query(
            "INSERT INTO jobs (id, status, analysis, scenario, owner) \
             VALUES ('j', 'succeeded', 'transient', '{}', 'tester')",
        )
        .execute(&database.sqlite().writer)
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
        let mut connection = database.sqlite().writer.acquire().await.unwrap();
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
                .fetch_all(&database.sqlite().reader)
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
            .execute(&database.sqlite().writer)
            .await
            .unwrap();
        assert!(matches!(
            store.block("j", 1).await,
            Err(StoreError::Corrupt(_))
        ));
    }
}
