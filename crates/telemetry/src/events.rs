//! What the supervisor reports while a session runs: a line each on the terminal
//! and, with `deltacell run --events FILE`, a JSON line each; chaos, soak, bench
//! and the fleet's agent read them.

use serde::{Deserialize, Serialize};

/// What the supervisor reports while it runs: a line on the terminal each
/// ([`Progress::line`]) and, with `deltacell run --events FILE`, one JSON line
/// each ([`EventLine`]: `{"time_ns": …, "event": "ready", …}`), the form chaos,
/// soak and bench read.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Progress {
    /// A process was started.
    Started {
        /// A role's name or an auxiliary process's.
        name: String,
        /// Its pid.
        pid: u32,
        /// An auxiliary process (`[auxiliary.<name>]`), not a role.
        auxiliary: bool,
    },
    /// A role is connected and ready, with what the OS granted it.
    Ready {
        /// The role.
        role: String,
        /// Its pid.
        pid: u32,
        /// Its grants in words (`cpu 1, SCHED_FIFO 80, mlockall, …`).
        granted: String,
    },
    /// The logger completed an iteration.
    Iteration {
        /// The controller's name.
        controller: String,
        /// Iteration just completed.
        k: u32,
        /// Iterations of the run.
        of: u32,
        /// Its RMSE x (mm).
        rmse_x_mm: f64,
        /// Its RMSE z (mm).
        rmse_z_mm: f64,
        /// Command misses so far in the run (realtime).
        command_misses: u64,
        /// Overruns so far in the run (realtime: the plant woke past a slot).
        overruns: u64,
        /// Cycles those overruns skipped.
        skipped_cycles: u64,
    },
    /// A run completed: the longest stall per role (work waiting, nothing
    /// completed) against the progress bounds.
    RunHealth {
        /// The controller's name.
        controller: String,
        /// Longest stall per role (ms), in start order.
        longest_stall_ms: Vec<(String, u64)>,
        /// The mode's progress bound (ms).
        bound_ms: u64,
        /// The logger's bound (ms).
        logger_bound_ms: u64,
    },
    /// The logger fell behind near its buffer's end, with `on_logger_lag =
    /// "continue"`: the oldest samples are dropped, counted and marked.
    LoggerLag {
        /// Cycles applied and not recorded.
        behind: u64,
        /// `[timing] logger_buffer`.
        buffer: u64,
    },
    /// A fault was found: the cell is being stopped. Sent again, `revised`, if
    /// the root cause changed while the cell stopped (a role a safe stop blamed
    /// found silent): the last `fault` event names the root cause.
    Fault {
        /// The root cause, as data.
        root: Cause,
        /// The account: the root cause first, then what followed (`; then: `).
        text: String,
        /// A later account of the same fault, with another root cause.
        #[serde(default)]
        revised: bool,
    },
    /// The session is over (written by `deltacell run` last).
    Stopped {
        /// `completed`, `interrupted`, `fault` or `error`.
        outcome: String,
        /// The exit status of `deltacell run`.
        exit_code: u8,
        /// What happened, in words (empty if completed).
        text: String,
    },
    /// An operator's change to the running cell (`deltacell set`, `switch`,
    /// `hold`, `resume`), as it was answered.
    Change {
        /// `set`, `switch`, `hold` or `resume`.
        kind: String,
        /// The change as given.
        change: String,
        /// The revision of the settings in force from then.
        revision: u32,
        /// The first iteration it is in force in (a hold: the one it ends).
        from_iteration: u32,
        /// The controller in force from then.
        controller: String,
        /// The answer the operator got.
        answer: String,
    },
    /// Anything else worth a line.
    Note {
        /// The line.
        text: String,
    },
}

impl Progress {
    /// The line for the terminal.
    #[must_use]
    pub fn line(&self) -> String {
        match self {
            Self::Started { name, pid, .. } => format!("started {name} (pid {pid})"),
            Self::Ready { role, granted, .. } => format!("{role} ready: {granted}"),
            Self::Iteration {
                controller,
                k,
                of,
                rmse_x_mm,
                rmse_z_mm,
                ..
            } => format!(
                "{controller}: iteration {k} of {of}: RMSE x {rmse_x_mm:.3} mm, z {rmse_z_mm:.3} mm"
            ),
            Self::RunHealth {
                controller,
                longest_stall_ms,
                bound_ms,
                logger_bound_ms,
            } => {
                let roles: Vec<String> = longest_stall_ms
                    .iter()
                    .map(|(r, ms)| format!("{r} {ms} ms"))
                    .collect();
                format!(
                    "{controller}: longest stall (work waiting, nothing completed): {}; progress bound {bound_ms} ms, the logger's {logger_bound_ms} ms",
                    roles.join(", ")
                )
            }
            Self::LoggerLag { behind, buffer } => format!(
                "logger fell behind by {behind} cycles, buffer {buffer}: the oldest samples are dropped, counted and marked (timing.on_logger_lag = \"continue\")"
            ),
            Self::Fault {
                text,
                revised: false,
                ..
            } => format!("fault found: {text}; stopping the cell"),
            Self::Fault { text, .. } => format!("root cause found: {text}"),
            Self::Change { answer, .. } => answer.clone(),
            Self::Stopped { outcome, text, .. } if text.is_empty() => format!("stopped: {outcome}"),
            Self::Stopped { outcome, text, .. } => format!("stopped: {outcome}: {text}"),
            Self::Note { text } => text.clone(),
        }
    }
}

/// One line of `deltacell run --events FILE`: an event and when it happened
/// (CLOCK_MONOTONIC, ns: comparable with any process's clock on the machine).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EventLine {
    /// When (CLOCK_MONOTONIC, ns).
    pub time_ns: u64,
    /// What.
    #[serde(flatten)]
    pub event: Progress,
}

/// The root cause of a fault stop, as data: who, and what it did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cause {
    /// A role's name, or an auxiliary process's.
    pub who: String,
    /// What it did.
    pub kind: CauseKind,
    /// A safe stop's kind (`command_misses`, `watchdog`, `device_fault`, …).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<String>,
    /// The cycle at which a safe stop happened.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle: Option<u64>,
}

/// What a root cause did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CauseKind {
    /// Exited or was killed by a signal.
    Died,
    /// Completed nothing with work waiting, or silent after a safe stop it caused.
    Hung,
    /// The logger fell behind its buffer (`on_logger_lag = "safe_stop"`).
    LoggerLag,
    /// Reported a safe stop of its own.
    SafeStop,
}

impl Cause {
    /// `who` did `kind`, no safe stop's detail.
    #[must_use]
    pub fn of(who: &str, kind: CauseKind) -> Self {
        Self {
            who: who.to_string(),
            kind,
            stop: None,
            cycle: None,
        }
    }
}
