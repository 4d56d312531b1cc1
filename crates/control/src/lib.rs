//! The cell's controllers, behind one [`Controller`] trait:
//!
//! - [`MbIlc`]: the paper's model-based ILC, eqs. (4)–(7):
//!   τ = M_n(q)[K_p q̃ + K_d q̃̇ + u], u_{k+1} = u_k + Λq̃_k + Γq̃̇_k + μ·φ(z_{k+1} − z_k),
//!   z = q̃̇ + ζq̃, with φ = sgn or a saturation;
//! - [`Pid`]: the conventional baseline;
//! - [`PdIlc`]: PD plus Arimoto's PD-type learning law.
//!
//! Lifecycle: `new` allocates the learning memory for the longest iteration and may
//! fail; [`Controller::begin_iteration`] is called before sample 0 of every
//! iteration; [`Controller::step`] runs once per cycle and never allocates.
//!
//! [`gains`] checks the convergence conditions (10), (12)–(15) of the paper's theorem.

pub mod gains;
mod learning;
mod mbilc;
pub mod memory_file;
mod pdilc;
mod pid;

use deltacell_model::{Delta, KinematicsError};
use deltacell_trajectory::Reference;
use nalgebra::Vector3;
use thiserror::Error;

pub use mbilc::{MbIlc, MbIlcGains, Robust};
pub use memory_file::{MemoryError, MemoryIdentity, StoredMemory};
pub use pdilc::{LearnFrom, PdIlc, PdIlcGains};
pub use pid::{Pid, PidGains};

/// What the controller measures of the robot at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState {
    /// Joint angles q (rad).
    pub q: Vector3<f64>,
    /// Joint velocities q̇ (rad/s).
    pub qd: Vector3<f64>,
}

/// Why a controller could not produce a torque for this cycle. `Copy`: it may occur
/// inside the cycle, where failing must not allocate.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ControlError {
    /// The sample index lies beyond the memory allocated for one iteration.
    #[error("sample {index} beyond the learning memory of {capacity} samples")]
    SampleOutOfRange {
        /// The sample index asked for.
        index: usize,
        /// Samples the memory holds.
        capacity: usize,
    },
    /// The measured state or the reference is NaN or infinite.
    #[error("non-finite measurement or reference")]
    NonFinite,
    /// The nominal model cannot be evaluated at the measured joint angles.
    #[error("nominal model at the measured joints: {0}")]
    Model(#[from] KinematicsError),
}

/// A joint-torque controller for a repeated trajectory.
///
/// Implementations preallocate in their constructor; `step` must not allocate, lock
/// or do I/O, because it runs inside the control cycle.
pub trait Controller {
    /// Starts iteration `k` (1-based): the plant has been reset to the start of the
    /// path (the paper's assumption A2). Learning controllers roll their memory over;
    /// others reset their integrators.
    fn begin_iteration(&mut self, k: u32);

    /// The torque command for sample `i` of the current iteration.
    ///
    /// # Errors
    /// [`ControlError`] if the sample is out of range, an input is non-finite or the
    /// nominal model fails at the measured configuration.
    fn step(
        &mut self,
        i: usize,
        state: &JointState,
        reference: &Reference,
    ) -> Result<Vector3<f64>, ControlError>;

    /// Sample `i` of the current iteration was not measured: the plant skipped it
    /// (an overrun) and held the last command. Learning controllers learn only from
    /// measured samples: the slot keeps what the last iteration that measured it
    /// stored, so the next iteration learns from that one. Others ignore it.
    /// Never allocates.
    fn skip(&mut self, i: usize) {
        let _ = i;
    }

    /// Touches the memory that [`Controller::step`] will read at sample `i`, so the
    /// cycle finds it in cache (called while waiting for the state). Never allocates.
    fn warm(&self, i: usize) {
        let _ = i;
    }
}

/// Any of the three controllers, dispatched without a heap allocation.
// One lives per controller process: its size does not matter, its indirection would.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum AnyController {
    /// Model-based ILC.
    MbIlc(MbIlc),
    /// PID.
    Pid(Pid),
    /// PD + PD-type ILC.
    PdIlc(PdIlc),
}

impl AnyController {
    /// The learning memory of a learning controller (`None`: a PID).
    fn learning(&self) -> Option<&learning::LearningMemory> {
        match self {
            Self::MbIlc(c) => Some(&c.memory),
            Self::PdIlc(c) => Some(&c.memory),
            Self::Pid(_) => None,
        }
    }

    /// Whether it learns (has a memory to keep).
    #[must_use]
    pub fn learns(&self) -> bool {
        self.learning().is_some()
    }

    /// Its memory file's image at the end of iteration `k`, into `out` (cleared
    /// first; with its capacity reserved nothing is allocated); `false` for a
    /// controller that does not learn.
    pub fn encode_memory(&self, identity: &MemoryIdentity, k: u32, out: &mut Vec<u8>) -> bool {
        self.learning()
            .map(|m| memory_file::encode(identity, k, m, out))
            .is_some()
    }

    /// Takes over what `from` has learned (the same kind of controller, other
    /// gains: an operator's change between iterations): the next
    /// [`Controller::begin_iteration`] learns from it as `from` would have. A
    /// PID learns nothing; a controller of another kind is left as it is.
    pub fn carry_learning(&mut self, from: &mut AnyController) {
        match (self, from) {
            (Self::MbIlc(to), Self::MbIlc(from)) => {
                std::mem::swap(&mut to.memory, &mut from.memory)
            }
            (Self::PdIlc(to), Self::PdIlc(from)) => {
                std::mem::swap(&mut to.memory, &mut from.memory)
            }
            _ => {}
        }
    }

    /// Takes over `stored` as the iteration just completed: the next
    /// [`Controller::begin_iteration`] learns from it. A PID ignores it.
    pub fn restore_memory(&mut self, stored: &StoredMemory) {
        match self {
            Self::MbIlc(c) => c.memory.restore(&stored.slots, stored.recorded),
            Self::PdIlc(c) => c.memory.restore(&stored.slots, stored.recorded),
            Self::Pid(_) => {}
        }
    }
}

impl Controller for AnyController {
    fn begin_iteration(&mut self, k: u32) {
        match self {
            Self::MbIlc(c) => c.begin_iteration(k),
            Self::Pid(c) => c.begin_iteration(k),
            Self::PdIlc(c) => c.begin_iteration(k),
        }
    }

    fn step(
        &mut self,
        i: usize,
        state: &JointState,
        reference: &Reference,
    ) -> Result<Vector3<f64>, ControlError> {
        match self {
            Self::MbIlc(c) => c.step(i, state, reference),
            Self::Pid(c) => c.step(i, state, reference),
            Self::PdIlc(c) => c.step(i, state, reference),
        }
    }

    fn skip(&mut self, i: usize) {
        match self {
            Self::MbIlc(c) => c.skip(i),
            Self::Pid(c) => c.skip(i),
            Self::PdIlc(c) => c.skip(i),
        }
    }

    fn warm(&self, i: usize) {
        match self {
            Self::MbIlc(c) => c.warm(i),
            Self::Pid(c) => c.warm(i),
            Self::PdIlc(c) => c.warm(i),
        }
    }
}

/// Position and velocity errors q̃ = q_d − q, q̃̇ = q̇_d − q̇, checked finite.
fn tracking_errors(
    state: &JointState,
    reference: &Reference,
) -> Result<(Vector3<f64>, Vector3<f64>), ControlError> {
    let e = reference.q - state.q;
    let ed = reference.qd - state.qd;
    if e.iter().chain(ed.iter()).all(|v| v.is_finite()) {
        Ok((e, ed))
    } else {
        Err(ControlError::NonFinite)
    }
}

/// The gravity torque G_n(q) of `nominal` at `q`, or zero without one: what a
/// gravity-compensating baseline adds to its command.
fn gravity_of(nominal: Option<&Delta>, q: &Vector3<f64>) -> Result<Vector3<f64>, ControlError> {
    match nominal {
        Some(robot) => Ok(robot.gravity(&robot.pose(q)?)),
        None => Ok(Vector3::zeros()),
    }
}
