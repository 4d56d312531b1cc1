use nalgebra::Vector3;

use crate::GRAVITY;

/// Lengths of the kinematic chain, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Upper-arm length L.
    pub upper_arm: f64,
    /// Forearm (parallelogram) length l.
    pub forearm: f64,
    /// R' = R − r, base radius minus platform radius: the only radii the model needs.
    pub radius_offset: f64,
}

/// Masses (kg) and actuator inertia (kg·m²) of Codourey's lumped model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Masses {
    /// Upper arm m_b, a uniform rod.
    pub upper_arm: f64,
    /// One forearm m_fb (the parallelogram of one arm).
    pub forearm: f64,
    /// Elbow m_c, a point mass at distance L.
    pub elbow: f64,
    /// Travelling plate m_n.
    pub platform: f64,
    /// Actuator inertia I_m referred to the arm axis.
    pub actuator_inertia: f64,
    /// Payload carried by the platform.
    pub payload: f64,
}

/// Geometry and masses of one robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeltaParams {
    /// Lengths.
    pub geometry: Geometry,
    /// Masses and inertia.
    pub masses: Masses,
}

impl Default for DeltaParams {
    /// The defaults of `delta-model.md`: the paper's masses, L = 0.205 m and
    /// l = 0.380 m (the paper's table has them swapped), R' = 0.10 m, I_m = 0.3 kg·m².
    fn default() -> Self {
        Self {
            geometry: Geometry {
                upper_arm: 0.205,
                forearm: 0.380,
                radius_offset: 0.10,
            },
            masses: Masses {
                upper_arm: 0.098,
                forearm: 0.028,
                elbow: 0.015,
                platform: 0.042,
                actuator_inertia: 0.3,
                payload: 0.0,
            },
        }
    }
}

impl DeltaParams {
    /// The same robot with every mass and the actuator inertia scaled by `factor`.
    ///
    /// M, C and G are linear in these, so `scaled(1 − f)` is exactly the nominal
    /// model M_n = M − f·M (same for C and G) of the paper's model error.
    #[must_use]
    pub fn scaled(&self, factor: f64) -> Self {
        let m = self.masses;
        Self {
            geometry: self.geometry,
            masses: Masses {
                upper_arm: m.upper_arm * factor,
                forearm: m.forearm * factor,
                elbow: m.elbow * factor,
                platform: m.platform * factor,
                actuator_inertia: m.actuator_inertia * factor,
                payload: m.payload * factor,
            },
        }
    }
}

/// Share of each forearm's mass lumped at its elbow (Codourey): 2/3; the rest goes
/// to the platform.
pub const ELBOW_SHARE: f64 = 2.0 / 3.0;

/// A Delta robot: its parameters and the constants derived from them once.
#[derive(Debug, Clone, Copy)]
pub struct Delta {
    pub(crate) params: DeltaParams,
    /// u_i = (cos φ_i, sin φ_i, 0).
    pub(crate) axis: [Vector3<f64>; 3],
    /// I_b = I_m + L²(m_b/3 + m_c + r_m m_fb).
    pub(crate) arm_inertia: f64,
    /// m_nt = m_n + m_payload + 3(1 − r_m) m_fb.
    pub(crate) platform_mass: f64,
    /// g·L·(m_b/2 + m_c + r_m m_fb): amplitude of each arm's gravity torque.
    pub(crate) arm_gravity: f64,
}

impl Delta {
    /// Builds the robot; derived constants are computed here, not per cycle.
    #[must_use]
    pub fn new(params: DeltaParams) -> Self {
        let axis = [0.0_f64, 120.0, 240.0].map(|deg: f64| {
            let phi = deg.to_radians();
            Vector3::new(phi.cos(), phi.sin(), 0.0)
        });
        let mut robot = Self {
            params,
            axis,
            arm_inertia: 0.0,
            platform_mass: 0.0,
            arm_gravity: 0.0,
        };
        robot.update_masses();
        robot
    }

    fn update_masses(&mut self) {
        let m = self.params.masses;
        let l = self.params.geometry.upper_arm;
        self.arm_inertia =
            m.actuator_inertia + l * l * (m.upper_arm / 3.0 + m.elbow + ELBOW_SHARE * m.forearm);
        self.platform_mass = m.platform + m.payload + 3.0 * (1.0 - ELBOW_SHARE) * m.forearm;
        self.arm_gravity = GRAVITY * l * (m.upper_arm / 2.0 + m.elbow + ELBOW_SHARE * m.forearm);
    }

    /// Changes the payload on the platform (kg); used by the payload schedule
    /// between iterations. Cheap, allocation-free.
    pub fn set_payload(&mut self, payload_kg: f64) {
        self.params.masses.payload = payload_kg;
        self.update_masses();
    }

    /// The parameters this robot was built from.
    #[must_use]
    pub fn params(&self) -> &DeltaParams {
        &self.params
    }

    /// I_b: the inertia of one arm about its axis, actuator included (kg·m²).
    #[must_use]
    pub fn arm_inertia(&self) -> f64 {
        self.arm_inertia
    }

    /// m_nt: the translating mass (platform, payload, 1/3 of each forearm), kg.
    #[must_use]
    pub fn platform_mass(&self) -> f64 {
        self.platform_mass
    }
}
