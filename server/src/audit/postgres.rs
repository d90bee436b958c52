//! The PostgreSQL implementation. `seq` is an identity column: nodes appending at once
//! each draw their own number, and the table's triggers refuse UPDATE and DELETE.

use sqlx::PgPool;

use super::*;
use crate::db::PgDatabase;

#[derive(Debug, Clone)]
pub struct Audit {
    pool: PgPool,
}

impl Audit {
    pub fn new(database: &PgDatabase) -> Audit {
        Audit {
            pool: database.pool.clone(),
        }
    }

    /// Appends what `actor` did to `object`.
    pub async fn record(
        &self,
        actor: &Principal,
        action: &str,
        object: Option<&str>,
        detail: Option<&str>,
    ) -> StoreResult<()> {
        self.record_as(&actor.user, &actor.address, action, object, detail)
            .await
    }

    /// Appends an entry for a user who is not (yet) a principal: a failed login.
    pub async fn record_as(
        &self,
        actor: &str,
        address: &str,
        action: &str,
        object: Option<&str>,
        detail: Option<&str>,
    ) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO audit (actor, action, object, address, detail) \
             VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(actor)
        .bind(action)
        .bind(object)
        .bind(address)
        .bind(detail)
        .execute(&self.pool)
        .await?;
        tracing::info!(actor, action, object, "audit");
        Ok(())
    }

    /// A page of entries, newest first, and the next page's cursor.
    pub async fn list(&self, page: PageRequest) -> StoreResult<(Vec<AuditEntry>, Option<String>)> {
        let mut rows: Vec<AuditEntry> = sqlx::query_as(
            "SELECT seq, at, actor, action, object, address, detail FROM audit \
             WHERE ($1::bigint IS NULL OR seq < $1) ORDER BY seq DESC LIMIT $2",
        )
        .bind(page.cursor)
        .bind(page.fetch())
        .fetch_all(&self.pool)
        .await?;
        let next_cursor = page.next_cursor(&mut rows, |row| row.seq);
        Ok((rows, next_cursor))
    }
}
