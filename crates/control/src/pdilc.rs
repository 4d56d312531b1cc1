use deltacell_model::Delta;
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

use crate::learning::LearningMemory;
use crate::{ControlError, Controller, JointState, gravity_of, tracking_errors};

/// Which iteration's error the PD-type update of the PD-ILC learns from. The
/// paper names the law ("PD plus PD-type ILC", Arimoto) without writing it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LearnFrom {
    /// u_{k+1} = u_k + Λq̃_k + Γq̃̇_k: the previous iteration's error, as eq. (5)
    /// writes the model-based ILC's (Arimoto's off-line update).
    #[default]
    Previous,
    /// u_k = u_{k−1} + Λq̃_k + Γq̃̇_k: the current iteration's error at the same
    /// sample (a current-iteration update).
    Current,
}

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
    /// Which iteration's error the update learns from.
    pub learn_from: LearnFrom,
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
            learn_from: LearnFrom::Previous,
        }
    }
}

/// PD feedback plus Arimoto's PD-type learning feedforward:
/// τ_k = K_p q̃_k + K_d q̃̇_k + u_k (+ G_n(q) with gravity compensation),
/// u_{k+1} = u_k + Λq̃_k + Γq̃̇_k (or from the current error, [`LearnFrom`]).
#[derive(Debug, Clone)]
pub struct PdIlc {
    gains: PdIlcGains,
    pub(crate) memory: LearningMemory,
    gravity: Option<Delta>,
}

impl PdIlc {
    /// A controller with learning memory for iterations of up to `capacity` samples.
    #[must_use]
    pub fn new(gains: PdIlcGains, capacity: usize) -> Self {
        Self {
            gains,
            memory: LearningMemory::new(capacity),
            gravity: None,
        }
    }

    /// The same controller adding the gravity torque G_n(q) of `nominal` at the
    /// measured joints.
    #[must_use]
    pub fn with_gravity(mut self, nominal: Delta) -> Self {
        self.gravity = Some(nominal);
        self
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
        let u = match g.learn_from {
            LearnFrom::Previous => {
                self.memory
                    .learn(i, &g.lambda, &g.gamma, e, ed, Vector3::zeros(), |_| {
                        Vector3::zeros()
                    })?
            }
            LearnFrom::Current => self.memory.learn_current(i, &g.lambda, &g.gamma, e, ed)?,
        };
        let pd = g.kp.component_mul(&e) + g.kd.component_mul(&ed) + u;
        Ok(pd + gravity_of(self.gravity.as_ref(), &state.q)?)
    }
}
