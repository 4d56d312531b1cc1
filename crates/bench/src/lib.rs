//! `deltacell bench`: what one control cycle costs on this machine, measured in one
//! run with the same payload, placements and number of round trips for every case:
//!
//! - raw iceoryx2 publish-subscribe ping-pong between two processes (the floor of one
//!   IPC hop);
//! - the cell's own cycle (plant → controller → plant, with trajectory and logger
//!   running), from the plant's round-trip histogram;
//! - a Unix-domain-socket ping-pong between two processes;
//! - the timer floor: wake-up latency of a 1 kHz loop on absolute deadlines, with and
//!   without SCHED_FIFO (and `cyclictest`'s when it is installed), beside the cell's
//!   realtime period jitter under the same scheduling;
//!
//! for each wait strategy (spin, event, spin-then-event) and placement (both on one
//! core, one per core), idle and with a CPU load on the other core.

mod peer;
mod report;
mod run;

pub use peer::{PeerArgs, PeerKind, run_peer};
pub use report::{Report, Row};
pub use run::{BenchOptions, Wait, run_bench};

/// The wait strategy named `s` (`spin`, `event`, `spin_then_event`).
#[must_use]
pub fn wait_from_name(s: &str) -> Option<Wait> {
    Wait::from_name(s)
}
