//! The plant side of the cell, for any [`Device`]: the cell's clock. Publishes the
//! state of cycle n, waits for the command of cycle n (lockstep: as long as it
//! takes; realtime: until `command_deadline_us` after the state's publication),
//! checks it and hands it to the device for the period. In realtime it keeps the
//! kinds of lateness apart ([`deltacell_runtime::lateness`]): a stall of its own is
//! an overrun (cycles skipped, the run goes on), a late command a miss, a lost
//! answer of the device a device loss, a long silence the watchdog.

use std::mem::MaybeUninit;

use deltacell_msgs::{
    Applied, Blame, Command, Control, LinkEvents, Mode, PlantState, Role, RoleState,
    SKIPPED_DEVICE, SKIPPED_FIRST, SKIPPED_MORE, Setpoint, Stamp, Status, StopCause, StopKind,
    topic,
};
use deltacell_sim::{PlantError, check_command};
use nalgebra::Vector3;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::prelude::ipc;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::port_factory::publish_subscribe;

use deltacell_config::{Scenario, TimingSpec, WaitStrategy};

use deltacell_runtime::RoleError;
use deltacell_runtime::context::{Interrupt, RoleContext, SPIN_CHECKS, Waker, wake};
use deltacell_runtime::lateness::{Lateness, LatenessStop, Schedule, Wake};
use deltacell_runtime::{monotonic_ns, sleep_until_ns, spin_until_ns};

use crate::device::{CycleCost, Device, DeviceFault, Joints, LinkCounters};

/// Why a run of the plant ended.
enum Outcome {
    Finished,
    Stopped,
    SafeStop(StopCause, String),
    Shutdown,
}

impl Outcome {
    fn safe_stop((cause, text): (StopCause, String)) -> Self {
        Self::SafeStop(cause, text)
    }
}

/// Why the cycles of a run stopped before its end: how the run ends, or an error
/// of the cell's wire (which ends the role at once, without the run's end).
type Halt = deltacell_runtime::Halt<Outcome, RoleError>;

/// A safe stop of the run, from its cause and text.
fn halt(stop: (StopCause, String)) -> Halt {
    Halt::End(Outcome::safe_stop(stop))
}

type Service<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
type Loaned = SampleMutUninit<ipc::Service, MaybeUninit<PlantState>, ()>;

/// Runs the plant role of `scenario` with `device` until shutdown: every run of
/// the session, each between `device.enable` and `device.disable`.
///
/// # Errors
/// Setup errors (iceoryx2, peers not connecting).
pub fn run(
    mut ctx: RoleContext,
    scenario: &Scenario,
    device: &mut dyn Device,
) -> Result<(), RoleError> {
    let plant = Plant::open(&ctx, scenario)?;
    // What one period of the device costs on this machine, timed before any cycle.
    let cost = device.cycle_cost();
    ctx.wait_connected(|| plant.connected())?;
    while let Some(start) = ctx.next_start()? {
        // An operator's revision (the disturbance, the payload): the device
        // takes it before it is enabled for the run.
        match scenario.for_run(&mut ctx, &start) {
            Ok(revised) => device.revise(&revised),
            Err(why) => {
                ctx.status.run = start.run;
                ctx.status.set_stop(
                    stop_cause(StopKind::DeviceFault, Blame::Nobody, 0),
                    &why.to_string(),
                );
                ctx.report(RoleState::SafeStop);
                continue;
            }
        }
        let Some(mut r) = plant.begin_run(&mut ctx, device, &start, &cost)? else {
            continue;
        };
        let cycles = {
            let on = Enabled(&mut *device);
            plant.cycles(&mut ctx, &mut *on.0, &mut r)
        }; // Torque off here, however the cycles ended: a wire error or a panic too.
        let outcome = match cycles {
            Ok(()) => Outcome::Finished,
            Err(Halt::End(o)) => o,
            Err(Halt::Wire(e)) => return Err(e),
        };
        if end_run(&mut ctx, &r.lateness, outcome) {
            break;
        }
    }
    ctx.report(RoleState::Stopped);
    Ok(())
}

/// The plant's ports, and what the scenario fixes for the whole session.
struct Plant {
    state_svc: Service<PlantState>,
    command_svc: Service<Command>,
    applied_svc: Service<Applied>,
    state_pub: Publisher<ipc::Service, PlantState, ()>,
    applied_pub: Publisher<ipc::Service, Applied, ()>,
    command_sub: Subscriber<ipc::Service, Command, ()>,
    status_sub: Subscriber<ipc::Service, Status, ()>,
    /// Watched, never waited for: a miss can then name a starved controller's cause.
    setpoint_sub: Subscriber<ipc::Service, Setpoint, ()>,
    wake_controller: Option<Waker>,
    wake_trajectory: Option<Waker>,
    /// The trajectory is woken every this many cycles.
    trajectory_every: u64,
    controller_tt: bool,
    plant_tt: bool,
    /// Realtime: polls for the command (else sleeps on its bell until it comes).
    polls_for_command: bool,
    margin_ns: u64,
    /// Where every iteration starts (the path's first sample).
    q0: Vector3<f64>,
    qd0: Vector3<f64>,
    n_samples: usize,
    h_ns: u64,
    period_s: f64,
    timing: TimingSpec,
    command_limit: f64,
    /// Lockstep: the plant never outruns the logger by more than this many cycles.
    lag_limit: u64,
}

impl Plant {
    /// Opens the plant's topics, ports and wake-ups.
    fn open(ctx: &RoleContext, scenario: &Scenario) -> Result<Self, RoleError> {
        let (cell, node, spec) = (&ctx.cell, &ctx.node, &ctx.spec);
        let state_svc = cell.open(node, topic::STATE)?;
        let command_svc = cell.open(node, topic::COMMAND)?;
        let applied_svc = cell.open(node, topic::APPLIED)?;
        let state_pub = state_svc.publisher_builder().create()?;
        let applied_pub = applied_svc.publisher_builder().create()?;
        let command_sub = command_svc.subscriber_builder().create()?;
        let status_sub = cell.subscriber(node, topic::STATUS)?;
        let setpoint_sub = cell.subscriber(node, topic::SETPOINT)?;
        let wake_controller = ctx.waker(Role::Controller);
        let wake_trajectory = ctx.waker(Role::Trajectory);
        let first = scenario.references.as_slice()[0];
        Ok(Self {
            state_svc,
            command_svc,
            applied_svc,
            state_pub,
            applied_pub,
            command_sub,
            status_sub,
            setpoint_sub,
            wake_controller,
            wake_trajectory,
            // The trajectory runs `setpoint_lead` cycles ahead: woken every half
            // lead, it publishes half a lead of setpoints at once, and the plant
            // pays for one (cross-core) wake-up per half lead instead of one per
            // cycle.
            trajectory_every: u64::from(spec.timing.setpoint_lead / 2).max(1),
            controller_tt: spec.process(Role::Controller).wait == WaitStrategy::TimeTriggered,
            plant_tt: ctx.wait == WaitStrategy::TimeTriggered,
            polls_for_command: spec.plant_polls_for_command(),
            margin_ns: ctx.spin_margin_ns(),
            q0: first.q,
            qd0: first.qd,
            n_samples: scenario.references.len(),
            h_ns: spec.timing.period_ns,
            period_s: scenario.period,
            timing: spec.timing,
            command_limit: scenario.plant.command_limit,
            lag_limit: (spec.timing.logger_buffer / 2) as u64,
        })
    }

    /// Every peer the plant waits for has its port.
    fn connected(&self) -> bool {
        self.state_svc.dynamic_config().number_of_subscribers() >= 3
            && self.applied_svc.dynamic_config().number_of_subscribers() >= 1
            && self.command_svc.dynamic_config().number_of_publishers() >= 1
    }

    /// A run's start: the status reset, the device enabled, the samples of an
    /// earlier run dropped, the schedule set. `None` if the run was refused (a
    /// period too short for the device, a device that cannot be enabled): it is
    /// reported in safe stop at once.
    fn begin_run(
        &self,
        ctx: &mut RoleContext,
        device: &mut dyn Device,
        start: &Control,
        cost: &CycleCost,
    ) -> Result<Option<Run>, RoleError> {
        let realtime = start.mode == Mode::Realtime;
        ctx.status.run = start.run;
        ctx.status.cycle = 0;
        ctx.status.done = 0;
        ctx.status.published = 0;
        ctx.status.ends_after = 0;
        let lateness = Lateness::new(&self.timing, self.h_ns);
        show(&mut ctx.status, &lateness);
        ctx.status.clear_stop();
        // Drop commands and setpoints of an earlier run (before the device is
        // enabled: nothing may return between its enable and the cycles' guard).
        while self.command_sub.receive()?.is_some() {}
        while self.setpoint_sub.receive()?.is_some() {}
        if let Err(why) = self.refusal(device, realtime, cost) {
            ctx.status
                .set_stop(stop_cause(StopKind::DeviceFault, Blame::Nobody, 0), &why);
            ctx.report(RoleState::SafeStop);
            return Ok(None);
        }
        ctx.report(RoleState::Running);
        // The supervisor's t0 (every role knows the schedule); 50 ms out otherwise.
        let t0_ns = if start.t0_ns > 0 {
            start.t0_ns
        } else {
            monotonic_ns() + 50_000_000
        };
        Ok(Some(Run {
            run: start.run,
            realtime,
            iterations: start.iterations,
            first: start.first(),
            hold: start.is_hold(),
            schedule: Schedule {
                t0_ns,
                h_ns: self.h_ns,
            },
            // Time-triggered peers poll on the schedule: nobody notifies them.
            notify_controller: !(realtime && self.controller_tt),
            spin_for_command: realtime && self.polls_for_command,
            lateness,
            n: 0,
            held: Vector3::zeros(),
            logger_cycle: 0,
            resume: 0,
            last_setpoint: None,
            link: device.counters(),
            unknown: false,
        }))
    }

    /// Why the device cannot run this one, if so; else it is enabled. The device's
    /// own work must leave half the period for the wake-up and the round trip, or
    /// it cannot keep the schedule whatever the controller does.
    fn refusal(
        &self,
        device: &mut dyn Device,
        realtime: bool,
        cost: &CycleCost,
    ) -> Result<(), String> {
        if realtime && 2 * cost.ns > self.h_ns {
            return Err(format!(
                "`cell.period_s` = {} s is too short for this plant: {}, more than half the {:.0} µs period; lengthen the period{}",
                self.period_s,
                cost.what,
                self.h_ns as f64 * 1e-3,
                if cost.what.contains("cell.substeps") {
                    " or lower the substeps"
                } else {
                    ""
                },
            ));
        }
        if let Err(e) = device.enable(realtime) {
            let why = format!("{}: cannot enable: {e}", device.name());
            device.disable();
            return Err(why);
        }
        Ok(())
    }

    /// Every cycle of the run, iteration by iteration, each homed first; a hold's
    /// at the path's start (iteration 0) until its `Cut`. An operator's change
    /// (a `Cut`) ends the run after the iteration in progress, which the plant
    /// names in its status for every other role to end there too.
    fn cycles(
        &self,
        ctx: &mut RoleContext,
        device: &mut dyn Device,
        r: &mut Run,
    ) -> Result<(), Halt> {
        if r.hold {
            let mut joints = match device.begin_iteration(0, &self.q0, &self.qd0) {
                Ok(j) => j,
                Err(e) => return Err(halt(fault(device, &e, r.n, 0, 0))),
            };
            while ctx.cut.is_none() {
                self.cycle(ctx, device, r, (0, 0), &mut joints)?;
            }
            return Ok(());
        }
        device.resume_at(r.first, self.n_samples);
        for k in r.first..=r.iterations {
            let mut joints = match device.begin_iteration(k, &self.q0, &self.qd0) {
                Ok(j) => j,
                Err(e) => return Err(halt(fault(device, &e, r.n, k, 0))),
            };
            r.unknown = false;
            for i in 0..self.n_samples {
                self.cycle(ctx, device, r, (k, i), &mut joints)?;
                if ctx.cut == Some(0) {
                    // The iteration in progress is the run's last: said at once.
                    ctx.cut = Some(k);
                    ctx.status.ends_after = k;
                    ctx.report(RoleState::Running);
                }
            }
            if ctx.cut.is_some_and(|last| last > 0 && k >= last) {
                return Ok(());
            }
        }
        Ok(())
    }

    /// Cycle n at sample `i` of iteration `k`: the wake-up, the state, the command
    /// (awaited only for a live cycle), the torque decided and checked, the
    /// device's period, the applied torque and the status.
    fn cycle(
        &self,
        ctx: &mut RoleContext,
        device: &mut dyn Device,
        r: &mut Run,
        (k, i): (u32, usize),
        joints: &mut Joints,
    ) -> Result<(), Halt> {
        if !r.realtime {
            self.pace_to_logger(ctx, r)?;
        }
        let n = r.n;
        let woke = self.wake(r, device, k, i)?;
        let kind = woke.kind;
        let stamp = self.publish_state(ctx, r, (k, i), joints, woke)?;
        let mut heard = if kind == Kind::Live {
            self.await_command(ctx, r, &stamp)?
        } else {
            // The stall covered this period, or the state is unknown: the robot
            // moves on under the held command; the state is for the record only.
            Heard::default()
        };
        let received = monotonic_ns();
        heard.received_ns = received;
        // Off the round trip: which setpoints exist (a miss names a starved
        // controller's cause).
        while let Some(sp) = self.setpoint_sub.receive()? {
            if sp.stamp.run == r.run {
                r.last_setpoint = Some((sp.stamp.cycle, sp.stamp.time_ns));
            }
        }
        // The trajectory runs ahead: its wake-up stays off the round trip.
        if n.is_multiple_of(self.trajectory_every) {
            wake(&self.wake_trajectory);
        }
        let tau = match decide(kind, heard.tau, r.held, &mut r.lateness, self.command_limit) {
            Ok(tau) => tau,
            Err(Refused::Lateness(stop)) => {
                let starved = starvation(r.last_setpoint, n, received);
                return Err(halt(stop_reason(stop, device, n, k, i, Some(starved))));
            }
            Err(Refused::Check(e)) => return Err(halt(fault(device, &e.into(), n, k, i))),
        };
        let period = self.exchange(r, device, (k, i), &tau, received, joints)?;
        self.publish_applied(r, device, &stamp, kind, &heard, &period)?;
        ctx.status.cycle = n;
        ctx.status.done = n + 1;
        show(&mut ctx.status, &r.lateness);
        ctx.heartbeat();
        r.n += 1;
        Ok(())
    }

    /// Lockstep: never outrun the logger by more than half its buffer.
    fn pace_to_logger(&self, ctx: &mut RoleContext, r: &mut Run) -> Result<(), Halt> {
        while r.n.saturating_sub(r.logger_cycle) > self.lag_limit {
            while let Some(s) = self.status_sub.receive()? {
                if s.role == Role::Logger && s.run == r.run {
                    r.logger_cycle = s.cycle;
                }
            }
            ctx.heartbeat();
            if let Some(i) = ctx.interruption()? {
                return Err(Halt::End(outcome_of(i)));
            }
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        Ok(())
    }

    /// Realtime, a cycle no overrun covers: sleeps to its deadline (time-triggered:
    /// to the deadline less the margin, loans the state's sample, spins the rest)
    /// and judges the wake-up ([`Lateness::on_wake`]). Then what the cycle is, and
    /// how late against its deadline.
    fn wake(&self, r: &mut Run, device: &dyn Device, k: u32, i: usize) -> Result<Woke, Halt> {
        let n = r.n;
        let deadline = r.schedule.due(n);
        let mut late = 0i64;
        let mut found_overrun = false;
        let mut loaned = None;
        if r.realtime && n >= r.resume {
            if self.plant_tt {
                sleep_until_ns(deadline.saturating_sub(self.margin_ns));
                // The state's sample is loaned before the spin: after a period
                // asleep the publisher's memory is cold, and its first touch
                // would sit on the round trip.
                loaned = Some(self.state_pub.loan_uninit()?);
                spin_until_ns(deadline);
            } else {
                sleep_until_ns(deadline);
            }
            let now = monotonic_ns();
            late = now as i64 - deadline as i64;
            match r.lateness.on_wake(&r.schedule, n, now) {
                Ok(Wake::OnTime) => {}
                Ok(Wake::Overrun { resume }) => {
                    r.resume = resume;
                    found_overrun = true;
                }
                Err(stop) => return Err(halt(stop_reason(stop, device, n, k, i, None))),
            }
        }
        let kind = Kind::of(r.realtime, n, r.resume, found_overrun, r.unknown);
        if kind == Kind::Covered {
            // Covered by an earlier overrun: how far past its deadline.
            late = monotonic_ns() as i64 - deadline as i64;
        }
        Ok(Woke { kind, late, loaned })
    }

    /// Publishes the state of cycle n (in the sample loaned before the spin, if
    /// any); its stamp is the cycle's.
    fn publish_state(
        &self,
        ctx: &mut RoleContext,
        r: &Run,
        (k, i): (u32, usize),
        joints: &Joints,
        woke: Woke,
    ) -> Result<Stamp, Halt> {
        let stamp = Stamp {
            cycle: r.n,
            seq: r.n,
            time_ns: monotonic_ns(),
            iteration: k,
            sample: i as u32,
            run: r.run,
            reserved: 0,
        };
        let sample = match woke.loaned {
            Some(s) => s,
            None => self.state_pub.loan_uninit()?,
        };
        sample
            .write_payload(PlantState {
                stamp,
                t: joints.t,
                q: joints.q.into(),
                qd: joints.qd.into(),
                wake_late_ns: woke.late,
                skipped: woke.kind.code(),
                reserved: 0,
            })
            .send()?;
        ctx.status.published = r.n + 1;
        Ok(stamp)
    }

    /// Waits for Command n (after waking the controller unless it polls), until
    /// the deadline counted from the state's publication (lockstep: as long as it
    /// takes), handling control and heartbeats meanwhile.
    fn await_command(&self, ctx: &mut RoleContext, r: &Run, stamp: &Stamp) -> Result<Heard, Halt> {
        if r.notify_controller {
            wake(&self.wake_controller);
        }
        let deadline = if r.realtime {
            stamp.time_ns + self.timing.command_deadline_ns
        } else {
            u64::MAX
        };
        let mine = |c: &Command| c.stamp.run == r.run && c.stamp.cycle == r.n;
        let mut heard = Heard::default();
        let mut polls = 0u32;
        loop {
            while let Some(c) = self.command_sub.receive()? {
                if mine(&c) {
                    heard = Heard::of(&c);
                }
            }
            if heard.tau.is_some() {
                return Ok(heard);
            }
            if monotonic_ns() >= deadline {
                // A command published before the deadline is in shared memory
                // now: one last look.
                let last = self.command_sub.receive()?;
                return Ok(last.filter(|c| mine(c)).map_or(heard, |c| Heard::of(&c)));
            }
            // Spinning, the control topic is looked at every SPIN_CHECKS polls:
            // the command poll stays tight.
            polls = polls.wrapping_add(1);
            if !r.spin_for_command || polls.is_multiple_of(SPIN_CHECKS) {
                if let Some(i) = ctx.interruption()? {
                    return Err(Halt::End(outcome_of(i)));
                }
                ctx.heartbeat();
            }
            if r.spin_for_command {
                std::hint::spin_loop();
            } else {
                ctx.wait_step(stamp.time_ns, deadline);
            }
        }
    }

    /// The device's period under `tau`, answered by the time the next cycle is
    /// due (realtime; a late cycle of an overrun's burst gets one period). A lost
    /// answer leaves the next state unknown ([`Lateness::on_device_lost`]).
    fn exchange(
        &self,
        r: &mut Run,
        device: &mut dyn Device,
        (k, i): (u32, usize),
        tau: &Vector3<f64>,
        received: u64,
        joints: &mut Joints,
    ) -> Result<Period, Halt> {
        let n = r.n;
        let answer_by = if r.realtime {
            r.schedule.due(n + 1).max(received + self.h_ns) - self.margin_ns
        } else {
            u64::MAX
        };
        let exchange = match device.exchange(n, tau, answer_by) {
            Ok(x) => x,
            Err(e) => return Err(halt(fault(device, &e, n, k, i))),
        };
        r.held = *tau;
        r.unknown = exchange.is_none();
        match exchange {
            Some(x) => {
                *joints = x.next;
                r.lateness.on_device_answer();
                Ok(Period {
                    applied: x.applied,
                    limited: x.limited,
                    round_trip_ns: x.round_trip_ns,
                })
            }
            None => match r.lateness.on_device_lost() {
                Ok(()) => Ok(Period {
                    applied: *tau,
                    limited: false,
                    round_trip_ns: 0,
                }),
                Err(stop) => Err(halt(stop_reason(stop, device, n, k, i, None))),
            },
        }
    }

    /// Publishes what cycle n applied (stamped when the command was received), and
    /// the link's events since the last cycle.
    fn publish_applied(
        &self,
        r: &mut Run,
        device: &dyn Device,
        stamp: &Stamp,
        kind: Kind,
        heard: &Heard,
        period: &Period,
    ) -> Result<(), Halt> {
        let received = heard.received_ns;
        let now_link = device.counters();
        self.applied_pub.send_copy(Applied {
            stamp: Stamp {
                time_ns: received,
                ..*stamp
            },
            tau: period.applied.into(),
            limited: u32::from(period.limited),
            command_missed: u32::from(kind == Kind::Live && heard.tau.is_none()),
            round_trip_ns: if heard.tau.is_some() {
                received - stamp.time_ns
            } else {
                0
            },
            skipped: u32::from(kind.skipped()),
            device_lost: u32::from(r.unknown),
            command_sent_ns: heard.sent_ns,
            device_round_trip_ns: period.round_trip_ns,
            link: link_events(&r.link, &now_link),
        })?;
        r.link = now_link;
        Ok(())
    }
}

/// An enabled device, disabled when this is dropped: torque off at the end of
/// every run, whichever way its cycles end (finished, a fault, a wire error
/// returned, a panic unwinding).
struct Enabled<'d>(&'d mut dyn Device);

impl Drop for Enabled<'_> {
    fn drop(&mut self) {
        self.0.disable();
    }
}

/// The run's end reported (its device is disabled already). True on a
/// shutdown: the session ends.
fn end_run(ctx: &mut RoleContext, lateness: &Lateness, outcome: Outcome) -> bool {
    show(&mut ctx.status, lateness);
    match outcome {
        Outcome::Finished | Outcome::Stopped => ctx.report(RoleState::Finished),
        Outcome::SafeStop(cause, why) => {
            ctx.status.set_stop(cause, &why);
            ctx.report(RoleState::SafeStop);
        }
        Outcome::Shutdown => return true,
    }
    false
}

/// One run's state, from its start to its end.
struct Run {
    run: u32,
    realtime: bool,
    iterations: u32,
    /// The first iteration (1 unless the controller resumed from its memory).
    first: u32,
    /// A hold (`deltacell hold`): cycles without iteration until a `Cut`.
    hold: bool,
    schedule: Schedule,
    /// Time-triggered peers poll on the schedule: nobody notifies them.
    notify_controller: bool,
    /// Realtime: the plant spins for the command (time-triggered, the controller
    /// on another core).
    spin_for_command: bool,
    lateness: Lateness,
    /// The cycle under way, numbered through the run.
    n: u64,
    /// The torque applied last: held on a miss, a skipped cycle, an unknown state.
    held: Vector3<f64>,
    /// The logger's last cycle seen (lockstep).
    logger_cycle: u64,
    /// The first cycle the last overrun lets wake again (cycles before it are
    /// skipped).
    resume: u64,
    /// The last setpoint seen: (cycle, time published).
    last_setpoint: Option<(u64, u64)>,
    /// The device's link counters at the last cycle's end.
    link: LinkCounters,
    /// The device's answer to the previous cycle was lost: this cycle's state is
    /// the last known, its command the held one.
    unknown: bool,
}

/// What a cycle is, once the plant woke for it (or an overrun covered it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// On schedule, the state known: its command is awaited.
    Live,
    /// The device's answer to the last cycle was lost: the state published is the
    /// last known, the command the held one.
    Unknown,
    /// The wake-up for this cycle found an overrun: skipped, first of its stall.
    Overrun,
    /// Skipped: an earlier overrun's stall covered its slot.
    Covered,
}

impl Kind {
    /// Cycle `n`'s kind: skipped while an overrun covers it (realtime, before
    /// `resume`; the first if its own wake-up found the overrun), else unknown if
    /// the device's last answer was lost, else live. Lockstep skips nothing.
    fn of(realtime: bool, n: u64, resume: u64, found_overrun: bool, unknown: bool) -> Self {
        match (realtime && n < resume, found_overrun, unknown) {
            (true, true, _) => Self::Overrun,
            (true, false, _) => Self::Covered,
            (false, _, true) => Self::Unknown,
            (false, _, false) => Self::Live,
        }
    }

    /// Skipped by an overrun.
    fn skipped(self) -> bool {
        matches!(self, Self::Overrun | Self::Covered)
    }

    /// `PlantState::skipped` on the wire.
    fn code(self) -> u32 {
        match self {
            Self::Live => 0,
            Self::Unknown => SKIPPED_DEVICE,
            Self::Overrun => SKIPPED_FIRST,
            Self::Covered => SKIPPED_MORE,
        }
    }
}

/// The wake-up of one cycle: its kind, how late the plant woke (ns, negative if
/// early), and the state's sample if it was loaned before the spin.
struct Woke {
    kind: Kind,
    late: i64,
    loaned: Option<Loaned>,
}

/// Command n as the plant received it, if it did: its torque, when the
/// controller published it (0 if none came), and when the wait for it ended.
#[derive(Debug, Clone, Copy, Default)]
struct Heard {
    tau: Option<[f64; 3]>,
    sent_ns: u64,
    received_ns: u64,
}

impl Heard {
    fn of(c: &Command) -> Self {
        Self {
            tau: Some(c.tau),
            sent_ns: c.stamp.time_ns,
            received_ns: 0,
        }
    }
}

/// What the device did over the period.
struct Period {
    applied: Vector3<f64>,
    limited: bool,
    round_trip_ns: u64,
}

/// Why the plant refuses to go on with a cycle's torque.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Refused {
    /// Too many misses in a row, or the watchdog.
    Lateness(LatenessStop),
    /// The torque is non-finite or beyond `[plant] command_limit`.
    Check(PlantError),
}

/// The torque for the period, and its accounting. A live cycle applies the
/// command that came ([`Lateness::on_command`]) or holds the last torque for a
/// miss ([`Lateness::on_miss`], which may stop the run); a skipped cycle holds it
/// ([`Lateness::on_skipped`]), as does an unknown one (no miss: no command was
/// awaited). Whatever its source, the torque must pass the contract's check: no
/// device sees a torque it must refuse.
fn decide(
    kind: Kind,
    command: Option<[f64; 3]>,
    held: Vector3<f64>,
    lateness: &mut Lateness,
    limit: f64,
) -> Result<Vector3<f64>, Refused> {
    let tau = match (kind, command) {
        (Kind::Live, Some(t)) => {
            lateness.on_command();
            Vector3::from(t)
        }
        (Kind::Live, None) => {
            lateness.on_miss().map_err(Refused::Lateness)?;
            held
        }
        (Kind::Overrun | Kind::Covered, _) => {
            lateness.on_skipped();
            held
        }
        (Kind::Unknown, _) => held,
    };
    check_command(&tau, limit).map_err(Refused::Check)?;
    Ok(tau)
}

/// What the link saw between two readings of its counters.
fn link_events(before: &LinkCounters, now: &LinkCounters) -> LinkEvents {
    let d = |a: u64, b: u64| b.saturating_sub(a).min(u64::from(u32::MAX)) as u32;
    LinkEvents {
        crc_failures: d(before.crc_failures, now.crc_failures),
        malformed: d(before.malformed, now.malformed),
        wrong_cycle: d(before.wrong_cycle, now.wrong_cycle),
        stale: d(before.stale, now.stale),
        retransmits: d(before.retransmits, now.retransmits),
        reserved: 0,
    }
}

/// The run's lateness counts into the status the supervisor shows.
fn show(status: &mut Status, lateness: &Lateness) {
    status.command_misses = lateness.command_misses;
    status.overruns = lateness.overruns;
    status.skipped_cycles = lateness.skipped_cycles;
}

/// Why a controller missed: it had no setpoint (the trajectory is the cause) or it
/// had one and still did not answer (the controller is).
fn starvation(last_setpoint: Option<(u64, u64)>, n: u64, now: u64) -> String {
    match last_setpoint {
        Some((c, _)) if c >= n => String::new(),
        Some((c, at)) => format!(
            "; controller had no setpoint for cycle {n}: trajectory silent for {} ms (last setpoint: cycle {c})",
            now.saturating_sub(at) / 1_000_000
        ),
        None => {
            format!("; controller had no setpoint for cycle {n}: trajectory sent none this run")
        }
    }
}

/// A stop's cause as data.
fn stop_cause(kind: StopKind, blames: Blame, cycle: u64) -> StopCause {
    StopCause {
        kind,
        blames,
        cycle,
    }
}

/// A lateness safe stop: its cause (the role it blames: a command missing is the
/// controller's fault, or the trajectory's if the controller had no setpoint for
/// it) and its detail, which begins with that role's name (`controller: …`,
/// `trajectory: …`). The supervisor reads the blame: a blamed role it finds
/// silent is the one it reports, as hung, first.
fn stop_reason(
    stop: LatenessStop,
    device: &dyn Device,
    n: u64,
    k: u32,
    i: usize,
    cause: Option<String>,
) -> (StopCause, String) {
    let at = format!("at cycle {n} (iteration {k}, sample {i})");
    let cause = cause.unwrap_or_default();
    let role = if cause.is_empty() {
        Role::Controller
    } else {
        Role::Trajectory
    };
    let blame = role.name();
    let of = |kind, blames| stop_cause(kind, blames, n);
    let text = match stop {
        LatenessStop::Overrun { late_ns, limit_ns } => format!(
            "overrun {at}: the plant woke {:.1} ms late, beyond `timing.overrun_limit_ms` = {:.1} (on_overrun = \"safe_stop\")",
            late_ns as f64 * 1e-6,
            limit_ns as f64 * 1e-6
        ),
        LatenessStop::CommandMisses {
            in_row,
            hold_cycles,
        } => format!(
            "{blame}: {in_row} command misses in a row {at} (hold_cycles = {hold_cycles}){cause}"
        ),
        LatenessStop::DeviceLosses {
            in_row,
            hold_cycles,
        } => format!(
            "{}: {in_row} answers lost in a row {at} (hold_cycles = {hold_cycles})",
            device.name()
        ),
        LatenessStop::Watchdog { stale_ns, limit_ns } => format!(
            "{blame}: watchdog {at}: no fresh command for {:.1} ms of on-schedule time (watchdog_ms = {:.1}){cause}",
            stale_ns as f64 * 1e-6,
            limit_ns as f64 * 1e-6
        ),
    };
    let cause = match stop {
        LatenessStop::Overrun { .. } => of(StopKind::Overrun, Blame::Nobody),
        LatenessStop::CommandMisses { .. } => of(StopKind::CommandMisses, role.into()),
        LatenessStop::DeviceLosses { .. } => of(StopKind::DeviceLosses, Blame::Nobody),
        LatenessStop::Watchdog { .. } => of(StopKind::Watchdog, role.into()),
    };
    (cause, text)
}

fn outcome_of(i: Interrupt) -> Outcome {
    match i {
        Interrupt::SafeStop(_) => Outcome::SafeStop(
            stop_cause(StopKind::Requested, Blame::Nobody, 0),
            "safe stop requested by the supervisor".into(),
        ),
        Interrupt::Shutdown => Outcome::Shutdown,
        Interrupt::Stop(_) => Outcome::Stopped,
    }
}

fn fault(device: &dyn Device, e: &DeviceFault, n: u64, k: u32, i: usize) -> (StopCause, String) {
    let text = format!(
        "safe stop at cycle {n} (iteration {k}, sample {i}): {}: {e}",
        device.name()
    );
    (stop_cause(StopKind::DeviceFault, Blame::Nobody, n), text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::device::Exchange;
    use crate::devices::IdealDevice;

    fn scenario() -> deltacell_config::Scenario {
        deltacell_config::Scenario::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../configs/case1-delta-model.toml"),
        )
        .unwrap()
    }

    fn device() -> IdealDevice {
        IdealDevice::of(&scenario())
    }

    /// An ideal device that counts how often it was disabled.
    struct Counting(IdealDevice, u32);

    impl Device for Counting {
        fn name(&self) -> &str {
            self.0.name()
        }
        fn cycle_cost(&mut self) -> CycleCost {
            self.0.cycle_cost()
        }
        fn enable(&mut self, realtime: bool) -> Result<(), DeviceFault> {
            self.0.enable(realtime)
        }
        fn begin_iteration(
            &mut self,
            k: u32,
            q0: &Vector3<f64>,
            qd0: &Vector3<f64>,
        ) -> Result<Joints, DeviceFault> {
            self.0.begin_iteration(k, q0, qd0)
        }
        fn exchange(
            &mut self,
            cycle: u64,
            torque: &Vector3<f64>,
            answer_by_ns: u64,
        ) -> Result<Option<Exchange>, DeviceFault> {
            self.0.exchange(cycle, torque, answer_by_ns)
        }
        fn disable(&mut self) {
            self.1 += 1;
        }
    }

    /// Torque goes off once at the end of a run's cycles, whichever way they end:
    /// returned (finished, a fault, a wire error) or a panic unwinding.
    #[test]
    fn an_enabled_device_is_disabled_once_however_the_cycles_end() {
        let mut d = Counting(device(), 0);
        d.enable(false).unwrap();
        let ended: Result<(), Halt> = {
            let on = Enabled(&mut d);
            on.0.begin_iteration(1, &Vector3::zeros(), &Vector3::zeros())
                .map(|_| ())
                .map_err(|_| Halt::End(Outcome::Stopped))
        };
        assert!(ended.is_ok());
        assert_eq!(d.1, 1, "disabled when its cycles returned");

        let unwound = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            let _on = Enabled(&mut d);
            panic!("a bug in a cycle");
        }));
        assert!(unwound.is_err());
        assert_eq!(d.1, 2, "disabled while a panic unwound");
    }

    /// The wire's skip codes, cycle by cycle: the wake-up that finds an overrun
    /// skips its own cycle (the first) and the stall covers every cycle up to the
    /// one it resumes at (no command awaited for any); a lost device answer makes
    /// the next cycle's state unknown unless an overrun skips it anyway. Lockstep
    /// skips nothing.
    #[test]
    fn an_overrun_skips_its_own_cycle_and_those_its_stall_covered() {
        let h = 1_000_000;
        let s = Schedule {
            t0_ns: 1_000_000_000,
            h_ns: h,
        };
        let mut lateness = Lateness::new(&scenario().timing, h);
        // Cycle 10 woke 2.5 periods late: 10 and 11 are skipped, 12 (whose slot
        // holds the present) runs at once.
        let Ok(Wake::Overrun { resume }) = lateness.on_wake(&s, 10, s.due(12) + h / 2) else {
            panic!("an overrun");
        };
        let kinds: Vec<Kind> = (10..=12)
            .map(|n| Kind::of(true, n, resume, n == 10, false))
            .collect();
        assert_eq!(kinds, [Kind::Overrun, Kind::Covered, Kind::Live]);
        let codes: Vec<u32> = kinds.iter().map(|k| k.code()).collect();
        assert_eq!(codes, [SKIPPED_FIRST, SKIPPED_MORE, 0]);
        assert!(kinds[..2].iter().all(|k| k.skipped()) && !kinds[2].skipped());
        assert_eq!(
            Kind::of(true, 12, resume, false, true).code(),
            SKIPPED_DEVICE
        );
        assert_eq!(Kind::of(true, 11, resume, false, true), Kind::Covered);
        assert_eq!(Kind::of(false, 11, resume, false, false), Kind::Live);
    }

    /// What the plant applies: a live cycle's command as it came, else the held
    /// torque; a live cycle without its command is a miss, a skipped one a skip,
    /// an unknown one neither; a torque the contract refuses never reaches the
    /// device, and misses past `hold_cycles` stop the run.
    #[test]
    fn a_cycle_applies_its_command_or_holds_the_last_and_counts_why() {
        let mut timing = scenario().timing;
        timing.hold_cycles = 1;
        let mut l = Lateness::new(&timing, 1_000_000);
        let held = Vector3::new(1.0, -2.0, 0.5);
        let limit = 10.0;
        let counts = |l: &Lateness| (l.command_misses, l.skipped_cycles);
        let fresh = Some([3.0, 0.0, -3.0]);
        assert_eq!(
            decide(Kind::Live, fresh, held, &mut l, limit),
            Ok(Vector3::new(3.0, 0.0, -3.0))
        );
        assert_eq!(decide(Kind::Live, None, held, &mut l, limit), Ok(held));
        assert_eq!(counts(&l), (1, 0));
        for kind in [Kind::Overrun, Kind::Covered] {
            assert_eq!(decide(kind, None, held, &mut l, limit), Ok(held));
        }
        assert_eq!(decide(Kind::Unknown, None, held, &mut l, limit), Ok(held));
        assert_eq!(counts(&l), (1, 2));
        for refused in [[f64::NAN, 0.0, 0.0], [0.0, 0.0, -10.5]] {
            assert!(matches!(
                decide(Kind::Live, Some(refused), held, &mut l, limit),
                Err(Refused::Check(_))
            ));
        }
        // The commands above reset the misses in a row: two more stop the run.
        assert_eq!(decide(Kind::Live, None, held, &mut l, limit), Ok(held));
        assert!(matches!(
            decide(Kind::Live, None, held, &mut l, limit),
            Err(Refused::Lateness(LatenessStop::CommandMisses {
                in_row: 2,
                ..
            }))
        ));
    }

    /// The supervisor names the root cause from the data, never the words: a
    /// missing command blames the controller, or the trajectory when the
    /// controller had no setpoint; the plant's own stops blame nobody. The words
    /// still begin with the role blamed.
    #[test]
    fn a_lateness_stop_blames_a_role_as_data_and_names_it_first() {
        let d = device();
        let misses = LatenessStop::CommandMisses {
            in_row: 51,
            hold_cycles: 50,
        };
        let (cause, text) = stop_reason(misses, &d, 9, 1, 9, None);
        assert_eq!(cause.kind, StopKind::CommandMisses);
        assert_eq!(cause.blames.role(), Some(Role::Controller));
        assert_eq!(cause.cycle, 9);
        assert!(text.starts_with("controller: 51 command misses"), "{text}");

        let starved = Some(starvation(Some((8, 0)), 9, 151_000_000));
        let (cause, text) = stop_reason(misses, &d, 9, 1, 9, starved);
        assert_eq!(cause.blames.role(), Some(Role::Trajectory));
        assert!(text.starts_with("trajectory: "), "{text}");
        assert!(text.contains("trajectory silent for 151 ms"), "{text}");

        let watchdog = LatenessStop::Watchdog {
            stale_ns: 20_000_000,
            limit_ns: 20_000_000,
        };
        let (cause, _) = stop_reason(watchdog, &d, 9, 1, 9, None);
        assert_eq!(
            (cause.kind, cause.blames.role()),
            (StopKind::Watchdog, Some(Role::Controller))
        );

        for own in [
            LatenessStop::Overrun {
                late_ns: 300_000_000,
                limit_ns: 100_000_000,
            },
            LatenessStop::DeviceLosses {
                in_row: 6,
                hold_cycles: 5,
            },
        ] {
            let (cause, text) = stop_reason(own, &d, 3, 1, 3, None);
            assert_eq!(cause.blames, Blame::Nobody, "{text}");
        }
        let lost = DeviceFault::Lost {
            silent_ns: 20_000_000,
            limit_ns: 10_000_000,
        };
        let (cause, _) = fault(&d, &lost, 2000, 3, 400);
        assert_eq!(
            (cause.kind, cause.blames, cause.cycle),
            (StopKind::DeviceFault, Blame::Nobody, 2000)
        );
        let Outcome::SafeStop(cause, _) = outcome_of(Interrupt::SafeStop(String::new())) else {
            panic!("a safe stop");
        };
        assert_eq!(cause.kind, StopKind::Requested);
    }
}
