//! The SQL of the archive. Every write is one `BEGIN IMMEDIATE` transaction that checks
//! the name and writes the scenario row and its version rows together; version rows are
//! only ever inserted.

use super::model::{Access, Grant, Kind, Metadata, NewVersion, ScenarioRow, VersionRow};
use crate::db::{Backend, on_backend};
use crate::db::{Database, StoreResult};

/// The columns of [`ScenarioRow`] and [`VersionRow`] (macros so that `concat!` can build
/// static SQL from them).
macro_rules! scenario_columns {
    () => {
        "id, name, description, tags, author, created_at, updated_at, latest_version, touched, \
         owner, visibility, kind"
    };
}

macro_rules! version_columns {
    () => {
        "scenario_id, version, name, description, tags, author, created_at, scenario, \
         original_author, original_created_at"
    };
}

pub enum Write {
    Done {
        latest: VersionRow,
    },
    /// Another scenario has this name, or one that looks like it, already.
    NameTaken {
        other: String,
        other_name: String,
    },
    NotFound,
    /// A `PUT` that changed nothing: no new version.
    Unchanged {
        latest: VersionRow,
    },
}

/// `%`, `_` and the escape character itself match literally.
fn escape_like(text: &str) -> String {
    text.replace('\\', "\\\\")
        .replace('%', "\\%")
        .replace('_', "\\_")
}

pub(crate) mod postgres;
pub(crate) mod sqlite;

#[derive(Debug, Clone)]
pub struct ArchiveStore(Backend<sqlite::ArchiveStore, postgres::ArchiveStore>);

impl ArchiveStore {
    pub fn new(database: &Database) -> ArchiveStore {
        ArchiveStore(database.map(sqlite::ArchiveStore::new, postgres::ArchiveStore::new))
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<ScenarioRow>> {
        on_backend!(&self.0, store => store.get(id).await)
    }

    pub async fn version(&self, id: &str, version: i64) -> StoreResult<Option<VersionRow>> {
        on_backend!(&self.0, store => store.version(id, version).await)
    }

    /// The whole history of scenario `id`, newest first.
    pub async fn versions(&self, id: &str) -> StoreResult<Vec<VersionRow>> {
        on_backend!(&self.0, store => store.versions(id).await)
    }

    /// Most recently changed first, strictly before `before_touched`; `text` is searched in
    /// name and description (case-insensitive substring), `tag` must be one of the tags;
    /// only what `reader` may read (`None`: everything, for an admin).
    pub async fn list(
        &self,
        reader: Option<&str>,
        kind: Kind,
        text: Option<&str>,
        tag: Option<&str>,
        before_touched: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<ScenarioRow>> {
        on_backend!(&self.0, store => store.list(reader, kind, text, tag, before_touched, limit).await)
    }

    /// Computes the name keys of scenarios written before they existed (migration 0006).
    /// A name that clashes with another's keeps no keys, and is returned with the other's
    /// (the first one filled), so that someone renames one of the two; until then the
    /// old rule (unique ignoring ASCII case) still holds for it.
    pub async fn fill_name_keys(&self) -> StoreResult<Vec<(String, String)>> {
        on_backend!(&self.0, store => store.fill_name_keys().await)
    }

    /// Creates scenario `id` with `versions` (oldest first; one for a new scenario, the whole
    /// history for an import). The scenario row takes its creator and creation time from the
    /// first version and everything else from the last.
    pub async fn create(
        &self,
        id: &str,
        owner: &str,
        kind: Kind,
        versions: &[NewVersion],
    ) -> StoreResult<Write> {
        on_backend!(&self.0, store => store.create(id, owner, kind, versions).await)
    }

    /// Adds a version to scenario `id` unless it would equal the latest one.
    pub async fn update(
        &self,
        id: &str,
        metadata: &Metadata,
        scenario: &str,
    ) -> StoreResult<Write> {
        on_backend!(&self.0, store => store.update(id, metadata, scenario).await)
    }

    /// The users granted access to scenario `id`, by name.
    pub async fn grants(&self, id: &str) -> StoreResult<Vec<Grant>> {
        on_backend!(&self.0, store => store.grants(id).await)
    }

    /// Replaces scenario `id`'s visibility and grants in one transaction.
    pub async fn set_access(&self, id: &str, access: &Access) -> StoreResult<()> {
        on_backend!(&self.0, store => store.set_access(id, access).await)
    }

    /// Deletes scenario `id` and (by cascade) its versions; jobs that ran it stay.
    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.delete(id).await)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::Database;

    #[tokio::test]
    async fn names_archived_before_their_keys_get_them_unless_they_clash() {
        let database = Database::in_memory().await.unwrap();
        // As written before migration 0006: NOCASE (ASCII only) lets both "ÄBC"s in.
        for (touched, (id, name)) in [("a", "ÄBC"), ("b", "äbc"), ("c", "Leaky")]
            .into_iter()
            .enumerate()
        {
            sqlx::query(
                "INSERT INTO scenarios (id, name, description, tags, author, created_at, \
                 updated_at, latest_version, touched) \
                 VALUES (?, ?, '', '[]', 'x', ?, ?, 1, ?)",
            )
            .bind(id)
            .bind(name)
            .bind(format!("2025-01-0{touched}"))
            .bind(format!("2025-01-0{touched}"))
            .bind(touched as i64)
            .execute(&database.sqlite().writer)
            .await
            .unwrap();
        }
        let store = ArchiveStore::new(&database);
        let clashes = store.fill_name_keys().await.unwrap();
        assert_eq!(clashes, [("äbc".to_string(), "ÄBC".to_string())]);
        let keys: Vec<(String, Option<String>)> =
            sqlx::query_as("SELECT id, name_key FROM scenarios ORDER BY id")
                .fetch_all(&database.sqlite().writer)
                .await
                .unwrap();
        let keys: Vec<_> = keys
            .iter()
            .map(|(id, k)| (id.as_str(), k.as_deref()))
            .collect();
        assert_eq!(
            keys,
            [("a", Some("äbc")), ("b", None), ("c", Some("leaky"))]
        );
        // Filling again changes nothing and reports the clash again.
        assert_eq!(store.fill_name_keys().await.unwrap().len(), 1);
    }
}
