//! The checks made on each trial's outcome: the invariants of a fault (exit
//! status, the role named, detection to exit, nothing of the cell left, the run's
//! files consistent) and the verdict they give. They read and fill in the trial's
//! record; what the trial did to get there is the trial loop's.

use std::path::Path;
use std::time::Duration;

use deltacell_config::TimingSpec;
use deltacell_run_folder as run_folder;
use deltacell_telemetry::CauseKind;

use super::draws::{Fault, Mode};
use super::prepare::Setup;
use super::report::{Check, TrialRecord};
use crate::watch::{Tracked, root_leftovers, shm_leftovers, wait_gone};

/// Slack on top of the supervisor's own detection rules (its 2 ms poll, a loaded
/// machine's scheduling) for the detection bound.
const DETECTION_SLACK_MS: f64 = 50.0;

/// Every invariant that applies to the trial `r` once its run has ended: `procs`
/// are the processes it started, `run_out` its folder.
pub(super) fn invariants(
    r: &mut TrialRecord,
    setup: &Setup<'_>,
    procs: &[Tracked],
    run_out: &Path,
) -> Vec<Check> {
    let mut checks = vec![exit_status(r)];
    if r.fault != Fault::Stall {
        checks.push(role_named(r));
        checks.extend(exit_after_detection(
            r,
            &setup.timing,
            setup.opts.max_exit_ms,
        ));
    }
    checks.extend(cell_gone(r, procs, &setup.prefix, &setup.root));
    checks.extend(files_checked(r, run_out));
    checks
}

/// The exit code expected, and the `stopped` event agreeing with it.
fn exit_status(r: &TrialRecord) -> Check {
    let expected = r.expected_exit;
    let outcome = if r.fault == Fault::Stall {
        "completed"
    } else {
        "fault"
    };
    let end = r.end.as_ref();
    let said = end.map_or_else(
        || "no stopped event".to_string(),
        |e| format!("stopped: {}, exit_code {}", e.outcome, e.exit_code),
    );
    Check {
        name: "exit_status",
        ok: r.exit == Some(expected)
            && end.is_some_and(|e| i32::from(e.exit_code) == expected && e.outcome == outcome),
        detail: format!(
            "exit {:?} ({said}), expected {expected} ({outcome})",
            r.exit
        ),
    }
}

/// The root cause (the last `fault` event) is the role the fault hit.
fn role_named(r: &TrialRecord) -> Check {
    let role = &r.role;
    let pid = r.pid.unwrap_or(0);
    let (ok, detail) = match &r.root {
        Some(root) if root.who == *role => (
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
fn exit_after_detection(r: &mut TrialRecord, timing: &TimingSpec, limit: f64) -> Option<Check> {
    let bound = DETECTION_SLACK_MS
        + match r.fault {
            Fault::Stop => timing.progress_timeout_ns(r.mode == Mode::Realtime) as f64 * 1e-6,
            _ => 0.0,
        };
    r.detection_bound_ms = Some(bound);
    let exit_ms = r.exit_ms?;
    let (since, from) = match r.detection_ms {
        Some(found) => (exit_ms - found, "event"),
        None => ((exit_ms - bound).max(0.0), "bound"),
    };
    r.detection_to_exit_ms = Some(since);
    r.detection_to_exit_from = Some(from);
    Some(Check {
        name: "exit_after_detection",
        ok: since <= limit,
        detail: format!("{since:.1} ms from detection ({from}) to exit, limit {limit:.0} ms"),
    })
}

/// No process of the run alive 3 s after the supervisor, nothing of the cell
/// left in `/dev/shm` or in its iceoryx2 root. Survivors are killed.
fn cell_gone(r: &mut TrialRecord, procs: &[Tracked], prefix: &str, root: &Path) -> [Check; 3] {
    let (survivors, zombies) = wait_gone(procs, Duration::from_secs(3));
    r.zombies = zombies
        .iter()
        .map(|p| format!("{} (pid {})", p.name, p.pid))
        .collect();
    let survivor = Check {
        name: "no_survivor",
        ok: survivors.is_empty(),
        detail: if survivors.is_empty() {
            format!("{} processes gone", procs.len())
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
    let shm = shm_leftovers(prefix);
    let shm = Check {
        name: "shm_clean",
        ok: shm.is_empty(),
        detail: if shm.is_empty() {
            format!("no /dev/shm/{}*", prefix)
        } else {
            format!("left in /dev/shm: {}", shm.join(", "))
        },
    };
    let left = root_leftovers(root, prefix);
    let root_clean = Check {
        name: "iceoryx2_root_clean",
        ok: left.as_ref().is_none_or(Vec::is_empty),
        detail: match &left {
            None => format!("{} absent", root.display()),
            Some(v) if v.is_empty() => {
                format!("no {}* under {}", prefix, root.display())
            }
            Some(v) => format!("left: {}", v.join(", ")),
        },
    };
    [survivor, shm, root_clean]
}

/// The run's files consistent up to the fault (all of them for a stall), and
/// for a stall its overruns counted in `latency.json`.
fn files_checked(r: &mut TrialRecord, run_out: &Path) -> Vec<Check> {
    let complete = r.fault == Fault::Stall;
    let (on_disk, files) = check_files(run_out, complete, r.iterations);
    r.iterations_on_disk = on_disk;
    let mut checks = vec![Check {
        name: "files_consistent",
        ok: files.is_ok(),
        detail: files.unwrap_or_else(|e| e),
    }];
    if let Some(run0) = run_folder::read_latency(run_out)
        .ok()
        .flatten()
        .and_then(|l| l.runs.into_iter().next())
    {
        r.overruns = Some(run0.overruns);
        r.skipped_cycles = Some(run0.skipped_cycles);
        r.command_misses = Some(run0.command_misses);
    }
    if complete {
        checks.push(Check {
            name: "overruns_counted",
            ok: r.overruns.is_some_and(|o| o >= 1),
            detail: format!(
                "latency.json: overruns {:?}, skipped cycles {:?}, command misses {:?}",
                r.overruns, r.skipped_cycles, r.command_misses
            ),
        });
    }
    checks
}

/// Whether the trial `r` is void: its run had ended before the fault, or a kill
/// or stop came after the run's last iteration (exit 0, every iteration on disk).
pub(super) fn void_after_last_iteration(r: &mut TrialRecord) -> bool {
    let k = r.iterations;
    let void = r.verdict == "void"
        || (r.fault != Fault::Stall
            && r.exit == Some(0)
            && r.iterations_on_disk == Some(k as usize));
    if void && r.verdict != "void" {
        r.verdict = "void";
        r.reasons.push(format!(
            "the fault came after the run's last iteration ({k} of {k} on disk, exit 0)"
        ));
    }
    void
}

/// The verdict of the trial `r` from its `checks`, kept as its invariants: a void
/// trial must still leave the cell as it should be and run again.
pub(super) fn judge(r: &mut TrialRecord, checks: Vec<Check>, void: bool) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
