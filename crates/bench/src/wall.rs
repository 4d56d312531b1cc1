//! The throughput rows: what a user's commands take on `--config` (`sim` with and
//! without its record, the lockstep `run`), each a child process run to its end.

use std::ffi::OsString;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use deltacell_config::Scenario;

use crate::affinity::unpin;
use crate::error::chain;
use crate::options::BenchOptions;
use crate::report::{WALL_RUN, WALL_SIM, WALL_SIM_BARE, WallRow};
use crate::scenarios::as_given;

/// User + sys CPU time of this process's waited-for children so far (s).
fn children_cpu_s() -> f64 {
    use nix::sys::resource::{UsageWho, getrusage};
    getrusage(UsageWho::RUSAGE_CHILDREN).map_or(0.0, |u| {
        let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
        s(u.user_time()) + s(u.system_time())
    })
}

/// Runs `exe args…` to its end, as a user would: its wall and CPU time (s), or
/// why it failed (its exit status and last line of stderr).
fn timed(exe: &Path, args: &[OsString]) -> Result<(f64, f64), String> {
    let cpu = children_cpu_s();
    let start = Instant::now();
    let out = Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output()
        .map_err(|e| format!("{}: {e}", exe.display()))?;
    let wall = start.elapsed().as_secs_f64();
    if out.status.success() {
        Ok((wall, children_cpu_s() - cpu))
    } else {
        let text = String::from_utf8_lossy(&out.stderr);
        let last = text.lines().rfind(|l| !l.trim().is_empty()).unwrap_or("");
        Err(format!("{}: {last}", out.status))
    }
}

/// The throughput rows: `sim` with and without its record and the lockstep `run`
/// of `--config`, each a child process as a user starts it, `rounds` alternating
/// rounds (a round runs each once, so a pair shares the host's mood).
pub(crate) fn wall_rows(
    o: &BenchOptions,
    tag: &str,
    rounds: usize,
    iterations: Option<u32>,
    progress: &mut dyn FnMut(&str),
) -> Vec<WallRow> {
    unpin();
    let cases = [
        (WALL_SIM, "sim", "sim", true),
        (WALL_SIM_BARE, "sim", "bare", false),
        (WALL_RUN, "run", "run", true),
    ];
    // Each case's row and command line: `--config` and the case's settings; a
    // config that is not valid so is the row's error, and the case is not run.
    let mut cases: Vec<(WallRow, Vec<OsString>)> = cases
        .iter()
        .map(|(command, verb, short, record)| {
            let mut row = WallRow {
                command: (*command).to_string(),
                iterations,
                ..WallRow::default()
            };
            let mut args = Vec::new();
            match as_given(o, &format!("{tag}_{short}"), *record) {
                Ok(scenario) => args = command_line(o, verb, &scenario, iterations),
                Err(e) => row.error = Some(chain(&e)),
            }
            (row, args)
        })
        .collect();
    for round in 1..=rounds {
        progress(&format!(
            "wall time, round {round} of {rounds}: sim, sim without its record, run"
        ));
        for (row, args) in cases.iter_mut().filter(|(row, _)| row.error.is_none()) {
            match timed(&o.exe, args) {
                Ok((wall, cpu)) => {
                    row.seconds.push(wall);
                    row.cpu_seconds.push(cpu);
                }
                Err(e) => row.error = Some(format!("round {round}: {e}")),
            }
        }
    }
    cases.into_iter().map(|(row, _)| row).collect()
}

/// `<verb> <file> --set … --out <scratch>/<name>.out [--iterations n]`: the
/// command line that runs `scenario` as the bench made it.
fn command_line(
    o: &BenchOptions,
    verb: &str,
    scenario: &Scenario,
    iterations: Option<u32>,
) -> Vec<OsString> {
    let mut args: Vec<OsString> = vec![verb.into(), scenario.file.clone().into()];
    for s in &scenario.settings {
        args.extend(["--set".into(), s.to_string().into()]);
    }
    let out = o.scratch.join(format!("{}.out", scenario.name));
    args.extend(["--out".into(), out.into()]);
    if let Some(n) = iterations {
        args.extend(["--iterations".into(), n.to_string().into()]);
    }
    args
}
