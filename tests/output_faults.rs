//! Output faults (issue #9): an output folder that cannot be written is refused
//! before anything starts (exit 2, one line naming it); a disk that fills up while
//! the cell runs (a file of the run is a symbolic link to /dev/full, or the folder
//! a tiny tmpfs) makes the logger name the file and the OS error and safe-stop the
//! cell: exit 1, no panic, no process left, and what was complete before stays
//! complete and parseable. `deltacell sim` (the same writer) likewise.
//!
//! Each test runs its own cell (own name) in its own temporary folder.

mod common;

use std::fs;
use std::os::unix::fs::{PermissionsExt, symlink};
use std::path::{Path, PathBuf};
use std::process::Command;

use common::cell::{Supervisor, assert_all_gone, cell_config, unique};
use common::{mbilc_args, run, sim_mbilc, stderr, summary};

const ENOSPC: &str = "No space left on device (os error 28)";

/// A tmpfs mounted (by root) on a folder for the life of the value.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// Mounts a tmpfs with `options` on `at`, or says why not (not root, no
    /// mount permission in this container) and gives None.
    fn mount(at: &Path, options: &str) -> Option<Self> {
        fs::create_dir_all(at).unwrap();
        let r = Command::new("mount")
            .args(["-t", "tmpfs", "-o", options, "tmpfs"])
            .arg(at)
            .output();
        match r {
            Ok(o) if o.status.success() => Some(Self(at.to_path_buf())),
            Ok(o) => {
                eprintln!(
                    "skipped: cannot mount a tmpfs: {}",
                    String::from_utf8_lossy(&o.stderr).trim()
                );
                None
            }
            Err(e) => {
                eprintln!("skipped: cannot run mount: {e}");
                None
            }
        }
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// True if a file can be created in `dir` (root ignores permission bits).
fn writable(dir: &Path) -> bool {
    let probe = dir.join("probe");
    let ok = fs::write(&probe, "x").is_ok();
    let _ = fs::remove_file(&probe);
    ok
}

/// `out` with `file` a symbolic link to /dev/full (the disk is full for it).
fn full_disk_for(out: &Path, file: &str) {
    fs::create_dir_all(out).unwrap();
    symlink("/dev/full", out.join(file)).unwrap();
}

/// `deltacell run <cfg> --controller mbilc --iterations N --out <out>`.
fn start(dir: &Path, cfg: &Path, iterations: u32, out: &Path) -> Supervisor {
    let args = mbilc_args("run", cfg, iterations, out);
    Supervisor::start(dir, &args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The run of a file on a full disk: exit 1, the supervisor names the logger, the
/// file and the OS error, nothing panicked, no process of the cell is left, and
/// summary.json parses and says why. Returns the summary's iterations.
fn assert_safe_stopped(sup: &mut Supervisor, pids: &[u32], out: &Path, file: &str) -> usize {
    let code = sup.wait();
    let text = sup.text();
    assert_eq!(code, Some(1), "{text}");
    let logger = pids[0];
    let line = format!(
        "logger (pid {logger}) safe stop: writing {}: {ENOSPC}",
        out.join(file).display()
    );
    assert!(text.contains(&line), "expected `{line}` in:\n{text}");
    assert!(!text.contains("panicked"), "{text}");
    assert_all_gone(pids);
    let s = summary(out);
    let c = &s["controllers"][0];
    let failure = c["failure"].as_str().unwrap_or_else(|| panic!("{s}"));
    assert!(
        failure.contains(file) && failure.contains(ENOSPC),
        "{failure}"
    );
    c["iterations"].as_array().unwrap().len()
}

/// Lines of a text file.
fn lines(path: &Path) -> usize {
    fs::read_to_string(path).unwrap().lines().count()
}

fn assert_refused(o: &std::process::Output, folder: &Path) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    let named = format!("output folder {}: cannot create it: ", folder.display());
    assert!(err.contains(&named), "expected `{named}` in: {err}");
    assert!(err.contains("(os error "), "{err}");
    assert!(!err.contains("started"), "nothing started: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        o.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}

/// `run` and `sim` of `cfg`'s MB-ILC for one iteration into `out`, in that order.
fn run_and_sim_one_iteration(dir: &Path, cfg: &Path, out: &Path) -> Vec<std::process::Output> {
    ["run", "sim"]
        .into_iter()
        .map(|cmd| {
            run(
                dir,
                &[
                    cmd,
                    cfg.to_str().unwrap(),
                    "--controller",
                    "mbilc",
                    "--iterations",
                    "1",
                    "--out",
                    out.to_str().unwrap(),
                ],
            )
        })
        .collect()
}

#[test]
fn an_output_folder_that_cannot_be_made_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("out_not_dir"), "");
    // Its parent is a file.
    fs::write(dir.path().join("file"), "").unwrap();
    let out = dir.path().join("file").join("out");
    for o in run_and_sim_one_iteration(dir.path(), &cfg, &out) {
        assert_refused(&o, &out);
        assert!(stderr(&o).contains("Not a directory (os error 20)"));
    }
}

#[test]
fn a_read_only_output_folder_is_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("out_ro"), "");
    let ro = dir.path().join("ro");
    fs::create_dir(&ro).unwrap();
    fs::set_permissions(&ro, fs::Permissions::from_mode(0o555)).unwrap();
    // Root writes through permission bits: a read-only tmpfs then.
    let _mount = if writable(&ro) {
        match Tmpfs::mount(&ro, "ro,size=16k") {
            Some(m) => Some(m),
            None => return,
        }
    } else {
        None
    };
    assert!(!writable(&ro));
    let out = ro.join("out");
    for o in run_and_sim_one_iteration(dir.path(), &cfg, &out) {
        assert_refused(&o, &out);
    }
}

#[test]
fn run_with_trace_csv_on_a_full_disk_safe_stops_and_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("full_trace"), "");
    let out = dir.path().join("out");
    full_disk_for(&out, "trace.csv");
    let mut sup = start(dir.path(), &cfg, 3, &out);
    let pids = sup.pids();
    let done = assert_safe_stopped(&mut sup, &pids, &out, "trace.csv");
    // iterations.csv holds exactly the summary's iterations (none got past the
    // trace), under its header.
    assert_eq!(done, 0);
    assert_eq!(lines(&out.join("iterations.csv")), 1 + done);
    // The logger said it too, as it exited.
    assert!(
        sup.text().contains(&format!(
            "logger: writing {}: {ENOSPC}",
            out.join("trace.csv").display()
        )),
        "{}",
        sup.text()
    );
}

#[test]
fn run_with_iterations_csv_on_a_full_disk_safe_stops_and_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("full_iter"), "");
    let out = dir.path().join("out");
    full_disk_for(&out, "iterations.csv");
    let mut sup = start(dir.path(), &cfg, 3, &out);
    let pids = sup.pids();
    let done = assert_safe_stopped(&mut sup, &pids, &out, "iterations.csv");
    assert_eq!(done, 0);
    // No CSV is written after the fault: trace.csv has no row of an iteration the
    // summary does not have.
    assert_eq!(fs::read(out.join("trace.csv")).unwrap().len(), 0);
}

#[test]
fn run_with_latency_json_on_a_full_disk_safe_stops_and_keeps_the_iterations() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("full_latency"), "");
    let out = dir.path().join("out");
    // latency.json is replaced whole (a temporary file renamed over it): the
    // temporary file is the one the disk has no room for.
    full_disk_for(&out, "latency.json.tmp");
    let mut sup = start(dir.path(), &cfg, 2, &out);
    let pids = sup.pids();
    let done = assert_safe_stopped(&mut sup, &pids, &out, "latency.json");
    // Written at the end of the controller's run: every iteration made it.
    assert_eq!(done, 2);
    assert_eq!(lines(&out.join("iterations.csv")), 1 + done);
    assert!(!out.join("latency.json").exists());
    assert!(
        !out.join("latency.json.tmp").exists(),
        "the temporary file went"
    );
}

#[test]
fn sim_with_a_full_disk_names_the_file_and_keeps_a_parseable_summary() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("sim_full"), "");
    for file in ["trace.csv", "iterations.csv"] {
        let out = dir.path().join(format!("out_{file}"));
        full_disk_for(&out, file);
        let o = sim_mbilc(dir.path(), &cfg, 2, &out);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{err}");
        let line = format!(
            "deltacell: error: writing {}: {ENOSPC}",
            out.join(file).display()
        );
        assert!(err.contains(&line), "expected `{line}` in: {err}");
        assert!(!err.contains("panicked"), "{err}");
        let s = summary(&out);
        let c = &s["controllers"][0];
        let failure = c["failure"].as_str().unwrap_or_else(|| panic!("{s}"));
        assert!(
            failure.contains(file) && failure.contains(ENOSPC),
            "{failure}"
        );
        assert_eq!(c["iterations"].as_array().unwrap().len(), 0);
        if file == "trace.csv" {
            assert_eq!(lines(&out.join("iterations.csv")), 1);
        }
    }
}

/// `sim` writes run.mcap from a thread of its own while the controllers run: a
/// record that cannot be written is named once the run ends, and the run's other
/// files are whole.
#[test]
fn sim_with_run_mcap_on_a_full_disk_names_it_and_keeps_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("sim_mcap_full"), "");
    let out = dir.path().join("out");
    full_disk_for(&out, "run.mcap");
    let o = sim_mbilc(dir.path(), &cfg, 2, &out);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("deltacell: error: writing")
            && err.contains(&out.join("run.mcap").display().to_string())
            && err.contains(ENOSPC),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    let s = summary(&out);
    let c = &s["controllers"][0];
    assert!(c["failure"].is_null(), "{s}");
    assert_eq!(c["iterations"].as_array().unwrap().len(), 2);
    assert_eq!(lines(&out.join("iterations.csv")), 3);
}

/// The rows of `trace.csv` text of iteration `k`, with the header.
fn trace_of(text: &str, k: &str) -> String {
    let mut l = text.lines();
    let mut s = format!("{}\n", l.next().unwrap());
    for row in l.filter(|r| r.split(',').nth(1) == Some(k)) {
        s.push_str(row);
        s.push('\n');
    }
    s
}

/// A disk that fills up mid-run, for real: a tmpfs with room for the first traced
/// iteration but not the second (iterations 1 and 4 traced). `run` and `sim` stop
/// at iteration 4 with the first three complete in every file, trace.csv cut back
/// to its last complete row.
#[test]
fn a_disk_that_fills_up_mid_run_leaves_the_complete_iterations() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(
        dir.path(),
        &unique("tmpfs_full"),
        "[output]\ntrace_iterations = [1]\nmcap = false\n",
    );
    // What a run writes, on a roomy disk.
    let reference = dir.path().join("reference");
    let o = sim_mbilc(dir.path(), &cfg, 4, &reference);
    assert!(o.status.success(), "{}", stderr(&o));
    let trace = fs::read_to_string(reference.join("trace.csv")).unwrap();
    let first = trace_of(&trace, "1");
    assert!(first.len() > 128 * 1024, "{} bytes", first.len());
    // Room for iteration 1's trace and the small files, not for iteration 4's.
    let size_k = (first.len() / 1024) + 64;
    let opts = format!("size={size_k}k");

    let Some(_run_disk) = Tmpfs::mount(&dir.path().join("run"), &opts) else {
        return;
    };
    let out = dir.path().join("run").join("out");
    let mut sup = start(dir.path(), &cfg, 4, &out);
    let pids = sup.pids();
    let done = assert_safe_stopped(&mut sup, &pids, &out, "trace.csv");
    assert_eq!(done, 3);
    assert_eq!(lines(&out.join("iterations.csv")), 1 + done);
    assert_eq!(
        fs::read_to_string(out.join("iterations.csv")).unwrap(),
        fs::read_to_string(reference.join("iterations.csv"))
            .unwrap()
            .lines()
            .take(1 + done)
            .map(|l| format!("{l}\n"))
            .collect::<String>()
    );
    assert!(
        fs::read_to_string(out.join("trace.csv")).unwrap() == first,
        "trace.csv is iteration 1's rows, no partial row"
    );

    let Some(_sim_disk) = Tmpfs::mount(&dir.path().join("sim"), &opts) else {
        return;
    };
    let out = dir.path().join("sim").join("out");
    let o = sim_mbilc(dir.path(), &cfg, 4, &out);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!(
            "writing {}: {ENOSPC}",
            out.join("trace.csv").display()
        )),
        "{err}"
    );
    let s = summary(&out);
    assert_eq!(
        s["controllers"][0]["iterations"].as_array().unwrap().len(),
        3
    );
    assert!(
        s["controllers"][0]["failure"]
            .as_str()
            .unwrap()
            .contains("trace.csv")
    );
    assert_eq!(lines(&out.join("iterations.csv")), 4);
    assert!(fs::read_to_string(out.join("trace.csv")).unwrap() == first);
}
