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
//! from `stopped`. The run's files are read through `deltacell_report::run_folder`.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use deltacell_config::{Scenario, Setting};
use deltacell_run_folder as run_folder;
use deltacell_runtime::monotonic_ns;
use deltacell_supervisor::{Cause, CauseKind};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::Serialize;

use crate::watch::{
    RunEnd, Tracked, Watched, first_fault, last_ready_ns, ms_between, place, root_cause,
    root_leftovers, run_end, shm_leftovers, wait_gone,
};
use crate::{ChaosError, create_dir, percentile, write_json};

/// The roles a fault may hit.
pub const ROLES: [&str; 4] = ["plant", "controller", "trajectory", "logger"];

/// How long the plant is stopped in a [`Fault::Stall`].
const STALL: Duration = Duration::from_millis(30);

/// Slack on top of the supervisor's own detection rules (its 2 ms poll, a loaded
/// machine's scheduling) for the detection bound.
const DETECTION_SLACK_MS: f64 = 50.0;

/// Default iterations of a trial run, per mode: a realtime iteration takes the
/// path's time (0.8 s for Case 1); a lockstep one with one controller ~30 ms.
const DEFAULT_ITERATIONS_REALTIME: u32 = 3;
const DEFAULT_ITERATIONS_LOCKSTEP: u32 = 10;

/// The mode of the trials: one of them, or drawn per trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeChoice {
    /// Every trial in lockstep.
    Lockstep,
    /// Every trial in realtime.
    Realtime,
    /// Drawn per trial (a stall is always realtime).
    Random,
}

/// The fault of the trials: one kind, or drawn per trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultChoice {
    /// Always SIGKILL.
    Kill,
    /// Always SIGSTOP (a hang).
    Stop,
    /// Always the plant's 30 ms stall (realtime only).
    Stall,
    /// Drawn per trial: kill or stop, or in realtime also the stall.
    Random,
}

/// A trial's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// `--mode lockstep`.
    Lockstep,
    /// `--mode realtime`.
    Realtime,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

/// A trial's fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Fault {
    /// SIGKILL of the role: exit 1 naming it (`<role> (pid N) was killed by signal 9`).
    Kill,
    /// SIGSTOP of the role, never continued: exit 1 naming it (hung, or blamed by
    /// the plant's safe stop in realtime).
    Stop,
    /// The plant stopped for 30 ms, then continued (realtime): timing only, the run
    /// completes, exit 0, overruns counted.
    Stall,
}

impl Fault {
    fn name(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Stop => "stop",
            Self::Stall => "stall",
        }
    }
}

/// One trial as drawn from the campaign's seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    /// 1-based.
    pub trial: u32,
    /// Its mode.
    pub mode: Mode,
    /// Its controller (a `[[controller]] name` of the config).
    pub controller: String,
    /// Its fault.
    pub fault: Fault,
    /// The role the fault hits.
    pub role: &'static str,
    /// When, as a share of the injection window (after the first iteration is on disk).
    pub delay_fraction: f64,
}

/// The trials of a campaign: drawn from `seed` (ChaCha8), five draws per trial
/// whatever is fixed, so that fixing one choice does not reshuffle the others.
#[must_use]
pub fn plan(
    trials: u32,
    seed: u64,
    mode: ModeChoice,
    fault: FaultChoice,
    controllers: &[String],
    controller: Option<&str>,
    role: Option<&'static str>,
) -> Vec<Draw> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (1..=trials)
        .map(|trial| {
            let [m, c, f, r, d] = [(); 5].map(|()| rng.next_u64());
            let mode = match (mode, fault) {
                (ModeChoice::Lockstep, _) => Mode::Lockstep,
                (ModeChoice::Realtime, _) | (ModeChoice::Random, FaultChoice::Stall) => {
                    Mode::Realtime
                }
                (ModeChoice::Random, _) if m % 2 == 0 => Mode::Lockstep,
                (ModeChoice::Random, _) => Mode::Realtime,
            };
            let fault = match fault {
                FaultChoice::Kill => Fault::Kill,
                FaultChoice::Stop => Fault::Stop,
                FaultChoice::Stall => Fault::Stall,
                FaultChoice::Random => {
                    let kinds: &[Fault] = match mode {
                        Mode::Lockstep => &[Fault::Kill, Fault::Stop],
                        Mode::Realtime => &[Fault::Kill, Fault::Stop, Fault::Stall],
                    };
                    kinds[(f % kinds.len() as u64) as usize]
                }
            };
            let role = match (fault, role) {
                (Fault::Stall, _) => "plant",
                (_, Some(r)) => r,
                (_, None) => ROLES[(r % ROLES.len() as u64) as usize],
            };
            Draw {
                trial,
                mode,
                controller: controller.map_or_else(
                    || controllers[(c % controllers.len() as u64) as usize].clone(),
                    str::to_string,
                ),
                fault,
                role,
                delay_fraction: (d >> 11) as f64 / (1u64 << 53) as f64,
            }
        })
        .collect()
}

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
    /// Run the campaign on this cell name (a copy of the config with `[cell] name`).
    pub cell: Option<String>,
    /// Invariant: the supervisor exits at most this long after detecting the fault.
    pub max_exit_ms: f64,
    /// Write the records here as JSON.
    pub json: Option<PathBuf>,
    /// Busy loops (not pinned) beside every trial, for the whole campaign.
    pub load: u32,
}

/// One invariant of one trial.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// Which (`exit_status`, `role_named`, `no_survivor`, `shm_clean`,
    /// `iceoryx2_root_clean`, `files_consistent`, `overruns_counted`,
    /// `exit_after_detection`, `rerun_ok`).
    pub name: &'static str,
    /// Held.
    pub ok: bool,
    /// What was seen.
    pub detail: String,
}

/// What one trial did and found.
#[derive(Debug, Clone, Serialize)]
pub struct TrialRecord {
    /// 1-based.
    pub trial: u32,
    /// Its mode.
    pub mode: Mode,
    /// Its controller.
    pub controller: String,
    /// Its fault.
    pub fault: Fault,
    /// The role hit.
    pub role: String,
    /// Its pid.
    pub pid: Option<u32>,
    /// Iterations of the trial run.
    pub iterations: u32,
    /// Injection after the first iteration was on disk, ms.
    pub delay_ms: f64,
    /// The fault was injected (else: void, the run had ended).
    pub injected: bool,
    /// Expected exit code (1 for a kill or stop, 0 for a stall).
    pub expected_exit: i32,
    /// The supervisor's exit code (`None`: killed by a signal or never exited).
    pub exit: Option<i32>,
    /// The supervisor's account when it found the fault: the text of its first
    /// `fault` event after the injection.
    pub fault_text: Option<String>,
    /// The root cause, as the supervisor's last `fault` event names it.
    pub root: Option<Cause>,
    /// The root cause was revised while the cell stopped (a later `fault` event).
    pub root_revised: bool,
    /// How the session ended: its `stopped` event.
    pub end: Option<RunEnd>,
    /// Lines of the events file that are not events.
    pub unreadable_events: Vec<String>,
    /// Injection → the first `fault` event (its CLOCK_MONOTONIC `time_ns`), ms.
    pub detection_ms: Option<f64>,
    /// Upper bound of the supervisor's detection after the injection from its own
    /// rules (waitpid poll; the mode's progress timeout for a hang) plus slack, ms.
    pub detection_bound_ms: Option<f64>,
    /// Injection → supervisor exit, ms.
    pub exit_ms: Option<f64>,
    /// Detection → exit, ms: from the first `fault` event, else (no such event)
    /// exit − `detection_bound_ms` (a lower bound).
    pub detection_to_exit_ms: Option<f64>,
    /// `"event"` or `"bound"`: where `detection_to_exit_ms` comes from.
    pub detection_to_exit_from: Option<&'static str>,
    /// Iterations in `summary.json` after the run.
    pub iterations_on_disk: Option<usize>,
    /// From `latency.json` (realtime): overruns of the run.
    pub overruns: Option<u64>,
    /// Skipped cycles of the run.
    pub skipped_cycles: Option<u64>,
    /// Command misses of the run.
    pub command_misses: Option<u64>,
    /// Rerun of the same cell: wall time, ms.
    pub rerun_ms: Option<f64>,
    /// Processes that had exited but were not reaped when checked (reported only).
    pub zombies: Vec<String>,
    /// Every invariant that applies to this trial.
    pub invariants: Vec<Check>,
    /// `pass`, `FAIL`, `void` (the run ended before the fault) or `interrupted`.
    pub verdict: &'static str,
    /// Why not `pass`.
    pub reasons: Vec<String>,
    /// The trial's folder (run files, stderr with the injection marked, rerun).
    pub dir: PathBuf,
}

/// Percentiles of a set of times, ms.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Spread {
    /// How many.
    pub count: usize,
    /// Median.
    pub p50: Option<f64>,
    /// Largest.
    pub max: Option<f64>,
}

impl Spread {
    fn of(v: &[f64]) -> Self {
        Self {
            count: v.len(),
            p50: percentile(v, 50.0),
            max: percentile(v, 100.0),
        }
    }
}

/// One row of the final table.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// `kill`, `stop`, `stall` or `all`.
    pub fault: &'static str,
    /// Trials.
    pub trials: usize,
    /// Passed.
    pub passed: usize,
    /// Failed.
    pub failed: usize,
    /// Void.
    pub void: usize,
    /// Injection → the first `fault` event (kills and stops).
    pub detection_ms: Spread,
    /// Injection → exit (kills and stops).
    pub exit_ms: Spread,
    /// Detection → exit (kills and stops).
    pub detection_to_exit_ms: Spread,
}

/// What a campaign found.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignReport {
    /// The config the trials ran (a copy if `--cell` was given).
    pub config: PathBuf,
    /// The cell.
    pub cell: String,
    /// Its iceoryx2 prefix (`Cell::prefix_of`).
    pub prefix: String,
    /// Its iceoryx2 root folder.
    pub iceoryx2_root: PathBuf,
    /// Seed of the draws.
    pub seed: u64,
    /// `max_exit_ms` of the `exit_after_detection` invariant.
    pub max_exit_ms: f64,
    /// Trials asked for.
    pub trials: u32,
    /// Busy loops that ran beside every trial (`--load`).
    pub load: u32,
    /// One per trial run.
    pub records: Vec<TrialRecord>,
    /// Per fault kind and overall.
    pub table: Vec<Row>,
    /// Stopped by SIGINT/SIGTERM before the last trial.
    pub interrupted: bool,
    /// No trial broke an invariant and the campaign was not interrupted.
    pub pass: bool,
}

/// What every trial shares.
struct Ctx<'a> {
    opts: &'a CampaignOptions,
    config: PathBuf,
    /// `--set` arguments of every run of the campaign (`--cell`'s name).
    settings: Vec<String>,
    cell: String,
    prefix: String,
    root: PathBuf,
    out: PathBuf,
    /// The config's `[timing]`: its progress bounds per mode.
    timing: deltacell_config::TimingSpec,
    ready_timeout: Duration,
    iteration_s: f64,
    interrupted: Arc<AtomicBool>,
}

impl Ctx<'_> {
    fn iterations(&self, mode: Mode) -> u32 {
        self.opts.iterations.unwrap_or(match mode {
            Mode::Lockstep => DEFAULT_ITERATIONS_LOCKSTEP,
            Mode::Realtime => DEFAULT_ITERATIONS_REALTIME,
        })
    }

    fn interrupted(&self) -> bool {
        self.interrupted.load(Ordering::Relaxed)
    }
}

/// Runs the campaign, printing one line per trial and the final table through
/// `print`; writes the JSON if asked.
///
/// # Errors
/// [`ChaosError`]: bad options or a bad config (nothing started, exit code 2), or
/// the campaign folder, the config's copy or the JSON cannot be written (1).
pub fn campaign(
    opts: &CampaignOptions,
    print: &mut dyn FnMut(&str),
) -> Result<CampaignReport, ChaosError> {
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
    let original = Scenario::load(&opts.config)?;
    let cell = opts.cell.clone().unwrap_or_else(|| original.name.clone());
    let names: Vec<String> = original
        .controllers
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let controller = match opts.controller.as_deref() {
        None | Some("random") => None,
        Some(c) if names.iter().any(|n| n == c) => Some(c),
        Some(c) => {
            return Err(ChaosError::UnknownController {
                controller: c.to_string(),
                config: opts.config.clone(),
                expected: format!("{} or random", names.join(", ")),
            });
        }
    };
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("{cell}-chaos")));
    // Another cell name: the config with `--set cell.name=<name>`, which the
    // supervisor hands every role it starts; validated before anything is written.
    let config = opts.config.clone();
    let scenario = match &opts.cell {
        None => original,
        Some(name) => {
            let rename = Setting::new("cell.name", toml::Value::String(name.clone()));
            Scenario::load_with(&opts.config, &[rename]).map_err(|source| ChaosError::Cell {
                cell: name.clone(),
                source,
            })?
        }
    };
    create_dir(&out)?;

    let interrupted = Arc::new(AtomicBool::new(false));
    let ids: Vec<_> = [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM]
        .iter()
        .filter_map(|s| signal_hook::flag::register(*s, Arc::clone(&interrupted)).ok())
        .collect();
    let (prefix, root) = place(&cell, &scenario);
    let ctx = Ctx {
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
    print(&format!(
        "chaos: {} trials of cell {} ({}, prefix {}, iceoryx2 root {}), seed {}, iterations {} lockstep / {} realtime, folder {}",
        opts.trials,
        ctx.cell,
        ctx.config.display(),
        ctx.prefix,
        ctx.root.display(),
        opts.seed,
        ctx.iterations(Mode::Lockstep),
        ctx.iterations(Mode::Realtime),
        ctx.out.display()
    ));
    // The load beside every trial (killed on every way out: `Hogs::drop`).
    let load = crate::soak::Hogs::start(&opts.exe, &vec![None; opts.load as usize])?;
    if opts.load > 0 {
        print(&format!(
            "chaos: {} busy loop(s) beside every trial (nice 0, not pinned)",
            opts.load
        ));
    }
    let mut records = Vec::new();
    for d in &draws {
        if ctx.interrupted() {
            break;
        }
        let r = run_trial(&ctx, d);
        print(&trial_line(&r, opts.trials));
        records.push(r);
    }
    drop(load);
    for id in ids {
        signal_hook::low_level::unregister(id);
    }
    let was_interrupted = ctx.interrupted();
    let table = table_of(&records);
    print(&table_text(&table, opts.max_exit_ms));
    let pass = !was_interrupted && records.iter().all(|r| r.verdict != "FAIL");
    let report = CampaignReport {
        config: ctx.config.clone(),
        cell: ctx.cell.clone(),
        prefix: ctx.prefix.clone(),
        iceoryx2_root: ctx.root.clone(),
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

/// Iterations of the first controller in `<dir>/summary.json` (`None`: no
/// readable summary yet).
fn iterations_on_disk(dir: &Path) -> Option<usize> {
    let summary = run_folder::read_summary(dir).ok()?;
    summary.controllers.first().map(|c| c.iterations.len())
}

/// One trial under way: what its phases share.
struct Trial<'a> {
    ctx: &'a Ctx<'a>,
    draw: &'a Draw,
    dir: PathBuf,
    /// The run's `--out`.
    run_out: PathBuf,
    /// Iterations of the run.
    k: u32,
    /// How long the run may take, from its start and again from the injection.
    run_limit: Duration,
    sup: Watched,
    /// The campaign's own moments, marked in the saved stderr.
    marks: Vec<(u64, String)>,
    /// Every process the run started (its `started` events).
    procs: Vec<Tracked>,
    /// The process the fault hits.
    victim: Option<Tracked>,
    /// When the fault was injected (or found void), CLOCK_MONOTONIC ns.
    injected_ns: u64,
    r: TrialRecord,
}

/// One trial: start the run and wait for its first iteration, inject the fault,
/// watch the run to its end, check the invariants, rerun the cell.
fn run_trial(ctx: &Ctx<'_>, d: &Draw) -> TrialRecord {
    let mut t = match Trial::start(ctx, d) {
        Ok(t) => t,
        Err(r) => return *r,
    };
    let Some(first_ns) = t.wait_first_iteration() else {
        return t.unrun();
    };
    t.inject(first_ns);
    t.watch_to_end();
    let checks = t.check_invariants();
    t.rerun_and_judge(checks)
}

impl<'a> Trial<'a> {
    /// A fresh trial folder and the run started (`--events` into the folder);
    /// the record alone if it cannot start.
    fn start(ctx: &'a Ctx<'a>, d: &'a Draw) -> Result<Self, Box<TrialRecord>> {
        let dir = ctx.out.join(format!("trial-{:02}", d.trial));
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::create_dir_all(&dir);
        let run_out = dir.join("run");
        let k = ctx.iterations(d.mode);
        let mut r = TrialRecord::new(d, k, &dir);
        let args: Vec<String> = [
            "run",
            &ctx.config.display().to_string(),
            "--out",
            &run_out.display().to_string(),
            "--iterations",
            &k.to_string(),
            "--mode",
            d.mode.name(),
            "--controller",
            &d.controller,
        ]
        .map(str::to_string)
        .into_iter()
        .chain(ctx.settings.iter().cloned())
        .collect();
        let stdout =
            File::create(dir.join("stdout.txt")).map_or_else(|_| Stdio::null(), Stdio::from);
        let events = dir.join("events.jsonl");
        let sup = match Watched::spawn(&ctx.opts.exe, &args, &events, stdout, false) {
            Ok(s) => s,
            Err(e) => {
                r.reasons
                    .push(format!("cannot start {}: {e}", ctx.opts.exe.display()));
                return Err(Box::new(r));
            }
        };
        Ok(Self {
            ctx,
            draw: d,
            dir,
            run_out,
            k,
            run_limit: ctx.ready_timeout
                + Duration::from_secs_f64(f64::from(k) * ctx.iteration_s * 4.0)
                + Duration::from_secs(60),
            sup,
            marks: Vec::new(),
            procs: Vec::new(),
            victim: None,
            injected_ns: 0,
            r,
        })
    }

    /// Waits until every role was `started` and the first iteration is on disk;
    /// when that was (`None`: the run ended, stalled or was interrupted first).
    /// Knows the run's processes and the victim's pid either way.
    fn wait_first_iteration(&mut self) -> Option<u64> {
        let first = loop {
            let started = self.sup.started();
            let roles_known = ROLES
                .iter()
                .all(|role| started.iter().any(|(n, _)| n == role));
            if roles_known && iterations_on_disk(&self.run_out).is_some_and(|n| n >= 1) {
                break Some(monotonic_ns());
            }
            if self.sup.poll().is_some()
                || self.ctx.interrupted()
                || self.sup.spawned.elapsed() > self.run_limit
            {
                break None;
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        self.procs = self
            .sup
            .started()
            .iter()
            .map(|(n, p)| Tracked::new(n, *p))
            .collect();
        self.victim = self
            .procs
            .iter()
            .find(|p| p.name == self.draw.role)
            .cloned();
        self.r.pid = self.victim.as_ref().map(|v| v.pid);
        first
    }

    /// A trial that never reached its fault: the run stopped, its stderr saved,
    /// nothing left running.
    fn unrun(mut self) -> TrialRecord {
        self.sup.stop();
        self.sup.drain(Duration::from_millis(200));
        self.r.exit = self.sup.poll().and_then(|(s, _)| s.code());
        self.read_events();
        if self.ctx.interrupted() {
            self.r.verdict = "interrupted";
        } else {
            self.r.reasons.push(format!(
                "the run ended or stalled before its first iteration was on disk (exit {:?}): {}",
                self.r.exit,
                self.r.end.as_ref().map_or("", |e| e.text.as_str())
            ));
        }
        self.sup.save(&self.dir.join("stderr.txt"), &self.marks);
        let (survivors, _) = wait_gone(&self.procs, Duration::from_secs(3));
        for p in survivors {
            p.kill();
        }
        self.r
    }

    /// At a drawn time within the first half of what is left of the run
    /// (estimated from how long the first iteration took after the last role was
    /// `ready`), the fault; void if the run had ended.
    fn inject(&mut self, first_ns: u64) {
        let d = self.draw;
        let ready_ns = last_ready_ns(self.sup.events()).unwrap_or(self.sup.spawned_ns);
        let per_iteration =
            Duration::from_nanos(first_ns.saturating_sub(ready_ns)).max(Duration::from_millis(1));
        let window = per_iteration.mul_f64(f64::from(self.k - 1) * 0.5);
        let delay = window.mul_f64(d.delay_fraction);
        self.r.delay_ms = delay.as_secs_f64() * 1e3;
        let inject_at = first_ns + delay.as_nanos() as u64;
        while monotonic_ns() < inject_at && self.sup.poll().is_none() {
            std::thread::sleep(Duration::from_millis(1));
        }
        let before = iterations_on_disk(&self.run_out).unwrap_or(0);
        self.injected_ns = monotonic_ns();
        let victim = self.victim.clone().expect("every role started");
        if self.sup.poll().is_some() || before >= self.k as usize {
            self.r.verdict = "void";
            self.r.reasons.push(format!(
                "the run ended before the fault ({before} of {} iterations done)",
                self.k
            ));
            return;
        }
        let pid = Pid::from_raw(victim.pid as i32);
        let sent = match d.fault {
            Fault::Kill => kill(pid, Signal::SIGKILL),
            Fault::Stop => kill(pid, Signal::SIGSTOP),
            Fault::Stall => kill(pid, Signal::SIGSTOP).and_then(|()| {
                std::thread::sleep(STALL);
                kill(pid, Signal::SIGCONT)
            }),
        };
        self.r.injected = sent.is_ok();
        self.marks.push((
            self.injected_ns,
            format!(
                "injected {} of {} (pid {}): {sent:?}",
                d.fault.name(),
                d.role,
                victim.pid
            ),
        ));
        if let Err(e) = sent {
            self.r.reasons.push(format!(
                "cannot signal {} (pid {}): {e}",
                d.role, victim.pid
            ));
        }
    }

    /// The end of the run (SIGINT/SIGTERM to the campaign: passed on), and what
    /// its events say: when the fault was found, its root cause, the end.
    fn watch_to_end(&mut self) {
        let deadline = Instant::now() + self.run_limit;
        let mut passed_on = false;
        let ended = loop {
            let step = (Instant::now() + Duration::from_millis(20)).min(deadline);
            if let Some(e) = self.sup.wait_until(step) {
                break Some(e);
            }
            if Instant::now() >= deadline {
                break None;
            }
            if self.ctx.interrupted() && !passed_on {
                self.sup.signal(Signal::SIGTERM);
                passed_on = true;
            }
        };
        if ended.is_none() {
            self.r.reasons.push(format!(
                "the supervisor did not exit within {:.0} s of the fault: stopped",
                self.run_limit.as_secs_f64()
            ));
            self.sup.stop();
        }
        self.sup.drain(Duration::from_millis(300));
        if let Some((status, exit_ns)) = ended {
            self.r.exit = status.code();
            self.r.exit_ms = Some(ms_between(self.injected_ns, exit_ns));
            if self.r.exit.is_none() {
                self.r
                    .reasons
                    .push(format!("the supervisor ended by a signal: {status}"));
            }
        }
        self.read_events();
        if self.ctx.interrupted() {
            self.r.verdict = "interrupted";
        }
    }

    /// The record's view of the events: the first fault found after the
    /// injection, the root cause, the end, lines that were not events.
    fn read_events(&mut self) {
        let events = self.sup.events();
        let after = events.partition_point(|e| e.time_ns < self.injected_ns);
        if self.injected_ns > 0
            && let Some((found_ns, text)) = first_fault(&events[after..])
        {
            self.r.fault_text = Some(text.to_string());
            self.r.detection_ms = Some(ms_between(self.injected_ns, found_ns));
        }
        if let Some((root, revised)) = root_cause(events) {
            self.r.root = Some(root.clone());
            self.r.root_revised = revised;
        }
        self.r.end = run_end(events);
        self.r.unreadable_events = self.sup.unreadable_events().to_vec();
    }

    /// Every invariant that applies to the trial (its stderr saved).
    fn check_invariants(&mut self) -> Vec<Check> {
        let mut checks = vec![self.exit_status()];
        if self.draw.fault != Fault::Stall {
            checks.push(self.role_named());
            checks.extend(self.exit_after_detection());
        }
        checks.extend(self.cell_gone());
        checks.extend(self.files_checked());
        self.sup.save(&self.dir.join("stderr.txt"), &self.marks);
        checks
    }

    /// The exit code expected, and the `stopped` event agreeing with it.
    fn exit_status(&self) -> Check {
        let expected = self.r.expected_exit;
        let outcome = if self.draw.fault == Fault::Stall {
            "completed"
        } else {
            "fault"
        };
        let end = self.r.end.as_ref();
        let said = end.map_or_else(
            || "no stopped event".to_string(),
            |e| format!("stopped: {}, exit_code {}", e.outcome, e.exit_code),
        );
        Check {
            name: "exit_status",
            ok: self.r.exit == Some(expected)
                && end.is_some_and(|e| i32::from(e.exit_code) == expected && e.outcome == outcome),
            detail: format!(
                "exit {:?} ({said}), expected {expected} ({outcome})",
                self.r.exit
            ),
        }
    }

    /// The root cause (the last `fault` event) is the role the fault hit.
    fn role_named(&self) -> Check {
        let role = self.draw.role;
        let pid = self.r.pid.unwrap_or(0);
        let (ok, detail) = match &self.r.root {
            Some(root) if root.who == role => (
                true,
                format!("root cause {role} (pid {pid}) {}", kind_name(root.kind)),
            ),
            Some(root) => (
                false,
                format!(
                    "root cause {} {}, not {role} (pid {pid})",
                    root.who,
                    kind_name(root.kind)
                ),
            ),
            None => (false, "no fault event".to_string()),
        };
        Check {
            name: "role_named",
            ok,
            detail,
        }
    }

    /// Detection → exit within `--max-exit-ms`: measured from the first `fault`
    /// event; without one, from the bound of the supervisor's own detection rules
    /// (a lower bound).
    fn exit_after_detection(&mut self) -> Option<Check> {
        let d = self.draw;
        let bound = DETECTION_SLACK_MS
            + match d.fault {
                Fault::Stop => {
                    self.ctx
                        .timing
                        .progress_timeout_ns(d.mode == Mode::Realtime) as f64
                        * 1e-6
                }
                _ => 0.0,
            };
        self.r.detection_bound_ms = Some(bound);
        let exit_ms = self.r.exit_ms?;
        let (since, from) = match self.r.detection_ms {
            Some(found) => (exit_ms - found, "event"),
            None => ((exit_ms - bound).max(0.0), "bound"),
        };
        self.r.detection_to_exit_ms = Some(since);
        self.r.detection_to_exit_from = Some(from);
        let limit = self.ctx.opts.max_exit_ms;
        Some(Check {
            name: "exit_after_detection",
            ok: since <= limit,
            detail: format!("{since:.1} ms from detection ({from}) to exit, limit {limit:.0} ms"),
        })
    }

    /// No process of the run alive 3 s after the supervisor, nothing of the cell
    /// left in `/dev/shm` or in its iceoryx2 root. Survivors are killed.
    fn cell_gone(&mut self) -> [Check; 3] {
        let ctx = self.ctx;
        let (survivors, zombies) = wait_gone(&self.procs, Duration::from_secs(3));
        self.r.zombies = zombies
            .iter()
            .map(|p| format!("{} (pid {})", p.name, p.pid))
            .collect();
        let survivor = Check {
            name: "no_survivor",
            ok: survivors.is_empty(),
            detail: if survivors.is_empty() {
                format!("{} processes gone", self.procs.len())
            } else {
                format!(
                    "alive 3 s after the supervisor: {}",
                    survivors
                        .iter()
                        .map(|p| format!("{} (pid {})", p.name, p.pid))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            },
        };
        for p in &survivors {
            p.kill();
        }
        let shm = shm_leftovers(&ctx.prefix);
        let shm = Check {
            name: "shm_clean",
            ok: shm.is_empty(),
            detail: if shm.is_empty() {
                format!("no /dev/shm/{}*", ctx.prefix)
            } else {
                format!("left in /dev/shm: {}", shm.join(", "))
            },
        };
        let root = root_leftovers(&ctx.root, &ctx.prefix);
        let root = Check {
            name: "iceoryx2_root_clean",
            ok: root.as_ref().is_none_or(Vec::is_empty),
            detail: match &root {
                None => format!("{} absent", ctx.root.display()),
                Some(v) if v.is_empty() => {
                    format!("no {}* under {}", ctx.prefix, ctx.root.display())
                }
                Some(v) => format!("left: {}", v.join(", ")),
            },
        };
        [survivor, shm, root]
    }

    /// The run's files consistent up to the fault (all of them for a stall), and
    /// for a stall its overruns counted in `latency.json`.
    fn files_checked(&mut self) -> Vec<Check> {
        let complete = self.draw.fault == Fault::Stall;
        let (on_disk, files) = check_files(&self.run_out, complete, self.k);
        self.r.iterations_on_disk = on_disk;
        let mut checks = vec![Check {
            name: "files_consistent",
            ok: files.is_ok(),
            detail: files.unwrap_or_else(|e| e),
        }];
        if let Some(run0) = run_folder::read_latency(&self.run_out)
            .ok()
            .flatten()
            .and_then(|l| l.runs.into_iter().next())
        {
            self.r.overruns = Some(run0.overruns);
            self.r.skipped_cycles = Some(run0.skipped_cycles);
            self.r.command_misses = Some(run0.command_misses);
        }
        if complete {
            checks.push(Check {
                name: "overruns_counted",
                ok: self.r.overruns.is_some_and(|o| o >= 1),
                detail: format!(
                    "latency.json: overruns {:?}, skipped cycles {:?}, command misses {:?}",
                    self.r.overruns, self.r.skipped_cycles, self.r.command_misses
                ),
            });
        }
        checks
    }

    /// The same cell run again at once (unless interrupted), then the verdict: a
    /// void trial (the run had ended before the fault) must still leave the cell
    /// as it should be and run again.
    fn rerun_and_judge(mut self, mut checks: Vec<Check>) -> TrialRecord {
        let (d, k) = (self.draw, self.k);
        let r = &mut self.r;
        let void = r.verdict == "void"
            || (d.fault != Fault::Stall
                && r.exit == Some(0)
                && r.iterations_on_disk == Some(k as usize));
        if void && r.verdict != "void" {
            r.verdict = "void";
            r.reasons.push(format!(
                "the fault came after the run's last iteration ({k} of {k} on disk, exit 0)"
            ));
        }
        if !self.ctx.interrupted() {
            let (ok, ms, detail) = rerun(self.ctx, &d.controller, &self.dir);
            r.rerun_ms = Some(ms);
            checks.push(Check {
                name: "rerun_ok",
                ok,
                detail,
            });
        }
        if !r.unreadable_events.is_empty() && r.verdict != "interrupted" {
            r.reasons.push(format!(
                "events.jsonl: {} lines that are not events, the first: {}",
                r.unreadable_events.len(),
                r.unreadable_events[0]
            ));
        }
        if r.verdict != "void" && r.verdict != "interrupted" {
            r.reasons.extend(
                checks
                    .iter()
                    .filter(|c| !c.ok)
                    .map(|c| format!("{}: {}", c.name, c.detail)),
            );
            r.verdict = if r.reasons.is_empty() { "pass" } else { "FAIL" };
        } else if void {
            // What a void trial still must hold: no survivor, nothing left, rerun.
            let bad: Vec<String> = checks
                .iter()
                .filter(|c| {
                    !c.ok
                        && matches!(
                            c.name,
                            "no_survivor" | "shm_clean" | "iceoryx2_root_clean" | "rerun_ok"
                        )
                })
                .map(|c| format!("{}: {}", c.name, c.detail))
                .collect();
            if !bad.is_empty() {
                r.reasons.extend(bad);
                r.verdict = "FAIL";
            }
        }
        r.invariants = checks;
        self.r
    }
}

impl TrialRecord {
    /// The record of draw `d` before anything ran.
    fn new(d: &Draw, k: u32, dir: &Path) -> Self {
        Self {
            trial: d.trial,
            mode: d.mode,
            controller: d.controller.clone(),
            fault: d.fault,
            role: d.role.to_string(),
            pid: None,
            iterations: k,
            delay_ms: 0.0,
            injected: false,
            expected_exit: if d.fault == Fault::Stall { 0 } else { 1 },
            exit: None,
            fault_text: None,
            root: None,
            root_revised: false,
            end: None,
            unreadable_events: Vec::new(),
            detection_ms: None,
            detection_bound_ms: None,
            exit_ms: None,
            detection_to_exit_ms: None,
            detection_to_exit_from: None,
            iterations_on_disk: None,
            overruns: None,
            skipped_cycles: None,
            command_misses: None,
            rerun_ms: None,
            zombies: Vec::new(),
            invariants: Vec::new(),
            verdict: "FAIL",
            reasons: Vec::new(),
            dir: dir.to_path_buf(),
        }
    }
}

/// A root cause's kind as the `fault` event names it.
fn kind_name(kind: CauseKind) -> &'static str {
    match kind {
        CauseKind::Died => "died",
        CauseKind::Hung => "hung",
        CauseKind::LoggerLag => "logger_lag",
        CauseKind::SafeStop => "safe_stop",
    }
}

/// `summary.json` reads and agrees with `iterations.csv` row by row (controller,
/// k, RMSE x/y/z to the CSV's printed precision); the iteration count is `k` for a
/// complete run, else between 1 and `k`; a stopped run records why (`failure`), a
/// complete one does not. Returns the iterations in `summary.json` and what was seen.
fn check_files(dir: &Path, complete: bool, k: u32) -> (Option<usize>, Result<String, String>) {
    let summary = match run_folder::read_summary(dir) {
        Ok(s) => s,
        Err(e) => return (None, Err(e.to_string())),
    };
    let from_summary: Vec<(&str, u32, [f64; 3])> = summary
        .controllers
        .iter()
        .flat_map(|c| {
            c.iterations.iter().map(|it| {
                let m = it.rmse_mm;
                (c.name.as_str(), it.k, [m.x, m.y, m.z])
            })
        })
        .collect();
    let done = summary.controllers.first().map(|c| c.iterations.len());
    let check = || -> Result<String, String> {
        let n = from_summary.len();
        if complete && n != k as usize {
            return Err(format!("summary.json: {n} iterations, expected all {k}"));
        }
        if !complete && !(1..=k as usize).contains(&n) {
            return Err(format!("summary.json: {n} iterations, expected 1 to {k}"));
        }
        for (i, (_, kk, _)) in from_summary.iter().enumerate() {
            if *kk as usize != i + 1 {
                return Err(format!("summary.json: iteration {} has k = {kk}", i + 1));
            }
        }
        let failure = summary
            .controllers
            .last()
            .and_then(|c| c.failure.clone())
            .unwrap_or_default();
        if complete && !failure.is_empty() {
            return Err(format!(
                "summary.json: a complete run with failure {failure:?}"
            ));
        }
        if !complete && failure.is_empty() {
            return Err("summary.json: a stopped run without its failure".into());
        }
        let csv = std::fs::read_to_string(dir.join("iterations.csv"))
            .map_err(|e| format!("iterations.csv: {e}"))?;
        let mut lines = csv.lines();
        let head: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
        let col = |name: &str| {
            head.iter()
                .position(|h| *h == name)
                .ok_or_else(|| format!("iterations.csv: no column {name}"))
        };
        let cols = [
            col("controller")?,
            col("k")?,
            col("rmse_x_mm")?,
            col("rmse_y_mm")?,
            col("rmse_z_mm")?,
        ];
        let rows: Vec<Vec<&str>> = lines
            .filter(|l| !l.is_empty())
            .map(|l| l.split(',').collect())
            .collect();
        if rows.len() != n {
            return Err(format!(
                "iterations.csv has {} rows, summary.json {n} iterations",
                rows.len()
            ));
        }
        for (row, (name, kk, rmse)) in rows.iter().zip(&from_summary) {
            let field = |i: usize| row.get(cols[i]).copied().unwrap_or("");
            if field(0) != *name || field(1) != kk.to_string() {
                return Err(format!(
                    "iterations.csv row {} is {}/k={}, summary.json {name}/k={kk}",
                    kk,
                    field(0),
                    field(1)
                ));
            }
            for (a, value) in rmse.iter().enumerate() {
                let text = field(2 + a);
                if !same_to_printed_precision(text, *value) {
                    return Err(format!(
                        "iterations.csv k={kk}: rmse {} = {text}, summary.json {value}",
                        ["x", "y", "z"][a]
                    ));
                }
            }
        }
        Ok(format!(
            "{n} iterations in summary.json and iterations.csv agree{}",
            if complete { "" } else { ", failure recorded" }
        ))
    };
    (done, check())
}

/// `text` (as printed) and `value` agree to the decimals printed. The CSV prints
/// the shortest round-trip form (17 significant digits at most), and serde_json's
/// default float parsing (no `float_roundtrip`) may be one ulp off: a few ulps are
/// the same number.
fn same_to_printed_precision(text: &str, value: f64) -> bool {
    let Ok(printed) = text.parse::<f64>() else {
        return false;
    };
    if printed == value || (printed - value).abs() <= 4.0 * f64::EPSILON * value.abs() {
        return true;
    }
    let decimals = text.split_once('.').map_or(0, |(_, f)| {
        f.chars().take_while(char::is_ascii_digit).count()
    });
    let half_ulp = 0.5 * 10f64.powi(-(decimals as i32));
    (printed - value).abs() <= half_ulp * (1.0 + 1e-9)
}

/// The same cell at once: a lockstep run of one iteration of `controller`.
fn rerun(ctx: &Ctx<'_>, controller: &str, dir: &Path) -> (bool, f64, String) {
    let out = dir.join("rerun");
    let args: Vec<String> = [
        "run",
        &ctx.config.display().to_string(),
        "--mode",
        "lockstep",
        "--controller",
        controller,
        "--iterations",
        "1",
        "--out",
        &out.display().to_string(),
    ]
    .map(str::to_string)
    .into_iter()
    .chain(ctx.settings.iter().cloned())
    .collect();
    let started = Instant::now();
    let stdout =
        File::create(dir.join("rerun-stdout.txt")).map_or_else(|_| Stdio::null(), Stdio::from);
    let events = dir.join("rerun-events.jsonl");
    let mut w = match Watched::spawn(&ctx.opts.exe, &args, &events, stdout, false) {
        Ok(w) => w,
        Err(e) => return (false, 0.0, format!("cannot start the rerun: {e}")),
    };
    let limit = ctx.ready_timeout + Duration::from_secs(60);
    let ended = w.wait_until(started + limit);
    if ended.is_none() {
        w.stop();
    }
    w.drain(Duration::from_millis(300));
    w.save(&dir.join("rerun-stderr.txt"), &[]);
    let procs: Vec<Tracked> = w
        .started()
        .iter()
        .map(|(n, p)| Tracked::new(n, *p))
        .collect();
    let (survivors, _) = wait_gone(&procs, Duration::from_secs(3));
    for p in &survivors {
        p.kill();
    }
    let ms = started.elapsed().as_secs_f64() * 1e3;
    match ended.map(|(s, _)| s.code()) {
        Some(Some(0)) => (true, ms, format!("exit 0 in {ms:.0} ms")),
        Some(code) => (
            false,
            ms,
            format!(
                "exit {code:?}: {}",
                run_end(w.events()).map_or_else(|| "no stopped event".into(), |e| e.text)
            ),
        ),
        None => (
            false,
            ms,
            format!("did not exit within {:.0} s", limit.as_secs_f64()),
        ),
    }
}

fn fmt_ms(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.1}"))
}

fn trial_line(r: &TrialRecord, of: u32) -> String {
    let who = r
        .pid
        .map_or_else(|| r.role.clone(), |p| format!("{} (pid {p})", r.role));
    let detection = match r.fault {
        Fault::Stall => "-".to_string(),
        _ => format!("{} ms", fmt_ms(r.detection_ms)),
    };
    let verdict = match r.verdict {
        "pass" => "pass".to_string(),
        v => format!("{v}: {}", r.reasons.join("; ")),
    };
    format!(
        "trial {:>3}/{of}  {:<8}  {:<10}  {:<5}  {:<26}  exit {:<4}  detection {:<20}  exit after {:>9} ms  {verdict}",
        r.trial,
        r.mode.name(),
        r.controller,
        r.fault.name(),
        who,
        r.exit.map_or_else(|| "-".into(), |c| c.to_string()),
        detection,
        fmt_ms(r.exit_ms),
    )
}

fn table_of(records: &[TrialRecord]) -> Vec<Row> {
    let row = |fault: &'static str, rs: Vec<&TrialRecord>| {
        let faults: Vec<&&TrialRecord> = rs
            .iter()
            .filter(|r| r.fault != Fault::Stall && matches!(r.verdict, "pass" | "FAIL"))
            .collect();
        let pick = |f: fn(&TrialRecord) -> Option<f64>| -> Vec<f64> {
            faults.iter().filter_map(|r| f(r)).collect()
        };
        Row {
            fault,
            trials: rs.len(),
            passed: rs.iter().filter(|r| r.verdict == "pass").count(),
            failed: rs.iter().filter(|r| r.verdict == "FAIL").count(),
            void: rs.iter().filter(|r| r.verdict == "void").count(),
            detection_ms: Spread::of(&pick(|r| r.detection_ms)),
            exit_ms: Spread::of(&pick(|r| r.exit_ms)),
            detection_to_exit_ms: Spread::of(&pick(|r| r.detection_to_exit_ms)),
        }
    };
    let mut rows = Vec::new();
    for f in [Fault::Kill, Fault::Stop, Fault::Stall] {
        let rs: Vec<&TrialRecord> = records.iter().filter(|r| r.fault == f).collect();
        if !rs.is_empty() {
            rows.push(row(f.name(), rs));
        }
    }
    rows.push(row("all", records.iter().collect()));
    rows
}

fn table_text(rows: &[Row], max_exit_ms: f64) -> String {
    let pm = |s: &Spread| {
        if s.count == 0 {
            "-".to_string()
        } else {
            format!("{} / {}", fmt_ms(s.p50), fmt_ms(s.max))
        }
    };
    let mut t = format!(
        "\n{:<6} {:>6} {:>6} {:>6} {:>5}  {:>22}  {:>22}  {:>24}\n",
        "fault",
        "trials",
        "passed",
        "failed",
        "void",
        "detection p50/max ms",
        "exit p50/max ms",
        "detect→exit p50/max ms"
    );
    for r in rows {
        t.push_str(&format!(
            "{:<6} {:>6} {:>6} {:>6} {:>5}  {:>22}  {:>22}  {:>24}\n",
            r.fault,
            r.trials,
            r.passed,
            r.failed,
            r.void,
            pm(&r.detection_ms),
            pm(&r.exit_ms),
            pm(&r.detection_to_exit_ms)
        ));
    }
    t.push_str(&format!(
        "(detection: injection → the supervisor's first fault event; exit: injection → its exit; detect→exit limit {max_exit_ms:.0} ms)"
    ));
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        ["mbilc", "pid", "pdilc"].map(str::to_string).to_vec()
    }

    #[test]
    fn the_plan_is_the_seeds_and_mixes_modes_faults_and_roles() {
        let a = plan(
            40,
            1,
            ModeChoice::Random,
            FaultChoice::Random,
            &names(),
            None,
            None,
        );
        assert_eq!(
            a,
            plan(
                40,
                1,
                ModeChoice::Random,
                FaultChoice::Random,
                &names(),
                None,
                None
            )
        );
        assert_ne!(
            a,
            plan(
                40,
                2,
                ModeChoice::Random,
                FaultChoice::Random,
                &names(),
                None,
                None
            )
        );
        for d in &a {
            assert!((0.0..1.0).contains(&d.delay_fraction));
            if d.fault == Fault::Stall {
                assert_eq!((d.mode, d.role), (Mode::Realtime, "plant"));
            }
        }
        for m in [Mode::Lockstep, Mode::Realtime] {
            assert!(a.iter().any(|d| d.mode == m));
        }
        for f in [Fault::Kill, Fault::Stop, Fault::Stall] {
            assert!(a.iter().any(|d| d.fault == f));
        }
        for r in ROLES {
            assert!(a.iter().any(|d| d.role == r && d.fault != Fault::Stall));
        }
    }

    #[test]
    fn fixed_choices_are_kept() {
        let p = plan(
            10,
            3,
            ModeChoice::Random,
            FaultChoice::Stall,
            &names(),
            Some("pid"),
            None,
        );
        assert!(p.iter().all(|d| d.mode == Mode::Realtime
            && d.fault == Fault::Stall
            && d.controller == "pid"
            && d.role == "plant"));
        let p = plan(
            10,
            3,
            ModeChoice::Lockstep,
            FaultChoice::Random,
            &names(),
            None,
            Some("logger"),
        );
        assert!(
            p.iter()
                .all(|d| d.mode == Mode::Lockstep && d.fault != Fault::Stall && d.role == "logger")
        );
    }

    /// The seed of `tests/chaos.rs`: its six trials cover both modes and every
    /// kind of fault.
    #[test]
    fn the_integration_tests_seed_covers_every_kind() {
        let p = plan(
            6,
            5,
            ModeChoice::Random,
            FaultChoice::Random,
            &names(),
            None,
            None,
        );
        for d in &p {
            eprintln!("{d:?}");
        }
        for m in [Mode::Lockstep, Mode::Realtime] {
            assert!(p.iter().any(|d| d.mode == m), "{m:?}");
        }
        for f in [Fault::Kill, Fault::Stop, Fault::Stall] {
            assert!(p.iter().any(|d| d.fault == f), "{f:?}");
        }
    }

    #[test]
    fn printed_precision_is_respected() {
        assert!(same_to_printed_precision("1.25", 1.25));
        assert!(same_to_printed_precision("1.3", 1.26));
        assert!(!same_to_printed_precision("1.3", 1.36));
        assert!(same_to_printed_precision("0.1", 0.1));
        assert!(!same_to_printed_precision("x", 1.0));
        assert!(same_to_printed_precision(
            "13.301234567890123",
            13.301234567890123
        ));
        // One ulp apart (serde_json's parse): the same number.
        assert!(same_to_printed_precision(
            "185.45614631666078",
            185.4561463166608
        ));
        assert!(!same_to_printed_precision(
            "185.45614631666078",
            185.4561463166
        ));
    }
}
