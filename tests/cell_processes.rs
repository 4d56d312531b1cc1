//! The cell as separate processes, end to end: `deltacell run` against `deltacell
//! sim` bit for bit, realtime timing reports, and every fault on purpose (kill -9 of
//! each role, a hung role, the supervisor killed, SIGINT, a NaN or over-limit
//! command, two cells at once, another plant, roles started by hand). The plant
//! contract itself is checked for every plant in `plant_conformance.rs`.
//!
//! Each test runs its own cell (own name, so own iceoryx2 prefix `dc<uid>_<name>_`) and
//! generous heartbeat timeouts, so tests can run in parallel on a loaded machine.

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::cell::{
    Supervisor, assert_all_gone, assert_cell_runs_again, cell_config, events, fault_and_end,
    iterations_done, shm_files_of, start_long_run, start_run, unique, wait_first_iteration,
};
use common::{assert_same_as_sim, exe, latency, run, run_config, stderr, summary};
use deltacell_supervisor::{CauseKind, Progress};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

#[test]
fn lockstep_run_is_bit_identical_to_sim() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("bits"), "");
    let (r, ro) = run_config(dir.path(), "run", &cfg, 3, "run");
    assert!(r.status.success(), "{}", stderr(&r));
    // Nothing of the cell is left in shared memory.
    let left = shm_files_of(cfg.file_stem().unwrap().to_str().unwrap());
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    assert_same_as_sim(dir.path(), &cfg, 3, &ro);
    // latency.json: every cycle timed, nothing lost.
    let l = latency(&ro);
    let runs = l["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3);
    for r in runs {
        assert_eq!(r["cycles_recorded"], 3 * 800);
        for key in ["round_trip", "controller_compute", "setpoint_lead"] {
            assert_eq!(r[key]["count"], 3 * 800, "{key}");
            let p = |k: &str| r[key][k].as_u64().unwrap();
            assert!(
                p("p50_ns") <= p("p99_ns")
                    && p("p99_ns") <= p("p999_ns")
                    && p("p999_ns") <= p("max_ns")
            );
        }
        assert!(r["period_jitter"].is_null(), "no clock in lockstep");
        for topic in ["state", "setpoint", "command", "applied", "unjoined_cycles"] {
            assert_eq!(r["samples_lost"][topic], 0, "{topic}");
        }
    }
    for role in ["plant", "controller", "trajectory"] {
        assert!(l["granted"][role]["pid"].as_u64().is_some(), "{role}");
    }
}

/// `--events`: every line a typed event, in time order: each role started and
/// ready, every iteration, the run's health, and `stopped` last with exit 0.
#[test]
fn a_healthy_run_s_events_are_typed_in_order_and_end_with_stopped() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("events"), "");
    let (mut sup, _out) = start_run(dir.path(), &cfg, false, 2);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    let ev = events(dir.path());
    assert!(ev.windows(2).all(|w| w[0].time_ns <= w[1].time_ns));
    let count = |f: fn(&Progress) -> bool| ev.iter().filter(|e| f(&e.event)).count();
    assert_eq!(
        count(|e| matches!(
            e,
            Progress::Started {
                auxiliary: false,
                ..
            }
        )),
        4
    );
    assert_eq!(count(|e| matches!(e, Progress::Ready { .. })), 4);
    let ks: Vec<u32> = ev
        .iter()
        .filter_map(|e| match &e.event {
            Progress::Iteration { k, of: 2, .. } => Some(*k),
            _ => None,
        })
        .collect();
    assert_eq!(ks, [1, 2]);
    assert_eq!(count(|e| matches!(e, Progress::RunHealth { .. })), 1);
    assert_eq!(count(|e| matches!(e, Progress::Fault { .. })), 0);
    assert!(
        matches!(&ev.last().unwrap().event, Progress::Stopped { outcome, exit_code: 0, .. } if outcome == "completed"),
        "{ev:?}"
    );
    // The terminal said the same things in words.
    let text = sup.text();
    assert!(text.contains("deltacell: plant ready: pid "), "{text}");
}

fn kill_role_mid_run(role: &str) {
    let dir = tempfile::tempdir().unwrap();
    let name = unique(&format!("kill_{role}"));
    let cfg = cell_config(dir.path(), &name, "");
    let (mut sup, out) = start_long_run(dir.path(), &cfg);
    let pids = sup.pids();
    let victim = sup.pid_of(role);
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(victim as i32), Signal::SIGKILL).unwrap();
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let text = sup.text();
    assert!(
        text.contains(&format!(
            "{role} (pid {victim}) was killed by signal 9 (SIGKILL)"
        )),
        "{text}"
    );
    assert_all_gone(&pids);
    // The events say it as data: who, what, and how the session ended.
    let (root, end) = fault_and_end(dir.path());
    assert_eq!((root.who.as_str(), root.kind), (role, CauseKind::Died));
    assert_eq!(end, ("fault".to_string(), 1));
    // Everything up to the fault is on disk.
    let done = iterations_done(&out);
    assert!((1..60).contains(&done), "{done} iterations");
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + done);
    if role != "logger" {
        assert!(
            summary(&out)["controllers"][0]["failure"]
                .as_str()
                .unwrap()
                .contains(role)
        );
    }
    // The same cell starts cleanly again.
    assert_cell_runs_again(dir.path(), &cfg);
}

#[test]
fn killing_the_plant_mid_run_stops_the_cell_and_names_it() {
    kill_role_mid_run("plant");
}

#[test]
fn killing_the_controller_mid_run_stops_the_cell_and_names_it() {
    kill_role_mid_run("controller");
}

#[test]
fn killing_the_trajectory_mid_run_stops_the_cell_and_names_it() {
    kill_role_mid_run("trajectory");
}

#[test]
fn killing_the_logger_mid_run_stops_the_cell_and_names_it() {
    kill_role_mid_run("logger");
}

#[test]
fn a_hung_role_is_detected_by_its_missing_progress() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("hang"), "");
    let (mut sup, out) = start_long_run(dir.path(), &cfg);
    let pids = sup.pids();
    let victim = sup.pid_of("controller");
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(victim as i32), Signal::SIGSTOP).unwrap();
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    assert!(
        sup.text()
            .contains(&format!("controller (pid {victim}) hung: no progress for ")),
        "{}",
        sup.text()
    );
    assert_all_gone(&pids);
    assert!(iterations_done(&out) >= 1);
}

#[test]
fn killing_the_supervisor_stops_every_role() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("orphans"), "");
    let (mut sup, out) = start_long_run(dir.path(), &cfg);
    let pids = sup.pids();
    wait_first_iteration(&out, &mut sup);
    sup.child.kill().unwrap();
    let _ = sup.wait();
    assert_all_gone(&pids);
    // And the cell can run again.
    assert_cell_runs_again(dir.path(), &cfg);
}

#[test]
fn sigint_stops_in_order_and_keeps_the_completed_iterations() {
    for signal in [Signal::SIGINT, Signal::SIGTERM] {
        let dir = tempfile::tempdir().unwrap();
        let cfg = cell_config(dir.path(), &unique(&format!("int{}", signal as i32)), "");
        let (mut sup, out) = start_long_run(dir.path(), &cfg);
        let pids = sup.pids();
        wait_first_iteration(&out, &mut sup);
        kill(Pid::from_raw(sup.child.id() as i32), signal).unwrap();
        assert_eq!(sup.wait(), Some(0), "{signal}: {}", sup.text());
        assert!(sup.text().contains("interrupted"), "{}", sup.text());
        assert_all_gone(&pids);
        let done = iterations_done(&out);
        assert!((1..60).contains(&done));
        // The files agree with each other: one CSV row per completed iteration.
        let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
        assert_eq!(csv.lines().count(), 1 + done);
    }
}

#[test]
fn two_cells_at_once_do_not_see_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let a = cell_config(dir.path(), &unique("cell_a"), "");
    let b = cell_config(dir.path(), &unique("cell_b"), "[cell]\nseed = 2\n");
    let outs = [dir.path().join("ra"), dir.path().join("rb")];
    let mut sups: Vec<Supervisor> = [&a, &b]
        .iter()
        .zip(&outs)
        .map(|(cfg, out)| {
            Supervisor::start(
                dir.path(),
                &[
                    "run",
                    cfg.to_str().unwrap(),
                    "--iterations",
                    "3",
                    "--out",
                    out.to_str().unwrap(),
                ],
            )
        })
        .collect();
    for s in &mut sups {
        assert_eq!(s.wait(), Some(0), "{}", s.text());
    }
    for (cfg, out) in [(&a, &outs[0]), (&b, &outs[1])] {
        let so = dir.path().join(format!(
            "sim_{}",
            out.file_name().unwrap().to_str().unwrap()
        ));
        let s = run(
            dir.path(),
            &[
                "sim",
                cfg.to_str().unwrap(),
                "--iterations",
                "3",
                "--out",
                so.to_str().unwrap(),
            ],
        );
        assert!(s.status.success());
        assert!(
            std::fs::read(out.join("trace.csv")).unwrap()
                == std::fs::read(so.join("trace.csv")).unwrap(),
            "{}",
            out.display()
        );
    }
    assert!(
        std::fs::read(outs[0].join("trace.csv")).unwrap()
            != std::fs::read(outs[1].join("trace.csv")).unwrap()
    );
}

#[test]
fn the_supervisor_runs_another_plant_from_the_config_alone() {
    let dir = tempfile::tempdir().unwrap();
    let extra = format!(
        "\n[process.plant]\ncommand = [\"{}\", \"plant\", \"--flavour\", \"ideal\"]\n",
        exe().display()
    );
    let cfg = cell_config(dir.path(), &unique("swap"), &extra);
    let out = dir.path().join("out");
    let r = run(
        dir.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--iterations",
            "2",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(r.status.success(), "{}", stderr(&r));
    // The ideal plant tracks exactly: errors are rounding, where the simulated robot
    // is off by millimetres.
    let s = summary(&out);
    for c in s["controllers"].as_array().unwrap() {
        for it in c["iterations"].as_array().unwrap() {
            for axis in ["x", "y", "z"] {
                assert!(
                    it["rmse_mm"][axis].as_f64().unwrap() < 1e-9,
                    "{}: {it}",
                    c["name"]
                );
            }
        }
    }
    // Every traced sample: the measured joints are exactly the reference.
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let rows: Vec<&str> = trace.lines().skip(1).collect();
    assert_eq!(rows.len(), 3 * 2 * 800);
    for r in rows {
        let f: Vec<&str> = r.split(',').collect();
        assert_eq!(f[4..7], f[7..10], "{r}");
    }
}

#[test]
fn roles_started_by_hand_find_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("hand"), "");
    let c = cfg.to_str().unwrap();
    let out = dir.path().join("out");
    let mut roles: Vec<Child> = ["logger", "plant", "trajectory", "controller"]
        .iter()
        .map(|role| {
            let mut cmd = Command::new(exe());
            cmd.args([role, "--config", c])
                .current_dir(dir.path())
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .env_remove("DELTACELL_KEEP_AWAKE");
            if *role == "logger" {
                cmd.args(["--out", out.to_str().unwrap()]);
            }
            // As a supervisor that saw the host's CPU quota would tell it.
            if *role == "plant" {
                cmd.env("DELTACELL_KEEP_AWAKE", "quota");
            }
            cmd.spawn().unwrap()
        })
        .collect();
    let r = run(
        dir.path(),
        &[
            "run",
            c,
            "--attach",
            "--controller",
            "mbilc",
            "--iterations",
            "2",
        ],
    );
    assert!(r.status.success(), "{}", stderr(&r));
    // case1.toml asks keep_awake = "auto" of the plant and the logger: the plant
    // was told of a quota and kept its core asleep; the logger, told nothing (no
    // supervisor started it), did not probe the host on its own.
    let l = latency(&out);
    let awake = |role: &str| l["granted"][role]["awake_cpu"].clone();
    assert_eq!(awake("plant"), "auto: the host's CPU quota", "{l}");
    assert_eq!(awake("logger"), "auto: no host probe", "{l}");
    assert_eq!(awake("controller"), "not requested", "{l}");
    // They exit when the supervisor shuts the cell down.
    let start = Instant::now();
    for role in &mut roles {
        loop {
            if let Some(status) = role.try_wait().unwrap() {
                assert!(status.success());
                break;
            }
            if start.elapsed() > Duration::from_secs(30) {
                let _ = role.kill();
                panic!("a role started by hand did not exit");
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    // Whoever went last (the supervisor or a hand-started role), once every node is
    // gone the cell's last iceoryx2 file can go, and then nothing of it remains.
    let name = cfg.file_stem().unwrap().to_str().unwrap().to_string();
    deltacell_msgs::Cell::new(&name, 16)
        .remove_leftovers()
        .unwrap();
    assert!(shm_files_of(&name).is_empty(), "{:?}", shm_files_of(&name));
    let so = dir.path().join("sim");
    assert!(
        run(
            dir.path(),
            &[
                "sim",
                c,
                "--controller",
                "mbilc",
                "--iterations",
                "2",
                "--out",
                so.to_str().unwrap()
            ]
        )
        .status
        .success()
    );
    assert!(
        std::fs::read(out.join("trace.csv")).unwrap()
            == std::fs::read(so.join("trace.csv")).unwrap()
    );
}

#[test]
fn a_bad_config_starts_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(
        dir.path(),
        &unique("bad"),
        "\n[process.plant]\npriority = 150\n",
    );
    let out = dir.path().join("out");
    let r = run(
        dir.path(),
        &["run", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()],
    );
    assert_eq!(r.status.code(), Some(2), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("process.plant.priority"),
        "{}",
        stderr(&r)
    );
    assert!(!stderr(&r).contains("started"));
    assert!(!out.exists());
}
