//! PostgreSQL: one pool per node, the schema migrated by whichever node starts first (the
//! others wait on sqlx's migration lock), a quota, and how PostgreSQL says busy and full.

use std::time::Duration;

use sqlx::PgPool;
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};

use super::{Failure, OpenError, StoreError, StoreResult};

/// How long a query waits for a free connection of the pool before it is told busy (and
/// its request 503): long enough for a burst, short enough that a server that is gone is
/// reported while the client still waits.
const ACQUIRE_TIMEOUT: Duration = Duration::from_secs(5);
/// The longest one statement may run (`statement_timeout`): nothing the stores do takes
/// near it, and a lock held by a node that hangs cannot stall the others for ever.
const STATEMENT_TIMEOUT: Duration = Duration::from_secs(30);
/// A pool connection found dead (the server restarted) is replaced; one idle this long is
/// closed.
const IDLE_TIMEOUT: Duration = Duration::from_secs(300);

/// A PostgreSQL database many nodes share.
#[derive(Debug, Clone)]
pub struct PgDatabase {
    /// Every read and write.
    pub pool: PgPool,
    /// How much the database may hold.
    pub room: PgRoom,
}

/// The database's size against its quota (`--max-db-bytes`).
#[derive(Debug, Clone)]
pub struct PgRoom {
    pool: PgPool,
    /// None: unlimited.
    max_bytes: Option<u64>,
}

impl PgRoom {
    /// What the database holds on disk (`pg_database_size`: tables, indexes, TOAST).
    pub async fn used_bytes(&self) -> StoreResult<u64> {
        let bytes: i64 = sqlx::query_scalar("SELECT pg_database_size(current_database())")
            .fetch_one(&self.pool)
            .await?;
        Ok(bytes.max(0) as u64)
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

impl PgDatabase {
    /// Connects a pool of `connections` to `url` and migrates the schema.
    pub async fn open(url: &str, connections: u32) -> Result<PgDatabase, OpenError> {
        let shown = super::without_password(url);
        let open_error = |source| OpenError::Open {
            path: shown.clone(),
            source,
        };
        let options: PgConnectOptions = url.parse().map_err(open_error)?;
        let options = options.application_name("csdlab").options([(
            "statement_timeout",
            STATEMENT_TIMEOUT.as_millis().to_string(),
        )]);
        let pool = PgPoolOptions::new()
            .max_connections(connections.max(2))
            .acquire_timeout(ACQUIRE_TIMEOUT)
            .idle_timeout(IDLE_TIMEOUT)
            .connect_with(options)
            .await
            .map_err(open_error)?;
        sqlx::migrate!("../migrations/postgres").run(&pool).await?;
        Ok(PgDatabase {
            room: PgRoom {
                pool: pool.clone(),
                max_bytes: None,
            },
            pool,
        })
    }

    /// The same database with a quota (`--max-db-bytes`); stores made from it keep it.
    pub fn with_max_bytes(mut self, max_bytes: Option<u64>) -> PgDatabase {
        self.room.max_bytes = max_bytes;
        self
    }

    pub async fn ping(&self) -> StoreResult<()> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    pub async fn close(&self) {
        self.pool.close().await;
    }
}

/// What a SQLSTATE says of a failure: class 08 (connection), 57P0x (the server shuts
/// down or starts), serialization failures, deadlocks and lock timeouts are busy —
/// worth a retry; 53100 is a full disk.
pub(super) fn failure(sqlstate: &str) -> Failure {
    match sqlstate {
        "53100" => Failure::Full,
        "40001" | "40P01" | "55P03" | "57P01" | "57P02" | "57P03" | "53300" => Failure::Busy,
        code if code.starts_with("08") => Failure::Busy,
        _ => Failure::Other,
    }
}
