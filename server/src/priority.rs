//! Work that can wait: threads below the async runtime's priority, so that long CPU work
//! (the text of a full trace) takes the CPU that requests leave over and a request that
//! wakes up does not wait behind it.

/// The nice value of background threads. The runtime's threads keep 0: when both are
/// busy a nice-0 thread gets about nine times the CPU of a nice-10 one (the kernel's
/// weights are 1024 and 110), and a waking one is picked ahead of it.
pub const BACKGROUND_NICE: i32 = 10;

/// Lowers the calling thread's priority to [`BACKGROUND_NICE`]; a thread cannot raise it
/// back without privilege, so only threads that do nothing else should call this.
///
/// On Linux a nice value belongs to a thread (`setpriority` with `who` 0 names the caller);
/// elsewhere it belongs to the process, which must keep its priority, so nothing is done.
pub fn lower_this_thread() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: setpriority only changes the calling thread's scheduling weight.
        let result = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, BACKGROUND_NICE) };
        if result != 0 {
            let error = std::io::Error::last_os_error();
            tracing::warn!(%error, "cannot lower a background thread's priority");
        }
    }
}

#[cfg(all(test, target_os = "linux"))]
pub fn this_threads_nice() -> i32 {
    // SAFETY: getpriority only reads the calling thread's nice value.
    unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    #[test]
    fn only_the_calling_thread_is_lowered() {
        let before = this_threads_nice();
        let lowered = std::thread::spawn(|| {
            lower_this_thread();
            this_threads_nice()
        })
        .join()
        .unwrap();
        assert_eq!(lowered, BACKGROUND_NICE.max(before));
        assert_eq!(this_threads_nice(), before);
    }
}
