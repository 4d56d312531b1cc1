//! A fit's result as markdown: every number beside the paper's for today's
//! reading and the best, the claims, the theorem's constants, the readings
//! chosen and what each knob's profile says.

use std::fmt::Write as _;

use crate::knob::{Domain, Value};
use crate::search::{Fit, Reading, label};

fn num(v: Option<f64>) -> String {
    match v {
        Some(v) if v.abs() >= 100.0 => format!("{v:.0}"),
        Some(v) if v.abs() >= 10.0 => format!("{v:.1}"),
        Some(v) if v.abs() >= 1.0 => format!("{v:.2}"),
        Some(v) => format!("{v:.3}"),
        None => "not reached".into(),
    }
}

fn ratio(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |r| format!("{r:.2}×"))
}

fn verdict(h: Option<bool>) -> &'static str {
    match h {
        Some(true) => "true",
        Some(false) => "false",
        None => "cannot tell",
    }
}

/// The markdown of a fit, with `default` (the config as it is) and `best` (the
/// best reading) run in full.
#[must_use]
pub fn markdown(fit: &Fit, default: &Reading, best: &Reading) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "## Every number beside the paper's\n\nScore: the geometric mean of max(ours/paper, paper/ours). Fitted: {:.2}× today, {:.2}× best. Held out (never searched on): {:.2}× today, {:.2}× best. {} evaluations.\n",
        default.fitted_score,
        best.fitted_score,
        default.held_out_score,
        best.held_out_score,
        fit.evaluations.len()
    );
    s.push_str("| number | source | | paper | today | ratio | best reading | ratio |\n|---|---|---|---|---|---|---|---|\n");
    for (d, b) in default.numbers.iter().zip(&best.numbers) {
        let t = &d.target;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            label(t),
            t.source,
            if t.fitted { "fitted" } else { "held out" },
            t.value,
            num(d.ours),
            ratio(d.ratio),
            num(b.ours),
            ratio(b.ratio)
        );
    }
    for (name, r) in [("today", default), ("best", best)] {
        if !r.diverged.is_empty() {
            let _ = writeln!(s, "\nDiverged ({name}): {}.", r.diverged.join(", "));
        }
    }
    s.push_str("\n## The paper's claims\n\n| claim | test | today | | best reading | |\n|---|---|---|---|---|---|\n");
    for (d, b) in default.claims.iter().zip(&best.claims) {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            d.claim,
            d.test,
            d.measured,
            verdict(d.holds),
            b.measured,
            verdict(b.holds)
        );
    }
    s.push_str("\n## The theorem's constants: the paper's, and derived from the model along the path (`gains --derive`)\n\n| constant | paper | today | best reading |\n|---|---|---|---|\n");
    for (d, b) in default.theorem.iter().zip(&best.theorem) {
        let _ = writeln!(
            s,
            "| {} ({}) | {} | {:.4} | {:.4} |",
            d.name, d.unit, d.paper, d.derived, b.derived
        );
    }
    s.push_str("\n## The best reading\n\n| knob | searched over | best |\n|---|---|---|\n");
    for (k, v) in fit.knobs.iter().zip(&fit.best.values) {
        let over = match &k.domain {
            Domain::Range { lo, hi, step } => match step {
                Some(s) => format!("{lo} … {hi} by {s}"),
                None => format!("{lo} … {hi}"),
            },
            Domain::Choice(c) => c.join(" \\| "),
        };
        let _ = writeln!(s, "| `{}` | {over} | {v} |", k.key);
    }
    s.push_str("\n## Profiles: the objective along each knob, the others at the best\n\nEach row: the knob's values and the objective there (mean squared log ratio; the best's is ");
    let _ = write!(s, "{:.4}", fit.best.objective);
    s.push_str("), then where along it each fitted number comes closest to the paper's. Numbers that want different ends pull the knob apart.\n\n");
    for p in &fit.profiles {
        let _ = writeln!(s, "**`{}`**: {}", p.key, profile_line(p));
        let mut by_value: Vec<(String, Vec<String>)> = Vec::new();
        for pull in &p.pulls {
            let v = pull.value.to_string();
            let entry = format!("{} ({:+.2})", pull.target, pull.log_ratio);
            match by_value.iter_mut().find(|(x, _)| *x == v) {
                Some((_, list)) => list.push(entry),
                None => by_value.push((v, vec![entry])),
            }
        }
        for (v, list) in by_value {
            let _ = writeln!(s, "- closest at {v}: {}", list.join(", "));
        }
        s.push('\n');
    }
    s
}

fn profile_line(p: &crate::search::Profile) -> String {
    p.points
        .iter()
        .map(|pt| {
            let v = match &pt.value {
                Value::Number(x) => format!("{}", crate::knob::round4(*x)),
                Value::Choice(c) => c.clone(),
            };
            format!("{v} → {:.3}", pt.objective)
        })
        .collect::<Vec<_>>()
        .join(", ")
}
