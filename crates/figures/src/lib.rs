//! Figures and report of a run folder: the paper's figures drawn with `plotters`
//! ([`plot`]), the README's tables as text, markdown or HTML ([`tables`]), and an
//! `index.html` that shows both offline ([`html`]), all from the files a run
//! writes (`summary.json`, `iterations.csv`, `trace.csv`, `latency.json`), read
//! and checked by [`data`]; and the figure of a bench report
//! (`deltacell bench --json`), read by [`bench`].
//!
//! Nothing is half-written: every input is read and checked, and every figure is
//! drawn in memory, before the first file is written, and each file is written to
//! a temporary file beside it and renamed over it.

pub mod bench;
pub mod data;
mod error;
pub mod html;
pub mod plot;
pub mod tables;

use std::fs;
use std::path::{Path, PathBuf};

pub use bench::{BenchInputError, BenchReport, read_bench};
pub use data::{InputError, Run, load};
pub use error::{BitmapError, DrawError, FigureError};
pub use plot::{
    BENCH_TRANSPORTS, Figure, Format, Options, PaperPoint, PayloadMark, ProfilePanel, profiles,
    render, render_bench,
};

/// Writes `path` whole or not at all: `bytes` go to a temporary file beside it,
/// which is then renamed over it.
///
/// # Errors
/// [`FigureError::Write`] naming `path`; the temporary file is removed.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FigureError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    fs::write(&tmp, bytes)
        .and_then(|()| fs::rename(&tmp, path))
        .map_err(|source| {
            let _ = fs::remove_file(&tmp);
            FigureError::Write {
                path: path.to_path_buf(),
                source,
            }
        })
}

/// Writes `figures` into `dir` (created if needed), each atomically; returns the
/// paths written.
///
/// # Errors
/// The first failure: [`FigureError::CreateDir`] or [`FigureError::Write`]; the
/// figures before it are complete.
pub fn write_figures(dir: &Path, figures: &[Figure]) -> Result<Vec<PathBuf>, FigureError> {
    fs::create_dir_all(dir).map_err(|source| FigureError::CreateDir {
        dir: dir.to_path_buf(),
        source,
    })?;
    figures
        .iter()
        .map(|f| {
            let path = dir.join(&f.file);
            write_atomic(&path, &f.bytes).map(|()| path)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_atomic_write_leaves_no_temporary_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.svg");
        write_atomic(&p, b"<svg/>").unwrap();
        write_atomic(&p, b"<svg></svg>").unwrap();
        assert_eq!(fs::read(&p).unwrap(), b"<svg></svg>");
        assert_eq!(fs::read_dir(d.path()).unwrap().count(), 1);
        let bad = d.path().join("no").join("a.svg");
        let e = write_atomic(&bad, b"x").unwrap_err();
        assert!(e.to_string().contains("no/a.svg"), "{e}");
    }
}
