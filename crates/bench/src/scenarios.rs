//! The cell configs the benchmark runs. Each is a shipped config or `--config`,
//! read as it is, with the row's variant made by `--set` settings (the typed
//! overlay, [`Setting`]) that [`Scenario::settings`] keeps and the supervisor
//! hands to every process it starts: nothing is written, and every process reads
//! the file the bench read with the same settings over it.
//!
//! - the lockstep rows: `--config` with the path sampled at 4 ms (40 substeps:
//!   the same 0.1 ms integration), its `[timing]` and `[process]` emptied
//!   (`timing={}`, `process={}`: every key at its default) and the row's cores,
//!   waits and lenient progress bounds on top;
//! - the realtime rows: the rate's shipped config (or `--config` with the same
//!   values, when it is not there), its `[process]` replaced by the row's
//!   placement and waits, liveness lenient;
//! - the realtime row behind a wire: the shipped UDP config with its drive moved
//!   to a free loopback port;
//! - the throughput rows: `--config` as it is, or without its record.

use std::net::UdpSocket;
use std::path::{Path, PathBuf};

use deltacell_config::{KeepAwake, ProcessSpec, Scenario, Setting, WaitStrategy};
use deltacell_msgs::Role;
use deltacell_runtime::role_index;

use crate::error::BenchError;
use crate::options::BenchOptions;
use crate::report::{UDP_PLACEMENT, rate_name};
use crate::wait::{SPIN_BUDGET_NS, Wait};

/// `key=value`.
fn set(key: &str, value: impl Into<toml::Value>) -> Setting {
    Setting::new(key, value.into())
}

/// The section `key` emptied, every key of it at its default: how the overlay
/// removes a section (`--set process={}`).
fn reset(key: &str) -> Setting {
    Setting::new(key, toml::Table::new().into())
}

/// `ns` in µs, as a config's `*_us` key gives it: the value whose conversion by
/// the config (`(µs × 1e3) as u64`) is `ns` again.
fn micros(ns: u64) -> f64 {
    let us = ns as f64 / 1e3;
    if (us * 1e3) as u64 == ns {
        us
    } else {
        (ns as f64 + 0.5) / 1e3
    }
}

/// A role with nothing asked of the OS, waiting as `wait` says, on `cpu`: what
/// an emptied `[process.<role>]` gives, but these two.
fn role(cpu: Option<usize>, wait: WaitStrategy) -> ProcessSpec {
    ProcessSpec {
        command: None,
        cpu,
        priority: None,
        mlockall: false,
        wait,
        spin_margin_ns: None,
        keep_awake: KeepAwake::Off,
    }
}

/// The settings that give `role` the spec `p` in an emptied `[process]`: its
/// `wait`, and every other key where `p` differs from the default.
fn role_settings(role: Role, p: &ProcessSpec) -> Vec<Setting> {
    let key = |k: &str| format!("process.{}.{k}", role.name());
    let mut s = Vec::new();
    if let Some(command) = &p.command {
        s.push(set(&key("command"), command.clone()));
    }
    if let Some(cpu) = p.cpu {
        s.push(set(&key("cpu"), cpu as i64));
    }
    if let Some(priority) = p.priority {
        s.push(set(&key("priority"), priority));
    }
    if p.mlockall {
        s.push(set(&key("mlockall"), true));
    }
    match p.wait {
        WaitStrategy::Spin => s.push(set(&key("wait"), "spin")),
        WaitStrategy::Event => s.push(set(&key("wait"), "event")),
        WaitStrategy::SpinThenEvent { budget_ns } => {
            s.push(set(&key("wait"), "spin_then_event"));
            s.push(set(&key("spin_budget_us"), micros(budget_ns)));
        }
        WaitStrategy::TimeTriggered => s.push(set(&key("wait"), "time_triggered")),
    }
    if let Some(margin) = p.spin_margin_ns {
        s.push(set(&key("spin_margin_us"), micros(margin)));
    }
    match p.keep_awake {
        KeepAwake::Off => {}
        KeepAwake::On => s.push(set(&key("keep_awake"), true)),
        KeepAwake::Auto => s.push(set(&key("keep_awake"), "auto")),
    }
    s
}

/// `[process]` replaced by `processes` (in the order of [`Scenario::processes`]).
fn process_settings(processes: &[ProcessSpec; 4]) -> Vec<Setting> {
    let mut s = vec![reset("process")];
    for r in Role::ALL {
        s.extend(role_settings(r, &processes[role_index(r)]));
    }
    s
}

/// The cell's name: its services, and its run folder in the scratch folder.
fn named(name: &str) -> Setting {
    set("cell.name", name)
}

impl Wait {
    /// The config's wait strategy of this wait.
    fn strategy(self) -> WaitStrategy {
        match self {
            Self::Spin => WaitStrategy::Spin,
            Self::Event => WaitStrategy::Event,
            Self::SpinThenEvent(budget_ns) => WaitStrategy::SpinThenEvent { budget_ns },
        }
    }
}

/// The lockstep cell of a ping-pong row, named `name`: `--config` with the path
/// sampled at 4 ms (40 substeps: the same 0.1 ms integration, 200 samples an
/// iteration), `[timing]` and `[process]` at their defaults but the progress
/// bounds (5 s), a setpoint lead of 16, and plant and controller on their cpus,
/// both waiting as `wait` says.
///
/// # Errors
/// [`BenchError::Config`].
pub(crate) fn lockstep_cell(
    o: &BenchOptions,
    name: &str,
    wait: Wait,
    controller_cpu: usize,
    plant_cpu: usize,
) -> Result<Scenario, BenchError> {
    let mut settings = vec![
        reset("timing"),
        reset("process"),
        set("cell.period_s", 0.004),
        set("cell.substeps", 40),
        set("timing.progress_timeout_ms", 5000.0),
        set("timing.progress_timeout_realtime_ms", 5000.0),
        set("timing.setpoint_lead", 16),
    ];
    for (r, cpu) in [(Role::Plant, plant_cpu), (Role::Controller, controller_cpu)] {
        settings.extend(role_settings(r, &role(Some(cpu), wait.strategy())));
    }
    settings.push(named(name));
    Ok(Scenario::load_with(&o.config, &settings)?)
}

/// A throughput row's cell, named `name`: `--config` as it is, or with `[output]
/// mcap = false` without `record`.
///
/// # Errors
/// [`BenchError::Config`].
pub(crate) fn as_given(o: &BenchOptions, name: &str, record: bool) -> Result<Scenario, BenchError> {
    let mut settings = Vec::new();
    if !record {
        settings.push(set("output.mcap", false));
    }
    settings.push(named(name));
    Ok(Scenario::load_with(&o.config, &settings)?)
}

/// What a shipped realtime config sets of its rate, for when it is not there (the
/// same values as shipped).
struct RateValues {
    period_s: f64,
    substeps: u32,
    command_deadline_us: f64,
    spin_margin_us: f64,
    setpoint_lead: u32,
}

impl RateValues {
    fn settings(&self) -> Vec<Setting> {
        vec![
            set("cell.period_s", self.period_s),
            set("cell.substeps", self.substeps),
            set("timing.command_deadline_us", self.command_deadline_us),
            set("timing.spin_margin_us", self.spin_margin_us),
            set("timing.setpoint_lead", self.setpoint_lead),
        ]
    }
}

/// A control rate of the realtime rows and the shipped config that runs the cell at
/// it.
pub(crate) struct Rate {
    pub(crate) hz: u32,
    /// The shipped realtime config of this rate, looked for next to `--config`.
    file: &'static str,
    /// What it sets, for when it is not there.
    fallback: RateValues,
}

pub(crate) const RATES: [Rate; 2] = [
    Rate {
        hz: 1000,
        file: "case1-realtime.toml",
        fallback: RateValues {
            period_s: 0.001,
            substeps: 10,
            command_deadline_us: 500.0,
            spin_margin_us: 100.0,
            setpoint_lead: 16,
        },
    },
    Rate {
        hz: 10_000,
        file: "case1-10khz.toml",
        fallback: RateValues {
            period_s: 0.0001,
            substeps: 1,
            command_deadline_us: 50.0,
            spin_margin_us: 60.0,
            setpoint_lead: 32,
        },
    },
];

/// The time-triggered placement both shipped realtime configs use, for when they
/// are not there: plant alone on cpu 1 at SCHED_FIFO 80, controller on cpu 0 at
/// 79, both locked in memory; trajectory and logger on cpu 0, on events.
fn built_in_realtime_processes() -> [ProcessSpec; 4] {
    let fifo = |cpu, priority| ProcessSpec {
        priority: Some(priority),
        mlockall: true,
        ..role(Some(cpu), WaitStrategy::TimeTriggered)
    };
    let mut processes = [(); 4].map(|()| role(Some(0), WaitStrategy::Event));
    processes[role_index(Role::Plant)] = fifo(1, 80);
    processes[role_index(Role::Controller)] = fifo(0, 79);
    processes
}

/// How the plant and the controller wait in a realtime row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum RtWait {
    Event,
    SpinThenEvent,
    TimeTriggered,
}

impl RtWait {
    pub(crate) fn name(self) -> &'static str {
        match self {
            Self::Event => "event",
            Self::SpinThenEvent => "spin_then_event",
            Self::TimeTriggered => "time_triggered",
        }
    }

    fn strategy(self) -> WaitStrategy {
        match self {
            Self::Event => WaitStrategy::Event,
            Self::SpinThenEvent => WaitStrategy::SpinThenEvent {
                budget_ns: SPIN_BUDGET_NS,
            },
            Self::TimeTriggered => WaitStrategy::TimeTriggered,
        }
    }
}

/// Where the plant and the controller run in a realtime row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Placement {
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
pub(crate) const UDP_FILE: &str = "case1-udp.toml";

/// Where a rate's cell configs come from: the base file (the shipped config of the
/// rate, or `--config` with the rate's values over it), its realtime `[process]`,
/// and a word on which.
pub(crate) struct RateSource {
    base: PathBuf,
    /// The rate's values when the base is `--config` (none otherwise).
    rate: Vec<Setting>,
    /// The realtime placement: the shipped config's, or the built-in one.
    pub(crate) realtime_processes: [ProcessSpec; 4],
    /// Which, in words.
    pub(crate) from: String,
}

/// The file `name` next to `--config`.
fn next_to_config(o: &BenchOptions, name: &str) -> PathBuf {
    o.config
        .parent()
        .unwrap_or_else(|| Path::new("."))
        .join(name)
}

/// Where `rate`'s cells come from.
///
/// # Errors
/// [`BenchError::Config`]: the rate's shipped config is not valid.
pub(crate) fn rate_source(o: &BenchOptions, rate: &Rate) -> Result<RateSource, BenchError> {
    let shipped = next_to_config(o, rate.file);
    if shipped.is_file() {
        return Ok(RateSource {
            realtime_processes: Scenario::load(&shipped)?.processes,
            base: shipped,
            rate: Vec::new(),
            from: rate.file.to_string(),
        });
    }
    Ok(RateSource {
        base: o.config.clone(),
        rate: rate.fallback.settings(),
        realtime_processes: built_in_realtime_processes(),
        from: format!(
            "built-in {} values (no {} next to {})",
            rate_name(rate.hz),
            rate.file,
            o.config.display()
        ),
    })
}

/// Whether any role of `processes` asks for its core kept awake.
pub(crate) fn any_awake(processes: &[ProcessSpec; 4]) -> bool {
    processes.iter().any(|p| p.keep_awake.asked())
}

/// "plant+controller cpu 1" or "plant cpu 1, controller cpu 0" from `processes`,
/// with the cores kept awake.
fn placement_label(processes: &[ProcessSpec; 4]) -> String {
    let cpu = |r: Role| {
        processes[role_index(r)]
            .cpu
            .map_or("any cpu".to_string(), |c| format!("cpu {c}"))
    };
    let (p, c) = (cpu(Role::Plant), cpu(Role::Controller));
    // Sorted by cpu: "cpu 1 awake", or "cpu 0, cpu 1 awake if no quota" (`auto`).
    let mut awake: Vec<(usize, bool)> = processes
        .iter()
        .filter(|t| t.keep_awake.asked())
        .filter_map(|t| Some((t.cpu?, t.keep_awake == KeepAwake::Auto)))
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
fn flip_awake(shipped: &[ProcessSpec; 4]) -> [ProcessSpec; 4] {
    let mut p = shipped.clone();
    if any_awake(&p) {
        for t in &mut p {
            t.keep_awake = KeepAwake::Off;
        }
    } else {
        p[role_index(Role::Plant)].keep_awake = KeepAwake::On;
    }
    p
}

/// Sets the wait of plant and controller, and SCHED_FIFO 80/79 + mlockall on them
/// when `fifo` (none otherwise), in `processes`; their other keys (cpu, command,
/// keep_awake) stay, and their own spin margin with the time-triggered wait only.
fn tune_roles(processes: &mut [ProcessSpec; 4], wait: RtWait, fifo: bool) {
    for (r, priority) in [(Role::Plant, 80), (Role::Controller, 79)] {
        let p = &mut processes[role_index(r)];
        p.wait = wait.strategy();
        if wait != RtWait::TimeTriggered {
            p.spin_margin_ns = None;
        }
        p.priority = fifo.then_some(priority);
        p.mlockall = fifo;
    }
}

/// Liveness lenient: a VM stall is counted, not a reason to stop (no hold or
/// watchdog safe stop, overruns skipped).
fn lenient_timing() -> Vec<Setting> {
    vec![
        set("timing.progress_timeout_realtime_ms", 5000.0),
        set("timing.hold_cycles", 1_000_000),
        set("timing.watchdog_ms", 60000.0),
        set("timing.on_overrun", "skip"),
    ]
}

/// The cell of one realtime row, named `name`: the rate's base, the placement, the
/// wait on plant and controller, SCHED_FIFO 80/79 + mlockall on them when `fifo`
/// (none otherwise); liveness lenient ([`lenient_timing`]); everything else as
/// the base has it. Returns the scenario and the placement's label.
///
/// # Errors
/// [`BenchError::Config`]; the row behind a wire: as [`udp_cell`].
pub(crate) fn realtime_cell(
    o: &BenchOptions,
    src: &RateSource,
    name: &str,
    (wait, placement, fifo): (RtWait, Placement, bool),
) -> Result<(Scenario, String), BenchError> {
    let mut processes = match placement {
        Placement::Config => Scenario::load(&o.config)?.processes,
        Placement::Realtime => src.realtime_processes.clone(),
        Placement::RealtimeFlipped => flip_awake(&src.realtime_processes),
        Placement::Udp => return udp_cell(o, name, wait, fifo),
    };
    tune_roles(&mut processes, wait, fifo);
    let label = placement_label(&processes);
    let mut settings = src.rate.clone();
    settings.extend(lenient_timing());
    settings.extend(process_settings(&processes));
    settings.push(named(name));
    Ok((Scenario::load_with(&src.base, &settings)?, label))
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

/// Replaces every argument equal to `from` by `to` in `commands`; returns how many
/// it replaced.
fn replace_in_commands<'a>(
    commands: impl Iterator<Item = &'a mut Vec<String>>,
    from: &str,
    to: &str,
) -> usize {
    let mut n = 0;
    for arg in commands.flatten().filter(|a| a.as_str() == from) {
        *arg = to.to_string();
        n += 1;
    }
    n
}

/// The value following `flag` in `command`.
fn command_arg<'a>(command: &'a [String], flag: &str) -> Option<&'a str> {
    let at = command.iter().position(|a| a == flag)?;
    command.get(at + 1).map(String::as_str)
}

/// The cell of the realtime row behind a wire: [`UDP_FILE`] next to `--config`
/// (an error if it is not there) with the row's wait and scheduling on plant and
/// controller, liveness lenient, and the drive's address (its `--listen`, wherever
/// the commands of `[process]` and `[auxiliary]` name it) moved to a free loopback
/// port, so that no other cell or run shares the wire. Returns the scenario and
/// the placement's label.
///
/// # Errors
/// [`BenchError::NoUdpConfig`], [`BenchError::NoDriveListen`],
/// [`BenchError::DriveNotInProcess`], [`BenchError::FreePort`] or
/// [`BenchError::Config`].
pub(crate) fn udp_cell(
    o: &BenchOptions,
    name: &str,
    wait: RtWait,
    fifo: bool,
) -> Result<(Scenario, String), BenchError> {
    let base = next_to_config(o, UDP_FILE);
    if !base.is_file() {
        return Err(BenchError::NoUdpConfig {
            file: UDP_FILE,
            config: o.config.clone(),
        });
    }
    let shipped = Scenario::load(&base)?;
    let (mut processes, mut auxiliary) = (shipped.processes, shipped.auxiliary);
    let drive = auxiliary
        .iter()
        .find_map(|a| command_arg(&a.command, "--listen"))
        .ok_or_else(|| BenchError::NoDriveListen { file: base.clone() })?
        .to_string();
    let addr = free_udp_addr()?;
    let in_auxiliary =
        replace_in_commands(auxiliary.iter_mut().map(|a| &mut a.command), &drive, &addr);
    let in_processes = replace_in_commands(
        processes.iter_mut().filter_map(|p| p.command.as_mut()),
        &drive,
        &addr,
    );
    if in_auxiliary == 0 || in_processes == 0 {
        return Err(BenchError::DriveNotInProcess {
            file: base,
            addr: drive,
        });
    }
    tune_roles(&mut processes, wait, fifo);
    let drive_cpu = auxiliary
        .iter()
        .find_map(|a| command_arg(&a.command, "--cpu"))
        .map_or(String::new(), |c| format!(", drive cpu {c}"));
    let label = format!(
        "{UDP_PLACEMENT}, {}{drive_cpu}",
        placement_label(&processes)
    );
    let mut settings = lenient_timing();
    for a in &auxiliary {
        settings.push(set(
            &format!("auxiliary.{}.command", a.name),
            a.command.clone(),
        ));
    }
    settings.extend(process_settings(&processes));
    settings.push(named(name));
    Ok((Scenario::load_with(&base, &settings)?, label))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A folder of this test run's own, made.
    fn test_dir(what: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "deltacell-bench-test-{}-{what}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn options(config: PathBuf, scratch: &str) -> BenchOptions {
        let scratch = test_dir(scratch);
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

    /// `s` as every process of its cell gets it: its file, read as it is, and
    /// each setting as the text of a `--set` (launch.rs), parsed back.
    fn as_a_process_reads_it(s: &Scenario) -> Scenario {
        let settings: Vec<Setting> = s
            .settings
            .iter()
            .map(|x| x.to_string().parse().unwrap())
            .collect();
        Scenario::load_with(&s.file, &settings).unwrap()
    }

    /// The same scenario, to the last field.
    fn assert_same(a: &Scenario, b: &Scenario) {
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
    }

    #[test]
    fn udp_row_moves_the_drive_to_a_free_port_in_both_commands() {
        let o = options(repo_config("case1.toml"), "udp");
        let (s, label) = udp_cell(&o, "udp_test", RtWait::TimeTriggered, true).unwrap();
        // The shipped config keeps both cores awake unless the host has a quota.
        assert_eq!(
            label,
            "UDP bridge + drive emulator, plant cpu 1, controller cpu 0 (cpu 0, cpu 1 awake if no quota), drive cpu 1"
        );
        let drive = &s
            .auxiliary
            .iter()
            .find(|a| a.name == "drive")
            .unwrap()
            .command;
        let plant = &s.processes[role_index(Role::Plant)];
        let listen = command_arg(drive, "--listen").unwrap();
        assert_ne!(listen, "127.0.0.1:47401");
        assert!(listen.starts_with("127.0.0.1:"), "{listen}");
        let plant_command = plant.command.as_ref().unwrap();
        assert!(
            plant_command.iter().any(|a| a == listen),
            "{plant_command:?} vs {listen}"
        );
        assert!(
            !plant_command
                .iter()
                .chain(drive)
                .any(|a| a == "127.0.0.1:47401")
        );
        assert_eq!(s.name, "udp_test");
        assert_eq!(plant.priority, Some(80));
        assert_eq!(s.timing.on_overrun, deltacell_config::OverrunPolicy::Skip);
        // The shipped file, read as it is; the variant is in the settings.
        assert_eq!(s.file, repo_config(UDP_FILE));
        assert_same(&s, &as_a_process_reads_it(&s));
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn udp_row_without_its_config_is_an_error() {
        let dir = test_dir("noudp");
        let o = options(dir.join("case1.toml"), "noudp-scratch");
        let e = udp_cell(&o, "x", RtWait::TimeTriggered, true).unwrap_err();
        assert!(e.to_string().contains("no case1-udp.toml next to"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn a_lockstep_cell_is_the_config_at_4_ms_with_its_timing_and_placement_reset() {
        let o = options(repo_config("case1-delta-model.toml"), "lockstep");
        let s = lockstep_cell(&o, "ls_test", Wait::SpinThenEvent(SPIN_BUDGET_NS), 0, 1).unwrap();
        assert_eq!(s.file, o.config);
        assert_eq!(s.name, "ls_test");
        assert_eq!((s.timing.period_ns, s.plant.substeps), (4_000_000, 40));
        assert_eq!(s.references.len() as u64, 200);
        assert_eq!(s.timing.setpoint_lead, 16);
        assert_eq!(s.timing.progress_timeout_ns, 5_000_000_000);
        let plant = &s.processes[role_index(Role::Plant)];
        let controller = &s.processes[role_index(Role::Controller)];
        assert_eq!((plant.cpu, controller.cpu), (Some(1), Some(0)));
        let spin = WaitStrategy::SpinThenEvent {
            budget_ns: SPIN_BUDGET_NS,
        };
        assert_eq!((plant.wait, controller.wait), (spin, spin));
        // The config's own placement (trajectory and logger on cpu 0, cores kept
        // awake) is gone: every other key at its default.
        for r in [Role::Trajectory, Role::Logger] {
            assert_eq!(
                s.processes[role_index(r)],
                role(None, WaitStrategy::Event),
                "{r:?}"
            );
        }
        assert!(!any_awake(&s.processes));
        assert_same(&s, &as_a_process_reads_it(&s));
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn every_realtime_cell_reads_a_shipped_file_and_hands_its_variant_on_as_settings() {
        let o = options(repo_config("case1-delta-model.toml"), "realtime");
        for rate in &RATES {
            let src = rate_source(&o, rate).unwrap();
            assert_eq!(src.from, rate.file);
            for placement in [
                Placement::Config,
                Placement::Realtime,
                Placement::RealtimeFlipped,
            ] {
                for wait in [RtWait::Event, RtWait::SpinThenEvent, RtWait::TimeTriggered] {
                    let case = (wait, placement, true);
                    let (s, _) = realtime_cell(&o, &src, "rt_test", case).unwrap();
                    assert_eq!(s.file, repo_config(rate.file), "{case:?}");
                    assert_eq!(s.timing.period_ns, 1_000_000_000 / u64::from(rate.hz));
                    assert_eq!(s.timing.watchdog_ns, 60_000_000_000, "{case:?}");
                    let plant = &s.processes[role_index(Role::Plant)];
                    assert_eq!(plant.wait, wait.strategy(), "{case:?}");
                    assert_eq!((plant.priority, plant.mlockall), (Some(80), true));
                    assert_same(&s, &as_a_process_reads_it(&s));
                }
            }
        }
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn without_the_shipped_realtime_configs_the_built_in_values_are_set_over_the_config() {
        let dir = test_dir("lone");
        let config = dir.join("case1-delta-model.toml");
        std::fs::copy(repo_config("case1-delta-model.toml"), &config).unwrap();
        let o = options(config, "lone-scratch");
        let src = rate_source(&o, &RATES[1]).unwrap();
        assert!(
            src.from.starts_with("built-in 10 kHz values"),
            "{}",
            src.from
        );
        let case = (RtWait::TimeTriggered, Placement::Realtime, true);
        let (s, label) = realtime_cell(&o, &src, "lone_test", case).unwrap();
        assert_eq!(s.file, o.config);
        assert_eq!(label, "plant cpu 1, controller cpu 0");
        assert_eq!((s.timing.period_ns, s.plant.substeps), (100_000, 1));
        assert_eq!(
            (s.timing.command_deadline_ns, s.timing.spin_margin_ns),
            (50_000, 60_000)
        );
        assert_eq!(s.timing.setpoint_lead, 32);
        assert_same(&s, &as_a_process_reads_it(&s));
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn a_throughput_cell_is_the_config_as_it_is_but_its_name_and_record() {
        let o = options(repo_config("case1-delta-model.toml"), "wall");
        let with = as_given(&o, "w_sim", true).unwrap();
        let bare = as_given(&o, "w_bare", false).unwrap();
        assert_eq!(
            (with.file.as_path(), bare.file.as_path()),
            (o.config.as_path(), o.config.as_path())
        );
        assert_eq!((with.mcap, bare.mcap), (true, false));
        assert_eq!(with.settings.len(), 1);
        let _ = std::fs::remove_dir_all(&o.scratch);
    }

    #[test]
    fn a_value_in_microseconds_converts_back_to_its_nanoseconds() {
        for ns in [1, 999, 33_333, 50_000, 60_000, 250_000, 123_456_789] {
            assert_eq!((micros(ns) * 1e3) as u64, ns, "{ns}");
        }
        assert_eq!(micros(250_000), 250.0);
    }
}
