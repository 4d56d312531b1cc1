//! The file as written: every section optional, every key with its default.

use std::collections::BTreeMap;
use std::fmt;

use nalgebra::Vector3;
use serde::Deserialize;
use serde::de::{self, Deserializer, SeqAccess, Visitor};

use crate::KeepAwake;

/// `[cell]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Cell {
    pub name: Option<String>,
    pub ipc_dir: Option<String>,
    pub period_s: f64,
    pub substeps: u32,
    pub iterations: u32,
    pub seed: u64,
}

impl Default for Cell {
    fn default() -> Self {
        let p = deltacell_sim::PlantConfig::default();
        Self {
            name: None,
            ipc_dir: None,
            period_s: p.period,
            substeps: p.substeps,
            iterations: 90,
            seed: p.seed,
        }
    }
}

/// `[robot]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Robot {
    pub upper_arm_m: f64,
    pub forearm_m: f64,
    pub radius_offset_m: f64,
    pub upper_arm_mass_kg: f64,
    pub forearm_mass_kg: f64,
    pub elbow_mass_kg: f64,
    pub platform_mass_kg: f64,
    pub actuator_inertia_kgm2: f64,
    pub torque_limit_nm: f64,
    pub command_limit_nm: f64,
}

impl Default for Robot {
    fn default() -> Self {
        let p = deltacell_model::DeltaParams::default();
        Self {
            upper_arm_m: p.geometry.upper_arm,
            forearm_m: p.geometry.forearm,
            radius_offset_m: p.geometry.radius_offset,
            upper_arm_mass_kg: p.masses.upper_arm,
            forearm_mass_kg: p.masses.forearm,
            elbow_mass_kg: p.masses.elbow,
            platform_mass_kg: p.masses.platform,
            actuator_inertia_kgm2: p.masses.actuator_inertia,
            torque_limit_nm: deltacell_sim::PlantConfig::default().torque_limit,
            command_limit_nm: deltacell_sim::PlantConfig::default().command_limit,
        }
    }
}

/// `[model_error]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct ModelError {
    pub fraction: f64,
    pub on: ModelErrorOn,
}

impl Default for ModelError {
    fn default() -> Self {
        Self {
            fraction: 0.1,
            on: ModelErrorOn::Mcg,
        }
    }
}

/// `[model_error] on`: which terms of the nominal model carry the error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum ModelErrorOn {
    Mcg,
    M,
}

/// `[disturbance]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Disturbance {
    pub amplitude_nm: f64,
    pub frequency_hz: f64,
    pub draw: DrawKind,
}

impl Default for Disturbance {
    fn default() -> Self {
        let d = deltacell_sim::PlantConfig::default().disturbance;
        Self {
            amplitude_nm: d.amplitude,
            frequency_hz: d.frequency,
            draw: DrawKind::Iteration,
        }
    }
}

/// `[disturbance] draw`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum DrawKind {
    Iteration,
    Sample,
}

/// `[[payload]]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Payload {
    pub from_iteration: u32,
    pub to_iteration: u32,
    pub mass_kg: f64,
}

/// `[trajectory]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Trajectory {
    pub start_m: [f64; 3],
    pub end_m: [f64; 3],
    pub transit_height_m: f64,
    pub leg_duration_s: f64,
    pub out_duration_s: Option<f64>,
    pub back_duration_s: Option<f64>,
    pub transit: TransitKind,
    pub max_condition: f64,
}

impl Default for Trajectory {
    fn default() -> Self {
        let p = deltacell_trajectory::PickPlacePath::paper();
        Self {
            start_m: p.start.into(),
            end_m: p.end.into(),
            transit_height_m: p.transit_height,
            leg_duration_s: p.out_duration,
            out_duration_s: None,
            back_duration_s: None,
            transit: TransitKind::Halves,
            max_condition: 100.0,
        }
    }
}

/// `[trajectory] transit`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum TransitKind {
    Halves,
    Bump,
    Sequential,
}

/// `[[controller]] gain_unit` of a baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum GainUnit {
    Rad,
    Deg,
}

/// `[[controller]] learn_from` of a PD-ILC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum LearnFromKind {
    Previous,
    Current,
}

/// The controller kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Kind {
    Mbilc,
    Pid,
    Pdilc,
}

impl Kind {
    /// The kind by its name in the file.
    pub(crate) fn from_name(name: &str) -> Option<Self> {
        match name {
            "mbilc" => Some(Self::Mbilc),
            "pid" => Some(Self::Pid),
            "pdilc" => Some(Self::Pdilc),
            _ => None,
        }
    }

    /// Its name in the file.
    /// Every kind.
    pub(crate) const ALL: [Kind; 3] = [Self::Mbilc, Self::Pid, Self::Pdilc];

    pub(crate) fn name(self) -> &'static str {
        match self {
            Self::Mbilc => "mbilc",
            Self::Pid => "pid",
            Self::Pdilc => "pdilc",
        }
    }

    /// The keys of a `[[controller]]` of this kind besides `name` and `kind`.
    pub(crate) fn accepted(self) -> &'static [&'static str] {
        match self {
            Self::Mbilc => &[
                "kp",
                "kd",
                "lambda",
                "gamma",
                "zeta",
                "mu",
                "robust",
                "sat_width",
                "memory",
            ],
            Self::Pid => &["kp", "kd", "ki", "gain_unit", "gravity"],
            Self::Pdilc => &[
                "kp",
                "kd",
                "lambda",
                "gamma",
                "gain_unit",
                "gravity",
                "learn_from",
                "memory",
            ],
        }
    }
}

/// The robust term's switching function.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum RobustKind {
    Sat,
    Sign,
}

/// `[[controller]]`: every gain optional here; which ones a kind accepts is
/// checked in validation, so the message can name the kind.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Controller {
    pub name: String,
    pub kind: Kind,
    pub kp: Option<Diag>,
    pub kd: Option<Diag>,
    pub ki: Option<Diag>,
    pub lambda: Option<Diag>,
    pub gamma: Option<Diag>,
    pub zeta: Option<f64>,
    pub mu: Option<f64>,
    pub robust: Option<RobustKind>,
    pub sat_width: Option<f64>,
    pub gain_unit: Option<GainUnit>,
    pub gravity: Option<bool>,
    pub learn_from: Option<LearnFromKind>,
    pub memory: Option<String>,
}

/// `[theorem]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Theorem {
    pub k_c1: f64,
    pub k_c2: f64,
    pub k_g: f64,
    pub k_big_g: f64,
    pub v_m: f64,
    pub alpha: f64,
    pub k_m: f64,
    pub l_d: f64,
    pub gamma_margin: f64,
}

impl Default for Theorem {
    fn default() -> Self {
        let c = deltacell_control::gains::TheoremConstants::paper();
        Self {
            k_c1: c.k_c1,
            k_c2: c.k_c2,
            k_g: c.k_g,
            k_big_g: c.k_big_g,
            v_m: c.v_m,
            alpha: c.alpha,
            k_m: c.k_m,
            l_d: c.l_d,
            gamma_margin: c.gamma_margin,
        }
    }
}

/// `[output]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Output {
    pub trace_iterations: Vec<u32>,
    /// Write `run.mcap` (every sample of every topic).
    pub mcap: bool,
    /// Items the logger may queue to its `run.mcap` writer thread.
    pub record_queue: usize,
}

impl Default for Output {
    fn default() -> Self {
        Self {
            trace_iterations: vec![1, 10, 30, 50],
            mcap: true,
            record_queue: 65536,
        }
    }
}

/// `[fleet]`
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Fleet {
    pub site: Option<String>,
    pub connect: Vec<String>,
    pub listen: Vec<String>,
    pub control: Vec<String>,
    pub lease_ms: Option<f64>,
    pub remote_stop: bool,
    pub remote_operate: bool,
    pub users_file: Option<String>,
    pub user: Option<String>,
    pub password_file: Option<String>,
}

/// How a waiting role waits for its next sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum WaitKind {
    Spin,
    Event,
    SpinThenEvent,
    TimeTriggered,
}

/// `[process.<role>]`
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Process {
    pub command: Option<Vec<String>>,
    pub cpu: Option<i64>,
    pub priority: Option<i64>,
    pub mlockall: bool,
    pub wait: WaitKind,
    pub spin_budget_us: f64,
    pub spin_margin_us: Option<f64>,
    #[serde(deserialize_with = "keep_awake")]
    pub keep_awake: KeepAwake,
}

impl Default for Process {
    fn default() -> Self {
        Self {
            command: None,
            cpu: None,
            priority: None,
            mlockall: false,
            wait: WaitKind::Event,
            spin_budget_us: 0.0,
            spin_margin_us: None,
            keep_awake: KeepAwake::Off,
        }
    }
}

/// `[process]`
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Processes {
    pub plant: Process,
    pub controller: Process,
    pub trajectory: Process,
    pub logger: Process,
}

/// `[auxiliary.<name>]`: a process the cell needs that is not a role.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct Auxiliary {
    pub command: Vec<String>,
}

/// `[timing]`
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct Timing {
    pub mode: ModeKind,
    pub command_deadline_us: Option<f64>,
    pub hold_cycles: u32,
    pub heartbeat_ms: f64,
    /// Replaced by `progress_timeout_ms`: kept only to say so.
    pub heartbeat_timeout_ms: Option<f64>,
    pub progress_timeout_ms: f64,
    pub progress_timeout_realtime_ms: f64,
    pub on_logger_lag: LoggerLagKind,
    pub ready_timeout_s: f64,
    pub logger_buffer: usize,
    pub setpoint_lead: u32,
    pub spin_margin_us: Option<f64>,
    pub watchdog_ms: f64,
    pub on_overrun: OverrunKind,
    pub overrun_limit_ms: f64,
}

/// `[timing] on_logger_lag`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum LoggerLagKind {
    Continue,
    SafeStop,
}

/// `[timing] on_overrun`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum OverrunKind {
    Skip,
    SafeStop,
}

impl Default for Timing {
    fn default() -> Self {
        Self {
            mode: ModeKind::Lockstep,
            command_deadline_us: None,
            hold_cycles: 3,
            heartbeat_ms: 10.0,
            heartbeat_timeout_ms: None,
            progress_timeout_ms: 2000.0,
            progress_timeout_realtime_ms: 500.0,
            on_logger_lag: LoggerLagKind::Continue,
            ready_timeout_s: 10.0,
            logger_buffer: 16384,
            setpoint_lead: 1,
            spin_margin_us: None,
            watchdog_ms: 100.0,
            on_overrun: OverrunKind::Skip,
            overrun_limit_ms: 10.0,
        }
    }
}

/// `[timing] mode`
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum ModeKind {
    Lockstep,
    Realtime,
}

/// The whole file.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub(crate) struct File {
    pub process: Processes,
    /// By name (so in name order).
    pub auxiliary: BTreeMap<String, Auxiliary>,
    pub timing: Timing,
    pub cell: Cell,
    pub robot: Robot,
    pub model_error: ModelError,
    pub disturbance: Disturbance,
    pub payload: Vec<Payload>,
    pub trajectory: Trajectory,
    pub controller: Vec<Controller>,
    pub theorem: Theorem,
    pub output: Output,
    pub fleet: Option<Fleet>,
}

/// `keep_awake = true | false | "auto"` (the type is the runtime's).
fn keep_awake<'de, D: Deserializer<'de>>(d: D) -> Result<KeepAwake, D::Error> {
    struct V;
    impl Visitor<'_> for V {
        type Value = KeepAwake;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("true, false or \"auto\"")
        }
        fn visit_bool<E: de::Error>(self, v: bool) -> Result<KeepAwake, E> {
            Ok(if v { KeepAwake::On } else { KeepAwake::Off })
        }
        fn visit_str<E: de::Error>(self, v: &str) -> Result<KeepAwake, E> {
            match v {
                "auto" => Ok(KeepAwake::Auto),
                _ => Err(de::Error::invalid_value(de::Unexpected::Str(v), &self)),
            }
        }
    }
    d.deserialize_any(V)
}

/// A diagonal gain matrix: one number for all joints, or one per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Diag(pub Vector3<f64>);

impl<'de> Deserialize<'de> for Diag {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Diag;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number, or an array of 3 numbers (one per joint)")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Diag, E> {
                Ok(Diag(Vector3::repeat(v)))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Diag, E> {
                Ok(Diag(Vector3::repeat(v as f64)))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Diag, E> {
                Ok(Diag(Vector3::repeat(v as f64)))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Diag, A::Error> {
                let mut out = Vector3::zeros();
                for j in 0..3 {
                    out[j] = seq
                        .next_element::<f64>()?
                        .ok_or_else(|| de::Error::invalid_length(j, &self))?;
                }
                if seq.next_element::<f64>()?.is_some() {
                    return Err(de::Error::invalid_length(4, &self));
                }
                Ok(Diag(out))
            }
        }
        d.deserialize_any(V)
    }
}
