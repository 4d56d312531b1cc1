//! Throughput of `run.mcap`'s writer (CDR payloads, zstd chunks, one chunk per
//! iteration): samples per second into the [`Recorder`], against the 10 kHz cell's
//! sample rate (5 topics × 10 000 cycles/s = 50 000 samples/s).
//!
//! `cargo bench -p deltacell-benches --bench record_write`. One element is one sample;
//! each cycle writes five (state, setpoint, command, applied and a status, as if
//! every role reported every cycle: heartbeats really come every 10 ms). The
//! payloads are of a realtime run (timing fields included: the larger kind), with
//! values that move every cycle and full-precision mantissas.

use std::hint::black_box;
use std::io::Cursor;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use deltacell_msgs::{Applied, Command, PlantState, Role, RoleState, Setpoint, Stamp, Status};
use deltacell_record::{Header, Recorder, RunStart, Timeline};

/// One second of the 10 kHz cell.
const CYCLES: u64 = 10_000;
/// Samples per iteration of the 10 kHz config (0.8 s).
const N: u64 = 8_000;

/// A deterministic noise in [−0.5, 0.5) (splitmix64).
fn noise(x: u64) -> f64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

fn vec3(n: u64, scale: f64, phase: f64) -> [f64; 3] {
    let t = n as f64 * 1e-4;
    std::array::from_fn(|j| {
        scale * (std::f64::consts::TAU * t / 0.8 + phase + j as f64).sin()
            + 1e-6 * scale * noise(n * 8 + j as u64)
    })
}

fn write_cycles(rec: &mut Recorder<Cursor<Vec<u8>>>, cycles: u64) {
    let mut status = Status {
        role: Role::Plant,
        state: RoleState::Running,
        ..Status::default()
    };
    for n in 0..cycles {
        let stamp = Stamp {
            cycle: n,
            seq: n,
            time_ns: 1_000_000_000 + n * 100_000,
            iteration: (n / N) as u32 + 1,
            sample: (n % N) as u32,
            run: 0,
            reserved: 0,
        };
        let t = (n % N) as f64 * 1e-4;
        rec.state(&PlantState {
            stamp,
            t,
            q: vec3(n, 0.5, 0.0),
            qd: vec3(n, 2.0, 0.3),
            wake_late_ns: (noise(n) * 20_000.0) as i64,
            skipped: 0,
            reserved: 0,
        });
        rec.setpoint(&Setpoint {
            stamp,
            t,
            q: vec3(n, 0.5, 0.01),
            qd: vec3(n, 2.0, 0.31),
            qdd: vec3(n, 20.0, 0.6),
            x: vec3(n, 0.15, 0.9),
        });
        rec.command(&Command {
            stamp,
            tau: vec3(n, 20.0, 1.2),
            compute_ns: 2_000 + (noise(n + 1) * 500.0) as u64,
        });
        rec.applied(&Applied {
            stamp,
            tau: vec3(n, 20.0, 1.2),
            round_trip_ns: 12_000 + (noise(n + 2) * 4_000.0) as u64,
            command_sent_ns: stamp.time_ns + 8_000,
            ..Applied::default()
        });
        status.seq = n;
        status.time_ns = stamp.time_ns;
        status.cycle = n;
        rec.status(&status);
        if (n + 1) % N == 0 {
            rec.end_iteration((n / N) as u32 + 1).unwrap();
        }
    }
}

fn recorder() -> Recorder<Cursor<Vec<u8>>> {
    let mut rec = Recorder::new(
        Cursor::new(Vec::with_capacity(64 << 20)),
        "bench.mcap".into(),
        &Header {
            timeline: Timeline::Realtime,
            cell: "bench",
            config: std::path::Path::new("configs/case1-10khz.toml"),
            seed: 1,
            period_s: 1e-4,
            period_ns: 100_000,
            samples_per_iteration: N as usize,
        },
    )
    .unwrap();
    rec.begin_run(&RunStart {
        run: 0,
        controller: "mbilc",
        kind: "mbilc",
        iterations: 2,
    });
    rec
}

fn write(c: &mut Criterion) {
    let mut g = c.benchmark_group("run.mcap");
    g.sample_size(10);
    g.throughput(Throughput::Elements(CYCLES * 5));
    g.bench_function("write 1 s of the 10 kHz cell (50 000 samples)", |b| {
        b.iter(|| {
            let mut rec = recorder();
            write_cycles(&mut rec, black_box(CYCLES));
            rec.finish().unwrap();
        });
    });
    g.finish();
}

criterion_group!(benches, write);
criterion_main!(benches);
