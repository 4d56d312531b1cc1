//! `[process.<role>]` and `[auxiliary.<name>]`: how each role of the cell runs
//! (its command, core, priority, waiting), and the processes it needs besides them.

use std::collections::BTreeMap;

use deltacell_runtime::{ProcessSpec, WaitStrategy};

use crate::raw;

use super::check::{Check, ConfigError};

/// The cell's roles, in the order of [`super::Scenario::processes`].
const ROLES: [&str; 4] = ["plant", "controller", "trajectory", "logger"];

/// `[auxiliary.<name>]`: a process the cell needs that is not one of its roles (a
/// drive emulator a bridge plant talks to, say). The supervisor starts it before the
/// roles with `--config <file>` appended, watches it for exit (it has no heartbeat:
/// any exit is a fault) and stops it after the roles (SIGTERM, then SIGKILL).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AuxiliarySpec {
    /// Its name (`[a-z0-9_-]+`, not a role's name): how progress notes and faults
    /// name it.
    pub name: String,
    /// The command line, program first (never empty).
    pub command: Vec<String>,
}

/// `[process.<role>]` of every role, in [`ROLES`] order; one busy loop per core.
pub(super) fn processes(
    c: &Check<'_>,
    all: &raw::Processes,
    period_us: f64,
) -> Result<[ProcessSpec; 4], ConfigError> {
    let processes = [
        (ROLES[0], &all.plant),
        (ROLES[1], &all.controller),
        (ROLES[2], &all.trajectory),
        (ROLES[3], &all.logger),
    ]
    .map(|(role, p)| process(c, role, p, period_us));
    let [plant_p, controller_p, trajectory_p, logger_p] = processes;
    let processes = [plant_p?, controller_p?, trajectory_p?, logger_p?];
    for (i, p) in processes.iter().enumerate() {
        if let Some(j) = (0..i).find(|&j| {
            p.keep_awake.asked() && processes[j].keep_awake.asked() && processes[j].cpu == p.cpu
        }) {
            return Err(c.fail(
                &format!("process.{}.keep_awake", ROLES[i]),
                format!(
                    "cpu {} is already kept awake by process.{}: one busy loop per core",
                    p.cpu.unwrap_or_default(),
                    ROLES[j]
                ),
            ));
        }
    }
    Ok(processes)
}

/// `[auxiliary.<name>]`, in name order.
pub(super) fn auxiliaries(
    c: &Check<'_>,
    all: &BTreeMap<String, raw::Auxiliary>,
) -> Result<Vec<AuxiliarySpec>, ConfigError> {
    all.iter()
        .map(|(name, a)| auxiliary(c, name, a))
        .collect::<Result<Vec<_>, _>>()
}

fn process(
    c: &Check<'_>,
    role: &str,
    p: &raw::Process,
    period_us: f64,
) -> Result<ProcessSpec, ConfigError> {
    let key = |k: &str| format!("process.{role}.{k}");
    if let Some(cmd) = &p.command {
        command(c, &key("command"), cmd)?;
    }
    let cpu = match p.cpu {
        None => None,
        Some(v) if (0..1024).contains(&v) => Some(v as usize),
        Some(v) => {
            return Err(c.fail(
                &key("cpu"),
                format!("{v}: expected a CPU number 0 ≤ value < 1024"),
            ));
        }
    };
    let priority = match p.priority {
        None => None,
        Some(v) if (1..=99).contains(&v) => Some(v as i32),
        Some(v) => {
            return Err(c.fail(
                &key("priority"),
                format!("{v}: expected a SCHED_FIFO priority 1 ≤ value ≤ 99"),
            ));
        }
    };
    let budget = c.range(
        &key("spin_budget_us"),
        p.spin_budget_us,
        0.0,
        false,
        1e6,
        "µs",
    )?;
    let wait = match p.wait {
        raw::WaitKind::Spin => WaitStrategy::Spin,
        raw::WaitKind::Event => WaitStrategy::Event,
        raw::WaitKind::TimeTriggered if matches!(role, "plant" | "controller") => {
            WaitStrategy::TimeTriggered
        }
        raw::WaitKind::TimeTriggered => {
            return Err(c.fail(
                &key("wait"),
                "\"time_triggered\" is for the plant and the controller, whose samples are due on the schedule; expected \"spin\", \"event\" or \"spin_then_event\"".into(),
            ));
        }
        raw::WaitKind::SpinThenEvent => {
            if budget <= 0.0 {
                return Err(c.fail(
                    &key("spin_budget_us"),
                    "expected a budget > 0 µs with wait = \"spin_then_event\"".into(),
                ));
            }
            WaitStrategy::SpinThenEvent {
                budget_ns: (budget * 1e3) as u64,
            }
        }
    };
    let spin_margin_ns = match p.spin_margin_us {
        None => None,
        Some(_) if wait != WaitStrategy::TimeTriggered => {
            return Err(c.fail(
                &key("spin_margin_us"),
                "only with wait = \"time_triggered\"".into(),
            ));
        }
        Some(v) if v.is_finite() && v > 0.0 && v < period_us => Some((v * 1e3) as u64),
        Some(v) => {
            return Err(c.fail(
                &key("spin_margin_us"),
                format!(
                    "{v} µs: expected a finite number 0 < value < the period ({period_us} µs, `cell.period_s`)"
                ),
            ));
        }
    };
    if p.keep_awake.asked() && cpu.is_none() {
        return Err(c.fail(
            &key("keep_awake"),
            "needs `cpu`: the busy loop keeps the core the process is pinned to awake".into(),
        ));
    }
    Ok(ProcessSpec {
        command: p.command.clone(),
        cpu,
        priority,
        mlockall: p.mlockall,
        wait,
        spin_margin_ns,
        keep_awake: p.keep_awake,
    })
}

/// A command line (`[process.<role>] command`, `[auxiliary.<name>] command`): a
/// program, then its arguments.
fn command(c: &Check<'_>, key: &str, cmd: &[String]) -> Result<(), ConfigError> {
    if cmd.first().is_none_or(String::is_empty) {
        return Err(c.fail(key, "empty: expected [\"program\", \"arg\", ...]".into()));
    }
    Ok(())
}

fn auxiliary(c: &Check<'_>, name: &str, a: &raw::Auxiliary) -> Result<AuxiliarySpec, ConfigError> {
    let key = format!("auxiliary.{name}");
    if name.is_empty()
        || !name
            .chars()
            .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '-' || ch == '_')
    {
        return Err(c.fail(
            &key,
            format!("{name:?}: expected a non-empty name of a-z, 0-9, '-', '_'"),
        ));
    }
    if ROLES.contains(&name) {
        return Err(c.fail(
            &key,
            format!(
                "{name:?} is a role of the cell ({}; its command goes in [process.{name}]): expected another name",
                ROLES.join(", ")
            ),
        ));
    }
    command(c, &format!("{key}.command"), &a.command)?;
    Ok(AuxiliarySpec {
        name: name.to_string(),
        command: a.command.clone(),
    })
}
