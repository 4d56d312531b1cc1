//! Per-user isolation of cells: every file of a running cell is its user's alone,
//! another user's cell of the same name runs beside it and cannot open its shared
//! memory, a folder of the cell's place that belongs to someone else (or has
//! another mode) is refused in one line, and `[cell] ipc_dir` moves the place.
//!
//! The tests that need a second user (`nobody`, uid 65534) run only as root (as
//! in CI): as another user they print why and return without checking anything.

mod common;

use std::io::{BufRead, BufReader};
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::cell::{cell_config, start_run, unique, wait_first_iteration};
use common::{exe, stderr};

/// uid and gid of `nobody`.
const NOBODY: u32 = 65534;

/// This process's effective uid: the owner of a folder it just made.
fn my_uid() -> u32 {
    let d = tempfile::tempdir().unwrap();
    std::fs::metadata(d.path()).unwrap().uid()
}

/// A temp dir of mode 0700 (a usable `XDG_RUNTIME_DIR`; tempfile's are 0755).
fn private_tempdir() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o700)).unwrap();
    d
}

/// Files of prefix `prefix` in /dev/shm.
fn shm_files(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// `dir` and everything below it (a file removed meanwhile is skipped).
fn walk(dir: &Path, into: &mut Vec<PathBuf>) {
    into.push(dir.to_path_buf());
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.filter_map(Result::ok) {
            let p = e.path();
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                walk(&p, into);
            } else {
                into.push(p);
            }
        }
    }
}

/// A `deltacell` process with its own environment, stderr collected as it comes;
/// SIGTERM and reaped when dropped.
struct Proc {
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
}

impl Proc {
    fn start(mut cmd: Command) -> Self {
        let mut child = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&lines);
        let err = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                sink.lock().unwrap().push(line);
            }
        });
        Self { child, lines }
    }

    fn text(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    /// Waits until the logger wrote an iteration to `out`.
    fn wait_first_iteration(&mut self, out: &Path) {
        let start = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                std::thread::sleep(Duration::from_millis(50));
                panic!("exited early ({s}); stderr:\n{}", self.text());
            }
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
                self.text()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// SIGTERM (an orderly stop), then the exit code.
    fn stop(&mut self) -> Option<i32> {
        let _ = nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(self.child.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        );
        let start = Instant::now();
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                std::thread::sleep(Duration::from_millis(50));
                return s.code();
            }
            if start.elapsed() > Duration::from_secs(60) {
                let _ = self.child.kill();
                panic!("did not stop; stderr:\n{}", self.text());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let _ = self.stop();
        }
    }
}

/// `deltacell args…` in `cwd`, with `XDG_RUNTIME_DIR` and `TMPDIR` as given
/// (`None`: unset), so that the cell's place is the test's.
fn deltacell(
    program: &Path,
    cwd: &Path,
    args: &[&str],
    xdg: Option<&Path>,
    tmp: Option<&Path>,
) -> Command {
    let mut cmd = Command::new(program);
    cmd.args(args).current_dir(cwd);
    for (key, v) in [("XDG_RUNTIME_DIR", xdg), ("TMPDIR", tmp)] {
        match v {
            Some(v) => cmd.env(key, v),
            None => cmd.env_remove(key),
        };
    }
    cmd
}

/// Runs `cmd` to its end (watchdog 300 s).
fn output(mut cmd: Command) -> Output {
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("{cmd:?} still running after 300 s");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    child.wait_with_output().unwrap()
}

/// (a) Everything of a running cell, under its root path and `/dev/shm/<prefix>*`,
/// belongs to the user and grants nothing to group or others (`mode & 0o077 == 0`),
/// the `global_mgmt` segment iceoryx2 creates `0666` included.
#[test]
fn every_file_of_a_running_cell_is_the_users_alone() {
    let d = tempfile::tempdir().unwrap();
    let xdg = private_tempdir(); // a usable runtime dir
    let name = unique("own_files");
    let cfg = cell_config(d.path(), &name, "");
    let out = d.path().join("out");
    let mut run = Proc::start(deltacell(
        &exe(),
        d.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--controller",
            "mbilc",
            "--iterations",
            "2000",
            "--out",
            out.to_str().unwrap(),
        ],
        Some(xdg.path()),
        None,
    ));
    run.wait_first_iteration(&out);

    let uid = my_uid();
    let private = xdg.path().join("deltacell");
    let mut files = Vec::new();
    walk(&private, &mut files);
    let below_root = files.len();
    let prefix = deltacell_msgs::Cell::prefix_of(&name);
    assert_eq!(prefix, format!("dc{uid}_{name}_"));
    files.extend(shm_files(&prefix));
    let mut seen = Vec::new();
    for f in &files {
        let Ok(m) = std::fs::symlink_metadata(f) else {
            continue; // removed meanwhile
        };
        seen.push(format!("{:04o} {}", m.mode() & 0o7777, f.display()));
        assert_eq!(m.uid(), uid, "{} belongs to uid {}", f.display(), m.uid());
        assert_eq!(
            m.mode() & 0o077,
            0,
            "{} has mode {:04o}",
            f.display(),
            m.mode() & 0o7777
        );
    }
    eprintln!("{}", seen.join("\n"));
    assert!(
        files.contains(&private.join("iceoryx2").join("nodes")),
        "root path under $XDG_RUNTIME_DIR/deltacell/iceoryx2: {seen:?}"
    );
    assert!(
        below_root > 8,
        "the cell's files are under its root path: {seen:?}"
    );
    assert!(
        files.len() - below_root > 8,
        "the cell's segments are in /dev/shm: {seen:?}"
    );
    assert!(
        files
            .iter()
            .any(|f| f.to_string_lossy().ends_with(".global_mgmt")),
        "{seen:?}"
    );
    assert_eq!(run.stop(), Some(0), "{}", run.text());
    // Nothing of the cell stays in shared memory.
    assert!(shm_files(&prefix).is_empty(), "{:?}", shm_files(&prefix));
}

/// A `deltacell` that `nobody` may run: this one if every folder above it lets
/// others through, else a copy in `dir` (mode 0755).
fn exe_for_nobody(dir: &Path) -> PathBuf {
    let exe = exe().canonicalize().unwrap();
    let open = exe
        .ancestors()
        .skip(1)
        .all(|a| std::fs::metadata(a).is_ok_and(|m| m.mode() & 0o001 != 0))
        && std::fs::metadata(&exe).is_ok_and(|m| m.mode() & 0o005 == 0o005);
    if open {
        return exe;
    }
    let bin = dir.join("bin");
    std::fs::create_dir(&bin).unwrap();
    std::fs::set_permissions(&bin, std::fs::Permissions::from_mode(0o755)).unwrap();
    let copy = bin.join("deltacell");
    std::fs::copy(&exe, &copy).unwrap();
    std::fs::set_permissions(&copy, std::fs::Permissions::from_mode(0o755)).unwrap();
    copy
}

/// A folder everybody may write to (for `nobody`'s config, output and temp dir).
fn open_tempdir() -> tempfile::TempDir {
    let d = tempfile::tempdir().unwrap();
    std::fs::set_permissions(d.path(), std::fs::Permissions::from_mode(0o777)).unwrap();
    d
}

/// `cmd` as `nobody` (uid and gid 65534, no supplementary groups, no HOME).
fn as_nobody(mut cmd: Command) -> Command {
    cmd.uid(NOBODY).gid(NOBODY).env_remove("HOME");
    cmd
}

/// (b) As root: `nobody` runs a cell of the same name while root's runs (b1), and
/// cannot open any of root's cell's shared memory segments for writing, nor look
/// into its root path (b2). As another user: prints why and returns.
#[test]
fn another_user_runs_the_same_cell_apart_and_cannot_open_its_memory() {
    if my_uid() != 0 {
        eprintln!("skipped: needs root to start a process as nobody (uid {NOBODY})");
        return;
    }
    let d = tempfile::tempdir().unwrap();
    let name = unique("two_users");
    let cfg = cell_config(d.path(), &name, "");
    // Root's cell, in root's own place, runs for minutes unless stopped.
    let (mut sup, out) = start_run(d.path(), &cfg, false, 5000);
    wait_first_iteration(&out, &mut sup);
    let root_prefix = deltacell_msgs::Cell::prefix_of(&name);
    assert_eq!(root_prefix, format!("dc0_{name}_"));
    let root_files = shm_files(&root_prefix);
    assert!(!root_files.is_empty());

    // b1: nobody's cell of the same name, in nobody's place (below a temp dir of
    // its own).
    let nd = open_tempdir();
    let program = exe_for_nobody(nd.path());
    eprintln!("nobody runs {}", program.display());
    let ncfg = cell_config(nd.path(), &name, "");
    std::fs::set_permissions(&ncfg, std::fs::Permissions::from_mode(0o644)).unwrap();
    // Its temp dir: short, as the cell's socket paths must stay within 107 bytes.
    let ntmp = nd.path().to_path_buf();
    let nout = nd.path().join("out");
    let o = output(as_nobody(deltacell(
        &program,
        nd.path(),
        &[
            "run",
            ncfg.to_str().unwrap(),
            "--controller",
            "pid",
            "--iterations",
            "2",
            "--out",
            nout.to_str().unwrap(),
        ],
        None,
        Some(&ntmp),
    )));
    assert!(o.status.success(), "nobody's cell: {}", stderr(&o));
    sup.still_running();
    let nprivate = ntmp.join(format!("deltacell-{NOBODY}"));
    let m = std::fs::symlink_metadata(&nprivate).unwrap();
    assert_eq!((m.uid(), m.mode() & 0o7777), (NOBODY, 0o700));
    assert!(nout.join("summary.json").exists());

    // b2: none of root's segments opens for writing as nobody, nor for reading.
    for f in &root_files {
        for redirect in ["3<>", "3<"] {
            let mut sh = Command::new("/bin/sh");
            sh.arg("-c")
                .arg(format!("exec {redirect}'{}'", f.display()))
                .current_dir("/");
            let o = output(as_nobody(sh));
            if f == &root_files[0] {
                eprintln!(
                    "nobody: exec {redirect}{}: {}",
                    f.display(),
                    stderr(&o).trim_end()
                );
            }
            assert!(
                !o.status.success() && stderr(&o).contains("Permission denied"),
                "nobody opened {} ({redirect}): {}",
                f.display(),
                stderr(&o)
            );
        }
    }
    // Nor does root's root path let nobody in.
    let root_path = deltacell_msgs::Cell::new(&name, 16)
        .root_path()
        .to_path_buf();
    assert!(root_path.exists(), "{}", root_path.display());
    let mut ls = Command::new("/bin/ls");
    ls.arg(&root_path).current_dir("/");
    let o = output(as_nobody(ls));
    assert!(!o.status.success(), "nobody listed {}", root_path.display());
    eprintln!(
        "nobody: ls {}: {}",
        root_path.display(),
        stderr(&o).trim_end()
    );
    drop(sup);
}

/// The refusal of a folder of the cell's place: exit 2, one line naming the path,
/// its owner and mode, and what to do; nothing started or written.
fn assert_refused(o: &Output, path: &Path, owner: &str, mode: &str, out: &Path) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    for needle in [
        path.display().to_string(),
        format!("owner {owner}"),
        format!("mode {mode}"),
        "remove it or set [cell] ipc_dir".to_string(),
    ] {
        assert!(err.contains(&needle), "no {needle:?} in: {err}");
    }
    assert!(!err.contains("Failure::"), "{err}");
    assert!(!out.exists(), "nothing written");
    eprintln!("{}", err.trim_end());
}

/// (c) The cell's folder pre-created with another mode, or (as root) another owner,
/// is refused by `deltacell run` and by a role started by hand, and never used.
#[test]
fn a_cell_folder_of_another_owner_or_mode_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let name = unique("refused");
    let cfg = cell_config(d.path(), &name, "");
    let out = d.path().join("out");
    let uid = my_uid();
    let me = if uid == 0 {
        "uid 0 (root)".to_string()
    } else {
        format!("uid {uid}")
    };
    let args = [
        "run",
        cfg.to_str().unwrap(),
        "--iterations",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];

    // The temp dir's `deltacell-<uid>`, open to the group and others.
    let tmp = tempfile::tempdir().unwrap();
    let private = tmp.path().join(format!("deltacell-{uid}"));
    std::fs::create_dir(&private).unwrap();
    std::fs::set_permissions(&private, std::fs::Permissions::from_mode(0o755)).unwrap();
    let o = output(deltacell(&exe(), d.path(), &args, None, Some(tmp.path())));
    assert_refused(&o, &private, &me, "0755", &out);
    assert!(
        std::fs::read_dir(&private).unwrap().next().is_none(),
        "nothing made in it"
    );
    // A role started by hand says the same.
    let o = output(deltacell(
        &exe(),
        d.path(),
        &["controller", "--config", cfg.to_str().unwrap()],
        None,
        Some(tmp.path()),
    ));
    assert_refused(&o, &private, &me, "0755", &out);

    // `$XDG_RUNTIME_DIR/deltacell` of mode 0770.
    let xdg = private_tempdir();
    let private = xdg.path().join("deltacell");
    std::fs::create_dir(&private).unwrap();
    std::fs::set_permissions(&private, std::fs::Permissions::from_mode(0o770)).unwrap();
    let o = output(deltacell(&exe(), d.path(), &args, Some(xdg.path()), None));
    assert_refused(&o, &private, &me, "0770", &out);

    if uid != 0 {
        eprintln!("another owner: skipped, needs root to give a folder to nobody");
        return;
    }
    // Another user's `deltacell-0`, even of mode 0700: root does not use it either.
    let tmp = tempfile::tempdir().unwrap();
    let private = tmp.path().join("deltacell-0");
    std::fs::create_dir(&private).unwrap();
    std::fs::set_permissions(&private, std::fs::Permissions::from_mode(0o700)).unwrap();
    std::os::unix::fs::chown(&private, Some(NOBODY), Some(NOBODY)).unwrap();
    let o = output(deltacell(&exe(), d.path(), &args, None, Some(tmp.path())));
    assert_refused(
        &o,
        &private,
        &format!("uid {NOBODY} (nobody)"),
        "0700",
        &out,
    );
    assert!(std::fs::read_dir(&private).unwrap().next().is_none());
}

/// `[cell] ipc_dir` puts the cell's root path there (made if missing); a path that
/// is not a folder is refused in one line naming it.
#[test]
fn ipc_dir_moves_the_cell() {
    let d = tempfile::tempdir().unwrap();
    let name = unique("ipc_dir");
    let ipc = d.path().join("ipc");
    let cfg = cell_config(
        d.path(),
        &name,
        &format!("[cell]\nipc_dir = \"{}\"\n", ipc.display()),
    );
    let out = d.path().join("out");
    let o = output(deltacell(
        &exe(),
        d.path(),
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
        None,
        None,
    ));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(ipc.join("nodes").is_dir() && ipc.join("services").is_dir());
    assert!(out.join("summary.json").exists());

    // A file where the folder should be.
    std::fs::remove_dir_all(&ipc).unwrap();
    std::fs::write(&ipc, "").unwrap();
    let out = d.path().join("out2");
    let o = output(deltacell(
        &exe(),
        d.path(),
        &["run", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()],
        None,
        None,
    ));
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains(&ipc.display().to_string()) && err.contains("not a folder"),
        "{err}"
    );
    assert!(!out.exists());
    eprintln!("{}", err.trim_end());
}
