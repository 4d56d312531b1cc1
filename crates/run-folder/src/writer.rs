//! Writing a run folder: whole rows at a time, a failed append cut back off, the
//! summary replaced atomically, so that a folder holds complete rows only.

use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{self, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use crate::contract::{ITERATIONS_HEADER, TRACE_HEADER};
use crate::{Change, ControllerResult, IterationMetrics, METRICS_OVER, Summary, TraceRow};

/// Makes sure `dir` can take a run's files before anything runs: creates it (and
/// its parents) and writes and removes a probe file in it.
///
/// # Errors
/// One line naming the folder and the OS error, e.g. `output folder runs/a: cannot
/// create it: Not a directory (os error 20)`.
pub fn check_output_dir(dir: &Path) -> io::Result<()> {
    let fail = |what: &str, e: io::Error| {
        io::Error::new(
            e.kind(),
            format!("output folder {}: {what}: {e}", dir.display()),
        )
    };
    fs::create_dir_all(dir).map_err(|e| fail("cannot create it", e))?;
    let probe = dir.join(format!(".deltacell-probe-{}", std::process::id()));
    let written = File::create(&probe).and_then(|mut f| f.write_all(b"probe\n"));
    let removed = fs::remove_file(&probe);
    written.map_err(|e| fail("cannot write in it", e))?;
    removed.map_err(|e| fail("cannot remove a file from it", e))
}

/// Writes `summary.json`, `iterations.csv` and `trace.csv` into `dir` (created if
/// needed) from a complete summary, through the same [`RunWriter`] a logger uses
/// while the cell runs, so both produce the same bytes.
///
/// On a write error the files keep what was complete (see [`RunWriter`]) and
/// `summary.json` (if it can still be written) ends with the controller being
/// written, its `failure` saying which file failed and why.
///
/// # Errors
/// The first I/O error, naming the file it concerns.
pub fn write_run(dir: &Path, summary: &Summary) -> io::Result<()> {
    let mut w = RunWriter::create(dir, RunHeader::of(summary))?;
    for c in &summary.controllers {
        if let Err(e) = write_controller(&mut w, c) {
            let why = format!("writing {e}");
            let failure = match &c.failure {
                Some(f) => format!("{f}; {why}"),
                None => why,
            };
            // Best effort: it may be summary.json itself that cannot be written.
            let _ = w.end_controller(Some(failure));
            return Err(e);
        }
        w.end_controller(c.failure.clone())?;
    }
    w.finish().map(|_| ())
}

fn write_controller(w: &mut RunWriter, c: &ControllerResult) -> io::Result<()> {
    w.begin_controller(&c.name, &c.kind)?;
    let mut rows = c.trace.as_slice();
    for m in &c.iterations {
        let n = rows.iter().take_while(|r| r.sample.k == m.k).count();
        w.iteration(m, &rows[..n])?;
        rows = &rows[n..];
    }
    Ok(())
}

/// The fields of `summary.json` that describe the run rather than its results.
#[derive(Debug, Clone, PartialEq)]
pub struct RunHeader {
    /// `sim`, `lockstep` or `realtime`.
    pub mode: String,
    /// The config file, as given.
    pub config: String,
    /// The cell's name.
    pub cell: String,
    /// The seed of the disturbance.
    pub seed: u64,
    /// Control period (s).
    pub period_s: f64,
    /// The `--set` settings over the config.
    pub settings: Vec<String>,
}

impl RunHeader {
    fn of(s: &Summary) -> Self {
        Self {
            mode: s.mode.clone(),
            config: s.config.clone(),
            cell: s.cell.clone(),
            seed: s.seed,
            period_s: s.period_s,
            settings: s.settings.clone(),
        }
    }
}

/// One CSV file, written whole rows at a time: every append is one `write_all`,
/// and an append that fails is cut back off, so the file holds complete rows only.
#[derive(Debug)]
struct Csv {
    path: PathBuf,
    file: File,
    /// Bytes written and kept (the header included).
    len: u64,
    /// The header, until it is written.
    header: Option<&'static str>,
    /// A regular file (one that can be cut back; a device such as /dev/full holds
    /// nothing to cut).
    regular: bool,
}

impl Csv {
    /// Creates (or truncates) the file; a symbolic link is followed.
    fn create(path: PathBuf, header: &'static str) -> io::Result<Self> {
        let file = File::create(&path).map_err(|e| ctx(&path, e))?;
        let regular = file.metadata().map_err(|e| ctx(&path, e))?.is_file();
        Ok(Self {
            path,
            file,
            len: 0,
            header: Some(header),
            regular,
        })
    }

    /// Appends `rows` (after the header, if it is not written yet) in one write.
    fn append(&mut self, rows: &[u8]) -> io::Result<()> {
        let with_header;
        let bytes = match self.header {
            Some(h) => {
                let mut b = Vec::with_capacity(h.len() + 1 + rows.len());
                b.extend_from_slice(h.as_bytes());
                b.push(b'\n');
                b.extend_from_slice(rows);
                with_header = b;
                with_header.as_slice()
            }
            None => rows,
        };
        match self.file.write_all(bytes) {
            Ok(()) => {
                self.len += bytes.len() as u64;
                self.header = None;
                Ok(())
            }
            Err(e) => {
                let len = self.len;
                Err(self.cut_back(len, ctx(&self.path, e)))
            }
        }
    }

    /// The header, if it is not written yet.
    fn write_header(&mut self) -> io::Result<()> {
        if self.header.is_some() {
            self.append(&[])
        } else {
            Ok(())
        }
    }

    /// Cuts the file back to `len` bytes (what it held before a failed write) and
    /// returns `e`, with a note if that failed too.
    fn cut_back(&mut self, len: u64, e: io::Error) -> io::Error {
        if !self.regular {
            return e;
        }
        let cut = self
            .file
            .set_len(len)
            .and_then(|()| self.file.seek(SeekFrom::Start(len)).map(|_| ()));
        self.len = len;
        match cut {
            Ok(()) => e,
            Err(c) => io::Error::new(
                e.kind(),
                format!("{e}; cutting it back to its last complete row failed: {c}"),
            ),
        }
    }
}

/// The first error met, kept (its kind and text) for every later check: a
/// writer that met one writes nothing more and says why at each call that can.
#[derive(Debug, Clone, Default)]
pub struct Fault(Option<(io::ErrorKind, String)>);

impl Fault {
    /// Keeps `text` (of kind `kind`) unless an error was kept before.
    pub fn keep(&mut self, kind: io::ErrorKind, text: String) {
        self.0.get_or_insert((kind, text));
    }

    /// An error was kept.
    #[must_use]
    pub fn is_set(&self) -> bool {
        self.0.is_some()
    }

    /// The error kept, if any.
    #[must_use]
    pub fn error(&self) -> Option<io::Error> {
        self.0
            .as_ref()
            .map(|(kind, text)| io::Error::new(*kind, text.clone()))
    }

    /// The error kept, if any, as a result.
    ///
    /// # Errors
    /// That error.
    pub fn check(&self) -> io::Result<()> {
        self.error().map_or(Ok(()), Err)
    }
}

/// Writes a run's files as it goes: after every iteration `iterations.csv` and
/// `trace.csv` have its rows and `summary.json` is replaced atomically, so a run
/// that dies leaves every completed iteration on disk.
///
/// What it guarantees when a write fails (disk full, I/O error):
/// - An iteration is committed in three steps: its trace rows (one write), its
///   `iterations.csv` row (one write), then `summary.json` (written to
///   `summary.tmp`, renamed over). If a step fails, both CSVs are cut back to their
///   length before that iteration and the iteration is dropped from the summary:
///   the three files hold the same iterations, the CSVs whole rows only (if the
///   cut itself fails, the error says so).
/// - `summary.json` is only ever replaced whole: it is the last complete version.
/// - The error names the file and the OS error (`/run/trace.csv: No space left on
///   device (os error 28)`). The writer is then faulted: it writes no CSV any more
///   and every later call that would returns the same error, but
///   [`RunWriter::end_controller`] still writes `summary.json`, so the `failure`
///   given there (which file, why) reaches it if that file can be written.
///
/// The CSV headers are written when the first controller begins (or at
/// [`RunWriter::finish`]).
#[derive(Debug)]
pub struct RunWriter {
    dir: PathBuf,
    summary: Summary,
    iterations: Csv,
    trace: Csv,
    /// The first write error: once set, no CSV is written.
    fault: Fault,
    line: String,
    block: String,
}

impl RunWriter {
    /// Creates `dir`, the two CSV files (their headers come with the first
    /// controller) and `summary.json`.
    ///
    /// # Errors
    /// Any I/O error, naming the folder or the file.
    pub fn create(dir: &Path, header: RunHeader) -> io::Result<Self> {
        fs::create_dir_all(dir).map_err(|e| ctx(dir, e))?;
        let mut w = Self {
            dir: dir.to_path_buf(),
            iterations: Csv::create(dir.join("iterations.csv"), ITERATIONS_HEADER)?,
            trace: Csv::create(dir.join("trace.csv"), TRACE_HEADER)?,
            summary: Summary {
                format: crate::FORMAT,
                mode: header.mode,
                config: header.config,
                cell: header.cell,
                seed: header.seed,
                period_s: header.period_s,
                metrics_over: METRICS_OVER.to_string(),
                controllers: Vec::new(),
                record_ends: None,
                settings: header.settings,
                changes: Vec::new(),
            },
            fault: Fault::default(),
            line: String::with_capacity(512),
            block: String::new(),
        };
        w.write_summary()?;
        Ok(w)
    }

    /// Starts the results of the next controller.
    ///
    /// # Errors
    /// Any I/O error; the fault of a faulted writer (the controller is added to the
    /// summary all the same, for [`RunWriter::end_controller`] to say why).
    pub fn begin_controller(&mut self, name: &str, kind: &str) -> io::Result<()> {
        self.summary.controllers.push(ControllerResult {
            name: name.to_string(),
            kind: kind.to_string(),
            iterations: Vec::new(),
            failure: None,
            trace: Vec::new(),
        });
        self.write_headers()?;
        self.write_summary()
    }

    /// Adds one completed iteration of the current controller and the trace rows
    /// recorded in it: all three files have it, or none (see [`RunWriter`]).
    ///
    /// # Errors
    /// Any I/O error, naming the file; the fault of a faulted writer; also if no
    /// controller was begun.
    pub fn iteration(&mut self, m: &IterationMetrics, trace: &[TraceRow]) -> io::Result<()> {
        self.write_headers()?;
        let c = self
            .summary
            .controllers
            .last()
            .ok_or_else(|| io::Error::other("iteration before begin_controller"))?;
        self.line.clear();
        iterations_row(&mut self.line, &c.name, &c.kind, m);
        self.block.clear();
        for r in trace {
            trace_row(&mut self.block, &c.name, r);
        }
        let marks = (self.trace.len, self.iterations.len);
        if let Err(e) = self.trace.append(self.block.as_bytes()) {
            return Err(self.faulted(e));
        }
        if let Err(e) = self.iterations.append(self.line.as_bytes()) {
            let e = self.trace.cut_back(marks.0, e);
            return Err(self.faulted(e));
        }
        if let Some(c) = self.summary.controllers.last_mut() {
            c.iterations.push(*m);
        }
        if let Err(e) = self.write_summary() {
            if let Some(c) = self.summary.controllers.last_mut() {
                c.iterations.pop();
            }
            let e = self.trace.cut_back(marks.0, e);
            return Err(self.iterations.cut_back(marks.1, e));
        }
        Ok(())
    }

    /// An operator's change to the running cell: listed in `summary.json`.
    ///
    /// # Errors
    /// An I/O error writing `summary.json`.
    pub fn change(&mut self, change: Change) -> io::Result<()> {
        self.summary.changes.push(change);
        self.write_summary()
    }

    /// Closes the current controller, with the reason it stopped early if it did.
    /// Writes `summary.json` even if the writer is faulted.
    ///
    /// # Errors
    /// An I/O error writing `summary.json`.
    pub fn end_controller(&mut self, failure: Option<String>) -> io::Result<()> {
        if let Some(c) = self.summary.controllers.last_mut() {
            c.failure = failure;
        }
        self.write_summary()
    }

    /// The summary as written so far.
    #[must_use]
    pub fn summary(&self) -> &Summary {
        &self.summary
    }

    /// The first write error, if one happened (then no CSV is written any more).
    #[must_use]
    pub fn fault(&self) -> Option<io::Error> {
        self.fault.error()
    }

    /// Writes what is pending (the headers of a run without controllers, the
    /// summary) and returns the summary.
    ///
    /// # Errors
    /// Any I/O error; the fault of a faulted writer.
    pub fn finish(mut self) -> io::Result<Summary> {
        self.write_headers()?;
        self.write_summary()?;
        Ok(self.summary)
    }

    /// The CSV headers, if not written yet; the fault of a faulted writer.
    fn write_headers(&mut self) -> io::Result<()> {
        if let Some(e) = self.fault() {
            return Err(e);
        }
        let written = self
            .iterations
            .write_header()
            .and_then(|()| self.trace.write_header());
        written.map_err(|e| self.faulted(e))
    }

    fn write_summary(&mut self) -> io::Result<()> {
        let json = serde_json::to_string_pretty(&self.summary)
            .map_err(|e| io::Error::other(format!("summary.json: {e}")));
        match json.and_then(|j| write_atomic(&self.dir.join("summary.json"), j.as_bytes())) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.faulted(e)),
        }
    }

    /// Records `e` as the fault if it is the first; returns it.
    fn faulted(&mut self, e: io::Error) -> io::Error {
        self.fault.keep(e.kind(), e.to_string());
        e
    }
}

fn ctx(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

/// Writes `path` whole or not at all: `bytes` go to `<stem>.tmp` beside it, which is
/// then renamed over it. A failed write removes the temporary file and names `path`.
fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = path.with_extension("tmp");
    if let Err(e) = fs::write(&tmp, bytes) {
        let _ = fs::remove_file(&tmp);
        return Err(ctx(path, e));
    }
    fs::rename(&tmp, path).map_err(|e| ctx(path, e))
}
fn iterations_row(s: &mut String, name: &str, kind: &str, m: &IterationMetrics) {
    let _ = writeln!(
        s,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        name,
        kind,
        m.k,
        m.rmse_mm.x,
        m.rmse_mm.y,
        m.rmse_mm.z,
        m.maxae_mm.x,
        m.maxae_mm.y,
        m.maxae_mm.z,
        m.rmse_joint_rad[0],
        m.rmse_joint_rad[1],
        m.rmse_joint_rad[2],
        m.torque_rms_nm[0],
        m.torque_rms_nm[1],
        m.torque_rms_nm[2],
        m.torque_max_nm,
        m.torque_limit_hits,
        m.samples,
        m.skipped_samples,
        u8::from(m.diverged),
        m.revision,
        m.held_s
    );
}

/// Full f64 precision: Rust's `Display` for f64 prints the shortest string that
/// parses back to the same bits.
fn trace_row(s: &mut String, name: &str, r: &TraceRow) {
    let p = &r.sample;
    let _ = write!(s, "{},{},{},{}", name, p.k, p.i, p.t);
    for v in [&p.q_ref, &p.q, &p.tau, &p.x_ref, &r.x] {
        let _ = write!(s, ",{},{},{}", v.x, v.y, v.z);
    }
    let _ = writeln!(s, ",{}", u8::from(p.skipped));
}

#[cfg(test)]
mod tests {
    use std::os::unix::fs::symlink;

    use nalgebra::Vector3;

    use super::*;
    use crate::SampleRecord;

    /// A scratch folder of this test process, empty.
    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("deltacell-report-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    fn header() -> RunHeader {
        RunHeader {
            mode: "sim".into(),
            config: "case.toml".into(),
            cell: "case".into(),
            seed: 1,
            period_s: 0.001,
            settings: Vec::new(),
        }
    }

    fn rows(k: u32) -> Vec<TraceRow> {
        (0..2)
            .map(|i| TraceRow {
                sample: SampleRecord {
                    k,
                    i,
                    t: i as f64 * 0.001,
                    q_ref: Vector3::new(0.1, 0.2, 0.3),
                    x_ref: Vector3::new(0.0, 0.0, -0.37),
                    q: Vector3::new(0.1, 0.2, 0.3),
                    tau: Vector3::new(1.0, 2.0, 3.0),
                    limited: false,
                    skipped: false,
                },
                x: Vector3::new(0.0, 0.0, -0.37),
            })
            .collect()
    }

    fn summary_of(dir: &Path) -> serde_json::Value {
        serde_json::from_str(&fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
    }

    #[test]
    fn a_full_trace_file_faults_the_writer_and_the_summary_says_why() {
        let d = scratch("full-trace");
        symlink("/dev/full", d.join("trace.csv")).unwrap();
        let mut w = RunWriter::create(&d, header()).unwrap();
        let e = w.begin_controller("mbilc", "mbilc").unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("trace.csv: No space left on device (os error 28)"),
            "{text}"
        );
        assert_eq!(w.fault().unwrap().to_string(), text);
        // Faulted: no CSV is written any more, the same error every time.
        assert_eq!(
            w.iteration(&IterationMetrics::example(1), &rows(1))
                .unwrap_err()
                .to_string(),
            text
        );
        w.end_controller(Some(format!("writing {e}"))).unwrap();
        let s = summary_of(&d);
        assert!(
            s["controllers"][0]["failure"]
                .as_str()
                .unwrap()
                .contains("trace.csv")
        );
        assert_eq!(
            s["controllers"][0]["iterations"].as_array().unwrap().len(),
            0
        );
        // iterations.csv: its header, no row (it matches the summary).
        let csv = fs::read_to_string(d.join("iterations.csv")).unwrap();
        assert_eq!(csv, format!("{ITERATIONS_HEADER}\n"));
        assert!(w.finish().is_err());
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn a_failed_summary_cuts_the_csvs_back_to_the_last_complete_iteration() {
        let d = scratch("full-summary");
        let mut w = RunWriter::create(&d, header()).unwrap();
        w.begin_controller("mbilc", "mbilc").unwrap();
        w.iteration(&IterationMetrics::example(1), &rows(1))
            .unwrap();
        let before = |f: &str| fs::read(d.join(f)).unwrap();
        let (iterations, trace) = (before("iterations.csv"), before("trace.csv"));
        // summary.json of iteration 2 cannot be written: the CSVs lose its rows again.
        symlink("/dev/full", d.join("summary.tmp")).unwrap();
        let e = w
            .iteration(&IterationMetrics::example(2), &rows(2))
            .unwrap_err();
        assert!(
            e.to_string()
                .contains("summary.json: No space left on device"),
            "{e}"
        );
        assert_eq!(before("iterations.csv"), iterations);
        assert_eq!(before("trace.csv"), trace);
        assert_eq!(
            summary_of(&d)["controllers"][0]["iterations"]
                .as_array()
                .unwrap()
                .len(),
            1
        );
        // The temporary file went with the failure: the reason can be written now.
        assert!(!d.join("summary.tmp").exists());
        w.end_controller(Some(format!("writing {e}"))).unwrap();
        let s = summary_of(&d);
        assert_eq!(
            s["controllers"][0]["iterations"].as_array().unwrap().len(),
            1
        );
        assert!(
            s["controllers"][0]["failure"]
                .as_str()
                .unwrap()
                .contains("summary.json")
        );
        assert_eq!(String::from_utf8(iterations).unwrap().lines().count(), 2);
        assert_eq!(String::from_utf8(trace).unwrap().lines().count(), 3);
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn write_run_says_in_the_summary_which_file_failed() {
        let d = scratch("write-run");
        symlink("/dev/full", d.join("iterations.csv")).unwrap();
        let c = ControllerResult {
            name: "pid".into(),
            kind: "pid".into(),
            iterations: vec![IterationMetrics::example(1)],
            failure: None,
            trace: rows(1),
        };
        let summary = Summary {
            format: crate::FORMAT,
            mode: "sim".into(),
            config: "case.toml".into(),
            cell: "case".into(),
            seed: 1,
            period_s: 0.001,
            metrics_over: METRICS_OVER.into(),
            controllers: vec![c],
            record_ends: None,
            settings: Vec::new(),
            changes: Vec::new(),
        };
        let e = write_run(&d, &summary).unwrap_err();
        assert!(
            e.to_string()
                .contains("iterations.csv: No space left on device"),
            "{e}"
        );
        let s = summary_of(&d);
        let f = s["controllers"][0]["failure"].as_str().unwrap();
        assert!(
            f.starts_with("writing ") && f.contains("iterations.csv"),
            "{f}"
        );
        assert_eq!(
            s["controllers"][0]["iterations"].as_array().unwrap().len(),
            0
        );
        // Without the fault, the same summary is written whole.
        fs::remove_file(d.join("iterations.csv")).unwrap();
        write_run(&d, &summary).unwrap();
        assert_eq!(
            summary_of(&d)["controllers"][0]["iterations"]
                .as_array()
                .unwrap()
                .len(),
            1
        );
        fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_output_folder_that_cannot_be_made_is_named() {
        let d = scratch("check");
        fs::write(d.join("file"), "").unwrap();
        let bad = d.join("file").join("out");
        let e = check_output_dir(&bad).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "output folder {}: cannot create it: Not a directory (os error 20)",
                bad.display()
            )
        );
        let good = d.join("a").join("b");
        check_output_dir(&good).unwrap();
        assert_eq!(fs::read_dir(&good).unwrap().count(), 0, "the probe is gone");
        fs::remove_dir_all(&d).unwrap();
    }
}
