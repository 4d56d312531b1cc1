//! The logger's accounting, as pure steps (no IPC, tested alone): what each topic
//! lost, by sequence number, and the join of a cycle's state, setpoint and
//! applied torque on their cycle number.

use std::collections::VecDeque;

use deltacell_msgs::{Applied, PlantState, Setpoint};

/// One topic's bookkeeping: the next sequence number expected and what was lost.
/// A gap in the numbers is a loss; a number seen again (a resend) is not counted
/// twice.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Sequence {
    next: u64,
    /// Samples lost on the topic (gaps in the numbers).
    pub(crate) lost: u64,
    /// Samples received.
    pub(crate) received: u64,
}

impl Sequence {
    /// Sample number `seq` arrived.
    pub(crate) fn see(&mut self, seq: u64) {
        if seq > self.next {
            self.lost += seq - self.next;
        }
        self.next = self.next.max(seq + 1);
        self.received += 1;
    }
}

/// The samples of cycles not yet complete, per topic, in arrival order (each
/// topic is in cycle order: one publisher). [`Join::next`] gives the next cycle
/// whose three samples are there, and drops and counts a cycle some topic lost.
#[derive(Debug, Default)]
pub(crate) struct Join {
    states: VecDeque<PlantState>,
    setpoints: VecDeque<Setpoint>,
    applied: VecDeque<Applied>,
    unjoined: u64,
}

impl Join {
    /// Room for `cap` cycles on each topic (the logger's buffer): no allocation
    /// while the logger keeps up.
    pub(crate) fn with_capacity(cap: usize) -> Self {
        Self {
            states: VecDeque::with_capacity(cap),
            setpoints: VecDeque::with_capacity(cap),
            applied: VecDeque::with_capacity(cap),
            unjoined: 0,
        }
    }

    pub(crate) fn state(&mut self, s: PlantState) {
        self.states.push_back(s);
    }

    pub(crate) fn setpoint(&mut self, s: Setpoint) {
        self.setpoints.push_back(s);
    }

    pub(crate) fn applied(&mut self, a: Applied) {
        self.applied.push_back(a);
    }

    /// Cycles dropped because a topic lost its sample of them.
    pub(crate) fn unjoined(&self) -> u64 {
        self.unjoined
    }

    /// The next complete cycle, oldest first. While each topic has a sample, the
    /// lowest cycle among their fronts is either complete (returned) or missing
    /// on some topic (its samples dropped, counted in [`Join::unjoined`]).
    pub(crate) fn next(&mut self) -> Option<(PlantState, Setpoint, Applied)> {
        loop {
            let (st, sp, ap) = (
                self.states.front()?,
                self.setpoints.front()?,
                self.applied.front()?,
            );
            let c = st.stamp.cycle.min(sp.stamp.cycle).min(ap.stamp.cycle);
            let whole = st.stamp.cycle == c && sp.stamp.cycle == c && ap.stamp.cycle == c;
            if whole {
                let (st, sp, ap) = (*st, *sp, *ap);
                self.states.pop_front();
                self.setpoints.pop_front();
                self.applied.pop_front();
                return Some((st, sp, ap));
            }
            self.unjoined += 1;
            let (st_c, sp_c, ap_c) = (st.stamp.cycle, sp.stamp.cycle, ap.stamp.cycle);
            if st_c == c {
                self.states.pop_front();
            }
            if sp_c == c {
                self.setpoints.pop_front();
            }
            if ap_c == c {
                self.applied.pop_front();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use deltacell_msgs::Stamp;

    use super::*;

    fn stamp(cycle: u64) -> Stamp {
        Stamp {
            cycle,
            seq: cycle,
            ..Stamp::default()
        }
    }

    fn state(c: u64) -> PlantState {
        PlantState {
            stamp: stamp(c),
            ..PlantState::default()
        }
    }

    fn setpoint(c: u64) -> Setpoint {
        Setpoint {
            stamp: stamp(c),
            ..Setpoint::default()
        }
    }

    fn applied(c: u64) -> Applied {
        Applied {
            stamp: stamp(c),
            ..Applied::default()
        }
    }

    fn cycles(j: &mut Join) -> Vec<u64> {
        std::iter::from_fn(|| j.next().map(|(s, _, _)| s.stamp.cycle)).collect()
    }

    #[test]
    fn a_gap_in_the_numbers_is_a_loss_and_a_resend_is_not() {
        let mut s = Sequence::default();
        for n in [0, 1, 2, 5, 6, 6, 7] {
            s.see(n);
        }
        assert_eq!((s.lost, s.received), (2, 7));
        // What starts late lost its beginning.
        let mut late = Sequence::default();
        late.see(3);
        assert_eq!(late.lost, 3);
    }

    #[test]
    fn cycles_join_in_order_whatever_order_their_samples_come_in() {
        let mut j = Join::with_capacity(8);
        // Setpoints run ahead, applied torques lag: nothing joins until all three.
        for c in 0..4 {
            j.setpoint(setpoint(c));
        }
        j.state(state(0));
        j.state(state(1));
        assert_eq!(cycles(&mut j), Vec::<u64>::new());
        j.applied(applied(0));
        assert_eq!(cycles(&mut j), [0]);
        j.applied(applied(1));
        j.state(state(2));
        j.applied(applied(2));
        assert_eq!(cycles(&mut j), [1, 2]);
        assert_eq!(j.unjoined(), 0);
    }

    #[test]
    fn a_cycle_a_topic_lost_is_dropped_and_counted_and_the_rest_still_join() {
        let mut j = Join::with_capacity(8);
        // The state of cycle 1 and the applied torque of cycle 3 were lost.
        for c in [0, 2, 3, 4] {
            j.state(state(c));
        }
        for c in 0..5 {
            j.setpoint(setpoint(c));
        }
        for c in [0, 1, 2, 4] {
            j.applied(applied(c));
        }
        assert_eq!(cycles(&mut j), [0, 2, 4]);
        assert_eq!(j.unjoined(), 2);
    }
}
