//! The readings of the paper's gaps as config keys: each default is today's
//! reading, each alternative changes what it says and nothing else, and `--set`
//! reaches every one of them.

use std::path::Path;

use deltacell_config::{ControllerGains, ModelErrorScope, Scenario, Setting};
use deltacell_control::LearnFrom;
use deltacell_sim::Draw;
use deltacell_trajectory::Transit;

const BASE: &str = "[[controller]]\nname = \"mbilc\"\nkind = \"mbilc\"\n\
[[controller]]\nname = \"pid\"\nkind = \"pid\"\n\
[[controller]]\nname = \"pdilc\"\nkind = \"pdilc\"\n";

fn with(settings: &[&str]) -> Scenario {
    let s: Vec<Setting> = settings.iter().map(|s| s.parse().unwrap()).collect();
    Scenario::from_toml_str_with(Path::new("r.toml"), BASE, &s).unwrap()
}

fn refused(settings: &[&str]) -> String {
    let s: Vec<Setting> = settings.iter().map(|s| s.parse().unwrap()).collect();
    Scenario::from_toml_str_with(Path::new("r.toml"), BASE, &s)
        .unwrap_err()
        .to_string()
}

#[test]
fn the_defaults_are_today_s_reading() {
    let s = with(&[]);
    assert_eq!(s.path.out_duration, 0.4);
    assert_eq!(s.path.back_duration, 0.4);
    assert_eq!(s.path.transit, Transit::Halves);
    assert_eq!(s.plant.disturbance.draw, Draw::PerIteration);
    assert_eq!(s.model_error_on, ModelErrorScope::Mcg);
    assert!(s.controllers.iter().all(|c| !c.gravity));
    let ControllerGains::PdIlc(g) = s.controllers[2].gains else {
        panic!()
    };
    assert_eq!(g.learn_from, LearnFrom::Previous);
    assert_eq!(g.kp.x, 8.0);
    assert!(s.settings.is_empty());
}

#[test]
fn each_leg_has_its_own_duration_and_the_iteration_is_their_sum() {
    let s = with(&["trajectory.out_duration_s=0.6"]);
    assert_eq!((s.path.out_duration, s.path.back_duration), (0.6, 0.4));
    assert_eq!(s.references.len(), 1000);
    let s = with(&[
        "trajectory.leg_duration_s=0.5",
        "trajectory.back_duration_s=0.3",
    ]);
    assert_eq!((s.path.out_duration, s.path.back_duration), (0.5, 0.3));
    assert_eq!(s.references.len(), 800);
    // A duration that is not whole periods is refused, naming the path.
    assert!(refused(&["trajectory.out_duration_s=0.4005"]).contains("`trajectory`"));
}

#[test]
fn the_transit_shapes_differ_but_all_lift_by_the_transit_height() {
    let z = |s: &Scenario| -> Vec<f64> { s.references.as_slice().iter().map(|r| r.x.z).collect() };
    let halves = z(&with(&[]));
    for shape in ["bump", "sequential"] {
        let other = z(&with(&[&format!("trajectory.transit={shape}")]));
        assert_ne!(other, halves, "{shape}");
        let top = other.iter().copied().fold(f64::MIN, f64::max);
        assert!((top - (-0.37 + 0.04)).abs() < 1e-3, "{shape}: {top}");
    }
    assert!(refused(&["trajectory.transit=zigzag"]).contains("unknown variant `zigzag`"));
}

#[test]
fn baseline_gains_per_degree_are_converted_to_per_radian_once() {
    let s = with(&["controller.*.gain_unit=deg"]);
    let per_rad = 180.0 / std::f64::consts::PI;
    let ControllerGains::Pid(p) = s.controllers[1].gains else {
        panic!()
    };
    assert!((p.kp.x - 12.0 * per_rad).abs() < 1e-9 && (p.ki.y - 2.0 * per_rad).abs() < 1e-9);
    let ControllerGains::PdIlc(d) = s.controllers[2].gains else {
        panic!()
    };
    assert!((d.gamma.z - 0.02 * per_rad).abs() < 1e-12);
    // The model-based ILC's gains are 1/s² and 1/s: it has no such key.
    assert!(
        refused(&["controller.mbilc.gain_unit=deg"]).contains("not a key of kind `mbilc`"),
        "{}",
        refused(&["controller.mbilc.gain_unit=deg"])
    );
}

#[test]
fn gravity_learning_model_error_and_disturbance_readings_land() {
    let s = with(&[
        "controller.*.gravity=true",
        "controller.pdilc.learn_from=current",
        "model_error.on=m",
        "disturbance.draw=sample",
    ]);
    assert!(s.controllers[1].gravity && s.controllers[2].gravity);
    assert!(
        !s.controllers[0].gravity,
        "mbilc has no gravity key: `*` skips it"
    );
    let ControllerGains::PdIlc(g) = s.controllers[2].gains else {
        panic!()
    };
    assert_eq!(g.learn_from, LearnFrom::Current);
    assert_eq!(s.plant.disturbance.draw, Draw::PerSample);
    // M only: the nominal C and G are the actual robot's, M_n is still scaled.
    assert_eq!(s.nominal_gravity_robot().params(), &s.robot);
    assert_ne!(s.nominal_robot().params(), &s.robot);
    let mcg = with(&[]);
    assert_eq!(
        mcg.nominal_gravity_robot().params(),
        mcg.nominal_robot().params()
    );
}

#[test]
fn a_setting_on_a_controller_that_is_not_there_or_of_a_section_that_is_not_a_table_is_refused() {
    assert!(refused(&["controller.zz.kp=1"]).contains("no [[controller]] named \"zz\""));
    // Through a value that is not a table, or making one where a value belongs.
    let e = refused(&["cell.seed=3", "cell.seed.x=1"]);
    assert!(
        e.contains("--set cell.seed.x=1: `cell.seed` is not a table"),
        "{e}"
    );
    let e = refused(&["cell.seed.x=1"]);
    assert!(e.contains("--set cell.seed.x=1: invalid type: map"), "{e}");
    assert!(refused(&["payload.0.mass_kg=1"]).contains("0 [[payload]] entries"));
}

/// The shipped file of `name`.
fn shipped(name: &str) -> Scenario {
    Scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../configs")
            .join(name),
    )
    .unwrap()
}

/// What makes two scenarios the same experiment (names, files and the process
/// set aside).
fn same_experiment(a: &Scenario, b: &Scenario) {
    assert_eq!(a.path, b.path);
    assert_eq!(a.robot, b.robot);
    assert_eq!(a.plant, b.plant);
    assert_eq!(a.controllers, b.controllers);
    assert_eq!(
        (a.model_error, a.model_error_on),
        (b.model_error, b.model_error_on)
    );
    assert_eq!(
        (a.iterations, a.period, a.seed),
        (b.iterations, b.period, b.seed)
    );
    assert_eq!(a.references.as_slice(), b.references.as_slice());
}

#[test]
fn the_main_job_holds_the_reading_the_fit_wrote_and_case2_adds_the_paper_s_payload() {
    let (c1, c2) = (shipped("case1.toml"), shipped("case2.toml"));
    same_experiment(&c1, &shipped("case1-paper.toml"));
    same_experiment(&c2, &shipped("case2-paper.toml"));
    let mut c1_with_payload = c1.clone();
    c1_with_payload.plant.payload = c2.plant.payload.clone();
    same_experiment(&c1_with_payload, &c2);
    assert_eq!(c2.plant.payload.len(), 1);
    // And it is not delta-model.md's reading, which stays beside it.
    let old = shipped("case1-delta-model.toml");
    assert_eq!((old.path.out_duration, old.path.back_duration), (0.4, 0.4));
    assert_ne!(old.path, c1.path);
}
