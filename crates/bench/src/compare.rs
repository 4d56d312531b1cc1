//! The transports side by side: every ping-pong row (raw iceoryx2, the cell's
//! transport, the Unix socket, Cyclone DDS, Zenoh) against raw iceoryx2 and
//! against the cell's own cycle in the same wait, placement and load, and the
//! table that shows the event-driven ones together.

use std::fmt::Write as _;

use crate::dds::Qos;
use crate::report::{BELL, Report, Row, percentile_cells};
use crate::zenoh_pings::Link;

/// Raw iceoryx2's transport name: the floor of one hop.
const RAW: &str = "iceoryx2";

/// The lockstep cell's transport name: the cell's cycle.
const CELL: &str = "cell";

/// The rows measured in this process's ping-pong placements, in table order.
fn pingpong_transports() -> Vec<&'static str> {
    let mut t = vec![RAW, BELL, CELL, "socket"];
    t.extend(Qos::ALL.map(Qos::transport));
    t.extend(Link::ALL.map(Link::transport));
    t
}

impl Row {
    /// Whether it is one of the stacks a user would pick instead of the cell's
    /// (Cyclone DDS, Zenoh).
    pub(crate) fn is_other_stack(&self) -> bool {
        Qos::ALL.iter().any(|q| q.transport() == self.transport)
            || Link::ALL.iter().any(|l| l.transport() == self.transport)
    }

    /// Whether `other` is measured in the same wait, placement and load.
    fn same_case(&self, other: &Row) -> bool {
        self.wait == other.wait && self.placement == other.placement && self.load == other.load
    }
}

/// `a / b`, if both are there.
fn ratio(a: Option<u64>, b: Option<u64>) -> Option<f64> {
    Some(a? as f64 / b?.max(1) as f64)
}

/// A ratio's table cell.
fn times(v: Option<f64>) -> String {
    v.map_or("-".into(), |x| format!("{x:.2}"))
}

impl Report {
    /// Each ping-pong and lockstep cell row's p50 and p99 over raw iceoryx2's and
    /// the cell's in the same case.
    pub(crate) fn fill_ratios(&mut self) {
        let transports = pingpong_transports();
        let base = |rows: &[Row], t: &str, r: &Row| -> Option<(Option<u64>, Option<u64>)> {
            rows.iter()
                .find(|b| b.transport == t && b.same_case(r))
                .map(|b| (b.p50_ns, b.p99_ns))
        };
        let snapshot = self.rows.clone();
        for r in self
            .rows
            .iter_mut()
            .filter(|r| transports.contains(&r.transport.as_str()))
        {
            if r.transport != RAW
                && let Some((p50, p99)) = base(&snapshot, RAW, r)
            {
                r.ratio_p50_vs_iceoryx2 = ratio(r.p50_ns, p50);
                r.ratio_p99_vs_iceoryx2 = ratio(r.p99_ns, p99);
            }
            if r.transport != CELL
                && let Some((p50, p99)) = base(&snapshot, CELL, r)
            {
                r.ratio_p50_vs_cell = ratio(r.p50_ns, p50);
                r.ratio_p99_vs_cell = ratio(r.p99_ns, p99);
            }
        }
    }

    /// The event-driven ping-pong rows of every transport, with their ratios to
    /// raw iceoryx2 and to the cell, into `s`.
    pub(crate) fn transports_table(&self, s: &mut String) {
        let transports = pingpong_transports();
        let mut rows: Vec<&Row> = self
            .rows
            .iter()
            .filter(|r| r.wait == "event" && transports.contains(&r.transport.as_str()))
            .collect();
        if !rows.iter().any(|r| r.is_other_stack()) {
            return;
        }
        let rank = |r: &Row| transports.iter().position(|t| *t == r.transport);
        // Stable: within a transport, the plan's order of placements and loads.
        rows.sort_by_key(|r| (r.load != "idle", r.placement.clone(), rank(r)));
        s.push_str("\nTransports side by side, event-driven (each side sleeps until woken), the cell's state sample each way; round trip, µs:\n\n");
        s.push_str("| transport | placement | load | p50 | p99 | p99.9 | max | count | p50 / iceoryx2 | p99 / iceoryx2 | p50 / cell | p99 / cell | note |\n");
        s.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
        for r in rows {
            let note = match (&r.error, &r.note) {
                (Some(e), _) => format!("failed: {e}"),
                (None, Some(n)) if r.is_other_stack() => n.clone(),
                _ => String::new(),
            };
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.transport,
                r.placement,
                r.load,
                percentile_cells(r.percentiles()),
                r.count.map_or("-".into(), |c| c.to_string()),
                times(r.ratio_p50_vs_iceoryx2),
                times(r.ratio_p99_vs_iceoryx2),
                times(r.ratio_p50_vs_cell),
                times(r.ratio_p99_vs_cell),
                note.replace('|', "/"),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::{LockstepFloor, Machine};

    /// A row of `p50` and `p99` µs.
    fn row(transport: &str, load: &str, p50: u64, p99: u64) -> Row {
        let mut r = Row::new(transport, "event", "one core", load);
        r.p50_ns = Some(p50 * 1000);
        r.p99_ns = Some(p99 * 1000);
        r.count = Some(10);
        r
    }

    fn report(rows: Vec<Row>) -> Report {
        Report {
            machine: Machine {
                cores: 2,
                kernel: "k".into(),
                cpu_model: "c".into(),
            },
            round_trips: 10,
            rows,
            wall: Vec::new(),
            floor: LockstepFloor::default(),
            goals: Vec::new(),
        }
    }

    #[test]
    fn each_stack_is_divided_by_raw_iceoryx2_and_the_cell_of_its_own_case() {
        let mut r = report(vec![
            row(RAW, "idle", 10, 20),
            row(CELL, "idle", 20, 40),
            row("Zenoh tcp", "idle", 100, 400),
            row(RAW, "load on cpu 1", 1, 1),
            row("Cyclone DDS reliable", "load on cpu 1", 50, 80),
        ]);
        r.fill_ratios();
        let z = &r.rows[2];
        assert_eq!(z.ratio_p50_vs_iceoryx2, Some(10.0));
        assert_eq!(z.ratio_p99_vs_iceoryx2, Some(20.0));
        assert_eq!(z.ratio_p50_vs_cell, Some(5.0));
        assert_eq!(z.ratio_p99_vs_cell, Some(10.0));
        assert_eq!(r.rows[0].ratio_p99_vs_iceoryx2, None, "raw against itself");
        assert_eq!(r.rows[1].ratio_p99_vs_cell, None, "the cell against itself");
        assert_eq!(r.rows[1].ratio_p99_vs_iceoryx2, Some(2.0));
        // Loaded: its own raw row, and no cell row in that case.
        let d = &r.rows[4];
        assert_eq!(d.ratio_p99_vs_iceoryx2, Some(80.0));
        assert_eq!(d.ratio_p99_vs_cell, None);
    }

    #[test]
    fn the_table_lists_the_event_rows_and_a_missing_tool_in_its_row() {
        let mut dds = Row::new("Cyclone DDS reliable", "event", "one core", "idle");
        dds.error = Some("ddsperf not found (on PATH): install it".into());
        let mut spin = row(RAW, "idle", 1, 2);
        spin.wait = "spin".into();
        let mut r = report(vec![row(RAW, "idle", 10, 20), spin, dds]);
        r.fill_ratios();
        let mut s = String::new();
        r.transports_table(&mut s);
        assert!(
            s.contains("| iceoryx2 | one core | idle | 10.0 | 20.0 |"),
            "{s}"
        );
        assert!(!s.contains("| 1.0 |"), "the spin row is not in it: {s}");
        assert!(
            s.contains("failed: ddsperf not found (on PATH): install it"),
            "{s}"
        );
        // No other stack measured: no table.
        let mut s = String::new();
        report(vec![row(RAW, "idle", 10, 20)]).transports_table(&mut s);
        assert!(s.is_empty());
    }
}
