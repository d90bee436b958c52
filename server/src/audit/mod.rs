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
