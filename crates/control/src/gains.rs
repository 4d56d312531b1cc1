//! The convergence conditions of the paper's theorem for the model-based ILC:
//! the structural assumption (10), the gain inequalities (12)–(14) and the robust
//! amplitude condition (15), with the quantities a1, a2, a3 (19)–(21) and A, B, C
//! (16)–(18) they are built from.
//!
//! The model constants come either from the paper (as printed) or from
//! [`derive_constants`], which estimates them from the nominal model along the
//! configured path.

use deltacell_model::{Delta, KinematicsError};
use deltacell_trajectory::ReferenceTable;
use nalgebra::{Matrix3, Vector3};

use crate::MbIlcGains;

/// The bounds of properties (P1)–(P5) and assumptions (A3)–(A4) that the theorem uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TheoremConstants {
    /// K_c1 (kg·m²): ‖C_n(q, q̇)‖ ≤ K_c1‖q̇‖.
    pub k_c1: f64,
    /// K_c2 (kg·m²): the q-Lipschitz part of C_n q̇ in (P5).
    pub k_c2: f64,
    /// K_g (kg·m²/s²): Lipschitz constant of G_n.
    pub k_g: f64,
    /// K_G (kg·m²/s²): ‖G_n‖ ≤ K_G.
    pub k_big_g: f64,
    /// V_m (rad/s): ‖q̇‖ ≤ V_m.
    pub v_m: f64,
    /// α (kg·m²): lower bound of M_n.
    pub alpha: f64,
    /// K_M (kg·m²/rad): Lipschitz constant of M_n.
    pub k_m: f64,
    /// l_d (N·m): ‖d_k‖ ≤ l_d, model error plus disturbance.
    pub l_d: f64,
    /// γ > 0, the margin required in (15).
    pub gamma_margin: f64,
}

impl TheoremConstants {
    /// The constants printed in the paper; l_d and γ, which it does not give, are
    /// the project defaults of `configs/*.toml`.
    #[must_use]
    pub fn paper() -> Self {
        Self {
            k_c1: 0.44,
            k_c2: 2.675,
            k_g: 0.354,
            k_big_g: 0.442,
            v_m: 5.0,
            alpha: 0.3,
            k_m: 0.09,
            l_d: 2.64,
            gamma_margin: 0.01,
        }
    }
}

/// One condition of the theorem, evaluated.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// The equation number in the paper: "10", "12", … "15".
    pub id: &'static str,
    /// The inequality as the paper writes it.
    pub statement: &'static str,
    /// The values of its sides, in the order of `statement`.
    pub sides: Vec<f64>,
    /// Whether it holds.
    pub holds: bool,
    /// How far it is from failing (the smallest slack of its inequalities; negative
    /// when it fails). For (10) the largest relative deviation, negated.
    pub margin: f64,
}

/// The theorem evaluated for one set of gains and constants.
#[derive(Debug, Clone, PartialEq)]
pub struct GainReport {
    /// a1 = 2(α⁻¹K_g + K_M α⁻² K_G), eq. (19).
    pub a1: f64,
    /// a2 = 2(α⁻¹K_c2 V_m² + α⁻² K_M K_c1 V_m²), eq. (20).
    pub a2: f64,
    /// a3 = 4α⁻¹ K_c1 V_m, eq. (21).
    pub a3: f64,
    /// A, eq. (16).
    pub big_a: f64,
    /// B, eq. (17).
    pub big_b: f64,
    /// C, eq. (18).
    pub big_c: f64,
    /// (10), (12), (13), (14), (15) in that order.
    pub conditions: Vec<Condition>,
    /// The constants used.
    pub constants: TheoremConstants,
}

impl GainReport {
    /// True if every condition holds.
    #[must_use]
    pub fn all_hold(&self) -> bool {
        self.conditions.iter().all(|c| c.holds)
    }
}

/// Relative tolerance of the equalities K_p = ζK_d, Λ = ζΓ.
const EQUALITY_TOL: f64 = 1e-9;

/// Evaluates the theorem's conditions for `gains` and `c`.
#[must_use]
pub fn check(gains: &MbIlcGains, c: &TheoremConstants) -> GainReport {
    let zeta = gains.zeta;
    let alpha_inv = 1.0 / c.alpha;
    let a1 = 2.0 * (alpha_inv * c.k_g + c.k_m * alpha_inv * alpha_inv * c.k_big_g);
    let vm2 = c.v_m * c.v_m;
    let a2 = 2.0 * (alpha_inv * c.k_c2 * vm2 + alpha_inv * alpha_inv * c.k_m * c.k_c1 * vm2);
    let a3 = 4.0 * alpha_inv * c.k_c1 * c.v_m;
    let gamma_max = gains.gamma.max();
    // K_d and ζI are diagonal: λ_min(K_d − ζI) is the smallest diagonal entry.
    let kd_min = (gains.kd - Vector3::repeat(zeta)).min();
    let big_a = zeta * zeta * gamma_max - 2.0 * zeta * zeta * kd_min - 2.0 * zeta.powi(3)
        + zeta * (a1 + a2);
    let big_b = gamma_max - 2.0 * kd_min + a3;
    let big_c = a1 + a2 + zeta * a3;

    let rel_dev = |a: &Vector3<f64>, b: &Vector3<f64>| {
        (a - b)
            .iter()
            .zip(a.iter())
            .map(|(d, x)| d.abs() / x.abs().max(f64::MIN_POSITIVE))
            .fold(0.0, f64::max)
    };
    let dev =
        rel_dev(&gains.kp, &(gains.kd * zeta)).max(rel_dev(&gains.lambda, &(gains.gamma * zeta)));
    let c10 = Condition {
        id: "10",
        statement: "K_p = ζ K_d and Λ = ζ Γ (largest relative deviation)",
        sides: vec![dev],
        holds: dev <= EQUALITY_TOL,
        margin: if dev == 0.0 { 0.0 } else { -dev },
    };
    let chain = |id, statement, lhs: f64, mid: f64| {
        let margin = (lhs - mid).min(mid);
        Condition {
            id,
            statement,
            sides: vec![lhs, mid, 0.0],
            holds: margin >= 0.0,
            margin,
        }
    };
    let c12 = chain(
        "12",
        "2 λmin(K_d − ζI) ≥ λmax(Γ) − 2ζ + (a1 + a2)/ζ ≥ 0",
        2.0 * kd_min,
        gamma_max - 2.0 * zeta + (a1 + a2) / zeta,
    );
    let c13 = chain(
        "13",
        "2 λmin(K_d − ζI) ≥ λmax(Γ) + a3 ≥ 0",
        2.0 * kd_min,
        gamma_max + a3,
    );
    let four_ab = 4.0 * big_a * big_b;
    let c14 = Condition {
        id: "14",
        statement: "4AB ≥ C²",
        sides: vec![four_ab, big_c * big_c],
        holds: four_ab >= big_c * big_c,
        margin: four_ab - big_c * big_c,
    };
    let lhs15 = gains.mu - 2.0 * c.l_d * alpha_inv;
    let c15 = Condition {
        id: "15",
        statement: "μ − 2 l_d α⁻¹ > γ",
        sides: vec![lhs15, c.gamma_margin],
        holds: lhs15 > c.gamma_margin,
        margin: lhs15 - c.gamma_margin,
    };
    GainReport {
        a1,
        a2,
        a3,
        big_a,
        big_b,
        big_c,
        conditions: vec![c10, c12, c13, c14, c15],
        constants: *c,
    }
}

/// What the model-derived estimate needs to know beyond the path.
#[derive(Debug, Clone, Copy)]
pub struct DeriveInputs<'a> {
    /// The controller's nominal model M_n, C_n, G_n.
    pub nominal: &'a Delta,
    /// The actual robot, with the largest payload it will carry.
    pub actual: &'a Delta,
    /// The reference the bounds are taken along.
    pub references: &'a ReferenceTable,
    /// Bound on the external disturbance per joint (N·m).
    pub disturbance_amplitude: f64,
    /// γ, kept from the configuration.
    pub gamma_margin: f64,
}

/// Unit directions in joint space over which the Lipschitz and C bounds are
/// maximised: the 13 lines of the cube {−1, 0, 1}³.
fn directions() -> [Vector3<f64>; 13] {
    let mut out = [Vector3::zeros(); 13];
    let mut n = 0;
    for a in -1i8..=1 {
        for b in -1i8..=1 {
            for c in -1i8..=1 {
                let v = Vector3::new(f64::from(a), f64::from(b), f64::from(c));
                // One of each ± pair: the first non-zero component positive.
                let first = v.iter().find(|x| **x != 0.0).copied().unwrap_or(0.0);
                if first > 0.0 {
                    out[n] = v.normalize();
                    n += 1;
                }
            }
        }
    }
    out
}

/// Estimates α, K_M, K_c1, K_c2, K_g, K_G, V_m and l_d from the nominal model at
/// every sample of the reference (finite differences with step 1e-6 rad for the
/// Lipschitz constants, maximised over 13 directions). These are bounds along the
/// path, not global ones: the theorem's constants are global.
///
/// # Errors
/// A [`KinematicsError`] if the model cannot be evaluated on or next to the path.
pub fn derive_constants(inputs: &DeriveInputs<'_>) -> Result<TheoremConstants, KinematicsError> {
    let nom = inputs.nominal;
    let h = 1e-6;
    let dirs = directions();
    let mut k = TheoremConstants {
        k_c1: 0.0,
        k_c2: 0.0,
        k_g: 0.0,
        k_big_g: 0.0,
        v_m: 0.0,
        alpha: f64::INFINITY,
        k_m: 0.0,
        l_d: 0.0,
        gamma_margin: inputs.gamma_margin,
    };
    let spectral = |m: &Matrix3<f64>| m.singular_values().max();
    for r in inputs.references.as_slice() {
        let pose = nom.pose(&r.q)?;
        let m = nom.mass_matrix(&pose);
        k.alpha = k.alpha.min(m.symmetric_eigenvalues().min());
        k.k_big_g = k.k_big_g.max(nom.gravity(&pose).norm());
        k.v_m = k.v_m.max(r.qd.norm());
        for d in &dirs {
            let plus = nom.pose(&(r.q + d * h))?;
            let minus = nom.pose(&(r.q - d * h))?;
            let dm = (nom.mass_matrix(&plus) - nom.mass_matrix(&minus)) / (2.0 * h);
            k.k_m = k.k_m.max(spectral(&dm));
            let dg = (nom.gravity(&plus) - nom.gravity(&minus)) / (2.0 * h);
            k.k_g = k.k_g.max(dg.norm());
            // C is linear in q̇: its norm per unit speed, and the q-derivative of
            // C(q, v)v per unit speed squared.
            k.k_c1 = k.k_c1.max(spectral(&nom.coriolis_matrix(&pose, d)));
            for v in &dirs {
                let dc = (nom.coriolis(&plus, v) - nom.coriolis(&minus, v)) / (2.0 * h);
                k.k_c2 = k.k_c2.max(dc.norm());
            }
        }
        // d_k = ΔM q̈ + ΔC q̇ + ΔG + w along the reference.
        let act = inputs.actual;
        let pa = act.pose(&r.q)?;
        let model_error = (act.mass_matrix(&pa) - m) * r.qdd + act.coriolis(&pa, &r.qd)
            - nom.coriolis(&pose, &r.qd)
            + act.gravity(&pa)
            - nom.gravity(&pose);
        k.l_d = k.l_d.max(model_error.norm());
    }
    k.l_d += inputs.disturbance_amplitude * 3f64.sqrt();
    Ok(k)
}
