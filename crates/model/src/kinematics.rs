use nalgebra::{Matrix3, Vector3};

use crate::{Delta, KinematicsError};

/// Relative tolerance below which `det J_x` (scaled by l³) or `s_iᵀ b_i` (scaled by
/// l·L) counts as singular.
const SINGULAR_TOL: f64 = 1e-9;

/// The robot at one joint configuration: platform position, forearm vectors and the
/// Jacobian, computed once and reused by everything that needs them in a cycle.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    /// Joint angles q (rad).
    pub q: Vector3<f64>,
    /// Platform position P (m).
    pub p: Vector3<f64>,
    /// Forearm vectors s_i = P − E_i.
    s: [Vector3<f64>; 3],
    /// b_i = ∂E_i/∂q_i.
    b: [Vector3<f64>; 3],
    /// ∂b_i/∂q_i.
    b2: [Vector3<f64>; 3],
    /// s_iᵀ b_i, the diagonal of J_q.
    jq: Vector3<f64>,
    /// J_x⁻¹ (rows of J_x are s_iᵀ).
    jx_inv: Matrix3<f64>,
    /// J = J_x⁻¹ J_q, so that Ṗ = J q̇.
    j: Matrix3<f64>,
}

impl Delta {
    /// Elbow E_i(q_i) of arm `i` (0-based), already shifted by −r·u_i so that the
    /// loop closes on P: ‖P − E_i‖ = l.
    #[must_use]
    pub fn elbow(&self, i: usize, qi: f64) -> Vector3<f64> {
        let g = &self.params.geometry;
        self.axis[i] * (g.radius_offset + g.upper_arm * qi.cos())
            - Vector3::z() * (g.upper_arm * qi.sin())
    }

    /// Inverse geometric model: joint angles that put the platform at `p`.
    ///
    /// # Errors
    /// [`KinematicsError::Unreachable`] naming the first arm that cannot reach `p`,
    /// [`KinematicsError::NonFinite`] for a NaN or infinite input.
    pub fn igm(&self, p: &Vector3<f64>) -> Result<Vector3<f64>, KinematicsError> {
        if !p.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite);
        }
        let g = &self.params.geometry;
        let (big_l, small_l) = (g.upper_arm, g.forearm);
        let mut q = Vector3::zeros();
        for i in 0..3 {
            let (c, s) = (self.axis[i].x, self.axis[i].y);
            let xi = p.x * c + p.y * s;
            let yi = -p.x * s + p.y * c;
            let a = xi - g.radius_offset;
            let rho = a.hypot(p.z);
            let lp2 = small_l * small_l - yi * yi;
            if lp2 <= 0.0 || rho <= 0.0 {
                return Err(KinematicsError::Unreachable { arm: i + 1 });
            }
            let cos_gamma = (big_l * big_l + rho * rho - lp2) / (2.0 * big_l * rho);
            if !(-1.0..=1.0).contains(&cos_gamma) {
                return Err(KinematicsError::Unreachable { arm: i + 1 });
            }
            q[i] = (-p.z).atan2(a) - cos_gamma.acos();
        }
        Ok(q)
    }

    /// Direct geometric model: the platform position for joint angles `q`, the root
    /// below the elbows.
    ///
    /// # Errors
    /// [`KinematicsError::NotAssemblable`] when the forearm spheres do not meet,
    /// [`KinematicsError::ParallelSingularity`] when both roots merge.
    pub fn dgm(&self, q: &Vector3<f64>) -> Result<Vector3<f64>, KinematicsError> {
        if !q.iter().all(|v| v.is_finite()) {
            return Err(KinematicsError::NonFinite);
        }
        let l = self.params.geometry.forearm;
        let c1 = self.elbow(0, q[0]);
        let a = self.elbow(1, q[1]) - c1;
        let b = self.elbow(2, q[2]) - c1;
        let n = a.cross(&b);
        let nn = n.norm_squared();
        if nn <= f64::MIN_POSITIVE {
            return Err(KinematicsError::NotAssemblable);
        }
        // Circumcentre of the elbow triangle, relative to c1.
        let circ = (b * a.norm_squared() - a * b.norm_squared()).cross(&n) / (2.0 * nn);
        let h2 = l * l - circ.norm_squared();
        if h2 < 0.0 {
            return Err(KinematicsError::NotAssemblable);
        }
        let h = h2.sqrt();
        if h < SINGULAR_TOL * l {
            return Err(KinematicsError::ParallelSingularity);
        }
        let n_hat = n / nn.sqrt();
        // The root with the smaller z: below the elbows.
        let t = if n_hat.z > 0.0 { -h } else { h };
        Ok(c1 + circ + n_hat * t)
    }

    /// DGM and Jacobian at `q`.
    ///
    /// # Errors
    /// Those of [`Delta::dgm`] and of [`Delta::pose_at`].
    pub fn pose(&self, q: &Vector3<f64>) -> Result<Pose, KinematicsError> {
        let p = self.dgm(q)?;
        self.pose_at(q, &p)
    }

    /// The Jacobian at a configuration whose platform position is already known
    /// (from the IGM, say): skips the DGM.
    ///
    /// # Errors
    /// [`KinematicsError::ParallelSingularity`] if `det J_x ≈ 0`,
    /// [`KinematicsError::BoundarySingularity`] if some `s_iᵀ b_i ≈ 0`.
    pub fn pose_at(&self, q: &Vector3<f64>, p: &Vector3<f64>) -> Result<Pose, KinematicsError> {
        let g = &self.params.geometry;
        let (big_l, small_l) = (g.upper_arm, g.forearm);
        let mut s = [Vector3::zeros(); 3];
        let mut b = [Vector3::zeros(); 3];
        let mut b2 = [Vector3::zeros(); 3];
        let mut jq = Vector3::zeros();
        for i in 0..3 {
            let (sq, cq) = q[i].sin_cos();
            s[i] = p - self.elbow(i, q[i]);
            b[i] = self.axis[i] * (-big_l * sq) - Vector3::z() * (big_l * cq);
            b2[i] = self.axis[i] * (-big_l * cq) + Vector3::z() * (big_l * sq);
            jq[i] = s[i].dot(&b[i]);
            if jq[i].abs() < SINGULAR_TOL * small_l * big_l {
                return Err(KinematicsError::BoundarySingularity { arm: i + 1 });
            }
        }
        let jx = Matrix3::from_rows(&[s[0].transpose(), s[1].transpose(), s[2].transpose()]);
        if jx.determinant().abs() < SINGULAR_TOL * small_l.powi(3) {
            return Err(KinematicsError::ParallelSingularity);
        }
        let jx_inv = jx
            .try_inverse()
            .ok_or(KinematicsError::ParallelSingularity)?;
        let mut j = jx_inv;
        for c in 0..3 {
            j.column_mut(c).scale_mut(jq[c]);
        }
        Ok(Pose {
            q: *q,
            p: *p,
            s,
            b,
            b2,
            jq,
            jx_inv,
            j,
        })
    }
}

impl Pose {
    /// J, with Ṗ = J q̇.
    #[must_use]
    pub fn jacobian(&self) -> &Matrix3<f64> {
        &self.j
    }

    /// Platform velocity Ṗ = J q̇.
    #[must_use]
    pub fn velocity(&self, qd: &Vector3<f64>) -> Vector3<f64> {
        self.j * qd
    }

    /// `v_i = q̇_i² s_iᵀb_i′ − ‖ṡ_i‖²`, with which J̇q̇ = J_x⁻¹ v.
    fn second_order_terms(&self, qd: &Vector3<f64>) -> Vector3<f64> {
        let pd = self.velocity(qd);
        Vector3::from_fn(|i, _| {
            let sd = pd - self.b[i] * qd[i];
            qd[i] * qd[i] * self.s[i].dot(&self.b2[i]) - sd.norm_squared()
        })
    }

    /// J̇q̇, the velocity-product part of the platform acceleration
    /// (P̈ = J q̈ + J̇ q̇), without forming J̇.
    #[must_use]
    pub fn jdot_qdot(&self, qd: &Vector3<f64>) -> Vector3<f64> {
        self.jx_inv * self.second_order_terms(qd)
    }

    /// J̇ = J_x⁻¹(J̇_q − J̇_x J) at joint velocity `qd`.
    #[must_use]
    pub fn jacobian_dot(&self, qd: &Vector3<f64>) -> Matrix3<f64> {
        let pd = self.velocity(qd);
        let sd: [Vector3<f64>; 3] = std::array::from_fn(|i| pd - self.b[i] * qd[i]);
        let jx_dot = Matrix3::from_rows(&[sd[0].transpose(), sd[1].transpose(), sd[2].transpose()]);
        let jq_dot = Matrix3::from_diagonal(&Vector3::from_fn(|i, _| {
            sd[i].dot(&self.b[i]) + self.s[i].dot(&self.b2[i]) * qd[i]
        }));
        self.jx_inv * (jq_dot - jx_dot * self.j)
    }

    /// Joint velocity for a platform velocity: q̇ = J⁻¹Ṗ = J_q⁻¹ J_x Ṗ.
    #[must_use]
    pub fn joint_velocity(&self, pd: &Vector3<f64>) -> Vector3<f64> {
        Vector3::from_fn(|i, _| self.s[i].dot(pd) / self.jq[i])
    }

    /// Joint acceleration for a platform acceleration at joint velocity `qd`:
    /// q̈ = J⁻¹(P̈ − J̇q̇) = J_q⁻¹(J_x P̈ − v).
    #[must_use]
    pub fn joint_acceleration(&self, pdd: &Vector3<f64>, qd: &Vector3<f64>) -> Vector3<f64> {
        let v = self.second_order_terms(qd);
        Vector3::from_fn(|i, _| (self.s[i].dot(pdd) - v[i]) / self.jq[i])
    }

    /// Condition number of J (ratio of its extreme singular values): how close the
    /// configuration is to a singularity. For path checks, not for the cycle.
    #[must_use]
    pub fn condition_number(&self) -> f64 {
        let sv = self.j.singular_values();
        sv.max() / sv.min()
    }
}
