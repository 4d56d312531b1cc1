//! The search: a space-filling start over every knob, Nelder–Mead (argmin) over
//! the range knobs from the best starts with the choices held, a sweep of the
//! choices, and the profile of the objective along each knob at the best.
//! Evaluations run on every core (rayon); each is deterministic, and every
//! ranking breaks ties by the settings' text, so one seed gives one result
//! whatever the scheduling.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Mutex;

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use deltacell_config::{ConfigError, Scenario, Setting};
use deltacell_sim::PayloadStep;
use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;
use thiserror::Error;

use crate::claims::{self, Claim};
use deltacell_experiment::run_all;

use crate::eval::{distance, kinds_of, log_ratio, value_of};
use crate::knob::{Domain, Knob, Value};
use crate::target::{Case, Target};

/// What a fit is asked.
#[derive(Debug, Clone)]
pub struct Problem {
    /// The config file (it names the cell and the folder of relative paths).
    pub path: PathBuf,
    /// The file's table.
    pub base: toml::Table,
    /// The user's `--set`, applied before the knobs.
    pub settings: Vec<Setting>,
    /// What the search turns.
    pub knobs: Vec<Knob>,
    /// The numbers: the fitted ones drive the search, the others are reported.
    pub targets: Vec<Target>,
}

/// How hard a fit searches.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Options {
    /// Seed of the space-filling start.
    pub seed: u64,
    /// Points of the space-filling start.
    pub samples: usize,
    /// How many of the best starts are refined.
    pub refine: usize,
    /// Nelder–Mead iterations per refinement round.
    pub max_iters: u64,
    /// Rounds of Nelder–Mead then choice sweep per refinement.
    pub rounds: usize,
    /// Points of a range knob's profile.
    pub profile_points: usize,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            seed: 1,
            samples: 32,
            refine: 2,
            max_iters: 8,
            rounds: 2,
            profile_points: 5,
        }
    }
}

/// Which part of the search made an evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The space-filling start.
    Start,
    /// Nelder–Mead over the range knobs.
    NelderMead,
    /// A sweep of the choice knobs.
    Choices,
    /// A knob's profile at the best.
    Profile,
}

/// One evaluated reading, kept whole in `fit.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Evaluation {
    /// Which part of the search made it.
    pub stage: Stage,
    /// Each knob's value, in knob order.
    pub values: Vec<Value>,
    /// The settings it ran with (the user's, then the knobs').
    pub settings: Vec<String>,
    /// Mean squared log ratio over the fitted numbers (what is minimised).
    pub objective: f64,
    /// Geometric mean of max(ours/paper, paper/ours) over them.
    pub score: f64,
    /// Ours for each fitted number, in target order (`None`: not reached).
    pub numbers: Vec<Option<f64>>,
    /// `ln(ours/paper)` of each, as scored.
    pub log_ratios: Vec<f64>,
    /// Controllers that diverged, as `name@k`.
    pub diverged: Vec<String>,
    /// Choice knobs not at their first choice (the shipped knobs list today's
    /// reading first): of two readings equally close, the one that departs less
    /// ranks first, so a knob that changes nothing stays where it was.
    pub departures: usize,
    /// Why the reading could not run (a path out of the workspace), if it could not.
    pub error: Option<String>,
}

/// The objective along one knob, the others at the best.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Profile {
    /// The knob.
    pub key: String,
    /// Its values and what they gave.
    pub points: Vec<ProfilePoint>,
    /// For each fitted number, where along this knob it comes closest to the
    /// paper's: numbers that want different values pull the knob apart.
    pub pulls: Vec<Pull>,
}

/// One point of a profile.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProfilePoint {
    /// The knob's value.
    pub value: Value,
    /// The objective there.
    pub objective: f64,
    /// `ln(ours/paper)` of each fitted number there.
    pub log_ratios: Vec<f64>,
}

/// Where one number wants a knob.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Pull {
    /// The number (its label).
    pub target: String,
    /// The knob's value along the profile where |ln(ours/paper)| is least.
    pub value: Value,
    /// That least log ratio.
    pub log_ratio: f64,
}

/// A fit's result.
#[derive(Debug, Clone, Serialize)]
pub struct Fit {
    /// How it searched.
    pub options: Options,
    /// The knobs.
    pub knobs: Vec<Knob>,
    /// The fitted numbers, in the order of every evaluation's `numbers`.
    pub fitted: Vec<Target>,
    /// The best evaluation.
    pub best: Evaluation,
    /// Every evaluation, in the order they finished within each stage.
    pub evaluations: Vec<Evaluation>,
    /// The profiles, one per knob.
    pub profiles: Vec<Profile>,
}

/// A fit that cannot start.
#[derive(Debug, Error)]
pub enum FitError {
    /// The config, or the config with a knob at one of its ends, is refused.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// Nothing to fit.
    #[error("no fitted number: expected at least one target with `fitted`")]
    NoTarget,
    /// The optimiser failed.
    #[error("Nelder–Mead: {0}")]
    Optimiser(String),
}

/// A label for a number: `mbilc RMSE x k=1`.
#[must_use]
pub fn label(t: &Target) -> String {
    format!("{} {} k={}", t.kind, t.metric.label(), t.k)
}

impl Problem {
    fn fitted(&self) -> Vec<Target> {
        self.targets.iter().filter(|t| t.fitted).cloned().collect()
    }

    /// The settings of a reading: the user's, then each knob's.
    #[must_use]
    pub fn settings_of(&self, values: &[Value]) -> Vec<Setting> {
        self.settings
            .iter()
            .cloned()
            .chain(self.knobs.iter().zip(values).map(|(k, v)| k.setting(v)))
            .collect()
    }

    /// The Case 1 scenario of `settings`: the file with them applied, its
    /// payload schedule removed.
    ///
    /// # Errors
    /// The [`ConfigError`] of the reading.
    pub fn scenario(&self, settings: &[Setting]) -> Result<Scenario, ConfigError> {
        let mut s = Scenario::from_table(&self.path, self.base.clone(), settings)?;
        s.plant.payload.clear();
        Ok(s)
    }

    /// Runs a reading and scores it against the fitted numbers.
    #[must_use]
    pub fn evaluate(&self, stage: Stage, values: &[Value]) -> Evaluation {
        let fitted = self.fitted();
        let settings = self.settings_of(values);
        let mut e = Evaluation {
            stage,
            values: values.to_vec(),
            settings: settings.iter().map(ToString::to_string).collect(),
            objective: f64::INFINITY,
            score: f64::INFINITY,
            numbers: Vec::new(),
            log_ratios: Vec::new(),
            diverged: Vec::new(),
            departures: self
                .knobs
                .iter()
                .zip(values)
                .filter(|(k, v)| match (&k.domain, v) {
                    (Domain::Choice(c), Value::Choice(v)) => c.first() != Some(v),
                    _ => false,
                })
                .count(),
            error: None,
        };
        match self.scenario(&settings) {
            Err(err) => e.error = Some(err.to_string()),
            Ok(s) => {
                let runs = run_all(&s, &kinds_of(&fitted, Case::Case1), &[]);
                e.diverged = runs
                    .iter()
                    .filter_map(|r| r.diverged_in().map(|k| format!("{}@{k}", r.name)))
                    .collect();
                e.numbers = fitted.iter().map(|t| value_of(&runs, t)).collect();
                e.log_ratios = fitted
                    .iter()
                    .zip(&e.numbers)
                    .map(|(t, v)| log_ratio(*v, t.value))
                    .collect();
                (e.objective, e.score) = distance(&e.log_ratios);
            }
        }
        e
    }

    /// Refuses a fit that cannot start: no fitted number, a config that does not
    /// load, or a knob whose key or ends the config refuses.
    ///
    /// # Errors
    /// [`FitError`] naming the setting.
    pub fn check(&self) -> Result<(), FitError> {
        if self.fitted().is_empty() {
            return Err(FitError::NoTarget);
        }
        self.scenario(&self.settings)?;
        for (i, k) in self.knobs.iter().enumerate() {
            let ends = match &k.domain {
                Domain::Range { lo, hi, .. } => {
                    vec![
                        Value::Number(k.domain.snap(*lo)),
                        Value::Number(k.domain.snap(*hi)),
                    ]
                }
                Domain::Choice(c) => c.iter().cloned().map(Value::Choice).collect(),
            };
            for v in ends {
                let mut settings = self.settings.clone();
                settings.push(k.setting(&v));
                // A value the path cannot take (out of the workspace) is a
                // result of the search; a key or type the file refuses is not.
                if let Err(e) = self.scenario(&settings)
                    && e.key.as_deref() != Some("trajectory")
                {
                    return Err(FitError::Config(ConfigError {
                        detail: format!("knob {}: {}", i + 1, e.detail),
                        ..e
                    }));
                }
            }
        }
        Ok(())
    }
}

/// The state of a search: the problem and every evaluation by its settings, so
/// that a reading is run once (two threads asking for one at once may both run
/// it: the same result), kept under the first stage that asked for it.
struct Search<'a> {
    problem: &'a Problem,
    cache: Mutex<HashMap<String, Evaluation>>,
    progress: &'a (dyn Fn(&Evaluation) + Sync),
}

impl Search<'_> {
    fn eval(&self, stage: Stage, values: &[Value]) -> Evaluation {
        let key = self
            .problem
            .settings_of(values)
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join(" ");
        if let Some(e) = self.cache.lock().expect("cache").get_mut(&key) {
            e.stage = e.stage.min(stage);
            return e.clone();
        }
        let e = self.problem.evaluate(stage, values);
        (self.progress)(&e);
        let mut cache = self.cache.lock().expect("cache");
        let kept = cache.entry(key).or_insert_with(|| e.clone());
        kept.stage = kept.stage.min(stage);
        e
    }

    fn eval_all(&self, stage: Stage, points: &[Vec<Value>]) -> Vec<Evaluation> {
        points.par_iter().map(|p| self.eval(stage, p)).collect()
    }
}

/// Best first; of equals, the one that departs less from the first choices,
/// then by the settings' text.
fn rank(a: &Evaluation, b: &Evaluation) -> std::cmp::Ordering {
    a.objective
        .total_cmp(&b.objective)
        .then_with(|| a.departures.cmp(&b.departures))
        .then_with(|| a.settings.cmp(&b.settings))
}

fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

fn shuffle<T>(v: &mut [T], rng: &mut ChaCha8Rng) {
    for i in (1..v.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        v.swap(i, j);
    }
}

/// A Latin hypercube over the range knobs, each choice equally often, columns
/// shuffled independently.
fn space_filling(knobs: &[Knob], n: usize, seed: u64) -> Vec<Vec<Value>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let columns: Vec<Vec<Value>> = knobs
        .iter()
        .map(|k| {
            let mut col: Vec<Value> = match &k.domain {
                Domain::Range { lo, hi, .. } => (0..n)
                    .map(|i| {
                        let u = (i as f64 + uniform(&mut rng)) / n as f64;
                        Value::Number(k.domain.snap(lo + u * (hi - lo)))
                    })
                    .collect(),
                Domain::Choice(c) => (0..n)
                    .map(|i| Value::Choice(c[i % c.len()].clone()))
                    .collect(),
            };
            shuffle(&mut col, &mut rng);
            col
        })
        .collect();
    (0..n)
        .map(|i| columns.iter().map(|c| c[i].clone()).collect())
        .collect()
}

/// The range knobs' indices and bounds.
fn ranges(knobs: &[Knob]) -> Vec<(usize, f64, f64)> {
    knobs
        .iter()
        .enumerate()
        .filter_map(|(i, k)| match k.domain {
            Domain::Range { lo, hi, .. } => Some((i, lo, hi)),
            Domain::Choice(_) => None,
        })
        .collect()
}

/// Nelder–Mead's problem: the range knobs in [0, 1] each, the choices held; a
/// point outside the box is evaluated at its projection, plus a penalty that
/// leads the simplex back.
#[derive(Clone)]
struct Simplex<'a, 'b> {
    search: &'a Search<'b>,
    at: Vec<Value>,
    ranges: Vec<(usize, f64, f64)>,
}

/// What a reading that cannot run costs the simplex (finite, so that its
/// arithmetic stays defined).
const UNRUNNABLE: f64 = 1e6;

impl Simplex<'_, '_> {
    fn point(&self, u: &[f64]) -> Vec<Value> {
        let mut p = self.at.clone();
        for (&(i, lo, hi), &x) in self.ranges.iter().zip(u) {
            let domain = &self.search.problem.knobs[i].domain;
            p[i] = Value::Number(domain.snap(lo + x.clamp(0.0, 1.0) * (hi - lo)));
        }
        p
    }

    fn coordinates(&self, p: &[Value]) -> Vec<f64> {
        self.ranges
            .iter()
            .map(|&(i, lo, hi)| match p[i] {
                Value::Number(v) => (v - lo) / (hi - lo),
                Value::Choice(_) => 0.5,
            })
            .collect()
    }
}

impl CostFunction for Simplex<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;

    fn cost(&self, u: &Vec<f64>) -> Result<f64, argmin::core::Error> {
        let outside: f64 = u.iter().map(|x| (x - x.clamp(0.0, 1.0)).powi(2)).sum();
        let e = self.search.eval(Stage::NelderMead, &self.point(u));
        Ok(e.objective.min(UNRUNNABLE) + 10.0 * outside)
    }
}

/// Nelder–Mead from `start` over the range knobs; the best point it saw.
fn nelder_mead(
    search: &Search<'_>,
    start: &Evaluation,
    max_iters: u64,
) -> Result<Evaluation, FitError> {
    let ranges = ranges(&search.problem.knobs);
    if ranges.is_empty() || max_iters == 0 {
        return Ok(start.clone());
    }
    let problem = Simplex {
        search,
        at: start.values.clone(),
        ranges,
    };
    let x0 = problem.coordinates(&start.values);
    let mut simplex = vec![x0.clone()];
    for d in 0..x0.len() {
        let mut x = x0.clone();
        x[d] += if x[d] + 0.15 <= 1.0 { 0.15 } else { -0.15 };
        simplex.push(x);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-4)
        .map_err(|e| FitError::Optimiser(e.to_string()))?;
    let result = Executor::new(problem.clone(), solver)
        .configure(|s| s.max_iters(max_iters))
        .run()
        .map_err(|e| FitError::Optimiser(e.to_string()))?;
    let best = result
        .state()
        .get_best_param()
        .map_or_else(|| start.values.clone(), |u| problem.point(u));
    let e = search.eval(Stage::NelderMead, &best);
    Ok(if rank(&e, start).is_lt() {
        e
    } else {
        start.clone()
    })
}

/// Every reading one choice away from `at`.
fn neighbours(knobs: &[Knob], at: &[Value]) -> Vec<Vec<Value>> {
    let mut out = Vec::new();
    for (i, k) in knobs.iter().enumerate() {
        if let Domain::Choice(c) = &k.domain {
            for v in c {
                let v = Value::Choice(v.clone());
                if at[i] != v {
                    let mut p = at.to_vec();
                    p[i] = v;
                    out.push(p);
                }
            }
        }
    }
    out
}

/// Rounds of Nelder–Mead and a choice sweep from `start`, until a sweep finds
/// nothing better.
fn refine(search: &Search<'_>, start: &Evaluation, o: &Options) -> Result<Evaluation, FitError> {
    let mut best = start.clone();
    for _ in 0..o.rounds.max(1) {
        best = nelder_mead(search, &best, o.max_iters)?;
        let sweep = search.eval_all(
            Stage::Choices,
            &neighbours(&search.problem.knobs, &best.values),
        );
        match sweep.into_iter().min_by(rank) {
            Some(e) if rank(&e, &best).is_lt() => best = e,
            _ => break,
        }
    }
    Ok(best)
}

fn profile(search: &Search<'_>, best: &Evaluation, i: usize, points: usize) -> Profile {
    let knob = &search.problem.knobs[i];
    let mut values: Vec<Value> = match &knob.domain {
        Domain::Range { lo, hi, .. } => {
            let n = points.max(2);
            (0..n)
                .map(|j| {
                    Value::Number(knob.domain.snap(lo + (hi - lo) * j as f64 / (n - 1) as f64))
                })
                .chain(std::iter::once(best.values[i].clone()))
                .collect()
        }
        Domain::Choice(c) => c.iter().cloned().map(Value::Choice).collect(),
    };
    if let Domain::Range { .. } = knob.domain {
        values.sort_by(|a, b| match (a, b) {
            (Value::Number(a), Value::Number(b)) => a.total_cmp(b),
            _ => std::cmp::Ordering::Equal,
        });
        values.dedup();
    }
    let at: Vec<Vec<Value>> = values
        .iter()
        .map(|v| {
            let mut p = best.values.clone();
            p[i] = v.clone();
            p
        })
        .collect();
    let evals = search.eval_all(Stage::Profile, &at);
    let points: Vec<ProfilePoint> = values
        .into_iter()
        .zip(&evals)
        .map(|(value, e)| ProfilePoint {
            value,
            objective: e.objective,
            log_ratios: e.log_ratios.clone(),
        })
        .collect();
    let fitted = search.problem.fitted();
    let pulls = fitted
        .iter()
        .enumerate()
        .filter_map(|(t, target)| {
            points
                .iter()
                .filter_map(|p| p.log_ratios.get(t).map(|r| (p, *r)))
                .min_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
                .map(|(p, r)| Pull {
                    target: label(target),
                    value: p.value.clone(),
                    log_ratio: r,
                })
        })
        .collect();
    Profile {
        key: knob.key.clone(),
        points,
        pulls,
    }
}

/// How many evaluations a fit with `o` plans at most (the progress bar's length;
/// the cache makes the real count smaller).
#[must_use]
pub fn planned(knobs: &[Knob], o: &Options) -> u64 {
    let dims = ranges(knobs).len() as u64;
    let nm = if dims == 0 {
        0
    } else {
        dims + 1 + 2 * o.max_iters + 1
    };
    let sweep: u64 = knobs
        .iter()
        .map(|k| match &k.domain {
            Domain::Choice(c) => c.len() as u64 - 1,
            Domain::Range { .. } => 0,
        })
        .sum();
    let profiles: u64 = knobs
        .iter()
        .map(|k| match &k.domain {
            Domain::Choice(c) => c.len() as u64,
            Domain::Range { .. } => o.profile_points as u64 + 1,
        })
        .sum();
    o.samples as u64 + o.refine as u64 * o.rounds.max(1) as u64 * (nm + sweep) + profiles
}

/// Fits `problem` with `options`; `progress` sees every evaluation as it ends.
///
/// # Errors
/// [`FitError`]: the problem is refused ([`Problem::check`]) or the optimiser fails.
pub fn fit(
    problem: &Problem,
    options: &Options,
    progress: &(dyn Fn(&Evaluation) + Sync),
) -> Result<Fit, FitError> {
    problem.check()?;
    let search = Search {
        problem,
        cache: Mutex::new(HashMap::new()),
        progress,
    };
    let starts = space_filling(&problem.knobs, options.samples.max(1), options.seed);
    let mut ranked = search.eval_all(Stage::Start, &starts);
    ranked.sort_by(rank);
    // The best starts, one per combination of choices where there are enough.
    let choices_of = |e: &Evaluation| {
        problem
            .knobs
            .iter()
            .zip(&e.values)
            .filter(|(k, _)| matches!(k.domain, Domain::Choice(_)))
            .map(|(_, v)| v.to_string())
            .collect::<Vec<_>>()
    };
    let mut chosen: Vec<Evaluation> = Vec::new();
    for e in &ranked {
        if chosen.len() < options.refine && !chosen.iter().any(|c| choices_of(c) == choices_of(e)) {
            chosen.push(e.clone());
        }
    }
    for e in &ranked {
        if chosen.len() >= options.refine {
            break;
        }
        if !chosen.contains(e) {
            chosen.push(e.clone());
        }
    }
    let refined: Vec<Evaluation> = chosen
        .par_iter()
        .map(|s| refine(&search, s, options))
        .collect::<Result<_, _>>()?;
    let best = refined
        .into_iter()
        .chain(ranked.first().cloned())
        .min_by(rank)
        .expect("at least one start");
    let profiles: Vec<Profile> = (0..problem.knobs.len())
        .into_par_iter()
        .map(|i| profile(&search, &best, i, options.profile_points))
        .collect();
    let mut evaluations: Vec<Evaluation> = search
        .cache
        .into_inner()
        .expect("cache")
        .into_values()
        .collect();
    // Stage by stage; within a stage by rank, so that the file is the same for
    // the same seed.
    evaluations.sort_by(|a, b| a.stage.cmp(&b.stage).then_with(|| rank(a, b)));
    // As kept (its first stage), whichever thread's copy the search held.
    let best = evaluations
        .iter()
        .find(|e| e.settings == best.settings)
        .cloned()
        .unwrap_or(best);
    Ok(Fit {
        options: *options,
        knobs: problem.knobs.clone(),
        fitted: problem.fitted(),
        best,
        evaluations,
        profiles,
    })
}

/// A number of a reading beside the paper's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Number {
    /// The paper's number.
    pub target: Target,
    /// Ours (`None`: the run did not reach it).
    pub ours: Option<f64>,
    /// ours / paper.
    pub ratio: Option<f64>,
}

/// A reading run in full: every number, fitted and held out, the claims and the
/// theorem's constants derived from its model.
#[derive(Debug, Clone, Serialize)]
pub struct Reading {
    /// The settings over the file.
    pub settings: Vec<String>,
    /// Every target with ours beside it.
    pub numbers: Vec<Number>,
    /// Score over the fitted numbers (geometric mean of the ratios ≥ 1).
    pub fitted_score: f64,
    /// The same over the held-out numbers.
    pub held_out_score: f64,
    /// Case 2's claims, then Case 1's torque profile.
    pub claims: Vec<Claim>,
    /// `gains --derive` of the reading beside the paper's constants.
    pub theorem: Vec<Constant>,
    /// Controllers that diverged, per case (`case1: pdilc@55`).
    pub diverged: Vec<String>,
}

/// The paper's Case 2 payload: +0.2 kg on the platform from iteration 30 to 90.
#[must_use]
pub fn paper_payload() -> PayloadStep {
    PayloadStep {
        from_iteration: 30,
        to_iteration: 90,
        mass: 0.2,
    }
}

/// Runs the reading of `settings` as Case 1 (tracing k = 1 and 90) and as Case 2
/// (with [`paper_payload`]), the two in parallel, and puts every number of
/// `problem` beside the paper's.
///
/// # Errors
/// The [`ConfigError`] of the reading.
pub fn read(problem: &Problem, settings: &[Setting]) -> Result<Reading, ConfigError> {
    let case1 = problem.scenario(settings)?;
    let mut case2 = case1.clone();
    case2.plant.payload = vec![paper_payload()];
    let (runs1, runs2) = rayon::join(
        || run_all(&case1, &[], &[1, case1.iterations]),
        || run_all(&case2, &[], &[]),
    );
    let numbers: Vec<Number> = problem
        .targets
        .iter()
        .map(|t| {
            let ours = value_of(
                if t.case == Case::Case1 {
                    &runs1
                } else {
                    &runs2
                },
                t,
            );
            Number {
                target: t.clone(),
                ours,
                ratio: ours.map(|o| o / t.value),
            }
        })
        .collect();
    let score = |fitted: bool| {
        let r: Vec<f64> = numbers
            .iter()
            .filter(|n| n.target.fitted == fitted)
            .map(|n| log_ratio(n.ours, n.target.value))
            .collect();
        distance(&r).1
    };
    let mut claims = claims::case2(&runs2);
    claims.push(claims::torque_profile(&runs1));
    let diverged = [("case1", &runs1), ("case2", &runs2)]
        .iter()
        .flat_map(|(case, runs)| {
            runs.iter()
                .filter_map(move |r| r.diverged_in().map(|k| format!("{case}: {}@{k}", r.name)))
        })
        .collect();
    Ok(Reading {
        settings: settings.iter().map(ToString::to_string).collect(),
        fitted_score: score(true),
        held_out_score: score(false),
        numbers,
        claims,
        theorem: case2
            .derive_theorem_constants()
            .map(|d| constants(&d))
            .unwrap_or_default(),
        diverged,
    })
}

/// One constant of the theorem: the paper's, and derived from the reading's model
/// along its path (`gains --derive`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Constant {
    /// Its name.
    pub name: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// The paper's value.
    pub paper: f64,
    /// Derived.
    pub derived: f64,
}

fn constants(d: &deltacell_control::gains::TheoremConstants) -> Vec<Constant> {
    let p = deltacell_control::gains::TheoremConstants::paper();
    let c = |name, unit, paper, derived| Constant {
        name,
        unit,
        paper,
        derived,
    };
    vec![
        c("K_c1", "kg·m²", p.k_c1, d.k_c1),
        c("K_c2", "kg·m²", p.k_c2, d.k_c2),
        c("K_g", "kg·m²/s²", p.k_g, d.k_g),
        c("K_G", "kg·m²/s²", p.k_big_g, d.k_big_g),
        c("V_m", "rad/s", p.v_m, d.v_m),
        c("α", "kg·m²", p.alpha, d.alpha),
        c("K_M", "kg·m²", p.k_m, d.k_m),
        c("l_d", "N·m", p.l_d, d.l_d),
    ]
}
