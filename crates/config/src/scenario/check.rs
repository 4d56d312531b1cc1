//! What every section's validation shares: [`ConfigError`], the one-line error
//! naming the file and the key, and `Check`, the range checks that build it.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use thiserror::Error;

/// A config that cannot be used: which file, which key, what was expected.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{}: {}", file.display(), detail)]
pub struct ConfigError {
    /// The file.
    pub file: PathBuf,
    /// The key (`section.key`, `controller[2].kp`), when the error has one.
    pub key: Option<String>,
    /// One line: the key, the value and the expected range.
    pub detail: String,
}

/// Range checks that name the key.
pub(super) struct Check<'a> {
    pub(super) file: &'a Path,
}

impl Check<'_> {
    pub fn fail(&self, key: &str, detail: String) -> ConfigError {
        ConfigError {
            file: self.file.to_path_buf(),
            key: Some(key.to_string()),
            detail: format!("`{key}`: {detail}"),
        }
    }

    /// `lo < v <= hi` (`lo_open`) or `lo <= v <= hi`, finite.
    pub fn range(
        &self,
        key: &str,
        v: f64,
        lo: f64,
        lo_open: bool,
        hi: f64,
        unit: &str,
    ) -> Result<f64, ConfigError> {
        let ok = v.is_finite() && (if lo_open { v > lo } else { v >= lo }) && v <= hi;
        if ok {
            Ok(v)
        } else {
            let op = if lo_open { "<" } else { "≤" };
            Err(self.fail(
                key,
                format!(
                    "{v} is out of range: expected a finite number {lo} {op} value ≤ {hi} ({unit})"
                ),
            ))
        }
    }

    pub fn positive(&self, key: &str, v: f64, hi: f64, unit: &str) -> Result<f64, ConfigError> {
        self.range(key, v, 0.0, true, hi, unit)
    }

    pub fn non_negative(&self, key: &str, v: f64, hi: f64, unit: &str) -> Result<f64, ConfigError> {
        self.range(key, v, 0.0, false, hi, unit)
    }

    pub fn vector(
        &self,
        key: &str,
        v: Vector3<f64>,
        lo: f64,
        lo_open: bool,
        hi: f64,
        unit: &str,
    ) -> Result<Vector3<f64>, ConfigError> {
        for j in 0..3 {
            self.range(key, v[j], lo, lo_open, hi, unit)?;
        }
        Ok(v)
    }
}

/// Non-empty, of a-z, A-Z, 0-9, '-', '_' only: a name that can be part of a
/// service, a file or a Zenoh key as it is.
pub(super) fn is_plain_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_')
}
