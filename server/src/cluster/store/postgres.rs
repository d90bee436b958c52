//! The PostgreSQL implementation: every node of the database, timed by its clock; and
//! the channel the nodes tell each other on (`NOTIFY csdlab`).

use sqlx::PgPool;
use sqlx::postgres::PgListener;

use super::*;
use crate::db::PgDatabase;

/// The channel of [`crate::work::Notice`]s.
pub const CHANNEL: &str = "csdlab";

#[derive(Debug, Clone)]
pub struct NodeStore {
    pool: PgPool,
}

impl NodeStore {
    pub fn new(database: &PgDatabase) -> NodeStore {
        NodeStore {
            pool: database.pool.clone(),
        }
    }

    pub async fn register(&self, node: &NewNode<'_>) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO nodes (id, role, host, pid, version, workers, seen_ms) \
             VALUES ($1, $2, $3, $4, $5, $6, csdlab_now_ms()) \
             ON CONFLICT (id) DO UPDATE SET role = $2, host = $3, pid = $4, version = $5, \
             workers = $6, seen_ms = csdlab_now_ms(), stopped_at = NULL, \
             started_at = csdlab_now()",
        )
        .bind(node.id)
        .bind(node.role)
        .bind(node.host)
        .bind(node.pid)
        .bind(node.version)
        .bind(node.workers)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub async fn beat(&self, id: &str) -> StoreResult<()> {
        sqlx::query("UPDATE nodes SET seen_ms = csdlab_now_ms() WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn stopped(&self, id: &str) -> StoreResult<()> {
        sqlx::query(
            "UPDATE nodes SET stopped_at = csdlab_now(), seen_ms = csdlab_now_ms() \
             WHERE id = $1",
        )
        .bind(id)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub async fn list(&self) -> StoreResult<Vec<NodeRow>> {
        Ok(sqlx::query_as(
            "SELECT id, role, host, pid, version, workers, started_at, stopped_at, \
             csdlab_now_ms() - seen_ms AS silent_ms FROM nodes \
             WHERE seen_ms > csdlab_now_ms() - $1 ORDER BY started_at DESC, id",
        )
        .bind(FORGET_AFTER_MS)
        .fetch_all(&self.pool)
        .await?)
    }

    /// Sends `payload` to every node listening (this one too: receivers skip their own).
    pub async fn notify(&self, payload: &str) -> StoreResult<()> {
        sqlx::query("SELECT pg_notify($1, $2)")
            .bind(CHANNEL)
            .bind(payload)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    /// A connection listening on the channel; it reconnects by itself after the server
    /// restarts (what was sent meanwhile is lost: receivers poll too).
    pub async fn listen(&self) -> StoreResult<PgListener> {
        let mut listener = PgListener::connect_with(&self.pool).await?;
        listener.listen(CHANNEL).await?;
        Ok(listener)
    }
}
