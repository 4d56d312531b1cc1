//! Running whole cells in tests: a config per test (own cell name, so own iceoryx2
//! prefix), a supervisor whose stderr is read as it comes, process checks.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use super::{config, exe, summary};

/// Case 1 as cell `name`, with the tables of `extra` (TOML) merged over it;
/// returns the file. Its health bounds are the shipped ones: a loaded CI machine
/// is what they are made for.
pub fn cell_config(dir: &Path, name: &str, extra: &str) -> PathBuf {
    // delta-model.md's reading: the process set's tests need any Case 1, and its
    // 0.8 s iteration is 2.5× shorter than the fitted reading's.
    cell_config_from("case1-delta-model.toml", dir, name, extra)
}

/// As [`cell_config`], from another scenario file of `configs/`.
pub fn cell_config_from(file: &str, dir: &Path, name: &str, extra: &str) -> PathBuf {
    shipped_config(file, dir, name, extra)
}

/// A scenario file of `configs/` as cell `name`, with `extra` merged and nothing
/// else changed: the limits a user runs with.
pub fn shipped_config(file: &str, dir: &Path, name: &str, extra: &str) -> PathBuf {
    let base = std::fs::read_to_string(config(file)).unwrap();
    let mut doc: toml::Table = base.parse().unwrap();
    let mut over: toml::Table = format!("[cell]\nname = \"{name}\"\n").parse().unwrap();
    merge(&mut over, extra.parse::<toml::Table>().unwrap());
    merge(&mut doc, over);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&doc).unwrap()).unwrap();
    path
}

pub fn merge(into: &mut toml::Table, from: toml::Table) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

/// A unique cell name per test and process.
pub fn unique(tag: &str) -> String {
    format!("t{}_{tag}", std::process::id())
}

/// A running supervisor whose stderr lines are collected as they come.
pub struct Supervisor {
    pub child: Child,
    lines: Arc<Mutex<Vec<String>>>,
    /// When each line of `lines` was read (same index).
    arrived: Arc<Mutex<Vec<Instant>>>,
}

impl Supervisor {
    pub fn start(dir: &Path, args: &[&str]) -> Self {
        let mut child = Command::new(exe())
            .args(args)
            .current_dir(dir)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let arrived = Arc::new(Mutex::new(Vec::new()));
        let (sink, stamps) = (Arc::clone(&lines), Arc::clone(&arrived));
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                // The time first: a line seen in `lines` always has its time.
                stamps.lock().unwrap().push(Instant::now());
                sink.lock().unwrap().push(line);
            }
        });
        Self {
            child,
            lines,
            arrived,
        }
    }

    /// The first line `pred` holds for, and when it was read.
    pub fn line_with_time(&self, pred: impl Fn(&str) -> bool) -> Option<(String, Instant)> {
        let lines = self.lines.lock().unwrap();
        let at = lines.iter().position(|l| pred(l))?;
        Some((lines[at].clone(), self.arrived.lock().unwrap()[at]))
    }

    pub fn text(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    /// The pid the supervisor reported for `role`.
    pub fn pid_of(&mut self, role: &str) -> u32 {
        let needle = format!("started {role} (pid ");
        self.wait_for(|t| t.contains(&needle));
        let text = self.text();
        let at = text.find(&needle).unwrap() + needle.len();
        text[at..].split(')').next().unwrap().parse().unwrap()
    }

    pub fn pids(&mut self) -> Vec<u32> {
        ["logger", "plant", "trajectory", "controller"]
            .iter()
            .map(|r| self.pid_of(r))
            .collect()
    }

    pub fn wait_for(&mut self, pred: impl Fn(&str) -> bool) {
        let start = Instant::now();
        while !pred(&self.text()) {
            self.still_running();
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "timed out; stderr so far:\n{}",
                self.text()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Panics at once if the supervisor has already exited (instead of waiting out a
    /// watchdog for something that will not come).
    pub fn still_running(&mut self) {
        if let Some(s) = self.child.try_wait().unwrap() {
            std::thread::sleep(Duration::from_millis(50));
            panic!("supervisor exited early ({s}); stderr:\n{}", self.text());
        }
    }

    /// Waits for exit (with a watchdog) and returns the exit code.
    pub fn wait(&mut self) -> Option<i32> {
        let start = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                // Let the reader thread drain the pipe.
                std::thread::sleep(Duration::from_millis(50));
                return s.code();
            }
            if start.elapsed() > Duration::from_secs(180) {
                let _ = self.child.kill();
                panic!("supervisor did not exit; stderr:\n{}", self.text());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// A test that fails midway must not leave its cell running into the next one.
impl Drop for Supervisor {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            // SIGTERM: the supervisor stops its roles in order.
            let _ = nix::sys::signal::kill(
                nix::unistd::Pid::from_raw(self.child.id() as i32),
                nix::sys::signal::Signal::SIGTERM,
            );
            let _ = self.child.wait();
        }
    }
}

/// True while `pid` is a live (not zombie) process.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => false,
        Ok(stat) => {
            let state = stat
                .rsplit(')')
                .next()
                .unwrap_or("")
                .split_whitespace()
                .next()
                .unwrap_or("");
            state != "Z" && state != "X"
        }
    }
}

pub fn assert_all_gone(pids: &[u32]) {
    let start = Instant::now();
    while pids.iter().any(|p| alive(*p)) {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "survivors: {:?}",
            pids.iter().filter(|p| alive(**p)).collect::<Vec<_>>()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits until the logger has written at least one iteration to `out`.
pub fn wait_first_iteration(out: &Path, sup: &mut Supervisor) {
    let start = Instant::now();
    loop {
        sup.still_running();
        if let Ok(text) = std::fs::read_to_string(out.join("summary.json"))
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
            && v["controllers"][0]["iterations"]
                .as_array()
                .is_some_and(|a| !a.is_empty())
        {
            return;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no iteration written; stderr:\n{}",
            sup.text()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

pub fn iterations_done(out: &Path) -> usize {
    summary(out)["controllers"][0]["iterations"]
        .as_array()
        .unwrap()
        .len()
}

/// Starts `deltacell run <cfg> [--mode realtime] --controller mbilc --iterations N
/// --out <dir>/out` and returns it with its output folder.
pub fn start_run(dir: &Path, cfg: &Path, realtime: bool, iterations: u32) -> (Supervisor, PathBuf) {
    start_run_with(dir, cfg, realtime, iterations, &[])
}

/// As [`start_run`], with `extra` flags after the others.
pub fn start_run_with(
    dir: &Path,
    cfg: &Path,
    realtime: bool,
    iterations: u32,
    extra: &[&str],
) -> (Supervisor, PathBuf) {
    let out = dir.join("out");
    let iterations = iterations.to_string();
    let mut args = vec![cfg.to_str().unwrap()];
    if realtime {
        args.extend(["--mode", "realtime"]);
    }
    args.extend(["--controller", "mbilc", "--iterations", &iterations]);
    args.extend(["--out", out.to_str().unwrap()]);
    let events = events_file(dir);
    args.extend(["--events", events.to_str().unwrap()]);
    args.extend_from_slice(extra);
    args.insert(0, "run");
    let sup = Supervisor::start(dir, &args);
    (sup, out)
}

/// Where [`start_run`] has `deltacell run --events` write.
pub fn events_file(dir: &Path) -> PathBuf {
    dir.join("events.jsonl")
}

/// The events of the run [`start_run`] started in `dir`, each line parsed as the
/// supervisor's typed event (a line that is not one fails the test).
pub fn events(dir: &Path) -> Vec<deltacell_supervisor::EventLine> {
    std::fs::read_to_string(events_file(dir))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect()
}

/// The root cause of the fault the events report (the last `fault` event's),
/// and the session's end
/// (outcome, exit code).
pub fn fault_and_end(dir: &Path) -> (deltacell_supervisor::Cause, (String, u8)) {
    use deltacell_supervisor::Progress;
    let ev = events(dir);
    // The last `fault` event names the root cause (an earlier one may be revised).
    let root = ev
        .iter()
        .rev()
        .find_map(|e| match &e.event {
            Progress::Fault { root, .. } => Some(root.clone()),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no fault event in {ev:?}"));
    let end = match &ev.last().expect("events").event {
        Progress::Stopped {
            outcome, exit_code, ..
        } => (outcome.clone(), *exit_code),
        other => panic!("the last event is not `stopped`: {other:?}"),
    };
    (root, end)
}

/// Starts a lockstep run of 60 iterations (long enough to be interrupted).
pub fn start_long_run(dir: &Path, cfg: &Path) -> (Supervisor, PathBuf) {
    start_run(dir, cfg, false, 60)
}

/// Runs one short iteration of the PID on the same cell: it must start cleanly
/// after whatever happened before.
pub fn assert_cell_runs_again(dir: &Path, cfg: &Path) {
    let out = dir.join("again");
    let again = super::run(
        dir,
        &[
            "run",
            cfg.to_str().unwrap(),
            "--controller",
            "pid",
            "--iterations",
            "1",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(
        again.status.success(),
        "the cell did not run again: {}",
        super::stderr(&again)
    );
}

/// Files of cell `name`'s iceoryx2 prefix in /dev/shm.
pub fn shm_files_of(name: &str) -> Vec<String> {
    let prefix = deltacell_msgs::Cell::prefix_of(name);
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.starts_with(&prefix))
        .collect()
}
