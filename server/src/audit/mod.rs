//! The audit log: who changed what, when, from where. Append-only: the table's triggers
//! refuse every UPDATE and DELETE, and nothing here offers either.

use crate::accounts::Principal;
use crate::db::{Backend, on_backend};
use crate::db::{Database, StoreResult};
use crate::pagination::PageRequest;
use serde::{Deserialize, Serialize};
use sim_core::{Checker, FieldError};
use utoipa::{IntoParams, ToSchema};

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

pub(crate) mod postgres;
pub(crate) mod sqlite;

#[derive(Debug, Clone)]
pub struct Audit(Backend<sqlite::Audit, postgres::Audit>);

impl Audit {
    pub fn new(database: &Database) -> Audit {
        Audit(database.map(sqlite::Audit::new, postgres::Audit::new))
    }

    /// Appends what `actor` did to `object`.
    pub async fn record(
        &self,
        actor: &Principal,
        action: &str,
        object: Option<&str>,
        detail: Option<&str>,
    ) -> StoreResult<()> {
        on_backend!(&self.0, store => store.record(actor, action, object, detail).await)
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
        on_backend!(&self.0, store => store.record_as(actor, address, action, object, detail).await)
    }

    /// A page of entries, newest first, and the next page's cursor.
    pub async fn list(&self, page: PageRequest) -> StoreResult<(Vec<AuditEntry>, Option<String>)> {
        on_backend!(&self.0, store => store.list(page).await)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accounts::Role;
    use crate::db::testing;

    async fn execute(database: &Database, sql: &'static str) -> sqlx::Result<()> {
        match database {
            Backend::Sqlite(db) => sqlx::query(sql).execute(&db.writer).await.map(drop),
            Backend::Postgres(db) => sqlx::query(sql).execute(&db.pool).await.map(drop),
        }
    }

    #[tokio::test]
    async fn entries_are_appended_for_good_and_paged_newest_first() {
        for database in testing::databases("audit").await {
            let audit = Audit::new(&database);
            let ada = Principal::system("ada", Role::Admin);
            for i in 0..5 {
                let object = format!("s{i}");
                audit
                    .record(&ada, "scenario.update", Some(&object), None)
                    .await
                    .unwrap();
            }
            audit
                .record_as("eve", "10.0.0.9", "login.fail", None, Some("bad password"))
                .await
                .unwrap();

            let first = PageRequest {
                limit: 4,
                cursor: None,
            };
            let (page, cursor) = audit.list(first).await.unwrap();
            let last = &page[0];
            assert_eq!(
                (
                    last.actor.as_str(),
                    last.action.as_str(),
                    last.object.as_deref()
                ),
                ("eve", "login.fail", None)
            );
            assert_eq!(
                (last.address.as_deref(), last.detail.as_deref()),
                (Some("10.0.0.9"), Some("bad password"))
            );
            assert!(last.at.ends_with('Z') && last.at.len() == "2026-01-01T00:00:00.000Z".len());
            let objects: Vec<_> = page[1..].iter().map(|e| e.object.as_deref()).collect();
            assert_eq!(objects, [Some("s4"), Some("s3"), Some("s2")]);
            assert_eq!(page[1].address.as_deref(), Some(ada.address.as_str()));

            let cursor = cursor.expect("a next page").parse().unwrap();
            let next = PageRequest {
                limit: 4,
                cursor: Some(cursor),
            };
            let (rest, end) = audit.list(next).await.unwrap();
            let objects: Vec<_> = rest.iter().map(|e| e.object.as_deref()).collect();
            assert_eq!((objects, end), (vec![Some("s1"), Some("s0")], None));

            assert!(
                execute(&database, "UPDATE audit SET actor = 'x'")
                    .await
                    .is_err()
            );
            assert!(execute(&database, "DELETE FROM audit").await.is_err());
        }
    }
}
