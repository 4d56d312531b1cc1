//! Helpers shared by the integration tests: run the real `deltacell` binary with a
//! watchdog, in a scratch folder of its own.

#![allow(dead_code)]

pub mod cell;
pub mod load;
pub mod udp;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The binary under test.
pub fn exe() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_deltacell"))
}

/// The repository root (for `configs/`).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A scenario file of the repository.
pub fn config(name: &str) -> PathBuf {
    root().join("configs").join(name)
}

/// Runs `deltacell args…` in `cwd`, killing it if it outlives `limit` (a hang is a
/// failure, not a stuck CI job).
pub fn run_in(cwd: &Path, args: &[&str], limit: Duration) -> Output {
    let mut child = Command::new(exe())
        .args(args)
        .current_dir(cwd)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn deltacell");
    let start = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "deltacell {args:?} still running after {limit:?}; stderr: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Runs with a generous watchdog.
pub fn run(cwd: &Path, args: &[&str]) -> Output {
    run_in(cwd, args, Duration::from_secs(600))
}

/// Runs `deltacell sim configs/<config> --out <dir>/<out> extra…`; returns the
/// output and the run folder.
pub fn sim(dir: &Path, config_name: &str, out: &str, extra: &[&str]) -> (Output, PathBuf) {
    let cfg = config(config_name);
    let out = dir.join(out);
    let mut args = vec!["sim", cfg.to_str().unwrap(), "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    (run(dir, &args), out)
}

/// `<command> <cfg> --controller mbilc --iterations N --out <out>` (`sim` or `run`).
pub fn mbilc_args(command: &str, cfg: &Path, iterations: u32, out: &Path) -> Vec<String> {
    [
        command,
        cfg.to_str().unwrap(),
        "--controller",
        "mbilc",
        "--iterations",
        &iterations.to_string(),
        "--out",
        out.to_str().unwrap(),
    ]
    .map(str::to_string)
    .to_vec()
}

/// `deltacell sim <cfg> --controller mbilc --iterations N --out <out>`.
pub fn sim_mbilc(dir: &Path, cfg: &Path, iterations: u32, out: &Path) -> Output {
    let args = mbilc_args("sim", cfg, iterations, out);
    run(dir, &args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Reads a run's `latency.json`.
pub fn latency(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("latency.json")).expect("latency.json");
    serde_json::from_str(&text).expect("latency.json is JSON")
}

/// Runs `deltacell <cmd> <cfg> --iterations N --out <dir>/<out>` and returns its
/// output and the output folder.
pub fn run_config(
    dir: &Path,
    cmd: &str,
    cfg: &Path,
    iterations: u32,
    out: &str,
) -> (Output, PathBuf) {
    let out = dir.join(out);
    let n = iterations.to_string();
    let r = run(
        dir,
        &[
            cmd,
            cfg.to_str().unwrap(),
            "--iterations",
            &n,
            "--out",
            out.to_str().unwrap(),
        ],
    );
    (r, out)
}

/// `sim` of `cfg` for `iterations` gives what the lockstep run in `ran` wrote:
/// byte-identical `trace.csv` and `iterations.csv`, the same `summary.json` but
/// for its mode.
pub fn assert_same_as_sim(dir: &Path, cfg: &Path, iterations: u32, ran: &Path) {
    let (s, so) = run_config(dir, "sim", cfg, iterations, "sim");
    assert!(s.status.success(), "{}", stderr(&s));
    for f in ["trace.csv", "iterations.csv"] {
        assert!(
            std::fs::read(ran.join(f)).unwrap() == std::fs::read(so.join(f)).unwrap(),
            "{f} differs from sim's"
        );
    }
    let (mut a, b) = (summary(ran), summary(&so));
    assert_eq!(a["mode"], "lockstep");
    a["mode"] = "sim".into();
    assert_eq!(a, b);
}

/// Reads `summary.json` of a run folder.
pub fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// RMSE (mm) along `axis` of controller `name` at iteration `k` (1-based).
pub fn rmse(summary: &serde_json::Value, name: &str, k: usize, axis: &str) -> f64 {
    let c = summary["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap_or_else(|| panic!("no controller {name}"));
    let it = &c["iterations"][k - 1];
    assert_eq!(it["k"].as_u64(), Some(k as u64));
    it["rmse_mm"][axis].as_f64().unwrap()
}

/// A bad-input failure: exit 2 and one line on stderr that contains `needle`.
pub fn assert_bad_input(o: &Output, needle: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    assert!(err.starts_with("deltacell: error: "), "{err}");
    assert!(err.contains(needle), "{needle:?} not in: {err}");
}
