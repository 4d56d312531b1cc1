//! The logger's account of one run's timing (`latency.json`): round trips,
//! the controller's compute, the plant's wake-ups, overruns and command misses,
//! from the stamps the samples carry.

use deltacell_msgs::{Applied, PlantState, SKIPPED_FIRST, SKIPPED_MORE, Setpoint};
use deltacell_run_folder::{MissRecord, OverrunRecord};
use deltacell_runtime::Latency;

/// Timing of one controller run, from what the samples carry.
#[derive(Debug, Default)]
pub(crate) struct RunTiming {
    pub(crate) round_trip: Latency,
    /// State published → command published (the controller's wake-up, join,
    /// law and publication).
    pub(crate) controller_side: Latency,
    /// Command published → received by the plant (the plant's wait).
    pub(crate) plant_side: Latency,
    pub(crate) jitter: Latency,
    pub(crate) compute: Latency,
    pub(crate) setpoint_lead: Latency,
    pub(crate) overrun_length: Latency,
    pub(crate) command_misses: u64,
    pub(crate) miss_run: u64,
    pub(crate) longest_miss_run: u64,
    /// The first [`MAX_LISTED_OVERRUNS`] command misses: where, and how late the
    /// plant's wake-up before that state was.
    pub(crate) miss_list: Vec<MissRecord>,
    pub(crate) overruns: u64,
    pub(crate) skipped_cycles: u64,
    /// The first [`MAX_LISTED_OVERRUNS`] overruns: where and how long.
    pub(crate) overrun_list: Vec<OverrunRecord>,
    pub(crate) early_wakeups: u64,
    /// A bridge's device: torque sent → answer received over its link.
    pub(crate) device_round_trip: Latency,
    /// Answers of the device lost (each made the next cycle's state unknown).
    pub(crate) device_losses: u64,
    /// The device link's events, summed over the run.
    pub(crate) link: [u64; 5],
}

impl RunTiming {
    /// Accounts for one joined cycle: round trips of a live cycle, command misses
    /// and their runs, the device's link, overruns (each once, on its first
    /// skipped state) and the plant's wake-up lateness (realtime). Pure: no IPC,
    /// no I/O; allocates only while the first [`MAX_LISTED_OVERRUNS`] misses and
    /// overruns are listed.
    pub(crate) fn account(&mut self, st: &PlantState, sp: &Setpoint, ap: &Applied, realtime: bool) {
        let live = ap.skipped == 0 && ap.command_missed == 0;
        if live {
            self.round_trip.record(ap.round_trip_ns);
            if ap.command_sent_ns > 0 {
                self.controller_side
                    .record(ap.command_sent_ns.saturating_sub(st.stamp.time_ns));
                self.plant_side
                    .record(ap.stamp.time_ns.saturating_sub(ap.command_sent_ns));
            }
        }
        self.command_misses += u64::from(ap.command_missed);
        if ap.device_round_trip_ns > 0 {
            self.device_round_trip.record(ap.device_round_trip_ns);
        }
        self.device_losses += u64::from(ap.device_lost);
        let l = &ap.link;
        for (sum, v) in self.link.iter_mut().zip([
            l.crc_failures,
            l.malformed,
            l.wrong_cycle,
            l.stale,
            l.retransmits,
        ]) {
            *sum += u64::from(v);
        }
        // Misses in a row, as the plant counts them against hold_cycles
        // (a skipped cycle neither adds nor resets).
        if ap.command_missed != 0 {
            if self.miss_list.len() < MAX_LISTED_OVERRUNS {
                self.miss_list.push(MissRecord {
                    cycle: st.stamp.cycle,
                    iteration: st.stamp.iteration,
                    sample: st.stamp.sample as usize,
                    state_late_ns: st.wake_late_ns,
                });
            }
            self.miss_run += 1;
            self.longest_miss_run = self.longest_miss_run.max(self.miss_run);
        } else if ap.skipped == 0 {
            self.miss_run = 0;
        }
        // The overrun under way is the last listed, unless the list was full.
        if st.skipped == SKIPPED_MORE
            && self.overruns as usize <= MAX_LISTED_OVERRUNS
            && let Some(last) = self.overrun_list.last_mut()
        {
            last.skipped += 1;
        }
        self.skipped_cycles += u64::from(st.skipped != 0);
        if realtime {
            // Every wake-up of the plant once: each live cycle's, and the one
            // that found an overrun (on the first state it skipped).
            if st.skipped == SKIPPED_FIRST {
                self.overruns += 1;
                self.overrun_length.record(st.wake_late_ns.max(0) as u64);
                if self.overrun_list.len() < MAX_LISTED_OVERRUNS {
                    self.overrun_list.push(OverrunRecord {
                        cycle: st.stamp.cycle,
                        iteration: st.stamp.iteration,
                        sample: st.stamp.sample as usize,
                        late_ns: st.wake_late_ns,
                        skipped: 1,
                    });
                }
            }
            if st.skipped != SKIPPED_MORE {
                if st.wake_late_ns >= 0 {
                    self.jitter.record(st.wake_late_ns as u64);
                } else {
                    self.early_wakeups += 1;
                }
            }
        }
        self.setpoint_lead
            .record(st.stamp.time_ns.saturating_sub(sp.stamp.time_ns));
    }
}

/// Overruns (and command misses) listed one by one in `latency.json` (all are
/// counted).
const MAX_LISTED_OVERRUNS: usize = 1000;
