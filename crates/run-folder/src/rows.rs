//! The rows a run folder is made of: an iteration's metrics (`summary.json`,
//! `iterations.csv`) and a traced sample (`trace.csv`), as plain data.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A value per Cartesian axis.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Axes {
    /// Along x.
    pub x: f64,
    /// Along y.
    pub y: f64,
    /// Along z.
    pub z: f64,
}

impl From<Vector3<f64>> for Axes {
    fn from(v: Vector3<f64>) -> Self {
        Self {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

/// Tracking and effort of one iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterationMetrics {
    /// Iteration (1-based).
    pub k: u32,
    /// RMSE of the platform position per axis (mm), eq. (38).
    pub rmse_mm: Axes,
    /// Largest absolute platform position error per axis (mm), eq. (39).
    pub maxae_mm: Axes,
    /// RMSE of each joint angle (rad).
    pub rmse_joint_rad: [f64; 3],
    /// RMS of each joint torque (N·m): the paper's "control energy".
    pub torque_rms_nm: [f64; 3],
    /// Largest absolute torque on any joint (N·m).
    pub torque_max_nm: f64,
    /// Samples at which the plant clipped the command at its torque limit.
    pub torque_limit_hits: u32,
    /// Samples the metrics were computed over: every sample of the iteration,
    /// skipped ones included (the robot was there; the plant integrated the
    /// period with the held command).
    #[serde(default)]
    pub samples: u32,
    /// Of those, samples the plant skipped (realtime overruns): the controller did
    /// not measure them and its learning kept the previous iteration's term.
    #[serde(default)]
    pub skipped_samples: u32,
    /// The controller diverged in this iteration (the robot left its workspace,
    /// or a command passed the limit): a result of the experiment, its metrics
    /// over the `samples` it ran before it stopped. Only the last iteration of a
    /// controller can be one.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub diverged: bool,
    /// The revision of the operator's settings it ran under (`deltacell set`,
    /// `switch`; 0: the config as the session began).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub revision: u32,
    /// How long the cell was held (`deltacell hold`) right before this
    /// iteration (s); 0 if it was not.
    #[serde(default, skip_serializing_if = "is_nothing")]
    pub held_s: f64,
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if signature
fn is_zero(v: &u32) -> bool {
    *v == 0
}

#[allow(clippy::trivially_copy_pass_by_ref)] // serde's skip_serializing_if signature
fn is_nothing(v: &f64) -> bool {
    *v == 0.0
}

impl IterationMetrics {
    /// A made-up iteration `k` whose errors fall as 1/k: for the tests and
    /// examples of the crates that write, trim or draw run files, so that they
    /// need not spell out every field.
    #[doc(hidden)]
    #[must_use]
    pub fn example(k: u32) -> Self {
        let k_f = f64::from(k);
        Self {
            k,
            rmse_mm: Axes {
                x: 10.0 / k_f,
                y: 0.0,
                z: 5.0 / k_f,
            },
            maxae_mm: Axes {
                x: 20.0 / k_f,
                y: 0.0,
                z: 9.0 / k_f,
            },
            rmse_joint_rad: [0.1; 3],
            torque_rms_nm: [1.0; 3],
            torque_max_nm: 2.0,
            torque_limit_hits: 0,
            samples: 100,
            skipped_samples: 0,
            diverged: false,
            revision: 0,
            held_s: 0.0,
        }
    }
}

/// One sample of the cell as a receiver sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleRecord {
    /// Iteration.
    pub k: u32,
    /// Sample index.
    pub i: usize,
    /// Time into the iteration (s).
    pub t: f64,
    /// Reference joint angles q_d (rad).
    pub q_ref: Vector3<f64>,
    /// Reference platform position x_d (m).
    pub x_ref: Vector3<f64>,
    /// Measured joint angles q (rad).
    pub q: Vector3<f64>,
    /// Torque applied over the following period (N·m).
    pub tau: Vector3<f64>,
    /// Whether the plant clipped that torque.
    pub limited: bool,
    /// Whether the plant skipped this cycle (an overrun: the held command applied,
    /// the controller did not see the sample).
    pub skipped: bool,
}

/// One row of `trace.csv`: a sample of a traced iteration, with the actual platform
/// position from the DGM of the simulated joints.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// The sample.
    pub sample: SampleRecord,
    /// Actual platform position (m).
    pub x: Vector3<f64>,
}
