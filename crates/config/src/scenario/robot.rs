//! `[robot]`: the actual robot's geometry and masses, the plant's torque limit and
//! the contract's command limit.

use deltacell_model::{Delta, DeltaParams, Geometry, Masses};

use crate::raw;

use super::check::{Check, ConfigError};

/// `[robot]`: geometry, masses, the plant's torque limit and the contract's
/// command limit.
pub(super) fn robot(c: &Check<'_>, r: &raw::Robot) -> Result<(DeltaParams, f64, f64), ConfigError> {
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
