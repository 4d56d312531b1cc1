//! `deltacell fit`'s profiles figure: the objective along each knob, the others
//! at the best reading.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::frame::{DrawResult, titled};
use super::options::Figure;
use super::scale::log_range;
use super::style::{FONT, controller_color, fonts, tick};
use crate::FigureError;
use crate::error::DrawError;

/// One knob's profile for [`profiles`]: the objective at each of its values,
/// in order (a number knob's values as numbers, a choice knob's as labels).
#[derive(Debug, Clone, PartialEq)]
pub struct ProfilePanel {
    /// The knob's key.
    pub key: String,
    /// (label of the value, the value as x, the objective there).
    pub points: Vec<(String, f64, f64)>,
    /// The best reading's x on this knob.
    pub best: f64,
    /// Whether x is the knob's own number (else the index of a choice).
    pub numeric: bool,
}

/// `deltacell fit`'s profiles as one SVG: a panel per knob, the objective (log
/// scale) along it with the others at the best, the best marked.
///
/// # Errors
/// [`FigureError::Draw`] if the figure cannot be drawn.
pub fn profiles(panels: &[ProfilePanel], subtitle: &str) -> Result<Figure, FigureError> {
    fonts();
    let file = "profiles.svg".to_string();
    let cols = 3usize;
    let rows = panels.len().div_ceil(cols).max(1);
    let size = (1260u32, 80 + 300 * u32::try_from(rows).unwrap_or(8));
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
        draw_profiles(&root, panels, subtitle, cols, rows)
            .and_then(|()| root.present())
            .map_err(|e| FigureError::Draw {
                figure: file.clone(),
                source: DrawError::Svg(e),
            })?;
    }
    Ok(Figure {
        file,
        caption: "the fit's objective along each knob, the others at the best (log scale)".into(),
        bytes: text.into_bytes(),
    })
}

fn draw_profiles<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[ProfilePanel],
    subtitle: &str,
    cols: usize,
    rows: usize,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let body = titled(
        root,
        "Mean squared log ratio to the paper's numbers along each knob",
        subtitle,
    )?;
    for (p, area) in panels.iter().zip(body.split_evenly((rows, cols))) {
        let (ylo, yhi) = log_range(p.points.iter().map(|q| q.2));
        let (xlo, xhi) = if p.numeric {
            let lo = p.points.iter().map(|q| q.1).fold(f64::INFINITY, f64::min);
            let hi = p
                .points
                .iter()
                .map(|q| q.1)
                .fold(f64::NEG_INFINITY, f64::max);
            let pad = 0.05 * (hi - lo).max(1e-9);
            (lo - pad, hi + pad)
        } else {
            (-0.5, p.points.len() as f64 - 0.5)
        };
        let labels: Vec<String> = p.points.iter().map(|q| q.0.clone()).collect();
        let mut chart = ChartBuilder::on(&area)
            .caption(&p.key, (FONT, 15))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(52)
            .build_cartesian_2d(xlo..xhi, (ylo..yhi).log_scale())?;
        let numeric = p.numeric;
        let fmt_x = move |x: &f64| {
            if numeric {
                tick(x)
            } else {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            }
        };
        chart
            .configure_mesh()
            .x_labels(if p.numeric {
                6
            } else {
                p.points.len().max(2) * 2 + 1
            })
            .x_label_formatter(&fmt_x)
            .y_label_formatter(&tick)
            .label_style((FONT, 12))
            .draw()?;
        let pts: Vec<(f64, f64)> = p
            .points
            .iter()
            .filter(|q| q.2.is_finite() && q.2 > 0.0)
            .map(|q| (q.1, q.2))
            .collect();
        let color = controller_color(0);
        if p.numeric {
            chart.draw_series(LineSeries::new(pts.clone(), color.stroke_width(2)))?;
        }
        chart.draw_series(pts.iter().map(|q| Circle::new(*q, 3, color.filled())))?;
        if let Some(b) = pts.iter().find(|q| (q.0 - p.best).abs() < 1e-9) {
            chart.draw_series(std::iter::once(Cross::new(*b, 7, RED.stroke_width(2))))?;
        }
    }
    Ok(())
}
