//! Where this process runs: pinned to the ping side's CPU for a case, or free on
//! every CPU again before it starts a cell (whose roles inherit it where their
//! config pins none).

use deltacell_runtime::RtRequest;

/// Pins this process to `cpu`.
pub(crate) fn pin(cpu: usize) {
    let _ = RtRequest {
        cpu: Some(cpu),
        fifo_priority: None,
        mlockall: false,
    }
    .apply();
}

/// Back to every CPU, so that the cell's unpinned roles (started from here) are free.
pub(crate) fn unpin() {
    let mut set = nix::sched::CpuSet::new();
    let cores = std::fs::read_to_string("/sys/devices/system/cpu/online")
        .ok()
        .and_then(|s| {
            s.trim()
                .rsplit(['-', ','])
                .next()
                .and_then(|v| v.parse::<usize>().ok())
        })
        .unwrap_or(0);
    for c in 0..=cores {
        let _ = set.set(c);
    }
    let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
}
