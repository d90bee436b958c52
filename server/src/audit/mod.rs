//! The audit log: who changed what, when, from where. Append-only: the table's triggers
//! refuse every UPDATE and DELETE, and nothing here offers either.

use serde::{Deserialize, Serialize};
use sim_core::{Checker, FieldError};
use sqlx::SqlitePool;
use utoipa::{IntoParams, ToSchema};

use crate::accounts::Principal;
use crate::db::{Database, StoreResult};
use crate::pagination::PageRequest;

const DEFAULT_PAGE: i64 = 50;
const MAX_PAGE: i64 = 500;

/// One entry.
#[derive(Debug, Clone, Serialize, sqlx::FromRow, ToSchema)]
pub struct AuditEntry {
    pub seq: i64,
    /// RFC 3339 UTC.
    pub at: String,
    /// The user who acted.
    pub actor: String,
    /// What was done, e.g. `scenario.update`.
    pub action: String,
    /// What it was done to, e.g. a scenario id.
    pub object: Option<String>,
    /// The client's address.
    pub address: Option<String>,
    pub detail: Option<String>,
}

/// A page of entries, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct AuditPage {
    pub items: Vec<AuditEntry>,
    pub next_cursor: Option<String>,
}

/// `GET /api/v1/audit`, as sent.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct AuditQuery {
    /// Page size, 1 to 500 (default 50).
    #[param(value_type = Option<i64>, minimum = 1, maximum = 500)]
    limit: Option<String>,
    /// The `next_cursor` of the previous page.
    #[param(pattern = r"^-?[0-9]{1,18}$")]
    cursor: Option<String>,
}

impl AuditQuery {
    pub fn parse(&self) -> Result<PageRequest, Vec<FieldError>> {
        let mut c = Checker::new();
        let page = PageRequest::parse(
            self.limit.as_deref(),
            self.cursor.as_deref(),
            DEFAULT_PAGE,
            MAX_PAGE,
            &mut c,
        );
        c.into_result(page)
    }
}

#[derive(Debug, Clone)]
pub struct Audit {
    /// Writes, and reads inside a write transaction.
    writer: SqlitePool,
    /// Plain reads.
    reader: SqlitePool,
}

impl Audit {
    pub fn new(database: &Database) -> Audit {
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
