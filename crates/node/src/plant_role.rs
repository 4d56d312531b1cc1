//! `deltacell plant`: the cell's clock. Publishes the state of cycle n, waits for
//! the command of cycle n (lockstep: as long as it takes; realtime: until the
//! command deadline inside the period), applies it over the period.

use deltacell_msgs::{
    Applied, Command, Mode, PlantState, Role, RoleState, Setpoint, Stamp, Status, Topic,
};
use deltacell_sim::{IdealPlant, Plant, PlantError, PlantModel};
use nalgebra::Vector3;

use iceoryx2::prelude::PortFactory as _;

use crate::context::{Interrupt, RoleContext, RoleError, wake};
use crate::{monotonic_ns, sleep_until_ns};

/// Which robot the plant process drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flavour {
    /// The simulated Delta (the same object as `deltacell sim`).
    Sim,
    /// A robot that tracks its reference exactly ([`IdealPlant`]): a stand-in plant.
    Ideal,
}

/// Why a run of the plant ended.
enum Outcome {
    Finished,
    Stopped,
    SafeStop(String),
    Shutdown,
}

/// Runs the plant role until shutdown.
///
/// # Errors
/// Setup errors (iceoryx2, peers not connecting).
pub fn run(mut ctx: RoleContext, flavour: Flavour) -> Result<(), RoleError> {
    let cell = ctx.cell.clone();
    let state_svc = cell.open::<PlantState>(&ctx.node, Topic::State)?;
    let command_svc = cell.open::<Command>(&ctx.node, Topic::Command)?;
    let applied_svc = cell.open::<Applied>(&ctx.node, Topic::Applied)?;
    let status_svc = cell.open::<Status>(&ctx.node, Topic::Status)?;
    // Opened so that the services exist with their QoS whoever starts first.
    let _setpoint_svc = cell.open::<Setpoint>(&ctx.node, Topic::Setpoint)?;
    let state_pub = state_svc.publisher_builder().create()?;
    let applied_pub = applied_svc.publisher_builder().create()?;
    let command_sub = command_svc.subscriber_builder().create()?;
    let status_sub = status_svc.subscriber_builder().create()?;
    let wake_controller = ctx.waker(Role::Controller)?;
    let wake_trajectory = ctx.waker(Role::Trajectory)?;
    ctx.wait_connected(|| {
        state_svc.dynamic_config().number_of_subscribers() >= 3
            && applied_svc.dynamic_config().number_of_subscribers() >= 1
            && command_svc.dynamic_config().number_of_publishers() >= 1
    })?;

    let refs = ctx.scenario.references.clone();
    let n_samples = refs.len();
    let h_ns = (ctx.scenario.period * 1e9).round() as u64;
    let timing = ctx.scenario.timing;
    let lag_limit = (ctx.scenario.timing.logger_buffer / 2) as u64;

    while let Some(start) = ctx.next_start()? {
        let run = start.run;
        let realtime = start.mode == Mode::Realtime;
        let mut model: Box<dyn PlantModel> = match flavour {
            Flavour::Sim => Box::new(Plant::new(ctx.scenario.robot, ctx.scenario.plant.clone())),
            Flavour::Ideal => Box::new(IdealPlant::new(
                refs.as_slice().iter().map(|r| (r.q, r.qd)).collect(),
                &ctx.scenario.plant,
            )),
        };
        ctx.status.run = run;
        ctx.status.cycle = 0;
        ctx.status.deadline_misses = 0;
        ctx.status.set_detail("");
        ctx.report(RoleState::Running);
        // Drop commands of an earlier run.
        while command_sub.receive()?.is_some() {}
        let first = refs.as_slice()[0];
        // The first deadline 50 ms out: every role has seen Start and settled.
        let t0 = monotonic_ns() + 50_000_000;
        let mut n: u64 = 0;
        let mut held = Vector3::zeros();
        let mut misses_in_row = 0u32;
        let mut logger_cycle = 0u64;
        let outcome = 'run: {
            for k in 1..=start.iterations {
                model.begin_iteration(k, first.q, first.qd);
                for i in 0..n_samples {
                    // Lockstep: never outrun the logger by more than half its buffer.
                    if !realtime {
                        while n.saturating_sub(logger_cycle) > lag_limit {
                            while let Some(s) = status_sub.receive()? {
                                if s.role == Role::Logger && s.run == run {
                                    logger_cycle = s.cycle;
                                }
                            }
                            ctx.heartbeat();
                            if let Some(i) = ctx.interruption()? {
                                break 'run outcome_of(i);
                            }
                            std::thread::sleep(std::time::Duration::from_micros(200));
                        }
                    }
                    let deadline = t0 + n * h_ns;
                    let mut late = 0i64;
                    if realtime {
                        sleep_until_ns(deadline);
                        late = monotonic_ns() as i64 - deadline as i64;
                    }
                    let s = *model.state();
                    let stamp = Stamp {
                        cycle: n,
                        seq: n,
                        time_ns: monotonic_ns(),
                        iteration: k,
                        sample: i as u32,
                        run,
                        reserved: 0,
                    };
                    state_pub.send_copy(PlantState {
                        stamp,
                        t: s.t,
                        q: s.q.into(),
                        qd: s.qd.into(),
                        wake_late_ns: late,
                    })?;
                    wake(&wake_controller);

                    // Wait for Command n.
                    let waited_from = monotonic_ns();
                    let cmd_deadline = if realtime {
                        deadline + timing.command_deadline_ns
                    } else {
                        u64::MAX
                    };
                    let command = loop {
                        let mut got = None;
                        while let Some(c) = command_sub.receive()? {
                            if c.stamp.run == run && c.stamp.cycle == n {
                                got = Some(c.tau);
                            }
                        }
                        if got.is_some() {
                            break got;
                        }
                        let now = monotonic_ns();
                        if now >= cmd_deadline {
                            break None;
                        }
                        if let Some(i) = ctx.interruption()? {
                            break 'run outcome_of(i);
                        }
                        ctx.heartbeat();
                        ctx.wait_step(waited_from, cmd_deadline);
                    };
                    let received = monotonic_ns();
                    // The trajectory runs ahead: its wake-up stays off the round trip.
                    wake(&wake_trajectory);
                    let missed = command.is_none();
                    let tau = match command {
                        Some(t) => {
                            misses_in_row = 0;
                            Vector3::from(t)
                        }
                        None => {
                            misses_in_row += 1;
                            ctx.status.deadline_misses += 1;
                            if misses_in_row > timing.hold_cycles {
                                break 'run Outcome::SafeStop(format!(
                                    "{misses_in_row} consecutive deadline misses at cycle {n} (hold_cycles = {})",
                                    timing.hold_cycles
                                ));
                            }
                            held
                        }
                    };
                    let applied = match model.step(&tau) {
                        Ok(a) => a,
                        Err(e) => break 'run Outcome::SafeStop(describe(&e, n, k, i)),
                    };
                    held = tau;
                    applied_pub.send_copy(Applied {
                        stamp: Stamp {
                            time_ns: received,
                            ..stamp
                        },
                        tau: applied.torque.into(),
                        limited: u32::from(applied.limited),
                        deadline_missed: u32::from(missed),
                        round_trip_ns: received - stamp.time_ns,
                    })?;
                    ctx.status.cycle = n;
                    ctx.heartbeat();
                    n += 1;
                }
            }
            Outcome::Finished
        };
        match outcome {
            Outcome::Finished => ctx.report(RoleState::Finished),
            Outcome::Stopped => ctx.report(RoleState::Finished),
            Outcome::SafeStop(why) => {
                // Zero torque and brakes: the simulated robot simply stops integrating.
                ctx.status.set_detail(&why);
                ctx.report(RoleState::SafeStop);
            }
            Outcome::Shutdown => break,
        }
    }
    ctx.report(RoleState::Stopped);
    Ok(())
}

fn outcome_of(i: Interrupt) -> Outcome {
    match i {
        Interrupt::SafeStop(_) => Outcome::SafeStop("safe stop requested by the supervisor".into()),
        Interrupt::Shutdown => Outcome::Shutdown,
        Interrupt::Stop(_) => Outcome::Stopped,
    }
}

fn describe(e: &PlantError, n: u64, k: u32, i: usize) -> String {
    format!("safe stop at cycle {n} (iteration {k}, sample {i}): {e}")
}
