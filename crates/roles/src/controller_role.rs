//! `deltacell controller`: fires cycle n when it holds both `PlantState n` and
//! `Setpoint n` (a join on the cycle number), runs the control law, publishes
//! `Command n`.

use deltacell_config::{Scenario, WaitStrategy};
use deltacell_control::{AnyController, Controller, JointState};
use deltacell_msgs::{
    Command, Control, Mode, PlantState, Role, RoleState, Setpoint, Stamp, StopCause, StopKind,
    topic,
};
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

use std::mem::MaybeUninit;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::PortFactory as _;
use iceoryx2::prelude::ipc;
use iceoryx2::sample_mut_uninit::SampleMutUninit;

use crate::memory_writer::MemoryWriter;
use deltacell_runtime::RoleError;
use deltacell_runtime::context::{Interrupt, RoleContext, SPIN_CHECKS, Waker, wake};
use deltacell_runtime::lateness::Schedule;
use deltacell_runtime::{monotonic_ns, sleep_until_ns};

/// A fault to inject on purpose (tests of the plant contract).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    /// Behave.
    None,
    /// Send a NaN torque at this cycle.
    NanAt(u64),
    /// Send a torque beyond the command limit at this cycle.
    OverLimitAt(u64),
}

/// Setpoints held while waiting for their state: the trajectory runs ahead.
const SETPOINT_SLOTS: usize = 2 * deltacell_config::MAX_SETPOINT_LEAD as usize;

/// Runs the controller role until shutdown.
///
/// # Errors
/// Setup errors (iceoryx2, peers not connecting).
pub fn run(mut ctx: RoleContext, scenario: &Scenario, fault: Fault) -> Result<(), RoleError> {
    let mut ports = Ports::open(&mut ctx)?;
    // Each controller's law as its last run left it: a cut run's law goes on in
    // the next (an operator's change), a switched-to one from where it left.
    let mut laws: Vec<Option<AnyController>> = vec![None; scenario.controllers.len()];
    while let Some(start) = ctx.next_start()? {
        let Some(mut r) = begin_run(&mut ctx, scenario, &mut laws, &mut ports, &start) else {
            continue;
        };
        let mut end = loop {
            if let Some(end) = r.step(&mut ctx, &mut ports, fault)? {
                break end;
            }
        };
        // The memory file whole before the run is reported over.
        if let Some(keeper) = &mut r.keeper
            && let Err(e) = keeper.finish()
            && end == Ended::As(RoleState::Finished)
        {
            ctx.status.set_stop(
                StopCause::own(StopKind::Writing, r.next),
                &format!("memory: {e}"),
            );
            end = Ended::As(RoleState::SafeStop);
        }
        if let Some(index) = r.law {
            laws[index] = Some(r.controller);
        }
        if end == Ended::Shutdown {
            return shutdown(ctx);
        }
        if let Ended::As(state) = end {
            ctx.report(state);
        }
    }
    shutdown(ctx)
}

/// The controller's ports, and the setpoints it holds while their states come.
struct Ports {
    state_sub: Subscriber<ipc::Service, PlantState, ()>,
    setpoint_sub: Subscriber<ipc::Service, Setpoint, ()>,
    command_pub: Publisher<ipc::Service, Command, ()>,
    wake_plant: Option<Waker>,
    /// Realtime: the plant polls for the command (nobody rings it).
    plant_polls: bool,
    /// Setpoints by cycle modulo [`SETPOINT_SLOTS`], and which are filled.
    slots: Box<[Setpoint]>,
    filled: Box<[bool]>,
}

impl Ports {
    /// Opens the topics and ports, and waits for the peers.
    fn open(ctx: &mut RoleContext) -> Result<Self, RoleError> {
        let cell = ctx.cell.clone();
        let state_svc = cell.open(&ctx.node, topic::STATE)?;
        let setpoint_svc = cell.open(&ctx.node, topic::SETPOINT)?;
        let command_svc = cell.open(&ctx.node, topic::COMMAND)?;
        let ports = Self {
            state_sub: state_svc.subscriber_builder().create()?,
            setpoint_sub: setpoint_svc.subscriber_builder().create()?,
            command_pub: command_svc.publisher_builder().create()?,
            wake_plant: ctx.waker(Role::Plant),
            plant_polls: ctx.spec.plant_polls_for_command(),
            slots: vec![Setpoint::default(); SETPOINT_SLOTS].into_boxed_slice(),
            filled: vec![false; SETPOINT_SLOTS].into_boxed_slice(),
        };
        ctx.wait_connected(|| {
            command_svc.dynamic_config().number_of_subscribers() >= 2
                && state_svc.dynamic_config().number_of_publishers() >= 1
                && setpoint_svc.dynamic_config().number_of_publishers() >= 1
        })?;
        Ok(ports)
    }

    /// The setpoint of `cycle`, if it came (it is taken).
    fn take_setpoint(&mut self, cycle: u64) -> Option<Setpoint> {
        let slot = (cycle % SETPOINT_SLOTS as u64) as usize;
        (self.filled[slot] && self.slots[slot].stamp.cycle == cycle).then(|| {
            self.filled[slot] = false;
            self.slots[slot]
        })
    }
}

/// How a run's loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ended {
    /// In this state, reported.
    As(RoleState),
    /// The session ends.
    Shutdown,
}

/// A run's start: its controller built (or carried on, [`Control::carry`]),
/// over the operator's settings of its revision, the status reset; `None`
/// (reported in safe stop) if the config has no such controller.
fn begin_run(
    ctx: &mut RoleContext,
    base: &Scenario,
    laws: &mut [Option<AnyController>],
    ports: &mut Ports,
    start: &Control,
) -> Option<Run> {
    let revised = match base.for_run(ctx, start) {
        Ok(s) => s,
        Err(why) => return refuse(ctx, &why.to_string()),
    };
    let scenario = revised.as_ref();
    let Some(spec) = scenario.controllers.get(start.controller as usize) else {
        ctx.status.set_stop(
            StopCause::own(StopKind::NoController, 0),
            &format!("no controller {} in the config", start.controller),
        );
        ctx.report(RoleState::SafeStop);
        return None;
    };
    let index = start.controller as usize;
    let (controller, keeper) = match law_for_run(scenario, spec, &mut laws[index], start) {
        Ok(law) => law,
        Err(why) => return refuse(ctx, &why),
    };
    ctx.status.run = start.run;
    ctx.status.done = 0;
    ctx.status.clear_stop();
    ctx.report(RoleState::Running);
    ports.filled.fill(false);
    let n_samples = scenario.references.len() as u64;
    let realtime = start.mode == Mode::Realtime;
    Some(Run {
        run: start.run,
        start: *start,
        law: (!start.is_hold()).then_some(index),
        controller,
        keeper,
        iteration: 0,
        n_samples,
        total: start.cycles(n_samples),
        // Time-triggered: poll from spin_margin before each state is due; the
        // plant polls for the command in turn, so nobody notifies anybody.
        // (Without a t0 in Start, from another sender, it waits on events.)
        time_triggered: realtime && ctx.wait == WaitStrategy::TimeTriggered && start.t0_ns > 0,
        notify_plant: !(realtime && ports.plant_polls),
        heartbeat_ns: ctx.spec.timing.heartbeat_ns,
        margin_ns: ctx.spin_margin_ns(),
        schedule: Schedule {
            t0_ns: start.t0_ns,
            h_ns: ctx.spec.timing.period_ns,
        },
        pending: None,
        sent: 0,
        next: 0,
        waited_from: monotonic_ns(),
        warmed: u64::MAX,
        polls: 0,
        loaned: None,
    })
}

/// The law of a run and its memory's writer: a hold's PID; the law this
/// controller left (`last`) carried on with the run's gains ([`Control::carry`]);
/// or a fresh one, from its memory file if it has one.
fn law_for_run(
    scenario: &Scenario,
    spec: &deltacell_config::ControllerSpec,
    last: &mut Option<AnyController>,
    start: &Control,
) -> Result<(AnyController, Option<MemoryWriter>), String> {
    let law = if start.is_hold() {
        // The hold: the robot kept at the path's start by a PID with the
        // nominal gravity; the cell's laws wait, untouched, for the resume.
        (scenario.hold_controller(), None)
    } else {
        let mut controller = scenario.build_controller(spec);
        let carried = match last.as_mut() {
            Some(old) if start.carry != 0 => {
                controller.carry_learning(old);
                true
            }
            _ => false,
        };
        if !carried {
            // A learning memory: taken over (the supervisor checked it and
            // starts the run after it), and kept at every iteration's end.
            let resumed = scenario.resume(spec).map(|r| {
                if let Some(stored) = &r.stored {
                    controller.restore_memory(stored);
                }
                r.first
            });
            match resumed {
                // A switched-to controller starts from its memory wherever the
                // cell is.
                Ok(first)
                    if first == start.first() || spec.memory.is_none() || start.carry != 0 => {}
                Ok(first) => {
                    return Err(format!(
                        "controller {}: its memory starts at iteration {first}, the run at {}",
                        spec.name,
                        start.first()
                    ));
                }
                Err(e) => return Err(e.to_string()),
            }
        }
        let keeper = match spec.memory.as_deref() {
            Some(path) => match MemoryWriter::start(scenario.memory_identity(spec), path) {
                Ok(w) => Some(w),
                Err(e) => return Err(format!("memory writer thread: {e}")),
            },
            None => None,
        };
        (controller, keeper)
    };
    Ok(law)
}

/// A run refused before its first cycle: safe stop, saying why.
fn refuse(ctx: &mut RoleContext, why: &str) -> Option<Run> {
    ctx.status
        .set_stop(StopCause::own(StopKind::NoController, 0), why);
    ctx.report(RoleState::SafeStop);
    None
}

/// One run's state, from its start to its end.
struct Run {
    run: u32,
    /// The run's `Start`.
    start: Control,
    /// Which of the cell's laws this run's is (`None`: a hold's).
    law: Option<usize>,
    controller: AnyController,
    /// Writes the learning memory at each iteration's end (`memory = "FILE"`).
    keeper: Option<MemoryWriter>,
    /// The iteration the controller is in.
    iteration: u32,
    n_samples: u64,
    /// Cycles of the run.
    total: u64,
    time_triggered: bool,
    notify_plant: bool,
    heartbeat_ns: u64,
    margin_ns: u64,
    schedule: Schedule,
    /// A state not answered yet (its setpoint has not come).
    pending: Option<PlantState>,
    /// Commands sent.
    sent: u64,
    /// The next cycle to answer.
    next: u64,
    waited_from: u64,
    /// The cycle whose sample the law's memory was warmed for.
    warmed: u64,
    polls: u32,
    /// Time-triggered: the next command's sample, loaned at the margin wake-up
    /// (after a period asleep the publisher's memory is cold; its first touch
    /// would sit on the round trip).
    loaned: Option<LoanedCommand>,
}

type LoanedCommand = SampleMutUninit<ipc::Service, MaybeUninit<Command>, ()>;

impl Run {
    /// One pass: what came is taken, a state whose setpoint is here is answered,
    /// else the controller waits as its strategy says. `Some` when the run ends.
    fn step(
        &mut self,
        ctx: &mut RoleContext,
        ports: &mut Ports,
        fault: Fault,
    ) -> Result<Option<Ended>, RoleError> {
        self.take_setpoints(ports)?;
        if let Some(end) = self.take_states(ctx, ports)? {
            return Ok(Some(end));
        }
        if let Some(st) = self.pending
            && let Some(sp) = ports.take_setpoint(st.stamp.cycle)
        {
            self.pending = None;
            return self.answer(ctx, ports, &st, &sp, fault);
        }
        self.wait(ctx, ports)
    }

    /// Setpoints of this run not yet answered, into their slots.
    fn take_setpoints(&mut self, ports: &mut Ports) -> Result<(), RoleError> {
        while let Some(s) = ports.setpoint_sub.receive()? {
            let sp = *s.payload();
            if sp.stamp.run == self.run && sp.stamp.cycle >= self.next {
                let slot = (sp.stamp.cycle % SETPOINT_SLOTS as u64) as usize;
                ports.slots[slot] = sp;
                ports.filled[slot] = true;
            }
        }
        Ok(())
    }

    /// States of this run: the newest live one is pending; one the plant skipped
    /// (an overrun) is passed over. `Some` when that ends the run.
    fn take_states(
        &mut self,
        ctx: &mut RoleContext,
        ports: &mut Ports,
    ) -> Result<Option<Ended>, RoleError> {
        while let Some(s) = ports.state_sub.receive()? {
            let st = *s.payload();
            if st.stamp.run != self.run || st.stamp.cycle < self.next {
                continue;
            }
            // A newer state supersedes one not answered: the plant moved on
            // (a miss), so that sample was not acted on either.
            if let Some(old) = self.pending.take() {
                skip(&mut self.controller, &mut self.iteration, &old);
            }
            if st.skipped == 0 {
                self.pending = Some(st);
            } else {
                // Skipped by the plant (an overrun): no command is expected,
                // and the learning keeps what it had for this sample.
                skip(&mut self.controller, &mut self.iteration, &st);
                if let Some(end) = self.done(ctx, st.stamp.cycle) {
                    return Ok(Some(end));
                }
            }
        }
        Ok(None)
    }

    /// Cycle `cycle` is dealt with; the run's end if it was the last (or if
    /// the learning memory, due at an iteration's end, could not be written).
    fn done(&mut self, ctx: &mut RoleContext, cycle: u64) -> Option<Ended> {
        self.next = cycle + 1;
        ctx.status.cycle = cycle;
        ctx.status.done = self.next;
        if self.next.is_multiple_of(self.n_samples)
            && let Some(keeper) = &mut self.keeper
            && let Err(e) = keeper.keep(&self.controller, self.iteration)
        {
            // The iteration boundary: the last sample's command is out; the
            // writer thread writes while the next iteration runs.
            ctx.status.set_stop(
                StopCause::own(StopKind::Writing, cycle),
                &format!("iteration {}: memory {e}", self.iteration),
            );
            return Some(Ended::As(RoleState::SafeStop));
        }
        (self.next == self.total).then_some(Ended::As(RoleState::Finished))
    }

    /// Runs the law on state `st` and setpoint `sp` and publishes the command
    /// (with `fault` injected on its cycle). `Some` when the run ends: its last
    /// cycle, or a law that failed (safe stop).
    fn answer(
        &mut self,
        ctx: &mut RoleContext,
        ports: &mut Ports,
        st: &PlantState,
        sp: &Setpoint,
        fault: Fault,
    ) -> Result<Option<Ended>, RoleError> {
        if st.stamp.iteration != self.iteration {
            self.iteration = st.stamp.iteration;
            self.controller.begin_iteration(self.iteration);
        }
        let reference = Reference {
            t: sp.t,
            q: sp.q.into(),
            qd: sp.qd.into(),
            qdd: sp.qdd.into(),
            x: sp.x.into(),
        };
        let joints = JointState {
            q: st.q.into(),
            qd: st.qd.into(),
        };
        let t0 = monotonic_ns();
        let result = self
            .controller
            .step(st.stamp.sample as usize, &joints, &reference);
        let compute = monotonic_ns() - t0;
        let mut tau: Vector3<f64> = match result {
            Ok(t) => t,
            Err(e) => {
                ctx.status.set_stop(
                    StopCause::own(StopKind::ControlLaw, st.stamp.cycle),
                    &format!("cycle {}: {e}", st.stamp.cycle),
                );
                return Ok(Some(Ended::As(RoleState::SafeStop)));
            }
        };
        match fault {
            Fault::NanAt(c) if c == st.stamp.cycle => tau.y = f64::NAN,
            Fault::OverLimitAt(c) if c == st.stamp.cycle => tau.x = 1e6,
            _ => {}
        }
        let sample = match self.loaned.take() {
            Some(s) => s,
            None => ports.command_pub.loan_uninit()?,
        };
        sample
            .write_payload(Command {
                stamp: Stamp {
                    time_ns: monotonic_ns(),
                    seq: self.sent,
                    ..st.stamp
                },
                tau: tau.into(),
                compute_ns: compute,
            })
            .send()?;
        if self.notify_plant {
            wake(&ports.wake_plant);
        }
        self.sent += 1;
        let end = self.done(ctx, st.stamp.cycle);
        self.waited_from = monotonic_ns();
        Ok(end)
    }

    /// A `Cut` of the run: a hold ends now; otherwise the run ends after the
    /// iteration it names (the plant named it first), at once if every cycle of
    /// it is answered.
    fn cut(&mut self, ctx: &RoleContext) -> Option<Ended> {
        ctx.cut?;
        self.total = ctx.cycles_of(&self.start, self.n_samples);
        (self.next >= self.total).then_some(Ended::As(RoleState::Finished))
    }

    /// Nothing to answer: control and heartbeat, then sleep, spin or poll as the
    /// wait strategy and the schedule say. `Some` when a control ends the run.
    fn wait(
        &mut self,
        ctx: &mut RoleContext,
        ports: &mut Ports,
    ) -> Result<Option<Ended>, RoleError> {
        let due = self.schedule.due(self.next);
        let now = monotonic_ns();
        // The spin window: from the margin before the state is due until its
        // slot ends (a plant that wakes late within its slot is still served
        // at once; later than that, it overran and skips the cycle).
        let spinning = self.time_triggered
            && self.pending.is_none()
            && now + self.margin_ns >= due
            && now < due + self.schedule.h_ns;
        // In the spin window the control topic is looked at every SPIN_CHECKS
        // polls, so that the state poll stays tight.
        self.polls = self.polls.wrapping_add(1);
        if !spinning || self.polls.is_multiple_of(SPIN_CHECKS) {
            if let Some(i) = ctx.interruption()? {
                if i == Interrupt::Shutdown {
                    return Ok(Some(Ended::Shutdown));
                }
                return Ok(Some(Ended::As(i.end_state())));
            }
            if let Some(end) = self.cut(ctx) {
                return Ok(Some(end));
            }
            ctx.heartbeat();
        }
        if !self.time_triggered {
            ctx.wait_step(self.waited_from, u64::MAX);
        } else if self.pending.is_none() && now + self.margin_ns < due {
            // Asleep until the margin before State `next` is due (in
            // heartbeat-sized steps), then the law's memory is warmed.
            let wake_at = (due - self.margin_ns).min(now + self.heartbeat_ns);
            sleep_until_ns(wake_at);
            if wake_at == due - self.margin_ns && self.warmed != self.next {
                self.controller.warm((self.next % self.n_samples) as usize);
                self.warmed = self.next;
                if self.loaned.is_none() {
                    self.loaned = Some(ports.command_pub.loan_uninit()?);
                }
            }
        } else if spinning {
            std::hint::spin_loop();
        } else {
            // The plant overran (its skipped states will come), or the state
            // is here and its setpoint is not: poll without holding the CPU
            // that the trajectory and logger share.
            std::thread::sleep(LATE_POLL);
        }
        Ok(None)
    }
}

/// How often a time-triggered controller polls outside its spin window.
const LATE_POLL: std::time::Duration = std::time::Duration::from_micros(20);

/// Sample `st` was not acted on: the controller learns nothing from it.
fn skip(controller: &mut AnyController, iteration: &mut u32, st: &PlantState) {
    if st.stamp.iteration != *iteration {
        *iteration = st.stamp.iteration;
        controller.begin_iteration(*iteration);
    }
    controller.skip(st.stamp.sample as usize);
}

fn shutdown(mut ctx: RoleContext) -> Result<(), RoleError> {
    ctx.report(RoleState::Stopped);
    Ok(())
}
