//! A `deltacell run` child watched from outside: its events (`--events FILE`,
//! typed JSON lines) tailed as they come, its stderr kept for humans, the
//! processes it reports, and what a cell leaves behind on the machine.
//!
//! Every time here is CLOCK_MONOTONIC in ns ([`monotonic_ns`]): the clock the
//! events carry, so that an injection and the supervisor's finding compare.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use deltacell_runtime::monotonic_ns;
use deltacell_telemetry::{Cause, EventLine, Progress};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde::Serialize;

/// One stderr line and when it was read (CLOCK_MONOTONIC, ns).
pub(crate) type Line = (u64, String);

/// How a session ended, from its `stopped` event.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct RunEnd {
    /// `completed`, `interrupted`, `fault` or `error`.
    pub outcome: String,
    /// The exit status `deltacell run` says it exits with.
    pub exit_code: u8,
    /// What happened, in words (for a fault: the whole account).
    pub text: String,
}

/// A running `deltacell` whose stderr is read by a thread of its own and whose
/// `--events` file is read on every [`Watched::poll`].
pub(crate) struct Watched {
    pub(crate) child: Child,
    pub(crate) spawned: Instant,
    pub(crate) spawned_ns: u64,
    lines: Arc<Mutex<Vec<Line>>>,
    eof: Arc<AtomicBool>,
    events: EventTail,
    ended: Option<(ExitStatus, u64)>,
}

impl Watched {
    /// Starts `exe args… --events <events>` with stdout to `stdout` and stderr
    /// read line by line (echoed to this process's stderr if `echo`).
    pub(crate) fn spawn(
        exe: &Path,
        args: &[String],
        events: &Path,
        stdout: Stdio,
        echo: bool,
    ) -> std::io::Result<Self> {
        // A file of an earlier run must not be read as this one's.
        let _ = std::fs::remove_file(events);
        let mut child = Command::new(exe)
            .args(args)
            .arg("--events")
            .arg(events)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::piped())
            .spawn()?;
        let (spawned, spawned_ns) = (Instant::now(), monotonic_ns());
        let lines = Arc::new(Mutex::new(Vec::new()));
        let eof = Arc::new(AtomicBool::new(false));
        let err = child.stderr.take().expect("stderr is piped");
        let (sink, done) = (Arc::clone(&lines), Arc::clone(&eof));
        // Detached: the pipe stays open while any child of the run holds it (a
        // survivor), which must not block the caller.
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if echo {
                    let _ = writeln!(std::io::stderr().lock(), "{line}");
                }
                sink.lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .push((monotonic_ns(), line));
            }
            done.store(true, Ordering::Release);
        });
        Ok(Self {
            child,
            spawned,
            spawned_ns,
            lines,
            eof,
            events: EventTail::new(events),
            ended: None,
        })
    }

    /// Every event read so far.
    pub(crate) fn events(&self) -> &[EventLine] {
        &self.events.events
    }

    /// Lines of the events file that are not events (a broken contract).
    pub(crate) fn unreadable_events(&self) -> &[String] {
        &self.events.unreadable
    }

    /// The processes the supervisor reported starting, in order.
    pub(crate) fn started(&self) -> Vec<(String, u32)> {
        started(self.events())
    }

    /// The exit status and when it was seen, if the child has exited; reads the
    /// events written since the last call.
    pub(crate) fn poll(&mut self) -> Option<(ExitStatus, u64)> {
        self.events.read();
        if self.ended.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.ended = Some((status, monotonic_ns()));
        }
        self.ended
    }

    /// Waits (polling every millisecond) for the exit until `deadline`.
    pub(crate) fn wait_until(&mut self, deadline: Instant) -> Option<(ExitStatus, u64)> {
        loop {
            if let Some(e) = self.poll() {
                return Some(e);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// After the exit: reads the rest of the events, and waits up to `limit` for
    /// the stderr reader to reach the end of the pipe (immediate when no child of
    /// the run holds it any more).
    pub(crate) fn drain(&mut self, limit: Duration) {
        self.events.read();
        let end = Instant::now() + limit;
        while !self.eof.load(Ordering::Acquire) && Instant::now() < end {
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Sends `signal` if the child has not exited.
    pub(crate) fn signal(&mut self, signal: Signal) {
        if self.poll().is_none() {
            let _ = kill(Pid::from_raw(self.child.id() as i32), signal);
        }
    }

    /// SIGTERM (a supervisor stops its cell in order), 10 s, then SIGKILL; reaped.
    pub(crate) fn stop(&mut self) {
        self.signal(Signal::SIGTERM);
        if self
            .wait_until(Instant::now() + Duration::from_secs(10))
            .is_none()
        {
            let _ = self.child.kill();
            if let Ok(status) = self.child.wait() {
                self.ended = Some((status, monotonic_ns()));
            }
        }
    }

    /// Writes every stderr line with its time (ms since the start) to `path`,
    /// with `marks` (time, text) interleaved.
    pub(crate) fn save(&self, path: &Path, marks: &[(u64, String)]) {
        let mut all: Vec<Line> = self
            .lines
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone();
        all.extend(marks.iter().map(|(t, m)| (*t, format!("### {m}"))));
        all.sort_by_key(|(t, _)| *t);
        let text: String = all
            .iter()
            .map(|(t, l)| format!("{:>10.1} ms  {l}\n", ms_between(self.spawned_ns, *t)))
            .collect();
        let _ = std::fs::write(path, text);
    }
}

/// An events file read as it grows: complete lines only (one being written is
/// left for the next read).
struct EventTail {
    path: PathBuf,
    /// Opened once the run has created it.
    file: Option<File>,
    partial: Vec<u8>,
    events: Vec<EventLine>,
    unreadable: Vec<String>,
}

impl EventTail {
    fn new(path: &Path) -> Self {
        Self {
            path: path.to_path_buf(),
            file: None,
            partial: Vec::new(),
            events: Vec::new(),
            unreadable: Vec::new(),
        }
    }

    /// Reads what was appended since the last call.
    fn read(&mut self) {
        if self.file.is_none() {
            self.file = File::open(&self.path).ok();
        }
        let Some(file) = self.file.as_mut() else {
            return;
        };
        if file.read_to_end(&mut self.partial).is_err() {
            return;
        }
        while let Some(newline) = self.partial.iter().position(|b| *b == b'\n') {
            let line: Vec<u8> = self.partial.drain(..=newline).collect();
            self.push(&String::from_utf8_lossy(&line[..newline]));
        }
    }

    fn push(&mut self, line: &str) {
        if line.trim().is_empty() {
            return;
        }
        match serde_json::from_str::<EventLine>(line) {
            Ok(e) => self.events.push(e),
            Err(e) => self.unreadable.push(format!("{line}: {e}")),
        }
    }
}

/// The processes `started`, in order: (name, pid).
pub(crate) fn started(events: &[EventLine]) -> Vec<(String, u32)> {
    events
        .iter()
        .filter_map(|e| match &e.event {
            Progress::Started { name, pid, .. } => Some((name.clone(), *pid)),
            _ => None,
        })
        .collect()
}

/// When the last role reported `ready`.
pub(crate) fn last_ready_ns(events: &[EventLine]) -> Option<u64> {
    events
        .iter()
        .rev()
        .find(|e| matches!(e.event, Progress::Ready { .. }))
        .map(|e| e.time_ns)
}

/// The first `fault` event: when the supervisor found the fault, and its account
/// then.
pub(crate) fn first_fault(events: &[EventLine]) -> Option<(u64, &str)> {
    events.iter().find_map(|e| match &e.event {
        Progress::Fault { text, .. } => Some((e.time_ns, text.as_str())),
        _ => None,
    })
}

/// The root cause: the last `fault` event's (a revision replaces the first), and
/// whether it was revised.
pub(crate) fn root_cause(events: &[EventLine]) -> Option<(&Cause, bool)> {
    events.iter().rev().find_map(|e| match &e.event {
        Progress::Fault { root, revised, .. } => Some((root, *revised)),
        _ => None,
    })
}

/// How the session ended (its `stopped` event).
pub(crate) fn run_end(events: &[EventLine]) -> Option<RunEnd> {
    events.iter().rev().find_map(|e| match &e.event {
        Progress::Stopped {
            outcome,
            exit_code,
            text,
        } => Some(RunEnd {
            outcome: outcome.clone(),
            exit_code: *exit_code,
            text: text.clone(),
        }),
        _ => None,
    })
}

/// Milliseconds from `a` to `b` (CLOCK_MONOTONIC ns; negative if `b` is earlier).
pub(crate) fn ms_between(a: u64, b: u64) -> f64 {
    (b as f64 - a as f64) * 1e-6
}

/// A process known by pid and start time (so that a reused pid is not taken for
/// it).
#[derive(Debug, Clone)]
pub(crate) struct Tracked {
    pub(crate) name: String,
    pub(crate) pid: u32,
    start: Option<u64>,
}

impl Tracked {
    pub(crate) fn new(name: &str, pid: u32) -> Self {
        Self {
            name: name.to_string(),
            pid,
            start: stat(pid).map(|(_, s)| s),
        }
    }

    /// Live: `/proc/<pid>` is there, the same process (start time), not a zombie.
    pub(crate) fn alive(&self) -> bool {
        match stat(self.pid) {
            None => false,
            Some((state, start)) => {
                self.start.is_none_or(|s| s == start) && state != 'Z' && state != 'X'
            }
        }
    }

    /// A zombie (exited, not reaped yet).
    pub(crate) fn zombie(&self) -> bool {
        stat(self.pid).is_some_and(|(state, start)| {
            self.start.is_none_or(|s| s == start) && (state == 'Z' || state == 'X')
        })
    }

    /// SIGCONT (a stopped process) and SIGKILL, if it is still this process.
    pub(crate) fn kill(&self) {
        if self.alive() {
            let pid = Pid::from_raw(self.pid as i32);
            let _ = kill(pid, Signal::SIGKILL);
            let _ = kill(pid, Signal::SIGCONT);
        }
    }
}

/// State letter and start time (clock ticks since boot) of `pid`.
fn stat(pid: u32) -> Option<(char, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name may contain spaces and parentheses: fields follow the last ')'.
    let fields: Vec<&str> = text.rsplit_once(')')?.1.split_whitespace().collect();
    let state = fields.first()?.chars().next()?;
    // Field 22 of proc(5) is the start time; fields[0] is field 3.
    let start = fields.get(19)?.parse().ok()?;
    Some((state, start))
}

/// Waits up to `limit` for every process of `procs` to be gone; returns the
/// survivors (alive after `limit`) and the zombies seen at the end.
pub(crate) fn wait_gone(procs: &[Tracked], limit: Duration) -> (Vec<Tracked>, Vec<Tracked>) {
    let end = Instant::now() + limit;
    loop {
        let alive: Vec<Tracked> = procs.iter().filter(|p| p.alive()).cloned().collect();
        if alive.is_empty() || Instant::now() >= end {
            let zombies = procs.iter().filter(|p| p.zombie()).cloned().collect();
            return (alive, zombies);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Files of `/dev/shm` whose names start with `prefix`.
pub(crate) fn shm_leftovers(prefix: &str) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
                .filter(|n| n.starts_with(prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Entries under `root` (recursively, a few levels: iceoryx2 keeps `services/` and
/// `nodes/<id>/`) whose names start with `prefix`; `None` if `root` is not there
/// (then nothing of any cell is).
pub(crate) fn root_leftovers(root: &Path, prefix: &str) -> Option<Vec<String>> {
    if !root.is_dir() {
        return None;
    }
    let mut found = Vec::new();
    walk(root, prefix, 0, &mut found);
    Some(found)
}

fn walk(dir: &Path, prefix: &str, depth: usize, found: &mut Vec<String>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let path: PathBuf = e.path();
        if e.file_name().to_string_lossy().starts_with(prefix) {
            found.push(path.display().to_string());
        }
        if depth < 4 && e.file_type().is_ok_and(|t| t.is_dir()) {
            walk(&path, prefix, depth + 1, found);
        }
    }
}

/// The iceoryx2 prefix and root folder of cell `name` as `scenario` places it:
/// `Cell::prefix_of(name)` in this user's own place, the cell's own prefix with
/// `[cell] ipc_dir`; the root from the cell's iceoryx2 config.
pub(crate) fn place(name: &str, scenario: &deltacell_config::Scenario) -> (String, PathBuf) {
    let cell = deltacell_msgs::Cell::with_ipc_dir(
        name,
        scenario.timing.logger_buffer,
        scenario.ipc_dir.as_deref(),
    );
    let prefix = match scenario.ipc_dir {
        None => deltacell_msgs::Cell::prefix_of(name),
        Some(_) => cell.prefix().to_string(),
    };
    (
        prefix,
        PathBuf::from(cell.config().global.root_path().as_str()),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(time_ns: u64, json: &str) -> String {
        format!("{{\"time_ns\":{time_ns},{}\n", &json[1..])
    }

    #[test]
    fn events_are_read_as_they_come_and_typed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("events.jsonl");
        let mut tail = EventTail::new(&path);
        tail.read();
        assert!(tail.events.is_empty(), "no file yet: nothing");
        let mut f = File::create(&path).unwrap();
        let lines = [
            event(
                10,
                r#"{"event":"started","name":"plant","pid":12,"auxiliary":false}"#,
            ),
            event(
                20,
                r#"{"event":"ready","role":"plant","pid":12,"granted":"cpu 1"}"#,
            ),
            event(
                30,
                r#"{"event":"fault","root":{"who":"plant","kind":"safe_stop","stop":"command_misses","cycle":7},"text":"plant (pid 12) safe stop: controller: 51 command misses"}"#,
            ),
            event(
                40,
                r#"{"event":"fault","root":{"who":"controller","kind":"hung"},"text":"controller (pid 13) hung","revised":true}"#,
            ),
            event(
                50,
                r#"{"event":"stopped","outcome":"fault","exit_code":1,"text":"controller (pid 13) hung"}"#,
            ),
        ];
        // A line cut in the middle is read once it is whole.
        let (head, rest) = lines[0].split_at(20);
        f.write_all(head.as_bytes()).unwrap();
        tail.read();
        assert!(tail.events.is_empty());
        f.write_all(rest.as_bytes()).unwrap();
        for l in &lines[1..] {
            f.write_all(l.as_bytes()).unwrap();
        }
        f.write_all(b"not an event\n").unwrap();
        tail.read();
        let ev = &tail.events;
        assert_eq!(started(ev), vec![("plant".to_string(), 12)]);
        assert_eq!(last_ready_ns(ev), Some(20));
        assert_eq!(first_fault(ev).map(|(t, _)| t), Some(30));
        let (root, revised) = root_cause(ev).unwrap();
        assert_eq!(
            (root.who.as_str(), root.kind, revised),
            ("controller", deltacell_telemetry::CauseKind::Hung, true)
        );
        let end = run_end(ev).unwrap();
        assert_eq!((end.outcome.as_str(), end.exit_code), ("fault", 1));
        assert_eq!(tail.unreadable.len(), 1, "{:?}", tail.unreadable);
    }

    #[test]
    fn this_process_is_alive_and_a_made_up_one_is_not() {
        let me = Tracked::new("me", std::process::id());
        assert!(me.alive() && !me.zombie());
        let mut other = me.clone();
        other.start = other.start.map(|s| s + 1);
        assert!(!other.alive(), "another start time is another process");
        assert!(!Tracked::new("none", u32::MAX / 2).alive());
    }

    #[test]
    fn leftovers_are_found_by_prefix_only() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("nodes/123")).unwrap();
        std::fs::write(dir.path().join("nodes/123/dc_a_node.details"), "").unwrap();
        std::fs::write(dir.path().join("dc_ab_x.event"), "").unwrap();
        let found = root_leftovers(dir.path(), "dc_a_").unwrap();
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(root_leftovers(&dir.path().join("absent"), "dc_a_").is_none());
    }
}
