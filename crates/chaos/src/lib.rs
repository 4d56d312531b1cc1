//! Whole-cell robustness checks that drive the real `deltacell` executable from
//! outside, as a bridge author would against their own plant:
//!
//! - [`campaign`] (`deltacell chaos`): trial after trial, a `deltacell run` of the
//!   config into which one fault is injected (SIGKILL or SIGSTOP of a role, or a
//!   30 ms stall of the plant in realtime), then the invariants of a fault: the exit
//!   status and the role named, no surviving process, nothing of the cell left in
//!   shared memory or in the iceoryx2 root folder, output files consistent up to the
//!   fault, and the same cell running again at once.
//! - [`soak`] (`deltacell soak`): one long realtime run with a busy-loop process
//!   pinned to every core, and what it cost: samples lost, exit, overruns, skipped
//!   cycles, command misses, on-time share, jitter and round trip.

pub mod campaign;
mod error;
pub mod soak;
mod watch;

use std::path::Path;
use std::time::Duration;

pub use campaign::{
    CampaignOptions, CampaignReport, Draw, Fault, FaultChoice, Mode, ModeChoice, ROLES, plan,
};
pub use error::{ChaosError, DurationError};
pub use soak::{SoakOptions, SoakReport, hog};
pub use watch::RunEnd;

/// Parses a duration such as `10m`, `3s`, `1.5s`, `500ms`, `1h` or `90` (seconds).
///
/// # Errors
/// [`DurationError`] naming the text, if it is not a positive finite duration.
pub fn parse_duration(text: &str) -> Result<Duration, DurationError> {
    let t = text.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let scale = match unit.trim() {
        "" | "s" => 1.0,
        "ms" => 1e-3,
        "m" | "min" => 60.0,
        "h" => 3600.0,
        _ => f64::NAN,
    };
    let value: f64 = number.parse().unwrap_or(f64::NAN);
    let seconds = value * scale;
    if seconds.is_finite() && seconds > 0.0 && seconds < 1e7 {
        Ok(Duration::from_secs_f64(seconds))
    } else {
        Err(DurationError {
            text: text.to_string(),
        })
    }
}

/// Creates `dir` and its parents.
fn create_dir(dir: &Path) -> Result<(), ChaosError> {
    std::fs::create_dir_all(dir).map_err(|source| ChaosError::CreateDir {
        dir: dir.to_path_buf(),
        source,
    })
}

/// Writes `report` to `path` as pretty JSON.
fn write_json(path: &Path, report: &impl serde::Serialize) -> Result<(), ChaosError> {
    let text = serde_json::to_string_pretty(report)?;
    std::fs::write(path, text).map_err(|source| ChaosError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// The nearest-rank percentile `p` (0–100) of `values` (unsorted), `None` if empty.
#[must_use]
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    Some(v[rank.clamp(1, v.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_parse_with_their_units() {
        assert_eq!(parse_duration("10m").unwrap(), Duration::from_secs(600));
        assert_eq!(parse_duration("3s").unwrap(), Duration::from_secs(3));
        assert_eq!(parse_duration("90").unwrap(), Duration::from_secs(90));
        assert_eq!(parse_duration("500ms").unwrap(), Duration::from_millis(500));
        assert_eq!(parse_duration("1.5s").unwrap(), Duration::from_millis(1500));
        assert_eq!(parse_duration("1h").unwrap(), Duration::from_secs(3600));
        for bad in ["", "0s", "-1s", "10x", "s", "1e3s", "nan"] {
            assert!(parse_duration(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        assert_eq!(percentile(&[], 50.0), None);
        assert_eq!(percentile(&[3.0, 1.0, 2.0], 50.0), Some(2.0));
        assert_eq!(percentile(&[3.0, 1.0, 2.0, 4.0], 50.0), Some(2.0));
        assert_eq!(percentile(&[3.0, 1.0, 2.0], 100.0), Some(3.0));
        assert_eq!(percentile(&[5.0], 0.0), Some(5.0));
    }
}
