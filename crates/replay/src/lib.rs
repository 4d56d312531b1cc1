//! `deltacell replay`: the regression test of a controller change against a
//! recorded run. The recorded plant states and setpoints of `run.mcap` are fed,
//! cycle by cycle and in order, through the same [`deltacell_control::Controller`]
//! the controller role runs, built from the run's config (plus any `--set`) as
//! the role builds it; its commands are compared with the recorded ones, f64 bit
//! by bit.
//!
//! - [`recording`]: the run folder read back (summary, `run.mcap`, recovered if
//!   a killed logger left it, its format checked), per controller run.
//! - [`feed`]: the cycles through the controller, as the role calls it.
//! - [`diff`]: the comparison, per controller and iteration, and its report.

pub mod diff;
pub mod feed;
pub mod recording;

use std::path::{Path, PathBuf};

use deltacell_config::{Scenario, Setting};

pub use diff::{ControllerDiff, FirstDiff, IterationDiff, Report};
pub use recording::{Cycle, RecordedRun, RunRecording};

/// Why a replay could not be made: bad input, one line.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ReplayError(pub String);

/// What to replay.
#[derive(Debug, Clone, Default)]
pub struct Request {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Settings over the run's own (`--set`), applied after them.
    pub settings: Vec<Setting>,
    /// Only this `[[controller]]` (`--controller`).
    pub controller: Option<String>,
}

/// Replays the run in `request.run_dir` (see the crate).
///
/// # Errors
/// [`ReplayError`]: no such folder, no or unreadable `run.mcap`, a file of
/// another format, a config that does not load with the settings, an unknown
/// controller.
pub fn replay(request: &Request) -> Result<Report, ReplayError> {
    let recording = RunRecording::open(&request.run_dir)?;
    let scenario = scenario(&recording, &request.settings)?;
    if let Some(name) = &request.controller {
        if !scenario.controllers.iter().any(|c| &c.name == name) {
            let names: Vec<&str> = scenario
                .controllers
                .iter()
                .map(|c| c.name.as_str())
                .collect();
            return Err(ReplayError(format!(
                "--controller {name:?}: the config has no such controller (it has {})",
                names.join(", ")
            )));
        }
        if !recording.runs.iter().any(|r| &r.controller == name) {
            return Err(ReplayError(format!(
                "--controller {name:?}: {} holds no run of it",
                recording.file.display()
            )));
        }
    }
    let mut controllers = Vec::new();
    // An operator's changes (`deltacell set`, `switch`, `hold`, `resume`) cut a
    // controller's run in several: a run that begins where a change took effect
    // runs under that change's settings and carries on the law its controller
    // had in this cell, as the role does.
    let mut changes = recording.changes.iter().peekable();
    let mut in_force = scenario.clone();
    let mut laws: std::collections::BTreeMap<String, deltacell_control::AnyController> =
        std::collections::BTreeMap::new();
    for run in &recording.runs {
        let first = run.cycles.first().map_or(1, |c| c.iteration);
        let mut continues = false;
        while let Some(c) =
            changes.next_if(|c| c.controller == run.controller && c.from_iteration == first)
        {
            continues = true;
            in_force = scenario.revised(&c.settings.join("\n")).map_err(|e| {
                ReplayError(format!(
                    "the change {:?} of revision {}: {e}",
                    c.change, c.revision
                ))
            })?;
        }
        let Some(spec) = in_force
            .controllers
            .iter()
            .find(|c| c.name == run.controller)
        else {
            return Err(ReplayError(format!(
                "run {} of controller {:?}: the config has no such controller",
                run.run, run.controller
            )));
        };
        let mut law = in_force.build_controller(spec);
        if continues && let Some(old) = laws.get_mut(&run.controller) {
            law.carry_learning(old);
        }
        let (law, diff) = feed::replay_run(law, run);
        laws.insert(run.controller.clone(), law);
        if request
            .controller
            .as_ref()
            .is_some_and(|n| *n != run.controller)
        {
            continue;
        }
        controllers.push(diff);
    }
    Ok(Report {
        recovered: recording.recovered.clone(),
        settings: request.settings.iter().map(ToString::to_string).collect(),
        controllers,
    })
}

/// The run's scenario: its config (the copy attached to `run.mcap`, else the
/// file `summary.json` names) with the run's settings, then `extra`.
fn scenario(recording: &RunRecording, extra: &[Setting]) -> Result<Scenario, ReplayError> {
    let mut settings = recording.settings.clone();
    settings.extend_from_slice(extra);
    let path = Path::new(&recording.config);
    let loaded = match &recording.config_text {
        Some(text) => Scenario::from_toml_str_with(path, text, &settings),
        None => Scenario::load_with(path, &settings),
    };
    loaded.map_err(|e| ReplayError(e.to_string()))
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use deltacell_config::Scenario;
    use deltacell_control::{Controller, JointState};

    use crate::feed::replay_run;
    use crate::recording::{Cycle, RecordedRun};

    const CASE1: &str = include_str!("../../../configs/case1.toml");
    const ITERATIONS: u32 = 3;

    fn scenario() -> Scenario {
        Scenario::from_toml_str(Path::new("case1.toml"), CASE1).unwrap()
    }

    /// A made-up run of `controller`: the plant a little off the reference,
    /// every 7th sample of iteration 2 skipped, commands from the law itself.
    fn recorded(scenario: &Scenario, controller: &str) -> RecordedRun {
        let spec = scenario
            .controllers
            .iter()
            .find(|c| c.name == controller)
            .unwrap();
        let mut law = scenario.build_controller(spec);
        let n = scenario.references.len();
        let mut cycles = Vec::new();
        for k in 1..=ITERATIONS {
            law.begin_iteration(k);
            for (i, r) in scenario.references.as_slice().iter().enumerate() {
                let off = 1e-3 * f64::from(k) * (i as f64 * 0.01).sin();
                let q = [r.q.x + off, r.q.y - off, r.q.z + 0.5 * off];
                let qd = [r.qd.x, r.qd.y + off, r.qd.z];
                let skipped = k == 2 && i % 7 == 3;
                let command = if skipped {
                    law.skip(i);
                    None
                } else {
                    let j = JointState {
                        q: q.into(),
                        qd: qd.into(),
                    };
                    let t = law.step(i, &j, r).unwrap();
                    Some([t.x, t.y, t.z])
                };
                cycles.push(Cycle {
                    cycle: u64::from(k - 1) * n as u64 + i as u64,
                    iteration: k,
                    sample: i as u32,
                    skipped,
                    q,
                    qd,
                    reference: Some(*r),
                    command,
                });
            }
        }
        RecordedRun {
            run: 0,
            controller: controller.into(),
            cycles,
        }
    }

    fn replay(scenario: &Scenario, run: &RecordedRun) -> crate::ControllerDiff {
        let spec = scenario
            .controllers
            .iter()
            .find(|c| c.name == run.controller)
            .unwrap();
        replay_run(scenario.build_controller(spec), run).1
    }

    #[test]
    fn the_same_law_on_the_same_input_is_identical_to_the_bit() {
        let s = scenario();
        for name in ["mbilc", "pid", "pdilc"] {
            let run = recorded(&s, name);
            let d = replay(&s, &run);
            assert!(d.identical(), "{name}: {d:?}");
            let n = s.references.len() as u64;
            assert_eq!(d.iterations.len(), ITERATIONS as usize);
            assert_eq!(d.not_stepped, (0..n).filter(|i| i % 7 == 3).count() as u64);
            assert_eq!(d.cycles() + d.not_stepped, u64::from(ITERATIONS) * n);
            assert!(
                d.iterations
                    .iter()
                    .all(|it| it.rms_nm == 0.0 && it.first.is_none())
            );
            let report = crate::Report {
                recovered: None,
                settings: vec![],
                controllers: vec![d],
            };
            assert!(
                report.text().starts_with("replay: identical to the bit: "),
                "{}",
                report.text()
            );
            assert_eq!(report.text().lines().count(), 1);
            assert_eq!(report.to_json()["identical"], true);
        }
    }

    #[test]
    fn one_ulp_of_one_recorded_torque_is_found_at_its_cycle_and_joint() {
        let s = scenario();
        let mut run = recorded(&s, "mbilc");
        let n = s.references.len();
        let at = 2 * n + 17;
        let c = run.cycles[at].command.as_mut().unwrap();
        c[1] = f64::from_bits(c[1].to_bits() + 1);
        let d = replay(&s, &run);
        assert!(!d.identical());
        assert_eq!(d.differing(), 1);
        let it = &d.iterations[2];
        assert_eq!((it.k, it.differing), (3, 1));
        let f = it.first.unwrap();
        assert_eq!(
            (f.iteration, f.cycle, f.sample, f.joint),
            (3, at as u64, 17, 1)
        );
        assert_eq!(f.recorded.to_bits(), f.replayed.to_bits() + 1);
        assert!(
            it.rms_nm > 0.0 && it.max_nm > 0.0 && it.max_nm < 1e-12,
            "{it:?}"
        );
        assert!(d.iterations[..2].iter().all(|it| it.differing == 0));
        let report = crate::Report {
            recovered: None,
            settings: vec![],
            controllers: vec![d],
        };
        let text = report.text();
        assert!(text.starts_with("replay: differs: 1 of "), "{text}");
        assert!(
            text.contains(&format!(
                "first: mbilc iteration 3 sample 17 (cycle {at}) joint 1"
            )),
            "{text}"
        );
        assert_eq!(
            report.to_json()["controllers"][0]["iterations"][2]["first"]["joint"],
            1
        );
    }

    #[test]
    fn another_gain_changes_every_iteration_after_the_first_command() {
        let s = scenario();
        let run = recorded(&s, "mbilc");
        let kp: deltacell_config::Setting = "controller.mbilc.kp=601".parse().unwrap();
        let changed = Scenario::from_toml_str_with(Path::new("case1.toml"), CASE1, &[kp]).unwrap();
        let d = replay(&changed, &run);
        assert!(!d.identical());
        assert!(
            d.iterations
                .iter()
                .all(|it| it.differing > 0 && it.rms_nm > 0.0)
        );
    }
}
