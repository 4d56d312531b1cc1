//! The validated scenario: [`Scenario`], how it is loaded (a file, a text, a table
//! with `--set` settings over it), and `validate`, which hands each section of the
//! file to the module that checks it and assembles their typed parts.

mod cell;
mod check;
mod controller;
mod fleet;
mod memory;
mod output;
mod plant;
mod process;
mod robot;
mod theorem;
mod timing;
mod trajectory;

use std::path::{Path, PathBuf};

use deltacell_control::gains::TheoremConstants;
use deltacell_control::{AnyController, MbIlc, PdIlc, Pid};
use deltacell_model::{Delta, DeltaParams};
use deltacell_sim::PlantConfig;
use deltacell_trajectory::{PickPlacePath, ReferenceTable};

use deltacell_runtime::{ProcessSpec, RuntimeSpec, TimingSpec};

use crate::overlay::{self, Setting};
use crate::raw;

pub use cell::{MAX_IPC_DIR_LEN, MAX_ITERATIONS};
pub use check::ConfigError;
pub use controller::{ControllerGains, ControllerSpec};
pub use fleet::{DEFAULT_LEASE_MS, DEFAULT_SITE, FleetSpec, is_tcp_endpoint};
pub use memory::{Resume, ResumeError};
pub use plant::ModelErrorScope;
pub use process::AuxiliarySpec;
pub use timing::MAX_SETPOINT_LEAD;

use cell::CellPart;
use check::Check;

/// A validated scenario: everything a run of the cell needs, already checked.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file it came from.
    pub file: PathBuf,
    /// The cell's name (`[cell] name`, default the file's stem).
    pub name: String,
    /// `[cell] ipc_dir`: the iceoryx2 root folder of the cell instead of the
    /// per-user default (an absolute path; its group and mode are the operator's).
    pub ipc_dir: Option<PathBuf>,
    /// Control period h (s).
    pub period: f64,
    /// Iterations to run.
    pub iterations: u32,
    /// Seed of every random draw.
    pub seed: u64,
    /// The actual robot, without payload.
    pub robot: DeltaParams,
    /// Share of the model the controllers do not know: M_n = (1 − f)M.
    pub model_error: f64,
    /// Which terms carry it.
    pub model_error_on: ModelErrorScope,
    /// The plant's integration, limits, disturbance and payload.
    pub plant: PlantConfig,
    /// The task-space path.
    pub path: PickPlacePath,
    /// The joint references of one iteration.
    pub references: ReferenceTable,
    /// The controllers, in file order.
    pub controllers: Vec<ControllerSpec>,
    /// The constants of the convergence theorem.
    pub theorem: TheoremConstants,
    /// Iterations whose samples go to `trace.csv` (the last is always added).
    pub trace_iterations: Vec<u32>,
    /// `[output] mcap`: write `run.mcap` (every sample of the run; default true).
    pub mcap: bool,
    /// `[output] record_queue`: items the logger may queue to its `run.mcap`
    /// writer (a full queue makes the logger wait: its lag, not its memory, grows).
    pub record_queue: usize,
    /// `[process.plant]`, `[process.controller]`, `[process.trajectory]`, `[process.logger]`.
    pub processes: [ProcessSpec; 4],
    /// `[auxiliary.<name>]`, sorted by name.
    pub auxiliary: Vec<AuxiliarySpec>,
    /// `[timing]`.
    pub timing: TimingSpec,
    /// `[fleet]`, if the cell reports to a line.
    pub fleet: Option<FleetSpec>,
    /// The `--set` settings applied over the file, in order (empty: the file as
    /// it is). A role started for this scenario is given them too.
    pub settings: Vec<Setting>,
    /// The file's text as it was read, so that an operator's change in a
    /// running cell ([`Scenario::revised`]) applies over what the session
    /// began with, not over a file edited since (`None`: built from a table).
    pub source: Option<std::sync::Arc<str>>,
}

impl Scenario {
    /// Reads and validates `path`.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file, the key and the expected range.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        Self::load_with(path, &[])
    }

    /// Reads `path`, applies `settings` (`--set`) over it and validates the result.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file, the key (or the setting) and the expected
    /// range.
    pub fn load_with(path: &Path, settings: &[Setting]) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.to_path_buf(),
            key: None,
            detail: format!("cannot read: {e}"),
        })?;
        Self::from_toml_str_with(path, &text, settings)
    }

    /// Validates `text` as if read from `path` (which names the cell by default).
    ///
    /// # Errors
    /// [`ConfigError`] naming the file, the key and the expected range.
    pub fn from_toml_str(path: &Path, text: &str) -> Result<Self, ConfigError> {
        Self::from_toml_str_with(path, text, &[])
    }

    /// Validates `text` with `settings` applied over it, as if read from `path`.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file, the key (or the setting) and the expected
    /// range.
    pub fn from_toml_str_with(
        path: &Path,
        text: &str,
        settings: &[Setting],
    ) -> Result<Self, ConfigError> {
        let mut scenario = if settings.is_empty() {
            // The text itself, so that an error can name its line.
            validate(path, parse(path, text)?)?
        } else {
            let doc = text.parse::<toml::Table>().map_err(|e| ConfigError {
                file: path.to_path_buf(),
                key: None,
                detail: format!("not valid TOML: {}", one_line(e.message())),
            })?;
            Self::from_table(path, doc, settings)?
        };
        scenario.source = Some(text.into());
        Ok(scenario)
    }

    /// Validates the config table `doc` (a file read as a table, see
    /// [`crate::read_table`]) with `settings` applied over it, as if read from
    /// `path`: how a tool makes variants of one file without writing TOML.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file and the key, or the setting that is wrong.
    pub fn from_table(
        path: &Path,
        mut doc: toml::Table,
        settings: &[Setting],
    ) -> Result<Self, ConfigError> {
        let fail = |key: Option<String>, detail: String| ConfigError {
            file: path.to_path_buf(),
            key,
            detail,
        };
        let landed = overlay::apply(&mut doc, settings)
            .map_err(|e| fail(None, format!("--set {}: {e}", e.text)))?;
        let blame = |key: &str, message: &str| {
            landed
                .iter()
                .find(|l| l.owns(key, message))
                .map(|l| l.setting.clone())
        };
        let file: raw::File =
            serde_path_to_error::deserialize(toml::Value::Table(doc)).map_err(|e| {
                let key = e.path().to_string();
                let message = one_line(e.inner().message());
                let detail = match blame(&key, &message) {
                    Some(s) => format!("--set {s}: {message}"),
                    None => format!("`{key}`: {message}"),
                };
                fail(Some(key), detail)
            })?;
        let mut scenario = validate(path, file).map_err(|mut e| {
            if let Some(s) = e.key.as_deref().and_then(|k| blame(k, &e.detail)) {
                e.detail = format!("--set {s}: {}", e.detail);
            }
            e
        })?;
        scenario.settings = settings.to_vec();
        Ok(scenario)
    }

    /// What the cell's processes run by (the wire, `[timing]`, `[process.<role>]`),
    /// for the runtime, which knows no robot or controller.
    #[must_use]
    pub fn runtime_spec(&self) -> RuntimeSpec {
        RuntimeSpec {
            cell: self.name.clone(),
            ipc_dir: self.ipc_dir.clone(),
            timing: self.timing,
            processes: self.processes.clone(),
        }
    }

    /// The cell's wire: its name, its subscribers' buffer and its place (`[cell]
    /// ipc_dir`, else the user's own), as every process of it derives it.
    #[must_use]
    pub fn cell(&self) -> deltacell_msgs::Cell {
        self.runtime_spec().wire()
    }

    /// The controllers' nominal model of the inertia M_n: the actual robot scaled
    /// by 1 − model error.
    #[must_use]
    pub fn nominal_robot(&self) -> Delta {
        Delta::new(self.robot.scaled(1.0 - self.model_error))
    }

    /// The controllers' nominal model of C and G: the nominal robot, or the actual
    /// one where the model error sits on M only.
    #[must_use]
    pub fn nominal_gravity_robot(&self) -> Delta {
        match self.model_error_on {
            ModelErrorScope::Mcg => self.nominal_robot(),
            ModelErrorScope::M => Delta::new(self.robot),
        }
    }

    /// The theorem's constants α, K_M, K_c1, K_c2, K_g, K_G, V_m and l_d estimated
    /// from the nominal model along the configured path, with the largest payload
    /// of the schedule on the actual robot (`gains --derive`).
    ///
    /// # Errors
    /// A [`deltacell_model::KinematicsError`] if the model cannot be evaluated on
    /// or next to the path.
    pub fn derive_theorem_constants(
        &self,
    ) -> Result<TheoremConstants, deltacell_model::KinematicsError> {
        let nominal = self.nominal_robot();
        let mut actual = Delta::new(self.robot);
        let max_payload = (1..=self.iterations)
            .map(|k| self.plant.payload_at(k))
            .fold(0.0, f64::max);
        actual.set_payload(max_payload);
        deltacell_control::gains::derive_constants(&deltacell_control::gains::DeriveInputs {
            nominal: &nominal,
            actual: &actual,
            references: &self.references,
            disturbance_amplitude: self.plant.disturbance.amplitude,
            gamma_margin: self.theorem.gamma_margin,
        })
    }

    /// A fresh instance of `spec`, sized for this scenario's iterations.
    #[must_use]
    pub fn build_controller(&self, spec: &ControllerSpec) -> AnyController {
        let n = self.references.len();
        let gravity = spec.gravity.then(|| self.nominal_gravity_robot());
        match spec.gains {
            ControllerGains::MbIlc(g) => {
                AnyController::MbIlc(MbIlc::new(g, self.nominal_robot(), n))
            }
            ControllerGains::Pid(g) => {
                let pid = Pid::new(g, self.period);
                AnyController::Pid(match gravity {
                    Some(robot) => pid.with_gravity(robot),
                    None => pid,
                })
            }
            ControllerGains::PdIlc(g) => {
                let pdilc = PdIlc::new(g, n);
                AnyController::PdIlc(match gravity {
                    Some(robot) => pdilc.with_gravity(robot),
                    None => pdilc,
                })
            }
        }
    }

    /// The iterations traced in this run: the configured ones that run, and the last.
    #[must_use]
    pub fn traced_iterations(&self) -> Vec<u32> {
        self.traced_for(self.iterations)
    }

    /// The iterations traced in a run of `iterations`: the configured ones that
    /// run, and the last.
    #[must_use]
    pub fn traced_for(&self, iterations: u32) -> Vec<u32> {
        let mut t: Vec<u32> = self
            .trace_iterations
            .iter()
            .copied()
            .filter(|k| *k <= iterations)
            .chain(std::iter::once(iterations))
            .collect();
        t.sort_unstable();
        t.dedup();
        t
    }
}

fn parse(path: &Path, text: &str) -> Result<raw::File, ConfigError> {
    let fail = |key: Option<String>, detail: String| ConfigError {
        file: path.to_path_buf(),
        key,
        detail,
    };
    let line_of = |span: Option<std::ops::Range<usize>>| {
        span.map(|s| text[..s.start.min(text.len())].lines().count().max(1))
    };
    let de = toml::Deserializer::parse(text).map_err(|e| {
        let line = line_of(e.span()).map_or(String::new(), |l| format!("line {l}: "));
        fail(
            None,
            format!("{line}not valid TOML: {}", one_line(e.message())),
        )
    })?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let key = e.path().to_string();
        let inner = e.inner();
        let line = line_of(inner.span()).map_or(String::new(), |l| format!("line {l}: "));
        fail(
            Some(key.clone()),
            format!("{line}`{key}`: {}", one_line(inner.message())),
        )
    })
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Checks every section of the file, in file order, and builds the scenario;
/// the first value out of range is the error, naming its key.
fn validate(path: &Path, f: raw::File) -> Result<Scenario, ConfigError> {
    let c = Check { file: path };
    let CellPart {
        name,
        ipc_dir,
        period,
    } = cell::cell(&c, path, &f.cell)?;
    let (robot, torque_limit, command_limit) = robot::robot(&c, &f.robot)?;
    let (model_error, model_error_on) = plant::model_error(&c, &f.model_error)?;
    let disturbance = plant::disturbance(&c, &f.disturbance, period)?;
    let payload = plant::payload(&c, &f.payload)?;
    let (path_spec, references) = trajectory::trajectory(&c, &f.trajectory, robot, period)?;
    let controllers = controller::controllers(&c, &f.controller)?;
    let theorem = theorem::theorem(&c, &f.theorem)?;
    output::output(&c, &f.output)?;
    let processes = process::processes(&c, &f.process, period * 1e6)?;
    let auxiliary = process::auxiliaries(&c, &f.auxiliary)?;
    let timing = timing::timing(&c, &f.timing, period)?;
    let fleet = f
        .fleet
        .as_ref()
        .map(|fl| fleet::fleet(&c, path, fl))
        .transpose()?;

    Ok(Scenario {
        fleet,
        processes,
        auxiliary,
        timing,
        file: path.to_path_buf(),
        name,
        ipc_dir,
        period,
        iterations: f.cell.iterations,
        seed: f.cell.seed,
        robot,
        model_error,
        model_error_on,
        plant: PlantConfig {
            period,
            substeps: f.cell.substeps,
            torque_limit,
            command_limit,
            disturbance,
            payload,
            seed: f.cell.seed,
        },
        path: path_spec,
        references,
        controllers,
        theorem,
        trace_iterations: f.output.trace_iterations,
        mcap: f.output.mcap,
        record_queue: f.output.record_queue,
        settings: Vec::new(),
        source: None,
    })
}
