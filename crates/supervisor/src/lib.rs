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
mod operate;
mod session;
mod stop;
mod trim;

use std::path::PathBuf;

use deltacell_config::Scenario;
use deltacell_msgs::Mode;

pub use deltacell_telemetry::{Cause, CauseKind, EventLine, Progress};
pub use error::SuperviseError;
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
    /// Iterations per controller: the last iteration each runs.
    pub iterations: u32,
    /// The first iteration of each controller by its config index (missing: 1):
    /// later for a controller resumed from its learning memory.
    pub first_iterations: Vec<u32>,
    /// Do not start processes: use roles already started by hand.
    pub attach: bool,
    /// This executable (`deltacell`), for roles without a configured command.
    pub exe: PathBuf,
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
    let _ = scenario.cell().remove_leftovers();
    ended
}
