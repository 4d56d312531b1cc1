//! Auxiliary processes (`[auxiliary.<name>]`): started by the supervisor before the
//! roles with `--config <file>` appended, watched for exit like a role (an exit is a
//! fault naming it), stopped after the roles, and never left running, whatever way
//! `deltacell run` ends.
//!
//! Each test runs its own cell (own name, so own iceoryx2 prefix) in its own
//! scratch folder; they run one at a time, as one of them is a realtime run.

mod common;

use std::path::Path;
use std::process::Output;

use common::cell::{
    Supervisor, assert_all_gone, cell_config, start_long_run, start_run, unique,
    wait_first_iteration,
};
use common::{mbilc_args, run, stderr};
use nix::errno::Errno;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// A well-behaved auxiliary: runs until SIGTERM, then exits 0. `sh` takes the
/// appended `--config <file>` as positional arguments.
const POLITE: &str = r#"["sh", "-c", "trap 'exit 0' TERM; while :; do sleep 0.05; done", "aux"]"#;

/// One test at a time: a realtime run shares the machine with nobody in this file.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Every `started <name> (pid N)` of a supervisor's stderr, in order.
fn started(text: &str) -> Vec<(String, u32)> {
    text.lines()
        .filter_map(|l| {
            let rest = &l[l.find("started ")? + "started ".len()..];
            let (name, pid) = rest.split_once(" (pid ")?;
            Some((name.to_string(), pid.split(')').next()?.parse().ok()?))
        })
        .collect()
}

fn pid_in(started: &[(String, u32)], name: &str) -> u32 {
    started
        .iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("no `started {name} (pid N)` in {started:?}"))
        .1
}

/// The process is gone: reaped by the supervisor, so no such pid at all.
fn assert_no_such_process(pid: u32, what: &str) {
    assert_eq!(
        kill(Pid::from_raw(pid as i32), None),
        Err(Errno::ESRCH),
        "{what} (pid {pid}) still exists"
    );
    assert!(
        !Path::new(&format!("/proc/{pid}")).exists(),
        "{what}: /proc/{pid} exists"
    );
}

/// `deltacell run <cfg> --controller mbilc --iterations N --out <dir>/out`.
fn run_cell(dir: &Path, cfg: &Path, iterations: u32) -> Output {
    let args = mbilc_args("run", cfg, iterations, &dir.join("out"));
    run(dir, &args.iter().map(String::as_str).collect::<Vec<_>>())
}

#[test]
fn an_auxiliary_process_runs_beside_the_cell_and_is_stopped_after_it() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let name = unique("aux_ok");
    // `rec` records its arguments; `stubborn` ignores SIGTERM (and so do its
    // `sleep`s, which inherit the ignored signal): it needs the SIGKILL.
    let extra = format!(
        r#"
[auxiliary.aux]
command = {POLITE}

[auxiliary.rec]
command = ["sh", "-c", "echo \"$@\" > rec_args.txt; trap 'exit 0' TERM; while :; do sleep 0.05; done", "rec"]

[auxiliary.stubborn]
command = ["sh", "-c", "trap '' TERM; while :; do sleep 0.05; done", "stubborn"]
"#
    );
    let cfg = cell_config(dir.path(), &name, &extra);
    let o = run_cell(dir.path(), &cfg, 2);
    let text = stderr(&o);
    assert!(o.status.success(), "{text}");
    let st = started(&text);
    let order: Vec<&str> = st.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(order.len(), 7, "{text}");
    assert_eq!(
        &order[..3],
        ["aux", "rec", "stubborn"],
        "auxiliaries first: {text}"
    );
    let aux = pid_in(&st, "aux");
    assert!(text.contains(&format!("started aux (pid {aux})")), "{text}");
    // Exactly as a role: `--config <file>` appended.
    let args = std::fs::read_to_string(dir.path().join("rec_args.txt")).unwrap();
    assert_eq!(args.trim_end(), format!("--config {}", cfg.display()));
    for (n, pid) in &st {
        assert_no_such_process(*pid, n);
    }
}

#[test]
fn killing_an_auxiliary_during_a_realtime_run_is_a_fault_naming_it() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let name = unique("aux_kill");
    // Timing generous enough that only the kill ends this run.
    let extra = format!(
        "[timing]\nhold_cycles = 1000000\nwatchdog_ms = 60000.0\n\n[auxiliary.aux]\ncommand = {POLITE}\n"
    );
    let cfg = cell_config(dir.path(), &name, &extra);
    let (mut sup, out) = start_run(dir.path(), &cfg, true, 60);
    let roles = sup.pids();
    let aux = sup.pid_of("aux");
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(aux as i32), Signal::SIGKILL).unwrap();
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let text = sup.text();
    assert!(
        text.contains(&format!("aux (pid {aux}) was killed by signal 9 (SIGKILL)")),
        "{text}"
    );
    assert_all_gone(&roles);
    for (n, pid) in started(&text) {
        assert_no_such_process(pid, &n);
    }
}

#[test]
fn sigint_stops_the_auxiliary_after_the_roles() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(
        dir.path(),
        &unique("aux_int"),
        &format!("[auxiliary.aux]\ncommand = {POLITE}\n"),
    );
    let (mut sup, out) = start_long_run(dir.path(), &cfg);
    let roles = sup.pids();
    let aux = sup.pid_of("aux");
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(sup.child.id() as i32), Signal::SIGINT).unwrap();
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    assert!(sup.text().contains("interrupted"), "{}", sup.text());
    assert_all_gone(&roles);
    assert_no_such_process(aux, "aux");
}

#[test]
fn an_auxiliary_that_exits_at_once_is_a_fault_and_nothing_is_left_running() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let name = unique("aux_false");
    let cfg = cell_config(
        dir.path(),
        &name,
        "[auxiliary.quitter]\ncommand = [\"false\"]\n",
    );
    let mut sup = Supervisor::start(
        dir.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--controller",
            "mbilc",
            "--iterations",
            "2",
            "--out",
            dir.path().join("out").to_str().unwrap(),
        ],
    );
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let text = sup.text();
    let st = started(&text);
    let quitter = pid_in(&st, "quitter");
    assert!(
        text.contains(&format!("quitter (pid {quitter}) exited with status 1")),
        "{text}"
    );
    for (n, pid) in &st {
        assert_no_such_process(*pid, n);
    }
}

#[test]
fn an_auxiliary_that_cannot_start_is_named_and_a_later_failed_start_stops_it() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // The auxiliary's program does not exist: refused before any role starts.
    let cfg = cell_config(
        dir.path(),
        &unique("aux_missing"),
        "[auxiliary.emu]\ncommand = [\"/nonexistent/drive-emulator\", \"--listen\", \"127.0.0.1:0\"]\n",
    );
    let o = run_cell(dir.path(), &cfg, 1);
    let text = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains("cannot start emu (\"/nonexistent/drive-emulator\")"),
        "{text}"
    );
    assert!(started(&text).is_empty(), "{text}");

    // The auxiliary starts, then the plant cannot: the auxiliary is stopped too.
    let cfg = cell_config(
        dir.path(),
        &unique("aux_then_bad_plant"),
        &format!(
            "[auxiliary.aux]\ncommand = {POLITE}\n\n[process.plant]\ncommand = [\"/nonexistent/plant\"]\n"
        ),
    );
    let o = run_cell(dir.path(), &cfg, 1);
    let text = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{text}");
    assert!(
        text.contains("cannot start plant (\"/nonexistent/plant\")"),
        "{text}"
    );
    let st = started(&text);
    assert!(!st.is_empty(), "{text}");
    for (n, pid) in &st {
        assert_no_such_process(*pid, n);
    }
}
