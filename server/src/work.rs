//! What the domain services share with the worker pool that runs their work: a way to
//! say there is new work.

use std::sync::Arc;

use tokio::sync::Notify;

/// Wakes an idle worker: a job or a study member was queued.
#[derive(Debug, Clone, Default)]
pub struct Wake(Arc<Notify>);

impl Wake {
    pub fn wake(&self) {
        self.0.notify_one();
    }

    pub async fn woken(&self) {
        self.0.notified().await;
    }
}

/// Work the pool runs when no single job is queued (study members): one batch per call.
pub trait MoreWork: Send + Sync + 'static {
    /// Claims and runs one batch for worker `owner`; false if there was nothing to run.
    fn run_one<'a>(
        &'a self,
        owner: &'a str,
    ) -> std::pin::Pin<Box<dyn std::future::Future<Output = bool> + Send + 'a>>;
}
