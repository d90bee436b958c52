//! The SQLite implementation.

use crate::accounts::Principal;
use crate::db::{SqliteDatabase, StoreResult};
use crate::pagination::PageRequest;
use sqlx::SqlitePool;

use super::*;

#[derive(Debug, Clone)]
pub struct Audit {
    /// Writes, and reads inside a write transaction.
    writer: SqlitePool,
    /// Plain reads.
    reader: SqlitePool,
}

impl Audit {
    pub fn new(database: &SqliteDatabase) -> Audit {
        Audit {
            writer: database.writer.clone(),
            reader: database.reader.clone(),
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
            "INSERT INTO audit (actor, action, object, address, detail) VALUES (?, ?, ?, ?, ?)",
        )
        .bind(actor)
        .bind(action)
        .bind(object)
        .bind(address)
        .bind(detail)
        .execute(&self.writer)
        .await?;
        tracing::info!(actor, action, object, "audit");
        Ok(())
    }

    /// A page of entries, newest first, and the next page's cursor.
    pub async fn list(&self, page: PageRequest) -> StoreResult<(Vec<AuditEntry>, Option<String>)> {
        let mut rows: Vec<AuditEntry> = sqlx::query_as(
            "SELECT seq, at, actor, action, object, address, detail FROM audit \
             WHERE (?1 IS NULL OR seq < ?1) ORDER BY seq DESC LIMIT ?2",
        )
        .bind(page.cursor)
        .bind(page.fetch())
        .fetch_all(&self.reader)
        .await?;
        let next_cursor = page.next_cursor(&mut rows, |row| row.seq);
        Ok((rows, next_cursor))
    }
}
