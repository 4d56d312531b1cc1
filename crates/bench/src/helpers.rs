//! The helper processes the benchmark starts (`deltacell bench-peer <kind>`): the
//! pong side of a ping-pong, a probe, or the CPU load on [`LOAD_CPU`]; and
//! where another stack's tool is, and what it said last.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use crate::error::BenchError;

/// The CPU the load runs on: the second one.
pub(crate) const LOAD_CPU: usize = 1;

/// The CPU load: a `burn` helper on [`LOAD_CPU`], killed and reaped when dropped.
pub(crate) struct Burner(Child);

impl Burner {
    /// Starts the load.
    ///
    /// # Errors
    /// [`BenchError::Spawn`].
    pub(crate) fn start(exe: &Path) -> Result<Self, BenchError> {
        peer(exe, &["burn".into(), "--cpu".into(), LOAD_CPU.to_string()]).map(Self)
    }
}

impl Drop for Burner {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `exe bench-peer <args>` (`args[0]` is the helper's kind).
///
/// # Errors
/// [`BenchError::Spawn`].
pub(crate) fn peer(exe: &Path, args: &[String]) -> Result<Child, BenchError> {
    Command::new(exe)
        .arg("bench-peer")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|source| BenchError::Spawn {
            exe: exe.to_path_buf(),
            kind: args.first().cloned().unwrap_or_default(),
            source,
        })
}

/// `tool` on `PATH`, if it is there.
pub(crate) fn on_path(tool: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(tool))
        .find(|p| p.is_file())
}

/// The last non-empty line of `text`, for an error.
pub(crate) fn last_line(text: &[u8]) -> String {
    String::from_utf8_lossy(text)
        .lines()
        .rev()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("(nothing)")
        .trim()
        .to_string()
}
