//! A session: the processes started, every role ready, each controller's run
//! watched to its end (or to a fault stop, or an interruption), then shutdown.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use deltacell_config::{LoggerLagPolicy, Scenario};
use deltacell_msgs::{Cell, ControlKind, Mode, Role, RoleState, Status};
use deltacell_runtime::monotonic_ns;

use crate::describe::{describe_grant, run_health};
use crate::error::SuperviseError;
use crate::findings::{Finding, closed_run, left_run, logger_timeout_ns};
use crate::health::{Health, RunShape};
use crate::launch::{Launch, Procs, exited, exits, pid_of, shutdown, spawn};
use crate::link::{ControlLink, START_LEAD_NS, Segment};
use crate::operate::Operator;
use crate::stop::FaultStop;
use crate::{Ended, Plan, Progress};

/// How often the supervisor looks.
const LOOK: Duration = Duration::from_millis(2);

/// Runs the session: see the crate's documentation.
pub(crate) fn run(
    scenario: &Scenario,
    plan: &Plan,
    live: Option<std::net::SocketAddr>,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, SuperviseError> {
    let cell = scenario.cell();
    if !plan.attach {
        let alive = crate::cleanup_dead_nodes(&cell)?;
        if let Some(pid) = alive.first() {
            return Err(SuperviseError::AlreadyRunning {
                cell: scenario.name.clone(),
                pid: *pid,
            });
        }
    }
    let node = cell.node("deltacell-supervisor")?;
    // The control path (`deltacell set`, …): opened before anything starts, so
    // that a cell that runs can be operated from its first iteration.
    let operator = Operator::open(scenario)?;
    let link = ControlLink::open(
        &cell,
        &node,
        plan.iterations,
        plan.first_iterations.clone(),
        plan.mode,
    )?;
    let interrupted = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&interrupted))
            .map_err(SuperviseError::Signals)?;
    }
    let mut session = Session {
        scenario,
        plan,
        cell,
        procs: Procs::default(),
        link,
        interrupted,
        awake: crate::awake::Awake::default(),
        operator,
    };
    if !plan.attach {
        session.awake = crate::awake::keep_awake(scenario);
        if let Some(text) = session.awake.note.clone() {
            progress(Progress::Note { text });
        }
        session.start(live, progress)?;
    }
    if let Some(ended) = session.wait_ready(progress)? {
        return Ok(ended);
    }
    // Each planned controller's run, cut into several by the operator's
    // changes (each change ends a run at an iteration boundary; the next goes on).
    let mut run = 0u32;
    for &controller in &plan.controllers {
        let mut seg = Segment {
            controller,
            first: session.link.first_of(controller),
            carry: false,
            hold: false,
            revision: session.operator.revision(),
        };
        loop {
            let ended = session.watch_run(run, &mut seg, progress)?;
            run += 1;
            match ended {
                RunEnd::Ended(ended) => return Ok(ended),
                RunEnd::Done => break,
                RunEnd::Continue(next) => seg = next,
            }
        }
    }
    shutdown(&mut session.procs, &mut session.link, &session.cell);
    Ok(Ended::Completed)
}

/// What a session holds while it runs.
struct Session<'a> {
    scenario: &'a Scenario,
    plan: &'a Plan,
    cell: Cell,
    /// Killed and reaped on any way out (`Procs::drop`).
    procs: Procs,
    link: ControlLink,
    interrupted: Arc<AtomicBool>,
    /// How the cores are kept awake (held to the session's end).
    awake: crate::awake::Awake,
    /// The control path: the operator's changes.
    operator: Operator,
}

/// How a run ended for the session.
enum RunEnd {
    /// The session ended with it (a fault stop, an interruption).
    Ended(Ended),
    /// The planned controller's run is complete.
    Done,
    /// An operator's change cut it: this run follows.
    Continue(Segment),
}

impl Session<'_> {
    /// Starts the auxiliary processes first (the roles may need them: a bridge
    /// plant its drive), then the roles, telling them how their cores are kept
    /// awake if any is. A start that fails kills what was started.
    fn start(
        &mut self,
        live: Option<std::net::SocketAddr>,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<(), SuperviseError> {
        let launches = self
            .scenario
            .auxiliary
            .iter()
            .map(Launch::Auxiliary)
            .chain(Role::ALL.into_iter().map(Launch::Role));
        for what in launches {
            let p = spawn(self.scenario, self.plan, live, self.awake.by, what)?;
            progress(Progress::Started {
                name: p.name.clone(),
                pid: p.pid,
                auxiliary: p.auxiliary,
            });
            self.procs.push(p);
        }
        Ok(())
    }

    /// Waits until every role is connected and ready, then says what each was
    /// granted. `Some` if the session ended meanwhile (a process exited, an
    /// interruption).
    fn wait_ready(
        &mut self,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Option<Ended>, SuperviseError> {
        let timing = self.scenario.timing;
        let t0 = monotonic_ns();
        let ready = |s: Option<Status>| s.is_some_and(|s| s.state == RoleState::Ready);
        loop {
            self.link.poll()?;
            if let Some(fault) = exited(&mut self.procs) {
                shutdown(&mut self.procs, &mut self.link, &self.cell);
                return Ok(Some(Ended::Fault(fault)));
            }
            if Role::ALL.iter().all(|r| ready(self.link.status(*r))) {
                break;
            }
            if self.interrupted.load(Ordering::Relaxed) {
                shutdown(&mut self.procs, &mut self.link, &self.cell);
                return Ok(Some(Ended::Interrupted(
                    "interrupted before the cell was ready".into(),
                )));
            }
            if monotonic_ns() - t0 > timing.ready_timeout_ns {
                let missing: Vec<&'static str> = Role::ALL
                    .iter()
                    .filter(|r| !ready(self.link.status(**r)))
                    .map(|r| r.name())
                    .collect();
                shutdown(&mut self.procs, &mut self.link, &self.cell);
                return Err(SuperviseError::NotReady {
                    missing,
                    within_s: timing.ready_timeout_ns as f64 * 1e-9,
                });
            }
            std::thread::sleep(LOOK);
        }
        for r in Role::ALL {
            if let Some(s) = self.link.status(r) {
                progress(Progress::Ready {
                    role: r.name().to_string(),
                    pid: s.pid,
                    granted: describe_grant(&s),
                });
            }
        }
        Ok(None)
    }

    /// Starts run `run` as `seg` says and watches it to its end, taking the
    /// operator's changes meanwhile.
    fn watch_run(
        &mut self,
        run: u32,
        seg: &mut Segment,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<RunEnd, SuperviseError> {
        let (scenario, plan) = (self.scenario, self.plan);
        let timing = scenario.timing;
        let name = scenario.controllers[seg.controller as usize].name.clone();
        self.link.start(run, seg)?;
        let total = if seg.hold {
            u64::MAX
        } else {
            u64::from((plan.iterations + 1).saturating_sub(seg.first))
                * scenario.references.len() as u64
        };
        let realtime = plan.mode == Mode::Realtime;
        let mut health = Health::new(RunShape {
            mode: plan.mode,
            run,
            total,
            lead: u64::from(timing.setpoint_lead).min(total),
            buffer: timing.logger_buffer as u64,
            t0_ns: monotonic_ns() + START_LEAD_NS,
            timeout_ns: timing.progress_timeout_ns(realtime),
            logger_timeout_ns: logger_timeout_ns(scenario, realtime),
        });
        let mut lag_named = false;
        let mut last_iteration = 0;
        let mut next: Option<Segment> = None;
        loop {
            self.link.poll()?;
            let found = self.look(run, &mut health, &mut lag_named, progress);
            if !found.is_empty() {
                let mut stop = FaultStop {
                    procs: &mut self.procs,
                    link: &mut self.link,
                    cell: &self.cell,
                    run,
                    out: (!plan.attach).then_some(plan.out.as_path()),
                };
                return Ok(RunEnd::Ended(stop.run(found, progress)));
            }
            if next.is_none() {
                next = self
                    .operator
                    .look(run, seg, plan.iterations, &mut self.link, progress)?;
            }
            if let Some(l) = self.link.status(Role::Logger)
                && l.run == run
            {
                if l.last_iteration != last_iteration && !seg.hold {
                    last_iteration = l.last_iteration;
                    let plant = self.link.status(Role::Plant).unwrap_or_default();
                    progress(Progress::Iteration {
                        controller: name.clone(),
                        k: l.last_iteration,
                        of: plan.iterations,
                        rmse_x_mm: l.last_rmse_x_mm,
                        rmse_z_mm: l.last_rmse_z_mm,
                        command_misses: plant.command_misses,
                        overruns: plant.overruns,
                        skipped_cycles: plant.skipped_cycles,
                    });
                }
                if l.state == RoleState::Finished {
                    if !seg.hold {
                        progress(run_health(&name, &health));
                    }
                    return Ok(match next {
                        Some(n) => RunEnd::Continue(n),
                        None => RunEnd::Done,
                    });
                }
            }
            if self.interrupted.load(Ordering::Relaxed) {
                self.link.send(
                    ControlKind::Stop,
                    run,
                    seg.controller,
                    "interrupted (SIGINT/SIGTERM)",
                )?;
                wait_logger(&mut self.link, run, Duration::from_secs(3));
                shutdown(&mut self.procs, &mut self.link, &self.cell);
                return Ok(RunEnd::Ended(Ended::Interrupted(format!(
                    "interrupted during {}",
                    if seg.hold { "a hold" } else { name.as_str() }
                ))));
            }
            std::thread::sleep(LOOK);
        }
    }

    /// Everything wrong at this look, deaths and hangs before safe stops (a safe
    /// stop found in the same look is their consequence, not the cause). Names the
    /// logger's lag near its buffer once, as a note or (`on_logger_lag =
    /// "safe_stop"`) a finding.
    fn look(
        &mut self,
        run: u32,
        health: &mut Health,
        lag_named: &mut bool,
        progress: &mut dyn FnMut(Progress),
    ) -> Vec<Finding> {
        let timing = self.scenario.timing;
        let now = monotonic_ns();
        let mut found = exits(&mut self.procs);
        // A hung role: work waited for it and it completed nothing for longer than
        // the mode's bound (`health`).
        let status = self.link.statuses();
        let ended: [bool; 4] = std::array::from_fn(|i| {
            found.iter().any(|f| f.names(Role::ALL[i])) || left_run(status[i], run)
        });
        for stall in health.look(now, &status, &ended) {
            let pid = pid_of(&self.procs, &self.link, stall.role);
            found.push(Finding::Hung {
                role: stall.role,
                text: format!(
                    "{} (pid {pid}) hung: no progress for {} ms with work waiting ({})",
                    stall.role.name(),
                    stall.for_ns / 1_000_000,
                    stall.waiting
                ),
            });
        }
        // The logger's lag near its buffer: not a hang, a matter of the buffer.
        if let Some(lag) = health.logger_lag(&status)
            && !*lag_named
        {
            *lag_named = true;
            let buffer = timing.logger_buffer as u64;
            match timing.on_logger_lag {
                LoggerLagPolicy::SafeStop => found.push(Finding::Lag {
                    text: format!(
                        "logger fell behind by {lag} cycles, buffer {buffer} (timing.on_logger_lag = \"safe_stop\")"
                    ),
                }),
                LoggerLagPolicy::Continue => progress(Progress::LoggerLag {
                    behind: lag,
                    buffer,
                }),
            }
        }
        // A role reporting a fault.
        for s in status
            .iter()
            .flatten()
            .filter(|s| s.run == run && s.state == RoleState::SafeStop)
        {
            found.push(Finding::safe_stop(s));
        }
        found
    }
}

/// Waits until the logger has closed run `run` (or `limit` passed).
fn wait_logger(link: &mut ControlLink, run: u32, limit: Duration) {
    let end = monotonic_ns() + limit.as_nanos() as u64;
    while monotonic_ns() < end {
        let _ = link.poll();
        if closed_run(link, run) {
            return;
        }
        std::thread::sleep(LOOK);
    }
}
