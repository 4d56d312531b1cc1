//! The metrics of a run, computed sample by sample as the cell runs.

use deltacell_model::{Delta, KinematicsError};
use deltacell_run_folder::{IterationMetrics, SampleRecord, TraceRow};
use nalgebra::Vector3;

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
            revision: 0,
            held_s: 0.0,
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
