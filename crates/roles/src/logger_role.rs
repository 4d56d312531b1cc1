//! `deltacell logger`: records every sample of every topic, proves by cycle number
//! that none was lost, computes the per-iteration metrics with the same recorder as
//! `deltacell sim`, and writes the run's files as it goes. It polls (never
//! notified) and no publisher waits for it: it is off the critical path.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use deltacell_model::Delta;
use deltacell_msgs::{
    Applied, Command, Control, Mode, Parameters, PlantState, Role, RoleState, Setpoint, Stamp,
    Status, StopCause, StopKind, topic,
};
use deltacell_report::Recorder;
use deltacell_run_folder::{
    self as run_folder, DeviceLink, LatencyFile, LatencyRun, RunHeader, SampleRecord, SamplesLost,
};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{ZeroCopySend, ipc};

use crate::join::{Join, Sequence};
use crate::run_files::RunFiles;
use crate::run_timing::RunTiming;
use deltacell_msgs::CellError;
use deltacell_runtime::RoleError;
use deltacell_runtime::context::{Interrupt, RoleContext};

use deltacell_config::{ControllerSpec, Scenario};

/// Runs the logger until shutdown, writing into `out`.
///
/// A write error (disk full, the folder gone: [`RunWriter`] names the file and the
/// OS error) ends the run in safe stop, the status detail saying `writing <file>:
/// <OS error>` for the supervisor to name; the files keep what was complete and
/// `summary.json` the reason, if it can still be written. The logger then waits
/// for shutdown and exits with that error.
///
/// With `live` (`--live ADDR`) it also serves the cell's topics to a viewer
/// (deltacell-live): the loop only hands each joined cycle off, never waiting.
///
/// # Errors
/// [`LoggerError`]: setup errors (an output folder that cannot be written, a live
/// address that cannot be listened on among them), and the first error writing
/// the files.
pub fn run(
    mut ctx: RoleContext,
    scenario: Scenario,
    out: PathBuf,
    live: Option<std::net::SocketAddr>,
) -> Result<(), LoggerError> {
    // A folder that cannot take the files is a setup error, before anything runs.
    deltacell_run_folder::check_output_dir(&out)?;
    // So is a live view that cannot listen (a `deltacell_live::LiveError`).
    let live_view = deltacell_live::serve(live, &scenario.name, scenario.robot)?;
    let subs = Subscriptions::open(&ctx)?;
    // Ready as soon as its subscriptions exist: publishers wait for the logger.
    ctx.wait_connected(|| true)?;
    let mut logger = Logger::start(scenario, out, live_view)?;
    while let Some(start) = ctx.next_start()? {
        let Some(mut rec) = logger.begin_run(&mut ctx, &subs, &start) else {
            continue;
        };
        let end = logger.record(&mut ctx, &subs, &mut rec)?;
        logger.end_run(&mut ctx, rec, end);
    }
    logger.finish(&mut ctx)
}

/// The logger's subscriptions: every topic of the cell.
struct Subscriptions {
    state: Subscriber<ipc::Service, PlantState, ()>,
    setpoint: Subscriber<ipc::Service, Setpoint, ()>,
    command: Subscriber<ipc::Service, Command, ()>,
    applied: Subscriber<ipc::Service, Applied, ()>,
    status: Subscriber<ipc::Service, Status, ()>,
    /// Every operator's change, for the record (the role's context keeps only
    /// the newest, for the settings of a run).
    parameters: Subscriber<ipc::Service, Parameters, ()>,
}

impl Subscriptions {
    fn open(ctx: &RoleContext) -> Result<Self, LoggerError> {
        let (cell, node) = (&ctx.cell, &ctx.node);
        Ok(Self {
            state: cell.subscriber(node, topic::STATE)?,
            setpoint: cell.subscriber(node, topic::SETPOINT)?,
            command: cell.subscriber(node, topic::COMMAND)?,
            applied: cell.subscriber(node, topic::APPLIED)?,
            status: cell.subscriber(node, topic::STATUS)?,
            parameters: cell.subscriber(node, topic::PARAMETERS)?,
        })
    }
}

/// The logger's session: its files, and what every run adds to them.
struct Logger {
    out: PathBuf,
    scenario: Scenario,
    live_view: Option<deltacell_live::Live>,
    /// summary.json, iterations.csv, trace.csv: written off this loop.
    files: RunFiles,
    /// run.mcap: every sample as it arrives (`[output] mcap`; deltacell-record).
    mcap: deltacell_record::Session,
    /// Every run's timing so far (latency.json).
    runs: Vec<LatencyRun>,
    /// Each role's last status (the logger's own at each run's end).
    roles: BTreeMap<&'static str, Status>,
    total_lost: u64,
    /// The first error writing the files: what the logger exits with.
    write_error: Option<String>,
    /// The controller (config index) whose results the files hold last: a run
    /// that carries it on (an operator's change) adds to them.
    last_controller: Option<u32>,
    /// How long the cell was held (s), for the next iteration's row.
    held_s: f64,
}

/// One run's recording: its controller, the recorder, the join and the counts.
struct Recording {
    start: Control,
    spec: ControllerSpec,
    recorder: Recorder,
    /// Cycles the run has.
    total: u64,
    /// Per topic: state, setpoint, command, applied.
    seq: [Sequence; 4],
    join: Join,
    timing: RunTiming,
    /// Cycles recorded (the last joined cycle + 1).
    recorded: u64,
    /// Rows of the recorder's trace already in `trace.csv`.
    trace_written: usize,
    /// The iteration samples are being recorded for, until committed.
    open: Option<u32>,
    /// When the run began (CLOCK_MONOTONIC, ns): a hold's length.
    began_ns: u64,
}

impl Recording {
    fn realtime(&self) -> bool {
        self.start.mode == Mode::Realtime
    }
}

/// How a run's recording ended: its state, and why if it failed or was
/// interrupted (the reason, and what it was as data for the supervisor).
struct End {
    state: RoleState,
    failure: Option<String>,
    stop: StopKind,
}

impl End {
    fn finished() -> Self {
        Self {
            state: RoleState::Finished,
            failure: None,
            stop: StopKind::None,
        }
    }

    fn failed(stop: StopKind, why: String) -> Self {
        Self {
            state: RoleState::SafeStop,
            failure: Some(why),
            stop,
        }
    }

    fn interrupted(interrupt: &Interrupt) -> Self {
        Self {
            state: if matches!(interrupt, Interrupt::Stop(_)) {
                RoleState::Finished
            } else {
                RoleState::SafeStop
            },
            failure: Some(interrupt.reason()),
            stop: StopKind::Requested,
        }
    }
}

/// Why the passes of a run stopped: the run's end, or an error of the cell's
/// wire (which ends the logger).
type Halt = deltacell_runtime::Halt<End, LoggerError>;

impl From<LoggerError> for Halt {
    fn from(e: LoggerError) -> Self {
        Self::Wire(e)
    }
}

/// A write failed (`writing <file>: <OS error>`): the run ends in safe stop.
fn write_failed(why: String) -> Halt {
    Halt::End(End::failed(StopKind::Writing, why))
}

impl Logger {
    fn start(
        scenario: Scenario,
        out: PathBuf,
        live_view: Option<deltacell_live::Live>,
    ) -> Result<Self, LoggerError> {
        let files = RunFiles::start(out.clone())?;
        let mcap = deltacell_record::Session::new(&scenario);
        Ok(Self {
            out,
            scenario,
            live_view,
            files,
            mcap,
            runs: Vec::new(),
            roles: BTreeMap::new(),
            total_lost: 0,
            write_error: None,
            last_controller: None,
            held_s: 0.0,
        })
    }

    /// A run's start: its controller found, its files begun, its recording
    /// fresh. `None` if it cannot be recorded (no such controller, files that
    /// cannot be written (any more)): reported in safe stop at once.
    fn begin_run(
        &mut self,
        ctx: &mut RoleContext,
        subs: &Subscriptions,
        start: &Control,
    ) -> Option<Recording> {
        let run = start.run;
        // The operator's changes since the last run, on record before it.
        loop {
            match subs.parameters.receive() {
                Ok(Some(p)) => self.change(p.payload()),
                Ok(None) => break,
                Err(e) => {
                    ctx.status.run = run;
                    let why = format!("operator's changes: {e}");
                    ctx.status
                        .set_stop(StopCause::own(StopKind::Writing, 0), &why);
                    ctx.report(RoleState::SafeStop);
                    return None;
                }
            }
        }
        let traced = match self.scenario.for_run(ctx, start) {
            Ok(s) => s.traced_for(start.iterations),
            Err(why) => {
                ctx.status.run = run;
                ctx.status
                    .set_stop(StopCause::own(StopKind::NoController, 0), &why.to_string());
                ctx.report(RoleState::SafeStop);
                return None;
            }
        };
        let controllers = &self.scenario.controllers;
        let Some(spec) = controllers.get(start.controller as usize).cloned() else {
            ctx.status.run = run;
            ctx.status.set_stop(
                StopCause::own(StopKind::NoController, 0),
                &format!("no controller {} in the config", start.controller),
            );
            ctx.report(RoleState::SafeStop);
            return None;
        };
        ctx.status.clear_stop();
        let header = RunHeader {
            mode: start.mode.name().into(),
            config: self.scenario.file.display().to_string(),
            cell: self.scenario.name.clone(),
            seed: self.scenario.seed,
            period_s: self.scenario.period,
            settings: self
                .scenario
                .settings
                .iter()
                .map(ToString::to_string)
                .collect(),
        };
        // A hold has no iterations and no controller of the config: it adds no
        // results and nothing to run.mcap (its cycles are counted, its timing
        // kept in latency.json). A run that carries on the controller whose
        // results the files hold last adds to them.
        let continues = start.carry != 0 && self.last_controller == Some(start.controller);
        let began = if start.is_hold() {
            Ok(())
        } else if continues {
            self.mcap.begin_run(&self.out, &self.scenario, start, &spec)
        } else {
            self.last_controller = Some(start.controller);
            self.files
                .begin_controller(header, &spec.name, spec.kind())
                .and_then(|()| self.mcap.begin_run(&self.out, &self.scenario, start, &spec))
        };
        if let Err(why) = written(&mut self.write_error, began) {
            // summary.json says why, if it can still be written.
            let _ = self.files.end_controller(Some(why.clone()));
            ctx.status.run = run;
            ctx.status
                .set_stop(StopCause::own(StopKind::Writing, 0), &why);
            ctx.report(RoleState::SafeStop);
            return None;
        }
        let rec = self.recording(start, spec, &traced);
        ctx.status.run = run;
        ctx.status.cycle = 0;
        ctx.status.done = 0;
        ctx.status.last_iteration = 0;
        ctx.report(RoleState::Running);
        Some(rec)
    }

    fn recording(&self, start: &Control, spec: ControllerSpec, traced: &[u32]) -> Recording {
        let n_samples = self.scenario.references.len();
        Recording {
            start: *start,
            spec,
            recorder: Recorder::new(
                Delta::new(self.scenario.robot),
                traced,
                start.iterations,
                n_samples,
            ),
            total: start.cycles(n_samples as u64),
            seq: [Sequence::default(); 4],
            join: Join::with_capacity(self.scenario.timing.logger_buffer),
            timing: RunTiming::default(),
            recorded: 0,
            trace_written: 0,
            open: None,
            began_ns: deltacell_runtime::monotonic_ns(),
        }
    }

    /// An operator's change: listed in `summary.json` and a `deltacell.change`
    /// metadata record of `run.mcap`.
    fn change(&mut self, p: &Parameters) {
        let controller = self
            .scenario
            .controllers
            .get(p.controller as usize)
            .map_or_else(|| p.controller.to_string(), |c| c.name.clone());
        let change = deltacell_run_folder::Change {
            revision: p.revision,
            kind: p.kind.name().to_string(),
            change: p.change(),
            from_iteration: p.from_iteration,
            controller,
            unchecked: p.unchecked != 0,
            settings: p.settings().lines().map(str::to_string).collect(),
        };
        self.mcap.change(&change, p.time_ns);
        let r = self.files.change(change);
        let _ = written(&mut self.write_error, r);
    }

    /// Passes over the subscriptions until the run ends.
    ///
    /// # Errors
    /// The cell's wire (iceoryx2).
    fn record(
        &mut self,
        ctx: &mut RoleContext,
        subs: &Subscriptions,
        rec: &mut Recording,
    ) -> Result<End, LoggerError> {
        loop {
            match self.pass(ctx, subs, rec) {
                Ok(0) => std::thread::sleep(Duration::from_micros(500)),
                Ok(_) => {}
                Err(Halt::End(end)) => return Ok(end),
                Err(Halt::Wire(e)) => return Err(e),
            }
        }
    }

    /// One pass: the samples taken and joined, the progress shown; then whether
    /// the run ended (every cycle recorded, or the producers done and nothing
    /// more coming, or an interruption). Returns how many samples it took.
    fn pass(
        &mut self,
        ctx: &mut RoleContext,
        subs: &Subscriptions,
        rec: &mut Recording,
    ) -> Result<usize, Halt> {
        // A pass takes at most PASS_LIMIT samples of each topic: it stays short
        // (its progress is published between passes) whatever the backlog; and
        // no more than the record's queue has room for (a slow disk leaves the
        // samples in the subscriptions; the writer's progress is reported).
        let take = self.take_limit();
        // A full queue: the writer is slow, or gone with an error (which then
        // ends the run as any write error does).
        if take == 0 {
            written(&mut self.write_error, self.mcap.check()).map_err(write_failed)?;
        }
        // Whether the producers had finished before this pass took anything: only
        // then does an empty take mean nothing more comes. (A status seen after
        // the take may follow samples that arrived after it: everything a
        // producer published before its last status is taken by the next pass.)
        let done_before = producers_done(&self.roles, rec.start.run);
        let got = self.take(subs, rec, take)?;
        self.take_statuses(subs)?;
        self.join(ctx, rec)?;
        ctx.status.cycle = rec.recorded;
        ctx.status.done = rec.recorded;
        ctx.status.written = self.mcap.written();
        ctx.status.lost = self.total_lost + rec.seq.iter().map(|s| s.lost).sum::<u64>();
        if rec.recorded == rec.total {
            return Err(Halt::End(End::finished()));
        }
        // The producers are done and nothing more comes: the cycles not
        // recorded were lost (counted by sequence number); the open iteration
        // is committed with what it has. (Only a pass that could take samples
        // and found none says so.)
        let drained = take > 0 && got == 0 && rec.recorded < rec.total;
        if drained && done_before {
            if let Some(o) = rec.open.take() {
                self.commit(ctx, rec, o)?;
            }
            return Err(Halt::End(End::finished()));
        }
        if let Some(interrupt) = ctx.interruption()? {
            self.drain(ctx, subs, rec)?;
            return Err(Halt::End(End::interrupted(&interrupt)));
        }
        // An operator's change: a hold ends now (what came is counted); a run
        // after the iteration the plant named.
        rec.total = ctx.cycles_of(&rec.start, self.scenario.references.len() as u64);
        if rec.recorded >= rec.total {
            if rec.start.is_hold() {
                self.drain(ctx, subs, rec)?;
            }
            return Err(Halt::End(End::finished()));
        }
        ctx.heartbeat();
        Ok(got)
    }

    /// How many samples of each topic a pass may take: at most [`PASS_LIMIT`], and
    /// no more than the record's queue has room for.
    fn take_limit(&self) -> usize {
        PASS_LIMIT.min(self.mcap.room().saturating_sub(STATUS_ROOM) / 4)
    }

    /// On a stop: records what the producers published before it, which is in
    /// the subscriptions already (a logger behind by a thousand cycles would
    /// otherwise lose an iteration the cell completed), for at most
    /// [`DRAIN_LIMIT`] so that the stop stays prompt.
    fn drain(
        &mut self,
        ctx: &mut RoleContext,
        subs: &Subscriptions,
        rec: &mut Recording,
    ) -> Result<(), Halt> {
        let until = std::time::Instant::now() + DRAIN_LIMIT;
        loop {
            let take = self.take_limit();
            let got = if take == 0 {
                0
            } else {
                self.take(subs, rec, take)?
            };
            self.join(ctx, rec)?;
            if got == 0 || rec.recorded == rec.total || std::time::Instant::now() >= until {
                return Ok(());
            }
        }
    }

    /// Takes up to `take` samples of each topic into the record and the join.
    /// Returns how many samples of the run it took.
    fn take(
        &mut self,
        subs: &Subscriptions,
        rec: &mut Recording,
        take: usize,
    ) -> Result<usize, LoggerError> {
        let (mcap, join, run) = (&mut self.mcap, &mut rec.join, rec.start.run);
        // A hold's cycles are counted and timed, not recorded (no run of a
        // controller to replay them by).
        let record = !rec.start.is_hold();
        // Applied torques first: whatever a taken Applied n says happened was
        // published before it (setpoint n, state n, command n), so this pass
        // takes it too and an iteration the join closes has all its samples in
        // the record before its mark.
        let mut got = take_of_run(
            &subs.applied,
            take,
            run,
            |s| s.stamp,
            &mut rec.seq[3],
            |s| {
                if record {
                    mcap.applied(s);
                }
                join.applied(*s);
            },
        )?;
        let compute = &mut rec.timing.compute;
        got += take_of_run(
            &subs.command,
            take,
            run,
            |s| s.stamp,
            &mut rec.seq[2],
            |s| {
                if record {
                    mcap.command(s);
                }
                compute.record(s.compute_ns);
            },
        )?;
        got += take_of_run(
            &subs.state,
            take,
            run,
            |s| s.stamp,
            &mut rec.seq[0],
            |s| {
                if record {
                    mcap.state(s);
                }
                join.state(*s);
            },
        )?;
        got += take_of_run(
            &subs.setpoint,
            take,
            run,
            |s| s.stamp,
            &mut rec.seq[1],
            |s| {
                if record {
                    mcap.setpoint(s);
                }
                join.setpoint(*s);
            },
        )?;
        Ok(got)
    }

    /// Takes every status into the record; the other roles' last ones are kept.
    fn take_statuses(&mut self, subs: &Subscriptions) -> Result<(), LoggerError> {
        while let Some(s) = subs.status.receive()? {
            self.mcap.status(&s);
            let name = s.role.name();
            if s.role != Role::Logger {
                self.roles.insert(name, *s);
            }
        }
        Ok(())
    }

    /// Joins state n, setpoint n and applied n on the cycle number, and records
    /// each cycle joined.
    fn join(&mut self, ctx: &mut RoleContext, rec: &mut Recording) -> Result<(), Halt> {
        while let Some((st, sp, ap)) = rec.join.next() {
            self.cycle(ctx, rec, &st, &sp, &ap)?;
        }
        Ok(())
    }

    /// One joined cycle: into the recorder (its iteration committed at its last
    /// sample, or when a later iteration's sample shows its end was lost), the
    /// live view and the run's timing.
    fn cycle(
        &mut self,
        ctx: &mut RoleContext,
        rec: &mut Recording,
        st: &PlantState,
        sp: &Setpoint,
        ap: &Applied,
    ) -> Result<(), Halt> {
        let c = st.stamp.cycle;
        let k = st.stamp.iteration;
        let i = st.stamp.sample as usize;
        if rec.start.is_hold() {
            // A hold's cycle: timed and shown, no iteration to measure.
            if let Some(l) = &self.live_view {
                l.cycle(st, sp, ap);
            }
            rec.timing.account(st, sp, ap, rec.realtime());
            rec.recorded = c + 1;
            return Ok(());
        }
        // Samples of the open iteration's end were lost (the logger fell behind
        // in realtime): it is committed with the samples it has.
        if let Some(o) = rec.open.filter(|o| *o != k) {
            self.commit(ctx, rec, o)?;
        }
        rec.open = Some(k);
        if let Err(e) = rec.recorder.sample(&SampleRecord {
            k,
            i,
            t: st.t,
            q_ref: sp.q.into(),
            x_ref: sp.x.into(),
            q: st.q.into(),
            tau: ap.tau.into(),
            limited: ap.limited != 0,
            // Not a measurement on schedule: skipped by an overrun, or the
            // device's answer was lost (the state is the last known).
            skipped: st.skipped != 0,
        }) {
            let why = format!("cycle {c}: the measured joints cannot be assembled: {e}");
            return Err(Halt::End(End::failed(StopKind::Kinematics, why)));
        }
        // For display: a non-blocking hand-off (dropped if the viewer lags).
        if let Some(l) = &self.live_view {
            l.cycle(st, sp, ap);
        }
        let realtime = rec.realtime();
        rec.timing.account(st, sp, ap, realtime);
        rec.recorded = c + 1;
        if i + 1 == self.scenario.references.len() {
            rec.open = None;
            if let (Some(m), Some(l)) = (self.commit(ctx, rec, k)?, &self.live_view) {
                l.iteration(rec.start.run, &rec.spec.name, k, m.rmse_mm.x, m.rmse_mm.z);
            }
        }
        Ok(())
    }

    /// Commits iteration `k` ([`commit`], [`committed_as`]); a write error ends
    /// the run.
    fn commit(
        &mut self,
        ctx: &mut RoleContext,
        rec: &mut Recording,
        k: u32,
    ) -> Result<Option<deltacell_run_folder::IterationMetrics>, Halt> {
        let committed = commit(
            k,
            &mut rec.recorder,
            (&self.files, &mut self.mcap),
            &mut rec.trace_written,
            (rec.start.revision, std::mem::take(&mut self.held_s)),
        );
        committed_as(&mut self.write_error, ctx, committed, k).map_err(write_failed)
    }

    /// A run's end: its losses counted, its files and record closed, its timing
    /// into `latency.json`, and its end reported (a write error here makes it a
    /// safe stop; the first reason stays the one reported).
    fn end_run(&mut self, ctx: &mut RoleContext, mut rec: Recording, end: End) {
        if rec.start.is_hold() {
            self.held_s += (deltacell_runtime::monotonic_ns() - rec.began_ns) as f64 * 1e-9;
        }
        let lost: u64 = rec.seq.iter().map(|s| s.lost).sum();
        self.total_lost += lost;
        ctx.status.lost = self.total_lost;
        let End {
            state,
            failure,
            stop,
        } = end;
        // Why a safe stop, for the supervisor: the first reason.
        let mut verdict = Verdict {
            state,
            why: failure.clone().filter(|_| state == RoleState::SafeStop),
            stop,
        };
        self.mcap
            .outcome(rec.recorded, rec.total, failure.as_deref());
        if let Err(e) = written(&mut self.write_error, self.files.end_controller(failure)) {
            verdict.write_failed(e);
        }
        let safe_stop = verdict.state == RoleState::SafeStop;
        self.runs.push(latency_run(&mut rec, safe_stop));
        // The logger's own grant beside the others'.
        self.roles.insert(Role::Logger.name(), ctx.status);
        let mode = rec.start.mode;
        let latency = write_latency(
            &self.out,
            &self.scenario.name,
            mode,
            &self.runs,
            &self.roles,
        )
        .and_then(|()| self.mcap.end_run(safe_stop, &self.roles));
        if let Err(e) = written(&mut self.write_error, latency) {
            verdict.write_failed(e);
        }
        if let Some(why) = &verdict.why {
            let cycle = ctx.status.cycle;
            ctx.status
                .set_stop(StopCause::own(verdict.stop, cycle), why);
        }
        ctx.report(verdict.state);
    }

    /// The session's end: the files and the record finished.
    ///
    /// # Errors
    /// [`LoggerError::Writing`]: the first error writing the files.
    fn finish(mut self, ctx: &mut RoleContext) -> Result<(), LoggerError> {
        let _ = written(&mut self.write_error, self.files.finish());
        let _ = written(&mut self.write_error, self.mcap.finish());
        ctx.report(RoleState::Stopped);
        match self.write_error {
            Some(why) => Err(LoggerError::Writing(why)),
            None => Ok(()),
        }
    }
}

/// How a run's end is reported: its state, and a safe stop's reason and kind.
struct Verdict {
    state: RoleState,
    why: Option<String>,
    stop: StopKind,
}

impl Verdict {
    /// Writing failed at the run's end: a safe stop; an earlier reason stays.
    fn write_failed(&mut self, e: String) {
        self.state = RoleState::SafeStop;
        if self.why.is_none() {
            self.stop = StopKind::Writing;
        }
        self.why.get_or_insert(e);
    }
}

/// The plant and the trajectory finished run `run`: every state, applied torque
/// and setpoint of it is published (a starved trajectory may still owe some after
/// the plant's end), and no more will come.
fn producers_done(roles: &BTreeMap<&'static str, Status>, run: u32) -> bool {
    let finished = |role: Role| {
        roles
            .get(role.name())
            .is_some_and(|s| s.run == run && s.state == RoleState::Finished)
    };
    finished(Role::Plant) && finished(Role::Trajectory)
}

/// One run's row of `latency.json` (its lists taken out of `rec`).
fn latency_run(rec: &mut Recording, safe_stop: bool) -> LatencyRun {
    let realtime = rec.realtime();
    let (timing, seq) = (&mut rec.timing, &rec.seq);
    // A hold's row: its cycles, all it had (it has no end planned).
    let hold = rec.start.is_hold();
    LatencyRun {
        controller: if hold {
            "hold".into()
        } else {
            rec.spec.name.clone()
        },
        kind: if hold {
            "hold".into()
        } else {
            rec.spec.kind().to_string()
        },
        cycles_recorded: rec.recorded,
        cycles_expected: if hold { rec.recorded } else { rec.total },
        round_trip: Some(timing.round_trip.summary()),
        round_trip_controller_side: Some(timing.controller_side.summary()),
        round_trip_plant_side: Some(timing.plant_side.summary()),
        period_jitter: realtime.then(|| timing.jitter.summary()),
        early_wakeups: timing.early_wakeups,
        controller_compute: Some(timing.compute.summary()),
        setpoint_lead: Some(timing.setpoint_lead.summary()),
        command_misses: timing.command_misses,
        longest_miss_run: timing.longest_miss_run,
        miss_list: std::mem::take(&mut timing.miss_list),
        overruns: timing.overruns,
        skipped_cycles: timing.skipped_cycles,
        overrun_length: realtime.then(|| timing.overrun_length.summary()),
        overrun_list: std::mem::take(&mut timing.overrun_list),
        device: DeviceLink {
            round_trip: timing.device_round_trip.summary(),
            answers_lost: timing.device_losses,
            crc_failures: timing.link[0],
            malformed: timing.link[1],
            wrong_cycle: timing.link[2],
            stale: timing.link[3],
            retransmits: timing.link[4],
        },
        safe_stop,
        samples_lost: SamplesLost {
            state: seq[0].lost,
            setpoint: seq[1].lost,
            command: seq[2].lost,
            applied: seq[3].lost,
            unjoined_cycles: rec.join.unjoined(),
        },
    }
}

/// Why the logger ended badly.
#[derive(Debug, thiserror::Error)]
pub enum LoggerError {
    /// The cell's wire or the role's setup.
    #[error(transparent)]
    Role(#[from] RoleError),
    /// The output folder cannot take the run's files, or their threads could not
    /// start: before anything runs.
    #[error(transparent)]
    Output(#[from] std::io::Error),
    /// The live view cannot listen on its address: bad input, before anything runs.
    #[error(transparent)]
    Live(#[from] deltacell_live::LiveError),
    /// The first error writing the run's files (`writing <file>: <OS error>`):
    /// the run was safe-stopped for it.
    #[error("{0}")]
    Writing(String),
}

impl From<CellError> for LoggerError {
    fn from(e: CellError) -> Self {
        Self::Role(e.into())
    }
}

deltacell_msgs::from_iceoryx2_errors!(LoggerError);

/// Takes at most `limit` samples from `sub`, in order; those of run `run` are
/// counted in `seq` and handed to `f` (others, of an earlier run, are dropped).
/// Returns how many of run `run` it took.
fn take_of_run<T: std::fmt::Debug + ZeroCopySend>(
    sub: &Subscriber<ipc::Service, T, ()>,
    limit: usize,
    run: u32,
    stamp: impl Fn(&T) -> Stamp,
    seq: &mut Sequence,
    mut f: impl FnMut(&T),
) -> Result<usize, RoleError> {
    let (mut taken, mut of_run) = (0, 0);
    while taken < limit
        && let Some(s) = sub.receive()?
    {
        taken += 1;
        let st = stamp(&s);
        if st.run == run {
            seq.see(st.seq);
            f(&s);
            of_run += 1;
        }
    }
    Ok(of_run)
}

/// Samples of each topic one pass of the logger takes at most (the rest waits in
/// the subscriber's buffer): a pass over a full backlog stays a few ms long.
/// How long a stopped logger goes on recording what was published before the
/// stop (16 384 cycles of four topics take a few ms here).
const DRAIN_LIMIT: Duration = Duration::from_millis(200);

const PASS_LIMIT: usize = 256;

/// Room in the record's queue kept for the statuses a pass may take (their
/// subscription holds 256).
const STATUS_ROOM: usize = 512;

/// Closes iteration `k` in the recorder and commits it to the files (its rows of
/// `trace.csv`, its row of `iterations.csv`, `summary.json`, its chunk of
/// `run.mcap`). `None` if it had no samples.
fn commit(
    k: u32,
    recorder: &mut Recorder,
    (w, mcap): (&RunFiles, &mut deltacell_record::Session),
    trace_written: &mut usize,
    (revision, held_s): (u32, f64),
) -> std::io::Result<Option<deltacell_run_folder::IterationMetrics>> {
    let Some(mut m) = recorder.end_iteration(k) else {
        return Ok(None);
    };
    m.revision = revision;
    m.held_s = held_s;
    let rows = &recorder.trace()[*trace_written..];
    // The record's end of the iteration first; the files commit it after.
    let mark = mcap.end_iteration(k)?;
    w.iteration(&m, rows, mark)?;
    *trace_written = recorder.trace().len();
    Ok(Some(m))
}

/// A commit's outcome: its error as the reason of a safe stop ([`written`]), or
/// the iteration shown in the status for the supervisor's progress line.
fn committed_as(
    first: &mut Option<String>,
    ctx: &mut RoleContext,
    r: std::io::Result<Option<deltacell_run_folder::IterationMetrics>>,
    k: u32,
) -> Result<Option<deltacell_run_folder::IterationMetrics>, String> {
    let m = written(first, r)?;
    if let Some(m) = &m {
        ctx.status.last_iteration = k;
        ctx.status.last_rmse_x_mm = m.rmse_mm.x;
        ctx.status.last_rmse_z_mm = m.rmse_mm.z;
    }
    Ok(m)
}

/// A write's error as the reason of a safe stop (`writing <file>: <OS error>`);
/// the first one is kept in `first`.
fn written<T>(first: &mut Option<String>, r: std::io::Result<T>) -> Result<T, String> {
    r.map_err(|e| {
        let why = format!("writing {e}");
        first.get_or_insert_with(|| why.clone());
        why
    })
}

fn write_latency(
    out: &std::path::Path,
    cell: &str,
    mode: Mode,
    runs: &[LatencyRun],
    roles: &BTreeMap<&'static str, Status>,
) -> std::io::Result<()> {
    let granted = roles
        .iter()
        .map(|(k, s)| ((*k).to_string(), deltacell_record::granted(s)))
        .collect();
    run_folder::write_latency(
        out,
        &LatencyFile {
            format: run_folder::FORMAT,
            cell: cell.to_string(),
            safe_stops: runs.iter().filter(|r| r.safe_stop).count() as u64,
            mode: mode.name().into(),
            units: "ns".into(),
            granted,
            runs: runs.to_vec(),
        },
    )
}

#[cfg(test)]
mod tests {
    use deltacell_msgs::{SKIPPED_FIRST, SKIPPED_MORE, Stamp};

    use super::*;

    /// Cycle `c` as the plant reports it: its skip code and wake-up lateness, and
    /// whether its command came.
    fn cycle(
        c: u64,
        skipped: u32,
        wake_late_ns: i64,
        missed: bool,
    ) -> (PlantState, Setpoint, Applied) {
        let stamp = Stamp {
            cycle: c,
            time_ns: 1_000_000 + c * 1_000_000,
            ..Stamp::default()
        };
        let st = PlantState {
            stamp,
            skipped,
            wake_late_ns,
            ..PlantState::default()
        };
        let sp = Setpoint {
            stamp: Stamp {
                time_ns: stamp.time_ns - 300_000,
                ..stamp
            },
            ..Setpoint::default()
        };
        let ap = Applied {
            stamp: Stamp {
                time_ns: stamp.time_ns + 20_000,
                ..stamp
            },
            command_missed: u32::from(missed),
            skipped: u32::from(skipped != 0),
            round_trip_ns: if missed { 0 } else { 20_000 },
            command_sent_ns: if missed { 0 } else { stamp.time_ns + 15_000 },
            ..Applied::default()
        };
        (st, sp, ap)
    }

    fn account(cycles: &[(PlantState, Setpoint, Applied)], realtime: bool) -> RunTiming {
        let mut t = RunTiming::default();
        for (st, sp, ap) in cycles {
            t.account(st, sp, ap, realtime);
        }
        t
    }

    /// An overrun counts once, on its first skipped state, with every state it
    /// skipped; the plant's lateness is one value per wake-up (not for the states
    /// an overrun skipped); an early wake-up is counted apart.
    #[test]
    fn an_overrun_counts_once_with_its_skipped_cycles_and_each_wake_up_once() {
        let t = account(
            &[
                cycle(0, 0, 4_000, false),
                cycle(1, SKIPPED_FIRST, 3_000_000, false),
                cycle(2, SKIPPED_MORE, 3_000_000, false),
                cycle(3, SKIPPED_MORE, 3_000_000, false),
                cycle(4, 0, -2_000, false),
                cycle(5, 0, 6_000, false),
            ],
            true,
        );
        assert_eq!((t.overruns, t.skipped_cycles), (1, 3));
        assert_eq!(t.overrun_length.count(), 1);
        assert_eq!(t.overrun_list.len(), 1);
        assert_eq!((t.overrun_list[0].cycle, t.overrun_list[0].skipped), (1, 3));
        // Cycles 0, 1 (the overrun's wake-up) and 5; cycle 4 woke early.
        assert_eq!((t.jitter.count(), t.early_wakeups), (3, 1));
        // Round trips of live cycles only (a skipped cycle's command is the held one).
        assert_eq!(t.round_trip.count(), 3);
        // (The histogram keeps 3 significant digits.)
        let lead = t.setpoint_lead.summary().max_ns;
        assert!((299_700..=300_300).contains(&lead), "{lead}");
    }

    /// Misses in a row as the plant counts them against `hold_cycles`: a skipped
    /// cycle neither adds nor resets, a live command resets.
    #[test]
    fn command_misses_in_a_row_skip_over_skipped_cycles_and_reset_on_a_command() {
        let t = account(
            &[
                cycle(0, 0, 0, true),
                cycle(1, 0, 0, true),
                cycle(2, SKIPPED_FIRST, 2_000_000, false),
                cycle(3, 0, 0, true),
                cycle(4, 0, 0, false),
                cycle(5, 0, 0, true),
            ],
            true,
        );
        assert_eq!((t.command_misses, t.longest_miss_run), (4, 3));
        assert_eq!(t.miss_list.len(), 4);
        assert_eq!(t.miss_list[2].cycle, 3);
    }

    /// The run is drained only once both producers said they finished this run:
    /// an earlier run's end, or the plant's alone (a starved trajectory may
    /// still owe setpoints), is not enough.
    #[test]
    fn the_producers_are_done_when_plant_and_trajectory_finished_this_run() {
        let status = |role, run, state| Status {
            role,
            run,
            state,
            ..Status::default()
        };
        let mut roles = BTreeMap::new();
        assert!(!producers_done(&roles, 2));
        roles.insert(
            Role::Plant.name(),
            status(Role::Plant, 2, RoleState::Finished),
        );
        roles.insert(
            Role::Trajectory.name(),
            status(Role::Trajectory, 1, RoleState::Finished),
        );
        assert!(!producers_done(&roles, 2));
        roles.insert(
            Role::Trajectory.name(),
            status(Role::Trajectory, 2, RoleState::Running),
        );
        assert!(!producers_done(&roles, 2));
        roles.insert(
            Role::Trajectory.name(),
            status(Role::Trajectory, 2, RoleState::Finished),
        );
        assert!(producers_done(&roles, 2));
        assert!(!producers_done(&roles, 3));
    }

    /// Lockstep has no clock: no lateness, no overruns, whatever the samples say.
    #[test]
    fn lockstep_accounts_no_lateness() {
        let t = account(&[cycle(0, 0, 5_000, false), cycle(1, 0, -5, false)], false);
        assert_eq!((t.jitter.count(), t.early_wakeups, t.overruns), (0, 0, 0));
        assert_eq!(t.round_trip.count(), 2);
    }
}
