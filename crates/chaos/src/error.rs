//! Why a campaign or a soak could not be carried out, named for what failed.
//!
//! A variant's message says what failed; the cause is its `source`, not repeated
//! in the message (print with `{:#}`). A trial that breaks an invariant is not an
//! error: it is a record of the report.

use std::io;
use std::path::PathBuf;

use deltacell_config::{ConfigError, MAX_ITERATIONS};
use thiserror::Error;

/// Why a campaign or a soak could not be carried out. Bad input (flags or config)
/// is found before anything starts ([`ChaosError::exit_code`] 2); the rest fails
/// while running (1).
#[derive(Debug, Error)]
pub enum ChaosError {
    /// The scenario file is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// `--trials 0`.
    #[error("--trials: expected at least 1")]
    NoTrials,
    /// `--iterations` below 2: the fault comes after the first iteration.
    #[error(
        "--iterations: expected at least 2 (the fault comes after the first iteration is on disk)"
    )]
    TooFewIterations,
    /// `--max-exit-ms` negative or not finite.
    #[error("--max-exit-ms: {0} is not a finite number ≥ 0")]
    MaxExitMs(f64),
    /// `--role` names no role of the cell.
    #[error("--role: unknown role {role:?}, expected one of {expected}")]
    UnknownRole {
        /// The name given.
        role: String,
        /// The names it could be, as a list.
        expected: String,
    },
    /// `--fault stall` with `--mode lockstep`.
    #[error("--fault stall: the plant's stall is a realtime fault; use --mode realtime or random")]
    StallInLockstep,
    /// `--fault stall` with a `--role` other than the plant.
    #[error("--fault stall stops the plant: --role must be plant")]
    StallOfAnotherRole,
    /// `--controller` names no controller of the config.
    #[error(
        "--controller: {controller:?} is not a controller of {} (expected one of {expected})",
        config.display()
    )]
    UnknownController {
        /// The name given.
        controller: String,
        /// The config.
        config: PathBuf,
        /// The names it could be, as a list.
        expected: String,
    },
    /// The config with `--set cell.name=<--cell>` is not valid (a bad cell name).
    #[error("--cell {cell:?}")]
    Cell {
        /// The cell name.
        cell: String,
        /// What the config says of it.
        #[source]
        source: ConfigError,
    },
    /// `--duration` is more iterations of the path than a run may have.
    #[error(
        "--duration: {duration_s:.0} s is {iterations:.0} iterations of {iteration_s:.3} s, more than {MAX_ITERATIONS}"
    )]
    TooLong {
        /// The duration asked for (s).
        duration_s: f64,
        /// The iterations it is.
        iterations: f64,
        /// One iteration of the path (s).
        iteration_s: f64,
    },
    /// A folder (the campaign's or the soak's) cannot be created.
    #[error("cannot create {}", dir.display())]
    CreateDir {
        /// The folder.
        dir: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// A file (the JSON report) cannot be written.
    #[error("cannot write {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The report cannot be serialized as JSON.
    #[error("cannot serialize the report as JSON")]
    Json(#[from] serde_json::Error),
    /// A CPU hog (`deltacell soak-hog`) cannot be started.
    #[error("cannot start a CPU hog")]
    Hog(#[source] io::Error),
    /// The soak's run (`deltacell run`) cannot be started.
    #[error("cannot start {}", exe.display())]
    Start {
        /// The executable.
        exe: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
}

impl ChaosError {
    /// The process exit code: 2 for bad input (flags or config: nothing started),
    /// 1 for a failure while running.
    #[must_use]
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Config(_)
            | Self::NoTrials
            | Self::TooFewIterations
            | Self::MaxExitMs(_)
            | Self::UnknownRole { .. }
            | Self::StallInLockstep
            | Self::StallOfAnotherRole
            | Self::UnknownController { .. }
            | Self::Cell { .. }
            | Self::TooLong { .. } => 2,
            Self::CreateDir { .. }
            | Self::Write { .. }
            | Self::Json(_)
            | Self::Hog(_)
            | Self::Start { .. } => 1,
        }
    }
}

/// A text that is not a duration ([`parse_duration`](crate::parse_duration)).
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{text:?} is not a duration: expected a positive number with s, ms, m or h (e.g. 10m, 3s)")]
pub struct DurationError {
    /// The text given.
    pub text: String,
}
