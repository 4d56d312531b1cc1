//! The plant contract, checked for every plant the cell can run with: the simulated
//! Delta, the ideal stand-in, the UDP bridge with its drive emulator (`udp_bridge`), and any other plant command given in
//! `DELTACELL_PLANT_COMMAND` (words separated by spaces; the supervisor appends
//! `--config <file>`). This is how a hardware bridge proves it fits:
//!
//! ```sh
//! DELTACELL_PLANT_COMMAND="/usr/local/bin/my-delta-bridge --sim" cargo test --test plant_conformance external -- --ignored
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

/// One plant under test: its label and the TOML that makes the cell use it.
struct Plant {
    label: &'static str,
    tables: String,
}

fn quoted(words: &[String]) -> String {
    format!(
        "[{}]",
        words
            .iter()
            .map(|w| format!("{w:?}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

fn plant_command(words: &[String]) -> String {
    format!("\n[process.plant]\ncommand = {}\n", quoted(words))
}

impl Plant {
    fn sim() -> Self {
        Self {
            label: "sim",
            tables: String::new(),
        }
    }

    fn ideal() -> Self {
        let exe = exe().display().to_string();
        Self {
            label: "ideal",
            tables: plant_command(&[exe, "plant".into(), "--flavour".into(), "ideal".into()]),
        }
    }

    /// The reference UDP bridge, with its drive emulator started by the cell (an
    /// auxiliary process) on a port of its own: the whole contract through a wire.
    fn udp_bridge() -> Self {
        let addr = format!("127.0.0.1:{}", common::udp::free_port());
        let exe = exe().display().to_string();
        let mut tables = plant_command(&[
            exe.clone(),
            "bridge-udp".into(),
            "--drive".into(),
            addr.clone(),
        ]);
        tables.push_str(&format!(
            "\n[auxiliary.drive]\ncommand = {}\n",
            quoted(&[
                exe,
                "drive-emulator".into(),
                "--listen".into(),
                addr,
                // As shipped (configs/case1-udp.toml): a SCHED_OTHER drive would
                // be starved on a loaded machine, and its silence is "drive lost".
                "--cpu".into(),
                "1".into(),
                "--priority".into(),
                "81".into(),
            ])
        ));
        Self {
            label: "udp_bridge",
            tables,
        }
    }

    fn external() -> Self {
        let cmd = std::env::var("DELTACELL_PLANT_COMMAND")
            .expect("set DELTACELL_PLANT_COMMAND to the plant's command line");
        let words: Vec<String> = cmd.split_whitespace().map(str::to_string).collect();
        assert!(!words.is_empty(), "DELTACELL_PLANT_COMMAND is empty");
        Self {
            label: "external",
            tables: plant_command(&words),
        }
    }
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

fn runs_the_cycle_and_accounts_for_every_sample(plant: &Plant) {
    let label = plant.label;
    {
        let dir = tempfile::tempdir().unwrap();
        let (r, out) = run_cell(
            dir.path(),
            &unique(&format!("ok_{label}")),
            &plant.tables,
            &["--iterations", "2"],
        );
        assert!(r.status.success(), "{label}: {}", stderr(&r));
        let s = summary(&out);
        assert_eq!(s["controllers"].as_array().unwrap().len(), 3, "{label}");
        let l = common::latency(&out);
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

fn refuses(plant: &Plant, fault: &str, needle: &str) {
    let label = plant.label;
    {
        let dir = tempfile::tempdir().unwrap();
        let extra = format!(
            "{}\n[process.controller]\ncommand = [{:?}, \"controller\", \"--inject\", \"{fault}\"]\n",
            plant.tables,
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

fn stops_by_itself_when_commands_stop_coming(plant: &Plant) {
    let label = plant.label;
    {
        let dir = tempfile::tempdir().unwrap();
        // The supervisor would call a silent controller hung only after 5 s: the
        // plant's own deadline (50 misses held, then safe stop; lenient enough for a
        // loaded CI machine) must act first.
        let extra = format!(
            "{}\n[timing]\nprogress_timeout_realtime_ms = 5000.0\nhold_cycles = 50\ncommand_deadline_us = 900.0\n",
            plant.tables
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

/// The contract, one test per behaviour, for each plant (test names carry the
/// plant's: `udp_bridge::refuses_a_non_finite_command`).
macro_rules! conformance {
    ($($(#[$attr:meta])* $name:ident,)*) => {$(
        mod $name {
            use super::*;

            #[test]
            $(#[$attr])*
            fn runs_the_cycle_and_accounts_for_every_sample() {
                super::runs_the_cycle_and_accounts_for_every_sample(&Plant::$name());
            }

            #[test]
            $(#[$attr])*
            fn refuses_a_non_finite_command() {
                refuses(&Plant::$name(), "nan@1000", "non-finite torque command");
            }

            #[test]
            $(#[$attr])*
            fn refuses_a_command_beyond_the_limit() {
                refuses(&Plant::$name(), "overlimit@1000", "beyond the command limit");
            }

            #[test]
            $(#[$attr])*
            fn stops_by_itself_when_commands_stop_coming() {
                super::stops_by_itself_when_commands_stop_coming(&Plant::$name());
            }
        }
    )*};
}

conformance! {
    sim,
    ideal,
    udp_bridge,
    #[ignore = "set DELTACELL_PLANT_COMMAND and run with --ignored"]
    external,
}
