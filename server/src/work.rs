//! What the domain services share with the worker pool that runs their work: a way to
//! say there is new work, and to tell a worker busy with study members that a single job
//! is waiting for it.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::Notify;

/// Wakes an idle worker: a job or a study member was queued.
#[derive(Debug, Clone, Default)]
pub struct Wake {
    notify: Arc<Notify>,
    /// How many single jobs were queued in this process, ever: a worker running study
    /// members compares it with the count it saw before it claimed them.
    jobs: Arc<AtomicU64>,
}

impl Wake {
    /// Study members were queued.
    pub fn wake(&self) {
        self.notify.notify_one();
    }

    /// A single job was queued: a worker takes it before more members.
    pub fn job_queued(&self) {
        self.jobs.fetch_add(1, Ordering::SeqCst);
        self.notify.notify_one();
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
