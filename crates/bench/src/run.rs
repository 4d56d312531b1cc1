//! The measurement plan and its execution: which rows run in which order, each
//! made by the module of its kind (`pings`, `lockstep`, `probes`, `realtime`,
//! `wall`).

use deltacell_telemetry::Quantiles;

use crate::dds::{DdsCase, Qos, dds_row};
use crate::error::{BenchError, chain};
use crate::helpers::Burner;
use crate::lockstep::{LOCKSTEP_SAMPLES, cell_row, lockstep_floor};
use crate::options::BenchOptions;
use crate::pings::{Raw, iox_ping, socket_ping};
use crate::probes::{cyclictest, sched_name, stall_rows, timer_row};
use crate::realtime::realtime_rows;
use crate::report::{Machine, Report, Row};
use crate::scenarios::RATES;
use crate::wait::Wait;
use crate::wall::wall_rows;
use crate::zenoh_pings::{Link, ZenohCase, zenoh_row};

/// Placements that exist on 2 cores: (ping/controller CPU, pong/plant CPU).
const PLACEMENTS: [(&str, usize, usize); 2] = [("one core", 0, 0), ("one per core", 0, 1)];

/// Runs the benchmark.
///
/// # Errors
/// [`BenchError::Scratch`] or [`BenchError::Spawn`] (of the CPU load); a case that
/// fails is reported in its row instead.
pub fn run_bench(o: &BenchOptions, progress: &mut dyn FnMut(&str)) -> Result<Report, BenchError> {
    std::fs::create_dir_all(&o.scratch).map_err(|source| BenchError::Scratch {
        dir: o.scratch.clone(),
        source,
    })?;
    // Read before this process pins itself to one CPU per case.
    let machine = Machine::read();
    // Whole cell iterations of 200 samples, and the same count for every case.
    let n = o
        .round_trips
        .unwrap_or(if o.quick { 400 } else { 6000 })
        .div_ceil(LOCKSTEP_SAMPLES)
        * LOCKSTEP_SAMPLES;
    let timer_samples = match o.round_trips {
        Some(_) => n.max(800),
        None if o.quick => 2000,
        None => 20_000,
    };
    let tag = format!("b{}", std::process::id());
    let mut rows = ping_rows(o, &tag, n, progress)?;
    progress("host stalls: a busy loop on each core at once");
    rows.extend(stall_rows(o, if o.quick { 1_000 } else { 5_000 }));
    // The timer floor of a plain absolute sleep, with and without SCHED_FIFO.
    let probe_ns = timer_samples * 1_000_000;
    for fifo in [false, true] {
        progress(&format!(
            "timer floor, clock_nanosleep, {}",
            sched_name(fifo, false)
        ));
        rows.push(timer_row(o, fifo, 1_000_000, None, timer_samples));
    }
    // The realtime cell per rate and wait strategy, beside the sleep-then-spin floor
    // with the time-triggered cell's own period and margin.
    let realtime_ns = match o.round_trips {
        Some(_) => probe_ns,
        None if o.quick => 1_600_000_000,
        None => 16_000_000_000,
    };
    for rate in &RATES {
        rows.extend(realtime_rows(
            o,
            &tag,
            rate,
            probe_ns,
            realtime_ns,
            progress,
        ));
    }
    if let Some(row) = cyclictest(timer_samples) {
        rows.push(row);
    }
    // What a user's commands take: 3 alternating rounds of the scenario as given
    // (1 with --quick; 1 of one iteration with --round-trips, which only shows
    // the rows work: the cell's 0.5 s start is most of such a run).
    let (rounds, iterations) = match o.round_trips {
        Some(_) => (1, Some(1)),
        None if o.quick => (1, None),
        None => (3, None),
    };
    progress("lockstep floor: the plant's period and the hand-off, on one core");
    let floor = lockstep_floor(o, &tag, iterations);
    let wall = wall_rows(o, &tag, rounds, iterations, progress);
    let mut report = Report {
        machine,
        round_trips: n,
        rows,
        wall,
        floor,
        goals: Vec::new(),
    };
    report.compute_ratios();
    Ok(report)
}

/// The ping-pong rows and the lockstep cell beside them, `n` round trips each:
/// idle, then with the CPU load; per placement and wait strategy: raw iceoryx2
/// woken by its event and by the cell's bells, the Unix socket, the cell.
///
/// # Errors
/// [`BenchError::Spawn`] of the CPU load.
fn ping_rows(
    o: &BenchOptions,
    tag: &str,
    n: u64,
    progress: &mut dyn FnMut(&str),
) -> Result<Vec<Row>, BenchError> {
    let mut rows = Vec::new();
    for loaded in [false, true] {
        let _burner = if loaded {
            Some(Burner::start(&o.exe)?)
        } else {
            None
        };
        let load = if loaded { "load on cpu 1" } else { "idle" };
        for (placement, ping_cpu, pong_cpu) in PLACEMENTS {
            for wait in Wait::ALL {
                let case = format!("{tag}_{}_{}_{}", u8::from(loaded), pong_cpu, wait.name());
                progress(&format!(
                    "{load}, {placement}, {}: iceoryx2, iceoryx2 + bell, socket, cell",
                    wait.name()
                ));
                for raw in [Raw::Event, Raw::Bell] {
                    // Spinning never sleeps: woken by a bell, it is the event row.
                    if raw == Raw::Bell && wait == Wait::Spin {
                        continue;
                    }
                    let base = Row::new(raw.transport(), wait.name(), placement, load);
                    let case = format!("{case}_{}", raw.peer_kind());
                    rows.push(fill(
                        base,
                        iox_ping(&o.exe, &case, (raw, wait), ping_cpu, pong_cpu, n)
                            .map(|h| h.summary()),
                    ));
                }
                let base = Row::new("socket", wait.name(), placement, load);
                rows.push(fill(
                    base,
                    socket_ping(
                        &o.exe,
                        &o.scratch.join(format!("{case}.sock")),
                        wait,
                        ping_cpu,
                        pong_cpu,
                        n,
                    ),
                ));
                rows.push(cell_row(
                    o, &case, wait, placement, load, ping_cpu, pong_cpu, n,
                ));
            }
            progress(&format!(
                "{load}, {placement}, event: Cyclone DDS (ddsperf), Zenoh (deltacell-fleet)"
            ));
            let case = format!("{tag}_{}_{pong_cpu}", u8::from(loaded));
            rows.extend(other_stacks(
                o,
                &case,
                n,
                (ping_cpu, pong_cpu),
                placement,
                load,
            ));
        }
    }
    Ok(rows)
}

/// The stacks a user would build the cell on instead, event-driven, in one
/// placement and load: Cyclone DDS reliable and best effort (ddsperf, for a
/// duration: 6 s, or 3 s with `--quick` or `--round-trips`, the first second
/// its warm-up), Zenoh over TCP and shared memory (`n` round trips).
fn other_stacks(
    o: &BenchOptions,
    case: &str,
    n: u64,
    cpus: (usize, usize),
    placement: &str,
    load: &str,
) -> Vec<Row> {
    let seconds = if o.quick || o.round_trips.is_some() {
        3
    } else {
        6
    };
    let mut rows: Vec<Row> = Qos::ALL
        .into_iter()
        .map(|qos| {
            let c = DdsCase {
                qos,
                cpus,
                seconds,
                domain: std::process::id() % 200 + 1,
            };
            dds_row(&c, placement, load)
        })
        .collect();
    rows.extend(Link::ALL.into_iter().map(|link| {
        let c = ZenohCase {
            exe: &o.exe,
            link,
            cpus,
            n,
            key: format!("deltacell/bench/{case}_{link:?}"),
        };
        zenoh_row(&c, placement, load)
    }));
    rows
}

/// `row` with the summary `r`, or its error.
fn fill(mut row: Row, r: Result<Quantiles, BenchError>) -> Row {
    match r {
        Ok(s) => row.set(&s),
        Err(e) => row.error = Some(chain(&e)),
    }
    row
}
