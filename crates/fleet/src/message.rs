//! What the fleet carries: a cell's status (built from the session's events), and
//! the viewer's JSON lines.

use deltacell_telemetry::{EventLine, Progress};
use serde::{Deserialize, Serialize};

/// The status's format; a viewer refuses newer ones by name.
pub const FORMAT: u32 = 1;

/// Where a cell's session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunState {
    /// Processes starting, not all ready.
    Starting,
    /// Running a controller's iterations.
    Running,
    /// A fault was found; the cell is stopping.
    Stopping,
    /// Every run completed.
    Completed,
    /// Stopped in order on request (Ctrl-C, SIGTERM, a remote stop).
    Interrupted,
    /// Stopped by a fault.
    Fault,
    /// Did not start, or ended without saying how.
    Error,
}

impl RunState {
    /// Whether the session is over.
    #[must_use]
    pub fn is_final(self) -> bool {
        matches!(
            self,
            Self::Completed | Self::Interrupted | Self::Fault | Self::Error
        )
    }
}

/// `deltacell/<site>/<cell>/status`: the cell as its agent last heard from
/// `deltacell run`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellStatus {
    /// [`FORMAT`].
    pub format: u32,
    /// The line (`[fleet] site`).
    pub site: String,
    /// The cell (`[cell] name`).
    pub cell: String,
    /// The machine the cell runs on.
    pub host: String,
    /// `deltacell run`'s process id.
    pub pid: u32,
    /// Where the session is.
    pub state: RunState,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// The controller of the run under way (or the last one).
    pub controller: Option<String>,
    /// Iterations completed in that run.
    pub k: u32,
    /// Iterations of the run.
    pub of: u32,
    /// RMSE x of the last completed iteration (mm).
    pub rmse_x_mm: Option<f64>,
    /// Cycles of the run so far (k × samples per iteration).
    pub cycles: u64,
    /// Overruns so far in the run (realtime).
    pub overruns: u64,
    /// Cycles those overruns skipped.
    pub skipped_cycles: u64,
    /// Command misses so far in the run.
    pub command_misses: u64,
    /// Share of the run's cycles neither skipped nor missed (%); realtime only.
    pub on_time_pct: Option<f64>,
    /// The logger's last reported lag (cycles), 0 if it never fell behind.
    pub logger_behind: u64,
    /// The root cause of the last fault, in words.
    pub last_fault: Option<String>,
    /// `deltacell run`'s exit status, once it stopped.
    pub exit_code: Option<u8>,
    /// Events the agent has had from `deltacell run` (a viewer that sees this
    /// grow knows the cell's events reach it).
    pub events_seen: u64,
}

impl CellStatus {
    /// A cell that is starting.
    #[must_use]
    pub fn starting(site: &str, cell: &str, host: &str, pid: u32, mode: &str) -> Self {
        Self {
            format: FORMAT,
            site: site.into(),
            cell: cell.into(),
            host: host.into(),
            pid,
            state: RunState::Starting,
            mode: mode.into(),
            controller: None,
            k: 0,
            of: 0,
            rmse_x_mm: None,
            cycles: 0,
            overruns: 0,
            skipped_cycles: 0,
            command_misses: 0,
            on_time_pct: None,
            logger_behind: 0,
            last_fault: None,
            exit_code: None,
            events_seen: 0,
        }
    }

    /// The status after `event`; `samples` is the samples per iteration.
    pub fn apply(&mut self, event: &Progress, samples: u64) {
        self.events_seen += 1;
        match event {
            Progress::Started { .. }
            | Progress::Note { .. }
            | Progress::RunHealth { .. }
            | Progress::Change { .. } => {}
            Progress::Ready { .. } => self.state = RunState::Running,
            Progress::Iteration {
                controller,
                k,
                of,
                rmse_x_mm,
                command_misses,
                overruns,
                skipped_cycles,
                ..
            } => {
                if self.controller.as_ref() != Some(controller) {
                    self.logger_behind = 0;
                }
                self.state = RunState::Running;
                self.controller = Some(controller.clone());
                self.k = *k;
                self.of = *of;
                self.rmse_x_mm = Some(*rmse_x_mm);
                self.cycles = u64::from(*k) * samples;
                self.overruns = *overruns;
                self.skipped_cycles = *skipped_cycles;
                self.command_misses = *command_misses;
                self.on_time_pct = (self.mode == "realtime" && self.cycles > 0).then(|| {
                    let late = (skipped_cycles + command_misses).min(self.cycles);
                    100.0 * (self.cycles - late) as f64 / self.cycles as f64
                });
            }
            Progress::LoggerLag { behind, .. } => self.logger_behind = *behind,
            Progress::Fault { text, .. } => {
                self.state = RunState::Stopping;
                self.last_fault = Some(text.clone());
            }
            Progress::Stopped {
                outcome,
                exit_code,
                text,
            } => {
                self.state = match outcome.as_str() {
                    "completed" => RunState::Completed,
                    "interrupted" => RunState::Interrupted,
                    "fault" => RunState::Fault,
                    _ => RunState::Error,
                };
                if self.state == RunState::Error && !text.is_empty() {
                    self.last_fault = Some(text.clone());
                }
                self.exit_code = Some(*exit_code);
            }
        }
    }
}

/// One line of `deltacell fleet --json`: what the viewer saw of a cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FleetEvent {
    /// The cell's liveliness token appeared.
    Alive {
        /// `<site>/<cell>`.
        cell: String,
    },
    /// The token vanished after a final status: the session ended.
    Gone {
        /// `<site>/<cell>`.
        cell: String,
    },
    /// The token vanished with the session under way: the cell (or its machine,
    /// or the link to it) is lost.
    Lost {
        /// `<site>/<cell>`.
        cell: String,
    },
    /// A status.
    Status {
        /// `<site>/<cell>`.
        cell: String,
        /// The status.
        status: CellStatus,
    },
    /// A completed iteration.
    Iteration {
        /// `<site>/<cell>`.
        cell: String,
        /// The `iteration` event.
        iteration: EventLine,
    },
    /// A fault.
    Fault {
        /// `<site>/<cell>`.
        cell: String,
        /// The `fault` event.
        fault: EventLine,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iteration(k: u32, skipped: u64, misses: u64) -> Progress {
        Progress::Iteration {
            controller: "mbilc".into(),
            k,
            of: 10,
            rmse_x_mm: 1.5,
            rmse_z_mm: 1.0,
            command_misses: misses,
            overruns: 1,
            skipped_cycles: skipped,
        }
    }

    #[test]
    fn the_status_follows_the_session() {
        let mut s = CellStatus::starting("l", "c", "h", 7, "realtime");
        assert_eq!(s.state, RunState::Starting);
        s.apply(&iteration(2, 8, 8), 800);
        assert_eq!(
            (s.state, s.k, s.of, s.cycles),
            (RunState::Running, 2, 10, 1600)
        );
        assert_eq!(s.on_time_pct, Some(99.0));
        s.apply(
            &Progress::LoggerLag {
                behind: 12,
                buffer: 16,
            },
            800,
        );
        assert_eq!(s.logger_behind, 12);
        s.apply(
            &Progress::Stopped {
                outcome: "completed".into(),
                exit_code: 0,
                text: String::new(),
            },
            800,
        );
        assert_eq!((s.state, s.exit_code), (RunState::Completed, Some(0)));
        assert!(s.state.is_final());
        assert_eq!(s.events_seen, 3);
    }

    #[test]
    fn lockstep_has_no_on_time_share_and_a_fault_is_kept() {
        let mut s = CellStatus::starting("l", "c", "h", 7, "lockstep");
        s.apply(&iteration(1, 0, 0), 800);
        assert_eq!(s.on_time_pct, None);
        s.apply(
            &Progress::Stopped {
                outcome: "error".into(),
                exit_code: 2,
                text: "bad config".into(),
            },
            800,
        );
        assert_eq!(s.state, RunState::Error);
        assert_eq!(s.last_fault.as_deref(), Some("bad config"));
    }

    #[test]
    fn events_round_trip_as_json() {
        let e = FleetEvent::Lost { cell: "l/c".into() };
        let t = serde_json::to_string(&e).unwrap();
        assert_eq!(t, r#"{"kind":"lost","cell":"l/c"}"#);
        assert_eq!(serde_json::from_str::<FleetEvent>(&t).unwrap(), e);
    }
}
