//! `[cell]`: the cell's name, its iceoryx2 folder, the period, the substeps and
//! the iterations.

use std::path::{Path, PathBuf};

use crate::raw;

use super::check::{Check, ConfigError, is_plain_name};

/// Most iterations a run may ask for (memory for metrics is reserved up front).
pub const MAX_ITERATIONS: u32 = 100_000;

/// What `[cell]` gives the scenario besides its plain values.
pub(super) struct CellPart {
    pub(super) name: String,
    pub(super) ipc_dir: Option<PathBuf>,
    pub(super) period: f64,
}

/// `[cell]`: the name (from the file's if not given), the place, the period, the
/// substeps and the iterations.
pub(super) fn cell(c: &Check<'_>, path: &Path, cell: &raw::Cell) -> Result<CellPart, ConfigError> {
    let name = match cell.name.clone() {
        Some(n) => n,
        None => name_from_stem(path),
    };
    if !is_plain_name(&name) || name.len() > 64 {
        return Err(c.fail(
            "cell.name",
            format!("{name:?}: expected 1 to 64 characters of a-z, A-Z, 0-9, '-', '_' (it names services and files)"),
        ));
    }
    let ipc_dir = cell.ipc_dir.as_deref().map(|d| ipc_dir(c, d)).transpose()?;
    let period = c.range("cell.period_s", cell.period_s, 1e-5, false, 0.1, "s")?;
    if !(1..=1000).contains(&cell.substeps) {
        return Err(c.fail(
            "cell.substeps",
            format!("{}: expected an integer 1 ≤ value ≤ 1000", cell.substeps),
        ));
    }
    if !(1..=MAX_ITERATIONS).contains(&cell.iterations) {
        return Err(c.fail(
            "cell.iterations",
            format!(
                "{}: expected an integer 1 ≤ value ≤ {MAX_ITERATIONS}",
                cell.iterations
            ),
        ));
    }

    Ok(CellPart {
        name,
        ipc_dir,
        period,
    })
}

/// Longest `[cell] ipc_dir` (bytes): iceoryx2 puts its Unix sockets below it, and
/// a socket path has at most 107 bytes (the cell checks the exact length with its
/// prefix when it starts).
pub const MAX_IPC_DIR_LEN: usize = 64;

/// `[cell] ipc_dir`: a non-empty absolute path, short enough for the files below it.
fn ipc_dir(c: &Check<'_>, d: &str) -> Result<PathBuf, ConfigError> {
    let key = "cell.ipc_dir";
    if d.is_empty() || !d.starts_with('/') {
        return Err(c.fail(
            key,
            format!(
                "{d:?}: expected a non-empty absolute path (a folder for the cell's iceoryx2 files)"
            ),
        ));
    }
    if d.len() > MAX_IPC_DIR_LEN
        || d.bytes()
            .any(|b| b < 32 || matches!(b, b'<' | b'>' | b'"' | b'|' | b'?' | b'*'))
    {
        return Err(c.fail(
            key,
            format!(
                "{d:?}: expected at most {MAX_IPC_DIR_LEN} bytes without control characters or any of < > \" | ? * (iceoryx2's paths)"
            ),
        ));
    }
    Ok(PathBuf::from(d))
}

/// The cell name of a config without `[cell] name`: its file's stem, every
/// character a name cannot hold replaced by '_' and cut to 64 (`case1.v2.toml`
/// runs as `case1_v2`).
fn name_from_stem(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name: String = stem
        .chars()
        .map(|ch| {
            if ch.is_ascii_alphanumeric() || ch == '-' || ch == '_' {
                ch
            } else {
                '_'
            }
        })
        .take(64)
        .collect();
    if name.is_empty() {
        "cell".to_string()
    } else {
        name
    }
}
