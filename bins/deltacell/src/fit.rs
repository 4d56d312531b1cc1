//! `deltacell fit`: which reading of the paper's gaps reproduces its numbers
//! best (`deltacell_fit`), with a progress bar, and the files that say so.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use clap::Args;
use deltacell_config::{Setting, apply_settings, read_table};
use deltacell_figures::{ProfilePanel, write_atomic};
use deltacell_fit::search::{self, planned};
use deltacell_fit::{Fit, Knob, Options, Problem, Reading, Target, Value};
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

/// `deltacell fit`: load and check the problem, search, read the config as it is
/// and the best reading, write the files, print the report.
pub(crate) fn run(args: &FitArgs) -> Result<(), Failure> {
    let (problem, out) = load_and_check(args)?;
    let options = options(args);
    let started = std::time::Instant::now();
    let fit = search_with_progress(&problem, &options)?;
    let searched = started.elapsed();
    let found = read_today_and_best(&problem, fit, searched)?;
    let markdown = deltacell_fit::report::markdown(&found.fit, &found.today, &found.best);
    write_outputs(args, &problem, &out, &found, &markdown)?;
    print_summary(&markdown, &found, &out);
    Ok(())
}

/// The problem the flags describe, checked, and the folder it will write, refused
/// before the search when it cannot take the files.
fn load_and_check(args: &FitArgs) -> Result<(Problem, PathBuf), Failure> {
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
    Ok((problem, out))
}

/// How the flags say to search.
fn options(args: &FitArgs) -> Options {
    Options {
        seed: args.seed,
        samples: args.samples,
        refine: args.refine,
        max_iters: args.max_iters,
        rounds: args.rounds,
        profile_points: args.profile_points,
    }
}

/// The search, with a progress bar of the evaluations and the best objective so
/// far; a search whose best reading could not run at all is a run fault.
fn search_with_progress(problem: &Problem, options: &Options) -> Result<Fit, Failure> {
    let bar = ProgressBar::new(planned(&problem.knobs, options));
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
    let fit = deltacell_fit::fit(problem, options, &progress)
        .map_err(|e| Failure::Run(anyhow::anyhow!("{e}")))?;
    bar.finish_and_clear();
    if let Some(why) = &fit.best.error {
        return Err(Failure::Run(anyhow::anyhow!(
            "no reading of the {} evaluated could run; the best's error: {why}",
            fit.evaluations.len()
        )));
    }
    Ok(fit)
}

/// What the search found and the two readings the report sets side by side.
struct Found {
    fit: Fit,
    /// How long the search took.
    searched: Duration,
    /// The settings of the best reading (the flags' `--set`, then its knobs).
    best_settings: Vec<Setting>,
    /// The config as it is (with the flags' `--set`).
    today: Reading,
    /// The best reading.
    best: Reading,
}

/// Reads the config as it is and the best reading, both at once.
fn read_today_and_best(problem: &Problem, fit: Fit, searched: Duration) -> Result<Found, Failure> {
    let best_settings = problem.settings_of(&fit.best.values);
    let (today, best) = in_parallel(
        || deltacell_fit::read(problem, &problem.settings),
        || deltacell_fit::read(problem, &best_settings),
    );
    let (today, best) = (
        today.map_err(Failure::input)?,
        best.map_err(Failure::input)?,
    );
    Ok(Found {
        fit,
        searched,
        best_settings,
        today,
        best,
    })
}

/// Writes `fit.json`, `fit.md`, `best.toml` and the profiles' figure into `out`.
fn write_outputs(
    args: &FitArgs,
    problem: &Problem,
    out: &Path,
    found: &Found,
    markdown: &str,
) -> Result<(), Failure> {
    let Found {
        fit,
        searched,
        best_settings,
        today,
        best,
    } = found;
    let json = serde_json::json!({
        "config": args.config.display().to_string(),
        "settings": problem.settings.iter().map(ToString::to_string).collect::<Vec<_>>(),
        "seconds": searched.as_secs_f64(),
        "fit": fit,
        "today": today,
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
        best_config(problem, best_settings, args, fit.best.score)?.as_bytes(),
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
    Ok(())
}

/// The report's tables and the line that says what was written.
fn print_summary(markdown: &str, found: &Found, out: &Path) {
    print_out(markdown);
    print_out(&format!(
        "\n{} evaluations in {:.0} s; wrote {}/{{fit.json, fit.md, best.toml, profiles.svg}}\n",
        found.fit.evaluations.len(),
        found.searched.as_secs_f64(),
        out.display()
    ));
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
