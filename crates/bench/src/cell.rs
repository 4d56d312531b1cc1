//! A benchmark cell run under an in-process supervisor, as `deltacell run` runs
//! it, and what its `latency.json` gives a row.

use deltacell_config::Scenario;
use deltacell_msgs::Mode;
use deltacell_run_folder::{self as run_folder, LatencyFile, LatencyRun};
use deltacell_supervisor::{Ended, Plan, Progress, supervise};
use deltacell_telemetry::Quantiles;

use crate::error::BenchError;
use crate::options::BenchOptions;
use crate::report::Row;

/// Runs the cell of `scenario` (its file, with its settings handed to every
/// process) under an in-process supervisor, its run folder `<name>.out` in the
/// scratch folder, and returns its `latency.json`, with the fault that ended the
/// session early, if one did (the file then holds what was measured until then).
pub(crate) fn run_cell(
    o: &BenchOptions,
    scenario: &Scenario,
    mode: Mode,
    iterations: u32,
) -> Result<(LatencyFile, Option<String>), BenchError> {
    let out = o.scratch.join(format!("{}.out", scenario.name));
    let mbilc = scenario
        .controllers
        .iter()
        .position(|c| c.name == "mbilc")
        .unwrap_or(0) as u32;
    let plan = Plan {
        config: scenario.file.clone(),
        out: out.clone(),
        mode,
        controllers: vec![mbilc],
        iterations,
        first_iterations: Vec::new(),
        attach: false,
        exe: o.exe.clone(),
    };
    let fault = match supervise(scenario, &plan, &mut |_p: Progress| {})? {
        Ended::Completed => None,
        Ended::Interrupted(w) | Ended::Fault(w) => Some(w),
    };
    let latency = match run_folder::read_latency(&out) {
        Ok(Some(l)) => Ok(l),
        Ok(None) => Err(BenchError::NoLatency { dir: out.clone() }),
        Err(e) => Err(BenchError::Latency(e)),
    };
    match (latency, fault) {
        (Ok(l), fault) => Ok((l, fault)),
        (Err(_), Some(fault)) => Err(BenchError::CellFault(fault)),
        (Err(e), None) => Err(e),
    }
}

/// What a row says when its cell's `latency.json` holds no run.
pub(crate) const NO_RUN: &str = "latency.json: no run recorded";

/// A row from the first run of a cell's `latency.json`: its `histogram` (named
/// `key`), the controller's compute p99, command misses and samples lost.
pub(crate) fn fill_from_run(
    row: &mut Row,
    run: &LatencyRun,
    key: &str,
    histogram: Option<Quantiles>,
) {
    match histogram {
        Some(q) if q.count > 0 => row.set(&q),
        Some(_) => row.error = Some(format!("no `{key}` values recorded")),
        None => row.error = Some(format!("latency.json: no `{key}` histogram")),
    }
    row.compute_p99_ns = run.controller_compute.map(|q| q.p99_ns);
    row.command_misses = Some(run.command_misses);
    row.lost = Some(run.samples_lost.total());
}

/// A histogram with values in it.
pub(crate) fn recorded(q: Option<Quantiles>) -> Option<Quantiles> {
    q.filter(|q| q.count > 0)
}
