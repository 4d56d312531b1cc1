//! Keeping a core awake: a SCHED_IDLE busy loop on it, the user-space form of
//! `idle=poll`.
//!
//! On a VM an idle vCPU halts (HLT exits to the host), and waking it for a timer
//! or an interrupt costs tens of µs with a millisecond tail; a busy vCPU does not
//! halt. A SCHED_IDLE thread runs only when nothing else on its core wants to, so
//! the cell's roles (SCHED_FIFO or SCHED_OTHER) and every other program preempt it
//! at once; what it costs is the core's power, and 100 % of the core in `top`.

use std::sync::mpsc;

use nix::errno::Errno;

use crate::Refused;

/// Starts a thread that keeps the calling thread's core busy at SCHED_IDLE for
/// the rest of the process, and waits until it runs there. The thread inherits
/// the process's affinity: call this after pinning, or it wanders.
///
/// # Errors
/// The OS refused SCHED_IDLE (or a thread): the thread is not left running.
pub fn keep_core_awake() -> Result<(), Refused> {
    let (tx, rx) = mpsc::sync_channel(1);
    std::thread::Builder::new()
        .name("keep-awake".into())
        .spawn(move || {
            let r = set_idle();
            let ok = r.is_ok();
            let _ = tx.send(r);
            if ok {
                spin_forever();
            }
        })
        .map_err(|e| Refused(e.raw_os_error().map_or(Errno::EAGAIN, Errno::from_raw)))?;
    rx.recv().unwrap_or(Err(Refused(Errno::ECHILD)))
}

/// A loop the vCPU keeps executing. No `pause`: a hypervisor's pause-loop exiting
/// would take it for a lock waiter and schedule the vCPU out, which is what this
/// thread is there to prevent.
fn spin_forever() -> ! {
    let mut x = 0u64;
    loop {
        x = std::hint::black_box(x.wrapping_add(1));
    }
}

/// Puts the calling thread under SCHED_IDLE.
#[allow(unsafe_code)]
fn set_idle() -> Result<(), Refused> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `param` is a valid sched_param for the call; pid 0 is the calling
    // thread (Linux applies the policy per thread).
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(Refused(Errno::last()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_keeper_runs_at_sched_idle_and_leaves_the_caller_as_it_was() {
        // SAFETY (both reads): sched_getscheduler takes a plain pid.
        #[allow(unsafe_code)]
        let before = unsafe { libc::sched_getscheduler(0) };
        keep_core_awake().expect("SCHED_IDLE needs no privilege");
        #[allow(unsafe_code)]
        let after = unsafe { libc::sched_getscheduler(0) };
        assert_eq!(before, after, "the caller's policy is untouched");
        // The keeper is a thread of this process named keep-awake, at SCHED_IDLE
        // (policy 5 in /proc/<pid>/task/<tid>/stat, field 41).
        let tasks = std::fs::read_dir("/proc/self/task").unwrap();
        let idle = tasks.filter_map(Result::ok).any(|t| {
            let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
            let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
            let after_name = stat.rsplit_once(')').map_or("", |(_, r)| r);
            // Fields after the name start at field 3 (state).
            let policy = after_name.split_whitespace().nth(41 - 3);
            comm.trim() == "keep-awake" && policy == Some("5")
        });
        assert!(idle, "no keep-awake thread at SCHED_IDLE");
    }
}
