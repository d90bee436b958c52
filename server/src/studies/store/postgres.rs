//! The PostgreSQL implementation.

use sqlx::PgPool;

use super::*;
use crate::db::{PgDatabase, PgRoom};

#[derive(Debug, Clone)]
#[allow(dead_code)] // until its SQL is written (issue 16)
pub struct StudyStore {
    pool: PgPool,
    room: PgRoom,
}

impl StudyStore {
    pub fn new(database: &PgDatabase) -> StudyStore {
        StudyStore {
            pool: database.pool.clone(),
            room: database.room.clone(),
        }
    }

    pub async fn insert(&self, study: NewStudy<'_>, members: &[String]) -> StoreResult<StudyRow> {
        let _ = (study, members);
        todo!("PostgreSQL: StudyStore::insert")
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<StudyRow>> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::get")
    }

    pub async fn list(&self, before_seq: Option<i64>, fetch: i64) -> StoreResult<Vec<StudyRow>> {
        let _ = (before_seq, fetch);
        todo!("PostgreSQL: StudyStore::list")
    }

    pub async fn counts(&self, id: &str) -> StoreResult<Counts> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::counts")
    }

    pub async fn verdict_tally(&self, id: &str) -> StoreResult<BTreeMap<String, PassFail>> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::verdict_tally")
    }

    pub async fn extremes(&self, id: &str) -> StoreResult<BTreeMap<String, Extreme>> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::extremes")
    }

    pub async fn members(&self, id: &str, query: &MemberQuery) -> StoreResult<Vec<MemberRow>> {
        let _ = (id, query);
        todo!("PostgreSQL: StudyStore::members")
    }

    pub async fn members_from(
        &self,
        id: &str,
        from_idx: i64,
        limit: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        let _ = (id, from_idx, limit);
        todo!("PostgreSQL: StudyStore::members_from")
    }

    pub async fn member(&self, id: &str, idx: i64) -> StoreResult<Option<MemberRow>> {
        let _ = (id, idx);
        todo!("PostgreSQL: StudyStore::member")
    }

    pub async fn link_job(&self, id: &str, idx: i64, job_id: &str) -> StoreResult<bool> {
        let _ = (id, idx, job_id);
        todo!("PostgreSQL: StudyStore::link_job")
    }

    pub async fn finished(&self, id: &str) -> StoreResult<Vec<MemberRow>> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::finished")
    }

    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        most: i64,
        share: i64,
    ) -> StoreResult<Vec<MemberRow>> {
        let _ = (owner, lease_ms, most, share);
        todo!("PostgreSQL: StudyStore::claim")
    }

    pub async fn settle(
        &self,
        study_id: &str,
        owner: &str,
        finished: &[(i64, FinishedMember<'_>)],
        leases: Leases<'_>,
    ) -> StoreResult<Settled> {
        let _ = (study_id, owner, finished, leases);
        todo!("PostgreSQL: StudyStore::settle")
    }

    pub async fn unfinished(&self, id: &str) -> StoreResult<bool> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::unfinished")
    }

    pub async fn last_round(&self, id: &str) -> StoreResult<i64> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::last_round")
    }

    pub async fn add_round(
        &self,
        id: &str,
        round: i64,
        finished: usize,
        members: &[String],
    ) -> StoreResult<bool> {
        let _ = (id, round, finished, members);
        todo!("PostgreSQL: StudyStore::add_round")
    }

    pub async fn complete(&self, id: &str, boundary: Option<&str>) -> StoreResult<bool> {
        let _ = (id, boundary);
        todo!("PostgreSQL: StudyStore::complete")
    }

    pub async fn cancel(&self, id: &str) -> StoreResult<bool> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::cancel")
    }

    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        let _ = (id,);
        todo!("PostgreSQL: StudyStore::delete")
    }

    pub async fn recover_running(&self, max_crashes: i64, error: &str) -> StoreResult<(u64, u64)> {
        let _ = (max_crashes, error);
        todo!("PostgreSQL: StudyStore::recover_running")
    }

    pub async fn stalled(&self) -> StoreResult<Vec<String>> {
        todo!("PostgreSQL: StudyStore::stalled")
    }
}
