//! Busy is not hung (issue #14): every detector stays silent on a healthy cell
//! beside a busy loop per core (nice 0, not pinned: a user's other programs), the
//! shipped configs unchanged; and the logger's lag, the one finding that load
//! alone can bring about, is named as a lag (never a hang) with either policy.
//!
//! The detectors and where their other half (firing on a real fault) is tested:
//! progress (a SIGSTOPped role: `fault_stops.rs`, `cell_processes.rs`), command
//! deadline and watchdog (a stalled controller, `realtime.rs`), the drive's loss
//! (lost answers, `udp_bridge.rs`), the logger's lag (here). These tests take
//! turns: two loads at once would be four busy loops on two cores.

mod common;

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use common::cell::{shipped_config, start_run, unique, wait_first_iteration};
use common::load::{Load, Probe};
use common::udp::{free_port, udp_config};
use common::{assert_same_as_sim, latency, run_config, stderr};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// No finding of any detector in the supervisor's words.
fn assert_no_finding(text: &str) {
    for word in [
        "hung",
        "fault found",
        "fell behind",
        "safe stop",
        "samples lost",
    ] {
        assert!(!text.contains(word), "{word:?} on a healthy cell:\n{text}");
    }
}

/// Samples lost per run of `latency.json`, summed over the topics.
fn lost(out: &Path) -> u64 {
    latency(out)["runs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            ["state", "setpoint", "command", "applied"]
                .iter()
                .map(|k| r["samples_lost"][k].as_u64().unwrap())
                .sum::<u64>()
        })
        .sum()
}

#[test]
fn the_shipped_lockstep_cell_beside_a_busy_loop_per_core_completes_equal_to_sim() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = shipped_config("case1-delta-model.toml", dir.path(), &unique("busy_ls"), "");
    let (r, out) = {
        let _load = Load::per_core();
        run_config(dir.path(), "run", &cfg, 10, "out")
    };
    let text = stderr(&r);
    assert!(r.status.success(), "{text}");
    assert_no_finding(&text);
    assert_eq!(lost(&out), 0);
    assert_same_as_sim(dir.path(), &cfg, 10, &out);
}

/// A vCPU the host did not run this long (µs) makes a realtime stop true: the
/// smallest limit of the plant's deadline detectors is the drive's 20 ms.
const HOST_STALL_US: u64 = 15_000;

/// A realtime run of `cfg` beside a busy loop per core, up to three times. The
/// supervisor's detectors (progress, the logger's lag) and the record (nothing
/// lost) are judged in every attempt. The plant's own deadline detectors (hold,
/// watchdog, a drive's losses) must stay silent too, unless a probe thread on
/// each core saw the host leave a vCPU unrun for more than [`HOST_STALL_US`]
/// during that attempt: then the stop was true (no command for 50 ms), the
/// attempt is void and said so. On this VM the host sometimes deschedules one
/// vCPU for 50–100 ms: the code before issue #14 safe-stopped 2 of 3 such runs
/// in the same hour. A stop without such a stall fails the test; three void
/// attempts skip it, saying so.
fn realtime_beside_load(cfg: &Path, dir: &Path, iterations: u32) {
    for attempt in 1..=3 {
        let (code, text, out, stall_us) = {
            let _load = Load::per_core();
            let probe = Probe::start();
            let (mut sup, out) = start_run(dir, cfg, true, iterations);
            let code = sup.wait();
            (code, sup.text(), out, probe.stop())
        };
        for word in ["hung", "fell behind", "samples lost"] {
            assert!(!text.contains(word), "{word:?} on a healthy cell:\n{text}");
        }
        if lost_in(&out) != 0 {
            panic!("samples lost:\n{text}");
        }
        if code == Some(0) {
            assert_no_finding(&text);
            assert_eq!(latency(&out)["safe_stops"], 0);
            return;
        }
        let error = text
            .lines()
            .find(|l| l.starts_with("deltacell: error: plant (pid "))
            .unwrap_or_else(|| panic!("stopped, and not by the plant's deadline:\n{text}"));
        assert!(
            stall_us > HOST_STALL_US,
            "a deadline detector fired on a healthy cell (the longest vCPU stall seen was {stall_us} µs): {error}"
        );
        eprintln!("attempt {attempt} void: the host left a vCPU unrun for {stall_us} µs: {error}");
        let _ = std::fs::remove_dir_all(&out);
    }
    eprintln!(
        "SKIPPED: the host stalled a vCPU past the deadline detectors in three attempts in a row"
    );
}

/// Samples lost by sequence number (0 if the run left no `latency.json`).
fn lost_in(out: &Path) -> u64 {
    if out.join("latency.json").exists() {
        lost(out)
    } else {
        0
    }
}

#[test]
fn the_shipped_realtime_cell_beside_a_busy_loop_per_core_meets_every_deadline_detector() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = shipped_config("case1-realtime.toml", dir.path(), &unique("busy_rt"), "");
    // Command deadline (hold_cycles), watchdog, overrun policy, progress, the
    // logger's lag: none stops the run.
    realtime_beside_load(&cfg, dir.path(), 5);
}

#[test]
fn the_shipped_udp_bridge_in_realtime_beside_a_busy_loop_per_core_loses_no_drive() {
    let _turn = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let cfg = udp_config(dir.path(), &unique("busy_udp"), port, Some((port, &[])), "");
    // The drive's loss detector (answers lost in a row), beside the others.
    realtime_beside_load(&cfg, dir.path(), 3);
}

/// The shipped realtime cell with a small logger buffer (256 cycles: 3/4 of it
/// is 192 ms at 1 kHz) and the logger stopped for 300 ms: shorter than the
/// 500 ms progress bound, longer than the buffer.
fn stop_the_logger(policy: &str) -> (Option<i32>, String, std::path::PathBuf, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = shipped_config(
        "case1-realtime.toml",
        dir.path(),
        &unique(&format!("lag_{policy}")),
        &format!("[timing]\nlogger_buffer = 256\non_logger_lag = \"{policy}\"\n"),
    );
    let (mut sup, out) = start_run(dir.path(), &cfg, true, 3);
    let logger = sup.pid_of("logger");
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(logger as i32), Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    kill(Pid::from_raw(logger as i32), Signal::SIGCONT).unwrap();
    let code = sup.wait();
    (code, sup.text(), out, dir)
}

#[test]
fn a_logger_fallen_behind_its_buffer_is_named_and_safe_stops_the_cell_if_so_configured() {
    let _turn = one_at_a_time();
    let (code, text, out, _dir) = stop_the_logger("safe_stop");
    assert_eq!(code, Some(1), "{text}");
    let error = text
        .lines()
        .find(|l| l.starts_with("deltacell: error: "))
        .unwrap_or_else(|| panic!("no error line: {text}"));
    assert!(
        error.contains("logger fell behind by ") && error.contains("cycles, buffer 256"),
        "{error}"
    );
    assert!(!text.contains("hung"), "a lag is not a hang: {text}");
    // The logger was alive: it closed its files (the first iteration at least).
    assert!(common::cell::iterations_done(&out) >= 1);
}

#[test]
fn a_logger_fallen_behind_its_buffer_goes_on_with_the_lost_samples_counted_and_marked() {
    let _turn = one_at_a_time();
    let (code, text, out, _dir) = stop_the_logger("continue");
    assert!(text.contains("logger fell behind by "), "{text}");
    assert!(!text.contains("hung"), "a lag is not a hang: {text}");
    // The run went on to its end; the loss makes the exit 1 and is counted.
    assert_eq!(code, Some(1), "{text}");
    assert!(text.contains("samples lost"), "{text}");
    assert!(lost(&out) > 0);
    let s = common::summary(&out);
    let its = s["controllers"][0]["iterations"].as_array().unwrap();
    // Every iteration is there; the one the logger lost samples of has fewer.
    let ks: Vec<u64> = its.iter().map(|i| i["k"].as_u64().unwrap()).collect();
    assert_eq!(ks, [1, 2, 3], "{s}");
    assert!(
        its.iter().any(|i| i["samples"].as_u64().unwrap() < 800),
        "no iteration marked short: {s}"
    );
}
