//! A knob: a config key the fit may turn, over a range or a set of choices.

use std::fmt;
use std::str::FromStr;

use deltacell_config::Setting;
use serde::Serialize;
use thiserror::Error;

/// What values a knob takes.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Domain {
    /// A number in `[lo, hi]`, on the grid lo + n·step if a step is given (a
    /// duration must be whole control periods).
    Range {
        /// Lowest.
        lo: f64,
        /// Highest.
        hi: f64,
        /// The grid's step, if any.
        step: Option<f64>,
    },
    /// One of these values (TOML, as `--set` reads them).
    Choice(Vec<String>),
}

/// A config key and the values the search may give it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Knob {
    /// A dotted key, as `--set` takes it.
    pub key: String,
    /// Its values.
    pub domain: Domain,
}

/// A `--knob` that cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("--knob {text}: {why}")]
pub struct KnobError {
    /// The argument.
    pub text: String,
    /// What is wrong.
    pub why: String,
}

impl FromStr for Knob {
    type Err = KnobError;

    /// `KEY=LO..HI` or `KEY=LO..HI/STEP` (a range) or `KEY=A|B|C` (choices).
    fn from_str(text: &str) -> Result<Self, KnobError> {
        let fail = |why: &str| KnobError {
            text: text.to_string(),
            why: why.to_string(),
        };
        let (key, values) = text
            .split_once('=')
            .ok_or_else(|| fail("expected KEY=LO..HI, KEY=LO..HI/STEP or KEY=A|B|C"))?;
        let key = key.trim().to_string();
        if key.is_empty() {
            return Err(fail("expected a dotted key of the config before '='"));
        }
        let domain = if let Some((lo, rest)) = values.split_once("..") {
            let num = |s: &str| s.trim().parse::<f64>().ok().filter(|v| v.is_finite());
            let (hi, step) = match rest.split_once('/') {
                Some((hi, step)) => match num(step) {
                    Some(s) if s > 0.0 => (hi, Some(s)),
                    _ => return Err(fail("expected a finite STEP > 0 after '/'")),
                },
                None => (rest, None),
            };
            match (num(lo), num(hi)) {
                (Some(lo), Some(hi)) if lo < hi => Domain::Range { lo, hi, step },
                _ => return Err(fail("expected LO..HI with finite numbers LO < HI")),
            }
        } else {
            let choices: Vec<String> = values.split('|').map(|c| c.trim().to_string()).collect();
            if choices.len() < 2 || choices.iter().any(String::is_empty) {
                return Err(fail("expected at least two choices A|B"));
            }
            Domain::Choice(choices)
        };
        Ok(Self { key, domain })
    }
}

impl fmt::Display for Knob {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.domain {
            Domain::Range { lo, hi, step: None } => write!(f, "{}={lo}..{hi}", self.key),
            Domain::Range {
                lo,
                hi,
                step: Some(s),
            } => write!(f, "{}={lo}..{hi}/{s}", self.key),
            Domain::Choice(c) => write!(f, "{}={}", self.key, c.join("|")),
        }
    }
}

/// One knob's value at a point of the search.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Value {
    /// A number of a range.
    Number(f64),
    /// A choice.
    Choice(String),
}

impl fmt::Display for Value {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            // Four significant digits: what a config a user reads should say.
            Self::Number(v) => write!(f, "{}", round4(*v)),
            Self::Choice(c) => f.write_str(c),
        }
    }
}

/// `v` to 4 significant digits.
#[must_use]
pub fn round4(v: f64) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(3 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

impl Domain {
    /// `v` in this range: clamped into it, and onto its grid.
    #[must_use]
    pub fn snap(&self, v: f64) -> f64 {
        match *self {
            Self::Range { lo, hi, step } => {
                let v = v.clamp(lo, hi);
                match step {
                    // Rounded to 1e-9 so that 0.3 + 4·0.01 prints as 0.34.
                    Some(s) => ((lo + ((v - lo) / s).round() * s).min(hi) * 1e9).round() / 1e9,
                    None => v,
                }
            }
            Self::Choice(_) => v,
        }
    }
}

impl Knob {
    /// The setting that gives this knob `value`.
    #[must_use]
    pub fn setting(&self, value: &Value) -> Setting {
        let text = format!("{}={value}", self.key);
        text.parse()
            .unwrap_or_else(|_| Setting::new(&self.key, toml::Value::String(value.to_string())))
    }
}

/// The knobs `deltacell fit` turns when none is named: every reading of a gap
/// in the paper that moves the Case 1 numbers (docs/reproduction.md, "The
/// readings").
#[must_use]
pub fn shipped() -> Vec<Knob> {
    [
        "trajectory.out_duration_s=0.3..1.5/0.01",
        "trajectory.back_duration_s=0.3..1.5/0.01",
        "robot.actuator_inertia_kgm2=0..0.3",
        "controller.*.gain_unit=rad|deg",
        "controller.*.gravity=false|true",
        "controller.*.learn_from=previous|current",
        "trajectory.transit=halves|bump|sequential",
        "disturbance.draw=iteration|sample",
        "model_error.on=mcg|m",
    ]
    .iter()
    .map(|k| k.parse().expect("shipped knobs parse"))
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn knobs_parse_as_ranges_or_choices_and_print_back() {
        for k in shipped() {
            assert_eq!(k.to_string().parse::<Knob>().unwrap(), k);
        }
        let k: Knob = "robot.actuator_inertia_kgm2=0..0.3".parse().unwrap();
        assert_eq!(
            k.domain,
            Domain::Range {
                lo: 0.0,
                hi: 0.3,
                step: None
            }
        );
        let d: Knob = "trajectory.leg_duration_s=0.3..1.5/0.01".parse().unwrap();
        assert_eq!(d.domain.snap(0.3449), 0.34);
        assert_eq!(d.domain.snap(9.0), 1.5);
        assert_eq!(d.domain.snap(0.0), 0.3);
        assert_eq!(
            k.setting(&Value::Number(0.123_456)).to_string(),
            "robot.actuator_inertia_kgm2=0.1235"
        );
        for bad in [
            "x", "a=1..0", "a=1..x", "a=only", "=1..2", "a=b|", "a=0..1/0", "a=0..1/x",
        ] {
            assert!(bad.parse::<Knob>().is_err(), "{bad}");
        }
    }
}
