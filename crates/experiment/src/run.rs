//! One controller of a scenario run to its metrics (and every controller of it, in
//! parallel): what `deltacell sim` records, `report` tables and `fit` scores.

use deltacell_config::{ControllerSpec, Scenario};
use deltacell_model::Delta;
use deltacell_report::Recorder;
use deltacell_run_folder::{ControllerResult, IterationMetrics, SampleRecord};
use deltacell_sim::Plant;
use rayon::prelude::*;

use std::path::Path;

use deltacell_config::Resume;
use deltacell_control::memory_file::MemoryKeeper;

use crate::cycle::{Event, run_iterations_from};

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
    observe: impl FnMut(&Event<'_>, Option<&IterationMetrics>),
) -> ControllerResult {
    let fresh = Resume {
        stored: None,
        first: 1,
    };
    run_controller_resumed(scenario, spec, traced, &fresh, None, observe)
}

/// [`run_controller_observed`] from `resume` (iterations `resume.first..=`
/// `scenario.iterations`, the controller's memory and the plant's disturbance
/// draw where the stored run left them), the learned memory written to
/// `memory` (atomically) at every iteration's end.
pub fn run_controller_resumed(
    scenario: &Scenario,
    spec: &ControllerSpec,
    traced: &[u32],
    resume: &Resume,
    memory: Option<&Path>,
    mut observe: impl FnMut(&Event<'_>, Option<&IterationMetrics>),
) -> ControllerResult {
    let mut plant = Plant::new(scenario.robot, scenario.plant.clone());
    plant.skip_iterations_before(resume.first, scenario.references.len());
    let mut controller = scenario.build_controller(spec);
    if let Some(stored) = &resume.stored {
        controller.restore_memory(stored);
    }
    let mut keeper = memory.map(|path| MemoryKeeper::new(scenario.memory_identity(spec), path));
    let mut recorder = Recorder::new(
        Delta::new(scenario.robot),
        traced,
        scenario.iterations,
        scenario.references.len(),
    );
    let mut on_event = |event: Event<'_>| {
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
    };
    let mut outcome = Ok(());
    let mut kept = None;
    for k in resume.first..=scenario.iterations {
        outcome = run_iterations_from(
            &mut controller,
            &mut plant,
            &scenario.references,
            k,
            k,
            &mut on_event,
        );
        if outcome.is_err() {
            break;
        }
        if let Some(keeper) = &mut keeper
            && let Err(e) = keeper.keep(&controller, k)
        {
            kept = Some(format!("iteration {k}: memory {e}"));
            break;
        }
    }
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
        failure: outcome.err().map(|e| e.to_string()).or(kept),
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
