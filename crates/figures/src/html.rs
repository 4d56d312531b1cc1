//! `index.html` of a run folder: its tables and its figures (linked relative to
//! the folder, `figures/<file>`), one page with its style inline: viewable offline,
//! nothing fetched.

use std::fmt::Write as _;

use crate::data::Run;
use crate::plot::{Figure, PaperPoint};
use crate::tables::{self, escape};

const STYLE: &str = "body{font-family:sans-serif;margin:2em auto;max-width:1250px;color:#222;padding:0 1em}\
h1{font-size:1.5em}h2{font-size:1.2em;margin-top:2em;border-bottom:1px solid #ccc}\
table{border-collapse:collapse;margin:1em 0}caption{text-align:left;font-weight:bold;padding:.3em 0}\
th,td{border:1px solid #ccc;padding:.25em .6em}td{text-align:right;font-variant-numeric:tabular-nums}\
thead th{background:#f2f2f2}tbody th{text-align:left;font-weight:normal}\
.note{color:#555;margin:.2em 0}.failure{color:#a00}\
figure{margin:1.5em 0}figure img{max-width:100%;border:1px solid #ddd}figcaption{color:#555}";

/// The page: a heading naming the run, the tables, the paper's numbers beside
/// ours, then every figure of `figures` (linked as `<figures_dir>/<file>`).
#[must_use]
pub fn index(
    run: &Run,
    figures: &[Figure],
    figures_dir: &str,
    notes: &[String],
    paper: &[PaperPoint],
) -> String {
    let s = &run.summary;
    let mut h = String::new();
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
<title>deltacell: {}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n",
        escape(&s.cell)
    );
    let _ = writeln!(h, "<h1>deltacell run: {}</h1>", escape(&s.cell));
    let _ = writeln!(h, "<p>{}</p>", escape(&tables::heading(run)));
    for c in &s.controllers {
        if let Some(f) = &c.failure {
            let _ = writeln!(
                h,
                "<p class=\"failure\">{} {} after {} iteration(s): {}</p>",
                escape(&c.name),
                c.ended(),
                c.iterations.len(),
                escape(f)
            );
        }
    }
    for n in notes {
        let _ = writeln!(h, "<p class=\"note\">{}</p>", escape(n));
    }
    h.push_str("<h2>Tables</h2>\n<p class=\"note\">Per controller, the layout of the paper's Table 2 (iterations 1, 10, 30, 50, 90 and the last that ran); errors in mm, torques in N·m.</p>\n");
    for t in tables::all(run) {
        h.push_str(&t.html());
    }
    h.push_str(&beside_the_paper(run, paper));
    h.push_str("<h2>Figures</h2>\n");
    for f in figures {
        let src = format!("{figures_dir}/{}", f.file);
        let _ = writeln!(
            h,
            "<figure><a href=\"{0}\"><img src=\"{0}\" alt=\"{1}\"></a><figcaption>{1} (<code>{2}</code>)</figcaption></figure>",
            escape(&src),
            escape(&f.caption),
            escape(&f.file)
        );
    }
    h.push_str("</body>\n</html>\n");
    h
}

/// The paper's numbers that this run's controllers have, ours and the ratio.
fn beside_the_paper(run: &Run, paper: &[PaperPoint]) -> String {
    const PANELS: [&str; 4] = ["RMSE x", "RMSE z", "MaxAE x", "MaxAE z"];
    let mut rows = String::new();
    for p in paper {
        let Some(c) = run.summary.controllers.iter().find(|c| c.kind == p.kind) else {
            continue;
        };
        let ours = c
            .iterations
            .iter()
            .find(|m| m.k == p.k && !m.diverged)
            .map(|m| [m.rmse_mm.x, m.rmse_mm.z, m.maxae_mm.x, m.maxae_mm.z][p.panel.min(3)]);
        let (o, r) = ours.map_or_else(
            || ("not reached".to_string(), "–".to_string()),
            |v| (tables::fmt_value(v), format!("{:.2}×", v / p.value)),
        );
        let _ = writeln!(
            rows,
            "<tr><th>{} {} k = {}</th><td>{}</td><td>{o}</td><td>{r}</td></tr>",
            escape(&c.name),
            PANELS[p.panel.min(3)],
            p.k,
            p.value
        );
    }
    if rows.is_empty() {
        return String::new();
    }
    format!(
        "<h2>Beside the paper</h2>\n<table><thead><tr><th>number (mm)</th><th>paper</th><th>ours</th><th>ours / paper</th></tr></thead><tbody>\n{rows}</tbody></table>\n"
    )
}
