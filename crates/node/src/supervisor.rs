//! `deltacell run`: starts the cell's processes, waits until every port is connected
//! and every role is ready, runs each controller in turn, watches health (child
//! exit, progress, reported faults, SIGINT/SIGTERM), stops everything in order and
//! leaves no stale iceoryx2 resources behind.
//!
//! Before the roles it starts the scenario's auxiliary processes (`[auxiliary.<name>]`:
//! programs the cell needs that are not roles, such as a drive emulator): watched for
//! exit like a role (an exit is a fault), without progress, stopped after the roles.
//!
//! Busy is not hung: a death is found at once (waitpid), a hang by progress
//! ([`crate::health`]: work waited for the role and it completed nothing for
//! `progress_timeout_ms`, or `progress_timeout_realtime_ms`), never by a late
//! heartbeat. A starved role slows the cell; it does not stop it. The logger's
//! lag is its buffer's matter: named near the buffer's end, then counted or a
//! safe stop (`on_logger_lag`).
//!
//! A fault stop is fast and names the root cause. What is found at one look is
//! ordered deaths and hangs first, safe stops after (their consequence). A hung
//! role cannot answer: it is SIGKILLed at once. A safe stop whose detail names
//! another role as its cause (the plant's begin `controller: …` or
//! `trajectory: …`; a starved controller's says `trajectory silent for 35 ms`)
//! makes that role the root cause if it has been silent (no status at all) for
//! [`SUSPECT_SILENCE_NS`], then or while the cell stops: it is hung too, killed,
//! and named first (`trajectory (pid N) hung: silent for 352 ms; then: plant
//! (pid M) safe stop: trajectory: 51 command misses …`). Then safe stop to the
//! survivors, the logger closes the run until 0.5 s after the finding, shutdown
//! (roles killed at 0.8 s, auxiliary processes 0.1 s later), reap: the
//! supervisor exits within 1 s of the finding and says when it stopped. A logger
//! lost mid-run leaves files cut back to its last completed iteration, `run.mcap`
//! included (completed with its index: [`deltacell_record::recover`]).

use std::collections::BTreeMap;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use deltacell_config::{AuxiliarySpec, LoggerLagPolicy, Scenario};
use deltacell_msgs::{Cell, Control, ControlKind, Mode, Role, RoleState, Status, Topic};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;

use crate::context::{RoleError, role_index};
use crate::health::{Health, RunShape};
use crate::monotonic_ns;

/// How far after `Start` cycle 0 is due (ns).
const START_LEAD_NS: u64 = 50_000_000;

/// What to run.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The config file, as given (passed on to every role).
    pub config: PathBuf,
    /// Output folder (the logger writes there).
    pub out: PathBuf,
    /// Lockstep or realtime.
    pub mode: Mode,
    /// Indices of the controllers to run, in order.
    pub controllers: Vec<u32>,
    /// Iterations per controller.
    pub iterations: u32,
    /// Do not start processes: use roles already started by hand.
    pub attach: bool,
    /// This executable (`deltacell`), for roles without a configured command.
    pub exe: PathBuf,
}

/// What the supervisor reports while it runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Progress {
    /// A process started, became ready, or the like: worth a line in any log.
    Note(String),
    /// The logger completed an iteration.
    Iteration {
        /// The controller's name.
        controller: String,
        /// Iteration just completed.
        k: u32,
        /// Iterations of the run.
        of: u32,
        /// Its RMSE x (mm).
        rmse_x_mm: f64,
        /// Its RMSE z (mm).
        rmse_z_mm: f64,
        /// Command misses so far in the run (realtime).
        command_misses: u64,
        /// Overruns so far in the run (realtime: the plant woke past a slot).
        overruns: u64,
        /// Cycles those overruns skipped.
        skipped_cycles: u64,
    },
}

/// How the session ended, if not cleanly.
#[derive(Debug)]
pub enum Ended {
    /// Every run completed.
    Completed,
    /// SIGINT/SIGTERM: orderly stop after the completed iterations.
    Interrupted(String),
    /// A process died, hung or reported a fault.
    Fault(String),
}

/// A started process: a role or an auxiliary one.
struct Proc {
    /// How notes and faults name it: the role's name or the auxiliary's.
    name: String,
    /// An auxiliary process: no `Control`, no heartbeat; stopped after the roles.
    auxiliary: bool,
    /// None once reaped.
    child: Option<Child>,
    pid: u32,
}

/// What [`spawn`] starts.
#[derive(Clone, Copy)]
enum Launch<'a> {
    Role(Role),
    Auxiliary(&'a AuxiliarySpec),
}

/// The processes the session started. Dropped on any way out of the session, an
/// early error included: whatever still runs then is killed and reaped, so nothing
/// outlives `deltacell run`.
#[derive(Default)]
struct Procs(Vec<Proc>);

impl std::ops::Deref for Procs {
    type Target = Vec<Proc>;
    fn deref(&self) -> &Vec<Proc> {
        &self.0
    }
}

impl std::ops::DerefMut for Procs {
    fn deref_mut(&mut self) -> &mut Vec<Proc> {
        &mut self.0
    }
}

impl Drop for Procs {
    fn drop(&mut self) {
        let _ = kill_all(&mut self.0, |_| true);
    }
}

/// Publishes a control request: (kind, run, controller, detail).
type SendControl<'a> = dyn FnMut(ControlKind, u32, u32, &str) -> Result<(), RoleError> + 'a;

/// Drains the status topic into the last status seen per role.
type PollStatus<'a> = dyn Fn(&mut BTreeMap<&'static str, Status>) -> Result<(), RoleError> + 'a;

/// Runs the session.
///
/// # Errors
/// Setup errors (iceoryx2, spawning, roles not ready in time).
pub fn supervise(
    scenario: &Scenario,
    plan: &Plan,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, RoleError> {
    supervise_live(scenario, plan, None, progress)
}

/// Runs the session, the logger serving the live view on `live` if given (its
/// command gets `--live <addr>`, as it gets `--out <dir>`).
///
/// # Errors
/// As [`supervise`].
pub fn supervise_live(
    scenario: &Scenario,
    plan: &Plan,
    live: Option<std::net::SocketAddr>,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, RoleError> {
    let ended = session(scenario, plan, live, progress);
    // Every node of the cell is gone now, ours included: leave nothing behind.
    let _ = crate::cell_of(scenario).remove_leftovers();
    ended
}

fn session(
    scenario: &Scenario,
    plan: &Plan,
    live: Option<std::net::SocketAddr>,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, RoleError> {
    let cell = crate::cell_of(scenario);
    if !plan.attach {
        let alive = cleanup_dead_nodes(&cell)?;
        if let Some(pid) = alive.first() {
            return Err(format!(
                "cell {:?} is already running (a node of process {pid} is alive); stop it or give this config another [cell] name",
                scenario.name
            )
            .into());
        }
    }
    let node = cell.node("deltacell-supervisor")?;
    let control_pub = cell
        .open::<Control>(&node, Topic::Control)?
        .publisher_builder()
        .create()?;
    let status_sub = cell
        .open::<Status>(&node, Topic::Status)?
        .subscriber_builder()
        .create()?;
    let wakers = Role::ALL
        .iter()
        .map(|r| Ok((*r, cell.open_wake(&node, *r)?.notifier_builder().create()?)))
        .collect::<Result<Vec<_>, RoleError>>()?;
    let interrupted = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&interrupted))?;
    }

    let mut procs = Procs::default();
    if !plan.attach {
        // The auxiliary processes first: the roles may need them (a bridge plant its
        // drive). A start that fails kills what was started (`Procs::drop`).
        let launches = scenario
            .auxiliary
            .iter()
            .map(Launch::Auxiliary)
            .chain(Role::ALL.into_iter().map(Launch::Role));
        for what in launches {
            let p = spawn(scenario, plan, live, what)?;
            progress(Progress::Note(format!(
                "started {} (pid {})",
                p.name, p.pid
            )));
            procs.push(p);
        }
    }
    let mut seen: BTreeMap<&'static str, Status> = BTreeMap::new();
    let mut seq = 0u64;
    let mut send =
        |kind: ControlKind, run: u32, controller: u32, detail: &str| -> Result<(), RoleError> {
            seq += 1;
            let mut c = Control {
                seq,
                // Cycle 0 is due 50 ms after Start: every role has seen it and
                // settled; from then on every role knows the schedule t0 + n·h.
                t0_ns: if kind == ControlKind::Start {
                    monotonic_ns() + START_LEAD_NS
                } else {
                    0
                },
                kind,
                run,
                controller,
                iterations: plan.iterations,
                mode: plan.mode,
                ..Control::default()
            };
            c.set_detail(detail);
            control_pub.send_copy(c)?;
            for (_, w) in &wakers {
                let _ = w.notify();
            }
            Ok(())
        };

    let timing = scenario.timing;
    let poll = |seen: &mut BTreeMap<&'static str, Status>| -> Result<(), RoleError> {
        while let Some(s) = status_sub.receive()? {
            seen.insert(s.role.name(), *s);
        }
        Ok(())
    };

    // Every role connected and ready.
    let t0 = monotonic_ns();
    loop {
        poll(&mut seen)?;
        if let Some(fault) = exited(&mut procs) {
            shutdown(&mut procs, &mut send, &cell);
            return Ok(Ended::Fault(fault));
        }
        let ready = Role::ALL.iter().all(|r| {
            seen.get(r.name())
                .copied()
                .is_some_and(|s| s.state == RoleState::Ready)
        });
        if ready {
            break;
        }
        if interrupted.load(Ordering::Relaxed) {
            shutdown(&mut procs, &mut send, &cell);
            return Ok(Ended::Interrupted(
                "interrupted before the cell was ready".into(),
            ));
        }
        if monotonic_ns() - t0 > timing.ready_timeout_ns {
            let missing: Vec<&str> = Role::ALL
                .iter()
                .filter(|r| {
                    seen.get(r.name())
                        .copied()
                        .is_none_or(|s| s.state != RoleState::Ready)
                })
                .map(|r| r.name())
                .collect();
            shutdown(&mut procs, &mut send, &cell);
            return Err(format!(
                "timeout: {} did not report ready within {:.1} s",
                missing.join(", "),
                timing.ready_timeout_ns as f64 * 1e-9
            )
            .into());
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    for r in Role::ALL {
        if let Some(s) = seen.get(r.name()).copied() {
            progress(Progress::Note(format!(
                "{} ready: {}",
                r.name(),
                describe_grant(&s)
            )));
        }
    }

    for (run, controller) in plan.controllers.iter().enumerate() {
        let run = run as u32;
        let name = &scenario.controllers[*controller as usize].name;
        send(ControlKind::Start, run, *controller, "")?;
        let total = u64::from(plan.iterations) * scenario.references.len() as u64;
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
        loop {
            poll(&mut seen)?;
            let now = monotonic_ns();
            // Everything wrong at this look, deaths and hangs before safe stops (a
            // safe stop found in the same look is their consequence, not the cause).
            let mut found = exits(&mut procs);
            // A hung role: work waited for it and it completed nothing for longer
            // than the mode's bound (`health`).
            let status: [Option<Status>; 4] = Role::ALL.map(|r| seen.get(r.name()).copied());
            let ended: [bool; 4] = std::array::from_fn(|i| {
                found.iter().any(|f| f.names(Role::ALL[i])) || left_run(status[i], run)
            });
            for stall in health.look(now, &status, &ended) {
                let pid = pid_of(&procs, &seen, stall.role);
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
                && !lag_named
            {
                lag_named = true;
                let text = format!(
                    "logger fell behind by {lag} cycles, buffer {}",
                    timing.logger_buffer
                );
                match timing.on_logger_lag {
                    LoggerLagPolicy::SafeStop => found.push(Finding::Lag {
                        text: format!("{text} (timing.on_logger_lag = \"safe_stop\")"),
                    }),
                    LoggerLagPolicy::Continue => progress(Progress::Note(format!(
                        "{text}: the oldest samples are dropped, counted and marked (timing.on_logger_lag = \"continue\")"
                    ))),
                }
            }
            // A role reporting a fault.
            for s in Role::ALL
                .iter()
                .filter_map(|r| seen.get(r.name()))
                .filter(|s| s.run == run && s.state == RoleState::SafeStop)
            {
                found.push(Finding::safe_stop(s));
            }
            if !found.is_empty() {
                let mut stop = FaultStop {
                    procs: &mut procs,
                    seen: &mut seen,
                    poll: &poll,
                    cell: &cell,
                    run,
                    out: (!plan.attach).then_some(plan.out.as_path()),
                };
                return Ok(stop.run(found, &mut send, progress));
            }
            let logger = seen.get("logger").copied();
            if let Some(l) = logger
                && l.run == run
            {
                if l.last_iteration != last_iteration {
                    last_iteration = l.last_iteration;
                    let plant = seen.get("plant").copied().unwrap_or_default();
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
                    progress(Progress::Note(describe_health(name, &health)));
                    break;
                }
            }
            if interrupted.load(Ordering::Relaxed) {
                send(
                    ControlKind::Stop,
                    run,
                    *controller,
                    "interrupted (SIGINT/SIGTERM)",
                )?;
                wait_logger(&mut seen, &poll, run, Duration::from_secs(3));
                shutdown(&mut procs, &mut send, &cell);
                return Ok(Ended::Interrupted(format!("interrupted during {name}")));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
    shutdown(&mut procs, &mut send, &cell);
    Ok(Ended::Completed)
}

/// How long a fault stop may take, counted from the moment the fault was found:
/// the logger has until then to close the run (its files), the roles until
/// [`FAULT_ROLES_EXIT_NS`] to exit on `Shutdown`; whoever is late is killed. With
/// [`FAULT_AUXILIARY_GRACE`] for the auxiliary processes, a fault stop ends within
/// 0.9 s of its finding, whatever a survivor does.
const FAULT_LOGGER_CLOSE_NS: u64 = 500_000_000;
/// See [`FAULT_LOGGER_CLOSE_NS`].
const FAULT_ROLES_EXIT_NS: u64 = 800_000_000;
/// See [`FAULT_LOGGER_CLOSE_NS`].
const FAULT_AUXILIARY_GRACE: Duration = Duration::from_millis(100);
/// The least a role gets to exit after `Shutdown` in a fault stop.
const FAULT_MIN_ROLE_GRACE: Duration = Duration::from_millis(100);

/// Graces of an orderly shutdown (run completed, interrupted, not ready).
const ROLE_GRACE: Duration = Duration::from_secs(3);
/// See [`ROLE_GRACE`].
const AUXILIARY_GRACE: Duration = Duration::from_secs(1);

/// A fault the supervisor found.
#[derive(Debug, Clone)]
enum Finding {
    /// A process exited or was killed by a signal.
    Died { who: String, text: String },
    /// A role that completed nothing with work waiting, or silent after a safe
    /// stop it caused: it cannot answer, it is killed.
    Hung { role: Role, text: String },
    /// The logger's lag near its buffer, with `on_logger_lag = "safe_stop"`: the
    /// cell stops, the logger (alive) closes its files.
    Lag { text: String },
    /// A role reported a safe stop; `blames` is the role its detail names as the cause.
    SafeStop { text: String, blames: Option<Role> },
}

impl Finding {
    fn safe_stop(s: &Status) -> Self {
        let detail = s.detail();
        Self::SafeStop {
            text: format!("{} (pid {}) safe stop: {detail}", s.role.name(), s.pid),
            blames: blamed(s.role, &detail),
        }
    }

    /// True if this is the death or hang of `role`.
    fn names(&self, role: Role) -> bool {
        match self {
            Self::Died { who, .. } => who == role.name(),
            Self::Hung { role: r, .. } => *r == role,
            Self::SafeStop { .. } | Self::Lag { .. } => false,
        }
    }
}

/// A role a safe stop blames, silent for longer than this since its last status,
/// is hung: a live role publishes one every heartbeat, waiting or not, and a
/// shared machine does not keep one from running this long (measured: README).
const SUSPECT_SILENCE_NS: u64 = 300_000_000;

/// The logger's progress bound: the mode's, or in realtime the time its buffer
/// takes to fill if longer (its slack: 16.4 s at 1 kHz, 1.6 s at 10 kHz with the
/// shipped 16384).
fn logger_timeout_ns(scenario: &Scenario, realtime: bool) -> u64 {
    let timeout = scenario.timing.progress_timeout_ns(realtime);
    if realtime {
        let h_ns = (scenario.period * 1e9).round() as u64;
        timeout.max(scenario.timing.logger_buffer as u64 * h_ns)
    } else {
        timeout
    }
}

/// How a run's health went, for its closing note: the longest wait with work
/// waiting and nothing completed, per role, against the bound.
fn describe_health(name: &str, health: &Health) -> String {
    let roles: Vec<String> = Role::ALL
        .iter()
        .map(|r| {
            format!(
                "{} {} ms",
                r.name(),
                health.longest_stall_ns(*r) / 1_000_000
            )
        })
        .collect();
    format!(
        "{name}: longest stall (work waiting, nothing completed): {}; progress bound {} ms, the logger's {} ms",
        roles.join(", "),
        health.shape().timeout_ns / 1_000_000,
        health.shape().logger_timeout_ns / 1_000_000
    )
}

/// The role a safe stop's detail names as its cause, other than the reporter: the
/// plant's stops begin with it (`trajectory: 51 command misses in a row …`,
/// `controller: watchdog …`), and a starved controller's says `trajectory silent`.
fn blamed(reporter: Role, detail: &str) -> Option<Role> {
    let named = |name: &str| {
        Role::ALL
            .into_iter()
            .find(|r| r.name() == name && *r != reporter)
    };
    detail
        .split_once(':')
        .and_then(|(head, _)| named(head.trim()))
        .or_else(|| {
            detail
                .contains("trajectory silent")
                .then_some(Role::Trajectory)
        })
        .filter(|r| *r != reporter)
}

/// The pid of `role`: its child's, or the one its status gives.
fn pid_of(procs: &[Proc], seen: &BTreeMap<&'static str, Status>, role: Role) -> u32 {
    procs
        .iter()
        .find(|p| !p.auxiliary && p.name == role.name())
        .map(|p| p.pid)
        .or_else(|| seen.get(role.name()).map(|s| s.pid))
        .unwrap_or(0)
}

/// SIGKILL to role `name` (if it is a child still running), and reap. True if it
/// was killed.
fn kill_role(procs: &mut [Proc], name: &str) -> bool {
    let mut killed = false;
    for p in procs.iter_mut().filter(|p| !p.auxiliary && p.name == name) {
        if let Some(c) = p.child.as_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
                killed = true;
            }
            let _ = c.wait();
        }
        p.child = None;
    }
    killed
}

/// What the supervisor tells of a fault: the root cause first, then what followed.
struct Account {
    found_at_ns: u64,
    items: Vec<String>,
    /// Roles found dead or hung.
    gone: Vec<Role>,
    /// Roles the supervisor killed, found hung.
    killed: Vec<Role>,
    /// A role a safe stop named as its cause, not silent (yet), and where that
    /// safe stop stands in `items`: found silent later, it goes before it.
    suspect: Option<(Role, usize)>,
}

impl Account {
    fn text(&self) -> String {
        self.items.join("; then: ")
    }

    /// The suspect (the role the safe stop at `items[at]` blamed), once silent for
    /// more than [`SUSPECT_SILENCE_NS`] (a live role publishes a status every
    /// heartbeat period), is the root cause: hung, killed at once, named
    /// before that safe stop. A suspect that reported `Stopped` (it answered the
    /// shutdown) or exited is not hung. Only the suspect: any other role is left
    /// to the shutdown and its grace (a plant taking the torque off, say, is busy,
    /// not hung).
    fn check_suspect(&mut self, procs: &mut [Proc], seen: &BTreeMap<&'static str, Status>) {
        let Some((role, at)) = self.suspect else {
            return;
        };
        let status = seen.get(role.name()).copied();
        let exited = procs
            .iter_mut()
            .find(|p| !p.auxiliary && p.name == role.name())
            .is_some_and(|p| !running(p));
        if exited || status.is_some_and(|s| s.state == RoleState::Stopped) {
            self.suspect = None;
            return;
        }
        // Since its last status was published: the safe stop's evidence.
        let silent = monotonic_ns().saturating_sub(status.map_or(0, |s| s.time_ns));
        if silent > SUSPECT_SILENCE_NS {
            let text = format!(
                "{} (pid {}) hung: silent for {} ms",
                role.name(),
                pid_of(procs, seen, role),
                silent / 1_000_000
            );
            if kill_role(procs, role.name()) {
                self.killed.push(role);
            }
            self.gone.push(role);
            self.items.insert(at, text);
            self.suspect = None;
        }
    }
}

/// A fault stop under way: what it needs of the session.
struct FaultStop<'a, 'p> {
    procs: &'a mut Procs,
    seen: &'a mut BTreeMap<&'static str, Status>,
    poll: &'a PollStatus<'p>,
    cell: &'a Cell,
    run: u32,
    /// The run folder, if the logger is the supervisor's child.
    out: Option<&'a Path>,
}

impl FaultStop<'_, '_> {
    /// Stops the cell after `found` (all found at one look): the dead and hung
    /// first, hung roles killed at once; a role a safe stop blames and that is
    /// silent is the root cause, hung too; safe stop to the survivors; the logger
    /// closes the run (until 0.5 s after the finding); shutdown, late roles killed
    /// (0.8 s); auxiliary processes; reap. The account leads with the root cause.
    fn run(
        &mut self,
        mut found: Vec<Finding>,
        send: &mut SendControl<'_>,
        progress: &mut dyn FnMut(Progress),
    ) -> Ended {
        let found_at = monotonic_ns();
        // Stable: deaths, hangs and a lag in the order found, then the safe stops.
        found.sort_by_key(|f| matches!(f, Finding::SafeStop { .. }));
        let mut account = Account {
            found_at_ns: found_at,
            items: Vec::new(),
            gone: Vec::new(),
            killed: Vec::new(),
            suspect: None,
        };
        for f in found {
            match f {
                Finding::Died { who, text } => {
                    if let Some(r) = Role::ALL.into_iter().find(|r| r.name() == who) {
                        account.gone.push(r);
                    }
                    account.items.push(text);
                }
                Finding::Hung { role, text } => {
                    if kill_role(self.procs, role.name()) {
                        account.killed.push(role);
                    }
                    account.gone.push(role);
                    account.items.push(text);
                }
                Finding::Lag { text } => account.items.push(text),
                Finding::SafeStop { text, blames } => {
                    account.items.push(text);
                    if let Some(r) = blames
                        && !account.gone.contains(&r)
                        && account.suspect.is_none()
                    {
                        account.suspect = Some((r, account.items.len() - 1));
                    }
                }
            }
        }
        account.check_suspect(self.procs, self.seen);
        progress(Progress::Note(format!(
            "fault found: {}; stopping the cell",
            account.text()
        )));
        let _ = send(ControlKind::SafeStop, self.run, 0, &account.text());

        // The logger closes the run (its files), unless it is gone.
        let logger_close_by = found_at + FAULT_LOGGER_CLOSE_NS;
        let mut logger_closed = false;
        while !account.gone.contains(&Role::Logger) && monotonic_ns() < logger_close_by {
            let _ = (self.poll)(self.seen);
            account.check_suspect(self.procs, self.seen);
            logger_closed = closed_run(self.seen, self.run);
            let running_logger = self
                .procs
                .iter_mut()
                .any(|p| !p.auxiliary && p.name == Role::Logger.name() && running(p));
            if logger_closed || (!self.procs.is_empty() && !running_logger) {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }

        let role_grace =
            Duration::from_nanos((found_at + FAULT_ROLES_EXIT_NS).saturating_sub(monotonic_ns()))
                .max(FAULT_MIN_ROLE_GRACE);
        let (seen, poll) = (&mut *self.seen, self.poll);
        let late = shutdown_within(
            self.procs,
            send,
            self.cell,
            role_grace,
            FAULT_AUXILIARY_GRACE,
            &mut |procs: &mut [Proc]| {
                let _ = poll(seen);
                account.check_suspect(procs, seen);
            },
        );
        let logger_killed =
            account.killed.contains(&Role::Logger) || late.iter().any(|n| n == Role::Logger.name());
        let mut text = account.text();
        let logger_dead = account.gone.contains(&Role::Logger);
        if (logger_dead || logger_killed) && !logger_closed {
            let end = self
                .out
                .and_then(trim_to_completed)
                .map_or_else(String::new, |e| format!(" ({e})"));
            text.push_str(&format!(
                "; the logger {}: the files end at its last completed iteration{end}",
                if logger_killed { "was killed" } else { "died" }
            ));
        }
        let late: Vec<&String> = late
            .iter()
            .filter(|n| n.as_str() != Role::Logger.name())
            .collect();
        if !late.is_empty() {
            text.push_str(&format!(
                "; killed at the end of the shutdown grace: {}",
                late.iter()
                    .map(|n| n.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ));
        }
        text.push_str(&format!(
            "; cell stopped {:.2} s after the fault was found",
            (monotonic_ns() - account.found_at_ns) as f64 * 1e-9
        ));
        Ended::Fault(text)
    }
}

/// True once the logger has closed run `run`.
fn closed_run(seen: &BTreeMap<&'static str, Status>, run: u32) -> bool {
    left_run(seen.get("logger").copied(), run)
}

/// True if `status` says its role has left run `run`: finished, safe-stopped
/// or exiting.
fn left_run(status: Option<Status>, run: u32) -> bool {
    status.is_some_and(|s| {
        s.run == run
            && matches!(
                s.state,
                RoleState::Finished | RoleState::SafeStop | RoleState::Stopped
            )
    })
}

/// After the logger was lost mid-run: completes `run.mcap` up to its last
/// complete iteration ([`deltacell_record::recover`]: cut back, index added), then
/// cuts `iterations.csv` and `trace.csv` back to the iterations both
/// `summary.json` and the record hold, and drops from the summary any the record
/// lacks (the writer commits an iteration after the other files), saying where
/// the record ends (`record_ends`). The summary is replaced atomically, the CSV
/// files are appended to, so a logger stopped mid-write can leave a row or a part
/// of one beyond it. Returns the last completed iteration, described.
fn trim_to_completed(out: &Path) -> Option<String> {
    let summary_path = out.join("summary.json");
    let mut summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary_path).ok()?).ok()?;
    let record = out.join(deltacell_record::FILE_NAME);
    let in_record: Option<Vec<(String, u64)>> = record
        .exists()
        .then(|| deltacell_record::recover(&record).ok())
        .flatten()
        .filter(|r| !r.was_complete)
        .map(|r| {
            r.iterations
                .into_iter()
                .map(|(_, c, k)| (c, u64::from(k)))
                .collect()
        });
    let mut done: Vec<(String, u64)> = Vec::new();
    for c in summary["controllers"].as_array_mut()? {
        let name = c["name"].as_str().unwrap_or_default().to_string();
        if let Some(its) = c["iterations"].as_array_mut() {
            if let Some(kept) = &in_record {
                its.retain(|it| kept.contains(&(name.clone(), it["k"].as_u64().unwrap_or(0))));
            }
            for it in its.iter() {
                done.push((name.clone(), it["k"].as_u64().unwrap_or(0)));
            }
        }
    }
    let ends = match done.last() {
        Some((name, k)) => format!("iteration {k} of {name}"),
        None => "none completed".into(),
    };
    if in_record.is_some() {
        summary["record_ends"] = serde_json::Value::String(format!(
            "{ends}: the logger was lost; run.mcap, iterations.csv and trace.csv hold every sample up to there"
        ));
        let tmp = out.join("summary.tmp");
        if let Ok(text) = serde_json::to_string_pretty(&summary)
            && std::fs::write(&tmp, text).is_ok()
        {
            let _ = std::fs::rename(&tmp, &summary_path);
        }
    }
    // Rows are written in order: keep the header and the rows of completed
    // iterations (name in column 0, k in column `k`), up to the first other one.
    let trim = |file: &str, k: usize| {
        let path = out.join(file);
        let Ok(text) = std::fs::read_to_string(&path) else {
            return;
        };
        let mut keep = 0;
        for (n, line) in text.split_inclusive('\n').enumerate() {
            let f: Vec<&str> = line.trim_end().split(',').collect();
            let ours = n == 0
                || (f.len() > k
                    && done
                        .iter()
                        .any(|(name, kk)| f[0] == name && f[k] == kk.to_string()));
            if !line.ends_with('\n') || !ours {
                break;
            }
            keep += line.len();
        }
        if keep < text.len()
            && let Ok(f) = std::fs::OpenOptions::new().write(true).open(&path)
        {
            let _ = f.set_len(keep as u64);
        }
    };
    trim("iterations.csv", 2);
    trim("trace.csv", 1);
    for tmp in ["summary.tmp", "latency.json.tmp"] {
        let _ = std::fs::remove_file(out.join(tmp));
    }
    Some(ends)
}

/// Waits until the logger has closed run `run` (or `limit` passed).
fn wait_logger(
    seen: &mut BTreeMap<&'static str, Status>,
    poll: &PollStatus<'_>,
    run: u32,
    limit: Duration,
) {
    let end = monotonic_ns() + limit.as_nanos() as u64;
    while monotonic_ns() < end {
        let _ = poll(seen);
        if closed_run(seen, run) {
            return;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// An orderly shutdown: [`shutdown_within`] with the graces of a normal end.
fn shutdown(procs: &mut [Proc], send: &mut SendControl<'_>, cell: &Cell) {
    shutdown_within(procs, send, cell, ROLE_GRACE, AUXILIARY_GRACE, &mut |_| {});
}

/// Shutdown to every role, up to `role_grace`, then SIGKILL; reap; then the
/// auxiliary processes: SIGTERM to each one's process group, up to
/// `auxiliary_grace`, SIGKILL; reap; remove what dead nodes left. `watch` runs
/// at every look while waiting. Returns the processes that had to be killed.
fn shutdown_within(
    procs: &mut [Proc],
    send: &mut SendControl<'_>,
    cell: &Cell,
    role_grace: Duration,
    auxiliary_grace: Duration,
    watch: &mut dyn FnMut(&mut [Proc]),
) -> Vec<String> {
    let _ = send(ControlKind::Shutdown, 0, 0, "");
    let is_role = |p: &Proc| !p.auxiliary;
    wait_exit(procs, is_role, role_grace, watch);
    let mut killed = kill_all(procs, is_role);
    let is_auxiliary = |p: &Proc| p.auxiliary;
    for p in procs.iter_mut().filter(|p| is_auxiliary(p)) {
        if running(p) {
            // Not reaped yet, so its pid (and group id) is still its own.
            let _ = killpg(Pid::from_raw(p.pid as i32), Signal::SIGTERM);
        }
    }
    wait_exit(procs, is_auxiliary, auxiliary_grace, &mut |_| {});
    killed.extend(kill_all(procs, is_auxiliary));
    let _ = cleanup_dead_nodes(cell);
    killed
}

/// True while `p` has not exited (it may have exited unreaped: then false).
fn running(p: &mut Proc) -> bool {
    p.child
        .as_mut()
        .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
}

/// Waits until every process of `which` has exited, or `limit` passed; `watch`
/// runs at every look.
fn wait_exit(
    procs: &mut [Proc],
    which: impl Fn(&Proc) -> bool,
    limit: Duration,
    watch: &mut dyn FnMut(&mut [Proc]),
) {
    let end = monotonic_ns() + limit.as_nanos() as u64;
    while monotonic_ns() < end && procs.iter_mut().any(|p| which(p) && running(p)) {
        watch(procs);
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// SIGKILL to every process of `which` still running (an auxiliary's whole process
/// group), and reap. Returns the names of those it killed.
fn kill_all(procs: &mut [Proc], which: impl Fn(&Proc) -> bool) -> Vec<String> {
    let mut killed = Vec::new();
    for p in procs.iter_mut().filter(|p| which(p)) {
        let (auxiliary, pid) = (p.auxiliary, p.pid);
        if let Some(c) = p.child.as_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                if auxiliary {
                    // As in `shutdown`: the group of a child not yet reaped.
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGKILL);
                }
                let _ = c.kill();
                killed.push(p.name.clone());
            }
            let _ = c.wait();
        }
        p.child = None;
    }
    killed
}

/// Every child that exited, as findings (reaped: reported once).
fn exits(procs: &mut [Proc]) -> Vec<Finding> {
    let mut found = Vec::new();
    for p in procs.iter_mut() {
        if let Some(c) = p.child.as_mut()
            && let Ok(Some(status)) = c.try_wait()
        {
            let what = describe_exit(status);
            found.push(Finding::Died {
                who: p.name.clone(),
                text: format!("{} (pid {}) {what}", p.name, p.pid),
            });
            p.child = None;
        }
    }
    found
}

/// The first child that exited, described.
fn exited(procs: &mut [Proc]) -> Option<String> {
    for p in procs.iter_mut() {
        if let Some(c) = p.child.as_mut()
            && let Ok(Some(status)) = c.try_wait()
        {
            let what = describe_exit(status);
            let text = format!("{} (pid {}) {what}", p.name, p.pid);
            // Reaped: do not report it twice.
            p.child = None;
            return Some(text);
        }
    }
    None
}

fn describe_exit(status: ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (_, Some(sig)) => format!("was killed by signal {sig} ({})", signal_name(sig)),
        (Some(code), _) => format!("exited with status {code}"),
        _ => "ended".into(),
    }
}

fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGKILL => "SIGKILL",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        _ => "signal",
    }
}

fn describe_grant(s: &Status) -> String {
    let cpu = match s.granted_cpu {
        -1 => "any cpu".to_string(),
        -2 => "affinity REFUSED".to_string(),
        c => format!("cpu {c}"),
    };
    let fifo = match s.granted_fifo {
        -1 => "SCHED_OTHER".to_string(),
        -2 => "SCHED_FIFO REFUSED".to_string(),
        p => format!("SCHED_FIFO {p}"),
    };
    let mlock = match s.granted_mlock {
        -1 => "no mlockall",
        0 => "mlockall REFUSED",
        _ => "mlockall",
    };
    let slack = match s.granted_slack_ns {
        -1 => "default timer slack".to_string(),
        -2 => "timer slack REFUSED".to_string(),
        ns => format!("timer slack {ns} ns"),
    };
    format!("pid {}, {cpu}, {fifo}, {mlock}, {slack}", s.pid)
}

/// Starts a role (the configured command or `deltacell <role>`) or an auxiliary
/// process (its command), with `--config <file>` appended (and `--out <dir>`, and
/// `--live <addr>` if given, for the logger), in its own process group (a
/// terminal's Ctrl-C goes to the supervisor only) and with SIGTERM as its
/// parent-death signal (no orphan keeps the robot moving).
fn spawn(
    scenario: &Scenario,
    plan: &Plan,
    live: Option<std::net::SocketAddr>,
    what: Launch<'_>,
) -> Result<Proc, RoleError> {
    // A command whose program is `deltacell` runs this executable (configs name
    // the cell's own subcommands, e.g. `bridge-udp`, without knowing where it is).
    let command = |c: &[String]| {
        let mut cmd = if c[0] == "deltacell" {
            Command::new(&plan.exe)
        } else {
            Command::new(&c[0])
        };
        cmd.args(&c[1..]);
        cmd
    };
    let (name, mut cmd) = match what {
        Launch::Auxiliary(a) => (a.name.as_str(), command(&a.command)),
        Launch::Role(role) => match &scenario.processes[role_index(role)].command {
            Some(c) => (role.name(), command(c)),
            None => {
                let mut cmd = Command::new(&plan.exe);
                cmd.arg(role.name());
                (role.name(), cmd)
            }
        },
    };
    cmd.arg("--config").arg(&plan.config);
    if matches!(what, Launch::Role(Role::Logger)) {
        cmd.arg("--out").arg(&plan.out);
        if let Some(addr) = live {
            cmd.arg("--live").arg(addr.to_string());
        }
    }
    #[allow(unsafe_code)]
    // SAFETY: only async-signal-safe calls (setpgid, prctl, getppid) between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::setpgid(0, 0);
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // The supervisor may have died between fork and prctl.
            if libc::getppid() == 1 {
                return Err(std::io::Error::other("supervisor gone"));
            }
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .map_err(|e| format!("cannot start {name} ({:?}): {e}", cmd.get_program()))?;
    Ok(Proc {
        name: name.to_string(),
        auxiliary: matches!(what, Launch::Auxiliary(_)),
        pid: child.id(),
        child: Some(child),
    })
}

/// Removes the resources of dead nodes of this cell; returns the pids of live ones.
///
/// # Errors
/// iceoryx2's node listing error.
pub fn cleanup_dead_nodes(cell: &Cell) -> Result<Vec<u32>, RoleError> {
    let mut alive = Vec::new();
    Node::<ipc::Service>::list(cell.config(), |state| {
        match state {
            NodeState::Alive(v) => {
                alive.push(
                    v.details()
                        .as_ref()
                        .map_or(0, |d| d.process_id().value() as u32),
                );
            }
            NodeState::Dead(v) => {
                let _ = v.try_remove_stale_resources();
            }
            _ => {}
        }
        CallbackProgression::Continue
    })?;
    Ok(alive)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_safe_stop_blames_the_role_its_detail_begins_with() {
        let plant = |d: &str| blamed(Role::Plant, d);
        assert_eq!(
            plant(
                "trajectory: 51 command misses in a row at cycle 9 (iteration 1, sample 9) (hold_cycles = 50); controller had no setpoint for cycle 9: trajectory silent for 151 ms (last setpoint: cycle 8)"
            ),
            Some(Role::Trajectory)
        );
        assert_eq!(
            plant(
                "controller: watchdog at cycle 9 (iteration 1, sample 9): no fresh command for 20.0 ms"
            ),
            Some(Role::Controller)
        );
        assert_eq!(
            plant(
                "controller: 4 command misses in a row at cycle 9 (iteration 1, sample 9) (hold_cycles = 3)"
            ),
            Some(Role::Controller)
        );
        for own in [
            "overrun at cycle 3 (iteration 1, sample 3): the plant woke 300.0 ms late",
            "drive 127.0.0.1:47401: 6 answers lost in a row at cycle 3",
            "safe stop at cycle 2000 (iteration 3, sample 400): minimal bridge: non-finite torque command",
            "safe stop requested by the supervisor",
            "",
        ] {
            assert_eq!(plant(own), None, "{own}");
        }
        assert_eq!(blamed(Role::Controller, "cycle 5: singular"), None);
        assert_eq!(blamed(Role::Trajectory, "trajectory: itself"), None);
    }

    #[test]
    fn the_logger_s_bound_is_its_buffer_s_duration_in_realtime() {
        let shipped = |f: &str| {
            Scenario::load(
                &Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join("../../configs")
                    .join(f),
            )
            .unwrap()
        };
        // 16384 cycles at 1 kHz and 10 kHz; lockstep keeps the mode's 2 s.
        assert_eq!(
            logger_timeout_ns(&shipped("case1-realtime.toml"), true),
            16_384_000_000
        );
        assert_eq!(
            logger_timeout_ns(&shipped("case1-10khz.toml"), true),
            1_638_400_000
        );
        assert_eq!(
            logger_timeout_ns(&shipped("case1.toml"), false),
            2_000_000_000
        );
    }

    #[test]
    fn a_lost_logger_s_files_are_cut_back_to_the_completed_iterations() {
        let dir = std::env::temp_dir().join(format!("deltacell-trim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let summary = r#"{"controllers": [
            {"name": "pid", "iterations": [{"k": 1}, {"k": 2}]},
            {"name": "mbilc", "iterations": [{"k": 1}]}
        ]}"#;
        std::fs::write(dir.join("summary.json"), summary).unwrap();
        std::fs::write(dir.join("summary.tmp"), "{").unwrap();
        let head = "controller,kind,k,rmse\n";
        let whole = "pid,pid,1,0.1\npid,pid,2,0.1\nmbilc,mbilc,1,0.2\n";
        // A row the summary did not get to, and part of one.
        std::fs::write(
            dir.join("iterations.csv"),
            format!("{head}{whole}mbilc,mbilc,2,0.2\nmbilc,mb"),
        )
        .unwrap();
        let thead = "controller,k,i,x\n";
        let trace = "pid,1,0,1.0\npid,1,1,1.0\npid,2,0,1.0\nmbilc,1,0,2.0\n";
        std::fs::write(
            dir.join("trace.csv"),
            format!("{thead}{trace}mbilc,2,0,2.0\nmbilc,2,1,2."),
        )
        .unwrap();
        assert_eq!(
            trim_to_completed(&dir).as_deref(),
            Some("iteration 1 of mbilc")
        );
        let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
        assert_eq!(read("iterations.csv"), format!("{head}{whole}"));
        assert_eq!(read("trace.csv"), format!("{thead}{trace}"));
        assert!(!dir.join("summary.tmp").exists());
        // Files that agree already are left alone.
        assert_eq!(
            trim_to_completed(&dir).as_deref(),
            Some("iteration 1 of mbilc")
        );
        assert_eq!(read("iterations.csv"), format!("{head}{whole}"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
