//! The supervisor's judge of health: a role is *hung* when work waited for it and
//! it completed nothing for longer than the mode's bound, not when its heartbeat is
//! late. A starved role still completes cycles (slowly); a stopped one completes
//! none. What work waits for each role follows from the others' counts
//! ([`Status::done`], the plant's [`Status::published`]):
//!
//! | role | work waits when |
//! |---|---|
//! | plant | realtime: from cycle 0's deadline until the run's last cycle (it owns the clock); lockstep: the command of its state is out, or it owes the next state (the logger not behind by more than half its buffer) |
//! | controller | a published state is not answered and its setpoint is out |
//! | trajectory | it is less than `setpoint_lead` setpoints ahead of the published states |
//! | logger | a cycle is applied and not recorded |
//!
//! A role waiting on another is not due: the role it waits on is. The logger's lag
//! is judged apart ([`Health::logger_lag`]): it is a matter of its buffer, not of
//! its health; and so is its bound ([`RunShape::logger_timeout_ns`]).
//!
//! Pure: the supervisor feeds it the latest status of each role and the time.

use deltacell_msgs::{Mode, Role, RoleState, Status};

/// What one look found hung.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stall {
    /// The role.
    pub role: Role,
    /// How long it has had work waiting and completed nothing (ns).
    pub for_ns: u64,
    /// What waited, in words (`state 5001 published, 5000 answered`).
    pub waiting: String,
}

/// Per role: its count of completed cycles, and since when it has been due
/// without completing one.
#[derive(Debug, Clone, Copy, Default)]
struct Track {
    done: u64,
    /// Due since (ns), if due.
    since: Option<u64>,
}

/// The bounds and facts of one run the judgement needs.
#[derive(Debug, Clone, Copy)]
pub struct RunShape {
    /// Lockstep or realtime.
    pub mode: Mode,
    /// The run (statuses of another are not counted).
    pub run: u32,
    /// Cycles of the run (iterations × samples).
    pub total: u64,
    /// `[timing] setpoint_lead`.
    pub lead: u64,
    /// Samples each subscriber can hold (`[timing] logger_buffer`).
    pub buffer: u64,
    /// Realtime: when cycle 0 is due (ns); the plant owes nothing before.
    pub t0_ns: u64,
    /// The bound: due and nothing completed for longer than this is a hang (ns).
    pub timeout_ns: u64,
    /// The logger's bound (ns): off the cycle, its slack is its buffer, so in
    /// realtime the time the buffer takes to fill if that is longer (a disk that
    /// stalls its writer, measured up to 468 ms beside a busy loop per core, is
    /// busy, not hung).
    pub logger_timeout_ns: u64,
}

/// The progress judge of one run.
#[derive(Debug, Clone)]
pub struct Health {
    shape: RunShape,
    tracks: [Track; 4],
    /// The longest time each role was due without completing a cycle (ns), in
    /// [`Role::ALL`] order: the measured margin to the bound.
    longest: [u64; 4],
}

/// The counts of this run, from the latest statuses (0 for a role that has not
/// reported in this run yet).
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    published: u64,
    applied: u64,
    answered: u64,
    setpoints: u64,
    recorded: u64,
}

fn index(role: Role) -> usize {
    Role::ALL
        .iter()
        .position(|r| *r == role)
        .expect("every role is in Role::ALL")
}

impl Health {
    /// A judge for the run of `shape`.
    #[must_use]
    pub fn new(shape: RunShape) -> Self {
        Self {
            shape,
            tracks: [Track::default(); 4],
            longest: [0; 4],
        }
    }

    /// The run's shape, its bounds included.
    #[must_use]
    pub fn shape(&self) -> &RunShape {
        &self.shape
    }

    /// The longest time `role` was due without completing a cycle, so far (ns).
    #[must_use]
    pub fn longest_stall_ns(&self, role: Role) -> u64 {
        self.longest[index(role)]
    }

    /// The logger's lag behind the plant (cycles applied, not recorded), if it is
    /// past three quarters of its buffer: the safe overflow of its subscriptions
    /// is then near, and cycles will be lost. `status` in [`Role::ALL`] order.
    #[must_use]
    pub fn logger_lag(&self, status: &[Option<Status>; 4]) -> Option<u64> {
        let c = self.counts(status);
        let lag = c.applied.saturating_sub(c.recorded);
        (lag >= self.shape.buffer - self.shape.buffer / 4).then_some(lag)
    }

    fn counts(&self, status: &[Option<Status>; 4]) -> Counts {
        let of = |role: Role, f: fn(&Status) -> u64| {
            status[index(role)]
                .filter(|s| s.run == self.shape.run && s.state != RoleState::Ready)
                .map_or(0, |s| f(&s))
        };
        Counts {
            published: of(Role::Plant, |s| s.published),
            applied: of(Role::Plant, |s| s.done),
            answered: of(Role::Controller, |s| s.done),
            setpoints: of(Role::Trajectory, |s| s.done),
            recorded: of(Role::Logger, |s| s.done),
        }
    }

    /// Whether `role` has work waiting, and what, in words.
    fn waiting(&self, role: Role, c: &Counts, now_ns: u64) -> Option<String> {
        let n = self.shape.total;
        match role {
            Role::Plant => match self.shape.mode {
                Mode::Realtime => (now_ns >= self.shape.t0_ns && c.applied < n)
                    .then(|| format!("its clock: cycle {} due, {} applied", c.applied, c.applied)),
                Mode::Lockstep => {
                    if c.answered > c.applied {
                        Some(format!(
                            "command {} answered, {} applied",
                            c.answered - 1,
                            c.applied
                        ))
                    } else {
                        let owes_state = c.published == c.applied
                            && c.applied < n
                            && c.applied.saturating_sub(c.recorded) <= self.shape.buffer / 2;
                        owes_state.then(|| {
                            format!(
                                "state {} owed ({} applied, {} recorded)",
                                c.applied, c.applied, c.recorded
                            )
                        })
                    }
                }
            },
            Role::Controller => (c.published > c.answered && c.setpoints > c.answered).then(|| {
                format!(
                    "state {} published, {} answered",
                    c.published - 1,
                    c.answered
                )
            }),
            Role::Trajectory => {
                let owed = (c.published + self.shape.lead).min(n);
                (c.setpoints < owed).then(|| {
                    format!(
                        "{} states published, {} of {owed} setpoints",
                        c.published, c.setpoints
                    )
                })
            }
            Role::Logger => (c.applied > c.recorded)
                .then(|| format!("{} cycles applied, {} recorded", c.applied, c.recorded)),
        }
    }

    /// One look at `now_ns` with the latest status of each role (in [`Role::ALL`]
    /// order; `None` if never seen). `ended[r]`: the role has left the run (it
    /// finished, safe-stopped or exited), so nothing is due of it. Returns the
    /// roles hung now.
    pub fn look(
        &mut self,
        now_ns: u64,
        status: &[Option<Status>; 4],
        ended: &[bool; 4],
    ) -> Vec<Stall> {
        let counts = self.counts(status);
        // The logger's progress also counts what its record writer wrote: while
        // a slow disk fills its queue it takes no samples, and is busy, not hung.
        let written = status[index(Role::Logger)].map_or(0, |s| s.written);
        let done = [
            counts.recorded + written,
            counts.applied,
            counts.setpoints,
            counts.answered,
        ];
        let mut hung = Vec::new();
        for (i, role) in Role::ALL.into_iter().enumerate() {
            debug_assert_eq!(index(role), i);
            let waiting = (!ended[i])
                .then(|| self.waiting(role, &counts, now_ns))
                .flatten();
            let t = &mut self.tracks[i];
            if done[i] != t.done {
                // Progress: whatever waited now is new work.
                t.done = done[i];
                t.since = waiting.as_ref().map(|_| now_ns);
                continue;
            }
            let Some(what) = waiting else {
                t.since = None;
                continue;
            };
            let since = *t.since.get_or_insert(now_ns);
            let stalled = now_ns.saturating_sub(since);
            self.longest[i] = self.longest[i].max(stalled);
            let bound = if role == Role::Logger {
                self.shape.logger_timeout_ns
            } else {
                self.shape.timeout_ns
            };
            if stalled > bound {
                hung.push(Stall {
                    role,
                    for_ns: stalled,
                    waiting: what,
                });
            }
        }
        hung
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn shape(mode: Mode) -> RunShape {
        RunShape {
            mode,
            run: 0,
            total: 1000,
            lead: 10,
            buffer: 1024,
            t0_ns: 50 * MS,
            timeout_ns: 500 * MS,
            logger_timeout_ns: 500 * MS,
        }
    }

    /// Statuses of run 0 with these counts, in Role::ALL order (logger, plant,
    /// trajectory, controller).
    fn seen(
        recorded: u64,
        published: u64,
        applied: u64,
        setpoints: u64,
        answered: u64,
    ) -> [Option<Status>; 4] {
        let s = |role, done, published| {
            Some(Status {
                role,
                state: RoleState::Running,
                done,
                published,
                ..Status::default()
            })
        };
        [
            s(Role::Logger, recorded, 0),
            s(Role::Plant, applied, published),
            s(Role::Trajectory, setpoints, 0),
            s(Role::Controller, answered, 0),
        ]
    }

    const RUNNING: [bool; 4] = [false; 4];

    #[test]
    fn a_role_that_completes_cycles_slowly_is_never_hung() {
        let mut h = Health::new(shape(Mode::Lockstep));
        // One cycle every 400 ms: a badly starved cell, but every role progresses.
        for n in 0..20u64 {
            let t = n * 400 * MS;
            assert!(
                h.look(t, &seen(n, n + 1, n, n + 11, n), &RUNNING)
                    .is_empty()
            );
            assert!(
                h.look(t + 200 * MS, &seen(n, n + 1, n, n + 11, n + 1), &RUNNING)
                    .is_empty()
            );
        }
        assert!(h.longest_stall_ns(Role::Controller) <= 400 * MS);
    }

    #[test]
    fn the_role_work_waits_for_is_hung_and_those_waiting_on_it_are_not() {
        // Lockstep: the controller stopped with state 100 published, unanswered;
        // the plant waits for its command, the trajectory is 10 ahead, the
        // logger has recorded everything applied.
        let mut h = Health::new(shape(Mode::Lockstep));
        let stuck = seen(100, 101, 100, 111, 100);
        assert!(h.look(0, &stuck, &RUNNING).is_empty());
        assert!(h.look(400 * MS, &stuck, &RUNNING).is_empty());
        let hung = h.look(600 * MS, &stuck, &RUNNING);
        assert_eq!(hung.len(), 1, "{hung:?}");
        assert_eq!(hung[0].role, Role::Controller);
        assert_eq!(hung[0].for_ns, 600 * MS);
        assert_eq!(hung[0].waiting, "state 100 published, 100 answered");
    }

    #[test]
    fn each_stopped_role_is_the_one_found() {
        // (counts when it stopped, counts 501 ms later, the role), lockstep. The
        // others either wait on it (counts unchanged, not due) or go on.
        let cases = [
            // Plant: command 100 answered, not applied.
            (
                seen(100, 101, 100, 111, 101),
                seen(100, 101, 100, 111, 101),
                Role::Plant,
            ),
            // Trajectory: setpoints only to 99: the controller waits for
            // setpoint 100 (not due), the trajectory owes 111.
            (
                seen(100, 101, 100, 100, 100),
                seen(100, 101, 100, 100, 100),
                Role::Trajectory,
            ),
            // Logger: the cell goes on (not held back yet), the logger does not.
            (
                seen(40, 101, 100, 111, 100),
                seen(40, 201, 200, 211, 200),
                Role::Logger,
            ),
        ];
        for (before, after, role) in cases {
            let mut h = Health::new(shape(Mode::Lockstep));
            assert!(h.look(0, &before, &RUNNING).is_empty());
            let hung = h.look(501 * MS, &after, &RUNNING);
            let roles: Vec<Role> = hung.iter().map(|s| s.role).collect();
            assert_eq!(roles, [role], "{hung:?}");
        }
    }

    #[test]
    fn a_plant_held_back_by_the_logger_is_not_due_the_logger_is() {
        let mut h = Health::new(shape(Mode::Lockstep));
        // 600 applied, 60 recorded: more than half of the 1024 buffer; the plant waits.
        let held = seen(60, 600, 600, 610, 600);
        assert!(h.look(0, &held, &RUNNING).is_empty());
        let hung = h.look(501 * MS, &held, &RUNNING);
        assert_eq!(
            hung.iter().map(|s| s.role).collect::<Vec<_>>(),
            [Role::Logger]
        );
    }

    #[test]
    fn the_realtime_plant_owes_nothing_before_cycle_0_and_nothing_once_ended() {
        let mut h = Health::new(shape(Mode::Realtime));
        let start = seen(0, 0, 0, 10, 0);
        assert!(h.look(0, &start, &RUNNING).is_empty());
        assert!(h.look(40 * MS, &start, &RUNNING).is_empty());
        assert_eq!(h.longest_stall_ns(Role::Plant), 0);
        // Due from cycle 0's deadline (50 ms) on.
        assert!(h.look(50 * MS, &start, &RUNNING).is_empty());
        let hung = h.look(551 * MS, &start, &RUNNING);
        assert_eq!(
            hung.iter().map(|s| s.role).collect::<Vec<_>>(),
            [Role::Plant]
        );
        assert_eq!(hung[0].for_ns, 501 * MS);
        // The plant safe-stopped: it owes nothing any more.
        let mut ended = RUNNING;
        ended[index(Role::Plant)] = true;
        assert!(h.look(900 * MS, &start, &ended).is_empty());
    }

    #[test]
    fn a_finished_run_owes_nothing() {
        let mut h = Health::new(shape(Mode::Lockstep));
        let done = seen(1000, 1000, 1000, 1000, 1000);
        h.look(0, &done, &RUNNING);
        assert!(h.look(10_000 * MS, &done, &RUNNING).is_empty());
    }

    #[test]
    fn statuses_of_another_run_count_as_nothing_done() {
        let mut h = Health::new(RunShape {
            run: 1,
            ..shape(Mode::Lockstep)
        });
        // The logger still shows run 0 finished (1000 recorded) while run 1 goes on.
        let of_run_1 = |recorded, s, a, t, c| {
            let mut st = seen(recorded, s, a, t, c);
            for s in st.iter_mut().flatten() {
                s.run = 1;
            }
            st[0] = Some(Status {
                role: Role::Logger,
                run: 0,
                state: RoleState::Finished,
                done: 1000,
                ..Status::default()
            });
            st
        };
        assert!(h.look(0, &of_run_1(0, 6, 5, 16, 5), &RUNNING).is_empty());
        let hung = h.look(501 * MS, &of_run_1(0, 106, 105, 116, 105), &RUNNING);
        assert_eq!(
            hung.iter().map(|s| s.role).collect::<Vec<_>>(),
            [Role::Logger]
        );
    }

    #[test]
    fn a_logger_waiting_for_its_disk_is_busy_while_its_writer_writes() {
        let mut h = Health::new(shape(Mode::Realtime));
        let mut st = seen(40, 101, 100, 111, 100);
        h.look(0, &st, &RUNNING);
        // Nothing recorded for 2 s, but its writer went on writing.
        for n in 1..=20u64 {
            let (s, a, t, c) = (101 + 10 * n, 100 + 10 * n, 111 + 10 * n, 100 + 10 * n);
            st = seen(40, s, a, t, c);
            if let Some(l) = st[0].as_mut() {
                l.written = 1000 * n;
            }
            assert!(h.look(n * 100 * MS, &st, &RUNNING).is_empty(), "{n}");
        }
        // The writer stops too (the cell goes on): hung once the bound has passed.
        let later = |s, a, t, c| {
            let mut st = seen(40, s, a, t, c);
            if let Some(l) = st[0].as_mut() {
                l.written = 20_000;
            }
            st
        };
        assert!(
            h.look(2500 * MS, &later(361, 360, 371, 360), &RUNNING)
                .is_empty()
        );
        let hung = h.look(2601 * MS, &later(461, 460, 471, 460), &RUNNING);
        assert_eq!(
            hung.iter().map(|s| s.role).collect::<Vec<_>>(),
            [Role::Logger]
        );
    }

    #[test]
    fn the_logger_has_a_bound_of_its_own() {
        let mut h = Health::new(RunShape {
            logger_timeout_ns: 1500 * MS,
            ..shape(Mode::Realtime)
        });
        // The cell goes on, the logger records nothing: hung only past its bound.
        h.look(0, &seen(40, 101, 100, 111, 100), &RUNNING);
        assert!(
            h.look(1400 * MS, &seen(40, 201, 200, 211, 200), &RUNNING)
                .is_empty()
        );
        let hung = h.look(1501 * MS, &seen(40, 301, 300, 311, 300), &RUNNING);
        assert_eq!(
            hung.iter().map(|s| s.role).collect::<Vec<_>>(),
            [Role::Logger]
        );
    }

    #[test]
    fn the_logger_s_lag_is_named_near_its_buffer_only() {
        let h = Health::new(shape(Mode::Realtime));
        assert_eq!(h.logger_lag(&seen(0, 700, 700, 710, 700)), None);
        assert_eq!(h.logger_lag(&seen(0, 768, 768, 778, 768)), Some(768));
    }
}
