//! `deltacell report`: the README's tables of a run folder (text or markdown) and
//! its `index.html` with the figures; or, with `--mu-sweep`, the effect of the
//! robust term μ·φ of a scenario's model-based ILC, run in process.

use std::path::{Path, PathBuf};

use clap::Args;
use deltacell_config::{ControllerGains, ControllerSpec, Scenario};
use deltacell_control::Robust;
use deltacell_figures::tables::{self, Table};
use deltacell_figures::{Format, write_atomic};
use deltacell_run_folder::{IterationMetrics, check_output_dir};

use crate::sim::{apply_overrides, select};
use crate::{Failure, plot, print_out};

/// Flags of `deltacell report`.
#[derive(Debug, Args)]
pub(crate) struct ReportArgs {
    /// Run folder written by `deltacell sim` or `deltacell run`.
    #[arg(required_unless_present = "mu_sweep")]
    run_dir: Option<PathBuf>,
    /// With --mu-sweep: set KEY to VALUE over its config (repeatable), e.g.
    /// trajectory.leg_duration_s=0.6 (docs/configuration.md).
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "mu_sweep")]
    set: Vec<deltacell_config::Setting>,
    /// Print the tables as markdown (as the README has them) instead of text.
    #[arg(long)]
    markdown: bool,
    /// Instead of a run folder: run this scenario's model-based ILC once per μ and
    /// φ (sgn, and sat at each --width) in process and print RMSE and torque
    /// chatter per case; writes nothing.
    #[arg(long, value_name = "CONFIG", conflicts_with = "run_dir")]
    mu_sweep: Option<PathBuf>,
    /// μ of the sweep (rad/s²), comma-separated; μ = 0 (no robust term) runs once.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_value = "0,0.05,0.5,2,18",
        requires = "mu_sweep"
    )]
    mu: Vec<f64>,
    /// Boundary-layer half-widths of sat() in the sweep (rad/s), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_value = "0.01,0.1,1",
        requires = "mu_sweep"
    )]
    width: Vec<f64>,
    /// Override `[cell] iterations` in the sweep.
    #[arg(long, requires = "mu_sweep")]
    iterations: Option<u32>,
    /// The model-based ILC of the scenario to sweep [default: the first of kind mbilc].
    #[arg(long, requires = "mu_sweep")]
    controller: Option<String>,
}

pub(crate) fn run(args: &ReportArgs) -> Result<(), Failure> {
    match (&args.mu_sweep, &args.run_dir) {
        (Some(cfg), _) => sweep(args, cfg),
        (None, Some(dir)) => report(dir, args.markdown),
        (None, None) => Err(Failure::Input(
            "expected a run folder, or --mu-sweep <config>".into(),
        )),
    }
}

fn report(dir: &Path, markdown: bool) -> Result<(), Failure> {
    let run = plot::load_run(dir)?;
    let figures_dir = dir.join("figures");
    check_output_dir(&figures_dir).map_err(|e| Failure::Input(e.to_string()))?;
    print_out(&tables::report(&run, markdown));
    let payload = plot::payload_of(&run);
    let options = deltacell_figures::Options {
        format: Format::Svg,
        paper: plot::paper_points(payload.as_deref()),
        payload,
    };
    let payload_known = options.payload.is_some();
    let figures = plot::draw(&run, &options, &figures_dir)?;
    let mut notes = Vec::new();
    if !payload_known {
        notes.push(format!(
            "The config {} could not be read: the figures have no payload mark.",
            run.summary.config
        ));
    }
    let html = deltacell_figures::html::index(&run, &figures, "figures", &notes, &options.paper);
    let index = dir.join("index.html");
    write_atomic(&index, html.as_bytes()).map_err(|e| Failure::Run(e.into()))?;
    eprintln!(
        "deltacell: wrote {} and {} figures in {}/",
        index.display(),
        figures.len(),
        figures_dir.display()
    );
    Ok(())
}

/// One case of the sweep.
#[derive(Debug, Clone, Copy)]
struct Case {
    mu: f64,
    robust: Robust,
}

/// What one case gave.
#[derive(Debug, Clone)]
struct Outcome {
    iterations: Vec<IterationMetrics>,
    /// Mean |τ1(i+1) − τ1(i)| over the last iteration (N·m per sample).
    chatter: Option<f64>,
    failure: Option<String>,
}

fn parse_cases(mus: &[f64], widths: &[f64]) -> Result<Vec<Case>, Failure> {
    for &mu in mus {
        if !(mu.is_finite() && (0.0..=1e9).contains(&mu)) {
            return Err(Failure::Input(format!(
                "--mu {mu}: expected finite numbers 0 ≤ μ ≤ 1e9 (rad/s²)"
            )));
        }
    }
    for &w in widths {
        if !(w.is_finite() && w > 0.0 && w <= 1e9) {
            return Err(Failure::Input(format!(
                "--width {w}: expected finite numbers 0 < width ≤ 1e9 (rad/s)"
            )));
        }
    }
    let mut cases = Vec::new();
    for &mu in mus {
        if mu == 0.0 {
            cases.push(Case {
                mu,
                robust: Robust::Sign,
            });
            continue;
        }
        cases.push(Case {
            mu,
            robust: Robust::Sign,
        });
        cases.extend(widths.iter().map(|&width| Case {
            mu,
            robust: Robust::Saturation { width },
        }));
    }
    Ok(cases)
}

fn sweep_spec<'a>(
    scenario: &'a Scenario,
    name: Option<&str>,
) -> Result<&'a ControllerSpec, Failure> {
    let spec = match name {
        Some(n) => select(scenario, n)?[0],
        None => scenario
            .controllers
            .iter()
            .find(|c| matches!(c.gains, ControllerGains::MbIlc(_)))
            .ok_or_else(|| {
                Failure::Input(format!(
                    "{}: no controller of kind mbilc to sweep",
                    scenario.file.display()
                ))
            })?,
    };
    if matches!(spec.gains, ControllerGains::MbIlc(_)) {
        Ok(spec)
    } else {
        Err(Failure::Input(format!(
            "--controller {}: of kind {}; the sweep needs a model-based ILC (kind mbilc)",
            spec.name,
            spec.kind()
        )))
    }
}

fn run_case(scenario: &Scenario, spec: &ControllerSpec, case: Case) -> Outcome {
    let mut spec = spec.clone();
    if let ControllerGains::MbIlc(g) = &mut spec.gains {
        g.mu = case.mu;
        g.robust = case.robust;
    }
    let last = scenario.iterations;
    // The loop `sim` runs, tracing the last iteration for its chatter.
    let run = deltacell_experiment::run_controller(scenario, &spec, &[last]);
    let (iterations, trace) = (run.iterations, run.trace);
    let completed = iterations
        .last()
        .is_some_and(|m| m.k == last && !m.diverged);
    let chatter = (completed && trace.len() > 1).then(|| {
        let steps: f64 = trace
            .windows(2)
            .map(|w| (w[1].sample.tau.x - w[0].sample.tau.x).abs())
            .sum();
        steps / (trace.len() - 1) as f64
    });
    Outcome {
        iterations,
        chatter,
        failure: run.failure,
    }
}

fn phi(case: &Case) -> String {
    if case.mu == 0.0 {
        return "(none)".into();
    }
    match case.robust {
        Robust::Sign => "sgn".into(),
        Robust::Saturation { width } => format!("sat, width {width} rad/s"),
    }
}

fn sweep(args: &ReportArgs, cfg: &Path) -> Result<(), Failure> {
    let mut scenario = Scenario::load_with(cfg, &args.set)?;
    apply_overrides(&mut scenario, args.iterations, None)?;
    let spec = sweep_spec(&scenario, args.controller.as_deref())?;
    let cases = parse_cases(&args.mu, &args.width)?;
    let configured = match spec.gains {
        ControllerGains::MbIlc(g) => Some((g.mu, g.robust)),
        _ => None,
    };
    // Cases in parallel, as many at once as there are cores; results do not
    // depend on the scheduling (each case has its own plant and seed).
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get);
    let mut outcomes: Vec<Outcome> = Vec::with_capacity(cases.len());
    for chunk in cases.chunks(cores) {
        let scenario = &scenario;
        let done: Vec<Outcome> = std::thread::scope(|scope| {
            let handles: Vec<_> = chunk
                .iter()
                .map(|case| scope.spawn(move || run_case(scenario, spec, *case)))
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("sweep thread panicked"))
                .collect()
        });
        outcomes.extend(done);
    }

    let n = scenario.iterations;
    let mid = (n > 30).then_some(30);
    let mut header = vec!["μ (rad/s²)".to_string(), "φ".to_string()];
    if let Some(k) = mid {
        header.push(format!("RMSE x k={k}"));
    }
    header.extend([
        format!("RMSE x k={n}"),
        format!("RMSE z k={n}"),
        format!("chatter k={n} (N·m/sample)"),
    ]);
    let at = |o: &Outcome, k: u32, f: fn(&IterationMetrics) -> f64| {
        o.iterations
            .iter()
            .find(|m| m.k == k && !m.diverged)
            .map_or("-".to_string(), |m| format!("{:.3}", f(m)))
    };
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    for (case, o) in cases.iter().zip(&outcomes) {
        let mut label = phi(case);
        if configured == Some((case.mu, case.robust)) {
            label.push_str(" (configured)");
        }
        let mut row = vec![format!("{}", case.mu), label];
        if let Some(k) = mid {
            row.push(at(o, k, |m| m.rmse_mm.x));
        }
        row.push(at(o, n, |m| m.rmse_mm.x));
        row.push(at(o, n, |m| m.rmse_mm.z));
        row.push(o.chatter.map_or("-".to_string(), |c| format!("{c:.4}")));
        rows.push(row);
        if let Some(f) = &o.failure {
            notes.push(format!("μ = {}, {}: stopped: {f}", case.mu, phi(case)));
        }
    }
    notes.push(format!(
        "chatter: mean |τ1(i+1) − τ1(i)| over iteration {n}; seed {}",
        scenario.seed
    ));
    let table = Table {
        title: format!(
            "robust term of {} in {}: μ·φ(z_(k+1) − z_k), {n} iterations",
            spec.name,
            cfg.display()
        ),
        header,
        rows,
        notes,
    };
    print_out(&if args.markdown {
        table.markdown()
    } else {
        table.text()
    });
    Ok(())
}
