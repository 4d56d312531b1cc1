//! Keeping a core awake, two ways.
//!
//! On a VM an idle vCPU halts (HLT exits to the host), and waking it for a timer
//! or an interrupt costs tens of µs with a millisecond tail; a busy vCPU does not
//! halt.
//!
//! - **The kernel's idle poll** ([`IdlePoll`]): a PM QoS CPU latency request of
//!   0 µs (`/dev/cpu_dma_latency`) makes cpuidle choose its polling state on
//!   every core. A polling core also needs no interrupt to be woken (the waker
//!   sets a flag the poll loop reads), which a halted or busy one does: the
//!   lockstep cell's hand-offs to the other core get cheaper too. It needs a
//!   cpuidle driver with a poll state, and root; it covers every core.
//! - **A SCHED_IDLE busy loop** ([`keep_core_awake`]), the user-space form of
//!   `idle=poll`, on one core. It runs only when nothing else on its core wants
//!   to, so the cell's roles and every other program preempt it at once.
//!
//! Either costs the core's power, and 100 % of the core in `top`.

use std::io::Write as _;
use std::sync::mpsc;
use std::time::Duration;

use nix::errno::Errno;

use crate::{Latency, Refused, monotonic_ns, pin_to};

/// A gap between two clock reads of a busy loop this long or longer is a stall:
/// the loop did not run (the host took the vCPU, or another task the core).
pub const STALL_NS: u64 = 10_000;

/// A stall this long or longer is the host's CPU quota: a host that grants a VM
/// less than its vCPUs stops one for a whole period (100 ms) when all are busy.
/// Sharing a core with other tasks never makes one: the kernel's slices are a
/// few ms.
pub const QUOTA_STALL_NS: u64 = 50_000_000;

/// The environment variable by which the supervisor tells the roles how the
/// session keeps their cores awake ([`AwakeBy`]).
pub const AWAKE_ENV: &str = "DELTACELL_KEEP_AWAKE";

/// How a session keeps the cores of `keep_awake` roles awake, as the supervisor
/// decided it before starting them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AwakeBy {
    /// The kernel's idle poll holds every core awake: no role starts a loop.
    IdlePoll,
    /// Each role that asks (`true` or `"auto"`) starts its busy loop.
    Loop,
    /// The host has a CPU quota: `"auto"` roles keep their cores asleep, `true`
    /// ones start their loops.
    Quota,
}

impl AwakeBy {
    /// Its value in [`AWAKE_ENV`].
    #[must_use]
    pub fn env_value(self) -> &'static str {
        match self {
            Self::IdlePoll => "idle-poll",
            Self::Loop => "loop",
            Self::Quota => "quota",
        }
    }

    /// What the supervisor set in [`AWAKE_ENV`], if it did (a role started by
    /// hand has none).
    #[must_use]
    pub fn from_env() -> Option<Self> {
        let v = std::env::var(AWAKE_ENV).ok()?;
        [Self::IdlePoll, Self::Loop, Self::Quota]
            .into_iter()
            .find(|by| by.env_value() == v)
    }
}

/// Why the kernel's idle poll is not to be had here.
#[derive(Debug, thiserror::Error)]
pub enum IdlePollUnavailable {
    /// No cpuidle driver (or none with a poll state): the idle loop halts
    /// whatever latency is asked for.
    #[error("no cpuidle driver with a poll state ({0})")]
    NoDriver(String),
    /// `/dev/cpu_dma_latency` refused (it is root's).
    #[error("/dev/cpu_dma_latency: {0}")]
    Refused(std::io::Error),
}

/// A PM QoS CPU latency request of 0 µs, held as long as the value lives (the
/// kernel drops it when the file closes, on any exit of the process): the
/// kernel's idle loop polls instead of halting on every core meanwhile.
#[derive(Debug)]
pub struct IdlePoll {
    _request: std::fs::File,
}

impl IdlePoll {
    /// Asks for it.
    ///
    /// # Errors
    /// No cpuidle driver with a poll state (the request would change nothing),
    /// or the request refused.
    pub fn hold() -> Result<Self, IdlePollUnavailable> {
        let cpuidle = std::path::Path::new("/sys/devices/system/cpu");
        let driver = std::fs::read_to_string(cpuidle.join("cpuidle/current_driver"))
            .map(|d| d.trim().to_string())
            .unwrap_or_else(|_| "none".into());
        let poll = std::fs::read_to_string(cpuidle.join("cpu0/cpuidle/state0/name"))
            .is_ok_and(|n| n.trim() == "POLL");
        if driver == "none" || !poll {
            return Err(IdlePollUnavailable::NoDriver(format!("driver {driver}")));
        }
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/cpu_dma_latency")
            .map_err(IdlePollUnavailable::Refused)?;
        f.write_all(&0i32.to_ne_bytes())
            .map_err(IdlePollUnavailable::Refused)?;
        Ok(Self { _request: f })
    }
}

/// What a busy loop saw of its core over a probe.
#[derive(Debug, Clone)]
pub struct Stalls {
    /// The stalls' durations (each ≥ [`STALL_NS`]).
    pub gaps: Latency,
    /// Their sum (ns).
    pub lost_ns: u64,
    /// How long the loop ran (ns).
    pub duration_ns: u64,
    /// Stalls of [`QUOTA_STALL_NS`] or more.
    pub quota_stalls: u64,
}

impl Stalls {
    /// The share of the probe the loop did not run, in %.
    #[must_use]
    pub fn lost_percent(&self) -> f64 {
        100.0 * self.lost_ns as f64 / self.duration_ns.max(1) as f64
    }
}

/// Busy-loops on the calling thread for `d` reading the clock, and returns the
/// gaps in which it did not run.
#[must_use]
pub fn busy_stalls(d: Duration) -> Stalls {
    let duration_ns = d.as_nanos() as u64;
    let mut gaps = Latency::new();
    let (mut lost_ns, mut quota_stalls) = (0u64, 0u64);
    let start = monotonic_ns();
    let mut last = start;
    while last - start < duration_ns {
        let now = monotonic_ns();
        let gap = now - last;
        if gap >= STALL_NS {
            gaps.record(gap);
            lost_ns += gap;
            quota_stalls += u64::from(gap >= QUOTA_STALL_NS);
        }
        last = now;
    }
    Stalls {
        gaps,
        lost_ns,
        duration_ns: last - start,
        quota_stalls,
    }
}

/// The host probe of `keep_awake = "auto"`: a busy loop pinned to each of `cpus`,
/// all at once for `d` (SCHED_OTHER: it is the cell's roles not yet started that
/// keep-awake loops would run beside). One entry per cpu, in order.
///
/// # Errors
/// A cpu the process may not pin to (the probe would measure another core).
pub fn probe_host(cpus: &[usize], d: Duration) -> Result<Vec<(usize, Stalls)>, Refused> {
    std::thread::scope(|s| {
        let loops: Vec<_> = cpus
            .iter()
            .map(|&cpu| {
                s.spawn(move || {
                    pin_to(cpu)?;
                    Ok((cpu, busy_stalls(d)))
                })
            })
            .collect();
        loops
            .into_iter()
            .map(|l| l.join().unwrap_or(Err(Refused(Errno::ECHILD))))
            .collect()
    })
}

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

/// Lifts every SCHED_IDLE thread of process `pid` (a keep-awake loop) to
/// SCHED_OTHER, so that the process can die promptly: a process exits only once
/// each of its threads has run, and beside a busy loop per core a SCHED_IDLE
/// thread runs about once a second. Called before a role is killed and as a role
/// ends. Best effort: root may always, another user only within its
/// `RLIMIT_NICE`; a thread that cannot be lifted is left as it is.
#[allow(unsafe_code)]
pub fn lift_idle_threads(pid: u32) {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return;
    };
    for tid in tasks
        .flatten()
        .filter_map(|t| t.file_name().to_str()?.parse::<i32>().ok())
    {
        // SAFETY: plain syscalls on a thread id; a thread gone meanwhile is ESRCH.
        unsafe {
            if libc::sched_getscheduler(tid) == libc::SCHED_IDLE {
                let param = libc::sched_param { sched_priority: 0 };
                let _ = libc::sched_setscheduler(tid, libc::SCHED_OTHER, &param);
            }
        }
    }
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
    fn a_busy_loop_counts_no_stall_of_a_quota_beside_a_sleeper_on_its_core() {
        // A thread that wakes every ms on the same core takes slices of µs from
        // the loop: stalls perhaps, never one of a quota's size.
        let stop = std::sync::atomic::AtomicBool::new(false);
        let probe = std::thread::scope(|s| {
            s.spawn(|| {
                pin_to(0).unwrap();
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    std::thread::sleep(Duration::from_millis(1));
                }
            });
            let p = probe_host(&[0], Duration::from_millis(300)).unwrap();
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            p
        });
        let (cpu, st) = &probe[0];
        assert_eq!(*cpu, 0);
        assert!(st.duration_ns >= 300_000_000, "{}", st.duration_ns);
        assert_eq!(
            st.quota_stalls,
            0,
            "max gap {} ns",
            st.gaps.summary().max_ns
        );
        assert!(st.lost_ns < st.duration_ns);
    }

    #[test]
    fn the_probe_beside_a_busy_loop_per_core_counts_no_quota_stall_the_loops_did_not_see() {
        // A healthy, busy machine: a SCHED_OTHER busy loop on every core the probe
        // uses, measuring its own gaps the same way. Sharing a core halves the
        // probe's time in slices of a few ms, never one of a quota's size; a stall
        // the host makes (it stops the whole vCPU) the loop beside it sees too.
        let cpus = crate::usable_cpus();
        let d = Duration::from_millis(300);
        let (probe, hogs) = std::thread::scope(|s| {
            let hogs: Vec<_> = cpus
                .iter()
                .map(|&cpu| {
                    s.spawn(move || {
                        pin_to(cpu).unwrap();
                        busy_stalls(d + Duration::from_millis(100))
                    })
                })
                .collect();
            let probe = probe_host(&cpus, d).unwrap();
            let hogs: Vec<Stalls> = hogs.into_iter().map(|h| h.join().unwrap()).collect();
            (probe, hogs)
        });
        for ((cpu, st), hog) in probe.iter().zip(&hogs) {
            // The load was real: the probe lost a good part of its core to it.
            assert!(
                st.lost_percent() > 20.0,
                "cpu {cpu}: {:.1} % lost",
                st.lost_percent()
            );
            assert!(
                st.quota_stalls == 0 || hog.quota_stalls > 0,
                "cpu {cpu}: {} quota stall(s), longest {} ns, none beside it",
                st.quota_stalls,
                st.gaps.summary().max_ns
            );
        }
    }

    /// The aggregate CPU latency request the kernel holds now (µs).
    fn latency_request() -> Option<i32> {
        let b = std::fs::read("/dev/cpu_dma_latency").ok()?;
        Some(i32::from_ne_bytes(b.get(..4)?.try_into().ok()?))
    }

    #[test]
    fn the_idle_poll_is_a_zero_latency_request_while_it_is_held() {
        let driver = std::fs::read_to_string("/sys/devices/system/cpu/cpuidle/current_driver")
            .map(|d| d.trim().to_string())
            .unwrap_or_default();
        match IdlePoll::hold() {
            Ok(p) => {
                assert_eq!(latency_request(), Some(0));
                assert!(!driver.is_empty() && driver != "none", "{driver}");
                drop(p);
            }
            // The machine does not allow it, and the error says which way.
            Err(IdlePollUnavailable::NoDriver(d)) => {
                assert!(
                    driver.is_empty() || driver == "none" || d.contains(&driver),
                    "{d}"
                );
            }
            Err(IdlePollUnavailable::Refused(e)) => {
                assert!(
                    std::fs::OpenOptions::new()
                        .write(true)
                        .open("/dev/cpu_dma_latency")
                        .is_err(),
                    "{e}"
                );
            }
        }
    }

    #[test]
    fn a_probe_of_a_cpu_the_process_may_not_use_is_refused() {
        let r = probe_host(&[4096], Duration::from_millis(1));
        assert!(r.is_err(), "cpu 4096 cannot be pinned to");
    }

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
