//! The experiment of the paper, in one process: a scenario's controllers, each on a
//! fresh simulated plant, iteration after iteration, recorded to their metrics.
//!
//! [`run_iterations`] is the cycle, in the order of the process set (the plant
//! publishes its state, the controller computes the command, the plant applies
//! it); [`run_controller`] runs one controller of a scenario through it to its
//! [`ControllerResult`](deltacell_run_folder::ControllerResult), as `deltacell sim`,
//! `report` and `fit` do. The plant (`deltacell-sim`) and the controllers
//! (`deltacell-control`) do not know each other; this crate puts them together.

mod cycle;
mod run;

pub use cycle::{Event, RunError, RunErrorKind, run_iterations, run_iterations_from};
pub use run::{run_all, run_controller, run_controller_observed, run_controller_resumed};
