//! One evaluation: a scenario's controllers run to their metrics, in this thread,
//! and the numbers a target list asks of them.

use deltacell_config::{ControllerSpec, Scenario};
use deltacell_model::Delta;
use deltacell_report::{ControllerResult, IterationMetrics, Recorder, SampleRecord};
use deltacell_sim::{Event, Plant, run_iterations};
use rayon::prelude::*;

use crate::target::{Case, Target};

/// The log ratio a number counts with when the run does not reach it (its
/// controller diverged before, or never ran): as if 1000× off.
pub const MISSING_LOG_RATIO: f64 = 6.907_755_278_982_137; // ln 1000

/// Runs `spec` of `scenario` on a fresh plant, as `deltacell sim` does, and
/// returns its metrics (and the samples of `traced`); a divergence ends it, its
/// last iteration marked.
#[must_use]
pub fn run_controller(
    scenario: &Scenario,
    spec: &ControllerSpec,
    traced: &[u32],
) -> ControllerResult {
    run_controller_observed(scenario, spec, traced, |_, _| {})
}

/// [`run_controller`], with `observe` shown every sample (before it is recorded)
/// and every iteration's end with its metrics: what `sim` records in run.mcap and
/// shows on its progress bar.
pub fn run_controller_observed(
    scenario: &Scenario,
    spec: &ControllerSpec,
    traced: &[u32],
    mut observe: impl FnMut(&Event<'_>, Option<&IterationMetrics>),
) -> ControllerResult {
    let mut plant = Plant::new(scenario.robot, scenario.plant.clone());
    let mut controller = scenario.build_controller(spec);
    let mut recorder = Recorder::new(
        Delta::new(scenario.robot),
        traced,
        scenario.iterations,
        scenario.references.len(),
    );
    let outcome = run_iterations(
        &mut controller,
        &mut plant,
        &scenario.references,
        scenario.iterations,
        |event| {
            match event {
                Event::Sample {
                    reference,
                    state,
                    applied,
                    ..
                } => {
                    observe(&event, None);
                    recorder.sample(&SampleRecord {
                        k: state.k,
                        i: state.i,
                        t: state.t,
                        q_ref: reference.q,
                        x_ref: reference.x,
                        q: state.q,
                        tau: applied.torque,
                        limited: applied.limited,
                        skipped: false,
                    })?;
                }
                Event::IterationEnd { k } => {
                    let m = recorder.end_iteration(k);
                    observe(&event, m.as_ref());
                }
            }
            Ok(())
        },
    );
    if let Err(e) = &outcome
        && e.is_divergence()
    {
        // The iteration it diverged in, over the samples it ran.
        recorder.end_diverged(e.k);
    }
    let (iterations, trace) = recorder.into_parts();
    ControllerResult {
        name: spec.name.clone(),
        kind: spec.kind().to_string(),
        iterations,
        failure: outcome.err().map(|e| e.to_string()),
        trace,
    }
}

/// Every controller of `scenario` whose kind is in `kinds` (all if empty), in
/// parallel (each on its own plant: the results do not depend on the order),
/// in config order.
#[must_use]
pub fn run_all(scenario: &Scenario, kinds: &[&str], traced: &[u32]) -> Vec<ControllerResult> {
    let specs: Vec<&ControllerSpec> = scenario
        .controllers
        .iter()
        .filter(|s| kinds.is_empty() || kinds.contains(&s.kind()))
        .collect();
    specs
        .par_iter()
        .map(|s| run_controller(scenario, s, traced))
        .collect()
}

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
