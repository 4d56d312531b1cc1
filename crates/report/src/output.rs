use std::fmt::Write as _;
use std::fs;
use std::io::{self, Write};
use std::path::Path;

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
    /// Results per controller, in config order.
    pub controllers: Vec<ControllerResult>,
}

/// Header of `trace.csv`.
const TRACE_HEADER: &str =
    "controller,k,i,t_s,qd_1,qd_2,qd_3,q_1,q_2,q_3,tau_1,tau_2,tau_3,xd,yd,zd,x,y,z";

/// Header of `iterations.csv`.
const ITERATIONS_HEADER: &str = "controller,kind,k,rmse_x_mm,rmse_y_mm,rmse_z_mm,maxae_x_mm,maxae_y_mm,maxae_z_mm,\
rmse_q1_rad,rmse_q2_rad,rmse_q3_rad,torque_rms_1_nm,torque_rms_2_nm,torque_rms_3_nm,torque_max_nm,torque_limit_hits";

/// Writes `summary.json`, `iterations.csv` and `trace.csv` into `dir` (created if
/// needed). Each file is written to a temporary name and renamed, so a reader never
/// sees half a file.
///
/// # Errors
/// Any I/O error, with the file it concerns.
pub fn write_run(dir: &Path, summary: &Summary) -> io::Result<()> {
    fs::create_dir_all(dir)?;
    let json = serde_json::to_string_pretty(summary).map_err(io::Error::other)?;
    write_atomic(&dir.join("summary.json"), json.as_bytes())?;
    write_atomic(
        &dir.join("iterations.csv"),
        iterations_csv(summary).as_bytes(),
    )?;
    write_atomic(&dir.join("trace.csv"), trace_csv(summary).as_bytes())?;
    Ok(())
}

fn write_atomic(path: &Path, bytes: &[u8]) -> io::Result<()> {
    let tmp = path.with_extension("tmp");
    let ctx = |e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", path.display()));
    let mut f = fs::File::create(&tmp).map_err(ctx)?;
    f.write_all(bytes).map_err(ctx)?;
    f.sync_all().map_err(ctx)?;
    fs::rename(&tmp, path).map_err(ctx)
}

fn iterations_csv(summary: &Summary) -> String {
    let mut s = String::from(ITERATIONS_HEADER);
    s.push('\n');
    for c in &summary.controllers {
        for m in &c.iterations {
            let _ = writeln!(
                s,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                c.name,
                c.kind,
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
                m.torque_limit_hits
            );
        }
    }
    s
}

/// Full f64 precision: Rust's `Display` for f64 prints the shortest string that
/// parses back to the same bits.
fn trace_csv(summary: &Summary) -> String {
    let mut s = String::from(TRACE_HEADER);
    s.push('\n');
    for c in &summary.controllers {
        for r in &c.trace {
            let p = &r.sample;
            let _ = write!(s, "{},{},{},{}", c.name, p.k, p.i, p.t);
            for v in [&p.q_ref, &p.q, &p.tau, &p.x_ref, &r.x] {
                let _ = write!(s, ",{},{},{}", v.x, v.y, v.z);
            }
            s.push('\n');
        }
    }
    s
}
