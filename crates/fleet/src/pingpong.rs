//! The Zenoh rows of `deltacell bench`: a pong that echoes each payload put on
//! `<key>/ping` to `<key>/pong` unchanged, and a ping that times round trips
//! through it, one at a time, into a histogram. Both live in this executable
//! because the `deltacell` binary links no Zenoh; the bench starts the two and
//! reads the ping's one JSON line.
//!
//! Both are peers with explicit endpoints (no scouting, as [`Link`] sets up), and
//! publish as Zenoh's own `z_ping`/`z_pong` do: express (no batching), congestion
//! control Block, reliable (the default). With shared memory, each ping payload is
//! a buffer of a POSIX shared-memory provider ([`Payloads`]), the pong echoes the
//! buffer it received, and the ping refuses an echo that did not come back in
//! shared memory: a row labelled SHM is one that took it.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use deltacell_telemetry::Quantiles;
use zenoh::Wait as _;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

use crate::FleetError;
use crate::link::{self, Link, Mode};
use crate::payloads::{Payloads, SEQ_BYTES};

/// Warm-up round trips before the timed ones, unless told otherwise.
pub const DEFAULT_WARMUP: u64 = 100;
/// How long the ping waits for the pong to answer at all.
pub const REACH_TIMEOUT: Duration = Duration::from_secs(10);
/// How long one round trip may take before the ping gives up.
pub const ECHO_TIMEOUT: Duration = Duration::from_secs(5);
/// How long one probe for the pong waits for its echo before the next is sent.
const PROBE_WAIT: Duration = Duration::from_millis(200);
/// Probes carry sequence numbers from here on (the round trips count from 0).
const FIRST_PROBE: u64 = 1 << 63;

/// The pong's settings.
#[derive(Debug, Clone)]
pub struct Pong {
    /// The endpoint it listens on (`tcp/<host>:<port>`).
    pub listen: String,
    /// The key its topics are under: it echoes `<key>/ping` to `<key>/pong`.
    pub key: String,
    /// Shared memory enabled in its session (the echo of a shared-memory buffer
    /// is that buffer).
    pub shm: bool,
}

/// The ping's settings.
#[derive(Debug, Clone)]
pub struct Ping {
    /// The pong's endpoint.
    pub connect: String,
    /// The pong's key.
    pub key: String,
    /// Timed round trips.
    pub count: u64,
    /// Payload size (bytes, at least the 8 of the sequence number).
    pub size: usize,
    /// Untimed round trips before them.
    pub warmup: u64,
    /// Payloads from a shared-memory provider, and echoes that must come back in
    /// shared memory.
    pub shm: bool,
}

/// Runs the pong: once its subscriber and publisher are declared and its
/// endpoint listens, writes the line `ready` to `ready` (flushed), then echoes
/// (on Zenoh's own threads) until `stdin` reaches its end.
///
/// # Errors
/// A key that is no Zenoh key, a session that cannot be opened (the endpoint in
/// use), `ready` not written.
pub fn pong(p: &Pong, mut stdin: impl Read, ready: &mut impl Write) -> Result<(), FleetError> {
    let (ping_key, pong_key) = topics(&p.key)?;
    let session = session(Link::new(Mode::Peer, vec![], vec![p.listen.clone()]), p.shm)?;
    let echo = declare_publisher(&session, &pong_key)?;
    let subscriber = session
        .declare_subscriber(ping_key.as_str())
        .callback(move |sample: Sample| {
            if let Err(e) = echo.put(sample.payload().clone()).wait() {
                eprintln!("deltacell fleet: bench-pong: echo lost: {e}");
            }
        })
        .wait()
        .map_err(|e| FleetError::zenoh(format!("subscriber on {ping_key}"), e))?;
    writeln!(ready, "ready")
        .and_then(|()| ready.flush())
        .map_err(|e| FleetError::Input(format!("writing ready: {e}")))?;
    // Until the bench closes our stdin (or kills us); a read error ends it too.
    let _ = std::io::copy(&mut stdin, &mut std::io::sink());
    let _ = subscriber.undeclare().wait();
    let _ = session.close().wait();
    Ok(())
}

/// Runs the ping: waits (up to [`REACH_TIMEOUT`]) until a probe comes back, then
/// `warmup` untimed and `count` timed round trips, one at a time, and gives the
/// timed ones' percentiles (ns, 3 significant digits).
///
/// # Errors
/// Bad settings; no pong within [`REACH_TIMEOUT`]; an echo of another round
/// trip, of another length, none within [`ECHO_TIMEOUT`], or (with `shm`) one
/// not in shared memory.
pub fn ping(p: &Ping) -> Result<Quantiles, FleetError> {
    if p.size < SEQ_BYTES {
        return Err(FleetError::Input(format!(
            "--size {}: a payload holds at least its {SEQ_BYTES}-byte sequence number",
            p.size
        )));
    }
    let (ping_key, pong_key) = topics(&p.key)?;
    let session = session(
        Link::new(Mode::Peer, vec![p.connect.clone()], vec![]),
        p.shm,
    )?;
    let echoes = session
        .declare_subscriber(pong_key.as_str())
        .wait()
        .map_err(|e| FleetError::zenoh(format!("subscriber on {pong_key}"), e))?;
    let mut wire = Wire {
        publisher: declare_publisher(&session, &ping_key)?,
        echoes,
        payloads: Payloads::new(p.size, p.shm)?,
        size: p.size,
        shm: p.shm,
    };
    wire.reach(&p.connect)?;
    for seq in 0..p.warmup {
        wire.round_trip(seq)?;
    }
    let mut hist = hdrhistogram::Histogram::<u64>::new(3).expect("3 significant digits");
    for seq in p.warmup..p.warmup + p.count {
        let ns = u64::try_from(wire.round_trip(seq)?.as_nanos()).unwrap_or(u64::MAX);
        hist.record(ns)
            .expect("an auto-resizing histogram takes any value");
    }
    drop(wire);
    let _ = session.close().wait();
    Ok(Quantiles {
        p50_ns: hist.value_at_quantile(0.5),
        p99_ns: hist.value_at_quantile(0.99),
        p999_ns: hist.value_at_quantile(0.999),
        max_ns: hist.max(),
        count: hist.len(),
    })
}

/// `<key>/ping` and `<key>/pong`, checked as Zenoh keys.
fn topics(key: &str) -> Result<(String, String), FleetError> {
    let both = (format!("{key}/ping"), format!("{key}/pong"));
    for k in [&both.0, &both.1] {
        let ok =
            zenoh::key_expr::KeyExpr::try_from(k.as_str()).is_ok_and(|e| !e.as_str().contains('*'));
        if !ok {
            return Err(FleetError::Input(format!(
                "--key {key:?}: expected a Zenoh key without wildcards, e.g. bench/zenoh/1"
            )));
        }
    }
    Ok(both)
}

/// A peer session on `link`, with Zenoh's shared memory on or off.
fn session(mut link: Link, shm: bool) -> Result<zenoh::Session, FleetError> {
    link.shared_memory = shm;
    link::open(&link)
}

/// A publisher for latency, as `z_ping`'s: express, congestion control Block.
fn declare_publisher(
    session: &zenoh::Session,
    key: &str,
) -> Result<Publisher<'static>, FleetError> {
    session
        .declare_publisher(key.to_string())
        .congestion_control(CongestionControl::Block)
        .express(true)
        .wait()
        .map_err(|e| FleetError::zenoh(format!("publisher on {key}"), e))
}

/// The ping's end of the round trips.
struct Wire {
    publisher: Publisher<'static>,
    echoes: Subscriber<FifoChannelHandler<Sample>>,
    payloads: Payloads,
    size: usize,
    shm: bool,
}

impl Wire {
    /// Probes until the latest probe's echo is back (an earlier probe's may come
    /// first: it is let through), so no echo is still on its way after.
    fn reach(&mut self, endpoint: &str) -> Result<(), FleetError> {
        let deadline = Instant::now() + REACH_TIMEOUT;
        for probe in FIRST_PROBE.. {
            let now = Instant::now();
            if now >= deadline {
                break;
            }
            self.send(probe)?;
            let until = deadline.min(now + PROBE_WAIT);
            while let Some((seq, _)) = self.echo(until)? {
                if seq == probe {
                    return Ok(());
                }
            }
        }
        Err(FleetError::RoundTrip(format!(
            "no pong answered on {endpoint} within {} s",
            REACH_TIMEOUT.as_secs()
        )))
    }

    /// One round trip, timed from just before the put to the echo's arrival.
    fn round_trip(&mut self, seq: u64) -> Result<Duration, FleetError> {
        let t0 = self.send(seq)?;
        match self.echo(t0 + ECHO_TIMEOUT)? {
            Some((got, t1)) if got == seq => Ok(t1 - t0),
            Some((got, _)) => Err(FleetError::RoundTrip(format!(
                "round trip {seq}: the echo of {got} came back instead"
            ))),
            None => Err(FleetError::RoundTrip(format!(
                "round trip {seq}: no echo within {} s",
                ECHO_TIMEOUT.as_secs()
            ))),
        }
    }

    /// Puts a payload carrying `seq`; the time (`CLOCK_MONOTONIC`, as `Instant`
    /// on Linux) just before the put.
    fn send(&mut self, seq: u64) -> Result<Instant, FleetError> {
        let payload = self.payloads.next(seq)?;
        let t0 = Instant::now();
        self.publisher
            .put(payload)
            .wait()
            .map_err(|e| FleetError::zenoh(format!("put of round trip {seq}"), e))?;
        Ok(t0)
    }

    /// The next echo's sequence number and arrival time (blocking, until
    /// `deadline`); `None` if none came.
    fn echo(&self, deadline: Instant) -> Result<Option<(u64, Instant)>, FleetError> {
        let Some(sample) = self
            .echoes
            .recv_deadline(deadline)
            .map_err(|e| FleetError::zenoh("receive of an echo", e))?
        else {
            return Ok(None);
        };
        let t1 = Instant::now();
        let payload = sample.payload();
        let bytes = payload.to_bytes();
        if bytes.len() != self.size {
            return Err(FleetError::RoundTrip(format!(
                "an echo of {} bytes where {} were put",
                bytes.len(),
                self.size
            )));
        }
        if self.shm && !Payloads::in_shared_memory(payload) {
            return Err(FleetError::RoundTrip(
                "--shm: an echo came back copied, not in shared memory (is the pong's --shm on?)"
                    .into(),
            ));
        }
        let seq = u64::from_le_bytes(bytes[..SEQ_BYTES].try_into().expect("8 bytes"));
        Ok(Some((seq, t1)))
    }
}
