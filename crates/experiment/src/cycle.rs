//! The cycle of the experiment: plant state, controller step, plant step, every
//! sample of every iteration, shown to an observer.

use deltacell_control::{ControlError, Controller, JointState};
use deltacell_model::KinematicsError;
use deltacell_trajectory::{Reference, ReferenceTable};
use nalgebra::Vector3;
use thiserror::Error;

use deltacell_sim::{Actuation, Measurement, Plant, PlantError};

/// What the loop reports to its observer (the recorder of metrics and traces).
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// One cycle: the reference and the state at sample `state.i`, and the torque
    /// the plant then applied over the period.
    Sample {
        /// The reference of this sample.
        reference: &'a Reference,
        /// The measured state the controller acted on.
        state: &'a Measurement,
        /// The torque the controller commanded (before the plant's clipping).
        command: &'a Vector3<f64>,
        /// What the plant applied.
        applied: &'a Actuation,
    },
    /// Iteration `k` is complete.
    IterationEnd {
        /// The iteration.
        k: u32,
    },
}

/// Which side of the loop failed.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum RunErrorKind {
    /// The controller.
    #[error("controller: {0}")]
    Control(#[from] ControlError),
    /// The plant.
    #[error("plant: {0}")]
    Plant(#[from] PlantError),
    /// The observer could not record the sample (its DGM of the measured joints failed).
    #[error("recording the sample: {0}")]
    Record(KinematicsError),
}

/// A failed run, with where it failed.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
#[error("iteration {k}, sample {i}: {kind}")]
pub struct RunError {
    /// Iteration.
    pub k: u32,
    /// Sample.
    pub i: usize,
    /// What failed.
    pub kind: RunErrorKind,
}

impl RunError {
    /// Whether the closed loop diverged: the robot left its workspace (or the
    /// nominal model could not follow it there), the state or the command went
    /// non-finite, or a command passed the limit. A result of the experiment
    /// (a controller that cannot hold this robot), not a fault of the program.
    #[must_use]
    pub fn is_divergence(&self) -> bool {
        match self.kind {
            RunErrorKind::Plant(_) | RunErrorKind::Record(_) => true,
            RunErrorKind::Control(e) => !matches!(e, ControlError::SampleOutOfRange { .. }),
        }
    }
}

/// Runs iterations `1..=iterations` of `controller` on `plant` along `references`,
/// one cycle at a time in the order of the process set: the plant publishes its
/// state, the controller computes the command from state and setpoint, the plant
/// applies it over the period.
///
/// # Errors
/// The first [`RunError`]; `observer` has seen every sample before it. An error
/// returned by `observer` stops the run too.
pub fn run_iterations<C: Controller + ?Sized>(
    controller: &mut C,
    plant: &mut Plant,
    references: &ReferenceTable,
    iterations: u32,
    observer: impl FnMut(Event<'_>) -> Result<(), KinematicsError>,
) -> Result<(), RunError> {
    run_iterations_from(controller, plant, references, 1, iterations, observer)
}

/// [`run_iterations`] over iterations `first..=last` only: a run resumed from a
/// learning memory that ends at `first − 1` (the plant has drawn its
/// disturbance for the iterations before `first`).
///
/// # Errors
/// As [`run_iterations`].
pub fn run_iterations_from<C: Controller + ?Sized>(
    controller: &mut C,
    plant: &mut Plant,
    references: &ReferenceTable,
    first: u32,
    last: u32,
    mut observer: impl FnMut(Event<'_>) -> Result<(), KinematicsError>,
) -> Result<(), RunError> {
    let start = references.as_slice()[0];
    for k in first..=last {
        plant.begin_iteration(k, start.q, start.qd);
        controller.begin_iteration(k);
        for (i, reference) in references.as_slice().iter().enumerate() {
            let state = *plant.state();
            let fail = |kind: RunErrorKind| RunError { k, i, kind };
            let joints = JointState {
                q: state.q,
                qd: state.qd,
            };
            let command: Vector3<f64> = controller
                .step(i, &joints, reference)
                .map_err(|e| fail(e.into()))?;
            let applied = plant.step(&command).map_err(|e| fail(e.into()))?;
            observer(Event::Sample {
                reference,
                state: &state,
                command: &command,
                applied: &applied,
            })
            .map_err(|e| fail(RunErrorKind::Record(e)))?;
        }
        observer(Event::IterationEnd { k }).map_err(|e| RunError {
            k,
            i: references.len(),
            kind: RunErrorKind::Record(e),
        })?;
    }
    Ok(())
}
