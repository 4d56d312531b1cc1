//! What may change in a running cell (`deltacell set`): the keys an operator
//! changes between iterations, and the scenario of a revision (the session's
//! config with the operator's settings over it).
//!
//! Only keys that a cell can take at an iteration boundary without a restart:
//! a controller's gains, μ, boundary layer and robust term, the simulated
//! plant's disturbance and payload, and the traced iterations. The period, the
//! path, the robot, the processes and the wire are fixed for a session: their
//! change is a new run.

use deltacell_control::gains;
use thiserror::Error;

use crate::raw;
use crate::scenario::{ControllerGains, Scenario};
use crate::{ConfigError, Setting};

/// The keys `deltacell set` takes, as the docs and a refusal list them.
pub const LIVE_KEYS: &str = "controller.<name>.{kp,kd,ki,lambda,gamma,zeta,mu,robust,sat_width,learn_from}, \
disturbance.{amplitude_nm,frequency_hz}, payload (or payload.<i>.<key>), output.trace_iterations";

/// The keys of a `[[controller]]` fixed for a session: what the law is built
/// of, not its gains (every other key some kind takes may change).
const FIXED_CONTROLLER_KEYS: [&str; 3] = ["memory", "gain_unit", "gravity"];

/// Whether `key` is one of a `[[controller]]`'s keys that may change.
fn live_controller_key(key: &str) -> bool {
    !FIXED_CONTROLLER_KEYS.contains(&key)
        && raw::Kind::ALL.iter().any(|k| k.accepted().contains(&key))
}

/// Whether `key` may change in a running cell; the refusal says which may.
///
/// # Errors
/// [`LiveError::Fixed`] for any other key.
pub fn live_key(key: &str) -> Result<(), LiveError> {
    let parts: Vec<&str> = key.split('.').collect();
    let live = match parts.as_slice() {
        ["controller", _, k] => live_controller_key(k),
        ["disturbance", "amplitude_nm" | "frequency_hz"] | ["output", "trace_iterations"] => true,
        ["payload", ..] => true,
        _ => false,
    };
    if live {
        Ok(())
    } else {
        Err(LiveError::Fixed(key.to_string()))
    }
}

/// A change a running cell cannot take.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LiveError {
    /// A key fixed for the session.
    #[error(
        "`{0}` cannot change in a running cell: expected one of {LIVE_KEYS} (stop the cell and --set it)"
    )]
    Fixed(String),
    /// A model-based ILC gain that breaks the convergence theorem.
    #[error(
        "controller {controller}: these gains break {failed} of the convergence theorem, which the gains in force meet (`deltacell gains --set …` shows it; --unchecked sets them all the same)"
    )]
    Theorem {
        /// The controller's name.
        controller: String,
        /// The conditions that fail, as the paper numbers them: "(12), (14)".
        failed: String,
    },
}

/// A run's revision of the operator's settings that a role cannot take.
#[derive(Debug, Error)]
pub enum RevisionError {
    /// Its `Parameters` never came (a supervisor of another build).
    #[error("operator's revision {0} was not received before its run")]
    NotReceived(u32),
    /// The wire failed receiving it.
    #[error("operator's revision {revision}: {source}")]
    Wire {
        /// The revision.
        revision: u32,
        /// The wire's error.
        source: deltacell_runtime::RoleError,
    },
    /// Its settings do not validate here (a role of another config).
    #[error("operator's revision {revision}: {source}")]
    Invalid {
        /// The revision.
        revision: u32,
        /// What is wrong.
        source: ConfigError,
    },
}

impl Scenario {
    /// This scenario with the operator's `settings` (one `KEY=VALUE` a line)
    /// over its own `--set` ones, validated as the file is; the cell's name
    /// (which a role's `--cell` may have set) is kept.
    ///
    /// # Errors
    /// [`ConfigError`]: a setting that does not parse or is out of range.
    pub fn revised(&self, settings: &str) -> Result<Scenario, ConfigError> {
        let mut all = self.settings.clone();
        for line in settings.lines().filter(|l| !l.trim().is_empty()) {
            all.push(line.parse::<Setting>().map_err(|e| ConfigError {
                file: self.file.clone(),
                key: None,
                detail: format!("--set {}: {e}", e.text),
            })?);
        }
        let mut revised = match &self.source {
            Some(text) => Scenario::from_toml_str_with(&self.file, text, &all)?,
            None => Scenario::load_with(&self.file, &all)?,
        };
        revised.name.clone_from(&self.name);
        Ok(revised)
    }

    /// The model-based ILC controllers whose gains `revised` changes, checked
    /// against (10) and (12)–(15) with `revised`'s theorem constants: a change
    /// that breaks a condition the gains in force meet is refused. (One the
    /// gains in force already fail, as the paper's own μ fails (15), is
    /// `deltacell gains`' finding, not the change's.)
    ///
    /// # Errors
    /// [`LiveError::Theorem`] naming the first controller whose new gains break
    /// a condition, and the conditions they break.
    pub fn check_gain_change(&self, revised: &Scenario) -> Result<(), LiveError> {
        for (old, new) in self.controllers.iter().zip(&revised.controllers) {
            if old.gains == new.gains {
                continue;
            }
            if let (ControllerGains::MbIlc(before), ControllerGains::MbIlc(after)) =
                (old.gains, new.gains)
            {
                let held = gains::check(&before, &self.theorem);
                let report = gains::check(&after, &revised.theorem);
                let failed: Vec<String> = report
                    .conditions
                    .iter()
                    .zip(&held.conditions)
                    .filter(|(c, was)| !c.holds && was.holds)
                    .map(|(c, _)| format!("({})", c.id))
                    .collect();
                if !failed.is_empty() {
                    return Err(LiveError::Theorem {
                        controller: new.name.clone(),
                        failed: failed.join(", "),
                    });
                }
            }
        }
        Ok(())
    }
}

impl Scenario {
    /// The scenario a run of the cell runs by: this one, or at an operator's
    /// revision ([`deltacell_msgs::Control::revision`]) this one with that
    /// revision's settings over it. Read once at the run's start.
    ///
    /// # Errors
    /// The revision's settings never came, or do not validate (the supervisor
    /// validated them first: a role of another build or config).
    pub fn for_run(
        &self,
        ctx: &mut deltacell_runtime::context::RoleContext,
        start: &deltacell_msgs::Control,
    ) -> Result<std::borrow::Cow<'_, Scenario>, RevisionError> {
        let revision = start.revision;
        if revision == 0 {
            return Ok(std::borrow::Cow::Borrowed(self));
        }
        let settings = ctx
            .settings_of(revision)
            .map_err(|source| RevisionError::Wire { revision, source })?
            .ok_or(RevisionError::NotReceived(revision))?;
        self.revised(&settings)
            .map(std::borrow::Cow::Owned)
            .map_err(|source| RevisionError::Invalid { revision, source })
    }

    /// What holds the robot at the path's start during `deltacell hold`: the
    /// paper's PID gains with the nominal gravity G_n(q) (a law every cell
    /// has, whatever its controllers; it learns nothing).
    #[must_use]
    pub fn hold_controller(&self) -> deltacell_control::AnyController {
        deltacell_control::AnyController::Pid(
            deltacell_control::Pid::new(deltacell_control::PidGains::paper(), self.period)
                .with_gravity(self.nominal_gravity_robot()),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_refusal_names_every_live_controller_key() {
        let mut keys: Vec<&str> = raw::Kind::ALL
            .iter()
            .flat_map(|k| k.accepted().iter().copied())
            .filter(|k| live_controller_key(k))
            .collect();
        keys.sort_unstable();
        keys.dedup();
        let listed = LIVE_KEYS
            .split_once('{')
            .and_then(|(_, r)| r.split_once('}'))
            .map(|(l, _)| l)
            .unwrap();
        let mut listed: Vec<&str> = listed.split(',').collect();
        listed.sort_unstable();
        assert_eq!(keys, listed);
    }

    #[test]
    fn only_the_keys_a_running_cell_takes_are_live() {
        for k in [
            "controller.mbilc.kp",
            "controller.*.mu",
            "controller.pid.ki",
            "disturbance.amplitude_nm",
            "payload.0.mass_kg",
            "output.trace_iterations",
        ] {
            assert_eq!(live_key(k), Ok(()), "{k}");
        }
        for k in [
            "cell.period_s",
            "controller.mbilc.kind",
            "controller.mbilc.memory",
            "trajectory.leg_duration_s",
            "disturbance.draw",
            "process.plant.cpu",
        ] {
            let e = live_key(k).unwrap_err().to_string();
            assert!(e.starts_with(&format!("`{k}` cannot change")), "{e}");
            assert!(!e.contains('\n'), "{e}");
        }
    }
}
