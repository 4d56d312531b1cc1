use deltacell_model::Delta;
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

use crate::learning::LearningMemory;
use crate::{ControlError, Controller, JointState, tracking_errors};

/// The robust term's switching function φ in μ·φ(z̃).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Robust {
    /// φ = sgn(z̃), the law as written in eq. (5) (sgn 0 = 0).
    Sign,
    /// φ = sat(z̃ / width): linear inside the boundary layer |z̃| < width (rad/s), the
    /// paper's remark against chattering.
    Saturation {
        /// Boundary-layer half-width (rad/s), > 0.
        width: f64,
    },
}

impl Robust {
    fn apply(self, x: f64) -> f64 {
        match self {
            Self::Sign if x > 0.0 => 1.0,
            Self::Sign if x < 0.0 => -1.0,
            Self::Sign => 0.0,
            Self::Saturation { width } => (x / width).clamp(-1.0, 1.0),
        }
    }
}

/// Gains of the model-based ILC (diagonal matrices as their diagonals).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MbIlcGains {
    /// K_p (1/s²).
    pub kp: Vector3<f64>,
    /// K_d (1/s).
    pub kd: Vector3<f64>,
    /// Λ, learning gain on q̃ (1/s²).
    pub lambda: Vector3<f64>,
    /// Γ, learning gain on q̃̇ (1/s).
    pub gamma: Vector3<f64>,
    /// ζ in z = q̃̇ + ζq̃ (1/s).
    pub zeta: f64,
    /// μ, amplitude of the robust term (rad/s²).
    pub mu: f64,
    /// The switching function.
    pub robust: Robust,
}

impl MbIlcGains {
    /// The paper's gains: K_p = 600, K_d = 40, Λ = 18.3, Γ = 1.22, ζ = 15, with the
    /// robust amplitude and boundary layer the project chose by measurement (README).
    #[must_use]
    pub fn paper() -> Self {
        Self {
            kp: Vector3::repeat(600.0),
            kd: Vector3::repeat(40.0),
            lambda: Vector3::repeat(18.3),
            gamma: Vector3::repeat(1.22),
            zeta: 15.0,
            mu: 0.05,
            robust: Robust::Saturation { width: 0.05 },
        }
    }
}

/// The model-based ILC of eqs. (4)–(7), with the nominal model M_n evaluated at the
/// measured joints every cycle (DGM and Jacobian).
#[derive(Debug, Clone)]
pub struct MbIlc {
    gains: MbIlcGains,
    nominal: Delta,
    pub(crate) memory: LearningMemory,
    /// The joints of the last step: where [`Controller::warm`] evaluates M_n.
    last_q: Vector3<f64>,
}

impl MbIlc {
    /// A controller with learning memory for iterations of up to `capacity` samples.
    #[must_use]
    pub fn new(gains: MbIlcGains, nominal: Delta, capacity: usize) -> Self {
        Self {
            gains,
            nominal,
            memory: LearningMemory::new(capacity),
            last_q: Vector3::zeros(),
        }
    }

    /// Forgets what was learnt.
    pub fn reset(&mut self) {
        self.memory.clear();
    }

    /// The gains in use.
    #[must_use]
    pub fn gains(&self) -> &MbIlcGains {
        &self.gains
    }
}

impl Controller for MbIlc {
    fn begin_iteration(&mut self, _k: u32) {
        self.memory.begin_iteration();
    }

    fn skip(&mut self, i: usize) {
        self.memory.skip(i);
    }

    fn warm(&self, i: usize) {
        self.memory.warm(i);
        // The nominal model's code and data, at the last measured joints: the
        // cycle's M_n(q) then runs from cache.
        if let Ok(pose) = self.nominal.pose(&self.last_q) {
            std::hint::black_box(self.nominal.mass_matrix(&pose));
        }
    }

    fn step(
        &mut self,
        i: usize,
        state: &JointState,
        reference: &Reference,
    ) -> Result<Vector3<f64>, ControlError> {
        let g = &self.gains;
        let (e, ed) = tracking_errors(state, reference)?;
        let z = ed + e * g.zeta;
        // u_{k+1}(t) = u_k + Λq̃_k + Γq̃̇_k + μ φ(z_{k+1} − z_k); u_1 = 0.
        let u = self
            .memory
            .learn(i, &g.lambda, &g.gamma, e, ed, z, |prev| {
                (z - prev.z).map(|x| g.robust.apply(x)) * g.mu
            })?;
        self.last_q = state.q;
        let pose = self.nominal.pose(&state.q)?;
        let mass = self.nominal.mass_matrix(&pose);
        Ok(mass * (g.kp.component_mul(&e) + g.kd.component_mul(&ed) + u))
    }
}
