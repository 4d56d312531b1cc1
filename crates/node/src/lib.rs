//! The cell's roles (controller, trajectory, logger; the plant's loop is the
//! `deltacell-bridge` crate), the supervisor, and what every process shares at run
//! time: the monotonic clock and absolute-deadline sleeps that pace a periodic
//! loop, the real-time requests (CPU affinity, SCHED_FIFO, mlockall) with what the
//! OS actually granted, and allocation-free latency histograms.

mod clock;
pub mod context;
pub mod controller_role;
mod latency;
pub mod lateness;
pub mod logger_role;
mod rt;
pub mod trajectory_role;

pub use clock::{monotonic_ns, sleep_then_spin_ns, sleep_until_ns, spin_until_ns};
pub use latency::{Latency, LatencySummary};
pub use rt::{Granted, RtRequest};
pub mod supervisor;
