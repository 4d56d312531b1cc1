//! What a run produces: per-iteration metrics of tracking (RMSE, eq. 38, and MaxAE,
//! eq. 39, of the platform position in mm per axis; joint RMSE; torque RMS and peak),
//! traces of selected iterations, and the files `summary.json`, `iterations.csv`,
//! `trace.csv`, plus the tables printed at the end of a run.
//!
//! The [`Recorder`] is fed sample by sample from whatever runs the cell (the
//! in-process loop of `deltacell sim`, or a logger process), so every mode computes
//! its metrics with the same code.

mod metrics;
mod output;
pub mod run_folder;
mod tables;

pub use metrics::{Axes, IterationMetrics, Recorder, SampleRecord, TraceRow};
pub use output::{
    ControllerResult, Fault, METRICS_OVER, RunHeader, RunWriter, Summary, check_output_dir,
    write_run,
};
pub use tables::{fmt_value, iteration_table, side_by_side};
