//! Fast, accurate fault stops (issue #9): a role that hangs (SIGSTOP mid-run) is
//! found by its missing progress, killed at once, and the cell is stopped in order
//! within 1 s of the finding (logger flush included); the supervisor's error line
//! leads with the root cause, also when a safe stop it caused is seen first; a hung
//! logger leaves files that end at its last completed iteration and say so.
//!
//! The time from finding to exit is measured here, from the moment the supervisor's
//! `fault found:` line is read to the moment it has exited, and checked against the
//! issue's requirement (1 s); the supervisor's own account of it (`cell stopped
//! 0.12 s after the fault was found`) is checked too. Each role is stopped in a
//! lockstep cell (shipped: progress bound 2 s); the trajectory and the controller also in
//! the shipped realtime cell, where the plant's safe stop is seen first. These
//! tests take turns (a lock): a cell stopping under a neighbour's load would
//! measure the neighbour.

mod common;

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::cell::{
    Supervisor, alive, assert_all_gone, cell_config, fault_and_end, iterations_done,
    shipped_config, start_run, unique, wait_first_iteration,
};
use common::summary;
use deltacell_record::cdr::{Field, Layout};
use deltacell_supervisor::CauseKind;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// The requirement: a hang stops the cell within this of its finding.
const STOP_WITHIN: Duration = Duration::from_secs(1);

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// How a cell ended after one of its roles was stopped.
struct Stopped {
    code: Option<i32>,
    text: String,
    /// The supervisor's last word: `deltacell: error: …`.
    error: String,
    victim: u32,
    pids: Vec<u32>,
    /// From the `fault found:` line to the supervisor's exit, as seen here.
    found_to_exit: Duration,
    out: PathBuf,
    _dir: tempfile::TempDir,
}

/// Whatever happens, no stopped process outlives the test.
struct Reaper(u32);

impl Drop for Reaper {
    fn drop(&mut self) {
        if alive(self.0) {
            let _ = kill(Pid::from_raw(self.0 as i32), Signal::SIGKILL);
        }
    }
}

/// Case 1 in lockstep as shipped (its 2 s progress bound included).
fn lockstep(dir: &Path, name: &str) -> PathBuf {
    cell_config(dir, name, "")
}

/// The shipped realtime cell, timing unchanged (its 500 ms progress bound included).
fn shipped_realtime(dir: &Path, name: &str) -> PathBuf {
    shipped_config("case1-realtime.toml", dir, name, "")
}

/// Runs the cell of `config` in lockstep or realtime, SIGSTOPs `role` once the
/// first iteration is on disk, and times the stop.
fn hang(config: fn(&Path, &str) -> PathBuf, realtime: bool, role: &str) -> Stopped {
    let dir = tempfile::tempdir().unwrap();
    let tag = format!("hang_{role}{}", if realtime { "_rt" } else { "" });
    let cfg = config(dir.path(), &unique(&tag));
    let (mut sup, out) = start_run(dir.path(), &cfg, realtime, 60);
    let pids = sup.pids();
    let victim = sup.pid_of(role);
    let _reaper = Reaper(victim);
    wait_first_iteration(&out, &mut sup);
    kill(Pid::from_raw(victim as i32), Signal::SIGSTOP).unwrap();
    let exited = exit_time(&mut sup);
    let code = sup.wait();
    let text = sup.text();
    let (_, found) = sup
        .line_with_time(|l| l.starts_with("deltacell: fault found: "))
        .unwrap_or_else(|| panic!("no `fault found` line: {text}"));
    let error = text
        .lines()
        .find(|l| l.starts_with("deltacell: error: "))
        .unwrap_or_else(|| panic!("no error line: {text}"))
        .to_string();
    let found_to_exit = exited.saturating_duration_since(found);
    eprintln!(
        "{role} hung ({}): found → exit {:.3} s here; {error}",
        if realtime { "realtime" } else { "lockstep" },
        found_to_exit.as_secs_f64()
    );
    Stopped {
        code,
        text,
        error,
        victim,
        pids,
        found_to_exit,
        out,
        _dir: dir,
    }
}

/// The moment the supervisor exited, polled tightly (the cell must stop by itself:
/// a minute is only a watchdog).
fn exit_time(sup: &mut Supervisor) -> Instant {
    let start = Instant::now();
    loop {
        if sup.child.try_wait().unwrap().is_some() {
            return Instant::now();
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the supervisor did not stop; stderr:\n{}",
            sup.text()
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The supervisor's own account: `cell stopped X s after the fault was found`.
fn reported_stop(error: &str) -> Duration {
    let (_, after) = error
        .split_once("cell stopped ")
        .unwrap_or_else(|| panic!("no stop time in: {error}"));
    let secs: f64 = after.split(' ').next().unwrap().parse().unwrap();
    Duration::from_secs_f64(secs)
}

/// Exit 1, the line leads with `role` hung, the stop within the requirement, no
/// process left, the completed iterations on disk.
fn assert_fast_stop_naming(s: &Stopped, role: &str) {
    // The events name the root cause as data: the role, hung.
    let (root, end) = fault_and_end(s._dir.path());
    assert_eq!(
        (root.who.as_str(), root.kind),
        (role, CauseKind::Hung),
        "{}",
        s.text
    );
    assert_eq!(end, ("fault".to_string(), 1));
    assert_eq!(s.code, Some(1), "{}", s.text);
    let lead = format!("deltacell: error: {role} (pid {}) hung: ", s.victim);
    assert!(
        s.error.starts_with(&lead),
        "expected `{lead}…`:\n{}",
        s.text
    );
    assert!(
        s.found_to_exit <= STOP_WITHIN,
        "stopped {:.3} s after the fault was found (≤ 1 s required):\n{}",
        s.found_to_exit.as_secs_f64(),
        s.text
    );
    assert!(reported_stop(&s.error) <= STOP_WITHIN, "{}", s.error);
    assert_all_gone(&s.pids);
    assert!(iterations_done(&s.out) >= 1);
    let failure = summary(&s.out)["controllers"][0]["failure"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(failure.starts_with(&format!("{role} (pid ")), "{failure}");
}

/// Stops stay fast under load: the finding and the stop beside a busy loop per
/// core (nice 0, not pinned). (Lockstep: a realtime cell beside this load can be
/// safe-stopped first by a vCPU the host silences; see `busy_is_not_hung.rs`.)
#[test]
fn a_hung_role_beside_a_busy_loop_per_core_is_found_and_the_cell_stops_within_a_second() {
    let _turn = one_at_a_time();
    let _load = common::load::Load::per_core();
    let s = hang(lockstep, false, "controller");
    assert_fast_stop_naming(&s, "controller");
    let s = hang(lockstep, false, "logger");
    assert_fast_stop_naming(&s, "logger");
    assert_record_holds_the_completed_iterations(&s.out);
}

#[test]
fn a_hung_plant_is_killed_and_the_cell_stops_within_a_second() {
    let _turn = one_at_a_time();
    let s = hang(lockstep, false, "plant");
    assert_fast_stop_naming(&s, "plant");
}

#[test]
fn a_hung_controller_is_killed_and_the_cell_stops_within_a_second() {
    let _turn = one_at_a_time();
    let s = hang(lockstep, false, "controller");
    assert_fast_stop_naming(&s, "controller");
}

#[test]
fn a_hung_trajectory_is_killed_and_the_cell_stops_within_a_second() {
    let _turn = one_at_a_time();
    let s = hang(lockstep, false, "trajectory");
    assert_fast_stop_naming(&s, "trajectory");
}

#[test]
fn a_hung_logger_is_killed_and_its_files_end_at_its_last_completed_iteration() {
    let _turn = one_at_a_time();
    let s = hang(lockstep, false, "logger");
    assert_fast_stop_naming(&s, "logger");
    assert!(
        s.error
            .contains("the logger was killed: the files end at its last completed iteration"),
        "{}",
        s.error
    );
    assert_files_agree(&s.out);
    assert_record_holds_the_completed_iterations(&s.out);
}

/// `run.mcap` of a lost logger opens with an indexed reader (its summary: chunk
/// indexes, channels) and holds every sample of each iteration the other files
/// keep; `summary.json` says where the record ends.
fn assert_record_holds_the_completed_iterations(out: &Path) {
    let bytes = std::fs::read(out.join("run.mcap")).unwrap();
    let index = mcap::Summary::read(&bytes)
        .expect("a readable summary")
        .expect("run.mcap has a summary section");
    assert!(!index.chunk_indexes.is_empty());
    let done = iterations_done(out);
    let n = 800;
    // Per topic, the samples of each iteration reached through the index.
    let mut per: std::collections::BTreeMap<(String, u64), u64> = Default::default();
    for ci in &index.chunk_indexes {
        for m in index.stream_chunk(&bytes, ci).unwrap() {
            let m = m.unwrap();
            if m.channel.topic.ends_with("/status") {
                continue;
            }
            // Read by its channel's definition, as a viewer reads it.
            let schema = m.channel.schema.as_ref().expect("a schema");
            let layout = Layout::parse(&String::from_utf8_lossy(&schema.data)).unwrap();
            let fields = layout.decode(&m.data).unwrap();
            let k = match fields.iter().find(|(name, _)| name == "iteration") {
                Some((_, Field::U(k))) => *k,
                other => panic!("{}: iteration {other:?}", m.channel.topic),
            };
            *per.entry((m.channel.topic.clone(), k)).or_default() += 1;
        }
    }
    for topic in [
        "plant/state",
        "trajectory/setpoint",
        "controller/command",
        "plant/applied",
    ] {
        for k in 1..=done as u64 {
            let got = per
                .iter()
                .find(|((t, kk), _)| t.ends_with(topic) && *kk == k)
                .map_or(0, |(_, c)| *c);
            assert_eq!(got, n, "{topic}, iteration {k}: {got} samples in run.mcap");
        }
    }
    let s = summary(out);
    let ends = s["record_ends"].as_str().unwrap_or_default();
    assert!(
        ends.starts_with(&format!("iteration {done} of mbilc")),
        "{ends:?}"
    );
}

/// `summary.json` parses and `iterations.csv` and `trace.csv` hold exactly its
/// completed iterations, every row whole.
fn assert_files_agree(out: &Path) {
    let done = iterations_done(out);
    assert!(done >= 1);
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + done, "{csv}");
    assert!(csv.ends_with('\n'));
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert!(trace.ends_with('\n'));
    let mut lines = trace.lines();
    let width = lines.next().unwrap().split(',').count();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f.len(), width, "{l}");
        assert!(f[1].parse::<usize>().unwrap() <= done, "{l}");
    }
}

/// The shipped realtime cell (its 500 ms hang timeout, 100 setpoints of lead, 50
/// misses held): a stopped trajectory starves the controller and the plant
/// safe-stops on its misses some 150 ms later, long before the trajectory's own
/// heartbeat timeout. The trajectory is the root cause and is named first.
#[test]
fn a_hung_trajectory_in_realtime_is_named_before_the_safe_stop_it_caused() {
    let _turn = one_at_a_time();
    let s = hang(shipped_realtime, true, "trajectory");
    assert_fast_stop_naming(&s, "trajectory");
    assert!(
        s.error.contains("; then: plant (pid ")
            && s.error.contains("safe stop: trajectory: ")
            && s.error.contains("trajectory silent for"),
        "{}",
        s.error
    );
}

/// The same for a stopped controller: the plant's misses are found first, the
/// silent controller named as their cause.
#[test]
fn a_hung_controller_in_realtime_is_named_before_the_safe_stop_it_caused() {
    let _turn = one_at_a_time();
    let s = hang(shipped_realtime, true, "controller");
    assert_fast_stop_naming(&s, "controller");
    assert!(
        s.error.contains("; then: plant (pid ")
            && s.error.contains("safe stop: controller: ")
            && !s.error.contains("no setpoint"),
        "{}",
        s.error
    );
}
