use std::fmt::Write as _;

use deltacell_run_folder::{ControllerResult, IterationMetrics};

/// The iterations shown in a table: those of `wanted` that ran, plus the last.
fn columns<'a>(result: &'a ControllerResult, wanted: &[u32]) -> Vec<&'a IterationMetrics> {
    let mut cols: Vec<&IterationMetrics> = result
        .iterations
        .iter()
        .filter(|m| wanted.contains(&m.k))
        .collect();
    if let Some(last) = result.iterations.last()
        && cols.last().map(|m| m.k) != Some(last.k)
    {
        cols.push(last);
    }
    cols
}

/// A table shaped like the paper's Table 2 for one controller: RMSE and MaxAE per
/// axis (mm) and peak torque at iterations `wanted` (those that ran) and the last.
#[must_use]
pub fn iteration_table(result: &ControllerResult, wanted: &[u32]) -> String {
    let cols = columns(result, wanted);
    let mut s = String::new();
    let _ = write!(s, "{:<20}", format!("{} ({})", result.name, result.kind));
    for m in &cols {
        let _ = write!(s, "{:>9}", format!("k={}", m.k));
    }
    s.push('\n');
    type Row = (&'static str, fn(&IterationMetrics) -> f64);
    let rows: [Row; 7] = [
        ("RMSE x (mm)", |m| m.rmse_mm.x),
        ("MaxAE x (mm)", |m| m.maxae_mm.x),
        ("RMSE y (mm)", |m| m.rmse_mm.y),
        ("RMSE z (mm)", |m| m.rmse_mm.z),
        ("MaxAE z (mm)", |m| m.maxae_mm.z),
        ("torque RMS 1 (Nm)", |m| m.torque_rms_nm[0]),
        ("torque max (Nm)", |m| m.torque_max_nm),
    ];
    for (label, f) in rows {
        let _ = write!(s, "{label:<20}");
        for m in &cols {
            let _ = write!(s, "{:>9}", fmt_value(f(m)));
        }
        s.push('\n');
    }
    s
}

/// The controllers side by side at their first and last iteration.
#[must_use]
pub fn side_by_side(results: &[ControllerResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<12}{:>6}{:>11}{:>11}{:>11}{:>11}{:>11}{:>11}{:>8}",
        "controller", "k", "RMSE x", "RMSE z", "MaxAE x", "MaxAE z", "τ RMS 1", "τ max", "τ hits"
    );
    for r in results {
        let first = r.iterations.first();
        let last = r
            .iterations
            .last()
            .filter(|l| first.map(|f| f.k) != Some(l.k));
        for m in first.into_iter().chain(last) {
            let _ = writeln!(
                s,
                "{:<12}{:>6}{:>11}{:>11}{:>11}{:>11}{:>11}{:>11}{:>8}",
                r.name,
                m.k,
                fmt_value(m.rmse_mm.x),
                fmt_value(m.rmse_mm.z),
                fmt_value(m.maxae_mm.x),
                fmt_value(m.maxae_mm.z),
                fmt_value(m.torque_rms_nm[0]),
                fmt_value(m.torque_max_nm),
                m.torque_limit_hits
            );
        }
        if let Some(f) = &r.failure {
            let _ = writeln!(s, "{:<12} {}: {f}", r.name, r.ended());
        }
    }
    s.push_str("(errors in mm, torques in N·m; τ hits = samples clipped at the torque limit)\n");
    s
}

/// Three significant digits, without switching to exponents for the usual range
/// (185, 13.3, 9.90, 0.692; NaN and inf as such).
#[must_use]
pub fn fmt_value(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else if a >= 10.0 {
        format!("{v:.1}")
    } else if a >= 1.0 {
        format!("{v:.2}")
    } else if a >= 0.001 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}
