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
fn case1_model_based_ilc_converges_and_beats_both_baselines() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(dir.path(), "case1.toml", "case1", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let s = summary(&out);
    assert_eq!(s["mode"], "sim");
    assert_eq!(s["cell"], "case1");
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
        "case1.toml",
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
fn a_controller_that_drives_the_robot_out_of_its_workspace_is_reported_with_its_results() {
    // Case 2 with the paper's PD-ILC gains and I_m = 0.3: the baseline diverges and
    // the plant stops it when the arms can no longer be assembled.
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = sim(dir.path(), "case2.toml", "c2", &["--controller", "pdilc"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("pdilc: iteration"), "{}", stderr(&o));
    let s = summary(&out);
    let c = controller(&s, "pdilc");
    let done = c["iterations"].as_array().unwrap().len();
    assert!(done > 1 && done < 90);
    assert!(c["failure"].as_str().unwrap().contains("workspace"));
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
