//! `[theorem]`: the constants of the convergence theorem's conditions.

use deltacell_control::gains::TheoremConstants;

use crate::raw;

use super::check::{Check, ConfigError};

/// `[theorem]`: the constants of the convergence conditions.
pub(super) fn theorem(c: &Check<'_>, th: &raw::Theorem) -> Result<TheoremConstants, ConfigError> {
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
