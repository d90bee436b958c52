//! The PostgreSQL implementation.

use sqlx::PgPool;

use super::*;
use crate::db::{PgDatabase, PgRoom};

#[derive(Debug, Clone)]
#[allow(dead_code)] // until its SQL is written (issue 16)
pub struct Audit {
    pool: PgPool,
    room: PgRoom,
}

impl Audit {
    pub fn new(database: &PgDatabase) -> Audit {
        Audit {
            pool: database.pool.clone(),
            room: database.room.clone(),
        }
    }

    pub async fn record(
        &self,
        actor: &Principal,
        action: &str,
        object: Option<&str>,
        detail: Option<&str>,
    ) -> StoreResult<()> {
        let _ = (actor, action, object, detail);
        todo!("PostgreSQL: Audit::record")
    }

    pub async fn record_as(
        &self,
        actor: &str,
        address: &str,
        action: &str,
        object: Option<&str>,
        detail: Option<&str>,
    ) -> StoreResult<()> {
        let _ = (actor, address, action, object, detail);
        todo!("PostgreSQL: Audit::record_as")
    }

    pub async fn list(&self, page: PageRequest) -> StoreResult<(Vec<AuditEntry>, Option<String>)> {
        let _ = (page,);
        todo!("PostgreSQL: Audit::list")
    }
}
