//! The realtime schedule t0 + n·h and the three kinds of lateness on it, kept
//! apart so that none is counted twice:
//!
//! - an **overrun**: the plant woke after a cycle's slot had passed (the machine
//!   stalled). The cycles whose slots the stall covered are skipped (integrated
//!   with the held command, published for the record), the one whose slot holds
//!   the present runs at once and the schedule goes on; `[timing] on_overrun`
//!   decides whether a long one is fatal;
//! - a **command miss**: `Command n` did not arrive within `command_deadline_us` of
//!   the publication of `PlantState n` (the controller's fault); `hold_cycles` in a
//!   row are tolerated with the last command held;
//! - the **watchdog**: no fresh command applied for `watchdog_ms` of the time the
//!   plant was on schedule (skipped cycles do not count: they are the overrun's).
//!
//! Pure bookkeeping, no clock and no I/O: the plant loop feeds it what it saw.

use crate::spec::{OverrunPolicy, TimingSpec};

/// Cycle n is due at `t0_ns + n · h_ns` (CLOCK_MONOTONIC).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    /// Deadline of cycle 0 (ns).
    pub t0_ns: u64,
    /// Period (ns).
    pub h_ns: u64,
}

impl Schedule {
    /// The deadline of cycle `n`.
    #[must_use]
    pub fn due(&self, n: u64) -> u64 {
        self.t0_ns + n * self.h_ns
    }

    /// The cycle whose slot [due, due + h) holds `now_ns`: where the schedule
    /// realigns after an overrun (every earlier slot has passed).
    #[must_use]
    pub fn slot_of(&self, now_ns: u64) -> u64 {
        now_ns.saturating_sub(self.t0_ns) / self.h_ns
    }
}

/// Why lateness ended a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LatenessStop {
    /// An overrun longer than the limit with `on_overrun = "safe_stop"`.
    Overrun {
        /// How late the plant woke (ns).
        late_ns: u64,
        /// `[timing] overrun_limit_ms` (ns).
        limit_ns: u64,
    },
    /// More than `hold_cycles` command misses in a row.
    CommandMisses {
        /// Misses in a row.
        in_row: u32,
        /// `[timing] hold_cycles`.
        hold_cycles: u32,
    },
    /// More than `hold_cycles` answers of the device lost in a row (a bridge's link).
    DeviceLosses {
        /// Losses in a row.
        in_row: u32,
        /// `[timing] hold_cycles`.
        hold_cycles: u32,
    },
    /// No fresh command for the watchdog time of on-schedule time.
    Watchdog {
        /// On-schedule time without a fresh command (ns).
        stale_ns: u64,
        /// `[timing] watchdog_ms` (ns).
        limit_ns: u64,
    },
}

/// What the plant does after waking for cycle n.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// In the cycle's slot: run it (`late_ns` is the period jitter).
    OnTime,
    /// The slot had passed: skip every cycle before `resume`, the one whose slot
    /// holds the present (it runs at once, late within its slot).
    Overrun {
        /// First cycle to run again.
        resume: u64,
    },
}

/// Counts of the three kinds of lateness in one run, and the policy that turns them
/// into a safe stop.
#[derive(Debug, Clone, Copy)]
pub struct Lateness {
    h_ns: u64,
    hold_cycles: u32,
    watchdog_ns: u64,
    policy: OverrunPolicy,
    misses_in_row: u32,
    losses_in_row: u32,
    stale_ns: u64,
    /// Answers of the device lost in the run (a bridge's link dropped or spoilt them).
    pub device_losses: u64,
    /// Command misses in the run.
    pub command_misses: u64,
    /// Overruns in the run (one per stall, however many cycles it covered).
    pub overruns: u64,
    /// Cycles skipped by those overruns.
    pub skipped_cycles: u64,
    /// The longest overrun (ns late at the wake-up).
    pub longest_overrun_ns: u64,
}

impl Lateness {
    /// Zero counts under the `[timing]` policy, for period `h_ns`.
    #[must_use]
    pub fn new(timing: &TimingSpec, h_ns: u64) -> Self {
        Self {
            h_ns,
            hold_cycles: timing.hold_cycles,
            watchdog_ns: timing.watchdog_ns,
            policy: timing.on_overrun,
            misses_in_row: 0,
            losses_in_row: 0,
            stale_ns: 0,
            device_losses: 0,
            command_misses: 0,
            overruns: 0,
            skipped_cycles: 0,
            longest_overrun_ns: 0,
        }
    }

    /// The plant woke `now_ns` for cycle `n` of `schedule`.
    ///
    /// # Errors
    /// [`LatenessStop::Overrun`] if it is an overrun beyond the limit of a strict
    /// cell.
    pub fn on_wake(
        &mut self,
        schedule: &Schedule,
        n: u64,
        now_ns: u64,
    ) -> Result<Wake, LatenessStop> {
        let late = now_ns.saturating_sub(schedule.due(n));
        if late < self.h_ns {
            return Ok(Wake::OnTime);
        }
        self.overruns += 1;
        self.longest_overrun_ns = self.longest_overrun_ns.max(late);
        if let OverrunPolicy::SafeStop { limit_ns } = self.policy
            && late > limit_ns
        {
            return Err(LatenessStop::Overrun {
                late_ns: late,
                limit_ns,
            });
        }
        Ok(Wake::Overrun {
            resume: schedule.slot_of(now_ns).max(n + 1),
        })
    }

    /// A cycle was skipped (the held command applied, no command expected).
    pub fn on_skipped(&mut self) {
        self.skipped_cycles += 1;
    }

    /// A fresh command was applied.
    pub fn on_command(&mut self) {
        self.misses_in_row = 0;
        self.stale_ns = 0;
    }

    /// The device answered this cycle: its next state is known.
    pub fn on_device_answer(&mut self) {
        self.losses_in_row = 0;
    }

    /// The device's answer to this cycle was lost: the next cycle's state is
    /// unknown, so that cycle holds the command as for a miss.
    ///
    /// # Errors
    /// [`LatenessStop::DeviceLosses`] past `hold_cycles` in a row.
    pub fn on_device_lost(&mut self) -> Result<(), LatenessStop> {
        self.device_losses += 1;
        self.losses_in_row += 1;
        if self.losses_in_row > self.hold_cycles {
            return Err(LatenessStop::DeviceLosses {
                in_row: self.losses_in_row,
                hold_cycles: self.hold_cycles,
            });
        }
        Ok(())
    }

    /// No command within the deadline: the last one is held for this period.
    ///
    /// # Errors
    /// [`LatenessStop::CommandMisses`] past `hold_cycles` in a row, or
    /// [`LatenessStop::Watchdog`] once the held time reaches the watchdog.
    pub fn on_miss(&mut self) -> Result<(), LatenessStop> {
        self.command_misses += 1;
        self.misses_in_row += 1;
        self.stale_ns += self.h_ns;
        if self.misses_in_row > self.hold_cycles {
            return Err(LatenessStop::CommandMisses {
                in_row: self.misses_in_row,
                hold_cycles: self.hold_cycles,
            });
        }
        if self.stale_ns >= self.watchdog_ns {
            return Err(LatenessStop::Watchdog {
                stale_ns: self.stale_ns,
                limit_ns: self.watchdog_ns,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const H: u64 = 1_000_000;

    fn timing(hold: u32, watchdog_ms: u64, policy: OverrunPolicy) -> TimingSpec {
        TimingSpec {
            period_ns: H,
            realtime: true,
            command_deadline_ns: 500_000,
            hold_cycles: hold,
            spin_margin_ns: 100_000,
            watchdog_ns: watchdog_ms * 1_000_000,
            on_overrun: policy,
            heartbeat_ns: 10_000_000,
            progress_timeout_ns: 2_000_000_000,
            progress_timeout_realtime_ns: 500_000_000,
            on_logger_lag: crate::spec::LoggerLagPolicy::Continue,
            ready_timeout_ns: 10_000_000_000,
            logger_buffer: 16384,
            setpoint_lead: 16,
        }
    }

    const S: Schedule = Schedule {
        t0_ns: 1_000_000_000,
        h_ns: H,
    };

    #[test]
    fn a_wake_within_the_period_is_on_time_and_counts_nothing() {
        let mut l = Lateness::new(&timing(3, 100, OverrunPolicy::Skip), H);
        assert_eq!(l.on_wake(&S, 5, S.due(5) + H - 1), Ok(Wake::OnTime));
        assert_eq!((l.overruns, l.skipped_cycles, l.command_misses), (0, 0, 0));
    }

    #[test]
    fn a_stall_skips_the_slots_that_passed_and_resumes_in_the_present_one() {
        let mut l = Lateness::new(&timing(3, 100, OverrunPolicy::Skip), H);
        // 30.5 periods late for cycle 10: the slots of 10..=39 have passed, cycle
        // 40's holds the present.
        let w = l.on_wake(&S, 10, S.due(10) + 30 * H + H / 2);
        assert_eq!(w, Ok(Wake::Overrun { resume: 40 }));
        // Exactly one period late: cycle 3's slot has passed, cycle 4 is due now.
        assert_eq!(l.on_wake(&S, 3, S.due(4)), Ok(Wake::Overrun { resume: 4 }));
        // And cycle 4, woken at once, is on time (late within its slot).
        assert_eq!(l.on_wake(&S, 4, S.due(4) + 10), Ok(Wake::OnTime));
        assert_eq!(l.overruns, 2);
        assert_eq!(l.longest_overrun_ns, 30 * H + H / 2);
    }

    #[test]
    fn a_strict_cell_stops_only_past_its_overrun_limit() {
        let policy = OverrunPolicy::SafeStop { limit_ns: 10 * H };
        let mut l = Lateness::new(&timing(3, 100, policy), H);
        assert!(matches!(
            l.on_wake(&S, 0, S.due(0) + 5 * H),
            Ok(Wake::Overrun { .. })
        ));
        assert_eq!(
            l.on_wake(&S, 100, S.due(100) + 11 * H),
            Err(LatenessStop::Overrun {
                late_ns: 11 * H,
                limit_ns: 10 * H
            })
        );
    }

    #[test]
    fn misses_past_hold_cycles_stop_and_a_fresh_command_resets_them() {
        let mut l = Lateness::new(&timing(3, 100, OverrunPolicy::Skip), H);
        for _ in 0..3 {
            assert_eq!(l.on_miss(), Ok(()));
        }
        l.on_command();
        for _ in 0..3 {
            assert_eq!(l.on_miss(), Ok(()));
        }
        assert_eq!(
            l.on_miss(),
            Err(LatenessStop::CommandMisses {
                in_row: 4,
                hold_cycles: 3
            })
        );
        assert_eq!(l.command_misses, 7);
    }

    #[test]
    fn device_losses_past_hold_cycles_stop_apart_from_command_misses() {
        let mut l = Lateness::new(&timing(2, 100, OverrunPolicy::Skip), H);
        assert_eq!(l.on_device_lost(), Ok(()));
        assert_eq!(l.on_miss(), Ok(()));
        assert_eq!(l.on_device_lost(), Ok(()));
        l.on_device_answer();
        for _ in 0..2 {
            assert_eq!(l.on_device_lost(), Ok(()));
        }
        assert_eq!(
            l.on_device_lost(),
            Err(LatenessStop::DeviceLosses {
                in_row: 3,
                hold_cycles: 2
            })
        );
        assert_eq!((l.device_losses, l.command_misses), (5, 1));
    }

    #[test]
    fn skipped_cycles_are_neither_misses_nor_watchdog_time() {
        let mut l = Lateness::new(&timing(3, 5, OverrunPolicy::Skip), H);
        for _ in 0..3 {
            assert_eq!(l.on_miss(), Ok(()));
        }
        for _ in 0..1000 {
            l.on_skipped();
        }
        assert_eq!(l.skipped_cycles, 1000);
        assert_eq!(l.command_misses, 3);
        // The fourth miss in a row (skipped cycles between do not reset it).
        assert!(matches!(
            l.on_miss(),
            Err(LatenessStop::CommandMisses { .. })
        ));
    }

    #[test]
    fn the_watchdog_trips_when_hold_cycles_would_tolerate_more() {
        let mut l = Lateness::new(&timing(1000, 20, OverrunPolicy::Skip), H);
        for _ in 0..19 {
            assert_eq!(l.on_miss(), Ok(()));
        }
        assert_eq!(
            l.on_miss(),
            Err(LatenessStop::Watchdog {
                stale_ns: 20 * H,
                limit_ns: 20 * H
            })
        );
    }
}
