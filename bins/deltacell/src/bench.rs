//! `deltacell bench`: the latency benchmark, and `deltacell bench-peer`, its helper
//! processes.

use std::path::PathBuf;

use clap::{Args, ValueEnum};
use deltacell_bench::{BenchOptions, PeerArgs, PeerKind, run_bench, run_peer};

use crate::{Failure, print_out};

/// Flags of `deltacell bench`.
#[derive(Debug, Args)]
pub(crate) struct BenchArgs {
    /// The short plan: 400 round trips per case, 2 s timer probes, 1.6 s realtime
    /// runs and 3 s ddsperf runs, about 100 s here (the full plan: 6000, 20 s, 16 s
    /// and 6 s, about 11 minutes).
    #[arg(long)]
    quick: bool,
    /// Also write the report as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also write the report as a markdown table to this file.
    #[arg(long)]
    markdown: Option<PathBuf>,
    /// Round trips per case, rounded up to whole 200-sample cell iterations
    /// [default: 400 with --quick, else 6000]; when given, also the length of the
    /// timer probes and realtime runs in ms (at least 800).
    #[arg(long)]
    round_trips: Option<u64>,
    /// The scenario whose cell is measured; the realtime rows use the shipped
    /// `case1-realtime.toml` and `case1-10khz.toml` next to it (built-in equivalents
    /// if absent) and its placement for the `event` rows; the row behind the UDP
    /// bridge uses `case1-udp.toml` next to it (an error in that row if absent).
    /// The default is Case 1 in delta-model.md's reading (0.8 s iterations), on
    /// which docs/benchmarks.md was measured.
    #[arg(long, default_value = "configs/case1-delta-model.toml")]
    config: PathBuf,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub(crate) enum PeerKindArg {
    Iceoryx2,
    Bell,
    Socket,
    Burn,
    Timer,
    Stalls,
}

/// Flags of the benchmark's helper process (not for direct use).
#[derive(Debug, Args)]
pub(crate) struct PeerCliArgs {
    kind: PeerKindArg,
    #[arg(long, default_value = "")]
    name: String,
    #[arg(long, default_value = "event")]
    wait: String,
    #[arg(long)]
    cpu: Option<usize>,
    #[arg(long)]
    fifo: Option<i32>,
    #[arg(long, default_value_t = 0)]
    count: u64,
    /// Timer probe: period (ns).
    #[arg(long, default_value_t = 1_000_000)]
    period_ns: u64,
    /// Timer probe: sleep to this long before each deadline, then spin (ns).
    #[arg(long)]
    margin_ns: Option<u64>,
}

pub(crate) fn run(a: &BenchArgs) -> Result<(), Failure> {
    if a.round_trips == Some(0) {
        return Err(Failure::Input(
            "--round-trips 0: expected at least 1".into(),
        ));
    }
    deltacell_config::Scenario::load(&a.config)?;
    let exe = std::env::current_exe()
        .map_err(|e| Failure::Run(anyhow::anyhow!("cannot find own executable: {e}")))?;
    let scratch = std::env::temp_dir().join(format!("deltacell-bench-{}", std::process::id()));
    let options = BenchOptions {
        quick: a.quick,
        round_trips: a.round_trips,
        exe,
        config: a.config.clone(),
        scratch: scratch.clone(),
    };
    let result = run_bench(&options, &mut |line| eprintln!("deltacell bench: {line}"));
    let _ = std::fs::remove_dir_all(&scratch);
    let report = result.map_err(|e| Failure::Run(e.into()))?;
    let md = report.markdown();
    if let Some(p) = &a.json {
        let json = serde_json::to_string_pretty(&report).map_err(anyhow::Error::from)?;
        std::fs::write(p, json)
            .map_err(|e| Failure::Run(anyhow::anyhow!("{}: {e}", p.display())))?;
    }
    if let Some(p) = &a.markdown {
        std::fs::write(p, &md)
            .map_err(|e| Failure::Run(anyhow::anyhow!("{}: {e}", p.display())))?;
    }
    print_out(&md);
    Ok(())
}

pub(crate) fn peer(a: &PeerCliArgs) -> Result<(), Failure> {
    let wait = deltacell_bench::wait_from_name(&a.wait).ok_or_else(|| {
        Failure::Input(format!(
            "--wait {}: expected spin, event or spin_then_event",
            a.wait
        ))
    })?;
    let kind = match a.kind {
        PeerKindArg::Iceoryx2 => PeerKind::Iceoryx2,
        PeerKindArg::Bell => PeerKind::Bell,
        PeerKindArg::Socket => PeerKind::Socket,
        PeerKindArg::Burn => PeerKind::Burn,
        PeerKindArg::Timer => PeerKind::Timer,
        PeerKindArg::Stalls => PeerKind::Stalls,
    };
    run_peer(&PeerArgs {
        kind,
        name: a.name.clone(),
        wait,
        cpu: a.cpu,
        fifo: a.fifo,
        count: a.count,
        period_ns: a.period_ns,
        margin_ns: a.margin_ns,
    })
    .map_err(|e| Failure::Run(anyhow::Error::from(e).context("bench-peer")))
}
