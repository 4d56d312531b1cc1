//! `run.mcap`: every sample of a run in one MCAP file, the robotics log format that
//! Foxglove, PlotJuggler and ROS 2 tools read without deltacell.
//!
//! - One channel per topic, `/deltacell/<cell>/<topic>` (the cell's service names:
//!   `plant/state`, `trajectory/setpoint`, `controller/command`, `plant/applied`,
//!   `status`): the cycle topics CDR with a `ros2msg` definition (as ROS 2
//!   writes them), `status` JSON with a JSON Schema (see [`payload`] for what a
//!   payload holds and why the wall clock is not in it).
//! - zstd-compressed chunks, one per iteration (at most [`CHUNK_SIZE`] bytes of
//!   messages), with message indexes and the summary (statistics, chunk index) at
//!   the end.
//! - The config file as an attachment; the session (`deltacell`), each complete
//!   iteration (`deltacell.iteration`, after its chunk) and each controller run
//!   (`deltacell.run`) as metadata records.
//! - A file whose writer was lost (a logger killed mid-run) is completed by
//!   [`recover`]: cut back to its last complete iteration, summary added.
//!
//! The logger of `deltacell run` hands every sample it receives to a writer
//! thread ([`Session`], which drives a [`Recorder`]); `deltacell sim` runs an
//! [`Encoder`] in each controller's thread (the same payloads, times and
//! sequence numbers, chunks compressed there) and one [`Recorder`] writes their
//! pieces in order ([`Recorder::write`]). [`read`] reads a
//! file back (tests, tools; `cargo run -p deltacell-record --example info --
//! run.mcap` prints one).

pub mod cdr;
mod error;
mod mcap_file;
pub mod payload;
pub mod read;
mod recover;
mod session;
mod writer;

pub use error::CdrError;
pub use mcap_file::{Chunk, ChunkBuilder};
pub use read::Recording;
pub use recover::{RECOVERED_MARK, Recovered, recover};
pub use session::{FirstError, QUEUE_ITEM_BYTES, RecordMark, Session, granted};
pub use writer::{CHUNK_SIZE, Encoder, Header, Piece, Recorder, RunEnd, RunStart, Timeline};

/// The file's name in a run's output folder.
pub const FILE_NAME: &str = "run.mcap";

/// Name of the metadata record that follows each complete iteration's chunk:
/// the writer puts it there, [`recover`] cuts a lost file back to the last one.
pub const ITERATION_MARK: &str = "deltacell.iteration";

/// Name of the metadata record of an operator's change to a running cell
/// (`deltacell set`, `switch`, `hold`, `resume`): its revision, kind, change,
/// first iteration, controller and settings, as `summary.json`'s `changes`.
pub const CHANGE_RECORD: &str = "deltacell.change";

/// The recorded topics, in channel order: the cell's service names' topic part.
pub const TOPICS: [&str; 6] = [
    "plant/state",
    "trajectory/setpoint",
    "controller/command",
    "plant/applied",
    "status",
    "parameters",
];

/// A recorded topic (index into [`TOPICS`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// `PlantState`.
    State = 0,
    /// `Setpoint`.
    Setpoint = 1,
    /// `Command`.
    Command = 2,
    /// `Applied`.
    Applied = 3,
    /// `Status`.
    Status = 4,
    /// An operator's change (`Parameters`), as `summary.json`'s `changes`.
    Parameters = 5,
}

/// The MCAP topic of `topic` in cell `cell`: `/deltacell/<cell>/<topic>`.
#[must_use]
pub fn topic_name(cell: &str, topic: &str) -> String {
    format!("/deltacell/{cell}/{topic}")
}
