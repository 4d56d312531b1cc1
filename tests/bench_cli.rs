//! `deltacell bench --quick` with a tiny round-trip count: the report's structure,
//! not its numbers (those are for the README, measured on a quiet machine): every
//! row with ordered percentiles, the realtime cell's counts consistent with each
//! other, what the OS granted, and every goal measured.

mod common;

use common::{config, run, stderr};

/// One test at a time: the quick bench pins busy loops and SCHED_FIFO roles to
/// both cores, which the stall probes below would count as the host's stalls.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

#[test]
fn quick_bench_reports_every_case_with_percentiles_ratios_and_goals() {
    let _one = serial();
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
            config("case1-delta-model.toml").to_str().unwrap(),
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
    for transport in ["iceoryx2", "iceoryx2 + bell", "socket", "cell"] {
        for wait in ["spin", "event", "spin_then_event"] {
            // A bell only wakes a wait that sleeps: no spin row.
            if transport == "iceoryx2 + bell" && wait == "spin" {
                assert!(
                    !rows
                        .iter()
                        .any(|r| r["transport"] == transport && r["wait"] == wait),
                    "a spinning bell row"
                );
                continue;
            }
            for placement in ["one core", "one per core"] {
                for load in ["idle", "load on cpu 1"] {
                    let r = pingpong_row(rows, transport, wait, placement, load);
                    assert!(r["error"].is_null(), "{r}");
                    assert_eq!(r["count"], 200, "{r}");
                    assert_ordered(r, r);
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
    assert_other_stacks(rows);
    // The host's stalls of a busy vCPU, one row per core, both cores busy at once.
    for cpu in [0, 1] {
        let placement = format!("cpu {cpu} (both busy)");
        let r = rows
            .iter()
            .find(|r| r["transport"] == "host stalls" && r["placement"] == placement.as_str())
            .unwrap_or_else(|| panic!("no host stalls row on cpu {cpu}"));
        assert!(r["error"].is_null(), "{r}");
        if r["count"].as_u64().unwrap() > 0 {
            assert_ordered(r, r);
        }
        let note = r["note"].as_str().unwrap();
        assert!(
            note.contains("% of 1.0 s lost") && note.contains("≥ 50 ms"),
            "{r}"
        );
        let granted: serde_json::Value =
            serde_json::from_str(r["granted"].as_str().unwrap()).unwrap();
        assert_eq!(granted["affinity"]["Ok"], cpu, "{r}");
    }
    // The timer floor: plain absolute sleeps with and without SCHED_FIFO, and the
    // time-triggered plant's sleep-then-spin at 1 and 10 kHz with its margin.
    for (wait, sched, hz, margin) in [
        ("clock_nanosleep", "SCHED_OTHER", 1000, None),
        ("clock_nanosleep", "SCHED_FIFO 80", 1000, None),
        ("sleep_then_spin", "SCHED_FIFO 80", 1000, Some(100_000)),
        ("sleep_then_spin", "SCHED_FIFO 80", 10_000, Some(60_000)),
    ] {
        let r = rows
            .iter()
            .find(|r| {
                r["transport"] == "timer floor"
                    && r["wait"] == wait
                    && r["load"] == sched
                    && r["rate_hz"] == hz
            })
            .unwrap_or_else(|| panic!("no timer floor row {wait}/{sched}/{hz} Hz"));
        assert!(r["error"].is_null(), "{r}");
        assert_eq!(r["spin_margin_ns"].as_u64(), margin, "{r}");
        assert!(r["count"].as_u64().unwrap() > 0, "{r}");
        assert_ordered(r, r);
        assert!(r["overruns"].as_u64().is_some(), "{r}");
        let granted: serde_json::Value =
            serde_json::from_str(r["granted"].as_str().expect("granted is recorded")).unwrap();
        assert!(
            granted["timer_slack_ns"]["Ok"].is_u64(),
            "timer slack is asked for: {r}"
        );
        if sched != "SCHED_OTHER" && !granted["sched_fifo"]["Ok"].is_u64() {
            assert!(
                r["note"].as_str().unwrap().contains("SCHED_FIFO refused"),
                "{r}"
            );
        }
    }
    // The realtime cell per rate and wait strategy: one 0.8 s iteration each; the
    // time-triggered one as shipped and with keep_awake flipped (1 kHz ships
    // "auto" on plant and controller, 10 kHz the plant's on and the controller's
    // "auto": both flip to none),
    // and at 1 kHz with the plant behind the UDP bridge, one after the other.
    let realtime: Vec<&serde_json::Value> = rows
        .iter()
        .filter(|r| r["transport"] == "cell realtime")
        .collect();
    assert_eq!(realtime.len(), 10, "{realtime:?}");
    let udp = "UDP bridge + drive emulator, plant cpu 1, controller cpu 0 (cpu 0, cpu 1 awake if no quota), drive cpu 1";
    let auto = "plant cpu 1, controller cpu 0 (cpu 0, cpu 1 awake if no quota)";
    // case1.toml's own placement, its plant's and logger's cores "auto".
    let config = "plant+controller cpu 1 (cpu 0, cpu 1 awake if no quota)";
    let awake = "plant cpu 1, controller cpu 0 (cpu 1 awake, cpu 0 awake if no quota)";
    assert_eq!(realtime[3]["placement"], auto, "{}", realtime[3]);
    assert_eq!(realtime[4]["placement"], "plant cpu 1, controller cpu 0");
    assert!(
        realtime[4]["note"]
            .as_str()
            .unwrap()
            .contains("keep_awake flipped from the shipped: no core kept awake"),
        "{}",
        realtime[4]
    );
    assert_eq!(realtime[5]["placement"], udp, "{}", realtime[5]);
    for (hz, wait, sched, placement) in [
        (1000u32, "event", "SCHED_OTHER", config),
        (1000, "event", "SCHED_FIFO 80/79", config),
        (1000, "spin_then_event", "SCHED_FIFO 80/79", auto),
        (1000, "time_triggered", "SCHED_FIFO 80/79", auto),
        (
            1000,
            "time_triggered",
            "SCHED_FIFO 80/79",
            "plant cpu 1, controller cpu 0",
        ),
        (1000, "time_triggered", "SCHED_FIFO 80/79", udp),
        (10_000, "event", "SCHED_FIFO 80/79", config),
        (10_000, "spin_then_event", "SCHED_FIFO 80/79", awake),
        (10_000, "time_triggered", "SCHED_FIFO 80/79", awake),
        (
            10_000,
            "time_triggered",
            "SCHED_FIFO 80/79",
            "plant cpu 1, controller cpu 0",
        ),
    ] {
        let r = *realtime
            .iter()
            .find(|r| {
                r["rate_hz"] == hz
                    && r["wait"] == wait
                    && r["load"] == sched
                    && r["placement"] == placement
            })
            .unwrap_or_else(|| panic!("no realtime row {hz} Hz/{wait}/{sched}/{placement}"));
        // A row may end in error only when the machine did not hold the schedule
        // at all (the host's CPU quota stops a vCPU of this VM for ~100 ms when
        // both cores are busy, as a test suite's build makes them): the cell then
        // holds commands for thousands of cycles and the simulated robot leaves
        // its workspace. The row says so; its figures are not judged.
        if !r["error"].is_null() {
            let on_time = r["on_time_share"].as_f64().unwrap_or(0.0);
            assert!(
                on_time < 0.9,
                "an error with {on_time} of cycles on time: {r}"
            );
            eprintln!(
                "row {hz} Hz/{wait}/{placement}: the machine held {on_time:.3} of the schedule: {}",
                r["error"]
            );
            continue;
        }
        // The wire's round trip and lost answers: the UDP row's only.
        if placement == udp {
            assert_ordered(&r["device_round_trip"], r);
            assert!(r["device_round_trip"]["count"].as_u64().unwrap() > 0, "{r}");
            assert!(r["device_answers_lost"].is_u64(), "{r}");
            assert!(
                r["note"].as_str().unwrap().contains("case1-udp.toml"),
                "{r}"
            );
        } else {
            assert!(r["device_round_trip"].is_null(), "{r}");
            assert!(r["device_answers_lost"].is_null(), "{r}");
        }
        // The period jitter (the row's own columns), round trip and compute.
        assert_ordered(r, r);
        assert_ordered(&r["round_trip"], r);
        assert_ordered(&r["controller_compute"], r);
        for k in ["count", "round_trip", "controller_compute"] {
            let count = if k == "count" { &r[k] } else { &r[k]["count"] };
            assert!(count.as_u64().unwrap() > 0, "{k}: {r}");
        }
        assert_eq!(
            r["compute_p99_ns"], r["controller_compute"]["p99_ns"],
            "{r}"
        );
        let cycles = u64::from(hz / 1000) * 800;
        assert_eq!(r["cycles_expected"], cycles, "{r}");
        assert_eq!(r["cycles_recorded"], cycles, "{r}");
        let n = |k: &str| r[k].as_u64().unwrap_or_else(|| panic!("{k}: {r}"));
        let (skipped, misses) = (n("skipped_cycles"), n("command_misses"));
        assert!(n("overruns") <= skipped, "every overrun skips a cycle: {r}");
        let share = r["on_time_share"].as_f64().unwrap();
        let expected = (cycles - skipped - misses) as f64 / cycles as f64;
        assert!(
            (share - expected).abs() < 1e-9,
            "{share} vs {expected}: {r}"
        );
        assert_eq!(r["lost"], 0, "{r}");
        let granted: serde_json::Value =
            serde_json::from_str(r["granted"].as_str().unwrap()).unwrap();
        for (role, prio) in [("plant", 80), ("controller", 79)] {
            let fifo = &granted[role]["sched_fifo"];
            if sched == "SCHED_OTHER" {
                assert_eq!(*fifo, "not requested", "{r}");
            } else if fifo.is_u64() {
                assert_eq!(*fifo, prio, "{r}");
            } else {
                // Refused (not root): the run goes on and the row says so.
                assert!(r["note"].as_str().unwrap().contains("SCHED_FIFO"), "{r}");
            }
        }
    }
    let goals: Vec<(&str, &serde_json::Value)> = v["goals"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| (g["goal"].as_str().unwrap(), g))
        .collect();
    let count = |prefix: &str| goals.iter().filter(|(g, _)| g.starts_with(prefix)).count();
    assert_eq!(count("cell cycle p99"), 12, "{goals:?}");
    assert_eq!(count("1 kHz realtime period jitter p99"), 5, "{goals:?}");
    for (prefix, n) in [
        (
            "1 kHz realtime period jitter p99 ≤ 1.2 × sleep-then-spin timer floor p99 (time_triggered",
            2,
        ),
        (
            "1 kHz realtime period jitter p50 ≤ 2 µs (time_triggered)",
            1,
        ),
        ("realtime round trip p99 ≤ 10 µs (time_triggered", 2),
        (
            "realtime round trip p99 ≤ 1.25 × raw iceoryx2 busy-poll one-per-core p99 (time_triggered",
            2,
        ),
        ("realtime controller compute p99 ≤ 2 µs (time_triggered", 2),
        (
            "10 kHz realtime: ≥ 99 % of cycles on time (time_triggered)",
            1,
        ),
        (
            "1 kHz realtime round trip p99 through the UDP bridge + drive emulator vs direct",
            1,
        ),
        ("controller compute time p99 ≤ 2 µs (worst run)", 1),
        ("zero samples lost", 1),
        ("sim ≤ 1.2 × sim, [output] mcap = false (wall time", 1),
        ("lockstep run ≤ 1.3 × the lockstep floor (wall time", 1),
    ] {
        assert_eq!(count(prefix), n, "{prefix}: {goals:?}");
    }
    for (goal, g) in &goals {
        assert!(g["met"].is_boolean(), "{goal}: {g}");
        // Every row is there, so every goal was measured.
        assert!(
            !g["measured"].as_str().unwrap().starts_with("not measured"),
            "{goal}: {g}"
        );
    }
    // The throughput rows: each command run to its end once, one iteration.
    let wall = v["wall"].as_array().unwrap();
    let commands: Vec<&str> = wall
        .iter()
        .map(|w| w["command"].as_str().unwrap())
        .collect();
    assert_eq!(
        commands,
        ["sim", "sim, [output] mcap = false", "run, lockstep"]
    );
    for w in wall {
        assert!(w["error"].is_null(), "{w}");
        assert_eq!(w["iterations"], 1, "{w}");
        let s = w["seconds"].as_array().unwrap();
        assert_eq!(s.len(), 1, "{w}");
        assert!(s[0].as_f64().unwrap() > 0.0, "{w}");
        assert!(w["cpu_seconds"][0].as_f64().unwrap() > 0.0, "{w}");
    }
    // The lockstep floor: case1's 3 controllers × 1 iteration × 800 samples, a
    // plant period timed and the bell row's hand-off.
    let floor = &v["floor"];
    assert!(floor["error"].is_null(), "{floor}");
    assert_eq!(floor["cycles"], 3 * 800, "{floor}");
    assert!(floor["plant_period_ns"].as_u64().unwrap() > 0, "{floor}");
    assert!(floor["hand_off_ns"].as_u64().unwrap() > 0, "{floor}");
    let table = std::fs::read_to_string(&md).unwrap();
    assert!(
        table.contains("Lockstep floor here: 2400 cycles × ("),
        "{table}"
    );
    assert!(
        table.contains("| transport | wait | placement | load | p50 µs |"),
        "{table}"
    );
    assert!(
        table.contains("| rate | wait | placement | scheduling | jitter p50 |"),
        "{table}"
    );
    assert!(table.contains("| 10 kHz | time_triggered |"), "{table}");
    assert!(
        table.contains(&format!("| 1 kHz | time_triggered | {udp} |")),
        "{table}"
    );
    assert!(table.contains("wire p50/p99 "), "{table}");
    assert!(
        table.contains("| transport | placement | load | p50 | p99 | p99.9 | max | count | p50 / iceoryx2 | p99 / iceoryx2 | p50 / cell | p99 / cell | note |")
            && table.contains("| Cyclone DDS reliable | one per core | load on cpu 1 |")
            && table.contains("| Zenoh tcp | one core | idle |"),
        "{table}"
    );
    assert!(table.contains("| goal | measured | met |"));
    assert!(
        table.contains("| command | iterations | wall per round (s) |"),
        "{table}"
    );
    assert!(table.contains("| run, lockstep | 1 | "), "{table}");
}

/// p50 ≤ p99 ≤ p99.9 ≤ max in the summary `s` (of row `r`).
/// The ping-pong row of `transport` in that wait, placement and load.
fn pingpong_row<'a>(
    rows: &'a [serde_json::Value],
    transport: &str,
    wait: &str,
    placement: &str,
    load: &str,
) -> &'a serde_json::Value {
    rows.iter()
        .find(|r| {
            r["transport"] == transport
                && r["wait"] == wait
                && r["placement"] == placement
                && r["load"] == load
        })
        .unwrap_or_else(|| panic!("no row {transport}/{wait}/{placement}/{load}"))
}

/// The stacks a user would pick instead, event-driven, in every placement and
/// load: with numbers from a run where their tool is there (`ddsperf` on PATH,
/// `deltacell-fleet` beside the binary, as `cargo test --workspace` builds it),
/// else an error that names the tool and how to get it.
fn assert_other_stacks(rows: &[serde_json::Value]) {
    let on_path = |tool: &str| {
        std::env::var_os("PATH")
            .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(tool).is_file()))
    };
    let ddsperf = on_path("ddsperf");
    let fleet = common::exe().with_file_name("deltacell-fleet").is_file();
    let stacks = [
        (
            "Cyclone DDS reliable",
            ddsperf,
            "ddsperf not found",
            "apt-get install cyclonedds-tools",
        ),
        (
            "Cyclone DDS best-effort",
            ddsperf,
            "ddsperf not found",
            "apt-get install cyclonedds-tools",
        ),
        (
            "Zenoh tcp",
            fleet,
            "deltacell-fleet not found",
            "cargo build --release -p deltacell-fleet",
        ),
        (
            "Zenoh shm",
            fleet,
            "deltacell-fleet not found",
            "cargo build --release -p deltacell-fleet",
        ),
    ];
    for (transport, present, missing, install) in stacks {
        for placement in ["one core", "one per core"] {
            for load in ["idle", "load on cpu 1"] {
                let r = pingpong_row(rows, transport, "event", placement, load);
                if !present {
                    let e = r["error"].as_str().unwrap_or_else(|| panic!("{r}"));
                    assert!(e.contains(missing) && e.contains(install), "{r}");
                    continue;
                }
                if transport == "Zenoh shm"
                    && r["error"]
                        .as_str()
                        .is_some_and(|e| e.contains("no Zenoh shared memory"))
                {
                    continue;
                }
                assert!(r["error"].is_null(), "{r}");
                let p = |k: &str| r[k].as_u64().unwrap_or_else(|| panic!("no {k} in {r}"));
                assert!(p("count") > 0, "{r}");
                assert!(
                    0 < p("p50_ns") && p("p50_ns") <= p("p99_ns") && p("p99_ns") <= p("max_ns"),
                    "{r}"
                );
                for ratio in [
                    "ratio_p50_vs_iceoryx2",
                    "ratio_p99_vs_iceoryx2",
                    "ratio_p50_vs_cell",
                    "ratio_p99_vs_cell",
                ] {
                    assert!(r[ratio].as_f64().is_some_and(|x| x > 0.0), "{ratio}: {r}");
                }
            }
        }
    }
}

fn assert_ordered(s: &serde_json::Value, r: &serde_json::Value) {
    let p = |k: &str| {
        s[k].as_u64()
            .unwrap_or_else(|| panic!("no {k} in {s} (row {r})"))
    };
    assert!(
        p("p50_ns") <= p("p99_ns") && p("p99_ns") <= p("p999_ns") && p("p999_ns") <= p("max_ns"),
        "{s} (row {r})"
    );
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
            config("case1-delta-model.toml").to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--round-trips 0"));
}

/// `bench-peer stalls`: the busy loop's summary (its JSON line).
fn stalls(child: std::process::Child) -> serde_json::Value {
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice::<serde_json::Value>(&out.stdout).unwrap()["summary"].clone()
}

fn stall_probe(cpu: usize, ms: u64) -> std::process::Child {
    std::process::Command::new(common::exe())
        .args([
            "bench-peer",
            "stalls",
            "--cpu",
            &cpu.to_string(),
            "--count",
            &ms.to_string(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// The quota's mark is a stall of 50 ms or more: a busy loop stopped (SIGSTOP)
/// for 150 ms, as a host stops a vCPU, counts one, and the time it lost.
#[test]
fn a_busy_loop_stopped_for_150_ms_counts_a_quota_stall() {
    let _one = serial();
    let child = stall_probe(0, 1_000);
    let pid = nix::unistd::Pid::from_raw(child.id() as i32);
    std::thread::sleep(std::time::Duration::from_millis(300));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGSTOP).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(150));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGCONT).unwrap();
    let s = stalls(child);
    assert!(s["quota_stalls"].as_u64().unwrap() >= 1, "{s}");
    assert!(s["max_ns"].as_u64().unwrap() >= 140_000_000, "{s}");
    assert!(s["lost_ns"].as_u64().unwrap() >= 140_000_000, "{s}");
}

/// A core shared with another busy task is not a quota stall: the scheduler's
/// slices (milliseconds) are lost time, but none reaches 50 ms. The hog shares
/// the probe's core only, so the machine is never asked for more than one CPU.
#[test]
fn a_busy_loop_sharing_its_core_with_a_hog_counts_no_quota_stall() {
    let _one = serial();
    /// Killed and reaped when dropped, a failed assertion included.
    struct Hog(std::process::Child);
    impl Drop for Hog {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let hog = Hog(std::process::Command::new(common::exe())
        .args(["bench-peer", "burn", "--cpu", "0"])
        .spawn()
        .unwrap());
    let s = stalls(stall_probe(0, 1_000));
    drop(hog);
    assert_eq!(s["quota_stalls"], 0, "{s}");
    // It did share: a good part of the second went to the hog.
    assert!(s["lost_ns"].as_u64().unwrap() >= 200_000_000, "{s}");
}
