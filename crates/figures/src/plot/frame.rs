//! What every figure is drawn in: its title and subtitle, a legend in one row, a
//! note where a panel has nothing to draw, the run's line; and plotters' result
//! on a backend.

use plotters::coord::Shift;
use plotters::prelude::*;

use super::style::{GREY, Rgb, title_font};
use crate::data::Run;

/// plotters' error on the backend `DB`.
pub(super) type PlotError<DB> = DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>;

pub(super) type DrawResult<DB> = Result<(), PlotError<DB>>;

/// The figure's title above the drawing; returns the area below it.
pub(super) fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    subtitle: &str,
) -> Result<DrawingArea<DB, Shift>, PlotError<DB>> {
    let (top, body) = root.split_vertically(if subtitle.is_empty() { 40 } else { 62 });
    let (w, _) = top.dim_in_pixel();
    let center = i32::try_from(w / 2).unwrap_or(0);
    let style = title_font(22).pos(plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Center,
        plotters::style::text_anchor::VPos::Top,
    ));
    top.draw(&Text::new(title.to_string(), (center, 8), style))?;
    if !subtitle.is_empty() {
        let style = title_font(14)
            .color(&GREY)
            .pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            ));
        top.draw(&Text::new(subtitle.to_string(), (center, 38), style))?;
    }
    Ok(body)
}

/// A legend in one row across `area`: a line of each entry's colour (dashed if
/// asked) and its label.
pub(super) fn legend_row<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Rgb, bool)],
) -> DrawResult<DB> {
    let font = title_font(14);
    let widths = label_widths(area, &font, entries);
    let (w, h) = area.dim_in_pixel();
    let (line, gap, space) = (26, 8, 28);
    let total: i32 = widths.iter().map(|t| line + gap + t).sum::<i32>()
        + space * (entries.len() as i32 - 1).max(0);
    let mut x = ((i32::try_from(w).unwrap_or(0) - total) / 2).max(4);
    let y = i32::try_from(h / 2).unwrap_or(0);
    let style = font.pos(plotters::style::text_anchor::Pos::new(
        plotters::style::text_anchor::HPos::Left,
        plotters::style::text_anchor::VPos::Center,
    ));
    for ((label, color, dashed), tw) in entries.iter().zip(&widths) {
        if *dashed {
            for d in [0, 10, 20] {
                area.draw(&PathElement::new(
                    vec![(x + d, y), (x + d + 6, y)],
                    color.stroke_width(2),
                ))?;
            }
        } else {
            area.draw(&PathElement::new(
                vec![(x, y), (x + line, y)],
                color.stroke_width(3),
            ))?;
        }
        area.draw(&Text::new(
            label.clone(),
            (x + line + gap, y),
            style.clone(),
        ))?;
        x += line + gap + tw + space;
    }
    Ok(())
}

/// A note in the middle of an area (a panel with nothing to draw).
pub(super) fn note<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
) -> DrawResult<DB> {
    let (w, h) = area.dim_in_pixel();
    let style = title_font(18)
        .color(&GREY)
        .pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
    area.draw(&Text::new(
        text.to_string(),
        (
            i32::try_from(w / 2).unwrap_or(0),
            i32::try_from(h / 2).unwrap_or(0),
        ),
        style,
    ))
}

pub(super) fn run_line(run: &Run) -> String {
    let s = &run.summary;
    format!(
        "{} · {} · seed {} · h = {} ms",
        s.config,
        s.mode,
        s.seed,
        s.period_ms()
    )
}

/// The width (px) of each legend entry's label in `font` (an estimate of 8 px a
/// character where the font cannot measure it).
pub(super) fn label_widths<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    font: &TextStyle<'_>,
    entries: &[(String, Rgb, bool)],
) -> Vec<i32> {
    entries
        .iter()
        .map(|(label, _, _)| {
            area.estimate_text_size(label, font)
                .map_or(8 * label.chars().count() as i32, |(w, _)| {
                    i32::try_from(w).unwrap_or(0)
                })
        })
        .collect()
}
