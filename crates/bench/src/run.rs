//! The measurement plan and its execution.

use std::io::Write;
use std::os::unix::net::UnixListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use deltacell_config::Scenario;
use deltacell_msgs::{Cell, Mode, PlantState};
use deltacell_node::supervisor::{Ended, Plan, Progress, supervise};
use deltacell_node::{Latency, LatencySummary, RtRequest, monotonic_ns};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::peer::{PAYLOAD, SocketWaiter};
use crate::report::{Machine, Report, Row};

/// How a waiting side waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Busy-poll.
    Spin,
    /// Sleep until notified.
    Event,
    /// Busy-poll for the budget (ns), then sleep.
    SpinThenEvent(u64),
}

/// Spin budget of `spin_then_event` in the benchmark (ns).
pub const SPIN_BUDGET_NS: u64 = 50_000;

impl Wait {
    /// Every strategy, in report order.
    pub const ALL: [Wait; 3] = [Wait::Spin, Wait::Event, Wait::SpinThenEvent(SPIN_BUDGET_NS)];

    /// Its name in reports and configs.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Spin => "spin",
            Self::Event => "event",
            Self::SpinThenEvent(_) => "spin_then_event",
        }
    }

    /// Parses a name (the budget is [`SPIN_BUDGET_NS`]).
    #[must_use]
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|w| w.name() == s)
    }

    fn toml(self) -> String {
        match self {
            Self::SpinThenEvent(b) => format!(
                "wait = \"spin_then_event\"\nspin_budget_us = {}\n",
                b as f64 / 1e3
            ),
            w => format!("wait = \"{}\"\n", w.name()),
        }
    }
}

/// Polls `poll` with strategy `wait` (events on `listener`) until it yields or
/// `deadline_ns` passes.
pub fn wait_until<T>(
    wait: Wait,
    listener: &Listener<ipc::Service>,
    deadline_ns: u64,
    mut poll: impl FnMut() -> Option<T>,
) -> Option<T> {
    let started = monotonic_ns();
    loop {
        if let Some(v) = poll() {
            return Some(v);
        }
        let now = monotonic_ns();
        if now >= deadline_ns {
            return None;
        }
        let spin = match wait {
            Wait::Spin => true,
            Wait::Event => false,
            Wait::SpinThenEvent(b) => now - started < b,
        };
        if spin {
            std::hint::spin_loop();
        } else {
            let _ = listener.timed_wait(
                |_| {},
                Duration::from_millis(10).min(Duration::from_nanos(deadline_ns - now)),
            );
        }
    }
}

type PubSub = publish_subscribe::PortFactory<ipc::Service, PlantState, ()>;
type Event = event::PortFactory<ipc::Service>;

/// The four services of a raw ping-pong named `name`.
///
/// # Errors
/// iceoryx2 errors.
pub fn iox_services(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<(PubSub, PubSub, Event, Event), Box<dyn std::error::Error + Send + Sync>> {
    let ps = |dir: &str| -> Result<PubSub, Box<dyn std::error::Error + Send + Sync>> {
        Ok(node
            .service_builder(&ServiceName::new(&format!("deltacell-bench/{name}/{dir}"))?)
            .publish_subscribe::<PlantState>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(4)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()?)
    };
    let ev = |dir: &str| -> Result<Event, Box<dyn std::error::Error + Send + Sync>> {
        Ok(node
            .service_builder(&ServiceName::new(&format!("deltacell-bench/{name}/{dir}"))?)
            .event()
            .open_or_create()?)
    };
    Ok((ps("ping")?, ps("pong")?, ev("ping")?, ev("pong")?))
}

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The short plan (within 60 s) instead of the full one (within 10 min).
    pub quick: bool,
    /// Round trips per case, rounded up to whole 200-sample cell iterations
    /// (default: 400 quick, 6000 full; busy-polling on one core costs ~8 ms each).
    pub round_trips: Option<u64>,
    /// This executable (helpers are `deltacell bench-peer ...`, cells `deltacell <role>`).
    pub exe: PathBuf,
    /// The scenario whose cell is measured (its path is shortened to 200 samples).
    pub config: PathBuf,
    /// Scratch folder for cell runs and sockets.
    pub scratch: PathBuf,
}

/// Placements that exist on 2 cores: (ping/controller CPU, pong/plant CPU).
const PLACEMENTS: [(&str, usize, usize); 2] = [("one core", 0, 0), ("one per core", 0, 1)];

/// The CPU the load runs on: the second one.
const LOAD_CPU: usize = 1;

struct Burner(Child);

impl Drop for Burner {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn peer(exe: &Path, args: &[String]) -> std::io::Result<Child> {
    Command::new(exe)
        .arg("bench-peer")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
}

fn peer_args(kind: &str, name: &str, wait: Wait, cpu: usize, count: u64) -> Vec<String> {
    vec![
        kind.into(),
        "--name".into(),
        name.into(),
        "--wait".into(),
        wait.name().into(),
        "--cpu".into(),
        cpu.to_string(),
        "--count".into(),
        count.to_string(),
    ]
}

/// Runs the benchmark.
///
/// # Errors
/// Setup errors; a case that fails is reported in its row instead.
pub fn run_bench(
    o: &BenchOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<Report, Box<dyn std::error::Error + Send + Sync>> {
    std::fs::create_dir_all(&o.scratch)?;
    // Read before this process pins itself to one CPU per case.
    let machine = Machine::read();
    // Whole cell iterations of 200 samples, and the same count for every case.
    let n = o
        .round_trips
        .unwrap_or(if o.quick { 400 } else { 6000 })
        .div_ceil(LOCKSTEP_SAMPLES)
        * LOCKSTEP_SAMPLES;
    let timer_samples = match o.round_trips {
        Some(_) => n.max(800),
        None if o.quick => 2000,
        None => 20_000,
    };
    let mut rows = Vec::new();
    let tag = format!("b{}", std::process::id());
    for loaded in [false, true] {
        let _burner = if loaded {
            Some(Burner(peer(
                &o.exe,
                &["burn".into(), "--cpu".into(), LOAD_CPU.to_string()],
            )?))
        } else {
            None
        };
        let load = if loaded { "load on cpu 1" } else { "idle" };
        for (placement, ping_cpu, pong_cpu) in PLACEMENTS {
            for wait in Wait::ALL {
                let case = format!("{tag}_{}_{}_{}", u8::from(loaded), pong_cpu, wait.name());
                progress(&format!(
                    "{load}, {placement}, {}: iceoryx2, socket, cell",
                    wait.name()
                ));
                let base = Row::new("iceoryx2", wait.name(), placement, load);
                rows.push(fill(
                    base,
                    iox_ping(&o.exe, &case, wait, ping_cpu, pong_cpu, n),
                ));
                let base = Row::new("socket", wait.name(), placement, load);
                rows.push(fill(
                    base,
                    socket_ping(
                        &o.exe,
                        &o.scratch.join(format!("{case}.sock")),
                        wait,
                        ping_cpu,
                        pong_cpu,
                        n,
                    ),
                ));
                rows.push(cell_row(
                    o, &case, wait, placement, load, ping_cpu, pong_cpu, n,
                ));
            }
        }
    }
    // The timer floor and the cell's realtime period jitter, under the same scheduling.
    for fifo in [false, true] {
        let sched = if fifo { "SCHED_FIFO 80" } else { "SCHED_OTHER" };
        progress(&format!("timer floor and realtime cell, {sched}"));
        let mut args = vec![
            "timer".to_string(),
            "--cpu".into(),
            LOAD_CPU.to_string(),
            "--count".into(),
            timer_samples.to_string(),
        ];
        if fifo {
            args.extend(["--fifo".into(), "80".into()]);
        }
        let timer = peer(&o.exe, &args)?.wait_with_output()?;
        let mut row = Row::new("timer floor", "clock_nanosleep", "cpu 1", sched);
        let parsed = serde_json::from_slice::<serde_json::Value>(&timer.stdout)
            .map_err(|e| e.to_string())
            .and_then(|v| Ok((summary_of(&v["summary"])?, v["granted"].to_string())));
        match parsed {
            Ok((summary, granted)) => {
                row.set(&summary);
                row.granted = Some(granted);
            }
            Err(e) => row.error = Some(format!("timer probe: {e}")),
        }
        rows.push(row);
        rows.push(cell_realtime_row(
            o,
            &format!("{tag}_rt{}", u8::from(fifo)),
            fifo,
            sched,
            timer_samples,
        ));
    }
    if let Some(row) = cyclictest(timer_samples) {
        rows.push(row);
    }
    let mut report = Report {
        machine,
        round_trips: n,
        rows,
        goals: Vec::new(),
    };
    report.compute_ratios();
    Ok(report)
}

/// A histogram summary from `latency.json` or a probe; an error, never zeros.
fn summary_of(v: &serde_json::Value) -> Result<LatencySummary, String> {
    serde_json::from_value(v.clone()).map_err(|e| format!("no histogram ({e}): {v}"))
}

fn fill(mut row: Row, r: Result<LatencySummary, Box<dyn std::error::Error + Send + Sync>>) -> Row {
    match r {
        Ok(s) => row.set(&s),
        Err(e) => row.error = Some(e.to_string()),
    }
    row
}

fn pin(cpu: usize) {
    let _ = RtRequest {
        cpu: Some(cpu),
        fifo_priority: None,
        mlockall: false,
    }
    .apply();
}

/// Back to every CPU, so that the cell's unpinned roles (started from here) are free.
fn unpin() {
    let mut set = nix::sched::CpuSet::new();
    let cores = std::fs::read_to_string("/sys/devices/system/cpu/online")
        .ok()
        .and_then(|s| {
            s.trim()
                .rsplit(['-', ','])
                .next()
                .and_then(|v| v.parse::<usize>().ok())
        })
        .unwrap_or(0);
    for c in 0..=cores {
        let _ = set.set(c);
    }
    let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
}

/// Raw iceoryx2 ping-pong: this process pings from `ping_cpu`, a helper on
/// `pong_cpu` echoes.
fn iox_ping(
    exe: &Path,
    name: &str,
    wait: Wait,
    ping_cpu: usize,
    pong_cpu: usize,
    n: u64,
) -> Result<LatencySummary, Box<dyn std::error::Error + Send + Sync>> {
    pin(ping_cpu);
    let cell = Cell::new(name, 16);
    let node = cell.node("bench-ping")?;
    let (ping, pong, ping_ev, pong_ev) = iox_services(&node, name)?;
    let publisher = ping.publisher_builder().create()?;
    let sub = pong.subscriber_builder().create()?;
    let notifier = ping_ev.notifier_builder().create()?;
    let listener = pong_ev.listener_builder().create()?;
    let mut child = peer(exe, &peer_args("iceoryx2", name, wait, pong_cpu, n))?;
    let start = monotonic_ns();
    while ping.dynamic_config().number_of_subscribers() < 1
        || pong.dynamic_config().number_of_publishers() < 1
    {
        if monotonic_ns() - start > 10_000_000_000 {
            let _ = child.kill();
            return Err("iceoryx2 peer did not connect".into());
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut hist = Latency::new();
    for k in 0..n {
        let t0 = monotonic_ns();
        let mut s = PlantState::default();
        s.stamp.seq = k;
        publisher.send_copy(s)?;
        let _ = notifier.notify();
        let got = wait_until(wait, &listener, t0 + 5_000_000_000, || {
            sub.receive().ok().flatten().map(|s| s.stamp.seq)
        });
        if got != Some(k) {
            let _ = child.kill();
            return Err(format!("round trip {k} lost").into());
        }
        hist.record(monotonic_ns() - t0);
    }
    let _ = child.wait();
    drop((
        publisher, sub, notifier, listener, ping, pong, ping_ev, pong_ev, node,
    ));
    let _ = cell.remove_leftovers();
    Ok(hist.summary())
}

/// Unix-domain-socket ping-pong with the same payload.
fn socket_ping(
    exe: &Path,
    path: &Path,
    wait: Wait,
    ping_cpu: usize,
    pong_cpu: usize,
    n: u64,
) -> Result<LatencySummary, Box<dyn std::error::Error + Send + Sync>> {
    pin(ping_cpu);
    let _ = std::fs::remove_file(path);
    let listener = UnixListener::bind(path)?;
    let mut child = peer(
        exe,
        &peer_args("socket", &path.display().to_string(), wait, pong_cpu, n),
    )?;
    let (stream, _) = listener.accept()?;
    let mut s = SocketWaiter::new(stream, wait)?;
    let mut hist = Latency::new();
    let mut buf = [0u8; PAYLOAD];
    for k in 0..n {
        buf[..8].copy_from_slice(&k.to_le_bytes());
        let t0 = monotonic_ns();
        s.stream.write_all(&buf)?;
        s.read_exact(&mut buf)?;
        hist.record(monotonic_ns() - t0);
        if buf[..8] != k.to_le_bytes() {
            let _ = child.kill();
            return Err(format!("round trip {k} out of order").into());
        }
    }
    let _ = child.wait();
    let _ = std::fs::remove_file(path);
    Ok(hist.summary())
}

/// Samples per iteration of the lockstep benchmark cells: the same 0.8 s path and
/// physics (RK4 at 0.1 ms) sampled at 4 ms, so that a case is whole iterations.
const LOCKSTEP_SAMPLES: u64 = 200;

/// A scenario file for a benchmark cell named `name`: the base config with its
/// `[timing]` replaced by `extra`'s; `coarse` (lockstep cases) also drops its
/// `[process]` tables for `extra`'s and samples the path at 4 ms (40 substeps: the
/// same 0.1 ms integration); otherwise `extra`'s role settings merge over the config's.
fn cell_config(
    o: &BenchOptions,
    name: &str,
    extra: &str,
    coarse: bool,
) -> Result<PathBuf, Box<dyn std::error::Error + Send + Sync>> {
    let mut doc: toml::Table = std::fs::read_to_string(&o.config)?.parse()?;
    doc.remove("timing");
    // Lockstep cases set their own placement; realtime rows keep the config's.
    let mut processes = match doc.remove("process") {
        Some(toml::Value::Table(t)) if !coarse => t,
        _ => toml::Table::new(),
    };
    let table = |doc: &mut toml::Table, key: &str| -> Result<toml::Table, String> {
        match doc.remove(key) {
            None => Ok(toml::Table::new()),
            Some(toml::Value::Table(t)) => Ok(t),
            Some(_) => Err(format!("{}: `{key}` is not a table", o.config.display())),
        }
    };
    let mut cell = table(&mut doc, "cell")?;
    cell.insert("name".into(), name.into());
    if coarse {
        cell.insert("period_s".into(), 0.004.into());
        cell.insert("substeps".into(), 40.into());
    }
    doc.insert("cell".into(), cell.into());
    for (k, v) in extra.parse::<toml::Table>()? {
        if let (true, toml::Value::Table(roles)) = (k == "process", &v) {
            // Merge role by role over the config's own.
            for (role, settings) in roles {
                let entry = processes
                    .entry(role.clone())
                    .or_insert_with(|| toml::Table::new().into());
                if let (Some(into), toml::Value::Table(from)) = (entry.as_table_mut(), settings) {
                    for (key, value) in from {
                        into.insert(key.clone(), value.clone());
                    }
                }
            }
        } else {
            doc.insert(k, v);
        }
    }
    if !processes.is_empty() {
        doc.insert("process".into(), processes.into());
    }
    let path = o.scratch.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&doc)?)?;
    Ok(path)
}

/// Runs a cell under an in-process supervisor and returns its `latency.json`.
fn run_cell(
    o: &BenchOptions,
    cfg: &Path,
    mode: Mode,
    iterations: u32,
) -> Result<serde_json::Value, Box<dyn std::error::Error + Send + Sync>> {
    let scenario = Scenario::load(cfg).map_err(|e| e.to_string())?;
    let out = cfg.with_extension("out");
    let mbilc = scenario
        .controllers
        .iter()
        .position(|c| c.name == "mbilc")
        .unwrap_or(0) as u32;
    let plan = Plan {
        config: cfg.to_path_buf(),
        out: out.clone(),
        mode,
        controllers: vec![mbilc],
        iterations,
        attach: false,
        exe: o.exe.clone(),
    };
    match supervise(&scenario, &plan, &mut |_p: Progress| {})? {
        Ended::Completed => {}
        Ended::Interrupted(w) | Ended::Fault(w) => return Err(w.into()),
    }
    Ok(serde_json::from_str(&std::fs::read_to_string(
        out.join("latency.json"),
    )?)?)
}

#[allow(clippy::too_many_arguments)]
fn cell_row(
    o: &BenchOptions,
    name: &str,
    wait: Wait,
    placement: &str,
    load: &str,
    controller_cpu: usize,
    plant_cpu: usize,
    n: u64,
) -> Row {
    let mut row = Row::new("cell", wait.name(), placement, load);
    let extra = format!(
        "[timing]\nheartbeat_timeout_ms = 5000.0\nsetpoint_lead = 16\n[process.plant]\ncpu = {plant_cpu}\n{}[process.controller]\ncpu = {controller_cpu}\n{}",
        wait.toml(),
        wait.toml()
    );
    unpin();
    let result = cell_config(o, name, &extra, true)
        .and_then(|cfg| run_cell(o, &cfg, Mode::Lockstep, (n / LOCKSTEP_SAMPLES) as u32));
    match result {
        Ok(l) => fill_from_run(&mut row, &l, "round_trip"),
        Err(e) => row.error = Some(e.to_string()),
    }
    row
}

/// A row from the first run of a cell's `latency.json`: the histogram `key`, the
/// controller's compute p99, deadline misses and samples lost.
fn fill_from_run(row: &mut Row, latency: &serde_json::Value, key: &str) {
    let r = &latency["runs"][0];
    match summary_of(&r[key]) {
        Ok(s) => row.set(&s),
        Err(e) => row.error = Some(e),
    }
    row.compute_p99_ns = r["controller_compute"]["p99_ns"].as_u64();
    row.deadline_misses = r["deadline_misses"].as_u64().filter(|m| *m > 0);
    row.lost = Some(
        ["state", "setpoint", "command", "applied"]
            .iter()
            .map(|k| r["samples_lost"][k].as_u64().unwrap_or(0))
            .sum(),
    );
}

fn cell_realtime_row(o: &BenchOptions, name: &str, fifo: bool, sched: &str, cycles: u64) -> Row {
    let mut row = Row::new("cell realtime jitter", "config's", "config's", sched);
    // The config's own placement and waits; SCHED_FIFO and mlockall on top for the
    // plant and the controller when asked; liveness lenient (a VM stall is not the
    // subject here).
    let prio = |p: u32| {
        if fifo {
            format!("priority = {p}\nmlockall = true\n")
        } else {
            String::new()
        }
    };
    let extra = format!(
        "[timing]\nheartbeat_timeout_ms = 5000.0\nsetpoint_lead = 16\nhold_cycles = 1000000\n\
         [process.plant]\n{}[process.controller]\n{}",
        prio(80),
        prio(79)
    );
    unpin();
    // The configured period (1 ms): 800 samples per iteration.
    let result = cell_config(o, name, &extra, false).and_then(|cfg| {
        let per_iteration = Scenario::load(&cfg)
            .map_err(|e| e.to_string())?
            .references
            .len() as u64;
        run_cell(
            o,
            &cfg,
            Mode::Realtime,
            cycles.div_ceil(per_iteration) as u32,
        )
    });
    match result {
        Ok(l) => {
            fill_from_run(&mut row, &l, "period_jitter");
            row.deadline_misses = l["runs"][0]["deadline_misses"].as_u64();
            row.granted = Some(l["granted"]["plant"].to_string());
        }
        Err(e) => row.error = Some(e.to_string()),
    }
    row
}

/// `cyclictest`'s own figures (min/avg/max only), when it is installed.
fn cyclictest(samples: u64) -> Option<Row> {
    let out = Command::new("cyclictest")
        .args([
            "-m",
            "-q",
            "-p",
            "80",
            "-i",
            "1000",
            "-a",
            "1",
            "-t",
            "1",
            "-l",
            &samples.to_string(),
        ])
        .output()
        .ok()?;
    let text = String::from_utf8_lossy(&out.stdout);
    let field = |key: &str| -> Option<u64> {
        let at = text.find(key)? + key.len();
        text[at..].split_whitespace().next()?.parse().ok()
    };
    let mut row = Row::new("cyclictest", "clock_nanosleep", "cpu 1", "SCHED_FIFO 80");
    row.p50_ns = field("Avg:").map(|us| us * 1000);
    row.max_ns = field("Max:").map(|us| us * 1000);
    row.count = Some(samples);
    row.note = Some("cyclictest reports min/avg/max only: avg shown as p50".into());
    Some(row)
}
