//! The cell's processes: started in their own process groups with a parent-death
//! signal, watched for exit, shut down in order, killed when late, reaped.

use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::process::{Child, Command, ExitStatus};
use std::time::Duration;

use deltacell_config::{AuxiliarySpec, Scenario};
use deltacell_msgs::{Cell, ControlKind, Role};
use deltacell_runtime::role_index;
use deltacell_runtime::{AWAKE_ENV, AwakeBy, lift_idle_threads, monotonic_ns};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use nix::sys::signal::{Signal, killpg};
use nix::unistd::Pid;

use crate::Plan;
use crate::error::SuperviseError;
use crate::findings::Finding;
use crate::link::ControlLink;

/// A started process: a role or an auxiliary one.
pub(crate) struct Proc {
    /// How notes and faults name it: the role's name or the auxiliary's.
    pub(crate) name: String,
    /// An auxiliary process: no `Control`, no heartbeat; stopped after the roles.
    pub(crate) auxiliary: bool,
    /// None once reaped.
    child: Option<Child>,
    pub(crate) pid: u32,
}

/// What [`spawn`] starts.
#[derive(Clone, Copy)]
pub(crate) enum Launch<'a> {
    Role(Role),
    Auxiliary(&'a AuxiliarySpec),
}

/// The processes the session started. Dropped on any way out of the session, an
/// early error included: whatever still runs then is killed and reaped, so nothing
/// outlives `deltacell run`.
#[derive(Default)]
pub(crate) struct Procs(Vec<Proc>);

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

/// Graces of an orderly shutdown (run completed, interrupted, not ready).
const ROLE_GRACE: Duration = Duration::from_secs(3);
/// See [`ROLE_GRACE`].
const AUXILIARY_GRACE: Duration = Duration::from_secs(1);

/// The pid of `role`: its child's, or the one its status gives.
pub(crate) fn pid_of(procs: &[Proc], link: &ControlLink, role: Role) -> u32 {
    procs
        .iter()
        .find(|p| !p.auxiliary && p.name == role.name())
        .map(|p| p.pid)
        .or_else(|| link.status(role).map(|s| s.pid))
        .unwrap_or(0)
}

/// SIGKILL to role `name` (if it is a child still running), and reap. True if it
/// was killed.
pub(crate) fn kill_role(procs: &mut [Proc], name: &str) -> bool {
    let mut killed = false;
    for p in procs.iter_mut().filter(|p| !p.auxiliary && p.name == name) {
        if let Some(c) = p.child.as_mut() {
            if matches!(c.try_wait(), Ok(None)) {
                lift_idle_threads(p.pid);
                let _ = c.kill();
                killed = true;
            }
            let _ = c.wait();
        }
        p.child = None;
    }
    killed
}

/// An orderly shutdown: [`shutdown_within`] with the graces of a normal end.
pub(crate) fn shutdown(procs: &mut [Proc], link: &mut ControlLink, cell: &Cell) {
    shutdown_within(
        procs,
        link,
        cell,
        ROLE_GRACE,
        AUXILIARY_GRACE,
        &mut |_, _| {},
    );
}

/// Shutdown to every role, up to `role_grace`, then SIGKILL; reap; then the
/// auxiliary processes: SIGTERM to each one's process group, up to
/// `auxiliary_grace`, SIGKILL; reap; remove what dead nodes left. `watch` runs
/// at every look while waiting. Returns the processes that had to be killed.
pub(crate) fn shutdown_within(
    procs: &mut [Proc],
    link: &mut ControlLink,
    cell: &Cell,
    role_grace: Duration,
    auxiliary_grace: Duration,
    watch: &mut dyn FnMut(&mut [Proc], &mut ControlLink),
) -> Vec<String> {
    let _ = link.send(ControlKind::Shutdown, 0, 0, "");
    let is_role = |p: &Proc| !p.auxiliary;
    wait_exit(procs, is_role, role_grace, &mut |p| watch(p, link));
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
pub(crate) fn running(p: &mut Proc) -> bool {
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
                lift_idle_threads(pid);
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
pub(crate) fn exits(procs: &mut [Proc]) -> Vec<Finding> {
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
pub(crate) fn exited(procs: &mut [Proc]) -> Option<String> {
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

/// Starts a role (the configured command or `deltacell <role>`) or an auxiliary
/// process (its command), with `--config <file>` appended (and `--out <dir>`, and
/// `--live <addr>` if given, for the logger) and how the session keeps cores
/// awake in [`AWAKE_ENV`] if it does, in its own process group (a
/// terminal's Ctrl-C goes to the supervisor only) and with SIGTERM as its
/// parent-death signal (no orphan keeps the robot moving).
pub(crate) fn spawn(
    scenario: &Scenario,
    plan: &Plan,
    live: Option<std::net::SocketAddr>,
    awake: Option<AwakeBy>,
    what: Launch<'_>,
) -> Result<Proc, SuperviseError> {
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
    // The run's `--set` settings: every process reads the config as the
    // supervisor did.
    for s in &scenario.settings {
        cmd.arg("--set").arg(s.to_string());
    }
    if let Some(by) = awake {
        cmd.env(AWAKE_ENV, by.env_value());
    }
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
    let child = cmd.spawn().map_err(|source| SuperviseError::Spawn {
        name: name.to_string(),
        program: cmd.get_program().to_owned(),
        source,
    })?;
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
pub fn cleanup_dead_nodes(cell: &Cell) -> Result<Vec<u32>, SuperviseError> {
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
