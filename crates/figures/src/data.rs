//! A run folder read back: `summary.json` (the authority on which iterations are
//! complete), `iterations.csv` (checked against it), `trace.csv` (the traced
//! iterations, sample by sample) and `latency.json` when there is one.
//!
//! Everything is read and checked before anything is drawn or written: a folder
//! that lacks a file, or holds a cut-short one, is an [`InputError`] naming the file
//! and what is wrong.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

pub use deltacell_run_folder::{
    ControllerResult as ControllerRun, LatencyFile as Latency, LatencyRun, SamplesLost,
    Summary as RunSummary,
};
pub use deltacell_telemetry::Quantiles;

/// A run folder that cannot be used: which file, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: {detail}", file.display())]
pub struct InputError {
    /// The file (or the folder).
    pub file: PathBuf,
    /// One line: what is wrong.
    pub detail: String,
}

fn fail(file: &Path, detail: impl Into<String>) -> InputError {
    InputError {
        file: file.to_path_buf(),
        detail: detail.into(),
    }
}

/// The samples of one traced iteration of one controller, column by column (SI
/// units, as in `trace.csv`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TracedIteration {
    /// The controller's name.
    pub controller: String,
    /// The iteration.
    pub k: u32,
    /// Time into the iteration (s).
    pub t: Vec<f64>,
    /// Desired platform x (m).
    pub xd: Vec<f64>,
    /// Desired platform z (m).
    pub zd: Vec<f64>,
    /// Actual platform x (m).
    pub x: Vec<f64>,
    /// Actual platform z (m).
    pub z: Vec<f64>,
    /// Joint torques τ1, τ2, τ3 applied over the following period (N·m).
    pub tau: [Vec<f64>; 3],
    /// Samples the plant skipped (realtime overruns).
    pub skipped: usize,
}

/// A run folder, read and checked.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// The folder.
    pub dir: PathBuf,
    /// `summary.json`.
    pub summary: RunSummary,
    /// The traced iterations of `trace.csv` that the summary has, in file order.
    pub traces: Vec<TracedIteration>,
    /// `latency.json`, if the folder has one (`deltacell run` writes it).
    pub latency: Option<Latency>,
}

impl Run {
    /// The traced iterations of controller `name`.
    pub fn traces_of<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a TracedIteration> {
        self.traces.iter().filter(move |t| t.controller == name)
    }

    /// Whether `latency.json` holds period jitter (a realtime run).
    #[must_use]
    pub fn is_realtime(&self) -> bool {
        self.latency
            .as_ref()
            .is_some_and(|l| l.realtime_runs().next().is_some())
    }
}

fn read_text(path: &Path) -> Result<String, InputError> {
    std::fs::read_to_string(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            fail(
                path,
                "missing: not a run folder (or the run wrote nothing yet)",
            )
        } else {
            fail(path, format!("cannot read: {e}"))
        }
    })
}

/// Reads and checks the run folder `dir`.
///
/// # Errors
/// The first file that is missing, unreadable, malformed or cut short, and what is
/// wrong with it.
pub fn load(dir: &Path) -> Result<Run, InputError> {
    if !dir.is_dir() {
        return Err(fail(dir, "not a folder"));
    }
    let summary = load_summary(&dir.join("summary.json"))?;
    check_iterations_csv(&dir.join("iterations.csv"), &summary)?;
    let traces = load_trace(&dir.join("trace.csv"), &summary)?;
    let latency_path = dir.join("latency.json");
    let latency = if latency_path.exists() {
        let text = read_text(&latency_path)?;
        Some(serde_json::from_str::<Latency>(&text).map_err(|e| {
            fail(
                &latency_path,
                format!("not the JSON of a run's timing: {e}"),
            )
        })?)
    } else {
        None
    };
    Ok(Run {
        dir: dir.to_path_buf(),
        summary,
        traces,
        latency,
    })
}

fn load_summary(path: &Path) -> Result<RunSummary, InputError> {
    let text = read_text(path)?;
    let s: RunSummary = serde_json::from_str(&text)
        .map_err(|e| fail(path, format!("not the JSON of a run's summary: {e}")))?;
    if s.controllers.is_empty() {
        return Err(fail(
            path,
            "no controller's results: the run stopped before its first controller began",
        ));
    }
    for c in &s.controllers {
        for (n, m) in c.iterations.iter().enumerate() {
            if m.k as usize != n + 1 {
                return Err(fail(
                    path,
                    format!(
                        "controller {}: iteration {} where {} was expected",
                        c.name,
                        m.k,
                        n + 1
                    ),
                ));
            }
        }
    }
    Ok(s)
}

/// Splits `text` into its lines (numbered from 1, the header first), refusing a
/// last line without its end of line: the file was cut in the middle of a row.
fn lines_of<'a>(path: &Path, text: &'a str) -> Result<Vec<&'a str>, InputError> {
    if text.is_empty() {
        return Err(fail(path, "empty: no header"));
    }
    if !text.ends_with('\n') {
        let n = text.lines().count();
        return Err(fail(
            path,
            format!("line {n} is cut short (no end of line): the file is truncated"),
        ));
    }
    Ok(text.lines().collect())
}

/// Field `name`'s index in `header`.
fn column(path: &Path, header: &[&str], name: &str) -> Result<usize, InputError> {
    header.iter().position(|h| *h == name).ok_or_else(|| {
        fail(
            path,
            format!("line 1: no column `{name}` in the header: not the file a run writes"),
        )
    })
}

fn number(path: &Path, line: usize, name: &str, text: &str) -> Result<f64, InputError> {
    text.parse::<f64>().map_err(|_| {
        fail(
            path,
            format!("line {line}, column `{name}`: `{text}` is not a number"),
        )
    })
}

fn integer(path: &Path, line: usize, name: &str, text: &str) -> Result<u64, InputError> {
    text.parse::<u64>().map_err(|_| {
        fail(
            path,
            format!("line {line}, column `{name}`: `{text}` is not a whole number"),
        )
    })
}

fn fields<'a>(
    path: &Path,
    line: usize,
    row: &'a str,
    width: usize,
) -> Result<Vec<&'a str>, InputError> {
    let f: Vec<&str> = row.split(',').collect();
    if f.len() == width {
        Ok(f)
    } else {
        Err(fail(
            path,
            format!(
                "line {line}: {} fields where the header has {width}",
                f.len()
            ),
        ))
    }
}

/// `iterations.csv` must hold a row for every iteration the summary has (it may
/// have one more: a run killed between its two writes).
fn check_iterations_csv(path: &Path, summary: &RunSummary) -> Result<(), InputError> {
    let text = read_text(path)?;
    let lines = lines_of(path, &text)?;
    let header: Vec<&str> = lines[0].split(',').collect();
    let (c_name, c_k) = (
        column(path, &header, "controller")?,
        column(path, &header, "k")?,
    );
    let mut rows: HashMap<&str, u32> = HashMap::new();
    for (n, row) in lines.iter().enumerate().skip(1) {
        let f = fields(path, n + 1, row, header.len())?;
        let k = integer(path, n + 1, "k", f[c_k])?;
        let last = rows.entry(f[c_name]).or_default();
        *last = (*last).max(u32::try_from(k).unwrap_or(u32::MAX));
    }
    for c in &summary.controllers {
        let want = c.iterations.last().map_or(0, |m| m.k);
        let have = rows.get(c.name.as_str()).copied().unwrap_or(0);
        if have < want {
            return Err(fail(
                path,
                format!(
                    "controller {}: rows up to iteration {have}, but summary.json has {want}: the file is truncated",
                    c.name
                ),
            ));
        }
    }
    Ok(())
}

/// The columns of `trace.csv` the figures use.
struct TraceColumns {
    controller: usize,
    k: usize,
    i: usize,
    t: usize,
    tau: [usize; 3],
    xd: usize,
    zd: usize,
    x: usize,
    z: usize,
    skipped: usize,
}

impl TraceColumns {
    /// Where each column is in `header`.
    fn find(path: &Path, header: &[&str]) -> Result<Self, InputError> {
        let col = |name: &str| column(path, header, name);
        Ok(Self {
            controller: col("controller")?,
            k: col("k")?,
            i: col("i")?,
            t: col("t_s")?,
            tau: [col("tau_1")?, col("tau_2")?, col("tau_3")?],
            xd: col("xd")?,
            zd: col("zd")?,
            x: col("x")?,
            z: col("z")?,
            skipped: col("skipped")?,
        })
    }

    /// Appends the sample in the fields `f` of line `line` to `it`.
    fn push_sample(
        &self,
        path: &Path,
        line: usize,
        f: &[&str],
        it: &mut TracedIteration,
    ) -> Result<(), InputError> {
        it.t.push(number(path, line, "t_s", f[self.t])?);
        it.xd.push(number(path, line, "xd", f[self.xd])?);
        it.zd.push(number(path, line, "zd", f[self.zd])?);
        it.x.push(number(path, line, "x", f[self.x])?);
        it.z.push(number(path, line, "z", f[self.z])?);
        for (j, tau) in it.tau.iter_mut().enumerate() {
            let name = ["tau_1", "tau_2", "tau_3"][j];
            tau.push(number(path, line, name, f[self.tau[j]])?);
        }
        if integer(path, line, "skipped", f[self.skipped])? != 0 {
            it.skipped += 1;
        }
        Ok(())
    }
}

/// Samples per completed iteration, as the summary counts them.
fn samples_per_iteration(summary: &RunSummary) -> BTreeMap<(&str, u32), u32> {
    summary
        .controllers
        .iter()
        .flat_map(|ctl| {
            ctl.iterations
                .iter()
                .map(move |m| ((ctl.name.as_str(), m.k), m.samples))
        })
        .collect()
}

/// A traced iteration whose rows (from line `first_line`) have ended holds every
/// sample the summary counts for it, else the file is truncated.
fn check_whole(
    path: &Path,
    samples: &BTreeMap<(&str, u32), u32>,
    it: &TracedIteration,
    first_line: usize,
) -> Result<(), InputError> {
    let want = samples
        .get(&(it.controller.as_str(), it.k))
        .copied()
        .unwrap_or(0);
    if want > 0 && it.t.len() != want as usize {
        return Err(fail(
            path,
            format!(
                "iteration {} of {} (from line {first_line}) has {} of its {want} samples: the file is truncated",
                it.k,
                it.controller,
                it.t.len()
            ),
        ));
    }
    Ok(())
}

fn load_trace(path: &Path, summary: &RunSummary) -> Result<Vec<TracedIteration>, InputError> {
    let text = read_text(path)?;
    let lines = lines_of(path, &text)?;
    let header: Vec<&str> = lines[0].split(',').collect();
    let c = TraceColumns::find(path, &header)?;
    let samples = samples_per_iteration(summary);
    let mut out: Vec<TracedIteration> = Vec::new();
    // Where each group began, for the error of a group cut short.
    let mut first_line = 0;
    let mut current: Option<TracedIteration> = None;
    for (n, row) in lines.iter().enumerate().skip(1) {
        let line = n + 1;
        let f = fields(path, line, row, header.len())?;
        let k = u32::try_from(integer(path, line, "k", f[c.k])?).unwrap_or(u32::MAX);
        let i = integer(path, line, "i", f[c.i])?;
        let same = current
            .as_ref()
            .is_some_and(|it| it.controller == f[c.controller] && it.k == k);
        if !same {
            if let Some(it) = current.take() {
                check_whole(path, &samples, &it, first_line)?;
                out.push(it);
            }
            first_line = line;
            current = Some(TracedIteration {
                controller: f[c.controller].to_string(),
                k,
                ..TracedIteration::default()
            });
        }
        let it = current.as_mut().expect("set above");
        if i != it.t.len() as u64 {
            return Err(fail(
                path,
                format!(
                    "line {line}: sample {i} of iteration {k} of {} where sample {} was expected",
                    it.controller,
                    it.t.len()
                ),
            ));
        }
        c.push_sample(path, line, &f, it)?;
    }
    if let Some(it) = current.take() {
        check_whole(path, &samples, &it, first_line)?;
        out.push(it);
    }
    // Rows of an iteration the summary does not have (a run killed between its
    // writes) are not results: left out.
    out.retain(|it| samples.contains_key(&(it.controller.as_str(), it.k)));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRACE_HEADER: &str =
        "controller,k,i,t_s,qd_1,qd_2,qd_3,q_1,q_2,q_3,tau_1,tau_2,tau_3,xd,yd,zd,x,y,z,skipped";
    const ITERATIONS_HEADER: &str = "controller,kind,k,rmse_x_mm,rmse_y_mm,rmse_z_mm,maxae_x_mm,maxae_y_mm,maxae_z_mm,rmse_q1_rad,rmse_q2_rad,rmse_q3_rad,torque_rms_1_nm,torque_rms_2_nm,torque_rms_3_nm,torque_max_nm,torque_limit_hits,samples,skipped";

    fn summary_json(iterations: u32, samples: u32) -> String {
        let its: Vec<String> = (1..=iterations)
            .map(|k| {
                format!(
                    r#"{{"k": {k}, "rmse_mm": {{"x": 1.0, "y": 0.0, "z": 2.0}}, "maxae_mm": {{"x": 3.0, "y": 0.0, "z": 4.0}},
                    "rmse_joint_rad": [0.1, 0.1, 0.1], "torque_rms_nm": [1.0, 1.0, 1.0], "torque_max_nm": 2.0,
                    "torque_limit_hits": 0, "samples": {samples}, "skipped_samples": 0}}"#
                )
            })
            .collect();
        format!(
            r#"{{"mode": "sim", "config": "c.toml", "cell": "c", "seed": 1, "period_s": 0.001, "metrics_over": "",
            "controllers": [{{"name": "mbilc", "kind": "mbilc", "iterations": [{}]}}]}}"#,
            its.join(",")
        )
    }

    fn write_run(dir: &Path, iterations: u32, samples: u32) {
        std::fs::write(dir.join("summary.json"), summary_json(iterations, samples)).unwrap();
        let mut it = format!("{ITERATIONS_HEADER}\n");
        let mut tr = format!("{TRACE_HEADER}\n");
        for k in 1..=iterations {
            it.push_str(&format!(
                "mbilc,mbilc,{k},1,0,2,3,0,4,0.1,0.1,0.1,1,1,1,2,0,{samples},0\n"
            ));
            for i in 0..samples {
                tr.push_str(&format!(
                    "mbilc,{k},{i},{},0,0,0,0,0,0,1,2,3,-0.15,0,-0.37,-0.149,0,-0.371,0\n",
                    f64::from(i) * 0.001
                ));
            }
        }
        std::fs::write(dir.join("iterations.csv"), it).unwrap();
        std::fs::write(dir.join("trace.csv"), tr).unwrap();
    }

    #[test]
    fn a_whole_run_loads() {
        let d = tempfile::tempdir().unwrap();
        write_run(d.path(), 2, 4);
        let run = load(d.path()).unwrap();
        assert_eq!(run.summary.controllers[0].iterations.len(), 2);
        assert_eq!(run.traces.len(), 2);
        assert_eq!(run.traces[1].k, 2);
        assert_eq!(run.traces[1].tau[2], vec![3.0; 4]);
        assert!(run.latency.is_none());
        assert!(!run.is_realtime());
    }

    #[test]
    fn a_missing_file_is_named() {
        let d = tempfile::tempdir().unwrap();
        let e = load(d.path()).unwrap_err();
        assert_eq!(e.file, d.path().join("summary.json"));
        assert!(e.detail.contains("missing"), "{e}");
        write_run(d.path(), 1, 2);
        std::fs::remove_file(d.path().join("trace.csv")).unwrap();
        assert_eq!(load(d.path()).unwrap_err().file, d.path().join("trace.csv"));
    }

    #[test]
    fn a_trace_cut_in_a_row_or_between_rows_is_truncated() {
        let d = tempfile::tempdir().unwrap();
        write_run(d.path(), 2, 4);
        let path = d.path().join("trace.csv");
        let text = std::fs::read_to_string(&path).unwrap();
        // In the middle of a row.
        std::fs::write(&path, &text[..text.len() - 7]).unwrap();
        let e = load(d.path()).unwrap_err();
        assert_eq!(e.file, path);
        assert!(e.detail.contains("truncated"), "{e}");
        // At the end of a row: the last iteration lacks samples.
        let cut: Vec<&str> = text.lines().collect();
        std::fs::write(&path, cut[..cut.len() - 1].join("\n") + "\n").unwrap();
        let e = load(d.path()).unwrap_err();
        assert!(
            e.detail.contains("has 3 of its 4 samples") && e.detail.contains("truncated"),
            "{e}"
        );
    }

    #[test]
    fn iterations_csv_behind_the_summary_is_truncated() {
        let d = tempfile::tempdir().unwrap();
        write_run(d.path(), 2, 2);
        let path = d.path().join("iterations.csv");
        let text = std::fs::read_to_string(&path).unwrap();
        let cut: Vec<&str> = text.lines().collect();
        std::fs::write(&path, cut[..cut.len() - 1].join("\n") + "\n").unwrap();
        let e = load(d.path()).unwrap_err();
        assert_eq!(e.file, path);
        assert!(e.detail.contains("truncated"), "{e}");
    }

    #[test]
    fn a_summary_that_is_not_json_or_has_no_results_is_refused() {
        let d = tempfile::tempdir().unwrap();
        write_run(d.path(), 1, 2);
        let path = d.path().join("summary.json");
        std::fs::write(&path, "{\"mode\": ").unwrap();
        assert!(load(d.path()).unwrap_err().detail.contains("not the JSON"));
        std::fs::write(
            &path,
            r#"{"mode": "sim", "config": "c", "cell": "c", "seed": 1, "period_s": 0.001, "controllers": []}"#,
        )
        .unwrap();
        assert!(load(d.path()).unwrap_err().detail.contains("no controller"));
    }

    #[test]
    fn trace_rows_beyond_the_summary_are_left_out() {
        let d = tempfile::tempdir().unwrap();
        write_run(d.path(), 2, 3);
        // The summary of iteration 2 never came (a run killed between its writes).
        std::fs::write(d.path().join("summary.json"), summary_json(1, 3)).unwrap();
        let run = load(d.path()).unwrap();
        assert_eq!(run.traces.len(), 1);
    }
}
