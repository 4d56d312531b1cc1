//! The plant side of the cell, for any [`Device`]: the cell's clock. Publishes the
//! state of cycle n, waits for the command of cycle n (lockstep: as long as it
//! takes; realtime: until `command_deadline_us` after the state's publication),
//! checks it and hands it to the device for the period. In realtime it keeps the
//! kinds of lateness apart ([`deltacell_runtime::lateness`]): a stall of its own is
//! an overrun (cycles skipped, the run goes on), a late command a miss, a lost
//! answer of the device a device loss, a long silence the watchdog.

use deltacell_msgs::{
    Applied, Blame, Command, LinkEvents, Mode, PlantState, Role, RoleState, SKIPPED_DEVICE,
    SKIPPED_FIRST, SKIPPED_MORE, Setpoint, Stamp, Status, StopCause, StopKind, Topic,
};
use deltacell_sim::check_command;
use nalgebra::Vector3;

use iceoryx2::prelude::PortFactory as _;

use deltacell_config::WaitStrategy;

use deltacell_runtime::RoleError;
use deltacell_runtime::context::{Interrupt, RoleContext, SPIN_CHECKS, role_index, wake};
use deltacell_runtime::lateness::{Lateness, LatenessStop, Schedule, Wake};
use deltacell_runtime::{monotonic_ns, sleep_until_ns, spin_until_ns};

use crate::device::{Device, DeviceFault, LinkCounters};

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

/// Runs the plant role with `device` until shutdown: every run of the session,
/// each between `device.enable` and `device.disable`.
///
/// # Errors
/// Setup errors (iceoryx2, peers not connecting).
pub fn run(mut ctx: RoleContext, device: &mut dyn Device) -> Result<(), RoleError> {
    let cell = ctx.cell.clone();
    let state_svc = cell.open::<PlantState>(&ctx.node, Topic::State)?;
    let command_svc = cell.open::<Command>(&ctx.node, Topic::Command)?;
    let applied_svc = cell.open::<Applied>(&ctx.node, Topic::Applied)?;
    let status_svc = cell.open::<Status>(&ctx.node, Topic::Status)?;
    let setpoint_svc = cell.open::<Setpoint>(&ctx.node, Topic::Setpoint)?;
    let state_pub = state_svc.publisher_builder().create()?;
    let applied_pub = applied_svc.publisher_builder().create()?;
    let command_sub = command_svc.subscriber_builder().create()?;
    let status_sub = status_svc.subscriber_builder().create()?;
    // Watched, never waited for: a miss can then name a starved controller's cause.
    let setpoint_sub = setpoint_svc.subscriber_builder().create()?;
    let wake_controller = ctx.waker(Role::Controller)?;
    let wake_trajectory = ctx.waker(Role::Trajectory)?;
    // The trajectory runs `setpoint_lead` cycles ahead: woken every half lead, it
    // publishes half a lead of setpoints at once, and the plant pays for one
    // (cross-core) wake-up per half lead instead of one per cycle.
    let trajectory_every = u64::from(ctx.scenario.timing.setpoint_lead / 2).max(1);
    let controller_tt =
        ctx.scenario.processes[role_index(Role::Controller)].wait == WaitStrategy::TimeTriggered;
    let plant_tt = ctx.wait == WaitStrategy::TimeTriggered;
    let margin_ns = ctx.spin_margin_ns();

    let refs = ctx.scenario.references.clone();
    let n_samples = refs.len();
    let h_ns = (ctx.scenario.period * 1e9).round() as u64;
    let timing = ctx.scenario.timing;
    let command_limit = ctx.scenario.plant.command_limit;
    let lag_limit = (ctx.scenario.timing.logger_buffer / 2) as u64;
    // What one period of the device costs on this machine, timed before any cycle.
    let cost = device.cycle_cost();
    ctx.wait_connected(|| {
        state_svc.dynamic_config().number_of_subscribers() >= 3
            && applied_svc.dynamic_config().number_of_subscribers() >= 1
            && command_svc.dynamic_config().number_of_publishers() >= 1
    })?;

    while let Some(start) = ctx.next_start()? {
        let run = start.run;
        let realtime = start.mode == Mode::Realtime;
        ctx.status.run = run;
        ctx.status.cycle = 0;
        ctx.status.done = 0;
        ctx.status.published = 0;
        let mut lateness = Lateness::new(&timing, h_ns);
        show(&mut ctx.status, &lateness);
        ctx.status.clear_stop();
        // The device's own work must leave half the period for the wake-up and
        // the round trip, or it cannot keep the schedule whatever the controller does.
        if realtime && 2 * cost.ns > h_ns {
            ctx.status.set_stop(stop_cause(StopKind::DeviceFault, Blame::Nobody, 0), &format!(
                "`cell.period_s` = {} s is too short for this plant: {}, more than half the {:.0} µs period; lengthen the period{}",
                ctx.scenario.period,
                cost.what,
                h_ns as f64 * 1e-3,
                if cost.what.contains("cell.substeps") { " or lower the substeps" } else { "" },
            ));
            ctx.report(RoleState::SafeStop);
            continue;
        }
        if let Err(e) = device.enable(realtime) {
            ctx.status.set_stop(
                stop_cause(StopKind::DeviceFault, Blame::Nobody, 0),
                &format!("{}: cannot enable: {e}", device.name()),
            );
            device.disable();
            ctx.report(RoleState::SafeStop);
            continue;
        }
        ctx.report(RoleState::Running);
        // Drop commands and setpoints of an earlier run.
        while command_sub.receive()?.is_some() {}
        while setpoint_sub.receive()?.is_some() {}
        let first = refs.as_slice()[0];
        // The supervisor's t0 (every role knows the schedule); 50 ms out otherwise.
        let t0 = if start.t0_ns > 0 {
            start.t0_ns
        } else {
            monotonic_ns() + 50_000_000
        };
        let schedule = Schedule { t0_ns: t0, h_ns };
        // Time-triggered peers poll on the schedule: nobody notifies them.
        let notify_controller = !(realtime && controller_tt);
        let spin_for_command = realtime && plant_tt;
        let mut n: u64 = 0;
        let mut held = Vector3::zeros();
        let mut logger_cycle = 0u64;
        let mut resume = 0u64;
        let mut last_setpoint: Option<(u64, u64)> = None;
        let mut link = device.counters();
        let outcome = 'run: {
            for k in 1..=start.iterations {
                let mut joints = match device.begin_iteration(k, &first.q, &first.qd) {
                    Ok(j) => j,
                    Err(e) => break 'run Outcome::safe_stop(fault(device, &e, n, k, 0)),
                };
                // The device's answer to the previous cycle was lost: this
                // cycle's state is the last known, its command the held one.
                let mut unknown = false;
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
                    let deadline = schedule.due(n);
                    let mut late = 0i64;
                    let mut overrun_here = false;
                    let mut loaned = None;
                    if realtime && n >= resume {
                        if plant_tt {
                            sleep_until_ns(deadline.saturating_sub(margin_ns));
                            // The state's sample is loaned before the spin: after
                            // a period asleep the publisher's memory is cold, and
                            // its first touch would sit on the round trip.
                            loaned = Some(state_pub.loan_uninit()?);
                            spin_until_ns(deadline);
                        } else {
                            sleep_until_ns(deadline);
                        }
                        let now = monotonic_ns();
                        late = now as i64 - deadline as i64;
                        match lateness.on_wake(&schedule, n, now) {
                            Ok(Wake::OnTime) => {}
                            Ok(Wake::Overrun { resume: r }) => {
                                resume = r;
                                overrun_here = true;
                            }
                            Err(stop) => {
                                break 'run Outcome::safe_stop(stop_reason(
                                    stop, device, n, k, i, None,
                                ));
                            }
                        }
                    }
                    let skipped = realtime && n < resume;
                    if skipped && !overrun_here {
                        // Covered by an earlier overrun: how far past its deadline.
                        late = monotonic_ns() as i64 - deadline as i64;
                    }
                    let stamp = Stamp {
                        cycle: n,
                        seq: n,
                        time_ns: monotonic_ns(),
                        iteration: k,
                        sample: i as u32,
                        run,
                        reserved: 0,
                    };
                    let sample = match loaned.take() {
                        Some(s) => s,
                        None => state_pub.loan_uninit()?,
                    };
                    sample
                        .write_payload(PlantState {
                            stamp,
                            t: joints.t,
                            q: joints.q.into(),
                            qd: joints.qd.into(),
                            wake_late_ns: late,
                            skipped: match (skipped, overrun_here, unknown) {
                                (true, true, _) => SKIPPED_FIRST,
                                (true, false, _) => SKIPPED_MORE,
                                (false, _, true) => SKIPPED_DEVICE,
                                (false, _, false) => 0,
                            },
                            reserved: 0,
                        })
                        .send()?;
                    ctx.status.published = n + 1;
                    let mut command_sent = 0u64;
                    let command = if skipped || unknown {
                        // The stall covered this period, or the state is unknown:
                        // the robot moves on under the held command; the state is
                        // published for the record only.
                        if skipped {
                            lateness.on_skipped();
                        }
                        None
                    } else {
                        if notify_controller {
                            wake(&wake_controller);
                        }
                        // Wait for Command n, until the deadline counted from the
                        // state's publication.
                        let cmd_deadline = if realtime {
                            stamp.time_ns + timing.command_deadline_ns
                        } else {
                            u64::MAX
                        };
                        let mut polls = 0u32;
                        loop {
                            let mut got = None;
                            while let Some(c) = command_sub.receive()? {
                                if c.stamp.run == run && c.stamp.cycle == n {
                                    got = Some(c.tau);
                                    command_sent = c.stamp.time_ns;
                                }
                            }
                            if got.is_some() {
                                break got;
                            }
                            if monotonic_ns() >= cmd_deadline {
                                // A command published before the deadline is in
                                // shared memory now: one last look.
                                break command_sub
                                    .receive()?
                                    .filter(|c| c.stamp.run == run && c.stamp.cycle == n)
                                    .map(|c| {
                                        command_sent = c.stamp.time_ns;
                                        c.tau
                                    });
                            }
                            // Spinning, the control topic is looked at every
                            // SPIN_CHECKS polls: the command poll stays tight.
                            polls = polls.wrapping_add(1);
                            if !spin_for_command || polls.is_multiple_of(SPIN_CHECKS) {
                                if let Some(i) = ctx.interruption()? {
                                    break 'run outcome_of(i);
                                }
                                ctx.heartbeat();
                            }
                            if spin_for_command {
                                std::hint::spin_loop();
                            } else {
                                ctx.wait_step(stamp.time_ns, cmd_deadline);
                            }
                        }
                    };
                    let received = monotonic_ns();
                    // Off the round trip: which setpoints exist (a miss names a
                    // starved controller's cause).
                    while let Some(sp) = setpoint_sub.receive()? {
                        if sp.stamp.run == run {
                            last_setpoint = Some((sp.stamp.cycle, sp.stamp.time_ns));
                        }
                    }
                    // The trajectory runs ahead: its wake-up stays off the round trip.
                    if n.is_multiple_of(trajectory_every) {
                        wake(&wake_trajectory);
                    }
                    let missed = !skipped && !unknown && command.is_none();
                    let tau = match command {
                        Some(t) => {
                            lateness.on_command();
                            Vector3::from(t)
                        }
                        None if skipped || unknown => held,
                        None => {
                            if let Err(stop) = lateness.on_miss() {
                                break 'run Outcome::safe_stop(stop_reason(
                                    stop,
                                    device,
                                    n,
                                    k,
                                    i,
                                    Some(starvation(last_setpoint, n, received)),
                                ));
                            }
                            held
                        }
                    };
                    // The contract's own check: no device sees a torque it must refuse.
                    if let Err(e) = check_command(&tau, command_limit) {
                        break 'run Outcome::safe_stop(fault(device, &e.into(), n, k, i));
                    }
                    // Realtime: the answer must come before the next cycle is due
                    // (a late cycle of an overrun's burst gets one period).
                    let answer_by = if realtime {
                        schedule.due(n + 1).max(received + h_ns) - margin_ns
                    } else {
                        u64::MAX
                    };
                    let exchange = match device.exchange(n, &tau, answer_by) {
                        Ok(x) => x,
                        Err(e) => break 'run Outcome::safe_stop(fault(device, &e, n, k, i)),
                    };
                    held = tau;
                    unknown = exchange.is_none();
                    let (applied, limited, device_rt) = match exchange {
                        Some(x) => {
                            joints = x.next;
                            lateness.on_device_answer();
                            (x.applied, x.limited, x.round_trip_ns)
                        }
                        None => {
                            if let Err(stop) = lateness.on_device_lost() {
                                break 'run Outcome::safe_stop(stop_reason(
                                    stop, device, n, k, i, None,
                                ));
                            }
                            (tau, false, 0)
                        }
                    };
                    let now_link = device.counters();
                    applied_pub.send_copy(Applied {
                        stamp: Stamp {
                            time_ns: received,
                            ..stamp
                        },
                        tau: applied.into(),
                        limited: u32::from(limited),
                        command_missed: u32::from(missed),
                        round_trip_ns: if command.is_some() {
                            received - stamp.time_ns
                        } else {
                            0
                        },
                        skipped: u32::from(skipped),
                        device_lost: u32::from(unknown),
                        command_sent_ns: command_sent,
                        device_round_trip_ns: device_rt,
                        link: link_events(&link, &now_link),
                    })?;
                    link = now_link;
                    ctx.status.cycle = n;
                    ctx.status.done = n + 1;
                    show(&mut ctx.status, &lateness);
                    ctx.heartbeat();
                    n += 1;
                }
            }
            Outcome::Finished
        };
        // Torque off at the end of every run, a fault's included.
        device.disable();
        show(&mut ctx.status, &lateness);
        match outcome {
            Outcome::Finished => ctx.report(RoleState::Finished),
            Outcome::Stopped => ctx.report(RoleState::Finished),
            Outcome::SafeStop(cause, why) => {
                ctx.status.set_stop(cause, &why);
                ctx.report(RoleState::SafeStop);
            }
            Outcome::Shutdown => break,
        }
    }
    ctx.report(RoleState::Stopped);
    Ok(())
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
    use crate::devices::IdealDevice;

    fn device() -> IdealDevice {
        let scenario = deltacell_config::Scenario::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/case1.toml"),
        )
        .unwrap();
        IdealDevice::of(&scenario)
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
