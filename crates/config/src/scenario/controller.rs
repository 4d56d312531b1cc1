//! `[[controller]]`: each controller's name, kind and gains (per radian, with the
//! paper's defaults), at least one and each name once.

use deltacell_control::{LearnFrom, MbIlcGains, PdIlcGains, PidGains, Robust};
use nalgebra::Vector3;

use crate::raw::{self, Diag, GainUnit, Kind, RobustKind};

use super::check::{Check, ConfigError, is_plain_name};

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
    /// `memory = "FILE"` of a learning controller: where its learned
    /// feed-forward is kept across runs (relative to the working folder).
    pub memory: Option<std::path::PathBuf>,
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

/// Largest gain accepted (anything larger is a typo, not a tuning).
const MAX_GAIN: f64 = 1e9;

/// `[[controller]]`: at least one, names unique.
pub(super) fn controllers(
    c: &Check<'_>,
    all: &[raw::Controller],
) -> Result<Vec<ControllerSpec>, ConfigError> {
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
        if let Some(m) = &spec.memory
            && controllers.iter().any(|s| s.memory.as_ref() == Some(m))
        {
            return Err(c.fail(
                &format!("controller[{n}].memory"),
                format!(
                    "{} is another controller's memory file: expected one file per controller",
                    m.display()
                ),
            ));
        }
        controllers.push(spec);
    }

    Ok(controllers)
}

/// One `[[controller]]`: a plain name, only the keys of its kind, its gains.
fn controller(
    c: &Check<'_>,
    n: usize,
    rc: &raw::Controller,
) -> Result<ControllerSpec, ConfigError> {
    // A baseline's gains as written may be per degree of error (`gain_unit =
    // "deg"`): converted to per radian here, once.
    let per_rad = match rc.gain_unit {
        Some(GainUnit::Deg) => 180.0 / std::f64::consts::PI,
        Some(GainUnit::Rad) | None => 1.0,
    };
    let table = ControllerTable { c, n, per_rad };
    let key = |k: &str| table.key(k);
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
    if rc.memory.is_some() && rc.kind == Kind::Pid {
        return Err(c.fail(
            &key("memory"),
            "a pid learns nothing to keep: expected `memory` only on a learning controller (kind mbilc or pdilc)".into(),
        ));
    }
    let memory = match rc.memory.as_deref() {
        Some("") => {
            return Err(c.fail(
                &key("memory"),
                "empty: expected the path of the controller's memory file".into(),
            ));
        }
        Some(m) => Some(std::path::PathBuf::from(m)),
        None => None,
    };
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
        ("memory", rc.memory.is_some()),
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
    let gain = |k: &str, v: Option<Diag>, default: Vector3<f64>, unit: &str| {
        table.gain(k, v, default, unit)
    };
    let gains = match rc.kind {
        Kind::Mbilc => ControllerGains::MbIlc(mbilc(&table, rc)?),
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
        memory,
    })
}

/// The `n`-th `[[controller]]` table as it is read: its keys are
/// `controller[n].<key>`, its diagonal gains are converted per radian.
struct ControllerTable<'a> {
    c: &'a Check<'a>,
    n: usize,
    per_rad: f64,
}

impl ControllerTable<'_> {
    fn key(&self, k: &str) -> String {
        format!("controller[{}].{k}", self.n)
    }

    /// The diagonal gain `k` (`default` unless given), in range, per radian.
    fn gain(
        &self,
        k: &str,
        v: Option<Diag>,
        default: Vector3<f64>,
        unit: &str,
    ) -> Result<Vector3<f64>, ConfigError> {
        self.c
            .vector(
                &self.key(k),
                v.map_or(default, |d| d.0),
                0.0,
                false,
                MAX_GAIN,
                unit,
            )
            .map(|g| g * self.per_rad)
    }
}

/// `kind = "mbilc"`: the paper's gains where not given, and the robust term.
fn mbilc(table: &ControllerTable<'_>, rc: &raw::Controller) -> Result<MbIlcGains, ConfigError> {
    let c = table.c;
    let d = MbIlcGains::paper();
    let robust = robust(table, rc, d.robust)?;
    Ok(MbIlcGains {
        kp: table.gain("kp", rc.kp, d.kp, "1/s²")?,
        kd: table.gain("kd", rc.kd, d.kd, "1/s")?,
        lambda: table.gain("lambda", rc.lambda, d.lambda, "1/s²")?,
        gamma: table.gain("gamma", rc.gamma, d.gamma, "1/s")?,
        zeta: c.positive(
            &table.key("zeta"),
            rc.zeta.unwrap_or(d.zeta),
            MAX_GAIN,
            "1/s",
        )?,
        mu: c.non_negative(&table.key("mu"), rc.mu.unwrap_or(d.mu), MAX_GAIN, "rad/s²")?,
        robust,
    })
}

/// The MB-ILC's robust term: `sign`, or `sat` (the default) with its width.
fn robust(
    table: &ControllerTable<'_>,
    rc: &raw::Controller,
    default: Robust,
) -> Result<Robust, ConfigError> {
    let c = table.c;
    Ok(match rc.robust.unwrap_or(RobustKind::Sat) {
        RobustKind::Sign => {
            if rc.sat_width.is_some() {
                return Err(c.fail(
                    &table.key("sat_width"),
                    "only used with robust = \"sat\"; expected no sat_width with robust = \"sign\""
                        .into(),
                ));
            }
            Robust::Sign
        }
        RobustKind::Sat => {
            let default_width = match default {
                Robust::Saturation { width } => width,
                Robust::Sign => 0.05,
            };
            Robust::Saturation {
                width: c.positive(
                    &table.key("sat_width"),
                    rc.sat_width.unwrap_or(default_width),
                    MAX_GAIN,
                    "rad/s",
                )?,
            }
        }
    })
}
