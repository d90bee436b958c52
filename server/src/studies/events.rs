//! Which studies changed, pushed to SSE subscribers, who read the study's counts again.

use serde::Serialize;
use utoipa::ToSchema;

use super::results::Counts;
use crate::work::{Notice, Relay, RelaySlot};

/// Changes lagging subscribers may miss (they re-read the study anyway).
const EVENT_BUFFER: usize = 1024;

/// Where study changes (a member finished, a round added, the study finished, cancelled
/// or deleted) are announced in this process, by study id.
#[derive(Debug, Clone)]
pub struct StudyEvents {
    sender: tokio::sync::broadcast::Sender<String>,
    /// The other nodes, whose subscribers follow studies whose members run here.
    relay: RelaySlot,
}

impl Default for StudyEvents {
    fn default() -> Self {
        StudyEvents {
            sender: tokio::sync::broadcast::channel(EVENT_BUFFER).0,
            relay: RelaySlot::default(),
        }
    }
}

impl StudyEvents {
    /// A change on this node: its subscribers and the other nodes hear of it.
    pub fn changed(&self, id: &str) {
        self.relay
            .tell(|| Notice::StudyChanged { id: id.to_string() });
        self.changed_here(id);
    }

    /// A change another node told of.
    pub fn changed_here(&self, id: &str) {
        // No subscriber is not an error.
        let _ = self.sender.send(id.to_string());
    }

    /// Tells the other nodes of every change.
    pub fn relay_to(&self, relay: std::sync::Arc<dyn Relay>) {
        self.relay.set(relay);
    }

    pub fn subscribe(&self) -> tokio::sync::broadcast::Receiver<String> {
        self.sender.subscribe()
    }
}

/// The data of one study SSE event: `progress` while it runs, `status` when it ends.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct StudyEvent {
    pub id: String,
    pub status: String,
    pub progress: f64,
    pub members_total: u64,
    pub counts: Counts,
}
