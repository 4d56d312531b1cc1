//! The realtime rows: the cell on the clock at 1 and 10 kHz per wait strategy and
//! placement (and behind the UDP bridge), each beside the timer floor of the
//! plant's own wake-up, with what the OS granted plant and controller.

use std::path::Path;

use deltacell_config::Scenario;
use deltacell_msgs::Mode;
use deltacell_run_folder::LatencyFile;
use deltacell_telemetry::Granted;

use crate::affinity::unpin;
use crate::cell::{NO_RUN, fill_from_run, recorded, run_cell};
use crate::error::{BenchError, chain};
use crate::options::BenchOptions;
use crate::probes::{sched_name, timer_row};
use crate::report::{REALTIME, Row, UDP_PLACEMENT, rate_name};
use crate::scenarios::{
    Placement, Rate, RateSource, RtWait, UDP_FILE, any_awake, rate_source, realtime_cell, udp_cell,
};

/// The realtime rows of each rate: wait, placement, SCHED_FIFO 80/79 + mlockall on
/// plant and controller. Event waits share a core (a cross-core wake-up costs ~80
/// µs here); busy-polling ones get a core each. The time-triggered cell runs as
/// shipped and with `keep_awake` flipped ([`flip_awake`]), side by side; at 1 kHz also
/// with the plant behind the UDP bridge.
const REALTIME_CASES: [(u32, RtWait, Placement, bool); 10] = [
    (1000, RtWait::Event, Placement::Config, false),
    (1000, RtWait::Event, Placement::Config, true),
    (1000, RtWait::SpinThenEvent, Placement::Realtime, true),
    (1000, RtWait::TimeTriggered, Placement::Realtime, true),
    (
        1000,
        RtWait::TimeTriggered,
        Placement::RealtimeFlipped,
        true,
    ),
    (1000, RtWait::TimeTriggered, Placement::Udp, true),
    (10_000, RtWait::Event, Placement::Config, true),
    (10_000, RtWait::SpinThenEvent, Placement::Realtime, true),
    (10_000, RtWait::TimeTriggered, Placement::Realtime, true),
    (
        10_000,
        RtWait::TimeTriggered,
        Placement::RealtimeFlipped,
        true,
    ),
];

/// One realtime row: its wait, placement and whether under SCHED_FIFO.
type Case = (RtWait, Placement, bool);

/// A realtime row's cell and placement label, or why it could not be made.
type Made = Result<(Scenario, String), String>;

/// The realtime rows of `rate`: the sleep-then-spin timer floor (the time-triggered
/// cell's period and margin), then the cell once per case of [`REALTIME_CASES`]
/// for about `realtime_ns` each.
pub(crate) fn realtime_rows(
    o: &BenchOptions,
    tag: &str,
    rate: &Rate,
    probe_ns: u64,
    realtime_ns: u64,
    progress: &mut dyn FnMut(&str),
) -> Vec<Row> {
    let rname = rate_name(rate.hz);
    let cases: Vec<Case> = REALTIME_CASES
        .iter()
        .filter(|c| c.0 == rate.hz)
        .map(|&(_, w, p, f)| (w, p, f))
        .collect();
    let src = rate_source(o, rate);
    // Every case's cell up front: the time-triggered one sets the probe's period
    // and margin.
    let cells: Vec<Made> = cases
        .iter()
        .map(|&case| case_cell(o, tag, rate, &src, case))
        .collect();
    let nominal_ns = 1_000_000_000 / u64::from(rate.hz);
    let (period_ns, margin_ns) = cases
        .iter()
        .zip(&cells)
        .find(|(c, _)| c.0 == RtWait::TimeTriggered && c.1 == Placement::Realtime)
        .and_then(|(_, r)| r.as_ref().ok())
        .map_or((nominal_ns, (nominal_ns / 2).min(100_000)), |(s, _)| {
            (s.timing.period_ns, s.timing.spin_margin_ns)
        });
    let mut rows = Vec::new();
    progress(&format!(
        "timer floor, sleep-then-spin {} µs, {rname}, SCHED_FIFO 80",
        margin_ns / 1000
    ));
    rows.push(timer_row(
        o,
        true,
        period_ns,
        Some(margin_ns),
        probe_ns / period_ns.max(1),
    ));
    for (case, cell) in cases.into_iter().zip(cells) {
        let sched = sched_name(case.2, true);
        progress(&format!(
            "realtime cell, {rname}, {}, {sched}",
            case.0.name()
        ));
        rows.push(realtime_row(o, rate, &src, case, cell, realtime_ns));
    }
    rows
}

/// The cell of `case` at `rate`, named after the case.
fn case_cell(
    o: &BenchOptions,
    tag: &str,
    rate: &Rate,
    src: &Result<RateSource, BenchError>,
    case: Case,
) -> Made {
    let mut name = format!("{tag}_rt{}_{}_{}", rate.hz, case.0.name(), u8::from(case.2));
    match case.1 {
        Placement::Udp => name.push_str("_udp"),
        Placement::RealtimeFlipped => name.push_str("_flip"),
        _ => {}
    }
    let made = match (src, case.1) {
        (_, Placement::Udp) => udp_cell(o, &name, case.0, case.2),
        (Ok(src), _) => realtime_cell(o, src, &name, case),
        (Err(e), _) => return Err(chain(e)),
    };
    made.map_err(|e| chain(&e))
}

/// Where a row's cell came from, in its note.
fn source_note(
    o: &BenchOptions,
    src: &Result<RateSource, BenchError>,
    placement: Placement,
) -> String {
    match (src, placement) {
        (Ok(s), Placement::Config) => {
            format!(
                "cell from {}, placement of {}",
                s.from,
                file_name(&o.config)
            )
        }
        (Ok(s), Placement::Realtime) => format!("cell from {}", s.from),
        (Ok(s), Placement::RealtimeFlipped) => format!(
            "cell from {}, keep_awake flipped from the shipped: {}",
            s.from,
            if any_awake(&s.realtime_processes) {
                "no core kept awake"
            } else {
                "the plant's core kept awake"
            }
        ),
        (_, Placement::Udp) => format!("cell from {UDP_FILE}"),
        (Err(_), _) => String::new(),
    }
}

/// The row of one realtime case: its cell run for about `realtime_ns`.
fn realtime_row(
    o: &BenchOptions,
    rate: &Rate,
    src: &Result<RateSource, BenchError>,
    (wait, placement, fifo): Case,
    cell: Made,
    realtime_ns: u64,
) -> Row {
    let mut row = Row::new(REALTIME, wait.name(), "", sched_name(fifo, true));
    row.rate_hz = Some(rate.hz);
    if placement == Placement::Udp {
        // Named before its cell is made, so that a failed row still says what it
        // was.
        row.placement = UDP_PLACEMENT.into();
    }
    let (scenario, label) = match cell {
        Ok(c) => c,
        Err(e) => {
            row.error = Some(e);
            return row;
        }
    };
    row.placement = label;
    let mut note = vec![source_note(o, src, placement)];
    let iteration_ns = scenario.references.len() as u64 * scenario.timing.period_ns;
    let iterations = realtime_ns.div_ceil(iteration_ns.max(1)).max(1) as u32;
    unpin();
    match run_cell(o, &scenario, Mode::Realtime, iterations) {
        Ok((latency, fault)) => {
            note.extend(fill_realtime(
                &mut row,
                &latency,
                fifo,
                placement == Placement::Udp,
            ));
            if fault.is_some() {
                row.error = fault;
            }
        }
        Err(e) => row.error = Some(chain(&e)),
    }
    row.note = Some(note.join("; "));
    row
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |f| f.to_string_lossy().into_owned(),
    )
}

/// A realtime row from the first run of its `latency.json`: period jitter (the
/// row's p50…count), round trip, controller compute, overruns, skipped cycles,
/// command misses, the cycles on time, samples lost and what plant and controller
/// were granted; with `device` (a plant behind a wire) the wire's round trip and
/// answers lost. Returns remarks: SCHED_FIFO or mlockall refused where asked, the
/// wire's faults other than lost answers.
fn fill_realtime(row: &mut Row, latency: &LatencyFile, fifo: bool, device: bool) -> Vec<String> {
    let Some(r) = latency.runs.first() else {
        row.error = Some(NO_RUN.into());
        return Vec::new();
    };
    fill_from_run(row, r, "period_jitter", r.period_jitter);
    row.round_trip = recorded(r.round_trip);
    row.controller_compute = recorded(r.controller_compute);
    row.overruns = Some(r.overruns);
    row.skipped_cycles = Some(r.skipped_cycles);
    row.cycles_expected = Some(r.cycles_expected);
    row.cycles_recorded = Some(r.cycles_recorded);
    if r.cycles_expected > 0 {
        row.on_time_share = Some(
            r.cycles_recorded
                .saturating_sub(r.skipped_cycles + r.command_misses) as f64
                / r.cycles_expected as f64,
        );
    }
    let g = &latency.granted;
    row.granted = Some(
        serde_json::json!({ "plant": g.get("plant"), "controller": g.get("controller") })
            .to_string(),
    );
    let mut notes = Vec::new();
    if device {
        let d = &r.device;
        row.device_round_trip = recorded(Some(d.round_trip));
        row.device_answers_lost = Some(d.answers_lost);
        if row.device_round_trip.is_none() {
            notes.push("no wire round trip recorded".into());
        }
        let faults: Vec<String> = [
            (d.crc_failures, "CRC failures"),
            (d.malformed, "malformed"),
            (d.wrong_cycle, "wrong cycle"),
            (d.stale, "stale"),
            (d.retransmits, "resent"),
        ]
        .into_iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, what)| format!("{what} {n}"))
        .collect();
        if !faults.is_empty() {
            notes.push(format!("wire: {}", faults.join(", ")));
        }
    }
    if fifo {
        for role in ["plant", "controller"] {
            let grant = g.get(role);
            match grant.map(|g| &g.sched_fifo) {
                Some(Granted::Value(p)) if *p >= 0 => {}
                other => notes.push(format!(
                    "SCHED_FIFO {} for the {role}: it ran under SCHED_OTHER",
                    refusal(other)
                )),
            }
            match grant.map(|g| &g.mlockall) {
                Some(Granted::Yes(true)) => {}
                other => notes.push(format!("mlockall {} for the {role}", refusal(other))),
            }
        }
    }
    notes
}

/// Why a grant is missing, in `latency.json`'s words (`not reported` if it says
/// nothing).
fn refusal(grant: Option<&Granted>) -> &str {
    match grant {
        Some(Granted::Not(words)) => words,
        _ => "not reported",
    }
}

#[cfg(test)]
mod tests {
    use deltacell_run_folder::LatencyRun;
    use deltacell_telemetry::Quantiles;

    use super::*;

    #[test]
    fn a_realtime_row_is_read_from_the_typed_latency_file() {
        use deltacell_run_folder::{DeviceLink, SamplesLost};
        use deltacell_telemetry::Grant;
        let q = |p50_ns, count| Quantiles {
            p50_ns,
            p99_ns: 2 * p50_ns,
            p999_ns: 3 * p50_ns,
            max_ns: 4 * p50_ns,
            count,
        };
        let plant = Grant {
            pid: 7,
            cpu: Granted::Value(1),
            sched_fifo: Granted::Value(80),
            mlockall: Granted::Yes(true),
            timer_slack_ns: Granted::Value(1),
            awake_cpu: Granted::Value(1),
        };
        let controller = Grant {
            sched_fifo: Granted::Not("refused".into()),
            ..Grant::default()
        };
        let latency = LatencyFile {
            granted: [("plant".into(), plant), ("controller".into(), controller)].into(),
            runs: vec![LatencyRun {
                period_jitter: Some(q(100, 1000)),
                round_trip: Some(q(5000, 1000)),
                controller_compute: Some(q(0, 0)),
                cycles_expected: 1000,
                cycles_recorded: 1000,
                overruns: 2,
                skipped_cycles: 6,
                command_misses: 4,
                samples_lost: SamplesLost {
                    state: 1,
                    applied: 2,
                    ..SamplesLost::default()
                },
                device: DeviceLink {
                    round_trip: q(900, 1000),
                    stale: 3,
                    ..DeviceLink::default()
                },
                ..LatencyRun::default()
            }],
            ..LatencyFile::default()
        };
        let mut row = Row::new("cell", "time_triggered", "p", "idle");
        let notes = fill_realtime(&mut row, &latency, true, true);
        assert_eq!((row.p50_ns, row.count), (Some(100), Some(1000)));
        assert_eq!(row.round_trip.map(|s| s.p99_ns), Some(10_000));
        assert!(row.controller_compute.is_none(), "no values: none");
        assert_eq!(row.device_round_trip.map(|s| s.p50_ns), Some(900));
        assert_eq!(
            (row.overruns, row.command_misses, row.lost),
            (Some(2), Some(4), Some(3))
        );
        assert_eq!(row.on_time_share, Some(0.99));
        assert!(row.error.is_none(), "{:?}", row.error);
        assert!(
            row.granted
                .as_deref()
                .unwrap()
                .contains("\"sched_fifo\":80")
        );
        assert_eq!(
            notes,
            [
                "wire: stale 3",
                "SCHED_FIFO refused for the controller: it ran under SCHED_OTHER",
                "mlockall not requested for the controller",
            ]
        );
        let mut empty = Row::new("cell", "time_triggered", "p", "idle");
        assert!(fill_realtime(&mut empty, &LatencyFile::default(), true, false).is_empty());
        assert_eq!(empty.error.as_deref(), Some(NO_RUN));
    }
}
