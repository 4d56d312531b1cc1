use deltacell_model::{Delta, KinematicsError};
use nalgebra::Vector3;
use thiserror::Error;

use crate::{PickPlacePath, Waypoint};

/// One sample of the joint reference, with the task-space point it came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Time into the iteration (s).
    pub t: f64,
    /// q_d = IGM(x_d) (rad).
    pub q: Vector3<f64>,
    /// q̇_d = J⁻¹ ẋ_d (rad/s).
    pub qd: Vector3<f64>,
    /// q̈_d = J⁻¹(ẍ_d − J̇ q̇_d) (rad/s²).
    pub qdd: Vector3<f64>,
    /// x_d, the platform position (m).
    pub x: Vector3<f64>,
}

/// Why a path cannot be sampled into references.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum PathError {
    /// A point of the path is outside the workspace or at a singularity.
    #[error("at t = {t:.3} s the point ({:.4}, {:.4}, {:.4}) m is not usable: {source}", p.x, p.y, p.z)]
    Kinematics {
        /// Time into the iteration (s).
        t: f64,
        /// The point.
        p: Vector3<f64>,
        /// What the model said.
        source: KinematicsError,
    },
    /// A point is too close to a singularity to be tracked.
    #[error(
        "at t = {t:.3} s the point ({:.4}, {:.4}, {:.4}) m is near a singularity: cond(J) = {condition:.1} > {max:.1}",
        p.x, p.y, p.z
    )]
    NearSingular {
        /// Time into the iteration (s).
        t: f64,
        /// The point.
        p: Vector3<f64>,
        /// cond(J) there.
        condition: f64,
        /// The largest accepted condition number.
        max: f64,
    },
    /// The period does not divide the iteration into a whole number of samples.
    #[error("period {period} s does not divide the iteration of {duration} s into whole samples")]
    Period {
        /// Sampling period (s).
        period: f64,
        /// Iteration duration (s).
        duration: f64,
    },
}

/// The joint reference of one iteration, sampled at the control period.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceTable {
    period: f64,
    refs: Vec<Reference>,
    max_condition: f64,
}

impl ReferenceTable {
    /// Samples `path` at `period` through the IGM and the Jacobian of `robot`,
    /// rejecting any sample where cond(J) exceeds `max_condition`.
    ///
    /// Sample `i` is at t = i·period, i = 0 … N−1 with N = duration / period.
    ///
    /// # Errors
    /// [`PathError`] naming the first bad sample.
    pub fn sample(
        robot: &Delta,
        path: &PickPlacePath,
        period: f64,
        max_condition: f64,
    ) -> Result<Self, PathError> {
        let duration = path.duration();
        let n = (duration / period).round();
        if !(n >= 1.0 && (n * period - duration).abs() <= 1e-9 * duration) {
            return Err(PathError::Period { period, duration });
        }
        let mut refs = Vec::with_capacity(n as usize);
        let mut worst: f64 = 0.0;
        for i in 0..n as usize {
            let t = i as f64 * period;
            let r = reference(robot, &path.eval(t), t)?;
            let pose = robot
                .pose_at(&r.q, &r.x)
                .map_err(|source| PathError::Kinematics { t, p: r.x, source })?;
            let condition = pose.condition_number();
            if condition.is_nan() || condition > max_condition {
                return Err(PathError::NearSingular {
                    t,
                    p: r.x,
                    condition,
                    max: max_condition,
                });
            }
            worst = worst.max(condition);
            refs.push(r);
        }
        Ok(Self {
            period,
            refs,
            max_condition: worst,
        })
    }

    /// Number of samples in one iteration.
    #[must_use]
    pub fn len(&self) -> usize {
        self.refs.len()
    }

    /// True if there are no samples (never, for a table built by [`Self::sample`]).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.refs.is_empty()
    }

    /// The sampling period (s).
    #[must_use]
    pub fn period(&self) -> f64 {
        self.period
    }

    /// Sample `i` of the iteration, if it exists.
    #[must_use]
    pub fn get(&self, i: usize) -> Option<&Reference> {
        self.refs.get(i)
    }

    /// All samples in order.
    #[must_use]
    pub fn as_slice(&self) -> &[Reference] {
        &self.refs
    }

    /// The largest cond(J) met along the path.
    #[must_use]
    pub fn worst_condition(&self) -> f64 {
        self.max_condition
    }
}

/// Joint reference for one task-space waypoint.
fn reference(robot: &Delta, w: &Waypoint, t: f64) -> Result<Reference, PathError> {
    let err = |source| PathError::Kinematics { t, p: w.p, source };
    let q = robot.igm(&w.p).map_err(err)?;
    let pose = robot.pose_at(&q, &w.p).map_err(err)?;
    let qd = pose.joint_velocity(&w.v);
    let qdd = pose.joint_acceleration(&w.a, &qd);
    Ok(Reference {
        t,
        q,
        qd,
        qdd,
        x: w.p,
    })
}
