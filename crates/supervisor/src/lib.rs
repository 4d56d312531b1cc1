//! `deltacell run`: starts the cell's processes, waits until every port is connected
//! and every role is ready, runs each controller in turn, watches health (child
//! exit, progress, reported faults, SIGINT/SIGTERM), stops everything in order and
//! leaves no stale iceoryx2 resources behind.
//!
//! Before the roles it starts the scenario's auxiliary processes (`[auxiliary.<name>]`:
//! programs the cell needs that are not roles, such as a drive emulator): watched for
//! exit like a role (an exit is a fault), without progress, stopped after the roles.
//!
//! Busy is not hung: a death is found at once (waitpid), a hang by progress
//! ([`health`]: work waited for the role and it completed nothing for
//! `progress_timeout_ms`, or `progress_timeout_realtime_ms`), never by a late
//! heartbeat. A starved role slows the cell; it does not stop it. The logger's
//! lag is its buffer's matter: named near the buffer's end, then counted or a
//! safe stop (`on_logger_lag`).
//!
//! A fault stop is fast and names the root cause. What is found at one look is
//! ordered deaths and hangs first, safe stops after (their consequence). A hung
//! role cannot answer: it is SIGKILLed at once. A safe stop whose detail names
//! another role as its cause (the plant's begin `controller: …` or
//! `trajectory: …`; a starved controller's says `trajectory silent for 35 ms`)
//! makes that role the root cause if it has been silent (no status at all) for
//! [`SUSPECT_SILENCE_NS`], then or while the cell stops: it is hung too, killed,
//! and named first (`trajectory (pid N) hung: silent for 352 ms; then: plant
//! (pid M) safe stop: trajectory: 51 command misses …`). Then safe stop to the
//! survivors, the logger closes the run until 0.5 s after the finding, shutdown
//! (roles killed at 0.8 s, auxiliary processes 0.1 s later), reap: the
//! supervisor exits within 1 s of the finding and says when it stopped. A logger
//! lost mid-run leaves files cut back to its last completed iteration, `run.mcap`
//! included (completed with its index: [`deltacell_record::recover`]).

mod awake;
mod describe;
mod error;
mod findings;
pub mod health;
mod launch;
mod link;
mod session;
mod stop;
mod trim;

use std::path::PathBuf;

use deltacell_config::Scenario;
use deltacell_msgs::Mode;
use deltacell_runtime::cell_of;
use serde::{Deserialize, Serialize};

pub use error::SuperviseError;
pub use findings::{Cause, CauseKind};
pub use launch::cleanup_dead_nodes;

/// What to run.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The config file, as given (passed on to every role).
    pub config: PathBuf,
    /// Output folder (the logger writes there).
    pub out: PathBuf,
    /// Lockstep or realtime.
    pub mode: Mode,
    /// Indices of the controllers to run, in order.
    pub controllers: Vec<u32>,
    /// Iterations per controller.
    pub iterations: u32,
    /// Do not start processes: use roles already started by hand.
    pub attach: bool,
    /// This executable (`deltacell`), for roles without a configured command.
    pub exe: PathBuf,
}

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

/// How the session ended, if not cleanly.
#[derive(Debug)]
pub enum Ended {
    /// Every run completed.
    Completed,
    /// SIGINT/SIGTERM: orderly stop after the completed iterations.
    Interrupted(String),
    /// A process died, hung or reported a fault.
    Fault(String),
}

/// Runs the session.
///
/// # Errors
/// Setup errors (iceoryx2, spawning, roles not ready in time).
pub fn supervise(
    scenario: &Scenario,
    plan: &Plan,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, SuperviseError> {
    supervise_live(scenario, plan, None, progress)
}

/// Runs the session, the logger serving the live view on `live` if given (its
/// command gets `--live <addr>`, as it gets `--out <dir>`).
///
/// # Errors
/// As [`supervise`].
pub fn supervise_live(
    scenario: &Scenario,
    plan: &Plan,
    live: Option<std::net::SocketAddr>,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, SuperviseError> {
    let ended = session::run(scenario, plan, live, progress);
    // Every node of the cell is gone now, ours included: leave nothing behind.
    let _ = cell_of(scenario).remove_leftovers();
    ended
}
