//! `keep_awake`: before the roles start, whether this host lets the cell keep its
//! cores awake (`"auto"`), and how (the kernel's idle poll, or the roles' busy
//! loops).
//!
//! A host that grants a VM fewer CPUs than it shows (a CPU quota) stops a vCPU for
//! a whole slice (100 ms) once all are busy: there, busy loops on every core stop
//! the cell they were meant to speed up. Elsewhere, keeping the cores awake spares
//! the cell the host's slow wake-ups of a halted vCPU (docs/realtime.md). The
//! probe keeps every core to be kept awake busy at once, as the cell would, and
//! looks for a stall of a quota's size.

use std::time::Duration;

use deltacell_config::{KeepAwake, Scenario};
use deltacell_runtime::{AwakeBy, IdlePoll, QUOTA_STALL_NS, Stalls, probe_host, usable_cpus};

/// How this session keeps its cores awake, decided before the roles start.
#[derive(Debug, Default)]
pub(crate) struct Awake {
    /// What the roles are told ([`deltacell_runtime::AWAKE_ENV`]); `None` if no
    /// role asks.
    pub by: Option<AwakeBy>,
    /// The supervisor's line about it.
    pub note: Option<String>,
    /// Held for the session: the kernel's idle poll.
    _poll: Option<IdlePoll>,
}

/// Decides how the cores of `keep_awake` roles are kept awake: not at all for
/// `"auto"` ones where the probe ([`probe`]) sees a CPU quota; by the kernel's
/// idle poll where they are every core this process may use and the machine
/// allows it; else by each role's busy loop.
pub(crate) fn keep_awake(scenario: &Scenario) -> Awake {
    let cpus = |kinds: &[KeepAwake]| {
        let mut c: Vec<usize> = scenario
            .processes
            .iter()
            .filter(|p| kinds.contains(&p.keep_awake))
            .filter_map(|p| p.cpu)
            .collect();
        c.sort_unstable();
        c.dedup();
        c
    };
    let asked = cpus(&[KeepAwake::Auto, KeepAwake::On]);
    if asked.is_empty() {
        return Awake::default();
    }
    let probed = (!cpus(&[KeepAwake::Auto]).is_empty()).then(|| probe(&asked));
    let (quota, mut note) = match probed {
        Some((keep, text)) => (!keep, text + "; "),
        None => (false, String::new()),
    };
    // With a quota only the `true` cores stay awake, each by its loop: the idle
    // poll would hold the `auto` ones too.
    let awake = if quota { cpus(&[KeepAwake::On]) } else { asked };
    let usable = usable_cpus();
    let (by, poll, how) = if quota {
        (
            AwakeBy::Quota,
            None,
            "each by its role's busy loop".to_string(),
        )
    } else if awake != usable {
        let why = format!(
            "the kernel's idle poll would hold every core, and this process may use cpu {}",
            list(&usable)
        );
        (
            AwakeBy::Loop,
            None,
            format!("each by its role's busy loop ({why})"),
        )
    } else {
        match IdlePoll::hold() {
            Ok(p) => (
                AwakeBy::IdlePoll,
                Some(p),
                "by the kernel's idle poll (/dev/cpu_dma_latency = 0 µs for the session)"
                    .to_string(),
            ),
            Err(e) => (
                AwakeBy::Loop,
                None,
                format!("each by its role's busy loop (the kernel's idle poll: {e})"),
            ),
        }
    };
    if awake.is_empty() {
        note.push_str("no core kept awake");
    } else {
        note.push_str(&format!("cpu {} kept awake {how}", list(&awake)));
    }
    Awake {
        by: Some(by),
        note: Some(note),
        _poll: poll,
    }
}

fn list(cpus: &[usize]) -> String {
    cpus.iter()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The probe's verdict (true: keep the `auto` cores awake) and its account. It
/// keeps busy every core the cell would keep awake, `true` ones included: the
/// quota counts them all.
fn probe(cpus: &[usize]) -> (bool, String) {
    match probe_host(cpus, Duration::from_millis(KeepAwake::PROBE_MS)) {
        Ok(stalls) => verdict(&stalls),
        Err(e) => (
            false,
            format!(
                "keep_awake = \"auto\": the probe could not pin to cpu {} ({e})",
                list(cpus)
            ),
        ),
    }
}

/// Keep the cores awake unless one of them stalled for a quota's length.
pub(crate) fn verdict(stalls: &[(usize, Stalls)]) -> (bool, String) {
    let quota = stalls.iter().any(|(_, s)| s.quota_stalls > 0);
    let seen: Vec<String> = stalls
        .iter()
        .map(|(cpu, s)| {
            format!(
                "cpu {cpu} {:.2} % lost, longest gap {:.1} ms",
                s.lost_percent(),
                s.gaps.summary().max_ns as f64 / 1e6
            )
        })
        .collect();
    let cpus: Vec<usize> = stalls.iter().map(|(c, _)| *c).collect();
    let what = if quota {
        format!(
            "a stall of {} ms or more: the host's CPU quota",
            QUOTA_STALL_NS / 1_000_000
        )
    } else {
        "no CPU quota seen".to_string()
    };
    (
        !quota,
        format!(
            "keep_awake = \"auto\": cpu {} busy at once for {} ms: {}; {what}",
            list(&cpus),
            KeepAwake::PROBE_MS,
            seen.join("; ")
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use deltacell_runtime::Latency;
    use std::path::Path;

    /// `case1-delta-model.toml` with no role keeping its core awake but
    /// `processes`' own (`--set process.<role>.keep_awake=<value>`).
    fn case1_with(processes: &[(&str, &str)]) -> Scenario {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/case1-delta-model.toml");
        let settings: Vec<deltacell_config::Setting> =
            ["plant", "controller", "trajectory", "logger"]
                .iter()
                .map(|role| {
                    let v = processes
                        .iter()
                        .find(|(r, _)| r == role)
                        .map_or("false", |(_, v)| v);
                    format!("process.{role}.keep_awake={v}").parse().unwrap()
                })
                .collect();
        Scenario::load_with(&path, &settings).unwrap()
    }

    #[test]
    fn no_role_asking_keeps_nothing_awake_and_says_nothing() {
        let a = keep_awake(&case1_with(&[]));
        assert_eq!(a.by, None);
        assert!(a.note.is_none());
    }

    #[test]
    fn one_core_of_the_machine_s_two_is_kept_awake_by_its_role_s_loop() {
        // The idle poll would hold both cores: only cpu 1 is asked for.
        let a = keep_awake(&case1_with(&[("plant", "true")]));
        let note = a.note.unwrap();
        if usable_cpus() == [0, 1] {
            assert_eq!(a.by, Some(AwakeBy::Loop), "{note}");
            assert!(note.starts_with("cpu 1 kept awake each by its role's busy loop (the kernel's idle poll would hold every core"), "{note}");
        }
    }

    #[test]
    fn every_core_asked_for_is_kept_awake_by_the_idle_poll_where_the_machine_allows() {
        let a = keep_awake(&case1_with(&[("plant", "true"), ("logger", "true")]));
        let note = a.note.clone().unwrap();
        if usable_cpus() != [0, 1] {
            return;
        }
        match IdlePoll::hold() {
            // The machine allows it (root, a cpuidle driver with a poll state).
            Ok(_) => {
                assert_eq!(a.by, Some(AwakeBy::IdlePoll), "{note}");
                assert!(note.contains("by the kernel's idle poll"), "{note}");
            }
            Err(e) => {
                assert_eq!(a.by, Some(AwakeBy::Loop), "{note}");
                assert!(note.contains(&e.to_string()), "{note}: {e}");
            }
        }
    }

    fn stalls(gaps_ms: &[u64]) -> Stalls {
        let mut h = Latency::new();
        for g in gaps_ms {
            h.record(g * 1_000_000);
        }
        Stalls {
            gaps: h,
            lost_ns: gaps_ms.iter().sum::<u64>() * 1_000_000,
            duration_ns: 500_000_000,
            quota_stalls: gaps_ms
                .iter()
                .filter(|&&g| g * 1_000_000 >= QUOTA_STALL_NS)
                .count() as u64,
        }
    }

    #[test]
    fn one_core_stalled_for_a_quota_slice_keeps_every_core_asleep() {
        let (keep, text) = verdict(&[(0, stalls(&[1, 2])), (1, stalls(&[100]))]);
        assert!(!keep);
        assert!(text.contains("the host's CPU quota"), "{text}");
        assert!(
            text.contains("cpu 1 20.00 % lost, longest gap 100.0 ms"),
            "{text}"
        );
    }

    #[test]
    fn short_gaps_only_keep_the_cores_awake() {
        let (keep, text) = verdict(&[(0, stalls(&[3, 4])), (1, stalls(&[49]))]);
        assert!(keep, "{text}");
        assert!(text.ends_with("no CPU quota seen"), "{text}");
    }
}
