//! The run folder's format, owned here and used by every writer and reader of it
//! (sim, the logger, report, figures, chaos, bench, the supervisor's trim, the
//! fleet): the files and their names, the [`FORMAT`] version they state, their
//! rows and records as types that serialize and deserialize, the readers that
//! refuse a newer format by name, and the writer that leaves complete rows only.
//! `docs/outputs.md` describes each file. What the numbers mean and how they are
//! computed is `deltacell-report`'s.

mod contract;
mod rows;
mod summary;
mod writer;

pub use contract::{
    DeviceLink, FORMAT, ITERATIONS, LATENCY, LatencyFile, LatencyRun, MissRecord, OverrunRecord,
    RunFolderError, SUMMARY, SamplesLost, TRACE, iteration_rows, read_latency, read_summary,
    replace_summary, write_latency,
};
pub use rows::{Axes, IterationMetrics, SampleRecord, TraceRow};
pub use summary::{Change, ControllerResult, METRICS_OVER, Summary};
pub use writer::{Fault, RunHeader, RunWriter, check_output_dir, write_run};
