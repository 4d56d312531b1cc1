//! `deltacell trajectory`: publishes `Setpoint 0` when a run starts and
//! `Setpoint n+1` when it sees `PlantState n`: one cycle ahead of the controller
//! (`[timing] setpoint_lead` = L: setpoints 0…L−1 at the start, n+L on state n).

use deltacell_config::Scenario;
use deltacell_msgs::{Role, RoleState, Setpoint, Stamp, topic};

use iceoryx2::prelude::PortFactory as _;

use deltacell_runtime::RoleError;
use deltacell_runtime::context::{Interrupt, RoleContext, wake};
use deltacell_runtime::monotonic_ns;

/// Runs the trajectory role until shutdown.
///
/// # Errors
/// Setup errors (iceoryx2, peers not connecting).
pub fn run(mut ctx: RoleContext, scenario: &Scenario) -> Result<(), RoleError> {
    let cell = ctx.cell.clone();
    let state_svc = cell.open(&ctx.node, topic::STATE)?;
    let setpoint_svc = cell.open(&ctx.node, topic::SETPOINT)?;
    let state_sub = state_svc.subscriber_builder().create()?;
    let setpoint_pub = setpoint_svc.publisher_builder().create()?;
    let wake_controller = ctx.waker(Role::Controller);
    ctx.wait_connected(|| {
        setpoint_svc.dynamic_config().number_of_subscribers() >= 2
            && state_svc.dynamic_config().number_of_publishers() >= 1
    })?;
    let refs = scenario.references.clone();
    let n_samples = refs.len() as u64;

    while let Some(start) = ctx.next_start()? {
        let run = start.run;
        let mut total = start.cycles(n_samples);
        let first = start.first();
        let hold = start.is_hold();
        ctx.status.run = run;
        ctx.status.done = 0;
        ctx.report(RoleState::Running);
        let mut seq = 0u64;
        let mut publish = |n: u64| -> Result<(), RoleError> {
            // A hold: the path's start, at rest, without iteration (0).
            let r = &refs.as_slice()[if hold { 0 } else { (n % n_samples) as usize }];
            let (iteration, sample, rest) = if hold {
                (0, 0, true)
            } else {
                (
                    (n / n_samples) as u32 + first,
                    (n % n_samples) as u32,
                    false,
                )
            };
            seq += 1;
            setpoint_pub.send_copy(Setpoint {
                stamp: Stamp {
                    cycle: n,
                    seq: seq - 1,
                    time_ns: monotonic_ns(),
                    iteration,
                    sample,
                    run,
                    reserved: 0,
                },
                t: r.t,
                q: r.q.into(),
                qd: if rest { [0.0; 3] } else { r.qd.into() },
                qdd: if rest { [0.0; 3] } else { r.qdd.into() },
                x: r.x.into(),
            })?;
            Ok(())
        };
        let lead = u64::from(ctx.spec.timing.setpoint_lead).min(total);
        for n in 0..lead {
            publish(n)?;
        }
        wake(&wake_controller);
        let mut next = lead;
        ctx.status.done = next;
        let mut waited_from = monotonic_ns();
        let end = 'run: loop {
            while let Some(s) = state_sub.receive()? {
                let st = s.payload();
                let ahead = st.stamp.cycle + lead;
                if st.stamp.run == run && ahead >= next && ahead < total {
                    publish(ahead)?;
                    wake(&wake_controller);
                    next = ahead + 1;
                    ctx.status.cycle = ahead;
                    ctx.status.done = next;
                    waited_from = monotonic_ns();
                }
            }
            if next >= total {
                break 'run RoleState::Finished;
            }
            if let Some(i) = ctx.interruption()? {
                if i == Interrupt::Shutdown {
                    ctx.report(RoleState::Stopped);
                    return Ok(());
                }
                break 'run i.end_state();
            }
            // An operator's change: a hold ends now, a run after the iteration
            // the plant named (setpoints already out beyond it go unused).
            total = ctx.cycles_of(&start, n_samples);
            if next >= total {
                break 'run RoleState::Finished;
            }
            ctx.heartbeat();
            ctx.wait_step(waited_from, u64::MAX);
        };
        ctx.report(end);
    }
    ctx.report(RoleState::Stopped);
    Ok(())
}
