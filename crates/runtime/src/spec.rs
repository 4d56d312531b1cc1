//! What the runtime of a cell's process is told, as `deltacell-config` built it
//! once from the file: the period and every other duration in ns, deadlines,
//! policies, and how each role waits and is placed. The runtime takes this, not
//! the scenario: it knows nothing of robots, controllers or trajectories.

use std::path::PathBuf;

use deltacell_msgs::{Cell, Role};

/// The part of a scenario a cell's processes run by: the cell's wire, its timing
/// and each role's placement.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeSpec {
    /// The cell's name (in every service name).
    pub cell: String,
    /// `[cell] ipc_dir`: the cell's iceoryx2 root folder, if not the per-user default.
    pub ipc_dir: Option<PathBuf>,
    /// `[timing]`.
    pub timing: TimingSpec,
    /// `[process.plant]`, `[process.controller]`, `[process.trajectory]`, `[process.logger]`.
    pub processes: [ProcessSpec; 4],
}

impl RuntimeSpec {
    /// The cell's wire, as every process of it derives it: its name, its
    /// subscribers' buffer and its place.
    #[must_use]
    pub fn wire(&self) -> Cell {
        Cell::with_ipc_dir(
            &self.cell,
            self.timing.logger_buffer,
            self.ipc_dir.as_deref(),
        )
    }

    /// `[process.<role>]`.
    #[must_use]
    pub fn process(&self, role: Role) -> &ProcessSpec {
        &self.processes[role_index(role)]
    }

    /// Realtime: whether the time-triggered plant polls for its command. It does
    /// unless the controller is pinned to its own core: there a polling plant
    /// (SCHED_FIFO above it) would never let the controller run, so the controller
    /// rings the plant's bell and the plant sleeps on it until the deadline.
    #[must_use]
    pub fn plant_polls_for_command(&self) -> bool {
        let (plant, controller) = (self.process(Role::Plant), self.process(Role::Controller));
        plant.wait == WaitStrategy::TimeTriggered
            && (plant.cpu.is_none() || plant.cpu != controller.cpu)
    }
}

/// Index of `role` in [`RuntimeSpec::processes`] (and the scenario's).
#[must_use]
pub fn role_index(role: Role) -> usize {
    match role {
        Role::Plant => 0,
        Role::Controller => 1,
        Role::Trajectory => 2,
        Role::Logger => 3,
    }
}

/// `[timing]`: pacing, deadlines, liveness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimingSpec {
    /// The control period h (ns): `cell.period_s`, converted here once.
    pub period_ns: u64,
    /// Default mode of `deltacell run`: true for realtime.
    pub realtime: bool,
    /// Realtime: how long after publishing `PlantState n` the plant waits for
    /// `Command n` (ns); later is a command miss.
    pub command_deadline_ns: u64,
    /// Realtime: consecutive command misses tolerated (last command held) before
    /// safe stop.
    pub hold_cycles: u32,
    /// Realtime, `wait = "time_triggered"`: how long before a sample is due its
    /// receiver stops sleeping and starts polling (ns).
    pub spin_margin_ns: u64,
    /// Realtime: no fresh command applied for this long of on-schedule time → safe
    /// stop, as a servo drive's watchdog (ns).
    pub watchdog_ns: u64,
    /// Realtime: what an overrun does.
    pub on_overrun: OverrunPolicy,
    /// Every role publishes its status (its progress) this often (ns).
    pub heartbeat_ns: u64,
    /// Lockstep: a role with work waiting that completes no cycle for this long
    /// is hung (ns).
    pub progress_timeout_ns: u64,
    /// Realtime: the same bound (ns).
    pub progress_timeout_realtime_ns: u64,
    /// Realtime: what a logger lagging near its buffer does to the run.
    pub on_logger_lag: LoggerLagPolicy,
    /// How long the supervisor waits for every role to be ready (ns).
    pub ready_timeout_ns: u64,
    /// Samples each subscriber of a cycle topic can hold (the logger's slack).
    pub logger_buffer: usize,
    /// How many cycles ahead the trajectory publishes setpoints (1: Setpoint n+1 on
    /// State n).
    pub setpoint_lead: u32,
}

/// How a role waits for the samples it needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Busy-poll: lowest latency, burns its CPU.
    Spin,
    /// Sleep on an iceoryx2 event until notified.
    Event,
    /// Busy-poll for `budget_ns`, then sleep on the event.
    SpinThenEvent {
        /// Spin budget (ns).
        budget_ns: u64,
    },
    /// Realtime: sleep to `[timing] spin_margin_us` before the sample is due on the
    /// schedule t0 + n·h, then busy-poll for it; nobody notifies, so no event
    /// wake-up sits on the cycle. Lockstep (no schedule): sleep on the event.
    TimeTriggered,
}

/// `[process.<role>] keep_awake`: whether the role's core is kept from halting for
/// the session (the kernel's idle poll where the cell's cores are all the
/// machine's, else a SCHED_IDLE busy loop: `deltacell_runtime`'s `awake`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum KeepAwake {
    /// Not kept awake (`false`).
    #[default]
    Off,
    /// Kept awake (`true`).
    On,
    /// Kept awake unless the host has a CPU quota (`"auto"`): before the roles
    /// start, the supervisor busy-loops on every core it would keep awake
    /// (`auto` or `true`) at once for [`KeepAwake::PROBE_MS`]; a stall of a
    /// quota's size there, and no `auto` core is kept awake (a host that grants
    /// fewer CPUs than it shows stops the cell for whole slices when they are all
    /// busy).
    Auto,
}

impl KeepAwake {
    /// How long the `auto` probe keeps its cores busy (ms): a quota's period is
    /// 100 ms, and the first one in which every core is busy shows it.
    pub const PROBE_MS: u64 = 300;

    /// Whether a busy loop is asked for at all (on, or auto).
    #[must_use]
    pub fn asked(self) -> bool {
        self != Self::Off
    }
}

/// `[timing] on_overrun`: what the plant does when it wakes after a cycle's slot has
/// passed (the machine stalled).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OverrunPolicy {
    /// Integrate the covered periods with the held command, count and mark the
    /// skipped cycles, realign to the next period boundary, go on.
    Skip,
    /// A strict cell: safe stop at an overrun longer than `limit_ns` (shorter ones
    /// are skipped).
    SafeStop {
        /// `[timing] overrun_limit_ms` (ns).
        limit_ns: u64,
    },
}

/// `[timing] on_logger_lag`: what a realtime run does when the logger has fallen
/// behind by three quarters of `logger_buffer` (the oldest samples will soon be
/// dropped by the subscriptions' safe overflow). Lockstep never gets there: the
/// plant waits for the logger.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoggerLagPolicy {
    /// The run goes on; the supervisor names the lag, the logger counts every
    /// lost sample (`latency.json` `samples_lost`) and an iteration it lost
    /// samples of has fewer `samples` in `iterations.csv`.
    Continue,
    /// Safe stop naming the lag; the files keep every completed iteration.
    SafeStop,
}

impl TimingSpec {
    /// The progress bound of `realtime` or lockstep runs (ns).
    #[must_use]
    pub fn progress_timeout_ns(&self, realtime: bool) -> u64 {
        if realtime {
            self.progress_timeout_realtime_ns
        } else {
            self.progress_timeout_ns
        }
    }
}

/// `[process.<role>]`: how to start a role and what it asks of the OS.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcessSpec {
    /// The command line instead of `deltacell <role>` (the supervisor appends
    /// `--config <file> --cell <name>`); e.g. a hardware bridge for the plant.
    pub command: Option<Vec<String>>,
    /// CPU to pin to.
    pub cpu: Option<usize>,
    /// SCHED_FIFO priority (1–99).
    pub priority: Option<i32>,
    /// Lock memory.
    pub mlockall: bool,
    /// How it waits for its inputs.
    pub wait: WaitStrategy,
    /// `wait = "time_triggered"`: this role's own margin instead of `[timing]
    /// spin_margin_us` (ns).
    pub spin_margin_ns: Option<u64>,
    /// A SCHED_IDLE busy loop on its `cpu` for the session, so that the vCPU never
    /// halts (waking a halted one costs tens of µs on a VM).
    pub keep_awake: KeepAwake,
}
