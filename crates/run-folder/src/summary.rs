//! What `summary.json` holds: the run, and every controller's results.

use serde::{Deserialize, Serialize};

use crate::{IterationMetrics, TraceRow};

/// One controller's results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ControllerResult {
    /// The controller's name in the config.
    pub name: String,
    /// Its kind: `mbilc`, `pid` or `pdilc`.
    pub kind: String,
    /// Metrics of every completed iteration.
    pub iterations: Vec<IterationMetrics>,
    /// Why the run stopped early, if it did.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// The traced samples (written to `trace.csv`, not to the summary).
    #[serde(skip)]
    pub trace: Vec<TraceRow>,
}

impl ControllerResult {
    /// The iteration it diverged in, if it did (its last).
    #[must_use]
    pub fn diverged_in(&self) -> Option<u32> {
        self.iterations.last().filter(|m| m.diverged).map(|m| m.k)
    }

    /// How a run that ended early ended: `diverged` (a result) or `stopped`.
    #[must_use]
    pub fn ended(&self) -> &'static str {
        if self.diverged_in().is_some() {
            "diverged"
        } else {
            "stopped"
        }
    }

    /// `name`, with `(diverged in k = N)` or `(stopped after k = N)` when it
    /// stopped early.
    #[must_use]
    pub fn label(&self) -> String {
        match (&self.failure, self.iterations.last()) {
            (_, Some(m)) if m.diverged => format!("{} (diverged in k = {})", self.name, m.k),
            (None, _) => self.name.clone(),
            (Some(_), Some(m)) => format!("{} (stopped after k = {})", self.name, m.k),
            (Some(_), None) => format!("{} (stopped in k = 1)", self.name),
        }
    }
}

/// Everything `summary.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The run folder's format ([`crate::FORMAT`]); 0 in files
    /// written before it was stated.
    #[serde(default)]
    pub format: u32,
    /// How the cell ran: `sim`, `lockstep` or `realtime`.
    pub mode: String,
    /// The config file, as given.
    pub config: String,
    /// The cell's name.
    pub cell: String,
    /// The seed of the disturbance.
    pub seed: u64,
    /// Control period (s).
    pub period_s: f64,
    /// Over which samples the per-iteration metrics are computed.
    #[serde(default)]
    pub metrics_over: String,
    /// Results per controller, in config order.
    pub controllers: Vec<ControllerResult>,
    /// Where the files end when the logger was lost mid-run (set by the
    /// supervisor when it cuts them back to the last complete iteration).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record_ends: Option<String>,
    /// The `--set KEY=VALUE` settings the run applied over `config`, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub settings: Vec<String>,
    /// The operator's changes to the running cell (`deltacell set`, `switch`,
    /// `hold`, `resume`), in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub changes: Vec<Change>,
}

/// One operator's change to a running cell, as `summary.json` lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Change {
    /// The revision of the settings it made (a hold and a resume keep the one
    /// in force).
    pub revision: u32,
    /// `set`, `switch`, `hold` or `resume`.
    pub kind: String,
    /// The change as given (`controller.mbilc.kp=601`, the controller switched to).
    pub change: String,
    /// The first iteration it is in force in.
    pub from_iteration: u32,
    /// The controller in force from then.
    pub controller: String,
    /// A model-based ILC gain set past the theorem's check (`--unchecked`).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub unchecked: bool,
    /// Every operator's setting in force from then.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub settings: Vec<String>,
}

impl Summary {
    /// The control period h as the figures and tables show it (ms): the one
    /// reader's conversion of `period_s`.
    #[must_use]
    pub fn period_ms(&self) -> f64 {
        self.period_s * 1e3
    }
}

/// What [`Summary::metrics_over`] says.
pub const METRICS_OVER: &str = "every sample of each iteration (`samples`), skipped ones included: the plant integrated a skipped period with the held command, so the robot's position there is known; `skipped_samples` says how many the controller did not measure";
