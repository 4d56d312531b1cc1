//! The run folder's contract, owned here: every file a run leaves, as types that
//! serialize (the writers use them) and deserialize (report, figures, chaos,
//! bench and the supervisor read through them). `docs/outputs.md` describes each.
//!
//! - `summary.json`: [`Summary`] (written by [`crate::RunWriter`]);
//! - `iterations.csv`: one [`crate::IterationMetrics`] per row ([`iteration_rows`]);
//! - `latency.json`: [`LatencyFile`] (`deltacell run` only);
//! - `trace.csv` and `run.mcap`: sample by sample (`deltacell-record` for the
//!   record's schemas and metadata).
//!
//! A file states its [`FORMAT`]; a reader accepts that and 0 (files written
//! before the format was stated), and refuses a newer one by name.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use deltacell_telemetry::{Grant, Quantiles};
use serde::{Deserialize, Serialize};

use crate::Summary;

/// The format of `summary.json` and `latency.json` this build writes.
pub const FORMAT: u32 = 3;

/// `summary.json`.
pub const SUMMARY: &str = "summary.json";
/// `iterations.csv`.
pub const ITERATIONS: &str = "iterations.csv";
/// `trace.csv`.
pub const TRACE: &str = "trace.csv";
/// `latency.json`.
pub const LATENCY: &str = "latency.json";

/// Header of `trace.csv`.
pub(crate) const TRACE_HEADER: &str =
    "controller,k,i,t_s,qd_1,qd_2,qd_3,q_1,q_2,q_3,tau_1,tau_2,tau_3,xd,yd,zd,x,y,z,skipped";

/// Header of `iterations.csv`.
pub(crate) const ITERATIONS_HEADER: &str = "controller,kind,k,rmse_x_mm,rmse_y_mm,rmse_z_mm,maxae_x_mm,maxae_y_mm,maxae_z_mm,\
rmse_q1_rad,rmse_q2_rad,rmse_q3_rad,torque_rms_1_nm,torque_rms_2_nm,torque_rms_3_nm,torque_max_nm,torque_limit_hits,samples,skipped,diverged,revision,held_s";

/// Header of `iterations.csv` in format 2 (no `revision`, `held_s` columns).
pub(crate) const ITERATIONS_HEADER_2: &str = "controller,kind,k,rmse_x_mm,rmse_y_mm,rmse_z_mm,maxae_x_mm,maxae_y_mm,maxae_z_mm,\
rmse_q1_rad,rmse_q2_rad,rmse_q3_rad,torque_rms_1_nm,torque_rms_2_nm,torque_rms_3_nm,torque_max_nm,torque_limit_hits,samples,skipped,diverged";

/// Header of `iterations.csv` in format 1 and before (no `diverged` column).
pub(crate) const ITERATIONS_HEADER_1: &str = "controller,kind,k,rmse_x_mm,rmse_y_mm,rmse_z_mm,maxae_x_mm,maxae_y_mm,maxae_z_mm,\
rmse_q1_rad,rmse_q2_rad,rmse_q3_rad,torque_rms_1_nm,torque_rms_2_nm,torque_rms_3_nm,torque_max_nm,torque_limit_hits,samples,skipped";

/// A run folder's file that cannot be used: which file, and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum RunFolderError {
    /// The file cannot be read.
    #[error("{}: {source}", file.display())]
    Read {
        /// The file.
        file: PathBuf,
        /// The OS's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is not what its format says (cut short, or another program's).
    #[error("{}: {detail}", file.display())]
    Invalid {
        /// The file.
        file: PathBuf,
        /// What is wrong, in one line.
        detail: String,
    },
    /// The file was written by a newer deltacell.
    #[error("{}: format {found}, this build reads up to {FORMAT}", file.display())]
    Newer {
        /// The file.
        file: PathBuf,
        /// Its format.
        found: u32,
    },
}

impl RunFolderError {
    /// The file concerned.
    #[must_use]
    pub fn file(&self) -> &Path {
        match self {
            Self::Read { file, .. } | Self::Invalid { file, .. } | Self::Newer { file, .. } => file,
        }
    }
}

fn read_json<T: serde::de::DeserializeOwned>(file: PathBuf) -> Result<T, RunFolderError> {
    let text = std::fs::read_to_string(&file).map_err(|source| RunFolderError::Read {
        file: file.clone(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| RunFolderError::Invalid {
        file,
        detail: e.to_string(),
    })
}

fn checked(file: PathBuf, format: u32) -> Result<(), RunFolderError> {
    if format > FORMAT {
        return Err(RunFolderError::Newer {
            file,
            found: format,
        });
    }
    Ok(())
}

/// Reads `<dir>/summary.json`.
///
/// # Errors
/// [`RunFolderError`] naming the file.
pub fn read_summary(dir: &Path) -> Result<Summary, RunFolderError> {
    let file = dir.join(SUMMARY);
    let s: Summary = read_json(file.clone())?;
    checked(file, s.format)?;
    Ok(s)
}

/// Reads `<dir>/latency.json`, `None` if the folder has none (`sim` writes none).
///
/// # Errors
/// [`RunFolderError`] naming the file.
pub fn read_latency(dir: &Path) -> Result<Option<LatencyFile>, RunFolderError> {
    let file = dir.join(LATENCY);
    if !file.exists() {
        return Ok(None);
    }
    let l: LatencyFile = read_json(file.clone())?;
    checked(file, l.format)?;
    Ok(Some(l))
}

/// Replaces `<dir>/summary.json` whole (a temporary file renamed over it).
///
/// # Errors
/// The I/O error, naming the file.
pub fn replace_summary(dir: &Path, summary: &Summary) -> std::io::Result<()> {
    replace_json(&dir.join(SUMMARY), &dir.join("summary.tmp"), summary)
}

/// Writes `<dir>/latency.json` whole (a temporary file renamed over it).
///
/// # Errors
/// The I/O error, naming the file.
pub fn write_latency(dir: &Path, latency: &LatencyFile) -> std::io::Result<()> {
    replace_json(&dir.join(LATENCY), &dir.join("latency.json.tmp"), latency)
}

fn replace_json(path: &Path, tmp: &Path, value: &impl Serialize) -> std::io::Result<()> {
    let named =
        |e: std::io::Error| std::io::Error::new(e.kind(), format!("{}: {e}", path.display()));
    let text = serde_json::to_string_pretty(value).map_err(|e| named(std::io::Error::other(e)))?;
    if let Err(e) = std::fs::write(tmp, text) {
        let _ = std::fs::remove_file(tmp);
        return Err(named(e));
    }
    std::fs::rename(tmp, path).map_err(named)
}

/// The rows of `iterations.csv` as (controller, k), in file order, the header
/// checked: what the CSV holds, for comparing with the summary.
///
/// # Errors
/// [`RunFolderError`] naming the file.
pub fn iteration_rows(dir: &Path) -> Result<Vec<(String, u32)>, RunFolderError> {
    let file = dir.join(ITERATIONS);
    let text = std::fs::read_to_string(&file).map_err(|source| RunFolderError::Read {
        file: file.clone(),
        source,
    })?;
    let mut lines = text.lines();
    let header = lines.next();
    if ![ITERATIONS_HEADER, ITERATIONS_HEADER_2, ITERATIONS_HEADER_1]
        .iter()
        .any(|h| header == Some(*h))
    {
        return Err(RunFolderError::Invalid {
            file,
            detail: "not the header of iterations.csv".into(),
        });
    }
    lines
        .enumerate()
        .map(|(n, l)| {
            let f: Vec<&str> = l.split(',').collect();
            match (f.first(), f.get(2).and_then(|k| k.parse().ok())) {
                (Some(c), Some(k)) => Ok(((*c).to_string(), k)),
                _ => Err(RunFolderError::Invalid {
                    file: file.clone(),
                    detail: format!("row {}: not a row of iterations.csv", n + 2),
                }),
            }
        })
        .collect()
}

/// `latency.json`: the timing of every controller's run of a `deltacell run`
/// session (ns), what each role was granted, and what was lost.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct LatencyFile {
    /// [`FORMAT`] (0: written before the format was stated).
    pub format: u32,
    /// The cell's name.
    pub cell: String,
    /// Runs that ended in a safe stop.
    pub safe_stops: u64,
    /// `lockstep` or `realtime`.
    pub mode: String,
    /// `ns`.
    pub units: String,
    /// What the OS granted each role, by role name.
    pub granted: BTreeMap<String, Grant>,
    /// One entry per controller run, in order.
    pub runs: Vec<LatencyRun>,
}

impl LatencyFile {
    /// The runs with a period-jitter histogram (realtime runs that recorded any).
    pub fn realtime_runs(&self) -> impl Iterator<Item = &LatencyRun> {
        self.runs
            .iter()
            .filter(|r| r.period_jitter.is_some_and(|j| j.count > 0))
    }

    /// Samples lost over every run.
    #[must_use]
    pub fn samples_lost(&self) -> u64 {
        self.runs.iter().map(|r| r.samples_lost.total()).sum()
    }
}

/// One controller's run in `latency.json`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct LatencyRun {
    /// The controller's name.
    pub controller: String,
    /// Its kind.
    pub kind: String,
    /// Cycles the logger recorded.
    pub cycles_recorded: u64,
    /// Cycles the run was to have.
    pub cycles_expected: u64,
    /// State published → command received by the plant.
    pub round_trip: Option<Quantiles>,
    /// State published → command published.
    pub round_trip_controller_side: Option<Quantiles>,
    /// Command published → received by the plant.
    pub round_trip_plant_side: Option<Quantiles>,
    /// Wake-up − deadline of the plant (realtime; `null` in lockstep).
    pub period_jitter: Option<Quantiles>,
    /// Wake-ups before the deadline.
    pub early_wakeups: u64,
    /// The controller's law.
    pub controller_compute: Option<Quantiles>,
    /// How far ahead of the state the setpoint was.
    pub setpoint_lead: Option<Quantiles>,
    /// Cycles whose command came too late (held).
    pub command_misses: u64,
    /// Most command misses in a row.
    pub longest_miss_run: u64,
    /// The first command misses, one by one.
    pub miss_list: Vec<MissRecord>,
    /// Overruns (the plant woke too late and skipped cycles).
    pub overruns: u64,
    /// Cycles skipped by overruns.
    pub skipped_cycles: u64,
    /// How late each overrun woke (realtime; `null` in lockstep).
    pub overrun_length: Option<Quantiles>,
    /// The first overruns, one by one.
    pub overrun_list: Vec<OverrunRecord>,
    /// A bridge's device link.
    pub device: DeviceLink,
    /// Whether the run ended in a safe stop.
    pub safe_stop: bool,
    /// Samples lost per topic.
    pub samples_lost: SamplesLost,
}

/// One command miss as `latency.json` lists it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct MissRecord {
    /// The cycle.
    pub cycle: u64,
    /// Its iteration.
    pub iteration: u32,
    /// Its sample in the iteration.
    pub sample: usize,
    /// How late the plant's wake-up before that state was (ns).
    pub state_late_ns: i64,
}

/// One overrun as `latency.json` lists it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct OverrunRecord {
    /// The cycle it began at.
    pub cycle: u64,
    /// Its iteration.
    pub iteration: u32,
    /// Its sample in the iteration.
    pub sample: usize,
    /// How late the plant woke (ns).
    pub late_ns: i64,
    /// Cycles it skipped.
    pub skipped: u64,
}

/// A bridge's device link over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct DeviceLink {
    /// Torque sent → answer received.
    pub round_trip: Quantiles,
    /// Answers lost (each made the next cycle's state unknown).
    pub answers_lost: u64,
    /// Frames with a bad CRC.
    pub crc_failures: u64,
    /// Frames that were not frames.
    pub malformed: u64,
    /// Answers to another cycle.
    pub wrong_cycle: u64,
    /// Answers that came too late.
    pub stale: u64,
    /// Frames sent again.
    pub retransmits: u64,
}

/// Samples lost per topic in one run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SamplesLost {
    /// Plant states.
    pub state: u64,
    /// Setpoints.
    pub setpoint: u64,
    /// Commands.
    pub command: u64,
    /// Applied torques.
    pub applied: u64,
    /// Cycles whose samples never all arrived.
    pub unjoined_cycles: u64,
}

impl SamplesLost {
    /// All topics together.
    #[must_use]
    pub fn total(&self) -> u64 {
        self.state + self.setpoint + self.command + self.applied
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_latency_file_round_trips_and_a_newer_format_is_refused_by_name() {
        let dir = std::env::temp_dir().join(format!("deltacell-rf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut l = LatencyFile {
            format: FORMAT,
            cell: "c".into(),
            mode: "realtime".into(),
            units: "ns".into(),
            runs: vec![LatencyRun {
                controller: "mbilc".into(),
                period_jitter: Some(Quantiles {
                    p50_ns: 100,
                    count: 8000,
                    ..Quantiles::default()
                }),
                miss_list: vec![MissRecord {
                    cycle: 7,
                    iteration: 1,
                    sample: 7,
                    state_late_ns: -3,
                }],
                samples_lost: SamplesLost {
                    state: 2,
                    applied: 1,
                    ..SamplesLost::default()
                },
                ..LatencyRun::default()
            }],
            ..LatencyFile::default()
        };
        write_latency(&dir, &l).unwrap();
        let back = read_latency(&dir).unwrap().unwrap();
        assert_eq!(back, l);
        assert_eq!(back.samples_lost(), 3);
        assert_eq!(back.realtime_runs().count(), 1);
        l.format = FORMAT + 1;
        write_latency(&dir, &l).unwrap();
        let e = read_latency(&dir).unwrap_err();
        assert!(matches!(e, RunFolderError::Newer { found, .. } if found == FORMAT + 1));
        let newer = format!(
            "latency.json: format {}, this build reads up to {FORMAT}",
            FORMAT + 1
        );
        assert!(e.to_string().contains(&newer), "{e}");
        std::fs::write(dir.join(LATENCY), "{\"runs\": [").unwrap();
        assert!(matches!(
            read_latency(&dir).unwrap_err(),
            RunFolderError::Invalid { .. }
        ));
        std::fs::remove_dir_all(&dir).unwrap();
        // `sim` writes none: no file is not an error.
        assert!(read_latency(&dir).unwrap().is_none());
    }
}
