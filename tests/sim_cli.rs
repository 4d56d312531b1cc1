//! `deltacell sim` and `deltacell gains` end to end: the real binary on the
//! repository's scenario files, checked against the shape of the paper's results.

mod common;

use common::{config, rmse, run, sim, stderr, summary};
use deltacell_model::{Delta, DeltaParams};
use nalgebra::Vector3;

fn controller<'a>(s: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    s["controllers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["name"] == name)
        .unwrap()
}

#[test]
fn case1_in_the_fitted_reading_comes_within_its_score_of_the_paper_and_pid_does_not_learn() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(dir.path(), "case1.toml", "case1", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["cell"], "case1");
    // The paper's fitted Case 1 numbers, ours beside them: the geometric mean of
    // the ratios (≥ 1) is the score `deltacell fit` found for this reading.
    let metric = |c: &str, k: u32, m: deltacell_fit::Metric| {
        let it = &controller(&s, c)["iterations"][k as usize - 1];
        let (key, axis) = match m {
            deltacell_fit::Metric::RmseX => ("rmse_mm", "x"),
            deltacell_fit::Metric::MaxaeX => ("maxae_mm", "x"),
            deltacell_fit::Metric::RmseZ => ("rmse_mm", "z"),
            deltacell_fit::Metric::MaxaeZ => ("maxae_mm", "z"),
        };
        it[key][axis].as_f64().unwrap()
    };
    let logs: Vec<f64> = deltacell_fit::target::paper()
        .iter()
        .filter(|t| t.fitted)
        .map(|t| (metric(&t.kind, t.k, t.metric) / t.value).ln().abs())
        .collect();
    assert_eq!(logs.len(), 11);
    let score = (logs.iter().sum::<f64>() / 11.0).exp();
    assert!(score < 1.7, "{score:.3}× off the paper's Case 1");
    for axis in ["x", "z"] {
        let first = rmse(&s, "mbilc", 1, axis);
        let last = rmse(&s, "mbilc", 90, axis);
        assert!(first / last > 10.0, "mbilc {axis}: {first} -> {last} mm");
        let pid_first = rmse(&s, "pid", 1, axis);
        for k in 1..=90 {
            let r = rmse(&s, "pid", k, axis);
            assert!(
                (r / pid_first - 1.0).abs() < 0.1,
                "pid {axis} at {k}: {r} vs {pid_first}"
            );
        }
    }
}

#[test]
fn the_delta_model_reading_model_based_ilc_converges_and_beats_both_baselines() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(dir.path(), "case1-delta-model.toml", "case1", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["mode"], "sim");
    assert_eq!(s["cell"], "case1-delta-model");
    for axis in ["x", "z"] {
        let first = rmse(&s, "mbilc", 1, axis);
        let last = rmse(&s, "mbilc", 90, axis);
        assert!(first / last > 10.0, "mbilc {axis}: {first} -> {last} mm");
        for baseline in ["pid", "pdilc"] {
            let b = rmse(&s, baseline, 90, axis);
            assert!(last < b, "mbilc {axis} {last} mm vs {baseline} {b} mm");
        }
    }
    // PID remembers nothing: every iteration within the spread of the random
    // disturbance of the first one.
    for axis in ["x", "z"] {
        let first = rmse(&s, "pid", 1, axis);
        for k in 1..=90 {
            let r = rmse(&s, "pid", k, axis);
            assert!(
                (r / first - 1.0).abs() < 0.05,
                "pid {axis} at {k}: {r} vs {first}"
            );
        }
    }
    // Every controller reports every iteration with the documented fields.
    for c in s["controllers"].as_array().unwrap() {
        let its = c["iterations"].as_array().unwrap();
        assert_eq!(its.len(), 90);
        for it in its {
            for key in ["rmse_mm", "maxae_mm"] {
                for axis in ["x", "y", "z"] {
                    assert!(it[key][axis].as_f64().unwrap() >= 0.0);
                }
            }
            assert_eq!(it["rmse_joint_rad"].as_array().unwrap().len(), 3);
            assert_eq!(it["torque_rms_nm"].as_array().unwrap().len(), 3);
            assert!(it["torque_max_nm"].as_f64().unwrap() > 0.0);
        }
    }
    // MaxAE bounds RMSE.
    let m = &controller(&s, "mbilc")["iterations"][0];
    assert!(m["maxae_mm"]["x"].as_f64() >= m["rmse_mm"]["x"].as_f64());

    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3 * 90);
    assert!(csv.starts_with("controller,kind,k,rmse_x_mm"));
}

#[test]
fn trace_holds_the_traced_iterations_at_full_precision() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(
        dir.path(),
        "case1-delta-model.toml",
        "t",
        &["--controller", "mbilc", "--iterations", "12"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    assert_eq!(
        lines.next().unwrap(),
        "controller,k,i,t_s,qd_1,qd_2,qd_3,q_1,q_2,q_3,tau_1,tau_2,tau_3,xd,yd,zd,x,y,z,skipped"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    // `sim` has no clock to overrun: no sample is skipped.
    assert!(rows.iter().all(|r| r[19] == "0"));
    // Iterations 1 and 10 of the configured list, and the last (12); 800 samples each.
    assert_eq!(rows.len(), 3 * 800);
    let ks: std::collections::BTreeSet<&str> = rows.iter().map(|r| r[1]).collect();
    assert_eq!(ks.into_iter().collect::<Vec<_>>(), vec!["1", "10", "12"]);
    // The reference columns parse back to exactly the IGM of the path point.
    let robot = Delta::new(DeltaParams::default());
    for r in rows.iter().step_by(97) {
        let f = |j: usize| r[j].parse::<f64>().unwrap();
        let xd = Vector3::new(f(13), f(14), f(15));
        let qd = robot.igm(&xd).unwrap();
        assert_eq!((f(4), f(5), f(6)), (qd[0], qd[1], qd[2]), "row {r:?}");
        // Sample 0 starts on the path (resetting condition A2).
        if r[2] == "0" {
            assert_eq!((f(7), f(8), f(9)), (qd[0], qd[1], qd[2]));
        }
    }
}

#[test]
fn case2_model_based_ilc_recovers_after_the_payload_step() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(
        dir.path(),
        "case2.toml",
        "case2",
        &["--controller", "mbilc"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    for axis in ["x", "z"] {
        let at30 = rmse(&s, "mbilc", 30, axis);
        let at90 = rmse(&s, "mbilc", 90, axis);
        assert!(at90 < at30, "{axis}: {at30} at 30 -> {at90} at 90");
    }
}

#[test]
fn same_seed_gives_identical_files_and_another_seed_another_disturbance() {
    let dir = tempfile::tempdir().unwrap();
    let go = |name: &str, seed: &str| {
        let (o, out) = sim(
            dir.path(),
            "case1.toml",
            name,
            &["--iterations", "4", "--seed", seed],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        let read = |f: &str| std::fs::read(out.join(f)).unwrap();
        (read("summary.json"), read("trace.csv"))
    };
    let a = go("a", "7");
    let b = go("b", "7");
    let c = go("c", "8");
    assert_eq!(a, b, "same seed must give byte-identical output");
    assert_ne!(
        a.1, c.1,
        "another seed must change the disturbance and so the trace"
    );
}

#[test]
fn a_diverging_controller_is_a_result_marked_in_every_file_and_the_others_go_on() {
    // Case 2 in delta-model.md's reading (the paper's PD-ILC gains per radian, I_m = 0.3): the baseline diverges and
    // the plant stops it when the arms can no longer be assembled. That is the
    // experiment's finding: exit 0, its last iteration marked, the others run on.
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(
        dir.path(),
        "case2-delta-model.toml",
        "c2",
        &["--iterations", "60"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("pdilc diverged in iteration"), "{text}");
    let s = summary(&out);
    let c = controller(&s, "pdilc");
    let its = c["iterations"].as_array().unwrap();
    let last = its.last().unwrap();
    assert_eq!(last["diverged"], true, "{last}");
    assert!(
        its[..its.len() - 1]
            .iter()
            .all(|m| m.get("diverged").is_none())
    );
    let k = last["k"].as_u64().unwrap();
    assert!(k > 1 && k < 60, "diverged in {k}");
    assert!(last["samples"].as_u64().unwrap() < 800, "{last}");
    assert!(c["failure"].as_str().unwrap().contains("workspace"));
    for other in ["mbilc", "pid"] {
        assert_eq!(
            controller(&s, other)["iterations"]
                .as_array()
                .unwrap()
                .len(),
            60
        );
    }
    // iterations.csv: the same row, its `diverged` column 1, every other 0.
    let csv = std::fs::read_to_string(out.join("iterations.csv")).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "diverged").unwrap();
    let marked: Vec<(String, String)> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[col] == "1")
        .map(|f| (f[0].to_string(), f[2].to_string()))
        .collect();
    assert_eq!(marked, [("pdilc".to_string(), k.to_string())]);
    // The report names it.
    let r = run(dir.path(), &["report", out.to_str().unwrap()]);
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(String::from_utf8_lossy(&r.stdout).contains("pdilc diverged: iteration"));
    // --strict makes it a failure again.
    let (o, _) = sim(
        dir.path(),
        "case2-delta-model.toml",
        "c2s",
        &["--iterations", "60", "--controller", "pdilc", "--strict"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("pdilc: iteration"), "{}", stderr(&o));
}

#[test]
fn set_overlays_the_config_and_refuses_a_bad_key_or_value_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let refused = |args: &[&str], want: &str| {
        let (o, _) = sim(dir.path(), "case1.toml", "bad", args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert_eq!(e.trim_end().lines().count(), 1, "{e}");
        assert!(e.contains(want), "{args:?}: {e}");
    };
    refused(
        &["--set", "trajectory.leg_duraton_s=0.6"],
        "--set trajectory.leg_duraton_s=0.6: unknown field `leg_duraton_s`",
    );
    refused(
        &["--set", "trajectory.leg_duration_s=abc"],
        "--set trajectory.leg_duration_s=abc: invalid type: string \"abc\", expected f64",
    );
    refused(
        &["--set", "controller.pid.kp=-1"],
        "--set controller.pid.kp=-1: `controller[1].kp`: -1 is out of range",
    );
    refused(
        &["--set", "controller.nope.kp=1"],
        "--set controller.nope.kp=1: no [[controller]] named \"nope\"",
    );
    // A setting runs as the file would: the legs' durations make the samples.
    let (o, out) = sim(
        dir.path(),
        "case1-delta-model.toml",
        "set",
        &[
            "--iterations",
            "2",
            "--controller",
            "pid",
            "--set",
            "trajectory.out_duration_s=0.5",
            "--set",
            "controller.*.gain_unit=deg",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(
        s["settings"],
        serde_json::json!([
            "trajectory.out_duration_s=0.5",
            "controller.*.gain_unit=deg"
        ])
    );
    let m = &controller(&s, "pid")["iterations"][0];
    assert_eq!(m["samples"], 900);
    // Gains per degree: 57× stiffer than the paper's per radian, far better.
    assert!(m["rmse_mm"]["x"].as_f64().unwrap() < 10.0, "{m}");
}

#[test]
fn a_config_whose_stem_is_not_a_cell_name_runs_under_one_made_from_it() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("case1.v2.toml");
    std::fs::copy(config("case1.toml"), &cfg).unwrap();
    let out = dir.path().join("out");
    let o = run(
        dir.path(),
        &[
            "sim",
            cfg.to_str().unwrap(),
            "--iterations",
            "1",
            "--controller",
            "pid",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(summary(&out)["cell"], "case1_v2");
}

#[test]
fn gains_reports_the_theorem_for_the_paper_constants_and_derived_ones() {
    let dir = tempfile::tempdir().unwrap();
    let o = run(
        dir.path(),
        &[
            "gains",
            config("case1.toml").to_str().unwrap(),
            "--json",
            "--derive",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // a1 = 2(K_g/α + K_M K_G/α²) with the paper's constants, by hand.
    let a1 = 2.0 * (0.354 / 0.3 + 0.09 * 0.442 / 0.09);
    assert!((v["a1"].as_f64().unwrap() - a1).abs() < 1e-12);
    let a3 = 4.0 / 0.3 * 0.44 * 5.0;
    assert!((v["a3"].as_f64().unwrap() - a3).abs() < 1e-12);
    for key in ["a2", "A", "B", "C"] {
        assert!(v[key].as_f64().is_some(), "{key}");
    }
    for id in ["10", "12", "13", "14", "15"] {
        let c = &v["conditions"][id];
        let holds = c["holds"].as_bool().unwrap();
        let margin = c["margin"].as_f64().unwrap();
        assert_eq!(
            holds,
            margin >= 0.0 && !(id == "15" && margin == 0.0),
            "{id}: {c}"
        );
    }
    // The paper's gains satisfy (10), (12), (13).
    for id in ["10", "12", "13"] {
        assert_eq!(v["conditions"][id]["holds"], true, "{id}");
    }
    // Derived α is the nominal arm inertia plus a positive platform term.
    let alpha = v["derived"]["constants"]["alpha"].as_f64().unwrap();
    let nominal_ib = 0.9 * (0.3 + 0.205f64.powi(2) * (0.098 / 3.0 + 0.015 + 2.0 / 3.0 * 0.028));
    assert!(alpha > nominal_ib && alpha < nominal_ib * 1.05, "{alpha}");

    let text = run(
        dir.path(),
        &["gains", config("case1.toml").to_str().unwrap()],
    );
    assert!(text.status.success());
    let t = String::from_utf8_lossy(&text.stdout);
    assert!(
        t.contains("(14)") && t.contains("a1 =") && t.contains("margin"),
        "{t}"
    );
}
