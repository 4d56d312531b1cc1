//! `deltacell plot`: the paper's figures from a run folder, or the transports
//! figure of a bench report (`deltacell bench --json FILE`).

use std::path::{Path, PathBuf};

use clap::{Args, ValueEnum};
use deltacell_config::{Scenario, Setting};
use deltacell_figures::{
    BenchInputError, BenchReport, Figure, Format, Options, PaperPoint, PayloadMark, Run,
    read_bench, render, render_bench, write_figures,
};
use deltacell_run_folder::{SUMMARY, check_output_dir};

use crate::{Failure, print_out};

/// `--format`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub(crate) enum FormatArg {
    /// Scalable vector graphics.
    Svg,
    /// Portable network graphics.
    Png,
}

/// Flags of `deltacell plot`.
#[derive(Debug, Args)]
pub(crate) struct PlotArgs {
    /// Run folder written by `deltacell sim` or `deltacell run` (summary.json,
    /// iterations.csv, trace.csv; latency.json when present), or a bench report
    /// written by `deltacell bench --json FILE` (a JSON file with a "rows"
    /// array): its transports figure, bench-transports.
    run_dir: PathBuf,
    /// Folder for the figures [default: <run dir>/figures/; for a bench report,
    /// the folder holding it].
    #[arg(long)]
    out: Option<PathBuf>,
    /// File format of the figures.
    #[arg(long, value_enum, default_value = "svg")]
    format: FormatArg,
}

/// Reads and checks a run folder: a missing, malformed or cut-short file is bad
/// input, named with what is wrong.
pub(crate) fn load_run(dir: &Path) -> Result<Run, Failure> {
    deltacell_figures::load(dir).map_err(|e| Failure::Input(e.to_string()))
}

/// The payload schedule of the config the run names in `summary.json`, or `None`
/// (said on stderr) if that config cannot be read as a scenario any more.
pub(crate) fn payload_of(run: &Run) -> Option<Vec<PayloadMark>> {
    let settings: Vec<Setting> = run
        .summary
        .settings
        .iter()
        .filter_map(|s| s.parse().ok())
        .collect();
    match Scenario::load_with(Path::new(&run.summary.config), &settings) {
        Ok(s) => Some(
            s.plant
                .payload
                .iter()
                .map(|p| PayloadMark {
                    from_iteration: p.from_iteration,
                    to_iteration: p.to_iteration,
                    mass_kg: p.mass,
                })
                .collect(),
        ),
        Err(e) => {
            eprintln!(
                "deltacell: warning: the config named in {}: {e}: payload schedule unknown, the figures have no payload mark",
                run.dir.join("summary.json").display()
            );
            None
        }
    }
}

/// The paper's numbers that belong on a run with this payload schedule: Case 1's
/// (and Table 2's before the payload) on a run without one, Table 2's on a run
/// with one; none where the schedule is unknown.
pub(crate) fn paper_points(payload: Option<&[PayloadMark]>) -> Vec<PaperPoint> {
    use deltacell_fit::{Case, Metric};
    let Some(payload) = payload else {
        return Vec::new();
    };
    deltacell_fit::target::paper()
        .into_iter()
        .filter(|t| {
            if payload.is_empty() {
                t.case == Case::Case1
            } else {
                t.case == Case::Case2 || (t.kind == "mbilc" && t.k < 30)
            }
        })
        .map(|t| PaperPoint {
            panel: match t.metric {
                Metric::RmseX => 0,
                Metric::RmseZ => 1,
                Metric::MaxaeX => 2,
                Metric::MaxaeZ => 3,
            },
            kind: t.kind,
            k: t.k,
            value: t.value,
        })
        .collect()
}

/// Draws every figure of `run` in memory, then writes each into `out` atomically;
/// returns them.
pub(crate) fn draw(run: &Run, options: &Options, out: &Path) -> Result<Vec<Figure>, Failure> {
    let figures = render(run, options).map_err(|e| Failure::Run(e.into()))?;
    write_figures(out, &figures).map_err(|e| Failure::Run(e.into()))?;
    Ok(figures)
}

pub(crate) fn run(args: &PlotArgs) -> Result<(), Failure> {
    let format = match args.format {
        FormatArg::Svg => Format::Svg,
        FormatArg::Png => Format::Png,
    };
    let path = &args.run_dir;
    if !path.is_file() {
        return plot_run(path, args.out.as_deref(), format);
    }
    // A file: a bench report, or one of a run folder's files (its folder drawn).
    let folder = path.parent().filter(|d| !d.as_os_str().is_empty());
    let run_folder = folder.filter(|d| d.join(SUMMARY).is_file());
    match (read_bench(path), run_folder) {
        (Ok(Some(report)), _) => {
            let out = args
                .out
                .clone()
                .unwrap_or_else(|| folder.unwrap_or(Path::new(".")).to_path_buf());
            plot_bench(&report, &out, format)
        }
        (Ok(None) | Err(BenchInputError::NotJson { .. }), Some(dir)) => {
            plot_run(dir, args.out.as_deref(), format)
        }
        (Ok(None), None) => Err(Failure::Input(format!(
            "{}: not a bench report (no \"rows\" array) and not in a run folder",
            path.display()
        ))),
        (Err(e), _) => Err(Failure::input(e)),
    }
}

/// Draws the figures of the run folder `dir` into `out` [default: `dir/figures`].
fn plot_run(dir: &Path, out: Option<&Path>, format: Format) -> Result<(), Failure> {
    let run = load_run(dir)?;
    let out = out.map_or_else(|| dir.join("figures"), Path::to_path_buf);
    // A folder that cannot take the figures is bad input: refused before drawing.
    check_output_dir(&out).map_err(|e| Failure::Input(e.to_string()))?;
    let payload = payload_of(&run);
    let options = Options {
        format,
        paper: paper_points(payload.as_deref()),
        payload,
    };
    let written = draw(&run, &options, &out)?;
    print_written(&out, &written);
    Ok(())
}

/// Draws the transports figure of a bench report into `out`.
fn plot_bench(report: &BenchReport, out: &Path, format: Format) -> Result<(), Failure> {
    check_output_dir(out).map_err(|e| Failure::Input(e.to_string()))?;
    let figures = render_bench(report, format).map_err(|e| Failure::Run(e.into()))?;
    write_figures(out, &figures).map_err(|e| Failure::Run(e.into()))?;
    print_written(out, &figures);
    Ok(())
}

/// `wrote N figures to DIR/: a.svg, b.svg`.
fn print_written(out: &Path, written: &[Figure]) {
    let names: Vec<&str> = written.iter().map(|f| f.file.as_str()).collect();
    print_out(&format!(
        "wrote {} figures to {}/: {}\n",
        names.len(),
        out.display(),
        names.join(", ")
    ));
}
