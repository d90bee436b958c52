//! The SQLite implementation: one node per file, listed the same way.

use sqlx::SqlitePool;

use super::*;
use crate::db::{SqliteDatabase, now_ms};

#[derive(Debug, Clone)]
pub struct NodeStore {
    writer: SqlitePool,
    reader: SqlitePool,
}

impl NodeStore {
    pub fn new(database: &SqliteDatabase) -> NodeStore {
        NodeStore {
            writer: database.writer.clone(),
            reader: database.reader.clone(),
        }
    }

    pub async fn register(&self, node: &NewNode<'_>) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO nodes (id, role, host, pid, version, workers, seen_ms) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7) \
             ON CONFLICT (id) DO UPDATE SET role = ?2, host = ?3, pid = ?4, version = ?5, \
             workers = ?6, seen_ms = ?7, stopped_at = NULL, \
             started_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
        )
        .bind(node.id)
        .bind(node.role)
        .bind(node.host)
        .bind(node.pid)
        .bind(node.version)
        .bind(node.workers)
        .bind(now_ms())
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    pub async fn beat(&self, id: &str) -> StoreResult<()> {
        sqlx::query("UPDATE nodes SET seen_ms = ? WHERE id = ?")
            .bind(now_ms())
            .bind(id)
            .execute(&self.writer)
            .await?;
        Ok(())
    }

    pub async fn stopped(&self, id: &str) -> StoreResult<()> {
        sqlx::query(
            "UPDATE nodes SET stopped_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now'), seen_ms = ? \
             WHERE id = ?",
        )
        .bind(now_ms())
        .bind(id)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    pub async fn list(&self) -> StoreResult<Vec<NodeRow>> {
        Ok(sqlx::query_as(
            "SELECT id, role, host, pid, version, workers, started_at, stopped_at, \
             ?1 - seen_ms AS silent_ms FROM nodes WHERE seen_ms > ?1 - ?2 \
             ORDER BY started_at DESC, id",
        )
        .bind(now_ms())
        .bind(FORGET_AFTER_MS)
        .fetch_all(&self.reader)
        .await?)
    }
}
