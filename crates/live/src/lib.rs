//! The live view of a cell (`deltacell run … --live [ADDR]`): the logger serves the
//! cell's topics over the Foxglove WebSocket protocol (the `foxglove` crate's
//! server), so that Foxglove or Lichtblick shows q, q_d, τ, the tracking error and
//! the per-iteration RMSE while the cell runs.
//!
//! Nothing of it runs on the logger's polling thread but a hand-off: [`Live::cycle`]
//! copies the joined samples of one cycle into a bounded queue with `try_send` (no
//! lock held, no allocation, and no wake-up call: the display thread polls, it
//! never parks on the queue); a full queue drops the cycle *for
//! display only* and counts it (the files the logger writes have every sample). A
//! thread of its own drains the queue every millisecond, decimates what it shows to
//! at most [`DISPLAY_RATE_HZ`], computes the tracking error (the same DGM as the
//! logger's metrics), encodes JSON and logs it to the server, whose own tokio
//! runtime (one worker thread) does the network I/O and drops the oldest messages
//! for a viewer that does not keep up.
//!
//! Channels, JSON-encoded with JSON schemas, under `/deltacell/<cell>/`:
//!
//! | topic | fields |
//! | --- | --- |
//! | `state` | `cycle`, `k`, `i`, `t` (s), `q` [rad; 3], `qd` [rad/s; 3], `skipped` |
//! | `setpoint` | `cycle`, `k`, `i`, `t`, `q_d` [rad; 3], `x_d` [m; 3] |
//! | `applied` | `cycle`, `k`, `i`, `t`, `tau` [N·m; 3], `limited`, `command_missed` |
//! | `error` | `cycle`, `k`, `i`, `t`, `x`, `x_d` [m; 3], `e_x_mm`, `e_y_mm`, `e_z_mm` (x − x_d), `e_q_rad` (q − q_d) [rad; 3] |
//! | `iteration` | `run`, `controller`, `k`, `rmse_x_mm`, `rmse_z_mm`, `display_dropped` |
//!
//! These are display messages, one joined row per shown cycle, not run.mcap's
//! per-sample payloads (`deltacell_record::payload`); their schemas are derived
//! from their types the same way (`deltacell_schema::of`).
//!
//! The server (foxglove 0.30) negotiates the subprotocol `foxglove.sdk.v1` (or
//! `foxglove.sdk.v1.1`) only: a viewer that offers nothing but the older name
//! `foxglove.websocket.v1` (a Lichtblick without sdk.v1 support) gets HTTP 400.

mod channels;
mod decimate;
mod handoff;

use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, TryRecvError};
use std::thread::JoinHandle;
use std::time::Duration;

use deltacell_model::{Delta, DeltaParams};
use deltacell_msgs::{Applied, PlantState, Setpoint};
use foxglove::{Context, FoxgloveError, WebSocketServer, WebSocketServerHandle};

use channels::Publisher;
use handoff::Handoff;

/// What the viewer is shown at most, per second, of the cycle topics (state,
/// setpoint, applied, error); every completed iteration is shown.
pub const DISPLAY_RATE_HZ: f64 = 1000.0;

/// Cycles the hand-off queue holds (8 s at 1 kHz, 0.8 s at 10 kHz): the display
/// thread's slack before a cycle is dropped for display.
pub const QUEUE_CYCLES: usize = 8192;

/// Completed iterations the hand-off queue holds.
const QUEUE_ITERATIONS: usize = 1024;

/// How often the display thread drains the queue.
const DRAIN_EVERY: Duration = Duration::from_millis(1);

/// The address `--live` serves on when given without one.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Why the live view could not start: a setup error, before anything runs.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// The address cannot be listened on (in use, not this machine's, privileged).
    #[error("live view: cannot listen on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The OS's reason.
        source: std::io::Error,
    },
    /// Anything else of its setup (its runtime, its thread, a channel).
    #[error("live view: {0}")]
    Setup(String),
}

/// The topics of cell `cell` begin with this (`/deltacell/<cell>`).
#[must_use]
pub fn topic_prefix(cell: &str) -> String {
    format!("/deltacell/{cell}")
}

/// One cycle's joined samples, as handed off (plain data, `Copy`).
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct CycleSample {
    pub cycle: u64,
    /// CLOCK_MONOTONIC of the state's publication: what decimation goes by.
    pub time_ns: u64,
    pub k: u32,
    pub i: u32,
    pub t: f64,
    pub q: [f64; 3],
    pub qd: [f64; 3],
    pub q_d: [f64; 3],
    pub x_d: [f64; 3],
    pub tau: [f64; 3],
    pub limited: bool,
    pub command_missed: bool,
    pub skipped: bool,
}

impl CycleSample {
    fn of(st: &PlantState, sp: &Setpoint, ap: &Applied) -> Self {
        Self {
            cycle: st.stamp.cycle,
            time_ns: st.stamp.time_ns,
            k: st.stamp.iteration,
            i: st.stamp.sample,
            t: st.t,
            q: st.q,
            qd: st.qd,
            q_d: sp.q,
            x_d: sp.x,
            tau: ap.tau,
            limited: ap.limited != 0,
            command_missed: ap.command_missed != 0,
            skipped: st.skipped != 0,
        }
    }
}

/// A completed iteration, as handed off.
#[derive(Debug, Clone)]
pub(crate) struct IterationSample {
    pub run: u32,
    pub controller: String,
    pub k: u32,
    pub rmse_x_mm: f64,
    pub rmse_z_mm: f64,
}

/// A running live view: the server, its display thread, and the hand-off into it.
/// Dropping it stops both (within ~0.3 s) and says on stderr how many cycles were
/// not shown, if any.
#[derive(Debug)]
pub struct Live {
    cycles: Handoff<CycleSample>,
    iterations: Handoff<IterationSample>,
    stop: Arc<AtomicBool>,
    addr: SocketAddr,
    pump: Option<JoinHandle<()>>,
}

/// Starts the live view if `addr` is given (`--live ADDR`) and says where on
/// stderr.
///
/// # Errors
/// [`LiveError::Bind`] if the address cannot be listened on; [`LiveError::Setup`]
/// for the rest.
pub fn serve(
    addr: Option<SocketAddr>,
    cell: &str,
    robot: DeltaParams,
) -> Result<Option<Live>, LiveError> {
    let Some(addr) = addr else {
        return Ok(None);
    };
    let live = Live::start(addr, cell, robot)?;
    eprintln!(
        "deltacell: logger: live view on ws://{} (Foxglove WebSocket; topics {}/{{state, setpoint, applied, error, iteration}})",
        live.addr(),
        topic_prefix(cell)
    );
    Ok(Some(live))
}

impl Live {
    /// Listens on `addr` and advertises cell `cell`'s channels; `robot`'s geometry
    /// gives the platform position for the tracking error.
    ///
    /// # Errors
    /// [`LiveError::Bind`] if the address cannot be listened on; [`LiveError::Setup`]
    /// for the rest.
    pub fn start(addr: SocketAddr, cell: &str, robot: DeltaParams) -> Result<Self, LiveError> {
        Self::start_with(
            addr,
            cell,
            robot,
            (1e9 / DISPLAY_RATE_HZ) as u64,
            QUEUE_CYCLES,
        )
    }

    /// As [`Live::start`], showing a cycle at most every `interval_ns` (0: every
    /// one) from a queue of `queue` cycles.
    ///
    /// # Errors
    /// As [`Live::start`].
    pub fn start_with(
        addr: SocketAddr,
        cell: &str,
        robot: DeltaParams,
        interval_ns: u64,
        queue: usize,
    ) -> Result<Self, LiveError> {
        let setup =
            |what: &str, e: &dyn std::fmt::Display| LiveError::Setup(format!("{what}: {e}"));
        // Its own runtime, one worker: the server's tasks never share a thread
        // with the logger's loop.
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("deltacell-live-ws")
            .enable_all()
            .build()
            .map_err(|e| setup("cannot start its runtime", &e))?;
        let ctx = Context::new();
        let publisher = Publisher::new(&ctx, cell, Delta::new(robot), interval_ns)
            .map_err(|e| setup("cannot create its channels", &e))?;
        let host = match addr.ip() {
            IpAddr::V4(ip) => ip.to_string(),
            IpAddr::V6(ip) => format!("[{ip}]"),
        };
        let server = rt
            .block_on(
                WebSocketServer::new()
                    .name(format!("deltacell {cell}"))
                    .bind(host, addr.port())
                    .context(&ctx)
                    .start(),
            )
            .map_err(|e| match e {
                FoxgloveError::Bind(source) => LiveError::Bind { addr, source },
                e => setup("cannot start its server", &e),
            })?;
        let bound = SocketAddr::new(addr.ip(), server.port());
        let (cycles, cycles_rx) = handoff::bounded(queue);
        let (iterations, iterations_rx) = handoff::bounded(QUEUE_ITERATIONS);
        let stop = Arc::new(AtomicBool::new(false));
        let pump = Pump {
            _ctx: ctx,
            rt,
            server,
            publisher,
            cycles: cycles_rx,
            iterations: iterations_rx,
            dropped: cycles.dropped_counter(),
            stop: Arc::clone(&stop),
        };
        let pump = std::thread::Builder::new()
            .name("deltacell-live".into())
            .spawn(move || pump.run())
            .map_err(|e| setup("cannot start its thread", &e))?;
        Ok(Self {
            cycles,
            iterations,
            stop,
            addr: bound,
            pump: Some(pump),
        })
    }

    /// Where it listens (the port the OS chose if it was asked for port 0).
    #[must_use]
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Hands one cycle's joined samples off for display: never blocks, never
    /// allocates; dropped (and counted) if the display thread is that far behind.
    pub fn cycle(&self, st: &PlantState, sp: &Setpoint, ap: &Applied) {
        self.cycles.offer(CycleSample::of(st, sp, ap));
    }

    /// Hands a completed iteration's metrics off for display (never blocks).
    pub fn iteration(&self, run: u32, controller: &str, k: u32, rmse_x_mm: f64, rmse_z_mm: f64) {
        self.iterations.offer(IterationSample {
            run,
            controller: controller.to_string(),
            k,
            rmse_x_mm,
            rmse_z_mm,
        });
    }

    /// Cycles handed off so far, and of those dropped for display.
    #[must_use]
    pub fn counts(&self) -> (u64, u64) {
        (self.cycles.offered(), self.cycles.dropped())
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(p) = self.pump.take() {
            let _ = p.join();
        }
        let (offered, dropped) = self.counts();
        if dropped > 0 {
            eprintln!(
                "deltacell: logger: live view: {dropped} of {offered} cycles not shown (the display queue was full; the files have them all)"
            );
        }
    }
}

/// The display thread: drains the hand-off, decimates, encodes, logs.
struct Pump {
    /// The channels' and the server's context: the server holds it weakly.
    _ctx: std::sync::Arc<Context>,
    rt: tokio::runtime::Runtime,
    server: WebSocketServerHandle,
    publisher: Publisher,
    cycles: Receiver<CycleSample>,
    iterations: Receiver<IterationSample>,
    dropped: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
}

impl Pump {
    fn run(mut self) {
        loop {
            // Read before draining: what was handed off before the stop is shown.
            let stopping = self.stop.load(Ordering::Acquire);
            let mut got = 0usize;
            let mut gone = false;
            loop {
                match self.cycles.try_recv() {
                    Ok(c) => {
                        self.publisher.cycle(&c);
                        got += 1;
                    }
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        gone = true;
                        break;
                    }
                }
            }
            while let Ok(it) = self.iterations.try_recv() {
                self.publisher
                    .iteration(&it, self.dropped.load(Ordering::Relaxed));
                got += 1;
            }
            if stopping || gone {
                break;
            }
            if got == 0 {
                std::thread::sleep(DRAIN_EVERY);
            }
        }
        // Graceful close for the viewers, bounded; then the runtime goes.
        let shutdown = self.server.stop();
        self.rt.block_on(async {
            let _ = tokio::time::timeout(Duration::from_millis(200), shutdown.wait()).await;
        });
        self.rt.shutdown_timeout(Duration::from_millis(100));
    }
}
