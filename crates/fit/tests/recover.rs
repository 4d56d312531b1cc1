//! The fit can find what is there: numbers made by `sim`'s own loop from known
//! knobs are fitted back to those knobs; and one seed gives one result.

use std::path::PathBuf;

use deltacell_config::{Scenario, Setting};
use deltacell_experiment::run_all;
use deltacell_fit::{Case, Metric, Options, Problem, Target, Value, fit};

/// A short Case 1: 10 iterations of a model-based ILC and a PID.
const BASE: &str = "[cell]\niterations = 10\n\
[trajectory]\nleg_duration_s = 0.3\n\
[[controller]]\nname = \"mbilc\"\nkind = \"mbilc\"\n\
[[controller]]\nname = \"pid\"\nkind = \"pid\"\ngain_unit = \"deg\"\n";

const TRUTH: [&str; 2] = [
    "trajectory.leg_duration_s=0.45",
    "robot.actuator_inertia_kgm2=0.12",
];

fn problem(targets: Vec<Target>) -> Problem {
    Problem {
        path: PathBuf::from("short.toml"),
        base: BASE.parse().unwrap(),
        settings: Vec::new(),
        knobs: vec![
            "trajectory.leg_duration_s=0.3..0.6/0.01".parse().unwrap(),
            "robot.actuator_inertia_kgm2=0.02..0.3".parse().unwrap(),
            // Changes nothing here (no baseline compensates gravity): a tie,
            // which the first choice must win.
            "model_error.on=mcg|m".parse().unwrap(),
        ],
        targets,
    }
}

/// The numbers the truth gives, as targets.
fn truth_targets() -> Vec<Target> {
    let settings: Vec<Setting> = TRUTH.iter().map(|s| s.parse().unwrap()).collect();
    let s = Scenario::from_table(
        &PathBuf::from("short.toml"),
        BASE.parse().unwrap(),
        &settings,
    )
    .unwrap();
    let runs = run_all(&s, &[], &[]);
    let asked = [
        ("mbilc", 1, Metric::RmseX),
        ("mbilc", 1, Metric::MaxaeX),
        ("mbilc", 1, Metric::RmseZ),
        ("mbilc", 10, Metric::RmseX),
        ("pid", 10, Metric::RmseX),
        ("pid", 10, Metric::MaxaeZ),
    ];
    asked
        .iter()
        .map(|&(kind, k, metric)| {
            let r = runs.iter().find(|r| r.kind == kind).unwrap();
            Target {
                source: "truth".into(),
                kind: kind.into(),
                case: Case::Case1,
                k,
                metric,
                value: metric.of(&r.iterations[k as usize - 1]),
                fitted: true,
            }
        })
        .collect()
}

#[test]
fn a_fit_to_sim_s_own_numbers_recovers_the_knobs_that_made_them() {
    let p = problem(truth_targets());
    let options = Options {
        seed: 3,
        samples: 10,
        refine: 1,
        max_iters: 30,
        rounds: 1,
        profile_points: 3,
    };
    let f = fit(&p, &options, &|_| {}).unwrap();
    let Value::Number(leg) = f.best.values[0] else {
        panic!()
    };
    let Value::Number(inertia) = f.best.values[1] else {
        panic!()
    };
    // Stated tolerance: the leg on its 0.01 s grid exactly, I_m within 10 %, and
    // every number within 2 % (objective below (ln 1.02)²).
    assert_eq!(leg, 0.45, "{:?}", f.best);
    assert!(
        (inertia - 0.12).abs() < 0.012,
        "I_m {inertia}: {:?}",
        f.best
    );
    assert!(f.best.objective < 0.0198f64.powi(2), "{:?}", f.best);
    assert!(f.best.score < 1.02);
    assert_eq!(
        f.best.values[2],
        Value::Choice("mcg".into()),
        "{:?}",
        f.best
    );
    let tie = &f.profiles[2].points;
    assert_eq!(tie[0].objective, tie[1].objective, "m and mcg tie here");
    // Every evaluation kept, the best among them, and a profile per knob whose
    // points include the best.
    assert!(f.evaluations.len() >= options.samples);
    assert!(
        f.evaluations
            .iter()
            .all(|e| e.objective >= f.best.objective)
    );
    assert_eq!(f.profiles.len(), 3);
    for (p, v) in f.profiles.iter().zip(&f.best.values) {
        assert!(p.points.iter().any(|pt| &pt.value == v), "{}", p.key);
    }
}

#[test]
fn the_same_seed_gives_the_same_fit_and_a_bad_knob_is_refused_first() {
    let p = problem(truth_targets());
    let options = Options {
        seed: 9,
        samples: 6,
        refine: 1,
        max_iters: 4,
        rounds: 1,
        profile_points: 2,
    };
    let a = fit(&p, &options, &|_| {}).unwrap();
    let b = fit(&p, &options, &|_| {}).unwrap();
    assert_eq!(a.best, b.best);
    assert_eq!(a.evaluations, b.evaluations);
    let mut bad = p.clone();
    bad.knobs
        .push("trajectory.leg_duraton_s=0.3..0.6".parse().unwrap());
    let e = fit(&bad, &options, &|_| {}).unwrap_err().to_string();
    assert!(
        e.contains("knob 4") && e.contains("unknown field `leg_duraton_s`"),
        "{e}"
    );
}
