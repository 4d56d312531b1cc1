//! What every process of the cell needs at run time, and every bridge with it:
//! the monotonic clock and the absolute-deadline sleeps that pace a periodic loop,
//! the real-time requests (CPU affinity, SCHED_FIFO, mlockall) with what the OS
//! granted, the lateness policy of a clock-driven loop, allocation-free latency
//! histograms, and the role context (node, status, control, wake-up) with its
//! typed errors. Nothing here records, serves or plots: a drive bridge links this
//! and not the logger's dependencies.

mod awake;
mod bell;
mod clock;
pub mod context;
mod error;
mod halt;
mod latency;
pub mod lateness;
mod rt;

pub use awake::{
    AWAKE_ENV, AwakeBy, IdlePoll, IdlePollUnavailable, QUOTA_STALL_NS, STALL_NS, Stalls,
    busy_stalls, keep_core_awake, probe_host,
};
pub use bell::{Bells, BellsError};
pub use clock::{monotonic_ns, sleep_then_spin_ns, sleep_until_ns, spin_until_ns};
pub use error::RoleError;
pub use halt::Halt;
pub use latency::Latency;
pub use rt::{Granted, Refused, RtRequest, pin_to, usable_cpus};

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
