//! Zenoh (rmw_zenoh's transport, and the fleet's) beside the cell's transport: a
//! ping-pong of the cell's state size between two `deltacell-fleet` processes
//! (`bench-pong` echoes, `bench-ping` times), peers over loopback TCP and, where
//! the fleet's build has it, over Zenoh's shared memory. Both sides live in the
//! fleet's executable, so that the cell's own binary links no Zenoh; this module
//! only starts them and reads the ping's summary.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use deltacell_telemetry::Quantiles;

use crate::error::{BenchError, chain};
use crate::helpers::last_line;
use crate::pings::{PAYLOAD, WARMUP};
use crate::probes::summary_of;
use crate::report::Row;

/// The fleet's executable, built beside `deltacell`.
const FLEET: &str = "deltacell-fleet";

/// How to get it.
const INSTALL: &str = "build it with `cargo build --release -p deltacell-fleet` (the cell's own build links no Zenoh)";

/// The Zenoh link of a row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Link {
    /// Loopback TCP.
    Tcp,
    /// Zenoh's shared-memory transport (the payload in a shared segment, TCP for
    /// the rest).
    Shm,
}

impl Link {
    /// Both, in report order.
    pub(crate) const ALL: [Link; 2] = [Link::Tcp, Link::Shm];

    /// The row's transport name.
    pub(crate) fn transport(self) -> &'static str {
        match self {
            Self::Tcp => "Zenoh tcp",
            Self::Shm => "Zenoh shm",
        }
    }
}

/// A Zenoh case.
pub(crate) struct ZenohCase<'a> {
    /// `deltacell`, beside which the fleet's executable is.
    pub exe: &'a Path,
    /// Its link.
    pub link: Link,
    /// Where ping and pong run.
    pub cpus: (usize, usize),
    /// Timed round trips.
    pub n: u64,
    /// The key prefix (unique per case).
    pub key: String,
}

/// One Zenoh ping-pong row.
pub(crate) fn zenoh_row(c: &ZenohCase<'_>, placement: &str, load: &str) -> Row {
    let mut row = Row::new(c.link.transport(), "event", placement, load);
    match zenoh_ping(c) {
        Ok(q) => {
            row.set(&q);
            row.note = Some(format!(
                "deltacell-fleet bench-ping/bench-pong, peers, express, reliable, {PAYLOAD} B; {WARMUP} untimed round trips first"
            ));
        }
        Err(e) => row.error = Some(chain(&e)),
    }
    row
}

/// The fleet's executable beside `exe`.
fn fleet_exe(exe: &Path) -> Result<PathBuf, BenchError> {
    let fleet = exe.with_file_name(FLEET);
    if fleet.is_file() {
        Ok(fleet)
    } else {
        Err(BenchError::ToolMissing {
            tool: FLEET,
            looked: format!("beside {}", exe.display()),
            install: INSTALL,
        })
    }
}

/// A free loopback TCP port (free when asked: the pong binds it right after).
fn free_port() -> Result<u16, BenchError> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(BenchError::FreePort)
}

/// The pong, ended and reaped when dropped: its stdin closed (it then exits in
/// order, removing its shared-memory segments), killed if it has not within 2 s.
struct Pong(Child);

impl Drop for Pong {
    fn drop(&mut self) {
        drop(self.0.stdin.take());
        let deadline = Instant::now() + Duration::from_secs(2);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.0.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn zenoh_ping(c: &ZenohCase<'_>) -> Result<Quantiles, BenchError> {
    let fleet = fleet_exe(c.exe)?;
    let endpoint = format!("tcp/127.0.0.1:{}", free_port()?);
    let start = |source| BenchError::ToolStart {
        tool: FLEET.into(),
        source,
    };
    let mut cmd = Command::new(&fleet);
    cmd.args(["bench-pong", "--listen", &endpoint, "--key", &c.key])
        .args(["--cpu", &c.cpus.1.to_string()]);
    if c.link == Link::Shm {
        cmd.arg("--shm");
    }
    let mut pong = Pong(
        cmd.stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(start)?,
    );
    wait_ready(&mut pong.0)?;
    let mut cmd = Command::new(&fleet);
    cmd.args(["bench-ping", "--connect", &endpoint, "--key", &c.key])
        .args(["--count", &c.n.to_string(), "--size", &PAYLOAD.to_string()])
        .args(["--warmup", &WARMUP.to_string()])
        .args(["--cpu", &c.cpus.0.to_string()]);
    if c.link == Link::Shm {
        cmd.arg("--shm");
    }
    let out = cmd.stdin(Stdio::null()).output().map_err(start)?;
    drop(pong);
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().rev().find(|l| l.trim_start().starts_with('{'));
    match (out.status.success(), line) {
        (true, Some(line)) => {
            let v: serde_json::Value =
                serde_json::from_str(line).map_err(|source| BenchError::NoHistogram {
                    value: line.to_string(),
                    source,
                })?;
            summary_of(&v)
        }
        _ => Err(BenchError::Tool {
            tool: format!("{FLEET} bench-ping"),
            what: format!("exited with {}", out.status),
            said: last_line(&out.stderr),
        }),
    }
}

/// Waits (10 s at most) for the pong's `ready` line.
fn wait_ready(pong: &mut Child) -> Result<(), BenchError> {
    let stdout = pong.stdout.take().expect("piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        let ready = lines.any(|l| l.is_ok_and(|l| l.trim() == "ready"));
        let _ = tx.send(ready);
        // Keep reading, so that the pong never blocks on a full pipe.
        for _ in lines {}
    });
    let deadline = Instant::now() + Duration::from_secs(10);
    let said = |pong: &mut Child| {
        let _ = pong.kill();
        let _ = pong.wait();
        let mut err = Vec::new();
        if let Some(mut e) = pong.stderr.take() {
            let _ = std::io::Read::read_to_end(&mut e, &mut err);
        }
        last_line(&err)
    };
    match rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
        Ok(true) => Ok(()),
        Ok(false) => Err(BenchError::Tool {
            tool: format!("{FLEET} bench-pong"),
            what: "ended before it was ready".into(),
            said: said(pong),
        }),
        Err(_) => Err(BenchError::Tool {
            tool: format!("{FLEET} bench-pong"),
            what: "not ready within 10 s".into(),
            said: said(pong),
        }),
    }
}
