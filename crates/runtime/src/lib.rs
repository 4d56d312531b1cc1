//! What every process of the cell needs at run time, and every bridge with it:
//! the monotonic clock and the absolute-deadline sleeps that pace a periodic loop,
//! the real-time requests (CPU affinity, SCHED_FIFO, mlockall) with what the OS
//! granted, the lateness policy of a clock-driven loop, allocation-free latency
//! histograms, and the role context (node, status, control, wake-up) with its
//! typed errors, all run by a [`RuntimeSpec`] (the timing and placement that
//! `deltacell-config` converted once), not by the scenario. Nothing here records, serves or plots: a drive bridge links this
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
mod spec;

pub use awake::{
    AWAKE_ENV, AwakeBy, IdlePoll, IdlePollUnavailable, QUOTA_STALL_NS, STALL_NS, Stalls,
    busy_stalls, keep_core_awake, lift_idle_threads, probe_host,
};
pub use bell::{Bells, BellsError};
pub use clock::{monotonic_ns, sleep_then_spin_ns, sleep_until_ns, spin_until_ns};
pub use error::RoleError;
pub use halt::Halt;
pub use latency::Latency;
pub use rt::{Granted, Refused, RtRequest, pin_to, usable_cpus};
pub use spec::{
    KeepAwake, LoggerLagPolicy, OverrunPolicy, ProcessSpec, RuntimeSpec, TimingSpec, WaitStrategy,
    role_index,
};
