//! `deltacell bridge-udp` and `deltacell drive-emulator`: the reference hardware
//! bridge and the drive behind its wire, thin shells around `deltacell_udp_drive`.

use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use clap::Args;
use deltacell_bridge::PlantArgs;
use deltacell_config::Scenario;
use deltacell_runtime::RtRequest;
use deltacell_udp_drive::{EmulatorOptions, LinkLimits, UdpDrive, emulator};

use crate::Failure;

/// Flags of `deltacell bridge-udp`.
#[derive(Debug, Args)]
pub(crate) struct BridgeArgs {
    #[command(flatten)]
    plant: PlantArgs,
    /// The drive's address (IP:PORT), e.g. 127.0.0.1:47401.
    #[arg(long, value_name = "ADDR")]
    drive: SocketAddr,
    /// Realtime: no valid answer for this long (ms) while torque is being sent →
    /// "drive lost", safe stop.
    #[arg(long, default_value_t = 20.0, value_parser = positive_ms)]
    lost_after_ms: f64,
    /// How long to look for a drive that answers at start (ms).
    #[arg(long, default_value_t = 5000.0, value_parser = positive_ms)]
    connect_timeout_ms: f64,
}

/// Flags of `deltacell drive-emulator`.
#[derive(Debug, Args)]
pub(crate) struct EmulatorArgs {
    /// Scenario file (TOML): the robot, its model error, disturbance and payload,
    /// and where its path starts (the drive's home).
    #[arg(long)]
    config: std::path::PathBuf,
    /// Set KEY to VALUE over the config (repeatable): a dotted key of the file,
    /// e.g. trajectory.leg_duration_s=0.6 or controller.pid.kp=12, validated as
    /// the file is (docs/configuration.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<deltacell_config::Setting>,
    /// Address to listen on (IP:PORT), e.g. 127.0.0.1:47401.
    #[arg(long, value_name = "ADDR")]
    listen: SocketAddr,
    /// No valid frame for this long (ms) while enabled in realtime → torque off,
    /// and the status word says so until a reset.
    #[arg(long, default_value_t = 100.0, value_parser = positive_ms)]
    watchdog_ms: f64,
    /// Fault injection: drop every N-th answer to a cycle's command.
    #[arg(long, value_name = "N", default_value_t = 0)]
    drop_every: u64,
    /// Fault injection: spoil one bit of every N-th answer after its CRC.
    #[arg(long, value_name = "N", default_value_t = 0)]
    corrupt_every: u64,
    /// Pin the emulator to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Run it SCHED_FIFO at this priority (1–99).
    #[arg(long, value_parser = clap::value_parser!(i32).range(1..=99))]
    priority: Option<i32>,
}

fn positive_ms(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err("must be a positive number of milliseconds".into())
    }
}

fn ns(ms: f64) -> u64 {
    (ms * 1e6).round() as u64
}

pub(crate) fn bridge(a: &BridgeArgs) -> Result<(), Failure> {
    crate::roles::serve_plant(&a.plant, |scenario| {
        let limits = LinkLimits {
            lost_after_ns: ns(a.lost_after_ms),
            // Lockstep: the cell paces the drive; the supervisor must still hear
            // of a lost drive from the plant before it calls the plant hung.
            lockstep_lost_after_ns: scenario.timing.progress_timeout_ns / 2,
            connect_timeout_ns: ns(a.connect_timeout_ms),
            ..LinkLimits::default()
        };
        // The device's error and its causes reach the user as one line (OpenError).
        Ok(UdpDrive::open(
            a.drive,
            scenario.references.as_slice()[0].q,
            limits,
        )?)
    })
}

pub(crate) fn emulator(a: &EmulatorArgs) -> Result<(), Failure> {
    let scenario = Scenario::load_with(&a.config, &a.set)?;
    let socket = emulator::bind(a.listen).map_err(Failure::input)?;
    let granted = RtRequest {
        cpu: a.cpu,
        fifo_priority: a.priority,
        mlockall: false,
    }
    .apply();
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .map_err(|e| Failure::Run(anyhow::anyhow!("signal handler: {e}")))?;
    }
    eprintln!(
        "drive-emulator: listening on {} (the robot of {:?}; {})",
        a.listen,
        scenario.name,
        granted.describe()
    );
    let opts = EmulatorOptions {
        watchdog_ns: ns(a.watchdog_ms),
        drop_every: a.drop_every,
        corrupt_every: a.corrupt_every,
    };
    let report = emulator::serve(&socket, &scenario, opts, &stop)
        .map_err(|e| Failure::Run(anyhow::anyhow!("drive-emulator: socket: {e}")))?;
    eprintln!("drive-emulator: stopped: {report}");
    Ok(())
}
