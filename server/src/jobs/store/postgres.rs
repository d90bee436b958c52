//! The PostgreSQL implementation.

use sqlx::PgPool;

use super::*;
use crate::db::{PgDatabase, PgRoom};

#[derive(Debug, Clone)]
#[allow(dead_code)] // until its SQL is written (issue 16)
pub struct JobStore {
    pool: PgPool,
    room: PgRoom,
}

impl JobStore {
    pub fn new(database: &PgDatabase) -> JobStore {
        JobStore {
            pool: database.pool.clone(),
            room: database.room.clone(),
        }
    }

    pub async fn insert(&self, job: NewJob<'_>, caps: QueueCaps) -> StoreResult<Insert> {
        let _ = (job, caps);
        todo!("PostgreSQL: JobStore::insert")
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<JobRow>> {
        let _ = (id,);
        todo!("PostgreSQL: JobStore::get")
    }

    pub async fn list(
        &self,
        status: Option<JobStatus>,
        before_seq: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<JobSummaryRow>> {
        let _ = (status, before_seq, limit);
        todo!("PostgreSQL: JobStore::list")
    }

    pub async fn claim(&self, owner: &str, lease_ms: i64) -> StoreResult<Option<JobRow>> {
        let _ = (owner, lease_ms);
        todo!("PostgreSQL: JobStore::claim")
    }

    pub async fn heartbeat(
        &self,
        id: &str,
        owner: &str,
        progress: f64,
        lease_ms: i64,
    ) -> StoreResult<bool> {
        let _ = (id, owner, progress, lease_ms);
        todo!("PostgreSQL: JobStore::heartbeat")
    }

    pub async fn finish(
        &self,
        id: &str,
        owner: &str,
        duration_s: f64,
        ended: Result<(&Results, &Receipt), (&str, &Receipt)>,
    ) -> StoreResult<bool> {
        let _ = (id, owner, duration_s, ended);
        todo!("PostgreSQL: JobStore::finish")
    }

    pub async fn requeue(&self, id: &str, owner: &str) -> StoreResult<bool> {
        let _ = (id, owner);
        todo!("PostgreSQL: JobStore::requeue")
    }

    pub async fn recover_running(&self, max_crashes: i64, error: &str) -> StoreResult<Recovered> {
        let _ = (max_crashes, error);
        todo!("PostgreSQL: JobStore::recover_running")
    }

    pub async fn cancel(&self, id: &str) -> StoreResult<Option<JobRow>> {
        let _ = (id,);
        todo!("PostgreSQL: JobStore::cancel")
    }

    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        let _ = (id,);
        todo!("PostgreSQL: JobStore::delete")
    }

    pub async fn set_pinned(&self, id: &str, pinned: bool) -> StoreResult<Option<JobRow>> {
        let _ = (id, pinned);
        todo!("PostgreSQL: JobStore::set_pinned")
    }

    pub async fn drop_traces_older_than(&self, days: u32) -> StoreResult<Vec<String>> {
        let _ = (days,);
        todo!("PostgreSQL: JobStore::drop_traces_older_than")
    }

    pub async fn count_by_status(&self) -> StoreResult<Vec<(JobStatus, i64)>> {
        todo!("PostgreSQL: JobStore::count_by_status")
    }

    pub async fn characteristic(&self, id: &str) -> StoreResult<Option<String>> {
        let _ = (id,);
        todo!("PostgreSQL: JobStore::characteristic")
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
