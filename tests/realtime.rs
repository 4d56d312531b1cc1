//! Realtime that holds: the three kinds of lateness, each provoked on purpose
//! (SIGSTOP/SIGCONT of a role while the cell runs at 1 kHz), counted apart in
//! `latency.json`, the policy obeyed, skipped cycles marked in the files, nothing
//! lost. The realtime runs of this file take turns (a lock), so that they do not
//! load each other's cores; each lasts a few seconds.

mod common;

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use common::cell::{
    Supervisor, cell_config, iterations_done, shipped_config, start_run, unique,
    wait_first_iteration,
};
use common::{latency, run, stderr, summary};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

static REALTIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    REALTIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Starts a realtime run of the model-based ILC for `iterations` iterations.
fn start(dir: &Path, cfg: &Path, iterations: u32) -> (Supervisor, std::path::PathBuf) {
    start_run(dir, cfg, true, iterations)
}

/// Stops `pid` for `ms` milliseconds, then lets it go on (unless the supervisor
/// has killed it meanwhile: a role whose silence caused a safe stop is hung).
fn pause(pid: u32, ms: u64) {
    let pid = Pid::from_raw(pid as i32);
    kill(pid, Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(ms));
    let _ = kill(pid, Signal::SIGCONT);
}

/// What a stalled cell did: its exit code, the supervisor's stderr, its files.
struct Stalled {
    code: Option<i32>,
    text: String,
    out: std::path::PathBuf,
    _dir: tempfile::TempDir,
}

/// Case 1 exactly as shipped (its 80 ms hang timeout included), with `extra`.
fn shipped(dir: &Path, name: &str, extra: &str) -> std::path::PathBuf {
    shipped_config("case1-delta-model.toml", dir, name, extra)
}

/// Runs `iterations` realtime iterations of cell `tag` (`config` of it with
/// `extra` merged), stops `role` for `ms` milliseconds once the first iteration is
/// on disk, and waits for the end.
fn stall(
    config: fn(&Path, &str, &str) -> std::path::PathBuf,
    (tag, extra): (&str, &str),
    iterations: u32,
    (role, ms): (&str, u64),
) -> Stalled {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), &unique(tag), extra);
    let (mut sup, out) = start(dir.path(), &cfg, iterations);
    let pid = sup.pid_of(role);
    wait_first_iteration(&out, &mut sup);
    pause(pid, ms);
    let code = sup.wait();
    Stalled {
        code,
        text: sup.text(),
        out,
        _dir: dir,
    }
}

/// The `skipped` column of `trace.csv`, per (iteration, sample).
fn trace_skipped(out: &Path) -> Vec<(u32, u32, bool)> {
    let text = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    let (k, i, s) = (col("k"), col("i"), col("skipped"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[k].parse().unwrap(), f[i].parse().unwrap(), f[s] == "1")
        })
        .collect()
}

fn assert_nothing_lost(run0: &serde_json::Value) {
    for topic in ["state", "setpoint", "command", "applied", "unjoined_cycles"] {
        assert_eq!(run0["samples_lost"][topic], 0, "{topic}: {run0}");
    }
}

#[test]
fn a_stalled_plant_is_an_overrun_counted_and_marked_and_the_run_goes_on() {
    let _turn = one_at_a_time();
    let s = stall(shipped, ("rt_overrun", ""), 3, ("plant", 30));
    assert_eq!(s.code, Some(0), "{}", s.text);
    let out = &s.out;

    let l = latency(out);
    let run0 = &l["runs"][0];
    let overruns = run0["overruns"].as_u64().unwrap();
    let skipped = run0["skipped_cycles"].as_u64().unwrap();
    assert!(overruns >= 1, "{run0}");
    // Stopped for 30 ms at 1 kHz: at least 29 slots passed while it slept.
    assert!(skipped >= 29, "{run0}");
    // The stall is not the controller's: around the long overrun, at most the
    // cycle the plant was waiting in when it was stopped is a miss (the VM's own
    // hiccups may add a rare miss elsewhere in the run).
    let long = run0["overrun_list"]
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["late_ns"].as_i64().unwrap() >= 29_000_000)
        .unwrap_or_else(|| panic!("no overrun of 29 ms or more: {run0}"));
    let (from, covered) = (
        long["cycle"].as_u64().unwrap(),
        long["skipped"].as_u64().unwrap(),
    );
    let near = run0["miss_list"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|m| {
            (from.saturating_sub(2)..=from + covered + 2).contains(&m["cycle"].as_u64().unwrap())
        })
        .count();
    assert!(near <= 1, "{run0}");
    assert_eq!(run0["cycles_recorded"], run0["cycles_expected"], "{run0}");
    assert_nothing_lost(run0);
    // Every wake-up of the plant has one jitter value: each live cycle's and each
    // overrun's.
    let jitter = run0["period_jitter"]["count"].as_u64().unwrap();
    let early = run0["early_wakeups"].as_u64().unwrap();
    assert_eq!(jitter + early, 3 * 800 - skipped + overruns, "{run0}");
    let listed = run0["overrun_list"].as_array().unwrap();
    assert_eq!(listed.len() as u64, overruns);
    assert_eq!(
        listed
            .iter()
            .map(|o| o["skipped"].as_u64().unwrap())
            .sum::<u64>(),
        skipped
    );

    // The files mark them: per iteration in the summary, per sample in the trace.
    let sum = summary(out);
    assert!(sum["metrics_over"].as_str().unwrap().contains("skipped"));
    let its = sum["controllers"][0]["iterations"].as_array().unwrap();
    assert_eq!(its.len(), 3);
    let per_iteration: Vec<u64> = its
        .iter()
        .map(|m| m["skipped_samples"].as_u64().unwrap())
        .collect();
    assert_eq!(per_iteration.iter().sum::<u64>(), skipped);
    assert!(its.iter().all(|m| m["samples"] == 800));
    let trace = trace_skipped(out);
    for (n, m) in its.iter().enumerate() {
        let k = n as u32 + 1;
        let rows: Vec<_> = trace.iter().filter(|r| r.0 == k).collect();
        if !rows.is_empty() {
            assert_eq!(rows.len(), 800);
            assert_eq!(
                rows.iter().filter(|r| r.2).count() as u64,
                m["skipped_samples"].as_u64().unwrap(),
                "iteration {k}"
            );
        }
    }
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .contains(",samples,skipped,diverged,")
    );
}

#[test]
fn a_stalled_controller_is_a_command_miss_and_the_safe_stop_names_it() {
    let _turn = one_at_a_time();
    let st = stall(shipped, ("rt_miss", ""), 30, ("controller", 30));
    let (code, text, out) = (st.code, &st.text, &st.out);
    assert_eq!(code, Some(1), "{text}");
    assert!(
        text.contains("plant (pid") && text.contains("controller: 4 command misses in a row"),
        "{text}"
    );
    assert!(!text.contains("no setpoint"), "{text}");
    let run0 = &latency(out)["runs"][0];
    // The fourth is the safe stop itself: its cycle is not published.
    assert!(run0["command_misses"].as_u64().unwrap() >= 3, "{run0}");
    assert!(run0["longest_miss_run"].as_u64().unwrap() >= 3, "{run0}");
    assert_eq!(run0["safe_stop"], true);
    assert_nothing_lost(run0);
}

#[test]
fn a_stalled_trajectory_starves_the_controller_and_the_safe_stop_names_it() {
    let _turn = one_at_a_time();
    // The controller holds 100 setpoints (100 ms): stopped for 250 ms, the
    // trajectory runs dry. (The shipped 80 ms hang timeout would name it first,
    // as hung: stretched here so that the starvation itself is seen.)
    let st = stall(cell_config, ("rt_starve", ""), 30, ("trajectory", 250));
    let (code, text) = (st.code, &st.text);
    assert_eq!(code, Some(1), "{text}");
    assert!(
        text.contains("trajectory: 4 command misses in a row")
            && text.contains("controller had no setpoint for cycle")
            && text.contains("trajectory silent for"),
        "{text}"
    );
}

#[test]
fn the_watchdog_stops_a_cell_that_hold_cycles_alone_would_keep_running() {
    let _turn = one_at_a_time();
    let extra = "[timing]\nhold_cycles = 1000000\nwatchdog_ms = 20.0\n";
    let st = stall(cell_config, ("rt_watchdog", extra), 30, ("controller", 100));
    let (code, text) = (st.code, &st.text);
    assert_eq!(code, Some(1), "{text}");
    assert!(
        text.contains("controller: watchdog at cycle")
            && text.contains("no fresh command for 20.0 ms"),
        "{text}"
    );
}

#[test]
fn a_strict_cell_safe_stops_at_an_overrun_beyond_its_limit() {
    let _turn = one_at_a_time();
    let extra = "[timing]\non_overrun = \"safe_stop\"\noverrun_limit_ms = 150.0\n";
    let st = stall(cell_config, ("rt_strict", extra), 30, ("plant", 300));
    let (code, text) = (st.code, &st.text);
    assert_eq!(code, Some(1), "{text}");
    assert!(
        text.contains("plant (pid")
            && text.contains("overrun at cycle")
            && text.contains("`timing.overrun_limit_ms` = 150.0"),
        "{text}"
    );
}

#[test]
fn a_time_triggered_cell_runs_and_reports_its_timer_slack_and_grants() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // The shipped realtime config itself (its own mode, placement and limits).
    let cfg = shipped_config("case1-realtime.toml", dir.path(), &unique("rt_tt"), "");
    let (mut sup, out) = start(dir.path(), &cfg, 2);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    let l = latency(&out);
    let run0 = &l["runs"][0];
    assert_nothing_lost(run0);
    assert_eq!(run0["cycles_recorded"], 1600);
    let skipped = run0["skipped_cycles"].as_u64().unwrap();
    let misses = run0["command_misses"].as_u64().unwrap();
    assert_eq!(
        run0["round_trip"]["count"].as_u64().unwrap(),
        1600 - skipped - misses,
        "{run0}"
    );
    // The controller answers every live state, some of them too late (a miss).
    let computed = run0["controller_compute"]["count"].as_u64().unwrap();
    assert!(
        (1600 - skipped - misses..=1600 - skipped).contains(&computed),
        "{run0}"
    );
    // 1 ns asked of every role; the kernel gives SCHED_FIFO tasks none at all.
    for role in ["plant", "controller", "trajectory", "logger"] {
        let slack = l["granted"][role]["timer_slack_ns"].as_i64();
        assert!(matches!(slack, Some(0 | 1)), "{role}: {l}");
    }
    assert_eq!(l["granted"]["trajectory"]["timer_slack_ns"], 1, "{l}");
    let fifo = &l["granted"]["controller"]["sched_fifo"];
    assert!(fifo == 79 || fifo == "refused", "{fifo}");
    // keep_awake = "auto" on plant and controller: the supervisor probed both
    // cores before the roles started, and what it decided is what they did.
    let text = sup.text();
    let probe = text
        .lines()
        .find(|l| l.contains("keep_awake = \"auto\": cpu 0, 1 busy at once for "))
        .unwrap_or_else(|| panic!("no probe line: {text}"));
    let awake = probe.contains("no CPU quota seen; cpu 0, 1 kept awake ");
    assert!(
        awake || probe.contains("the host's CPU quota; no core kept awake"),
        "{probe}"
    );
    for (role, cpu) in [("plant", 1), ("controller", 0)] {
        let granted = &l["granted"][role]["awake_cpu"];
        if awake {
            assert_eq!(granted, cpu, "{role}: {probe}: {l}");
            assert!(text.contains(&format!("keeps cpu {cpu} awake")), "{text}");
        } else {
            assert_eq!(granted, "auto: the host's CPU quota", "{role}: {l}");
        }
    }
    assert_eq!(l["granted"]["logger"]["awake_cpu"], "not requested", "{l}");
    // Lockstep with the same config stays exact: time-triggered roles outside the
    // schedule spin, then sleep on their event.
    let lockstep = run(
        dir.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--controller",
            "pid",
            "--iterations",
            "2",
            "--out",
            dir.path().join("lockstep").to_str().unwrap(),
        ],
    );
    assert!(lockstep.status.success(), "{}", stderr(&lockstep));
}

/// A time-triggered plant whose controller shares its core sleeps on its bell for
/// the command: polling there (SCHED_FIFO above the controller) would let the
/// controller run only after each deadline, every command a miss.
#[test]
fn a_time_triggered_plant_sharing_its_core_with_the_controller_is_answered() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = shipped_config(
        "case1-realtime.toml",
        dir.path(),
        &unique("rt_shared"),
        // (One busy loop per core: the plant's keeps cpu 1 awake, if any does.)
        "[process.controller]\ncpu = 1\nwait = \"event\"\nkeep_awake = false\n",
    );
    // (Its own spin margin belongs to the time-triggered wait it no longer has.)
    let mut doc: toml::Table = std::fs::read_to_string(&cfg).unwrap().parse().unwrap();
    doc["process"]["controller"]
        .as_table_mut()
        .unwrap()
        .remove("spin_margin_us");
    std::fs::write(&cfg, toml::to_string(&doc).unwrap()).unwrap();
    let (mut sup, out) = start(dir.path(), &cfg, 2);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    let run0 = &latency(&out)["runs"][0];
    assert_nothing_lost(run0);
    let skipped = run0["skipped_cycles"].as_u64().unwrap();
    let misses = run0["command_misses"].as_u64().unwrap();
    let answered = run0["round_trip"]["count"].as_u64().unwrap();
    assert_eq!(answered, 1600 - skipped - misses, "{run0}");
    assert!(answered >= 1600 / 2, "{run0}");
}

#[test]
fn a_role_asked_to_keep_its_core_awake_does_and_says_so() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // Lockstep (no deadline a busy machine could break), the plant's core awake
    // and only it: one core of the machine's two, so by the plant's busy loop.
    let cfg = shipped_config(
        "case1-delta-model.toml",
        dir.path(),
        &unique("awake"),
        "[process.plant]\nkeep_awake = true\n[process.logger]\nkeep_awake = false\n",
    );
    let (mut sup, out) = start_run(dir.path(), &cfg, false, 1);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    let l = latency(&out);
    // SCHED_IDLE needs no privilege: granted, on the plant's cpu 1; nobody else
    // was asked to, and the ready line says so.
    assert_eq!(l["granted"]["plant"]["awake_cpu"], 1, "{l}");
    for role in ["controller", "trajectory", "logger"] {
        assert_eq!(
            l["granted"][role]["awake_cpu"], "not requested",
            "{role}: {l}"
        );
    }
    assert!(sup.text().contains("keeps cpu 1 awake"), "{}", sup.text());
    assert!(
        sup.text()
            .contains("cpu 1 kept awake each by its role's busy loop"),
        "{}",
        sup.text()
    );
}

#[test]
fn a_period_too_short_for_the_substeps_is_refused_before_any_cycle() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(
        dir.path(),
        &unique("rt_short"),
        "[cell]\nperiod_s = 0.00001\nsubsteps = 50\n\
         [timing]\ncommand_deadline_us = 5.0\nspin_margin_us = 5.0\n",
    );
    let (mut sup, out) = start(dir.path(), &cfg, 1);
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let text = sup.text();
    assert!(
        text.contains("`cell.period_s` = 0.00001 s is too short for this plant")
            && text.contains("`cell.substeps` = 50")
            && text.contains("lower the substeps"),
        "{text}"
    );
    // Nothing ran: no iteration on record (the logger may not have begun the run).
    if out.join("latency.json").exists() {
        let run0 = &latency(&out)["runs"][0];
        assert!(
            matches!(run0["cycles_recorded"].as_u64(), None | Some(0)),
            "{run0}"
        );
    }
    if out.join("summary.json").exists() {
        let s = summary(&out);
        assert!(
            s["controllers"][0]["iterations"]
                .as_array()
                .is_none_or(Vec::is_empty),
            "{s}"
        );
    }
}

#[test]
fn a_realtime_run_measures_period_jitter_and_records_what_was_granted() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // What it measures and records, not the safety stop: the last command is held
    // through a late controller (its misses are still counted, below).
    let cfg = cell_config(
        dir.path(),
        &unique("rt_granted"),
        "[process.plant]\npriority = 80\nmlockall = true\n\n[timing]\nhold_cycles = 1000000\nwatchdog_ms = 60000.0\n",
    );
    let (mut sup, out) = start(dir.path(), &cfg, 1);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    assert!(sup.text().contains("plant ready: pid"), "{}", sup.text());
    let l = latency(&out);
    assert_eq!(l["mode"], "realtime");
    let run0 = &l["runs"][0];
    let jitter = &run0["period_jitter"];
    let early = run0["early_wakeups"].as_u64().unwrap();
    // One value per wake-up: every live cycle's, and one per overrun.
    let skipped = run0["skipped_cycles"].as_u64().unwrap();
    let overruns = run0["overruns"].as_u64().unwrap();
    assert_eq!(
        jitter["count"].as_u64().unwrap() + early,
        800 - skipped + overruns
    );
    assert!(run0["command_misses"].as_u64().is_some());
    // Whatever the OS said is recorded: a priority, or "refused".
    let fifo = &l["granted"]["plant"]["sched_fifo"];
    assert!(fifo == 80 || fifo == "refused", "{fifo}");
    assert_eq!(summary(&out)["mode"], "realtime");
    assert_eq!(iterations_done(&out), 1);
}
