//! A bench report (`deltacell bench --json FILE`) read back for its figure: only
//! the fields the figure draws, each defaulted when absent and every other field
//! ignored. The bench crate that writes the report stands above this one (it runs
//! the cell), so this reader has structs of its own instead of linking it, and
//! the report can grow without this reader following.

use std::io;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

/// The machine a bench report's numbers come from.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(default)]
pub struct BenchMachine {
    /// CPUs available to the bench.
    pub cores: Option<usize>,
    /// `uname -r`.
    pub kernel: Option<String>,
    /// The CPU's model name.
    pub cpu_model: Option<String>,
}

/// One measured case of a bench report.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(default)]
pub struct BenchRow {
    /// `iceoryx2`, `iceoryx2 + bell`, `socket`, `cell`, `timer floor`, …
    pub transport: String,
    /// The wait strategy (`spin`, `event`, `spin_then_event`; other words for the
    /// timer and realtime rows).
    pub wait: String,
    /// The core placement (`one core`, `one per core` for the ping-pong rows).
    pub placement: String,
    /// `idle` or `load on cpu 1` (or a scheduling class).
    pub load: String,
    /// Median (ns).
    pub p50_ns: Option<u64>,
    /// 99th percentile (ns).
    pub p99_ns: Option<u64>,
    /// 99.9th percentile (ns).
    pub p999_ns: Option<u64>,
    /// Largest (ns).
    pub max_ns: Option<u64>,
    /// Values measured.
    pub count: Option<u64>,
    /// Why the case has no numbers.
    pub error: Option<String>,
}

/// A bench report: where it ran, how many round trips a case had, its rows.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(default)]
pub struct BenchReport {
    /// Where it ran.
    pub machine: BenchMachine,
    /// Round trips per ping-pong case.
    pub round_trips: Option<u64>,
    /// Every case, in the order measured.
    pub rows: Vec<BenchRow>,
}

/// A file that cannot be read as a bench report. The message names the file; the
/// cause is the `source` (print with `{:#}`).
#[derive(Debug, Error)]
pub enum BenchInputError {
    /// The file cannot be read.
    #[error("reading {}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: io::Error,
    },
    /// The file is not JSON.
    #[error("{} is not JSON", path.display())]
    NotJson {
        /// The file.
        path: PathBuf,
        /// Where the parse failed.
        #[source]
        source: serde_json::Error,
    },
    /// The file has a `rows` array, but a field of the report does not have the
    /// type the bench writes.
    #[error("{} has a \"rows\" array but is not a bench report", path.display())]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Which field, and what it holds.
        #[source]
        source: serde_json::Error,
    },
}

/// Reads `path` as a bench report: `Ok(None)` if it is JSON without a `rows`
/// array (not a bench report, e.g. a run folder's `summary.json`).
///
/// # Errors
/// [`BenchInputError`]: the file cannot be read, is not JSON, or has a `rows`
/// array but fields of the wrong type.
pub fn read_bench(path: &Path) -> Result<Option<BenchReport>, BenchInputError> {
    let text = std::fs::read_to_string(path).map_err(|source| BenchInputError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_bench(&text).map_err(|e| e.at(path))
}

/// Where [`parse_bench`] failed, before the file is named.
#[derive(Debug)]
enum ParseError {
    NotJson(serde_json::Error),
    Malformed(serde_json::Error),
}

impl ParseError {
    fn at(self, path: &Path) -> BenchInputError {
        let path = path.to_path_buf();
        match self {
            Self::NotJson(source) => BenchInputError::NotJson { path, source },
            Self::Malformed(source) => BenchInputError::Malformed { path, source },
        }
    }
}

/// [`read_bench`] of a file's text.
fn parse_bench(text: &str) -> Result<Option<BenchReport>, ParseError> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(ParseError::NotJson)?;
    if !value.get("rows").is_some_and(serde_json::Value::is_array) {
        return Ok(None);
    }
    serde_json::from_value(value)
        .map(Some)
        .map_err(ParseError::Malformed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_fields_drawn_are_read_and_the_rest_is_ignored() {
        let text = r#"{
            "machine": {"cores": 2, "kernel": "6.1", "cpu_model": "Xeon", "numa": 1},
            "round_trips": 400,
            "rows": [
                {"transport": "iceoryx2", "wait": "event", "placement": "one core",
                 "load": "idle", "p50_ns": 23200, "p99_ns": 38100, "p999_ns": null,
                 "max_ns": 911900, "count": 400, "error": null, "note": "x",
                 "ratio_p99_vs_iceoryx2": 1.5},
                {"transport": "Zenoh shm", "error": "zenoh not built"}
            ],
            "wall": [], "floor": {"cycles": 3}, "goals": []
        }"#;
        let r = parse_bench(text).unwrap().unwrap();
        assert_eq!(r.machine.cores, Some(2));
        assert_eq!(r.machine.cpu_model.as_deref(), Some("Xeon"));
        assert_eq!(r.round_trips, Some(400));
        assert_eq!(r.rows.len(), 2);
        assert_eq!(r.rows[0].p99_ns, Some(38_100));
        assert_eq!(r.rows[0].p999_ns, None);
        assert_eq!(r.rows[1].wait, "", "absent: defaulted");
        assert_eq!(r.rows[1].error.as_deref(), Some("zenoh not built"));
    }

    #[test]
    fn json_without_rows_is_not_a_bench_report_and_bad_json_is_an_error() {
        assert!(
            parse_bench(r#"{"format": 1, "controllers": []}"#)
                .unwrap()
                .is_none()
        );
        assert!(parse_bench(r#"{"rows": 3}"#).unwrap().is_none());
        assert!(matches!(
            parse_bench("{\"rows\": ["),
            Err(ParseError::NotJson(_))
        ));
        assert!(matches!(
            parse_bench(r#"{"rows": [{"p50_ns": "fast"}]}"#),
            Err(ParseError::Malformed(_))
        ));
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("b.json");
        std::fs::write(&p, "not json").unwrap();
        let e = read_bench(&p).unwrap_err();
        assert!(matches!(e, BenchInputError::NotJson { .. }));
        assert!(e.to_string().contains("b.json is not JSON"), "{e}");
        let e = read_bench(&d.path().join("none.json")).unwrap_err();
        assert!(matches!(e, BenchInputError::Read { .. }), "{e}");
    }
}
