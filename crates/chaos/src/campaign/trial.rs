//! The trial loop: trial after trial on the same cell, each a `deltacell run`
//! started and watched to its first iteration on disk, the fault injected at its
//! drawn moment, the run watched to its end through the supervisor's events, its
//! outcome handed to the checks, and the same cell run again at once.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use deltacell_run_folder as run_folder;
use deltacell_runtime::monotonic_ns;
use nix::sys::signal::{Signal, kill};
use nix::unistd::Pid;

use super::checks;
use super::draws::{Draw, Fault, ROLES};
use super::prepare::Setup;
use super::report::{Check, TrialRecord, trial_line};
use crate::watch::{
    Tracked, Watched, first_fault, last_ready_ns, ms_between, root_cause, run_end, wait_gone,
};

/// How long the plant is stopped in a [`Fault::Stall`].
const STALL: Duration = Duration::from_millis(30);

/// Runs the `draws` one after the other until the last or an interruption,
/// printing one line per trial through `print`; their records.
pub(super) fn run_trials(
    setup: &Setup<'_>,
    draws: &[Draw],
    print: &mut dyn FnMut(&str),
) -> Vec<TrialRecord> {
    let mut records = Vec::new();
    for d in draws {
        if setup.interrupted() {
            break;
        }
        let r = run_trial(setup, d);
        print(&trial_line(&r, setup.opts.trials));
        records.push(r);
    }
    records
}

/// Iterations of the first controller in `<dir>/summary.json` (`None`: no
/// readable summary yet).
fn iterations_on_disk(dir: &Path) -> Option<usize> {
    let summary = run_folder::read_summary(dir).ok()?;
    summary.controllers.first().map(|c| c.iterations.len())
}

/// One trial under way: what its phases share.
struct Trial<'a> {
    setup: &'a Setup<'a>,
    draw: &'a Draw,
    dir: PathBuf,
    /// The run's `--out`.
    run_out: PathBuf,
    /// Iterations of the run.
    k: u32,
    /// How long the run may take, from its start and again from the injection.
    run_limit: Duration,
    sup: Watched,
    /// The campaign's own moments, marked in the saved stderr.
    marks: Vec<(u64, String)>,
    /// Every process the run started (its `started` events).
    procs: Vec<Tracked>,
    /// The process the fault hits.
    victim: Option<Tracked>,
    /// When the fault was injected (or found void), CLOCK_MONOTONIC ns.
    injected_ns: u64,
    r: TrialRecord,
}

/// One trial: start the run and wait for its first iteration, inject the fault,
/// watch the run to its end, check the invariants, rerun the cell.
fn run_trial(setup: &Setup<'_>, d: &Draw) -> TrialRecord {
    let mut t = match Trial::start(setup, d) {
        Ok(t) => t,
        Err(r) => return *r,
    };
    let Some(first_ns) = t.wait_first_iteration() else {
        return t.unrun();
    };
    t.inject(first_ns);
    t.watch_to_end();
    let checks = t.check_invariants();
    t.rerun_and_judge(checks)
}

impl<'a> Trial<'a> {
    /// A fresh trial folder and the run started (`--events` into the folder);
    /// the record alone if it cannot start.
    fn start(setup: &'a Setup<'a>, d: &'a Draw) -> Result<Self, Box<TrialRecord>> {
        let dir = setup.out.join(format!("trial-{:02}", d.trial));
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::create_dir_all(&dir);
        let run_out = dir.join("run");
        let k = setup.iterations(d.mode);
        let mut r = TrialRecord::new(d, k, &dir);
        let args: Vec<String> = [
            "run",
            &setup.config.display().to_string(),
            "--out",
            &run_out.display().to_string(),
            "--iterations",
            &k.to_string(),
            "--mode",
            d.mode.name(),
            "--controller",
            &d.controller,
        ]
        .map(str::to_string)
        .into_iter()
        .chain(setup.settings.iter().cloned())
        .collect();
        let stdout =
            File::create(dir.join("stdout.txt")).map_or_else(|_| Stdio::null(), Stdio::from);
        let events = dir.join("events.jsonl");
        let sup = match Watched::spawn(&setup.opts.exe, &args, &events, stdout, false) {
            Ok(s) => s,
            Err(e) => {
                r.reasons
                    .push(format!("cannot start {}: {e}", setup.opts.exe.display()));
                return Err(Box::new(r));
            }
        };
        Ok(Self {
            setup,
            draw: d,
            dir,
            run_out,
            k,
            run_limit: setup.ready_timeout
                + Duration::from_secs_f64(f64::from(k) * setup.iteration_s * 4.0)
                + Duration::from_secs(60),
            sup,
            marks: Vec::new(),
            procs: Vec::new(),
            victim: None,
            injected_ns: 0,
            r,
        })
    }

    /// Waits until every role was `started` and the first iteration is on disk;
    /// when that was (`None`: the run ended, stalled or was interrupted first).
    /// Knows the run's processes and the victim's pid either way.
    fn wait_first_iteration(&mut self) -> Option<u64> {
        let first = loop {
            let started = self.sup.started();
            let roles_known = ROLES
                .iter()
                .all(|role| started.iter().any(|(n, _)| n == role));
            if roles_known && iterations_on_disk(&self.run_out).is_some_and(|n| n >= 1) {
                break Some(monotonic_ns());
            }
            if self.sup.poll().is_some()
                || self.setup.interrupted()
                || self.sup.spawned.elapsed() > self.run_limit
            {
                break None;
            }
            std::thread::sleep(Duration::from_millis(1));
        };
        self.procs = self
            .sup
            .started()
            .iter()
            .map(|(n, p)| Tracked::new(n, *p))
            .collect();
        self.victim = self
            .procs
            .iter()
            .find(|p| p.name == self.draw.role)
            .cloned();
        self.r.pid = self.victim.as_ref().map(|v| v.pid);
        first
    }

    /// A trial that never reached its fault: the run stopped, its stderr saved,
    /// nothing left running.
    fn unrun(mut self) -> TrialRecord {
        self.sup.stop();
        self.sup.drain(Duration::from_millis(200));
        self.r.exit = self.sup.poll().and_then(|(s, _)| s.code());
        self.read_events();
        if self.setup.interrupted() {
            self.r.verdict = "interrupted";
        } else {
            self.r.reasons.push(format!(
                "the run ended or stalled before its first iteration was on disk (exit {:?}): {}",
                self.r.exit,
                self.r.end.as_ref().map_or("", |e| e.text.as_str())
            ));
        }
        self.sup.save(&self.dir.join("stderr.txt"), &self.marks);
        let (survivors, _) = wait_gone(&self.procs, Duration::from_secs(3));
        for p in survivors {
            p.kill();
        }
        self.r
    }

    /// At a drawn time within the first half of what is left of the run
    /// (estimated from how long the first iteration took after the last role was
    /// `ready`), the fault; void if the run had ended.
    fn inject(&mut self, first_ns: u64) {
        let d = self.draw;
        let ready_ns = last_ready_ns(self.sup.events()).unwrap_or(self.sup.spawned_ns);
        let per_iteration =
            Duration::from_nanos(first_ns.saturating_sub(ready_ns)).max(Duration::from_millis(1));
        let window = per_iteration.mul_f64(f64::from(self.k - 1) * 0.5);
        let delay = window.mul_f64(d.delay_fraction);
        self.r.delay_ms = delay.as_secs_f64() * 1e3;
        let inject_at = first_ns + delay.as_nanos() as u64;
        while monotonic_ns() < inject_at && self.sup.poll().is_none() {
            std::thread::sleep(Duration::from_millis(1));
        }
        let before = iterations_on_disk(&self.run_out).unwrap_or(0);
        self.injected_ns = monotonic_ns();
        let victim = self.victim.clone().expect("every role started");
        if self.sup.poll().is_some() || before >= self.k as usize {
            self.r.verdict = "void";
            self.r.reasons.push(format!(
                "the run ended before the fault ({before} of {} iterations done)",
                self.k
            ));
            return;
        }
        let pid = Pid::from_raw(victim.pid as i32);
        let sent = match d.fault {
            Fault::Kill => kill(pid, Signal::SIGKILL),
            Fault::Stop => kill(pid, Signal::SIGSTOP),
            Fault::Stall => kill(pid, Signal::SIGSTOP).and_then(|()| {
                std::thread::sleep(STALL);
                kill(pid, Signal::SIGCONT)
            }),
        };
        self.r.injected = sent.is_ok();
        self.marks.push((
            self.injected_ns,
            format!(
                "injected {} of {} (pid {}): {sent:?}",
                d.fault.name(),
                d.role,
                victim.pid
            ),
        ));
        if let Err(e) = sent {
            self.r.reasons.push(format!(
                "cannot signal {} (pid {}): {e}",
                d.role, victim.pid
            ));
        }
    }

    /// The end of the run (SIGINT/SIGTERM to the campaign: passed on), and what
    /// its events say: when the fault was found, its root cause, the end.
    fn watch_to_end(&mut self) {
        let deadline = Instant::now() + self.run_limit;
        let mut passed_on = false;
        let ended = loop {
            let step = (Instant::now() + Duration::from_millis(20)).min(deadline);
            if let Some(e) = self.sup.wait_until(step) {
                break Some(e);
            }
            if Instant::now() >= deadline {
                break None;
            }
            if self.setup.interrupted() && !passed_on {
                self.sup.signal(Signal::SIGTERM);
                passed_on = true;
            }
        };
        if ended.is_none() {
            self.r.reasons.push(format!(
                "the supervisor did not exit within {:.0} s of the fault: stopped",
                self.run_limit.as_secs_f64()
            ));
            self.sup.stop();
        }
        self.sup.drain(Duration::from_millis(300));
        if let Some((status, exit_ns)) = ended {
            self.r.exit = status.code();
            self.r.exit_ms = Some(ms_between(self.injected_ns, exit_ns));
            if self.r.exit.is_none() {
                self.r
                    .reasons
                    .push(format!("the supervisor ended by a signal: {status}"));
            }
        }
        self.read_events();
        if self.setup.interrupted() {
            self.r.verdict = "interrupted";
        }
    }

    /// The record's view of the events: the first fault found after the
    /// injection, the root cause, the end, lines that were not events.
    fn read_events(&mut self) {
        let events = self.sup.events();
        let after = events.partition_point(|e| e.time_ns < self.injected_ns);
        if self.injected_ns > 0
            && let Some((found_ns, text)) = first_fault(&events[after..])
        {
            self.r.fault_text = Some(text.to_string());
            self.r.detection_ms = Some(ms_between(self.injected_ns, found_ns));
        }
        if let Some((root, revised)) = root_cause(events) {
            self.r.root = Some(root.clone());
            self.r.root_revised = revised;
        }
        self.r.end = run_end(events);
        self.r.unreadable_events = self.sup.unreadable_events().to_vec();
    }

    /// Every invariant that applies to the trial (its stderr saved).
    fn check_invariants(&mut self) -> Vec<Check> {
        let checks = checks::invariants(&mut self.r, self.setup, &self.procs, &self.run_out);
        self.sup.save(&self.dir.join("stderr.txt"), &self.marks);
        checks
    }

    /// The same cell run again at once (unless interrupted), then the verdict: a
    /// void trial (the run had ended before the fault) must still leave the cell
    /// as it should be and run again.
    fn rerun_and_judge(mut self, mut checks: Vec<Check>) -> TrialRecord {
        let void = checks::void_after_last_iteration(&mut self.r);
        if !self.setup.interrupted() {
            let (ok, ms, detail) = rerun(self.setup, &self.draw.controller, &self.dir);
            self.r.rerun_ms = Some(ms);
            checks.push(Check {
                name: "rerun_ok",
                ok,
                detail,
            });
        }
        checks::judge(&mut self.r, checks, void);
        self.r
    }
}

/// The same cell at once: a lockstep run of one iteration of `controller`.
fn rerun(setup: &Setup<'_>, controller: &str, dir: &Path) -> (bool, f64, String) {
    let out = dir.join("rerun");
    let args: Vec<String> = [
        "run",
        &setup.config.display().to_string(),
        "--mode",
        "lockstep",
        "--controller",
        controller,
        "--iterations",
        "1",
        "--out",
        &out.display().to_string(),
    ]
    .map(str::to_string)
    .into_iter()
    .chain(setup.settings.iter().cloned())
    .collect();
    let started = Instant::now();
    let stdout =
        File::create(dir.join("rerun-stdout.txt")).map_or_else(|_| Stdio::null(), Stdio::from);
    let events = dir.join("rerun-events.jsonl");
    let mut w = match Watched::spawn(&setup.opts.exe, &args, &events, stdout, false) {
        Ok(w) => w,
        Err(e) => return (false, 0.0, format!("cannot start the rerun: {e}")),
    };
    let limit = setup.ready_timeout + Duration::from_secs(60);
    let ended = w.wait_until(started + limit);
    if ended.is_none() {
        w.stop();
    }
    w.drain(Duration::from_millis(300));
    w.save(&dir.join("rerun-stderr.txt"), &[]);
    let procs: Vec<Tracked> = w
        .started()
        .iter()
        .map(|(n, p)| Tracked::new(n, *p))
        .collect();
    let (survivors, _) = wait_gone(&procs, Duration::from_secs(3));
    for p in &survivors {
        p.kill();
    }
    let ms = started.elapsed().as_secs_f64() * 1e3;
    match ended.map(|(s, _)| s.code()) {
        Some(Some(0)) => (true, ms, format!("exit 0 in {ms:.0} ms")),
        Some(code) => (
            false,
            ms,
            format!(
                "exit {code:?}: {}",
                run_end(w.events()).map_or_else(|| "no stopped event".into(), |e| e.text)
            ),
        ),
        None => (
            false,
            ms,
            format!("did not exit within {:.0} s", limit.as_secs_f64()),
        ),
    }
}
