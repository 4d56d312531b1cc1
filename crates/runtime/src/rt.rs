use nix::errno::Errno;
use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::sys::mman::{MlockAllFlags, mlockall};
use nix::unistd::Pid;
use serde::{Serialize, Serializer};

/// Why the OS refused a real-time request: its errno (in `latency.json` and
/// on the terminal, as the OS describes it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("{}", .0.desc())]
pub struct Refused(pub Errno);

impl Serialize for Refused {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// What a process asks of the OS for real-time operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RtRequest {
    /// Pin to this CPU.
    pub cpu: Option<usize>,
    /// SCHED_FIFO at this priority (1–99).
    pub fifo_priority: Option<i32>,
    /// Lock all current and future memory (no page faults in the cycle).
    pub mlockall: bool,
}

/// What the OS granted, per request: `None` = not asked, `Some(Ok)` = granted,
/// `Some(Err(reason))` = refused. Recorded in `latency.json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Default)]
pub struct Granted {
    /// CPU affinity.
    pub affinity: Option<Result<usize, Refused>>,
    /// SCHED_FIFO priority.
    pub sched_fifo: Option<Result<i32, Refused>>,
    /// mlockall.
    pub mlockall: Option<Result<(), Refused>>,
    /// Timer slack (ns): always asked for, 1 ns, so that absolute sleeps are not
    /// rounded up by the default 50 µs.
    pub timer_slack_ns: Option<Result<u64, Refused>>,
}

impl Granted {
    /// One line for the terminal: what was asked and what was granted.
    #[must_use]
    pub fn describe(&self) -> String {
        let part = |name: &str, r: &Option<Result<String, Refused>>| match r {
            None => format!("{name}: not requested"),
            Some(Ok(v)) => format!("{name}: granted ({v})"),
            Some(Err(e)) => format!("{name}: REFUSED ({e})"),
        };
        [
            part(
                "affinity",
                &self.affinity.map(|r| r.map(|c| format!("cpu {c}"))),
            ),
            part(
                "SCHED_FIFO",
                &self.sched_fifo.map(|r| r.map(|p| format!("priority {p}"))),
            ),
            part(
                "mlockall",
                &self.mlockall.map(|r| r.map(|()| "locked".to_string())),
            ),
            part(
                "timer slack",
                &self.timer_slack_ns.map(|r| r.map(|ns| format!("{ns} ns"))),
            ),
        ]
        .join(", ")
    }
}

impl RtRequest {
    /// Applies the request to the calling process. Never fails: whatever is refused
    /// is reported in [`Granted`], and the process runs on without it.
    #[must_use]
    pub fn apply(&self) -> Granted {
        let mut g = Granted::default();
        if let Some(cpu) = self.cpu {
            g.affinity = Some(pin_to(cpu).map(|()| cpu));
        }
        if self.mlockall {
            g.mlockall = Some(
                mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE).map_err(Refused),
            );
        }
        if let Some(prio) = self.fifo_priority {
            g.sched_fifo = Some(set_fifo(prio).map(|()| prio));
        }
        g.timer_slack_ns = Some(set_timer_slack(TIMER_SLACK_NS));
        g
    }
}

/// Pins the calling thread (and the threads it starts after) to `cpu` alone.
///
/// # Errors
/// A cpu out of range or not allowed to this process.
pub fn pin_to(cpu: usize) -> Result<(), Refused> {
    let mut set = CpuSet::new();
    set.set(cpu)
        .and_then(|()| sched_setaffinity(Pid::from_raw(0), &set))
        .map_err(Refused)
}

/// The cpus the calling thread may run on (none if the kernel will not say).
#[must_use]
pub fn usable_cpus() -> Vec<usize> {
    sched_getaffinity(Pid::from_raw(0))
        .map(|set| {
            (0..CpuSet::count())
                .filter(|&c| set.is_set(c).unwrap_or(false))
                .collect()
        })
        .unwrap_or_default()
}

/// The timer slack every role asks for (ns).
pub const TIMER_SLACK_NS: u64 = 1;

/// Sets the calling thread's timer slack and reads back what the kernel holds.
#[allow(unsafe_code)]
fn set_timer_slack(ns: u64) -> Result<u64, Refused> {
    // SAFETY: PR_SET_TIMERSLACK / PR_GET_TIMERSLACK take plain integers.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) };
    if rc != 0 {
        return Err(Refused(Errno::last()));
    }
    // SAFETY: as above; the result is the slack in ns.
    let now = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) };
    if now < 0 {
        Err(Refused(Errno::last()))
    } else {
        Ok(now as u64)
    }
}

#[allow(unsafe_code)]
fn set_fifo(priority: i32) -> Result<(), Refused> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `param` is a valid sched_param for the call's duration; pid 0 is the
    // calling thread's process.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(Refused(Errno::last()))
    }
}
