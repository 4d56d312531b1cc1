//! The figures of a realtime run's timing, drawn from the only points
//! `latency.json` keeps (p50, p99, p99.9 and the maximum of each histogram):
//! `period_jitter` and `round_trip_cdf`.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{DrawResult, note, run_line, titled};
use super::style::{FONT, GREY, Rgb, controller_color, tick};
use crate::data::{LatencyRun, Quantiles, Run};
use crate::tables::fmt_value;

fn us(ns: u64) -> f64 {
    ns.max(1) as f64 / 1e3
}

fn color_of(run: &Run, r: &LatencyRun) -> Rgb {
    let i = run
        .summary
        .controllers
        .iter()
        .position(|c| c.name == r.controller)
        .unwrap_or(0);
    controller_color(i)
}

/// (e1): the period-jitter distribution as a histogram whose bins are the
/// intervals between the known quantiles: 1 ns (the histogram's floor) – p50 –
/// p99 – p99.9 – max, each bar the share of wake-ups in it.
pub(super) fn jitter<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> DrawResult<DB> {
    let body = titled(
        root,
        "Period jitter of the plant (wake-up − deadline)",
        &format!(
            "{} · bins = the intervals between the quantiles latency.json keeps (1 ns floor, p50, p99, p99.9, max): it stores no finer histogram",
            run_line(run)
        ),
    )?;
    let Some(l) = &run.latency else {
        return Ok(());
    };
    let runs: Vec<&LatencyRun> = l.realtime_runs().collect();
    let panels = body.split_evenly((runs.len().max(1), 1));
    let x_hi = runs
        .iter()
        .filter_map(|r| r.period_jitter.map(|q| us(q.max_ns)))
        .fold(1.0f64, f64::max)
        * 2.0;
    for (p, r) in panels.iter().zip(&runs) {
        let q = r.period_jitter.unwrap_or_default();
        let color = color_of(run, r);
        let mut chart = ChartBuilder::on(p)
            .caption(
                format!(
                    "{}: {} wake-ups, p50 {} µs, p99 {} µs, p99.9 {} µs, max {} µs",
                    r.controller,
                    q.count,
                    fmt_value(us(q.p50_ns)),
                    fmt_value(us(q.p99_ns)),
                    fmt_value(us(q.p999_ns)),
                    fmt_value(us(q.max_ns))
                ),
                (FONT, 16),
            )
            .margin(8)
            .x_label_area_size(42)
            .y_label_area_size(64)
            .build_cartesian_2d((0.001f64..x_hi).log_scale(), (0.01f64..300.0).log_scale())?;
        chart
            .configure_mesh()
            .max_light_lines(3)
            .x_desc("period jitter (µs, log scale)")
            .y_desc("share of wake-ups (%)")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()?;
        let edges = [
            0.001,
            us(q.p50_ns),
            us(q.p99_ns),
            us(q.p999_ns),
            us(q.max_ns),
        ];
        let shares = [50.0, 49.0, 0.9, 0.1];
        for (j, share) in shares.iter().enumerate() {
            let (a, b) = (edges[j], edges[j + 1].max(edges[j]));
            chart.draw_series(std::iter::once(Rectangle::new(
                [(a, 0.01), (b, *share)],
                color.mix(0.55).filled(),
            )))?;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(a, 0.01), (b, *share)],
                color.stroke_width(1),
            )))?;
            chart.draw_series(std::iter::once(Text::new(
                format!("{share} %"),
                ((a * b).sqrt(), share * 1.8),
                (FONT, 12).into_font().color(&BLACK),
            )))?;
        }
    }
    if runs.is_empty() {
        return note(
            &body,
            "no period jitter in latency.json (not a realtime run)",
        );
    }
    Ok(())
}

/// The lower-bound step CDF through the known quantiles: the share of values at
/// or below x is at least q once x reaches the q-quantile.
fn cdf_steps(q: &Quantiles, x_lo: f64) -> Vec<(f64, f64)> {
    let mut pts = vec![(x_lo, 0.0)];
    let mut level = 0.0;
    for (ns, share) in q.points() {
        let x = us(ns);
        pts.push((x, level));
        pts.push((x, share));
        level = share;
    }
    pts
}

/// (e2): the round trip's CDF, stepped through p50, p99, p99.9 and max, linear
/// and as the tail 1 − F on a log scale.
pub(super) fn round_trip<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
) -> DrawResult<DB> {
    let body = titled(
        root,
        "Round trip state → command at the plant: CDF",
        &format!(
            "{} · stepped through the only points latency.json keeps (p50, p99, p99.9, max): a lower bound of the CDF, not the full distribution",
            run_line(run)
        ),
    )?;
    let Some(l) = &run.latency else {
        return Ok(());
    };
    let runs: Vec<(&LatencyRun, Quantiles)> = l
        .realtime_runs()
        .filter_map(|r| r.round_trip.filter(|q| q.count > 0).map(|q| (r, q)))
        .collect();
    if runs.is_empty() {
        return note(&body, "no round trip recorded in latency.json");
    }
    let x_lo = runs
        .iter()
        .map(|(_, q)| us(q.p50_ns))
        .fold(f64::INFINITY, f64::min)
        / 3.0;
    let x_hi = runs
        .iter()
        .map(|(_, q)| us(q.max_ns))
        .fold(0.0f64, f64::max)
        * 2.0;
    let panels = body.split_evenly((1, 2));
    cdf_panel(&panels[0], run, &runs, (x_lo, x_hi))?;
    tail_panel(&panels[1], run, &runs, (x_lo, x_hi))?;
    Ok(())
}

/// The round trip's left panel: F(x), linear, stepped through the known quantiles.
fn cdf_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    run: &Run,
    runs: &[(&LatencyRun, Quantiles)],
    (x_lo, x_hi): (f64, f64),
) -> DrawResult<DB> {
    let mut chart = ChartBuilder::on(area)
        .caption("CDF F(x) (lower bound)", (FONT, 16))
        .margin(10)
        .x_label_area_size(42)
        .y_label_area_size(56)
        .build_cartesian_2d((x_lo..x_hi).log_scale(), 0.0f64..1.02)?;
    chart
        .configure_mesh()
        .max_light_lines(3)
        .x_desc("round trip (µs, log scale)")
        .y_desc("share of cycles ≤ x")
        .x_label_formatter(&tick)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    for (r, q) in runs {
        let color = color_of(run, r);
        chart
            .draw_series(LineSeries::new(cdf_steps(q, x_lo), color.stroke_width(2)))?
            .label(format!("{} ({} cycles)", r.controller, q.count))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2))
            });
        chart.draw_series(
            q.points()
                .map(|(ns, s)| Circle::new((us(ns), s), 3, color.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(GREY)
        .label_font((FONT, 13))
        .draw()?;
    Ok(())
}

/// The round trip's right panel: the tail 1 − F(x), log: 0.5 past p50, 0.01 past
/// p99, 0.001 past p99.9.
fn tail_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    run: &Run,
    runs: &[(&LatencyRun, Quantiles)],
    (x_lo, x_hi): (f64, f64),
) -> DrawResult<DB> {
    let mut chart = ChartBuilder::on(area)
        .caption("tail 1 − F(x) (upper bound)", (FONT, 16))
        .margin(10)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d((x_lo..x_hi).log_scale(), (0.0003f64..1.5).log_scale())?;
    chart
        .configure_mesh()
        .max_light_lines(3)
        .x_desc("round trip (µs, log scale)")
        .y_desc("share of cycles > x")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    for (r, q) in runs {
        let color = color_of(run, r);
        // Up to the maximum (beyond it the share is 0, off a log scale).
        let pts: Vec<(f64, f64)> = cdf_steps(q, x_lo)
            .into_iter()
            .map(|(x, f)| (x, 1.0 - f))
            .filter(|(_, t)| *t > 1e-9)
            .chain(std::iter::once((us(q.max_ns), 0.001)))
            .collect();
        chart.draw_series(LineSeries::new(pts, color.stroke_width(2)))?;
        let known = [
            (us(q.p50_ns), 0.5, "p50"),
            (us(q.p99_ns), 0.01, "p99"),
            (us(q.p999_ns), 0.001, "p99.9"),
            (us(q.max_ns), 0.001, "max"),
        ];
        chart.draw_series(
            known
                .iter()
                .map(|(x, y, _)| Circle::new((*x, *y), 3, color.filled())),
        )?;
        if runs.len() == 1 {
            chart.draw_series(known.iter().map(|(x, y, label)| {
                Text::new(
                    format!("{label} {} µs", fmt_value(*x)),
                    (*x * 1.08, *y * 1.25),
                    (FONT, 12).into_font().color(&BLACK),
                )
            }))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cdf_steps_through_the_known_quantiles() {
        let q = Quantiles {
            p50_ns: 1000,
            p99_ns: 5000,
            p999_ns: 20_000,
            max_ns: 90_000,
            count: 800,
        };
        let s = cdf_steps(&q, 0.1);
        assert_eq!(
            s,
            vec![
                (0.1, 0.0),
                (1.0, 0.0),
                (1.0, 0.5),
                (5.0, 0.5),
                (5.0, 0.99),
                (20.0, 0.99),
                (20.0, 0.999),
                (90.0, 0.999),
                (90.0, 1.0)
            ]
        );
    }
}
