//! `deltacell run`: starts the cell's processes, waits until every port is connected
//! and every role is ready, runs each controller in turn, watches liveness (child
//! exit, heartbeats, reported faults, SIGINT/SIGTERM), stops everything in order and
//! leaves no stale iceoryx2 resources behind.
//!
//! Before the roles it starts the scenario's auxiliary processes (`[auxiliary.<name>]`:
//! programs the cell needs that are not roles, such as a drive emulator): watched for
//! exit like a role (an exit is a fault), without heartbeat, stopped after the roles.

use std::collections::BTreeMap;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use deltacell_config::{AuxiliarySpec, Scenario};
use deltacell_msgs::{Cell, Control, ControlKind, Mode, Role, RoleState, Status, Topic};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;

use crate::context::{RoleError, role_index};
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
        kill_all(&mut self.0, |_| true);
    }
}

/// Publishes a control request: (kind, run, controller, detail).
type SendControl<'a> = dyn FnMut(ControlKind, u32, u32, &str) -> Result<(), RoleError> + 'a;

/// Drains the status topic into the last status seen per role.
type PollStatus<'a> = dyn Fn(&mut BTreeMap<&'static str, Seen>) -> Result<(), RoleError> + 'a;

/// Observed state of a role.
#[derive(Debug, Clone, Copy, Default)]
struct Seen {
    status: Option<Status>,
    at_ns: u64,
}

/// Runs the session.
///
/// # Errors
/// Setup errors (iceoryx2, spawning, roles not ready in time).
pub fn supervise(
    scenario: &Scenario,
    plan: &Plan,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, RoleError> {
    let ended = session(scenario, plan, progress);
    // Every node of the cell is gone now, ours included: leave nothing behind.
    let _ = Cell::new(&scenario.name, scenario.timing.logger_buffer).remove_leftovers();
    ended
}

fn session(
    scenario: &Scenario,
    plan: &Plan,
    progress: &mut dyn FnMut(Progress),
) -> Result<Ended, RoleError> {
    let cell = Cell::new(&scenario.name, scenario.timing.logger_buffer);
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
            let p = spawn(scenario, plan, what)?;
            progress(Progress::Note(format!(
                "started {} (pid {})",
                p.name, p.pid
            )));
            procs.push(p);
        }
    }
    let mut seen: BTreeMap<&'static str, Seen> = BTreeMap::new();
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
    let poll = |seen: &mut BTreeMap<&'static str, Seen>| -> Result<(), RoleError> {
        while let Some(s) = status_sub.receive()? {
            seen.insert(
                s.role.name(),
                Seen {
                    status: Some(*s),
                    at_ns: monotonic_ns(),
                },
            );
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
                .and_then(|s| s.status)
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
                        .and_then(|s| s.status)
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
        if let Some(s) = seen.get(r.name()).and_then(|s| s.status) {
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
        let started = monotonic_ns();
        let mut last_iteration = 0;
        loop {
            poll(&mut seen)?;
            let now = monotonic_ns();
            // A dead child.
            if let Some(fault) = exited(&mut procs) {
                return Ok(fault_stop(
                    &mut procs, &mut send, &mut seen, &poll, &cell, run, fault,
                ));
            }
            // A hung role: silent for longer than the heartbeat timeout.
            for r in Role::ALL {
                let s = seen.get(r.name()).copied().unwrap_or_default();
                if now.saturating_sub(s.at_ns.max(started)) > timing.heartbeat_timeout_ns {
                    let pid = s.status.map_or(0, |s| s.pid);
                    let fault = format!(
                        "{} (pid {pid}) hung: no heartbeat for {} ms",
                        r.name(),
                        (now - s.at_ns.max(started)) / 1_000_000
                    );
                    return Ok(fault_stop(
                        &mut procs, &mut send, &mut seen, &poll, &cell, run, fault,
                    ));
                }
            }
            // A role reporting a fault.
            if let Some(s) = Role::ALL
                .iter()
                .filter_map(|r| seen.get(r.name()).and_then(|s| s.status))
                .find(|s| s.run == run && s.state == RoleState::SafeStop)
            {
                let fault = format!(
                    "{} (pid {}) safe stop: {}",
                    s.role.name(),
                    s.pid,
                    s.detail()
                );
                return Ok(fault_stop(
                    &mut procs, &mut send, &mut seen, &poll, &cell, run, fault,
                ));
            }
            let logger = seen.get("logger").and_then(|s| s.status);
            if let Some(l) = logger
                && l.run == run
            {
                if l.last_iteration != last_iteration {
                    last_iteration = l.last_iteration;
                    let plant = seen.get("plant").and_then(|s| s.status).unwrap_or_default();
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

/// Safe stop after a fault: tell the survivors, let the logger flush, stop all.
fn fault_stop(
    procs: &mut [Proc],
    send: &mut SendControl<'_>,
    seen: &mut BTreeMap<&'static str, Seen>,
    poll: &PollStatus<'_>,
    cell: &Cell,
    run: u32,
    fault: String,
) -> Ended {
    let _ = send(ControlKind::SafeStop, run, 0, &fault);
    wait_logger(seen, poll, run, Duration::from_secs(2));
    shutdown(procs, send, cell);
    Ended::Fault(fault)
}

/// Waits until the logger has closed run `run` (or `limit` passed).
fn wait_logger(
    seen: &mut BTreeMap<&'static str, Seen>,
    poll: &PollStatus<'_>,
    run: u32,
    limit: Duration,
) {
    let end = monotonic_ns() + limit.as_nanos() as u64;
    while monotonic_ns() < end {
        let _ = poll(seen);
        if seen.get("logger").and_then(|s| s.status).is_some_and(|s| {
            s.run == run
                && matches!(
                    s.state,
                    RoleState::Finished | RoleState::SafeStop | RoleState::Stopped
                )
        }) {
            return;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Shutdown to every role, a grace period, then SIGKILL; reap; then the auxiliary
/// processes: SIGTERM to each one's process group, a grace period, SIGKILL; reap;
/// remove what dead nodes left.
fn shutdown(procs: &mut [Proc], send: &mut SendControl<'_>, cell: &Cell) {
    let _ = send(ControlKind::Shutdown, 0, 0, "");
    let is_role = |p: &Proc| !p.auxiliary;
    wait_exit(procs, is_role, Duration::from_secs(3));
    kill_all(procs, is_role);
    let is_auxiliary = |p: &Proc| p.auxiliary;
    for p in procs.iter_mut().filter(|p| is_auxiliary(p)) {
        if running(p) {
            // Not reaped yet, so its pid (and group id) is still its own.
            let _ = killpg(Pid::from_raw(p.pid as i32), Signal::SIGTERM);
        }
    }
    wait_exit(procs, is_auxiliary, Duration::from_secs(1));
    kill_all(procs, is_auxiliary);
    let _ = cleanup_dead_nodes(cell);
}

/// True while `p` has not exited (it may have exited unreaped: then false).
fn running(p: &mut Proc) -> bool {
    p.child
        .as_mut()
        .is_some_and(|c| matches!(c.try_wait(), Ok(None)))
}

/// Waits until every process of `which` has exited, or `limit` passed.
fn wait_exit(procs: &mut [Proc], which: impl Fn(&Proc) -> bool, limit: Duration) {
    let end = monotonic_ns() + limit.as_nanos() as u64;
    while monotonic_ns() < end && procs.iter_mut().any(|p| which(p) && running(p)) {
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// SIGKILL to every process of `which` still running (an auxiliary's whole process
/// group), and reap.
fn kill_all(procs: &mut [Proc], which: impl Fn(&Proc) -> bool) {
    for p in procs.iter_mut().filter(|p| which(p)) {
        let (auxiliary, pid) = (p.auxiliary, p.pid);
        if let Some(c) = p.child.as_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                if auxiliary {
                    // As in `shutdown`: the group of a child not yet reaped.
                    let _ = killpg(Pid::from_raw(pid as i32), Signal::SIGKILL);
                }
                let _ = c.kill();
            }
            let _ = c.wait();
        }
        p.child = None;
    }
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
/// process (its command), with `--config <file>` appended (and `--out <dir>` for
/// the logger), in its own process group (a terminal's Ctrl-C goes to the
/// supervisor only) and with SIGTERM as its parent-death signal (no orphan keeps
/// the robot moving).
fn spawn(scenario: &Scenario, plan: &Plan, what: Launch<'_>) -> Result<Proc, RoleError> {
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
