use deltacell_trajectory::Reference;
use nalgebra::Vector3;

use crate::learning::LearningMemory;
use crate::{ControlError, Controller, JointState, tracking_errors};

/// Gains of the PD + PD-type ILC baseline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdIlcGains {
    /// K_p (N·m/rad).
    pub kp: Vector3<f64>,
    /// K_d (N·m·s/rad).
    pub kd: Vector3<f64>,
    /// Λ, learning gain on q̃ (N·m/rad).
    pub lambda: Vector3<f64>,
    /// Γ, learning gain on q̃̇ (N·m·s/rad).
    pub gamma: Vector3<f64>,
}

impl PdIlcGains {
    /// The paper's gains: K_p = 8, K_d = 0.08, Λ = 0.5, Γ = 0.02.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            kp: Vector3::repeat(8.0),
            kd: Vector3::repeat(0.08),
            lambda: Vector3::repeat(0.5),
            gamma: Vector3::repeat(0.02),
        }
    }
}

/// PD feedback plus Arimoto's PD-type learning feedforward:
/// τ_k = K_p q̃_k + K_d q̃̇_k + u_k, u_{k+1} = u_k + Λq̃_k + Γq̃̇_k.
#[derive(Debug, Clone)]
pub struct PdIlc {
    gains: PdIlcGains,
    memory: LearningMemory,
}

impl PdIlc {
    /// A controller with learning memory for iterations of up to `capacity` samples.
    #[must_use]
    pub fn new(gains: PdIlcGains, capacity: usize) -> Self {
        Self {
            gains,
            memory: LearningMemory::new(capacity),
        }
    }
}

impl Controller for PdIlc {
    fn begin_iteration(&mut self, _k: u32) {
        self.memory.begin_iteration();
    }

    fn skip(&mut self, i: usize) {
        self.memory.skip(i);
    }

    fn warm(&self, i: usize) {
        self.memory.warm(i);
    }

    fn step(
        &mut self,
        i: usize,
        state: &JointState,
        reference: &Reference,
    ) -> Result<Vector3<f64>, ControlError> {
        let g = &self.gains;
        let (e, ed) = tracking_errors(state, reference)?;
        let u = self
            .memory
            .learn(i, &g.lambda, &g.gamma, e, ed, Vector3::zeros(), |_| {
                Vector3::zeros()
            })?;
        Ok(g.kp.component_mul(&e) + g.kd.component_mul(&ed) + u)
    }
}
