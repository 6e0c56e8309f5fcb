//! CPU priority of the reasoning threads (issue 15 item 9): MoPR keeps every core busy for
//! seconds per scene, while the API must answer pose queries within milliseconds and a capture
//! within 100 ms. The worker and its rayon pool run under a lower scheduling priority
//! (`[reason] priority`, [`ReasoningPriority`]): by default Linux's `SCHED_IDLE`, so a request
//! handler, the capture path or the camera that wakes up takes a CPU from reasoning at once,
//! and reasoning gets everything left over; or a higher nice value under the normal
//! scheduler. Linux applies both per thread, and threads inherit them from the thread that
//! spawns them; elsewhere this does nothing.

pub use crate::config::ReasoningPriority;

/// Nice value of the reasoning threads: +10 gives them about a tenth of a core's share
/// against a nice-0 thread that wants it (CFS weights 110 against 1024), and all of it when
/// nothing else runs. An unprivileged process may always lower its own priority.
pub const REASONING_NICE: i32 = 10;

/// Lowers the calling thread's priority to nice `nice` (never raises it: a value below the
/// current one needs privileges and is left alone by the kernel with `EACCES`).
///
/// # Errors
/// The OS refused (reported by the caller, which carries on at normal priority).
#[cfg(target_os = "linux")]
pub fn lower_this_thread(nice: i32) -> std::io::Result<()> {
    // SAFETY: gettid has no preconditions; setpriority only reads its integer arguments.
    let rc = unsafe {
        let tid = libc::gettid();
        libc::setpriority(libc::PRIO_PROCESS, tid as libc::id_t, nice)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Off Linux the threads keep their priority.
///
/// # Errors
/// Never.
#[cfg(not(target_os = "linux"))]
pub fn lower_this_thread(_nice: i32) -> std::io::Result<()> {
    Ok(())
}

/// Moves the calling thread to `SCHED_IDLE` (allowed to any process: it only lowers it).
///
/// # Errors
/// The OS refused (reported by the caller).
#[cfg(target_os = "linux")]
pub fn idle_this_thread() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: pid 0 is the calling thread; the kernel only reads `param`.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Off Linux the threads keep their priority.
///
/// # Errors
/// Never.
#[cfg(not(target_os = "linux"))]
pub fn idle_this_thread() -> std::io::Result<()> {
    Ok(())
}

/// Applies `priority` to the calling thread: [`idle_this_thread`] or
/// [`lower_this_thread`]`(`[`REASONING_NICE`]`)`.
///
/// # Errors
/// The OS refused (reported by the caller, which carries on at normal priority).
pub fn lower_reasoning_thread(priority: ReasoningPriority) -> std::io::Result<()> {
    match priority {
        ReasoningPriority::Idle => idle_this_thread(),
        ReasoningPriority::Nice => lower_this_thread(REASONING_NICE),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[cfg(target_os = "linux")]
    fn nice_of_this_thread() -> i32 {
        // SAFETY: as above; errno is cleared first because -1 is also a valid nice value.
        unsafe {
            *libc::__errno_location() = 0;
            libc::getpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t)
        }
    }

    #[test]
    fn lowers_only_the_calling_thread() {
        let before = std::thread::spawn(|| {
            lower_this_thread(REASONING_NICE).unwrap();
            #[cfg(target_os = "linux")]
            assert!(nice_of_this_thread() >= REASONING_NICE);
        });
        before.join().unwrap();
        #[cfg(target_os = "linux")]
        assert!(nice_of_this_thread() < REASONING_NICE, "the test thread kept its priority");
    }

    #[test]
    fn idle_applies_to_the_calling_thread_and_its_children_only() {
        std::thread::spawn(|| {
            lower_reasoning_thread(ReasoningPriority::Idle).unwrap();
            #[cfg(target_os = "linux")]
            {
                // SAFETY: pid 0 is the calling thread.
                let policy = || unsafe { libc::sched_getscheduler(0) };
                assert_eq!(policy(), libc::SCHED_IDLE);
                let child = std::thread::spawn(policy).join().unwrap();
                assert_eq!(child, libc::SCHED_IDLE, "a thread it spawns inherits the policy");
            }
        })
        .join()
        .unwrap();
        #[cfg(target_os = "linux")]
        // SAFETY: as above.
        assert_eq!(unsafe { libc::sched_getscheduler(0) }, libc::SCHED_OTHER);
    }
}
