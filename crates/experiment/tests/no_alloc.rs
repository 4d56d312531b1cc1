//! The per-cycle path allocates nothing: a counting global allocator around the
//! controller step (and its skip and warm), the plant step and the recorder, after
//! one warm-up iteration.

#[path = "../../../tests/support/counting_alloc.rs"]
mod counting_alloc;

use counting_alloc::counted;

use deltacell_control::{
    AnyController, Controller, JointState, MbIlc, MbIlcGains, PdIlc, PdIlcGains, Pid, PidGains,
    Robust,
};
use deltacell_model::{Delta, DeltaParams};
use deltacell_sim::{Plant, PlantConfig};
use deltacell_trajectory::{PickPlacePath, ReferenceTable};

#[test]
fn controller_and_plant_steps_allocate_nothing() {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let nominal = Delta::new(params.scaled(0.9));
    let path = PickPlacePath::paper();
    let table = ReferenceTable::sample(&robot, &path, 1e-3, 100.0).unwrap();
    let n = table.len();
    let controllers = [
        AnyController::MbIlc(MbIlc::new(MbIlcGains::paper(), nominal, n)),
        AnyController::MbIlc(MbIlc::new(
            MbIlcGains {
                robust: Robust::Sign,
                ..MbIlcGains::paper()
            },
            nominal,
            n,
        )),
        AnyController::Pid(Pid::new(PidGains::paper(), 1e-3)),
        AnyController::PdIlc(PdIlc::new(PdIlcGains::paper(), n)),
        // The readings: gravity-compensating baselines, the current-iteration
        // update (the plant below draws its disturbance every period).
        AnyController::Pid(Pid::new(PidGains::paper(), 1e-3).with_gravity(nominal)),
        AnyController::PdIlc(
            PdIlc::new(
                PdIlcGains {
                    learn_from: deltacell_control::LearnFrom::Current,
                    ..PdIlcGains::paper()
                },
                n,
            )
            .with_gravity(nominal),
        ),
    ];
    // Sanity check of the counter itself: it sees an allocation.
    let (_, seen) = counted(|| vec![1u8; 16]);
    assert_eq!(seen, 1);

    for mut controller in controllers {
        let mut cfg = PlantConfig {
            seed: 3,
            ..PlantConfig::default()
        };
        cfg.disturbance.draw = deltacell_sim::Draw::PerSample;
        let mut plant = Plant::new(params, cfg);
        let mut recorder = deltacell_report::Recorder::new(robot, &[2], 3, n);
        for k in 1..=3u32 {
            let start = table.as_slice()[0];
            plant.begin_iteration(k, start.q, start.qd);
            controller.begin_iteration(k);
            let (steps, allocations) = counted(|| {
                let mut steps = 0;
                let mut held = nalgebra::Vector3::zeros();
                for (i, r) in table.as_slice().iter().enumerate() {
                    let s = *plant.state();
                    // Iteration 2 has overruns: every 7th sample skipped, the last
                    // command held, the learning slot kept.
                    let skipped = k == 2 && i % 7 == 3;
                    controller.warm(i);
                    let tau = if skipped {
                        controller.skip(i);
                        held
                    } else {
                        controller
                            .step(i, &JointState { q: s.q, qd: s.qd }, r)
                            .unwrap()
                    };
                    held = tau;
                    let applied = plant.step(&tau).unwrap();
                    recorder
                        .sample(&deltacell_run_folder::SampleRecord {
                            k,
                            i,
                            t: s.t,
                            q_ref: r.q,
                            x_ref: r.x,
                            q: s.q,
                            tau: applied.torque,
                            limited: applied.limited,
                            skipped,
                        })
                        .unwrap();
                    steps += 1;
                }
                recorder.end_iteration(k);
                steps
            });
            assert_eq!(steps, n);
            assert_eq!(
                allocations, 0,
                "{controller:?}: {allocations} allocations in iteration {k}"
            );
        }
    }
}
