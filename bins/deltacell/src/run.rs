//! `deltacell run`: the cell as separate processes under the supervisor.

use std::net::{SocketAddr, TcpListener};
use std::path::PathBuf;

use clap::{Args, ValueEnum};
use deltacell_config::Scenario;
use deltacell_msgs::{AccessError, Mode};
use deltacell_node::supervisor::{Ended, Plan, Progress, supervise_live};
use deltacell_report::{ControllerResult, check_output_dir, iteration_table, side_by_side};
use indicatif::{ProgressBar, ProgressStyle};

use crate::sim::{apply_overrides, select};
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
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum ModeArg {
    Lockstep,
    Realtime,
}

pub(crate) fn run(args: &RunArgs) -> Result<(), Failure> {
    let mut scenario = Scenario::load(&args.config)?;
    apply_overrides(&mut scenario, args.iterations, None)?;
    let indices: Vec<u32> = select(&scenario, &args.controller)?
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
    deltacell_node::cell_of(&scenario)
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
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(anyhow::anyhow!("cannot find own executable: {e}")))?;
    let plan = Plan {
        config: args.config.clone(),
        out: out.clone(),
        mode,
        controllers: indices,
        iterations: scenario.iterations,
        attach: args.attach,
        exe,
    };
    let started = std::time::Instant::now();
    // Per-iteration progress on a terminal only; notes (starts, readiness) always.
    let bar = ProgressBar::new(u64::from(scenario.iterations));
    bar.set_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:30}] {pos}/{len} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let mut report = |p: Progress| match p {
        Progress::Note(line) => bar.suspend(|| eprintln!("deltacell: {line}")),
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
    let supervised = supervise_live(&scenario, &plan, args.live, &mut report);
    let ended = supervised.map_err(|e| match e.downcast_ref::<AccessError>() {
        Some(a) => Failure::Input(a.to_string()),
        None => Failure::Run(anyhow::anyhow!("{e}")),
    })?;
    bar.finish_and_clear();
    let elapsed = started.elapsed();

    if let Ended::Fault(why) = &ended {
        note_failure(&out, why);
    }
    let summary = std::fs::read_to_string(out.join("summary.json")).ok();
    let latency = std::fs::read_to_string(out.join("latency.json")).ok();
    let mut text = String::new();
    let mut lost = 0u64;
    if let Some(s) = summary
        .as_deref()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(s).ok())
    {
        let results = results_of(&s);
        for r in &results {
            text.push_str(&iteration_table(r, &[1, 10, 30, 50]));
            text.push('\n');
        }
        text.push_str(&side_by_side(&results));
    }
    if let Some(l) = latency
        .as_deref()
        .and_then(|s| serde_json::from_str::<serde_json::Value>(s).ok())
    {
        text.push_str(&latency_text(&l));
        lost = l["runs"]
            .as_array()
            .map(|runs| {
                runs.iter()
                    .map(|r| {
                        let s = &r["samples_lost"];
                        ["state", "setpoint", "command", "applied"]
                            .iter()
                            .map(|k| s[k].as_u64().unwrap_or(0))
                            .sum::<u64>()
                    })
                    .sum()
            })
            .unwrap_or(0);
    }
    text.push_str(&format!(
        "\n{} mode, {:.2} s; wrote {}/{{summary.json, iterations.csv, trace.csv, latency.json{}}}\n",
        match mode {
            Mode::Lockstep => "lockstep",
            Mode::Realtime => "realtime",
        },
        elapsed.as_secs_f64(),
        out.display(),
        if scenario.mcap { ", run.mcap" } else { "" }
    ));
    print_out(&text);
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
    let path = out.join("summary.json");
    let Some(mut s) = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
    else {
        return;
    };
    let Some(last) = s["controllers"].as_array_mut().and_then(|c| c.last_mut()) else {
        return;
    };
    // The logger wrote what the safe stop said; the supervisor's final account
    // may have found the root cause since (a silent role it blamed): it then
    // contains that text and takes its place.
    if let Some(f) = last.get("failure").and_then(|f| f.as_str())
        && !why.contains(f)
    {
        return;
    }
    last["failure"] = why.into();
    if let Ok(text) = serde_json::to_string_pretty(&s) {
        let tmp = path.with_extension("tmp");
        if std::fs::write(&tmp, text).is_ok() {
            let _ = std::fs::rename(tmp, &path);
        }
    }
}

/// The summary's controllers back as results, for the tables.
fn results_of(s: &serde_json::Value) -> Vec<ControllerResult> {
    s["controllers"]
        .as_array()
        .map(|cs| {
            cs.iter()
                .filter_map(|c| {
                    Some(ControllerResult {
                        name: c["name"].as_str()?.to_string(),
                        kind: c["kind"].as_str()?.to_string(),
                        iterations: serde_json::from_value(c["iterations"].clone()).ok()?,
                        failure: c["failure"].as_str().map(str::to_string),
                        trace: Vec::new(),
                    })
                })
                .collect()
        })
        .unwrap_or_default()
}

fn latency_text(l: &serde_json::Value) -> String {
    let mut s = String::from("\ntiming (µs: p50 / p99 / p99.9 / max, count)\n");
    let us = |v: &serde_json::Value| {
        if v.is_null() {
            return "-".to_string();
        }
        let f = |k: &str| v[k].as_f64().unwrap_or(0.0) / 1e3;
        format!(
            "{:.1} / {:.1} / {:.1} / {:.1}, {}",
            f("p50_ns"),
            f("p99_ns"),
            f("p999_ns"),
            f("max_ns"),
            v["count"]
        )
    };
    for r in l["runs"].as_array().into_iter().flatten() {
        s.push_str(&format!(
            "{:<10} round trip {}\n{:<10}  of which state → command {}, command → plant {}\n{:<10} compute    {}\n{:<10} jitter     {}\n{:<10} overruns {} ({} cycles skipped, longest {}), command misses {}, lost {}\n",
            r["controller"].as_str().unwrap_or("?"),
            us(&r["round_trip"]),
            "",
            us(&r["round_trip_controller_side"]),
            us(&r["round_trip_plant_side"]),
            "",
            us(&r["controller_compute"]),
            "",
            us(&r["period_jitter"]),
            "",
            r["overruns"],
            r["skipped_cycles"],
            r["overrun_length"]["max_ns"]
                .as_f64()
                .filter(|_| r["overruns"].as_u64().unwrap_or(0) > 0)
                .map_or("-".to_string(), |v| format!("{:.1} ms", v / 1e6)),
            r["command_misses"],
            r["samples_lost"]
        ));
        // A plant behind a link (a bridge): the wire's share and its faults.
        let d = &r["device"];
        if d["round_trip"]["count"].as_u64().unwrap_or(0) > 0 {
            s.push_str(&format!(
                "{:<10} device     {} (torque sent → state back over the link); answers lost {}, CRC failures {}, malformed {}, wrong cycle {}, stale {}, resent {}\n",
                "",
                us(&d["round_trip"]),
                d["answers_lost"],
                d["crc_failures"],
                d["malformed"],
                d["wrong_cycle"],
                d["stale"],
                d["retransmits"],
            ));
        }
    }
    s
}
