//! `deltacell gains`: the paper's convergence theorem evaluated for the configured
//! model-based ILC gains, with the paper's constants or with bounds derived from the
//! model along the path.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use deltacell_config::{ControllerGains, Scenario};
use deltacell_control::gains::{self, GainReport, TheoremConstants};
use serde_json::{Value, json};

use crate::{Failure, print_out};

/// Flags of `deltacell gains`.
#[derive(Debug, Args)]
pub(crate) struct GainsArgs {
    /// Scenario file (TOML).
    config: PathBuf,
    /// Set KEY to VALUE over the config (repeatable): a dotted key of the file,
    /// e.g. trajectory.leg_duration_s=0.6 or controller.pid.kp=12, validated as
    /// the file is (docs/configuration.md).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<deltacell_config::Setting>,
    /// The model-based ILC to check (its `name`) [default: the first of kind mbilc].
    #[arg(long)]
    controller: Option<String>,
    /// Also estimate α, K_M, K_c1, K_c2, K_g, K_G, V_m and l_d from this model
    /// along the configured path, and check again with them.
    #[arg(long)]
    derive: bool,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub(crate) fn run(args: &GainsArgs) -> Result<(), Failure> {
    let scenario = Scenario::load_with(&args.config, &args.set)?;
    let candidates: Vec<_> = scenario
        .controllers
        .iter()
        .filter_map(|c| match c.gains {
            ControllerGains::MbIlc(g) => Some((c.name.as_str(), g)),
            _ => None,
        })
        .collect();
    let (name, mbilc) = match &args.controller {
        None => candidates.first().copied(),
        Some(n) => candidates.iter().find(|(c, _)| c == n).copied(),
    }
    .ok_or_else(|| {
        Failure::Input(format!(
            "{}: no model-based ILC {}to check; expected a [[controller]] of kind \"mbilc\"{}",
            scenario.file.display(),
            args.controller
                .as_ref()
                .map_or(String::new(), |n| format!("named {n:?} ")),
            if candidates.is_empty() {
                String::new()
            } else {
                format!(
                    " (there is: {})",
                    candidates
                        .iter()
                        .map(|c| c.0)
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
        ))
    })?;

    let configured = gains::check(&mbilc, &scenario.theorem);
    let derived = if args.derive {
        let constants = scenario
            .derive_theorem_constants()
            .context("deriving the theorem's constants from the model")?;
        Some(gains::check(&mbilc, &constants))
    } else {
        None
    };

    if args.json {
        let mut v = report_json(&configured);
        v["controller"] = json!(name);
        if let Some(d) = &derived {
            v["derived"] = report_json(d);
        }
        print_out(&format!(
            "{}\n",
            serde_json::to_string_pretty(&v).map_err(anyhow::Error::from)?
        ));
    } else {
        let mut text = format!(
            "model-based ILC {name:?} of {}: K_p = {:?}, K_d = {:?}, Λ = {:?}, Γ = {:?}, ζ = {}, μ = {}\n\n",
            scenario.file.display(),
            mbilc.kp.as_slice(),
            mbilc.kd.as_slice(),
            mbilc.lambda.as_slice(),
            mbilc.gamma.as_slice(),
            mbilc.zeta,
            mbilc.mu
        );
        text.push_str(&report_text(
            "constants from [theorem] (the paper's by default)",
            &configured,
        ));
        if let Some(d) = &derived {
            text.push('\n');
            text.push_str(&report_text(
                "constants derived from the model along the path",
                d,
            ));
        }
        print_out(&text);
    }
    Ok(())
}

fn constants_json(c: &TheoremConstants) -> Value {
    json!({
        "k_c1": c.k_c1, "k_c2": c.k_c2, "k_g": c.k_g, "k_big_g": c.k_big_g, "v_m": c.v_m,
        "alpha": c.alpha, "k_m": c.k_m, "l_d": c.l_d, "gamma_margin": c.gamma_margin,
    })
}

fn report_json(r: &GainReport) -> Value {
    let conditions: serde_json::Map<String, Value> = r
        .conditions
        .iter()
        .map(|c| {
            (
                c.id.to_string(),
                json!({"holds": c.holds, "margin": c.margin, "sides": c.sides, "statement": c.statement}),
            )
        })
        .collect();
    json!({
        "a1": r.a1, "a2": r.a2, "a3": r.a3, "A": r.big_a, "B": r.big_b, "C": r.big_c,
        "conditions": conditions,
        "all_hold": r.all_hold(),
        "constants": constants_json(&r.constants),
    })
}

fn report_text(title: &str, r: &GainReport) -> String {
    let c = &r.constants;
    let mut s = format!("== {title}\n");
    let _ = writeln!(
        s,
        "K_c1 = {:.4}, K_c2 = {:.4}, K_g = {:.4}, K_G = {:.4}, V_m = {:.4}, α = {:.4}, K_M = {:.4}, l_d = {:.4}, γ = {}",
        c.k_c1, c.k_c2, c.k_g, c.k_big_g, c.v_m, c.alpha, c.k_m, c.l_d, c.gamma_margin
    );
    let _ = writeln!(
        s,
        "a1 = {:.4}, a2 = {:.4}, a3 = {:.4}, A = {:.4}, B = {:.4}, C = {:.4}",
        r.a1, r.a2, r.a3, r.big_a, r.big_b, r.big_c
    );
    for cond in &r.conditions {
        let sides = cond
            .sides
            .iter()
            .map(|v| format!("{v:.6}"))
            .collect::<Vec<_>>()
            .join(" | ");
        let _ = writeln!(
            s,
            "({:>2}) {:<5} {:<52} sides: {:<40} margin {:.6}",
            cond.id,
            if cond.holds { "holds" } else { "FAILS" },
            cond.statement,
            sides,
            cond.margin
        );
    }
    if r.big_a >= 0.0 {
        let _ = writeln!(
            s,
            "note: A ≥ 0, so the square completion in (34) does not bound ΔV_k from above"
        );
    }
    let held = r.conditions.iter().filter(|c| c.holds).count();
    let _ = writeln!(s, "{held} of {} conditions hold", r.conditions.len());
    s
}
