//! `deltacell run`: the cell as separate processes under the supervisor.

use std::net::{SocketAddr, TcpListener};
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use deltacell_config::Scenario;
use deltacell_msgs::Mode;
use deltacell_run_folder as run_folder;
use deltacell_run_folder::check_output_dir;
use deltacell_supervisor::{Ended, EventLine, Plan, Progress, supervise_live};
use indicatif::{ProgressBar, ProgressStyle};

use crate::sim::{apply_overrides, select, tables};
use crate::{Failure, default_out_dir, print_out};

/// Flags of `deltacell run`.
#[derive(Debug, Args)]
pub(crate) struct RunArgs {
    /// Scenario file (TOML), e.g. configs/case1.toml.
    config: PathBuf,
    /// Output folder [default: runs/<cell name>/].
    #[arg(long)]
    out: Option<PathBuf>,
    /// lockstep: deterministic, bit-identical to `sim`; realtime: the plant paces
    /// cycles on absolute deadlines [default: `[timing] mode`, lockstep].
    #[arg(long, value_enum)]
    mode: Option<ModeArg>,
    /// Run only this controller (its `name`), or `all`.
    #[arg(long, default_value = "all")]
    controller: String,
    /// Override `[cell] iterations`.
    #[arg(long)]
    iterations: Option<u32>,
    /// Set KEY to VALUE over the config (repeatable): a dotted key of the file,
    /// e.g. trajectory.leg_duration_s=0.6 or controller.pid.kp=12, validated as
    /// the file is (docs/configuration.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<deltacell_config::Setting>,
    /// Use roles already started by hand (`deltacell plant --config ...` etc.)
    /// instead of starting them.
    #[arg(long)]
    attach: bool,
    /// Serve the cell's topics live (q, q_d, τ, tracking error, RMSE per
    /// iteration) over the Foxglove WebSocket protocol, from the logger; connect
    /// Foxglove or Lichtblick to ws://ADDR [ADDR default: 127.0.0.1:8765].
    #[arg(
        long,
        value_name = "ADDR",
        num_args = 0..=1,
        default_missing_value = deltacell_live::DEFAULT_ADDR
    )]
    live: Option<SocketAddr>,
    /// Write the session's events to FILE as JSON lines, one per event (started,
    /// ready, iteration, run_health, logger_lag, fault, stopped, note; each with
    /// its CLOCK_MONOTONIC `time_ns`): for programs that watch a run
    /// (docs/outputs.md). The last line is always `stopped`.
    #[arg(long, value_name = "FILE")]
    events: Option<PathBuf>,
    /// Report to the line's Zenoh network at ENDPOINT (tcp/<host>:<port>, e.g. a
    /// `deltacell fleet --listen` router), besides any `[fleet] connect`; turns
    /// the fleet on for a config without `[fleet]`. Repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    fleet: Vec<String>,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ModeArg {
    Lockstep,
    Realtime,
}

pub(crate) fn run(args: &RunArgs) -> Result<(), Failure> {
    let mut events = Events::create(args.events.as_deref())?;
    let result = session(args, &mut events);
    events.stopped(&result);
    result
}

/// The `--events` file: one [`EventLine`] per line, flushed as it happens; and
/// the fleet agent's input, the same lines.
struct Events {
    file: Option<std::io::LineWriter<std::fs::File>>,
    agent: Option<crate::fleet::Agent>,
    path: PathBuf,
    /// Set once a write failed (said once on stderr; the run goes on).
    failed: bool,
    /// What the session's end was, as the supervisor said it.
    ended: Option<(String, String)>,
}

impl Events {
    fn create(path: Option<&std::path::Path>) -> Result<Self, Failure> {
        let file = path
            .map(|p| {
                std::fs::File::create(p)
                    .map(std::io::LineWriter::new)
                    .map_err(|e| Failure::Input(format!("--events {}: {e}", p.display())))
            })
            .transpose()?;
        Ok(Self {
            file,
            agent: None,
            path: path.map(PathBuf::from).unwrap_or_default(),
            failed: false,
            ended: None,
        })
    }

    fn write(&mut self, event: &Progress) {
        use std::io::Write as _;
        if self.agent.is_none() && (self.file.is_none() || self.failed) {
            return;
        }
        let line = EventLine {
            time_ns: deltacell_runtime::monotonic_ns(),
            event: event.clone(),
        };
        let text = serde_json::to_string(&line).expect("events serialize");
        if let Some(agent) = self.agent.as_mut() {
            agent.send(&text);
        }
        let Some(f) = self.file.as_mut().filter(|_| !self.failed) else {
            return;
        };
        if let Err(e) = writeln!(f, "{text}") {
            self.failed = true;
            eprintln!(
                "deltacell: --events {}: {e}; no more events are written",
                self.path.display()
            );
        }
    }

    /// The last line: how the session ended and `deltacell run`'s exit status.
    fn stopped(&mut self, result: &Result<(), Failure>) {
        let (outcome, text) = self
            .ended
            .take()
            .unwrap_or_else(|| ("error".into(), String::new()));
        let (exit_code, text) = match result {
            Ok(()) => (0, text),
            Err(Failure::Input(e)) => (2, e.clone()),
            Err(Failure::Run(e)) => (1, format!("{e:#}")),
        };
        let outcome = if result.is_err() && outcome == "completed" {
            "error".to_string()
        } else {
            outcome
        };
        self.write(&Progress::Stopped {
            outcome,
            exit_code,
            text,
        });
        if let Some(agent) = self.agent.take() {
            let dropped = agent.finish();
            if dropped > 0 {
                eprintln!(
                    "deltacell: fleet: {dropped} event(s) not handed to {} (it was behind; the cell did not wait)",
                    crate::fleet::EXE
                );
            }
        }
    }
}

/// The session of `deltacell run`: load and check, start the fleet agent,
/// supervise the cell, print the summary, the exit status from how it ended.
fn session(args: &RunArgs, events: &mut Events) -> Result<(), Failure> {
    let Checked {
        scenario,
        controllers,
        first_iterations,
        out,
        mode,
    } = load_and_check(args)?;
    if scenario.fleet.is_some() || !args.fleet.is_empty() {
        events.agent = Some(crate::fleet::Agent::start(
            &args.config,
            &out,
            mode.name(),
            &args.fleet,
            &scenario.settings,
        )?);
    }
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(anyhow::anyhow!("cannot find own executable: {e}")))?;
    let plan = Plan {
        config: args.config.clone(),
        out: out.clone(),
        mode,
        controllers,
        iterations: scenario.iterations,
        first_iterations,
        attach: args.attach,
        exe,
    };
    let started = std::time::Instant::now();
    let ended = supervise(args, &scenario, &plan, events)?;
    let elapsed = started.elapsed();
    events.ended = Some(match &ended {
        Ended::Completed => ("completed".into(), String::new()),
        Ended::Interrupted(why) => ("interrupted".into(), why.clone()),
        Ended::Fault(why) => ("fault".into(), why.clone()),
    });

    if let Ended::Fault(why) = &ended {
        note_failure(&out, why);
    }
    let lost = print_summary(&scenario, &out, mode, elapsed);
    exit_status(ended, lost)
}

/// What `deltacell run` was asked for, checked before anything is made or
/// started.
struct Checked {
    scenario: Scenario,
    /// The selected controllers, as indices into the config's.
    controllers: Vec<u32>,
    /// Each controller's first iteration (after its learning memory's).
    first_iterations: Vec<u32>,
    out: PathBuf,
    mode: Mode,
}

/// Loads the scenario and checks the flags against it: every refusal here is bad
/// input (exit 2), found before anything starts.
fn load_and_check(args: &RunArgs) -> Result<Checked, Failure> {
    let mut scenario = Scenario::load_with(&args.config, &args.set)?;
    apply_overrides(&mut scenario, args.iterations, None)?;
    // `--fleet` endpoints are checked before anything is made or started.
    if let Some(e) = args
        .fleet
        .iter()
        .find(|e| !deltacell_config::is_tcp_endpoint(e))
    {
        return Err(Failure::Input(format!(
            "--fleet {e:?}: expected a Zenoh TCP endpoint, tcp/<host>:<port>"
        )));
    }
    let specs = select(&scenario, &args.controller)?;
    // Each learning memory checked (a refusal is bad input): where its run starts.
    let mut first_iterations = vec![1; scenario.controllers.len()];
    for (spec, resume) in specs.iter().zip(crate::sim::resumes(&scenario, &specs)?) {
        if let Some(n) = scenario
            .controllers
            .iter()
            .position(|c| c.name == spec.name)
        {
            first_iterations[n] = resume.first;
        }
    }
    let controllers: Vec<u32> = specs
        .iter()
        .map(|s| {
            scenario
                .controllers
                .iter()
                .position(|c| c.name == s.name)
                .unwrap_or(0) as u32
        })
        .collect();
    // Every process of the cell reads `[cell] ipc_dir` from this same file; a
    // place this user may not use is bad input (exit 2), before anything starts.
    scenario
        .cell()
        .check_access()
        .map_err(|e| Failure::Input(e.to_string()))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&scenario.name));
    let mode = match args.mode {
        Some(ModeArg::Realtime) => Mode::Realtime,
        Some(ModeArg::Lockstep) => Mode::Lockstep,
        None if scenario.timing.realtime => Mode::Realtime,
        None => Mode::Lockstep,
    };
    // A folder that cannot take the files is bad input: refused before anything
    // starts (roles started by hand write where their own `--out` says).
    if !args.attach {
        check_output_dir(&out).map_err(|e| Failure::Input(e.to_string()))?;
    }
    if let (Some(addr), true) = (args.live, args.attach) {
        return Err(Failure::Input(format!(
            "--live {addr} with --attach: the logger was started by hand; give it `--live {addr}` itself"
        )));
    }
    Ok(Checked {
        scenario,
        controllers,
        first_iterations,
        out,
        mode,
    })
}

/// Runs the cell under the supervisor to its end: every progress event into the
/// `--events` file and the fleet, per-iteration progress on a bar (a terminal
/// only), notes (starts, readiness) always on stderr.
fn supervise(
    args: &RunArgs,
    scenario: &Scenario,
    plan: &Plan,
    events: &mut Events,
) -> Result<Ended, Failure> {
    let bar = ProgressBar::new(u64::from(scenario.iterations));
    bar.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut report = |p: Progress| {
        events.write(&p);
        match p {
            Progress::Iteration {
                controller,
                k,
                rmse_x_mm,
                rmse_z_mm,
                command_misses,
                overruns,
                skipped_cycles,
                ..
            } => {
                bar.set_prefix(controller);
                bar.set_position(u64::from(k));
                bar.set_message(format!(
                    "RMSE x {rmse_x_mm:.3} mm, z {rmse_z_mm:.3} mm, overruns {overruns} ({skipped_cycles} cycles skipped), command misses {command_misses}"
                ));
            }
            other => bar.suspend(|| eprintln!("deltacell: {}", other.line())),
        }
    };
    // An address the live view cannot listen on is bad input, found before
    // anything starts (the logger's own bind failing later is its setup error).
    // The probe is closed again at once (it never accepted: no TIME_WAIT).
    if let Some(addr) = args.live
        && let Err(e) = TcpListener::bind(addr)
    {
        return Err(Failure::Input(format!(
            "--live {addr}: cannot listen there: {e}"
        )));
    }
    let supervised = supervise_live(scenario, plan, args.live, &mut report);
    let ended = supervised.map_err(|e| match e.access() {
        Some(a) => Failure::Input(a.to_string()),
        None => Failure::Run(anyhow::anyhow!("{e}")),
    })?;
    bar.finish_and_clear();
    Ok(ended)
}

/// Prints the tables of what the run folder holds, the timing of `latency.json`
/// and what was written; returns the samples lost.
fn print_summary(
    scenario: &Scenario,
    out: &std::path::Path,
    mode: Mode,
    elapsed: std::time::Duration,
) -> u64 {
    let mut text = String::new();
    let mut lost = 0u64;
    if let Ok(s) = run_folder::read_summary(out) {
        text.push_str(&tables(&s.controllers));
    }
    if let Ok(Some(l)) = run_folder::read_latency(out) {
        text.push_str(&latency_text(&l));
        lost = l.samples_lost();
    }
    text.push_str(&format!(
        "\n{} mode, {:.2} s; wrote {}/{{summary.json, iterations.csv, trace.csv, latency.json{}}}\n",
        mode.name(),
        elapsed.as_secs_f64(),
        out.display(),
        if scenario.mcap { ", run.mcap" } else { "" }
    ));
    print_out(&text);
    lost
}

/// `deltacell run`'s result from how the session ended and the samples lost.
fn exit_status(ended: Ended, lost: u64) -> Result<(), Failure> {
    match ended {
        Ended::Completed if lost == 0 => Ok(()),
        Ended::Completed => Err(Failure::Run(anyhow::anyhow!(
            "{lost} samples lost (see latency.json)"
        ))),
        Ended::Interrupted(why) => {
            eprintln!("deltacell: {why}: stopped in order, files hold the completed iterations");
            Ok(())
        }
        Ended::Fault(why) => Err(Failure::Run(anyhow::anyhow!(
            "{why}; the others were brought to safe stop"
        ))),
    }
}

/// Makes sure `summary.json` says why the run stopped, even when the fault took the
/// logger (which would have written it) down: the last controller without a
/// `failure`, or with one the supervisor's account contains (the safe stop's text,
/// before its root cause was found), gets the account.
fn note_failure(out: &std::path::Path, why: &str) {
    let Ok(mut s) = run_folder::read_summary(out) else {
        return;
    };
    let Some(last) = s.controllers.last_mut() else {
        return;
    };
    // The logger wrote what the safe stop said; the supervisor's final account
    // may have found the root cause since (a silent role it blamed): it then
    // contains that text and takes its place.
    if let Some(f) = &last.failure
        && !why.contains(f.as_str())
    {
        return;
    }
    last.failure = Some(why.to_string());
    let _ = run_folder::replace_summary(out, &s);
}

fn latency_text(l: &run_folder::LatencyFile) -> String {
    let mut s = String::from("\ntiming (µs: p50 / p99 / p99.9 / max, count)\n");
    let us = |q: Option<deltacell_telemetry::Quantiles>| {
        q.map_or("-".to_string(), |q| {
            let f = |ns: u64| ns as f64 / 1e3;
            format!(
                "{:.1} / {:.1} / {:.1} / {:.1}, {}",
                f(q.p50_ns),
                f(q.p99_ns),
                f(q.p999_ns),
                f(q.max_ns),
                q.count
            )
        })
    };
    for r in &l.runs {
        let lost = &r.samples_lost;
        s.push_str(&format!(
            "{:<10} round trip {}\n{:<10}  of which state → command {}, command → plant {}\n{:<10} compute    {}\n{:<10} jitter     {}\n{:<10} overruns {} ({} cycles skipped, longest {}), command misses {}, lost {} (state {}, setpoint {}, command {}, applied {}; unjoined cycles {})\n",
            r.controller,
            us(r.round_trip),
            "",
            us(r.round_trip_controller_side),
            us(r.round_trip_plant_side),
            "",
            us(r.controller_compute),
            "",
            us(r.period_jitter),
            "",
            r.overruns,
            r.skipped_cycles,
            r.overrun_length
                .filter(|_| r.overruns > 0)
                .map_or("-".to_string(), |q| format!("{:.1} ms", q.max_ns as f64 / 1e6)),
            r.command_misses,
            lost.total(),
            lost.state,
            lost.setpoint,
            lost.command,
            lost.applied,
            lost.unjoined_cycles,
        ));
        // A plant behind a link (a bridge): the wire's share and its faults.
        let d = &r.device;
        if d.round_trip.count > 0 {
            s.push_str(&format!(
                "{:<10} device     {} (torque sent → state back over the link); answers lost {}, CRC failures {}, malformed {}, wrong cycle {}, stale {}, resent {}\n",
                "",
                us(Some(d.round_trip)),
                d.answers_lost,
                d.crc_failures,
                d.malformed,
                d.wrong_cycle,
                d.stale,
                d.retransmits,
            ));
        }
    }
    s
}
