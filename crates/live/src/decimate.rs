//! Decimation for display: at most one cycle per interval is shown, on a grid of
//! the samples' own publication times, so that a 1 kHz cell at 1 kHz display shows
//! every cycle despite wake-up jitter, a 10 kHz one every tenth, and a lockstep run
//! (cycles microseconds apart) one per millisecond of its wall time.

/// Says which cycles to show.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Decimator {
    interval_ns: u64,
    next_ns: Option<u64>,
}

impl Decimator {
    /// Shows at most one cycle per `interval_ns` (0: every cycle).
    pub(crate) fn new(interval_ns: u64) -> Self {
        Self {
            interval_ns,
            next_ns: None,
        }
    }

    /// Whether the cycle published at `t_ns` is shown. A cycle up to a quarter
    /// interval early for its slot counts (jitter); after a gap of more than an
    /// interval the grid starts again from the cycle shown.
    pub(crate) fn due(&mut self, t_ns: u64) -> bool {
        let iv = self.interval_ns;
        if iv == 0 {
            return true;
        }
        let Some(next) = self.next_ns else {
            self.next_ns = Some(t_ns.saturating_add(iv));
            return true;
        };
        if t_ns.saturating_add(iv / 4) < next {
            return false;
        }
        self.next_ns = Some(if t_ns >= next.saturating_add(iv) {
            t_ns.saturating_add(iv)
        } else {
            next.saturating_add(iv)
        });
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_1_khz_cell_is_shown_whole_despite_jitter() {
        let mut d = Decimator::new(MS);
        // Late by up to 150 µs, in any order of lateness.
        let jitter = [20_000, 5_000, 150_000, 0, 90_000, 1_000, 149_000, 0];
        let shown = (0..8000u64)
            .filter(|n| d.due(n * MS + jitter[(*n % 8) as usize]))
            .count();
        assert_eq!(shown, 8000);
    }

    #[test]
    fn a_10_khz_cell_is_shown_at_1_khz() {
        let mut d = Decimator::new(MS);
        // 10 s of cycles: one per millisecond (and the first).
        let shown = (0..100_000u64).filter(|n| d.due(n * 100_000)).count();
        assert!((10_000..=10_001).contains(&shown), "{shown}");
    }

    #[test]
    fn a_lockstep_burst_is_shown_once_per_interval_of_its_wall_time() {
        let mut d = Decimator::new(MS);
        // 20 000 cycles 2 µs apart: 40 ms.
        let shown = (0..20_000u64).filter(|n| d.due(n * 2_000)).count();
        assert!((40..=41).contains(&shown), "{shown}");
        // A pause of a second, then the grid starts again at once.
        assert!(d.due(2_000 * MS));
        assert!(!d.due(2_000 * MS + 10_000));
    }

    #[test]
    fn interval_zero_shows_everything() {
        let mut d = Decimator::new(0);
        assert!((0..100).all(|_| d.due(5)));
    }
}
