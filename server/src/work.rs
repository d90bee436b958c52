//! What the domain services share with the worker pool that runs their work: a way to
//! say there is new work, and to tell a worker busy with study members that a single job
//! is waiting for it; and what this node tells the other nodes of its database.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, OnceLock};

use serde::{Deserialize, Serialize};
use tokio::sync::Notify;

/// What one node tells the others that share its database (PostgreSQL's NOTIFY carries
/// it): new work, a job's progress and changes, a study's changes. Small: a receiver
/// reads what it needs from the database.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "notice", rename_all = "snake_case")]
pub enum Notice {
    JobQueued,
    MembersQueued,
    JobProgress {
        id: String,
        progress: f64,
    },
    /// The job's status changed (read it again); a cancelled job's run stops.
    JobChanged {
        id: String,
    },
    JobDeleted {
        id: String,
    },
    StudyChanged {
        id: String,
    },
}

/// Passes this node's notices on to the other nodes (none on SQLite: one node).
pub trait Relay: Send + Sync + 'static {
    fn tell(&self, notice: Notice);
}

/// A relay set once, at wiring, and shared by every clone of what holds it.
#[derive(Clone, Default)]
pub struct RelaySlot(Arc<OnceLock<Arc<dyn Relay>>>);

impl std::fmt::Debug for RelaySlot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.get().is_some() {
            "RelaySlot(set)"
        } else {
            "RelaySlot(empty)"
        })
    }
}

impl RelaySlot {
    pub fn set(&self, relay: Arc<dyn Relay>) {
        if self.0.set(relay).is_err() {
            tracing::warn!("a relay was set twice; the first stays");
        }
    }

    pub fn tell(&self, notice: impl FnOnce() -> Notice) {
        if let Some(relay) = self.0.get() {
            relay.tell(notice());
        }
    }
}

/// Wakes an idle worker: a job or a study member was queued.
#[derive(Debug, Clone, Default)]
pub struct Wake {
    notify: Arc<Notify>,
    /// How many single jobs were queued in this process, ever: a worker running study
    /// members compares it with the count it saw before it claimed them.
    jobs: Arc<AtomicU64>,
    /// The other nodes, whose idle workers wake too.
    relay: RelaySlot,
}

impl Wake {
    /// Study members were queued.
    pub fn wake(&self) {
        self.wake_here();
        self.relay.tell(|| Notice::MembersQueued);
    }

    /// A single job was queued: a worker takes it before more members.
    pub fn job_queued(&self) {
        self.job_queued_here();
        self.relay.tell(|| Notice::JobQueued);
    }

    /// Study members were queued by another node.
    pub fn wake_here(&self) {
        self.notify.notify_one();
    }

    /// A single job was queued by another node.
    pub fn job_queued_here(&self) {
        self.jobs.fetch_add(1, Ordering::SeqCst);
        self.notify.notify_one();
    }

    /// Tells the other nodes of new work too.
    pub fn relay_to(&self, relay: Arc<dyn Relay>) {
        self.relay.set(relay);
    }

    /// The count [`Wake::job_queued`] raises.
    pub fn jobs_queued(&self) -> u64 {
        self.jobs.load(Ordering::SeqCst)
    }

    pub async fn woken(&self) {
        self.notify.notified().await;
    }
}

/// Work the pool runs when no single job is queued (study members).
pub trait MoreWork: Send + Sync + 'static {
    /// Claims and runs a group of members for worker `owner`, until they are done or a
    /// single job is queued (the [`Wake::jobs_queued`] count moves past `jobs_seen`, read
    /// before the worker found no job waiting); false if there was nothing to run.
    fn run_some<'a>(
        &'a self,
        owner: &'a str,
        jobs_seen: u64,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = bool> + Send + 'a>>;
}
