use nalgebra::Vector3;

use crate::ControlError;

/// The memory of an ILC law: what it applied and saw at every sample of the last
/// iteration, updated in place. At sample i of iteration k+1 the slot still holds
/// iteration k (u_k, q̃_k, q̃̇_k, z_k), is read, and is overwritten with k+1.
#[derive(Debug, Clone)]
pub(crate) struct LearningMemory {
    slots: Vec<Slot>,
    /// Samples recorded in the previous iteration.
    previous_len: usize,
    /// Samples recorded so far in the current iteration.
    current_len: usize,
}

/// One sample of the previous iteration.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Slot {
    /// Learning input u_k.
    pub u: Vector3<f64>,
    /// Position error q̃_k.
    pub e: Vector3<f64>,
    /// Velocity error q̃̇_k.
    pub ed: Vector3<f64>,
    /// z_k = q̃̇_k + ζq̃_k (used by the robust term only).
    pub z: Vector3<f64>,
}

impl LearningMemory {
    /// Memory for iterations of up to `capacity` samples, zero: u_1 = 0.
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            slots: vec![Slot::default(); capacity],
            previous_len: 0,
            current_len: 0,
        }
    }

    /// Rolls over to the next iteration.
    pub(crate) fn begin_iteration(&mut self) {
        self.previous_len = self.current_len;
        self.current_len = 0;
    }

    /// Forgets everything: the next iteration is a first one.
    pub(crate) fn clear(&mut self) {
        self.previous_len = 0;
        self.current_len = 0;
    }

    /// Sample `i` of the previous iteration, if it ran that far.
    ///
    /// # Errors
    /// [`ControlError::SampleOutOfRange`] if `i` exceeds the capacity.
    pub(crate) fn previous(&self, i: usize) -> Result<Option<Slot>, ControlError> {
        match self.slots.get(i) {
            None => Err(ControlError::SampleOutOfRange {
                index: i,
                capacity: self.slots.len(),
            }),
            Some(s) if i < self.previous_len => Ok(Some(*s)),
            Some(_) => Ok(None),
        }
    }

    /// Stores sample `i` of the current iteration (the index was checked by
    /// [`Self::previous`]).
    pub(crate) fn store(&mut self, i: usize, slot: Slot) {
        self.slots[i] = slot;
        self.current_len = self.current_len.max(i + 1);
    }
}
