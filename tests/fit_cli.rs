//! `deltacell fit` end to end: the real binary on a short scenario and a target
//! file, its files, a best reading that loads and runs, and its refusals.

mod common;

use common::{run, stderr};

const SHORT: &str = "[cell]\niterations = 3\n\
[trajectory]\nleg_duration_s = 0.3\n\
[[controller]]\nname = \"mbilc\"\nkind = \"mbilc\"\n\
[[controller]]\nname = \"pid\"\nkind = \"pid\"\n";

#[test]
fn fit_writes_every_evaluation_a_loadable_best_reading_and_its_profiles() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("short.toml");
    std::fs::write(&cfg, SHORT).unwrap();
    let target = dir.path().join("target.json");
    std::fs::write(
        &target,
        r#"[{"source": "made up", "kind": "mbilc", "case": "case1", "k": 1, "metric": "rmse_x", "value": 5.0, "fitted": true},
            {"source": "made up", "kind": "pid", "case": "case1", "k": 3, "metric": "rmse_x", "value": 20.0, "fitted": true},
            {"source": "made up", "kind": "mbilc", "case": "case2", "k": 3, "metric": "rmse_z", "value": 3.0, "fitted": false}]"#,
    )
    .unwrap();
    let out = dir.path().join("fit");
    let args = |out: &std::path::Path| -> Vec<String> {
        [
            "fit",
            cfg.to_str().unwrap(),
            "--target",
            target.to_str().unwrap(),
            "--knob",
            "trajectory.leg_duration_s=0.2..0.5/0.01",
            "--knob",
            "controller.*.gain_unit=rad|deg",
            "--samples",
            "4",
            "--refine",
            "1",
            "--max-iters",
            "3",
            "--rounds",
            "1",
            "--profile-points",
            "3",
            "--out",
            out.to_str().unwrap(),
        ]
        .map(str::to_string)
        .to_vec()
    };
    let a: Vec<String> = args(&out);
    let o = run(
        dir.path(),
        &a.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(
        text.contains("## Every number beside the paper's"),
        "{text}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("fit.json")).unwrap()).unwrap();
    let evals = json["fit"]["evaluations"].as_array().unwrap();
    assert!(evals.len() >= 4, "{}", evals.len());
    let best = json["fit"]["best"]["objective"].as_f64().unwrap();
    assert!(
        evals
            .iter()
            .all(|e| e["objective"].as_f64().unwrap() >= best)
    );
    // The held-out number is reported, not fitted.
    let numbers = json["best_reading"]["numbers"].as_array().unwrap();
    assert_eq!(numbers.len(), 3);
    assert_eq!(numbers[2]["target"]["fitted"], false);
    assert!(numbers[2]["ours"].as_f64().unwrap() > 0.0);
    assert!(
        std::fs::read_to_string(out.join("profiles.svg"))
            .unwrap()
            .starts_with("<svg")
    );
    // best.toml loads and runs as it is.
    let best_cfg = out.join("best.toml");
    let sim_out = dir.path().join("best-run");
    let o = run(
        dir.path(),
        &[
            "sim",
            best_cfg.to_str().unwrap(),
            "--iterations",
            "1",
            "--out",
            sim_out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // A knob the config refuses is bad input, before anything runs.
    let mut bad = args(&dir.path().join("bad"));
    bad.splice(
        4..6,
        [
            "--knob".to_string(),
            "trajectory.leg_duraton_s=0.2..0.5".to_string(),
        ],
    );
    let o = run(
        dir.path(),
        &bad.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("unknown field `leg_duraton_s`"),
        "{}",
        stderr(&o)
    );
    assert!(!dir.path().join("bad").exists());
}
