//! CPU priority of the reasoning threads (issue 15 item 9): MoPR keeps every core busy for
//! seconds per scene, while the API must answer pose queries within milliseconds and a capture
//! within 100 ms. The worker and its rayon pool run at a lower scheduling priority (a higher
//! nice value), so the kernel runs request handlers, the capture path and the camera first
//! whenever they are ready, and gives reasoning everything left over. Linux applies a nice
//! value per thread (`setpriority(PRIO_PROCESS, tid, …)`); elsewhere this does nothing.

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
}
