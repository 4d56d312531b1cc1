//! `deltacell`: the cell controller's one binary. Each subcommand is a thin shell
//! around the library crates.

mod bench;
mod chaos;
mod fit;
mod fleet;
mod gains;
mod operate;
mod plot;
mod replay;
mod report;
mod roles;
mod run;
mod sim;
mod udp;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use deltacell_config::ConfigError;

/// Cell controller for a 3-DOF Delta robot with model-based iterative learning control.
#[derive(Debug, Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the scenario in one process (plant, controllers and trajectory in one
    /// loop, no IPC) and write summary.json, iterations.csv and trace.csv.
    Sim(sim::SimArgs),
    /// Check the convergence conditions (10), (12)-(15) of the paper's theorem for
    /// the configured model-based ILC gains.
    Gains(gains::GainsArgs),
    /// Run the cell as separate processes (logger, plant, trajectory, controller)
    /// over iceoryx2, under this supervisor.
    Run(run::RunArgs),
    /// The plant process: the cell's clock and the (simulated) robot.
    Plant(roles::PlantRoleArgs),
    /// A plant that drives a robot over UDP (the reference hardware bridge): one
    /// CRC-checked frame each way per cycle to the drive at --drive.
    BridgeUdp(udp::BridgeArgs),
    /// The simulated Delta behind a UDP wire, as a drive: answers a bridge's
    /// frames, with its own watchdog; knows nothing of the cell.
    DriveEmulator(udp::EmulatorArgs),
    /// The controller process.
    Controller(roles::ControllerArgs),
    /// The trajectory process.
    Trajectory(roles::RoleArgs),
    /// The logger process.
    Logger(roles::LoggerArgs),
    /// Latency benchmark: the cell's cycle against raw iceoryx2, Unix sockets and
    /// the timer floor, per wait strategy, placement and load.
    Bench(bench::BenchArgs),
    /// A helper process of the benchmark (started by `deltacell bench`).
    #[command(hide = true)]
    BenchPeer(bench::PeerCliArgs),
    /// Fault-injection campaign: trial after trial, kill, stop or stall a role of
    /// a running cell and check that it fails as it must and leaves nothing behind.
    Chaos(chaos::ChaosArgs),
    /// A long realtime run under a busy-loop process pinned to every core: samples
    /// lost, overruns, command misses, jitter and round trip.
    Soak(chaos::SoakArgs),
    /// A CPU hog of the soak (started by `deltacell soak`).
    #[command(hide = true)]
    SoakHog(chaos::HogArgs),
    /// Draw the paper's figures from a run folder (SVG or PNG): errors per
    /// iteration, tracking error, torques, path, and the loop timing of a realtime
    /// run; or, from a `bench --json` report, the transports side by side.
    Plot(plot::PlotArgs),
    /// Which reading of the paper's gaps reproduces its numbers: a seeded search
    /// over config keys (knobs) against its Case 1 numbers, with Table 2 from
    /// k = 30 and the Case 2 claims held out; writes fit.json, fit.md,
    /// best.toml and profiles.svg.
    Fit(fit::FitArgs),
    /// Print a run folder's tables (the paper's Table 2 layout, the controllers side
    /// by side, the timing) and write its index.html; or sweep the robust term μ.
    Report(report::ReportArgs),
    /// Watch a line of cells over Zenoh, ask one for its summary, or stop one
    /// that allows it (runs `deltacell-fleet`, built with `cargo build --release
    /// -p deltacell-fleet`).
    #[command(disable_help_flag = true)]
    Fleet(fleet::FleetArgs),
    /// Feed a run folder's recorded states and setpoints (run.mcap) through the
    /// controllers' own code and compare their commands with the recorded ones:
    /// identical to the bit, or (with --set or another build) the difference per
    /// controller and iteration.
    Replay(replay::ReplayArgs),
    /// Change keys of a running cell (gains, μ, the robust term, the
    /// disturbance, the payload, the traced iterations) from its next
    /// iteration on; a model-based ILC's gains are checked against the theorem.
    Set(operate::SetArgs),
    /// Hand a running cell to another of its config's controllers at the next
    /// iteration.
    Switch(operate::SwitchArgs),
    /// End a running cell's iteration and hold the robot at the path's start.
    Hold(operate::HoldArgs),
    /// Go on after a hold, at the next iteration.
    Resume(operate::HoldArgs),
}

/// How a subcommand failed, and so the exit code.
#[derive(Debug)]
pub(crate) enum Failure {
    /// Bad input (config or flags): exit 2, nothing started.
    Input(String),
    /// The run itself failed: exit 1.
    Run(anyhow::Error),
}

impl Failure {
    /// Bad input from a library error: its message and its causes on one line, as
    /// a failed run's are printed (`{:#}`): a library error keeps its cause as its
    /// `source`, not in its own message.
    pub(crate) fn input(e: impl Into<anyhow::Error>) -> Self {
        Self::Input(format!("{:#}", e.into()))
    }
}

impl From<ConfigError> for Failure {
    fn from(e: ConfigError) -> Self {
        Self::Input(e.to_string())
    }
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Self::Run(e)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(args) => sim::run(&args),
        Command::Gains(args) => gains::run(&args),
        Command::Run(args) => run::run(&args),
        Command::Plant(args) => roles::plant(&args),
        Command::BridgeUdp(args) => udp::bridge(&args),
        Command::DriveEmulator(args) => udp::emulator(&args),
        Command::Controller(args) => roles::controller(&args),
        Command::Trajectory(args) => roles::trajectory(&args),
        Command::Logger(args) => roles::logger(&args),
        Command::Bench(args) => bench::run(&args),
        Command::BenchPeer(args) => bench::peer(&args),
        Command::Chaos(args) => chaos::chaos(&args),
        Command::Soak(args) => chaos::soak(&args),
        Command::SoakHog(args) => chaos::hog(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Fit(args) => fit::run(&args),
        Command::Fleet(args) => fleet::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Set(args) => operate::set(&args),
        Command::Switch(args) => operate::switch(&args),
        Command::Hold(args) => operate::hold(&args),
        Command::Resume(args) => operate::resume(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(msg)) => {
            eprintln!("deltacell: error: {msg}");
            ExitCode::from(2)
        }
        Err(Failure::Run(e)) => {
            eprintln!("deltacell: error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// The default output folder of a cell: `runs/<cell>/`.
pub(crate) fn default_out_dir(cell: &str) -> PathBuf {
    PathBuf::from("runs").join(cell)
}

/// Writes to stdout; a reader that went away (`| head`) is not an error.
pub(crate) fn print_out(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush())
        && e.kind() != std::io::ErrorKind::BrokenPipe
    {
        eprintln!("deltacell: cannot write to stdout: {e}");
    }
}
