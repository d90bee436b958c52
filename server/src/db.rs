//! What every store shares: the database (one writer, a pool of readers), and how its failures are told apart.

use std::time::Duration;

use sqlx::SqlitePool;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};

/// How long a writer waits for SQLite's lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);
/// SQLite's primary result codes for "another connection holds the lock".
const SQLITE_BUSY: i64 = 5;
const SQLITE_LOCKED: i64 = 6;

/// A store's failure: the database is busy (worth a retry), or something is wrong.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("the database is busy: {0}")]
    Busy(#[source] sqlx::Error),
    #[error("database error: {0}")]
    Database(#[source] sqlx::Error),
    /// Stored data that does not read back (only a database edited by hand holds it).
    #[error("stored data is corrupt: {0}")]
    Corrupt(String),
}

impl From<sqlx::Error> for StoreError {
    fn from(error: sqlx::Error) -> Self {
        if is_busy(&error) {
            StoreError::Busy(error)
        } else {
            StoreError::Database(error)
        }
    }
}

pub type StoreResult<T> = Result<T, StoreError>;

/// Busy by SQLite's result code (the extended code's low byte is the primary one), or a
/// pool with no free connection in time.
fn is_busy(error: &sqlx::Error) -> bool {
    match error {
        sqlx::Error::Database(e) => e
            .code()
            .and_then(|code| code.parse::<i64>().ok())
            .is_some_and(|code| matches!(code & 0xff, SQLITE_BUSY | SQLITE_LOCKED)),
        sqlx::Error::PoolTimedOut => true,
        _ => false,
    }
}

/// Now as Unix milliseconds (lease expiry times).
pub fn now_ms() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis() as i64)
}

/// The database every store works in: one writer, and beside it a pool of read-only
/// connections to the same WAL file, which see every committed write and never wait for
/// the writer (nor it for them).
#[derive(Debug, Clone)]
pub struct Database {
    /// Every write, and every read inside a write transaction.
    pub writer: SqlitePool,
    /// Plain reads.
    pub reader: SqlitePool,
}

#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    #[error("cannot open the database {path}: {source}")]
    Open { path: String, source: sqlx::Error },
    #[error("cannot migrate the database: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
}

impl Database {
    /// Opens (creating it if needed) and migrates the database file: WAL, a busy timeout,
    /// and a full sync at commit so that an accepted job survives a crash, even of the
    /// machine; then `read_connections` read-only connections to it.
    ///
    /// One writing connection: SQLite has one writer anyway, and waiting in the pool's fair
    /// async queue beats SQLite's busy handler, whose sleeps gave POST a 1 s tail under
    /// load. Nothing may hold a write transaction while it queries the writer pool.
    pub async fn open(
        path: &std::path::Path,
        read_connections: u32,
    ) -> Result<Database, OpenError> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(true);
        let writer = connect(path, options, 1).await?;
        sqlx::migrate!("../migrations").run(&writer).await?;
        // Opened after the writer made the file and put it in WAL mode.
        let options = SqliteConnectOptions::new()
            .filename(path)
            .read_only(true)
            .busy_timeout(BUSY_TIMEOUT);
        let reader = connect(path, options, read_connections.max(1)).await?;
        Ok(Database { writer, reader })
    }

    /// Opens an existing database file as it is: not created, not migrated (a copy is
    /// taken of what is there), one connection for reads and writes.
    pub async fn open_existing(path: &std::path::Path) -> Result<Database, OpenError> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .busy_timeout(BUSY_TIMEOUT);
        let pool = connect(path, options, 1).await?;
        Ok(Database {
            writer: pool.clone(),
            reader: pool,
        })
    }

    /// Writes a consistent copy of the whole database to the new file `path`: one read
    /// transaction, so a server may go on writing (in WAL mode readers and the writer do
    /// not wait for each other), and the copy is the database as of its start.
    pub async fn vacuum_into(&self, path: &std::path::Path) -> StoreResult<()> {
        sqlx::query("VACUUM INTO ?")
            .bind(path.to_string_lossy())
            .execute(&self.reader)
            .await?;
        Ok(())
    }

    /// A private in-memory database, migrated (unit tests). Its one connection serves
    /// reads and writes: a memory database is private to its connection.
    pub async fn in_memory() -> Result<Database, OpenError> {
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect("sqlite::memory:")
            .await
            .map_err(|source| OpenError::Open {
                path: ":memory:".to_string(),
                source,
            })?;
        sqlx::migrate!("../migrations").run(&pool).await?;
        Ok(Database {
            writer: pool.clone(),
            reader: pool,
        })
    }

    /// The database answers a query (a reader: a busy writer is no reason to say no).
    pub async fn ping(&self) -> StoreResult<()> {
        sqlx::query("SELECT 1").execute(&self.reader).await?;
        Ok(())
    }

    pub async fn close(&self) {
        self.reader.close().await;
        self.writer.close().await;
    }
}

async fn connect(
    path: &std::path::Path,
    options: SqliteConnectOptions,
    connections: u32,
) -> Result<SqlitePool, OpenError> {
    SqlitePoolOptions::new()
        .max_connections(connections)
        .connect_with(options)
        .await
        .map_err(|source| OpenError::Open {
            path: path.display().to_string(),
            source,
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_held_write_lock_is_busy_by_its_code() {
        let dir = std::env::temp_dir().join(format!("csdlab-busy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("busy.db");
        let _ = std::fs::remove_file(&path);
        let holder = Database::open(&path, 1).await.unwrap();
        let mut tx = holder.writer.begin_with("BEGIN IMMEDIATE").await.unwrap();
        sqlx::query("SELECT 1").execute(&mut *tx).await.unwrap();
        let options = SqliteConnectOptions::new()
            .filename(&path)
            .busy_timeout(Duration::ZERO);
        let other = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(options)
            .await
            .unwrap();
        let error = other.begin_with("BEGIN IMMEDIATE").await.unwrap_err();
        assert!(
            matches!(StoreError::from(error), StoreError::Busy(_)),
            "a second writer is told the database is busy"
        );
        let missing = sqlx::query("SELECT * FROM no_such_table")
            .execute(&other)
            .await
            .unwrap_err();
        assert!(matches!(StoreError::from(missing), StoreError::Database(_)));
        tx.rollback().await.unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
