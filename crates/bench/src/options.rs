//! What the caller asks of a benchmark run ([`BenchOptions`]): read by every part
//! of the plan, so in a module of its own below them all.

use std::path::PathBuf;

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The short plan (about 100 s here: 2 s timer probes, 1.6 s realtime runs, 3 s
    /// ddsperf runs) instead of the full one (about 11 min: 20 s probes, 16 s
    /// realtime runs, 6 s ddsperf runs).
    pub quick: bool,
    /// Round trips per case, rounded up to whole 200-sample cell iterations
    /// (default: 400 quick, 6000 full; busy-polling on one core costs ~8 ms each).
    /// When given, the timer probes and realtime runs last that many ms (at least
    /// 800: one iteration of the path).
    pub round_trips: Option<u64>,
    /// This executable (helpers are `deltacell bench-peer ...`, cells `deltacell <role>`).
    pub exe: PathBuf,
    /// The scenario whose cell is measured (its path is shortened to 200 samples).
    pub config: PathBuf,
    /// Scratch folder for cell runs and sockets.
    pub scratch: PathBuf,
}
