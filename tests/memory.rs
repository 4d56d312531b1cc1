//! `[[controller]] memory = "FILE"`: the learning survives a restart. A run of 45
//! iterations, then 45 more from the memory file, gives the rows 46–90 of one run
//! of 90 in `iterations.csv`, to the byte, in `sim` and in `run` (lockstep); a
//! memory from another path, a garbage file and a memory on a pid are refused in
//! one line (exit 2); a missing file is a first run, said on stderr.

mod common;

use std::path::Path;
use std::process::Output;

use common::cell::unique;
use common::{config, run, stderr};

/// `deltacell <args…>` in `dir`, its output and its `iterations.csv`.
fn cell(dir: &Path, args: &[&str], out: &str) -> (Output, String) {
    let out_dir = dir.join(out);
    let mut all: Vec<&str> = args.to_vec();
    all.extend(["--out", out_dir.to_str().unwrap()]);
    let o = run(dir, &all);
    let csv = std::fs::read_to_string(out_dir.join("iterations.csv")).unwrap_or_default();
    (o, csv)
}

/// The data rows of `csv` from its `from`-th (1-based).
fn rows_from(csv: &str, from: usize) -> Vec<&str> {
    csv.lines().skip(from).collect()
}

/// 45 iterations with `memory`, then the rest of `[cell] iterations` = 90 from
/// it, against one run of 90: rows 46–90 equal to the byte.
fn resumed_equals_uninterrupted(command: &str, extra: &[&str], controller: &str) {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config("case1.toml");
    let memory = format!("controller.{controller}.memory=learned.mem");
    let mut base = vec![command, cfg.to_str().unwrap(), "--controller", controller];
    base.extend_from_slice(extra);
    let (o, whole) = cell(dir.path(), &base, "whole");
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(whole.lines().count(), 91, "{whole}");

    let mut with_memory = base.clone();
    with_memory.extend(["--set", &memory]);
    let mut first = with_memory.clone();
    first.extend(["--iterations", "45"]);
    let (o, part1) = cell(dir.path(), &first, "part1");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("memory learned.mem not found: first run, learning from zero"),
        "{}",
        stderr(&o)
    );
    assert!(dir.path().join("learned.mem").is_file());
    assert_eq!(rows_from(&part1, 1), rows_from(&whole, 1)[..45]);

    let (o, part2) = cell(dir.path(), &with_memory, "part2");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("ends at iteration 45: continuing at iteration 46"),
        "{}",
        stderr(&o)
    );
    assert_eq!(part2.lines().next(), whole.lines().next(), "the header");
    let resumed = rows_from(&part2, 1);
    assert_eq!(resumed.len(), 45);
    assert!(resumed[0].starts_with(&format!("{controller},{controller},46,")));
    assert_eq!(resumed, rows_from(&whole, 46), "rows 46–90, to the byte");
}

#[test]
fn sim_45_then_45_from_the_memory_equal_rows_46_to_90_of_one_run_of_90() {
    // The fitted Case 1 as shipped (2000 samples per iteration).
    resumed_equals_uninterrupted("sim", &[], "mbilc");
    resumed_equals_uninterrupted("sim", &[], "pdilc");
}

#[test]
fn run_lockstep_45_then_45_from_the_memory_equal_rows_46_to_90_of_one_run_of_90() {
    // Case 1 with 0.3 s legs (600 samples per iteration) to keep the process
    // set's 3 × 90 iterations short; its own cell name.
    let name = format!("cell.name={}", unique("memory"));
    let extra = [
        "--mode",
        "lockstep",
        "--set",
        &name,
        "--set",
        "trajectory.out_duration_s=0.3",
        "--set",
        "trajectory.back_duration_s=0.3",
    ];
    resumed_equals_uninterrupted("run", &extra, "mbilc");
}

/// `sim` of case1's mbilc with `sets`, which must be refused in one line
/// naming `expected`.
fn refused(dir: &Path, sets: &[&str], expected: &str) {
    let cfg = config("case1.toml");
    let mut args = vec!["sim", cfg.to_str().unwrap(), "--iterations", "2"];
    for s in sets {
        args.extend(["--set", s]);
    }
    let (o, _) = cell(dir, &args, "refused");
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(expected), "{err}");
}

#[test]
fn a_memory_of_another_path_a_garbage_file_and_a_pid_s_memory_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config("case1.toml");
    let (o, _) = cell(
        dir.path(),
        &[
            "sim",
            cfg.to_str().unwrap(),
            "--controller",
            "mbilc",
            "--iterations",
            "2",
            "--set",
            "controller.mbilc.memory=m.mem",
        ],
        "first",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    refused(
        dir.path(),
        &[
            "controller.mbilc.memory=m.mem",
            "trajectory.end_m=[0.1, 0.0, -0.37]",
            "cell.iterations=4",
        ],
        "learned on another path, period or samples: trajectory.end_m[0] is 0.15 in the file, 0.1 here",
    );
    refused(
        dir.path(),
        &[
            "controller.mbilc.memory=m.mem",
            "cell.period_s=0.002",
            "cell.iterations=4",
        ],
        "cell.period_s is 0.001 in the file, 0.002 here",
    );
    // Already at the last iteration: nothing to run.
    refused(
        dir.path(),
        &["controller.mbilc.memory=m.mem", "cell.iterations=2"],
        "is at iteration 2 already",
    );
    std::fs::write(
        dir.path().join("torn.mem"),
        b"DCILCMEM\x01\x00\x00\x00garbage",
    )
    .unwrap();
    refused(
        dir.path(),
        &["controller.mbilc.memory=torn.mem"],
        "not a learning memory file of this version",
    );
    refused(
        dir.path(),
        &["controller.pid.memory=p.mem"],
        "`controller[1].memory`: a pid learns nothing to keep",
    );
}
