//! `deltacell plot BENCH.json` end to end: the real binary on a bench report as
//! `deltacell bench --json` writes it (synthetic numbers, the fields the figure
//! does not read included), the transports figure checked as a file; a malformed
//! file refused with one line and exit 2, nothing written; a file of a run folder
//! plots its folder.

mod common;

use std::path::Path;
use std::process::Output;

use common::{assert_bad_input, run, sim, stderr};
use serde_json::{Value, json};

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn path_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A row as the bench writes it: every column, most of them null.
fn row(transport: &str, wait: &str, placement: &str, load: &str, p: Option<(u64, u64)>) -> Value {
    json!({
        "transport": transport, "wait": wait, "placement": placement, "load": load,
        "p50_ns": p.map(|p| p.0), "p99_ns": p.map(|p| p.1),
        "p999_ns": p.map(|p| p.1 * 2), "max_ns": p.map(|p| p.1 * 9),
        "count": p.map(|_| 400), "ratio_p99_vs_iceoryx2": null, "compute_p99_ns": null,
        "lost": null, "command_misses": null, "rate_hz": null, "round_trip": null,
        "error": null, "note": null,
    })
}

/// A bench report: the ping-pong rows of four transports with numbers and one
/// without, spin rows beside them, a timer row, and the report's other parts.
fn report() -> Value {
    let mut rows = Vec::new();
    for load in ["idle", "load on cpu 1"] {
        for placement in ["one core", "one per core"] {
            for (t, p) in [
                ("iceoryx2", (23_200, 38_100)),
                ("iceoryx2 + bell", (8_400, 16_000)),
                ("socket", (12_400, 23_000)),
                ("cell", (10_400, 44_400)),
            ] {
                rows.push(row(
                    t,
                    "spin",
                    placement,
                    load,
                    Some((8_000_000, 12_000_000)),
                ));
                rows.push(row(t, "event", placement, load, Some(p)));
            }
            let mut dds = row("Cyclone DDS reliable", "event", placement, load, None);
            dds["error"] = "ddsperf not installed (apt install cyclonedds-tools)".into();
            rows.push(dds);
        }
    }
    rows.push(row(
        "timer floor",
        "clock_nanosleep",
        "cpu 1",
        "SCHED_OTHER",
        Some((50_000, 90_000)),
    ));
    json!({
        "machine": {"cores": 2, "kernel": "6.8.0", "cpu_model": "Synthetic CPU 3000"},
        "round_trips": 400,
        "rows": rows,
        "wall": [{"command": "sim", "iterations": 1, "seconds": [1.0], "cpu_seconds": [1.0], "error": null}],
        "floor": {"cycles": 600, "plant_period_ns": 900, "hand_off_ns": 20000, "error": null},
        "goals": [{"goal": "g", "measured": "m", "met": true}],
    })
}

#[test]
fn plot_draws_the_transports_figure_of_a_bench_report_beside_it_or_into_out() {
    let dir = tempfile::tempdir().unwrap();
    let bench = dir.path().join("reports").join("bench.json");
    std::fs::create_dir_all(bench.parent().unwrap()).unwrap();
    std::fs::write(&bench, serde_json::to_string_pretty(&report()).unwrap()).unwrap();

    let o = run(dir.path(), &["plot", path_str(&bench)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));
    let folder = bench.parent().unwrap();
    assert_eq!(
        stdout(&o),
        format!(
            "wrote 1 figures to {}/: bench-transports.svg\n",
            folder.display()
        )
    );
    let svg = std::fs::read_to_string(folder.join("bench-transports.svg")).unwrap();
    assert!(svg.trim_start().starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    for text in [
        "iceoryx2",
        "iceoryx2 + bell",
        "socket",
        "cell",
        "idle",
        "load on cpu 1",
        "Synthetic CPU 3000",
        "400 round trips per case",
        "no numbers: Cyclone DDS reliable (ddsperf not installed",
    ] {
        assert!(svg.contains(text), "bench-transports.svg lacks {text:?}");
    }
    assert!(!svg.contains("timer floor"), "a timer row drawn");

    let out = dir.path().join("png");
    let o = run(
        dir.path(),
        &[
            "plot",
            path_str(&bench),
            "--format",
            "png",
            "--out",
            path_str(&out),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).ends_with("/: bench-transports.png\n"),
        "{}",
        stdout(&o)
    );
    let png = std::fs::read(out.join("bench-transports.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n") && png.len() > 10_000);
    let files: Vec<_> = std::fs::read_dir(&out).unwrap().collect();
    assert_eq!(files.len(), 1, "no temporary file left");
}

#[test]
fn a_malformed_bench_report_or_a_stray_json_file_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bench.json");
    std::fs::write(&bad, "{\"rows\": [").unwrap();
    let o = run(dir.path(), &["plot", path_str(&bad)]);
    assert_bad_input(&o, "bench.json is not JSON");
    assert!(stdout(&o).is_empty());

    let wrong = dir.path().join("wrong.json");
    std::fs::write(
        &wrong,
        r#"{"rows": [{"transport": "socket", "p50_ns": "fast"}]}"#,
    )
    .unwrap();
    assert_bad_input(
        &run(dir.path(), &["plot", path_str(&wrong)]),
        "wrong.json has a \"rows\" array but is not a bench report",
    );

    let stray = dir.path().join("other.json");
    std::fs::write(&stray, r#"{"hello": 1}"#).unwrap();
    assert_bad_input(
        &run(dir.path(), &["plot", path_str(&stray)]),
        "not a bench report (no \"rows\" array) and not in a run folder",
    );
    let names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 3, "nothing written: {names:?}");
}

#[test]
fn a_file_of_a_run_folder_plots_its_folder() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(
        dir.path(),
        "case1.toml",
        "case1",
        &["--controller", "mbilc", "--iterations", "2"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for file in ["summary.json", "trace.csv"] {
        let p = run(dir.path(), &["plot", path_str(&out.join(file))]);
        assert!(p.status.success(), "{file}: {}", stderr(&p));
        assert!(stdout(&p).contains("wrote 4 figures to"), "{}", stdout(&p));
        assert!(out.join("figures/errors.svg").is_file());
    }
}
