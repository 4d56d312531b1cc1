//! The trials of a campaign as drawn from its seed: each trial's mode,
//! controller, fault, role and moment, and the choices (fixed or random) they are
//! drawn from. Kept apart so that the plan can be tested without running anything.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use serde::Serialize;

/// The roles a fault may hit.
pub const ROLES: [&str; 4] = ["plant", "controller", "trajectory", "logger"];

/// The mode of the trials: one of them, or drawn per trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeChoice {
    /// Every trial in lockstep.
    Lockstep,
    /// Every trial in realtime.
    Realtime,
    /// Drawn per trial (a stall is always realtime).
    Random,
}

/// The fault of the trials: one kind, or drawn per trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultChoice {
    /// Always SIGKILL.
    Kill,
    /// Always SIGSTOP (a hang).
    Stop,
    /// Always the plant's 30 ms stall (realtime only).
    Stall,
    /// Drawn per trial: kill or stop, or in realtime also the stall.
    Random,
}

/// A trial's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// `--mode lockstep`.
    Lockstep,
    /// `--mode realtime`.
    Realtime,
}

impl Mode {
    pub(super) fn name(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

/// A trial's fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Fault {
    /// SIGKILL of the role: exit 1 naming it (`<role> (pid N) was killed by signal 9`).
    Kill,
    /// SIGSTOP of the role, never continued: exit 1 naming it (hung, or blamed by
    /// the plant's safe stop in realtime).
    Stop,
    /// The plant stopped for 30 ms, then continued (realtime): timing only, the run
    /// completes, exit 0, overruns counted.
    Stall,
}

impl Fault {
    pub(super) fn name(self) -> &'static str {
        match self {
            Self::Kill => "kill",
            Self::Stop => "stop",
            Self::Stall => "stall",
        }
    }
}

/// One trial as drawn from the campaign's seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Draw {
    /// 1-based.
    pub trial: u32,
    /// Its mode.
    pub mode: Mode,
    /// Its controller (a `[[controller]] name` of the config).
    pub controller: String,
    /// Its fault.
    pub fault: Fault,
    /// The role the fault hits.
    pub role: &'static str,
    /// When, as a share of the injection window (after the first iteration is on disk).
    pub delay_fraction: f64,
}

/// The trials of a campaign: drawn from `seed` (ChaCha8), five draws per trial
/// whatever is fixed, so that fixing one choice does not reshuffle the others.
#[must_use]
pub fn plan(
    trials: u32,
    seed: u64,
    mode: ModeChoice,
    fault: FaultChoice,
    controllers: &[String],
    controller: Option<&str>,
    role: Option<&'static str>,
) -> Vec<Draw> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (1..=trials)
        .map(|trial| {
            let [m, c, f, r, d] = [(); 5].map(|()| rng.next_u64());
            let mode = match (mode, fault) {
                (ModeChoice::Lockstep, _) => Mode::Lockstep,
                (ModeChoice::Realtime, _) | (ModeChoice::Random, FaultChoice::Stall) => {
                    Mode::Realtime
                }
                (ModeChoice::Random, _) if m % 2 == 0 => Mode::Lockstep,
                (ModeChoice::Random, _) => Mode::Realtime,
            };
            let fault = match fault {
                FaultChoice::Kill => Fault::Kill,
                FaultChoice::Stop => Fault::Stop,
                FaultChoice::Stall => Fault::Stall,
                FaultChoice::Random => {
                    let kinds: &[Fault] = match mode {
                        Mode::Lockstep => &[Fault::Kill, Fault::Stop],
                        Mode::Realtime => &[Fault::Kill, Fault::Stop, Fault::Stall],
                    };
                    kinds[(f % kinds.len() as u64) as usize]
                }
            };
            let role = match (fault, role) {
                (Fault::Stall, _) => "plant",
                (_, Some(r)) => r,
                (_, None) => ROLES[(r % ROLES.len() as u64) as usize],
            };
            Draw {
                trial,
                mode,
                controller: controller.map_or_else(
                    || controllers[(c % controllers.len() as u64) as usize].clone(),
                    str::to_string,
                ),
                fault,
                role,
                delay_fraction: (d >> 11) as f64 / (1u64 << 53) as f64,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        ["mbilc", "pid", "pdilc"].map(str::to_string).to_vec()
    }

    #[test]
    fn the_plan_is_the_seeds_and_mixes_modes_faults_and_roles() {
        let random = |seed| {
            plan(
                40,
                seed,
                ModeChoice::Random,
                FaultChoice::Random,
                &names(),
                None,
                None,
            )
        };
        let a = random(1);
        assert_eq!(a, random(1));
        assert_ne!(a, random(2));
        for d in &a {
            assert!((0.0..1.0).contains(&d.delay_fraction));
            if d.fault == Fault::Stall {
                assert_eq!((d.mode, d.role), (Mode::Realtime, "plant"));
            }
        }
        for m in [Mode::Lockstep, Mode::Realtime] {
            assert!(a.iter().any(|d| d.mode == m));
        }
        for f in [Fault::Kill, Fault::Stop, Fault::Stall] {
            assert!(a.iter().any(|d| d.fault == f));
        }
        for r in ROLES {
            assert!(a.iter().any(|d| d.role == r && d.fault != Fault::Stall));
        }
    }

    #[test]
    fn fixed_choices_are_kept() {
        let p = plan(
            10,
            3,
            ModeChoice::Random,
            FaultChoice::Stall,
            &names(),
            Some("pid"),
            None,
        );
        assert!(p.iter().all(|d| d.mode == Mode::Realtime
            && d.fault == Fault::Stall
            && d.controller == "pid"
            && d.role == "plant"));
        let p = plan(
            10,
            3,
            ModeChoice::Lockstep,
            FaultChoice::Random,
            &names(),
            None,
            Some("logger"),
        );
        assert!(
            p.iter()
                .all(|d| d.mode == Mode::Lockstep && d.fault != Fault::Stall && d.role == "logger")
        );
    }

    /// The seed of `tests/chaos.rs`: its six trials cover both modes and every
    /// kind of fault.
    #[test]
    fn the_integration_tests_seed_covers_every_kind() {
        let p = plan(
            6,
            5,
            ModeChoice::Random,
            FaultChoice::Random,
            &names(),
            None,
            None,
        );
        for d in &p {
            eprintln!("{d:?}");
        }
        for m in [Mode::Lockstep, Mode::Realtime] {
            assert!(p.iter().any(|d| d.mode == m), "{m:?}");
        }
        for f in [Fault::Kill, Fault::Stop, Fault::Stall] {
            assert!(p.iter().any(|d| d.fault == f), "{f:?}");
        }
    }
}
