//! Kinematics and dynamics of a 3-DOF parallel Delta robot, in the conventions of
//! `shared/design/delta-model.md`: base frame at the base centre with z up, arm `i`
//! at azimuth 0°, 120°, 240°, joint angle `q_i` measured from the base plane and
//! positive downward, knee-out branch.
//!
//! Everything here is allocation-free and works on fixed-size nalgebra types, so it
//! can run inside a control cycle. Failures (unreachable point, singular
//! configuration) are small `Copy` errors, never NaN.
//!
//! ```
//! use deltacell_model::{Delta, DeltaParams};
//! use nalgebra::Vector3;
//!
//! let robot = Delta::new(DeltaParams::default());
//! let p = Vector3::new(0.05, -0.02, -0.37);
//! let q = robot.igm(&p).unwrap();
//! let back = robot.dgm(&q).unwrap();
//! assert!((back - p).norm() < 1e-12);
//! ```

mod dynamics;
mod error;
mod kinematics;
mod params;

pub use error::KinematicsError;
pub use kinematics::Pose;
pub use params::{Delta, DeltaParams, Geometry, Masses};

/// Gravitational acceleration, m/s², along −z: in the constants [`Delta::new`]
/// derives (each arm's gravity torque) and in the dynamics ([`Delta::gravity`]).
pub const GRAVITY: f64 = 9.81;
