//! `deltacell-fleet` (also `deltacell fleet …`): the line's view, a cell's
//! summary, a remote stop, and the agent `deltacell run` starts beside a cell.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use deltacell_fleet::affinity;
use deltacell_fleet::agent::{self, AgentArgs};
use deltacell_fleet::keys::{self, Topic};
use deltacell_fleet::link::{Link, Mode};
use deltacell_fleet::pingpong::{self, Ping, Pong};
use deltacell_fleet::stop::{Answer, ask};
use deltacell_fleet::view::{self, Output};
use deltacell_operate::Request;

/// Watch a line of deltacell cells over Zenoh, ask one for its summary, or stop
/// one that allows it.
#[derive(Debug, Parser)]
#[command(
    name = "deltacell fleet",
    version,
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    view: ViewArgs,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Every cell seen: a live table, or a JSON line per event (the default).
    View(ViewArgs),
    /// Print a cell's summary.json (JSON), as it is now.
    Summary {
        /// The cell, as <site>/<cell>.
        cell: String,
        #[command(flatten)]
        ask: AskArgs,
    },
    /// Stop a cell in order, as Ctrl-C would: taken only if the cell's config
    /// enables it, on its control endpoint, from a user of its users_file.
    Stop {
        /// The cell, as <site>/<cell>.
        cell: String,
        #[command(flatten)]
        ask: AskArgs,
    },
    /// Change keys of a running cell from its next iteration on, as `deltacell
    /// set` does: taken only if the cell's config enables it (`[fleet]
    /// remote_operate`), on its control endpoint, from a user of its users_file.
    Set {
        /// The cell, as <site>/<cell>.
        cell: String,
        /// KEY=VALUE, as `deltacell set` takes them.
        #[arg(required = true)]
        settings: Vec<String>,
        /// Set a model-based ILC's gains even where the theorem's check fails.
        #[arg(long)]
        unchecked: bool,
        #[command(flatten)]
        ask: AskArgs,
    },
    /// Hand a running cell to another of its controllers, as `deltacell switch`.
    Switch {
        /// The cell, as <site>/<cell>.
        cell: String,
        /// The `[[controller]]` to take over.
        controller: String,
        #[command(flatten)]
        ask: AskArgs,
    },
    /// Hold a running cell at the path's start, as `deltacell hold`.
    Hold {
        /// The cell, as <site>/<cell>.
        cell: String,
        #[command(flatten)]
        ask: AskArgs,
    },
    /// Go on after a hold, as `deltacell resume`.
    Resume {
        /// The cell, as <site>/<cell>.
        cell: String,
        #[command(flatten)]
        ask: AskArgs,
    },
    /// The agent beside a cell (started by `deltacell run`; reads its events on
    /// stdin).
    #[command(hide = true)]
    Publish {
        #[arg(long)]
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        mode: String,
        #[arg(long)]
        supervisor: u32,
        #[arg(long = "connect")]
        connect: Vec<String>,
        /// The run's `--set` settings over the config.
        #[arg(long = "set")]
        set: Vec<deltacell_config::Setting>,
    },
    /// The pong of `deltacell bench`'s Zenoh rows: listens on an endpoint, echoes
    /// each payload on `<key>/ping` to `<key>/pong` unchanged, and prints `ready`
    /// once it does; runs until its stdin ends (or it is killed).
    #[command(hide = true)]
    BenchPong(PongArgs),
    /// The ping of `deltacell bench`'s Zenoh rows: times round trips through a
    /// `bench-pong`, one at a time, and prints their percentiles as one JSON line
    /// (`{"p50_ns":…,"p99_ns":…,"p999_ns":…,"max_ns":…,"count":…}`).
    #[command(hide = true)]
    BenchPing(PingArgs),
}

/// `deltacell-fleet bench-pong`'s arguments.
#[derive(Debug, Args)]
struct PongArgs {
    /// The endpoint to listen on, tcp/<host>:<port>.
    #[arg(long, value_name = "ENDPOINT")]
    listen: String,
    #[command(flatten)]
    side: BenchSide,
}

/// `deltacell-fleet bench-ping`'s arguments.
#[derive(Debug, Args)]
struct PingArgs {
    /// The pong's endpoint, tcp/<host>:<port>.
    #[arg(long, value_name = "ENDPOINT")]
    connect: String,
    /// Timed round trips.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    count: u64,
    /// Payload size (bytes, at least 8: the head is the round trip's number).
    #[arg(long, value_name = "BYTES")]
    size: usize,
    /// Untimed round trips first.
    #[arg(long, default_value_t = pingpong::DEFAULT_WARMUP)]
    warmup: u64,
    #[command(flatten)]
    side: BenchSide,
}

/// What both sides of the bench's round trips take.
#[derive(Debug, Args)]
struct BenchSide {
    /// The key the two topics are under: `<key>/ping`, `<key>/pong`.
    #[arg(long)]
    key: String,
    /// Pin the whole process (every thread, Zenoh's too) to this CPU.
    #[arg(long, value_name = "N")]
    cpu: Option<usize>,
    /// Through Zenoh's shared memory (on both sides).
    #[arg(long)]
    shm: bool,
}

#[derive(Debug, Args)]
struct ViewArgs {
    /// Zenoh endpoint to connect to (the line's router, or a cell's `listen`),
    /// e.g. tcp/10.0.0.2:7447; repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Listen here and route for the line (be its Zenoh router), e.g.
    /// tcp/0.0.0.0:7447; repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Print each event as a JSON line instead of the table.
    #[arg(long)]
    json: bool,
    /// Stop after this many seconds (default: run until interrupted).
    #[arg(long, value_name = "SECONDS")]
    seconds: Option<f64>,
    /// Only let nodes in that authenticate against this `user:password` file.
    #[arg(long, value_name = "FILE")]
    users_file: Option<PathBuf>,
    #[command(flatten)]
    user: UserArgs,
}

#[derive(Debug, Args)]
struct AskArgs {
    /// Zenoh endpoint to connect to (for `stop`: the cell's control endpoint).
    #[arg(long, value_name = "ENDPOINT", required = true)]
    connect: Vec<String>,
    /// How long to wait for the answer (s).
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
    #[command(flatten)]
    user: UserArgs,
}

#[derive(Debug, Args)]
struct UserArgs {
    /// Authenticate as this user (Zenoh user-password).
    #[arg(long, requires = "password_file")]
    user: Option<String>,
    /// The file holding that user's password (its first line).
    #[arg(long, value_name = "FILE", requires = "user")]
    password_file: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("deltacell fleet: error: {e:#}");
            ExitCode::from(match e.downcast_ref::<deltacell_fleet::FleetError>() {
                Some(deltacell_fleet::FleetError::Input(_)) => 2,
                _ => 1,
            })
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command.unwrap_or(Command::View(cli.view)) {
        Command::View(v) => {
            let mode = if v.listen.is_empty() {
                Mode::Peer
            } else {
                Mode::Router
            };
            let mut link = checked(Link::new(mode, v.connect, v.listen))?;
            link.users_file = v.users_file;
            let link = with_user(link, &v.user)?;
            let output = if v.json { Output::Json } else { Output::Table };
            let duration = v.seconds.map(Duration::from_secs_f64);
            view::watch(&link, output, duration, &mut std::io::stdout().lock())?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Summary { cell, ask: a } => asked(&cell, &a, Topic::Summary),
        Command::Stop { cell, ask: a } => asked(&cell, &a, Topic::Stop),
        Command::Set {
            cell,
            settings,
            unchecked,
            ask: a,
        } => operate(
            &cell,
            &a,
            &Request::Set {
                settings,
                unchecked,
            },
        ),
        Command::Switch {
            cell,
            controller,
            ask: a,
        } => operate(&cell, &a, &Request::Switch { controller }),
        Command::Hold { cell, ask: a } => operate(&cell, &a, &Request::Hold),
        Command::Resume { cell, ask: a } => operate(&cell, &a, &Request::Resume),
        Command::Publish {
            config,
            out,
            mode,
            supervisor,
            connect,
            set,
        } => {
            let args = AgentArgs {
                config,
                out,
                mode,
                supervisor,
                connect,
                settings: set,
            };
            agent::run(&args, std::io::BufReader::new(std::io::stdin()))?;
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchPong(a) => bench_pong(a),
        Command::BenchPing(a) => bench_ping(a),
    }
}

fn bench_pong(a: PongArgs) -> anyhow::Result<ExitCode> {
    checked(Link::new(Mode::Peer, vec![], vec![a.listen.clone()]))?;
    pinned(a.side.cpu)?;
    let p = Pong {
        listen: a.listen,
        key: a.side.key,
        shm: a.side.shm,
    };
    pingpong::pong(&p, std::io::stdin().lock(), &mut std::io::stdout().lock())?;
    Ok(ExitCode::SUCCESS)
}

fn bench_ping(a: PingArgs) -> anyhow::Result<ExitCode> {
    checked(Link::new(Mode::Peer, vec![a.connect.clone()], vec![]))?;
    pinned(a.side.cpu)?;
    let p = Ping {
        connect: a.connect,
        key: a.side.key,
        count: a.count,
        size: a.size,
        warmup: a.warmup,
        shm: a.side.shm,
    };
    let q = pingpong::ping(&p)?;
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", serde_json::to_string(&q)?)?;
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// Pins the process before any session starts its threads.
fn pinned(cpu: Option<usize>) -> anyhow::Result<()> {
    if let Some(cpu) = cpu {
        affinity::pin_process(cpu)?;
    }
    Ok(())
}

/// Endpoints in the one form this build speaks.
fn checked(link: Link) -> anyhow::Result<Link> {
    for e in link.connect.iter().chain(&link.listen) {
        if !deltacell_config::is_tcp_endpoint(e) {
            return Err(deltacell_fleet::FleetError::Input(format!(
                "{e:?}: expected a Zenoh TCP endpoint, tcp/<host>:<port>"
            ))
            .into());
        }
    }
    Ok(link)
}

fn with_user(link: Link, u: &UserArgs) -> anyhow::Result<Link> {
    Ok(match (&u.user, &u.password_file) {
        (Some(user), Some(file)) => link.with_user(user, file)?,
        _ => link,
    })
}

/// A change asked of a cell's control endpoint: its answer (exit 0), its
/// refusal (exit 2, nothing changed), or no answer (exit 1).
fn operate(cell: &str, a: &AskArgs, request: &Request) -> anyhow::Result<ExitCode> {
    let payload = serde_json::to_string(request)?;
    Ok(answered(
        cell,
        a,
        ask_cell(cell, a, Topic::Operate, Some(payload))?,
        2,
    ))
}

/// A cell's summary or stop: its answer (exit 0), else exit 1.
fn asked(cell: &str, a: &AskArgs, topic: Topic) -> anyhow::Result<ExitCode> {
    Ok(answered(cell, a, ask_cell(cell, a, topic, None)?, 1))
}

fn ask_cell(
    cell: &str,
    a: &AskArgs,
    topic: Topic,
    payload: Option<String>,
) -> anyhow::Result<Answer> {
    let (site, name) = keys::site_cell(cell)?;
    let link = with_user(
        checked(Link::new(Mode::Client, a.connect.clone(), vec![]))?,
        &a.user,
    )?;
    Ok(ask(
        &link,
        &site,
        &name,
        topic,
        payload,
        Duration::from_secs_f64(a.timeout),
    )?)
}

/// Prints `answer`; the exit code: 0, `refused` for a refusal, 1 for silence.
fn answered(cell: &str, a: &AskArgs, answer: Answer, refused: u8) -> ExitCode {
    match answer {
        Answer::Ok(text) => {
            println!("{text}");
            ExitCode::SUCCESS
        }
        Answer::Refused(why) => {
            eprintln!("deltacell fleet: {cell}: {why}");
            ExitCode::from(refused)
        }
        Answer::Silent => {
            eprintln!(
                "deltacell fleet: {cell}: no answer within {} s at {}",
                a.timeout,
                a.connect.join(", ")
            );
            ExitCode::from(1)
        }
    }
}
