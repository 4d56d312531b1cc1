//! The comparison of replayed commands with recorded ones: per controller run
//! and iteration, the cycles whose torque differs in any joint's f64 bits, the
//! RMS and max of |Δτ| (N·m, over every joint of every compared cycle) and the
//! first cycle and joint that differ; the report as text and JSON.

use std::fmt::Write as _;

use serde::Serialize;

use crate::recording::Cycle;

/// The first cycle of an iteration whose command differs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FirstDiff {
    /// The iteration (1-based).
    pub iteration: u32,
    /// The run's cycle number.
    pub cycle: u64,
    /// The sample within the iteration.
    pub sample: u32,
    /// The first joint (0-based) that differs.
    pub joint: usize,
    /// The recorded torque of that joint (N·m).
    pub recorded: f64,
    /// The replayed torque of that joint (N·m).
    pub replayed: f64,
}

/// One iteration of a controller run, compared.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IterationDiff {
    /// The iteration (1-based).
    pub k: u32,
    /// Cycles compared (stepped, with a recorded command).
    pub cycles: u64,
    /// Of these, cycles whose command differs in any joint's bits.
    pub differing: u64,
    /// RMS of |Δτ| over every joint of every compared cycle (N·m).
    pub rms_nm: f64,
    /// Max of |Δτ| (N·m).
    pub max_nm: f64,
    /// The first differing cycle, if any.
    pub first: Option<FirstDiff>,
    #[serde(skip)]
    sum_sq: f64,
}

impl IterationDiff {
    fn new(k: u32) -> Self {
        Self {
            k,
            cycles: 0,
            differing: 0,
            rms_nm: 0.0,
            max_nm: 0.0,
            first: None,
            sum_sq: 0.0,
        }
    }
}

/// One controller run, compared.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerDiff {
    /// The `[[controller]]`'s name.
    pub controller: String,
    /// The run's number in the session.
    pub run: u32,
    /// Cycles the plant skipped or the role did not answer (no command
    /// recorded): fed as skipped, not compared.
    pub not_stepped: u64,
    /// The law failed where the recorded one answered: where and why (the
    /// replay of the run stops there).
    pub failed: Option<String>,
    /// Per iteration, in order.
    pub iterations: Vec<IterationDiff>,
}

impl ControllerDiff {
    /// An empty comparison of run `run` of `controller`.
    #[must_use]
    pub fn new(controller: &str, run: u32) -> Self {
        Self {
            controller: controller.to_string(),
            run,
            not_stepped: 0,
            failed: None,
            iterations: Vec::new(),
        }
    }

    fn iteration(&mut self, k: u32) -> &mut IterationDiff {
        if self.iterations.last().is_none_or(|it| it.k != k) {
            self.iterations.push(IterationDiff::new(k));
        }
        self.iterations.last_mut().expect("just pushed")
    }

    /// Cycle `c` was fed as skipped.
    pub fn not_stepped(&mut self, c: &Cycle) {
        self.iteration(c.iteration);
        self.not_stepped += 1;
    }

    /// Cycle `c`'s recorded command against the replayed one.
    pub fn compare(&mut self, c: &Cycle, recorded: &[f64; 3], replayed: &[f64; 3]) {
        let it = self.iteration(c.iteration);
        it.cycles += 1;
        let mut differs = false;
        for j in 0..3 {
            if recorded[j].to_bits() == replayed[j].to_bits() {
                continue;
            }
            let d = (replayed[j] - recorded[j]).abs();
            it.sum_sq += d * d;
            if d > it.max_nm || d.is_nan() {
                it.max_nm = d;
            }
            if !differs && it.first.is_none() {
                it.first = Some(FirstDiff {
                    iteration: c.iteration,
                    cycle: c.cycle,
                    sample: c.sample,
                    joint: j,
                    recorded: recorded[j],
                    replayed: replayed[j],
                });
            }
            differs = true;
        }
        if differs {
            it.differing += 1;
        }
        // Kept current: the report reads it at any time.
        it.rms_nm = (it.sum_sq / (3 * it.cycles) as f64).sqrt();
    }

    /// Every compared command was identical to the bit, and the law never failed.
    #[must_use]
    pub fn identical(&self) -> bool {
        self.failed.is_none() && self.iterations.iter().all(|it| it.differing == 0)
    }

    /// Cycles compared.
    #[must_use]
    pub fn cycles(&self) -> u64 {
        self.iterations.iter().map(|it| it.cycles).sum()
    }

    /// Cycles that differ.
    #[must_use]
    pub fn differing(&self) -> u64 {
        self.iterations.iter().map(|it| it.differing).sum()
    }
}

/// A replay's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// How `run.mcap` was recovered, if it was.
    pub recovered: Option<String>,
    /// The `--set` settings over the run's own.
    pub settings: Vec<String>,
    /// Per controller run replayed.
    pub controllers: Vec<ControllerDiff>,
}

impl Report {
    /// Identical to the bit, every controller.
    #[must_use]
    pub fn identical(&self) -> bool {
        self.controllers.iter().all(ControllerDiff::identical)
    }

    /// (cycles compared, iterations, controllers).
    #[must_use]
    pub fn counts(&self) -> (u64, usize, usize) {
        let cycles = self.controllers.iter().map(ControllerDiff::cycles).sum();
        let iterations = self.controllers.iter().map(|c| c.iterations.len()).sum();
        (cycles, iterations, self.controllers.len())
    }

    /// The report as JSON: its fields, with `identical` and the counts.
    #[must_use]
    pub fn to_json(&self) -> serde_json::Value {
        let (cycles, iterations, controllers) = self.counts();
        let mut v = serde_json::to_value(self).expect("a report serializes");
        v["identical"] = self.identical().into();
        v["cycles"] = cycles.into();
        v["iterations"] = iterations.into();
        v["controller_runs"] = controllers.into();
        v
    }

    /// The report as text: one line if identical, else that line and a table
    /// per controller and iteration (then any failure of the law).
    #[must_use]
    pub fn text(&self) -> String {
        let (cycles, iterations, controllers) = self.counts();
        let mut out = String::new();
        if let Some(r) = &self.recovered {
            let _ = write!(out, "({r}) ");
        }
        if self.identical() {
            let _ = writeln!(
                out,
                "replay: identical to the bit: {cycles} cycles, {iterations} iterations, {controllers} controller(s)"
            );
            return out;
        }
        let differing: u64 = self.controllers.iter().map(ControllerDiff::differing).sum();
        let first = self
            .controllers
            .iter()
            .find_map(|c| c.iterations.iter().find_map(|it| it.first).map(|f| (c, f)))
            .map_or_else(String::new, |(c, f)| {
                format!(
                    "; first: {} iteration {} sample {} (cycle {}) joint {}",
                    c.controller, f.iteration, f.sample, f.cycle, f.joint
                )
            });
        let _ = writeln!(
            out,
            "replay: differs: {differing} of {cycles} cycles, {iterations} iterations, {controllers} controller(s){first}"
        );
        let _ = writeln!(
            out,
            "{:<12} {:>4} {:>7} {:>9} {:>12} {:>12}  first differing (cycle, sample, joint)",
            "controller", "k", "cycles", "differing", "rms|Δτ| N·m", "max|Δτ| N·m"
        );
        for c in &self.controllers {
            for it in &c.iterations {
                let first = it.first.map_or_else(
                    || "-".to_string(),
                    |f| format!("{}, {}, {}", f.cycle, f.sample, f.joint),
                );
                let _ = writeln!(
                    out,
                    "{:<12} {:>4} {:>7} {:>9} {:>12.3e} {:>12.3e}  {first}",
                    c.controller, it.k, it.cycles, it.differing, it.rms_nm, it.max_nm
                );
            }
            if let Some(f) = &c.failed {
                let _ = writeln!(out, "{}: the law failed at {f}", c.controller);
            }
        }
        out
    }
}
