//! Every class of bad input: a one-line message naming the file and the key, exit
//! code 2, no panic, nothing written.

mod common;

use std::path::Path;

use common::{config, run, stderr};

/// Case 1 with `edit` applied, written to `dir/name.toml`.
fn broken(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> String {
    let base = std::fs::read_to_string(config("case1.toml")).unwrap();
    let text = edit(base);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

/// Runs `sim` and `gains` on the file and checks the refusal.
fn refused(dir: &Path, file: &str, extra: &[&str], key: &str) {
    let out = dir.join("out");
    for cmd in ["sim", "gains"] {
        let mut args = vec![cmd, file];
        if cmd == "sim" {
            args.extend(["--out", out.to_str().unwrap()]);
            args.extend(extra);
        }
        let o = run(dir, &args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{cmd} {file}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(err.contains(key), "message must name `{key}`: {err}");
        assert!(
            o.stdout.is_empty(),
            "nothing on stdout: {}",
            String::from_utf8_lossy(&o.stdout)
        );
        assert!(!out.exists(), "no partial output");
    }
}

#[test]
fn unknown_key_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = broken(d.path(), "unknown", |s| {
        s.replace("forearm_m = 0.380", "forearm_m = 0.380\nforarm_mass = 1.0")
    });
    refused(d.path(), &f, &[], "robot.forarm_mass");
    refused(d.path(), &f, &[], "unknown.toml");
}

#[test]
fn wrong_type_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = broken(d.path(), "wrong_type", |s| {
        s.replace("period_s = 0.001", "period_s = \"fast\"")
    });
    refused(d.path(), &f, &[], "cell.period_s");
    let f = broken(d.path(), "wrong_gain", |s| {
        s.replace("kp = 600.0", "kp = [600.0, 600.0]")
    });
    refused(d.path(), &f, &[], "controller[0].kp");
}

#[test]
fn non_finite_values_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = broken(d.path(), "nan", |s| {
        s.replace("upper_arm_m = 0.205", "upper_arm_m = nan")
    });
    refused(d.path(), &f, &[], "robot.upper_arm_m");
    let f = broken(d.path(), "inf", |s| s.replace("mu = 0.05", "mu = inf"));
    refused(d.path(), &f, &[], "controller[0].mu");
}

#[test]
fn out_of_range_values_are_refused() {
    let d = tempfile::tempdir().unwrap();
    for (name, from, to, key) in [
        (
            "fraction",
            "fraction = 0.1",
            "fraction = 1.5",
            "model_error.fraction",
        ),
        (
            "negative_mass",
            "elbow_mass_kg = 0.015",
            "elbow_mass_kg = -0.015",
            "robot.elbow_mass_kg",
        ),
        (
            "zero_period",
            "period_s = 0.001",
            "period_s = 0.0",
            "cell.period_s",
        ),
        (
            "no_iterations",
            "iterations = 90",
            "iterations = 0",
            "cell.iterations",
        ),
        (
            "limit",
            "torque_limit_nm = 50.0",
            "torque_limit_nm = -1.0",
            "robot.torque_limit_nm",
        ),
        ("gain", "kd = 0.18", "kd = -0.18", "controller[1].kd"),
        (
            "wrong_kind_gain",
            "ki = 2.0",
            "ki = 2.0\nlambda = 1.0",
            "controller[1].lambda",
        ),
        (
            "kind",
            "kind = \"pid\"",
            "kind = \"pi\"",
            "controller[1].kind",
        ),
        (
            "spin_margin",
            "spin_margin_us = 100.0",
            "spin_margin_us = 1000.0",
            "timing.spin_margin_us",
        ),
        (
            "command_deadline",
            "command_deadline_us = 500.0",
            "command_deadline_us = 1500.0",
            "timing.command_deadline_us",
        ),
        (
            "watchdog",
            "watchdog_ms = 100.0",
            "watchdog_ms = 0.5",
            "timing.watchdog_ms",
        ),
        (
            "on_overrun",
            "on_overrun = \"skip\"",
            "on_overrun = \"pause\"",
            "timing.on_overrun",
        ),
        (
            "overrun_limit",
            "overrun_limit_ms = 10.0",
            "overrun_limit_ms = -1.0",
            "timing.overrun_limit_ms",
        ),
        (
            "margin_without_time_trigger",
            "wait = \"event\"                 # off the critical path: runs setpoint_lead cycles ahead",
            "wait = \"event\"\nspin_margin_us = 50.0",
            "process.trajectory.spin_margin_us",
        ),
        (
            "keep_awake_unpinned",
            "[process.trajectory]\ncpu = 0\n",
            "[process.trajectory]\nkeep_awake = true\n",
            "process.trajectory.keep_awake",
        ),
        (
            "keep_awake_word",
            "[process.plant]\ncpu = 1\nkeep_awake = \"auto\"",
            "[process.plant]\ncpu = 1\nkeep_awake = \"always\"",
            "process.plant.keep_awake",
        ),
        (
            "time_triggered_trajectory",
            "wait = \"event\"                 # off the critical path: runs setpoint_lead cycles ahead",
            "wait = \"time_triggered\"",
            "process.trajectory.wait",
        ),
    ] {
        let f = broken(d.path(), name, |s| {
            assert!(s.contains(from), "{from}");
            s.replacen(from, to, 1)
        });
        refused(d.path(), &f, &[], key);
    }
}

#[test]
fn two_busy_loops_on_one_core_are_refused() {
    let d = tempfile::tempdir().unwrap();
    // The shipped plant keeps its cpu 1 awake ("auto"); the controller shares it.
    let f = broken(d.path(), "awake_twice", |s| {
        assert!(s.contains("[process.plant]\ncpu = 1\nkeep_awake = \"auto\""));
        s.replacen(
            "[process.controller]\ncpu = 1\n",
            "[process.controller]\ncpu = 1\nkeep_awake = true\n",
            1,
        )
    });
    refused(d.path(), &f, &[], "process.controller.keep_awake");
}

#[test]
fn unreachable_or_singular_path_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = broken(d.path(), "unreachable", |s| {
        s.replace("end_m = [0.15, 0.0, -0.37]", "end_m = [0.15, 0.0, -0.95]")
    });
    refused(d.path(), &f, &[], "trajectory");
    // The paper's printed lengths: upper arm 0.380 m, forearm 0.205 m.
    let f = broken(d.path(), "singular", |s| {
        s.replace("upper_arm_m = 0.205", "upper_arm_m = 0.380")
            .replace("forearm_m = 0.380", "forearm_m = 0.205")
    });
    refused(d.path(), &f, &[], "cond(J)");
}

#[test]
fn empty_controller_list_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = broken(d.path(), "none", |s| {
        s.split("[[controller]]").next().unwrap().to_string() + "[theorem]\n"
    });
    refused(d.path(), &f, &[], "controller");
    std::fs::write(d.path().join("empty.toml"), "controller = []\n").unwrap();
    refused(
        d.path(),
        d.path().join("empty.toml").to_str().unwrap(),
        &[],
        "`controller`",
    );
}

#[test]
fn broken_toml_and_missing_file_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let f = broken(d.path(), "syntax", |s| s.replace("[robot]", "[robot"));
    // The line of `[robot]` in case1.toml (1-based).
    let base = std::fs::read_to_string(config("case1.toml")).unwrap();
    let line = base.lines().position(|l| l == "[robot]").unwrap() + 1;
    refused(d.path(), &f, &[], &format!("line {line}"));
    refused(
        d.path(),
        d.path().join("missing.toml").to_str().unwrap(),
        &[],
        "missing.toml",
    );
}

#[test]
fn bad_flags_are_refused() {
    let d = tempfile::tempdir().unwrap();
    let cfg = config("case1.toml");
    let out = d.path().join("out");
    for (flags, needle) in [
        (vec!["--controller", "lqr"], "--controller lqr"),
        (vec!["--iterations", "0"], "--iterations 0"),
        (vec!["--seed", "minus-one"], "--seed"),
    ] {
        let mut args = vec!["sim", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()];
        args.extend(flags);
        let o = run(d.path(), &args);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{}", stderr(&o));
        assert!(!out.exists());
    }
}

#[test]
fn bad_auxiliary_processes_are_refused() {
    let d = tempfile::tempdir().unwrap();
    for (name, table, key) in [
        (
            "aux_empty_command",
            "[auxiliary.emu]\ncommand = []\n",
            "`auxiliary.emu.command`",
        ),
        (
            "aux_empty_program",
            "[auxiliary.emu]\ncommand = [\"\", \"--listen\"]\n",
            "`auxiliary.emu.command`",
        ),
        (
            "aux_role_name",
            "[auxiliary.plant]\ncommand = [\"deltacell\", \"plant\"]\n",
            "`auxiliary.plant`",
        ),
        (
            "aux_bad_name",
            "[auxiliary.Drive]\ncommand = [\"sleep\", \"10\"]\n",
            "`auxiliary.Drive`",
        ),
        (
            "aux_bad_name_char",
            "[auxiliary.\"drive emu\"]\ncommand = [\"sleep\", \"10\"]\n",
            "`auxiliary.drive emu`",
        ),
        (
            "aux_unknown_key",
            "[auxiliary.emu]\ncommand = [\"sleep\", \"10\"]\ncwd = \"/tmp\"\n",
            "auxiliary.emu.cwd",
        ),
        ("aux_no_command", "[auxiliary.emu]\n", "auxiliary.emu"),
    ] {
        let f = broken(d.path(), name, |s| s + "\n" + table);
        refused(d.path(), &f, &[], key);
    }
}

#[test]
fn bad_ipc_dir_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let long = "/x".repeat(100);
    for (name, value) in [
        ("ipc_relative", "runs/ipc"),
        ("ipc_empty", ""),
        ("ipc_long", long.as_str()),
        ("ipc_star", "/tmp/ipc*"),
    ] {
        let f = broken(d.path(), name, |s| {
            s.replace(
                "period_s = 0.001",
                &format!("ipc_dir = \"{value}\"\nperiod_s = 0.001"),
            )
        });
        refused(d.path(), &f, &[], "cell.ipc_dir");
        // `run` refuses it before anything starts.
        let out = d.path().join("out");
        let o = run(d.path(), &["run", &f, "--out", out.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains("`cell.ipc_dir`"), "{}", stderr(&o));
        assert_eq!(stderr(&o).trim_end().lines().count(), 1, "{}", stderr(&o));
        assert!(!out.exists());
    }
}

#[test]
fn bad_fleet_settings_are_refused() {
    let d = tempfile::tempdir().unwrap();
    std::fs::write(d.path().join("users.txt"), "alice:pw\n").unwrap();
    for (name, fleet, key) in [
        ("fleet_site", "site = \"line/1\"", "fleet.site"),
        (
            "fleet_connect",
            "connect = [\"udp/10.0.0.1:7447\"]",
            "fleet.connect[0]",
        ),
        (
            "fleet_listen",
            "listen = [\"tcp/nohost\"]",
            "fleet.listen[0]",
        ),
        ("fleet_lease", "lease_ms = 5.0", "fleet.lease_ms"),
        (
            "fleet_stop_no_users",
            "remote_stop = true\ncontrol = [\"tcp/127.0.0.1:7448\"]",
            "fleet.remote_stop",
        ),
        (
            "fleet_stop_no_control",
            "remote_stop = true\nusers_file = \"users.txt\"",
            "fleet.remote_stop",
        ),
        (
            "fleet_control_no_stop",
            "control = [\"tcp/127.0.0.1:7448\"]",
            "fleet.control",
        ),
        (
            "fleet_users_missing",
            "remote_stop = true\ncontrol = [\"tcp/127.0.0.1:7448\"]\nusers_file = \"nope.txt\"",
            "fleet.users_file",
        ),
        (
            "fleet_user_no_password",
            "user = \"cell\"",
            "fleet.password_file",
        ),
        ("fleet_unknown", "sight = \"l\"", "sight"),
    ] {
        let f = broken(d.path(), name, |s| format!("{s}\n[fleet]\n{fleet}\n"));
        refused(d.path(), &f, &[], key);
    }
    // And `run --fleet` with something that is not an endpoint, before anything
    // starts.
    let cfg = config("case1.toml");
    let out = d.path().join("out");
    let o = run(
        d.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--fleet",
            "localhost:7447",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("--fleet \"localhost:7447\""),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());
}
