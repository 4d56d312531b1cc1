//! `[trajectory]`: the pick-and-place path, sampled into one iteration's joint
//! references.

use deltacell_model::{Delta, DeltaParams};
use deltacell_trajectory::{PickPlacePath, ReferenceTable, Transit};
use nalgebra::Vector3;

use crate::raw;

use super::check::{Check, ConfigError};

/// `[trajectory]`: the pick-and-place path, sampled into the joint references
/// (every sample inside the workspace, cond(J) bounded).
pub(super) fn trajectory(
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
