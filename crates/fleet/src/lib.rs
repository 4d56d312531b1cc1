//! A line of cells in one view. Each `deltacell run` with `[fleet]` (or `--fleet`)
//! starts a fleet agent beside it (`deltacell-fleet publish`, a process of its
//! own): the supervisor hands it the session's events through a pipe it never
//! waits on, and the agent puts them on Zenoh under `deltacell/<site>/<cell>/…`:
//!
//! - `status`: a [`CellStatus`] on every event and every second;
//! - `iteration`: each completed iteration, the `iteration` event of
//!   `run --events` ([`deltacell_telemetry::EventLine`]);
//! - `fault`: each `fault` event (the root cause as data);
//! - `summary`: a queryable answering with the run's `summary.json`;
//! - a liveliness token `deltacell/<site>/<cell>` while the cell runs: the line's
//!   failure detector (a cell whose token vanishes without a final status is
//!   lost).
//!
//! The cell never waits for the fleet: a full pipe drops the event (counted), and
//! a router that is down, slow or gone is the agent's problem, not the cell's.
//! The viewer (`deltacell fleet`, [`view`]) subscribes to `deltacell/**`.
//! A remote stop ([`stop`]) is refused unless the cell's config enables it, and
//! then taken only over the cell's own control endpoint, from a user who
//! authenticates with Zenoh's user-password scheme.
//!
//! The executable also carries both sides of `deltacell bench`'s Zenoh round
//! trips ([`pingpong`]: `deltacell-fleet bench-pong` and `bench-ping`), since the
//! `deltacell` binary links no Zenoh.

pub mod affinity;
pub mod agent;
pub mod keys;
pub mod link;
pub mod message;
pub mod payloads;
pub mod pingpong;
pub mod stop;
pub mod view;

pub use message::{CellStatus, FleetEvent, RunState};

/// What went wrong on the fleet's side.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    /// A Zenoh session could not be opened or configured.
    #[error("zenoh {what}: {source}")]
    Zenoh {
        /// What was being done.
        what: String,
        /// Zenoh's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A file of the fleet's settings could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// Bad input: a key, a cell name, an endpoint.
    #[error("{0}")]
    Input(String),
    /// A bench round trip that failed: no pong, a wrong or missing echo.
    #[error("{0}")]
    RoundTrip(String),
}

impl FleetError {
    pub(crate) fn zenoh(what: impl Into<String>, e: zenoh::Error) -> Self {
        Self::Zenoh {
            what: what.into(),
            source: e,
        }
    }
}
