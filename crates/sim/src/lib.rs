//! The simulated robot.
//!
//! [`Plant`] integrates the *actual* robot (the controller only knows the nominal
//! model) with RK4 substeps, holding the torque between samples, clipping it at the
//! torque limit, adding the paper's disturbance drawn per iteration (or per
//! sample) from a seeded generator and the payload of the schedule. It knows no
//! controller: the loop that runs one against it is `deltacell-experiment`'s.

mod plant;

pub use plant::{
    Actuation, Disturbance, Draw, IdealPlant, Measurement, PayloadStep, Plant, PlantConfig,
    PlantError, PlantModel, check_command, period_times,
};
