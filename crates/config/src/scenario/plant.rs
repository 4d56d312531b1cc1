//! `[model_error]`, `[disturbance]` and `[[payload]]`: what the plant does that the
//! controllers' model does not know.

use deltacell_sim::{Disturbance, Draw, PayloadStep};

use crate::raw;

use super::check::{Check, ConfigError};

/// `[model_error] on`: which terms of the controllers' nominal model carry the
/// model error. The paper: "ΔM(q_k) = 0.1 * M(q_k), ΔC(q_k, q̇_k) = 0.1 * C(q_k, q̇_k),
/// ΔG(q_k) = 0.1 * G(q_k)".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ModelErrorScope {
    /// M, C and G (`"mcg"`): the paper's sentence as written.
    #[default]
    Mcg,
    /// M only (`"m"`): the nominal C and G are exact.
    M,
}

/// `[model_error]`: the share of the model the controllers do not know, and which
/// terms carry it.
pub(super) fn model_error(
    c: &Check<'_>,
    m: &raw::ModelError,
) -> Result<(f64, ModelErrorScope), ConfigError> {
    let fraction = c.range(
        "model_error.fraction",
        m.fraction,
        0.0,
        false,
        0.99,
        "share of the model",
    )?;
    let scope = match m.on {
        raw::ModelErrorOn::Mcg => ModelErrorScope::Mcg,
        raw::ModelErrorOn::M => ModelErrorScope::M,
    };
    Ok((fraction, scope))
}

/// `[disturbance]`: a sinusoid below Nyquist.
pub(super) fn disturbance(
    c: &Check<'_>,
    d: &raw::Disturbance,
    period: f64,
) -> Result<Disturbance, ConfigError> {
    Ok(Disturbance {
        amplitude: c.non_negative("disturbance.amplitude_nm", d.amplitude_nm, 1e6, "N·m")?,
        frequency: c.non_negative(
            "disturbance.frequency_hz",
            d.frequency_hz,
            0.5 / period,
            "Hz, below Nyquist",
        )?,
        draw: match d.draw {
            raw::DrawKind::Iteration => Draw::PerIteration,
            raw::DrawKind::Sample => Draw::PerSample,
        },
    })
}

/// `[[payload]]`: payload steps over iterations.
pub(super) fn payload(
    c: &Check<'_>,
    steps: &[raw::Payload],
) -> Result<Vec<PayloadStep>, ConfigError> {
    let mut payload = Vec::with_capacity(steps.len());
    for (n, p) in steps.iter().enumerate() {
        let key = |k: &str| format!("payload[{n}].{k}");
        if p.from_iteration < 1 {
            return Err(c.fail(
                &key("from_iteration"),
                format!("{}: expected an iteration ≥ 1", p.from_iteration),
            ));
        }
        if p.to_iteration < p.from_iteration {
            return Err(c.fail(
                &key("to_iteration"),
                format!(
                    "{}: expected an iteration ≥ from_iteration = {}",
                    p.to_iteration, p.from_iteration
                ),
            ));
        }
        payload.push(PayloadStep {
            from_iteration: p.from_iteration,
            to_iteration: p.to_iteration,
            mass: c.non_negative(&key("mass_kg"), p.mass_kg, 1e3, "kg")?,
        });
    }

    Ok(payload)
}
