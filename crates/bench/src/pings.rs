//! The raw round trips between two processes, the floor the cell's cycle is
//! measured against: an iceoryx2 publish-subscribe ping-pong woken by iceoryx2's
//! event or by the cell's bells, and a Unix-socket ping-pong, each with the cell's
//! own state sample as payload. The ping side runs here; the pong side is a helper
//! process (`deltacell bench-peer`, the `peer` module) built on the same
//! services and socket reader.

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::Path;
use std::time::Duration;

use deltacell_msgs::{Cell, PlantState, Role};
use deltacell_runtime::{Latency, monotonic_ns};
use deltacell_telemetry::Quantiles;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::affinity::pin;
use crate::error::BenchError;
use crate::helpers::peer;
use crate::report::BELL;
use crate::wait::{Wait, Wakeup, wait_until};

/// Payload of every ping-pong: the cell's own state sample.
pub(crate) const PAYLOAD: usize = size_of::<PlantState>();

/// Untimed round trips before the timed ones, in every ping-pong of the bench
/// (page faults, caches and the peers' first wake-ups are not the transport).
pub(crate) const WARMUP: u64 = 100;

type PubSub = publish_subscribe::PortFactory<ipc::Service, PlantState, ()>;
type Event = event::PortFactory<ipc::Service>;

/// The iceoryx2 service name of direction `dir` of the raw ping-pong `name`.
fn service_name(name: &str, dir: &str) -> Result<(String, ServiceName), BenchError> {
    let text = format!("deltacell-bench/{name}/{dir}");
    match ServiceName::new(&text) {
        Ok(s) => Ok((text, s)),
        Err(source) => Err(BenchError::ServiceName { name: text, source }),
    }
}

/// The four services of a raw ping-pong named `name`.
///
/// # Errors
/// [`BenchError::ServiceName`], [`BenchError::PubSubService`] or
/// [`BenchError::EventService`].
pub(crate) fn iox_services(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<(PubSub, PubSub, Event, Event), BenchError> {
    let ps = |dir: &str| -> Result<PubSub, BenchError> {
        let (text, service) = service_name(name, dir)?;
        node.service_builder(&service)
            .publish_subscribe::<PlantState>()
            .max_publishers(1)
            .max_subscribers(1)
            .subscriber_max_buffer_size(4)
            .history_size(0)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(|source| BenchError::PubSubService { name: text, source })
    };
    let ev = |dir: &str| -> Result<Event, BenchError> {
        let (text, service) = service_name(name, dir)?;
        node.service_builder(&service)
            .event()
            .open_or_create()
            .map_err(|source| BenchError::EventService { name: text, source })
    };
    Ok((ps("ping")?, ps("pong")?, ev("ping")?, ev("pong")?))
}

/// The cell `cell`'s iceoryx2 node `name`.
pub(crate) fn iox_node(cell: &Cell, name: &str) -> Result<Node<ipc::Service>, BenchError> {
    cell.node(name).map_err(|source| BenchError::Node {
        name: name.to_string(),
        source,
    })
}

/// The raw iceoryx2 ping-pongs: woken by iceoryx2's own event, or by the cell's
/// bells (the cell's transport without the cell).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Raw {
    /// iceoryx2's event service (a Unix datagram socket).
    Event,
    /// The cell's bells (a futex in shared memory).
    Bell,
}

impl Raw {
    /// Its transport name in the report.
    pub(crate) fn transport(self) -> &'static str {
        match self {
            Self::Event => "iceoryx2",
            Self::Bell => BELL,
        }
    }

    /// Its helper's kind (`deltacell bench-peer <kind>`).
    pub(crate) fn peer_kind(self) -> &'static str {
        match self {
            Self::Event => "iceoryx2",
            Self::Bell => "bell",
        }
    }

    /// The waking side of the ping-pong `name` in `cell`: the ping (`pong =
    /// false`) or the pong.
    pub(crate) fn wakeup(
        self,
        cell: &Cell,
        (ping_ev, pong_ev): (&Event, &Event),
        pong: bool,
    ) -> Result<Wakeup, BenchError> {
        // As in the cell: the plant (pong) sleeps on its bell, the controller
        // (ping) on its own.
        let (mine, theirs, sleep_on, notify) = if pong {
            (Role::Plant, Role::Controller, ping_ev, pong_ev)
        } else {
            (Role::Controller, Role::Plant, pong_ev, ping_ev)
        };
        match self {
            Self::Event => Ok(Wakeup::Event {
                notifier: Box::new(notify.notifier_builder().create()?),
                listener: Box::new(sleep_on.listener_builder().create()?),
            }),
            Self::Bell => Wakeup::bell(cell, mine, theirs),
        }
    }
}

fn peer_args(kind: &str, name: &str, wait: Wait, cpu: usize, count: u64) -> Vec<String> {
    vec![
        kind.into(),
        "--name".into(),
        name.into(),
        "--wait".into(),
        wait.name().into(),
        "--cpu".into(),
        cpu.to_string(),
        "--count".into(),
        count.to_string(),
    ]
}

/// Raw iceoryx2 ping-pong, woken as `raw` says: this process pings from
/// `ping_cpu`, a helper on `pong_cpu` echoes.
pub(crate) fn iox_ping(
    exe: &Path,
    name: &str,
    (raw, wait): (Raw, Wait),
    ping_cpu: usize,
    pong_cpu: usize,
    n: u64,
) -> Result<Latency, BenchError> {
    pin(ping_cpu);
    let cell = Cell::new(name, 16);
    let node = iox_node(&cell, "bench-ping")?;
    let (ping, pong, ping_ev, pong_ev) = iox_services(&node, name)?;
    let publisher = ping.publisher_builder().create()?;
    let sub = pong.subscriber_builder().create()?;
    let mut wake = raw.wakeup(&cell, (&ping_ev, &pong_ev), false)?;
    let mut child = peer(
        exe,
        &peer_args(raw.peer_kind(), name, wait, pong_cpu, WARMUP + n),
    )?;
    let start = monotonic_ns();
    while ping.dynamic_config().number_of_subscribers() < 1
        || pong.dynamic_config().number_of_publishers() < 1
    {
        if monotonic_ns() - start > 10_000_000_000 {
            let _ = child.kill();
            return Err(BenchError::NotConnected {
                transport: raw.transport(),
            });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut hist = Latency::new();
    for k in 0..WARMUP + n {
        let t0 = monotonic_ns();
        let mut s = PlantState::default();
        s.stamp.seq = k;
        publisher.send_copy(s)?;
        wake.notify();
        let got = wait_until(wait, &mut wake, t0 + 5_000_000_000, || {
            sub.receive().ok().flatten().map(|s| s.stamp.seq)
        });
        if got != Some(k) {
            let _ = child.kill();
            return Err(BenchError::Lost(k));
        }
        if k >= WARMUP {
            hist.record(monotonic_ns() - t0);
        }
    }
    let _ = child.wait();
    drop((publisher, sub, wake, ping, pong, ping_ev, pong_ev, node));
    let _ = cell.remove_leftovers();
    Ok(hist)
}

/// Unix-domain-socket ping-pong with the same payload.
pub(crate) fn socket_ping(
    exe: &Path,
    path: &Path,
    wait: Wait,
    ping_cpu: usize,
    pong_cpu: usize,
    n: u64,
) -> Result<Quantiles, BenchError> {
    pin(ping_cpu);
    let _ = std::fs::remove_file(path);
    let listener = UnixListener::bind(path).map_err(|source| BenchError::Listen {
        path: path.to_path_buf(),
        source,
    })?;
    let mut child = peer(
        exe,
        &peer_args(
            "socket",
            &path.display().to_string(),
            wait,
            pong_cpu,
            WARMUP + n,
        ),
    )?;
    let (stream, _) = listener.accept().map_err(BenchError::Socket)?;
    let mut s = SocketWaiter::new(stream, wait).map_err(BenchError::Socket)?;
    let mut hist = Latency::new();
    let mut buf = [0u8; PAYLOAD];
    for k in 0..WARMUP + n {
        buf[..8].copy_from_slice(&k.to_le_bytes());
        let t0 = monotonic_ns();
        s.stream.write_all(&buf).map_err(BenchError::Socket)?;
        s.read_exact(&mut buf).map_err(BenchError::Socket)?;
        if k >= WARMUP {
            hist.record(monotonic_ns() - t0);
        }
        if buf[..8] != k.to_le_bytes() {
            let _ = child.kill();
            return Err(BenchError::OutOfOrder(k));
        }
    }
    let _ = child.wait();
    let _ = std::fs::remove_file(path);
    Ok(hist.summary())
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
