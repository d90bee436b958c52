//! Which studies changed, pushed to SSE subscribers, who read the study's counts again.

use serde::Serialize;
use utoipa::ToSchema;

use super::results::Counts;

/// Changes lagging subscribers may miss (they re-read the study anyway).
const EVENT_BUFFER: usize = 1024;

/// Where study changes (a member finished, a round added, the study finished, cancelled
/// or deleted) are announced in this process, by study id.
#[derive(Debug, Clone)]
pub struct StudyEvents {
    sender: tokio::sync::broadcast::Sender<String>,
}

impl Default for StudyEvents {
    fn default() -> Self {
        StudyEvents {
            sender: tokio::sync::broadcast::channel(EVENT_BUFFER).0,
        }
    }
}

impl StudyEvents {
    pub fn changed(&self, id: &str) {
        // No subscriber is not an error.
        let _ = self.sender.send(id.to_string());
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
