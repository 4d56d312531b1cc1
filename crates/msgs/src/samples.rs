use iceoryx2::prelude::ZeroCopySend;

/// Where and when a sample belongs: cycle n of a run, iteration k, sample i, and
/// the CLOCK_MONOTONIC time (ns) at which its sender published it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub struct Stamp {
    /// Cycle number within the run, from 0: n = (k − 1)·N + i.
    pub cycle: u64,
    /// Publication sequence number on this topic within the run, from 0: a gap is
    /// a lost sample (a cycle the sender skipped is not a gap).
    pub seq: u64,
    /// CLOCK_MONOTONIC at publication (ns).
    pub time_ns: u64,
    /// Iteration k, from 1.
    pub iteration: u32,
    /// Sample index i within the iteration, from 0.
    pub sample: u32,
    /// Which controller run of the session (0-based; one run per controller).
    pub run: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// The plant's measurement at the start of cycle n (`plant/state`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct PlantState {
    /// Cycle, iteration, sample, time.
    pub stamp: Stamp,
    /// Time into the iteration (s).
    pub t: f64,
    /// Joint angles (rad).
    pub q: [f64; 3],
    /// Joint velocities (rad/s).
    pub qd: [f64; 3],
    /// Realtime mode: the plant's wake-up before this publication minus this
    /// cycle's deadline (ns); 0 in lockstep. For a skipped cycle: how far past its
    /// deadline the plant was when it published it (≥ one period).
    pub wake_late_ns: i64,
    /// 0 for a cycle run on schedule. Otherwise the plant skipped it: it woke after
    /// the cycle's slot had passed (the machine stalled), integrated the period with
    /// the held command and published this state only for the record; no command
    /// is expected for it. [`SKIPPED_FIRST`] marks the first cycle of an overrun
    /// (the wake-up that found it), [`SKIPPED_MORE`] the others it covered.
    pub skipped: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// [`PlantState::skipped`] of the first cycle an overrun skipped.
pub const SKIPPED_FIRST: u32 = 1;
/// [`PlantState::skipped`] of the further cycles the same overrun covered.
pub const SKIPPED_MORE: u32 = 2;
/// [`PlantState::skipped`] of a cycle whose state the device did not deliver (its
/// answer to the previous cycle was lost on the link): the values are the last
/// known ones, the held command is applied, no command is expected.
pub const SKIPPED_DEVICE: u32 = 3;

/// The reference for cycle n (`trajectory/setpoint`), published one cycle ahead.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct Setpoint {
    /// Cycle, iteration, sample, time.
    pub stamp: Stamp,
    /// Time into the iteration (s).
    pub t: f64,
    /// q_d (rad).
    pub q: [f64; 3],
    /// q̇_d (rad/s).
    pub qd: [f64; 3],
    /// q̈_d (rad/s²).
    pub qdd: [f64; 3],
    /// x_d, platform position (m).
    pub x: [f64; 3],
}

/// The torque command for cycle n (`controller/command`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct Command {
    /// The cycle it answers, and the controller's publication time.
    pub stamp: Stamp,
    /// Joint torques (N·m).
    pub tau: [f64; 3],
    /// Time the control law took (ns).
    pub compute_ns: u64,
}

/// What the plant did with cycle n (`plant/applied`): the torque held over the
/// period, and the cycle's timing.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
pub struct Applied {
    /// The cycle, and the time the command was received.
    pub stamp: Stamp,
    /// Torque applied (after clipping at the torque limit), N·m.
    pub tau: [f64; 3],
    /// 1 if the command was clipped.
    pub limited: u32,
    /// 1 if the command missed its deadline (realtime): the last one was held.
    pub command_missed: u32,
    /// State published → command received (ns); 0 for a missed or skipped cycle.
    pub round_trip_ns: u64,
    /// 1 if the cycle was skipped (an overrun): the held command was applied.
    pub skipped: u32,
    /// 1 if the device's answer to this cycle did not come in time (a lost frame):
    /// `tau` is the torque sent, the next cycle's state is unknown.
    pub device_lost: u32,
    /// CLOCK_MONOTONIC at which the controller published the command applied (ns);
    /// 0 for a missed or skipped cycle. Splits the round trip into the
    /// controller's side (state → command) and the plant's (command → received).
    pub command_sent_ns: u64,
    /// Torque sent to the device → its answer received (ns), for a device behind a
    /// link (a bridge); 0 for an in-process device or a lost answer.
    pub device_round_trip_ns: u64,
    /// What the device's link saw during this cycle.
    pub link: LinkEvents,
}

/// Link events of one cycle of a device behind a wire (all zero for an
/// in-process device): counted per cycle so that the logger's sums lose none.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub struct LinkEvents {
    /// Frames whose CRC-32 did not match.
    pub crc_failures: u32,
    /// Frames of the wrong size, version or kind.
    pub malformed: u32,
    /// Valid frames of another cycle than the one awaited (a late answer).
    pub wrong_cycle: u32,
    /// Valid frames with a sequence number not newer than the last accepted.
    pub stale: u32,
    /// Frames sent again because the answer did not come (lockstep only).
    pub retransmits: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// The processes of a cell.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub enum Role {
    /// The robot, simulated or a hardware bridge.
    #[default]
    Plant,
    /// The control law.
    Controller,
    /// The reference generator.
    Trajectory,
    /// The recorder of every sample.
    Logger,
}

impl Role {
    /// Every role, in start order.
    pub const ALL: [Role; 4] = [
        Role::Logger,
        Role::Plant,
        Role::Trajectory,
        Role::Controller,
    ];

    /// The role's subcommand name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Plant => "plant",
            Self::Controller => "controller",
            Self::Trajectory => "trajectory",
            Self::Logger => "logger",
        }
    }
}

/// How a run paces its cycles.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub enum Mode {
    /// Nobody sleeps on a clock: the plant waits for each command. Deterministic.
    #[default]
    Lockstep,
    /// The plant wakes on absolute deadlines and waits for a command until a
    /// deadline inside the period.
    Realtime,
}

impl Mode {
    /// As configs and files spell it: `lockstep`, `realtime`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

/// What the supervisor asks of every role (`supervisor/control`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub enum ControlKind {
    /// Nothing (placeholder).
    #[default]
    None,
    /// Start run `run` of controller `controller` for `iterations` iterations.
    Start,
    /// Orderly stop: finish nothing more, keep what is complete.
    Stop,
    /// Fault elsewhere: zero torque, brakes, keep what is complete.
    SafeStop,
    /// Exit the process.
    Shutdown,
    /// End run `run` at an iteration boundary, after iteration `iterations`
    /// (0: the plant picks the one in progress and says which in its status,
    /// [`Status::ends_after`]); a hold run ends at once. What comes next is
    /// another `Start` (an operator's change: `deltacell set`, `switch`, `hold`,
    /// `resume`).
    Cut,
}

/// A supervisor request.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct Control {
    /// Increases with every request.
    pub seq: u64,
    /// `Start`: CLOCK_MONOTONIC (ns) of cycle 0's deadline; cycle n is due at
    /// t0 + n·h, which every role knows (the time-triggered schedule).
    pub t0_ns: u64,
    /// What to do.
    pub kind: ControlKind,
    /// The run this concerns.
    pub run: u32,
    /// Index of the controller in the config.
    pub controller: u32,
    /// The run's last iteration.
    pub iterations: u32,
    /// How the run paces its cycles.
    pub mode: Mode,
    /// The run's first iteration (0 or 1: from the first; more: a controller
    /// resumed from its learning memory, or a run that continues a cut one).
    pub first_iteration: u32,
    /// `Start`: the revision of the operator's settings in force (0: the config
    /// as the session began; else the [`Parameters`] of that revision).
    pub revision: u32,
    /// `Start`: 1 if the run continues the cell's own controllers (a cut run's
    /// law goes on learning where it was; a switched-to one that ran before in
    /// this session goes on from where it left), 0 for a fresh start.
    pub carry: u32,
    /// `Start`: 1 for a hold (`deltacell hold`): no iterations; the trajectory
    /// holds the path's start, the controller commands it, the plant's clock
    /// runs, until a `Cut`.
    pub hold: u32,
    /// Why (for `Stop` and `SafeStop`), UTF-8, zero-padded.
    pub detail: [u8; DETAIL_LEN],
}

impl Default for Control {
    fn default() -> Self {
        Self {
            seq: 0,
            t0_ns: 0,
            kind: ControlKind::None,
            run: 0,
            controller: 0,
            iterations: 0,
            mode: Mode::Lockstep,
            first_iteration: 0,
            revision: 0,
            carry: 0,
            hold: 0,
            detail: [0; DETAIL_LEN],
        }
    }
}

impl Control {
    /// The run's first iteration (1 unless resumed).
    #[must_use]
    pub fn first(&self) -> u32 {
        self.first_iteration.max(1)
    }

    /// The run's cycles: iterations `first()..=iterations` of `n_samples` each
    /// (a hold: without end, until its `Cut`).
    #[must_use]
    pub fn cycles(&self, n_samples: u64) -> u64 {
        if self.is_hold() {
            return u64::MAX;
        }
        u64::from((self.iterations + 1).saturating_sub(self.first())) * n_samples
    }

    /// A hold run (`hold = 1`).
    #[must_use]
    pub fn is_hold(&self) -> bool {
        self.hold != 0
    }

    /// The cycles of this run when cut after iteration `last` (never more than
    /// it has).
    #[must_use]
    pub fn cycles_to(&self, last: u32, n_samples: u64) -> u64 {
        (u64::from((last + 1).saturating_sub(self.first())) * n_samples).min(self.cycles(n_samples))
    }

    /// Sets `detail` from text, truncated at a character boundary.
    pub fn set_detail(&mut self, text: &str) {
        put_text(&mut self.detail, text);
    }

    /// `detail` as text.
    #[must_use]
    pub fn detail(&self) -> String {
        text_of(&self.detail)
    }
}

/// Where a role is in its life.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub enum RoleState {
    /// Opening its ports.
    #[default]
    Starting,
    /// Every port connected, waiting for a run.
    Ready,
    /// In a run.
    Running,
    /// The run completed (the logger: every sample of it recorded and written).
    Finished,
    /// Stopped by a fault (its own or one it was told of): zero torque, brakes.
    SafeStop,
    /// Exiting.
    Stopped,
}

/// What a role's safe stop was, as data: the supervisor reads the root cause from
/// it (the role it [`blames`](Self::blames)), not from the words of the detail.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub struct StopCause {
    /// What happened.
    pub kind: StopKind,
    /// The role that caused it, if another than the reporter.
    pub blames: Blame,
    /// The cycle at which it happened (0 outside a run's cycles).
    pub cycle: u64,
}

impl StopCause {
    /// A stop of `kind` at `cycle` that blames nobody else: the reporter's own.
    #[must_use]
    pub fn own(kind: StopKind, cycle: u64) -> Self {
        Self {
            kind,
            blames: Blame::Nobody,
            cycle,
        }
    }
}

/// The kinds of safe stop a role reports.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub enum StopKind {
    /// No safe stop.
    #[default]
    None,
    /// The supervisor asked for it (a fault elsewhere).
    Requested,
    /// The start named a controller the config does not have.
    NoController,
    /// The plant woke later than `overrun_limit_ms` (`on_overrun = "safe_stop"`).
    Overrun,
    /// More than `hold_cycles` command misses in a row.
    CommandMisses,
    /// No fresh command for `watchdog_ms` of on-schedule time.
    Watchdog,
    /// More than `hold_cycles` answers of the device lost in a row.
    DeviceLosses,
    /// The device refused to enable or reported a fault (a non-finite or
    /// over-limit command among them).
    DeviceFault,
    /// The control law could not compute a command (e.g. a singular pose).
    ControlLaw,
    /// The measured joints have no pose (the forward kinematics failed).
    Kinematics,
    /// Writing the run's files failed (the logger).
    Writing,
}

/// The role a safe stop blames: [`Role`], or nobody.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub enum Blame {
    /// The reporter's own fault, or one outside the cell's roles.
    #[default]
    Nobody,
    /// The plant.
    Plant,
    /// The controller.
    Controller,
    /// The trajectory generator.
    Trajectory,
    /// The logger.
    Logger,
}

impl Blame {
    /// The role blamed, if any.
    #[must_use]
    pub fn role(self) -> Option<Role> {
        match self {
            Self::Nobody => None,
            Self::Plant => Some(Role::Plant),
            Self::Controller => Some(Role::Controller),
            Self::Trajectory => Some(Role::Trajectory),
            Self::Logger => Some(Role::Logger),
        }
    }
}

impl From<Role> for Blame {
    fn from(r: Role) -> Self {
        match r {
            Role::Plant => Self::Plant,
            Role::Controller => Self::Controller,
            Role::Trajectory => Self::Trajectory,
            Role::Logger => Self::Logger,
        }
    }
}

/// Length of [`Status::detail`].
pub const DETAIL_LEN: usize = 384;

/// A role's heartbeat and report (`status`), published every heartbeat period.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct Status {
    /// Who.
    pub role: Role,
    /// Its process id.
    pub pid: u32,
    /// Increases with every status.
    pub seq: u64,
    /// CLOCK_MONOTONIC at publication (ns).
    pub time_ns: u64,
    /// Where it is.
    pub state: RoleState,
    /// The run it is in (or last was).
    pub run: u32,
    /// Last cycle it handled in that run (the logger: last cycle recorded + 1).
    pub cycle: u64,
    /// Cycles of the run this role has completed: the supervisor judges a role by
    /// this count advancing where work waits for it. Plant: cycles applied;
    /// controller: states answered (or skipped); trajectory: setpoints published;
    /// logger: cycles recorded.
    pub done: u64,
    /// Plant: states published in the run (`done`, or `done` + 1 while it waits
    /// for the command of the last one); 0 for the other roles.
    pub published: u64,
    /// Logger: items its `run.mcap` writer has written in the session: its
    /// progress while it waits for a slow disk (it then takes no samples).
    pub written: u64,
    /// Logger: samples lost so far in this session, by sequence number.
    pub lost: u64,
    /// Plant: command misses in this run (no `Command n` within the deadline).
    pub command_misses: u64,
    /// Plant: overruns in this run (woke after a cycle's slot had passed).
    pub overruns: u64,
    /// Plant: cycles skipped by those overruns.
    pub skipped_cycles: u64,
    /// Timer slack granted (ns), −1 not requested, −2 refused.
    pub granted_slack_ns: i64,
    /// Logger: last completed iteration and its RMSE x, z (mm), for progress.
    pub last_iteration: u32,
    /// CPU it is pinned to, −1 not requested, −2 refused.
    pub granted_cpu: i32,
    /// SCHED_FIFO priority granted, −1 not requested, −2 refused.
    pub granted_fifo: i32,
    /// mlockall: −1 not requested, 0 refused, 1 granted.
    pub granted_mlock: i32,
    /// The core this role keeps awake (`[process.<role>] keep_awake`), −1 not
    /// requested, −2 refused, −3 `auto` declined (the host's CPU quota), −4
    /// `auto` without the supervisor's probe.
    pub granted_awake: i32,
    /// Plant: the last iteration of a run it was asked to cut (`Cut` with 0):
    /// the one it was in; 0 while not cut.
    pub ends_after: u32,
    /// RMSE x of `last_iteration` (mm).
    pub last_rmse_x_mm: f64,
    /// RMSE z of `last_iteration` (mm).
    pub last_rmse_z_mm: f64,
    /// What its last safe stop was, as data (`StopKind::None` if none).
    pub cause: StopCause,
    /// Why it stopped, UTF-8, zero-padded.
    pub detail: [u8; DETAIL_LEN],
}

impl Default for Status {
    fn default() -> Self {
        Self {
            role: Role::Plant,
            pid: 0,
            seq: 0,
            time_ns: 0,
            state: RoleState::Starting,
            run: 0,
            cycle: 0,
            done: 0,
            published: 0,
            written: 0,
            lost: 0,
            command_misses: 0,
            overruns: 0,
            skipped_cycles: 0,
            granted_slack_ns: -1,
            last_iteration: 0,
            granted_cpu: -1,
            granted_fifo: -1,
            granted_mlock: -1,
            granted_awake: -1,
            ends_after: 0,
            last_rmse_x_mm: 0.0,
            last_rmse_z_mm: 0.0,
            cause: StopCause::default(),
            detail: [0; DETAIL_LEN],
        }
    }
}

impl Status {
    /// Records a safe stop: its cause as data, and in words in `detail`.
    pub fn set_stop(&mut self, cause: StopCause, text: &str) {
        self.cause = cause;
        self.set_detail(text);
    }

    /// Clears the last safe stop (a new run begins).
    pub fn clear_stop(&mut self) {
        self.cause = StopCause::default();
        self.set_detail("");
    }

    /// Sets `detail` from text, truncated at a character boundary.
    pub fn set_detail(&mut self, text: &str) {
        put_text(&mut self.detail, text);
    }

    /// `detail` as text.
    #[must_use]
    pub fn detail(&self) -> String {
        text_of(&self.detail)
    }
}

/// What an operator's change is (`deltacell set`, `switch`, `hold`, `resume`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
pub enum ChangeKind {
    /// New values of keys that may change in a running cell.
    #[default]
    Set,
    /// Another `[[controller]]` of the config takes over.
    Switch,
    /// The robot held at the path's start.
    Hold,
    /// The iterations go on after a hold.
    Resume,
}

impl ChangeKind {
    /// As the commands and the records spell it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Set => "set",
            Self::Switch => "switch",
            Self::Hold => "hold",
            Self::Resume => "resume",
        }
    }
}

/// Length of [`Parameters::settings`].
pub const SETTINGS_LEN: usize = 2048;

/// An operator's change, as the supervisor published it before the run it
/// takes effect in (`supervisor/parameters`): revision `revision` of the
/// cell's settings. Every role reads the settings of the revision its `Start`
/// names; the logger records each one in `run.mcap`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
pub struct Parameters {
    /// Increases with every change (the revision too, but a hold's is kept).
    pub seq: u64,
    /// CLOCK_MONOTONIC at publication (ns).
    pub time_ns: u64,
    /// The revision of the settings, from 1 (0: the config as it began).
    pub revision: u32,
    /// What the change was.
    pub kind: ChangeKind,
    /// The first iteration it is in force in.
    pub from_iteration: u32,
    /// The controller (config index) in force from then.
    pub controller: u32,
    /// 1 if a model-based ILC gain was set past the theorem's check (`--unchecked`).
    pub unchecked: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The change as the operator gave it (`controller.mbilc.kp=601`, `mbilc`),
    /// UTF-8, zero-padded.
    pub change: [u8; DETAIL_LEN],
    /// Every operator's setting in force, one `KEY=VALUE` a line, UTF-8,
    /// zero-padded: what a role applies over the config (after its `--set`).
    pub settings: [u8; SETTINGS_LEN],
}

impl Default for Parameters {
    fn default() -> Self {
        Self {
            seq: 0,
            time_ns: 0,
            revision: 0,
            kind: ChangeKind::Set,
            from_iteration: 0,
            controller: 0,
            unchecked: 0,
            reserved: 0,
            change: [0; DETAIL_LEN],
            settings: [0; SETTINGS_LEN],
        }
    }
}

impl Parameters {
    /// `change` as text.
    #[must_use]
    pub fn change(&self) -> String {
        text_of(&self.change)
    }

    /// `settings` as text.
    #[must_use]
    pub fn settings(&self) -> String {
        text_of(&self.settings)
    }

    /// Sets `change`, truncated at a character boundary.
    pub fn set_change(&mut self, text: &str) {
        put_text(&mut self.change, text);
    }

    /// Sets `settings`; `false` (and nothing set) if they do not fit.
    pub fn set_settings(&mut self, text: &str) -> bool {
        if text.len() > SETTINGS_LEN {
            return false;
        }
        put_text(&mut self.settings, text);
        true
    }
}

fn put_text(buf: &mut [u8], text: &str) {
    buf.fill(0);
    let mut end = text.len().min(buf.len());
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    buf[..end].copy_from_slice(&text.as_bytes()[..end]);
}

fn text_of(buf: &[u8]) -> String {
    let end = buf.iter().position(|b| *b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}
