//! What the plant loop needs of a robot: the [`Device`] trait, and the values and
//! faults that cross it.

use deltacell_sim::PlantError;
use nalgebra::Vector3;
use thiserror::Error;

/// The robot's joints at the start of a cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joints {
    /// Time into the iteration (s), as the device counts it.
    pub t: f64,
    /// Joint angles (rad).
    pub q: Vector3<f64>,
    /// Joint velocities (rad/s).
    pub qd: Vector3<f64>,
}

/// What one period did: the torque the device really applied and where the robot
/// is at the period's end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exchange {
    /// Torque applied (after the device's own clipping), N·m.
    pub applied: Vector3<f64>,
    /// Whether the device clipped any joint.
    pub limited: bool,
    /// The joints at the end of the period: the next cycle's state.
    pub next: Joints,
    /// Torque sent → answer received over the device's link (ns); 0 in-process.
    pub round_trip_ns: u64,
}

/// What a device costs per cycle, measured when it is opened: the loop refuses a
/// realtime period shorter than twice this (the rest of the period is the
/// wake-up's and the round trip's).
#[derive(Debug, Clone, PartialEq)]
pub struct CycleCost {
    /// Median cost of one cycle (ns).
    pub ns: u64,
    /// How it was measured and what drives it, for the refusal's message.
    pub what: String,
}

/// A device's link counters, cumulative since it was opened (all zero for an
/// in-process device). The loop reports each cycle's increase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkCounters {
    /// Frames whose CRC-32 did not match.
    pub crc_failures: u64,
    /// Frames of the wrong size, version or kind.
    pub malformed: u64,
    /// Valid frames of another cycle than the one awaited, or answers to a frame
    /// sent before the awaited request (late answers).
    pub wrong_cycle: u64,
    /// Valid frames whose sequence number was not newer than the last accepted.
    pub stale: u64,
    /// Frames sent again because the answer did not come (lockstep).
    pub retransmits: u64,
}

/// A fault of the drive's own, as its status word reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum DriveFault {
    /// The drive's watchdog tripped (no valid frame in time): torque off.
    #[error("the drive's watchdog tripped (no valid frame in time): torque off")]
    Watchdog,
    /// The drive refused the torque (non-finite or beyond its command limit).
    #[error("the drive refused the torque")]
    Refused,
    /// The robot left its workspace (or the drive's integration diverged).
    #[error("the robot left its workspace")]
    Workspace,
    /// The drive is not enabled (a command reached it while torque was off).
    #[error("the drive is not enabled")]
    Disabled,
}

/// Why a device ended a run. `Copy`: raised inside the cycle, where failing must
/// not allocate.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum DeviceFault {
    /// The robot refused the torque or could not follow it (an in-process robot's
    /// own checks).
    #[error("{0}")]
    Robot(#[from] PlantError),
    /// The drive reports a fault of its own.
    #[error("drive fault: {0}")]
    Drive(DriveFault),
    /// No valid answer for `silent_ns` while torque was being sent.
    #[error(
        "drive lost: no valid answer for {:.1} ms (limit {:.1} ms)",
        *silent_ns as f64 * 1e-6,
        *limit_ns as f64 * 1e-6
    )]
    Lost {
        /// Time since the oldest unanswered frame (ns).
        silent_ns: u64,
        /// The device's limit (ns).
        limit_ns: u64,
    },
    /// The link's socket failed.
    #[error("link error: {0}")]
    Link(std::io::ErrorKind),
    /// The drive homed elsewhere than the path starts: its configuration is not
    /// the cell's.
    #[error(
        "the drive homed to q = {got:?} rad, the path starts at {want:?}: the drive's configuration differs from the cell's"
    )]
    Home {
        /// Where the drive says it is.
        got: [f64; 3],
        /// Where the path starts.
        want: [f64; 3],
    },
}

/// A robot the plant loop drives: simulated, ideal, or hardware behind a bridge.
///
/// Lifecycle: opening the device (its constructor) may allocate, block and fail;
/// [`Device::enable`] starts a run and [`Device::disable`] ends it, every other
/// call is in the cycle and must not allocate. The loop calls, per run:
/// `enable`, then per iteration `begin_iteration` and one `exchange` per sample,
/// then `disable` (also after any fault).
///
/// What the loop guarantees a device: the torque it is given is finite and
/// within `[plant] command_limit` (the loop refuses others with a safe stop
/// before the device sees them); cycles are numbered 0, 1, 2, … without gaps
/// within a run; in realtime `exchange` is called on the schedule t0 + n·h
/// (late ones after an overrun, in a burst, with the held torque).
///
/// What a device must guarantee: `exchange` returns by `answer_by_ns` (realtime)
/// or retries until its own loss limit (lockstep, `u64::MAX`); `disable` takes
/// the torque off even after a fault and never blocks long; the device clips to
/// its own torque limit and says so in [`Exchange::limited`].
pub trait Device {
    /// Names the device in messages (e.g. "drive 127.0.0.1:47401").
    fn name(&self) -> &str;

    /// What one cycle costs on this machine (timed at open or now).
    fn cycle_cost(&mut self) -> CycleCost;

    /// Powers the robot on for a run: fresh state, torque enabled. `realtime`
    /// says whether the cycle runs on the clock (a drive arms its watchdog) or
    /// in lockstep (the cell paces it; time stands still between cycles).
    ///
    /// # Errors
    /// The device cannot be enabled.
    fn enable(&mut self, realtime: bool) -> Result<(), DeviceFault>;

    /// Brings the robot to the start of iteration `k` at (q0, q̇0) and returns its
    /// state there.
    ///
    /// # Errors
    /// The robot cannot be homed there.
    fn begin_iteration(
        &mut self,
        k: u32,
        q0: &Vector3<f64>,
        qd0: &Vector3<f64>,
    ) -> Result<Joints, DeviceFault>;

    /// An operator's revision of the scenario (`deltacell set`) for the run about
    /// to be enabled: a simulated robot takes its disturbance and payload; a
    /// real one has none to take and ignores it.
    fn revise(&mut self, scenario: &deltacell_config::Scenario) {
        let _ = scenario;
    }

    /// The run starts at iteration `first` of `samples` samples (a controller
    /// resumed from its learning memory): a simulated robot draws its
    /// disturbance as if iterations `1..first` had run. A real one ignores it.
    fn resume_at(&mut self, first: u32, samples: usize) {
        let _ = (first, samples);
    }

    /// Applies `torque` for one period starting at cycle `cycle` and returns what
    /// was applied and the state at the period's end; `Ok(None)` if the answer did
    /// not come by `answer_by_ns` (the torque went out; the next state is lost).
    ///
    /// # Errors
    /// The robot refused or could not follow; the drive faulted or was lost.
    fn exchange(
        &mut self,
        cycle: u64,
        torque: &Vector3<f64>,
        answer_by_ns: u64,
    ) -> Result<Option<Exchange>, DeviceFault>;

    /// Torque off, brakes on: the end of every run and the safe stop.
    fn disable(&mut self);

    /// The link's counters, cumulative (an in-process device has none).
    fn counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
}
