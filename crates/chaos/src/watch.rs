//! A `deltacell` child whose stderr lines are collected (and time-stamped) as they
//! come, the processes it reports, and what a cell leaves behind on the machine.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

/// One stderr line and when it was read.
pub(crate) type Line = (Instant, String);

/// A running `deltacell` whose stderr is read by a thread of its own.
pub(crate) struct Watched {
    pub(crate) child: Child,
    pub(crate) spawned: Instant,
    lines: Arc<Mutex<Vec<Line>>>,
    eof: Arc<AtomicBool>,
    ended: Option<(ExitStatus, Instant)>,
}

impl Watched {
    /// Starts `exe args…` with stdout to `stdout` and stderr read line by line
    /// (echoed to this process's stderr if `echo`).
    pub(crate) fn spawn(
        exe: &Path,
        args: &[String],
        stdout: Stdio,
        echo: bool,
    ) -> std::io::Result<Self> {
        let mut child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::piped())
            .spawn()?;
        let spawned = Instant::now();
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
                    .push((Instant::now(), line));
            }
            done.store(true, Ordering::Release);
        });
        Ok(Self {
            child,
            spawned,
            lines,
            eof,
            ended: None,
        })
    }

    /// Every line so far.
    pub(crate) fn lines(&self) -> Vec<Line> {
        self.lines
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    /// The processes the supervisor reported starting (`started <name> (pid N)`),
    /// in order.
    pub(crate) fn started(&self) -> Vec<(String, u32)> {
        self.lines()
            .iter()
            .filter_map(|(_, l)| started_in(l))
            .collect()
    }

    /// The exit status and when it was seen, if the child has exited.
    pub(crate) fn poll(&mut self) -> Option<(ExitStatus, Instant)> {
        if self.ended.is_none()
            && let Ok(Some(status)) = self.child.try_wait()
        {
            self.ended = Some((status, Instant::now()));
        }
        self.ended
    }

    /// Waits (polling every millisecond) for the exit until `deadline`.
    pub(crate) fn wait_until(&mut self, deadline: Instant) -> Option<(ExitStatus, Instant)> {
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

    /// After the exit: waits up to `limit` for the reader to reach the end of the
    /// pipe (immediate when no child of the run holds it any more).
    pub(crate) fn drain(&self, limit: Duration) {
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
                self.ended = Some((status, Instant::now()));
            }
        }
    }

    /// Writes every line with its time (ms since the start) to `path`, with
    /// `marks` (time, text) interleaved.
    pub(crate) fn save(&self, path: &Path, marks: &[(Instant, String)]) {
        let mut all: Vec<(Instant, String)> = self.lines();
        all.extend(marks.iter().map(|(t, m)| (*t, format!("### {m}"))));
        all.sort_by_key(|(t, _)| *t);
        let text: String = all
            .iter()
            .map(|(t, l)| format!("{:>10.1} ms  {l}\n", ms_between(self.spawned, *t)))
            .collect();
        let _ = std::fs::write(path, text);
    }
}

/// `started <name> (pid N)` → (name, N).
pub(crate) fn started_in(line: &str) -> Option<(String, u32)> {
    let at = line.find("started ")? + "started ".len();
    let rest = &line[at..];
    let open = rest.find(" (pid ")?;
    let name = rest[..open].to_string();
    let pid = rest[open + " (pid ".len()..]
        .split(')')
        .next()?
        .parse()
        .ok()?;
    Some((name, pid))
}

/// Milliseconds from `a` to `b` (negative if `b` is earlier).
pub(crate) fn ms_between(a: Instant, b: Instant) -> f64 {
    if b >= a {
        b.duration_since(a).as_secs_f64() * 1e3
    } else {
        -(a.duration_since(b).as_secs_f64() * 1e3)
    }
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

    #[test]
    fn started_lines_give_name_and_pid() {
        assert_eq!(
            started_in("deltacell: started plant (pid 1234)"),
            Some(("plant".to_string(), 1234))
        );
        assert_eq!(
            started_in("deltacell: started drive (pid 7)"),
            Some(("drive".to_string(), 7))
        );
        assert_eq!(started_in("deltacell: plant ready: pid 12, cpu 1"), None);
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
