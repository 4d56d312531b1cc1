//! The plant contract, checked for every plant the cell can run with: the simulated
//! Delta, the ideal stand-in, and any other plant command given in
//! `DELTACELL_PLANT_COMMAND` (words separated by spaces; the supervisor appends
//! `--config <file>`). This is how a hardware bridge proves it fits:
//!
//! ```sh
//! DELTACELL_PLANT_COMMAND="/usr/local/bin/my-delta-bridge --sim" cargo test --test plant_conformance
//! ```
//!
//! A plant must: run the cycle with every sample accounted for; refuse a non-finite
//! command and one beyond the command limit (safe stop, reported, nothing integrated
//! after it); and go to safe stop by itself when commands stop coming in realtime.

mod common;

use std::path::Path;

use common::cell::{Supervisor, cell_config, iterations_done, unique, wait_first_iteration};
use common::{exe, run, stderr, summary};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// (label, `[process.plant] command` TOML value or none for the default plant).
fn plants() -> Vec<(String, Option<String>)> {
    let quoted = |words: &[String]| {
        format!(
            "[{}]",
            words
                .iter()
                .map(|w| format!("{w:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let exe = exe().display().to_string();
    let mut out = vec![
        ("sim".to_string(), None),
        (
            "ideal".to_string(),
            Some(quoted(&[
                exe,
                "plant".into(),
                "--flavour".into(),
                "ideal".into(),
            ])),
        ),
    ];
    if let Ok(cmd) = std::env::var("DELTACELL_PLANT_COMMAND") {
        let words: Vec<String> = cmd.split_whitespace().map(str::to_string).collect();
        if !words.is_empty() {
            out.push(("external".to_string(), Some(quoted(&words))));
        }
    }
    out
}

fn plant_table(command: &Option<String>) -> String {
    command.as_ref().map_or(String::new(), |c| {
        format!("\n[process.plant]\ncommand = {c}\n")
    })
}

fn run_cell(
    dir: &Path,
    name: &str,
    extra: &str,
    args: &[&str],
) -> (std::process::Output, std::path::PathBuf) {
    let cfg = cell_config(dir, name, extra);
    let out = dir.join("out");
    let mut all = vec!["run", cfg.to_str().unwrap()];
    all.extend_from_slice(args);
    all.extend(["--out", out.to_str().unwrap()]);
    (run(dir, &all), out)
}

#[test]
fn every_plant_runs_the_cycle_and_every_sample_is_accounted_for() {
    for (label, command) in plants() {
        let dir = tempfile::tempdir().unwrap();
        let (r, out) = run_cell(
            dir.path(),
            &unique(&format!("ok_{label}")),
            &plant_table(&command),
            &["--iterations", "2"],
        );
        assert!(r.status.success(), "{label}: {}", stderr(&r));
        let s = summary(&out);
        assert_eq!(s["controllers"].as_array().unwrap().len(), 3, "{label}");
        let l: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("latency.json")).unwrap())
                .unwrap();
        for run in l["runs"].as_array().unwrap() {
            assert_eq!(run["cycles_recorded"], run["cycles_expected"], "{label}");
            assert_eq!(run["cycles_expected"], 2 * 800, "{label}");
            for topic in ["state", "setpoint", "command", "applied", "unjoined_cycles"] {
                assert_eq!(run["samples_lost"][topic], 0, "{label}: {topic}");
            }
        }
        assert!(
            l["granted"]["plant"]["pid"].as_u64().is_some(),
            "{label}: the plant reports its status"
        );
    }
}

fn refuses(fault: &str, needle: &str) {
    for (label, command) in plants() {
        let dir = tempfile::tempdir().unwrap();
        let extra = format!(
            "{}\n[process.controller]\ncommand = [{:?}, \"controller\", \"--inject\", \"{fault}\"]\n",
            plant_table(&command),
            exe().display().to_string()
        );
        let name = unique(&format!("{label}_{}", fault.replace('@', "_")));
        let (r, out) = run_cell(
            dir.path(),
            &name,
            &extra,
            &["--controller", "mbilc", "--iterations", "3"],
        );
        assert_eq!(r.status.code(), Some(1), "{label}: {}", stderr(&r));
        let err = stderr(&r);
        assert!(
            err.contains("plant (pid") && err.contains("safe stop"),
            "{label}: {err}"
        );
        if label != "external" {
            assert!(
                err.contains("cycle 1000") && err.contains(needle),
                "{label}: {err}"
            );
        }
        // Cycle 1000 is in iteration 2: iteration 1 is complete, nothing after it.
        assert_eq!(iterations_done(&out), 1, "{label}");
        let rows = std::fs::read_to_string(out.join("trace.csv")).unwrap();
        assert!(
            rows.lines()
                .skip(1)
                .all(|l| l.split(',').nth(1) == Some("1")),
            "{label}"
        );
    }
}

#[test]
fn every_plant_refuses_a_non_finite_command() {
    refuses("nan@1000", "non-finite torque command");
}

#[test]
fn every_plant_refuses_a_command_beyond_the_limit() {
    refuses("overlimit@1000", "beyond the command limit");
}

#[test]
fn every_plant_stops_by_itself_when_commands_stop_coming() {
    for (label, command) in plants() {
        let dir = tempfile::tempdir().unwrap();
        // The supervisor would call a silent controller hung only after 5 s: the
        // plant's own deadline (50 misses held, then safe stop; lenient enough for a
        // loaded CI machine) must act first.
        let extra = format!(
            "{}\n[timing]\nheartbeat_timeout_ms = 5000.0\nhold_cycles = 50\ncommand_deadline_us = 900.0\n",
            plant_table(&command)
        );
        let cfg = cell_config(dir.path(), &unique(&format!("silent_{label}")), &extra);
        let out = dir.path().join("out");
        let mut sup = Supervisor::start(
            dir.path(),
            &[
                "run",
                cfg.to_str().unwrap(),
                "--mode",
                "realtime",
                "--controller",
                "pid",
                "--iterations",
                "30",
                "--out",
                out.to_str().unwrap(),
            ],
        );
        let controller = sup.pid_of("controller");
        wait_first_iteration(&out, &mut sup);
        kill(Pid::from_raw(controller as i32), Signal::SIGSTOP).unwrap();
        assert_eq!(sup.wait(), Some(1), "{label}: {}", sup.text());
        let text = sup.text();
        assert!(
            text.contains("plant (pid") && text.contains("safe stop"),
            "{label}: {text}"
        );
        if label != "external" {
            assert!(text.contains("command misses in a row"), "{label}: {text}");
        }
        let _ = kill(Pid::from_raw(controller as i32), Signal::SIGKILL);
    }
}
