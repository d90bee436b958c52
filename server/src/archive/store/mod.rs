//! The SQL of the archive. Every write is one transaction that checks the name and writes
//! the scenario row and its version rows together, one writer at a time (SQLite's
//! `BEGIN IMMEDIATE`, PostgreSQL's advisory lock); version rows are only ever inserted.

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
    use super::super::model::{Level, Visibility};
    use super::*;
    use crate::accounts::Role;
    use crate::accounts::store::AccountStore;
    use crate::db::testing;
    use std::sync::Arc;

    fn metadata(name: &str, description: &str, tags: &[&str]) -> Metadata {
        Metadata {
            name: name.to_string(),
            description: description.to_string(),
            tags: tags.iter().map(|t| t.to_string()).collect(),
            author: "ada".to_string(),
        }
    }

    fn first(metadata: Metadata) -> NewVersion {
        NewVersion {
            version: 1,
            metadata,
            scenario: r#"{"duration_s":1}"#.to_string(),
            original_author: None,
            original_created_at: None,
        }
    }

    async fn create(store: &ArchiveStore, id: &str, name: &str) -> Write {
        let version = first(metadata(name, "", &[]));
        store
            .create(id, "ada", Kind::Scenario, &[version])
            .await
            .unwrap()
    }

    /// The name of the scenario that holds a name, by a refused write.
    fn taken_by(write: Write) -> String {
        match write {
            Write::NameTaken { other, .. } => other,
            Write::Done { latest } => panic!("written: {}", latest.name),
            Write::NotFound => panic!("not found"),
            Write::Unchanged { .. } => panic!("unchanged"),
        }
    }

    fn done(write: Write) -> VersionRow {
        match write {
            Write::Done { latest } => latest,
            Write::NameTaken { other, .. } => panic!("the name is {other}'s"),
            Write::NotFound => panic!("not found"),
            Write::Unchanged { .. } => panic!("unchanged"),
        }
    }

    async fn execute(database: &Database, sql: &'static str) -> sqlx::Result<()> {
        match database {
            Backend::Sqlite(db) => sqlx::query(sql).execute(&db.writer).await.map(drop),
            Backend::Postgres(db) => sqlx::query(sql).execute(&db.pool).await.map(drop),
        }
    }

    async fn name_keys(database: &Database) -> Vec<(String, Option<String>)> {
        let sql = "SELECT id, name_key FROM scenarios ORDER BY id";
        match database {
            Backend::Sqlite(db) => sqlx::query_as(sql).fetch_all(&db.writer).await,
            Backend::Postgres(db) => sqlx::query_as(sql).fetch_all(&db.pool).await,
        }
        .unwrap()
    }

    async fn ids(
        store: &ArchiveStore,
        reader: Option<&str>,
        text: Option<&str>,
        tag: Option<&str>,
        before: Option<i64>,
    ) -> Vec<String> {
        let rows = store
            .list(reader, Kind::Scenario, text, tag, before, 10)
            .await
            .unwrap();
        rows.into_iter().map(|row| row.id).collect()
    }

    #[tokio::test]
    async fn scenarios_keep_their_names_apart_and_every_version() {
        for database in testing::databases("archive").await {
            let store = ArchiveStore::new(&database);
            let pump = metadata("Worn pump", "half load", &["Wear"]);
            let v1 = done(
                store
                    .create("a", "ada", Kind::Scenario, &[first(pump.clone())])
                    .await
                    .unwrap(),
            );
            assert_eq!((v1.version, v1.tags.as_str()), (1, r#"["Wear"]"#));
            assert_eq!(taken_by(create(&store, "b", "WORN PUMP").await), "a");
            done(create(&store, "c", "Ölpumpe").await);
            assert_eq!(taken_by(create(&store, "d", "ÖLPUMPE").await), "c");
            // A look-alike (Cyrillic о for Latin o) is the same name.
            assert_eq!(taken_by(create(&store, "e", "Wоrn pump").await), "a");

            let row = store.get("a").await.unwrap().unwrap();
            assert_eq!(
                (
                    row.latest_version,
                    row.owner.as_deref(),
                    row.visibility,
                    row.kind
                ),
                (1, Some("ada"), Visibility::Team, Kind::Scenario)
            );
            assert_eq!(row.created_at, row.updated_at);
            let scenario = &v1.scenario;
            assert!(matches!(
                store.update("a", &pump, scenario).await.unwrap(),
                Write::Unchanged { latest } if latest.version == 1
            ));
            let worse = metadata("Worn pump", "full load", &["Wear"]);
            let v2 = done(store.update("a", &worse, scenario).await.unwrap());
            assert_eq!((v2.version, v2.description.as_str()), (2, "full load"));
            let renamed = metadata("ölpumpe", "", &[]);
            assert_eq!(
                taken_by(store.update("a", &renamed, scenario).await.unwrap()),
                "c"
            );
            assert!(matches!(
                store.update("nothing", &pump, scenario).await.unwrap(),
                Write::NotFound
            ));
            let row = store.get("a").await.unwrap().unwrap();
            let versions: Vec<_> = store
                .versions("a")
                .await
                .unwrap()
                .iter()
                .map(|v| v.version)
                .collect();
            assert_eq!((row.latest_version, versions), (2, vec![2, 1]));
            assert_eq!(
                store.version("a", 1).await.unwrap().unwrap().description,
                "half load"
            );
            assert!(store.version("a", 3).await.unwrap().is_none());
            assert!(
                execute(&database, "UPDATE scenario_versions SET name = 'x'")
                    .await
                    .is_err(),
                "versions are immutable"
            );

            // Listed most recently changed first, in pages before a `touched`.
            let c = store.get("c").await.unwrap().unwrap();
            assert!(row.touched > c.touched);
            assert_eq!(ids(&store, None, None, None, None).await, ["a", "c"]);
            assert_eq!(
                ids(&store, None, None, None, Some(row.touched)).await,
                ["c"]
            );
            assert_eq!(
                ids(&store, None, Some("PUMP"), None, None).await,
                ["a", "c"]
            );
            assert_eq!(ids(&store, None, Some("ÖLP"), None, None).await, ["c"]);
            assert_eq!(
                ids(&store, None, Some("FULL load"), None, None).await,
                ["a"]
            );
            assert!(ids(&store, None, Some("%"), None, None).await.is_empty());
            assert!(ids(&store, None, Some("p_mp"), None, None).await.is_empty());
            assert_eq!(ids(&store, None, None, Some("wear"), None).await, ["a"]);
            assert!(ids(&store, None, None, Some("wea"), None).await.is_empty());
            assert!(
                store
                    .list(None, Kind::Study, None, None, None, 10)
                    .await
                    .unwrap()
                    .is_empty()
            );

            assert!(store.delete("a").await.unwrap());
            assert!(!store.delete("a").await.unwrap());
            assert!(store.versions("a").await.unwrap().is_empty());
        }
    }

    #[tokio::test]
    async fn a_private_scenario_is_listed_to_its_owner_and_grantees() {
        for database in testing::databases("archive_access").await {
            let accounts = AccountStore::new(&database);
            for user in ["ada", "bob", "cy"] {
                accounts
                    .insert_user(user, Role::Editor, None)
                    .await
                    .unwrap();
            }
            let store = ArchiveStore::new(&database);
            done(create(&store, "p", "Private pump").await);
            done(create(&store, "t", "Team pump").await);
            let access = Access {
                visibility: Visibility::Private,
                grants: vec![Grant {
                    user: "BOB".to_string(),
                    level: Level::Edit,
                }],
            };
            store.set_access("p", &access).await.unwrap();
            let grants = store.grants("p").await.unwrap();
            assert_eq!(
                grants,
                [Grant {
                    user: "bob".to_string(),
                    level: Level::Edit
                }]
            );
            assert_eq!(
                store.get("p").await.unwrap().unwrap().visibility,
                Visibility::Private
            );
            assert_eq!(ids(&store, Some("ada"), None, None, None).await, ["t", "p"]);
            assert_eq!(ids(&store, Some("bob"), None, None, None).await, ["t", "p"]);
            assert_eq!(ids(&store, Some("cy"), None, None, None).await, ["t"]);
            assert_eq!(ids(&store, None, None, None, None).await, ["t", "p"]);

            let closed = Access {
                visibility: Visibility::Private,
                grants: Vec::new(),
            };
            store.set_access("p", &closed).await.unwrap();
            assert!(store.grants("p").await.unwrap().is_empty());
            assert_eq!(ids(&store, Some("bob"), None, None, None).await, ["t"]);
        }
    }

    #[tokio::test]
    async fn names_written_without_their_keys_get_them_unless_they_clash() {
        for database in testing::databases("fill_name_keys").await {
            let store = ArchiveStore::new(&database);
            // As a row written before the keys existed (SQLite's migration 0006) or by
            // hand: "ÄBC" without keys lets in "ÄBС", whose С is Cyrillic.
            done(create(&store, "a", "ÄBC").await);
            execute(
                &database,
                "UPDATE scenarios SET name_key = NULL, name_skeleton = NULL",
            )
            .await
            .unwrap();
            done(create(&store, "b", "ÄBС").await);
            done(create(&store, "c", "Leaky").await);
            execute(
                &database,
                "UPDATE scenarios SET name_key = NULL, name_skeleton = NULL",
            )
            .await
            .unwrap();
            let clashes = store.fill_name_keys().await.unwrap();
            assert_eq!(clashes, [("ÄBС".to_string(), "ÄBC".to_string())]);
            let keys = name_keys(&database).await;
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

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn of_concurrent_creates_one_takes_a_name_and_each_change_its_own_touched() {
        let database = testing::postgres("archive_race", 12).await;
        let store = ArchiveStore::new(&database);
        let race = |names: Vec<String>| {
            let start = Arc::new(tokio::sync::Barrier::new(names.len()));
            let writers: Vec<_> = names
                .into_iter()
                .enumerate()
                .map(|(i, name)| {
                    let (store, start) = (store.clone(), start.clone());
                    tokio::spawn(async move {
                        start.wait().await;
                        let id = format!("{name}-{i}");
                        create(&store, &id, &name).await
                    })
                })
                .collect();
            async move {
                let mut writes = Vec::new();
                for writer in writers {
                    writes.push(writer.await.unwrap());
                }
                writes
            }
        };
        for round in 0..10 {
            let names = vec![format!("Pump {round}"), format!("PUMP {round}")];
            let writes = race(names).await;
            let created = writes
                .iter()
                .filter(|w| matches!(w, Write::Done { .. }))
                .count();
            let refused = writes
                .iter()
                .filter(|w| matches!(w, Write::NameTaken { .. }))
                .count();
            assert_eq!((created, refused), (1, 1), "round {round}");
        }
        let names = (0..8).map(|i| format!("Valve {i}")).collect();
        for write in race(names).await {
            done(write);
        }
        let rows = store
            .list(None, Kind::Scenario, None, None, None, 100)
            .await
            .unwrap();
        let mut touched: Vec<_> = rows.iter().map(|row| row.touched).collect();
        touched.dedup();
        assert_eq!((rows.len(), touched.len()), (18, 18));
    }
}
