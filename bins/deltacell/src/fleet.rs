//! The cell's side of the fleet: `deltacell run` starts the fleet agent
//! (`deltacell-fleet publish`, a process of its own, so that the cell's build and
//! its processes link no Zenoh) and hands it each event through a pipe it never
//! waits on; `deltacell fleet …` runs `deltacell-fleet`.

use std::io::Write as _;
use std::os::fd::AsFd as _;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::time::{Duration, Instant};

use clap::Args;

use crate::Failure;

/// The fleet's executable, built beside this one.
pub(crate) const EXE: &str = "deltacell-fleet";

/// How long a finished run waits for its agent's last puts before it stops it.
const AGENT_EXIT: Duration = Duration::from_secs(2);

/// Where the fleet's executable is: beside this one.
fn exe() -> Result<PathBuf, Failure> {
    let me = std::env::current_exe()
        .map_err(|e| Failure::Run(anyhow::anyhow!("cannot find own executable: {e}")))?;
    let fleet = me.with_file_name(EXE);
    if fleet.is_file() {
        Ok(fleet)
    } else {
        Err(Failure::Input(format!(
            "the fleet needs {EXE}, which is not built beside {}: build it with `cargo build --release -p deltacell-fleet` (a cell's own build links no Zenoh)",
            me.display()
        )))
    }
}

/// The running agent and the pipe to it.
pub(crate) struct Agent {
    child: Child,
    stdin: Option<ChildStdin>,
    /// Events not handed over because the pipe was full (the agent is behind).
    pub(crate) dropped: u64,
}

impl Agent {
    /// Starts the agent for a cell run by `config`, writing to `out`, in `mode`;
    /// `connect` are `run --fleet`'s endpoints.
    pub(crate) fn start(
        config: &Path,
        out: &Path,
        mode: &str,
        connect: &[String],
        settings: &[deltacell_config::Setting],
    ) -> Result<Self, Failure> {
        let mut cmd = Command::new(exe()?);
        cmd.arg("publish")
            .arg("--config")
            .arg(config)
            .arg("--out")
            .arg(out)
            .args(["--mode", mode])
            .args(["--supervisor", &std::process::id().to_string()]);
        for e in connect {
            cmd.args(["--connect", e]);
        }
        for s in settings {
            cmd.arg("--set").arg(s.to_string());
        }
        // Its own process group: a terminal's Ctrl-C is for the supervisor, which
        // stops the cell and then closes the agent's input.
        cmd.stdin(Stdio::piped()).process_group(0);
        let mut child = cmd
            .spawn()
            .map_err(|e| Failure::Run(anyhow::anyhow!("starting {EXE}: {e}")))?;
        let stdin = child.stdin.take().expect("piped");
        nix::fcntl::fcntl(
            stdin.as_fd(),
            nix::fcntl::FcntlArg::F_SETFL(nix::fcntl::OFlag::O_NONBLOCK),
        )
        .map_err(|e| Failure::Run(anyhow::anyhow!("{EXE}'s pipe: {e}")))?;
        Ok(Self {
            child,
            stdin: Some(stdin),
            dropped: 0,
        })
    }

    /// Hands one event line to the agent, or drops it if the pipe is full. A line
    /// of at most `PIPE_BUF` bytes is written whole or not at all.
    pub(crate) fn send(&mut self, line: &str) {
        let Some(stdin) = self.stdin.as_mut() else {
            return;
        };
        let mut bytes = Vec::with_capacity(line.len() + 1);
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\n');
        if bytes.len() > libc::PIPE_BUF {
            self.dropped += 1;
            return;
        }
        match stdin.write(&bytes) {
            Ok(n) if n == bytes.len() => {}
            Ok(_) | Err(_) => self.dropped += 1,
        }
    }

    /// Closes the agent's input (it puts its last status and leaves), waits up to
    /// two seconds for it, then kills it. Returns the events dropped.
    pub(crate) fn finish(mut self) -> u64 {
        drop(self.stdin.take());
        let until = Instant::now() + AGENT_EXIT;
        while Instant::now() < until {
            if let Ok(Some(_)) = self.child.try_wait() {
                return self.dropped;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        eprintln!("deltacell: {EXE} did not leave within {AGENT_EXIT:?}: killed");
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.dropped
    }
}

/// Flags of `deltacell fleet`: everything goes to `deltacell-fleet`.
#[derive(Debug, Args)]
pub(crate) struct FleetArgs {
    /// `deltacell-fleet`'s arguments (see `deltacell fleet --help`).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
    args: Vec<String>,
}

/// `deltacell fleet …`: runs `deltacell-fleet …` in this process's place.
pub(crate) fn run(args: &FleetArgs) -> Result<(), Failure> {
    let e = Command::new(exe()?).args(&args.args).exec();
    Err(Failure::Run(anyhow::anyhow!("running {EXE}: {e}")))
}
