//! Job progress and status changes, pushed to SSE subscribers.

use serde::Serialize;
use utoipa::ToSchema;

use super::model::{JobRow, JobStatus};
use crate::work::{Notice, Relay, RelaySlot};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    Progress,
    Status,
    /// The job is gone: its streams end without a further event.
    Deleted,
}

impl EventKind {
    pub fn name(self) -> &'static str {
        match self {
            EventKind::Progress => "progress",
            EventKind::Status => "status",
            EventKind::Deleted => "deleted",
        }
    }
}

/// The data of one SSE event (`progress` or `status`).
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct JobEvent {
    #[serde(skip)]
    pub kind: EventKind,
    pub id: String,
    pub status: JobStatus,
    pub progress: f64,
    pub error: Option<String>,
}

impl JobEvent {
    pub fn status(row: &JobRow) -> JobEvent {
        JobEvent {
            kind: EventKind::Status,
            id: row.id.clone(),
            status: row.status,
            progress: row.progress,
            error: row.error.clone(),
        }
    }

    pub fn progress(id: &str, progress: f64) -> JobEvent {
        JobEvent {
            kind: EventKind::Progress,
            id: id.to_string(),
            status: JobStatus::Running,
            progress,
            error: None,
        }
    }

    pub fn deleted(id: &str) -> JobEvent {
        JobEvent {
            kind: EventKind::Deleted,
            id: id.to_string(),
            status: JobStatus::Cancelled,
            progress: 0.0,
            error: None,
        }
    }

    /// The last event a subscriber of this job gets.
    pub fn is_final(&self) -> bool {
        self.kind == EventKind::Status && self.status.is_finished()
    }
}

/// Events lagging subscribers may miss (they re-read the job then).
const EVENT_BUFFER: usize = 1024;

/// Where job events are published and subscribed to, in this process; published ones
/// are told to the other nodes too (their subscribers follow a job that runs here).
#[derive(Debug, Clone)]
pub struct Events {
    sender: tokio::sync::broadcast::Sender<JobEvent>,
    relay: RelaySlot,
}

impl Default for Events {
    fn default() -> Self {
        Events {
            sender: tokio::sync::broadcast::channel(EVENT_BUFFER).0,
            relay: RelaySlot::default(),
        }
    }
}

impl Events {
    /// An event of this node: its subscribers get it, and the other nodes hear of it.
    pub fn publish(&self, event: JobEvent) {
        self.relay.tell(|| match event.kind {
            EventKind::Progress => Notice::JobProgress {
                id: event.id.clone(),
                progress: event.progress,
            },
            EventKind::Status => Notice::JobChanged {
                id: event.id.clone(),
            },
            EventKind::Deleted => Notice::JobDeleted {
                id: event.id.clone(),
            },
        });
        self.deliver(event);
    }

    /// An event another node told of: this node's subscribers get it.
    pub fn deliver(&self, event: JobEvent) {
        // No subscriber is not an error.
        let _ = self.sender.send(event);
    }

    /// Tells the other nodes of every published event.
    pub fn relay_to(&self, relay: std::sync::Arc<dyn Relay>) {
        self.relay.set(relay);
    }

    pub fn subscribe(&self) -> tokio::sync::broadcast::Receiver<JobEvent> {
        self.sender.subscribe()
    }
}
