//! The paper's figures from a run, drawn with `plotters` as SVG or PNG:
//! - `errors`: RMSE and MaxAE of x and z against the iteration, every controller,
//!   log scale, the payload steps of the schedule marked;
//! - per controller, `tracking-<name>` (x and z error against time), `torques-<name>`
//!   (τ1..τ3 against time) and `path-<name>` (desired and actual path in the x–z
//!   plane), one line per traced iteration;
//! - for a realtime run, `period_jitter` and `round_trip_cdf`, drawn from the only
//!   points `latency.json` keeps: p50, p99, p99.9 and the maximum of each histogram.
//!
//! PNG text is drawn with DejaVu Sans, compiled in (the `dejavu` crate): nothing of
//! the system's fonts is used. SVG text names `sans-serif`, laid out with the same
//! font's metrics.

use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::FigureError;
use crate::data::{ControllerRun, LatencyRun, Quantiles, Run, TracedIteration};
use crate::error::DrawError;
use crate::tables::fmt_value;

/// The file format of the figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Format {
    /// Scalable vector graphics (text as text).
    #[default]
    Svg,
    /// Portable network graphics (RGB, 8 bit).
    Png,
}

impl Format {
    /// The file extension, without the dot.
    #[must_use]
    pub fn extension(self) -> &'static str {
        match self {
            Self::Svg => "svg",
            Self::Png => "png",
        }
    }
}

/// A payload the plant carries over a range of iterations (from the config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayloadMark {
    /// First iteration carrying it.
    pub from_iteration: u32,
    /// Last iteration carrying it.
    pub to_iteration: u32,
    /// Its mass (kg).
    pub mass_kg: f64,
}

/// A number the paper reports, drawn beside a controller of its kind.
#[derive(Debug, Clone, PartialEq)]
pub struct PaperPoint {
    /// The controller kind (`mbilc`, `pid`, `pdilc`).
    pub kind: String,
    /// The iteration.
    pub k: u32,
    /// The panel: 0 RMSE x, 1 RMSE z, 2 MaxAE x, 3 MaxAE z.
    pub panel: usize,
    /// The value (mm).
    pub value: f64,
}

/// What the figures are drawn with beyond the run's own files.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Options {
    /// SVG or PNG.
    pub format: Format,
    /// The payload schedule of the run's config, or `None` if the config could not
    /// be read (the iteration figure then says so).
    pub payload: Option<Vec<PayloadMark>>,
    /// The paper's numbers to mark on the iteration figure (triangles).
    pub paper: Vec<PaperPoint>,
}

/// One drawn figure, not yet written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Figure {
    /// File name, e.g. `errors.svg`.
    pub file: String,
    /// What it shows (a caption for the report).
    pub caption: String,
    /// The file's bytes.
    pub bytes: Vec<u8>,
}

type Rgb = RGBColor;

/// One colour per controller, in the order they ran.
const CONTROLLER_COLORS: [Rgb; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
];

/// One colour per traced iteration, in order (first light, last dark).
const ITERATION_COLORS: [Rgb; 8] = [
    RGBColor(230, 159, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(86, 180, 233),
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(120, 94, 240),
    RGBColor(60, 60, 60),
];

const FONT: &str = "sans-serif";
const GREY: Rgb = RGBColor(110, 110, 110);

fn controller_color(i: usize) -> Rgb {
    CONTROLLER_COLORS[i % CONTROLLER_COLORS.len()]
}

fn iteration_color(i: usize, n: usize) -> Rgb {
    // The last traced iteration always gets the darkest colour.
    if n > 1 && i + 1 == n {
        ITERATION_COLORS[ITERATION_COLORS.len() - 1]
    } else {
        ITERATION_COLORS[i % (ITERATION_COLORS.len() - 1)]
    }
}

/// Registers the compiled-in font once (PNG text, and text metrics for both).
fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // DejaVu Sans is a valid TrueType font: registration cannot fail.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

/// A file-name-safe form of a controller's name.
fn slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if s.is_empty() { "controller".into() } else { s }
}

/// What to draw.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Errors,
    Tracking(usize),
    Torques(usize),
    Path(usize),
    Jitter,
    RoundTrip,
}

/// plotters' error on the backend `DB`.
type PlotError<DB> = DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>;

type DrawResult<DB> = Result<(), PlotError<DB>>;

/// Draws every figure of `run` in memory.
///
/// # Errors
/// [`FigureError::Draw`]: the first figure that could not be drawn (a plotting or
/// encoding error).
pub fn render(run: &Run, options: &Options) -> Result<Vec<Figure>, FigureError> {
    fonts();
    let ext = options.format.extension();
    let mut todo: Vec<(Kind, String, String, (u32, u32))> = vec![(
        Kind::Errors,
        "errors".into(),
        "RMSE and MaxAE of x and z per iteration, every controller (log scale)".into(),
        (1200, 820),
    )];
    let mut used: Vec<String> = Vec::new();
    for (ci, c) in run.summary.controllers.iter().enumerate() {
        let mut name = slug(&c.name);
        if used.contains(&name) {
            name = format!("{name}-{}", ci + 1);
        }
        used.push(name.clone());
        todo.push((
            Kind::Tracking(ci),
            format!("tracking-{name}"),
            format!(
                "{}: tracking error of x and z against time, traced iterations",
                c.name
            ),
            (1200, 760),
        ));
        todo.push((
            Kind::Torques(ci),
            format!("torques-{name}"),
            format!(
                "{}: joint torques τ1..τ3 against time, traced iterations",
                c.name
            ),
            (1200, 960),
        ));
        todo.push((
            Kind::Path(ci),
            format!("path-{name}"),
            format!("{}: desired and actual path in the x–z plane", c.name),
            (1000, 700),
        ));
    }
    if let Some(l) = &run.latency {
        let n = l.realtime_runs().count();
        if n > 0 {
            let h = u32::try_from(120 + 260 * n).unwrap_or(4000);
            todo.push((
                Kind::Jitter,
                "period_jitter".into(),
                "period jitter of the plant (wake-up − deadline), between the quantiles latency.json keeps".into(),
                (1100, h),
            ));
            todo.push((
                Kind::RoundTrip,
                "round_trip_cdf".into(),
                "round trip state → command at the plant: CDF stepped through the quantiles latency.json keeps".into(),
                (1200, 600),
            ));
        }
    }
    todo.into_iter()
        .map(|(kind, stem, caption, size)| {
            let file = format!("{stem}.{ext}");
            let bytes =
                draw_file(kind, size, run, options).map_err(|source| FigureError::Draw {
                    figure: file.clone(),
                    source,
                })?;
            Ok(Figure {
                file,
                caption,
                bytes,
            })
        })
        .collect()
}

fn draw_file(
    kind: Kind,
    size: (u32, u32),
    run: &Run,
    options: &Options,
) -> Result<Vec<u8>, DrawError> {
    match options.format {
        Format::Svg => {
            let mut text = String::new();
            {
                let root = SVGBackend::with_string(&mut text, size).into_drawing_area();
                paint(kind, &root, run, options).map_err(DrawError::Svg)?;
                root.present().map_err(DrawError::Svg)?;
            }
            Ok(text.into_bytes())
        }
        Format::Png => {
            let mut buf = vec![0u8; size.0 as usize * size.1 as usize * 3];
            {
                let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
                paint(kind, &root, run, options).map_err(DrawError::Bitmap)?;
                root.present().map_err(DrawError::Bitmap)?;
            }
            Ok(encode_png(&buf, size)?)
        }
    }
}

fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, w, h);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header()?;
        writer.write_image_data(rgb)?;
        writer.finish()?;
    }
    Ok(out)
}

fn paint<DB: DrawingBackend>(
    kind: Kind,
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    options: &Options,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let cs = &run.summary.controllers;
    match kind {
        Kind::Errors => errors(root, run, options),
        Kind::Tracking(i) => tracking(root, run, &cs[i]),
        Kind::Torques(i) => torques(root, run, &cs[i]),
        Kind::Path(i) => path(root, run, &cs[i]),
        Kind::Jitter => jitter(root, run),
        Kind::RoundTrip => round_trip(root, run),
    }
}

/// `(lo, hi)` of a log axis covering `values` (positive, finite ones), padded.
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (1e-3, 1.0);
    }
    let (lo, hi) = if hi / lo < 10.0 {
        let mid = (lo * hi).sqrt();
        (mid / 3.2, mid * 3.2)
    } else {
        (lo, hi)
    };
    (lo / 1.6, hi * 1.6)
}

/// `(lo, hi)` of a linear axis covering `values`, padded by 5 %.
fn lin_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05)
        .max(1e-9)
        .max(hi.abs().max(lo.abs()) * 1e-6);
    (lo - pad, hi + pad)
}

/// The points of one series, thinned for a long trace: at most 2 × 2000 points,
/// the smallest and largest of each stretch kept so that no peak is lost.
fn thin(t: &[f64], v: &[f64]) -> Vec<(f64, f64)> {
    const MAX: usize = 4000;
    if t.len() <= MAX {
        return t.iter().copied().zip(v.iter().copied()).collect();
    }
    let per = t.len().div_ceil(MAX / 2);
    let mut out = Vec::with_capacity(MAX + 2);
    for start in (0..t.len()).step_by(per) {
        let end = (start + per).min(t.len());
        let (mut lo, mut hi) = (start, start);
        for j in start..end {
            if v[j] < v[lo] {
                lo = j;
            }
            if v[j] > v[hi] {
                hi = j;
            }
        }
        for j in if lo <= hi { [lo, hi] } else { [hi, lo] } {
            out.push((t[j], v[j]));
        }
    }
    out
}

/// A tick label: three significant digits, without trailing zeros (10, 0.5, −40).
fn tick(v: &f64) -> String {
    let s = fmt_value(*v);
    let s = if s.contains('.') && !s.contains('e') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".into()
    } else {
        s.replacen('-', "−", 1)
    }
}

fn title_font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// The figure's title above the drawing; returns the area below it.
fn titled<DB: DrawingBackend>(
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
fn legend_row<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[(String, Rgb, bool)],
) -> DrawResult<DB> {
    let font = title_font(14);
    let widths: Vec<i32> = entries
        .iter()
        .map(|(label, _, _)| {
            area.estimate_text_size(label, &font)
                .map_or(8 * label.chars().count() as i32, |(w, _)| {
                    i32::try_from(w).unwrap_or(0)
                })
        })
        .collect();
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
fn note<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, text: &str) -> DrawResult<DB> {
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

fn run_line(run: &Run) -> String {
    let s = &run.summary;
    format!(
        "{} · {} · seed {} · h = {} ms",
        s.config,
        s.mode,
        s.seed,
        s.period_s * 1e3
    )
}

type Metric = (
    &'static str,
    &'static str,
    fn(&deltacell_run_folder::IterationMetrics) -> f64,
);

/// (a): RMSE and MaxAE of x and z against the iteration.
fn errors<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    options: &Options,
) -> DrawResult<DB> {
    let cs = &run.summary.controllers;
    let payload_note = match &options.payload {
        None => " · payload schedule unknown (config not readable): no mark".to_string(),
        Some(p) if p.is_empty() => String::new(),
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
    };
    let body = titled(
        root,
        &format!("Tracking error per iteration — {}", run.summary.cell),
        &format!("{}{payload_note}", run_line(run)),
    )?;
    let (legend, body) = body.split_vertically(34);
    let mut entries: Vec<(String, Rgb, bool)> = cs
        .iter()
        .enumerate()
        .map(|(ci, c)| (c.label(), controller_color(ci), false))
        .collect();
    if options.payload.as_ref().is_some_and(|p| !p.is_empty()) {
        entries.push(("payload step".into(), GREY, true));
    }
    // The paper's numbers, on the controllers of their kind.
    let paper: Vec<(usize, usize, (f64, f64))> = options
        .paper
        .iter()
        .filter_map(|p| {
            let ci = cs.iter().position(|c| c.kind == p.kind)?;
            Some((p.panel, ci, (f64::from(p.k), p.value)))
        })
        .collect();
    if !paper.is_empty() {
        entries.push(("▲ the paper's".into(), BLACK, false));
    }
    legend_row(&legend, &entries)?;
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
    let (x0, x1) = if kmax == 1 {
        (0.5, 1.5)
    } else {
        (1.0 - 0.5, f64::from(kmax) + 0.5)
    };
    for (pi, (panel, (name, desc, f))) in panels.iter().zip(metrics).enumerate() {
        let marks: Vec<(usize, (f64, f64))> = paper
            .iter()
            .filter(|(p, _, _)| *p == pi)
            .map(|(_, ci, xy)| (*ci, *xy))
            .collect();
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
        for m in options.payload.iter().flatten() {
            // The step comes between iterations from − 1 and from (and back after to).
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
        }
    }
    Ok(())
}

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

/// (b): tracking error of x and z against time, one line per traced iteration.
fn tracking<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    c: &ControllerRun,
) -> DrawResult<DB> {
    let body = titled(
        root,
        &format!("Tracking error against time — {}", c.name),
        &format!("{}{}", run_line(run), stopped_note(c)),
    )?;
    let traces: Vec<&TracedIteration> = run.traces_of(&c.name).collect();
    if traces.is_empty() {
        return note(&body, &no_trace_note(c));
    }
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
fn torques<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    c: &ControllerRun,
) -> DrawResult<DB> {
    let body = titled(
        root,
        &format!("Joint torques against time — {}", c.name),
        &format!(
            "{}{} · torque applied over the following period",
            run_line(run),
            stopped_note(c)
        ),
    )?;
    let traces: Vec<&TracedIteration> = run.traces_of(&c.name).collect();
    if traces.is_empty() {
        return note(&body, &no_trace_note(c));
    }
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
fn path<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &Run,
    c: &ControllerRun,
) -> DrawResult<DB> {
    let body = titled(
        root,
        &format!("Path in the x–z plane — {}", c.name),
        &format!("{}{}", run_line(run), stopped_note(c)),
    )?;
    let traces: Vec<&TracedIteration> = run.traces_of(&c.name).collect();
    if traces.is_empty() {
        return note(&body, &no_trace_note(c));
    }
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
fn jitter<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> DrawResult<DB> {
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
fn round_trip<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, run: &Run) -> DrawResult<DB> {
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
    // Left: F(x), linear.
    {
        let mut chart = ChartBuilder::on(&panels[0])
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
        for (r, q) in &runs {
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
    }
    // Right: the tail 1 − F(x), log: 0.5 past p50, 0.01 past p99, 0.001 past p99.9.
    {
        let mut chart = ChartBuilder::on(&panels[1])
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
        for (r, q) in &runs {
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
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_become_file_names() {
        assert_eq!(slug("mbilc"), "mbilc");
        assert_eq!(slug("pd ilc/2"), "pd_ilc_2");
        assert_eq!(slug(""), "controller");
    }

    #[test]
    fn a_long_trace_is_thinned_without_losing_its_peaks() {
        let t: Vec<f64> = (0..10_000).map(f64::from).collect();
        let mut v = vec![0.0; 10_000];
        v[4321] = 7.0;
        v[8765] = -3.0;
        let p = thin(&t, &v);
        assert!(p.len() <= 4002, "{}", p.len());
        assert!(p.contains(&(4321.0, 7.0)) && p.contains(&(8765.0, -3.0)));
        assert!(p.windows(2).all(|w| w[0].0 <= w[1].0), "in time order");
        assert_eq!(thin(&t[..10], &v[..10]).len(), 10);
    }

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

    fn synthetic_run() -> Run {
        use crate::data::{ControllerRun, Latency, RunSummary};
        use deltacell_run_folder::IterationMetrics;
        let controller = |name: &str, n: u32, failure: Option<&str>| ControllerRun {
            name: name.into(),
            kind: "mbilc".into(),
            iterations: (1..=n).map(IterationMetrics::example).collect(),
            failure: failure.map(str::to_string),
            trace: Vec::new(),
        };
        let t: Vec<f64> = (0..100).map(|i| f64::from(i) * 0.001).collect();
        let trace = |k: u32| TracedIteration {
            controller: "a".into(),
            k,
            xd: t.iter().map(|t| t - 0.05).collect(),
            zd: t.iter().map(|t| -0.37 + t * t).collect(),
            x: t.iter().map(|t| t - 0.05 + 0.001 / f64::from(k)).collect(),
            z: t.iter().map(|t| -0.37 + t * t - 0.001).collect(),
            tau: [t.clone(), t.clone(), t.clone()],
            t: t.clone(),
            skipped: 0,
        };
        let q = Quantiles {
            p50_ns: 400,
            p99_ns: 20_000,
            p999_ns: 900_000,
            max_ns: 4_000_000,
            count: 300,
        };
        Run {
            dir: "run".into(),
            summary: RunSummary {
                format: deltacell_run_folder::FORMAT,
                mode: "realtime".into(),
                config: "c.toml".into(),
                cell: "c".into(),
                seed: 1,
                period_s: 0.001,
                metrics_over: String::new(),
                controllers: vec![
                    controller("a", 3, None),
                    controller("b/c", 1, Some("stopped")),
                ],
                record_ends: None,
                settings: Vec::new(),
            },
            traces: vec![trace(1), trace(3)],
            latency: Some(Latency {
                mode: "realtime".into(),
                runs: vec![LatencyRun {
                    controller: "a".into(),
                    period_jitter: Some(q),
                    round_trip: Some(q),
                    ..LatencyRun::default()
                }],
                ..Latency::default()
            }),
        }
    }

    #[test]
    fn every_figure_is_drawn_as_svg_and_png() {
        let run = synthetic_run();
        let payload = vec![PayloadMark {
            from_iteration: 2,
            to_iteration: 90,
            mass_kg: 0.2,
        }];
        for format in [Format::Svg, Format::Png] {
            let options = Options {
                format,
                payload: Some(payload.clone()),
                paper: vec![PaperPoint {
                    kind: "mbilc".into(),
                    k: 1,
                    panel: 0,
                    value: 3.0,
                }],
            };
            let figures = render(&run, &options).unwrap();
            if format == Format::Svg {
                let errors = String::from_utf8(figures[0].bytes.clone()).unwrap();
                assert!(errors.contains("▲ the paper"), "the paper's numbers marked");
            }
            let names: Vec<&str> = figures.iter().map(|f| f.file.as_str()).collect();
            let ext = format.extension();
            let want: Vec<String> = [
                "errors",
                "tracking-a",
                "torques-a",
                "path-a",
                "tracking-b_c",
                "torques-b_c",
                "path-b_c",
                "period_jitter",
                "round_trip_cdf",
            ]
            .iter()
            .map(|n| format!("{n}.{ext}"))
            .collect();
            assert_eq!(names, want);
            for f in &figures {
                match format {
                    Format::Svg => assert!(f.bytes.starts_with(b"<svg"), "{}", f.file),
                    Format::Png => assert!(f.bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{}", f.file),
                }
            }
        }
        let svg = |name: &str, payload| {
            let figures = render(
                &run,
                &Options {
                    format: Format::Svg,
                    payload,
                    paper: Vec::new(),
                },
            )
            .unwrap();
            let f = figures.into_iter().find(|f| f.file == name).unwrap();
            String::from_utf8(f.bytes).unwrap()
        };
        let errors = svg("errors.svg", Some(payload.clone()));
        assert!(errors.contains("+0.2 kg (k = 2)") && errors.contains("b/c (stopped after k = 1)"));
        assert!(svg("errors.svg", None).contains("payload schedule unknown"));
        assert!(svg("tracking-b_c.svg", None).contains("no traced iteration of b/c completed"));
    }

    #[test]
    fn log_ranges_cover_their_values() {
        let (lo, hi) = log_range([0.5, 13.0, 0.0, f64::NAN].into_iter());
        assert!(lo < 0.5 && hi > 13.0 && lo > 0.0);
        let (lo, hi) = log_range(std::iter::empty());
        assert!(lo > 0.0 && hi > lo);
    }
}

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
