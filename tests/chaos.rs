//! `deltacell chaos` and `deltacell soak`, the real binary: a short campaign of
//! mixed modes and faults on a cell of its own breaks no invariant (every trial's
//! record in the JSON says why), bad flags start nothing, and a short soak under a
//! CPU hog per core reports every field and leaves no hog behind. The campaign and
//! the soak take turns: the soak's hogs would load the campaign's realtime trials.

mod common;

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::{Mutex, MutexGuard};
use std::time::Duration;

use common::cell::{alive, cell_config, cell_config_from, shm_files_of, unique};
use common::{run_in, stderr};
use serde_json::Value;

static LOAD: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> MutexGuard<'static, ()> {
    LOAD.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Its six trials cover both modes and kill, stop and stall (a unit test of
/// `deltacell-chaos` pins that down).
const SEED: &str = "5";

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("the JSON report"))
        .expect("valid JSON")
}

#[test]
fn a_short_campaign_of_mixed_faults_breaks_no_invariant() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let name = unique("chaos");
    // The shipped health bounds.
    let cfg = cell_config(dir.path(), &name, "");
    let report = dir.path().join("chaos.json");
    let out = dir.path().join("campaign");
    let r = run_in(
        dir.path(),
        &[
            "chaos",
            cfg.to_str().unwrap(),
            "--trials",
            "6",
            "--seed",
            SEED,
            "--json",
            report.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(600),
    );
    let text = String::from_utf8_lossy(&r.stdout).into_owned();
    assert_eq!(r.status.code(), Some(0), "{text}\n{}", stderr(&r));
    // One line per trial, then the table.
    assert_eq!(
        text.lines().filter(|l| l.starts_with("trial ")).count(),
        6,
        "{text}"
    );
    assert!(text.contains("detection p50/max ms"), "{text}");

    let v = json(&report);
    assert_eq!(v["pass"], true, "{v:#}");
    assert_eq!(v["cell"], name.as_str());
    assert_eq!(v["prefix"], deltacell_msgs::Cell::prefix_of(&name).as_str());
    let records = v["records"].as_array().unwrap();
    assert_eq!(records.len(), 6);
    let modes: BTreeSet<&str> = records.iter().filter_map(|r| r["mode"].as_str()).collect();
    let faults: BTreeSet<&str> = records.iter().filter_map(|r| r["fault"].as_str()).collect();
    assert_eq!(modes, BTreeSet::from(["lockstep", "realtime"]), "{v:#}");
    assert_eq!(faults, BTreeSet::from(["kill", "stall", "stop"]), "{v:#}");
    for rec in records {
        let fault = rec["fault"].as_str().unwrap();
        assert_eq!(rec["verdict"], "pass", "{rec:#}");
        assert_eq!(rec["injected"], true, "{rec:#}");
        assert_eq!(rec["exit"], rec["expected_exit"], "{rec:#}");
        let mut want = BTreeSet::from([
            "exit_status",
            "no_survivor",
            "shm_clean",
            "iceoryx2_root_clean",
            "files_consistent",
            "rerun_ok",
        ]);
        assert_eq!(rec["unreadable_events"], serde_json::json!([]), "{rec:#}");
        if fault == "stall" {
            assert_eq!(rec["expected_exit"], 0);
            assert_eq!(rec["end"]["outcome"], "completed", "{rec:#}");
            assert!(rec["root"].is_null(), "{rec:#}");
            assert_eq!(
                (rec["mode"].as_str(), rec["role"].as_str()),
                (Some("realtime"), Some("plant"))
            );
            assert!(rec["overruns"].as_u64().unwrap() >= 1, "{rec:#}");
            assert_eq!(rec["iterations_on_disk"], rec["iterations"], "{rec:#}");
            want.insert("overruns_counted");
        } else {
            assert_eq!(rec["expected_exit"], 1);
            for key in [
                "detection_ms",
                "exit_ms",
                "detection_to_exit_ms",
                "detection_bound_ms",
            ] {
                assert!(
                    rec[key].as_f64().is_some_and(|x| x >= 0.0),
                    "{key}: {rec:#}"
                );
            }
            assert!(
                rec["detection_ms"].as_f64() <= rec["exit_ms"].as_f64(),
                "{rec:#}"
            );
            // The root cause, as the last `fault` event names it, is the role hit;
            // the account at detection and the end are the events'.
            assert!(rec["pid"].as_u64().is_some(), "{rec:#}");
            assert_eq!(rec["root"]["who"], rec["role"], "{rec:#}");
            assert!(rec["fault_text"].as_str().is_some(), "{rec:#}");
            assert_eq!(rec["detection_to_exit_from"], "event", "{rec:#}");
            assert_eq!(
                (
                    rec["end"]["outcome"].as_str(),
                    rec["end"]["exit_code"].as_u64()
                ),
                (Some("fault"), Some(1)),
                "{rec:#}"
            );
            assert!(rec["iterations_on_disk"].as_u64().unwrap() >= 1, "{rec:#}");
            want.extend(["role_named", "exit_after_detection"]);
        }
        let checks = rec["invariants"].as_array().unwrap();
        let names: BTreeSet<&str> = checks.iter().filter_map(|c| c["name"].as_str()).collect();
        assert_eq!(names, want, "{rec:#}");
        for c in checks {
            assert_eq!(c["ok"], true, "{c:#}\n{rec:#}");
        }
        // The trial's files are kept for a post mortem.
        let trial = Path::new(rec["dir"].as_str().unwrap());
        assert!(trial.join("stderr.txt").is_file() && trial.join("run/summary.json").is_file());
        assert!(trial.join("events.jsonl").is_file());
    }
    let all = v["table"].as_array().unwrap().last().unwrap().clone();
    assert_eq!(
        (
            all["fault"].as_str(),
            all["trials"].as_u64(),
            all["passed"].as_u64()
        ),
        (Some("all"), Some(6), Some(6))
    );
    assert!(shm_files_of(&name).is_empty(), "{:?}", shm_files_of(&name));
}

#[test]
fn bad_flags_and_configs_exit_2_and_start_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("chaos_bad"), "");
    let c = cfg.to_str().unwrap();
    let cases: [&[&str]; 12] = [
        &["chaos", c, "--mode", "sideways"],
        &["chaos", c, "--controller", "nope"],
        &["chaos", c, "--role", "robot"],
        &["chaos", c, "--fault", "stall", "--mode", "lockstep"],
        &["chaos", c, "--trials", "0"],
        &["chaos", c, "--iterations", "1"],
        &["chaos", c, "--max-exit-ms", "-5"],
        &["chaos", c, "--cell", "bad name!"],
        &["chaos", "missing.toml"],
        &["soak", c, "--duration", "10x"],
        &["soak", c, "--controller", "nope"],
        &["soak", "missing.toml", "--duration", "3s"],
    ];
    for (i, case) in cases.iter().enumerate() {
        let out = dir.path().join(format!("out{i}"));
        let mut args = case.to_vec();
        args.extend(["--out", out.to_str().unwrap()]);
        let r = run_in(dir.path(), &args, Duration::from_secs(60));
        let err = stderr(&r);
        assert_eq!(r.status.code(), Some(2), "{case:?}: {err}");
        assert!(err.contains("error"), "{case:?}: {err}");
        assert!(!err.contains("started"), "{case:?}: {err}");
        assert!(!out.exists(), "{case:?} wrote {}", out.display());
    }
}

#[test]
fn a_short_soak_under_a_hog_per_core_reports_every_field() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config_from("case1-realtime.toml", dir.path(), &unique("soak"), "");
    let out = dir.path().join("soak");
    let report = dir.path().join("soak.json");
    let r = run_in(
        dir.path(),
        &[
            "soak",
            cfg.to_str().unwrap(),
            "--duration",
            "3s",
            "--out",
            out.to_str().unwrap(),
            "--json",
            report.to_str().unwrap(),
        ],
        Duration::from_secs(180),
    );
    let text = String::from_utf8_lossy(&r.stdout).into_owned();
    let v = json(&report);
    // 3 s of 0.8 s iterations at 1 kHz: 4 iterations, 3200 cycles.
    assert_eq!(v["iterations"], 4, "{v:#}");
    assert_eq!(v["samples_per_iteration"], 800);
    assert_eq!(v["rate_hz"].as_f64(), Some(1000.0));
    assert_eq!(v["controller"], "mbilc");
    assert_eq!(v["cycles_expected"], 3200, "{v:#}");
    // One hog per core, each pinned to its own, all gone after the soak.
    let hogs = v["hogs"].as_array().unwrap();
    let cores = std::thread::available_parallelism().unwrap().get();
    assert_eq!(hogs.len(), cores, "{v:#}");
    let cpus: BTreeSet<u64> = hogs.iter().filter_map(|h| h["cpu"].as_u64()).collect();
    assert_eq!(cpus.len(), cores);
    for h in hogs {
        assert_eq!(h["pinned"], true, "{h}");
        assert!(
            !alive(h["pid"].as_u64().unwrap() as u32),
            "hog survived: {h}"
        );
    }
    assert_eq!(v["hogs_gone"], true);
    // The end is the run's `stopped` event.
    assert_eq!(v["end"]["exit_code"], v["exit"], "{v:#}");
    assert!(out.join("run-events.jsonl").is_file());
    for key in [
        "samples_lost",
        "overruns",
        "skipped_cycles",
        "command_misses",
        "cycles_recorded",
    ] {
        assert!(v[key].as_u64().is_some(), "{key}: {v:#}");
    }
    let share = v["on_time_share"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&share), "{v:#}");
    for (lo, hi) in [
        ("jitter_p50_us", "jitter_p99_us"),
        ("round_trip_p50_us", "round_trip_p99_us"),
    ] {
        let (a, b) = (v[lo].as_f64().unwrap(), v[hi].as_f64().unwrap());
        assert!(0.0 <= a && a <= b, "{lo} {a}, {hi} {b}");
    }
    for label in [
        "samples lost",
        "exit",
        "overruns",
        "skipped cycles",
        "command misses",
        "on time",
        "jitter",
        "round trip",
    ] {
        assert!(text.contains(label), "{label}: {text}");
    }
    // The verdict follows the rule: exit 0 and nothing lost, else exit 1 saying why.
    let lost = v["samples_lost"].as_u64().unwrap();
    let ok = v["exit"] == 0 && lost == 0;
    assert_eq!(v["pass"], ok, "{v:#}");
    assert_eq!(
        r.status.code(),
        Some(if ok { 0 } else { 1 }),
        "{text}\n{}",
        stderr(&r)
    );
    if !ok {
        assert!(stderr(&r).contains("soak failed"), "{}", stderr(&r));
    }
}
