//! Criterion benches of the numeric kernels and of one cycle of each side of the
//! loop: `cargo bench -p deltacell-sim --bench kernels`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use deltacell_control::{
    Controller, JointState, MbIlc, MbIlcGains, PdIlc, PdIlcGains, Pid, PidGains,
};
use deltacell_model::{Delta, DeltaParams};
use deltacell_sim::{Plant, PlantConfig};
use deltacell_trajectory::{PickPlacePath, ReferenceTable};
use nalgebra::Vector3;

fn table(robot: &Delta) -> ReferenceTable {
    let path = PickPlacePath::paper();
    ReferenceTable::sample(robot, &path, 1e-3, 100.0).unwrap()
}

fn model(c: &mut Criterion) {
    let robot = Delta::new(DeltaParams::default());
    let p = Vector3::new(0.05, -0.03, -0.36);
    let q = robot.igm(&p).unwrap();
    let qd = Vector3::new(1.0, -2.0, 0.5);
    let pose = robot.pose(&q).unwrap();
    let mut g = c.benchmark_group("model");
    g.bench_function("igm", |b| b.iter(|| robot.igm(black_box(&p))));
    g.bench_function("dgm", |b| b.iter(|| robot.dgm(black_box(&q))));
    g.bench_function("pose (dgm + jacobian)", |b| {
        b.iter(|| robot.pose(black_box(&q)))
    });
    g.bench_function("mass_matrix", |b| {
        b.iter(|| robot.mass_matrix(black_box(&pose)))
    });
    g.bench_function("forward_dynamics", |b| {
        b.iter(|| {
            robot.forward_dynamics(
                black_box(&pose),
                black_box(&qd),
                black_box(&Vector3::zeros()),
            )
        })
    });
    g.finish();
}

/// Drives a controller through the Case 1 reference, one sample per call, with the
/// measured state slightly off the reference (so every term is exercised).
fn bench_controller(
    c: &mut Criterion,
    name: &str,
    mut ctl: impl Controller,
    refs: &ReferenceTable,
) {
    let n = refs.len();
    let mut i = 0;
    let mut k = 1;
    ctl.begin_iteration(k);
    c.bench_function(name, |b| {
        b.iter(|| {
            if i == n {
                i = 0;
                k += 1;
                ctl.begin_iteration(k);
            }
            let r = &refs.as_slice()[i];
            let s = JointState {
                q: r.q + Vector3::repeat(1e-3),
                qd: r.qd - Vector3::repeat(1e-2),
            };
            let tau = ctl.step(i, black_box(&s), black_box(r));
            i += 1;
            tau
        });
    });
}

fn controllers(c: &mut Criterion) {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let refs = table(&robot);
    let nominal = Delta::new(params.scaled(0.9));
    let n = refs.len();
    bench_controller(
        c,
        "controller/mbilc step (with M_n(q): dgm, J)",
        MbIlc::new(MbIlcGains::paper(), nominal, n),
        &refs,
    );
    bench_controller(
        c,
        "controller/pid step",
        Pid::new(PidGains::paper(), 1e-3),
        &refs,
    );
    bench_controller(
        c,
        "controller/pdilc step",
        PdIlc::new(PdIlcGains::paper(), n),
        &refs,
    );
}

fn plant(c: &mut Criterion) {
    let params = DeltaParams::default();
    let robot = Delta::new(params);
    let q0 = robot.igm(&Vector3::new(0.0, 0.0, -0.37)).unwrap();
    let hold = robot.gravity(&robot.pose(&q0).unwrap());
    let mut plant = Plant::new(params, PlantConfig::default());
    let mut k = 1;
    plant.begin_iteration(k, q0, Vector3::zeros());
    c.bench_function("plant/one period (10 RK4 substeps)", |b| {
        b.iter(|| {
            // The disturbance moves it slowly; restart before it drifts far.
            if plant.state().i == 800 {
                k += 1;
                plant.begin_iteration(k, q0, Vector3::zeros());
            }
            plant.step(black_box(&hold))
        });
    });
}

criterion_group!(benches, model, controllers, plant);
criterion_main!(benches);
