//! `deltacell trajectory`: publishes `Setpoint 0` when a run starts and
//! `Setpoint n+1` when it sees `PlantState n`: one cycle ahead of the controller.

use deltacell_msgs::{ControlKind, PlantState, Role, RoleState, Setpoint, Stamp, Topic};

use iceoryx2::prelude::PortFactory as _;

use crate::context::{RoleContext, RoleError, wake};
use crate::monotonic_ns;

/// Runs the trajectory role until shutdown.
///
/// # Errors
/// Setup errors (iceoryx2, peers not connecting).
pub fn run(mut ctx: RoleContext) -> Result<(), RoleError> {
    let cell = ctx.cell.clone();
    let state_svc = cell.open::<PlantState>(&ctx.node, Topic::State)?;
    let setpoint_svc = cell.open::<Setpoint>(&ctx.node, Topic::Setpoint)?;
    let state_sub = state_svc.subscriber_builder().create()?;
    let setpoint_pub = setpoint_svc.publisher_builder().create()?;
    let wake_controller = ctx.waker(Role::Controller)?;
    ctx.wait_connected(|| {
        setpoint_svc.dynamic_config().number_of_subscribers() >= 2
            && state_svc.dynamic_config().number_of_publishers() >= 1
    })?;
    let refs = ctx.scenario.references.clone();
    let n_samples = refs.len() as u64;

    while let Some(start) = ctx.next_start()? {
        let run = start.run;
        let total = u64::from(start.iterations) * n_samples;
        ctx.status.run = run;
        ctx.report(RoleState::Running);
        let publish = |n: u64| -> Result<(), RoleError> {
            let r = &refs.as_slice()[(n % n_samples) as usize];
            setpoint_pub.send_copy(Setpoint {
                stamp: Stamp {
                    cycle: n,
                    iteration: (n / n_samples) as u32 + 1,
                    sample: (n % n_samples) as u32,
                    time_ns: monotonic_ns(),
                    run,
                    reserved: 0,
                },
                t: r.t,
                q: r.q.into(),
                qd: r.qd.into(),
                qdd: r.qdd.into(),
                x: r.x.into(),
            })?;
            Ok(())
        };
        publish(0)?;
        wake(&wake_controller);
        let mut next = 1u64;
        let mut waited_from = monotonic_ns();
        let end = 'run: loop {
            while let Some(s) = state_sub.receive()? {
                let st = s.payload();
                if st.stamp.run == run && st.stamp.cycle + 1 >= next && st.stamp.cycle + 1 < total {
                    publish(st.stamp.cycle + 1)?;
                    wake(&wake_controller);
                    next = st.stamp.cycle + 2;
                    ctx.status.cycle = st.stamp.cycle + 1;
                    waited_from = monotonic_ns();
                }
            }
            if next >= total {
                break 'run RoleState::Finished;
            }
            if let Some(c) = ctx.poll_control()? {
                match c.kind {
                    ControlKind::Shutdown => {
                        ctx.report(RoleState::Stopped);
                        return Ok(());
                    }
                    ControlKind::Stop => break 'run RoleState::Finished,
                    ControlKind::SafeStop => break 'run RoleState::SafeStop,
                    _ => {}
                }
            }
            ctx.heartbeat();
            ctx.wait_step(waited_from, u64::MAX);
        };
        ctx.report(end);
    }
    ctx.report(RoleState::Stopped);
    Ok(())
}
