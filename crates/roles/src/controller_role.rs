//! `deltacell controller`: fires cycle n when it holds both `PlantState n` and
//! `Setpoint n` (a join on the cycle number), runs the control law, publishes
//! `Command n`.

use deltacell_config::WaitStrategy;
use deltacell_control::{AnyController, Controller, JointState};
use deltacell_msgs::{
    Command, Mode, PlantState, Role, RoleState, Setpoint, Stamp, StopCause, StopKind, Topic,
};
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

use iceoryx2::prelude::PortFactory as _;

use deltacell_runtime::RoleError;
use deltacell_runtime::context::{
    Interrupt, RoleContext, SPIN_CHECKS, plant_polls_for_command, wake,
};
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
pub fn run(mut ctx: RoleContext, fault: Fault) -> Result<(), RoleError> {
    let cell = ctx.cell.clone();
    let state_svc = cell.open::<PlantState>(&ctx.node, Topic::State)?;
    let setpoint_svc = cell.open::<Setpoint>(&ctx.node, Topic::Setpoint)?;
    let command_svc = cell.open::<Command>(&ctx.node, Topic::Command)?;
    let state_sub = state_svc.subscriber_builder().create()?;
    let setpoint_sub = setpoint_svc.subscriber_builder().create()?;
    let command_pub = command_svc.publisher_builder().create()?;
    let wake_plant = ctx.waker(Role::Plant);
    ctx.wait_connected(|| {
        command_svc.dynamic_config().number_of_subscribers() >= 2
            && state_svc.dynamic_config().number_of_publishers() >= 1
            && setpoint_svc.dynamic_config().number_of_publishers() >= 1
    })?;

    let plant_polls = plant_polls_for_command(&ctx.scenario);
    let mut slots = vec![Setpoint::default(); SETPOINT_SLOTS].into_boxed_slice();
    let mut filled = vec![false; SETPOINT_SLOTS].into_boxed_slice();
    while let Some(start) = ctx.next_start()? {
        let run = start.run;
        let Some(spec) = ctx.scenario.controllers.get(start.controller as usize) else {
            ctx.status.set_stop(
                StopCause::own(StopKind::NoController, 0),
                &format!("no controller {} in the config", start.controller),
            );
            ctx.report(RoleState::SafeStop);
            continue;
        };
        let mut controller = ctx.scenario.build_controller(spec);
        ctx.status.run = run;
        ctx.status.done = 0;
        ctx.status.clear_stop();
        ctx.report(RoleState::Running);
        filled.fill(false);
        let mut iteration = 0u32;
        let n_samples = ctx.scenario.references.len() as u64;
        let total = u64::from(start.iterations) * n_samples;
        let realtime = start.mode == Mode::Realtime;
        // Time-triggered: poll from spin_margin before each state is due; the plant
        // polls for the command in turn, so nobody notifies anybody.
        // (Without a t0 in Start, from another sender, it waits on events.)
        let time_triggered = realtime && ctx.wait == WaitStrategy::TimeTriggered && start.t0_ns > 0;
        let notify_plant = !(realtime && plant_polls);
        let timing = ctx.scenario.timing;
        let margin_ns = ctx.spin_margin_ns();
        let schedule = Schedule {
            t0_ns: start.t0_ns,
            h_ns: (ctx.scenario.period * 1e9).round() as u64,
        };
        let mut pending: Option<PlantState> = None;
        let mut sent = 0u64;
        let mut next = 0u64;
        let mut waited_from = monotonic_ns();
        let mut warmed = u64::MAX;
        let mut polls = 0u32;
        // Time-triggered: the next command's sample, loaned at the margin wake-up
        // (after a period asleep the publisher's memory is cold; its first touch
        // would sit on the round trip).
        let mut loaned = None;
        let end = 'run: loop {
            while let Some(s) = setpoint_sub.receive()? {
                let sp = *s.payload();
                if sp.stamp.run == run && sp.stamp.cycle >= next {
                    let slot = (sp.stamp.cycle % SETPOINT_SLOTS as u64) as usize;
                    slots[slot] = sp;
                    filled[slot] = true;
                }
            }
            while let Some(s) = state_sub.receive()? {
                let st = *s.payload();
                if st.stamp.run != run || st.stamp.cycle < next {
                    continue;
                }
                // A newer state supersedes one not answered: the plant moved on
                // (a miss), so that sample was not acted on either.
                if let Some(old) = pending.take() {
                    skip(&mut controller, &mut iteration, &old);
                }
                if st.skipped == 0 {
                    pending = Some(st);
                } else {
                    // Skipped by the plant (an overrun): no command is expected,
                    // and the learning keeps what it had for this sample.
                    skip(&mut controller, &mut iteration, &st);
                    next = st.stamp.cycle + 1;
                    ctx.status.cycle = st.stamp.cycle;
                    ctx.status.done = next;
                    if next == total {
                        break 'run RoleState::Finished;
                    }
                }
            }
            if let Some(st) = pending {
                let slot = (st.stamp.cycle % SETPOINT_SLOTS as u64) as usize;
                if filled[slot] && slots[slot].stamp.cycle == st.stamp.cycle {
                    let sp = slots[slot];
                    filled[slot] = false;
                    pending = None;
                    if st.stamp.iteration != iteration {
                        iteration = st.stamp.iteration;
                        controller.begin_iteration(iteration);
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
                    let result = controller.step(st.stamp.sample as usize, &joints, &reference);
                    let compute = monotonic_ns() - t0;
                    let mut tau: Vector3<f64> = match result {
                        Ok(t) => t,
                        Err(e) => {
                            ctx.status.set_stop(
                                StopCause::own(StopKind::ControlLaw, st.stamp.cycle),
                                &format!("cycle {}: {e}", st.stamp.cycle),
                            );
                            break 'run RoleState::SafeStop;
                        }
                    };
                    match fault {
                        Fault::NanAt(c) if c == st.stamp.cycle => tau.y = f64::NAN,
                        Fault::OverLimitAt(c) if c == st.stamp.cycle => tau.x = 1e6,
                        _ => {}
                    }
                    let sample = match loaned.take() {
                        Some(s) => s,
                        None => command_pub.loan_uninit()?,
                    };
                    sample
                        .write_payload(Command {
                            stamp: Stamp {
                                time_ns: monotonic_ns(),
                                seq: sent,
                                ..st.stamp
                            },
                            tau: tau.into(),
                            compute_ns: compute,
                        })
                        .send()?;
                    if notify_plant {
                        wake(&wake_plant);
                    }
                    sent += 1;
                    ctx.status.cycle = st.stamp.cycle;
                    next = st.stamp.cycle + 1;
                    ctx.status.done = next;
                    waited_from = monotonic_ns();
                    if next == total {
                        break 'run RoleState::Finished;
                    }
                    continue;
                }
            }
            let due = schedule.due(next);
            let now = monotonic_ns();
            // The spin window: from the margin before the state is due until its
            // slot ends (a plant that wakes late within its slot is still served
            // at once; later than that, it overran and skips the cycle).
            let spinning = time_triggered
                && pending.is_none()
                && now + margin_ns >= due
                && now < due + schedule.h_ns;
            // In the spin window the control topic is looked at every
            // SPIN_CHECKS polls, so that the state poll stays tight.
            polls = polls.wrapping_add(1);
            if !spinning || polls.is_multiple_of(SPIN_CHECKS) {
                if let Some(i) = ctx.interruption()? {
                    if i == Interrupt::Shutdown {
                        return shutdown(ctx);
                    }
                    break 'run i.end_state();
                }
                ctx.heartbeat();
            }
            if !time_triggered {
                ctx.wait_step(waited_from, u64::MAX);
                continue;
            }
            if pending.is_none() && now + margin_ns < due {
                // Asleep until the margin before State `next` is due (in
                // heartbeat-sized steps), then the law's memory is warmed.
                let wake_at = (due - margin_ns).min(now + timing.heartbeat_ns);
                sleep_until_ns(wake_at);
                if wake_at == due - margin_ns && warmed != next {
                    controller.warm((next % n_samples) as usize);
                    warmed = next;
                    if loaned.is_none() {
                        loaned = Some(command_pub.loan_uninit()?);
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
        };
        ctx.report(end);
    }
    shutdown(ctx)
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
