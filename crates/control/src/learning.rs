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

    /// Samples recorded in the current iteration (at its end: all it reached).
    pub(crate) fn recorded(&self) -> usize {
        self.current_len
    }

    /// Every slot, as the last iteration left it.
    pub(crate) fn slots(&self) -> &[Slot] {
        &self.slots
    }

    /// Takes over stored `slots` as the iteration just completed, which
    /// recorded `recorded` samples (the next [`LearningMemory::begin_iteration`]
    /// learns from it). Capacities match (checked against the identity's sample
    /// count when the file was loaded).
    pub(crate) fn restore(&mut self, slots: &[Slot], recorded: usize) {
        let n = self.slots.len().min(slots.len());
        self.slots[..n].copy_from_slice(&slots[..n]);
        self.previous_len = 0;
        self.current_len = recorded.min(n);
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

    /// Sample `i` of this iteration was not measured: its slot keeps the last
    /// measured iteration's values (read by the next iteration as if they were this
    /// one's), and it counts as reached.
    pub(crate) fn skip(&mut self, i: usize) {
        if i < self.slots.len() {
            self.current_len = self.current_len.max(i + 1);
        }
    }

    /// Reads slot `i` so that the next [`LearningMemory::learn`] finds it in cache.
    pub(crate) fn warm(&self, i: usize) {
        if let Some(s) = self.slots.get(i) {
            std::hint::black_box(*s);
        }
    }

    /// Arimoto's PD-type update at sample `i`:
    /// u_{k+1}(i) = u_k(i) + Λq̃_k(i) + Γq̃̇_k(i) + extra(sample i of iteration k),
    /// with u_1 = 0 where the previous iteration did not reach `i`. Stores this
    /// iteration's (u, q̃, q̃̇, z) in the slot and returns u_{k+1}(i).
    ///
    /// # Errors
    /// [`ControlError::SampleOutOfRange`] if `i` exceeds the capacity.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn learn(
        &mut self,
        i: usize,
        lambda: &Vector3<f64>,
        gamma: &Vector3<f64>,
        e: Vector3<f64>,
        ed: Vector3<f64>,
        z: Vector3<f64>,
        extra: impl FnOnce(&Slot) -> Vector3<f64>,
    ) -> Result<Vector3<f64>, ControlError> {
        self.replace(i, |slot| {
            let u = match slot {
                Some(s) => s.u + lambda.component_mul(&s.e) + gamma.component_mul(&s.ed) + extra(s),
                None => Vector3::zeros(),
            };
            Slot { u, e, ed, z }
        })
    }

    /// The current-iteration update at sample `i`:
    /// u_k(i) = u_{k−1}(i) + Λq̃_k(i) + Γq̃̇_k(i), with u_0 = 0 where the previous
    /// iteration did not reach `i`. Stores (u_k, q̃_k, q̃̇_k) and returns u_k(i).
    ///
    /// # Errors
    /// [`ControlError::SampleOutOfRange`] if `i` exceeds the capacity.
    pub(crate) fn learn_current(
        &mut self,
        i: usize,
        lambda: &Vector3<f64>,
        gamma: &Vector3<f64>,
        e: Vector3<f64>,
        ed: Vector3<f64>,
    ) -> Result<Vector3<f64>, ControlError> {
        self.replace(i, |slot| Slot {
            u: slot.map_or_else(Vector3::zeros, |s| s.u)
                + lambda.component_mul(&e)
                + gamma.component_mul(&ed),
            e,
            ed,
            z: Vector3::zeros(),
        })
    }

    /// Replaces slot `i` with what `update` makes of it (`None` where the previous
    /// iteration did not reach `i`), marks `i` reached and returns the new u.
    fn replace(
        &mut self,
        i: usize,
        update: impl FnOnce(Option<&Slot>) -> Slot,
    ) -> Result<Vector3<f64>, ControlError> {
        let capacity = self.slots.len();
        let reached = i < self.previous_len;
        let slot = self
            .slots
            .get_mut(i)
            .ok_or(ControlError::SampleOutOfRange { index: i, capacity })?;
        *slot = update(reached.then_some(&*slot));
        let u = slot.u;
        self.current_len = self.current_len.max(i + 1);
        Ok(u)
    }
}
