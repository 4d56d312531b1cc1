//! The plant: energy, limits, refusals, payload and the seeded disturbance.

use deltacell_model::{Delta, DeltaParams};
use deltacell_sim::{PayloadStep, Plant, PlantConfig, PlantError, period_times};
use nalgebra::Vector3;

fn config() -> PlantConfig {
    PlantConfig::default()
}

fn start(robot: &Delta) -> Vector3<f64> {
    robot.igm(&Vector3::new(0.02, 0.01, -0.37)).unwrap()
}

#[test]
fn energy_is_conserved_without_torque_and_disturbance() {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let mut cfg = config();
    cfg.disturbance.amplitude = 0.0;
    let mut plant = Plant::new(params, cfg);
    plant.begin_iteration(1, start(&robot), Vector3::new(0.8, -0.5, 0.3));
    let e0 = plant.energy().unwrap();
    let q0 = plant.state().q;
    let mut worst: f64 = 0.0;
    for _ in 0..200 {
        plant.step(&Vector3::zeros()).unwrap();
        worst = worst.max((plant.energy().unwrap() - e0).abs());
    }
    // It moved (falls and swings) yet kept its energy: RK4 at 0.1 ms over 0.2 s.
    assert!(
        (plant.state().q - q0).norm() > 0.05,
        "{}",
        (plant.state().q - q0).norm()
    );
    eprintln!("energy drift over 0.2 s: {worst:e} J (E0 = {e0} J)");
    assert!(worst < 1e-12, "energy drift {worst} J of {e0} J");
}

#[test]
fn gravity_does_the_work_the_torque_does_not() {
    // Held still by the gravity torque, the robot stays put.
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let mut cfg = config();
    cfg.disturbance.amplitude = 0.0;
    let mut plant = Plant::new(params, cfg);
    let q0 = start(&robot);
    plant.begin_iteration(1, q0, Vector3::zeros());
    let hold = robot.gravity(&robot.pose(&q0).unwrap());
    for _ in 0..100 {
        plant.step(&hold).unwrap();
    }
    assert!((plant.state().q - q0).norm() < 1e-12);
}

#[test]
fn commands_beyond_the_limit_are_clipped_and_flagged() {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let mut plant = Plant::new(params, config());
    plant.begin_iteration(1, start(&robot), Vector3::zeros());
    let a = plant.step(&Vector3::new(80.0, -1.0, -70.0)).unwrap();
    assert!(a.limited);
    assert_eq!(a.torque, Vector3::new(50.0, -1.0, -50.0));
    let b = plant.step(&Vector3::new(1.0, 2.0, 3.0)).unwrap();
    assert!(!b.limited);
    assert_eq!(b.torque, Vector3::new(1.0, 2.0, 3.0));
}

#[test]
fn a_non_finite_command_is_refused_before_anything_moves() {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let mut plant = Plant::new(params, config());
    plant.begin_iteration(1, start(&robot), Vector3::zeros());
    plant.step(&Vector3::zeros()).unwrap();
    let before = *plant.state();
    let err = plant.step(&Vector3::new(0.0, f64::NAN, 0.0)).unwrap_err();
    assert!(matches!(err, PlantError::NonFiniteCommand(_)));
    assert_eq!(*plant.state(), before);
    assert!(plant.step(&Vector3::new(f64::INFINITY, 0.0, 0.0)).is_err());
    assert_eq!(*plant.state(), before);
}

#[test]
fn payload_schedule_is_inclusive_and_changes_the_platform_mass() {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let mut cfg = config();
    cfg.payload = vec![PayloadStep {
        from_iteration: 30,
        to_iteration: 90,
        mass: 0.2,
    }];
    assert_eq!(cfg.payload_at(29), 0.0);
    assert_eq!(cfg.payload_at(30), 0.2);
    assert_eq!(cfg.payload_at(90), 0.2);
    assert_eq!(cfg.payload_at(91), 0.0);
    let mut plant = Plant::new(params, cfg);
    let base = plant.robot().platform_mass();
    plant.begin_iteration(30, start(&robot), Vector3::zeros());
    assert!((plant.robot().platform_mass() - base - 0.2).abs() < 1e-15);
    plant.begin_iteration(91, start(&robot), Vector3::zeros());
    assert_eq!(plant.robot().platform_mass(), base);
}

#[test]
fn disturbance_is_drawn_per_iteration_from_the_seed() {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let draws = |seed: u64| {
        let mut cfg = config();
        cfg.seed = seed;
        let mut plant = Plant::new(params, cfg);
        (1..=20)
            .map(|k| {
                plant.begin_iteration(k, start(&robot), Vector3::zeros());
                plant.disturbance_scale()
            })
            .collect::<Vec<f64>>()
    };
    let (a, b, c) = (draws(1), draws(1), draws(2));
    assert_eq!(a, b);
    assert_ne!(a, c);
    assert!(a.iter().all(|r| (0.0..1.0).contains(r)));
    // It varies from iteration to iteration, and d(t) = 0.2 ρ sin(2πt).
    assert!(a.windows(2).any(|w| w[0] != w[1]));
    let mut plant = Plant::new(params, config());
    plant.begin_iteration(1, start(&robot), Vector3::zeros());
    let rho = plant.disturbance_scale();
    assert!((plant.disturbance(0.25) - 0.2 * rho).abs() < 1e-15);
    assert!(plant.disturbance(0.5).abs() < 1e-15);
}

#[test]
fn a_period_probe_times_every_period_restarts_at_q0_and_names_the_first_refusal() {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let q0 = start(&robot);
    let hold = robot.gravity(&robot.pose(&q0).unwrap());
    let mut plant = Plant::new(params, config());
    // 7 periods, restarted every 3: iterations 1, 2, 3; the last one 1 period in.
    let (times, refused) = period_times(&mut plant, q0, &hold, 7, 3);
    assert_eq!(times.len(), 7);
    assert!(times.iter().all(|&ns| ns > 0), "{times:?}");
    assert!(refused.is_none(), "{refused:?}");
    assert_eq!((plant.state().k, plant.state().i), (3, 1));
    // A command the plant refuses: every period is still timed, the first refusal
    // is the one named.
    let (times, refused) = period_times(&mut plant, q0, &Vector3::new(f64::NAN, 0.0, 0.0), 4, 4);
    assert_eq!(times.len(), 4);
    assert!(
        matches!(refused, Some(PlantError::NonFiniteCommand(_))),
        "{refused:?}"
    );
}

#[test]
fn the_disturbance_is_drawn_once_per_iteration_or_afresh_every_sample() {
    use deltacell_sim::Draw;
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let scales = |draw: Draw| {
        let mut cfg = config();
        cfg.disturbance.draw = draw;
        let mut plant = Plant::new(params, cfg);
        let mut seen = Vec::new();
        for k in 1..=2 {
            plant.begin_iteration(k, start(&robot), Vector3::zeros());
            for _ in 0..5 {
                plant.step(&Vector3::zeros()).unwrap();
                // The ρ the period just integrated was disturbed with.
                seen.push(plant.disturbance_scale());
            }
        }
        seen
    };
    let per_iteration = scales(Draw::PerIteration);
    assert!(per_iteration[..5].iter().all(|r| *r == per_iteration[0]));
    assert!(per_iteration[5..].iter().all(|r| *r == per_iteration[5]));
    assert_ne!(per_iteration[0], per_iteration[5]);
    let per_sample = scales(Draw::PerSample);
    // Period 0 of iteration 1 has the iteration's draw; after it, a new one each.
    assert_eq!(per_sample[0], per_iteration[0]);
    for w in per_sample.windows(2) {
        assert_ne!(w[0], w[1]);
    }
    assert!(per_sample.iter().all(|r| (0.0..1.0).contains(r)));
}
