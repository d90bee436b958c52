//! SQLite: one writer, a pool of readers to the same WAL file, a quota, and how SQLite says busy and full.

use std::time::Duration;

use super::{Failure, OpenError, StoreError, StoreResult};

use sqlx::SqlitePool;
use sqlx::sqlite::{
    SqliteAutoVacuum, SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous,
};

/// How long a writer waits for SQLite's lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(10);
/// SQLite's primary result codes for "another connection holds the lock".
const SQLITE_BUSY: i64 = 5;
const SQLITE_LOCKED: i64 = 6;
/// SQLite's "database or disk is full".
const SQLITE_FULL: i64 = 13;
/// `PRAGMA auto_vacuum`'s answer for INCREMENTAL.
const AUTO_VACUUM_INCREMENTAL: i64 = 2;
/// A WAL file is cut back to this size when SQLite resets it after a checkpoint.
const WAL_SIZE_LIMIT_BYTES: i64 = 16 << 20;

/// What SQLite's result code says of a failure: busy (another connection holds the lock),
/// full, or neither. The extended code's low byte is the primary one.
pub(super) fn failure(error: &dyn sqlx::error::DatabaseError) -> Failure {
    match error
        .code()
        .and_then(|code| code.parse::<i64>().ok())
        .map(|code| code & 0xff)
    {
        Some(SQLITE_BUSY | SQLITE_LOCKED) => Failure::Busy,
        Some(SQLITE_FULL) => Failure::Full,
        _ => Failure::Other,
    }
}

/// The database every store works in: one writer, and beside it a pool of read-only
/// connections to the same WAL file, which see every committed write and never wait for
/// the writer (nor it for them).
#[derive(Debug, Clone)]
pub struct SqliteDatabase {
    /// Every write, and every read inside a write transaction.
    pub writer: SqlitePool,
    /// Plain reads.
    pub reader: SqlitePool,
    /// How much the database may hold.
    pub room: Room,
}

/// The database's size against its quota (`--max-db-bytes`).
#[derive(Debug, Clone)]
pub struct Room {
    reader: SqlitePool,
    /// The WAL file beside the database (none for a memory database).
    wal: Option<std::path::PathBuf>,
    /// None: unlimited.
    max_bytes: Option<u64>,
}

impl Room {
    /// What the database holds: its pages in use (`page_count − freelist_count`, free
    /// pages are reused before the file grows) times the page size, plus the WAL file.
    pub async fn used_bytes(&self) -> StoreResult<u64> {
        let (pages, page_size): (i64, i64) = sqlx::query_as(
            "SELECT (SELECT page_count FROM pragma_page_count()) \
                    - (SELECT freelist_count FROM pragma_freelist_count()), \
                    (SELECT page_size FROM pragma_page_size())",
        )
        .fetch_one(&self.reader)
        .await?;
        let wal = self
            .wal
            .as_ref()
            .and_then(|wal| std::fs::metadata(wal).ok())
            .map_or(0, |m| m.len());
        Ok((pages.max(0) * page_size.max(0)) as u64 + wal)
    }

    /// Ok if `adding` more bytes keep the database within its quota, else `Full`.
    pub async fn require(&self, adding: u64) -> StoreResult<()> {
        let Some(max_bytes) = self.max_bytes else {
            return Ok(());
        };
        let used = self.used_bytes().await?;
        if used.saturating_add(adding) > max_bytes {
            return Err(StoreError::Full(format!(
                "the database holds {used} bytes{}, and its quota (--max-db-bytes) is \
                 {max_bytes}; delete jobs to free space",
                if adding > 0 {
                    format!(" and {adding} more are to be stored")
                } else {
                    String::new()
                }
            )));
        }
        Ok(())
    }
}

/// Gives the pages freed by deletes back to the file system: an incremental vacuum,
/// then a checkpoint that moves them out of the WAL and truncates both files.
pub async fn reclaim_free_pages(writer: &SqlitePool) -> StoreResult<()> {
    sqlx::query("PRAGMA incremental_vacuum")
        .execute(writer)
        .await?;
    checkpoint(writer).await
}

/// Copies the WAL into the database and truncates it, without waiting: a reader still on
/// an older snapshot leaves the rest for a later checkpoint (and SQLite's own), and the
/// writer goes on at once.
pub async fn checkpoint(writer: &SqlitePool) -> StoreResult<()> {
    let mut connection = writer.acquire().await?;
    sqlx::query("PRAGMA busy_timeout = 0")
        .execute(&mut *connection)
        .await?;
    let checkpointed = sqlx::query_as::<_, (i64, i64, i64)>("PRAGMA wal_checkpoint(TRUNCATE)")
        .fetch_one(&mut *connection)
        .await;
    const _: () = assert!(
        BUSY_TIMEOUT.as_millis() == 10_000,
        "the pragma below says it"
    );
    sqlx::query("PRAGMA busy_timeout = 10000")
        .execute(&mut *connection)
        .await?;
    match checkpointed {
        Ok((busy, wal_pages, moved)) => {
            tracing::debug!(busy, wal_pages, moved, "WAL checkpoint");
            Ok(())
        }
        Err(error) => Err(error.into()),
    }
}

impl SqliteDatabase {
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
    ) -> Result<SqliteDatabase, OpenError> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .busy_timeout(BUSY_TIMEOUT)
            .foreign_keys(true)
            // Takes effect on a new file, before its first table; an older file is
            // vacuumed into it below.
            .auto_vacuum(SqliteAutoVacuum::Incremental)
            .pragma("journal_size_limit", WAL_SIZE_LIMIT_BYTES.to_string());
        let writer = connect(path, options, 1).await?;
        sqlx::migrate!("../migrations/sqlite").run(&writer).await?;
        incremental_auto_vacuum(&writer, path).await?;
        // Opened after the writer made the file and put it in WAL mode.
        let options = SqliteConnectOptions::new()
            .filename(path)
            .read_only(true)
            .busy_timeout(BUSY_TIMEOUT);
        let reader = connect(path, options, read_connections.max(1)).await?;
        let room = Room {
            reader: reader.clone(),
            wal: Some(wal_path(path)),
            max_bytes: None,
        };
        Ok(SqliteDatabase {
            writer,
            reader,
            room,
        })
    }

    /// The same database with a quota (`--max-db-bytes`); stores made from it keep it.
    pub fn with_max_bytes(mut self, max_bytes: Option<u64>) -> SqliteDatabase {
        self.room.max_bytes = max_bytes;
        self
    }

    /// Opens an existing database file as it is: not created, not migrated (a copy is
    /// taken of what is there), one connection for reads and writes.
    pub async fn open_existing(path: &std::path::Path) -> Result<SqliteDatabase, OpenError> {
        let options = SqliteConnectOptions::new()
            .filename(path)
            .busy_timeout(BUSY_TIMEOUT);
        let pool = connect(path, options, 1).await?;
        Ok(SqliteDatabase {
            writer: pool.clone(),
            room: Room {
                reader: pool.clone(),
                wal: Some(wal_path(path)),
                max_bytes: None,
            },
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
    pub async fn in_memory() -> Result<SqliteDatabase, OpenError> {
        let pool = SqlitePoolOptions::new()
            .max_connections(1)
            .connect("sqlite::memory:")
            .await
            .map_err(|source| OpenError::Open {
                path: ":memory:".to_string(),
                source,
            })?;
        sqlx::migrate!("../migrations/sqlite").run(&pool).await?;
        Ok(SqliteDatabase {
            writer: pool.clone(),
            room: Room {
                reader: pool.clone(),
                wal: None,
                max_bytes: None,
            },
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

/// The WAL file SQLite keeps beside `path`.
fn wal_path(path: &std::path::Path) -> std::path::PathBuf {
    let mut wal = path.as_os_str().to_owned();
    wal.push("-wal");
    wal.into()
}

/// Makes an older file (made before `auto_vacuum = INCREMENTAL`) incremental: the mode
/// changes only with a `VACUUM`, which rewrites the file once (outside any migration's
/// transaction).
async fn incremental_auto_vacuum(
    writer: &SqlitePool,
    path: &std::path::Path,
) -> Result<(), OpenError> {
    let open_error = |source| OpenError::Open {
        path: path.display().to_string(),
        source,
    };
    let mode: i64 = sqlx::query_scalar("PRAGMA auto_vacuum")
        .fetch_one(writer)
        .await
        .map_err(open_error)?;
    if mode != AUTO_VACUUM_INCREMENTAL {
        tracing::warn!(
            db = %path.display(),
            auto_vacuum = mode,
            "the database is not in incremental auto-vacuum mode; vacuuming it once into it"
        );
        sqlx::query("PRAGMA auto_vacuum = INCREMENTAL")
            .execute(writer)
            .await
            .map_err(open_error)?;
        sqlx::query("VACUUM")
            .execute(writer)
            .await
            .map_err(open_error)?;
        tracing::info!(db = %path.display(), "vacuumed: auto_vacuum is INCREMENTAL");
    }
    Ok(())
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
    async fn an_older_file_is_vacuumed_into_incremental_auto_vacuum_at_open() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("old.db");
        // A file as an older build made it: auto_vacuum NONE, tables already there.
        let old = SqlitePoolOptions::new()
            .max_connections(1)
            .connect_with(
                SqliteConnectOptions::new()
                    .filename(&path)
                    .create_if_missing(true),
            )
            .await
            .unwrap();
        sqlx::query("CREATE TABLE kept (v TEXT)")
            .execute(&old)
            .await
            .unwrap();
        sqlx::query("INSERT INTO kept VALUES ('still here')")
            .execute(&old)
            .await
            .unwrap();
        let mode: i64 = sqlx::query_scalar("PRAGMA auto_vacuum")
            .fetch_one(&old)
            .await
            .unwrap();
        assert_eq!(mode, 0);
        old.close().await;

        let database = SqliteDatabase::open(&path, 1).await.unwrap();
        let mode: i64 = sqlx::query_scalar("PRAGMA auto_vacuum")
            .fetch_one(&database.writer)
            .await
            .unwrap();
        assert_eq!(mode, AUTO_VACUUM_INCREMENTAL);
        let kept: String = sqlx::query_scalar("SELECT v FROM kept")
            .fetch_one(&database.reader)
            .await
            .unwrap();
        assert_eq!(kept, "still here");
    }

    #[tokio::test]
    async fn a_full_database_is_full_by_its_code() {
        let database = SqliteDatabase::in_memory().await.unwrap();
        sqlx::query("CREATE TABLE filler (v BLOB)")
            .execute(&database.writer)
            .await
            .unwrap();
        let pages: i64 = sqlx::query_scalar("PRAGMA page_count")
            .fetch_one(&database.writer)
            .await
            .unwrap();
        sqlx::query(sqlx::AssertSqlSafe(format!(
            "PRAGMA max_page_count = {}",
            pages + 2
        )))
        .execute(&database.writer)
        .await
        .unwrap();
        let error = sqlx::query("INSERT INTO filler VALUES (zeroblob(100000))")
            .execute(&database.writer)
            .await
            .unwrap_err();
        assert!(matches!(StoreError::from(error), StoreError::Full(_)));
    }

    #[tokio::test]
    async fn a_held_write_lock_is_busy_by_its_code() {
        let dir = std::env::temp_dir().join(format!("csdlab-busy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("busy.db");
        let _ = std::fs::remove_file(&path);
        let holder = SqliteDatabase::open(&path, 1).await.unwrap();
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
