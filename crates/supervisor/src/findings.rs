//! What the supervisor finds wrong, and the bounds it judges by.

use deltacell_config::Scenario;
use deltacell_msgs::{Role, RoleState, Status, StopCause, StopKind};
use deltacell_telemetry::{Cause, CauseKind};

use crate::link::ControlLink;

/// A fault the supervisor found.
#[derive(Debug, Clone)]
pub(crate) enum Finding {
    /// A process exited or was killed by a signal.
    Died { who: String, text: String },
    /// A role that completed nothing with work waiting, or silent after a safe
    /// stop it caused: it cannot answer, it is killed.
    Hung { role: Role, text: String },
    /// The logger's lag near its buffer, with `on_logger_lag = "safe_stop"`: the
    /// cell stops, the logger (alive) closes its files.
    Lag { text: String },
    /// A role reported a safe stop; its status's [`StopCause`] says, as data,
    /// which role it blames ([`Finding::blames`]).
    SafeStop {
        role: Role,
        text: String,
        cause: StopCause,
    },
}

/// A safe stop's kind as the `fault` event names it.
fn stop_kind_name(k: StopKind) -> &'static str {
    match k {
        StopKind::None => "none",
        StopKind::Requested => "requested",
        StopKind::NoController => "no_controller",
        StopKind::Overrun => "overrun",
        StopKind::CommandMisses => "command_misses",
        StopKind::Watchdog => "watchdog",
        StopKind::DeviceLosses => "device_losses",
        StopKind::DeviceFault => "device_fault",
        StopKind::ControlLaw => "control_law",
        StopKind::Kinematics => "kinematics",
        StopKind::Writing => "writing",
    }
}

impl Finding {
    pub(crate) fn safe_stop(s: &Status) -> Self {
        Self::SafeStop {
            text: format!(
                "{} (pid {}) safe stop: {}",
                s.role.name(),
                s.pid,
                s.detail()
            ),
            role: s.role,
            cause: s.cause,
        }
    }

    /// The role a safe stop names as its cause, other than its reporter.
    pub(crate) fn blames(&self) -> Option<Role> {
        match self {
            Self::SafeStop { role, cause, .. } => cause.blames.role().filter(|r| r != role),
            _ => None,
        }
    }

    /// This finding as a root cause.
    pub(crate) fn cause(&self) -> Cause {
        match self {
            Self::Died { who, .. } => Cause::of(who, CauseKind::Died),
            Self::Hung { role, .. } => Cause::of(role.name(), CauseKind::Hung),
            Self::Lag { .. } => Cause::of(Role::Logger.name(), CauseKind::LoggerLag),
            Self::SafeStop { role, cause, .. } => Cause {
                stop: Some(stop_kind_name(cause.kind).to_string()),
                cycle: Some(cause.cycle),
                ..Cause::of(role.name(), CauseKind::SafeStop)
            },
        }
    }

    /// True if this is the death or hang of `role`.
    pub(crate) fn names(&self, role: Role) -> bool {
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
pub(crate) const SUSPECT_SILENCE_NS: u64 = 300_000_000;

/// The logger's progress bound: the mode's, or in realtime the time its buffer
/// takes to fill if longer (its slack: 16.4 s at 1 kHz, 1.6 s at 10 kHz with the
/// shipped 16384).
pub(crate) fn logger_timeout_ns(scenario: &Scenario, realtime: bool) -> u64 {
    let timeout = scenario.timing.progress_timeout_ns(realtime);
    if realtime {
        timeout.max(scenario.timing.logger_buffer as u64 * scenario.timing.period_ns)
    } else {
        timeout
    }
}

/// True once the logger has closed run `run`.
pub(crate) fn closed_run(link: &ControlLink, run: u32) -> bool {
    left_run(link.status(Role::Logger), run)
}

/// True if `status` says its role has left run `run`: finished, safe-stopped
/// or exiting.
pub(crate) fn left_run(status: Option<Status>, run: u32) -> bool {
    status.is_some_and(|s| {
        s.run == run
            && matches!(
                s.state,
                RoleState::Finished | RoleState::SafeStop | RoleState::Stopped
            )
    })
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::*;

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
            logger_timeout_ns(&shipped("case1-delta-model.toml"), false),
            2_000_000_000
        );
    }
}
