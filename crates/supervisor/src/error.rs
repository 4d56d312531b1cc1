//! What can keep the supervisor from running a session, typed.

use std::ffi::OsString;

use deltacell_msgs::{AccessError, CellError};

/// The session could not start or run: setup failures (a fault of the cell once it
/// runs is not an error but [`crate::Ended::Fault`]).
#[derive(Debug, thiserror::Error)]
pub enum SuperviseError {
    /// The cell's wire: a place this user may not use, or an iceoryx2 call.
    #[error(transparent)]
    Cell(#[from] CellError),
    /// The cell's control endpoint (`deltacell set`, `switch`, `hold`,
    /// `resume`) could not be opened.
    #[error(transparent)]
    Operate(#[from] deltacell_operate::OperateError),
    /// The cell's wake-up segment could not be opened.
    #[error(transparent)]
    Bells(#[from] deltacell_runtime::BellsError),
    /// Another session of the same cell is alive.
    #[error(
        "cell {cell:?} is already running (a node of process {pid} is alive); stop it or give this config another [cell] name"
    )]
    AlreadyRunning {
        /// The cell's name.
        cell: String,
        /// A process of the live session.
        pid: u32,
    },
    /// Roles that did not report ready within `[timing] ready_timeout_s`.
    #[error("timeout: {} did not report ready within {within_s:.1} s", missing.join(", "))]
    NotReady {
        /// The roles not ready.
        missing: Vec<&'static str>,
        /// The timeout (s).
        within_s: f64,
    },
    /// A process could not be started.
    #[error("cannot start {name} ({program:?}): {source}")]
    Spawn {
        /// The role's or auxiliary process's name.
        name: String,
        /// The program.
        program: OsString,
        /// The OS's reason.
        #[source]
        source: std::io::Error,
    },
    /// SIGINT/SIGTERM flags could not be installed.
    #[error("installing the SIGINT/SIGTERM handlers: {0}")]
    Signals(#[source] std::io::Error),
}

impl SuperviseError {
    /// The place refused, if that is what failed (bad input, not a failed run).
    #[must_use]
    pub fn access(&self) -> Option<&AccessError> {
        match self {
            Self::Cell(c) => c.access(),
            _ => None,
        }
    }
}

deltacell_msgs::from_iceoryx2_errors!(SuperviseError);
