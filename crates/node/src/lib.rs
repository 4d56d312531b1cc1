//! The cell's roles (controller, trajectory, logger; the plant's loop is the
//! `deltacell-bridge` crate), the supervisor, and what every process shares at run
//! time: the monotonic clock and absolute-deadline sleeps that pace a periodic
//! loop, the real-time requests (CPU affinity, SCHED_FIFO, mlockall) with what the
//! OS actually granted, and allocation-free latency histograms.

mod clock;
pub mod context;
pub mod controller_role;
pub mod health;
mod latency;
pub mod lateness;
pub mod logger_role;
mod rt;
mod run_files;
pub mod trajectory_role;

pub use clock::{monotonic_ns, sleep_then_spin_ns, sleep_until_ns, spin_until_ns};
pub use latency::{Latency, LatencySummary};
pub use rt::{Granted, RtRequest};

/// The cell of a scenario, as every process of it derives it: its name, its
/// subscriber buffer and its place (`[cell] ipc_dir`, else the user's own).
#[must_use]
pub fn cell_of(scenario: &deltacell_config::Scenario) -> deltacell_msgs::Cell {
    deltacell_msgs::Cell::with_ipc_dir(
        &scenario.name,
        scenario.timing.logger_buffer,
        scenario.ipc_dir.as_deref(),
    )
}
pub mod supervisor;
