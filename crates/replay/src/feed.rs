//! The recorded cycles of one controller run through the controller's own code,
//! called as the controller role calls it (crates/roles/src/controller_role.rs):
//! `begin_iteration(k)` when a cycle of a new iteration comes, `step` on a
//! measured cycle it answered (the torque as the law returns it: the role
//! clamps nothing, the plant limits), `skip` on a cycle the plant skipped or a
//! state the role did not answer (no command recorded: superseded by a newer
//! state). Every cycle in order: the learning memory depends on all before.

use deltacell_control::{AnyController, Controller, JointState};

use crate::diff::ControllerDiff;
use crate::recording::RecordedRun;

/// Replays `run` through `controller` (built fresh, as the role builds it at a
/// run's start) and compares each command with the recorded one.
#[must_use]
pub fn replay_run(
    mut controller: AnyController,
    run: &RecordedRun,
) -> (AnyController, ControllerDiff) {
    let mut diff = ControllerDiff::new(&run.controller, run.run);
    let mut iteration = 0u32;
    for c in &run.cycles {
        if c.iteration != iteration {
            iteration = c.iteration;
            controller.begin_iteration(iteration);
        }
        let (Some(reference), Some(recorded), false) = (c.reference, c.command, c.skipped) else {
            controller.skip(c.sample as usize);
            diff.not_stepped(c);
            continue;
        };
        let joints = JointState {
            q: c.q.into(),
            qd: c.qd.into(),
        };
        match controller.step(c.sample as usize, &joints, &reference) {
            Ok(tau) => diff.compare(c, &recorded, &[tau.x, tau.y, tau.z]),
            Err(e) => {
                diff.failed = Some(format!("cycle {}: {e}", c.cycle));
                break;
            }
        }
    }
    (controller, diff)
}
