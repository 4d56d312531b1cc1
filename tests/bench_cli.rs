//! `deltacell bench --quick` with a tiny round-trip count: the report's structure,
//! not its numbers (those are for the README, measured on a quiet machine).

mod common;

use common::{config, run, stderr};

#[test]
fn quick_bench_reports_every_case_with_percentiles_ratios_and_goals() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let md = dir.path().join("bench.md");
    let o = run(
        dir.path(),
        &[
            "bench",
            "--quick",
            "--round-trips",
            "1",
            "--config",
            config("case1.toml").to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
            "--markdown",
            md.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert!(v["machine"]["cores"].as_u64().unwrap() >= 1);
    assert!(!v["machine"]["kernel"].as_str().unwrap().is_empty());
    assert!(v["machine"]["cpu_model"].as_str().is_some());
    // One round trip asked, rounded up to one 200-sample cell iteration.
    assert_eq!(v["round_trips"], 200);
    let rows = v["rows"].as_array().unwrap();
    for transport in ["iceoryx2", "socket", "cell"] {
        for wait in ["spin", "event", "spin_then_event"] {
            for placement in ["one core", "one per core"] {
                for load in ["idle", "load on cpu 1"] {
                    let r = rows
                        .iter()
                        .find(|r| {
                            r["transport"] == transport
                                && r["wait"] == wait
                                && r["placement"] == placement
                                && r["load"] == load
                        })
                        .unwrap_or_else(|| panic!("no row {transport}/{wait}/{placement}/{load}"));
                    assert!(r["error"].is_null(), "{r}");
                    assert_eq!(r["count"], 200, "{r}");
                    let p = |k: &str| r[k].as_u64().unwrap();
                    assert!(
                        p("p50_ns") <= p("p99_ns")
                            && p("p99_ns") <= p("p999_ns")
                            && p("p999_ns") <= p("max_ns"),
                        "{r}"
                    );
                    if transport != "iceoryx2" {
                        assert!(r["ratio_p99_vs_iceoryx2"].as_f64().unwrap() > 0.0, "{r}");
                    }
                    if transport == "cell" {
                        assert_eq!(r["lost"], 0, "{r}");
                        assert!(r["compute_p99_ns"].as_u64().is_some(), "{r}");
                    }
                }
            }
        }
    }
    for sched in ["SCHED_OTHER", "SCHED_FIFO 80"] {
        for transport in ["timer floor", "cell realtime jitter"] {
            let r = rows
                .iter()
                .find(|r| r["transport"] == transport && r["load"] == sched)
                .unwrap();
            assert!(r["error"].is_null(), "{r}");
            assert!(r["count"].as_u64().unwrap() > 0, "{r}");
            assert!(
                r["granted"].as_str().is_some(),
                "what the OS granted is recorded: {r}"
            );
        }
    }
    let goals: Vec<&str> = v["goals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["goal"].as_str().unwrap())
        .collect();
    assert_eq!(
        goals
            .iter()
            .filter(|g| g.starts_with("cell cycle p99"))
            .count(),
        12,
        "{goals:?}"
    );
    assert_eq!(
        goals
            .iter()
            .filter(|g| g.starts_with("realtime period jitter"))
            .count(),
        2
    );
    assert!(
        goals
            .iter()
            .any(|g| g.starts_with("controller compute time"))
    );
    assert!(goals.iter().any(|g| g.starts_with("zero samples lost")));
    let table = std::fs::read_to_string(&md).unwrap();
    assert!(
        table.contains("| transport | wait | placement | load | p50 µs |"),
        "{table}"
    );
    assert!(table.contains("| goal | measured | met |"));
}

#[test]
fn bench_refuses_zero_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let o = run(
        dir.path(),
        &[
            "bench",
            "--round-trips",
            "0",
            "--config",
            config("case1.toml").to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--round-trips 0"));
}
