//! Operating a running cell (docs/operating.md): `deltacell set`, `switch`,
//! `hold` and `resume` reach the supervisor of a cell of this user over its
//! control endpoint and take effect at an iteration boundary, never inside one.
//!
//! - In lockstep, a gain set while iteration k runs takes effect at iteration
//!   k + 1 exactly: the run's rows equal a `sim` that runs to k and then goes on
//!   from its learning memory with the new gains (iterations.csv, to the byte).
//! - A gain that breaks (12), a key a running cell cannot change, a controller
//!   the config lacks, a resume while not held, a hold while held, an unknown
//!   cell: one line, exit 2, nothing changed.
//! - In realtime (case1-realtime.toml), pid → mbilc → pid and a hold and resume:
//!   exit 0, 0 samples lost, no command miss near a boundary, the pause in
//!   iterations.csv, and at each switch the new law's first torque is what it
//!   computes at rest at the path's start.
//! - Another user's request is refused.

mod common;

use std::path::Path;
use std::process::Output;

use common::cell::{Supervisor, unique};
use common::{config, exe, run, stderr};
use deltacell_config::{Scenario, Setting};
use deltacell_control::{Controller, JointState};
use deltacell_record::payload::{CommandMsg, SetpointMsg, StateMsg};
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

/// The cells of these tests, one at a time: two cells pinned to the same
/// cores (a realtime one at SCHED_FIFO, or one beside the busy loops of another
/// test) would be each other's load, not the one their test measures.
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    REALTIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// `deltacell <op> <args…>` in `dir`.
fn op(dir: &Path, args: &[&str]) -> Output {
    run(dir, args)
}

/// A refusal: exit 2, one line on stderr naming `expected`, nothing on stdout.
fn refused(dir: &Path, args: &[&str], expected: &str) {
    let o = op(dir, args);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{args:?}: {err}");
    assert!(err.contains(expected), "{args:?}: {err}");
    assert!(o.stdout.is_empty(), "{args:?}");
}

/// A change taken: exit 0, its answer on stdout; the iteration it names after
/// `marker` (`iteration 7`).
fn taken(dir: &Path, args: &[&str], marker: &str) -> u32 {
    let o = op(dir, args);
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
    let at = out
        .find(marker)
        .unwrap_or_else(|| panic!("{args:?}: {out}"))
        + marker.len();
    out[at..]
        .trim_start()
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .unwrap()
        .parse()
        .unwrap_or_else(|_| panic!("{args:?}: {out}"))
}

/// Waits until `out/iterations.csv` has the row of iteration `k` (of any
/// controller), the cell still running.
fn wait_row(out: &Path, sup: &mut Supervisor, k: u32) {
    let start = std::time::Instant::now();
    loop {
        sup.still_running();
        let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap_or_default();
        if csv.lines().count() > k as usize {
            return;
        }
        assert!(
            start.elapsed() < std::time::Duration::from_secs(120),
            "no iteration {k}; stderr:\n{}",
            sup.text()
        );
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
}

/// The first `n` columns of each data row of `csv`.
fn columns(csv: &str, n: usize) -> Vec<String> {
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').take(n).collect::<Vec<_>>().join(","))
        .collect()
}

/// The value of column `name` in each data row of `csv`.
fn column<'a>(csv: &'a str, name: &str) -> Vec<&'a str> {
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let at = header.iter().position(|h| *h == name).unwrap();
    csv.lines()
        .skip(1)
        .map(|l| l.split(',').nth(at).unwrap())
        .collect()
}

#[test]
fn a_gain_set_in_lockstep_takes_effect_at_the_next_iteration_exactly_and_bad_requests_change_nothing()
 {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let name = unique("set");
    let cfg = config("case1.toml");
    let cfg = cfg.to_str().unwrap();
    let events = common::cell::events_file(d);
    let legs = "trajectory.leg_duration_s=0.3";
    let (mut sup, out) = start_cell(
        d,
        "case1.toml",
        &name,
        &[
            "--mode",
            "lockstep",
            "--controller",
            "mbilc",
            "--iterations",
            "60",
            "--set",
            legs,
        ],
    );
    wait_row(&out, &mut sup, 2);
    // Bad input: one line, exit 2, and the run goes on unchanged.
    refused(
        d,
        &[
            "set",
            &name,
            "controller.mbilc.kp=225",
            "controller.mbilc.kd=15",
        ],
        "break (12), (13)",
    );
    refused(
        d,
        &["set", &name, "cell.period_s=0.002"],
        "cannot change in a running cell",
    );
    refused(d, &["set", &name, "controller.nope.kp=1"], "nope");
    refused(d, &["set", &name, "controller.mbilc.kp=fast"], "kp");
    refused(d, &["switch", &name, "nope"], "no controller \"nope\"");
    refused(d, &["resume", &name], "not held");
    refused(
        d,
        &["set", &format!("{name}_none"), "controller.mbilc.kp=750"],
        "is running for this user",
    );
    refused(
        d,
        &["set", "bad/name", "controller.mbilc.kp=750"],
        "expected a cell's name",
    );
    let e = taken(
        d,
        &[
            "set",
            &name,
            "controller.mbilc.kp=750",
            "controller.mbilc.kd=50",
        ],
        "takes effect at iteration",
    );
    assert!(e >= 3, "{e}");
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());

    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(csv.lines().count(), 61, "{csv}");
    let revisions = column(&csv, "revision");
    for (k, r) in (1..).zip(&revisions) {
        assert_eq!(*r, if k < e { "0" } else { "1" }, "iteration {k}");
    }
    // The same cell as a sim: to e − 1, then on from its memory with the new gains.
    let memory = format!("controller.mbilc.memory={}", d.join("m.mem").display());
    let sim = |iterations: u32, extra: &[&str], to: &str| {
        let mut args = vec![
            "sim",
            cfg,
            "--controller",
            "mbilc",
            "--set",
            legs,
            "--set",
            &memory,
        ];
        let k = iterations.to_string();
        args.extend(["--iterations", &k]);
        for s in extra {
            args.extend(["--set", s]);
        }
        let to = d.join(to);
        args.extend(["--out", to.to_str().unwrap()]);
        let o = run(d, &args);
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read_to_string(to.join("iterations.csv")).unwrap()
    };
    let before = sim(e - 1, &[], "before");
    let after = sim(
        60,
        &["controller.mbilc.kp=750", "controller.mbilc.kd=50"],
        "after",
    );
    // The metrics (the columns up to `diverged`) to the byte.
    let run_rows = columns(&csv, 20);
    assert_eq!(
        run_rows[..(e - 1) as usize],
        columns(&before, 20)[..],
        "before the change"
    );
    assert_eq!(
        run_rows[(e - 1) as usize..],
        columns(&after, 20)[..],
        "from iteration {e}"
    );
    // And the change is there: the same iteration without it differs.
    std::fs::remove_file(d.join("m.mem")).unwrap();
    let unchanged = sim(e, &[], "unchanged");
    assert_ne!(
        columns(&unchanged, 20).last(),
        run_rows.get((e - 1) as usize),
        "iteration {e} with the gains of the file"
    );

    // On record: summary.json, the events, run.mcap.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let changes = summary["changes"].as_array().unwrap();
    assert_eq!(
        changes.len(),
        1,
        "the refused ones changed nothing: {changes:?}"
    );
    assert_eq!(changes[0]["kind"], "set");
    assert_eq!(changes[0]["from_iteration"], e);
    assert_eq!(changes[0]["revision"], 1);
    assert_eq!(
        changes[0]["settings"],
        serde_json::json!(["controller.mbilc.kp=750", "controller.mbilc.kd=50"])
    );
    assert_eq!(summary["controllers"].as_array().unwrap().len(), 1);
    let lines = std::fs::read_to_string(&events).unwrap();
    let change = lines
        .lines()
        .find(|l| l.contains("\"event\":\"change\""))
        .unwrap_or_else(|| panic!("{lines}"));
    assert!(
        change.contains(&format!("\"from_iteration\":{e}")),
        "{change}"
    );
    let rec = deltacell_record::Recording::open(&out.join("run.mcap")).unwrap();
    let meta = rec.metadata_named(deltacell_record::CHANGE_RECORD);
    assert_eq!(meta.len(), 1);
    // And a message on the parameters channel, as its schema says.
    let topic = deltacell_record::topic_name(&name, "parameters");
    let msgs = rec.topic(&topic);
    assert_eq!(msgs.len(), 1, "{topic}");
    let m: deltacell_record::payload::ParametersMsg = msgs[0].decode().unwrap();
    assert_eq!(
        (m.kind.as_str(), m.from_iteration, m.revision),
        ("set", e, 1)
    );
    // Each of the two runs says how many cycles it had: the cut one to e − 1.
    let expected: Vec<String> = rec
        .metadata_named("deltacell.run")
        .iter()
        .map(|r| r["cycles_expected"].clone())
        .collect();
    let n = 2000;
    assert_eq!(
        expected,
        [(n * (e - 1)).to_string(), (n * (61 - e)).to_string()]
    );
    assert_eq!(meta[0]["from_iteration"], e.to_string());
    assert_eq!(
        meta[0]["change"],
        "controller.mbilc.kp=750 controller.mbilc.kd=50"
    );

    // The recorded run replays through the same code, the change included.
    let o = run(d, &["replay", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(
        report.starts_with("replay: identical to the bit: 120000 cycles, 60 iterations"),
        "{report}"
    );
}

/// The commands, states and setpoints of `run.mcap` by (run, cycle).
struct Recorded {
    commands: Vec<CommandMsg>,
    states: Vec<StateMsg>,
    setpoints: Vec<SetpointMsg>,
}

impl Recorded {
    fn open(out: &Path, cell: &str) -> Self {
        let rec = deltacell_record::Recording::open(&out.join("run.mcap")).unwrap();
        let topic = |t: &str| rec.topic(&deltacell_record::topic_name(cell, t));
        Self {
            commands: topic("controller/command")
                .iter()
                .map(|m| m.decode().unwrap())
                .collect(),
            states: topic("plant/state")
                .iter()
                .map(|m| m.decode().unwrap())
                .collect(),
            setpoints: topic("trajectory/setpoint")
                .iter()
                .map(|m| m.decode().unwrap())
                .collect(),
        }
    }

    fn command(&self, k: u32, i: u32) -> &CommandMsg {
        self.commands
            .iter()
            .find(|c| c.iteration == k && c.sample == i)
            .unwrap_or_else(|| panic!("no command of iteration {k}, sample {i}"))
    }
}

/// At the boundary into iteration `k`, where `controller` takes over: the step
/// from the last torque of k − 1 to the first of k, and what the new law
/// computes at rest at the path's start (built as the role builds it, fresh).
/// The first torque is that, so the step is only the two laws' difference.
fn boundary_torque(rec: &Recorded, scenario: &Scenario, controller: &str, k: u32) {
    let n = scenario.references.len() as u32;
    let last = rec.command(k - 1, n - 1);
    let first = rec.command(k, 0);
    let state = rec
        .states
        .iter()
        .find(|s| s.run == first.run && s.cycle == first.cycle)
        .unwrap();
    let sp = rec
        .setpoints
        .iter()
        .find(|s| s.run == first.run && s.cycle == first.cycle)
        .unwrap();
    assert_eq!(state.qd, [0.0; 3], "the robot is at rest at the boundary");
    let spec = scenario
        .controllers
        .iter()
        .find(|c| c.name == controller)
        .unwrap();
    let mut law = scenario.build_controller(spec);
    law.begin_iteration(k);
    let at_rest = law
        .step(
            0,
            &JointState {
                q: state.q.into(),
                qd: state.qd.into(),
            },
            &Reference {
                t: sp.t,
                q: sp.q.into(),
                qd: sp.qd.into(),
                qdd: sp.qdd.into(),
                x: sp.x.into(),
            },
        )
        .unwrap();
    let (first, last) = (Vector3::from(first.tau), Vector3::from(last.tau));
    eprintln!(
        "boundary into iteration {k} ({controller}): last {last:?}, first {first:?}, at rest {at_rest:?}, step {:?}",
        first - last
    );
    for j in 0..3 {
        assert!(
            (first[j] - at_rest[j]).abs() <= 1e-9 * (1.0 + at_rest[j].abs()),
            "joint {j}: the first torque {} is not the law's at rest {}",
            first[j],
            at_rest[j]
        );
        assert!((first[j] - last[j]).abs() <= (at_rest[j] - last[j]).abs() + 1e-9);
    }
}

#[test]
fn switch_pid_mbilc_pid_and_a_hold_in_realtime_lose_nothing_and_show_the_pause() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let name = unique("switch");
    let cfg = config("case1-realtime.toml");
    let cfg = cfg.to_str().unwrap();
    let (mut sup, out) = realtime_cell(d, &name, 14);
    wait_row(&out, &mut sup, 1);
    let to_mbilc = taken(d, &["switch", &name, "mbilc"], "takes over at iteration");
    wait_row(&out, &mut sup, to_mbilc);
    let to_pid = taken(d, &["switch", &name, "pid"], "takes over at iteration");
    wait_row(&out, &mut sup, to_pid);
    let held_after = taken(d, &["hold", &name], "held after iteration");
    // The hold begins when that iteration ends (its row is written then).
    wait_row(&out, &mut sup, held_after);
    std::thread::sleep(std::time::Duration::from_millis(1200));
    refused(d, &["hold", &name], "held already");
    let resumed_at = taken(d, &["resume", &name], "resumed: iteration");
    assert_eq!(resumed_at, held_after + 1);
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());

    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(csv.lines().count(), 15, "every iteration, once: {csv}");
    let ks: Vec<u32> = column(&csv, "k")
        .iter()
        .map(|k| k.parse().unwrap())
        .collect();
    assert_eq!(ks, (1..=14).collect::<Vec<_>>());
    for (k, c) in (1..).zip(column(&csv, "controller")) {
        let expected = if (to_mbilc..to_pid).contains(&k) {
            "mbilc"
        } else {
            "pid"
        };
        assert_eq!(c, expected, "iteration {k}");
    }
    for (k, held) in (1..).zip(column(&csv, "held_s")) {
        let held: f64 = held.parse().unwrap();
        if k == resumed_at {
            // The logger times it from the hold's start, a few ms after the
            // row the test waited for.
            assert!(held >= 1.1, "iteration {k} follows a hold of {held} s");
        } else {
            assert_eq!(held, 0.0, "iteration {k}");
        }
    }
    let latency: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("latency.json")).unwrap()).unwrap();
    // Nothing lost, and no command miss at a boundary (each run's first and
    // last cycles).
    let runs = latency["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 5, "pid, mbilc, pid, the hold, pid");
    assert_eq!(runs[3]["controller"], "hold");
    for r in runs {
        for (topic, n) in r["samples_lost"].as_object().unwrap() {
            assert_eq!(n, 0, "{topic} lost in {r}");
        }
        let expected = r["cycles_expected"].as_u64().unwrap();
        for m in r["miss_list"].as_array().unwrap() {
            let c = m["cycle"].as_u64().unwrap();
            assert!(
                c > 5 && c + 5 < expected.min(r["cycles_recorded"].as_u64().unwrap()),
                "a command miss at a boundary: {m} of {r}"
            );
        }
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let kinds: Vec<&str> = summary["changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["kind"].as_str().unwrap())
        .collect();
    assert_eq!(kinds, ["switch", "switch", "hold", "resume"]);

    let scenario = Scenario::load_with(
        Path::new(cfg),
        &["trajectory.leg_duration_s=0.2".parse::<Setting>().unwrap()],
    )
    .unwrap();
    let rec = Recorded::open(&out, &name);
    boundary_torque(&rec, &scenario, "mbilc", to_mbilc);
    boundary_torque(&rec, &scenario, "pid", to_pid);

    // Replayed, the switches and the hold included: identical to the bit.
    let o = run(d, &["replay", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = String::from_utf8_lossy(&o.stdout);
    assert!(
        report.starts_with("replay: identical to the bit: "),
        "{report}"
    );
}

#[test]
fn another_users_request_is_refused() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let name = unique("user");
    let (mut sup, out) = start_cell(
        d,
        "case1.toml",
        &name,
        &["--mode", "lockstep", "--controller", "mbilc"],
    );
    wait_row(&out, &mut sup, 1);
    if nix::unistd::geteuid().is_root() {
        // Another user (nobody): the cell's folder (0700) and endpoint (0600)
        // are this user's. The binary must be reachable by that user.
        use std::os::unix::process::CommandExt;
        let copy = std::env::temp_dir().join(format!("{name}-deltacell"));
        std::fs::copy(exe(), &copy).unwrap();
        let root_dir = deltacell_msgs::Cell::new(&name, 1);
        let o = std::process::Command::new(&copy)
            .args(["set", &name, "controller.mbilc.kp=750", "--ipc-dir"])
            .arg(root_dir.root_path())
            .current_dir("/")
            .uid(65534)
            .gid(65534)
            .output()
            .unwrap();
        let _ = std::fs::remove_file(&copy);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(
            err.contains("Permission denied") || err.contains("refused: uid 65534"),
            "{err}"
        );
    }
    // The cell is unchanged by it, and stops as asked.
    let _ = nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(sup.child.id() as i32),
        nix::sys::signal::Signal::SIGINT,
    );
    let _ = sup.wait();
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(!summary.contains("\"changes\""), "{summary}");
}

/// `deltacell run configs/<file> <args…>` as cell `name`, its folder `d/run`
/// and its events `d/events.jsonl`.
fn start_cell(d: &Path, file: &str, name: &str, args: &[&str]) -> (Supervisor, std::path::PathBuf) {
    let cfg = config(file);
    let out = d.join("run");
    let cell_name = format!("cell.name={name}");
    let mut all = vec!["run", cfg.to_str().unwrap(), "--set", &cell_name];
    all.extend_from_slice(args);
    let events = common::cell::events_file(d);
    all.extend([
        "--out",
        out.to_str().unwrap(),
        "--events",
        events.to_str().unwrap(),
    ]);
    (Supervisor::start(d, &all), out)
}

/// `case1-realtime.toml`'s pid as cell `name`, 0.2 s legs, `iterations`.
fn realtime_cell(d: &Path, name: &str, iterations: u32) -> (Supervisor, std::path::PathBuf) {
    let n = iterations.to_string();
    start_cell(
        d,
        "case1-realtime.toml",
        name,
        &[
            "--controller",
            "pid",
            "--iterations",
            &n,
            "--set",
            "trajectory.leg_duration_s=0.2",
        ],
    )
}

#[test]
fn a_hold_beside_a_busy_loop_per_core_stays_healthy_for_3_s() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let name = unique("hold_load");
    let load = common::load::Load::per_core();
    // Under the load the logger's rows may trail the plant by a few
    // iterations: enough of them that one is left to hold after.
    let (mut sup, out) = realtime_cell(d, &name, 12);
    wait_row(&out, &mut sup, 1);
    let after = taken(d, &["hold", &name], "held after iteration");
    // The detectors stay on through the hold: 3 s of it under the load, and
    // nothing is found. (It begins when iteration `after` ends.)
    wait_row(&out, &mut sup, after);
    std::thread::sleep(std::time::Duration::from_secs(3));
    sup.still_running();
    taken(d, &["resume", &name], "resumed: iteration");
    assert_eq!(sup.wait(), Some(0), "{}", sup.text());
    drop(load);
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    let held: f64 = column(&csv, "held_s")[after as usize].parse().unwrap();
    // Timed by the logger from the hold's start, a few ms after the row above
    // was written (the handover from the cut run), to the resume.
    assert!(held >= 2.9, "held {held} s before iteration {}", after + 1);
    let events = common::cell::events(d);
    assert!(
        !events
            .iter()
            .any(|e| matches!(e.event, deltacell_supervisor::Progress::Fault { .. })),
        "{events:?}"
    );
}

#[test]
fn a_controller_killed_while_held_is_found_as_in_any_run() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let name = unique("hold_kill");
    let (mut sup, out) = realtime_cell(d, &name, 8);
    let controller = sup.pid_of("controller");
    wait_row(&out, &mut sup, 1);
    taken(d, &["hold", &name], "held after iteration");
    std::thread::sleep(std::time::Duration::from_millis(300));
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(controller as i32),
        nix::sys::signal::Signal::SIGKILL,
    )
    .unwrap();
    assert_eq!(sup.wait(), Some(1), "{}", sup.text());
    let (root, (outcome, code)) = common::cell::fault_and_end(d);
    assert_eq!(root.who, "controller", "{root:?}");
    assert_eq!(root.kind, deltacell_supervisor::CauseKind::Died, "{root:?}");
    assert_eq!((outcome.as_str(), code), ("fault", 1));
    // What was complete before the hold is kept.
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert!(csv.lines().count() >= 2, "{csv}");
}
