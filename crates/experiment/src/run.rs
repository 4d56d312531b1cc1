//! One controller of a scenario run to its metrics (and every controller of it, in
//! parallel): what `deltacell sim` records, `report` tables and `fit` scores.

use deltacell_config::{ControllerSpec, Scenario};
use deltacell_model::Delta;
use deltacell_report::Recorder;
use deltacell_run_folder::{ControllerResult, IterationMetrics, SampleRecord};
use deltacell_sim::Plant;
use rayon::prelude::*;

use crate::cycle::{Event, run_iterations};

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
