//! `deltacell controller`: fires cycle n when it holds both `PlantState n` and
//! `Setpoint n` (a join on the cycle number), runs the control law, publishes
//! `Command n`.

use deltacell_control::{Controller, JointState};
use deltacell_msgs::{Command, PlantState, Role, RoleState, Setpoint, Stamp, Topic};
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

use iceoryx2::prelude::PortFactory as _;

use crate::context::{Interrupt, RoleContext, RoleError, wake};
use crate::monotonic_ns;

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
const SETPOINT_SLOTS: usize = 64;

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
    let wake_plant = ctx.waker(Role::Plant)?;
    ctx.wait_connected(|| {
        command_svc.dynamic_config().number_of_subscribers() >= 2
            && state_svc.dynamic_config().number_of_publishers() >= 1
            && setpoint_svc.dynamic_config().number_of_publishers() >= 1
    })?;

    let mut slots = [Setpoint::default(); SETPOINT_SLOTS];
    while let Some(start) = ctx.next_start()? {
        let run = start.run;
        let Some(spec) = ctx.scenario.controllers.get(start.controller as usize) else {
            ctx.status
                .set_detail(&format!("no controller {} in the config", start.controller));
            ctx.report(RoleState::SafeStop);
            continue;
        };
        let mut controller = ctx.scenario.build_controller(spec);
        ctx.status.run = run;
        ctx.status.set_detail("");
        ctx.report(RoleState::Running);
        let mut filled = [false; SETPOINT_SLOTS];
        let mut iteration = 0u32;
        let total = u64::from(start.iterations) * ctx.scenario.references.len() as u64;
        let mut pending: Option<PlantState> = None;
        let mut sent = 0u64;
        let mut next = 0u64;
        let mut waited_from = monotonic_ns();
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
                if st.stamp.run == run && st.stamp.cycle >= next {
                    pending = Some(st);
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
                            ctx.status
                                .set_detail(&format!("cycle {}: {e}", st.stamp.cycle));
                            break 'run RoleState::SafeStop;
                        }
                    };
                    match fault {
                        Fault::NanAt(c) if c == st.stamp.cycle => tau.y = f64::NAN,
                        Fault::OverLimitAt(c) if c == st.stamp.cycle => tau.x = 1e6,
                        _ => {}
                    }
                    command_pub.send_copy(Command {
                        stamp: Stamp {
                            time_ns: monotonic_ns(),
                            seq: sent,
                            ..st.stamp
                        },
                        tau: tau.into(),
                        compute_ns: compute,
                    })?;
                    wake(&wake_plant);
                    sent += 1;
                    ctx.status.cycle = st.stamp.cycle;
                    next = st.stamp.cycle + 1;
                    waited_from = monotonic_ns();
                    if next == total {
                        break 'run RoleState::Finished;
                    }
                    continue;
                }
            }
            if let Some(i) = ctx.interruption()? {
                if i == Interrupt::Shutdown {
                    return shutdown(ctx);
                }
                break 'run i.end_state();
            }
            ctx.heartbeat();
            ctx.wait_step(waited_from, u64::MAX);
        };
        ctx.report(end);
    }
    shutdown(ctx)
}

fn shutdown(mut ctx: RoleContext) -> Result<(), RoleError> {
    ctx.report(RoleState::Stopped);
    Ok(())
}
