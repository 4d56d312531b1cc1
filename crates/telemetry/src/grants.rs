//! What the OS granted a role of what it asked (`[process.<role>]`): in a role's
//! status as codes, in `latency.json` and the events in words.

use serde::{Deserialize, Serialize};

/// What the OS granted a role, per request.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct Grant {
    /// The role's pid.
    pub pid: u32,
    /// CPU it is pinned to.
    pub cpu: Granted,
    /// SCHED_FIFO priority.
    pub sched_fifo: Granted,
    /// `true` when locked.
    pub mlockall: Granted,
    /// Timer slack (ns).
    pub timer_slack_ns: Granted,
    /// The core its SCHED_IDLE busy loop keeps awake (`[process.<role>] keep_awake`).
    pub awake_cpu: Granted,
}

/// One request's outcome: the value granted (a number, or `true` for mlockall),
/// or in words `"not requested"` / `"refused"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Granted {
    /// Granted, with this value.
    Value(i64),
    /// Granted (mlockall).
    Yes(bool),
    /// `"not requested"` or `"refused"`.
    Not(String),
}

impl Default for Granted {
    fn default() -> Self {
        Self::Not("not requested".into())
    }
}

impl Granted {
    /// A status code: not requested.
    pub const NOT_REQUESTED: i64 = -1;
    /// A status code: refused.
    pub const REFUSED: i64 = -2;
    /// The keep-awake core's code: `auto` declined, the supervisor's probe saw
    /// the host's CPU quota.
    pub const AUTO_QUOTA: i64 = -3;
    /// The keep-awake core's code: `auto` without the supervisor's probe (the role
    /// was not started by it).
    pub const AUTO_UNPROBED: i64 = -4;

    /// From the code a role's status carries ([`Self::NOT_REQUESTED`],
    /// [`Self::REFUSED`], for the keep-awake core also [`Self::AUTO_QUOTA`] and
    /// [`Self::AUTO_UNPROBED`]), else the value.
    #[must_use]
    pub fn of_code(code: i64) -> Self {
        match code {
            Self::NOT_REQUESTED => Self::Not("not requested".into()),
            Self::REFUSED => Self::Not("refused".into()),
            Self::AUTO_QUOTA => Self::Not("auto: the host's CPU quota".into()),
            Self::AUTO_UNPROBED => Self::Not("auto: no host probe".into()),
            c => Self::Value(c),
        }
    }

    /// From the mlockall code: −1 not requested, 0 refused, else locked.
    #[must_use]
    pub fn of_mlock(code: i32) -> Self {
        match code {
            -1 => Self::Not("not requested".into()),
            0 => Self::Not("refused".into()),
            _ => Self::Yes(true),
        }
    }
}
