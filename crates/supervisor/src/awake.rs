//! `keep_awake = "auto"`: before the roles start, whether this host lets the
//! cell keep its cores awake.
//!
//! A host that grants a VM fewer CPUs than it shows (a CPU quota) stops a vCPU for
//! a whole slice (100 ms) once all are busy: there, busy loops on every core stop
//! the cell they were meant to speed up. Elsewhere, keeping the cores awake spares
//! the cell the host's slow wake-ups of a halted vCPU (docs/realtime.md). The
//! probe keeps every `auto` core busy at once, as the cell's busy loops would, and
//! looks for a stall of a quota's size.

use std::time::Duration;

use deltacell_config::{KeepAwake, Scenario};
use deltacell_runtime::{QUOTA_STALL_NS, Stalls, probe_host};

/// The probe's verdict (true: keep the `auto` cores awake) and its account, or
/// `None` if no role asks for `auto`. It keeps busy every core the cell would
/// keep awake, `true` ones included: the quota counts them all.
pub(crate) fn probe(scenario: &Scenario) -> Option<(bool, String)> {
    let asks = |k: KeepAwake| scenario.processes.iter().filter(move |p| p.keep_awake == k);
    asks(KeepAwake::Auto).next()?;
    let mut cpus: Vec<usize> = asks(KeepAwake::Auto)
        .chain(asks(KeepAwake::On))
        .filter_map(|p| p.cpu)
        .collect();
    cpus.sort_unstable();
    cpus.dedup();
    let d = Duration::from_millis(KeepAwake::PROBE_MS);
    Some(match probe_host(&cpus, d) {
        Ok(stalls) => verdict(&stalls),
        Err(e) => (
            false,
            format!(
                "keep_awake = \"auto\": no core kept awake, the probe could not pin to its cores ({e})"
            ),
        ),
    })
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
    let cpus: Vec<String> = stalls.iter().map(|(c, _)| c.to_string()).collect();
    let what = if quota {
        format!(
            "a stall of {} ms or more: the host's CPU quota, no core kept awake",
            QUOTA_STALL_NS / 1_000_000
        )
    } else {
        format!("no CPU quota seen, keeping cpu {} awake", cpus.join(", "))
    };
    (
        !quota,
        format!(
            "keep_awake = \"auto\": cpu {} busy at once for {} ms: {}; {what}",
            cpus.join(", "),
            KeepAwake::PROBE_MS,
            seen.join("; ")
        ),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use deltacell_runtime::Latency;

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
        assert!(text.contains("keeping cpu 0, 1 awake"), "{text}");
    }
}
