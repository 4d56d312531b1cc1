use deltacell_model::{Delta, KinematicsError};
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

/// Sums of one iteration in progress.
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: u32,
    sq_pos: Vector3<f64>,
    max_pos: Vector3<f64>,
    sq_joint: Vector3<f64>,
    sq_tau: Vector3<f64>,
    max_tau: f64,
    limit_hits: u32,
    skipped: u32,
}

/// Accumulates metrics and traces of one controller's run, sample by sample.
///
/// Memory for the metrics of every iteration and the traced samples is reserved up
/// front, so recording allocates nothing while the run is within the sizes given.
#[derive(Debug, Clone)]
pub struct Recorder {
    geometry: Delta,
    traced: Vec<u32>,
    sums: Sums,
    iterations: Vec<IterationMetrics>,
    trace: Vec<TraceRow>,
}

impl Recorder {
    /// A recorder that computes platform positions with `robot`'s geometry and
    /// traces the iterations listed in `traced`.
    #[must_use]
    pub fn new(
        robot: Delta,
        traced: &[u32],
        iterations: u32,
        samples_per_iteration: usize,
    ) -> Self {
        let mut traced = traced.to_vec();
        traced.sort_unstable();
        traced.dedup();
        Self {
            geometry: robot,
            sums: Sums::default(),
            iterations: Vec::with_capacity(iterations as usize),
            trace: Vec::with_capacity(traced.len() * samples_per_iteration),
            traced,
        }
    }

    /// Records one sample.
    ///
    /// # Errors
    /// If the measured joints cannot be assembled (the DGM fails): the sample is
    /// then not recorded.
    pub fn sample(&mut self, s: &SampleRecord) -> Result<(), KinematicsError> {
        let x = self.geometry.dgm(&s.q)?;
        let ex = (x - s.x_ref) * 1e3;
        let eq = s.q_ref - s.q;
        let m = &mut self.sums;
        m.n += 1;
        m.sq_pos += ex.component_mul(&ex);
        m.max_pos = m.max_pos.sup(&ex.abs());
        m.sq_joint += eq.component_mul(&eq);
        m.sq_tau += s.tau.component_mul(&s.tau);
        m.max_tau = m.max_tau.max(s.tau.abs().max());
        m.limit_hits += u32::from(s.limited);
        m.skipped += u32::from(s.skipped);
        if self.traced.binary_search(&s.k).is_ok() {
            self.trace.push(TraceRow { sample: *s, x });
        }
        Ok(())
    }

    /// Closes iteration `k` and returns its metrics (`None` if it had no samples).
    pub fn end_iteration(&mut self, k: u32) -> Option<IterationMetrics> {
        let m = std::mem::take(&mut self.sums);
        if m.n == 0 {
            return None;
        }
        let n = f64::from(m.n);
        let rms = |v: Vector3<f64>| (v / n).map(f64::sqrt);
        let out = IterationMetrics {
            k,
            rmse_mm: rms(m.sq_pos).into(),
            maxae_mm: m.max_pos.into(),
            rmse_joint_rad: rms(m.sq_joint).into(),
            torque_rms_nm: rms(m.sq_tau).into(),
            torque_max_nm: m.max_tau,
            torque_limit_hits: m.limit_hits,
            samples: m.n,
            skipped_samples: m.skipped,
            diverged: false,
        };
        self.iterations.push(out);
        Some(out)
    }

    /// Closes iteration `k`, in which the controller diverged, and returns its
    /// metrics over the samples it ran (`None` if it ran none), marked
    /// [`IterationMetrics::diverged`].
    pub fn end_diverged(&mut self, k: u32) -> Option<IterationMetrics> {
        let m = self.end_iteration(k)?;
        let last = self.iterations.last_mut()?;
        last.diverged = true;
        Some(IterationMetrics {
            diverged: true,
            ..m
        })
    }

    /// Metrics of every completed iteration.
    #[must_use]
    pub fn iterations(&self) -> &[IterationMetrics] {
        &self.iterations
    }

    /// The traced samples.
    #[must_use]
    pub fn trace(&self) -> &[TraceRow] {
        &self.trace
    }

    /// The iterations this recorder traces.
    #[must_use]
    pub fn traced(&self) -> &[u32] {
        &self.traced
    }

    /// Splits into the completed iterations' metrics and the trace.
    #[must_use]
    pub fn into_parts(self) -> (Vec<IterationMetrics>, Vec<TraceRow>) {
        (self.iterations, self.trace)
    }
}
