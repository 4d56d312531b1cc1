//! Every figure of a run drawn in memory, in the chosen format: which figures a
//! run has, their file names and what each is drawn from (the backend is
//! `backend`'s).

use plotters::coord::Shift;
use plotters::prelude::*;

use super::backend::{Paint, draw_file};
use super::errors::errors;
use super::frame::DrawResult;
use super::latency::{jitter, round_trip};
use super::options::{Figure, Options};
use super::style::fonts;
use super::traces::{path, torques, tracking};
use crate::FigureError;
use crate::data::Run;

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
            let figure = RunFigure { kind, run, options };
            let bytes =
                draw_file(options.format, size, &figure).map_err(|source| FigureError::Draw {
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

/// One of a run's figures, with what it is drawn from.
struct RunFigure<'a> {
    kind: Kind,
    run: &'a Run,
    options: &'a Options,
}

impl Paint for RunFigure<'_> {
    fn paint<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let (run, options) = (self.run, self.options);
        let cs = &run.summary.controllers;
        match self.kind {
            Kind::Errors => errors(root, run, options),
            Kind::Tracking(i) => tracking(root, run, &cs[i]),
            Kind::Torques(i) => torques(root, run, &cs[i]),
            Kind::Path(i) => path(root, run, &cs[i]),
            Kind::Jitter => jitter(root, run),
            Kind::RoundTrip => round_trip(root, run),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{LatencyRun, Quantiles, TracedIteration};
    use crate::plot::{Format, PaperPoint, PayloadMark};

    #[test]
    fn names_become_file_names() {
        assert_eq!(slug("mbilc"), "mbilc");
        assert_eq!(slug("pd ilc/2"), "pd_ilc_2");
        assert_eq!(slug(""), "controller");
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
                changes: Vec::new(),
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
}
