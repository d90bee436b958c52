//! The PostgreSQL implementation.

use sqlx::PgPool;

use super::*;
use crate::db::{PgDatabase, PgRoom};

#[derive(Debug, Clone)]
#[allow(dead_code)] // until its SQL is written (issue 16)
pub struct TraceStore {
    pool: PgPool,
    room: PgRoom,
}

impl TraceStore {
    pub fn new(database: &PgDatabase) -> TraceStore {
        TraceStore {
            pool: database.pool.clone(),
            room: database.room.clone(),
        }
    }

    pub async fn block_indices(
        &self,
        job_id: &str,
        from_s: f64,
        to_s: f64,
    ) -> StoreResult<Vec<i64>> {
        let _ = (job_id, from_s, to_s);
        todo!("PostgreSQL: TraceStore::block_indices")
    }

    pub async fn blocks_within(
        &self,
        job_id: &str,
        from_s: f64,
        to_s: f64,
    ) -> StoreResult<Vec<Block>> {
        let _ = (job_id, from_s, to_s);
        todo!("PostgreSQL: TraceStore::blocks_within")
    }

    pub async fn block(&self, job_id: &str, index: i64) -> StoreResult<Option<Block>> {
        let _ = (job_id, index);
        todo!("PostgreSQL: TraceStore::block")
    }
}
