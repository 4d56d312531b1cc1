use std::fmt::Write as _;
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::{IterationMetrics, TraceRow};

/// One controller's results.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ControllerResult {
    /// The controller's name in the config.
    pub name: String,
    /// Its kind: `mbilc`, `pid` or `pdilc`.
    pub kind: String,
    /// Metrics of every completed iteration.
    pub iterations: Vec<IterationMetrics>,
    /// Why the run stopped early, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// The traced samples (written to `trace.csv`, not to the summary).
    #[serde(skip)]
    pub trace: Vec<TraceRow>,
}

/// Everything `summary.json` holds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// How the cell ran: `sim`, `lockstep` or `realtime`.
    pub mode: String,
    /// The config file, as given.
    pub config: String,
    /// The cell's name.
    pub cell: String,
    /// The seed of the disturbance.
    pub seed: u64,
    /// Control period (s).
    pub period_s: f64,
    /// Over which samples the per-iteration metrics are computed.
    pub metrics_over: String,
    /// Results per controller, in config order.
    pub controllers: Vec<ControllerResult>,
}

/// What [`Summary::metrics_over`] says.
pub const METRICS_OVER: &str = "every sample of each iteration (`samples`), skipped ones included: the plant integrated a skipped period with the held command, so the robot's position there is known; `skipped_samples` says how many the controller did not measure";

/// Header of `trace.csv`.
const TRACE_HEADER: &str =
    "controller,k,i,t_s,qd_1,qd_2,qd_3,q_1,q_2,q_3,tau_1,tau_2,tau_3,xd,yd,zd,x,y,z,skipped";

/// Header of `iterations.csv`.
const ITERATIONS_HEADER: &str = "controller,kind,k,rmse_x_mm,rmse_y_mm,rmse_z_mm,maxae_x_mm,maxae_y_mm,maxae_z_mm,\
rmse_q1_rad,rmse_q2_rad,rmse_q3_rad,torque_rms_1_nm,torque_rms_2_nm,torque_rms_3_nm,torque_max_nm,torque_limit_hits,samples,skipped";

/// Writes `summary.json`, `iterations.csv` and `trace.csv` into `dir` (created if
/// needed) from a complete summary, through the same [`RunWriter`] a logger uses
/// while the cell runs, so both produce the same bytes.
///
/// # Errors
/// Any I/O error, with the file it concerns.
pub fn write_run(dir: &Path, summary: &Summary) -> io::Result<()> {
    let mut w = RunWriter::create(dir, RunHeader::of(summary))?;
    for c in &summary.controllers {
        w.begin_controller(&c.name, &c.kind)?;
        let mut rows = c.trace.as_slice();
        for m in &c.iterations {
            let n = rows.iter().take_while(|r| r.sample.k == m.k).count();
            w.iteration(m, &rows[..n])?;
            rows = &rows[n..];
        }
        w.end_controller(c.failure.clone())?;
    }
    w.finish().map(|_| ())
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
}

impl RunHeader {
    fn of(s: &Summary) -> Self {
        Self {
            mode: s.mode.clone(),
            config: s.config.clone(),
            cell: s.cell.clone(),
            seed: s.seed,
            period_s: s.period_s,
        }
    }
}

/// Writes a run's files as it goes: after every iteration `iterations.csv` and
/// `trace.csv` are flushed and `summary.json` is replaced atomically, so a run that
/// dies leaves every completed iteration on disk.
#[derive(Debug)]
pub struct RunWriter {
    dir: PathBuf,
    summary: Summary,
    iterations: BufWriter<File>,
    trace: BufWriter<File>,
    line: String,
}

impl RunWriter {
    /// Creates `dir` and the three files (with their headers).
    ///
    /// # Errors
    /// Any I/O error, naming the file.
    pub fn create(dir: &Path, header: RunHeader) -> io::Result<Self> {
        fs::create_dir_all(dir).map_err(|e| ctx(dir, e))?;
        let open = |name: &str, head: &str| -> io::Result<BufWriter<File>> {
            let path = dir.join(name);
            let mut f = BufWriter::new(File::create(&path).map_err(|e| ctx(&path, e))?);
            writeln!(f, "{head}").map_err(|e| ctx(&path, e))?;
            Ok(f)
        };
        let mut w = Self {
            dir: dir.to_path_buf(),
            iterations: open("iterations.csv", ITERATIONS_HEADER)?,
            trace: open("trace.csv", TRACE_HEADER)?,
            summary: Summary {
                mode: header.mode,
                config: header.config,
                cell: header.cell,
                seed: header.seed,
                period_s: header.period_s,
                metrics_over: METRICS_OVER.to_string(),
                controllers: Vec::new(),
            },
            line: String::with_capacity(512),
        };
        w.flush()?;
        Ok(w)
    }

    /// Starts the results of the next controller.
    ///
    /// # Errors
    /// Any I/O error.
    pub fn begin_controller(&mut self, name: &str, kind: &str) -> io::Result<()> {
        self.summary.controllers.push(ControllerResult {
            name: name.to_string(),
            kind: kind.to_string(),
            iterations: Vec::new(),
            failure: None,
            trace: Vec::new(),
        });
        self.flush()
    }

    /// Adds one completed iteration of the current controller and the trace rows
    /// recorded in it.
    ///
    /// # Errors
    /// Any I/O error; also if no controller was begun.
    pub fn iteration(&mut self, m: &IterationMetrics, trace: &[TraceRow]) -> io::Result<()> {
        let c = self
            .summary
            .controllers
            .last_mut()
            .ok_or_else(|| io::Error::other("iteration before begin_controller"))?;
        c.iterations.push(*m);
        self.line.clear();
        iterations_row(&mut self.line, &c.name, &c.kind, m);
        self.iterations.write_all(self.line.as_bytes())?;
        for r in trace {
            self.line.clear();
            trace_row(&mut self.line, &c.name, r);
            self.trace.write_all(self.line.as_bytes())?;
        }
        self.flush()
    }

    /// Closes the current controller, with the reason it stopped early if it did.
    ///
    /// # Errors
    /// Any I/O error.
    pub fn end_controller(&mut self, failure: Option<String>) -> io::Result<()> {
        if let Some(c) = self.summary.controllers.last_mut() {
            c.failure = failure;
        }
        self.flush()
    }

    /// The summary as written so far.
    #[must_use]
    pub fn summary(&self) -> &Summary {
        &self.summary
    }

    /// Flushes everything and returns the summary.
    ///
    /// # Errors
    /// Any I/O error.
    pub fn finish(mut self) -> io::Result<Summary> {
        self.flush()?;
        Ok(self.summary)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.iterations.flush()?;
        self.trace.flush()?;
        let json = serde_json::to_string_pretty(&self.summary).map_err(io::Error::other)?;
        write_atomic(&self.dir.join("summary.json"), json.as_bytes())
    }
}

fn ctx(path: &Path, e: io::Error) -> io::Error {
    io::Error::new(e.kind(), format!("{}: {e}", path.display()))
}

fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = path.with_extension("tmp");
    fs::write(&tmp, bytes).map_err(|e| ctx(&tmp, e))?;
    fs::rename(&tmp, path).map_err(|e| ctx(path, e))
}

fn iterations_row(s: &mut String, name: &str, kind: &str, m: &IterationMetrics) {
    let _ = writeln!(
        s,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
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
        m.skipped_samples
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
