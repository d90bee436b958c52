//! The threads that turn stored blocks into columns and text: one per CPU, at background
//! priority ([`crate::priority`]). A trace's CSV or JSON is formatted a piece at a time on
//! them, never on the async runtime's threads, so that requests beside a full trace wait
//! neither for a runtime thread nor for the CPU.

use std::panic::AssertUnwindSafe;
use std::sync::Arc;

/// A fixed number of formatting threads shared by every trace being read: at most that many
/// pieces are formatted at once, and the others wait their turn in the order they came.
#[derive(Clone)]
pub struct Formatters {
    pool: Arc<rayon::ThreadPool>,
}

impl std::fmt::Debug for Formatters {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Formatters")
            .field("threads", &self.pool.current_num_threads())
            .finish()
    }
}

impl Formatters {
    /// `threads` formatting threads (at least one).
    pub fn new(threads: usize) -> Formatters {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads.max(1))
            .thread_name(|n| format!("csdlab-format-{n}"))
            .start_handler(|_| crate::priority::lower_this_thread())
            .build()
            .expect("the formatting threads start");
        Formatters {
            pool: Arc::new(pool),
        }
    }

    /// One formatting thread per CPU.
    pub fn per_cpu() -> Formatters {
        Formatters::new(std::thread::available_parallelism().map_or(1, |n| n.get()))
    }

    /// Runs `work` on a formatting thread and returns what it returns; a panic in `work`
    /// is the caller's panic, as with `spawn_blocking`.
    pub async fn run<T: Send + 'static>(&self, work: impl FnOnce() -> T + Send + 'static) -> T {
        let (sender, receiver) = tokio::sync::oneshot::channel();
        self.pool.spawn(move || {
            let _ = sender.send(std::panic::catch_unwind(AssertUnwindSafe(work)));
        });
        match receiver.await.expect("a formatting thread answers") {
            Ok(value) => value,
            Err(panic) => std::panic::resume_unwind(panic),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;

    use super::*;

    #[tokio::test]
    async fn no_more_pieces_are_formatted_at_once_than_there_are_threads() {
        let formatters = Formatters::new(2);
        let (running, most) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
        let work = (0..8).map(|_| {
            let (running, most) = (Arc::clone(&running), Arc::clone(&most));
            formatters.run(move || {
                let now = running.fetch_add(1, Ordering::SeqCst) + 1;
                most.fetch_max(now, Ordering::SeqCst);
                std::thread::sleep(Duration::from_millis(20));
                running.fetch_sub(1, Ordering::SeqCst);
                // Off the runtime: no runtime is entered on a formatting thread.
                tokio::runtime::Handle::try_current().is_err()
            })
        });
        let off_runtime = futures_util::future::join_all(work).await;
        assert_eq!(off_runtime, vec![true; 8]);
        assert!(most.load(Ordering::SeqCst) <= 2, "{most:?} at once");
    }

    #[cfg(target_os = "linux")]
    #[tokio::test]
    async fn formatting_threads_run_at_background_priority() {
        let before = crate::priority::this_threads_nice();
        let nice = Formatters::new(1)
            .run(crate::priority::this_threads_nice)
            .await;
        assert_eq!(nice, crate::priority::BACKGROUND_NICE.max(before));
    }

    #[tokio::test]
    async fn a_panic_in_the_work_is_the_callers() {
        let formatters = Formatters::new(1);
        let caught = tokio::spawn(async move { formatters.run(|| panic!("bad piece")).await })
            .await
            .unwrap_err();
        assert!(caught.is_panic());
    }
}
