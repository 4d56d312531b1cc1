//! How a waiting side of a ping-pong or a cell role waits ([`Wait`]), and what
//! wakes a raw ping-pong's side when its wait sleeps ([`Wakeup`]): shared by the
//! ping side here and the pong side in its helper process (`peer`).

use std::time::Duration;

use deltacell_msgs::{Cell, Role};
use deltacell_runtime::{Bells, monotonic_ns};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;

use crate::error::BenchError;

/// How a waiting side waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wait {
    /// Busy-poll.
    Spin,
    /// Sleep until notified.
    Event,
    /// Busy-poll for the budget (ns), then sleep.
    SpinThenEvent(u64),
}

/// Spin budget of `spin_then_event` in the benchmark (ns).
pub const SPIN_BUDGET_NS: u64 = 50_000;

impl Wait {
    /// Every strategy, in report order.
    pub const ALL: [Wait; 3] = [Wait::Spin, Wait::Event, Wait::SpinThenEvent(SPIN_BUDGET_NS)];

    /// Its name in reports and configs.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Spin => "spin",
            Self::Event => "event",
            Self::SpinThenEvent(_) => "spin_then_event",
        }
    }

    /// Parses a name (the budget is [`SPIN_BUDGET_NS`]).
    #[must_use]
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|w| w.name() == s)
    }
}

/// How a side of a raw ping-pong is woken when its wait sleeps: iceoryx2's own
/// event (a Unix datagram socket), or the cell's bell (a futex word in shared
/// memory: what the cell's roles sleep on, [`Bells`]).
pub(crate) enum Wakeup {
    /// iceoryx2's event service, one per direction.
    Event {
        /// Wakes the other side.
        notifier: Box<Notifier<ipc::Service>>,
        /// Where this side sleeps.
        listener: Box<Listener<ipc::Service>>,
    },
    /// The cell's bells: this side sleeps on `mine` and rings `theirs`.
    Bell {
        /// The cell's wake-up segment.
        bells: Bells,
        /// The bell this side sleeps on.
        mine: Role,
        /// The bell of the other side.
        theirs: Role,
        /// `mine`'s rings as the last wait saw them.
        seen: u32,
    },
}

impl Wakeup {
    /// The bell side `mine` of `cell` (the other side's is `theirs`).
    ///
    /// # Errors
    /// [`BenchError::Bells`].
    pub(crate) fn bell(cell: &Cell, mine: Role, theirs: Role) -> Result<Self, BenchError> {
        let bells = Bells::open(cell)?;
        let seen = bells.rung(mine);
        Ok(Self::Bell {
            bells,
            mine,
            theirs,
            seen,
        })
    }

    /// Wakes the other side (the bell: a syscall only if it sleeps).
    pub(crate) fn notify(&self) {
        match self {
            Self::Event { notifier, .. } => {
                let _ = notifier.notify();
            }
            Self::Bell { bells, theirs, .. } => bells.ring(*theirs),
        }
    }

    /// Sleeps until woken or `d` has passed.
    fn sleep(&mut self, d: Duration) {
        match self {
            Self::Event { listener, .. } => {
                let _ = listener.timed_wait(|_| {}, d);
            }
            Self::Bell {
                bells, mine, seen, ..
            } => *seen = bells.wait(*mine, *seen, d),
        }
    }
}

/// Polls `poll` with strategy `wait` (sleeping on `wake`) until it yields or
/// `deadline_ns` passes.
pub(crate) fn wait_until<T>(
    wait: Wait,
    wake: &mut Wakeup,
    deadline_ns: u64,
    mut poll: impl FnMut() -> Option<T>,
) -> Option<T> {
    let started = monotonic_ns();
    loop {
        if let Some(v) = poll() {
            return Some(v);
        }
        let now = monotonic_ns();
        if now >= deadline_ns {
            return None;
        }
        let spin = match wait {
            Wait::Spin => true,
            Wait::Event => false,
            Wait::SpinThenEvent(b) => now - started < b,
        };
        if spin {
            std::hint::spin_loop();
        } else {
            wake.sleep(Duration::from_millis(10).min(Duration::from_nanos(deadline_ns - now)));
        }
    }
}
