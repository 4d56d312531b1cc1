use std::path::{Path, PathBuf};

use deltacell_control::gains::TheoremConstants;
use deltacell_control::{
    AnyController, LearnFrom, MbIlc, MbIlcGains, PdIlc, PdIlcGains, Pid, PidGains, Robust,
};
use deltacell_model::{Delta, DeltaParams, Geometry, Masses};
use deltacell_sim::{Disturbance, Draw, PayloadStep, PlantConfig};
use deltacell_trajectory::{PickPlacePath, ReferenceTable, Transit};
use nalgebra::Vector3;
use thiserror::Error;

use deltacell_runtime::{
    LoggerLagPolicy, OverrunPolicy, ProcessSpec, RuntimeSpec, TimingSpec, WaitStrategy,
};

use crate::overlay::{self, Setting};
use crate::raw::{self, Diag, GainUnit, Kind, RobustKind};

/// Most cycles the trajectory may publish ahead (`[timing] setpoint_lead`).
pub const MAX_SETPOINT_LEAD: u32 = 1000;

/// Most iterations a run may ask for (memory for metrics is reserved up front).
pub const MAX_ITERATIONS: u32 = 100_000;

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

/// The gains of one configured controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ControllerGains {
    /// Model-based ILC.
    MbIlc(MbIlcGains),
    /// PID.
    Pid(PidGains),
    /// PD + PD-type ILC.
    PdIlc(PdIlcGains),
}

/// One `[[controller]]` of the file.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSpec {
    /// Its name, unique in the file.
    pub name: String,
    /// Its gains (and so its kind), per radian whatever `gain_unit` the file used.
    pub gains: ControllerGains,
    /// A baseline that adds the nominal gravity torque G_n(q) (`gravity = true`).
    pub gravity: bool,
}

/// `[model_error] on`: which terms of the controllers' nominal model carry the
/// model error. The paper: "ΔM(q_k) = 0.1 * M(q_k), ΔC(q_k, q̇_k) = 0.1 * C(q_k, q̇_k),
/// ΔG(q_k) = 0.1 * G(q_k)".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ModelErrorScope {
    /// M, C and G (`"mcg"`): the paper's sentence as written.
    #[default]
    Mcg,
    /// M only (`"m"`): the nominal C and G are exact.
    M,
}

impl ControllerSpec {
    /// `mbilc`, `pid` or `pdilc`.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self.gains {
            ControllerGains::MbIlc(_) => "mbilc",
            ControllerGains::Pid(_) => "pid",
            ControllerGains::PdIlc(_) => "pdilc",
        }
    }
}

/// `[auxiliary.<name>]`: a process the cell needs that is not one of its roles (a
/// drive emulator a bridge plant talks to, say). The supervisor starts it before the
/// roles with `--config <file>` appended, watches it for exit (it has no heartbeat:
/// any exit is a fault) and stops it after the roles (SIGTERM, then SIGKILL).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AuxiliarySpec {
    /// Its name (`[a-z0-9_-]+`, not a role's name): how progress notes and faults
    /// name it.
    pub name: String,
    /// The command line, program first (never empty).
    pub command: Vec<String>,
}

/// `[fleet]`: the cell's telemetry to the line's Zenoh network (off unless the
/// section is there or `run --fleet` asks for it).
#[derive(Debug, Clone, PartialEq)]
pub struct FleetSpec {
    /// The line the cell belongs to: its keys are `deltacell/<site>/<cell>/…`.
    pub site: String,
    /// Zenoh endpoints to connect to (the line's router), e.g. `tcp/10.0.0.2:7447`.
    pub connect: Vec<String>,
    /// Zenoh endpoints the cell listens on (a viewer may connect to it directly).
    pub listen: Vec<String>,
    /// Zenoh endpoints of the cell's control session, where `deltacell fleet stop`
    /// connects and authenticates (`remote_stop` only).
    pub control: Vec<String>,
    /// Zenoh link lease (ms): a cell whose link is silent this long is gone.
    pub lease_ms: u64,
    /// `deltacell fleet stop` may stop this cell, over its own authenticated
    /// endpoints (`control`) and only from a user of `users_file`.
    pub remote_stop: bool,
    /// Zenoh user-password dictionary (`user:password` lines) of who may connect
    /// to the cell's control endpoints; required by `remote_stop`.
    pub users_file: Option<PathBuf>,
    /// The user the cell authenticates as to a router that asks (with
    /// `password_file`).
    pub user: Option<String>,
    /// The file holding that user's password (one line).
    pub password_file: Option<PathBuf>,
}

/// `[fleet] lease_ms` unless set: a silent link is gone within a second.
pub const DEFAULT_LEASE_MS: u64 = 1000;

/// The site a fleet without `[fleet] site` reports under.
pub const DEFAULT_SITE: &str = "line";

impl FleetSpec {
    /// A fleet that only connects to `endpoint` (`run --fleet ENDPOINT` without a
    /// `[fleet]` section).
    #[must_use]
    pub fn connecting_to(endpoint: &str) -> Self {
        Self {
            site: DEFAULT_SITE.to_string(),
            connect: vec![endpoint.to_string()],
            listen: Vec::new(),
            control: Vec::new(),
            lease_ms: DEFAULT_LEASE_MS,
            remote_stop: false,
            users_file: None,
            user: None,
            password_file: None,
        }
    }
}

/// Whether `endpoint` reads as a Zenoh TCP endpoint, `tcp/<host>:<port>`
/// (optionally with `#…` or `?…` settings): the one transport deltacell's Zenoh is
/// built with.
#[must_use]
pub fn is_tcp_endpoint(endpoint: &str) -> bool {
    let Some(rest) = endpoint.strip_prefix("tcp/") else {
        return false;
    };
    let addr = rest.split(['#', '?']).next().unwrap_or_default();
    match addr.rsplit_once(':') {
        Some((host, port)) => !host.is_empty() && port.parse::<u16>().is_ok(),
        None => false,
    }
}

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
}

/// Range checks that name the key.
struct Check<'a> {
    file: &'a Path,
}

impl Check<'_> {
    fn fail(&self, key: &str, detail: String) -> ConfigError {
        ConfigError {
            file: self.file.to_path_buf(),
            key: Some(key.to_string()),
            detail: format!("`{key}`: {detail}"),
        }
    }

    /// `lo < v <= hi` (`lo_open`) or `lo <= v <= hi`, finite.
    fn range(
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

    fn positive(&self, key: &str, v: f64, hi: f64, unit: &str) -> Result<f64, ConfigError> {
        self.range(key, v, 0.0, true, hi, unit)
    }

    fn non_negative(&self, key: &str, v: f64, hi: f64, unit: &str) -> Result<f64, ConfigError> {
        self.range(key, v, 0.0, false, hi, unit)
    }

    fn vector(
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

/// Largest gain accepted (anything larger is a typo, not a tuning).
const MAX_GAIN: f64 = 1e9;

/// The cell's roles, in the order of [`Scenario::processes`].
const ROLES: [&str; 4] = ["plant", "controller", "trajectory", "logger"];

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
        if settings.is_empty() {
            // The text itself, so that an error can name its line.
            return validate(path, parse(path, text)?);
        }
        let doc = text.parse::<toml::Table>().map_err(|e| ConfigError {
            file: path.to_path_buf(),
            key: None,
            detail: format!("not valid TOML: {}", one_line(e.message())),
        })?;
        Self::from_table(path, doc, settings)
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
    } = cell(&c, path, &f.cell)?;
    let (robot, torque_limit, command_limit) = robot(&c, &f.robot)?;
    let model_error = c.range(
        "model_error.fraction",
        f.model_error.fraction,
        0.0,
        false,
        0.99,
        "share of the model",
    )?;
    let disturbance = disturbance(&c, &f.disturbance, period)?;
    let payload = payload(&c, &f.payload)?;
    let (path_spec, references) = trajectory(&c, &f.trajectory, robot, period)?;
    let controllers = controllers(&c, &f.controller)?;
    let theorem = theorem(&c, &f.theorem)?;
    output(&c, &f.output)?;
    let processes = [
        (ROLES[0], &f.process.plant),
        (ROLES[1], &f.process.controller),
        (ROLES[2], &f.process.trajectory),
        (ROLES[3], &f.process.logger),
    ]
    .map(|(role, p)| process(&c, role, p, period * 1e6));
    let [plant_p, controller_p, trajectory_p, logger_p] = processes;
    let processes = [plant_p?, controller_p?, trajectory_p?, logger_p?];
    for (i, p) in processes.iter().enumerate() {
        if let Some(j) = (0..i).find(|&j| {
            p.keep_awake.asked() && processes[j].keep_awake.asked() && processes[j].cpu == p.cpu
        }) {
            return Err(c.fail(
                &format!("process.{}.keep_awake", ROLES[i]),
                format!(
                    "cpu {} is already kept awake by process.{}: one busy loop per core",
                    p.cpu.unwrap_or_default(),
                    ROLES[j]
                ),
            ));
        }
    }
    let auxiliary = f
        .auxiliary
        .iter()
        .map(|(name, a)| auxiliary(&c, name, a))
        .collect::<Result<Vec<_>, _>>()?;
    let timing = timing(&c, &f.timing, period)?;
    let fleet = f.fleet.as_ref().map(|fl| fleet(&c, path, fl)).transpose()?;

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
        model_error_on: match f.model_error.on {
            raw::ModelErrorOn::Mcg => ModelErrorScope::Mcg,
            raw::ModelErrorOn::M => ModelErrorScope::M,
        },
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
    })
}

/// What `[cell]` gives the scenario besides its plain values.
struct CellPart {
    name: String,
    ipc_dir: Option<PathBuf>,
    period: f64,
}

/// `[cell]`: the name (from the file's if not given), the place, the period, the
/// substeps and the iterations.
fn cell(c: &Check<'_>, path: &Path, cell: &raw::Cell) -> Result<CellPart, ConfigError> {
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

/// `[robot]`: geometry, masses, the plant's torque limit and the contract's
/// command limit.
fn robot(c: &Check<'_>, r: &raw::Robot) -> Result<(DeltaParams, f64, f64), ConfigError> {
    let robot = DeltaParams {
        geometry: Geometry {
            upper_arm: c.positive("robot.upper_arm_m", r.upper_arm_m, 10.0, "m")?,
            forearm: c.positive("robot.forearm_m", r.forearm_m, 10.0, "m")?,
            radius_offset: c.non_negative("robot.radius_offset_m", r.radius_offset_m, 10.0, "m")?,
        },
        masses: Masses {
            upper_arm: c.non_negative("robot.upper_arm_mass_kg", r.upper_arm_mass_kg, 1e3, "kg")?,
            forearm: c.non_negative("robot.forearm_mass_kg", r.forearm_mass_kg, 1e3, "kg")?,
            elbow: c.non_negative("robot.elbow_mass_kg", r.elbow_mass_kg, 1e3, "kg")?,
            platform: c.non_negative("robot.platform_mass_kg", r.platform_mass_kg, 1e3, "kg")?,
            actuator_inertia: c.non_negative(
                "robot.actuator_inertia_kgm2",
                r.actuator_inertia_kgm2,
                1e3,
                "kg·m²",
            )?,
            payload: 0.0,
        },
    };
    if Delta::new(robot).arm_inertia() <= 0.0 {
        return Err(c.fail(
            "robot.actuator_inertia_kgm2",
            "the arms have no inertia (I_m and all arm masses are 0): expected I_m > 0 or an arm mass > 0".into(),
        ));
    }
    let torque_limit = c.positive("robot.torque_limit_nm", r.torque_limit_nm, 1e6, "N·m")?;
    let command_limit = c.range(
        "robot.command_limit_nm",
        r.command_limit_nm,
        torque_limit,
        false,
        1e9,
        "N·m, at least robot.torque_limit_nm",
    )?;
    Ok((robot, torque_limit, command_limit))
}

/// `[disturbance]`: a sinusoid below Nyquist.
fn disturbance(
    c: &Check<'_>,
    d: &raw::Disturbance,
    period: f64,
) -> Result<Disturbance, ConfigError> {
    Ok(Disturbance {
        amplitude: c.non_negative("disturbance.amplitude_nm", d.amplitude_nm, 1e6, "N·m")?,
        frequency: c.non_negative(
            "disturbance.frequency_hz",
            d.frequency_hz,
            0.5 / period,
            "Hz, below Nyquist",
        )?,
        draw: match d.draw {
            raw::DrawKind::Iteration => Draw::PerIteration,
            raw::DrawKind::Sample => Draw::PerSample,
        },
    })
}

/// `[[payload]]`: payload steps over iterations.
fn payload(c: &Check<'_>, steps: &[raw::Payload]) -> Result<Vec<PayloadStep>, ConfigError> {
    let mut payload = Vec::with_capacity(steps.len());
    for (n, p) in steps.iter().enumerate() {
        let key = |k: &str| format!("payload[{n}].{k}");
        if p.from_iteration < 1 {
            return Err(c.fail(
                &key("from_iteration"),
                format!("{}: expected an iteration ≥ 1", p.from_iteration),
            ));
        }
        if p.to_iteration < p.from_iteration {
            return Err(c.fail(
                &key("to_iteration"),
                format!(
                    "{}: expected an iteration ≥ from_iteration = {}",
                    p.to_iteration, p.from_iteration
                ),
            ));
        }
        payload.push(PayloadStep {
            from_iteration: p.from_iteration,
            to_iteration: p.to_iteration,
            mass: c.non_negative(&key("mass_kg"), p.mass_kg, 1e3, "kg")?,
        });
    }

    Ok(payload)
}

/// `[trajectory]`: the pick-and-place path, sampled into the joint references
/// (every sample inside the workspace, cond(J) bounded).
fn trajectory(
    c: &Check<'_>,
    t: &raw::Trajectory,
    robot: DeltaParams,
    period: f64,
) -> Result<(PickPlacePath, ReferenceTable), ConfigError> {
    let start = c.vector(
        "trajectory.start_m",
        Vector3::from(t.start_m),
        -10.0,
        false,
        10.0,
        "m",
    )?;
    let end = c.vector(
        "trajectory.end_m",
        Vector3::from(t.end_m),
        -10.0,
        false,
        10.0,
        "m",
    )?;
    // Each leg's own duration, where given, else the one of both.
    let leg = c.positive("trajectory.leg_duration_s", t.leg_duration_s, 3600.0, "s")?;
    let path_spec = PickPlacePath {
        start,
        end,
        transit_height: c.non_negative(
            "trajectory.transit_height_m",
            t.transit_height_m,
            10.0,
            "m",
        )?,
        out_duration: c.positive(
            "trajectory.out_duration_s",
            t.out_duration_s.unwrap_or(leg),
            3600.0,
            "s",
        )?,
        back_duration: c.positive(
            "trajectory.back_duration_s",
            t.back_duration_s.unwrap_or(leg),
            3600.0,
            "s",
        )?,
        transit: match t.transit {
            raw::TransitKind::Halves => Transit::Halves,
            raw::TransitKind::Bump => Transit::Bump,
            raw::TransitKind::Sequential => Transit::Sequential,
        },
    };
    let max_condition = c.range(
        "trajectory.max_condition",
        t.max_condition,
        1.0,
        false,
        1e6,
        "cond(J)",
    )?;
    let references = ReferenceTable::sample(&Delta::new(robot), &path_spec, period, max_condition)
        .map_err(|e| c.fail("trajectory", format!("{e}; expected a path inside the workspace of [robot], cond(J) ≤ trajectory.max_condition")))?;

    Ok((path_spec, references))
}

/// `[[controller]]`: at least one, names unique.
fn controllers(c: &Check<'_>, all: &[raw::Controller]) -> Result<Vec<ControllerSpec>, ConfigError> {
    if all.is_empty() {
        return Err(c.fail(
            "controller",
            "no controller configured: expected at least one [[controller]] table with `name` and `kind` (mbilc, pid, pdilc)".into(),
        ));
    }
    let mut controllers: Vec<ControllerSpec> = Vec::with_capacity(all.len());
    for (n, rc) in all.iter().enumerate() {
        let spec = controller(c, n, rc)?;
        if controllers.iter().any(|s| s.name == spec.name) {
            return Err(c.fail(
                &format!("controller[{n}].name"),
                format!("{:?} is used twice: expected unique names", spec.name),
            ));
        }
        controllers.push(spec);
    }

    Ok(controllers)
}

/// `[theorem]`: the constants of the convergence conditions.
fn theorem(c: &Check<'_>, th: &raw::Theorem) -> Result<TheoremConstants, ConfigError> {
    let big = 1e9;
    Ok(TheoremConstants {
        k_c1: c.positive("theorem.k_c1", th.k_c1, big, "kg·m²")?,
        k_c2: c.positive("theorem.k_c2", th.k_c2, big, "kg·m²")?,
        k_g: c.positive("theorem.k_g", th.k_g, big, "kg·m²/s²")?,
        k_big_g: c.positive("theorem.k_big_g", th.k_big_g, big, "kg·m²/s²")?,
        v_m: c.positive("theorem.v_m", th.v_m, big, "rad/s")?,
        alpha: c.positive("theorem.alpha", th.alpha, big, "kg·m²")?,
        k_m: c.positive("theorem.k_m", th.k_m, big, "kg·m²/rad")?,
        l_d: c.non_negative("theorem.l_d", th.l_d, big, "N·m")?,
        gamma_margin: c.positive("theorem.gamma_margin", th.gamma_margin, big, "rad/s²")?,
    })
}

/// `[output]`: traced iterations and the record's queue.
fn output(c: &Check<'_>, o: &raw::Output) -> Result<(), ConfigError> {
    for (n, k) in o.trace_iterations.iter().enumerate() {
        if *k < 1 || *k > MAX_ITERATIONS {
            return Err(c.fail(
                &format!("output.trace_iterations[{n}]"),
                format!("{k}: expected an iteration 1 ≤ value ≤ {MAX_ITERATIONS}"),
            ));
        }
    }

    if !(1024..=1 << 24).contains(&o.record_queue) {
        return Err(c.fail(
            "output.record_queue",
            format!(
                "{}: expected an integer 1024 ≤ value ≤ 16777216 (items)",
                o.record_queue
            ),
        ));
    }
    Ok(())
}

/// `[fleet]`: a site and endpoints Zenoh can use; a remote stop only with a user
/// dictionary and an endpoint of the cell's own.
fn fleet(c: &Check<'_>, path: &Path, f: &raw::Fleet) -> Result<FleetSpec, ConfigError> {
    let site = f.site.clone().unwrap_or_else(|| DEFAULT_SITE.to_string());
    if !is_plain_name(&site) || site.len() > 64 {
        return Err(c.fail(
            "fleet.site",
            format!("{site:?}: expected 1 to 64 characters of a-z, A-Z, 0-9, '-', '_' (it is a Zenoh key's part)"),
        ));
    }
    for (key, list) in [
        ("fleet.connect", &f.connect),
        ("fleet.listen", &f.listen),
        ("fleet.control", &f.control),
    ] {
        for (n, e) in list.iter().enumerate() {
            if !is_tcp_endpoint(e) {
                return Err(c.fail(
                    &format!("{key}[{n}]"),
                    format!("{e:?}: expected a Zenoh TCP endpoint, tcp/<host>:<port>"),
                ));
            }
        }
    }
    let lease_ms = c.range(
        "fleet.lease_ms",
        f.lease_ms.unwrap_or(DEFAULT_LEASE_MS as f64),
        100.0,
        false,
        60_000.0,
        "ms",
    )?;
    // Files are read relative to the config's folder, as a user reads them.
    let beside = |p: &str| path.parent().unwrap_or(Path::new(".")).join(p);
    let users_file = f.users_file.as_deref().map(beside);
    let password_file = f.password_file.as_deref().map(beside);
    if f.user.is_some() != password_file.is_some() {
        return Err(c.fail(
            if f.user.is_some() {
                "fleet.password_file"
            } else {
                "fleet.user"
            },
            "fleet.user and fleet.password_file go together: expected both or neither".to_string(),
        ));
    }
    if f.remote_stop {
        if users_file.is_none() {
            return Err(c.fail(
                "fleet.remote_stop",
                "true without fleet.users_file: a remote stop is taken only from a user who authenticates (a `user:password` file)".to_string(),
            ));
        }
        if f.control.is_empty() {
            return Err(c.fail(
                "fleet.remote_stop",
                "true without fleet.control: a remote stop comes to the cell's own control endpoint, where the user authenticates".to_string(),
            ));
        }
    } else if !f.control.is_empty() {
        return Err(c.fail(
            "fleet.control",
            "a control endpoint without fleet.remote_stop = true: expected both or neither"
                .to_string(),
        ));
    }
    for (key, file) in [
        ("fleet.users_file", &users_file),
        ("fleet.password_file", &password_file),
    ] {
        if let Some(file) = file
            && let Err(e) = std::fs::metadata(file)
        {
            return Err(c.fail(key, format!("{}: {e}", file.display())));
        }
    }
    Ok(FleetSpec {
        site,
        connect: f.connect.clone(),
        listen: f.listen.clone(),
        control: f.control.clone(),
        lease_ms: lease_ms.round() as u64,
        remote_stop: f.remote_stop,
        users_file,
        user: f.user.clone(),
        password_file,
    })
}

/// `[timing]`: the mode, deadlines, lateness policies, heartbeat and progress
/// bounds, the logger's buffer.
fn timing(c: &Check<'_>, t: &raw::Timing, period: f64) -> Result<TimingSpec, ConfigError> {
    let us = |key: &str, v: f64, lo: f64, hi: f64| -> Result<u64, ConfigError> {
        Ok((c.range(key, v, lo, false, hi, "µs")? * 1e3) as u64)
    };
    let period_us = period * 1e6;
    let below_period = |key: &str, v: f64| -> Result<u64, ConfigError> {
        if v.is_finite() && v > 0.0 && v < period_us {
            Ok((v * 1e3) as u64)
        } else {
            Err(c.fail(
                key,
                format!(
                    "{v} µs: expected a finite number 0 < value < the period ({period_us} µs, `cell.period_s`)"
                ),
            ))
        }
    };
    if let Some(v) = t.heartbeat_timeout_ms {
        return Err(c.fail(
            "timing.heartbeat_timeout_ms",
            format!(
                "{v}: no longer used: a role is hung when work waits for it and it completes nothing, not when a heartbeat is late; set timing.progress_timeout_ms (lockstep, default 2000) and timing.progress_timeout_realtime_ms (default 500) instead"
            ),
        ));
    }
    let progress_ms = |key: &str, v: f64| -> Result<u64, ConfigError> {
        Ok((c.range(key, v, 0.0, true, 6e5, "ms")? * 1e6) as u64)
    };
    let watchdog_ns = c.range("timing.watchdog_ms", t.watchdog_ms, 0.0, true, 6e4, "ms")? * 1e6;
    if watchdog_ns < period * 1e9 {
        return Err(c.fail(
            "timing.watchdog_ms",
            format!(
                "{} ms: expected at least one period ({} ms, `cell.period_s`)",
                t.watchdog_ms,
                period * 1e3
            ),
        ));
    }
    let overrun_limit_ns = c.range(
        "timing.overrun_limit_ms",
        t.overrun_limit_ms,
        0.0,
        true,
        6e4,
        "ms",
    )? * 1e6;
    let timing = TimingSpec {
        period_ns: (period * 1e9).round() as u64,
        realtime: t.mode == raw::ModeKind::Realtime,
        command_deadline_ns: below_period(
            "timing.command_deadline_us",
            t.command_deadline_us
                .unwrap_or((period_us / 2.0).min(500.0)),
        )?,
        hold_cycles: t.hold_cycles,
        spin_margin_ns: below_period(
            "timing.spin_margin_us",
            t.spin_margin_us.unwrap_or((period_us / 2.0).min(100.0)),
        )?,
        watchdog_ns: watchdog_ns as u64,
        on_overrun: match t.on_overrun {
            raw::OverrunKind::Skip => OverrunPolicy::Skip,
            raw::OverrunKind::SafeStop => OverrunPolicy::SafeStop {
                limit_ns: overrun_limit_ns as u64,
            },
        },
        heartbeat_ns: us("timing.heartbeat_ms", t.heartbeat_ms * 1e3, 1e3, 1e6).map_err(|_| {
            c.fail(
                "timing.heartbeat_ms",
                format!(
                    "{}: expected a finite number 1 ≤ value ≤ 1000 (ms)",
                    t.heartbeat_ms
                ),
            )
        })?,
        progress_timeout_ns: progress_ms("timing.progress_timeout_ms", t.progress_timeout_ms)?,
        progress_timeout_realtime_ns: progress_ms(
            "timing.progress_timeout_realtime_ms",
            t.progress_timeout_realtime_ms,
        )?,
        on_logger_lag: match t.on_logger_lag {
            raw::LoggerLagKind::Continue => LoggerLagPolicy::Continue,
            raw::LoggerLagKind::SafeStop => LoggerLagPolicy::SafeStop,
        },
        ready_timeout_ns: us("timing.ready_timeout_s", t.ready_timeout_s * 1e6, 1e5, 6e8).map_err(
            |_| {
                c.fail(
                    "timing.ready_timeout_s",
                    format!(
                        "{}: expected a finite number 0.1 ≤ value ≤ 600 (s)",
                        t.ready_timeout_s
                    ),
                )
            },
        )?,
        logger_buffer: t.logger_buffer,
        setpoint_lead: t.setpoint_lead,
    };
    if !(1..=MAX_SETPOINT_LEAD).contains(&t.setpoint_lead) {
        return Err(c.fail(
            "timing.setpoint_lead",
            format!(
                "{}: expected an integer 1 ≤ value ≤ {MAX_SETPOINT_LEAD} (cycles)",
                t.setpoint_lead
            ),
        ));
    }
    for (key, ns) in [
        ("timing.progress_timeout_ms", timing.progress_timeout_ns),
        (
            "timing.progress_timeout_realtime_ms",
            timing.progress_timeout_realtime_ns,
        ),
    ] {
        if ns < 10 * timing.heartbeat_ns {
            return Err(c.fail(
                key,
                format!(
                    "{} ms: expected at least ten times timing.heartbeat_ms = {} ms (progress is seen once a heartbeat)",
                    ns as f64 * 1e-6,
                    t.heartbeat_ms
                ),
            ));
        }
    }
    if !(16..=1 << 20).contains(&t.logger_buffer) {
        return Err(c.fail(
            "timing.logger_buffer",
            format!(
                "{}: expected an integer 16 ≤ value ≤ 1048576 (samples)",
                t.logger_buffer
            ),
        ));
    }

    Ok(timing)
}

fn process(
    c: &Check<'_>,
    role: &str,
    p: &raw::Process,
    period_us: f64,
) -> Result<ProcessSpec, ConfigError> {
    let key = |k: &str| format!("process.{role}.{k}");
    if let Some(cmd) = &p.command {
        command(c, &key("command"), cmd)?;
    }
    let cpu = match p.cpu {
        None => None,
        Some(v) if (0..1024).contains(&v) => Some(v as usize),
        Some(v) => {
            return Err(c.fail(
                &key("cpu"),
                format!("{v}: expected a CPU number 0 ≤ value < 1024"),
            ));
        }
    };
    let priority = match p.priority {
        None => None,
        Some(v) if (1..=99).contains(&v) => Some(v as i32),
        Some(v) => {
            return Err(c.fail(
                &key("priority"),
                format!("{v}: expected a SCHED_FIFO priority 1 ≤ value ≤ 99"),
            ));
        }
    };
    let budget = c.range(
        &key("spin_budget_us"),
        p.spin_budget_us,
        0.0,
        false,
        1e6,
        "µs",
    )?;
    let wait = match p.wait {
        raw::WaitKind::Spin => WaitStrategy::Spin,
        raw::WaitKind::Event => WaitStrategy::Event,
        raw::WaitKind::TimeTriggered if matches!(role, "plant" | "controller") => {
            WaitStrategy::TimeTriggered
        }
        raw::WaitKind::TimeTriggered => {
            return Err(c.fail(
                &key("wait"),
                "\"time_triggered\" is for the plant and the controller, whose samples are due on the schedule; expected \"spin\", \"event\" or \"spin_then_event\"".into(),
            ));
        }
        raw::WaitKind::SpinThenEvent => {
            if budget <= 0.0 {
                return Err(c.fail(
                    &key("spin_budget_us"),
                    "expected a budget > 0 µs with wait = \"spin_then_event\"".into(),
                ));
            }
            WaitStrategy::SpinThenEvent {
                budget_ns: (budget * 1e3) as u64,
            }
        }
    };
    let spin_margin_ns = match p.spin_margin_us {
        None => None,
        Some(_) if wait != WaitStrategy::TimeTriggered => {
            return Err(c.fail(
                &key("spin_margin_us"),
                "only with wait = \"time_triggered\"".into(),
            ));
        }
        Some(v) if v.is_finite() && v > 0.0 && v < period_us => Some((v * 1e3) as u64),
        Some(v) => {
            return Err(c.fail(
                &key("spin_margin_us"),
                format!(
                    "{v} µs: expected a finite number 0 < value < the period ({period_us} µs, `cell.period_s`)"
                ),
            ));
        }
    };
    if p.keep_awake.asked() && cpu.is_none() {
        return Err(c.fail(
            &key("keep_awake"),
            "needs `cpu`: the busy loop keeps the core the process is pinned to awake".into(),
        ));
    }
    Ok(ProcessSpec {
        command: p.command.clone(),
        cpu,
        priority,
        mlockall: p.mlockall,
        wait,
        spin_margin_ns,
        keep_awake: p.keep_awake,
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

/// A command line (`[process.<role>] command`, `[auxiliary.<name>] command`): a
/// program, then its arguments.
fn command(c: &Check<'_>, key: &str, cmd: &[String]) -> Result<(), ConfigError> {
    if cmd.first().is_none_or(String::is_empty) {
        return Err(c.fail(key, "empty: expected [\"program\", \"arg\", ...]".into()));
    }
    Ok(())
}

fn auxiliary(c: &Check<'_>, name: &str, a: &raw::Auxiliary) -> Result<AuxiliarySpec, ConfigError> {
    let key = format!("auxiliary.{name}");
    if name.is_empty()
        || !name
            .chars()
            .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '-' || ch == '_')
    {
        return Err(c.fail(
            &key,
            format!("{name:?}: expected a non-empty name of a-z, 0-9, '-', '_'"),
        ));
    }
    if ROLES.contains(&name) {
        return Err(c.fail(
            &key,
            format!(
                "{name:?} is a role of the cell ({}; its command goes in [process.{name}]): expected another name",
                ROLES.join(", ")
            ),
        ));
    }
    command(c, &format!("{key}.command"), &a.command)?;
    Ok(AuxiliarySpec {
        name: name.to_string(),
        command: a.command.clone(),
    })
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

/// Non-empty, of a-z, A-Z, 0-9, '-', '_' only: a name that can be part of a
/// service, a file or a Zenoh key as it is.
fn is_plain_name(s: &str) -> bool {
    !s.is_empty()
        && s.chars()
            .all(|ch| ch.is_ascii_alphanumeric() || ch == '-' || ch == '_')
}

fn controller(
    c: &Check<'_>,
    n: usize,
    rc: &raw::Controller,
) -> Result<ControllerSpec, ConfigError> {
    let key = |k: &str| format!("controller[{n}].{k}");
    if !is_plain_name(&rc.name) {
        return Err(c.fail(
            &key("name"),
            format!(
                "{:?}: expected a non-empty name of a-z, A-Z, 0-9, '-', '_'",
                rc.name
            ),
        ));
    }
    let (kind, accepted) = (rc.kind.name(), rc.kind.accepted());
    let given = [
        ("kp", rc.kp.is_some()),
        ("kd", rc.kd.is_some()),
        ("ki", rc.ki.is_some()),
        ("lambda", rc.lambda.is_some()),
        ("gamma", rc.gamma.is_some()),
        ("zeta", rc.zeta.is_some()),
        ("mu", rc.mu.is_some()),
        ("robust", rc.robust.is_some()),
        ("sat_width", rc.sat_width.is_some()),
        ("gain_unit", rc.gain_unit.is_some()),
        ("gravity", rc.gravity.is_some()),
        ("learn_from", rc.learn_from.is_some()),
    ];
    if let Some((k, _)) = given.iter().find(|(k, set)| *set && !accepted.contains(k)) {
        return Err(c.fail(
            &key(k),
            format!(
                "not a key of kind `{kind}`: expected one of {}",
                accepted.join(", ")
            ),
        ));
    }
    // A baseline's gains as written may be per degree of error (`gain_unit =
    // "deg"`): converted to per radian here, once.
    let per_rad = match rc.gain_unit {
        Some(GainUnit::Deg) => 180.0 / std::f64::consts::PI,
        Some(GainUnit::Rad) | None => 1.0,
    };
    let gain = |k: &str, v: Option<Diag>, default: Vector3<f64>, unit: &str| {
        c.vector(
            &key(k),
            v.map_or(default, |d| d.0),
            0.0,
            false,
            MAX_GAIN,
            unit,
        )
        .map(|g| g * per_rad)
    };
    let gains = match rc.kind {
        Kind::Mbilc => {
            let d = MbIlcGains::paper();
            let robust = match rc.robust.unwrap_or(RobustKind::Sat) {
                RobustKind::Sign => {
                    if rc.sat_width.is_some() {
                        return Err(c.fail(&key("sat_width"), "only used with robust = \"sat\"; expected no sat_width with robust = \"sign\"".into()));
                    }
                    Robust::Sign
                }
                RobustKind::Sat => {
                    let default_width = match d.robust {
                        Robust::Saturation { width } => width,
                        Robust::Sign => 0.05,
                    };
                    Robust::Saturation {
                        width: c.positive(
                            &key("sat_width"),
                            rc.sat_width.unwrap_or(default_width),
                            MAX_GAIN,
                            "rad/s",
                        )?,
                    }
                }
            };
            ControllerGains::MbIlc(MbIlcGains {
                kp: gain("kp", rc.kp, d.kp, "1/s²")?,
                kd: gain("kd", rc.kd, d.kd, "1/s")?,
                lambda: gain("lambda", rc.lambda, d.lambda, "1/s²")?,
                gamma: gain("gamma", rc.gamma, d.gamma, "1/s")?,
                zeta: c.positive(&key("zeta"), rc.zeta.unwrap_or(d.zeta), MAX_GAIN, "1/s")?,
                mu: c.non_negative(&key("mu"), rc.mu.unwrap_or(d.mu), MAX_GAIN, "rad/s²")?,
                robust,
            })
        }
        Kind::Pid => {
            let d = PidGains::paper();
            ControllerGains::Pid(PidGains {
                kp: gain("kp", rc.kp, d.kp, "N·m/rad")?,
                kd: gain("kd", rc.kd, d.kd, "N·m·s/rad")?,
                ki: gain("ki", rc.ki, d.ki, "N·m/(rad·s)")?,
            })
        }
        Kind::Pdilc => {
            let d = PdIlcGains::paper();
            ControllerGains::PdIlc(PdIlcGains {
                kp: gain("kp", rc.kp, d.kp, "N·m/rad")?,
                kd: gain("kd", rc.kd, d.kd, "N·m·s/rad")?,
                lambda: gain("lambda", rc.lambda, d.lambda, "N·m/rad")?,
                gamma: gain("gamma", rc.gamma, d.gamma, "N·m·s/rad")?,
                learn_from: match rc.learn_from {
                    Some(raw::LearnFromKind::Current) => LearnFrom::Current,
                    Some(raw::LearnFromKind::Previous) | None => LearnFrom::Previous,
                },
            })
        }
    };
    Ok(ControllerSpec {
        name: rc.name.clone(),
        gains,
        gravity: rc.gravity.unwrap_or(false),
    })
}
