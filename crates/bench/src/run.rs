//! The measurement plan and its execution.

use std::io::Write;
use std::net::UdpSocket;
use std::os::unix::net::UnixListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use deltacell_config::{Scenario, read_table};
use deltacell_model::Delta;
use deltacell_msgs::{Cell, Mode, PlantState, Role};
use deltacell_run_folder::{self as run_folder, Granted, LatencyFile, LatencyRun, Quantiles};
use deltacell_runtime::{Bells, Latency, QUOTA_STALL_NS, RtRequest, monotonic_ns};
use deltacell_sim::{Plant, period_times};
use deltacell_supervisor::{Ended, Plan, Progress, supervise};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::error::{BenchError, chain};
use crate::peer::{PAYLOAD, SocketWaiter};
use crate::report::{
    BELL, LockstepFloor, Machine, REALTIME, Report, Row, UDP_PLACEMENT, WALL_RUN, WALL_SIM,
    WALL_SIM_BARE, WallRow, rate_name,
};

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

/// How a side of a raw ping-pong is woken when its wait sleeps: iceoryx2's own
/// event (a Unix datagram socket), or the cell's bell (a futex word in shared
/// memory: what the cell's roles sleep on, [`Bells`]).
pub(crate) enum Wakeup {
    /// iceoryx2's event service, one per direction.
    Event {
        /// Wakes the other side.
        notifier: Box<Notifier<ipc::Service>>,
        /// Where this side sleeps.
        listener: Box<Listener<ipc::Service>>,
    },
    /// The cell's bells: this side sleeps on `mine` and rings `theirs`.
    Bell {
        /// The cell's wake-up segment.
        bells: Bells,
        /// The bell this side sleeps on.
        mine: Role,
        /// The bell of the other side.
        theirs: Role,
        /// `mine`'s rings as the last wait saw them.
        seen: u32,
    },
}

impl Wakeup {
    /// The bell side `mine` of `cell` (the other side's is `theirs`).
    ///
    /// # Errors
    /// [`BenchError::Bells`].
    pub(crate) fn bell(cell: &Cell, mine: Role, theirs: Role) -> Result<Self, BenchError> {
        let bells = Bells::open(cell)?;
        let seen = bells.rung(mine);
        Ok(Self::Bell {
            bells,
            mine,
            theirs,
            seen,
        })
    }

    /// Wakes the other side (the bell: a syscall only if it sleeps).
    pub(crate) fn notify(&self) {
        match self {
            Self::Event { notifier, .. } => {
                let _ = notifier.notify();
            }
            Self::Bell { bells, theirs, .. } => bells.ring(*theirs),
        }
    }

    /// Sleeps until woken or `d` has passed.
    fn sleep(&mut self, d: Duration) {
        match self {
            Self::Event { listener, .. } => {
                let _ = listener.timed_wait(|_| {}, d);
            }
            Self::Bell {
                bells, mine, seen, ..
            } => *seen = bells.wait(*mine, *seen, d),
        }
    }
}

/// Polls `poll` with strategy `wait` (sleeping on `wake`) until it yields or
/// `deadline_ns` passes.
pub(crate) fn wait_until<T>(
    wait: Wait,
    wake: &mut Wakeup,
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
            wake.sleep(Duration::from_millis(10).min(Duration::from_nanos(deadline_ns - now)));
        }
    }
}

type PubSub = publish_subscribe::PortFactory<ipc::Service, PlantState, ()>;
type Event = event::PortFactory<ipc::Service>;

/// The iceoryx2 service name of direction `dir` of the raw ping-pong `name`.
fn service_name(name: &str, dir: &str) -> Result<(String, ServiceName), BenchError> {
    let text = format!("deltacell-bench/{name}/{dir}");
    match ServiceName::new(&text) {
        Ok(s) => Ok((text, s)),
        Err(source) => Err(BenchError::ServiceName { name: text, source }),
    }
}

/// The four services of a raw ping-pong named `name`.
///
/// # Errors
/// [`BenchError::ServiceName`], [`BenchError::PubSubService`] or
/// [`BenchError::EventService`].
pub(crate) fn iox_services(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<(PubSub, PubSub, Event, Event), BenchError> {
    let ps = |dir: &str| -> Result<PubSub, BenchError> {
        let (text, service) = service_name(name, dir)?;
        node.service_builder(&service)
            .publish_subscribe::<PlantState>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(4)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|source| BenchError::PubSubService { name: text, source })
    };
    let ev = |dir: &str| -> Result<Event, BenchError> {
        let (text, service) = service_name(name, dir)?;
        node.service_builder(&service)
            .event()
            .open_or_create()
            .map_err(|source| BenchError::EventService { name: text, source })
    };
    Ok((ps("ping")?, ps("pong")?, ev("ping")?, ev("pong")?))
}

/// The cell `cell`'s iceoryx2 node `name`.
pub(crate) fn iox_node(cell: &Cell, name: &str) -> Result<Node<ipc::Service>, BenchError> {
    cell.node(name).map_err(|source| BenchError::Node {
        name: name.to_string(),
        source,
    })
}

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The short plan (within 60 s: 2 s timer probes, 1.6 s realtime runs) instead
    /// of the full one (within 10 min: 20 s probes, 16 s realtime runs).
    pub quick: bool,
    /// Round trips per case, rounded up to whole 200-sample cell iterations
    /// (default: 400 quick, 6000 full; busy-polling on one core costs ~8 ms each).
    /// When given, the timer probes and realtime runs last that many ms (at least
    /// 800: one iteration of the path).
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

/// Starts `exe bench-peer <args>` (`args[0]` is the helper's kind).
fn peer(exe: &Path, args: &[String]) -> Result<Child, BenchError> {
    Command::new(exe)
        .arg("bench-peer")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|source| BenchError::Spawn {
            exe: exe.to_path_buf(),
            kind: args.first().cloned().unwrap_or_default(),
            source,
        })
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
/// [`BenchError::Scratch`] or [`BenchError::Spawn`] (of the CPU load); a case that
/// fails is reported in its row instead.
pub fn run_bench(o: &BenchOptions, progress: &mut dyn FnMut(&str)) -> Result<Report, BenchError> {
    std::fs::create_dir_all(&o.scratch).map_err(|source| BenchError::Scratch {
        dir: o.scratch.clone(),
        source,
    })?;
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
                    "{load}, {placement}, {}: iceoryx2, iceoryx2 + bell, socket, cell",
                    wait.name()
                ));
                for raw in [Raw::Event, Raw::Bell] {
                    // Spinning never sleeps: woken by a bell, it is the event row.
                    if raw == Raw::Bell && wait == Wait::Spin {
                        continue;
                    }
                    let base = Row::new(raw.transport(), wait.name(), placement, load);
                    let case = format!("{case}_{}", raw.peer_kind());
                    rows.push(fill(
                        base,
                        iox_ping(&o.exe, &case, (raw, wait), ping_cpu, pong_cpu, n)
                            .map(|h| h.summary()),
                    ));
                }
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
    progress("host stalls: a busy loop on each core at once");
    rows.extend(stall_rows(o, if o.quick { 1_000 } else { 5_000 }));
    // The timer floor of a plain absolute sleep, with and without SCHED_FIFO.
    let probe_ns = timer_samples * 1_000_000;
    for fifo in [false, true] {
        progress(&format!(
            "timer floor, clock_nanosleep, {}",
            sched_name(fifo, false)
        ));
        rows.push(timer_row(o, fifo, 1_000_000, None, timer_samples));
    }
    // The realtime cell per rate and wait strategy, beside the sleep-then-spin floor
    // with the time-triggered cell's own period and margin.
    let realtime_ns = match o.round_trips {
        Some(_) => probe_ns,
        None if o.quick => 1_600_000_000,
        None => 16_000_000_000,
    };
    for rate in &RATES {
        rows.extend(realtime_rows(
            o,
            &tag,
            rate,
            probe_ns,
            realtime_ns,
            progress,
        ));
    }
    if let Some(row) = cyclictest(timer_samples) {
        rows.push(row);
    }
    // What a user's commands take: 3 alternating rounds of the scenario as given
    // (1 with --quick; 1 of one iteration with --round-trips, which only shows
    // the rows work: the cell's 0.5 s start is most of such a run).
    let (rounds, iterations) = match o.round_trips {
        Some(_) => (1, Some(1)),
        None if o.quick => (1, None),
        None => (3, None),
    };
    progress("lockstep floor: the plant's period and the hand-off, on one core");
    let floor = lockstep_floor(o, &tag, iterations);
    let wall = wall_rows(o, &tag, rounds, iterations, progress);
    let mut report = Report {
        machine,
        round_trips: n,
        rows,
        wall,
        floor,
        goals: Vec::new(),
    };
    report.compute_ratios();
    Ok(report)
}

/// A histogram summary from a timer probe's report; an error, never zeros.
fn summary_of(v: &serde_json::Value) -> Result<Quantiles, BenchError> {
    let no = |source| BenchError::NoHistogram {
        value: v.to_string(),
        source,
    };
    let q: Quantiles = serde_json::from_value(v.clone()).map_err(no)?;
    // `Quantiles` reads a missing field as 0 (`latency.json` of older runs); a
    // probe's summary has them all, or it is not one.
    if let serde_json::Value::Object(fields) = serde_json::to_value(q).map_err(no)?
        && let Some(k) = fields.keys().find(|k| v.get(k.as_str()).is_none())
    {
        let missing = serde::de::Error::custom(format_args!("missing field `{k}`"));
        return Err(no(missing));
    }
    Ok(q)
}

fn fill(mut row: Row, r: Result<Quantiles, BenchError>) -> Row {
    match r {
        Ok(s) => row.set(&s),
        Err(e) => row.error = Some(chain(&e)),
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

/// The raw iceoryx2 ping-pongs: woken by iceoryx2's own event, or by the cell's
/// bells (the cell's transport without the cell).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Raw {
    /// iceoryx2's event service (a Unix datagram socket).
    Event,
    /// The cell's bells (a futex in shared memory).
    Bell,
}

impl Raw {
    /// Its transport name in the report.
    pub(crate) fn transport(self) -> &'static str {
        match self {
            Self::Event => "iceoryx2",
            Self::Bell => BELL,
        }
    }

    /// Its helper's kind (`deltacell bench-peer <kind>`).
    fn peer_kind(self) -> &'static str {
        match self {
            Self::Event => "iceoryx2",
            Self::Bell => "bell",
        }
    }

    /// The waking side of the ping-pong `name` in `cell`: the ping (`pong =
    /// false`) or the pong.
    pub(crate) fn wakeup(
        self,
        cell: &Cell,
        (ping_ev, pong_ev): (&Event, &Event),
        pong: bool,
    ) -> Result<Wakeup, BenchError> {
        // As in the cell: the plant (pong) sleeps on its bell, the controller
        // (ping) on its own.
        let (mine, theirs, sleep_on, notify) = if pong {
            (Role::Plant, Role::Controller, ping_ev, pong_ev)
        } else {
            (Role::Controller, Role::Plant, pong_ev, ping_ev)
        };
        match self {
            Self::Event => Ok(Wakeup::Event {
                notifier: Box::new(notify.notifier_builder().create()?),
                listener: Box::new(sleep_on.listener_builder().create()?),
            }),
            Self::Bell => Wakeup::bell(cell, mine, theirs),
        }
    }
}

/// Raw iceoryx2 ping-pong, woken as `raw` says: this process pings from
/// `ping_cpu`, a helper on `pong_cpu` echoes.
fn iox_ping(
    exe: &Path,
    name: &str,
    (raw, wait): (Raw, Wait),
    ping_cpu: usize,
    pong_cpu: usize,
    n: u64,
) -> Result<Latency, BenchError> {
    pin(ping_cpu);
    let cell = Cell::new(name, 16);
    let node = iox_node(&cell, "bench-ping")?;
    let (ping, pong, ping_ev, pong_ev) = iox_services(&node, name)?;
    let publisher = ping.publisher_builder().create()?;
    let sub = pong.subscriber_builder().create()?;
    let mut wake = raw.wakeup(&cell, (&ping_ev, &pong_ev), false)?;
    let mut child = peer(exe, &peer_args(raw.peer_kind(), name, wait, pong_cpu, n))?;
    let start = monotonic_ns();
    while ping.dynamic_config().number_of_subscribers() < 1
        || pong.dynamic_config().number_of_publishers() < 1
    {
        if monotonic_ns() - start > 10_000_000_000 {
            let _ = child.kill();
            return Err(BenchError::NotConnected {
                transport: raw.transport(),
            });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut hist = Latency::new();
    for k in 0..n {
        let t0 = monotonic_ns();
        let mut s = PlantState::default();
        s.stamp.seq = k;
        publisher.send_copy(s)?;
        wake.notify();
        let got = wait_until(wait, &mut wake, t0 + 5_000_000_000, || {
            sub.receive().ok().flatten().map(|s| s.stamp.seq)
        });
        if got != Some(k) {
            let _ = child.kill();
            return Err(BenchError::Lost(k));
        }
        hist.record(monotonic_ns() - t0);
    }
    let _ = child.wait();
    drop((publisher, sub, wake, ping, pong, ping_ev, pong_ev, node));
    let _ = cell.remove_leftovers();
    Ok(hist)
}

/// Unix-domain-socket ping-pong with the same payload.
fn socket_ping(
    exe: &Path,
    path: &Path,
    wait: Wait,
    ping_cpu: usize,
    pong_cpu: usize,
    n: u64,
) -> Result<Quantiles, BenchError> {
    pin(ping_cpu);
    let _ = std::fs::remove_file(path);
    let listener = UnixListener::bind(path).map_err(|source| BenchError::Listen {
        path: path.to_path_buf(),
        source,
    })?;
    let mut child = peer(
        exe,
        &peer_args("socket", &path.display().to_string(), wait, pong_cpu, n),
    )?;
    let (stream, _) = listener.accept().map_err(BenchError::Socket)?;
    let mut s = SocketWaiter::new(stream, wait).map_err(BenchError::Socket)?;
    let mut hist = Latency::new();
    let mut buf = [0u8; PAYLOAD];
    for k in 0..n {
        buf[..8].copy_from_slice(&k.to_le_bytes());
        let t0 = monotonic_ns();
        s.stream.write_all(&buf).map_err(BenchError::Socket)?;
        s.read_exact(&mut buf).map_err(BenchError::Socket)?;
        hist.record(monotonic_ns() - t0);
        if buf[..8] != k.to_le_bytes() {
            let _ = child.kill();
            return Err(BenchError::OutOfOrder(k));
        }
    }
    let _ = child.wait();
    let _ = std::fs::remove_file(path);
    Ok(hist.summary())
}

/// Samples per iteration of the lockstep benchmark cells: the same 0.8 s path and
/// physics (RK4 at 0.1 ms) sampled at 4 ms, so that a case is whole iterations.
const LOCKSTEP_SAMPLES: u64 = 200;

/// How a benchmark cell's config is made from its base file.
enum Layout {
    /// Lockstep cases: the path sampled at 4 ms (40 substeps: the same 0.1 ms
    /// integration), the base's `[timing]` and `[process]` replaced by the overlay's.
    Lockstep,
    /// Realtime cases: the base's rate and `[timing]`, its `[process]` tables replaced
    /// by these; the overlay's keys merge over it all.
    Realtime(toml::Table),
    /// The throughput rows: the base as it is, the overlay merged over it.
    AsGiven,
}

/// Merges `from` into `into`: tables key by key (recursively), other values replace.
fn merge(into: &mut toml::Table, from: toml::Table) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

/// The table `key` of `doc` (empty if absent).
fn table_of(doc: &toml::Table, key: &str, file: &Path) -> Result<toml::Table, BenchError> {
    match doc.get(key) {
        None => Ok(toml::Table::new()),
        Some(toml::Value::Table(t)) => Ok(t.clone()),
        Some(_) => Err(BenchError::NotATable {
            file: file.to_path_buf(),
            key: key.to_string(),
        }),
    }
}

/// One of the benchmark's own TOML fragments.
fn built_in(text: &str) -> Result<toml::Table, BenchError> {
    text.parse().map_err(BenchError::BuiltIn)
}

/// A scenario file for a benchmark cell named `name`: `base` laid out as `layout`
/// says, with `overlay` merged over it.
fn cell_config(
    o: &BenchOptions,
    base: &Path,
    name: &str,
    layout: Layout,
    overlay: toml::Table,
) -> Result<PathBuf, BenchError> {
    let mut doc = read_table(base)?;
    table_of(&doc, "cell", base)?;
    match layout {
        Layout::Lockstep => {
            doc.remove("timing");
            doc.remove("process");
            merge(
                &mut doc,
                built_in("[cell]\nperiod_s = 0.004\nsubsteps = 40\n")?,
            );
        }
        Layout::Realtime(processes) => {
            doc.insert("process".into(), processes.into());
        }
        Layout::AsGiven => {}
    }
    merge(&mut doc, overlay);
    let mut cell = toml::Table::new();
    cell.insert("name".into(), name.into());
    merge(
        &mut doc,
        [("cell".to_string(), cell.into())].into_iter().collect(),
    );
    let path = o.scratch.join(format!("{name}.toml"));
    let text = toml::to_string(&doc).map_err(|source| BenchError::SerializeConfig {
        path: path.clone(),
        source,
    })?;
    std::fs::write(&path, text).map_err(|source| BenchError::WriteConfig {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// Runs a cell under an in-process supervisor and returns its `latency.json`, with
/// the fault that ended the session early, if one did (the file then holds what was
/// measured until then).
fn run_cell(
    o: &BenchOptions,
    cfg: &Path,
    mode: Mode,
    iterations: u32,
) -> Result<(LatencyFile, Option<String>), BenchError> {
    let scenario = Scenario::load(cfg)?;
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
    let fault = match supervise(&scenario, &plan, &mut |_p: Progress| {})? {
        Ended::Completed => None,
        Ended::Interrupted(w) | Ended::Fault(w) => Some(w),
    };
    let latency = match run_folder::read_latency(&out) {
        Ok(Some(l)) => Ok(l),
        Ok(None) => Err(BenchError::NoLatency { dir: out.clone() }),
        Err(e) => Err(BenchError::Latency(e)),
    };
    match (latency, fault) {
        (Ok(l), fault) => Ok((l, fault)),
        (Err(_), Some(fault)) => Err(BenchError::CellFault(fault)),
        (Err(e), None) => Err(e),
    }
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
        "[timing]\nprogress_timeout_ms = 5000.0\nprogress_timeout_realtime_ms = 5000.0\nsetpoint_lead = 16\n[process.plant]\ncpu = {plant_cpu}\n{}[process.controller]\ncpu = {controller_cpu}\n{}",
        wait.toml(),
        wait.toml()
    );
    unpin();
    let result = built_in(&extra)
        .and_then(|extra| cell_config(o, &o.config, name, Layout::Lockstep, extra))
        .and_then(|cfg| run_cell(o, &cfg, Mode::Lockstep, (n / LOCKSTEP_SAMPLES) as u32));
    match result {
        Ok((l, fault)) => {
            match l.runs.first() {
                Some(run) => fill_from_run(&mut row, run, "round_trip", run.round_trip),
                None => row.error = Some(NO_RUN.into()),
            }
            row.command_misses = row.command_misses.filter(|m| *m > 0);
            if fault.is_some() {
                row.error = fault;
            }
        }
        Err(e) => row.error = Some(chain(&e)),
    }
    row
}

/// User + sys CPU time of this process's waited-for children so far (s).
fn children_cpu_s() -> f64 {
    use nix::sys::resource::{UsageWho, getrusage};
    getrusage(UsageWho::RUSAGE_CHILDREN).map_or(0.0, |u| {
        let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
        s(u.user_time()) + s(u.system_time())
    })
}

/// Runs `exe args…` to its end, as a user would: its wall and CPU time (s), or
/// why it failed (its exit status and last line of stderr).
fn timed(exe: &Path, args: &[std::ffi::OsString]) -> Result<(f64, f64), String> {
    let cpu = children_cpu_s();
    let start = Instant::now();
    let out = Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| format!("{}: {e}", exe.display()))?;
    let wall = start.elapsed().as_secs_f64();
    if out.status.success() {
        Ok((wall, children_cpu_s() - cpu))
    } else {
        let text = String::from_utf8_lossy(&out.stderr);
        let last = text.lines().rfind(|l| !l.trim().is_empty()).unwrap_or("");
        Err(format!("{}: {last}", out.status))
    }
}

/// The throughput rows: `sim` with and without its record and the lockstep `run`
/// of `--config`, each a child process as a user starts it, `rounds` alternating
/// rounds (a round runs each once, so a pair shares the host's mood).
fn wall_rows(
    o: &BenchOptions,
    tag: &str,
    rounds: usize,
    iterations: Option<u32>,
    progress: &mut dyn FnMut(&str),
) -> Vec<WallRow> {
    unpin();
    let cases = [
        (WALL_SIM, "sim", "sim", ""),
        (WALL_SIM_BARE, "sim", "bare", "[output]\nmcap = false\n"),
        (WALL_RUN, "run", "run", ""),
    ];
    // Each case's row and command line; a config that cannot be written is the
    // row's error, and the case is not run.
    let mut cases: Vec<(WallRow, Vec<std::ffi::OsString>)> = cases
        .iter()
        .map(|(command, verb, short, overlay)| {
            let mut row = WallRow {
                command: (*command).to_string(),
                iterations,
                ..WallRow::default()
            };
            let cfg = built_in(overlay).and_then(|extra| {
                let name = format!("{tag}_{short}");
                cell_config(o, &o.config, &name, Layout::AsGiven, extra)
            });
            let mut args = Vec::new();
            match cfg {
                Ok(cfg) => {
                    let out = cfg.with_extension("out");
                    args.extend([(*verb).into(), cfg.into(), "--out".into(), out.into()]);
                    if let Some(n) = iterations {
                        args.extend(["--iterations".into(), n.to_string().into()]);
                    }
                }
                Err(e) => row.error = Some(chain(&e)),
            }
            (row, args)
        })
        .collect();
    for round in 1..=rounds {
        progress(&format!(
            "wall time, round {round} of {rounds}: sim, sim without its record, run"
        ));
        for (row, args) in cases.iter_mut().filter(|(row, _)| row.error.is_none()) {
            match timed(&o.exe, args) {
                Ok((wall, cpu)) => {
                    row.seconds.push(wall);
                    row.cpu_seconds.push(cpu);
                }
                Err(e) => row.error = Some(format!("round {round}: {e}")),
            }
        }
    }
    cases.into_iter().map(|(row, _)| row).collect()
}

/// Plant periods and hand-offs timed for the lockstep floor: long enough that
/// the host's stalls are in their means.
const FLOOR_SAMPLES: u64 = 50_000;

/// The CPU of the floor's measurements: the plant's in the shipped placement
/// (plant and controller share it).
const FLOOR_CPU: usize = 1;

/// The lockstep floor of `--config` ([`LockstepFloor`]): its cycles (`iterations`
/// per controller if given), the mean plant period and the mean hand-off round
/// trip of the cell's transport (iceoryx2 + bell, event, both sides on one
/// core), each timed here.
fn lockstep_floor(o: &BenchOptions, tag: &str, iterations: Option<u32>) -> LockstepFloor {
    let mut floor = LockstepFloor::default();
    let sc = match Scenario::load(&o.config) {
        Ok(sc) => sc,
        Err(e) => {
            floor.error = Some(chain(&e));
            return floor;
        }
    };
    floor.cycles = sc.controllers.len() as u64
        * u64::from(iterations.unwrap_or(sc.iterations))
        * sc.references.len() as u64;
    pin(FLOOR_CPU);
    match plant_period(&sc, FLOOR_SAMPLES) {
        Ok(h) => floor.plant_period_ns = Some(h.mean_ns().round() as u64),
        Err(e) => floor.error = Some(format!("the plant's period: {e}")),
    }
    let case = format!("{tag}_floor");
    let raw = (Raw::Bell, Wait::Event);
    match iox_ping(&o.exe, &case, raw, FLOOR_CPU, FLOOR_CPU, FLOOR_SAMPLES) {
        Ok(h) => floor.hand_off_ns = Some(h.mean_ns().round() as u64),
        Err(e) => {
            let e = format!("the hand-off: {}", chain(&e));
            floor.error = Some(match floor.error.take() {
                Some(first) => format!("{first}; {e}"),
                None => e,
            });
        }
    }
    unpin();
    floor
}

/// `n` periods (all substeps) of `scenario`'s simulated Delta, held near the
/// path's start by its gravity torque and restarted every iteration, as the
/// plant runs them ([`period_times`]).
fn plant_period(scenario: &Scenario, n: u64) -> Result<Latency, String> {
    let robot = Delta::new(scenario.robot);
    let q0 = scenario
        .references
        .as_slice()
        .first()
        .ok_or("the path has no sample")?
        .q;
    let hold = robot.gravity(&robot.pose(&q0).map_err(|e| e.to_string())?);
    let mut plant = Plant::new(scenario.robot, scenario.plant.clone());
    let every = scenario.references.len();
    let (times, refused) = period_times(&mut plant, q0, &hold, n as usize, every);
    if let Some(e) = refused {
        return Err(e.to_string());
    }
    let mut hist = Latency::new();
    for ns in times {
        hist.record(ns);
    }
    Ok(hist)
}

/// What a row says when its cell's `latency.json` holds no run.
const NO_RUN: &str = "latency.json: no run recorded";

/// A row from the first run of a cell's `latency.json`: its `histogram` (named
/// `key`), the controller's compute p99, command misses and samples lost.
fn fill_from_run(row: &mut Row, run: &LatencyRun, key: &str, histogram: Option<Quantiles>) {
    match histogram {
        Some(q) if q.count > 0 => row.set(&q),
        Some(_) => row.error = Some(format!("no `{key}` values recorded")),
        None => row.error = Some(format!("latency.json: no `{key}` histogram")),
    }
    row.compute_p99_ns = run.controller_compute.map(|q| q.p99_ns);
    row.command_misses = Some(run.command_misses);
    row.lost = Some(run.samples_lost.total());
}

/// A histogram with values in it.
fn recorded(q: Option<Quantiles>) -> Option<Quantiles> {
    q.filter(|q| q.count > 0)
}

/// A control rate of the realtime rows and the shipped config that runs the cell at
/// it.
struct Rate {
    hz: u32,
    /// The shipped realtime config of this rate, looked for next to `--config`.
    file: &'static str,
    /// What it sets, for when it is not there (the same values as shipped).
    fallback: &'static str,
}

/// The time-triggered placement both shipped realtime configs use.
const REALTIME_PROCESSES: &str = "[process.plant]\ncpu = 1\npriority = 80\nmlockall = true\nwait = \"time_triggered\"\n\
     [process.controller]\ncpu = 0\npriority = 79\nmlockall = true\nwait = \"time_triggered\"\n\
     [process.trajectory]\ncpu = 0\nwait = \"event\"\n[process.logger]\ncpu = 0\nwait = \"event\"\n";

const RATES: [Rate; 2] = [
    Rate {
        hz: 1000,
        file: "case1-realtime.toml",
        fallback: "[cell]\nperiod_s = 0.001\nsubsteps = 10\n[timing]\ncommand_deadline_us = 500.0\nspin_margin_us = 100.0\nsetpoint_lead = 16\n",
    },
    Rate {
        hz: 10_000,
        file: "case1-10khz.toml",
        fallback: "[cell]\nperiod_s = 0.0001\nsubsteps = 1\n[timing]\ncommand_deadline_us = 50.0\nspin_margin_us = 60.0\nsetpoint_lead = 32\n",
    },
];

/// How the plant and the controller wait in a realtime row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RtWait {
    Event,
    SpinThenEvent,
    TimeTriggered,
}

impl RtWait {
    fn name(self) -> &'static str {
        match self {
            Self::Event => "event",
            Self::SpinThenEvent => "spin_then_event",
            Self::TimeTriggered => "time_triggered",
        }
    }

    fn toml(self) -> String {
        match self {
            Self::Event => Wait::Event.toml(),
            Self::SpinThenEvent => Wait::SpinThenEvent(SPIN_BUDGET_NS).toml(),
            Self::TimeTriggered => "wait = \"time_triggered\"\n".into(),
        }
    }
}

/// Where the plant and the controller run in a realtime row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Placement {
    /// `--config`'s own `[process]` tables (configs/case1.toml: plant and controller
    /// share cpu 1, trajectory and logger on cpu 0).
    Config,
    /// The rate's shipped realtime config's (plant alone on cpu 1, controller on cpu
    /// 0 with trajectory and logger).
    Realtime,
    /// The same with `keep_awake` flipped ([`flip_awake`]): the A/B of SCHED_IDLE
    /// busy loops beside the shipped placement.
    RealtimeFlipped,
    /// The whole cell of [`UDP_FILE`]: the same realtime placement with the UDP
    /// bridge as the plant and the drive emulator (an auxiliary process) at the
    /// other end of a loopback wire, on a free port of its own.
    Udp,
}

/// The shipped config of the cell behind a wire, looked for next to `--config`.
const UDP_FILE: &str = "case1-udp.toml";

/// The realtime rows of each rate: wait, placement, SCHED_FIFO 80/79 + mlockall on
/// plant and controller. Event waits share a core (a cross-core wake-up costs ~80
/// µs here); busy-polling ones get a core each. The time-triggered cell runs as
/// shipped and with `keep_awake` flipped ([`flip_awake`]), side by side; at 1 kHz also
/// with the plant behind the UDP bridge.
const REALTIME_CASES: [(u32, RtWait, Placement, bool); 10] = [
    (1000, RtWait::Event, Placement::Config, false),
    (1000, RtWait::Event, Placement::Config, true),
    (1000, RtWait::SpinThenEvent, Placement::Realtime, true),
    (1000, RtWait::TimeTriggered, Placement::Realtime, true),
    (
        1000,
        RtWait::TimeTriggered,
        Placement::RealtimeFlipped,
        true,
    ),
    (1000, RtWait::TimeTriggered, Placement::Udp, true),
    (10_000, RtWait::Event, Placement::Config, true),
    (10_000, RtWait::SpinThenEvent, Placement::Realtime, true),
    (10_000, RtWait::TimeTriggered, Placement::Realtime, true),
    (
        10_000,
        RtWait::TimeTriggered,
        Placement::RealtimeFlipped,
        true,
    ),
];

/// The scheduling label of a row.
fn sched_name(fifo: bool, pair: bool) -> &'static str {
    match (fifo, pair) {
        (false, _) => "SCHED_OTHER",
        (true, false) => "SCHED_FIFO 80",
        (true, true) => "SCHED_FIFO 80/79",
    }
}

/// Where a rate's cell configs come from: the base file (the shipped config of the
/// rate, or `--config` with the built-in `overlay`), its realtime `[process]` tables,
/// and a word on which.
struct RateSource {
    base: PathBuf,
    overlay: toml::Table,
    realtime_processes: toml::Table,
    from: String,
}

fn rate_source(o: &BenchOptions, rate: &Rate) -> Result<RateSource, BenchError> {
    let shipped = o
        .config
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(rate.file);
    if shipped.is_file() {
        let doc = read_table(&shipped)?;
        return Ok(RateSource {
            realtime_processes: table_of(&doc, "process", &shipped)?,
            base: shipped,
            overlay: toml::Table::new(),
            from: rate.file.to_string(),
        });
    }
    let processes = built_in(REALTIME_PROCESSES)?;
    Ok(RateSource {
        base: o.config.clone(),
        overlay: built_in(rate.fallback)?,
        realtime_processes: table_of(&processes, "process", Path::new("built-in"))?,
        from: format!(
            "built-in {} values (no {} next to {})",
            rate_name(rate.hz),
            rate.file,
            o.config.display()
        ),
    })
}

/// Whether a `[process.<role>]` table asks for its core kept awake (`true` or
/// `"auto"`).
fn asks_awake(t: &toml::Value) -> bool {
    matches!(t.get("keep_awake"), Some(toml::Value::Boolean(true)))
        || t.get("keep_awake").and_then(toml::Value::as_str) == Some("auto")
}

/// Whether any role of `[process]` asks for its core kept awake.
fn any_awake(processes: &toml::Table) -> bool {
    processes.values().any(asks_awake)
}

/// "plant+controller cpu 1" or "plant cpu 1, controller cpu 0" from `[process]`.
fn placement_label(processes: &toml::Table) -> String {
    let cpu = |role: &str| {
        processes
            .get(role)
            .and_then(|t| t.get("cpu"))
            .and_then(toml::Value::as_integer)
            .map_or("any cpu".to_string(), |c| format!("cpu {c}"))
    };
    let (p, c) = (cpu("plant"), cpu("controller"));
    // Sorted by cpu: "cpu 1 awake", or "cpu 0, cpu 1 awake if no quota" (`auto`).
    let mut awake: Vec<(i64, bool)> = processes
        .values()
        .filter(|t| asks_awake(t))
        .filter_map(|t| {
            let auto = t.get("keep_awake").and_then(toml::Value::as_str) == Some("auto");
            Some((t.get("cpu").and_then(toml::Value::as_integer)?, auto))
        })
        .collect();
    awake.sort_unstable();
    let awake: Vec<String> = [(false, "awake"), (true, "awake if no quota")]
        .into_iter()
        .filter_map(|(auto, what)| {
            let cpus: Vec<String> = awake
                .iter()
                .filter(|a| a.1 == auto)
                .map(|a| format!("cpu {}", a.0))
                .collect();
            (!cpus.is_empty()).then(|| format!("{} {what}", cpus.join(", ")))
        })
        .collect();
    let placed = if p == c {
        format!("plant+controller {p}")
    } else {
        format!("plant {p}, controller {c}")
    };
    if awake.is_empty() {
        placed
    } else {
        format!("{placed} ({})", awake.join(", "))
    }
}

/// The A/B of keeping cores awake: where the shipped `[process]` keeps some core
/// awake (`true` or `"auto"`), none; where it keeps none, the plant's.
fn flip_awake(shipped: &toml::Table) -> toml::Table {
    let mut p = shipped.clone();
    let awake = any_awake(&p);
    for (role, t) in &mut p {
        if let Some(t) = t.as_table_mut() {
            if awake {
                t.insert("keep_awake".into(), false.into());
            } else if role == "plant" {
                t.insert("keep_awake".into(), true.into());
            }
        }
    }
    p
}

/// Sets the wait of plant and controller, and SCHED_FIFO 80/79 + mlockall on them
/// when `fifo` (none otherwise), in `processes`; their other keys (cpu, command)
/// stay.
fn tune_roles(processes: &mut toml::Table, wait: RtWait, fifo: bool) -> Result<(), BenchError> {
    for (role, priority) in [("plant", 80), ("controller", 79)] {
        let t = processes
            .entry(role)
            .or_insert_with(|| toml::Table::new().into())
            .as_table_mut()
            .ok_or(BenchError::RoleNotATable { role })?;
        for key in ["wait", "spin_budget_us", "priority", "mlockall"] {
            t.remove(key);
        }
        // A role's own margin belongs to the time-triggered wait only.
        if !wait.toml().contains("time_triggered") {
            t.remove("spin_margin_us");
        }
        merge(t, built_in(&wait.toml())?);
        if fifo {
            t.insert("priority".into(), priority.into());
            t.insert("mlockall".into(), true.into());
        }
    }
    Ok(())
}

/// Liveness lenient: a VM stall is counted, not a reason to stop (no hold or
/// watchdog safe stop, overruns skipped).
fn lenient_timing() -> Result<toml::Table, BenchError> {
    built_in(
        "[timing]\nprogress_timeout_realtime_ms = 5000.0\nhold_cycles = 1000000\nwatchdog_ms = 60000.0\non_overrun = \"skip\"\n",
    )
}

/// The config of one realtime row: the rate's base, the placement, the wait on plant
/// and controller, SCHED_FIFO 80/79 + mlockall on them when `fifo` (none otherwise);
/// liveness lenient ([`lenient_timing`]); everything else as the base has it.
/// Returns the file and the placement's label.
fn realtime_config(
    o: &BenchOptions,
    src: &RateSource,
    name: &str,
    (wait, placement, fifo): (RtWait, Placement, bool),
) -> Result<(PathBuf, String), BenchError> {
    let mut processes = match placement {
        Placement::Config => table_of(&read_table(&o.config)?, "process", &o.config)?,
        Placement::Realtime => src.realtime_processes.clone(),
        Placement::RealtimeFlipped => flip_awake(&src.realtime_processes),
        Placement::Udp => return udp_config(o, name, wait, fifo),
    };
    tune_roles(&mut processes, wait, fifo)?;
    let label = placement_label(&processes);
    let mut overlay = src.overlay.clone();
    merge(&mut overlay, lenient_timing()?);
    let cfg = cell_config(o, &src.base, name, Layout::Realtime(processes), overlay)?;
    Ok((cfg, label))
}

/// A loopback address with a UDP port free right now (the kernel's pick; the socket
/// is closed again for the drive emulator to bind).
fn free_udp_addr() -> Result<String, BenchError> {
    let port = UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map_err(BenchError::FreePort)?
        .port();
    Ok(format!("127.0.0.1:{port}"))
}

/// Replaces every argument equal to `from` by `to` in the `command` arrays of the
/// tables of `tables`; returns how many it replaced.
fn replace_in_commands(tables: &mut toml::Table, from: &str, to: &str) -> usize {
    let mut n = 0;
    for t in tables.iter_mut().filter_map(|(_, v)| v.as_table_mut()) {
        let Some(command) = t.get_mut("command").and_then(toml::Value::as_array_mut) else {
            continue;
        };
        for arg in command.iter_mut().filter(|a| a.as_str() == Some(from)) {
            *arg = to.into();
            n += 1;
        }
    }
    n
}

/// The value following `flag` in the `command` of `table`.
fn command_arg<'a>(table: &'a toml::Value, flag: &str) -> Option<&'a str> {
    let command = table.get("command")?.as_array()?;
    let at = command.iter().position(|a| a.as_str() == Some(flag))?;
    command.get(at + 1)?.as_str()
}

/// The config of the realtime row behind a wire: [`UDP_FILE`] next to `--config`
/// (an error if it is not there) with the row's wait and scheduling on plant and
/// controller, liveness lenient, and the drive's address (its `--listen`, wherever
/// the commands of `[process]` and `[auxiliary]` name it) moved to a free loopback
/// port, so that no other cell or run shares the wire. Returns the file and the
/// placement's label.
fn udp_config(
    o: &BenchOptions,
    name: &str,
    wait: RtWait,
    fifo: bool,
) -> Result<(PathBuf, String), BenchError> {
    let base = o
        .config
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(UDP_FILE);
    if !base.is_file() {
        return Err(BenchError::NoUdpConfig {
            file: UDP_FILE,
            config: o.config.clone(),
        });
    }
    let doc = read_table(&base)?;
    let mut processes = table_of(&doc, "process", &base)?;
    let mut auxiliary = table_of(&doc, "auxiliary", &base)?;
    let shipped = auxiliary
        .values()
        .find_map(|a| command_arg(a, "--listen"))
        .ok_or_else(|| BenchError::NoDriveListen { file: base.clone() })?
        .to_string();
    let addr = free_udp_addr()?;
    let in_auxiliary = replace_in_commands(&mut auxiliary, &shipped, &addr);
    let in_processes = replace_in_commands(&mut processes, &shipped, &addr);
    if in_auxiliary == 0 || in_processes == 0 {
        return Err(BenchError::DriveNotInProcess {
            file: base.clone(),
            addr: shipped,
        });
    }
    tune_roles(&mut processes, wait, fifo)?;
    let drive_cpu = auxiliary
        .values()
        .find_map(|a| command_arg(a, "--cpu"))
        .map_or(String::new(), |c| format!(", drive cpu {c}"));
    let label = format!(
        "{UDP_PLACEMENT}, {}{drive_cpu}",
        placement_label(&processes)
    );
    let mut overlay = lenient_timing()?;
    overlay.insert("auxiliary".into(), auxiliary.into());
    let cfg = cell_config(o, &base, name, Layout::Realtime(processes), overlay)?;
    Ok((cfg, label))
}

/// A timer-floor row: `samples` wake-ups of period `period_ns` on cpu 1, plain
/// absolute sleeps or (`margin_ns`) sleep-then-spin, under SCHED_OTHER or
/// SCHED_FIFO 80 (timer slack 1 ns: every request asks for it).
fn timer_row(
    o: &BenchOptions,
    fifo: bool,
    period_ns: u64,
    margin_ns: Option<u64>,
    samples: u64,
) -> Row {
    let sched = sched_name(fifo, false);
    let wait = if margin_ns.is_some() {
        "sleep_then_spin"
    } else {
        "clock_nanosleep"
    };
    let mut row = Row::new("timer floor", wait, &format!("cpu {LOAD_CPU}"), sched);
    row.rate_hz = Some((1_000_000_000 / period_ns.max(1)) as u32);
    row.spin_margin_ns = margin_ns;
    let mut args = vec![
        "timer".to_string(),
        "--cpu".into(),
        LOAD_CPU.to_string(),
        "--count".into(),
        samples.to_string(),
        "--period-ns".into(),
        period_ns.to_string(),
    ];
    if let Some(m) = margin_ns {
        args.extend(["--margin-ns".into(), m.to_string()]);
    }
    if fifo {
        args.extend(["--fifo".into(), "80".into()]);
    }
    match probe_output(peer(&o.exe, &args)) {
        Ok((summary, v)) => {
            row.set(&summary);
            row.overruns = v["summary"]["overruns"].as_u64();
            row.skipped_cycles = v["summary"]["skipped_deadlines"].as_u64();
            let g = &v["granted"];
            let mut notes = Vec::new();
            if fifo && g["sched_fifo"].get("Ok").is_none() {
                notes.push(format!(
                    "SCHED_FIFO refused ({}): ran under SCHED_OTHER",
                    g["sched_fifo"]["Err"].as_str().unwrap_or("?")
                ));
            }
            if fifo && g["mlockall"].get("Ok").is_none() {
                notes.push(format!(
                    "mlockall refused ({})",
                    g["mlockall"]["Err"].as_str().unwrap_or("?")
                ));
            }
            row.note = (!notes.is_empty()).then(|| notes.join("; "));
            row.granted = Some(g.to_string());
        }
        Err(e) => row.error = Some(chain(&e)),
    }
    row
}

/// A probe's JSON line (its summary and what it was granted), once it ends.
fn probe_output(
    child: Result<Child, BenchError>,
) -> Result<(Quantiles, serde_json::Value), BenchError> {
    let out = child?.wait_with_output().map_err(BenchError::ProbeOutput)?;
    let v = serde_json::from_slice::<serde_json::Value>(&out.stdout).map_err(|source| {
        BenchError::TimerProbe {
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
            source,
        }
    })?;
    Ok((summary_of(&v["summary"])?, v))
}

/// The host's stalls of a busy vCPU: a busy loop on each core at once for
/// `duration_ms`, one row per core (the stalls' durations, how many, the time
/// they took). A stall of [`QUOTA_STALL_NS`] or more is the host's CPU quota,
/// where keeping both cores awake (`keep_awake` on plant and controller) stops
/// the cell for whole 100 ms slices; without one, keeping them awake is what
/// spares the cell the host's slow wake-ups of a halted vCPU (docs/realtime.md).
fn stall_rows(o: &BenchOptions, duration_ms: u64) -> Vec<Row> {
    let args = |cpu: usize| {
        vec![
            "stalls".to_string(),
            "--cpu".into(),
            cpu.to_string(),
            "--count".into(),
            duration_ms.to_string(),
        ]
    };
    // Both started before either is waited for: the two cores busy at once.
    let children: Vec<_> = (0..2).map(|cpu| (cpu, peer(&o.exe, &args(cpu)))).collect();
    children
        .into_iter()
        .map(|(cpu, child)| {
            let mut row = Row::new(
                "host stalls",
                "busy loop",
                &format!("cpu {cpu} (both busy)"),
                "SCHED_OTHER",
            );
            match probe_output(child) {
                Ok((summary, v)) => {
                    row.set(&summary);
                    let s = &v["summary"];
                    let lost = s["lost_ns"].as_u64().unwrap_or(0);
                    let over = s["duration_ns"].as_u64().unwrap_or(1).max(1);
                    let quota = s["quota_stalls"].as_u64().unwrap_or(0);
                    row.note = Some(format!(
                        "{:.2} % of {:.1} s lost; {quota} stall(s) ≥ {} ms: {}",
                        100.0 * lost as f64 / over as f64,
                        over as f64 / 1e9,
                        QUOTA_STALL_NS / 1_000_000,
                        if quota == 0 {
                            "no CPU quota seen, keeping both cores awake is safe here"
                        } else {
                            "the host's CPU quota: keep at most one core awake"
                        }
                    ));
                    row.granted = Some(v["granted"].to_string());
                }
                Err(e) => row.error = Some(chain(&e)),
            }
            row
        })
        .collect()
}

/// The realtime rows of `rate`: the sleep-then-spin timer floor (the time-triggered
/// cell's period and margin), then the cell once per case of [`REALTIME_CASES`]
/// for about `realtime_ns` each.
fn realtime_rows(
    o: &BenchOptions,
    tag: &str,
    rate: &Rate,
    probe_ns: u64,
    realtime_ns: u64,
    progress: &mut dyn FnMut(&str),
) -> Vec<Row> {
    let rname = rate_name(rate.hz);
    let cases: Vec<_> = REALTIME_CASES
        .iter()
        .filter(|c| c.0 == rate.hz)
        .map(|&(_, w, p, f)| (w, p, f))
        .collect();
    let src = rate_source(o, rate);
    // Every case's config up front: the time-triggered one sets the probe's period
    // and margin.
    let configs: Vec<_> = cases
        .iter()
        .map(|&case| {
            let mut name = format!("{tag}_rt{}_{}_{}", rate.hz, case.0.name(), u8::from(case.2));
            match case.1 {
                Placement::Udp => name.push_str("_udp"),
                Placement::RealtimeFlipped => name.push_str("_flip"),
                _ => {}
            }
            let made = match (&src, case.1) {
                (_, Placement::Udp) => udp_config(o, &name, case.0, case.2),
                (Ok(src), _) => realtime_config(o, src, &name, case),
                (Err(e), _) => return Err(chain(e)),
            };
            made.and_then(|(cfg, label)| {
                let scenario = Scenario::load(&cfg)?;
                Ok((cfg, label, scenario))
            })
            .map_err(|e| chain(&e))
        })
        .collect();
    let nominal_ns = 1_000_000_000 / u64::from(rate.hz);
    let (period_ns, margin_ns) = cases
        .iter()
        .zip(&configs)
        .find(|(c, _)| c.0 == RtWait::TimeTriggered && c.1 == Placement::Realtime)
        .and_then(|(_, r)| r.as_ref().ok())
        .map_or((nominal_ns, (nominal_ns / 2).min(100_000)), |(_, _, s)| {
            (s.timing.period_ns, s.timing.spin_margin_ns)
        });
    let mut rows = Vec::new();
    progress(&format!(
        "timer floor, sleep-then-spin {} µs, {rname}, SCHED_FIFO 80",
        margin_ns / 1000
    ));
    rows.push(timer_row(
        o,
        true,
        period_ns,
        Some(margin_ns),
        probe_ns / period_ns.max(1),
    ));
    for ((wait, placement, fifo), config) in cases.into_iter().zip(configs) {
        let sched = sched_name(fifo, true);
        progress(&format!("realtime cell, {rname}, {}, {sched}", wait.name()));
        let mut row = Row::new(REALTIME, wait.name(), "", sched);
        row.rate_hz = Some(rate.hz);
        if placement == Placement::Udp {
            // Named before its config is made, so that a failed row still says what it
            // was.
            row.placement = UDP_PLACEMENT.into();
        }
        let (cfg, label, scenario) = match config {
            Ok(c) => c,
            Err(e) => {
                row.error = Some(e);
                rows.push(row);
                continue;
            }
        };
        row.placement = label;
        let mut note = vec![match (&src, placement) {
            (Ok(s), Placement::Config) => {
                format!(
                    "cell from {}, placement of {}",
                    s.from,
                    file_name(&o.config)
                )
            }
            (Ok(s), Placement::Realtime) => format!("cell from {}", s.from),
            (Ok(s), Placement::RealtimeFlipped) => format!(
                "cell from {}, keep_awake flipped from the shipped: {}",
                s.from,
                if any_awake(&s.realtime_processes) {
                    "no core kept awake"
                } else {
                    "the plant's core kept awake"
                }
            ),
            (_, Placement::Udp) => format!("cell from {UDP_FILE}"),
            (Err(_), _) => String::new(),
        }];
        let iteration_ns = scenario.references.len() as u64 * scenario.timing.period_ns;
        let iterations = realtime_ns.div_ceil(iteration_ns.max(1)).max(1) as u32;
        unpin();
        match run_cell(o, &cfg, Mode::Realtime, iterations) {
            Ok((latency, fault)) => {
                note.extend(fill_realtime(
                    &mut row,
                    &latency,
                    fifo,
                    placement == Placement::Udp,
                ));
                if fault.is_some() {
                    row.error = fault;
                }
            }
            Err(e) => row.error = Some(chain(&e)),
        }
        row.note = Some(note.join("; "));
        rows.push(row);
    }
    rows
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |f| f.to_string_lossy().into_owned(),
    )
}

/// A realtime row from the first run of its `latency.json`: period jitter (the
/// row's p50…count), round trip, controller compute, overruns, skipped cycles,
/// command misses, the cycles on time, samples lost and what plant and controller
/// were granted; with `device` (a plant behind a wire) the wire's round trip and
/// answers lost. Returns remarks: SCHED_FIFO or mlockall refused where asked, the
/// wire's faults other than lost answers.
fn fill_realtime(row: &mut Row, latency: &LatencyFile, fifo: bool, device: bool) -> Vec<String> {
    let Some(r) = latency.runs.first() else {
        row.error = Some(NO_RUN.into());
        return Vec::new();
    };
    fill_from_run(row, r, "period_jitter", r.period_jitter);
    row.round_trip = recorded(r.round_trip);
    row.controller_compute = recorded(r.controller_compute);
    row.overruns = Some(r.overruns);
    row.skipped_cycles = Some(r.skipped_cycles);
    row.cycles_expected = Some(r.cycles_expected);
    row.cycles_recorded = Some(r.cycles_recorded);
    if r.cycles_expected > 0 {
        row.on_time_share = Some(
            r.cycles_recorded
                .saturating_sub(r.skipped_cycles + r.command_misses) as f64
                / r.cycles_expected as f64,
        );
    }
    let g = &latency.granted;
    row.granted = Some(
        serde_json::json!({ "plant": g.get("plant"), "controller": g.get("controller") })
            .to_string(),
    );
    let mut notes = Vec::new();
    if device {
        let d = &r.device;
        row.device_round_trip = recorded(Some(d.round_trip));
        row.device_answers_lost = Some(d.answers_lost);
        if row.device_round_trip.is_none() {
            notes.push("no wire round trip recorded".into());
        }
        let faults: Vec<String> = [
            (d.crc_failures, "CRC failures"),
            (d.malformed, "malformed"),
            (d.wrong_cycle, "wrong cycle"),
            (d.stale, "stale"),
            (d.retransmits, "resent"),
        ]
        .into_iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{what} {n}"))
        .collect();
        if !faults.is_empty() {
            notes.push(format!("wire: {}", faults.join(", ")));
        }
    }
    if fifo {
        for role in ["plant", "controller"] {
            let grant = g.get(role);
            match grant.map(|g| &g.sched_fifo) {
                Some(Granted::Value(p)) if *p >= 0 => {}
                other => notes.push(format!(
                    "SCHED_FIFO {} for the {role}: it ran under SCHED_OTHER",
                    refusal(other)
                )),
            }
            match grant.map(|g| &g.mlockall) {
                Some(Granted::Yes(true)) => {}
                other => notes.push(format!("mlockall {} for the {role}", refusal(other))),
            }
        }
    }
    notes
}

/// Why a grant is missing, in `latency.json`'s words (`not reported` if it says
/// nothing).
fn refusal(grant: Option<&Granted>) -> &str {
    match grant {
        Some(Granted::Not(words)) => words,
        _ => "not reported",
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn options(config: PathBuf, scratch: &str) -> BenchOptions {
        let scratch = std::env::temp_dir().join(format!(
            "deltacell-bench-test-{}-{scratch}",
            std::process::id()
        ));
        std::fs::create_dir_all(&scratch).unwrap();
        BenchOptions {
            quick: true,
            round_trips: None,
            exe: PathBuf::from("deltacell"),
            config,
            scratch,
        }
    }

    fn repo_config(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(name)
    }

    #[test]
    fn udp_row_moves_the_drive_to_a_free_port_in_both_commands() {
        let o = options(repo_config("case1.toml"), "udp");
        let (cfg, label) = udp_config(&o, "udp_test", RtWait::TimeTriggered, true).unwrap();
        // The shipped config keeps both cores awake unless the host has a quota.
        assert_eq!(
            label,
            "UDP bridge + drive emulator, plant cpu 1, controller cpu 0 (cpu 0, cpu 1 awake if no quota), drive cpu 1"
        );
        let doc: toml::Table = std::fs::read_to_string(&cfg).unwrap().parse().unwrap();
        let args = |v: &toml::Value| -> Vec<String> {
            v["command"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a.as_str().unwrap().to_string())
                .collect()
        };
        let drive = args(&doc["auxiliary"]["drive"]);
        let plant = args(&doc["process"]["plant"]);
        let listen = &drive[drive.iter().position(|a| a == "--listen").unwrap() + 1];
        assert_ne!(listen, "127.0.0.1:47401");
        assert!(listen.starts_with("127.0.0.1:"), "{listen}");
        assert!(plant.contains(listen), "{plant:?} vs {listen}");
        assert!(!plant.iter().chain(&drive).any(|a| a == "127.0.0.1:47401"));
        assert_eq!(doc["cell"]["name"].as_str(), Some("udp_test"));
        assert_eq!(doc["process"]["plant"]["priority"].as_integer(), Some(80));
        assert_eq!(doc["timing"]["on_overrun"].as_str(), Some("skip"));
        Scenario::load(&cfg).unwrap();
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn udp_row_without_its_config_is_an_error() {
        let dir =
            std::env::temp_dir().join(format!("deltacell-bench-test-{}-noudp", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let o = options(dir.join("case1.toml"), "noudp-scratch");
        let e = udp_config(&o, "x", RtWait::TimeTriggered, true).unwrap_err();
        assert!(e.to_string().contains("no case1-udp.toml next to"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn a_realtime_row_is_read_from_the_typed_latency_file() {
        use deltacell_run_folder::{DeviceLink, Grant, SamplesLost};
        let q = |p50_ns, count| Quantiles {
            p50_ns,
            p99_ns: 2 * p50_ns,
            p999_ns: 3 * p50_ns,
            max_ns: 4 * p50_ns,
            count,
        };
        let plant = Grant {
            pid: 7,
            cpu: Granted::Value(1),
            sched_fifo: Granted::Value(80),
            mlockall: Granted::Yes(true),
            timer_slack_ns: Granted::Value(1),
            awake_cpu: Granted::Value(1),
        };
        let controller = Grant {
            sched_fifo: Granted::Not("refused".into()),
            ..Grant::default()
        };
        let latency = LatencyFile {
            granted: [("plant".into(), plant), ("controller".into(), controller)].into(),
            runs: vec![LatencyRun {
                period_jitter: Some(q(100, 1000)),
                round_trip: Some(q(5000, 1000)),
                controller_compute: Some(q(0, 0)),
                cycles_expected: 1000,
                cycles_recorded: 1000,
                overruns: 2,
                skipped_cycles: 6,
                command_misses: 4,
                samples_lost: SamplesLost {
                    state: 1,
                    applied: 2,
                    ..SamplesLost::default()
                },
                device: DeviceLink {
                    round_trip: q(900, 1000),
                    stale: 3,
                    ..DeviceLink::default()
                },
                ..LatencyRun::default()
            }],
            ..LatencyFile::default()
        };
        let mut row = Row::new("cell", "time_triggered", "p", "idle");
        let notes = fill_realtime(&mut row, &latency, true, true);
        assert_eq!((row.p50_ns, row.count), (Some(100), Some(1000)));
        assert_eq!(row.round_trip.map(|s| s.p99_ns), Some(10_000));
        assert!(row.controller_compute.is_none(), "no values: none");
        assert_eq!(row.device_round_trip.map(|s| s.p50_ns), Some(900));
        assert_eq!(
            (row.overruns, row.command_misses, row.lost),
            (Some(2), Some(4), Some(3))
        );
        assert_eq!(row.on_time_share, Some(0.99));
        assert!(row.error.is_none(), "{:?}", row.error);
        assert!(
            row.granted
                .as_deref()
                .unwrap()
                .contains("\"sched_fifo\":80")
        );
        assert_eq!(
            notes,
            [
                "wire: stale 3",
                "SCHED_FIFO refused for the controller: it ran under SCHED_OTHER",
                "mlockall not requested for the controller",
            ]
        );
        let mut empty = Row::new("cell", "time_triggered", "p", "idle");
        assert!(fill_realtime(&mut empty, &LatencyFile::default(), true, false).is_empty());
        assert_eq!(empty.error.as_deref(), Some(NO_RUN));
    }

    #[test]
    fn a_probe_summary_missing_a_field_is_an_error_not_a_zero() {
        let full = serde_json::json!({
            "p50_ns": 1, "p99_ns": 2, "p999_ns": 3, "max_ns": 4, "count": 5, "overruns": 0,
        });
        assert_eq!(summary_of(&full).unwrap().p999_ns, 3);
        let partial = serde_json::json!({"p50_ns": 1, "p99_ns": 2, "max_ns": 4, "count": 5});
        let e = summary_of(&partial).unwrap_err();
        assert!(
            chain(&e).contains("missing field `p999_ns`"),
            "{}",
            chain(&e)
        );
        assert!(summary_of(&serde_json::Value::Null).is_err());
    }
}
