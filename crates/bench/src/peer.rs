//! The other process of a ping-pong (`deltacell bench-peer ...`), the CPU burner and
//! the timer-floor probe, each pinned where the benchmark asks.

use std::io::Write;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use deltacell_msgs::Cell;
use deltacell_runtime::{
    Latency, RtRequest, busy_stalls, monotonic_ns, sleep_then_spin_ns, sleep_until_ns,
};
use iceoryx2::prelude::*;

use crate::error::BenchError;
use crate::pings::{PAYLOAD, Raw, SocketWaiter, iox_node, iox_services};
use crate::wait::{Wait, wait_until};

/// Which helper process to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerKind {
    /// Echo iceoryx2 pings, woken by iceoryx2's event.
    Iceoryx2,
    /// Echo iceoryx2 pings, woken by the cell's bells.
    Bell,
    /// Echo Unix-socket pings.
    Socket,
    /// Burn a CPU until killed.
    Burn,
    /// Measure the timer floor of a periodic loop on absolute deadlines (plain
    /// `clock_nanosleep`, or sleep-then-spin with a margin) and print its summary as
    /// JSON.
    Timer,
    /// Busy-loop for `count` ms reading the clock, and print as JSON the gaps in
    /// which it did not run: the host's stalls of a busy vCPU (two at once, one per
    /// core: whether keeping both cores awake is safe here).
    Stalls,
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
    /// Timer probe: the period (ns).
    pub period_ns: u64,
    /// Timer probe: sleep to this long before each deadline, then spin to it
    /// ([`sleep_then_spin_ns`], the time-triggered plant's wake-up); `None`: sleep to
    /// the deadline itself.
    pub margin_ns: Option<u64>,
}

/// Runs the helper.
///
/// # Errors
/// Socket: [`BenchError::Connect`], [`BenchError::Socket`]; iceoryx2: the node,
/// service and port variants, [`BenchError::Send`], [`BenchError::PingGone`].
pub fn run_peer(a: &PeerArgs) -> Result<(), BenchError> {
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
            let out = serde_json::json!({
                "summary": timer_probe(a.count, a.period_ns.max(1), a.margin_ns),
                "granted": granted,
            });
            println!("{out}");
            Ok(())
        }
        PeerKind::Stalls => {
            let out = serde_json::json!({
                "summary": stall_probe(a.count.max(1) * 1_000_000),
                "granted": granted,
            });
            println!("{out}");
            Ok(())
        }
        PeerKind::Iceoryx2 => iox_pong(a, Raw::Event),
        PeerKind::Bell => iox_pong(a, Raw::Bell),
        PeerKind::Socket => {
            let stream = UnixStream::connect(&a.name).map_err(|source| BenchError::Connect {
                path: a.name.clone().into(),
                source,
            })?;
            let mut s = SocketWaiter::new(stream, a.wait).map_err(BenchError::Socket)?;
            let mut buf = [0u8; PAYLOAD];
            for _ in 0..a.count {
                s.read_exact(&mut buf).map_err(BenchError::Socket)?;
                s.stream.write_all(&buf).map_err(BenchError::Socket)?;
            }
            Ok(())
        }
    }
}

/// Wake-up lateness of `count` wake-ups of a loop with period `period_ns` on absolute
/// deadlines, counted as the realtime plant counts its period jitter: the clock read
/// right after the wake-up minus the deadline, one value per wake-up. A wake-up a
/// period or more late is an overrun: its lateness is recorded once and the loop
/// realigns to the next deadline ahead (the deadlines it slept through are skipped,
/// not recorded as late wake-ups).
fn timer_probe(count: u64, period_ns: u64, margin_ns: Option<u64>) -> serde_json::Value {
    let mut hist = Latency::new();
    let (mut overruns, mut skipped) = (0u64, 0u64);
    let t0 = monotonic_ns() + 10_000_000;
    let mut n = 0u64;
    for _ in 0..count {
        let deadline = t0 + n * period_ns;
        match margin_ns {
            Some(m) => sleep_then_spin_ns(deadline, m),
            None => sleep_until_ns(deadline),
        }
        let now = monotonic_ns();
        let late = now.saturating_sub(deadline);
        hist.record(late);
        n += 1;
        if late >= period_ns {
            overruns += 1;
            let next = (now - t0) / period_ns + 1;
            skipped += next - n;
            n = next;
        }
    }
    let s = hist.summary();
    serde_json::json!({
        "p50_ns": s.p50_ns, "p99_ns": s.p99_ns, "p999_ns": s.p999_ns,
        "max_ns": s.max_ns, "count": s.count,
        "overruns": overruns, "skipped_deadlines": skipped,
    })
}

/// A busy loop's stalls over `duration_ns` ([`busy_stalls`]), as JSON.
fn stall_probe(duration_ns: u64) -> serde_json::Value {
    let st = busy_stalls(std::time::Duration::from_nanos(duration_ns));
    let s = st.gaps.summary();
    serde_json::json!({
        "p50_ns": s.p50_ns, "p99_ns": s.p99_ns, "p999_ns": s.p999_ns,
        "max_ns": s.max_ns, "count": s.count,
        "lost_ns": st.lost_ns, "duration_ns": st.duration_ns, "quota_stalls": st.quota_stalls,
    })
}

fn iox_pong(a: &PeerArgs, raw: Raw) -> Result<(), BenchError> {
    let cell = Cell::new(&a.name, 16);
    let node = iox_node(&cell, "bench-pong")?;
    let (ping, pong, ping_ev, pong_ev) = iox_services(&node, &a.name)?;
    let sub = ping.subscriber_builder().create()?;
    let publisher = pong.publisher_builder().create()?;
    let mut wake = raw.wakeup(&cell, (&ping_ev, &pong_ev), true)?;
    while ping.dynamic_config().number_of_publishers() < 1 {
        std::thread::sleep(Duration::from_millis(1));
    }
    for _ in 0..a.count {
        let got = wait_until(a.wait, &mut wake, u64::MAX, || {
            sub.receive().ok().flatten().map(|s| *s.payload())
        });
        let Some(v) = got else {
            return Err(BenchError::PingGone);
        };
        publisher.send_copy(v)?;
        wake.notify();
    }
    // Let the last pong be read before the node goes.
    std::thread::sleep(Duration::from_millis(20));
    Ok(())
}
