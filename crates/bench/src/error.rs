//! What can fail in the benchmark, named for what failed. `run_bench` fails only
//! on its own setup; a case that fails puts this error's text in its row instead
//! (with its causes: [`chain`]).
//!
//! A variant's message says what failed; the cause is its `source`, not repeated
//! in the message (print with `{:#}` or [`chain`]).

use std::io;
use std::path::PathBuf;

use deltacell_config::ConfigError;
use iceoryx2::port::SendError;
use iceoryx2::port::listener::ListenerCreateError;
use iceoryx2::port::notifier::NotifierCreateError;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::port::subscriber::SubscriberCreateError;
use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;
use iceoryx2::service::service_name::ServiceNameError;
use thiserror::Error;

/// Why the benchmark, one of its cases or its helper process failed.
#[derive(Debug, Error)]
pub enum BenchError {
    /// The scratch folder (cell runs, sockets) cannot be made: nothing ran.
    #[error("cannot create the scratch folder {}", dir.display())]
    Scratch {
        /// The folder.
        dir: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// A helper process (`deltacell bench-peer <kind>`) cannot be started.
    #[error("cannot start `{} bench-peer {kind}`", exe.display())]
    Spawn {
        /// The executable.
        exe: PathBuf,
        /// The helper: `burn`, `iceoryx2`, `socket` or `timer`.
        kind: String,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The cell's iceoryx2 node cannot be created (`deltacell_msgs::Cell::node`:
    /// a place this user may not use, or iceoryx2's own error).
    #[error("cannot create the iceoryx2 node {name:?}")]
    Node {
        /// The node's name.
        name: String,
        /// Why.
        #[source]
        source: deltacell_msgs::CellError,
    },
    /// A ping-pong service's name is not a valid iceoryx2 service name.
    #[error("{name:?} is not an iceoryx2 service name")]
    ServiceName {
        /// The name.
        name: String,
        /// Why.
        #[source]
        source: ServiceNameError,
    },
    /// A ping-pong's publish-subscribe service cannot be opened or created.
    #[error("cannot open the iceoryx2 service {name:?}")]
    PubSubService {
        /// The service's name.
        name: String,
        /// Why.
        #[source]
        source: PublishSubscribeOpenOrCreateError,
    },
    /// A ping-pong's event service cannot be opened or created.
    #[error("cannot open the iceoryx2 event service {name:?}")]
    EventService {
        /// The service's name.
        name: String,
        /// Why.
        #[source]
        source: EventOpenOrCreateError,
    },
    /// A ping-pong's publisher cannot be created.
    #[error("cannot create the iceoryx2 publisher")]
    Publisher(#[from] PublisherCreateError),
    /// A ping-pong's subscriber cannot be created.
    #[error("cannot create the iceoryx2 subscriber")]
    Subscriber(#[from] SubscriberCreateError),
    /// A ping-pong's event listener cannot be created.
    #[error("cannot create the iceoryx2 listener")]
    Listener(#[from] ListenerCreateError),
    /// A ping-pong's event notifier cannot be created.
    #[error("cannot create the iceoryx2 notifier")]
    Notifier(#[from] NotifierCreateError),
    /// A ping-pong's bells (the cell's wake-up segment) cannot be opened.
    #[error(transparent)]
    Bells(#[from] deltacell_runtime::BellsError),
    /// A ping or pong sample cannot be sent.
    #[error("cannot send an iceoryx2 sample")]
    Send(#[from] SendError),
    /// The other side of a ping-pong did not connect within 10 s.
    #[error("{transport} peer did not connect")]
    NotConnected {
        /// `iceoryx2`.
        transport: &'static str,
    },
    /// The pong side saw the ping side go away before the last round trip.
    #[error("ping side went away")]
    PingGone,
    /// A round trip's answer did not come within 5 s.
    #[error("round trip {0} lost")]
    Lost(u64),
    /// A round trip's answer was another round trip's.
    #[error("round trip {0} out of order")]
    OutOfOrder(u64),
    /// The ping-pong's Unix socket cannot be bound.
    #[error("cannot listen on the socket {}", path.display())]
    Listen {
        /// The socket's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The pong side cannot connect to the ping side's Unix socket.
    #[error("cannot connect to the socket {}", path.display())]
    Connect {
        /// The socket's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// Accepting, reading or writing the ping-pong's Unix socket failed.
    #[error("the ping-pong socket failed")]
    Socket(#[source] io::Error),
    /// The timer probe's output cannot be read.
    #[error("cannot read the timer probe's output")]
    ProbeOutput(#[source] io::Error),
    /// The timer probe's output is not its JSON summary.
    #[error("timer probe ({stderr})")]
    TimerProbe {
        /// What the probe said on stderr.
        stderr: String,
        /// Why its stdout is not the summary.
        #[source]
        source: serde_json::Error,
    },
    /// A histogram (of `latency.json` or a probe) is missing or malformed: an
    /// error, never zeros.
    #[error("no histogram in {value}")]
    NoHistogram {
        /// What was there instead.
        value: String,
        /// Why it is not a histogram summary.
        #[source]
        source: serde_json::Error,
    },
    /// The row behind the wire has no `case1-udp.toml` next to `--config`.
    #[error("no {file} next to {}", config.display())]
    NoUdpConfig {
        /// The file looked for.
        file: &'static str,
        /// `--config`.
        config: PathBuf,
    },
    /// The UDP config has no drive emulator to move to a free port.
    #[error("{}: no `[auxiliary]` command with `--listen <address>`", file.display())]
    NoDriveListen {
        /// The UDP config.
        file: PathBuf,
    },
    /// The UDP config's plant does not talk to the drive it starts.
    #[error("{}: the drive's address {addr} is not in a `[process]` command", file.display())]
    DriveNotInProcess {
        /// The UDP config.
        file: PathBuf,
        /// The drive's `--listen` address.
        addr: String,
    },
    /// No free loopback UDP port for the drive emulator.
    #[error("cannot find a free UDP port")]
    FreePort(#[source] io::Error),
    /// Another stack's tool (`ddsperf`, `deltacell-fleet`) is not there: its rows
    /// say so and how to get it, and nothing else fails.
    #[error("{tool} not found ({looked}): {install}")]
    ToolMissing {
        /// The tool.
        tool: &'static str,
        /// Where it was looked for.
        looked: String,
        /// How to get it.
        install: &'static str,
    },
    /// Another stack's tool cannot be started.
    #[error("cannot start {tool}")]
    ToolStart {
        /// The tool.
        tool: String,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// Another stack's tool failed or printed no figures.
    #[error("{tool} {what}: {said}")]
    Tool {
        /// The tool.
        tool: String,
        /// What went wrong: its exit status, or what its output lacked.
        what: String,
        /// The last line it printed on stderr (or stdout).
        said: String,
    },
    /// A benchmark cell's scenario is not valid.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The supervisor of a benchmark cell failed.
    #[error(transparent)]
    Cell(#[from] deltacell_supervisor::SuperviseError),
    /// A benchmark cell ended early and left no `latency.json`: the supervisor's
    /// account of the fault.
    #[error("{0}")]
    CellFault(String),
    /// A benchmark cell left no `latency.json`.
    #[error("no latency.json in {}", dir.display())]
    NoLatency {
        /// The cell's run folder.
        dir: PathBuf,
    },
    /// A benchmark cell's `latency.json` cannot be read or is not one.
    #[error(transparent)]
    Latency(#[from] deltacell_run_folder::RunFolderError),
}

/// `e` and its causes on one line (`a: b: c`), as `{:#}` prints an anyhow error:
/// the text a failed case leaves in its row.
pub(crate) fn chain(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(": ");
        text.push_str(&c.to_string());
        cause = c.source();
    }
    text
}
