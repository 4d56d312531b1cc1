//! The other process of a ping-pong (`deltacell bench-peer ...`), the CPU burner and
//! the timer-floor probe, each pinned where the benchmark asks.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::time::Duration;

use deltacell_msgs::{Cell, PlantState};
use deltacell_node::{Latency, RtRequest, monotonic_ns, sleep_until_ns};
use iceoryx2::prelude::*;

use crate::run::{Wait, wait_until};

/// Which helper process to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerKind {
    /// Echo iceoryx2 pings.
    Iceoryx2,
    /// Echo Unix-socket pings.
    Socket,
    /// Burn a CPU until killed.
    Burn,
    /// Measure the 1 kHz timer floor and print its summary as JSON.
    Timer,
}

/// What the helper is told.
#[derive(Debug, Clone)]
pub struct PeerArgs {
    /// What to be.
    pub kind: PeerKind,
    /// Service or socket name.
    pub name: String,
    /// How to wait.
    pub wait: Wait,
    /// CPU to pin to.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority (timer probe).
    pub fifo: Option<i32>,
    /// Round trips (or timer samples).
    pub count: u64,
}

/// Payload of every ping-pong: the cell's own state sample.
pub(crate) const PAYLOAD: usize = size_of::<PlantState>();

/// Runs the helper.
///
/// # Errors
/// Any setup or I/O error.
pub fn run_peer(a: &PeerArgs) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let granted = RtRequest {
        cpu: a.cpu,
        fifo_priority: a.fifo,
        mlockall: a.fifo.is_some(),
    }
    .apply();
    match a.kind {
        PeerKind::Burn => loop {
            std::hint::spin_loop();
        },
        PeerKind::Timer => {
            let mut hist = Latency::new();
            let period = 1_000_000u64;
            let t0 = monotonic_ns() + 10_000_000;
            for n in 0..a.count {
                let deadline = t0 + n * period;
                sleep_until_ns(deadline);
                hist.record(monotonic_ns().saturating_sub(deadline));
            }
            let out = serde_json::json!({ "summary": hist.summary(), "granted": granted });
            println!("{out}");
            Ok(())
        }
        PeerKind::Iceoryx2 => iox_pong(a),
        PeerKind::Socket => {
            let mut s = SocketWaiter::new(UnixStream::connect(&a.name)?, a.wait)?;
            let mut buf = [0u8; PAYLOAD];
            for _ in 0..a.count {
                s.read_exact(&mut buf)?;
                s.stream.write_all(&buf)?;
            }
            Ok(())
        }
    }
}

fn iox_pong(a: &PeerArgs) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let cell = Cell::new(&a.name, 16);
    let node = cell.node("bench-pong")?;
    let (ping, pong, ping_ev, pong_ev) = crate::run::iox_services(&node, &a.name)?;
    let sub = ping.subscriber_builder().create()?;
    let publisher = pong.publisher_builder().create()?;
    let listener = ping_ev.listener_builder().create()?;
    let notifier = pong_ev.notifier_builder().create()?;
    while ping.dynamic_config().number_of_publishers() < 1 {
        std::thread::sleep(Duration::from_millis(1));
    }
    for _ in 0..a.count {
        let got = wait_until(a.wait, &listener, u64::MAX, || {
            sub.receive().ok().flatten().map(|s| *s.payload())
        });
        let Some(v) = got else {
            return Err("ping side went away".into());
        };
        publisher.send_copy(v)?;
        let _ = notifier.notify();
    }
    // Let the last pong be read before the node goes.
    std::thread::sleep(Duration::from_millis(20));
    Ok(())
}

/// A Unix stream read with a wait strategy: `event` blocks in `read`, `spin` polls
/// a non-blocking socket, `spin_then_event` polls for the budget, then blocks. The
/// socket's mode only changes when the strategy says so (no fcntl per read).
pub(crate) struct SocketWaiter {
    /// The connection.
    pub stream: UnixStream,
    wait: Wait,
    nonblocking: bool,
}

impl SocketWaiter {
    pub(crate) fn new(stream: UnixStream, wait: Wait) -> std::io::Result<Self> {
        let nonblocking = wait != Wait::Event;
        stream.set_nonblocking(nonblocking)?;
        Ok(Self {
            stream,
            wait,
            nonblocking,
        })
    }

    fn mode(&mut self, nonblocking: bool) -> std::io::Result<()> {
        if self.nonblocking != nonblocking {
            self.stream.set_nonblocking(nonblocking)?;
            self.nonblocking = nonblocking;
        }
        Ok(())
    }

    /// Reads exactly `buf.len()` bytes.
    pub(crate) fn read_exact(&mut self, buf: &mut [u8]) -> std::io::Result<()> {
        let mut got = 0;
        let started = monotonic_ns();
        if let Wait::SpinThenEvent(_) = self.wait {
            self.mode(true)?;
        }
        while got < buf.len() {
            if let Wait::SpinThenEvent(budget) = self.wait
                && monotonic_ns() - started >= budget
            {
                self.mode(false)?;
            }
            match self.stream.read(&mut buf[got..]) {
                Ok(0) => return Err(std::io::ErrorKind::UnexpectedEof.into()),
                Ok(n) => got += n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => std::hint::spin_loop(),
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}
