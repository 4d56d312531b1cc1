//! `deltacell chaos`: a fault-injection campaign against one cell.
//!
//! Trials run one after the other on the same cell (the same iceoryx2 prefix), so
//! that "the same cell runs again at once" is tested on the very cell the fault hit.
//! Each trial starts `deltacell run <config> --out <trial>/run --iterations K --mode
//! M --controller C --events <trial>/events.jsonl` (the same executable), waits
//! until the first iteration is on disk, waits a drawn share of the rest of the
//! run, injects the trial's fault and checks the invariants (see [`Fault`] and the
//! `invariants` of each record).
//!
//! What the supervisor did is read from its events, typed, not from its stderr
//! (kept in the trial folder for humans): the pids from `started`, readiness from
//! `ready`, the detection time from the first `fault` event (CLOCK_MONOTONIC, the
//! clock the injection is timed with), the root cause from the last one, the end
//! from `stopped`. The run's files are read through `deltacell_run_folder`.
//!
//! Its parts point one way: `prepare` sets the campaign up (options checked,
//! scenario, folder, the plan of `draws`), `trial` runs the trials, `checks`
//! judges each trial's outcome and `report` holds what was found.

mod checks;
mod draws;
mod prepare;
mod report;
mod trial;

pub use draws::{Draw, Fault, FaultChoice, Mode, ModeChoice, ROLES, plan};
pub use prepare::CampaignOptions;
pub use report::{CampaignReport, Check, Row, Spread, TrialRecord};

use crate::soak::Hogs;
use crate::{ChaosError, write_json};

/// Runs the campaign, printing one line per trial and the final table through
/// `print`; writes the JSON if asked.
///
/// # Errors
/// [`ChaosError`]: bad options or a bad config (nothing started, exit code 2), or
/// the campaign folder or the JSON cannot be written (1).
pub fn campaign(
    opts: &CampaignOptions,
    print: &mut dyn FnMut(&str),
) -> Result<CampaignReport, ChaosError> {
    let (mut setup, draws) = prepare::prepare(opts)?;
    print(&format!(
        "chaos: {} trials of cell {} ({}, prefix {}, iceoryx2 root {}), seed {}, iterations {} lockstep / {} realtime, folder {}",
        opts.trials,
        setup.cell,
        setup.config.display(),
        setup.prefix,
        setup.root.display(),
        opts.seed,
        setup.iterations(Mode::Lockstep),
        setup.iterations(Mode::Realtime),
        setup.out.display()
    ));
    // The load beside every trial (killed on every way out: `Hogs::drop`).
    let load = Hogs::start(&opts.exe, &vec![None; opts.load as usize])?;
    if opts.load > 0 {
        print(&format!(
            "chaos: {} busy loop(s) beside every trial (nice 0, not pinned)",
            opts.load
        ));
    }
    let records = trial::run_trials(&setup, &draws, print);
    drop(load);
    setup.release_signals();
    let was_interrupted = setup.interrupted();
    let table = report::table_of(&records);
    print(&report::table_text(&table, opts.max_exit_ms));
    let pass = !was_interrupted && records.iter().all(|r| r.verdict != "FAIL");
    let report = CampaignReport {
        config: setup.config.clone(),
        cell: setup.cell.clone(),
        prefix: setup.prefix.clone(),
        iceoryx2_root: setup.root.clone(),
        seed: opts.seed,
        max_exit_ms: opts.max_exit_ms,
        trials: opts.trials,
        load: opts.load,
        records,
        table,
        interrupted: was_interrupted,
        pass,
    };
    if let Some(path) = &opts.json {
        write_json(path, &report)?;
    }
    Ok(report)
}
