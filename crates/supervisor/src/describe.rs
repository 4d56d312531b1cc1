//! The supervisor's words: how a run's health went, what each role was granted.

use deltacell_msgs::{Role, Status};
use deltacell_telemetry::Granted;

use crate::Progress;
use crate::health::Health;

/// How a run's health went, for its closing event: the longest wait with work
/// waiting and nothing completed, per role, against the bounds.
pub(crate) fn run_health(name: &str, health: &Health) -> Progress {
    Progress::RunHealth {
        controller: name.to_string(),
        longest_stall_ms: Role::ALL
            .iter()
            .map(|r| {
                (
                    r.name().to_string(),
                    health.longest_stall_ns(*r) / 1_000_000,
                )
            })
            .collect(),
        bound_ms: health.shape().timeout_ns / 1_000_000,
        logger_bound_ms: health.shape().logger_timeout_ns / 1_000_000,
    }
}

/// A role's grants, as its ready line gives them.
pub(crate) fn describe_grant(s: &Status) -> String {
    let cpu = match s.granted_cpu {
        -1 => "any cpu".to_string(),
        -2 => "affinity REFUSED".to_string(),
        c => format!("cpu {c}"),
    };
    let fifo = match s.granted_fifo {
        -1 => "SCHED_OTHER".to_string(),
        -2 => "SCHED_FIFO REFUSED".to_string(),
        p => format!("SCHED_FIFO {p}"),
    };
    let mlock = match s.granted_mlock {
        -1 => "no mlockall",
        0 => "mlockall REFUSED",
        _ => "mlockall",
    };
    let slack = match s.granted_slack_ns {
        -1 => "default timer slack".to_string(),
        -2 => "timer slack REFUSED".to_string(),
        ns => format!("timer slack {ns} ns"),
    };
    let awake = match i64::from(s.granted_awake) {
        Granted::NOT_REQUESTED => String::new(),
        Granted::REFUSED => ", keep-awake REFUSED".to_string(),
        Granted::AUTO_QUOTA => ", not kept awake (auto: the host's CPU quota)".to_string(),
        Granted::AUTO_UNPROBED => {
            ", not kept awake (auto: no host probe, not started by the supervisor)".to_string()
        }
        c => format!(", keeps cpu {c} awake"),
    };
    format!("pid {}, {cpu}, {fifo}, {mlock}, {slack}{awake}", s.pid)
}
