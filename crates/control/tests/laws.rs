//! Each control law against its equation, sample by sample, and the gain check.

use deltacell_control::gains::{TheoremConstants, check};
use deltacell_control::{
    ControlError, Controller, JointState, MbIlc, MbIlcGains, PdIlc, PdIlcGains, Pid, PidGains,
    Robust,
};
use deltacell_model::{Delta, DeltaParams};
use deltacell_trajectory::Reference;
use nalgebra::Vector3;

fn reference(robot: &Delta) -> Reference {
    let x = Vector3::new(0.03, -0.02, -0.37);
    Reference {
        t: 0.0,
        q: robot.igm(&x).unwrap(),
        qd: Vector3::new(0.5, -0.2, 0.1),
        qdd: Vector3::zeros(),
        x,
    }
}

fn state(r: &Reference, dq: f64, dqd: f64) -> JointState {
    JointState {
        q: r.q - Vector3::new(dq, -0.5 * dq, 0.25 * dq),
        qd: r.qd - Vector3::new(dqd, 0.3 * dqd, -dqd),
    }
}

#[test]
fn mbilc_first_iteration_is_the_inertia_weighted_pd() {
    let nominal = Delta::new(DeltaParams::default().scaled(0.9));
    let g = MbIlcGains::paper();
    let mut c = MbIlc::new(g, nominal, 4);
    let r = reference(&nominal);
    let s = state(&r, 0.01, 0.2);
    c.begin_iteration(1);
    let tau = c.step(0, &s, &r).unwrap();
    let (e, ed) = (r.q - s.q, r.qd - s.qd);
    let m = nominal.mass_matrix(&nominal.pose(&s.q).unwrap());
    let expected = m * (g.kp.component_mul(&e) + g.kd.component_mul(&ed));
    assert!((tau - expected).norm() < 1e-12 * expected.norm());
}

#[test]
fn mbilc_learns_eq5_with_the_robust_term() {
    let nominal = Delta::new(DeltaParams::default().scaled(0.9));
    for robust in [Robust::Sign, Robust::Saturation { width: 0.05 }] {
        let g = MbIlcGains {
            mu: 0.7,
            robust,
            ..MbIlcGains::paper()
        };
        let mut c = MbIlc::new(g, nominal, 4);
        let r = reference(&nominal);
        let (s1, s2) = (state(&r, 0.01, 0.2), state(&r, 0.004, -0.01));
        c.begin_iteration(1);
        c.step(0, &s1, &r).unwrap();
        c.begin_iteration(2);
        let tau = c.step(0, &s2, &r).unwrap();
        let (e1, ed1) = (r.q - s1.q, r.qd - s1.qd);
        let (e2, ed2) = (r.q - s2.q, r.qd - s2.qd);
        let z1 = ed1 + e1 * g.zeta;
        let z2 = ed2 + e2 * g.zeta;
        let phi = (z2 - z1).map(|x| match robust {
            Robust::Sign => x.signum(),
            Robust::Saturation { width } => (x / width).clamp(-1.0, 1.0),
        });
        let u2 = g.lambda.component_mul(&e1) + g.gamma.component_mul(&ed1) + phi * g.mu;
        let m = nominal.mass_matrix(&nominal.pose(&s2.q).unwrap());
        let expected = m * (g.kp.component_mul(&e2) + g.kd.component_mul(&ed2) + u2);
        assert!(
            (tau - expected).norm() < 1e-12 * expected.norm(),
            "{robust:?}"
        );
    }
}

#[test]
fn pdilc_adds_the_last_iteration_errors_to_its_feedforward() {
    let robot = Delta::new(DeltaParams::default());
    let g = PdIlcGains::paper();
    let mut c = PdIlc::new(g, 2);
    let r = reference(&robot);
    let s = state(&r, 0.02, 0.1);
    let (e, ed) = (r.q - s.q, r.qd - s.qd);
    let pd = g.kp.component_mul(&e) + g.kd.component_mul(&ed);
    let u = g.lambda.component_mul(&e) + g.gamma.component_mul(&ed);
    let mut taus = Vec::new();
    for k in 1..=3 {
        c.begin_iteration(k);
        taus.push(c.step(0, &s, &r).unwrap());
    }
    // The same error every iteration: u grows by Λq̃ + Γq̃̇ each time.
    for (k, tau) in taus.iter().enumerate() {
        assert!(
            (tau - (pd + u * k as f64)).norm() < 1e-12,
            "iteration {}",
            k + 1
        );
    }
}

#[test]
fn pid_integrates_within_an_iteration_and_forgets_between() {
    let robot = Delta::new(DeltaParams::default());
    let g = PidGains::paper();
    let h = 1e-3;
    let mut c = Pid::new(g, h);
    let r = reference(&robot);
    let s = state(&r, 0.02, 0.0);
    let e = r.q - s.q;
    let ed = r.qd - s.qd;
    let mut first = Vec::new();
    for k in 1..=2 {
        c.begin_iteration(k);
        let taus: Vec<_> = (0..3).map(|i| c.step(i, &s, &r).unwrap()).collect();
        for (i, tau) in taus.iter().enumerate() {
            let expected = g.kp.component_mul(&e)
                + g.kd.component_mul(&ed)
                + g.ki.component_mul(&(e * h * (i + 1) as f64));
            assert!((tau - expected).norm() < 1e-12);
        }
        if k == 1 {
            first = taus;
        } else {
            assert_eq!(first, taus, "PID must not carry anything across iterations");
        }
    }
}

#[test]
fn controllers_refuse_non_finite_inputs_and_samples_beyond_their_memory() {
    let nominal = Delta::new(DeltaParams::default().scaled(0.9));
    let r = reference(&nominal);
    let mut bad = state(&r, 0.0, 0.0);
    bad.qd.y = f64::NAN;
    let mut mbilc = MbIlc::new(MbIlcGains::paper(), nominal, 2);
    let mut pdilc = PdIlc::new(PdIlcGains::paper(), 2);
    let mut pid = Pid::new(PidGains::paper(), 1e-3);
    let all: [&mut dyn Controller; 3] = [&mut mbilc, &mut pdilc, &mut pid];
    for c in all {
        c.begin_iteration(1);
        assert_eq!(c.step(0, &bad, &r), Err(ControlError::NonFinite));
    }
    let ok = state(&r, 0.0, 0.0);
    assert_eq!(
        mbilc.step(2, &ok, &r),
        Err(ControlError::SampleOutOfRange {
            index: 2,
            capacity: 2
        })
    );
    assert!(matches!(
        pdilc.step(5, &ok, &r),
        Err(ControlError::SampleOutOfRange {
            index: 5,
            capacity: 2
        })
    ));
    // Joints that cannot be assembled: the nominal model says so.
    let wild = JointState {
        q: Vector3::new(-3.0, -1.5, 0.5),
        qd: Vector3::zeros(),
    };
    assert!(matches!(
        mbilc.step(0, &wild, &r),
        Err(ControlError::Model(_))
    ));
}

#[test]
fn gain_check_detects_a_broken_structure_and_a_small_mu() {
    let c = TheoremConstants::paper();
    let paper = check(&MbIlcGains::paper(), &c);
    let by_id = |r: &deltacell_control::gains::GainReport, id: &str| {
        r.conditions.iter().find(|x| x.id == id).unwrap().clone()
    };
    assert!(by_id(&paper, "10").holds);
    // (15) needs μ > 2 l_d / α + γ.
    let need = 2.0 * c.l_d / c.alpha + c.gamma_margin;
    assert!(!by_id(&paper, "15").holds);
    let big_mu = check(
        &MbIlcGains {
            mu: need + 1e-3,
            ..MbIlcGains::paper()
        },
        &c,
    );
    assert!(by_id(&big_mu, "15").holds);
    assert!((by_id(&big_mu, "15").margin - 1e-3).abs() < 1e-9);
    // K_p ≠ ζ K_d breaks (10).
    let broken = check(
        &MbIlcGains {
            kp: Vector3::repeat(500.0),
            ..MbIlcGains::paper()
        },
        &c,
    );
    assert!(!by_id(&broken, "10").holds);
    // (14) is 4AB ≥ C² computed from A, B, C.
    let c14 = by_id(&paper, "14");
    assert_eq!(
        c14.margin,
        4.0 * paper.big_a * paper.big_b - paper.big_c.powi(2)
    );
}

/// Builds a fresh controller.
type MakeLaw = dyn Fn() -> Box<dyn Controller>;

/// A sample the plant skipped in iteration 2 leaves its learning slot as
/// iteration 1 left it: iteration 3 learns at that sample exactly as iteration 2
/// would have, for both learning laws; other samples learn on.
#[test]
fn a_skipped_sample_keeps_the_last_measured_iterations_learning() {
    let nominal = Delta::new(DeltaParams::default().scaled(0.9));
    let r = reference(&nominal);
    let (s1, s2, s3) = (
        state(&r, 0.01, 0.2),
        state(&r, 0.004, -0.01),
        state(&r, -0.002, 0.05),
    );
    let laws: [(&str, Box<MakeLaw>); 2] = [
        (
            "mbilc",
            Box::new(move || {
                Box::new(MbIlc::new(
                    MbIlcGains {
                        mu: 0.7,
                        ..MbIlcGains::paper()
                    },
                    nominal,
                    4,
                ))
            }),
        ),
        (
            "pdilc",
            Box::new(|| Box::new(PdIlc::new(PdIlcGains::paper(), 4))),
        ),
    ];
    for (name, make) in laws {
        // Skipped in iteration 2, measured in iteration 3.
        let mut skipping = make();
        skipping.begin_iteration(1);
        skipping.step(1, &s1, &r).unwrap();
        skipping.begin_iteration(2);
        skipping.warm(1);
        skipping.skip(1);
        skipping.begin_iteration(3);
        let after_skip = skipping.step(1, &s3, &r).unwrap();
        // Measured in iteration 1, then the same state in iteration 2.
        let mut plain = make();
        plain.begin_iteration(1);
        plain.step(1, &s1, &r).unwrap();
        plain.begin_iteration(2);
        let second = plain.step(1, &s3, &r).unwrap();
        assert_eq!(after_skip, second, "{name}");
        // Had iteration 2 measured s2 there, iteration 3 would differ.
        let mut measured = make();
        measured.begin_iteration(1);
        measured.step(1, &s1, &r).unwrap();
        measured.begin_iteration(2);
        measured.step(1, &s2, &r).unwrap();
        measured.begin_iteration(3);
        assert_ne!(measured.step(1, &s3, &r).unwrap(), after_skip, "{name}");
    }
}

#[test]
fn pdilc_learning_from_the_current_error_adds_it_at_once_and_keeps_it() {
    use deltacell_control::LearnFrom;
    let robot = Delta::new(DeltaParams::default());
    let g = PdIlcGains {
        learn_from: LearnFrom::Current,
        ..PdIlcGains::paper()
    };
    let mut c = PdIlc::new(g, 4);
    let r = reference(&robot);
    let (s1, s2) = (state(&r, 0.01, 0.2), state(&r, -0.004, 0.05));
    let pd = |s: &JointState| {
        let (e, ed) = (r.q - s.q, r.qd - s.qd);
        (
            g.kp.component_mul(&e) + g.kd.component_mul(&ed),
            g.lambda.component_mul(&e) + g.gamma.component_mul(&ed),
        )
    };
    // k = 1: u_1 = u_0 + Λq̃_1 + Γq̃̇_1 with u_0 = 0, in this very sample.
    c.begin_iteration(1);
    let tau1 = c.step(0, &s1, &r).unwrap();
    let (fb1, learn1) = pd(&s1);
    assert!((tau1 - (fb1 + learn1)).norm() < 1e-12);
    // k = 2: u_2 = u_1 + Λq̃_2 + Γq̃̇_2.
    c.begin_iteration(2);
    let tau2 = c.step(0, &s2, &r).unwrap();
    let (fb2, learn2) = pd(&s2);
    assert!((tau2 - (fb2 + learn1 + learn2)).norm() < 1e-12);
}

#[test]
fn baselines_with_gravity_compensation_add_the_nominal_gravity_torque() {
    let nominal = Delta::new(DeltaParams::default().scaled(0.9));
    let r = reference(&nominal);
    let s = state(&r, 0.01, 0.2);
    let g_n = nominal.gravity(&nominal.pose(&s.q).unwrap());
    assert!(g_n.norm() > 0.1, "{g_n}");
    let mut plain = Pid::new(PidGains::paper(), 1e-3);
    let mut comp = Pid::new(PidGains::paper(), 1e-3).with_gravity(nominal);
    plain.begin_iteration(1);
    comp.begin_iteration(1);
    let d = comp.step(0, &s, &r).unwrap() - plain.step(0, &s, &r).unwrap();
    assert!((d - g_n).norm() < 1e-12, "{d} vs {g_n}");
    let mut plain = PdIlc::new(PdIlcGains::paper(), 2);
    let mut comp = PdIlc::new(PdIlcGains::paper(), 2).with_gravity(nominal);
    plain.begin_iteration(1);
    comp.begin_iteration(1);
    let d = comp.step(0, &s, &r).unwrap() - plain.step(0, &s, &r).unwrap();
    assert!((d - g_n).norm() < 1e-12, "{d} vs {g_n}");
}
