//! What a role's setup or run can fail on, typed: the binary tells a place the
//! user may not use (bad input, exit 2) from a failed run (exit 1) by variant.

use deltacell_msgs::{AccessError, CellError};

/// A role's setup or run failed.
#[derive(Debug, thiserror::Error)]
pub enum RoleError {
    /// The cell's wire: a place this user may not use, or an iceoryx2 call.
    #[error(transparent)]
    Cell(#[from] CellError),
    /// The cell's wake-up segment could not be opened.
    #[error(transparent)]
    Bells(#[from] crate::BellsError),
    /// SIGINT/SIGTERM flags could not be installed.
    #[error("installing the SIGINT/SIGTERM handlers: {0}")]
    Signals(#[source] std::io::Error),
    /// SIGINT/SIGTERM came before every port had its peers.
    #[error("terminated before the cell was connected")]
    TerminatedBeforeConnected,
    /// The peers did not appear in time (`[timing] ready_timeout_s`).
    #[error("{role}: peers not connected within {within_s:.1} s")]
    NotConnected {
        /// The role that waited.
        role: &'static str,
        /// How long it waited (s).
        within_s: f64,
    },
}

impl RoleError {
    /// The place refused, if that is what failed (bad input, not a failed run).
    #[must_use]
    pub fn access(&self) -> Option<&AccessError> {
        match self {
            Self::Cell(c) => c.access(),
            _ => None,
        }
    }
}

impl From<AccessError> for RoleError {
    fn from(e: AccessError) -> Self {
        Self::Cell(e.into())
    }
}

deltacell_msgs::from_iceoryx2_errors!(RoleError);
