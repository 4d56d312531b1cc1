//! Numerical properties of the model: round trips, finite differences, the
//! structure of M, C and G.

use deltacell_model::{Delta, DeltaParams, Geometry, KinematicsError, Pose};
use nalgebra::{Matrix3, Vector3};

fn robot() -> Delta {
    Delta::new(DeltaParams::default())
}

/// A grid over the working volume of the default robot (x, y in ±0.2 m, z from
/// −0.46 to −0.28 m).
fn grid() -> Vec<Vector3<f64>> {
    let mut pts = Vec::new();
    for ix in -4..=4 {
        for iy in -4..=4 {
            for iz in 0..=6 {
                pts.push(Vector3::new(
                    0.05 * f64::from(ix),
                    0.05 * f64::from(iy),
                    -0.28 - 0.03 * f64::from(iz),
                ));
            }
        }
    }
    pts
}

/// Configurations that are well inside the workspace, with a joint velocity each.
fn samples(robot: &Delta) -> Vec<(Pose, Vector3<f64>)> {
    let mut out = Vec::new();
    for (n, p) in grid().into_iter().enumerate() {
        let Ok(q) = robot.igm(&p) else { continue };
        let Ok(pose) = robot.pose(&q) else { continue };
        if pose.condition_number() > 20.0 {
            continue;
        }
        let k = n as f64;
        let qd = Vector3::new((0.7 * k).sin(), (1.3 * k).cos(), (0.4 * k + 1.0).sin()) * 3.0;
        out.push((pose, qd));
    }
    assert!(
        out.len() > 200,
        "the grid must cover the workspace: {}",
        out.len()
    );
    out
}

#[test]
fn igm_then_dgm_returns_the_point_over_the_workspace() {
    let robot = robot();
    let mut reached = 0;
    for p in grid() {
        match robot.igm(&p) {
            Ok(q) => {
                let back = robot.dgm(&q).expect("IGM output must be assemblable");
                assert!((back - p).norm() < 1e-12, "{p:?} -> {q:?} -> {back:?}");
                let q2 = robot.igm(&back).unwrap();
                assert!((q2 - q).norm() < 1e-10);
                reached += 1;
            }
            Err(e) => assert!(matches!(e, KinematicsError::Unreachable { .. })),
        }
    }
    assert!(reached > 400, "only {reached} grid points reachable");
}

#[test]
fn jacobian_matches_finite_differences_of_the_dgm() {
    let robot = robot();
    let h = 1e-6;
    for (pose, _) in samples(&robot) {
        let j = pose.jacobian();
        for c in 0..3 {
            let dq = Vector3::ith(c, h);
            let fd = (robot.dgm(&(pose.q + dq)).unwrap() - robot.dgm(&(pose.q - dq)).unwrap())
                / (2.0 * h);
            let err = (fd - j.column(c)).norm();
            assert!(err < 1e-7 * (1.0 + j.norm()), "column {c}: {err}");
        }
    }
}

#[test]
fn jacobian_derivative_matches_finite_differences_of_j() {
    let robot = robot();
    let h = 1e-6;
    for (pose, qd) in samples(&robot) {
        let plus = robot.pose(&(pose.q + qd * h)).unwrap();
        let minus = robot.pose(&(pose.q - qd * h)).unwrap();
        let fd = (plus.jacobian() - minus.jacobian()) / (2.0 * h);
        let jdot = pose.jacobian_dot(&qd);
        assert!(
            (fd - jdot).norm() < 1e-6 * (1.0 + jdot.norm()),
            "{fd} vs {jdot}"
        );
        assert!((jdot * qd - pose.jdot_qdot(&qd)).norm() < 1e-10 * (1.0 + jdot.norm()));
    }
}

#[test]
fn joint_rates_invert_platform_rates() {
    let robot = robot();
    for (pose, qd) in samples(&robot) {
        let pd = pose.velocity(&qd);
        assert!((pose.joint_velocity(&pd) - qd).norm() < 1e-10);
        let qdd = Vector3::new(2.0, -5.0, 1.5);
        let pdd = pose.jacobian() * qdd + pose.jdot_qdot(&qd);
        assert!((pose.joint_acceleration(&pdd, &qd) - qdd).norm() < 1e-9);
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let robot = robot();
    for (pose, _) in samples(&robot) {
        let m = robot.mass_matrix(&pose);
        assert!((m - m.transpose()).norm() < 1e-15);
        let eig = m.symmetric_eigenvalues();
        assert!(eig.min() >= robot.arm_inertia() * (1.0 - 1e-12), "{eig}");
    }
}

#[test]
fn mdot_minus_two_c_is_skew_symmetric() {
    let robot = robot();
    let h = 1e-6;
    for (pose, qd) in samples(&robot) {
        let mp = robot.mass_matrix(&robot.pose(&(pose.q + qd * h)).unwrap());
        let mm = robot.mass_matrix(&robot.pose(&(pose.q - qd * h)).unwrap());
        let mdot = (mp - mm) / (2.0 * h);
        let c = robot.coriolis_matrix(&pose, &qd);
        let n: Matrix3<f64> = mdot - c * 2.0;
        assert!(
            (n + n.transpose()).norm() < 1e-6 * (1.0 + mdot.norm()),
            "{n}"
        );
        assert!((c * qd - robot.coriolis(&pose, &qd)).norm() < 1e-12 * (1.0 + c.norm()));
    }
}

#[test]
fn gravity_is_the_gradient_of_the_potential() {
    let robot = robot();
    let h = 1e-6;
    for (pose, _) in samples(&robot) {
        let g = robot.gravity(&pose);
        for c in 0..3 {
            let dq = Vector3::ith(c, h);
            let vp = robot.potential_energy(&robot.pose(&(pose.q + dq)).unwrap());
            let vm = robot.potential_energy(&robot.pose(&(pose.q - dq)).unwrap());
            let fd = (vp - vm) / (2.0 * h);
            assert!((fd - g[c]).abs() < 1e-7, "dV/dq{c} = {fd}, G = {}", g[c]);
        }
    }
}

#[test]
fn nominal_model_is_the_actual_one_scaled() {
    let actual = robot();
    let nominal = Delta::new(DeltaParams::default().scaled(0.9));
    for (pose, qd) in samples(&actual).into_iter().take(20) {
        let pn = nominal.pose(&pose.q).unwrap();
        assert!((nominal.mass_matrix(&pn) - actual.mass_matrix(&pose) * 0.9).norm() < 1e-14);
        assert!((nominal.coriolis(&pn, &qd) - actual.coriolis(&pose, &qd) * 0.9).norm() < 1e-12);
        assert!((nominal.gravity(&pn) - actual.gravity(&pose) * 0.9).norm() < 1e-14);
    }
}

#[test]
fn unreachable_points_are_errors_not_nan() {
    let robot = robot();
    for p in [
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(0.6, 0.0, -0.3),
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(0.0, 0.5, -0.3),
    ] {
        assert!(
            matches!(robot.igm(&p), Err(KinematicsError::Unreachable { .. })),
            "{p}"
        );
    }
    assert_eq!(
        robot.igm(&Vector3::new(f64::NAN, 0.0, -0.3)),
        Err(KinematicsError::NonFinite)
    );
    // Over all of joint space the DGM either closes every loop or says why not.
    let l = robot.params().geometry.forearm;
    let mut not_assemblable = 0;
    for a in -6..=6 {
        for b in -6..=6 {
            for c in -6..=6 {
                let q = Vector3::new(f64::from(a), f64::from(b), f64::from(c)) * 0.5;
                match robot.dgm(&q) {
                    Ok(p) => {
                        for i in 0..3 {
                            let e = robot.elbow(i, q[i]);
                            assert!(((p - e).norm() - l).abs() < 1e-9, "{q} -> {p}");
                        }
                    }
                    Err(KinematicsError::NotAssemblable) => not_assemblable += 1,
                    Err(e) => assert!(matches!(e, KinematicsError::ParallelSingularity), "{e}"),
                }
            }
        }
    }
    assert!(not_assemblable > 0);
    assert_eq!(
        robot.dgm(&Vector3::new(0.1, f64::INFINITY, 0.1)),
        Err(KinematicsError::NonFinite)
    );
}

#[test]
fn platform_in_the_elbow_plane_is_a_parallel_singularity() {
    // L = 0.3, l = 0.25, R' = 0.1: with every q = 60° the elbows lie on a horizontal
    // circle of radius R' + L cos q = l around the platform centre.
    let params = DeltaParams {
        geometry: Geometry {
            upper_arm: 0.3,
            forearm: 0.25,
            radius_offset: 0.1,
        },
        ..DeltaParams::default()
    };
    let robot = Delta::new(params);
    let q = Vector3::repeat(60f64.to_radians());
    let p = Vector3::new(0.0, 0.0, -0.3 * q[0].sin());
    assert_eq!(
        robot.pose_at(&q, &p).unwrap_err(),
        KinematicsError::ParallelSingularity
    );
    assert!(robot.dgm(&q).is_err());
}

#[test]
fn stretched_arm_is_a_boundary_singularity() {
    let robot = robot();
    // Arm 1 stretched straight: forearm along the upper arm.
    let g = robot.params().geometry;
    let q1 = 0.5_f64;
    let dir = Vector3::new(q1.cos(), 0.0, -q1.sin());
    let p = Vector3::new(g.radius_offset, 0.0, 0.0) + dir * (g.upper_arm + g.forearm);
    let q = Vector3::new(q1, 0.0, 0.0);
    assert!(matches!(
        robot.pose_at(&q, &p),
        Err(KinematicsError::BoundarySingularity { arm: 1 })
    ));
}
