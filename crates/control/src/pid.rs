use deltacell_model::Delta;
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

use crate::{ControlError, Controller, JointState, gravity_of, tracking_errors};

/// Gains of the PID baseline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// K_p (N·m/rad).
    pub kp: Vector3<f64>,
    /// K_d (N·m·s/rad).
    pub kd: Vector3<f64>,
    /// K_i (N·m/(rad·s)).
    pub ki: Vector3<f64>,
}

impl PidGains {
    /// The paper's gains: K_p = 12, K_d = 0.18, K_i = 2.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            kp: Vector3::repeat(12.0),
            kd: Vector3::repeat(0.18),
            ki: Vector3::repeat(2.0),
        }
    }
}

/// Joint PID: τ = K_p q̃ + K_d q̃̇ + K_i ∫q̃ dt (+ G_n(q) with gravity compensation),
/// the integral taken by the rectangle rule at the control period and reset at
/// every iteration (the robot restarts from the path's start). It remembers
/// nothing across iterations: it does not learn.
#[derive(Debug, Clone)]
pub struct Pid {
    gains: PidGains,
    period: f64,
    integral: Vector3<f64>,
    gravity: Option<Delta>,
}

impl Pid {
    /// A PID sampled at `period` seconds.
    #[must_use]
    pub fn new(gains: PidGains, period: f64) -> Self {
        Self {
            gains,
            period,
            integral: Vector3::zeros(),
            gravity: None,
        }
    }

    /// The same PID adding the gravity torque G_n(q) of `nominal` at the measured
    /// joints (a reading of the paper, which does not say whether its baselines
    /// compensate gravity).
    #[must_use]
    pub fn with_gravity(mut self, nominal: Delta) -> Self {
        self.gravity = Some(nominal);
        self
    }
}

impl Controller for Pid {
    fn begin_iteration(&mut self, _k: u32) {
        self.integral = Vector3::zeros();
    }

    fn step(
        &mut self,
        _i: usize,
        state: &JointState,
        reference: &Reference,
    ) -> Result<Vector3<f64>, ControlError> {
        let g = &self.gains;
        let (e, ed) = tracking_errors(state, reference)?;
        self.integral += e * self.period;
        let pid =
            g.kp.component_mul(&e) + g.kd.component_mul(&ed) + g.ki.component_mul(&self.integral);
        Ok(pid + gravity_of(self.gravity.as_ref(), &state.q)?)
    }
}
