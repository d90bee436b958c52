//! What every store shares: the database it works in — an embedded SQLite file or a
//! PostgreSQL server many nodes share — and how its failures are told apart.
//!
//! Each store is one interface over two implementations, one per backend, each the only
//! place with SQL for its tables: a [`Backend`] holds the one in use, [`on_backend!`]
//! calls it.

mod postgres;
mod sqlite;
#[cfg(test)]
pub(crate) mod testing;

use std::fmt;
use std::path::PathBuf;

pub use postgres::{PgDatabase, PgRoom};
pub use sqlite::{Room, SqliteDatabase, checkpoint, reclaim_free_pages};

/// Where the data lives: `--db FILE` (or `sqlite://FILE`) is SQLite, `--db postgres://…`
/// PostgreSQL.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Location {
    File(PathBuf),
    /// A PostgreSQL connection URL (`postgres://` or `postgresql://`).
    Postgres(String),
}

impl std::str::FromStr for Location {
    type Err = std::convert::Infallible;

    fn from_str(text: &str) -> Result<Location, Self::Err> {
        if text.starts_with("postgres://") || text.starts_with("postgresql://") {
            return Ok(Location::Postgres(text.to_string()));
        }
        let file = text
            .strip_prefix("sqlite://")
            .or_else(|| text.strip_prefix("sqlite:"))
            .unwrap_or(text);
        Ok(Location::File(PathBuf::from(file)))
    }
}

/// The location as logs may show it: a URL's password is not shown.
impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Location::File(path) => write!(f, "{}", path.display()),
            Location::Postgres(url) => f.write_str(&without_password(url)),
        }
    }
}

/// `postgres://user:secret@host/db` as `postgres://user:***@host/db`.
fn without_password(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (authority, tail) = rest.split_at(rest.find('/').unwrap_or(rest.len()));
    match authority.rsplit_once('@') {
        Some((credentials, host)) if credentials.contains(':') => {
            let user = credentials.split(':').next().unwrap_or_default();
            format!("{scheme}://{user}:***@{host}{tail}")
        }
        _ => url.to_string(),
    }
}

/// One of two things, by the backend in use: a store's SQLite or PostgreSQL
/// implementation, or the database itself.
#[derive(Debug, Clone)]
pub enum Backend<S, P> {
    Sqlite(S),
    Postgres(P),
}

impl<S, P> Backend<S, P> {
    /// The same choice of backend, made of this one's inside.
    pub fn map<S2, P2>(
        &self,
        sqlite: impl FnOnce(&S) -> S2,
        postgres: impl FnOnce(&P) -> P2,
    ) -> Backend<S2, P2> {
        match self {
            Backend::Sqlite(s) => Backend::Sqlite(sqlite(s)),
            Backend::Postgres(p) => Backend::Postgres(postgres(p)),
        }
    }
}

/// Evaluates `$body` with `$name` bound to the implementation a [`Backend`] holds: the
/// two arms are the same code, type-checked against each implementation.
macro_rules! on_backend {
    ($backend:expr, $name:ident => $body:expr) => {
        match $backend {
            $crate::db::Backend::Sqlite($name) => $body,
            $crate::db::Backend::Postgres($name) => $body,
        }
    };
}
pub(crate) use on_backend;

/// The database every store works in.
pub type Database = Backend<SqliteDatabase, PgDatabase>;

/// How many connections to open.
#[derive(Debug, Clone, Copy)]
pub struct Connections {
    /// SQLite: read-only connections beside the one writer.
    pub sqlite_readers: u32,
    /// PostgreSQL: the node's pool (reads and writes).
    pub postgres_pool: u32,
}

impl Database {
    /// Opens and migrates the database at `location` (creating a SQLite file if needed).
    pub async fn open(
        location: &Location,
        connections: Connections,
    ) -> Result<Database, OpenError> {
        Ok(match location {
            Location::File(path) => {
                Backend::Sqlite(SqliteDatabase::open(path, connections.sqlite_readers).await?)
            }
            Location::Postgres(url) => {
                Backend::Postgres(PgDatabase::open(url, connections.postgres_pool).await?)
            }
        })
    }

    /// A private in-memory SQLite database, migrated (unit tests).
    pub async fn in_memory() -> Result<Database, OpenError> {
        Ok(Backend::Sqlite(SqliteDatabase::in_memory().await?))
    }

    /// The same database with a quota (`--max-db-bytes`); stores made from it keep it.
    pub fn with_max_bytes(self, max_bytes: Option<u64>) -> Database {
        match self {
            Backend::Sqlite(db) => Backend::Sqlite(db.with_max_bytes(max_bytes)),
            Backend::Postgres(db) => Backend::Postgres(db.with_max_bytes(max_bytes)),
        }
    }

    /// The database answers a query.
    pub async fn ping(&self) -> StoreResult<()> {
        on_backend!(self, db => db.ping().await)
    }

    pub async fn close(&self) {
        on_backend!(self, db => db.close().await)
    }

    /// The SQLite database inside (unit tests of SQLite's own behaviour).
    #[cfg(test)]
    pub fn sqlite(&self) -> &SqliteDatabase {
        match self {
            Backend::Sqlite(db) => db,
            Backend::Postgres(_) => panic!("a SQLite database was expected"),
        }
    }

    /// `sqlite` or `postgres`, for logs and `/metrics`.
    pub fn backend_name(&self) -> &'static str {
        match self {
            Backend::Sqlite(_) => "sqlite",
            Backend::Postgres(_) => "postgres",
        }
    }
}

/// A store's failure: the database is busy or out of reach (worth a retry), or
/// something is wrong.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("the database is busy or out of reach: {0}")]
    Busy(#[source] sqlx::Error),
    #[error("database error: {0}")]
    Database(#[source] sqlx::Error),
    /// Over `--max-db-bytes`, or the database found the disk (or SQLite its
    /// `max_page_count`) full.
    #[error("storage full: {0}")]
    Full(String),
    /// Stored data that does not read back (only a database edited by hand holds it).
    #[error("stored data is corrupt: {0}")]
    Corrupt(String),
}

/// What a database error means to a caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Failure {
    /// Worth a retry: a lock held elsewhere, a pool with no free connection in time, a
    /// server that restarts or cannot be reached.
    Busy,
    Full,
    Other,
}

/// What `error` means, by its backend's code.
pub(crate) fn failure(error: &sqlx::Error) -> Failure {
    match error {
        sqlx::Error::PoolTimedOut
        | sqlx::Error::PoolClosed
        | sqlx::Error::Io(_)
        | sqlx::Error::Tls(_)
        | sqlx::Error::Protocol(_)
        | sqlx::Error::WorkerCrashed => Failure::Busy,
        sqlx::Error::Database(e) => {
            if let Some(pg) = e.try_downcast_ref::<sqlx::postgres::PgDatabaseError>() {
                postgres::failure(pg.code())
            } else {
                sqlite::failure(e.as_ref())
            }
        }
        _ => Failure::Other,
    }
}

impl From<sqlx::Error> for StoreError {
    fn from(error: sqlx::Error) -> Self {
        match failure(&error) {
            Failure::Busy => StoreError::Busy(error),
            Failure::Full => StoreError::Full(format!("the database or disk is full ({error})")),
            Failure::Other => StoreError::Database(error),
        }
    }
}

pub type StoreResult<T> = Result<T, StoreError>;

/// Now as Unix milliseconds by this machine's clock (SQLite's lease expiry times; on
/// PostgreSQL leases are timed by the server's clock, which every node shares).
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("cannot open the database {path}: {source}")]
    Open { path: String, source: sqlx::Error },
    #[error("cannot migrate the database: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_location_is_postgres_by_its_scheme_and_a_file_otherwise() {
        let url = "postgres://csd:hunter2@db.example:5432/csdlab";
        assert_eq!(
            url.parse::<Location>().unwrap(),
            Location::Postgres(url.to_string())
        );
        assert!(matches!(
            "postgresql://localhost/x".parse::<Location>().unwrap(),
            Location::Postgres(_)
        ));
        for (text, file) in [
            ("csdlab.db", "csdlab.db"),
            ("sqlite://data/a.db", "data/a.db"),
            ("sqlite:b.db", "b.db"),
        ] {
            assert_eq!(
                text.parse::<Location>().unwrap(),
                Location::File(PathBuf::from(file))
            );
        }
        let shown = "postgres://csd:hunter2@db.example:5432/csdlab"
            .parse::<Location>()
            .unwrap()
            .to_string();
        assert_eq!(shown, "postgres://csd:***@db.example:5432/csdlab");
        assert!(!shown.contains("hunter2"));
    }
}
