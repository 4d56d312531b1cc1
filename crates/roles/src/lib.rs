//! The cell's roles other than the plant (whose loop is the `deltacell-bridge`
//! crate, so that a hardware bridge links only the runtime): the controller, the
//! trajectory generator, and the logger with its run files, MCAP record and live
//! view.

pub mod controller_role;
mod join;
pub mod logger_role;
mod memory_writer;
mod run_files;
mod run_timing;
pub mod trajectory_role;
