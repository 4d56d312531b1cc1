//! What a run's numbers mean: per-iteration metrics of tracking (RMSE, eq. 38, and
//! MaxAE, eq. 39, of the platform position in mm per axis; joint RMSE; torque RMS
//! and peak), traces of selected iterations, and the tables printed at the end of a
//! run. The files they are written to are `deltacell-run-folder`'s.
//!
//! The [`Recorder`] is fed sample by sample from whatever runs the cell (the
//! in-process loop of `deltacell sim`, or a logger process), so every mode computes
//! its metrics with the same code.

mod metrics;
mod tables;

pub use metrics::Recorder;
pub use tables::{fmt_value, iteration_table, side_by_side};
