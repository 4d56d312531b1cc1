//! A run folder read back for replay: its `summary.json` (the config and the
//! `--set` settings the run used) and its `run.mcap` (every cycle's state,
//! setpoint and command), split by controller run. A file a killed logger left
//! is recovered first (a copy of it, so the folder is not written to), and a
//! file written by another version's format is refused.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use deltacell_config::Setting;
use deltacell_record::payload::{CommandMsg, SetpointMsg, StateMsg};
use deltacell_record::read::Recording;
use deltacell_record::{FILE_NAME, ITERATION_MARK, topic_name};
use deltacell_trajectory::Reference;

use crate::ReplayError;

/// The format this replay reads: the one the writer of this deltacell version
/// writes (its `deltacell` metadata record's `deltacell_version`).
pub const FORMAT_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The last 8 bytes of a complete MCAP file (and its first 8).
const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// One recorded cycle of a controller run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cycle {
    /// The run's cycle number.
    pub cycle: u64,
    /// The iteration (1-based).
    pub iteration: u32,
    /// The sample within the iteration.
    pub sample: u32,
    /// The plant skipped the cycle (an overrun): not measured.
    pub skipped: bool,
    /// Measured joint angles (rad).
    pub q: [f64; 3],
    /// Measured joint velocities (rad/s).
    pub qd: [f64; 3],
    /// The trajectory's setpoint for the cycle, if recorded.
    pub reference: Option<Reference>,
    /// The controller's recorded command (N·m), if recorded.
    pub command: Option<[f64; 3]>,
}

/// The cycles of one controller run, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedRun {
    /// The run's number in the session.
    pub run: u32,
    /// Its `[[controller]]`'s name.
    pub controller: String,
    /// Every recorded state of the run, by cycle, with its setpoint and command.
    pub cycles: Vec<Cycle>,
}

/// A run folder, read back.
#[derive(Debug, Clone)]
pub struct RunRecording {
    /// The `run.mcap` read.
    pub file: PathBuf,
    /// How it was recovered, if a lost logger left it incomplete.
    pub recovered: Option<String>,
    /// The config file as the run named it.
    pub config: String,
    /// The config as the run read it (attached to `run.mcap`), if attached.
    pub config_text: Option<String>,
    /// The run's `--set` settings, in order.
    pub settings: Vec<Setting>,
    /// The operator's changes to the running cell (`summary.json`'s `changes`),
    /// in order.
    pub changes: Vec<deltacell_run_folder::Change>,
    /// The controller runs, in session order.
    pub runs: Vec<RecordedRun>,
}

fn bad(what: impl std::fmt::Display) -> ReplayError {
    ReplayError(what.to_string())
}

impl RunRecording {
    /// Reads the run folder `dir`.
    ///
    /// # Errors
    /// No such folder, no `summary.json` or `run.mcap`, a file that is not
    /// MCAP or is of another format, a payload that does not decode.
    pub fn open(dir: &Path) -> Result<Self, ReplayError> {
        if !dir.is_dir() {
            return Err(bad(format!("{}: no such run folder", dir.display())));
        }
        let file = dir.join(FILE_NAME);
        if !file.is_file() {
            return Err(bad(format!(
                "{}: no {FILE_NAME} (a run with [output] mcap = false records none)",
                dir.display()
            )));
        }
        let summary = deltacell_run_folder::read_summary(dir).map_err(bad)?;
        let settings = summary
            .settings
            .iter()
            .map(|s| s.parse::<Setting>())
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| bad(format!("{}: summary.json: {e}", dir.display())))?;
        let (recording, recovered) = read_or_recover(&file)?;
        let named = |e: String| bad(format!("{}: {e}", file.display()));
        let cell = check_format(&recording).map_err(named)?;
        let runs = split_runs(&recording, &cell).map_err(named)?;
        let config_text = recording
            .attachments
            .iter()
            .find(|a| a.media_type == "application/toml")
            .and_then(|a| String::from_utf8(a.data.clone()).ok());
        Ok(Self {
            file,
            recovered,
            config: summary.config,
            config_text,
            settings,
            changes: summary.changes,
            runs,
        })
    }
}

/// The file read; one whose writer was lost is recovered in a copy, and how.
fn read_or_recover(file: &Path) -> Result<(Recording, Option<String>), ReplayError> {
    let named = |e: std::io::Error| bad(format!("{}: {e}", file.display()));
    let bytes = std::fs::read(file).map_err(named)?;
    if bytes.len() >= 16 && bytes.starts_with(MAGIC) && bytes.ends_with(MAGIC) {
        return Ok((Recording::from_bytes(&bytes).map_err(named)?, None));
    }
    let scratch = tempfile::tempdir().map_err(named)?;
    let copy = scratch.path().join(FILE_NAME);
    std::fs::write(&copy, &bytes).map_err(named)?;
    let done = deltacell_record::recover(&copy)
        .map_err(|e| bad(format!("{}: cannot recover: {e}", file.display())))?;
    let recording = Recording::open(&copy).map_err(named)?;
    let how = format!(
        "{} was recovered (its logger was lost): {} complete iteration(s) kept, {} bytes of an unfinished tail cut",
        file.display(),
        done.iterations.len(),
        done.cut_bytes
    );
    Ok((recording, Some(how)))
}

/// The file's session record says this format; returns the cell's name.
fn check_format(recording: &Recording) -> Result<String, String> {
    let Some(session) = recording.metadata_named("deltacell").first().copied() else {
        return Err("no `deltacell` metadata record: not a deltacell run.mcap".into());
    };
    let version = session.get("deltacell_version").map_or("", String::as_str);
    if version != FORMAT_VERSION {
        return Err(format!(
            "format of deltacell {version:?}, this replay reads deltacell {FORMAT_VERSION}'s only"
        ));
    }
    session
        .get("cell")
        .cloned()
        .ok_or_else(|| "its `deltacell` metadata names no cell".into())
}

/// The controller of each run: from the runs' descriptions and the iteration
/// marks (a recovered file may have only the latter for its last run).
fn run_controllers(recording: &Recording) -> BTreeMap<u32, String> {
    let mut names = BTreeMap::new();
    for name in ["deltacell.run", ITERATION_MARK] {
        for m in recording.metadata_named(name) {
            if let (Some(run), Some(c)) = (
                m.get("run").and_then(|r| r.parse().ok()),
                m.get("controller"),
            ) {
                names.entry(run).or_insert_with(|| c.clone());
            }
        }
    }
    names
}

/// The cycle topics' messages, decoded and joined by (run, cycle).
fn split_runs(recording: &Recording, cell: &str) -> Result<Vec<RecordedRun>, String> {
    let topic = |t: &str| recording.topic(&topic_name(cell, t));
    let decode_err = |t: &str, i: usize, e: std::io::Error| format!("{t} message {i}: {e}");
    let mut setpoints: BTreeMap<(u32, u64), Reference> = BTreeMap::new();
    for (i, m) in topic("trajectory/setpoint").iter().enumerate() {
        let s: SetpointMsg = m.decode().map_err(|e| decode_err("setpoint", i, e))?;
        setpoints.insert((s.run, s.cycle), reference(&s));
    }
    let mut commands: BTreeMap<(u32, u64), [f64; 3]> = BTreeMap::new();
    for (i, m) in topic("controller/command").iter().enumerate() {
        let c: CommandMsg = m.decode().map_err(|e| decode_err("command", i, e))?;
        commands.insert((c.run, c.cycle), c.tau);
    }
    let names = run_controllers(recording);
    let mut runs: BTreeMap<u32, RecordedRun> = BTreeMap::new();
    for (i, m) in topic("plant/state").iter().enumerate() {
        let s: StateMsg = m.decode().map_err(|e| decode_err("state", i, e))?;
        let run = match runs.entry(s.run) {
            std::collections::btree_map::Entry::Occupied(o) => o.into_mut(),
            std::collections::btree_map::Entry::Vacant(v) => {
                let Some(controller) = names.get(&s.run) else {
                    return Err(format!(
                        "run {} has states but no controller named in the file",
                        s.run
                    ));
                };
                v.insert(RecordedRun {
                    run: s.run,
                    controller: controller.clone(),
                    cycles: Vec::new(),
                })
            }
        };
        run.cycles.push(Cycle {
            cycle: s.cycle,
            iteration: s.iteration,
            sample: s.sample,
            skipped: s.skipped != 0,
            q: s.q,
            qd: s.qd,
            reference: setpoints.get(&(s.run, s.cycle)).copied(),
            command: commands.get(&(s.run, s.cycle)).copied(),
        });
    }
    let mut runs: Vec<RecordedRun> = runs.into_values().collect();
    for r in &mut runs {
        r.cycles.sort_by_key(|c| c.cycle);
    }
    Ok(runs)
}

/// A recorded setpoint as the controller role hands it to the law.
fn reference(s: &SetpointMsg) -> Reference {
    Reference {
        t: s.t,
        q: s.q.into(),
        qd: s.qd.into(),
        qdd: s.qdd.into(),
        x: s.x.into(),
    }
}
