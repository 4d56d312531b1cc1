//! The quintic's boundary values and the sampled references against the IGM.

use deltacell_model::{Delta, DeltaParams, KinematicsError};
use deltacell_trajectory::{PathError, PickPlacePath, Quintic, ReferenceTable};
use nalgebra::Vector3;

fn case1() -> PickPlacePath {
    PickPlacePath::paper()
}

#[test]
fn quintic_starts_and_ends_at_rest_on_its_boundary_values() {
    let q = Quintic {
        start: -0.15,
        end: 0.15,
        duration: 0.4,
    };
    assert_eq!(q.eval(0.0), [-0.15, 0.0, 0.0]);
    let [p, v, a] = q.eval(0.4);
    assert!((p - 0.15).abs() < 1e-15 && v.abs() < 1e-12 && a.abs() < 1e-12);
    // Midpoint by symmetry, and the peak velocity 15/8 · Δ/t_f.
    let [p, v, a] = q.eval(0.2);
    assert!(p.abs() < 1e-15 && (v - 1.875 * 0.3 / 0.4).abs() < 1e-12 && a.abs() < 1e-9);
}

#[test]
fn quintic_derivatives_match_finite_differences() {
    let q = Quintic {
        start: 0.3,
        end: -0.1,
        duration: 0.7,
    };
    let h = 1e-6;
    for k in 1..70 {
        let t = f64::from(k) * 0.01;
        let [_, v, a] = q.eval(t);
        let fd_v = (q.eval(t + h)[0] - q.eval(t - h)[0]) / (2.0 * h);
        let fd_a = (q.eval(t + h)[1] - q.eval(t - h)[1]) / (2.0 * h);
        assert!(
            (fd_v - v).abs() < 1e-7 && (fd_a - a).abs() < 1e-6,
            "t = {t}"
        );
    }
}

#[test]
fn path_goes_out_and_back_with_the_transit_hump() {
    let path = case1();
    let at = |t: f64| path.eval(t);
    assert_eq!(at(0.0).p, path.start);
    assert!((at(0.4).p - path.end).norm() < 1e-15);
    assert!((at(0.8 - 1e-12).p - path.start).norm() < 1e-9);
    assert!((at(0.2).p.z - (-0.37 + 0.04)).abs() < 1e-15);
    assert!((at(0.6).p.z - (-0.37 + 0.04)).abs() < 1e-15);
    for t in [0.0, 0.2, 0.4, 0.6] {
        let w = at(t);
        assert!(
            w.v.z.abs() < 1e-12 && w.a.z.abs() < 1e-9,
            "z at rest at {t}"
        );
    }
}

#[test]
fn references_are_the_igm_of_the_path_and_its_derivatives() {
    let robot = Delta::new(DeltaParams::default());
    let path = case1();
    let h = 1e-3;
    let table = ReferenceTable::sample(&robot, &path, h, 100.0).unwrap();
    assert_eq!(table.len(), 800);
    assert!(table.worst_condition() < 3.0, "{}", table.worst_condition());
    let refs = table.as_slice();
    for (i, r) in refs.iter().enumerate() {
        assert_eq!(r.t, i as f64 * h);
        let w = path.eval(r.t);
        assert_eq!(r.x, w.p);
        assert_eq!(r.q, robot.igm(&w.p).unwrap());
        // Forward again: Jq̇_d = ẋ_d and Jq̈_d + J̇q̇_d = ẍ_d.
        let pose = robot.pose(&r.q).unwrap();
        assert!((pose.velocity(&r.qd) - w.v).norm() < 1e-10);
        assert!((pose.jacobian() * r.qdd + pose.jdot_qdot(&r.qd) - w.a).norm() < 1e-8);
    }
    // Central differences of the sampled q_d, q̇_d against q̇_d, q̈_d.
    // Skip the quarter points, where the hump switches from rising to falling and
    // the jerk jumps (q̈_d stays continuous, its central difference does not).
    for i in (1..refs.len() - 1).filter(|i| i % 200 != 0) {
        let fd_qd = (refs[i + 1].q - refs[i - 1].q) / (2.0 * h);
        let fd_qdd = (refs[i + 1].qd - refs[i - 1].qd) / (2.0 * h);
        assert!((fd_qd - refs[i].qd).norm() < 1e-3, "q̇_d at {i}");
        assert!((fd_qdd - refs[i].qdd).norm() < 2e-1, "q̈_d at {i}");
    }
}

#[test]
fn unreachable_path_is_rejected_with_its_time_and_point() {
    let robot = Delta::new(DeltaParams::default());
    let mut path = case1();
    path.start = Vector3::new(0.0, 0.0, -0.8);
    match ReferenceTable::sample(&robot, &path, 1e-3, 100.0) {
        Err(PathError::Kinematics { t, source, .. }) => {
            assert_eq!(t, 0.0);
            assert!(matches!(source, KinematicsError::Unreachable { .. }));
        }
        other => panic!("expected an unreachable path, got {other:?}"),
    }
    // Running into the edge of the workspace is caught by the condition number
    // before the point becomes unreachable.
    path.start = Vector3::new(-0.15, 0.0, -0.37);
    path.end = Vector3::new(0.6, 0.0, -0.37);
    match ReferenceTable::sample(&robot, &path, 1e-3, 100.0) {
        Err(PathError::NearSingular { t, condition, .. }) => {
            assert!(t > 0.0 && t < 0.4 && condition > 100.0);
        }
        other => panic!("expected a near-singular path, got {other:?}"),
    }
}

#[test]
fn the_paper_printed_lengths_make_the_path_singular() {
    // Table 1 of the paper as printed: upper arm 0.380 m, forearm 0.205 m.
    let mut params = DeltaParams::default();
    params.geometry.upper_arm = 0.380;
    params.geometry.forearm = 0.205;
    let robot = Delta::new(params);
    assert!(ReferenceTable::sample(&robot, &case1(), 1e-3, 100.0).is_err());
}

#[test]
fn a_period_that_does_not_divide_the_cycle_is_rejected() {
    let robot = Delta::new(DeltaParams::default());
    assert!(matches!(
        ReferenceTable::sample(&robot, &case1(), 0.3e-3, 100.0),
        Err(PathError::Period { .. })
    ));
}
