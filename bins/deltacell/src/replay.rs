//! `deltacell replay RUN_DIR`: a recorded run's states and setpoints through the
//! controller's own code, its commands compared with the recorded ones
//! (crates/replay): identical to the bit, or the difference per controller and
//! iteration.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use deltacell_config::Setting;
use deltacell_replay::Request;

use crate::{Failure, print_out};

/// Flags of `deltacell replay`.
#[derive(Debug, Args)]
pub(crate) struct ReplayArgs {
    /// The run folder (summary.json and run.mcap of a `deltacell run` or `sim`).
    run_dir: PathBuf,
    /// Set KEY to VALUE over the run's config and settings (repeatable): a dotted
    /// key of the file, e.g. controller.mbilc.kp=601, validated as the file is
    /// (docs/configuration.md).
    /// (Parsed here, not by clap: a malformed one is one line, as all bad input.)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Replay only this `[[controller]]` (its name) [default: every recorded run].
    #[arg(long)]
    controller: Option<String>,
    /// Also write the report as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub(crate) fn run(args: &ReplayArgs) -> Result<(), Failure> {
    let started = Instant::now();
    let settings = args
        .set
        .iter()
        .map(|s| s.parse::<Setting>())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| Failure::Input(format!("--set {}: {}", e.text, e.why)))?;
    let report = deltacell_replay::replay(&Request {
        run_dir: args.run_dir.clone(),
        settings,
        controller: args.controller.clone(),
    })
    .map_err(|e| Failure::Input(e.to_string()))?;
    let elapsed = started.elapsed().as_secs_f64();
    if let Some(p) = &args.json {
        let mut json = report.to_json();
        json["elapsed_s"] = elapsed.into();
        let text = serde_json::to_string_pretty(&json).map_err(anyhow::Error::from)?;
        std::fs::write(p, text + "\n")
            .map_err(|e| Failure::Run(anyhow::anyhow!("{}: {e}", p.display())))?;
    }
    print_out(&report.text());
    eprintln!("deltacell replay: {elapsed:.2} s");
    Ok(())
}
