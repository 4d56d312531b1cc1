//! A fault stop: the root cause named first, hung roles killed, the survivors
//! safe-stopped, the logger given time to close the run, then shutdown and reap.

use std::path::Path;
use std::time::Duration;

use deltacell_msgs::{Cell, ControlKind, Role, RoleState};
use deltacell_runtime::monotonic_ns;

use crate::Ended;
use crate::Progress;
use deltacell_telemetry::{Cause, CauseKind};

use crate::findings::{Finding, SUSPECT_SILENCE_NS, closed_run};
use crate::launch::{Proc, Procs, kill_role, pid_of, running, shutdown_within};
use crate::link::ControlLink;
use crate::trim::trim_to_completed;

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

/// One thing a fault stop tells: as text, and as data.
struct Item {
    text: String,
    cause: Cause,
}

/// What the supervisor tells of a fault: the root cause first, then what followed.
struct Account {
    found_at_ns: u64,
    /// The first is the root cause.
    items: Vec<Item>,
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
        let texts: Vec<&str> = self.items.iter().map(|i| i.text.as_str()).collect();
        texts.join("; then: ")
    }

    /// The suspect (the role the safe stop at `items[at]` blamed), once silent for
    /// more than [`SUSPECT_SILENCE_NS`] (a live role publishes a status every
    /// heartbeat period), is the root cause: hung, killed at once, named
    /// before that safe stop. A suspect that reported `Stopped` (it answered the
    /// shutdown) or exited is not hung. Only the suspect: any other role is left
    /// to the shutdown and its grace (a plant taking the torque off, say, is busy,
    /// not hung).
    fn check_suspect(&mut self, procs: &mut [Proc], link: &ControlLink) {
        let Some((role, at)) = self.suspect else {
            return;
        };
        let status = link.status(role);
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
                pid_of(procs, link, role),
                silent / 1_000_000
            );
            if kill_role(procs, role.name()) {
                self.killed.push(role);
            }
            self.gone.push(role);
            let cause = Cause::of(role.name(), CauseKind::Hung);
            self.items.insert(at, Item { text, cause });
            self.suspect = None;
        }
    }
}

/// A fault stop under way: what it needs of the session.
pub(crate) struct FaultStop<'a> {
    pub(crate) procs: &'a mut Procs,
    pub(crate) link: &'a mut ControlLink,
    pub(crate) cell: &'a Cell,
    pub(crate) run: u32,
    /// The run folder, if the logger is the supervisor's child.
    pub(crate) out: Option<&'a Path>,
}

impl FaultStop<'_> {
    /// Stops the cell after `found` (all found at one look): the dead and hung
    /// first, hung roles killed at once; a role a safe stop blames and that is
    /// silent is the root cause, hung too; safe stop to the survivors; the logger
    /// closes the run (until 0.5 s after the finding); shutdown, late roles killed
    /// (0.8 s); auxiliary processes; reap. The account leads with the root cause.
    pub(crate) fn run(&mut self, found: Vec<Finding>, progress: &mut dyn FnMut(Progress)) -> Ended {
        let found_at = monotonic_ns();
        let mut account = self.account_of(found, found_at);
        account.check_suspect(self.procs, self.link);
        let first_root = account.items[0].cause.clone();
        progress(Progress::Fault {
            root: first_root.clone(),
            text: account.text(),
            revised: false,
        });
        let _ = self
            .link
            .send(ControlKind::SafeStop, self.run, 0, &account.text());

        let logger_closed = self.wait_logger_close(&mut account, found_at);

        let role_grace =
            Duration::from_nanos((found_at + FAULT_ROLES_EXIT_NS).saturating_sub(monotonic_ns()))
                .max(FAULT_MIN_ROLE_GRACE);
        let late = shutdown_within(
            self.procs,
            self.link,
            self.cell,
            role_grace,
            FAULT_AUXILIARY_GRACE,
            &mut |procs: &mut [Proc], link: &mut ControlLink| {
                let _ = link.poll();
                account.check_suspect(procs, link);
            },
        );
        if account.items[0].cause != first_root {
            progress(Progress::Fault {
                root: account.items[0].cause.clone(),
                text: account.text(),
                revised: true,
            });
        }
        Ended::Fault(self.ended_text(&account, &late, logger_closed))
    }

    /// The account of `found` (found at `found_at`): deaths, hangs and a lag in
    /// the order found, then the safe stops; hung roles killed at once; the first
    /// role a safe stop blames that is not gone, the suspect.
    fn account_of(&mut self, mut found: Vec<Finding>, found_at: u64) -> Account {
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
            let cause = f.cause();
            let blames = f.blames();
            let text = match f {
                Finding::Died { who, text } => {
                    if let Some(r) = Role::ALL.into_iter().find(|r| r.name() == who) {
                        account.gone.push(r);
                    }
                    text
                }
                Finding::Hung { role, text } => {
                    if kill_role(self.procs, role.name()) {
                        account.killed.push(role);
                    }
                    account.gone.push(role);
                    text
                }
                Finding::Lag { text } => text,
                Finding::SafeStop { text, .. } => {
                    if let Some(r) = blames
                        && !account.gone.contains(&r)
                        && account.suspect.is_none()
                    {
                        account.suspect = Some((r, account.items.len()));
                    }
                    text
                }
            };
            account.items.push(Item { text, cause });
        }
        account
    }

    /// The logger closes the run (its files), unless it is gone: waits until it
    /// has, has exited, or [`FAULT_LOGGER_CLOSE_NS`] after `found_at`, watching
    /// the suspect meanwhile. Whether it closed the run.
    fn wait_logger_close(&mut self, account: &mut Account, found_at: u64) -> bool {
        let logger_close_by = found_at + FAULT_LOGGER_CLOSE_NS;
        let mut logger_closed = false;
        while !account.gone.contains(&Role::Logger) && monotonic_ns() < logger_close_by {
            let _ = self.link.poll();
            account.check_suspect(self.procs, self.link);
            logger_closed = closed_run(self.link, self.run);
            let running_logger = self
                .procs
                .iter_mut()
                .any(|p| !p.auxiliary && p.name == Role::Logger.name() && running(p));
            if logger_closed || (!self.procs.is_empty() && !running_logger) {
                break;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        logger_closed
    }

    /// What the fault stop ended with: the account, then the logger's end if it
    /// did not close the run (where its files end), the roles killed late (`late`,
    /// from the shutdown), and how long the stop took.
    fn ended_text(&self, account: &Account, late: &[String], logger_closed: bool) -> String {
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
        text
    }
}
