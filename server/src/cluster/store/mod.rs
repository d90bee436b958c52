//! The SQL of the `nodes` table, and on PostgreSQL the channel nodes talk on.

pub(crate) mod postgres;
pub(crate) mod sqlite;

use crate::db::{Backend, Database, StoreResult, on_backend};

/// A node as it says who it is at start.
#[derive(Debug, Clone)]
pub struct NewNode<'a> {
    pub id: &'a str,
    pub role: &'a str,
    pub host: &'a str,
    pub pid: i64,
    pub version: &'a str,
    pub workers: i64,
}

/// A row of the `nodes` table, with how long ago it last beat by the database's clock.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct NodeRow {
    pub id: String,
    pub role: String,
    pub host: String,
    pub pid: i64,
    pub version: String,
    pub workers: i64,
    pub started_at: String,
    pub stopped_at: Option<String>,
    /// Milliseconds since its last heartbeat.
    pub silent_ms: i64,
}

/// Nodes whose last beat is older than this long are left out of lists.
pub const FORGET_AFTER_MS: i64 = 24 * 3600 * 1000;

#[derive(Debug, Clone)]
pub struct NodeStore(Backend<sqlite::NodeStore, postgres::NodeStore>);

impl NodeStore {
    pub fn new(database: &Database) -> NodeStore {
        NodeStore(database.map(sqlite::NodeStore::new, postgres::NodeStore::new))
    }

    /// The PostgreSQL implementation, which also carries the nodes' notices; none on
    /// SQLite.
    pub fn postgres(&self) -> Option<&postgres::NodeStore> {
        match &self.0 {
            Backend::Postgres(store) => Some(store),
            Backend::Sqlite(_) => None,
        }
    }

    /// Records this node as started (again, if its id was seen before).
    pub async fn register(&self, node: &NewNode<'_>) -> StoreResult<()> {
        on_backend!(&self.0, store => store.register(node).await)
    }

    /// This node lives.
    pub async fn beat(&self, id: &str) -> StoreResult<()> {
        on_backend!(&self.0, store => store.beat(id).await)
    }

    /// This node stopped on purpose.
    pub async fn stopped(&self, id: &str) -> StoreResult<()> {
        on_backend!(&self.0, store => store.stopped(id).await)
    }

    /// The nodes that beat within [`FORGET_AFTER_MS`], newest first.
    pub async fn list(&self) -> StoreResult<Vec<NodeRow>> {
        on_backend!(&self.0, store => store.list().await)
    }
}
