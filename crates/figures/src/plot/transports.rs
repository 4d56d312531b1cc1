//! The `bench-transports` figure of a bench report: the round trip of every
//! transport's ping-pong with the event-driven wait, p50 as a solid bar in front
//! of p99 as a light one, on a log scale in µs; one group per transport, a bar
//! per core placement, a panel per load. Which rows it draws, in which order and
//! from which floor is [`select`]'s and [`bar_floor`]'s; the cases without
//! numbers are named below the panels.

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::backend::{Paint, draw_file};
use super::frame::{DrawResult, label_widths, note, titled};
use super::options::{Figure, Format};
use super::style::{FONT, GREY, Rgb, fonts, tick, title_font};
use crate::FigureError;
use crate::bench::{BenchReport, BenchRow};

/// The figure's file name, without its extension.
pub const BENCH_TRANSPORTS: &str = "bench-transports";

/// The ping-pong rows' core placements, in bar order.
pub(super) const PLACEMENTS: [&str; 2] = ["one core", "one per core"];
/// The ping-pong rows' loads, in panel order.
pub(super) const LOADS: [&str; 2] = ["idle", "load on cpu 1"];
/// The wait strategy every transport is compared in (the DDS and Zenoh rows
/// have only this one).
const WAIT: &str = "event";
/// The transports drawn first, in this order; the others follow as they appear.
const FIRST: [&str; 4] = ["iceoryx2", "iceoryx2 + bell", "cell", "socket"];
/// How much of a case's error the figure quotes.
const ERROR_CHARS: usize = 60;
/// One colour per placement.
const PLACEMENT_COLORS: [Rgb; 2] = [RGBColor(31, 119, 180), RGBColor(204, 85, 0)];

const WIDTH: u32 = 1400;
const TITLE_H: u32 = 62;
const LEGEND_H: u32 = 36;
const PANEL_H: u32 = 400;
const FOOT_LINE_H: u32 = 22;
/// Characters of a line below the panels (DejaVu Sans at 14 px, about 7.5 px
/// each, across the figure).
const FOOT_CHARS: usize = 160;

/// p50 and p99 of one case (µs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Bar {
    pub p50_us: f64,
    pub p99_us: f64,
}

/// A transport's bars: per load ([`LOADS`]), per placement ([`PLACEMENTS`]), its
/// p50 and p99 if the case has numbers.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Group {
    pub transport: String,
    pub bars: [[Option<Bar>; 2]; 2],
}

/// A transport's cases without numbers: how many of its cases, and the first
/// error among them (its first [`ERROR_CHARS`] characters).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Missing {
    pub transport: String,
    pub cases: usize,
    pub of: usize,
    pub error: String,
}

/// What the figure draws: the groups in order, and the cases without numbers.
#[derive(Debug, Clone, PartialEq, Default)]
pub(super) struct Selection {
    pub groups: Vec<Group>,
    pub missing: Vec<Missing>,
}

impl Selection {
    /// `(floor, top)` of the y axis (µs): from [`bar_floor`] of the smallest
    /// value to a power of ten above the largest with room for its label.
    fn y_range(&self) -> (f64, f64) {
        let values = || {
            self.groups
                .iter()
                .flat_map(|g| g.bars.iter().flatten().flatten())
                .flat_map(|b| [b.p50_us, b.p99_us])
        };
        let lo = values().fold(f64::INFINITY, f64::min);
        let hi = values().fold(0.0f64, f64::max);
        if !lo.is_finite() {
            return (0.1, 100.0);
        }
        (bar_floor(lo), 10f64.powf((hi * 2.5).log10().ceil()))
    }
}

/// Where the bars start on the log axis: the power of ten a decade below the
/// decade of `min_us`, the smallest value drawn (1–9.9 µs → 0.1 µs): every bar
/// is at least a decade long.
pub(super) fn bar_floor(min_us: f64) -> f64 {
    10f64.powf(min_us.log10().floor() - 1.0)
}

fn us(ns: u64) -> f64 {
    ns.max(1) as f64 / 1e3
}

/// Whether `r` is a ping-pong row of the event-driven wait.
fn is_event_ping_pong(r: &BenchRow) -> bool {
    r.wait == WAIT && PLACEMENTS.contains(&r.placement.as_str()) && LOADS.contains(&r.load.as_str())
}

/// `r`'s bar: none if it has an error or lacks p50 or p99.
fn bar_of(r: &BenchRow) -> Option<Bar> {
    if r.error.is_some() {
        return None;
    }
    Some(Bar {
        p50_us: us(r.p50_ns?),
        p99_us: us(r.p99_ns?),
    })
}

/// The first line of `e`, cut to at most [`ERROR_CHARS`] characters, between
/// words where one ends past half of them (`…` if cut).
fn short_error(e: &str) -> String {
    let line = e.lines().next().unwrap_or_default().trim();
    if line.chars().count() <= ERROR_CHARS {
        return line.to_string();
    }
    let mut cut: String = line.chars().take(ERROR_CHARS).collect();
    let mid_word = line
        .chars()
        .nth(ERROR_CHARS)
        .is_some_and(|c| !c.is_whitespace());
    if mid_word
        && let Some(space) = cut.rfind(' ')
        && cut[..space].chars().count() > ERROR_CHARS / 2
    {
        cut.truncate(space);
    }
    format!("{}…", cut.trim_end())
}

/// What the figure draws of `report`: only the ping-pong rows of the event
/// wait; a group per transport with numbers in at least one case, [`FIRST`]
/// first, then the others in the order they appear; rows with an error or
/// without p50 or p99 left out of the bars and counted in [`Missing`].
pub(super) fn select(report: &BenchReport) -> Selection {
    let rows: Vec<&BenchRow> = report
        .rows
        .iter()
        .filter(|r| is_event_ping_pong(r))
        .collect();
    let mut order: Vec<&str> = FIRST
        .into_iter()
        .filter(|t| rows.iter().any(|r| r.transport == *t))
        .collect();
    for r in &rows {
        if !order.contains(&r.transport.as_str()) {
            order.push(&r.transport);
        }
    }
    let mut selection = Selection::default();
    for transport in order {
        let mine: Vec<&BenchRow> = rows
            .iter()
            .copied()
            .filter(|r| r.transport == transport)
            .collect();
        let mut bars = [[None; 2]; 2];
        let mut measured = [[false; 2]; 2];
        for r in &mine {
            let l = LOADS.iter().position(|l| *l == r.load).unwrap_or(0);
            let p = PLACEMENTS
                .iter()
                .position(|p| *p == r.placement)
                .unwrap_or(0);
            measured[l][p] = true;
            bars[l][p] = bars[l][p].or_else(|| bar_of(r));
        }
        let of = measured.iter().flatten().filter(|m| **m).count();
        let with = bars.iter().flatten().filter(|b| b.is_some()).count();
        if with < of {
            let error = mine
                .iter()
                .find_map(|r| r.error.as_deref())
                .map_or_else(|| "no p50 or p99".to_string(), short_error);
            selection.missing.push(Missing {
                transport: transport.to_string(),
                cases: of - with,
                of,
                error,
            });
        }
        if with > 0 {
            selection.groups.push(Group {
                transport: transport.to_string(),
                bars,
            });
        }
    }
    selection
}

/// The lines below the panels that name the cases without numbers: `no
/// numbers: T (error); U in 1 of 4 cases (error)`, wrapped between transports.
pub(super) fn missing_lines(missing: &[Missing]) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut line = String::new();
    for (i, m) in missing.iter().enumerate() {
        let entry = if m.cases == m.of {
            format!("{} ({})", m.transport, m.error)
        } else {
            format!(
                "{} in {} of {} cases ({})",
                m.transport, m.cases, m.of, m.error
            )
        };
        let sep = if i == 0 { "no numbers: " } else { "; " };
        if !line.is_empty() && line.chars().count() + sep.len() + entry.chars().count() > FOOT_CHARS
        {
            lines.push(std::mem::take(&mut line) + ";");
            line.push_str("    ");
        } else {
            line.push_str(sep);
        }
        line.push_str(&entry);
    }
    if !line.is_empty() {
        lines.push(line);
    }
    lines
}

/// The `bench-transports` figure of `report`, in `format`.
///
/// # Errors
/// [`FigureError::Draw`]: a plotting or encoding error.
pub fn render_bench(report: &BenchReport, format: Format) -> Result<Vec<Figure>, FigureError> {
    fonts();
    let selection = select(report);
    let foot = missing_lines(&selection.missing);
    let foot_h = FOOT_LINE_H * u32::try_from(foot.len()).unwrap_or(0) + 10;
    let size = (WIDTH, TITLE_H + LEGEND_H + 2 * PANEL_H + foot_h);
    let file = format!("{BENCH_TRANSPORTS}.{}", format.extension());
    let figure = TransportsFigure {
        report,
        selection: &selection,
        foot: &foot,
        foot_h,
    };
    let bytes = draw_file(format, size, &figure).map_err(|source| FigureError::Draw {
        figure: file.clone(),
        source,
    })?;
    Ok(vec![Figure {
        file,
        caption: "ping-pong round trip of every transport, event-driven wait: p50 and p99 per core placement, idle and with a load on cpu 1 (log scale)".into(),
        bytes,
    }])
}

/// The figure with what it is drawn from.
struct TransportsFigure<'a> {
    report: &'a BenchReport,
    selection: &'a Selection,
    foot: &'a [String],
    foot_h: u32,
}

impl Paint for TransportsFigure<'_> {
    fn paint<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let body = titled(
            root,
            "Ping-pong round trip per transport, event-driven wait",
            &machine_line(self.report),
        )?;
        let (legend, body) = body.split_vertically(LEGEND_H);
        swatches(&legend)?;
        let (_, h) = body.dim_in_pixel();
        let (panels, foot) = body.split_vertically(h.saturating_sub(self.foot_h));
        let y = self.selection.y_range();
        for (li, area) in panels.split_evenly((2, 1)).iter().enumerate() {
            panel(area, self.selection, li, y)?;
        }
        let style = title_font(14)
            .color(&GREY)
            .pos(Pos::new(HPos::Left, VPos::Top));
        for (i, line) in self.foot.iter().enumerate() {
            let y = i32::try_from(FOOT_LINE_H).unwrap_or(0) * i32::try_from(i).unwrap_or(0);
            foot.draw(&Text::new(line.clone(), (80, y), style.clone()))?;
        }
        Ok(())
    }
}

/// The subtitle: the machine, the round trips, what the bars are.
fn machine_line(report: &BenchReport) -> String {
    let m = &report.machine;
    let cores = m
        .cores
        .map_or_else(|| "cores unknown".to_string(), |c| format!("{c} cores"));
    let cpu = m.cpu_model.as_deref().unwrap_or("CPU unknown");
    let trips = report.round_trips.map_or_else(
        || "round trips unknown".to_string(),
        |n| format!("{n} round trips per case"),
    );
    let kernel = m
        .kernel
        .as_deref()
        .map(|k| format!(" · kernel {k}"))
        .unwrap_or_default();
    format!("{cores} · {cpu}{kernel} · {trips} · wait strategy: event")
}

/// A colour halfway to white and more: the p99 bars behind the p50 ones.
fn light(c: Rgb) -> Rgb {
    let f = |v: u8| v + ((255 - v) as f64 * 0.68) as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

/// The legend: a solid and a light swatch per placement.
fn swatches<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
    let font = title_font(14);
    let mut entries: Vec<(String, Rgb, bool)> = Vec::new();
    for (p, color) in PLACEMENTS.iter().zip(PLACEMENT_COLORS) {
        entries.push((format!("{p}: p50 (solid)"), color, true));
        entries.push((format!("{p}: p99 (light, behind)"), color, false));
    }
    let (sw, gap, space) = (22, 8, 30);
    let widths = label_widths(area, &font, &entries);
    let (w, h) = area.dim_in_pixel();
    let total: i32 = widths.iter().map(|t| sw + gap + t + space).sum::<i32>() - space;
    let mut x = ((i32::try_from(w).unwrap_or(0) - total) / 2).max(4);
    let y = i32::try_from(h / 2).unwrap_or(0);
    let style = font.pos(Pos::new(HPos::Left, VPos::Center));
    for ((label, color, solid), tw) in entries.iter().zip(&widths) {
        let rect = [(x, y - 7), (x + sw, y + 7)];
        if *solid {
            area.draw(&Rectangle::new(rect, color.filled()))?;
        } else {
            area.draw(&Rectangle::new(rect, light(*color).filled()))?;
            area.draw(&Rectangle::new(rect, color.stroke_width(1)))?;
        }
        area.draw(&Text::new(label.clone(), (x + sw + gap, y), style.clone()))?;
        x += sw + gap + tw + space;
    }
    Ok(())
}

/// Where placement `p`'s bar of group `g` spans on the x axis.
fn slot(g: usize, p: usize) -> (f64, f64) {
    let x0 = g as f64 + 0.1 + p as f64 * 0.41;
    (x0, x0 + 0.38)
}

type BarChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, LogCoord<f64>>>;

/// One panel: load `li` of every group, on the y axis `(lo, hi)` (µs, log).
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    selection: &Selection,
    li: usize,
    (lo, hi): (f64, f64),
) -> DrawResult<DB> {
    let n = selection.groups.len();
    let mut chart = ChartBuilder::on(area)
        .caption(LOADS[li], (FONT, 18))
        .margin(10)
        .margin_right(24)
        .x_label_area_size(60)
        .y_label_area_size(70)
        // Just below the floor: its tick is labelled too.
        .build_cartesian_2d(0.0..n.max(1) as f64, (lo * 0.999..hi).log_scale())?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .max_light_lines(3)
        .y_desc("round trip (µs, log scale)")
        .y_label_formatter(&tick)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    if n == 0 {
        return note(area, "no event-driven ping-pong numbers in this report");
    }
    for g in 1..n {
        let x = g as f64;
        chart.draw_series(LineSeries::new(
            [(x, lo), (x, hi)],
            GREY.mix(0.35).stroke_width(1),
        ))?;
    }
    for (gi, group) in selection.groups.iter().enumerate() {
        for (pi, bar) in group.bars[li].iter().enumerate() {
            draw_bar(&mut chart, slot(gi, pi), PLACEMENT_COLORS[pi], *bar, lo)?;
        }
        group_label(&chart, area, gi, &group.transport, lo)?;
    }
    Ok(())
}

/// One bar from the floor `lo`: p99 light and outlined, p50 solid in front, each
/// value written at its top (p50 inside its bar, p99 above its); `n/a` where the
/// case has no numbers.
fn draw_bar<DB: DrawingBackend>(
    chart: &mut BarChart<'_, DB>,
    (x0, x1): (f64, f64),
    color: Rgb,
    bar: Option<Bar>,
    lo: f64,
) -> DrawResult<DB> {
    let xc = f64::midpoint(x0, x1);
    let Some(b) = bar else {
        let style = (FONT, 13)
            .into_font()
            .color(&GREY)
            .pos(Pos::new(HPos::Center, VPos::Bottom));
        return chart
            .draw_series(std::iter::once(
                EmptyElement::at((xc, lo)) + Text::new("n/a", (0, -4), style),
            ))
            .map(|_| ());
    };
    let p99 = [(x0, lo), (x1, b.p99_us)];
    chart.draw_series([
        Rectangle::new(p99, light(color).filled()),
        Rectangle::new([(x0, lo), (x1, b.p50_us)], color.filled()),
        Rectangle::new(p99, color.stroke_width(1)),
    ])?;
    let inside = (FONT, 12)
        .into_font()
        .color(&WHITE)
        .pos(Pos::new(HPos::Center, VPos::Top));
    let above = (FONT, 12)
        .into_font()
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Bottom));
    chart.draw_series([
        EmptyElement::at((xc, b.p50_us)) + Text::new(tick(&b.p50_us), (0, 4), inside),
        EmptyElement::at((xc, b.p99_us)) + Text::new(tick(&b.p99_us), (0, -3), above),
    ])?;
    Ok(())
}

/// The transport's name under its group, wrapped between words to the group's
/// width.
fn group_label<DB: DrawingBackend>(
    chart: &BarChart<'_, DB>,
    area: &DrawingArea<DB, Shift>,
    gi: usize,
    name: &str,
    lo: f64,
) -> DrawResult<DB> {
    let font = title_font(14);
    let (left, bottom) = chart.backend_coord(&(gi as f64, lo));
    let (right, _) = chart.backend_coord(&((gi + 1) as f64, lo));
    let (bx, by) = area.get_base_pixel();
    let width = |s: &str| {
        area.estimate_text_size(s, &font)
            .map_or(8 * s.chars().count() as i32, |(w, _)| {
                i32::try_from(w).unwrap_or(0)
            })
    };
    let mut lines: Vec<String> = Vec::new();
    for word in name.split(' ') {
        match lines.last_mut() {
            Some(l) if width(&format!("{l} {word}")) <= right - left - 8 => {
                l.push(' ');
                l.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    let style = font.pos(Pos::new(HPos::Center, VPos::Top));
    for (i, line) in lines.iter().enumerate() {
        let y = bottom - by + 8 + 16 * i32::try_from(i).unwrap_or(0);
        area.draw(&Text::new(
            line.clone(),
            ((left + right) / 2 - bx, y),
            style.clone(),
        ))?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::BenchMachine;

    fn row(
        transport: &str,
        wait: &str,
        placement: &str,
        load: &str,
        p: Option<(u64, u64)>,
    ) -> BenchRow {
        BenchRow {
            transport: transport.into(),
            wait: wait.into(),
            placement: placement.into(),
            load: load.into(),
            p50_ns: p.map(|p| p.0),
            p99_ns: p.map(|p| p.1),
            p999_ns: p.map(|p| p.1 * 2),
            max_ns: p.map(|p| p.1 * 10),
            count: p.map(|_| 400),
            error: None,
        }
    }

    fn failed(transport: &str, placement: &str, load: &str, error: &str) -> BenchRow {
        BenchRow {
            error: Some(error.into()),
            ..row(transport, WAIT, placement, load, None)
        }
    }

    /// A bench report as `deltacell bench` writes it, with the transports of
    /// the other branch: the socket before the cell, spin rows, rows of other
    /// kinds, a transport without numbers and one with a case failed.
    fn synthetic() -> BenchReport {
        let mut rows = Vec::new();
        let ping = [
            ("iceoryx2", (23_200, 38_100), (24_300, 38_900)),
            ("iceoryx2 + bell", (8_400, 16_000), (14_000, 23_600)),
            ("socket", (12_400, 23_000), (16_900, 27_900)),
            ("cell", (10_400, 44_400), (15_300, 79_300)),
            ("Zenoh tcp", (48_000, 95_000), (41_000, 88_000)),
            (
                "Cyclone DDS best-effort",
                (31_000, 70_000),
                (29_000, 61_000),
            ),
        ];
        for (li, load) in LOADS.iter().enumerate() {
            for (t, one, per) in ping {
                rows.push(row(
                    t,
                    "spin",
                    "one core",
                    load,
                    Some((8_003_600, 12_001_300)),
                ));
                for (placement, (p50, p99)) in PLACEMENTS.iter().zip([one, per]) {
                    // The load slows every case a little.
                    let f = 1 + li as u64;
                    rows.push(row(t, WAIT, placement, load, Some((p50 * f, p99 * f))));
                }
                rows.push(row(
                    t,
                    "spin_then_event",
                    "one per core",
                    load,
                    Some((1_000, 1_300)),
                ));
            }
            for placement in PLACEMENTS {
                rows.push(failed(
                    "Cyclone DDS reliable",
                    placement,
                    load,
                    "ddsperf not installed: install cyclonedds-tools (apt) and run the bench again to get this row",
                ));
            }
        }
        // Zenoh tcp lost one case; Zenoh shm has a case without p99 and no error.
        rows.retain(|r| {
            !(r.transport == "Zenoh tcp"
                && r.wait == WAIT
                && r.placement == "one per core"
                && r.load == "load on cpu 1")
        });
        rows.push(failed(
            "Zenoh tcp",
            "one per core",
            "load on cpu 1",
            "timed out",
        ));
        rows.push(BenchRow {
            p99_ns: None,
            ..row("Zenoh shm", WAIT, "one core", "idle", Some((9_000, 0)))
        });
        rows.push(row(
            "timer floor",
            "clock_nanosleep",
            "cpu 1",
            "SCHED_OTHER",
            Some((50, 900)),
        ));
        rows.push(row(
            "host stalls",
            "busy loop",
            "cpu 0 (both busy)",
            "SCHED_OTHER",
            Some((40, 70)),
        ));
        rows.push(row(
            "cell realtime",
            WAIT,
            "",
            "SCHED_FIFO 80/79",
            Some((300, 2_000)),
        ));
        rows.push(row(
            "cyclictest",
            "clock_nanosleep",
            "cpu 1",
            "SCHED_FIFO 80",
            Some((3, 9)),
        ));
        BenchReport {
            machine: BenchMachine {
                cores: Some(2),
                kernel: Some("6.8.0-1017-gcp".into()),
                cpu_model: Some("AMD EPYC 7B12".into()),
            },
            round_trips: Some(6000),
            rows,
        }
    }

    #[test]
    fn only_the_event_ping_pong_rows_are_drawn_in_order_and_the_failed_named() {
        let s = select(&synthetic());
        let names: Vec<&str> = s.groups.iter().map(|g| g.transport.as_str()).collect();
        assert_eq!(
            names,
            [
                "iceoryx2",
                "iceoryx2 + bell",
                "cell",
                "socket",
                "Zenoh tcp",
                "Cyclone DDS best-effort"
            ],
            "the four first, then the others as they appear; none without numbers"
        );
        let bell = &s.groups[1];
        assert_eq!(
            bell.bars[0],
            [
                Some(Bar {
                    p50_us: 8.4,
                    p99_us: 16.0
                }),
                Some(Bar {
                    p50_us: 14.0,
                    p99_us: 23.6
                })
            ],
            "idle: one core, one per core; the event rows, not the spin ones"
        );
        assert_eq!(
            bell.bars[1][0],
            Some(Bar {
                p50_us: 16.8,
                p99_us: 32.0
            })
        );
        let zenoh = &s.groups[4];
        assert_eq!(zenoh.bars[1][1], None, "its failed case has no bar");
        assert!(zenoh.bars[1][0].is_some());
        assert_eq!(
            s.missing,
            [
                Missing {
                    transport: "Zenoh tcp".into(),
                    cases: 1,
                    of: 4,
                    error: "timed out".into()
                },
                Missing {
                    transport: "Cyclone DDS reliable".into(),
                    cases: 4,
                    of: 4,
                    error: "ddsperf not installed: install cyclonedds-tools (apt) and…".into()
                },
                Missing {
                    transport: "Zenoh shm".into(),
                    cases: 1,
                    of: 1,
                    error: "no p50 or p99".into()
                },
            ]
        );
        let lines = missing_lines(&s.missing);
        assert_eq!(
            lines,
            [
                "no numbers: Zenoh tcp in 1 of 4 cases (timed out); Cyclone DDS reliable (ddsperf not installed: install cyclonedds-tools (apt) and…); Zenoh shm (no p50 or p99)"
            ]
        );
        assert!(lines.iter().all(|l| l.chars().count() <= FOOT_CHARS));
    }

    #[test]
    fn errors_are_quoted_by_their_first_line_cut_between_words() {
        assert_eq!(short_error("timed out\nstderr: …"), "timed out");
        let long = "ddsperf not installed: install cyclonedds-tools (apt) and run the bench again";
        assert_eq!(
            short_error(long),
            "ddsperf not installed: install cyclonedds-tools (apt) and…"
        );
        let word = "x".repeat(80);
        assert_eq!(short_error(&word), format!("{}…", "x".repeat(ERROR_CHARS)));
    }

    #[test]
    fn long_lists_of_missing_cases_wrap_between_transports() {
        let missing: Vec<Missing> = (0..6)
            .map(|i| Missing {
                transport: format!("transport {i}"),
                cases: 4,
                of: 4,
                error: "e".repeat(ERROR_CHARS),
            })
            .collect();
        let lines = missing_lines(&missing);
        assert!(lines.len() > 1, "{lines:?}");
        assert!(
            lines.iter().all(|l| l.chars().count() <= FOOT_CHARS + 4),
            "{lines:?}"
        );
        assert!(lines[0].starts_with("no numbers: transport 0 ("));
        assert_eq!(lines.join(" ").matches("transport ").count(), 6);
    }

    #[test]
    fn the_bars_start_a_decade_below_the_smallest_values_decade() {
        assert!((bar_floor(8.4) - 0.1).abs() < 1e-12);
        assert!((bar_floor(1.0) - 0.1).abs() < 1e-12);
        assert!((bar_floor(15.3) - 1.0).abs() < 1e-12);
        assert!((bar_floor(0.95) - 0.01).abs() < 1e-12);
        let (lo, hi) = select(&synthetic()).y_range();
        // The smallest value drawn is iceoryx2 + bell's idle p50, 8.4 µs; the
        // largest Zenoh tcp's p99 with the load, 190 µs.
        assert!((lo - 0.1).abs() < 1e-12, "{lo}");
        assert!((hi - 1000.0).abs() < 1e-9, "{hi}");
        assert_eq!(Selection::default().y_range(), (0.1, 100.0));
    }

    #[test]
    fn the_figure_is_drawn_as_svg_and_png_with_its_names_and_legend() {
        let report = synthetic();
        let svg = render_bench(&report, Format::Svg).unwrap();
        assert_eq!(svg.len(), 1);
        assert_eq!(svg[0].file, "bench-transports.svg");
        let text = String::from_utf8(svg[0].bytes.clone()).unwrap();
        assert!(text.starts_with("<svg"));
        for needle in [
            "iceoryx2 + bell",
            "socket",
            "best-effort",
            "idle",
            "load on cpu 1",
            "one core: p50 (solid)",
            "one per core: p99 (light, behind)",
            "2 cores",
            "AMD EPYC 7B12",
            "6000 round trips per case",
            "no numbers: Zenoh tcp in 1 of 4 cases",
            "Cyclone DDS reliable (ddsperf not installed",
            "n/a",
        ] {
            assert!(text.contains(needle), "{needle:?} not in the SVG");
        }
        for absent in ["timer floor", "host stalls", "cyclictest", "cell realtime"] {
            assert!(!text.contains(absent), "{absent:?} drawn");
        }
        let png = render_bench(&report, Format::Png).unwrap();
        assert_eq!(png[0].file, "bench-transports.png");
        assert!(png[0].bytes.starts_with(b"\x89PNG\r\n\x1a\n"));
        let empty = render_bench(&BenchReport::default(), Format::Svg).unwrap();
        let text = String::from_utf8(empty[0].bytes.clone()).unwrap();
        assert!(text.contains("no event-driven ping-pong numbers in this report"));
        assert!(text.contains("cores unknown") && text.contains("round trips unknown"));
    }
}
