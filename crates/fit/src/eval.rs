//! One evaluation's numbers: what a target list asks of a scenario's runs
//! (`deltacell_experiment::run_all`), and how far they are from the paper's.

use deltacell_run_folder::ControllerResult;

use crate::target::{Case, Target};

/// The log ratio a number counts with when the run does not reach it (its
/// controller diverged before, or never ran): as if 1000× off.
pub const MISSING_LOG_RATIO: f64 = 6.907_755_278_982_137; // ln 1000

/// `target`'s number in `runs`: its metric at iteration k of the first
/// controller of its kind, if that iteration completed.
#[must_use]
pub fn value_of(runs: &[ControllerResult], target: &Target) -> Option<f64> {
    runs.iter()
        .find(|r| r.kind == target.kind)?
        .iterations
        .iter()
        .find(|m| m.k == target.k && !m.diverged)
        .map(|m| target.metric.of(m))
}

/// ln(ours / paper), or [`MISSING_LOG_RATIO`] for a number not reached.
#[must_use]
pub fn log_ratio(ours: Option<f64>, paper: f64) -> f64 {
    match ours {
        Some(v) if v > 0.0 && v.is_finite() => (v / paper).ln(),
        _ => MISSING_LOG_RATIO,
    }
}

/// How far a set of numbers is from the paper's: the objective (the mean squared
/// log ratio) and the score (the geometric mean of max(ours/paper, paper/ours)).
#[must_use]
pub fn distance(log_ratios: &[f64]) -> (f64, f64) {
    if log_ratios.is_empty() {
        return (f64::INFINITY, f64::INFINITY);
    }
    let n = log_ratios.len() as f64;
    let objective = log_ratios.iter().map(|r| r * r).sum::<f64>() / n;
    let score = (log_ratios.iter().map(|r| r.abs()).sum::<f64>() / n).exp();
    (objective, score)
}

/// The kinds `targets` of `case` ask for.
#[must_use]
pub fn kinds_of(targets: &[Target], case: Case) -> Vec<&str> {
    let mut k: Vec<&str> = targets
        .iter()
        .filter(|t| t.case == case)
        .map(|t| t.kind.as_str())
        .collect();
    k.sort_unstable();
    k.dedup();
    k
}
