//! `deltacell plot` and `deltacell report` end to end: the real binary on the
//! folders `sim` and `run` write (lockstep, realtime, stopped early), the figures
//! checked as files (there, non-empty, SVG or PNG), the tables and `index.html`
//! checked as text, and bad input refused with one line, exit 2, nothing written.

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::cell::{cell_config, cell_config_from, unique};
use common::{assert_bad_input, config, exe, run, run_config, sim, stderr};

const PNG_MAGIC: &[u8] = b"\x89PNG\r\n\x1a\n";

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn path_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The figures every run folder gets: the iteration figure, and three per controller.
fn figures_of(controllers: &[&str], ext: &str) -> Vec<String> {
    let mut f = vec![format!("errors.{ext}")];
    for c in controllers {
        for kind in ["tracking", "torques", "path"] {
            f.push(format!("{kind}-{c}.{ext}"));
        }
    }
    f
}

/// Every file of `dir` is one of `expected`, and each of `expected` is there,
/// non-empty and of its format (no temporary file left over).
fn assert_figures(dir: &Path, expected: &[String]) {
    let mut found: Vec<String> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    found.sort();
    let mut want = expected.to_vec();
    want.sort();
    assert_eq!(found, want, "files in {}", dir.display());
    for name in expected {
        let bytes = std::fs::read(dir.join(name)).unwrap();
        assert!(bytes.len() > 1000, "{name}: {} bytes", bytes.len());
        if name.ends_with(".svg") {
            let text = String::from_utf8(bytes).unwrap();
            assert!(
                text.trim_start().starts_with("<svg"),
                "{name}: {}",
                &text[..80]
            );
            assert!(text.trim_end().ends_with("</svg>"), "{name}: not closed");
        } else {
            assert!(bytes.starts_with(PNG_MAGIC), "{name}: no PNG signature");
        }
    }
}

fn plot(dir: &Path, run_dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["plot", path_str(run_dir)];
    args.extend_from_slice(extra);
    run(dir, &args)
}

fn report(dir: &Path, run_dir: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["report", path_str(run_dir)];
    args.extend_from_slice(extra);
    run(dir, &args)
}

#[test]
fn plot_draws_every_figure_of_a_sim_folder_as_svg_and_as_png() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(dir.path(), "case1.toml", "case1", &["--iterations", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = plot(dir.path(), &out, &[]);
    assert!(p.status.success(), "{}", stderr(&p));
    assert!(stderr(&p).is_empty(), "{}", stderr(&p));
    let names = ["mbilc", "pid", "pdilc"];
    assert_figures(&out.join("figures"), &figures_of(&names, "svg"));
    assert!(stdout(&p).contains("wrote 10 figures"), "{}", stdout(&p));
    let svg = std::fs::read_to_string(out.join("figures/errors.svg")).unwrap();
    for text in ["RMSE", "MaxAE", "iteration k", "mbilc", "pid", "pdilc"] {
        assert!(svg.contains(text), "errors.svg lacks {text:?}");
    }
    let png_dir = dir.path().join("png");
    let p = plot(
        dir.path(),
        &out,
        &["--format", "png", "--out", path_str(&png_dir)],
    );
    assert!(p.status.success(), "{}", stderr(&p));
    assert_figures(&png_dir, &figures_of(&names, "png"));
}

#[test]
fn plot_marks_the_payload_step_and_says_so_when_the_config_is_gone() {
    let dir = tempfile::tempdir().unwrap();
    let extra = ["--controller", "mbilc", "--iterations", "31"];
    let (o, out) = sim(dir.path(), "case2.toml", "case2", &extra);
    assert!(o.status.success(), "{}", stderr(&o));
    let p = plot(dir.path(), &out, &[]);
    assert!(p.status.success(), "{}", stderr(&p));
    let svg = std::fs::read_to_string(out.join("figures/errors.svg")).unwrap();
    assert!(svg.contains("+0.2 kg (k = 30)"), "no payload mark");

    // The same run from a config that is then removed: drawn without the mark.
    let cfg = cell_config_from("case2.toml", dir.path(), &unique("gone"), "");
    let (o, out) = run_config(dir.path(), "sim", &cfg, 31, "gone");
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_file(&cfg).unwrap();
    let p = plot(dir.path(), &out, &[]);
    assert!(p.status.success(), "{}", stderr(&p));
    let err = stderr(&p);
    assert!(
        err.contains("warning") && err.contains(path_str(&cfg)) && err.contains("no payload mark"),
        "{err}"
    );
    let svg = std::fs::read_to_string(out.join("figures/errors.svg")).unwrap();
    assert!(!svg.contains("+0.2 kg (k = 30)"));
    assert!(svg.contains("payload schedule unknown"));
}

#[test]
fn report_prints_the_tables_and_writes_index_html_with_the_figures() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(dir.path(), "case1.toml", "case1", &["--iterations", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r = report(dir.path(), &out, &[]);
    assert!(r.status.success(), "{}", stderr(&r));
    let text = stdout(&r);
    for needle in [
        "mbilc (mbilc)",
        "pid (pid)",
        "pdilc (pdilc)",
        "RMSE x (mm)",
        "MaxAE z (mm)",
        "torque RMS joint 1 (N·m)",
        "k=1",
        "k=3",
        "controllers side by side",
        "sim, seed 1",
    ] {
        assert!(text.contains(needle), "{needle:?} not in:\n{text}");
    }
    // A sim folder has no timing.
    assert!(!text.contains("loop timing"), "{text}");
    let md = stdout(&report(dir.path(), &out, &["--markdown"]));
    assert!(
        md.contains("| mbilc (mbilc) | k=1 | k=3 |\n|---|---|---|"),
        "{md}"
    );
    assert!(md.contains("| RMSE x (mm) | "), "{md}");

    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert!(html.contains("<table>") && html.contains("RMSE x (mm)"));
    let names = figures_of(&["mbilc", "pid", "pdilc"], "svg");
    for f in &names {
        assert!(
            html.contains(&format!("src=\"figures/{f}\"")),
            "{f} not linked"
        );
    }
    // Offline: nothing is fetched from elsewhere.
    assert!(!html.contains("http://") && !html.contains("https://"));
    assert_figures(&out.join("figures"), &names);
}

#[test]
fn plot_and_report_a_lockstep_run() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("plot_lockstep"), "");
    let (o, out) = run_config(dir.path(), "run", &cfg, 2, "out");
    assert!(o.status.success(), "{}", stderr(&o));
    let p = plot(dir.path(), &out, &[]);
    assert!(p.status.success(), "{}", stderr(&p));
    // Lockstep: no period jitter, so no jitter figures.
    assert_figures(
        &out.join("figures"),
        &figures_of(&["mbilc", "pid", "pdilc"], "svg"),
    );
    let r = report(dir.path(), &out, &[]);
    assert!(r.status.success(), "{}", stderr(&r));
    let text = stdout(&r);
    assert!(text.contains("loop timing (lockstep"), "{text}");
    assert!(text.contains("round trip state → command"), "{text}");
    assert!(text.contains("1 600 / 1 600"), "cycles recorded: {text}");
    assert!(!text.contains("period jitter"), "{text}");
    assert!(out.join("index.html").is_file());
}

#[test]
fn plot_and_report_a_realtime_run() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("plot_realtime"), "");
    let out = dir.path().join("out");
    let o = run(
        dir.path(),
        &[
            "run",
            path_str(&cfg),
            "--mode",
            "realtime",
            "--iterations",
            "1",
            // The figures of a realtime run, not its safety stop: a host that
            // takes the cores away (a parallel build) must not end the run.
            "--set",
            "timing.hold_cycles=1000000",
            "--set",
            "timing.watchdog_ms=60000",
            "--out",
            path_str(&out),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let p = plot(dir.path(), &out, &[]);
    assert!(p.status.success(), "{}", stderr(&p));
    let mut names = figures_of(&["mbilc", "pid", "pdilc"], "svg");
    names.extend([
        "period_jitter.svg".to_string(),
        "round_trip_cdf.svg".to_string(),
    ]);
    assert_figures(&out.join("figures"), &names);
    let jitter = std::fs::read_to_string(out.join("figures/period_jitter.svg")).unwrap();
    assert!(jitter.contains("p99.9"), "the bins are named");
    let cdf = std::fs::read_to_string(out.join("figures/round_trip_cdf.svg")).unwrap();
    assert!(cdf.contains("stepped through"), "the CDF says what it is");

    let r = report(dir.path(), &out, &["--markdown"]);
    assert!(r.status.success(), "{}", stderr(&r));
    let md = stdout(&r);
    assert!(md.contains("loop timing (realtime"), "{md}");
    assert!(
        md.contains("| period jitter, µs p50 / p99 / p99.9 / max |"),
        "{md}"
    );
    assert!(
        md.contains("| cycles on time (neither skipped nor missed) |"),
        "{md}"
    );
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(html.contains("src=\"figures/period_jitter.svg\""));
    assert!(html.contains("src=\"figures/round_trip_cdf.svg\""));
}

#[test]
fn plot_and_report_a_run_that_stopped_early() {
    let dir = tempfile::tempdir().unwrap();
    let extra = format!(
        "[process.controller]\ncommand = [{:?}, \"controller\", \"--inject\", \"nan@1000\"]\n",
        exe().display().to_string()
    );
    let cfg = cell_config(dir.path(), &unique("plot_stopped"), &extra);
    let out = dir.path().join("out");
    let o = run(
        dir.path(),
        &[
            "run",
            path_str(&cfg),
            "--controller",
            "mbilc",
            "--iterations",
            "3",
            "--out",
            path_str(&out),
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let p = plot(dir.path(), &out, &[]);
    assert!(p.status.success(), "{}", stderr(&p));
    assert_figures(&out.join("figures"), &figures_of(&["mbilc"], "svg"));
    let svg = std::fs::read_to_string(out.join("figures/errors.svg")).unwrap();
    assert!(
        svg.contains("stopped after k = 1"),
        "the legend says it stopped"
    );

    let r = report(dir.path(), &out, &[]);
    assert!(r.status.success(), "{}", stderr(&r));
    let text = stdout(&r);
    assert!(text.contains("stopped:"), "{text}");
    assert!(text.contains("k=1"), "{text}");
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert!(
        html.contains("mbilc stopped after 1 iteration(s)"),
        "{html}"
    );
}

/// A sim folder of 2 iterations to spoil, in its own temporary folder.
fn spoilable() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(
        dir.path(),
        "case1-delta-model.toml",
        "case1",
        &["--iterations", "2"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    (dir, out)
}

/// Neither command wrote anything into `out`.
fn assert_nothing_written(out: &Path) {
    assert!(!out.join("figures").exists(), "figures/ written");
    assert!(!out.join("index.html").exists(), "index.html written");
}

#[test]
fn bad_input_is_one_line_exit_2_and_nothing_written() {
    // A folder without the files.
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    assert_bad_input(&plot(dir.path(), &empty, &[]), "summary.json: missing");
    assert_bad_input(&report(dir.path(), &empty, &[]), "summary.json: missing");
    assert_nothing_written(&empty);
    let nowhere = dir.path().join("nowhere");
    assert_bad_input(&plot(dir.path(), &nowhere, &[]), "not a folder");

    // trace.csv cut in the middle of a row.
    let (dir, out) = spoilable();
    let trace = out.join("trace.csv");
    let text = std::fs::read(&trace).unwrap();
    std::fs::write(&trace, &text[..text.len() / 2]).unwrap();
    for o in [plot(dir.path(), &out, &[]), report(dir.path(), &out, &[])] {
        assert_bad_input(&o, "trace.csv: ");
        assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));
    }
    assert_nothing_written(&out);

    // trace.csv cut at the end of a row: the last traced iteration lacks samples.
    let text = String::from_utf8(text).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    std::fs::write(&trace, lines[..lines.len() - 10].join("\n") + "\n").unwrap();
    let o = plot(dir.path(), &out, &[]);
    assert_bad_input(&o, "trace.csv: ");
    assert!(stderr(&o).contains("of its 800 samples"), "{}", stderr(&o));
    assert_nothing_written(&out);

    // No trace.csv at all; a summary.json that is not JSON; iterations.csv behind.
    std::fs::remove_file(&trace).unwrap();
    assert_bad_input(&plot(dir.path(), &out, &[]), "trace.csv: missing");
    let (dir, out) = spoilable();
    std::fs::write(out.join("summary.json"), "{\"mode\": \"sim\"").unwrap();
    assert_bad_input(&report(dir.path(), &out, &[]), "summary.json: not the JSON");
    assert_nothing_written(&out);
    let (dir, out) = spoilable();
    let its = out.join("iterations.csv");
    let text = std::fs::read_to_string(&its).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    std::fs::write(&its, lines[..lines.len() - 1].join("\n") + "\n").unwrap();
    assert_bad_input(&plot(dir.path(), &out, &[]), "iterations.csv: ");
    assert_nothing_written(&out);

    // An output folder that cannot be made.
    let (dir, out) = spoilable();
    let file = dir.path().join("file");
    std::fs::write(&file, "").unwrap();
    let o = plot(dir.path(), &out, &["--out", path_str(&file.join("figs"))]);
    assert_bad_input(&o, "output folder");
}

#[test]
fn the_mu_sweep_prints_one_row_per_case_and_refuses_bad_values() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config("case1.toml");
    let args = [
        "report",
        "--mu-sweep",
        path_str(&cfg),
        "--mu",
        "0,0.5",
        "--width",
        "0.1",
        "--iterations",
        "2",
    ];
    let o = run(dir.path(), &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(
        text.contains("RMSE x k=2") && text.contains("chatter k=2"),
        "{text}"
    );
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("0 ") || l.starts_with("0.5 "))
        .collect();
    assert_eq!(rows.len(), 3, "(none), sgn, sat: {text}");
    assert!(
        rows[0].contains("(none)") && rows[1].contains("sgn"),
        "{text}"
    );
    assert!(rows[2].contains("sat, width 0.1 rad/s"), "{text}");
    let mut md_args = args.to_vec();
    md_args.push("--markdown");
    let md = stdout(&run(dir.path(), &md_args));
    assert!(md.contains("| μ (rad/s²) | φ | RMSE x k=2 |"), "{md}");
    assert_eq!(
        md.lines().filter(|l| l.starts_with("| 0")).count(),
        3,
        "{md}"
    );
    // Nothing written where it ran.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);

    let o = run(
        dir.path(),
        &["report", "--mu-sweep", path_str(&cfg), "--mu", "-1"],
    );
    assert_bad_input(&o, "--mu -1");
    let o = run(
        dir.path(),
        &[
            "report",
            "--mu-sweep",
            path_str(&cfg),
            "--controller",
            "pid",
        ],
    );
    assert_bad_input(&o, "mbilc");
    // A run folder or a sweep, not neither.
    assert_eq!(run(dir.path(), &["report"]).status.code(), Some(2));
}
