//! `deltacell chaos` (a fault-injection campaign against a cell) and `deltacell
//! soak` (a long realtime run under a CPU hog on every core): thin shells around
//! `deltacell-chaos`.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use deltacell_chaos::{
    CampaignOptions, ChaosError, FaultChoice, ModeChoice, SoakOptions, parse_duration,
};

use crate::{Failure, print_out};

/// Flags of `deltacell chaos`.
#[derive(Debug, Args)]
pub(crate) struct ChaosArgs {
    /// Scenario file (TOML); its `[process.plant] command` is used as is.
    config: PathBuf,
    /// Number of trials, one after the other on the same cell.
    #[arg(long, default_value_t = 10)]
    trials: u32,
    /// Seed of the draws (mode, controller, fault, role, time).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Write every trial's record and the table as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Mode of the trials, or drawn per trial.
    #[arg(long, value_enum, default_value = "random")]
    mode: ModeArg,
    /// Controller of every trial (a `[[controller]] name`), or `random`.
    #[arg(long, default_value = "random")]
    controller: String,
    /// Fault of the trials: kill (SIGKILL a role), stop (SIGSTOP a role), stall
    /// (the plant stopped 30 ms, realtime), or drawn per trial.
    #[arg(long, value_enum, default_value = "random")]
    fault: FaultArg,
    /// Role a kill or stop hits (plant, controller, trajectory, logger), or `random`.
    #[arg(long, default_value = "random")]
    role: String,
    /// Iterations of each trial run (≥ 2) [default: 3 realtime, 10 lockstep].
    #[arg(long)]
    iterations: Option<u32>,
    /// Campaign folder: one `trial-NN/` per trial [default: runs/<cell>-chaos/].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run the campaign as this cell: every trial runs the config with `--set
    /// cell.name=<name>` (the typed overlay; no copy of the file is made).
    #[arg(long)]
    cell: Option<String>,
    /// Invariant: the supervisor exits at most this long after it detects the fault.
    #[arg(long, default_value_t = 1000.0)]
    max_exit_ms: f64,
    /// Busy loops (nice 0, not pinned) running beside every trial: the campaign
    /// on a loaded machine, where no detector may fire on a healthy cell.
    #[arg(long, default_value_t = 0)]
    load: u32,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum ModeArg {
    Lockstep,
    Realtime,
    Random,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum FaultArg {
    Kill,
    Stop,
    Stall,
    Random,
}

/// Flags of `deltacell soak`.
#[derive(Debug, Args)]
pub(crate) struct SoakArgs {
    /// Scenario file (TOML).
    config: PathBuf,
    /// How long the realtime run lasts (10m, 90s, 1h, 500ms), rounded up to whole
    /// iterations of the path.
    #[arg(long, default_value = "10m")]
    duration: String,
    /// Output folder of the run [default: runs/<cell>-soak/].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Controller to run [default: the first model-based ILC of the config].
    #[arg(long)]
    controller: Option<String>,
    /// Write the report as JSON.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Without the CPU hogs (to compare).
    #[arg(long)]
    no_hog: bool,
}

/// Flags of the hidden `deltacell soak-hog` (a busy loop started by `soak`).
#[derive(Debug, Args)]
pub(crate) struct HogArgs {
    /// Core to pin to [default: not pinned].
    #[arg(long)]
    cpu: Option<usize>,
    /// The soak's pid (the hog dies with it).
    #[arg(long)]
    parent: u32,
}

fn own_exe() -> Result<PathBuf, Failure> {
    std::env::current_exe()
        .map_err(|e| Failure::Run(anyhow::anyhow!("cannot find own executable: {e}")))
}

fn failure(e: ChaosError) -> Failure {
    match e.exit_code() {
        2 => Failure::input(e),
        _ => Failure::Run(e.into()),
    }
}

pub(crate) fn chaos(args: &ChaosArgs) -> Result<(), Failure> {
    let opts = CampaignOptions {
        config: args.config.clone(),
        exe: own_exe()?,
        trials: args.trials,
        seed: args.seed,
        mode: match args.mode {
            ModeArg::Lockstep => ModeChoice::Lockstep,
            ModeArg::Realtime => ModeChoice::Realtime,
            ModeArg::Random => ModeChoice::Random,
        },
        controller: Some(args.controller.clone()),
        fault: match args.fault {
            FaultArg::Kill => FaultChoice::Kill,
            FaultArg::Stop => FaultChoice::Stop,
            FaultArg::Stall => FaultChoice::Stall,
            FaultArg::Random => FaultChoice::Random,
        },
        role: Some(args.role.clone()),
        iterations: args.iterations,
        load: args.load,
        out: args.out.clone(),
        cell: args.cell.clone(),
        max_exit_ms: args.max_exit_ms,
        json: args.json.clone(),
    };
    let report = deltacell_chaos::campaign::campaign(&opts, &mut |line| {
        print_out(&format!("{line}\n"));
    })
    .map_err(failure)?;
    if report.interrupted {
        return Err(Failure::Run(anyhow::anyhow!(
            "interrupted after {} of {} trials",
            report.records.len(),
            report.trials
        )));
    }
    let failed = report
        .records
        .iter()
        .filter(|r| r.verdict == "FAIL")
        .count();
    if failed > 0 {
        return Err(Failure::Run(anyhow::anyhow!(
            "{failed} of {} trials broke an invariant (see above; each trial's files in its trial-NN folder)",
            report.records.len()
        )));
    }
    Ok(())
}

pub(crate) fn soak(args: &SoakArgs) -> Result<(), Failure> {
    let duration =
        parse_duration(&args.duration).map_err(|e| Failure::Input(format!("--duration: {e}")))?;
    let opts = SoakOptions {
        config: args.config.clone(),
        exe: own_exe()?,
        duration,
        out: args.out.clone(),
        controller: args.controller.clone(),
        hog: !args.no_hog,
        json: args.json.clone(),
    };
    let report = deltacell_chaos::soak::soak(&opts, &mut |line| {
        print_out(&format!("{line}\n"));
    })
    .map_err(failure)?;
    if report.pass {
        Ok(())
    } else {
        Err(Failure::Run(anyhow::anyhow!(
            "soak failed: {}",
            report.reasons.join("; ")
        )))
    }
}

pub(crate) fn hog(args: &HogArgs) -> Result<(), Failure> {
    deltacell_chaos::hog(args.cpu, args.parent)
}
