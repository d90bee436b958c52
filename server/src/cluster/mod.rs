//! The nodes that share one database: who they are and whether they live (a heartbeat
//! in the `nodes` table), and on PostgreSQL what they tell each other — new work, a
//! job's progress and changes, a study's changes — so that an idle worker on any node
//! wakes on a submission to another, an SSE stream on one node follows a run on
//! another, and a cancel sent to one stops the run wherever it is.

pub mod store;

use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};
use tokio_util::sync::CancellationToken;
use utoipa::ToSchema;

use self::store::{NewNode, NodeRow, NodeStore};
use crate::db::StoreResult;
use crate::jobs::events::{Events, JobEvent};
use crate::jobs::store::JobStore;
use crate::jobs::worker::{StopReason, Workers};
use crate::studies::events::StudyEvents;
use crate::work::{Notice, Relay, Wake};

/// What a node does: serve the HTTP API, run jobs, or both.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// The HTTP API, no workers: submissions queue for the worker nodes.
    Api,
    /// Workers only; HTTP serves health, readiness and metrics.
    Worker,
    /// Both (one machine, or a small team's every node).
    All,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Api => "api",
            Role::Worker => "worker",
            Role::All => "all",
        }
    }

    pub fn serves_api(self) -> bool {
        self != Role::Worker
    }

    pub fn runs_workers(self) -> bool {
        self != Role::Api
    }
}

/// How often a node beats; a node silent for [`NODE_LEASE`] is gone.
pub const BEAT: Duration = Duration::from_secs(2);
/// A node silent this long is reported gone (its runs' leases have run out too).
pub const NODE_LEASE: Duration = Duration::from_secs(10);
/// Notices waiting to be sent; beyond it they are dropped (receivers poll too).
const OUTBOX: usize = 4096;

/// This node.
#[derive(Debug, Clone)]
pub struct Node {
    /// Also the prefix of its workers' lease owners (`{id}/worker-{n}`).
    pub id: String,
    pub role: Role,
    pub host: String,
    pub workers: usize,
}

/// A node as the admin endpoint lists it.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct NodeView {
    pub id: String,
    pub role: String,
    pub host: String,
    pub pid: i64,
    pub version: String,
    pub workers: i64,
    pub started_at: String,
    /// When it stopped on purpose; absent while it runs or after it died.
    pub stopped_at: Option<String>,
    /// Seconds since its last heartbeat, by the database's clock.
    pub last_seen_s: f64,
    /// It beat within the node lease and did not stop.
    pub alive: bool,
    /// This node is the one answering.
    pub this_node: bool,
    /// Jobs its workers hold the lease of.
    pub running_jobs: Vec<String>,
}

/// The node's name for itself: the machine's host name.
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|name| name.trim().to_string())
        .filter(|name| !name.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".to_string())
}

/// This node among the others: its heartbeat, and what it tells and hears.
#[derive(Clone)]
pub struct Cluster {
    store: NodeStore,
    /// Which jobs each node runs.
    jobs: JobStore,
    node: Arc<Node>,
    /// PostgreSQL: notices to send.
    outbox: Option<tokio::sync::mpsc::Sender<String>>,
    /// Their receiver, and where the other nodes' notices go, until [`Cluster::start`]
    /// hands them to the tasks that send and listen.
    pending: Arc<std::sync::Mutex<Pending>>,
}

#[derive(Default)]
struct Pending {
    unsent: Option<tokio::sync::mpsc::Receiver<String>>,
    inbox: Option<Inbox>,
}

/// A notice and the node it came from.
#[derive(Debug, Serialize, Deserialize)]
struct Envelope {
    node: String,
    #[serde(flatten)]
    notice: Notice,
}

impl Relay for Cluster {
    fn tell(&self, notice: Notice) {
        let Some(outbox) = &self.outbox else {
            return;
        };
        let envelope = Envelope {
            node: self.node.id.clone(),
            notice,
        };
        let payload = serde_json::to_string(&envelope).expect("notices serialise");
        if outbox.try_send(payload).is_err() {
            tracing::debug!("the notice outbox is full; a notice is dropped");
        }
    }
}

/// What a notice from another node reaches here.
pub struct Inbox {
    pub events: Events,
    pub wake: Wake,
    pub study_events: StudyEvents,
    pub jobs: JobStore,
    pub workers: Workers,
}

impl Cluster {
    /// This node on `store`'s database; on PostgreSQL with an outbox for notices, which
    /// [`Cluster::start`] begins to send.
    pub fn new(store: NodeStore, jobs: JobStore, node: Node) -> Cluster {
        let (sender, receiver) = match store.postgres() {
            Some(_) => {
                let (sender, receiver) = tokio::sync::mpsc::channel(OUTBOX);
                (Some(sender), Some(receiver))
            }
            None => (None, None),
        };
        Cluster {
            store,
            jobs,
            node: Arc::new(node),
            outbox: sender,
            pending: Arc::new(std::sync::Mutex::new(Pending {
                unsent: receiver,
                inbox: None,
            })),
        }
    }

    /// Where the other nodes' notices go, once started; set before [`Cluster::start`].
    pub fn deliver_to(&self, inbox: Inbox) {
        self.pending().inbox = Some(inbox);
    }

    fn pending(&self) -> std::sync::MutexGuard<'_, Pending> {
        self.pending
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    pub fn node(&self) -> &Node {
        &self.node
    }

    /// Says this node started, then beats every [`BEAT`] until `shutdown`, and says it
    /// stopped; on PostgreSQL sends this node's notices and hands the others' to the
    /// inbox [`Cluster::deliver_to`] set.
    pub async fn start(
        &self,
        shutdown: CancellationToken,
    ) -> StoreResult<Vec<tokio::task::JoinHandle<()>>> {
        let node = &self.node;
        self.store
            .register(&NewNode {
                id: &node.id,
                role: node.role.as_str(),
                host: &node.host,
                pid: i64::from(std::process::id()),
                version: env!("CARGO_PKG_VERSION"),
                workers: node.workers as i64,
            })
            .await?;
        let mut tasks = vec![tokio::spawn(self.clone().beat(shutdown.clone()))];
        let (unsent, inbox) = {
            let mut pending = self.pending();
            (pending.unsent.take(), pending.inbox.take())
        };
        if let (Some(store), Some(receiver), Some(inbox)) = (self.store.postgres(), unsent, inbox) {
            tasks.push(tokio::spawn(send(
                store.clone(),
                receiver,
                shutdown.clone(),
            )));
            tasks.push(tokio::spawn(listen(
                store.clone(),
                node.id.clone(),
                inbox,
                shutdown,
            )));
        }
        Ok(tasks)
    }

    async fn beat(self, shutdown: CancellationToken) {
        let mut tick = tokio::time::interval(BEAT);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                _ = tick.tick() => {}
                _ = shutdown.cancelled() => break,
            }
            if let Err(error) = self.store.beat(&self.node.id).await {
                tracing::warn!(%error, "the node's heartbeat failed; retrying");
            }
        }
        if let Err(error) = self.store.stopped(&self.node.id).await {
            tracing::warn!(%error, "cannot record that this node stopped");
        }
    }

    /// The nodes of the database, newest first, each with the jobs it runs.
    pub async fn nodes(&self) -> StoreResult<Vec<NodeView>> {
        let rows = self.store.list().await?;
        let running = self.jobs.running_leases().await?;
        Ok(rows
            .into_iter()
            .map(|row| self.view(row, &running))
            .collect())
    }

    fn view(&self, row: NodeRow, running: &[(String, String)]) -> NodeView {
        let prefix = format!("{}/", row.id);
        let running_jobs = running
            .iter()
            .filter(|(owner, _)| owner.starts_with(&prefix))
            .map(|(_, job)| job.clone())
            .collect();
        NodeView {
            alive: row.stopped_at.is_none() && row.silent_ms < NODE_LEASE.as_millis() as i64,
            this_node: row.id == self.node.id,
            last_seen_s: row.silent_ms.max(0) as f64 / 1000.0,
            id: row.id,
            role: row.role,
            host: row.host,
            pid: row.pid,
            version: row.version,
            workers: row.workers,
            started_at: row.started_at,
            stopped_at: row.stopped_at,
            running_jobs,
        }
    }
}

/// Sends this node's notices in order until shutdown; one that cannot be sent (the
/// database is out of reach) is dropped: receivers poll the database too.
async fn send(
    store: store::postgres::NodeStore,
    mut outbox: tokio::sync::mpsc::Receiver<String>,
    shutdown: CancellationToken,
) {
    loop {
        let payload = tokio::select! {
            payload = outbox.recv() => match payload {
                Some(payload) => payload,
                None => return,
            },
            _ = shutdown.cancelled() => return,
        };
        if let Err(error) = store.notify(&payload).await {
            tracing::debug!(%error, "a notice to the other nodes was not sent");
        }
    }
}

/// How long a listener that could not connect waits before it tries again.
const LISTEN_RETRY: Duration = Duration::from_secs(1);

/// Hands the other nodes' notices to `inbox` until shutdown, reconnecting after the
/// database comes back.
async fn listen(
    store: store::postgres::NodeStore,
    this_node: String,
    inbox: Inbox,
    shutdown: CancellationToken,
) {
    while !shutdown.is_cancelled() {
        let mut listener = match store.listen().await {
            Ok(listener) => listener,
            Err(error) => {
                tracing::warn!(%error, "cannot listen for the other nodes; retrying");
                tokio::select! {
                    _ = tokio::time::sleep(LISTEN_RETRY) => continue,
                    _ = shutdown.cancelled() => return,
                }
            }
        };
        loop {
            let received = tokio::select! {
                received = listener.try_recv() => received,
                _ = shutdown.cancelled() => return,
            };
            match received {
                Ok(Some(notification)) => {
                    match serde_json::from_str::<Envelope>(notification.payload()) {
                        Ok(envelope) if envelope.node != this_node => {
                            inbox.receive(envelope.notice).await;
                        }
                        Ok(_) => {}
                        Err(error) => tracing::warn!(%error, "an unreadable notice"),
                    }
                }
                // The connection was lost; the next try_recv reconnects.
                Ok(None) => tracing::warn!("the notice connection was lost; reconnecting"),
                Err(error) => {
                    tracing::warn!(%error, "listening for the other nodes failed; reconnecting");
                    break;
                }
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(LISTEN_RETRY) => {}
            _ = shutdown.cancelled() => return,
        }
    }
}

impl Inbox {
    async fn receive(&self, notice: Notice) {
        match notice {
            Notice::JobQueued => self.wake.job_queued_here(),
            Notice::MembersQueued => self.wake.wake_here(),
            Notice::JobProgress { id, progress } => {
                self.events.deliver(JobEvent::progress(&id, progress));
            }
            Notice::JobChanged { id } => match self.jobs.get(&id).await {
                Ok(Some(row)) => {
                    if row.status == crate::jobs::model::JobStatus::Cancelled {
                        self.workers.stop_run(&id, StopReason::Cancelled);
                    }
                    self.events.deliver(JobEvent::status(&row));
                }
                Ok(None) => self.deleted(&id),
                Err(error) => tracing::warn!(job = %id, %error, "cannot read a changed job"),
            },
            Notice::JobDeleted { id } => self.deleted(&id),
            Notice::StudyChanged { id } => self.study_events.changed_here(&id),
        }
    }

    fn deleted(&self, id: &str) {
        self.workers.stop_run(id, StopReason::Cancelled);
        self.events.deliver(JobEvent::deleted(id));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::Database;

    #[test]
    fn a_notice_travels_as_json_with_its_node() {
        for notice in [
            Notice::JobQueued,
            Notice::MembersQueued,
            Notice::JobProgress {
                id: "j1".to_string(),
                progress: 0.25,
            },
            Notice::JobChanged {
                id: "j2".to_string(),
            },
            Notice::JobDeleted {
                id: "j3".to_string(),
            },
            Notice::StudyChanged {
                id: "s1".to_string(),
            },
        ] {
            let text = serde_json::to_string(&Envelope {
                node: "n1".to_string(),
                notice: notice.clone(),
            })
            .unwrap();
            assert!(text.len() < 200, "far below NOTIFY's 8000 bytes: {text}");
            let back: Envelope = serde_json::from_str(&text).unwrap();
            assert_eq!((back.node.as_str(), back.notice), ("n1", notice));
        }
    }

    #[tokio::test]
    async fn a_node_is_listed_alive_with_the_jobs_its_workers_lease_and_gone_once_stopped() {
        let database = Database::in_memory().await.unwrap();
        let jobs = JobStore::new(&database);
        let cluster = Cluster::new(
            NodeStore::new(&database),
            jobs.clone(),
            Node {
                id: "node-a".to_string(),
                role: Role::All,
                host: "bench".to_string(),
                workers: 2,
            },
        );
        sqlx::query(
            "INSERT INTO jobs (id, status, analysis, scenario, owner, lease_owner) VALUES \
             ('mine', 'running', 'transient', '{}', 'u', 'node-a/worker-1'), \
             ('other', 'running', 'transient', '{}', 'u', 'node-ab/worker-0'), \
             ('waiting', 'queued', 'transient', '{}', 'u', NULL)",
        )
        .execute(&database.sqlite().writer)
        .await
        .unwrap();
        let shutdown = CancellationToken::new();
        let tasks = cluster.start(shutdown.clone()).await.unwrap();
        let nodes = cluster.nodes().await.unwrap();
        assert_eq!(nodes.len(), 1);
        let node = &nodes[0];
        assert_eq!(
            (node.id.as_str(), node.role.as_str(), node.host.as_str()),
            ("node-a", "all", "bench")
        );
        assert_eq!(node.pid, i64::from(std::process::id()));
        assert!(node.alive && node.this_node && node.stopped_at.is_none());
        assert_eq!(
            node.running_jobs,
            vec!["mine".to_string()],
            "node-ab's job is not node-a's"
        );
        shutdown.cancel();
        for task in tasks {
            task.await.unwrap();
        }
        let nodes = cluster.nodes().await.unwrap();
        assert!(!nodes[0].alive && nodes[0].stopped_at.is_some());
    }
}
