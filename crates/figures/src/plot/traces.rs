//! The figures of one controller's traced iterations against time and in the
//! x–z plane: `tracking-<name>` (x and z error), `torques-<name>` (τ1..τ3) and
//! `path-<name>` (desired and actual path), one line per traced iteration.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{DrawResult, PlotError, note, run_line, titled};
use super::scale::{lin_range, thin};
use super::style::{FONT, GREY, iteration_color, tick};
use crate::data::{ControllerRun, Run, TracedIteration};

fn no_trace_note(c: &ControllerRun) -> String {
    match c.failure {
        Some(_) => format!(
            "no traced iteration of {} completed (it stopped early)",
            c.name
        ),
        None => format!("no traced iteration of {} in trace.csv", c.name),
    }
}

fn stopped_note(c: &ControllerRun) -> String {
    match &c.failure {
        Some(f) => {
            let short: String = f.chars().take(90).collect();
            let more = if f.chars().count() > 90 { "…" } else { "" };
            format!(" · {}: {short}{more}", c.ended())
        }
        None => String::new(),
    }
}

/// A panel's title, its axis name and what it draws of a traced iteration.
type Series<'a> = (&'a str, &'a str, &'a dyn Fn(&TracedIteration) -> Vec<f64>);

/// Panels of one quantity per traced iteration against time.
fn time_panels<DB: DrawingBackend>(
    panels: &[DrawingArea<DB, Shift>],
    traces: &[&TracedIteration],
    series: &[Series<'_>],
    legend_in: usize,
) -> DrawResult<DB> {
    let t_max = traces
        .iter()
        .filter_map(|t| t.t.last().copied())
        .fold(0.0f64, f64::max)
        .max(1e-3);
    for (p, (name, desc, f)) in panels.iter().zip(series) {
        let values: Vec<Vec<f64>> = traces.iter().map(|t| f(t)).collect();
        let (lo, hi) = lin_range(values.iter().flatten().copied());
        let mut chart = ChartBuilder::on(p)
            .caption(*name, (FONT, 17))
            .margin(8)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..t_max, lo..hi)?;
        chart
            .configure_mesh()
            .max_light_lines(3)
            .x_desc("time into the iteration t (s)")
            .y_desc(*desc)
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 15))
            .draw()?;
        for (j, (trace, v)) in traces.iter().zip(&values).enumerate() {
            let color = iteration_color(j, traces.len());
            let skipped = if trace.skipped > 0 {
                format!(" ({} skipped)", trace.skipped)
            } else {
                String::new()
            };
            chart
                .draw_series(LineSeries::new(thin(&trace.t, v), color.stroke_width(1)))?
                .label(format!("k = {}{skipped}", trace.k))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2))
                });
        }
        if std::ptr::eq(p, &panels[legend_in]) {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(GREY)
                .label_font((FONT, 13))
                .draw()?;
        }
    }
    Ok(())
}

/// A figure's drawing area below its title, and the traces it draws.
type TracedBody<'r, DB> = (DrawingArea<DB, Shift>, Vec<&'r TracedIteration>);

/// The titled body of a figure of `c`'s traced iterations (`title — name`, the
/// run's line, its stop and `detail` below), and those traces; `None` once the
/// note that it has none is drawn.
fn traced_body<'r, DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &'r Run,
    c: &'r ControllerRun,
    title: &str,
    detail: &str,
) -> Result<Option<TracedBody<'r, DB>>, PlotError<DB>> {
    let body = titled(
        root,
        &format!("{title} — {}", c.name),
        &format!("{}{}{detail}", run_line(run), stopped_note(c)),
    )?;
    let traces: Vec<&TracedIteration> = run.traces_of(&c.name).collect();
    if traces.is_empty() {
        note(&body, &no_trace_note(c))?;
        return Ok(None);
    }
    Ok(Some((body, traces)))
}

/// (b): tracking error of x and z against time, one line per traced iteration.
pub(super) fn tracking<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    c: &ControllerRun,
) -> DrawResult<DB> {
    let Some((body, traces)) = traced_body(root, run, c, "Tracking error against time", "")? else {
        return Ok(());
    };
    let panels = body.split_evenly((2, 1));
    let ex = |t: &TracedIteration| t.x.iter().zip(&t.xd).map(|(a, d)| (a - d) * 1e3).collect();
    let ez = |t: &TracedIteration| t.z.iter().zip(&t.zd).map(|(a, d)| (a - d) * 1e3).collect();
    time_panels(
        &panels,
        &traces,
        &[
            ("error of x: x − x_d", "x − x_d (mm)", &ex),
            ("error of z: z − z_d", "z − z_d (mm)", &ez),
        ],
        0,
    )
}

/// (c): joint torques against time, one line per traced iteration.
pub(super) fn torques<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    c: &ControllerRun,
) -> DrawResult<DB> {
    let detail = " · torque applied over the following period";
    let Some((body, traces)) = traced_body(root, run, c, "Joint torques against time", detail)?
    else {
        return Ok(());
    };
    let panels = body.split_evenly((3, 1));
    let t1 = |t: &TracedIteration| t.tau[0].clone();
    let t2 = |t: &TracedIteration| t.tau[1].clone();
    let t3 = |t: &TracedIteration| t.tau[2].clone();
    time_panels(
        &panels,
        &traces,
        &[
            ("joint 1", "τ1 (N·m)", &t1),
            ("joint 2", "τ2 (N·m)", &t2),
            ("joint 3", "τ3 (N·m)", &t3),
        ],
        0,
    )
}

/// (d): desired and actual path in the x–z plane.
pub(super) fn path<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    c: &ControllerRun,
) -> DrawResult<DB> {
    let Some((body, traces)) = traced_body(root, run, c, "Path in the x–z plane", "")? else {
        return Ok(());
    };
    let mm = |v: &[f64]| v.iter().map(|a| a * 1e3).collect::<Vec<f64>>();
    let (x0, x1) = lin_range(
        traces
            .iter()
            .flat_map(|t| t.x.iter().chain(&t.xd))
            .map(|v| v * 1e3),
    );
    let (z0, z1) = lin_range(
        traces
            .iter()
            .flat_map(|t| t.z.iter().chain(&t.zd))
            .map(|v| v * 1e3),
    );
    let mut chart = ChartBuilder::on(&body)
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, z0..z1)?;
    chart
        .configure_mesh()
        .max_light_lines(3)
        .x_desc("x (mm)")
        .y_desc("z (mm)")
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    for (j, t) in traces.iter().enumerate() {
        let color = iteration_color(j, traces.len());
        chart
            .draw_series(LineSeries::new(
                thin(&mm(&t.x), &mm(&t.z)),
                color.stroke_width(1),
            ))?
            .label(format!("actual, k = {}", t.k))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 22, y)], color.stroke_width(2))
            });
    }
    let d = traces[0];
    chart
        .draw_series(DashedLineSeries::new(
            thin(&mm(&d.xd), &mm(&d.zd)),
            8,
            4,
            BLACK.stroke_width(2),
        ))?
        .label("desired x_d, z_d")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], BLACK.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(GREY)
        .label_font((FONT, 13))
        .draw()
}
