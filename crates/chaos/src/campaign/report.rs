//! What a campaign found: one record per trial with the invariants checked on
//! it, the table per kind of fault, and how both are printed. Plain data, filled
//! in by the trial loop and the checks; serialized as `--json`.

use std::path::{Path, PathBuf};

use deltacell_telemetry::Cause;
use serde::Serialize;

use super::draws::{Draw, Fault, Mode};
use crate::percentile;
use crate::watch::RunEnd;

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
    /// The config the trials ran (with `--set cell.name=<name>` if `--cell` was
    /// given).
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

impl TrialRecord {
    /// The record of draw `d` before anything ran.
    pub(super) fn new(d: &Draw, k: u32, dir: &Path) -> Self {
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

fn fmt_ms(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.1}"))
}

pub(super) fn trial_line(r: &TrialRecord, of: u32) -> String {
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

pub(super) fn table_of(records: &[TrialRecord]) -> Vec<Row> {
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

pub(super) fn table_text(rows: &[Row], max_exit_ms: f64) -> String {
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
