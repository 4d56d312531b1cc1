//! `deltacell fit`: which reading of the paper's gaps reproduces its numbers
//! best (`deltacell_fit`), with a progress bar, and the files that say so.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use clap::Args;
use deltacell_config::{Setting, apply_settings, read_table};
use deltacell_figures::{ProfilePanel, write_atomic};
use deltacell_fit::search::{self, planned};
use deltacell_fit::{Knob, Options, Problem, Target, Value};
use indicatif::{ProgressBar, ProgressStyle};

use crate::{Failure, print_out};

/// Flags of `deltacell fit`.
#[derive(Debug, Args)]
pub(crate) struct FitArgs {
    /// The Case 1 scenario whose readings are searched (its payload schedule is
    /// dropped; Case 2 adds the paper's +0.2 kg from k = 30).
    config: PathBuf,
    /// A knob: KEY=LO..HI (a range) or KEY=A|B|C (choices), a dotted key as
    /// `--set` takes it (repeatable) [default: the shipped readings, see
    /// docs/reproduction.md].
    #[arg(long = "knob", value_name = "KEY=RANGE")]
    knobs: Vec<Knob>,
    /// Set KEY to VALUE over the config before the knobs (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<Setting>,
    /// The numbers to fit: a JSON list of targets (docs/reproduction.md) [default:
    /// the paper's Case 1 and Table 2].
    #[arg(long, value_name = "FILE")]
    target: Option<PathBuf>,
    /// Seed of the space-filling start: the same seed gives the same result.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Points of the space-filling start.
    #[arg(long, default_value_t = Options::default().samples)]
    samples: usize,
    /// Best starts refined by Nelder–Mead and a choice sweep (in parallel).
    #[arg(long, default_value_t = Options::default().refine)]
    refine: usize,
    /// Nelder–Mead iterations per round.
    #[arg(long, default_value_t = Options::default().max_iters)]
    max_iters: u64,
    /// Rounds of Nelder–Mead and choice sweep per refinement.
    #[arg(long, default_value_t = Options::default().rounds)]
    rounds: usize,
    /// Points of each range knob's profile.
    #[arg(long, default_value_t = Options::default().profile_points)]
    profile_points: usize,
    /// Output folder [default: runs/fit-<cell name>/].
    #[arg(long)]
    out: Option<PathBuf>,
}

fn targets(file: Option<&Path>) -> Result<Vec<Target>, Failure> {
    let Some(file) = file else {
        return Ok(deltacell_fit::target::paper());
    };
    let text = std::fs::read_to_string(file)
        .map_err(|e| Failure::Input(format!("--target {}: {e}", file.display())))?;
    let t: Vec<Target> = serde_json::from_str(&text)
        .map_err(|e| Failure::Input(format!("--target {}: {e}", file.display())))?;
    if let Some(bad) = t.iter().find(|t| !(t.value.is_finite() && t.value > 0.0)) {
        return Err(Failure::Input(format!(
            "--target {}: {} {}: expected a finite value > 0",
            file.display(),
            bad.kind,
            bad.value
        )));
    }
    Ok(t)
}

pub(crate) fn run(args: &FitArgs) -> Result<(), Failure> {
    let base = read_table(&args.config).map_err(Failure::input)?;
    let problem = Problem {
        path: args.config.clone(),
        base,
        settings: args.set.clone(),
        knobs: if args.knobs.is_empty() {
            deltacell_fit::knob::shipped()
        } else {
            args.knobs.clone()
        },
        targets: targets(args.target.as_deref())?,
    };
    problem.check().map_err(Failure::input)?;
    let cell = problem
        .scenario(&problem.settings)
        .map_err(Failure::input)?
        .name;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("fit-{cell}")));
    deltacell_run_folder::check_output_dir(&out).map_err(|e| Failure::Input(e.to_string()))?;
    let options = Options {
        seed: args.seed,
        samples: args.samples,
        refine: args.refine,
        max_iters: args.max_iters,
        rounds: args.rounds,
        profile_points: args.profile_points,
    };

    let started = std::time::Instant::now();
    let bar = ProgressBar::new(planned(&problem.knobs, &options));
    bar.set_style(
        ProgressStyle::with_template("fit [{bar:30}] {pos}/{len} (at most) {elapsed} {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let best_bits = AtomicU64::new(f64::INFINITY.to_bits());
    let progress = |e: &search::Evaluation| {
        let best = f64::from_bits(best_bits.load(Ordering::Relaxed)).min(e.objective);
        best_bits.store(best.to_bits(), Ordering::Relaxed);
        bar.inc(1);
        bar.set_message(format!("best objective {best:.4}"));
    };
    // The problem was checked above: what fails now is the search itself.
    let fit = deltacell_fit::fit(&problem, &options, &progress)
        .map_err(|e| Failure::Run(anyhow::anyhow!("{e}")))?;
    bar.finish_and_clear();
    if let Some(why) = &fit.best.error {
        return Err(Failure::Run(anyhow::anyhow!(
            "no reading of the {} evaluated could run; the best's error: {why}",
            fit.evaluations.len()
        )));
    }
    let searched = started.elapsed();

    let best_settings = problem.settings_of(&fit.best.values);
    let (default, best) = in_parallel(
        || deltacell_fit::read(&problem, &problem.settings),
        || deltacell_fit::read(&problem, &best_settings),
    );
    let (default, best) = (
        default.map_err(Failure::input)?,
        best.map_err(Failure::input)?,
    );

    let markdown = deltacell_fit::report::markdown(&fit, &default, &best);
    let json = serde_json::json!({
        "config": args.config.display().to_string(),
        "settings": problem.settings.iter().map(ToString::to_string).collect::<Vec<_>>(),
        "seconds": searched.as_secs_f64(),
        "fit": fit,
        "today": default,
        "best_reading": best,
    });
    let write = |name: &str, bytes: &[u8]| {
        write_atomic(&out.join(name), bytes).map_err(|e| anyhow::anyhow!("{e:#}"))
    };
    write(
        "fit.json",
        serde_json::to_string_pretty(&json)
            .map_err(|e| anyhow::anyhow!("fit.json: {e}"))?
            .as_bytes(),
    )?;
    write("fit.md", markdown.as_bytes())?;
    write(
        "best.toml",
        best_config(&problem, &best_settings, args, fit.best.score)?.as_bytes(),
    )?;
    let panels: Vec<ProfilePanel> = fit
        .profiles
        .iter()
        .zip(&fit.best.values)
        .map(|(p, best)| panel(p, best))
        .collect();
    let figure = deltacell_figures::profiles(
        &panels,
        &format!(
            "deltacell fit {} --seed {} · × best",
            args.config.display(),
            args.seed
        ),
    )
    .map_err(|e| anyhow::anyhow!("{e:#}"))?;
    write(&figure.file, &figure.bytes)?;

    print_out(&markdown);
    print_out(&format!(
        "\n{} evaluations in {:.0} s; wrote {}/{{fit.json, fit.md, best.toml, profiles.svg}}\n",
        fit.evaluations.len(),
        searched.as_secs_f64(),
        out.display()
    ));
    Ok(())
}

fn in_parallel<A: Send, B: Send>(
    a: impl FnOnce() -> A + Send,
    b: impl FnOnce() -> B + Send,
) -> (A, B) {
    std::thread::scope(|s| {
        let h = s.spawn(a);
        let rb = b();
        (h.join().expect("reading thread panicked"), rb)
    })
}

fn panel(p: &search::Profile, best: &Value) -> ProfilePanel {
    let numeric = matches!(best, Value::Number(_));
    let points: Vec<(String, f64, f64)> = p
        .points
        .iter()
        .enumerate()
        .map(|(i, pt)| match &pt.value {
            Value::Number(x) => (pt.value.to_string(), *x, pt.objective),
            Value::Choice(c) => (c.clone(), i as f64, pt.objective),
        })
        .collect();
    let best_x = match best {
        Value::Number(x) => *x,
        Value::Choice(c) => p
            .points
            .iter()
            .position(|pt| matches!(&pt.value, Value::Choice(v) if v == c))
            .unwrap_or(0) as f64,
    };
    ProfilePanel {
        key: p.key.clone(),
        points,
        best: best_x,
        numeric,
    }
}

/// The config of the best reading: the file with its settings applied, loadable
/// as it is, with what made it at the top.
fn best_config(
    problem: &Problem,
    settings: &[Setting],
    args: &FitArgs,
    score: f64,
) -> Result<String, Failure> {
    let mut doc = problem.base.clone();
    apply_settings(&mut doc, settings).map_err(Failure::input)?;
    let body = toml::to_string(&doc).map_err(|e| anyhow::anyhow!("best.toml: {e}"))?;
    let mut head = format!(
        "# The best reading of the paper's gaps that `deltacell fit {} --seed {}` found:\n# {score:.3}× off the fitted numbers (geometric mean of max(ours/paper, paper/ours)).\n# It is {} with these settings:\n",
        args.config.display(),
        args.seed,
        args.config.display()
    );
    for s in settings {
        head.push_str(&format!("#   --set {s}\n"));
    }
    Ok(format!("{head}\n{body}"))
}
