//! `deltacell soak`: one long realtime run of a config with a busy-loop process
//! pinned to every core the soak may use, and what that cost the cell.
//!
//! The run's end is read from its events (`--events <out>/run-events.jsonl`, the
//! `stopped` event), its costs from `latency.json` through
//! `deltacell_run_folder`; its stderr is echoed and kept for humans.

use std::fs::File;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use deltacell_config::{MAX_ITERATIONS, Scenario};
use deltacell_run_folder::{self as run_folder, LatencyRun, SamplesLost};
use deltacell_telemetry::Quantiles;
use nix::sched::{CpuSet, sched_getaffinity, sched_setaffinity};
use nix::sys::signal::Signal;
use nix::unistd::{Pid, getppid};
use serde::Serialize;

use crate::watch::{RunEnd, Tracked, Watched, run_end};
use crate::{ChaosError, create_dir, write_json};

/// What `deltacell soak` was asked to do.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// The scenario file.
    pub config: PathBuf,
    /// The `deltacell` executable (runs the cell and the hogs).
    pub exe: PathBuf,
    /// How long the realtime run lasts (rounded up to whole iterations).
    pub duration: Duration,
    /// Output folder of the run [default: `runs/<cell>-soak/`].
    pub out: Option<PathBuf>,
    /// The controller [default: the config's first model-based ILC, else its first].
    pub controller: Option<String>,
    /// Start the CPU hogs (off only to compare).
    pub hog: bool,
    /// Write the report here as JSON.
    pub json: Option<PathBuf>,
}

/// One CPU hog.
#[derive(Debug, Clone, Serialize)]
pub struct HogRecord {
    /// The core it is pinned to (`None`: not pinned).
    pub cpu: Option<usize>,
    /// Its pid.
    pub pid: u32,
    /// `sched_setaffinity` succeeded and reads back as this core alone.
    pub pinned: bool,
}

/// What a soak found.
#[derive(Debug, Clone, Serialize)]
pub struct SoakReport {
    /// The config.
    pub config: PathBuf,
    /// Its cell.
    pub cell: String,
    /// The controller run.
    pub controller: String,
    /// Control period, s.
    pub period_s: f64,
    /// 1 / period, Hz.
    pub rate_hz: f64,
    /// Samples per iteration (the path's length).
    pub samples_per_iteration: usize,
    /// One iteration = samples × period, s.
    pub iteration_s: f64,
    /// Asked for, s.
    pub duration_s: f64,
    /// Iterations run: ⌈duration / iteration⌉.
    pub iterations: u32,
    /// Output folder of the run.
    pub out: PathBuf,
    /// The hogs (one per core), started before the run, killed after it.
    pub hogs: Vec<HogRecord>,
    /// Every hog was gone after the soak killed them.
    pub hogs_gone: bool,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// Exit code of `deltacell run` (`None`: a signal, or it never ended).
    pub exit: Option<i32>,
    /// How the run ended: its `stopped` event (`None`: it wrote none).
    pub end: Option<RunEnd>,
    /// Stopped by SIGINT/SIGTERM before the end.
    pub interrupted: bool,
    /// Samples lost by the logger (every topic, by sequence number, and unjoined cycles).
    pub samples_lost: Option<u64>,
    /// `samples_lost` of `latency.json`, per topic.
    pub samples_lost_by_topic: Option<SamplesLost>,
    /// Cycles the logger recorded.
    pub cycles_recorded: Option<u64>,
    /// Cycles of the run.
    pub cycles_expected: Option<u64>,
    /// Times the plant woke a period or more late.
    pub overruns: Option<u64>,
    /// Cycles skipped by those overruns.
    pub skipped_cycles: Option<u64>,
    /// The longest overrun, ms.
    pub longest_overrun_ms: Option<f64>,
    /// Commands not in by the deadline.
    pub command_misses: Option<u64>,
    /// Most misses in a row.
    pub longest_miss_run: Option<u64>,
    /// (cycles − skipped − misses) / cycles, over the cycles recorded.
    pub on_time_share: Option<f64>,
    /// Period jitter (wake-up − deadline) p50, µs.
    pub jitter_p50_us: Option<f64>,
    /// Period jitter p99, µs.
    pub jitter_p99_us: Option<f64>,
    /// Round trip (state published → command received) p50, µs.
    pub round_trip_p50_us: Option<f64>,
    /// Round trip p99, µs.
    pub round_trip_p99_us: Option<f64>,
    /// No sample lost, the run completed (exit 0), not interrupted.
    pub pass: bool,
    /// Why not.
    pub reasons: Vec<String>,
}

/// The hogs, killed (and reaped) when dropped: on every way out of [`soak`] or
/// a campaign.
pub(crate) struct Hogs(Vec<(Child, HogRecord)>);

impl Hogs {
    /// One hog per entry of `cpus`: pinned there, or (`None`) free to move.
    pub(crate) fn start(exe: &std::path::Path, cpus: &[Option<usize>]) -> Result<Self, ChaosError> {
        let mut hogs = Self(Vec::new());
        for &cpu in cpus {
            let mut cmd = Command::new(exe);
            cmd.args(["soak-hog", "--parent", &std::process::id().to_string()]);
            if let Some(c) = cpu {
                cmd.args(["--cpu", &c.to_string()]);
            }
            let child = cmd
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .spawn()
                .map_err(ChaosError::Hog)?;
            let pid = child.id();
            let pinned = cpu.is_some_and(|c| pin(Pid::from_raw(pid as i32), c));
            hogs.0.push((child, HogRecord { cpu, pid, pinned }));
        }
        Ok(hogs)
    }

    fn records(&self) -> Vec<HogRecord> {
        self.0.iter().map(|(_, r)| r.clone()).collect()
    }

    fn stop(&mut self) -> bool {
        let tracked: Vec<Tracked> = self
            .0
            .iter()
            .map(|(_, r)| Tracked::new("hog", r.pid))
            .collect();
        for (c, _) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
        self.0.clear();
        tracked.iter().all(|t| !t.alive())
    }
}

impl Drop for Hogs {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Pins `pid` to `cpu` alone; true if it reads back so.
fn pin(pid: Pid, cpu: usize) -> bool {
    let mut set = CpuSet::new();
    set.set(cpu).is_ok()
        && sched_setaffinity(pid, &set).is_ok()
        && sched_getaffinity(pid).is_ok_and(|got| {
            (0..CpuSet::count()).all(|c| got.is_set(c).unwrap_or(false) == (c == cpu))
        })
}

/// A CPU hog (`deltacell soak-hog`): pinned to `cpu` (if given), dies with the
/// soak or campaign that started it (`parent`), busy-loops until killed.
pub fn hog(cpu: Option<usize>, parent: u32) -> ! {
    let _ = nix::sys::prctl::set_pdeathsig(Signal::SIGKILL);
    if getppid().as_raw() as u32 != parent {
        // The soak died before the death signal was armed.
        std::process::exit(1);
    }
    if let Some(c) = cpu {
        let _ = pin(Pid::from_raw(0), c);
    }
    let mut x: u64 = 1;
    loop {
        x = std::hint::black_box(
            x.wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407),
        );
    }
}

/// Runs the soak, printing the report through `print` (and the run's stderr on
/// this process's stderr as it comes).
///
/// # Errors
/// [`ChaosError`]: a bad config, controller or duration (nothing started, exit
/// code 2), or the folder, the hogs, the run or the JSON fail (1).
pub fn soak(opts: &SoakOptions, print: &mut dyn FnMut(&str)) -> Result<SoakReport, ChaosError> {
    let plan = Plan::of(opts)?;
    let interrupts = Interrupts::register();
    let mut hogs = if opts.hog {
        let cpus: Vec<_> = deltacell_runtime::usable_cpus()
            .into_iter()
            .map(Some)
            .collect();
        Hogs::start(&opts.exe, &cpus)?
    } else {
        Hogs(Vec::new())
    };
    let hog_records = hogs.records();
    print(&plan.headline(opts, &hog_records));
    let started = Instant::now();
    let mut run = plan.spawn(opts)?;
    let watched = plan.watch(&mut run, &interrupts, started, print);
    let wall_s = started.elapsed().as_secs_f64();
    let hogs_gone = hogs.stop();
    let interrupted = interrupts.unregister();
    run.drain(Duration::from_millis(300));
    run.save(&plan.out.join("run-stderr.txt"), &[]);
    let end = run_end(run.events());
    let exit = watched.ended.and_then(|(s, _)| s.code());
    let run0: Option<LatencyRun> = run_folder::read_latency(&plan.out)
        .ok()
        .flatten()
        .and_then(|l| l.runs.into_iter().next());
    let verdict = Verdict {
        timed_out: watched.timed_out.then_some(plan.limit),
        interrupted,
        exit,
        end: end.as_ref(),
        lost: run0.as_ref().map(|r| r.samples_lost),
        hogs_gone,
    };
    let reasons = verdict.reasons();
    let report = SoakReport {
        samples_lost: verdict.samples_lost(),
        hogs: hog_records,
        hogs_gone,
        wall_s,
        exit,
        end,
        interrupted,
        ..plan.report(opts, run0.as_ref(), reasons)
    };
    print(&report_text(&report));
    if let Some(path) = &opts.json {
        write_json(path, &report)?;
    }
    Ok(report)
}

/// What one soak runs: the scenario, its controller, how many iterations, where,
/// and how long the run may take.
struct Plan {
    scenario: Scenario,
    controller: String,
    iteration_s: f64,
    iterations: u32,
    out: PathBuf,
    /// 1.5 × the planned run, plus the ready timeout, plus 2 minutes.
    limit: Duration,
}

impl Plan {
    /// Checks the config, the controller and the duration, and empties the
    /// output folder of an earlier soak's files.
    fn of(opts: &SoakOptions) -> Result<Self, ChaosError> {
        let scenario = Scenario::load(&opts.config)?;
        let controller = pick_controller(&scenario, opts)?;
        let iteration_s = scenario.references.len() as f64 * scenario.period;
        let duration_s = opts.duration.as_secs_f64();
        let wanted = (duration_s / iteration_s).ceil().max(1.0);
        if wanted > f64::from(MAX_ITERATIONS) {
            return Err(ChaosError::TooLong {
                duration_s,
                iterations: wanted,
                iteration_s,
            });
        }
        let iterations = wanted as u32;
        let out = opts
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(format!("{}-soak", scenario.name)));
        create_dir(&out)?;
        // Stale files of an earlier soak must not be read as this one's.
        for f in [
            "summary.json",
            "latency.json",
            "iterations.csv",
            "trace.csv",
        ] {
            let _ = std::fs::remove_file(out.join(f));
        }
        let limit = Duration::from_secs_f64(f64::from(iterations) * iteration_s * 1.5)
            + Duration::from_nanos(scenario.timing.ready_timeout_ns)
            + Duration::from_secs(120);
        Ok(Self {
            scenario,
            controller,
            iteration_s,
            iterations,
            out,
            limit,
        })
    }

    /// The run's length in seconds, as planned.
    fn run_s(&self) -> f64 {
        f64::from(self.iterations) * self.iteration_s
    }

    /// The line that opens the soak: what runs, and where the hogs are.
    fn headline(&self, opts: &SoakOptions, hogs: &[HogRecord]) -> String {
        let hogs = if hogs.is_empty() {
            "no CPU hog".to_string()
        } else {
            let each: Vec<String> = hogs
                .iter()
                .map(|h| {
                    format!(
                        "cpu {} (pid {}{})",
                        h.cpu.map_or_else(|| "any".to_string(), |c| c.to_string()),
                        h.pid,
                        if h.pinned { "" } else { ", NOT pinned" }
                    )
                })
                .collect();
            format!("CPU hog on {}", each.join(", "))
        };
        format!(
            "soak: {}, cell {}, realtime at {:.0} Hz, {}, {} iterations × {:.3} s = {:.1} s; {hogs}",
            opts.config.display(),
            self.scenario.name,
            1.0 / self.scenario.period,
            self.controller,
            self.iterations,
            self.iteration_s,
            self.run_s(),
        )
    }

    /// Starts `deltacell run` in realtime, its events and output in the folder.
    fn spawn(&self, opts: &SoakOptions) -> Result<Watched, ChaosError> {
        let args: Vec<String> = [
            "run",
            &opts.config.display().to_string(),
            "--mode",
            "realtime",
            "--controller",
            &self.controller,
            "--iterations",
            &self.iterations.to_string(),
            "--out",
            &self.out.display().to_string(),
        ]
        .map(str::to_string)
        .to_vec();
        let stdout = File::create(self.out.join("run-stdout.txt"))
            .map_or_else(|_| Stdio::null(), Stdio::from);
        let events = self.out.join("run-events.jsonl");
        Watched::spawn(&opts.exe, &args, &events, stdout, true).map_err(|source| {
            ChaosError::Start {
                exe: opts.exe.clone(),
                source,
            }
        })
    }

    /// Waits for the run's end, passing a SIGINT/SIGTERM on once, stopping it
    /// past the limit, and noting the time every 30 s.
    fn watch(
        &self,
        run: &mut Watched,
        interrupts: &Interrupts,
        started: Instant,
        print: &mut dyn FnMut(&str),
    ) -> Watching {
        let mut passed_on = false;
        let mut next_note = started + Duration::from_secs(30);
        loop {
            if let Some(e) = run.wait_until(Instant::now() + Duration::from_millis(50)) {
                return Watching {
                    ended: Some(e),
                    timed_out: false,
                };
            }
            if interrupts.raised() && !passed_on {
                run.signal(Signal::SIGINT);
                passed_on = true;
            }
            if started.elapsed() > self.limit {
                run.stop();
                return Watching {
                    ended: run.poll(),
                    timed_out: true,
                };
            }
            if Instant::now() >= next_note {
                next_note += Duration::from_secs(30);
                print(&format!(
                    "soak: {:.0} s of {:.0} s",
                    started.elapsed().as_secs_f64(),
                    self.run_s()
                ));
            }
        }
    }

    /// The report's fields that the plan and the run's `latency.json` give.
    fn report(
        &self,
        opts: &SoakOptions,
        run0: Option<&LatencyRun>,
        reasons: Vec<String>,
    ) -> SoakReport {
        let us = |q: Option<Quantiles>, p99: bool| {
            q.map(|q| {
                let ns = if p99 { q.p99_ns } else { q.p50_ns };
                ns as f64 / 1e3
            })
        };
        SoakReport {
            config: opts.config.clone(),
            cell: self.scenario.name.clone(),
            controller: self.controller.clone(),
            period_s: self.scenario.period,
            rate_hz: 1.0 / self.scenario.period,
            samples_per_iteration: self.scenario.references.len(),
            iteration_s: self.iteration_s,
            duration_s: opts.duration.as_secs_f64(),
            iterations: self.iterations,
            out: self.out.clone(),
            hogs: Vec::new(),
            hogs_gone: true,
            wall_s: 0.0,
            exit: None,
            end: None,
            interrupted: false,
            samples_lost: None,
            samples_lost_by_topic: run0.map(|r| r.samples_lost),
            cycles_recorded: run0.map(|r| r.cycles_recorded),
            cycles_expected: run0.map(|r| r.cycles_expected),
            overruns: run0.map(|r| r.overruns),
            skipped_cycles: run0.map(|r| r.skipped_cycles),
            longest_overrun_ms: run0
                .filter(|r| r.overruns > 0)
                .and_then(|r| r.overrun_length)
                .map(|q| q.max_ns as f64 / 1e6),
            command_misses: run0.map(|r| r.command_misses),
            longest_miss_run: run0.map(|r| r.longest_miss_run),
            on_time_share: run0.and_then(on_time_share),
            jitter_p50_us: us(run0.and_then(|r| r.period_jitter), false),
            jitter_p99_us: us(run0.and_then(|r| r.period_jitter), true),
            round_trip_p50_us: us(run0.and_then(|r| r.round_trip), false),
            round_trip_p99_us: us(run0.and_then(|r| r.round_trip), true),
            pass: reasons.is_empty(),
            reasons,
        }
    }
}

/// The controller asked for, else the config's first model-based ILC, else its
/// first.
fn pick_controller(scenario: &Scenario, opts: &SoakOptions) -> Result<String, ChaosError> {
    match &opts.controller {
        Some(c) if scenario.controllers.iter().any(|s| &s.name == c) => Ok(c.clone()),
        Some(c) => Err(ChaosError::UnknownController {
            controller: c.clone(),
            config: opts.config.clone(),
            expected: scenario
                .controllers
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        }),
        None => Ok(scenario
            .controllers
            .iter()
            .find(|s| s.kind() == "mbilc")
            .unwrap_or(&scenario.controllers[0])
            .name
            .clone()),
    }
}

/// (cycles − skipped − misses) / cycles, over the cycles that ran (all of them
/// unless the run stopped early); none if none did.
fn on_time_share(r: &LatencyRun) -> Option<f64> {
    let c = r.cycles_recorded;
    (c > 0).then(|| c.saturating_sub(r.skipped_cycles + r.command_misses) as f64 / c as f64)
}

/// SIGINT and SIGTERM raise a flag while the soak runs (the run is told and
/// ends in order; the report says so).
struct Interrupts {
    flag: Arc<AtomicBool>,
    ids: Vec<signal_hook::SigId>,
}

impl Interrupts {
    fn register() -> Self {
        let flag = Arc::new(AtomicBool::new(false));
        let ids = [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM]
            .iter()
            .filter_map(|s| signal_hook::flag::register(*s, Arc::clone(&flag)).ok())
            .collect();
        Self { flag, ids }
    }

    fn raised(&self) -> bool {
        self.flag.load(Ordering::Relaxed)
    }

    /// The handlers removed; whether a signal came.
    fn unregister(self) -> bool {
        for id in self.ids {
            signal_hook::low_level::unregister(id);
        }
        self.flag.load(Ordering::Relaxed)
    }
}

/// How the wait for the run ended.
struct Watching {
    /// The run's exit, if it ended.
    ended: Option<(std::process::ExitStatus, u64)>,
    /// Stopped past the limit.
    timed_out: bool,
}

/// What decides a soak's pass: each failed check is a reason.
struct Verdict<'a> {
    /// The limit the run passed, if it did.
    timed_out: Option<Duration>,
    interrupted: bool,
    exit: Option<i32>,
    end: Option<&'a RunEnd>,
    /// Per topic, from `latency.json` (none: no file).
    lost: Option<SamplesLost>,
    hogs_gone: bool,
}

impl Verdict<'_> {
    /// Samples lost on every topic, and unjoined cycles.
    fn samples_lost(&self) -> Option<u64> {
        self.lost.map(|l| l.total() + l.unjoined_cycles)
    }

    /// Why the soak failed, in words (empty: it passed).
    fn reasons(&self) -> Vec<String> {
        let mut reasons = Vec::new();
        if let Some(limit) = self.timed_out {
            reasons.push(format!(
                "the run did not end within {:.0} s",
                limit.as_secs_f64()
            ));
        }
        if self.interrupted {
            reasons.push("interrupted (SIGINT/SIGTERM) before the end".into());
        }
        if self.exit != Some(0) {
            reasons.push(format!(
                "the run failed (exit {:?}){}",
                self.exit,
                self.end
                    .map(|e| format!(": {}", e.text))
                    .unwrap_or_default()
            ));
        }
        match self.samples_lost() {
            None => reasons.push("no latency.json with samples_lost for the run".into()),
            Some(0) => {}
            Some(n) => reasons.push(format!("{n} samples lost ({})", lost_text(self.lost))),
        }
        if !self.hogs_gone {
            reasons.push("a CPU hog survived".into());
        }
        reasons
    }
}

/// Samples lost per topic, in words (`-`: no `latency.json`).
fn lost_text(lost: Option<SamplesLost>) -> String {
    lost.map_or_else(
        || "-".into(),
        |l| {
            format!(
                "state {}, setpoint {}, command {}, applied {}, unjoined cycles {}",
                l.state, l.setpoint, l.command, l.applied, l.unjoined_cycles
            )
        },
    )
}

fn report_text(r: &SoakReport) -> String {
    let n = |v: Option<u64>| v.map_or_else(|| "-".into(), |v| v.to_string());
    let f = |v: Option<f64>, d: usize| v.map_or_else(|| "-".into(), |v| format!("{v:.d$}"));
    let mut s = String::from("\nsoak report\n");
    s.push_str(&format!(
        "  run             {} iterations of {}, {:.1} s wall; out {}\n",
        r.iterations,
        r.controller,
        r.wall_s,
        r.out.display()
    ));
    s.push_str(&format!(
        "  exit            {}{}\n",
        r.exit
            .map_or_else(|| "none (signal)".into(), |c| c.to_string()),
        match (&r.exit, &r.end) {
            (Some(0), _) if r.interrupted =>
                " (interrupted: stopped in order, no crash)".to_string(),
            (Some(0), _) => " (completed, no crash)".to_string(),
            (_, Some(e)) => format!(" (FAILED: {})", e.text),
            _ => " (FAILED)".to_string(),
        }
    ));
    s.push_str(&format!(
        "  samples lost    {} ({}); cycles recorded {} of {}\n",
        n(r.samples_lost),
        lost_text(r.samples_lost_by_topic),
        n(r.cycles_recorded),
        n(r.cycles_expected)
    ));
    s.push_str(&format!(
        "  overruns        {} (skipped cycles {}, longest {} ms)\n",
        n(r.overruns),
        n(r.skipped_cycles),
        f(r.longest_overrun_ms, 1)
    ));
    s.push_str(&format!(
        "  command misses  {} (longest run {})\n",
        n(r.command_misses),
        n(r.longest_miss_run)
    ));
    s.push_str(&format!(
        "  on time         {} % ({} cycles: {} skipped, {} command misses)\n",
        f(r.on_time_share.map(|v| v * 100.0), 3),
        n(r.cycles_recorded),
        n(r.skipped_cycles),
        n(r.command_misses)
    ));
    s.push_str(&format!(
        "  jitter          p50 {} µs, p99 {} µs\n",
        f(r.jitter_p50_us, 1),
        f(r.jitter_p99_us, 1)
    ));
    s.push_str(&format!(
        "  round trip      p50 {} µs, p99 {} µs\n",
        f(r.round_trip_p50_us, 1),
        f(r.round_trip_p99_us, 1)
    ));
    s.push_str(&format!(
        "  result          {}",
        if r.pass {
            "pass".to_string()
        } else {
            format!("FAIL: {}", r.reasons.join("; "))
        }
    ));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn healthy() -> Verdict<'static> {
        Verdict {
            timed_out: None,
            interrupted: false,
            exit: Some(0),
            end: None,
            lost: Some(SamplesLost::default()),
            hogs_gone: true,
        }
    }

    /// A run that ended 0 with nothing lost and its hogs gone passes; each check
    /// that fails is one reason, in words.
    #[test]
    fn a_soak_passes_only_when_every_check_holds_and_says_which_failed() {
        assert!(healthy().reasons().is_empty());
        assert_eq!(healthy().samples_lost(), Some(0));

        let end = RunEnd {
            outcome: "fault".into(),
            exit_code: 1,
            text: "safe stop at cycle 7".into(),
        };
        let lost = SamplesLost {
            command: 2,
            unjoined_cycles: 1,
            ..SamplesLost::default()
        };
        let failed = Verdict {
            timed_out: Some(Duration::from_secs(150)),
            interrupted: true,
            exit: Some(1),
            end: Some(&end),
            lost: Some(lost),
            hogs_gone: false,
        };
        assert_eq!(failed.samples_lost(), Some(3));
        let reasons = failed.reasons();
        assert_eq!(reasons.len(), 5, "{reasons:?}");
        assert_eq!(reasons[0], "the run did not end within 150 s");
        assert!(reasons[2].contains("exit Some(1)") && reasons[2].contains("safe stop at cycle 7"));
        assert!(reasons[3].starts_with("3 samples lost (") && reasons[3].contains("command 2"));
        assert_eq!(reasons[4], "a CPU hog survived");

        let no_file = Verdict {
            lost: None,
            ..healthy()
        };
        assert_eq!(no_file.samples_lost(), None);
        assert_eq!(
            no_file.reasons(),
            ["no latency.json with samples_lost for the run"]
        );
    }
}
