//! The PostgreSQL implementation.

use sqlx::PgPool;

use super::*;
use crate::db::{PgDatabase, PgRoom};

#[derive(Debug, Clone)]
#[allow(dead_code)] // until its SQL is written (issue 16)
pub struct ArchiveStore {
    pool: PgPool,
    room: PgRoom,
}

impl ArchiveStore {
    pub fn new(database: &PgDatabase) -> ArchiveStore {
        ArchiveStore {
            pool: database.pool.clone(),
            room: database.room.clone(),
        }
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<ScenarioRow>> {
        let _ = (id,);
        todo!("PostgreSQL: ArchiveStore::get")
    }

    pub async fn version(&self, id: &str, version: i64) -> StoreResult<Option<VersionRow>> {
        let _ = (id, version);
        todo!("PostgreSQL: ArchiveStore::version")
    }

    pub async fn versions(&self, id: &str) -> StoreResult<Vec<VersionRow>> {
        let _ = (id,);
        todo!("PostgreSQL: ArchiveStore::versions")
    }

    pub async fn list(
        &self,
        reader: Option<&str>,
        kind: Kind,
        text: Option<&str>,
        tag: Option<&str>,
        before_touched: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<ScenarioRow>> {
        let _ = (reader, kind, text, tag, before_touched, limit);
        todo!("PostgreSQL: ArchiveStore::list")
    }

    pub async fn fill_name_keys(&self) -> StoreResult<Vec<(String, String)>> {
        todo!("PostgreSQL: ArchiveStore::fill_name_keys")
    }

    pub async fn create(
        &self,
        id: &str,
        owner: &str,
        kind: Kind,
        versions: &[NewVersion],
    ) -> StoreResult<Write> {
        let _ = (id, owner, kind, versions);
        todo!("PostgreSQL: ArchiveStore::create")
    }

    pub async fn update(
        &self,
        id: &str,
        metadata: &Metadata,
        scenario: &str,
    ) -> StoreResult<Write> {
        let _ = (id, metadata, scenario);
        todo!("PostgreSQL: ArchiveStore::update")
    }

    pub async fn grants(&self, id: &str) -> StoreResult<Vec<Grant>> {
        let _ = (id,);
        todo!("PostgreSQL: ArchiveStore::grants")
    }

    pub async fn set_access(&self, id: &str, access: &Access) -> StoreResult<()> {
        let _ = (id, access);
        todo!("PostgreSQL: ArchiveStore::set_access")
    }

    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        let _ = (id,);
        todo!("PostgreSQL: ArchiveStore::delete")
    }
}
