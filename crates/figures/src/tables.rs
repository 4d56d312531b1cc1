//! The tables of a run, as the README shows them: per controller the paper's
//! Table 2 layout (RMSE and MaxAE of x and z, torque RMS of joint 1 at iterations
//! 1, 10, 30, 50 and the last), the controllers side by side at their first and
//! last iteration, and the loop timing of `latency.json`. Each renders as aligned
//! text, markdown or HTML.

use std::fmt::Write as _;

use deltacell_run_folder::IterationMetrics;

use crate::data::{LatencyRun, Quantiles, Run};

/// A table: a title, a header row, rows of cells and an optional note below.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Table {
    /// What it shows (text above it).
    pub title: String,
    /// Column names; the first names the row labels.
    pub header: Vec<String>,
    /// The rows, each as long as the header.
    pub rows: Vec<Vec<String>>,
    /// Text below it (a controller that stopped early, units).
    pub notes: Vec<String>,
}

impl Table {
    /// Aligned text: the first column left-aligned, the others right-aligned.
    #[must_use]
    pub fn text(&self) -> String {
        let n = self.header.len();
        let mut width = vec![0; n];
        for row in std::iter::once(&self.header).chain(&self.rows) {
            for (w, cell) in width.iter_mut().zip(row) {
                *w = (*w).max(cell.chars().count());
            }
        }
        let mut s = String::new();
        if !self.title.is_empty() {
            let _ = writeln!(s, "{}", self.title);
        }
        for row in std::iter::once(&self.header).chain(&self.rows) {
            let mut line = String::new();
            for (j, (w, cell)) in width.iter().zip(row).enumerate() {
                let pad = w - cell.chars().count();
                if j == 0 {
                    line.push_str(cell);
                    line.push_str(&" ".repeat(pad));
                } else {
                    line.push_str("  ");
                    line.push_str(&" ".repeat(pad));
                    line.push_str(cell);
                }
            }
            let _ = writeln!(s, "{}", line.trim_end());
        }
        for note in &self.notes {
            let _ = writeln!(s, "{note}");
        }
        s
    }

    /// A markdown table, its title in bold above it.
    #[must_use]
    pub fn markdown(&self) -> String {
        let mut s = String::new();
        if !self.title.is_empty() {
            let _ = writeln!(s, "**{}**\n", self.title);
        }
        let cells = |row: &[String]| {
            let escaped: Vec<String> = row.iter().map(|c| c.replace('|', "\\|")).collect();
            format!("| {} |", escaped.join(" | "))
        };
        let _ = writeln!(s, "{}", cells(&self.header));
        let _ = writeln!(s, "{}|", "|---".repeat(self.header.len()));
        for row in &self.rows {
            let _ = writeln!(s, "{}", cells(row));
        }
        if !self.notes.is_empty() {
            s.push('\n');
            for note in &self.notes {
                let _ = writeln!(s, "{note}");
            }
        }
        s
    }

    /// An HTML table with a caption, numbers right-aligned.
    #[must_use]
    pub fn html(&self) -> String {
        let mut s = String::from("<table>\n");
        if !self.title.is_empty() {
            let _ = writeln!(s, "<caption>{}</caption>", escape(&self.title));
        }
        s.push_str("<thead><tr>");
        for h in &self.header {
            let _ = write!(s, "<th>{}</th>", escape(h));
        }
        s.push_str("</tr></thead>\n<tbody>\n");
        for row in &self.rows {
            s.push_str("<tr>");
            for (j, cell) in row.iter().enumerate() {
                let tag = if j == 0 { "th" } else { "td" };
                let _ = write!(s, "<{tag}>{}</{tag}>", escape(cell));
            }
            s.push_str("</tr>\n");
        }
        s.push_str("</tbody>\n</table>\n");
        for note in &self.notes {
            let _ = writeln!(s, "<p class=\"note\">{}</p>", escape(note));
        }
        s
    }
}

/// `text` with `&`, `<`, `>` and `"` escaped for HTML.
#[must_use]
pub fn escape(text: &str) -> String {
    let mut s = String::with_capacity(text.len());
    for ch in text.chars() {
        match ch {
            '&' => s.push_str("&amp;"),
            '<' => s.push_str("&lt;"),
            '>' => s.push_str("&gt;"),
            '"' => s.push_str("&quot;"),
            c => s.push(c),
        }
    }
    s
}

/// Three significant digits the way the README prints them: 185, 13.3, 9.90,
/// 0.692 (the tables' own rule).
pub use deltacell_report::fmt_value;

/// The iterations of the paper's Table 2.
pub const TABLE2_ITERATIONS: [u32; 5] = [1, 10, 30, 50, 90];

/// Those of `wanted` that ran, and the last that ran.
fn columns<'a>(iterations: &'a [IterationMetrics], wanted: &[u32]) -> Vec<&'a IterationMetrics> {
    let mut cols: Vec<&IterationMetrics> = iterations
        .iter()
        .filter(|m| wanted.contains(&m.k))
        .collect();
    if let Some(last) = iterations.last()
        && cols.last().map(|m| m.k) != Some(last.k)
    {
        cols.push(last);
    }
    cols
}

type Row = (&'static str, fn(&IterationMetrics) -> f64);

const TABLE2_ROWS: [Row; 5] = [
    ("RMSE x (mm)", |m| m.rmse_mm.x),
    ("MaxAE x (mm)", |m| m.maxae_mm.x),
    ("RMSE z (mm)", |m| m.rmse_mm.z),
    ("MaxAE z (mm)", |m| m.maxae_mm.z),
    ("torque RMS joint 1 (N·m)", |m| m.torque_rms_nm[0]),
];

/// One table per controller in the layout of the paper's Table 2: RMSE and MaxAE
/// of x and z and the torque RMS of joint 1 at iterations 1, 10, 30, 50, 90 (those
/// that ran) and the last that ran.
#[must_use]
pub fn table2(run: &Run) -> Vec<Table> {
    run.summary
        .controllers
        .iter()
        .map(|c| {
            let cols = columns(&c.iterations, &TABLE2_ITERATIONS);
            let mut header = vec![format!("{} ({})", c.name, c.kind)];
            header.extend(cols.iter().map(|m| format!("k={}", m.k)));
            let rows = TABLE2_ROWS
                .iter()
                .map(|(label, f)| {
                    let mut row = vec![(*label).to_string()];
                    row.extend(cols.iter().map(|m| fmt_value(f(m))));
                    row
                })
                .collect();
            let mut notes = Vec::new();
            if cols.is_empty() {
                notes.push("no iteration completed".to_string());
            }
            if let Some(f) = &c.failure {
                notes.push(format!("{}: {f}", c.ended()));
            }
            Table {
                title: String::new(),
                header,
                rows,
                notes,
            }
        })
        .collect()
}

/// The controllers side by side at their first and last iteration.
#[must_use]
pub fn side_by_side(run: &Run) -> Table {
    let header = [
        "controller",
        "k",
        "RMSE x",
        "RMSE z",
        "MaxAE x",
        "MaxAE z",
        "τ RMS 1",
        "τ max",
        "τ hits",
    ]
    .map(String::from)
    .to_vec();
    let mut rows = Vec::new();
    let mut notes = Vec::new();
    for c in &run.summary.controllers {
        let first = c.iterations.first();
        let last = c
            .iterations
            .last()
            .filter(|l| first.map(|f| f.k) != Some(l.k));
        for m in first.into_iter().chain(last) {
            rows.push(vec![
                c.name.clone(),
                m.k.to_string(),
                fmt_value(m.rmse_mm.x),
                fmt_value(m.rmse_mm.z),
                fmt_value(m.maxae_mm.x),
                fmt_value(m.maxae_mm.z),
                fmt_value(m.torque_rms_nm[0]),
                fmt_value(m.torque_max_nm),
                m.torque_limit_hits.to_string(),
            ]);
        }
        if let Some(f) = &c.failure {
            notes.push(format!("{} {}: {f}", c.name, c.ended()));
        }
    }
    notes.push(
        "errors in mm, torques in N·m; τ hits = samples clipped at the torque limit".to_string(),
    );
    Table {
        title: "controllers side by side, first and last iteration".into(),
        header,
        rows,
        notes,
    }
}

/// Microseconds from nanoseconds, as the README prints them: 0.1, 61.7, 305, 9 699.
fn us(ns: u64) -> String {
    let v = ns as f64 / 1e3;
    if v < 100.0 {
        format!("{v:.1}")
    } else {
        thousands(v.round() as u64)
    }
}

/// `n` with a space between groups of three digits.
fn thousands(n: u64) -> String {
    let digits = n.to_string();
    let mut s = String::new();
    for (j, ch) in digits.chars().enumerate() {
        if j > 0 && (digits.len() - j).is_multiple_of(3) {
            s.push(' ');
        }
        s.push(ch);
    }
    s
}

fn quantiles(q: Option<Quantiles>) -> String {
    match q {
        Some(q) if q.count > 0 => format!(
            "{} / {} / {} / {}",
            us(q.p50_ns),
            us(q.p99_ns),
            us(q.p999_ns),
            us(q.max_ns)
        ),
        _ => "-".into(),
    }
}

/// Cycles neither skipped nor missed, of those recorded (%).
fn on_time(r: &LatencyRun) -> String {
    if r.cycles_recorded == 0 {
        return "-".into();
    }
    let late = r.skipped_cycles + r.command_misses;
    let share = 100.0 * (r.cycles_recorded.saturating_sub(late)) as f64 / r.cycles_recorded as f64;
    format!("{share:.2} %")
}

/// The loop timing of `latency.json` (a `deltacell run`), one column per
/// controller run; `None` for a folder without it (`deltacell sim`).
#[must_use]
pub fn timing(run: &Run) -> Option<Table> {
    let l = run.latency.as_ref()?;
    let mut header = vec!["what".to_string()];
    header.extend(l.runs.iter().map(|r| r.controller.clone()));
    type Cell = fn(&LatencyRun) -> String;
    let rows: [(&str, Cell); 10] = [
        ("cycles recorded / expected", |r| {
            format!(
                "{} / {}{}",
                thousands(r.cycles_recorded),
                thousands(r.cycles_expected),
                if r.safe_stop { ", safe stop" } else { "" }
            )
        }),
        ("period jitter, µs p50 / p99 / p99.9 / max", |r| {
            quantiles(r.period_jitter)
        }),
        ("round trip state → command at the plant, µs", |r| {
            quantiles(r.round_trip)
        }),
        ("  of which state → command published, µs", |r| {
            quantiles(r.round_trip_controller_side)
        }),
        ("  of which command published → plant, µs", |r| {
            quantiles(r.round_trip_plant_side)
        }),
        ("controller compute, µs", |r| {
            quantiles(r.controller_compute)
        }),
        ("overruns / cycles skipped / longest", |r| {
            let longest = r
                .overrun_length
                .filter(|_| r.overruns > 0)
                .map_or("-".to_string(), |q| {
                    format!("{:.1} ms", q.max_ns as f64 / 1e6)
                });
            format!(
                "{} / {} / {longest}",
                thousands(r.overruns),
                thousands(r.skipped_cycles)
            )
        }),
        ("command misses / most in a row", |r| {
            format!(
                "{} / {}",
                thousands(r.command_misses),
                thousands(r.longest_miss_run)
            )
        }),
        ("cycles on time (neither skipped nor missed)", on_time),
        ("samples lost", |r| thousands(r.samples_lost.total())),
    ];
    let realtime = run.is_realtime();
    let rows = rows
        .iter()
        .filter(|(label, _)| realtime || !label.starts_with("period jitter"))
        .map(|(label, f)| {
            let mut row = vec![(*label).to_string()];
            row.extend(l.runs.iter().map(f));
            row
        })
        .collect();
    let mode = if l.mode.is_empty() {
        run.summary.mode.as_str()
    } else {
        l.mode.as_str()
    };
    Some(Table {
        title: format!("loop timing ({mode}; latency.json, µs: p50 / p99 / p99.9 / max)"),
        header,
        rows,
        notes: Vec::new(),
    })
}

/// Every table of the run, in the order the report prints them.
#[must_use]
pub fn all(run: &Run) -> Vec<Table> {
    let mut t = table2(run);
    t.push(side_by_side(run));
    t.extend(timing(run));
    t
}

/// A line naming the run: config, mode, seed, period.
#[must_use]
pub fn heading(run: &Run) -> String {
    let s = &run.summary;
    format!(
        "{} (cell {}): {}, seed {}, h = {} ms",
        s.config,
        s.cell,
        s.mode,
        s.seed,
        s.period_ms()
    )
}

/// The whole report as text, or markdown with `markdown`.
#[must_use]
pub fn report(run: &Run, markdown: bool) -> String {
    let mut s = String::new();
    if markdown {
        let _ = writeln!(s, "`{}`\n", heading(run));
    } else {
        let _ = writeln!(s, "{}\n", heading(run));
    }
    for t in all(run) {
        s.push_str(&if markdown { t.markdown() } else { t.text() });
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_print_as_the_readme_does() {
        assert_eq!(fmt_value(185.4), "185");
        assert_eq!(fmt_value(13.27), "13.3");
        assert_eq!(fmt_value(9.9), "9.90");
        assert_eq!(fmt_value(0.6921), "0.692");
        assert_eq!(fmt_value(0.0), "0");
        assert_eq!(us(100), "0.1");
        assert_eq!(us(61_700), "61.7");
        assert_eq!(us(9_699_000), "9 699");
        assert_eq!(thousands(216_000), "216 000");
        assert_eq!(thousands(12), "12");
    }

    #[test]
    fn a_table_renders_as_text_markdown_and_html() {
        let t = Table {
            title: "t <1>".into(),
            header: vec!["a".into(), "k=1".into()],
            rows: vec![vec!["RMSE x (mm)".into(), "13.3".into()]],
            notes: vec!["stopped: x|y".into()],
        };
        let text = t.text();
        assert!(text.contains("RMSE x (mm)  13.3"), "{text}");
        let md = t.markdown();
        assert!(
            md.contains("| a | k=1 |\n|---|---|\n| RMSE x (mm) | 13.3 |"),
            "{md}"
        );
        let html = t.html();
        assert!(html.contains("<caption>t &lt;1&gt;</caption>"), "{html}");
        assert!(html.contains("<td>13.3</td>"), "{html}");
    }
}
