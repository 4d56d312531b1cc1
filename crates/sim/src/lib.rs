//! The simulated robot and the experiment loop that runs it against a controller in
//! one process.
//!
//! [`Plant`] integrates the *actual* robot (the controller only knows the nominal
//! model) with RK4 substeps, holding the torque between samples, clipping it at the
//! torque limit, adding the paper's disturbance drawn per iteration (or per
//! sample) from a seeded generator and the payload of the schedule. [`run_iterations`] is the loop of
//! `deltacell sim`: the order of its calls is the cycle of the process set.

mod experiment;
mod plant;

pub use experiment::{Event, RunError, RunErrorKind, run_iterations};
pub use plant::{
    Applied, Disturbance, Draw, IdealPlant, PayloadStep, Plant, PlantConfig, PlantError,
    PlantModel, PlantState, check_command, period_times,
};
