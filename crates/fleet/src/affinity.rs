//! Where the bench's Zenoh ping and pong run: each pinned whole to one CPU
//! (`--cpu`), every thread it has and every thread it starts later (Zenoh's
//! runtime threads, started as the session opens, inherit the affinity of the
//! thread that starts them), so that the bench can put both on one core or on two.

use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::unistd::Pid;

use crate::FleetError;

/// Pins every thread of this process to `cpu` alone, and checks that the calling
/// thread reads back as pinned there. Call it before the session opens: the
/// threads started after inherit it.
///
/// # Errors
/// A cpu out of range or not allowed to this process.
pub fn pin_process(cpu: usize) -> Result<(), FleetError> {
    let refused = |what: &str| FleetError::Input(format!("--cpu {cpu}: {what}"));
    let mut set = CpuSet::new();
    set.set(cpu)
        .map_err(|e| refused(&format!("not a cpu ({e})")))?;
    for tid in threads().map_err(|e| refused(&format!("/proc/self/task: {e}")))? {
        sched_setaffinity(tid, &set)
            .map_err(|e| refused(&format!("sched_setaffinity of thread {tid}: {e}")))?;
    }
    let got = sched_getaffinity(Pid::from_raw(0))
        .map_err(|e| refused(&format!("sched_getaffinity: {e}")))?;
    if pinned_to(&got) == [cpu] {
        Ok(())
    } else {
        Err(refused(&format!(
            "reads back as cpus {:?}",
            pinned_to(&got)
        )))
    }
}

/// The cpus a set holds.
fn pinned_to(set: &CpuSet) -> Vec<usize> {
    (0..CpuSet::count())
        .filter(|&c| set.is_set(c).unwrap_or(false))
        .collect()
}

/// This process's threads, by id.
fn threads() -> std::io::Result<Vec<Pid>> {
    let mut tids = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task")? {
        if let Some(tid) = entry?.file_name().to_str().and_then(|s| s.parse().ok()) {
            tids.push(Pid::from_raw(tid));
        }
    }
    Ok(tids)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cpu_beyond_the_set_is_refused_with_its_number() {
        let e = pin_process(CpuSet::count() + 1).unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("--cpu {}", CpuSet::count() + 1)),
            "{e}"
        );
    }

    #[test]
    fn this_process_lists_its_own_thread() {
        let tids = threads().unwrap();
        assert!(tids.contains(&nix::unistd::gettid()), "{tids:?}");
    }
}
