//! The fleet (issue #17): cells report over Zenoh through their agent
//! (`deltacell-fleet publish`), a viewer (`deltacell fleet --listen … --json`, the
//! line's router) sees them side by side, marks a killed one lost, and the cell
//! never waits for the fleet. Each test has its own cells (own iceoryx2 prefixes)
//! and its own ports.

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::cell::{Supervisor, assert_all_gone, shipped_config, start_run_with, unique};
use common::{latency, stderr};
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;
use serde_json::Value;

/// `deltacell-fleet`, built beside `deltacell` by `cargo test --workspace`.
fn fleet_exe() -> PathBuf {
    let f = common::exe().with_file_name("deltacell-fleet");
    assert!(
        f.is_file(),
        "{} is not built: run the tests with `cargo test --workspace`",
        f.display()
    );
    f
}

/// A port nothing listens on now.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// `deltacell fleet --listen <port> --json`: the line's router and a viewer whose
/// JSON lines are collected as they come, with their arrival times.
struct Viewer {
    child: Child,
    lines: Arc<Mutex<Vec<(Instant, Value)>>>,
}

/// Waits until something listens on `port` of this namespace.
fn wait_listening(port: u16) {
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "viewer not listening"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

impl Viewer {
    fn start(port: u16) -> Self {
        let v = Self::spawn(&[], &endpoint(port));
        wait_listening(port);
        v
    }

    /// `prefix… deltacell fleet --listen <listen> --json` (the prefix: e.g. `ip
    /// netns exec NS`), not waited for.
    fn spawn(prefix: &[&str], listen: &str) -> Self {
        Self::spawn_with(prefix, listen, &[])
    }

    /// As [`Viewer::spawn`], with more flags.
    fn spawn_with(prefix: &[&str], listen: &str, flags: &[&str]) -> Self {
        let exe = common::exe();
        let mut argv: Vec<&str> = prefix.to_vec();
        argv.extend([exe.to_str().unwrap(), "fleet", "--listen", listen, "--json"]);
        argv.extend_from_slice(flags);
        let mut child = Command::new(argv[0])
            .args(&argv[1..])
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap();
        let out = child.stdout.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let sink = Arc::clone(&lines);
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                let v: Value = serde_json::from_str(&l).unwrap_or_else(|e| panic!("{e}: {l}"));
                sink.lock().unwrap().push((Instant::now(), v));
            }
        });
        Self { child, lines }
    }

    /// The events seen for `cell` (`<site>/<cell>`) of `kind`.
    fn of(&self, cell: &str, kind: &str) -> Vec<(Instant, Value)> {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .filter(|(_, v)| v["cell"] == cell && v["kind"] == kind)
            .cloned()
            .collect()
    }

    /// Waits (up to `limit`) until `pred` holds of the events of `cell`.
    fn wait_for(&self, limit: Duration, what: &str, pred: impl Fn(&Self) -> bool) {
        let start = Instant::now();
        while !pred(self) {
            assert!(
                start.elapsed() < limit,
                "viewer: no {what} within {limit:?}; saw:\n{}",
                self.dump()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn dump(&self) -> String {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .map(|(_, v)| v.to_string())
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The iterations `k` seen for `cell`, in arrival order.
    fn ks(&self, cell: &str) -> Vec<u64> {
        self.of(cell, "iteration")
            .iter()
            .map(|(_, v)| v["iteration"]["k"].as_u64().unwrap())
            .collect()
    }

    fn last_state(&self, cell: &str) -> Option<String> {
        self.of(cell, "status")
            .last()
            .map(|(_, v)| v["status"]["state"].as_str().unwrap().to_string())
    }
}

impl Drop for Viewer {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `deltacell run <cfg> --controller mbilc --iterations N --out <dir>/out`
/// (lockstep), with extra flags.
fn start_cell(dir: &Path, cfg: &Path, iterations: u32, extra: &[&str]) -> (Supervisor, PathBuf) {
    start_run_with(dir, cfg, false, iterations, extra)
}

/// Every run of the session lost no sample on any topic.
fn assert_nothing_lost(out: &Path) {
    let l = latency(out);
    for r in l["runs"].as_array().unwrap() {
        for topic in ["state", "setpoint", "command", "applied", "unjoined_cycles"] {
            assert_eq!(r["samples_lost"][topic], 0, "{topic}: {r}");
        }
    }
}

/// `deltacell fleet args…`.
fn fleet(args: &[&str]) -> Output {
    Command::new(fleet_exe()).args(args).output().unwrap()
}

#[test]
fn a_viewer_sees_two_cells_side_by_side_each_iteration_once_and_a_killed_cell_lost_within_1_s() {
    let port = free_port();
    let viewer = Viewer::start(port);
    let fl = endpoint(port);

    // A long cell, killed mid-run; a short one that completes beside it.
    let long_dir = tempfile::tempdir().unwrap();
    let long_name = unique("fleet_long");
    let long_cfg = shipped_config("case1-delta-model.toml", long_dir.path(), &long_name, "");
    let (mut long, _) = start_cell(long_dir.path(), &long_cfg, 500, &["--fleet", &fl]);
    let long_id = format!("line/{long_name}");
    viewer.wait_for(Duration::from_secs(30), "iteration of the long cell", |v| {
        !v.ks(&long_id).is_empty()
    });

    let short_dir = tempfile::tempdir().unwrap();
    let short_name = unique("fleet_short");
    let short_cfg = shipped_config(
        "case1-delta-model.toml",
        short_dir.path(),
        &short_name,
        "[fleet]\nsite = \"line2\"\n",
    );
    let (mut short, short_out) = start_cell(short_dir.path(), &short_cfg, 12, &["--fleet", &fl]);
    assert_eq!(short.wait(), Some(0), "{}", short.text());
    let short_id = format!("line2/{short_name}");
    viewer.wait_for(Duration::from_secs(10), "end of the short cell", |v| {
        !v.of(&short_id, "gone").is_empty()
    });
    // Every iteration exactly once, in order, and the session's end.
    assert_eq!(viewer.ks(&short_id), (1..=12).collect::<Vec<u64>>());
    assert_eq!(viewer.last_state(&short_id).as_deref(), Some("completed"));
    assert!(viewer.of(&short_id, "lost").is_empty(), "{}", viewer.dump());
    // Side by side: the long cell was reporting all along.
    let (short_alive, _) = viewer.of(&short_id, "alive")[0].clone();
    assert!(
        viewer
            .of(&long_id, "iteration")
            .iter()
            .any(|(t, _)| *t > short_alive)
    );
    assert_nothing_lost(&short_out);

    // SIGKILL of the long cell's `deltacell run`: its agent leaves without a
    // final status, the token vanishes, the viewer says lost.
    let pids = long.pids();
    let killed = Instant::now();
    kill(Pid::from_raw(long.child.id() as i32), Signal::SIGKILL).unwrap();
    viewer.wait_for(Duration::from_secs(5), "lost for the long cell", |v| {
        !v.of(&long_id, "lost").is_empty()
    });
    let (seen, _) = viewer.of(&long_id, "lost")[0].clone();
    let after = seen.duration_since(killed);
    assert!(
        after < Duration::from_secs(1),
        "marked lost {after:?} after the kill"
    );
    let _ = long.child.wait();
    assert_all_gone(&pids);
    // Killed, the long cell could not remove its iceoryx2 files: the test does.
    deltacell_msgs::Cell::new(&long_name, 16)
        .remove_leftovers()
        .unwrap();
}

#[test]
fn a_router_killed_mid_run_changes_nothing_and_the_cell_reconnects_when_it_returns() {
    let dir = tempfile::tempdir().unwrap();
    let name = unique("fleet_router");
    let cfg = shipped_config("case1-delta-model.toml", dir.path(), &name, "");
    let port = free_port();
    let first = Viewer::start(port);
    let iterations = 90;
    let (mut cell, out) = start_cell(dir.path(), &cfg, iterations, &["--fleet", &endpoint(port)]);
    let id = format!("line/{name}");
    first.wait_for(Duration::from_secs(30), "first iteration", |v| {
        !v.ks(&id).is_empty()
    });
    drop(first);
    // The router is down for a moment; then back on the same port.
    std::thread::sleep(Duration::from_millis(300));
    let second = Viewer::start(port);
    assert_eq!(cell.wait(), Some(0), "{}", cell.text());
    second.wait_for(Duration::from_secs(10), "the end of the run", |v| {
        v.last_state(&id).as_deref() == Some("completed")
    });
    assert_nothing_lost(&out);
    // The same results as `sim` of the same controller, byte for byte.
    let sim_out = dir.path().join("sim");
    let s = common::sim_mbilc(dir.path(), &cfg, iterations, &sim_out);
    assert!(s.status.success(), "{}", stderr(&s));
    for f in ["trace.csv", "iterations.csv"] {
        assert!(
            std::fs::read(out.join(f)).unwrap() == std::fs::read(sim_out.join(f)).unwrap(),
            "{f} differs from sim's"
        );
    }
    // It reconnected while it ran: the new router saw iterations, each once.
    let ks = second.ks(&id);
    assert!(!ks.is_empty(), "{}", second.dump());
    let mut sorted = ks.clone();
    sorted.dedup();
    assert_eq!(sorted, ks);
    assert_eq!(*ks.last().unwrap(), u64::from(iterations));
}

#[test]
fn a_cell_answers_a_summary_query_and_refuses_a_remote_stop_without_consent() {
    let dir = tempfile::tempdir().unwrap();
    let name = unique("fleet_refuse");
    let cfg = shipped_config("case1-delta-model.toml", dir.path(), &name, "");
    let port = free_port();
    let viewer = Viewer::start(port);
    let fl = endpoint(port);
    let (mut cell, _) = start_cell(dir.path(), &cfg, 500, &["--fleet", &fl]);
    let id = format!("line/{name}");
    viewer.wait_for(Duration::from_secs(30), "an iteration", |v| {
        v.ks(&id).len() >= 2
    });

    let s = fleet(&["summary", &id, "--connect", &fl]);
    assert!(s.status.success(), "{}", stderr(&s));
    let summary: Value = serde_json::from_slice(&s.stdout).unwrap();
    assert_eq!(summary["cell"], name.as_str());
    assert!(
        !summary["controllers"][0]["iterations"]
            .as_array()
            .unwrap()
            .is_empty()
    );

    let o = fleet(&["stop", &id, "--connect", &fl]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("does not take remote stops"),
        "{}",
        stderr(&o)
    );
    cell.wait_for(|t| t.contains("fleet: refused"));
    cell.still_running();
    let o = fleet(&["stop", "line/nobody", "--connect", &fl, "--timeout", "0.5"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no answer"), "{}", stderr(&o));
}

/// A cell of line `l1` with a control endpoint that alice (`users.txt`,
/// password in `right.txt`) may use for what `opt_in` allows, its viewer (the
/// line's router) started and an iteration seen.
struct Controlled {
    viewer: Viewer,
    cell: Supervisor,
    out: PathBuf,
    /// `l1/<cell>`.
    id: String,
    /// The line's port.
    port: u16,
    /// The cell's control endpoint.
    control: String,
}

fn controlled_cell(d: &Path, tag: &str, opt_in: &str) -> Controlled {
    std::fs::write(d.join("users.txt"), "alice:s3cret\n").unwrap();
    std::fs::write(d.join("right.txt"), "s3cret\n").unwrap();
    let port = free_port();
    let control = endpoint(free_port());
    let name = unique(tag);
    let fleet_section = format!(
        "[fleet]\nsite = \"l1\"\nconnect = [\"{}\"]\n{opt_in}control = [\"{control}\"]\nusers_file = \"users.txt\"\n",
        endpoint(port)
    );
    let cfg = shipped_config("case1-delta-model.toml", d, &name, &fleet_section);
    let viewer = Viewer::start(port);
    let (cell, out) = start_cell(d, &cfg, 500, &[]);
    let id = format!("l1/{name}");
    viewer.wait_for(Duration::from_secs(30), "an iteration", |v| {
        !v.ks(&id).is_empty()
    });
    Controlled {
        viewer,
        cell,
        out,
        id,
        port,
        control,
    }
}

#[test]
fn a_remote_stop_is_taken_only_on_the_control_endpoint_from_an_authenticated_user() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("wrong.txt"), "guess\n").unwrap();
    let Controlled {
        viewer,
        mut cell,
        out,
        id,
        port,
        control,
    } = controlled_cell(d, "fleet_stop", "remote_stop = true\n");

    // Over the line: refused, and where to ask instead.
    let o = fleet(&["stop", &id, "--connect", &endpoint(port)]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("only on its control endpoint"),
        "{}",
        stderr(&o)
    );
    // On the control endpoint without credentials, or with a wrong password: the
    // link itself is refused.
    let right = d.join("right.txt");
    let wrong = d.join("wrong.txt");
    let o = fleet(&["stop", &id, "--connect", &control]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let stop_as_alice = |password: &Path| {
        fleet(&[
            "stop",
            &id,
            "--connect",
            &control,
            "--user",
            "alice",
            "--password-file",
            password.to_str().unwrap(),
        ])
    };
    let o = stop_as_alice(&wrong);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    cell.still_running();

    // Authenticated on the control endpoint: the orderly stop of Ctrl-C.
    let o = stop_as_alice(&right);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("stopping in order"));
    assert_eq!(cell.wait(), Some(0), "{}", cell.text());
    let text = cell.text();
    assert!(text.contains("remote stop of"), "{text}");
    assert!(text.contains("stopped in order"), "{text}");
    viewer.wait_for(Duration::from_secs(10), "the interrupted state", |v| {
        v.last_state(&id).as_deref() == Some("interrupted")
    });
    let done = common::summary(&out)["controllers"][0]["iterations"]
        .as_array()
        .unwrap()
        .len();
    assert!(done > 0 && done < 500, "{done} iterations");
}

#[test]
fn a_remote_change_is_taken_only_on_the_control_endpoint_from_an_authenticated_user() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let Controlled {
        viewer: _viewer,
        mut cell,
        out,
        id,
        port,
        control,
    } = controlled_cell(
        d,
        "fleet_operate",
        "remote_stop = true\nremote_operate = true\n",
    );
    let right = d.join("right.txt");
    let as_alice = |args: &[&str]| {
        let mut all = args.to_vec();
        all.extend([
            "--connect",
            &control,
            "--user",
            "alice",
            "--password-file",
            right.to_str().unwrap(),
        ]);
        fleet(&all)
    };
    // Over the line: refused, nothing changed, and where to ask instead.
    let o = fleet(&["hold", &id, "--connect", &endpoint(port)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("only on its control endpoint"),
        "{}",
        stderr(&o)
    );
    // Without credentials the link itself is refused.
    let o = fleet(&["hold", &id, "--connect", &control]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));

    // Authenticated on the control endpoint: as `deltacell hold`, `resume`, `set`.
    let o = as_alice(&["hold", &id]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("held after iteration"));
    let o = as_alice(&["hold", &id]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("held already"), "{}", stderr(&o));
    let o = as_alice(&["resume", &id]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = as_alice(&["set", &id, "cell.period_s=0.002"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("cannot change in a running cell"),
        "{}",
        stderr(&o)
    );
    let o = as_alice(&["stop", &id]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(cell.wait(), Some(0), "{}", cell.text());
    assert!(cell.text().contains("remote change of"), "{}", cell.text());
    let kinds: Vec<String> = common::summary(&out)["changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["kind"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(kinds, ["hold", "resume"]);
    assert_nothing_lost(&out);
}

/// Two network namespaces joined by a veth pair, removed on drop.
struct Namespaces {
    names: [String; 2],
}

impl Namespaces {
    /// `None` (and why) where they cannot be made: not root, no `ip`.
    fn make(tag: u32) -> Result<Self, String> {
        // The effective uid owns what this process makes.
        let me = tempfile::tempdir().map_err(|e| e.to_string())?;
        if std::os::unix::fs::MetadataExt::uid(&std::fs::metadata(me.path()).unwrap()) != 0 {
            return Err("not root".into());
        }
        let names = [format!("dcf{tag}a"), format!("dcf{tag}b")];
        let ns = Self {
            names: names.clone(),
        };
        let (a, b) = (&names[0], &names[1]);
        let (va, vb) = (format!("dcv{tag}a"), format!("dcv{tag}b"));
        let net = Self::subnet(tag);
        let steps: Vec<Vec<String>> = vec![
            vec!["netns".into(), "add".into(), a.clone()],
            vec!["netns".into(), "add".into(), b.clone()],
            ["link", "add", &va, "type", "veth", "peer", "name", &vb]
                .map(String::from)
                .to_vec(),
            ["link", "set", &va, "netns", a].map(String::from).to_vec(),
            ["link", "set", &vb, "netns", b].map(String::from).to_vec(),
            ["-n", a, "addr", "add", &format!("{net}.1/24"), "dev", &va]
                .map(String::from)
                .to_vec(),
            ["-n", b, "addr", "add", &format!("{net}.2/24"), "dev", &vb]
                .map(String::from)
                .to_vec(),
            ["-n", a, "link", "set", &va, "up"]
                .map(String::from)
                .to_vec(),
            ["-n", b, "link", "set", &vb, "up"]
                .map(String::from)
                .to_vec(),
            ["-n", a, "link", "set", "lo", "up"]
                .map(String::from)
                .to_vec(),
            ["-n", b, "link", "set", "lo", "up"]
                .map(String::from)
                .to_vec(),
        ];
        for step in steps {
            let o = Command::new("ip")
                .args(&step)
                .output()
                .map_err(|e| format!("ip: {e}"))?;
            if !o.status.success() {
                return Err(format!("ip {}: {}", step.join(" "), stderr(&o).trim()));
            }
        }
        Ok(ns)
    }

    fn subnet(tag: u32) -> String {
        format!("10.{}.{}", 200 + (tag / 250) % 50, tag % 250)
    }
}

impl Drop for Namespaces {
    fn drop(&mut self) {
        for n in &self.names {
            let _ = Command::new("ip").args(["netns", "del", n]).output();
        }
    }
}

#[test]
fn a_cell_in_one_network_namespace_reports_to_a_fleet_in_another_over_a_veth_pair() {
    let tag = std::process::id() % 10_000;
    let ns = match Namespaces::make(tag) {
        Ok(ns) => ns,
        Err(why) => {
            eprintln!("skipped: two network namespaces cannot be made here ({why})");
            return;
        }
    };
    let net = Namespaces::subnet(tag);
    let router = format!("tcp/{net}.1:7447");
    let viewer = Viewer::spawn(&["ip", "netns", "exec", &ns.names[0]], &router);
    // Wait until the router listens in its namespace.
    let start = Instant::now();
    loop {
        let o = Command::new("ip")
            .args(["netns", "exec", &ns.names[0], "ss", "-ltnH"])
            .output()
            .unwrap();
        if String::from_utf8_lossy(&o.stdout).contains(&format!("{net}.1:7447")) {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "router not listening"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let dir = tempfile::tempdir().unwrap();
    let name = unique("fleet_netns");
    let cfg = shipped_config(
        "case1-delta-model.toml",
        dir.path(),
        &name,
        &format!("[fleet]\nsite = \"ns\"\nconnect = [\"{router}\"]\n"),
    );
    let out = dir.path().join("out");
    let exe = common::exe();
    let o = Command::new("ip")
        .args(["netns", "exec", &ns.names[1]])
        .arg(&exe)
        .args([
            "run",
            cfg.to_str().unwrap(),
            "--controller",
            "mbilc",
            "--iterations",
            "8",
        ])
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let id = format!("ns/{name}");
    viewer.wait_for(Duration::from_secs(10), "the cell's end", |v| {
        !v.of(&id, "gone").is_empty()
    });
    assert_eq!(viewer.ks(&id), (1..=8).collect::<Vec<u64>>());
    assert_eq!(viewer.last_state(&id).as_deref(), Some("completed"));
    let host = viewer.of(&id, "status")[0].1["status"]["host"].clone();
    assert!(host.is_string(), "{host}");
}

/// The scale of a line (issue #17's figure; `cargo test --release --test fleet --
/// --ignored sixteen`): 16 short lockstep cells at once into one view, every
/// iteration of every cell seen exactly once, and a 17th cell killed with SIGKILL
/// marked lost. Ignored in the suite: 17 cells are 85 processes on this 2-core
/// machine beside the other tests.
#[test]
#[ignore = "a measurement: 17 cells at once"]
fn sixteen_cells_into_one_view() {
    let port = free_port();
    let viewer = Viewer::start(port);
    let fl = endpoint(port);
    let dir = tempfile::tempdir().unwrap();
    let iterations = 10u32;
    let started = Instant::now();
    let mut cells = Vec::new();
    for n in 0..16 {
        let d = dir.path().join(format!("c{n}"));
        std::fs::create_dir_all(&d).unwrap();
        let name = unique(&format!("fleet16_{n}"));
        let cfg = shipped_config("case1-delta-model.toml", &d, &name, "");
        let (sup, _) = start_cell(&d, &cfg, iterations, &["--fleet", &fl]);
        cells.push((format!("line/{name}"), sup));
    }
    let vd = dir.path().join("victim");
    std::fs::create_dir_all(&vd).unwrap();
    let victim_name = unique("fleet16_victim");
    let vcfg = shipped_config("case1-delta-model.toml", &vd, &victim_name, "");
    let (mut victim, _) = start_cell(&vd, &vcfg, 500, &["--fleet", &fl]);
    let victim_id = format!("line/{victim_name}");
    for (id, sup) in &mut cells {
        assert_eq!(sup.wait(), Some(0), "{id}: {}", sup.text());
    }
    let all_done = started.elapsed();
    for (id, _) in &cells {
        viewer.wait_for(Duration::from_secs(10), "every cell's end", |v| {
            !v.of(id, "gone").is_empty()
        });
        assert_eq!(
            viewer.ks(id),
            (1..=u64::from(iterations)).collect::<Vec<u64>>(),
            "{id}"
        );
    }
    viewer.wait_for(Duration::from_secs(30), "the victim's iterations", |v| {
        !v.ks(&victim_id).is_empty()
    });
    let killed = Instant::now();
    kill(Pid::from_raw(victim.child.id() as i32), Signal::SIGKILL).unwrap();
    viewer.wait_for(Duration::from_secs(5), "the victim lost", |v| {
        !v.of(&victim_id, "lost").is_empty()
    });
    let lost_after = viewer.of(&victim_id, "lost")[0].0.duration_since(killed);
    let _ = victim.child.wait();
    let events = viewer.lines.lock().unwrap().len();
    eprintln!(
        "16 cells x {iterations} iterations: all exited 0 in {all_done:.2?}; {} iterations seen, each once; {events} viewer events; the killed cell marked lost {lost_after:.1?} after SIGKILL",
        16 * iterations
    );
    assert!(lost_after < Duration::from_secs(1), "{lost_after:?}");
}

/// The table (`deltacell fleet` without `--json`), printed on change when stdout
/// is not a terminal: its header, and the cell's row with its state and figures.
#[test]
fn the_table_shows_each_cell_with_its_state_and_figures() {
    let dir = tempfile::tempdir().unwrap();
    let name = unique("fleet_table");
    let cfg = shipped_config("case1-delta-model.toml", dir.path(), &name, "");
    let port = free_port();
    let view = Command::new(common::exe())
        .args(["fleet", "--listen", &endpoint(port), "--seconds", "6"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_listening(port);
    let (mut cell, _) = start_cell(dir.path(), &cfg, 5, &["--fleet", &endpoint(port)]);
    assert_eq!(cell.wait(), Some(0), "{}", cell.text());
    let o = view.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let last = text.rsplit("SITE").next().unwrap();
    assert!(text.contains("SITE  CELL"), "{text}");
    let row = last
        .lines()
        .find(|l| l.contains(&name))
        .unwrap_or_else(|| panic!("no row for {name}: {text}"));
    assert!(row.starts_with("line"), "{row}");
    assert!(
        row.contains("completed") && row.contains("mbilc") && row.contains("5/5"),
        "{row}"
    );
}

/// An agent that cannot start (its control endpoint is taken) says why; the cell
/// runs to the end as if there were no fleet.
#[test]
fn a_fleet_that_cannot_start_leaves_the_cell_running() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("users.txt"), "alice:pw\n").unwrap();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let control = endpoint(taken.local_addr().unwrap().port());
    let name = unique("fleet_broken");
    let fleet_section = format!(
        "[fleet]\nconnect = [\"{}\"]\nremote_stop = true\ncontrol = [\"{control}\"]\nusers_file = \"users.txt\"\n",
        endpoint(free_port())
    );
    let cfg = shipped_config("case1-delta-model.toml", d, &name, &fleet_section);
    let (mut cell, out) = start_cell(d, &cfg, 5, &[]);
    assert_eq!(cell.wait(), Some(0), "{}", cell.text());
    let text = cell.text();
    assert!(text.contains("deltacell fleet: error:"), "{text}");
    assert_nothing_lost(&out);
    assert_eq!(
        common::summary(&out)["controllers"][0]["iterations"]
            .as_array()
            .unwrap()
            .len(),
        5
    );
    drop(taken);
}

/// A line router that asks for credentials (`--users-file`) sees a cell that
/// authenticates (`[fleet] user`, `password_file`) and not one that does not; the
/// one refused still runs to the end.
#[test]
fn a_router_with_users_sees_only_the_cells_that_authenticate() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("users.txt"), "cell:pw1\n").unwrap();
    std::fs::write(d.join("pw.txt"), "pw1\n").unwrap();
    let port = free_port();
    let users = d.join("users.txt");
    let mut viewer = Viewer::spawn_with(
        &[],
        &endpoint(port),
        &["--users-file", users.to_str().unwrap()],
    );
    wait_listening(port);
    let section = |auth: &str| format!("[fleet]\nconnect = [\"{}\"]\n{auth}", endpoint(port));
    let (ok_dir, no_dir) = (d.join("ok"), d.join("no"));
    std::fs::create_dir_all(&ok_dir).unwrap();
    std::fs::create_dir_all(&no_dir).unwrap();
    std::fs::copy(d.join("pw.txt"), ok_dir.join("pw.txt")).unwrap();
    let ok_name = unique("fleet_auth_ok");
    let no_name = unique("fleet_auth_no");
    let ok_cfg = shipped_config(
        "case1-delta-model.toml",
        &ok_dir,
        &ok_name,
        &section("user = \"cell\"\npassword_file = \"pw.txt\"\n"),
    );
    let no_cfg = shipped_config("case1-delta-model.toml", &no_dir, &no_name, &section(""));
    let (mut no, _) = start_cell(&no_dir, &no_cfg, 5, &[]);
    let (mut ok, _) = start_cell(&ok_dir, &ok_cfg, 5, &[]);
    assert_eq!(ok.wait(), Some(0), "{}", ok.text());
    assert_eq!(no.wait(), Some(0), "{}", no.text());
    let ok_id = format!("line/{ok_name}");
    viewer.wait_for(
        Duration::from_secs(10),
        "the authenticated cell's end",
        |v| !v.of(&ok_id, "gone").is_empty(),
    );
    assert_eq!(viewer.ks(&ok_id), (1..=5).collect::<Vec<u64>>());
    let no_id = format!("line/{no_name}");
    assert!(viewer.of(&no_id, "alive").is_empty(), "{}", viewer.dump());
    let _ = viewer.child.kill();
}

/// The fleet's failure detector (a token that vanishes mid-run) stays silent on a
/// healthy cell beside a busy loop per core: the viewer sees every iteration
/// once and the session's end, never `lost`.
#[test]
fn a_healthy_cell_beside_a_busy_loop_per_core_is_never_marked_lost() {
    let _load = common::load::Load::per_core();
    let dir = tempfile::tempdir().unwrap();
    let name = unique("fleet_load");
    let cfg = shipped_config("case1-delta-model.toml", dir.path(), &name, "");
    let port = free_port();
    let viewer = Viewer::start(port);
    let (mut cell, out) = start_cell(dir.path(), &cfg, 20, &["--fleet", &endpoint(port)]);
    assert_eq!(cell.wait(), Some(0), "{}", cell.text());
    let id = format!("line/{name}");
    viewer.wait_for(Duration::from_secs(20), "the cell's end", |v| {
        !v.of(&id, "gone").is_empty()
    });
    assert!(viewer.of(&id, "lost").is_empty(), "{}", viewer.dump());
    assert_eq!(viewer.ks(&id), (1..=20).collect::<Vec<u64>>());
    assert_eq!(viewer.last_state(&id).as_deref(), Some("completed"));
    assert_nothing_lost(&out);
}
