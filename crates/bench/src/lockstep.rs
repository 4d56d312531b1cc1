//! The lockstep cell rows (the cell's cycle beside the raw ping-pongs, on their
//! placements and waits) and the lockstep floor: the least a lockstep run of
//! `--config` could take here, one plant period and one hand-off a cycle.

use deltacell_config::Scenario;
use deltacell_model::Delta;
use deltacell_msgs::Mode;
use deltacell_runtime::Latency;
use deltacell_sim::{Plant, period_times};

use crate::affinity::{pin, unpin};
use crate::cell::{NO_RUN, fill_from_run, run_cell};
use crate::error::chain;
use crate::options::BenchOptions;
use crate::pings::{Raw, iox_ping};
use crate::report::{LockstepFloor, Row};
use crate::scenarios::lockstep_cell;
use crate::wait::Wait;

/// Samples per iteration of the lockstep benchmark cells: the same 0.8 s path and
/// physics (RK4 at 0.1 ms) sampled at 4 ms, so that a case is whole iterations.
pub(crate) const LOCKSTEP_SAMPLES: u64 = 200;

/// A lockstep cell row ([`lockstep_cell`]): the plant's round trip over `n`
/// cycles (whole iterations of [`LOCKSTEP_SAMPLES`]), the controller on
/// `controller_cpu` and the plant on `plant_cpu`, both waiting as `wait` says.
#[allow(clippy::too_many_arguments)]
pub(crate) fn cell_row(
    o: &BenchOptions,
    name: &str,
    wait: Wait,
    placement: &str,
    load: &str,
    controller_cpu: usize,
    plant_cpu: usize,
    n: u64,
) -> Row {
    let mut row = Row::new("cell", wait.name(), placement, load);
    unpin();
    let result = lockstep_cell(o, name, wait, controller_cpu, plant_cpu)
        .and_then(|scenario| run_cell(o, &scenario, Mode::Lockstep, (n / LOCKSTEP_SAMPLES) as u32));
    match result {
        Ok((l, fault)) => {
            match l.runs.first() {
                Some(run) => fill_from_run(&mut row, run, "round_trip", run.round_trip),
                None => row.error = Some(NO_RUN.into()),
            }
            row.command_misses = row.command_misses.filter(|m| *m > 0);
            if fault.is_some() {
                row.error = fault;
            }
        }
        Err(e) => row.error = Some(chain(&e)),
    }
    row
}

/// Plant periods and hand-offs timed for the lockstep floor: long enough that
/// the host's stalls are in their means.
const FLOOR_SAMPLES: u64 = 50_000;

/// The CPU of the floor's measurements: the plant's in the shipped placement
/// (plant and controller share it).
const FLOOR_CPU: usize = 1;

/// The lockstep floor of `--config` ([`LockstepFloor`]): its cycles (`iterations`
/// per controller if given), the mean plant period and the mean hand-off round
/// trip of the cell's transport (iceoryx2 + bell, event, both sides on one
/// core), each timed here.
pub(crate) fn lockstep_floor(
    o: &BenchOptions,
    tag: &str,
    iterations: Option<u32>,
) -> LockstepFloor {
    let mut floor = LockstepFloor::default();
    let sc = match Scenario::load(&o.config) {
        Ok(sc) => sc,
        Err(e) => {
            floor.error = Some(chain(&e));
            return floor;
        }
    };
    floor.cycles = sc.controllers.len() as u64
        * u64::from(iterations.unwrap_or(sc.iterations))
        * sc.references.len() as u64;
    pin(FLOOR_CPU);
    match plant_period(&sc, FLOOR_SAMPLES) {
        Ok(h) => floor.plant_period_ns = Some(h.mean_ns().round() as u64),
        Err(e) => floor.error = Some(format!("the plant's period: {e}")),
    }
    let case = format!("{tag}_floor");
    let raw = (Raw::Bell, Wait::Event);
    match iox_ping(&o.exe, &case, raw, FLOOR_CPU, FLOOR_CPU, FLOOR_SAMPLES) {
        Ok(h) => floor.hand_off_ns = Some(h.mean_ns().round() as u64),
        Err(e) => {
            let e = format!("the hand-off: {}", chain(&e));
            floor.error = Some(match floor.error.take() {
                Some(first) => format!("{first}; {e}"),
                None => e,
            });
        }
    }
    unpin();
    floor
}

/// `n` periods (all substeps) of `scenario`'s simulated Delta, held near the
/// path's start by its gravity torque and restarted every iteration, as the
/// plant runs them ([`period_times`]).
fn plant_period(scenario: &Scenario, n: u64) -> Result<Latency, String> {
    let robot = Delta::new(scenario.robot);
    let q0 = scenario
        .references
        .as_slice()
        .first()
        .ok_or("the path has no sample")?
        .q;
    let hold = robot.gravity(&robot.pose(&q0).map_err(|e| e.to_string())?);
    let mut plant = Plant::new(scenario.robot, scenario.plant.clone());
    let every = scenario.references.len();
    let (times, refused) = period_times(&mut plant, q0, &hold, n as usize, every);
    if let Some(e) = refused {
        return Err(e.to_string());
    }
    let mut hist = Latency::new();
    for ns in times {
        hist.record(ns);
    }
    Ok(hist)
}
