//! `[[controller]] memory`: what a learning controller's memory file must have
//! been learned on in this scenario (its identity), and the file loaded and
//! checked against it, with the iteration a run from it starts at.

use std::path::Path;

use deltacell_control::memory_file::{self, hash_values};
use deltacell_control::{MemoryError, MemoryIdentity, StoredMemory};
use deltacell_trajectory::Transit;

use super::{ControllerSpec, Scenario};

/// Why a controller's run cannot start from its memory file (one line).
#[derive(Debug, thiserror::Error)]
pub enum ResumeError {
    /// The file is unreadable, malformed or learned on something else.
    #[error("controller {controller}: memory {cause}")]
    Memory {
        /// The controller's name.
        controller: String,
        /// What is wrong with the file.
        cause: MemoryError,
    },
    /// The file is at `cell.iterations` already.
    #[error(
        "controller {controller}: memory {} is at iteration {at} already and cell.iterations = {iterations}: nothing left to run (raise cell.iterations, or delete the file to start from zero)",
        file.display()
    )]
    NothingLeft {
        /// The controller's name.
        controller: String,
        /// The memory file.
        file: std::path::PathBuf,
        /// The iteration it ends at.
        at: u32,
        /// `cell.iterations`.
        iterations: u32,
    },
}

/// Where a controller's run starts: from zero, or from its memory file.
#[derive(Debug, Clone)]
pub struct Resume {
    /// The memory loaded, if the file existed.
    pub stored: Option<StoredMemory>,
    /// The first iteration to run: 1, or the file's k + 1.
    pub first: u32,
}

impl Scenario {
    /// What `spec`'s memory is learned on here: its kind, the period, the
    /// samples, the path's parameters and a hash of the joint references.
    #[must_use]
    pub fn memory_identity(&self, spec: &ControllerSpec) -> MemoryIdentity {
        let p = &self.path;
        let mut path = Vec::with_capacity(10);
        for (key, v) in [("trajectory.start_m", p.start), ("trajectory.end_m", p.end)] {
            for (j, x) in v.iter().enumerate() {
                path.push((format!("{key}[{j}]"), *x));
            }
        }
        path.push(("trajectory.transit_height_m".into(), p.transit_height));
        path.push(("trajectory.out_duration_s".into(), p.out_duration));
        path.push(("trajectory.back_duration_s".into(), p.back_duration));
        let transit = match p.transit {
            Transit::Halves => 0.0,
            Transit::Bump => 1.0,
            Transit::Sequential => 2.0,
        };
        path.push((
            "trajectory.transit (0 halves, 1 bump, 2 sequential)".into(),
            transit,
        ));
        let references = hash_values(
            self.references
                .as_slice()
                .iter()
                .flat_map(|r| [r.q, r.qd, r.qdd])
                .flat_map(|v| [v.x, v.y, v.z]),
        );
        MemoryIdentity {
            kind: spec.kind().to_string(),
            period: self.period,
            samples: self.references.len() as u64,
            path,
            references,
        }
    }

    /// `spec`'s memory file loaded and checked: where its run starts. Without a
    /// `memory` key, or without the file (a first run), at iteration 1.
    ///
    /// # Errors
    /// One line: the file unreadable, malformed, learned on something else, or
    /// already at the last iteration (`cell.iterations`).
    pub fn resume(&self, spec: &ControllerSpec) -> Result<Resume, ResumeError> {
        let Some(path) = &spec.memory else {
            return Ok(Resume {
                stored: None,
                first: 1,
            });
        };
        let stored = memory_file::load(path, &self.memory_identity(spec)).map_err(|cause| {
            ResumeError::Memory {
                controller: spec.name.clone(),
                cause,
            }
        })?;
        let first = stored.as_ref().map_or(1, |s| s.k.saturating_add(1));
        if first > self.iterations {
            return Err(ResumeError::NothingLeft {
                controller: spec.name.clone(),
                file: Path::new(path).to_path_buf(),
                at: first - 1,
                iterations: self.iterations,
            });
        }
        Ok(Resume { stored, first })
    }
}
