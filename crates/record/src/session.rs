//! The logger's side: `run.mcap` over a session of `deltacell run`, created with the
//! first run when `[output] mcap` is on, a no-op otherwise.
//!
//! The logger's poll loop only copies each sample into a bounded queue
//! (`[output] record_queue` items of [`QUEUE_ITEM_BYTES`]); a writer thread of
//! its own encodes, compresses and writes. The queue is the writer's slack (the
//! most it held is in each run's metadata, `writer_backlog_peak`); full, the
//! logger waits for the writer, so a slow disk or a starved writer grows the
//! logger's lag, never its memory. The writer runs at the logger's own priority:
//! at a lower one (nice 10, as it was) a busy loop beside the cell left it ~5 % of
//! its CPU, the queue filled and the logger completed no cycle for up to 573 ms.

use std::collections::BTreeMap;
use std::io;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use deltacell_config::{ControllerSpec, Scenario};
use deltacell_msgs::{Applied, Command, Control, Mode, PlantState, Setpoint, Status};
use deltacell_run_folder::Fault;
use deltacell_telemetry::{Grant, Granted};
use serde_json::Value;

use crate::payload::ParametersMsg;
use crate::{Header, Recorder, RunEnd, RunStart, Timeline};

/// Bytes one queued item takes: the queue's memory is `record_queue` times this
/// (a status, rarer, is boxed: 4 of them per heartbeat period).
pub const QUEUE_ITEM_BYTES: usize = std::mem::size_of::<Item>();

/// Items queued by the logger and written by the thread, so far.
#[derive(Debug, Default)]
struct Counts {
    queued: AtomicU64,
    written: AtomicU64,
    /// The thread has ended: `written` will not grow.
    closed: std::sync::atomic::AtomicBool,
}

/// A point in the record: the items queued up to an iteration's end. Another
/// thread waits on it ([`RecordMark::wait`]) to commit that iteration to other
/// files only once `run.mcap` holds it, so that a logger lost at any moment
/// leaves a record with every iteration the CSVs keep.
#[derive(Debug, Clone)]
pub struct RecordMark {
    counts: Arc<Counts>,
    at: u64,
}

impl RecordMark {
    /// Waits until the writer has written (and flushed) every item up to the
    /// mark, or has ended.
    pub fn wait(&self) {
        while self.counts.written.load(Ordering::Acquire) < self.at
            && !self.counts.closed.load(Ordering::Acquire)
        {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
    }
}

/// What the logger hands the writer thread.
enum Item {
    Begin {
        run: u32,
        controller: String,
        kind: String,
        iterations: u32,
    },
    State(PlantState),
    Setpoint(Setpoint),
    Command(Command),
    Applied(Applied),
    Status(Box<Status>),
    EndIteration(u32),
    Change(Box<ParametersMsg>, u64),
    EndRun {
        cycles_recorded: u64,
        cycles_expected: u64,
        failure: Option<String>,
        safe_stop: bool,
        granted: Value,
    },
}

/// The first error a writer thread met, shared with its owner, who reads it
/// without waiting for the thread (this crate's `run.mcap` writer, the logger's
/// run files).
#[derive(Debug, Clone, Default)]
pub struct FirstError(Arc<Mutex<Fault>>);

impl FirstError {
    /// Keeps `e` unless an error was kept before.
    pub fn keep(&self, e: &io::Error) {
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .keep(e.kind(), e.to_string());
    }

    /// The error kept, if any.
    ///
    /// # Errors
    /// That error (its kind and text).
    pub fn check(&self) -> io::Result<()> {
        self.0
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .check()
    }
}

/// The writer thread and the queue to it.
struct Writer {
    tx: SyncSender<Item>,
    thread: JoinHandle<io::Result<()>>,
    fault: FirstError,
    /// Items queued, and written by the thread.
    counts: Arc<Counts>,
}

/// `run.mcap` of a logger's session: every sample it receives goes in, in the
/// order received. Every call is a no-op with `[output] mcap = false`.
///
/// No call blocks on the file but [`Session::finish`] (which waits for the queue
/// to be written). Errors writing the file surface at the next
/// [`Session::check`], [`Session::end_iteration`] (the logger calls it when it
/// commits an iteration) or [`Session::end_run`] after the writer met them, and
/// at [`Session::finish`].
#[derive(Default)]
pub struct Session {
    enabled: bool,
    /// `[output] record_queue`: the queue's bound (items).
    queue: usize,
    writer: Option<Writer>,
    /// Cycles recorded, cycles the run had, why it stopped early.
    outcome: (u64, u64, Option<String>),
}

impl std::fmt::Debug for Session {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Session")
            .field("enabled", &self.enabled)
            .field("open", &self.writer.is_some())
            .finish_non_exhaustive()
    }
}

/// The writer thread: writes what comes until the queue closes, then finishes
/// the file.
fn write_all(
    mut rec: Recorder,
    rx: &Receiver<Item>,
    fault: &FirstError,
    counts: &Counts,
) -> io::Result<()> {
    let mut done = 0u64;
    // The most items waiting behind the one being written, this run.
    let mut backlog = 0u64;
    for item in rx {
        done += 1;
        backlog = backlog.max(counts.queued.load(Ordering::Relaxed).saturating_sub(done));
        let r = match item {
            Item::Begin {
                run,
                controller,
                kind,
                iterations,
            } => {
                rec.begin_run(&RunStart {
                    run,
                    controller: &controller,
                    kind: &kind,
                    iterations,
                });
                backlog = 0;
                Ok(())
            }
            Item::State(s) => {
                rec.state(&s);
                Ok(())
            }
            Item::Setpoint(s) => {
                rec.setpoint(&s);
                Ok(())
            }
            Item::Command(s) => {
                rec.command(&s);
                Ok(())
            }
            Item::Applied(s) => {
                rec.applied(&s);
                Ok(())
            }
            Item::Status(s) => {
                rec.status(&s);
                Ok(())
            }
            Item::EndIteration(k) => rec.end_iteration(k),
            Item::Change(c, time_ns) => rec.change(&c, time_ns),
            Item::EndRun {
                cycles_recorded,
                cycles_expected,
                failure,
                safe_stop,
                granted,
            } => rec.end_run(&RunEnd {
                cycles_recorded,
                failure: failure.as_deref(),
                safe_stop,
                granted: Some(&granted),
                backlog_peak: Some(backlog),
                cycles_expected: Some(cycles_expected),
            }),
        };
        if let Err(e) = r {
            fault.keep(&e);
        }
        counts.written.store(done, Ordering::Release);
    }
    let r = rec.finish();
    if let Err(e) = &r {
        fault.keep(e);
    }
    r
}

impl Session {
    /// A session for `scenario` (`[output] mcap` decides whether it records).
    #[must_use]
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            enabled: scenario.mcap,
            queue: scenario.record_queue,
            writer: None,
            outcome: (0, 0, None),
        }
    }

    fn send(&self, item: Item) {
        if let Some(w) = &self.writer {
            w.counts.queued.fetch_add(1, Ordering::Relaxed);
            // A full queue waits for the writer; the logger asks for
            // [`Session::room`] first and takes no more samples than fit, so it
            // does not get here. A writer thread that is gone has said why in
            // `fault`.
            let _ = w.tx.send(item);
        }
    }

    /// Items the queue can take now without waiting (`usize::MAX` without a
    /// file). The logger takes samples from its subscriptions only as far as this
    /// goes: a slow disk leaves them in the subscriptions' buffers (lockstep: the
    /// plant waits for the logger; realtime: `[timing] on_logger_lag`), and the
    /// logger's loop goes on, publishing its status.
    #[must_use]
    pub fn room(&self) -> usize {
        match &self.writer {
            None => usize::MAX,
            Some(w) => {
                let queued = w.counts.queued.load(Ordering::Relaxed);
                let written = w.counts.written.load(Ordering::Relaxed);
                self.queue
                    .saturating_sub(queued.saturating_sub(written) as usize)
            }
        }
    }

    /// Items the writer thread has written so far: the logger's progress while
    /// it waits for its disk.
    #[must_use]
    pub fn written(&self) -> u64 {
        self.writer
            .as_ref()
            .map_or(0, |w| w.counts.written.load(Ordering::Relaxed))
    }

    /// Run `start.run` of controller `spec` begins; the first one starts the
    /// writer thread, which creates `<out>/run.mcap` (an error creating it
    /// surfaces at the next call that checks).
    ///
    /// # Errors
    /// Creating the file (naming it), or the first error so far.
    pub fn begin_run(
        &mut self,
        out: &Path,
        scenario: &Scenario,
        start: &Control,
        spec: &ControllerSpec,
    ) -> io::Result<()> {
        if !self.enabled {
            return Ok(());
        }
        if self.writer.is_none() {
            let timeline = match start.mode {
                Mode::Lockstep => Timeline::Lockstep,
                Mode::Realtime => Timeline::Realtime,
            };
            let (cell, config, dir) = (
                scenario.name.clone(),
                scenario.file.clone(),
                out.to_path_buf(),
            );
            let (seed, period_s, period_ns, samples_per_iteration) = (
                scenario.seed,
                scenario.period,
                scenario.timing.period_ns,
                scenario.references.len(),
            );
            let (tx, rx) = sync_channel(self.queue);
            let fault = FirstError::default();
            let counts = Arc::new(Counts::default());
            let (f, q) = (fault.clone(), Arc::clone(&counts));
            // The file is created on the writer's thread too: creating a file can
            // wait for the filesystem's journal (see deltacell-node's run files).
            let thread = std::thread::Builder::new()
                .name("run.mcap".into())
                .spawn(move || {
                    let header = Header {
                        timeline,
                        cell: &cell,
                        config: &config,
                        seed,
                        period_s,
                        period_ns,
                        samples_per_iteration,
                    };
                    let r = match Recorder::create(&dir, &header) {
                        Ok(rec) => write_all(rec, &rx, &f, &q),
                        Err(e) => {
                            f.keep(&e);
                            Err(e)
                        }
                    };
                    q.closed.store(true, Ordering::Release);
                    r
                })?;
            self.writer = Some(Writer {
                tx,
                thread,
                fault,
                counts,
            });
        }
        self.check()?;
        self.send(Item::Begin {
            run: start.run,
            controller: spec.name.clone(),
            kind: spec.kind().to_string(),
            iterations: start.iterations,
        });
        self.outcome = (0, 0, None);
        Ok(())
    }

    /// Records a `PlantState`.
    pub fn state(&mut self, s: &PlantState) {
        self.send(Item::State(*s));
    }

    /// Records a `Setpoint`.
    pub fn setpoint(&mut self, s: &Setpoint) {
        self.send(Item::Setpoint(*s));
    }

    /// Records a `Command`.
    pub fn command(&mut self, s: &Command) {
        self.send(Item::Command(*s));
    }

    /// Records an `Applied`.
    pub fn applied(&mut self, s: &Applied) {
        self.send(Item::Applied(*s));
    }

    /// Records an operator's change (its message on the parameters channel and
    /// a [`crate::CHANGE_RECORD`] metadata record); nothing before the file is
    /// begun.
    pub fn change(&mut self, change: &deltacell_run_folder::Change, time_ns: u64) {
        let msg = ParametersMsg {
            revision: change.revision,
            kind: change.kind.clone(),
            change: change.change.clone(),
            from_iteration: change.from_iteration,
            controller: change.controller.clone(),
            unchecked: change.unchecked,
            settings: change.settings.clone(),
        };
        self.send(Item::Change(Box::new(msg), time_ns));
    }

    /// Records a `Status`.
    pub fn status(&mut self, s: &Status) {
        self.send(Item::Status(Box::new(*s)));
    }

    /// The first error writing the file met so far.
    ///
    /// # Errors
    /// That error, naming the file.
    pub fn check(&self) -> io::Result<()> {
        self.writer.as_ref().map_or(Ok(()), |w| w.fault.check())
    }

    /// An iteration is complete (the logger committed it to the other files):
    /// the writer closes the current chunk when it gets there, so that
    /// `run.mcap` holds it too.
    ///
    /// # Errors
    /// The first error writing the file met so far.
    pub fn end_iteration(&mut self, k: u32) -> io::Result<Option<RecordMark>> {
        self.send(Item::EndIteration(k));
        self.check()?;
        Ok(self.writer.as_ref().map(|w| RecordMark {
            counts: Arc::clone(&w.counts),
            at: w.counts.queued.load(Ordering::Relaxed),
        }))
    }

    /// What the run came to: cycles recorded of the `cycles_expected` it had
    /// (after an operator's cut: fewer than its iterations say), and why it
    /// stopped early (kept for [`Session::end_run`]).
    pub fn outcome(&mut self, cycles_recorded: u64, cycles_expected: u64, failure: Option<&str>) {
        self.outcome = (
            cycles_recorded,
            cycles_expected,
            failure.map(str::to_string),
        );
    }

    /// The run ends: its metadata record, with what each role was granted.
    ///
    /// # Errors
    /// The first error writing the file met so far.
    pub fn end_run(
        &mut self,
        safe_stop: bool,
        roles: &BTreeMap<&'static str, Status>,
    ) -> io::Result<()> {
        if self.writer.is_none() {
            return Ok(());
        }
        let granted: serde_json::Map<String, Value> = roles
            .iter()
            .map(|(k, s)| {
                let g = serde_json::to_value(granted(s)).expect("a grant serializes");
                ((*k).to_string(), g)
            })
            .collect();
        let (cycles_recorded, cycles_expected, failure) = std::mem::take(&mut self.outcome);
        self.send(Item::EndRun {
            cycles_recorded,
            cycles_expected,
            failure,
            safe_stop,
            granted: Value::Object(granted),
        });
        self.check()
    }

    /// Closes the file (summary and footer), once everything queued is written.
    ///
    /// # Errors
    /// The first error writing the file.
    pub fn finish(self) -> io::Result<()> {
        let Some(w) = self.writer else {
            return Ok(());
        };
        drop(w.tx);
        match w.thread.join() {
            Ok(r) => r,
            Err(_) => Err(io::Error::other("the run.mcap writer thread panicked")),
        }
    }
}

/// A role's grants as `latency.json` and the MCAP metadata have them.
#[must_use]
pub fn granted(s: &Status) -> Grant {
    Grant {
        pid: s.pid,
        cpu: Granted::of_code(i64::from(s.granted_cpu)),
        sched_fifo: Granted::of_code(i64::from(s.granted_fifo)),
        mlockall: Granted::of_mlock(s.granted_mlock),
        timer_slack_ns: Granted::of_code(s.granted_slack_ns),
        awake_cpu: Granted::of_code(i64::from(s.granted_awake)),
    }
}

// The README and the configs state the queue's memory from this: a slot of the
// channel (the item and an 8-byte stamp) is at most 160 B, so the shipped 65536
// items take at most 10.5 MB. Checked when the crate builds.
const _: () = assert!(QUEUE_ITEM_BYTES + 8 <= 160);
