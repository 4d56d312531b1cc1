//! `run.mcap` (issue #10): `run`'s logger and `sim` record every PlantState,
//! Setpoint, Command, Applied (and, `run`, Status) sample of a run, one channel per
//! topic with its JSON Schema; read back with the `mcap` crate, a lockstep run's
//! messages are `sim`'s (payloads byte for byte, log times on the schedule t₀ + n·h),
//! their values are trace.csv's to the bit, the config and the run's description
//! are in the file, and `[output] mcap = false` writes none.

mod common;

use std::collections::BTreeMap;
use std::fs;
use std::os::unix::fs::symlink;
use std::path::Path;

use common::cell::{cell_config, start_run, unique};
use common::{run, run_config, stderr, summary};
use deltacell_record::TOPICS;
use deltacell_record::payload::{AppliedMsg, CommandMsg, SetpointMsg, StateMsg, StatusMsg};
use deltacell_record::read::{Recorded, Recording};

const N: u64 = 800;
const H_NS: u64 = 1_000_000;
const CONTROLLERS: [&str; 3] = ["mbilc", "pid", "pdilc"];
/// The topics with one sample per cycle (indexes into `TOPICS`; 4 is status).
const CYCLE_TOPICS: [usize; 4] = [0, 1, 2, 3];

fn topic(cell: &str, t: usize) -> String {
    format!("/deltacell/{cell}/{}", TOPICS[t])
}

fn open(dir: &Path) -> Recording {
    Recording::open(&dir.join("run.mcap")).unwrap_or_else(|e| panic!("{e}"))
}

/// The payload `seq` and `cycle` of a cycle topic's message, and its run.
fn stamp(m: &Recorded) -> (u32, u64, u64) {
    let v = m.fields().unwrap();
    (
        v["run"].as_u64().unwrap() as u32,
        v["cycle"].as_u64().unwrap(),
        v["seq"].as_u64().unwrap(),
    )
}

/// Every cycle topic of a run of `iterations` iterations of the three
/// controllers: one message per cycle, MCAP sequence numbers contiguous over the
/// file, payload `seq` = `cycle` contiguous within each run, log time on the
/// schedule (run r's t₀ after the previous runs' cycles).
fn assert_cycles(rec: &Recording, cell: &str, iterations: u64) {
    let per_run = iterations * N;
    for t in CYCLE_TOPICS {
        let msgs = rec.topic(&topic(cell, t));
        assert_eq!(msgs.len() as u64, 3 * per_run, "{}", TOPICS[t]);
        for (n, m) in msgs.iter().enumerate() {
            assert_eq!(m.sequence as usize, n, "{} sequence", TOPICS[t]);
            let (run, cycle, seq) = stamp(m);
            let n = n as u64;
            assert_eq!(u64::from(run), n / per_run, "{} run", TOPICS[t]);
            assert_eq!(cycle, n % per_run, "{} cycle", TOPICS[t]);
            assert_eq!(seq, cycle, "{} seq", TOPICS[t]);
            assert_eq!(m.log_time, n * H_NS, "{} log time", TOPICS[t]);
        }
    }
}

/// The rows of trace.csv as (controller, k, i) → the row's fields.
fn trace(dir: &Path) -> BTreeMap<(String, u64, u64), Vec<String>> {
    let text = fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &header[7..13],
        ["q_1", "q_2", "q_3", "tau_1", "tau_2", "tau_3"]
    );
    assert_eq!(&header[4..7], ["qd_1", "qd_2", "qd_3"]);
    lines
        .map(|l| {
            let f: Vec<String> = l.split(',').map(str::to_string).collect();
            let key = (f[0].clone(), f[1].parse().unwrap(), f[2].parse().unwrap());
            (key, f)
        })
        .collect()
}

fn bits(v: [f64; 3]) -> [u64; 3] {
    v.map(f64::to_bits)
}

fn parsed(f: &[String]) -> [u64; 3] {
    std::array::from_fn(|j| f[j].parse::<f64>().unwrap().to_bits())
}

/// q of PlantState, tau of Applied (and q_d of Setpoint) of every traced sample
/// equal trace.csv's to the bit; the traced iterations are all there.
fn assert_values_are_the_trace(rec: &Recording, cell: &str, dir: &Path, traced: &[u64]) {
    let rows = trace(dir);
    assert_eq!(rows.len() as u64, 3 * traced.len() as u64 * N);
    let runs = rec.metadata_named("deltacell.run");
    let run_of: BTreeMap<&str, u32> = runs
        .iter()
        .map(|m| (m["controller"].as_str(), m["run"].parse().unwrap()))
        .collect();
    let states = rec.topic(&topic(cell, 0));
    let setpoints = rec.topic(&topic(cell, 1));
    let applied = rec.topic(&topic(cell, 3));
    let per_run = (states.len() / 3) as u64;
    let mut checked = 0;
    for ((controller, k, i), f) in &rows {
        assert!(traced.contains(k), "iteration {k} is not traced");
        let at = (u64::from(run_of[controller.as_str()]) * per_run + (k - 1) * N + i) as usize;
        let s: StateMsg = states[at].decode().unwrap();
        assert_eq!((s.iteration, u64::from(s.sample)), (*k as u32, *i));
        assert_eq!(
            bits(s.q),
            parsed(&f[7..10]),
            "q of {controller} k {k} i {i}"
        );
        let a: AppliedMsg = applied[at].decode().unwrap();
        assert_eq!(a.cycle, s.cycle);
        assert_eq!(
            bits(a.tau),
            parsed(&f[10..13]),
            "tau of {controller} k {k} i {i}"
        );
        let p: SetpointMsg = setpoints[at].decode().unwrap();
        assert_eq!(
            bits(p.q),
            parsed(&f[4..7]),
            "q_d of {controller} k {k} i {i}"
        );
        checked += 1;
    }
    assert_eq!(checked, rows.len());
}

/// The channels: one per topic; the cycle topics `cdr` with a `ros2msg`
/// definition (a ROS 2 type name), `status` `json` with a `jsonschema`; every
/// message is what its payload type's JSON Schema says once read by its channel's
/// schema.
fn assert_channels(rec: &Recording, cell: &str) {
    let topics: Vec<String> = rec.channels.iter().map(|c| c.topic.clone()).collect();
    let expected: Vec<String> = (0..6).map(|t| topic(cell, t)).collect();
    assert_eq!(topics, expected);
    let schemas = deltacell_record::payload::schemas();
    for ((c, name), (title, schema)) in rec
        .channels
        .iter()
        .zip([
            "deltacell/msg/PlantState",
            "deltacell/msg/Setpoint",
            "deltacell/msg/Command",
            "deltacell/msg/Applied",
            "deltacell.Status",
            "deltacell.Parameters",
        ])
        .zip(&schemas)
    {
        let encodings = if name.starts_with("deltacell.") {
            ("json", "jsonschema")
        } else {
            ("cdr", "ros2msg")
        };
        assert_eq!(
            (c.message_encoding.as_str(), c.schema_encoding.as_str()),
            encodings
        );
        assert_eq!(c.schema_name, name);
        assert_eq!(
            title.replacen('.', "/msg/", 1),
            name.replacen('.', "/msg/", 1)
        );
        // The messages are what the schema says: every required field, every
        // field listed, of its type and shape.
        for m in rec.topic(&c.topic).iter().take(50) {
            let v = m.fields().unwrap();
            if let Some(d) = deltacell_schema::departure(schema, &v) {
                panic!("{}: {d}: {v}", c.topic);
            }
        }
    }
}

/// The config file attached, the session's and each run's metadata.
fn assert_described(rec: &Recording, cfg: &Path, cell: &str, mode: &str, iterations: u64) {
    assert_eq!(rec.attachments.len(), 1);
    let a = &rec.attachments[0];
    assert_eq!(a.name, format!("{cell}.toml"));
    assert_eq!(a.media_type, "application/toml");
    assert!(
        a.data == fs::read(cfg).unwrap(),
        "the config file, as given"
    );
    let session = rec.metadata_named("deltacell");
    assert_eq!(session.len(), 1);
    let s = session[0];
    assert_eq!(s["mode"], mode);
    assert_eq!(s["cell"], cell);
    assert_eq!(s["period_ns"], H_NS.to_string());
    assert_eq!(s["samples_per_iteration"], N.to_string());
    let runs = rec.metadata_named("deltacell.run");
    assert_eq!(runs.len(), 3);
    for (r, m) in runs.iter().enumerate() {
        assert_eq!(m["run"], r.to_string());
        assert_eq!(m["controller"], CONTROLLERS[r]);
        assert_eq!(m["mode"], mode);
        assert_eq!(m["iterations"], iterations.to_string());
        assert_eq!(m["cycles_recorded"], (iterations * N).to_string());
        assert_eq!(m["failure"], "");
        let per_run = iterations * N;
        let start = r as u64 * per_run * H_NS;
        assert_eq!(m["start_log_time_ns"], start.to_string());
        let its: serde_json::Value = serde_json::from_str(&m["iterations_on_timeline"]).unwrap();
        let its = its.as_array().unwrap();
        assert_eq!(its.len() as u64, iterations);
        for (k, it) in its.iter().enumerate() {
            let k = k as u64;
            assert_eq!(it["k"], k + 1);
            assert_eq!(it["first_cycle"], k * N);
            assert_eq!(it["samples"], N);
            assert_eq!(it["start_log_time_ns"], start + k * N * H_NS);
            assert_eq!(it["end_log_time_ns"], start + ((k + 1) * N - 1) * H_NS);
        }
        if mode == "sim" {
            assert!(!m.contains_key("granted"));
        } else {
            let g: serde_json::Value = serde_json::from_str(&m["granted"]).unwrap();
            for role in ["plant", "controller", "trajectory", "logger"] {
                assert!(g[role]["pid"].as_u64().is_some(), "{role}: {g}");
            }
        }
    }
}

/// A lockstep run of the three controllers and `sim` of the same config write
/// the same messages: per channel the same sequence of (sequence number, log time,
/// payload bytes); publish times are the samples' CLOCK_MONOTONIC stamps in `run`
/// and the log times in `sim`. `run` also has the roles' heartbeats.
#[test]
fn a_lockstep_run_records_what_sim_records_and_trace_csv_has() {
    let dir = tempfile::tempdir().unwrap();
    let cell = unique("mcap_same");
    let cfg = cell_config(dir.path(), &cell, "[output]\ntrace_iterations = [1]\n");
    let iterations = 3;
    let (r, ran) = run_config(dir.path(), "run", &cfg, iterations as u32, "run");
    assert!(r.status.success(), "{}", stderr(&r));
    let (s, simmed) = run_config(dir.path(), "sim", &cfg, iterations as u32, "sim");
    assert!(s.status.success(), "{}", stderr(&s));
    assert!(String::from_utf8_lossy(&s.stdout).contains("run.mcap"));

    let a = open(&ran);
    let b = open(&simmed);
    for (rec, files) in [(&a, &ran), (&b, &simmed)] {
        assert_channels(rec, &cell);
        assert_cycles(rec, &cell, iterations);
        // Iterations 1 and 3 traced (the last is always added).
        assert_values_are_the_trace(rec, &cell, files, &[1, 3]);
    }
    assert_described(&a, &cfg, &cell, "lockstep", iterations);
    assert_described(&b, &cfg, &cell, "sim", iterations);

    let content = |rec: &Recording, t: usize| -> Vec<(u32, u64, Vec<u8>)> {
        rec.topic(&topic(&cell, t))
            .iter()
            .map(|m| (m.sequence, m.log_time, m.data.clone()))
            .collect()
    };
    for t in CYCLE_TOPICS {
        assert!(
            content(&a, t) == content(&b, t),
            "{} differs from sim's",
            TOPICS[t]
        );
        assert!(
            b.topic(&topic(&cell, t))
                .iter()
                .all(|m| m.publish_time == m.log_time)
        );
        // run: the sample's own clock, CLOCK_MONOTONIC, in publication order.
        let msgs = a.topic(&topic(&cell, t));
        assert!(
            msgs.iter()
                .all(|m| m.publish_time > 0 && m.publish_time != m.log_time)
        );
        assert!(
            msgs.windows(2)
                .all(|w| w[0].publish_time <= w[1].publish_time)
        );
    }
    // No timing in a lockstep payload (it is the machine's, not the run's).
    let cmd: CommandMsg = a.topic(&topic(&cell, 2))[0].decode().unwrap();
    assert_eq!(cmd.compute_ns, None);
    // Heartbeats: run has them (every role's), sim has none (one process).
    let status = a.topic(&topic(&cell, 4));
    assert!(!status.is_empty());
    let roles: std::collections::BTreeSet<String> = status
        .iter()
        .map(|m| m.decode::<StatusMsg>().unwrap().role)
        .collect();
    for role in ["plant", "controller", "trajectory", "logger"] {
        assert!(roles.contains(role), "no status of {role}: {roles:?}");
    }
    assert!(b.topic(&topic(&cell, 4)).is_empty());
    // The summary counts every message.
    let total = |rec: &Recording| rec.messages.values().map(Vec::len).sum::<usize>() as u64;
    assert_eq!(a.message_count, Some(total(&a)));
    assert_eq!(b.message_count, Some(total(&b)));
    // The other files are untouched by it.
    assert_eq!(summary(&ran)["mode"], "lockstep");
}

/// `[output] mcap = false`: neither `run` nor `sim` writes run.mcap; the other
/// files are there.
#[test]
fn mcap_false_writes_no_mcap() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("mcap_off"), "[output]\nmcap = false\n");
    for cmd in ["run", "sim"] {
        let (o, out) = run_config(dir.path(), cmd, &cfg, 1, cmd);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(out.join("summary.json").exists());
        assert!(out.join("trace.csv").exists());
        assert!(!out.join("run.mcap").exists(), "{cmd} wrote run.mcap");
    }
}

/// A realtime run records the samples' own clock as log and publish time, and
/// the per-cycle timing in the payloads.
#[test]
fn a_realtime_run_records_the_clock_and_the_timing() {
    let dir = tempfile::tempdir().unwrap();
    let cell = unique("mcap_rt");
    let cfg = cell_config(dir.path(), &cell, "");
    let (mut sup, out) = start_run(dir.path(), &cfg, true, 1);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    let rec = open(&out);
    assert_eq!(rec.metadata_named("deltacell")[0]["mode"], "realtime");
    // The timing fields too are the schemas'.
    assert_channels(&rec, &cell);
    for t in CYCLE_TOPICS {
        let msgs = rec.topic(&topic(&cell, t));
        // Every cycle's state, setpoint and applied; a cycle an overrun skipped
        // has no command.
        if t == 2 {
            assert!(msgs.len() as u64 <= N && !msgs.is_empty());
        } else {
            assert_eq!(msgs.len() as u64, N, "{}", TOPICS[t]);
        }
        assert!(
            msgs.iter()
                .all(|m| m.log_time == m.publish_time && m.log_time > 0)
        );
    }
    let s: StateMsg = rec.topic(&topic(&cell, 0))[0].decode().unwrap();
    assert!(s.wake_late_ns.is_some());
    let a: AppliedMsg = rec.topic(&topic(&cell, 3))[1].decode().unwrap();
    assert!(a.round_trip_ns.is_some() && a.link.is_some());
    let c: CommandMsg = rec.topic(&topic(&cell, 2))[1].decode().unwrap();
    assert!(c.compute_ns.is_some());
    let its = &rec.metadata_named("deltacell.run")[0]["iterations_on_timeline"];
    let its: serde_json::Value = serde_json::from_str(its).unwrap();
    let first_state = rec.topic(&topic(&cell, 0))[0].log_time;
    assert_eq!(its[0]["start_log_time_ns"], first_state);
}

/// run.mcap on a full disk is a write fault as any file's: the logger names it
/// and the OS error, the cell safe-stops, exit 1; summary.json says why.
#[test]
fn run_mcap_on_a_full_disk_safe_stops_and_names_it() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = cell_config(dir.path(), &unique("mcap_full"), "");
    let out = dir.path().join("out");
    fs::create_dir_all(&out).unwrap();
    symlink("/dev/full", out.join("run.mcap")).unwrap();
    let o = run(
        dir.path(),
        &[
            "run",
            cfg.to_str().unwrap(),
            "--controller",
            "mbilc",
            // The writer meets the full disk when it closes iteration 1's
            // chunk; the logger hears of it at the next iteration's commit.
            "--iterations",
            "5",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let line = format!(
        "safe stop: writing {}: No space left on device (os error 28)",
        out.join("run.mcap").display()
    );
    assert!(err.contains(&line), "expected `{line}` in:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    let s = summary(&out);
    let failure = s["controllers"][0]["failure"]
        .as_str()
        .unwrap_or_else(|| panic!("{s}"));
    assert!(failure.contains("run.mcap"), "{failure}");
}
