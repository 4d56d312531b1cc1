//! What a campaign sets up before its first trial: its options checked, the
//! scenario loaded (renamed through the typed overlay for `--cell`), its folder,
//! the SIGINT/SIGTERM flag and the plan of its trials. Every trial then shares
//! the [`Setup`].

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use deltacell_config::{Scenario, Setting};
use signal_hook::SigId;

use super::draws::{Draw, FaultChoice, Mode, ModeChoice, ROLES, plan};
use crate::watch::place;
use crate::{ChaosError, create_dir};

/// Default iterations of a trial run, per mode: a realtime iteration takes the
/// path's time (0.8 s for Case 1); a lockstep one with one controller ~30 ms.
const DEFAULT_ITERATIONS_REALTIME: u32 = 3;
const DEFAULT_ITERATIONS_LOCKSTEP: u32 = 10;

/// What `deltacell chaos` was asked to do.
#[derive(Debug, Clone)]
pub struct CampaignOptions {
    /// The scenario file (its `[process.plant] command` is used as is).
    pub config: PathBuf,
    /// The `deltacell` executable that runs each trial.
    pub exe: PathBuf,
    /// Number of trials (≥ 1).
    pub trials: u32,
    /// Seed of the draws.
    pub seed: u64,
    /// Mode of the trials.
    pub mode: ModeChoice,
    /// Controller of every trial (`None`: drawn per trial).
    pub controller: Option<String>,
    /// Fault of the trials.
    pub fault: FaultChoice,
    /// Role every kill or stop hits (`None`: drawn per trial).
    pub role: Option<String>,
    /// Iterations per trial run (≥ 2; default 3 in realtime, 10 in lockstep).
    pub iterations: Option<u32>,
    /// Campaign folder [default: `runs/<cell>-chaos/`].
    pub out: Option<PathBuf>,
    /// Run the campaign on this cell name (every run of the config with `--set
    /// cell.name=<name>`).
    pub cell: Option<String>,
    /// Invariant: the supervisor exits at most this long after detecting the fault.
    pub max_exit_ms: f64,
    /// Write the records here as JSON.
    pub json: Option<PathBuf>,
    /// Busy loops (not pinned) beside every trial, for the whole campaign.
    pub load: u32,
}

/// What a campaign sets up before its trials, shared by every trial.
pub(super) struct Setup<'a> {
    pub(super) opts: &'a CampaignOptions,
    pub(super) config: PathBuf,
    /// `--set` arguments of every run of the campaign (`--cell`'s name).
    pub(super) settings: Vec<String>,
    pub(super) cell: String,
    pub(super) prefix: String,
    pub(super) root: PathBuf,
    pub(super) out: PathBuf,
    /// The config's `[timing]`: its progress bounds per mode.
    pub(super) timing: deltacell_config::TimingSpec,
    pub(super) ready_timeout: Duration,
    pub(super) iteration_s: f64,
    interrupted: Arc<AtomicBool>,
    /// The SIGINT/SIGTERM handlers that set `interrupted`.
    signals: Vec<SigId>,
}

impl Setup<'_> {
    pub(super) fn iterations(&self, mode: Mode) -> u32 {
        self.opts.iterations.unwrap_or(match mode {
            Mode::Lockstep => DEFAULT_ITERATIONS_LOCKSTEP,
            Mode::Realtime => DEFAULT_ITERATIONS_REALTIME,
        })
    }

    pub(super) fn interrupted(&self) -> bool {
        self.interrupted.load(Ordering::Relaxed)
    }

    /// SIGINT and SIGTERM no longer set the flag (the campaign is over).
    pub(super) fn release_signals(&mut self) {
        for id in self.signals.drain(..) {
            signal_hook::low_level::unregister(id);
        }
    }
}

/// Checks the options and the config, creates the campaign folder, listens for
/// SIGINT/SIGTERM and draws the trials. Nothing is written before every check
/// passed.
///
/// # Errors
/// [`ChaosError`]: bad options or a bad config (exit code 2), or the campaign
/// folder cannot be created (1).
pub(super) fn prepare(opts: &CampaignOptions) -> Result<(Setup<'_>, Vec<Draw>), ChaosError> {
    let role = checked_role(opts)?;
    let original = Scenario::load(&opts.config)?;
    let cell = opts.cell.clone().unwrap_or_else(|| original.name.clone());
    let names: Vec<String> = original
        .controllers
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let controller = checked_controller(opts, &names)?;
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{cell}-chaos")));
    let config = opts.config.clone();
    let scenario = renamed(opts, original)?;
    create_dir(&out)?;

    let interrupted = Arc::new(AtomicBool::new(false));
    let signals: Vec<_> = [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM]
        .iter()
        .filter_map(|s| signal_hook::flag::register(*s, Arc::clone(&interrupted)).ok())
        .collect();
    let (prefix, root) = place(&cell, &scenario);
    let setup = Setup {
        opts,
        prefix,
        root,
        cell,
        config,
        settings: scenario
            .settings
            .iter()
            .flat_map(|s| ["--set".to_string(), s.to_string()])
            .collect(),
        out,
        timing: scenario.timing,
        ready_timeout: Duration::from_nanos(scenario.timing.ready_timeout_ns),
        iteration_s: scenario.references.len() as f64 * scenario.period,
        interrupted,
        signals,
    };
    let draws = plan(
        opts.trials,
        opts.seed,
        opts.mode,
        opts.fault,
        &names,
        controller,
        role,
    );
    Ok((setup, draws))
}

/// The flags that need no config (trials, iterations, `--max-exit-ms`), and the
/// role every kill or stop hits (`None`: drawn per trial) with the fault it must
/// fit.
fn checked_role(opts: &CampaignOptions) -> Result<Option<&'static str>, ChaosError> {
    if opts.trials == 0 {
        return Err(ChaosError::NoTrials);
    }
    if opts.iterations.is_some_and(|k| k < 2) {
        return Err(ChaosError::TooFewIterations);
    }
    if !(opts.max_exit_ms.is_finite() && opts.max_exit_ms >= 0.0) {
        return Err(ChaosError::MaxExitMs(opts.max_exit_ms));
    }
    let role: Option<&'static str> = match opts.role.as_deref() {
        None | Some("random") => None,
        Some(r) => {
            Some(
                *ROLES
                    .iter()
                    .find(|x| **x == r)
                    .ok_or_else(|| ChaosError::UnknownRole {
                        role: r.to_string(),
                        expected: format!("{} or random", ROLES.join(", ")),
                    })?,
            )
        }
    };
    if opts.fault == FaultChoice::Stall && opts.mode == ModeChoice::Lockstep {
        return Err(ChaosError::StallInLockstep);
    }
    if opts.fault == FaultChoice::Stall && role.is_some_and(|r| r != "plant") {
        return Err(ChaosError::StallOfAnotherRole);
    }
    Ok(role)
}

/// `--controller` (`None`: drawn per trial), one of the config's `names`.
fn checked_controller<'a>(
    opts: &'a CampaignOptions,
    names: &[String],
) -> Result<Option<&'a str>, ChaosError> {
    match opts.controller.as_deref() {
        None | Some("random") => Ok(None),
        Some(c) if names.iter().any(|n| n == c) => Ok(Some(c)),
        Some(c) => Err(ChaosError::UnknownController {
            controller: c.to_string(),
            config: opts.config.clone(),
            expected: format!("{} or random", names.join(", ")),
        }),
    }
}

/// The scenario of the trials: `original`, or for `--cell` the config with `--set
/// cell.name=<name>` (the typed overlay, which the supervisor hands every role it
/// starts), validated before anything is written.
fn renamed(opts: &CampaignOptions, original: Scenario) -> Result<Scenario, ChaosError> {
    match &opts.cell {
        None => Ok(original),
        Some(name) => {
            let rename = Setting::new("cell.name", toml::Value::String(name.clone()));
            Scenario::load_with(&opts.config, &[rename]).map_err(|source| ChaosError::Cell {
                cell: name.clone(),
                source,
            })
        }
    }
}
