//! The `errors` figure: RMSE and MaxAE of x and z against the iteration, every
//! controller, log scale, the payload steps of the schedule dashed and the
//! paper's numbers as triangles on the controller of their kind.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{DrawResult, legend_row, run_line, titled};
use super::options::{Options, PaperPoint, PayloadMark};
use super::scale::log_range;
use super::style::{FONT, GREY, Rgb, controller_color, tick};
use crate::data::{ControllerRun, Run};

type Metric = (
    &'static str,
    &'static str,
    fn(&deltacell_run_folder::IterationMetrics) -> f64,
);

/// A paper's number placed on a panel: (panel, controller, (k, value)).
type PaperMark = (usize, usize, (f64, f64));

/// (a): RMSE and MaxAE of x and z against the iteration.
pub(super) fn errors<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    options: &Options,
) -> DrawResult<DB> {
    let cs = &run.summary.controllers;
    let payload_note = payload_note(options.payload.as_deref());
    let body = titled(
        root,
        &format!("Tracking error per iteration — {}", run.summary.cell),
        &format!("{}{payload_note}", run_line(run)),
    )?;
    let (legend, body) = body.split_vertically(34);
    let payload = options.payload.as_deref().unwrap_or_default();
    let paper = paper_marks(cs, &options.paper);
    legend_row(&legend, &legend_entries(cs, payload, &paper))?;
    let panels = body.split_evenly((2, 2));
    let metrics: [Metric; 4] = [
        ("RMSE of x", "RMSE x (mm)", |m| m.rmse_mm.x),
        ("RMSE of z", "RMSE z (mm)", |m| m.rmse_mm.z),
        ("MaxAE of x", "MaxAE x (mm)", |m| m.maxae_mm.x),
        ("MaxAE of z", "MaxAE z (mm)", |m| m.maxae_mm.z),
    ];
    let kmax = cs
        .iter()
        .filter_map(|c| c.iterations.last().map(|m| m.k))
        .max()
        .unwrap_or(1)
        .max(1);
    for (pi, (panel, metric)) in panels.iter().zip(metrics).enumerate() {
        let marks: Vec<(usize, (f64, f64))> = paper
            .iter()
            .filter(|(p, _, _)| *p == pi)
            .map(|(_, ci, xy)| (*ci, *xy))
            .collect();
        metric_panel(panel, cs, metric, &marks, kmax, payload)?;
    }
    Ok(())
}

/// The subtitle's word on the payload schedule (empty without a payload).
fn payload_note(payload: Option<&[PayloadMark]>) -> String {
    match payload {
        None => " · payload schedule unknown (config not readable): no mark".to_string(),
        Some([]) => String::new(),
        Some(p) => {
            let steps: Vec<String> = p
                .iter()
                .map(|m| {
                    format!(
                        "+{} kg in k = {}–{}",
                        m.mass_kg, m.from_iteration, m.to_iteration
                    )
                })
                .collect();
            format!(" · payload {} (dashed)", steps.join(", "))
        }
    }
}

/// The paper's numbers, on the controllers of their kind.
fn paper_marks(cs: &[ControllerRun], paper: &[PaperPoint]) -> Vec<PaperMark> {
    paper
        .iter()
        .filter_map(|p| {
            let ci = cs.iter().position(|c| c.kind == p.kind)?;
            Some((p.panel, ci, (f64::from(p.k), p.value)))
        })
        .collect()
}

/// The legend: every controller, the payload step if there is one, the paper's
/// triangles if any are drawn.
fn legend_entries(
    cs: &[ControllerRun],
    payload: &[PayloadMark],
    paper: &[PaperMark],
) -> Vec<(String, Rgb, bool)> {
    let mut entries: Vec<(String, Rgb, bool)> = cs
        .iter()
        .enumerate()
        .map(|(ci, c)| (c.label(), controller_color(ci), false))
        .collect();
    if !payload.is_empty() {
        entries.push(("payload step".into(), GREY, true));
    }
    if !paper.is_empty() {
        entries.push(("▲ the paper's".into(), BLACK, false));
    }
    entries
}

/// The iteration axis for iterations 1 to `kmax`.
fn iteration_axis(kmax: u32) -> (f64, f64) {
    if kmax == 1 {
        (0.5, 1.5)
    } else {
        (1.0 - 0.5, f64::from(kmax) + 0.5)
    }
}

/// One panel: `metric` of every controller against the iteration (log scale),
/// the paper's `marks` on it (controller, (k, value)), the payload steps dashed.
fn metric_panel<DB: DrawingBackend>(
    panel: &DrawingArea<DB, Shift>,
    cs: &[ControllerRun],
    (name, desc, f): Metric,
    marks: &[(usize, (f64, f64))],
    kmax: u32,
    payload: &[PayloadMark],
) -> DrawResult<DB> {
    let (x0, x1) = iteration_axis(kmax);
    let (ylo, yhi) = log_range(
        cs.iter()
            .flat_map(|c| c.iterations.iter().map(f))
            .chain(marks.iter().map(|(_, (_, y))| *y)),
    );
    let mut chart = ChartBuilder::on(panel)
        .caption(name, (FONT, 18))
        .margin(10)
        .x_label_area_size(42)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, (ylo..yhi).log_scale())?;
    chart
        .configure_mesh()
        .max_light_lines(3)
        .y_labels(8)
        .x_desc("iteration k")
        .y_desc(desc)
        .x_labels(usize::try_from(kmax).unwrap_or(10).clamp(2, 10))
        .x_label_formatter(&|v| {
            // Iterations are whole: no label between two of them.
            if (v - v.round()).abs() < 1e-6 {
                format!("{v:.0}")
            } else {
                String::new()
            }
        })
        .y_label_formatter(&tick)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 15))
        .draw()?;
    for (ci, c) in cs.iter().enumerate() {
        let color = controller_color(ci);
        let points: Vec<(f64, f64)> = c
            .iterations
            .iter()
            .map(|m| (f64::from(m.k), f(m)))
            .filter(|(_, v)| v.is_finite() && *v > 0.0)
            .collect();
        chart.draw_series(LineSeries::new(points.clone(), color.stroke_width(2)))?;
        if points.len() == 1 {
            chart.draw_series(points.iter().map(|p| Circle::new(*p, 3, color.filled())))?;
        }
        if c.failure.is_some()
            && let Some(p) = points.last()
        {
            chart.draw_series(std::iter::once(Cross::new(*p, 6, color.stroke_width(2))))?;
        }
    }
    chart.draw_series(
        marks
            .iter()
            .map(|(ci, xy)| TriangleMarker::new(*xy, 7, controller_color(*ci).filled())),
    )?;
    chart.draw_series(
        marks
            .iter()
            .map(|(_, xy)| TriangleMarker::new(*xy, 7, BLACK.stroke_width(1))),
    )?;
    for (x, label) in payload_steps(payload, kmax) {
        chart.draw_series(DashedLineSeries::new(
            vec![(x, ylo), (x, yhi)],
            6,
            4,
            GREY.stroke_width(1),
        ))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("{label} (k = {})", (x + 0.5) as u32),
            (x + 0.012 * (x1 - x0), yhi / 1.25),
            (FONT, 13).into_font().color(&GREY),
        )))?;
    }
    Ok(())
}

/// Where the payload changes on the iteration axis, and how (`+0.2 kg`): the step
/// comes between iterations from − 1 and from (and back after to); none before
/// the first iteration or past the last.
fn payload_steps(payload: &[PayloadMark], kmax: u32) -> Vec<(f64, String)> {
    let (x0, x1) = iteration_axis(kmax);
    let mut steps = Vec::new();
    for m in payload {
        let mut edges = vec![(
            f64::from(m.from_iteration) - 0.5,
            format!("+{} kg", m.mass_kg),
        )];
        if m.to_iteration < kmax {
            edges.push((
                f64::from(m.to_iteration) + 0.5,
                format!("−{} kg", m.mass_kg),
            ));
        }
        for (x, label) in edges {
            if !(x0..=x1).contains(&x) || m.from_iteration <= 1 && label.starts_with('+') {
                continue;
            }
            steps.push((x, label));
        }
    }
    steps
}
