//! The paper's claims that are shapes, not numbers, checked on a run: Case 2's
//! three (and its torque one), and Case 1's torque profile (Fig. 7). Each is
//! stated as a test with its threshold, so that a reader can disagree with the
//! threshold, not with the verdict.

use deltacell_run_folder::ControllerResult;
use serde::Serialize;

/// One claim, checked.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    /// The paper's words.
    pub claim: &'static str,
    /// The test it is read as.
    pub test: String,
    /// What the run gave.
    pub measured: String,
    /// `Some(true)` if it holds, `Some(false)` if not, `None` if the run cannot
    /// tell (a controller missing, or stopped before the iterations it needs).
    pub holds: Option<bool>,
}

fn rmse_x(r: &ControllerResult, k: u32) -> Option<f64> {
    r.iterations
        .iter()
        .find(|m| m.k == k && !m.diverged)
        .map(|m| m.rmse_mm.x)
}

fn mean_rmse_x(r: &ControllerResult, ks: std::ops::RangeInclusive<u32>) -> Option<f64> {
    let v: Vec<f64> = ks.map(|k| rmse_x(r, k)).collect::<Option<_>>()?;
    Some(v.iter().sum::<f64>() / v.len() as f64)
}

fn of_kind<'a>(runs: &'a [ControllerResult], kind: &str) -> Option<&'a ControllerResult> {
    runs.iter().find(|r| r.kind == kind)
}

/// The Case 2 claims (payload +0.2 kg from k = 30) on a Case 2 run of all three.
#[must_use]
pub fn case2(runs: &[ControllerResult]) -> Vec<Claim> {
    let mut out = Vec::new();
    let pid = of_kind(runs, "pid");
    let before = pid.and_then(|r| mean_rmse_x(r, 20..=29));
    let after = pid.and_then(|r| mean_rmse_x(r, 30..=90));
    out.push(Claim {
        claim: "the PID controller lost its performances after the introduction of the additional load",
        test: "PID mean RMSE x over k = 30…90 ≥ 1.1 × its mean over k = 20…29".into(),
        measured: match (before, after) {
            (Some(b), Some(a)) => format!("{b:.3} → {a:.3} mm ({:.2}×)", a / b),
            _ => "PID did not run k = 20…90".into(),
        },
        holds: before.zip(after).map(|(b, a)| a >= 1.1 * b),
    });
    let pd = of_kind(runs, "pdilc");
    let diverged = pd.and_then(ControllerResult::diverged_in);
    let (e60, e70, e90) = match pd {
        Some(r) => (rmse_x(r, 60), rmse_x(r, 70), rmse_x(r, 90)),
        None => (None, None, None),
    };
    let flat = e60.zip(e70).map(|(a, b)| (b - a).abs() <= 0.1 * a);
    let rising = match (e70, e90, diverged) {
        (Some(_), _, Some(k)) if k > 70 => Some(true),
        (Some(a), Some(b), None) => Some(b >= 1.2 * a),
        _ => None,
    };
    out.push(Claim {
        claim: "the performances of the PD plus PD-type became constant between the 60th and the 70th iterations, then start diverging after that",
        test: "PD-ILC RMSE x at k = 70 within ±10 % of k = 60, and at k = 90 ≥ 1.2 × k = 70 (or diverged after 70)".into(),
        measured: match (e60, e70, e90, diverged) {
            (_, _, _, Some(k)) if k <= 70 => format!("diverged in k = {k}"),
            (Some(a), Some(b), _, Some(k)) => format!("{a:.3} (k=60), {b:.3} (k=70), diverged in k = {k}"),
            (Some(a), Some(b), Some(c), None) => {
                format!("{a:.3} (k=60), {b:.3} (k=70), {c:.3} (k=90) mm")
            }
            _ => "PD-ILC did not run k = 60…90".into(),
        },
        holds: flat.zip(rising).map(|(f, r)| f && r),
    });
    let mb = of_kind(runs, "mbilc");
    let (m80, m90) = match mb {
        Some(r) => (rmse_x(r, 80), rmse_x(r, 90)),
        None => (None, None),
    };
    out.push(Claim {
        claim: "the RMSE and the MaxAE [of the model-based ILC] … continue to decrease even at the 90th iteration",
        test: "model-based ILC RMSE x at k = 90 < at k = 80".into(),
        measured: match (m80, m90) {
            (Some(a), Some(b)) => format!("{a:.4} (k=80) → {b:.4} (k=90) mm"),
            _ => "model-based ILC did not run k = 80…90".into(),
        },
        holds: m80.zip(m90).map(|(a, b)| b < a),
    });
    let torque = |r: Option<&ControllerResult>| {
        r.and_then(|r| r.iterations.iter().find(|m| m.k == 90 && !m.diverged))
            .map(|m| m.torque_rms_nm.iter().sum::<f64>() / 3.0)
    };
    let (t_mb, t_pid, t_pd) = (torque(mb), torque(pid), torque(pd));
    out.push(Claim {
        claim: "the control torque of the proposed controller is smaller than the PID and the PD plus PD-type ILC",
        test: "model-based ILC mean joint torque RMS at k = 90 < the PID's and < the PD-ILC's (a PD-ILC that diverged counts as larger)".into(),
        measured: format!(
            "{} / {} / {} N·m (mbilc / pid / pdilc)",
            fmt(t_mb),
            fmt(t_pid),
            if diverged.is_some() { "diverged".to_string() } else { fmt(t_pd) }
        ),
        holds: match (t_mb, t_pid) {
            (Some(m), Some(p)) => Some(m < p && (diverged.is_some() || t_pd.is_some_and(|d| m < d))),
            _ => None,
        },
    });
    out
}

fn fmt(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{v:.2}"))
}

/// Case 1, Fig. 7: "the torque profile remains nearly the same from the first
/// iteration to the 90th iteration", on a run of the model-based ILC that traced
/// k = 1 and 90.
#[must_use]
pub fn torque_profile(runs: &[ControllerResult]) -> Claim {
    let tau = |r: &ControllerResult, k: u32| -> Vec<f64> {
        r.trace
            .iter()
            .filter(|t| t.sample.k == k)
            .map(|t| t.sample.tau[0])
            .collect()
    };
    let rel = of_kind(runs, "mbilc").and_then(|r| {
        let (a, b) = (tau(r, 1), tau(r, 90));
        (!a.is_empty() && a.len() == b.len()).then(|| {
            let d: f64 = a.iter().zip(&b).map(|(x, y)| (y - x).powi(2)).sum();
            let n: f64 = a.iter().map(|x| x * x).sum();
            (d / n).sqrt()
        })
    });
    Claim {
        claim: "the torque profile remains nearly the same from the first iteration to the 90th iteration",
        test: "model-based ILC joint 1: ‖τ(k=90) − τ(k=1)‖ / ‖τ(k=1)‖ over the samples < 0.2"
            .into(),
        measured: rel.map_or_else(
            || "k = 1 and 90 of the model-based ILC not traced".into(),
            |r| format!("{r:.3}"),
        ),
        holds: rel.map(|r| r < 0.2),
    }
}
