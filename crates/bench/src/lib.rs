//! `deltacell bench`: what one control cycle costs on this machine, measured in one
//! run with the same payload, placements and number of round trips for every case:
//!
//! - raw iceoryx2 publish-subscribe ping-pong between two processes (the floor of one
//!   IPC hop);
//! - the cell's own cycle (plant → controller → plant, with trajectory and logger
//!   running), from the plant's round-trip histogram;
//! - a Unix-domain-socket ping-pong between two processes;
//! - the stacks a user would build the cell on instead, event-driven, with the
//!   same payload, placements and load: Cyclone DDS (ROS 2's default
//!   middleware), reliable and best effort, measured by its own `ddsperf`; Zenoh
//!   peers over loopback TCP and shared memory (`deltacell-fleet bench-ping`);
//!   each against raw iceoryx2 and the cell's cycle (`compare`);
//! - the timer floor: wake-up latency of a 1 kHz loop on absolute deadlines, with and
//!   without SCHED_FIFO (and `cyclictest`'s when it is installed), and of the
//!   time-triggered plant's own wake-up (sleep to a margin before the deadline, then
//!   spin: `deltacell_runtime::sleep_then_spin_ns`) at 1 and 10 kHz under SCHED_FIFO 80;
//! - the realtime cell at 1 and 10 kHz (the shipped `case1-realtime.toml` and
//!   `case1-10khz.toml` next to the scenario) per wait strategy: `event` with plant
//!   and controller sharing the scenario's core, `spin_then_event` and
//!   `time_triggered` with the realtime placement, under SCHED_FIFO 80/79 + mlockall
//!   (and once under SCHED_OTHER), each with its period jitter, round trip,
//!   controller compute, overruns, skipped cycles, command misses and the share of
//!   cycles on time;
//! - beside the 1 kHz time-triggered cell, the same cell with the plant behind a
//!   wire (the shipped `case1-udp.toml`: the UDP bridge as the plant, the drive
//!   emulator on a free loopback port), with the wire's round trip and lost answers;
//! - what a user's commands take: `sim` with and without its record and the lockstep
//!   `run` of the scenario as it is, child processes in alternating rounds, with
//!   their wall and CPU time (the throughput goals: `sim` ≤ 1.2 × `sim` without its
//!   record, the lockstep run ≤ 1.3 × the lockstep floor it prints);
//!
//! The ping-pongs and the lockstep cell run for each wait strategy (spin, event,
//! spin-then-event) and placement (both on one core, one per core), idle and with a
//! CPU load on the other core. The goals are checked against the rows of the same
//! run.

mod affinity;
mod cell;
mod compare;
mod dds;
mod error;
mod helpers;
mod lockstep;
mod options;
mod peer;
mod pings;
mod probes;
mod realtime;
mod report;
mod run;
mod scenarios;
mod wait;
mod wall;
mod zenoh_pings;

pub use error::BenchError;
pub use options::BenchOptions;
pub use peer::{PeerArgs, PeerKind, run_peer};
pub use report::{LockstepFloor, Report, Row, WallRow};
pub use run::run_bench;
pub use wait::Wait;

/// The wait strategy named `s` (`spin`, `event`, `spin_then_event`).
#[must_use]
pub fn wait_from_name(s: &str) -> Option<Wait> {
    Wait::from_name(s)
}
