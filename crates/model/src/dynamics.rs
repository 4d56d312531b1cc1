use nalgebra::{Matrix3, Vector3};

use crate::{Delta, GRAVITY, KinematicsError, Pose};

impl Delta {
    /// Inertia matrix M(q) = I_b·1₃ + m_nt JᵀJ.
    #[must_use]
    pub fn mass_matrix(&self, pose: &Pose) -> Matrix3<f64> {
        let j = pose.jacobian();
        Matrix3::identity() * self.arm_inertia + j.tr_mul(j) * self.platform_mass
    }

    /// Coriolis and centrifugal torque C(q, q̇)q̇ = m_nt Jᵀ J̇ q̇.
    #[must_use]
    pub fn coriolis(&self, pose: &Pose, qd: &Vector3<f64>) -> Vector3<f64> {
        pose.jacobian().tr_mul(&pose.jdot_qdot(qd)) * self.platform_mass
    }

    /// The matrix C(q, q̇) = m_nt Jᵀ J̇ itself (for bounds and property checks).
    #[must_use]
    pub fn coriolis_matrix(&self, pose: &Pose, qd: &Vector3<f64>) -> Matrix3<f64> {
        pose.jacobian().tr_mul(&pose.jacobian_dot(qd)) * self.platform_mass
    }

    /// Gravity torque G(q) = −τ_Gn − τ_Gb = m_nt g Jᵀe_z − gL(m_b/2 + m_c + r_m m_fb) cos q.
    #[must_use]
    pub fn gravity(&self, pose: &Pose) -> Vector3<f64> {
        let j = pose.jacobian();
        Vector3::from_fn(|i, _| {
            self.platform_mass * GRAVITY * j[(2, i)] - self.arm_gravity * pose.q[i].cos()
        })
    }

    /// Potential energy V with G = ∇V: m_nt g z_P − gL(m_b/2 + m_c + r_m m_fb) Σ sin q_i.
    #[must_use]
    pub fn potential_energy(&self, pose: &Pose) -> f64 {
        self.platform_mass * GRAVITY * pose.p.z - self.arm_gravity * pose.q.map(f64::sin).sum()
    }

    /// Kinetic energy ½ q̇ᵀ M q̇.
    #[must_use]
    pub fn kinetic_energy(&self, pose: &Pose, qd: &Vector3<f64>) -> f64 {
        0.5 * qd.dot(&(self.mass_matrix(pose) * qd))
    }

    /// Joint acceleration q̈ = M⁻¹(τ − C q̇ − G) for a net applied torque `tau`
    /// (disturbance already subtracted).
    ///
    /// # Errors
    /// [`KinematicsError::ParallelSingularity`] if M is not positive definite
    /// (cannot happen for positive masses away from singularities).
    pub fn forward_dynamics(
        &self,
        pose: &Pose,
        qd: &Vector3<f64>,
        tau: &Vector3<f64>,
    ) -> Result<Vector3<f64>, KinematicsError> {
        let rhs = tau - self.coriolis(pose, qd) - self.gravity(pose);
        let chol = self
            .mass_matrix(pose)
            .cholesky()
            .ok_or(KinematicsError::ParallelSingularity)?;
        Ok(chol.solve(&rhs))
    }
}
