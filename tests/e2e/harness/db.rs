//! The test's database: a SQLite file in a temp dir, or a fresh PostgreSQL database in
//! a throwaway cluster — by the test binary's [`crate::BACKEND`] — and a connection to
//! it for the tests that look at the rows themselves.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use sqlx::Connection as _;
use sqlx::postgres::PgRow;
use sqlx::sqlite::SqliteRow;

use super::postgres::{self, PgCluster, PgServer};

/// The backend a test binary runs its servers on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// True on the PostgreSQL run, after saying why the calling test does not apply there;
/// a test about SQLite itself (its file, its lock, `csdlab backup`) starts with
/// `if sqlite_only("why") { return; }`.
pub fn sqlite_only(reason: &str) -> bool {
    let skip = crate::BACKEND == Backend::Postgres;
    if skip {
        eprintln!("skipped on PostgreSQL: {reason}");
    }
    skip
}

/// One test's database, with a temp dir for the files around it (the server's log, the
/// command line's working dir). Its clones are the same database, deleted with the last
/// of them.
#[derive(Clone)]
pub struct TestDb(Arc<Inner>);

struct Inner {
    dir: tempfile::TempDir,
    place: Place,
}

enum Place {
    File(PathBuf),
    Postgres { server: PgServer, name: String },
}

impl TestDb {
    /// A fresh, empty database on the test binary's backend: on PostgreSQL, in the
    /// cluster the binary's tests share.
    pub fn fresh() -> TestDb {
        if crate::BACKEND == Backend::Sqlite {
            let dir = temp_dir();
            let file = dir.path().join("csdlab.db");
            TestDb::new(dir, Place::File(file))
        } else {
            TestDb::in_cluster(postgres::shared())
        }
    }

    /// A fresh, empty database in `cluster` (e.g. one the test restarts).
    pub fn in_cluster(cluster: &PgCluster) -> TestDb {
        let server = cluster.server().clone();
        let name = server.create_database(None);
        TestDb::new(temp_dir(), Place::Postgres { server, name })
    }

    fn new(dir: tempfile::TempDir, place: Place) -> TestDb {
        TestDb(Arc::new(Inner { dir, place }))
    }

    /// A copy of this database as it is now, which no server may be using: the file
    /// copied, or `CREATE DATABASE … TEMPLATE` this one.
    pub fn copy(&self) -> TestDb {
        let dir = temp_dir();
        let place = match &self.0.place {
            Place::File(file) => {
                let copy = dir.path().join("csdlab.db");
                std::fs::copy(file, &copy).expect("copy the database");
                Place::File(copy)
            }
            Place::Postgres { server, name } => Place::Postgres {
                server: server.clone(),
                name: server.create_database(Some(name)),
            },
        };
        TestDb::new(dir, place)
    }

    /// What `--db` takes for it.
    pub fn arg(&self) -> OsString {
        match &self.0.place {
            Place::File(file) => file.into(),
            Place::Postgres { server, name } => server.url(name).into(),
        }
    }

    /// The temp dir beside it.
    pub fn dir(&self) -> &Path {
        self.0.dir.path()
    }

    /// The SQLite file; only for tests about SQLite itself ([`sqlite_only`]).
    pub fn file(&self) -> &Path {
        match &self.0.place {
            Place::File(file) => file,
            Place::Postgres { .. } => panic!("a SQLite test on PostgreSQL: skip it (sqlite_only)"),
        }
    }

    /// Everything the database holds, as bytes, by where it is: the SQLite file and its
    /// WAL files, or a `pg_dump` of every row.
    pub fn contents(&self) -> Vec<(String, Vec<u8>)> {
        match &self.0.place {
            Place::File(file) => ["", "-wal", "-shm"]
                .iter()
                .filter_map(|suffix| {
                    let path = format!("{}{suffix}", file.display());
                    std::fs::read(&path).ok().map(|bytes| (path, bytes))
                })
                .collect(),
            Place::Postgres { server, name } => {
                vec![(format!("pg_dump of {name}"), server.dump(name))]
            }
        }
    }

    /// A connection of the test's own, beside any server's.
    pub async fn connect(&self) -> DbConnection {
        match &self.0.place {
            Place::File(file) => {
                let url = format!("sqlite://{}?mode=rw", file.display());
                DbConnection::Sqlite(
                    sqlx::SqliteConnection::connect(&url)
                        .await
                        .expect("open the SQLite file"),
                )
            }
            Place::Postgres { server, name } => DbConnection::Postgres(
                sqlx::PgConnection::connect(&server.url(name))
                    .await
                    .expect("connect to the PostgreSQL database"),
            ),
        }
    }
}

impl Drop for Inner {
    fn drop(&mut self) {
        if let Place::Postgres { server, name } = &self.place {
            server.drop_database(name);
        }
    }
}

fn temp_dir() -> tempfile::TempDir {
    tempfile::tempdir().expect("create a temp dir")
}

/// A connection to a [`TestDb`]. The queries are written once for both backends (`$1`
/// placeholders, which SQLite takes too; `CAST(… AS BIGINT)` where PostgreSQL's `sum`
/// would give a numeric), or chosen with [`DbConnection::pick`] where they cannot be.
pub enum DbConnection {
    Sqlite(sqlx::SqliteConnection),
    Postgres(sqlx::PgConnection),
}

/// A row type both backends decode.
pub trait Row:
    Send + Unpin + for<'r> sqlx::FromRow<'r, SqliteRow> + for<'r> sqlx::FromRow<'r, PgRow>
{
}

impl<T> Row for T where
    T: Send + Unpin + for<'r> sqlx::FromRow<'r, SqliteRow> + for<'r> sqlx::FromRow<'r, PgRow>
{
}

impl DbConnection {
    /// `sqlite` or `postgres`, by this connection's backend: for SQL that differs.
    pub fn pick<T>(&self, sqlite: T, postgres: T) -> T {
        match self {
            DbConnection::Sqlite(_) => sqlite,
            DbConnection::Postgres(_) => postgres,
        }
    }

    /// Every row `sql` with `binds` answers.
    pub async fn fetch_all<T: Row>(
        &mut self,
        sql: impl sqlx::SqlSafeStr,
        binds: &[&str],
    ) -> sqlx::Result<Vec<T>> {
        match self {
            DbConnection::Sqlite(db) => bind(sqlx::query_as(sql), binds).fetch_all(db).await,
            DbConnection::Postgres(db) => bind(sqlx::query_as(sql), binds).fetch_all(db).await,
        }
    }

    /// The one row `sql` with `binds` answers.
    pub async fn fetch_one<T: Row>(
        &mut self,
        sql: impl sqlx::SqlSafeStr,
        binds: &[&str],
    ) -> sqlx::Result<T> {
        match self {
            DbConnection::Sqlite(db) => bind(sqlx::query_as(sql), binds).fetch_one(db).await,
            DbConnection::Postgres(db) => bind(sqlx::query_as(sql), binds).fetch_one(db).await,
        }
    }

    /// Runs `sql` with `binds`; returns the rows it changed.
    pub async fn execute(
        &mut self,
        sql: impl sqlx::SqlSafeStr,
        binds: &[&str],
    ) -> sqlx::Result<u64> {
        match self {
            DbConnection::Sqlite(db) => {
                let query = binds.iter().fold(sqlx::query(sql), |q, b| q.bind(*b));
                Ok(query.execute(db).await?.rows_affected())
            }
            DbConnection::Postgres(db) => {
                let query = binds.iter().fold(sqlx::query(sql), |q, b| q.bind(*b));
                Ok(query.execute(db).await?.rows_affected())
            }
        }
    }
}

fn bind<'q, DB, T>(
    query: sqlx::query::QueryAs<'q, DB, T, <DB as sqlx::Database>::Arguments>,
    binds: &[&'q str],
) -> sqlx::query::QueryAs<'q, DB, T, <DB as sqlx::Database>::Arguments>
where
    DB: sqlx::Database,
    &'q str: sqlx::Encode<'q, DB> + sqlx::Type<DB>,
{
    binds.iter().fold(query, |query, value| query.bind(*value))
}
