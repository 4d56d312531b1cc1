//! `deltacell replay` (issue #30, part 5) with the real binary: a fresh lockstep
//! run of the three controllers replays identical to the bit; a changed gain is
//! found (RMS, first differing cycle); a `run.mcap` a killed logger left is
//! recovered and replayed; bad input is one line and exit 2.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::Output;

use common::cell::{cell_config, unique};
use common::{run, run_config, stderr};

/// Samples per iteration of the test cell (delta-model's Case 1, 0.8 s at 1 kHz).
const N: u64 = 800;
const ITERATIONS: u32 = 2;

/// A lockstep run of the three controllers, `ITERATIONS` iterations, in `dir`.
fn fresh_run(dir: &Path, tag: &str) -> PathBuf {
    let cfg = cell_config(dir, &unique(tag), "");
    let (o, out) = run_config(dir, "run", &cfg, ITERATIONS, "run");
    assert!(o.status.success(), "run: {}", stderr(&o));
    out
}

fn replay(dir: &Path, args: &[&str]) -> Output {
    let mut all = vec!["replay"];
    all.extend_from_slice(args);
    run(dir, &all)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn a_fresh_run_replays_identical_to_the_bit() {
    let dir = tempfile::tempdir().unwrap();
    let out = fresh_run(dir.path(), "rp_same");
    let json = dir.path().join("replay.json");
    let o = replay(
        dir.path(),
        &[out.to_str().unwrap(), "--json", json.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = stdout(&o);
    let cycles = 3 * u64::from(ITERATIONS) * N;
    assert_eq!(
        text,
        format!(
            "replay: identical to the bit: {cycles} cycles, {} iterations, 3 controller(s)\n",
            3 * ITERATIONS
        )
    );
    let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["identical"], true);
    assert_eq!(v["cycles"], cycles);
    assert_eq!(v["recovered"], serde_json::Value::Null);
    // One controller alone.
    let o = replay(dir.path(), &[out.to_str().unwrap(), "--controller", "pid"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stdout(&o).ends_with(", 1 controller(s)\n"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn another_mbilc_gain_is_reported_with_its_first_differing_cycle() {
    let dir = tempfile::tempdir().unwrap();
    let out = fresh_run(dir.path(), "rp_kp");
    let json = dir.path().join("replay.json");
    let o = replay(
        dir.path(),
        &[
            out.to_str().unwrap(),
            "--set",
            "controller.mbilc.kp=601",
            "--json",
            json.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.starts_with("replay: differs: "), "{text}");
    assert!(text.contains("first: mbilc iteration 1 sample "), "{text}");
    let v: serde_json::Value = serde_json::from_str(&fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["identical"], false);
    assert_eq!(v["settings"][0], "controller.mbilc.kp=601");
    for c in v["controllers"].as_array().unwrap() {
        for it in c["iterations"].as_array().unwrap() {
            let changed = c["controller"] == "mbilc";
            assert_eq!(it["differing"].as_u64().unwrap() > 0, changed, "{c}");
            assert_eq!(it["rms_nm"].as_f64().unwrap() > 0.0, changed, "{c}");
            assert_eq!(it["first"].is_object(), changed, "{c}");
        }
    }
    let first = &v["controllers"][0]["iterations"][0]["first"];
    assert_eq!(first["iteration"], 1);
    assert!(first["joint"].as_u64().unwrap() < 3);
    // Only the changed controller.
    let o = replay(
        dir.path(),
        &[
            out.to_str().unwrap(),
            "--set",
            "controller.mbilc.kp=601",
            "--controller",
            "mbilc",
        ],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("iterations, 1 controller(s); first: mbilc"),
        "{}",
        stdout(&o)
    );
}

#[test]
fn a_run_mcap_a_killed_logger_left_is_recovered_and_replayed() {
    let dir = tempfile::tempdir().unwrap();
    let out = fresh_run(dir.path(), "rp_cut");
    let file = out.join("run.mcap");
    let bytes = fs::read(&file).unwrap();
    // As a killed logger leaves it: no summary, no footer, the last chunk cut
    // short (somewhere in the second controller's run).
    let cut = &bytes[..bytes.len() / 2];
    fs::write(&file, cut).unwrap();
    let o = replay(dir.path(), &[out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = stdout(&o);
    assert_eq!(text.lines().count(), 1, "{text}");
    assert!(
        text.contains("was recovered (its logger was lost)"),
        "{text}"
    );
    assert!(text.contains("replay: identical to the bit: "), "{text}");
    // The folder is not written to: the copy was recovered.
    assert_eq!(fs::read(&file).unwrap(), cut);
}

/// One line on stderr, nothing on stdout, exit 2.
fn refused(dir: &Path, args: &[&str], says: &str) {
    let o = replay(dir, args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(o.stdout.is_empty(), "{args:?}: {}", stdout(&o));
    assert_eq!(err.lines().count(), 1, "{args:?}: {err}");
    assert!(err.contains(says), "{args:?}: expected {says:?} in {err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_input_is_one_line_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out = fresh_run(dir.path(), "rp_bad");
    let run_dir = out.to_str().unwrap();
    let missing = dir.path().join("nothing");
    refused(
        dir.path(),
        &[missing.to_str().unwrap()],
        "no such run folder",
    );
    let empty = dir.path().join("empty");
    fs::create_dir(&empty).unwrap();
    refused(dir.path(), &[empty.to_str().unwrap()], "no run.mcap");
    refused(
        dir.path(),
        &[run_dir, "--controller", "nope"],
        "no such controller",
    );
    refused(
        dir.path(),
        &[run_dir, "--set", "controller.mbilc.kp=-1"],
        "kp",
    );
    refused(
        dir.path(),
        &[run_dir, "--set", "no.such.key=1"],
        "no.such.key",
    );
    refused(dir.path(), &[run_dir, "--set", "novalue"], "novalue");
    // Another format version (the session record's, same length).
    let file = out.join("run.mcap");
    let bytes = fs::read(&file).unwrap();
    // MCAP metadata: the key, then the value's u32 length and its bytes.
    let ours = env!("CARGO_PKG_VERSION").as_bytes();
    let mut entry = b"deltacell_version".to_vec();
    entry.extend_from_slice(&(ours.len() as u32).to_le_bytes());
    entry.extend_from_slice(ours);
    let at = bytes
        .windows(entry.len())
        .position(|w| w == entry.as_slice())
        .map(|p| p + entry.len() - ours.len())
        .expect("the version in the session record");
    let mut other = bytes.clone();
    other[at..at + ours.len()].fill(b'9');
    fs::write(&file, other).unwrap();
    refused(dir.path(), &[run_dir], "this replay reads deltacell");
}
