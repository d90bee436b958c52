//! The PostgreSQL implementation. Many nodes write at once: the writes that check a name
//! and number `touched` (create, update, fill_name_keys) first take one transaction-scoped
//! advisory lock, [`NAMES_LOCK`], so that they run one at a time as SQLite's single writer
//! runs them (each statement after it sees what the previous holder committed: READ
//! COMMITTED takes a snapshot a statement). Archive writes are few; reads take no lock.

use sqlx::{PgConnection, PgPool};

use super::*;
use crate::db::{PgDatabase, PgRoom};
use crate::text::{name_key, name_skeleton};

/// The advisory lock key of the archive's names and its `touched` counter ("csdlarch").
const NAMES_LOCK: i64 = 0x6373_646c_6172_6368;

#[derive(Debug, Clone)]
pub struct ArchiveStore {
    pool: PgPool,
    /// The quota creates and updates are held to (`--max-db-bytes`).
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
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            scenario_columns!(),
            " FROM scenarios WHERE id = $1"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn version(&self, id: &str, version: i64) -> StoreResult<Option<VersionRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            version_columns!(),
            " FROM scenario_versions WHERE scenario_id = $1 AND version = $2"
        ))
        .bind(id)
        .bind(version)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// The whole history of scenario `id`, newest first.
    pub async fn versions(&self, id: &str) -> StoreResult<Vec<VersionRow>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            version_columns!(),
            " FROM scenario_versions WHERE scenario_id = $1 ORDER BY version DESC"
        ))
        .bind(id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Most recently changed first, strictly before `before_touched`; `text` is searched in
    /// name and description (case-insensitive substring), `tag` must be one of the tags;
    /// only what `reader` may read (`None`: everything, for an admin).
    ///
    /// PostgreSQL 15 refuses LIKE on `name`'s nondeterministic collation, so both sides
    /// are lowered under the deterministic ICU root collation (Unicode case mapping, as
    /// `nocase` compares) and matched there; a tag compares under `nocase` itself.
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
            " FROM scenarios WHERE kind = $6 \
             AND ($1::text IS NULL \
                  OR lower(name COLLATE \"und-x-icu\") \
                     LIKE lower($1 COLLATE \"und-x-icu\") ESCAPE '\\' \
                  OR lower(description COLLATE \"und-x-icu\") \
                     LIKE lower($1 COLLATE \"und-x-icu\") ESCAPE '\\') \
             AND ($2::text IS NULL OR EXISTS \
                  (SELECT 1 FROM jsonb_array_elements_text(scenarios.tags::jsonb) AS tag \
                   WHERE tag = $2 COLLATE nocase)) \
             AND ($3::bigint IS NULL OR touched < $3) \
             AND ($5::text IS NULL OR visibility = 'team' OR owner = $5 \
                  OR EXISTS (SELECT 1 FROM scenario_grants g \
                             WHERE g.scenario_id = scenarios.id AND g.user_name = $5)) \
             ORDER BY touched DESC LIMIT $4"
        ))
        .bind(pattern)
        .bind(tag)
        .bind(before_touched)
        .bind(limit)
        .bind(reader)
        .bind(kind)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Computes the name keys of scenarios that lack them (only rows written by hand do on
    /// PostgreSQL). A name that clashes with another's keeps no keys, and is returned with
    /// the other's (the first one filled), so that someone renames one of the two.
    pub async fn fill_name_keys(&self) -> StoreResult<Vec<(String, String)>> {
        let mut tx = self.pool.begin().await?;
        lock_names(&mut tx).await?;
        let unfilled: Vec<(String, String)> = sqlx::query_as(
            "SELECT id, name FROM scenarios WHERE name_key IS NULL ORDER BY created_at, id",
        )
        .fetch_all(&mut *tx)
        .await?;
        let mut clashes = Vec::new();
        for (id, name) in unfilled {
            let (key, skeleton) = (name_key(&name), name_skeleton(&name));
            let other: Option<String> = sqlx::query_scalar(
                "SELECT name FROM scenarios \
                 WHERE (name_key = $1 OR name_skeleton = $2) AND id <> $3 LIMIT 1",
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
                        "UPDATE scenarios SET name_key = $1, name_skeleton = $2 WHERE id = $3",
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
    /// first version and everything else from the last. Under [`NAMES_LOCK`]: the name
    /// check and the insert are one step to every other node, and `touched` is the
    /// largest yet plus one.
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
        let mut tx = self.pool.begin().await?;
        lock_names(&mut tx).await?;
        if let Some((other, other_name)) = name_owner(&mut tx, &last.metadata.name, id).await? {
            return Ok(Write::NameTaken { other, other_name });
        }
        let now = now(&mut tx).await?;
        sqlx::query(
            "INSERT INTO scenarios \
             (id, name, name_key, name_skeleton, description, tags, author, created_at, updated_at, \
              latest_version, touched, owner, kind) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $8, $9, \
              (SELECT coalesce(max(touched), 0) + 1 FROM scenarios), $10, $11)",
        )
        .bind(id)
        .bind(&last.metadata.name)
        .bind(name_key(&last.metadata.name))
        .bind(name_skeleton(&last.metadata.name))
        .bind(&last.metadata.description)
        .bind(last.metadata.tags_json())
        .bind(&first.metadata.author)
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

    /// Adds a version to scenario `id` unless it would equal the latest one. Under
    /// [`NAMES_LOCK`] (the name check, `touched`, and the next version number), with the
    /// scenario's row locked so that a delete waits for it or is seen.
    pub async fn update(
        &self,
        id: &str,
        metadata: &Metadata,
        scenario: &str,
    ) -> StoreResult<Write> {
        self.room.require(0).await?;
        let mut tx = self.pool.begin().await?;
        lock_names(&mut tx).await?;
        let exists: Option<i32> =
            sqlx::query_scalar("SELECT 1 FROM scenarios WHERE id = $1 FOR UPDATE")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
        if exists.is_none() {
            return Ok(Write::NotFound);
        }
        let latest: Option<VersionRow> = sqlx::query_as(concat!(
            "SELECT ",
            version_columns!(),
            " FROM scenario_versions WHERE scenario_id = $1 ORDER BY version DESC LIMIT 1"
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
            "UPDATE scenarios SET name = $1, name_key = $2, name_skeleton = $3, \
             description = $4, tags = $5, updated_at = $6, latest_version = $7, \
             touched = (SELECT max(touched) + 1 FROM scenarios) WHERE id = $8",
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
            "SELECT user_name AS user, level FROM scenario_grants WHERE scenario_id = $1 \
             ORDER BY user_name",
        )
        .bind(id)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Replaces scenario `id`'s visibility and grants in one transaction. The first
    /// statement locks the scenario's row: a second `set_access` of it waits for this one
    /// to commit and then replaces what it wrote, never merges with it.
    pub async fn set_access(&self, id: &str, access: &Access) -> StoreResult<()> {
        let mut tx = self.pool.begin().await?;
        sqlx::query("UPDATE scenarios SET visibility = $1 WHERE id = $2")
            .bind(access.visibility)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        sqlx::query("DELETE FROM scenario_grants WHERE scenario_id = $1")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        for grant in &access.grants {
            sqlx::query(
                "INSERT INTO scenario_grants (scenario_id, user_name, level) \
                 VALUES ($1, (SELECT name FROM users WHERE name = $2), $3)",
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
        let result = sqlx::query("DELETE FROM scenarios WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(result.rows_affected() == 1)
    }
}

/// Waits for [`NAMES_LOCK`]; the transaction holds it until it ends.
async fn lock_names(tx: &mut PgConnection) -> sqlx::Result<()> {
    sqlx::query("SELECT pg_advisory_xact_lock($1)")
        .bind(NAMES_LOCK)
        .execute(tx)
        .await?;
    Ok(())
}

/// The id and name of another scenario whose name clashes with `name`, if there is one:
/// the same [`name_key`] or [`name_skeleton`], or (a row whose keys are not filled in)
/// the same name under `nocase`.
async fn name_owner(
    tx: &mut PgConnection,
    name: &str,
    id: &str,
) -> sqlx::Result<Option<(String, String)>> {
    sqlx::query_as(
        "SELECT id, name FROM scenarios \
         WHERE (name_key = $1 OR name_skeleton = $2 OR name = $3) AND id <> $4 LIMIT 1",
    )
    .bind(name_key(name))
    .bind(name_skeleton(name))
    .bind(name)
    .bind(id)
    .fetch_optional(tx)
    .await
}

async fn now(tx: &mut PgConnection) -> sqlx::Result<String> {
    sqlx::query_scalar("SELECT csdlab_now()")
        .fetch_one(tx)
        .await
}

async fn insert_version(
    tx: &mut PgConnection,
    id: &str,
    version: &NewVersion,
    created_at: &str,
) -> sqlx::Result<VersionRow> {
    sqlx::query_as(concat!(
        "INSERT INTO scenario_versions (",
        version_columns!(),
        ") VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10) RETURNING ",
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
    .fetch_one(tx)
    .await
}
