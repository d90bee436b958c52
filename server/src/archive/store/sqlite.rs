//! The SQLite implementation.

use crate::db::{Room, SqliteDatabase, StoreResult};
use crate::text::{name_key, name_skeleton};
use sqlx::{Sqlite, SqlitePool, Transaction};

use super::*;

#[derive(Debug, Clone)]
pub struct ArchiveStore {
    /// Writes, and reads inside a write transaction.
    writer: SqlitePool,
    /// Plain reads.
    reader: SqlitePool,
    /// The quota creates and updates are held to (`--max-db-bytes`).
    room: Room,
}

impl ArchiveStore {
    pub fn new(database: &SqliteDatabase) -> ArchiveStore {
        ArchiveStore {
            writer: database.writer.clone(),
            reader: database.reader.clone(),
            room: database.room.clone(),
        }
    }

    pub async fn get(&self, id: &str) -> StoreResult<Option<ScenarioRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            scenario_columns!(),
            " FROM scenarios WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.reader)
        .await?)
    }

    pub async fn version(&self, id: &str, version: i64) -> StoreResult<Option<VersionRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            version_columns!(),
            " FROM scenario_versions WHERE scenario_id = ? AND version = ?"
        ))
        .bind(id)
        .bind(version)
        .fetch_optional(&self.reader)
        .await?)
    }

    /// The whole history of scenario `id`, newest first.
    pub async fn versions(&self, id: &str) -> StoreResult<Vec<VersionRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            version_columns!(),
            " FROM scenario_versions WHERE scenario_id = ? ORDER BY version DESC"
        ))
        .bind(id)
        .fetch_all(&self.reader)
        .await?)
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
        let pattern = text.map(|t| format!("%{}%", escape_like(t)));
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            scenario_columns!(),
            " FROM scenarios WHERE kind = ?6 AND (?1 IS NULL OR name LIKE ?1 ESCAPE '\\' OR description LIKE ?1 ESCAPE '\\') \
             AND (?2 IS NULL OR EXISTS \
                  (SELECT 1 FROM json_each(scenarios.tags) WHERE lower(value) = lower(?2))) \
             AND (?3 IS NULL OR touched < ?3) \
             AND (?5 IS NULL OR visibility = 'team' OR owner = ?5 \
                  OR EXISTS (SELECT 1 FROM scenario_grants g \
                             WHERE g.scenario_id = scenarios.id AND g.user_name = ?5)) \
             ORDER BY touched DESC LIMIT ?4"
        ))
        .bind(pattern)
        .bind(tag)
        .bind(before_touched)
        .bind(limit)
        .bind(reader)
        .bind(kind)
        .fetch_all(&self.reader)
        .await?)
    }

    /// Computes the name keys of scenarios written before they existed (migration 0006).
    /// A name that clashes with another's keeps no keys, and is returned with the other's
    /// (the first one filled), so that someone renames one of the two; until then the
    /// old rule (unique ignoring ASCII case) still holds for it.
    pub async fn fill_name_keys(&self) -> StoreResult<Vec<(String, String)>> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let unfilled: Vec<(String, String)> = sqlx::query_as(
            "SELECT id, name FROM scenarios WHERE name_key IS NULL ORDER BY created_at, id",
        )
        .fetch_all(&mut *tx)
        .await?;
        let mut clashes = Vec::new();
        for (id, name) in unfilled {
            let (key, skeleton) = (name_key(&name), name_skeleton(&name));
            let other: Option<String> = sqlx::query_scalar(
                "SELECT name FROM scenarios WHERE (name_key = ? OR name_skeleton = ?) AND id != ?",
            )
            .bind(&key)
            .bind(&skeleton)
            .bind(&id)
            .fetch_optional(&mut *tx)
            .await?;
            match other {
                Some(other) => clashes.push((name, other)),
                None => {
                    sqlx::query(
                        "UPDATE scenarios SET name_key = ?, name_skeleton = ? WHERE id = ?",
                    )
                    .bind(&key)
                    .bind(&skeleton)
                    .bind(&id)
                    .execute(&mut *tx)
                    .await?;
                }
            }
        }
        tx.commit().await?;
        Ok(clashes)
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
        let (Some(first), Some(last)) = (versions.first(), versions.last()) else {
            return Ok(Write::NotFound);
        };
        self.room.require(0).await?;
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        if let Some((other, other_name)) = name_owner(&mut tx, &last.metadata.name, id).await? {
            return Ok(Write::NameTaken { other, other_name });
        }
        let now = now(&mut tx).await?;
        sqlx::query(
            "INSERT INTO scenarios \
             (id, name, name_key, name_skeleton, description, tags, author, created_at, updated_at, \
              latest_version, touched, owner, kind) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, \
              (SELECT coalesce(max(touched), 0) + 1 FROM scenarios), ?, ?)",
        )
        .bind(id)
        .bind(&last.metadata.name)
        .bind(name_key(&last.metadata.name))
        .bind(name_skeleton(&last.metadata.name))
        .bind(&last.metadata.description)
        .bind(last.metadata.tags_json())
        .bind(&first.metadata.author)
        .bind(&now)
        .bind(&now)
        .bind(last.version)
        .bind(owner)
        .bind(kind)
        .execute(&mut *tx)
        .await?;
        let mut latest = None;
        for version in versions {
            latest = Some(insert_version(&mut tx, id, version, &now).await?);
        }
        tx.commit().await?;
        Ok(Write::Done {
            latest: latest.expect("at least one version"),
        })
    }

    /// Adds a version to scenario `id` unless it would equal the latest one.
    pub async fn update(
        &self,
        id: &str,
        metadata: &Metadata,
        scenario: &str,
    ) -> StoreResult<Write> {
        self.room.require(0).await?;
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let latest: Option<VersionRow> = sqlx::query_as(concat!(
            "SELECT ",
            version_columns!(),
            " FROM scenario_versions WHERE scenario_id = ? ORDER BY version DESC LIMIT 1"
        ))
        .bind(id)
        .fetch_optional(&mut *tx)
        .await?;
        let Some(latest) = latest else {
            return Ok(Write::NotFound);
        };
        // Who writes is not part of what is written: the same content is no new version.
        if latest.name == metadata.name
            && latest.description == metadata.description
            && latest.tags == metadata.tags_json()
            && latest.scenario == scenario
        {
            return Ok(Write::Unchanged { latest });
        }
        if let Some((other, other_name)) = name_owner(&mut tx, &metadata.name, id).await? {
            return Ok(Write::NameTaken { other, other_name });
        }
        let now = now(&mut tx).await?;
        let version = NewVersion {
            version: latest.version + 1,
            metadata: metadata.clone(),
            scenario: scenario.to_string(),
            original_author: None,
            original_created_at: None,
        };
        let row = insert_version(&mut tx, id, &version, &now).await?;
        sqlx::query(
            "UPDATE scenarios SET name = ?, name_key = ?, name_skeleton = ?, description = ?, \
             tags = ?, updated_at = ?, latest_version = ?, \
             touched = (SELECT max(touched) + 1 FROM scenarios) WHERE id = ?",
        )
        .bind(&metadata.name)
        .bind(name_key(&metadata.name))
        .bind(name_skeleton(&metadata.name))
        .bind(&metadata.description)
        .bind(metadata.tags_json())
        .bind(&now)
        .bind(row.version)
        .bind(id)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(Write::Done { latest: row })
    }

    /// The users granted access to scenario `id`, by name.
    pub async fn grants(&self, id: &str) -> StoreResult<Vec<Grant>> {
        Ok(sqlx::query_as(
            "SELECT user_name AS user, level FROM scenario_grants WHERE scenario_id = ? \
             ORDER BY user_name",
        )
        .bind(id)
        .fetch_all(&self.reader)
        .await?)
    }

    /// Replaces scenario `id`'s visibility and grants in one transaction.
    pub async fn set_access(&self, id: &str, access: &Access) -> StoreResult<()> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        sqlx::query("UPDATE scenarios SET visibility = ? WHERE id = ?")
            .bind(access.visibility)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        sqlx::query("DELETE FROM scenario_grants WHERE scenario_id = ?")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        for grant in &access.grants {
            sqlx::query(
                "INSERT INTO scenario_grants (scenario_id, user_name, level) \
                 VALUES (?, (SELECT name FROM users WHERE name = ?), ?)",
            )
            .bind(id)
            .bind(&grant.user)
            .bind(grant.level)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(())
    }

    /// Deletes scenario `id` and (by cascade) its versions; jobs that ran it stay.
    pub async fn delete(&self, id: &str) -> StoreResult<bool> {
        let result = sqlx::query("DELETE FROM scenarios WHERE id = ?")
            .bind(id)
            .execute(&self.writer)
            .await?;
        Ok(result.rows_affected() == 1)
    }
}

/// The id and name of another scenario whose name clashes with `name`, if there is one:
/// the same [`name_key`] or [`name_skeleton`], or (a row whose keys are not filled in)
/// the same name ignoring ASCII case.
async fn name_owner(
    tx: &mut Transaction<'_, Sqlite>,
    name: &str,
    id: &str,
) -> sqlx::Result<Option<(String, String)>> {
    sqlx::query_as(
        "SELECT id, name FROM scenarios \
         WHERE (name_key = ? OR name_skeleton = ? OR name = ?) AND id != ? LIMIT 1",
    )
    .bind(name_key(name))
    .bind(name_skeleton(name))
    .bind(name)
    .bind(id)
    .fetch_optional(&mut **tx)
    .await
}

async fn now(tx: &mut Transaction<'_, Sqlite>) -> sqlx::Result<String> {
    sqlx::query_scalar("SELECT strftime('%Y-%m-%dT%H:%M:%fZ', 'now')")
        .fetch_one(&mut **tx)
        .await
}

async fn insert_version(
    tx: &mut Transaction<'_, Sqlite>,
    id: &str,
    version: &NewVersion,
    created_at: &str,
) -> sqlx::Result<VersionRow> {
    sqlx::query_as(concat!(
        "INSERT INTO scenario_versions (",
        version_columns!(),
        ") VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING ",
        version_columns!()
    ))
    .bind(id)
    .bind(version.version)
    .bind(&version.metadata.name)
    .bind(&version.metadata.description)
    .bind(version.metadata.tags_json())
    .bind(&version.metadata.author)
    .bind(created_at)
    .bind(&version.scenario)
    .bind(&version.original_author)
    .bind(&version.original_created_at)
    .fetch_one(&mut **tx)
    .await
}
