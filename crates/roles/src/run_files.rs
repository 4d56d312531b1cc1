//! The logger's run files (`summary.json`, `iterations.csv`, `trace.csv`), written
//! by a thread of their own so that the logger's loop does no file I/O.
//!
//! Why: creating and renaming a file waits for the filesystem's journal, and on
//! ext4 (data=ordered) a commit waits for the dirty data of the files written
//! beside it (`run.mcap`, tens of MB). Measured on this VM with a busy loop per
//! core: opening `summary.tmp` took 577 ms and its rename 634 ms, and the
//! logger, its loop blocked there, completed no cycle for up to 1.1 s. On this
//! thread the same waits only delay the files; the loop goes on recording.
//!
//! An iteration is written once `run.mcap` holds it (its [`RecordMark`]): a
//! logger lost at any moment leaves a record with every iteration the CSVs keep.
//!
//! Each [`RunFiles`] call queues one operation (a bounded queue: full, the call
//! waits); errors surface at the next [`RunFiles::check`] or at
//! [`RunFiles::end_controller`], which waits until everything queued is written.

use std::io;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use deltacell_record::{FirstError, RecordMark};
use deltacell_run_folder::{Change, IterationMetrics, RunHeader, RunWriter, TraceRow};

/// Operations queued at most: a commit per iteration (a traced one holds its 800
/// rows, ~100 KB), more than a session has.
const QUEUE: usize = 1024;

enum Op {
    Begin {
        header: RunHeader,
        name: String,
        kind: String,
    },
    /// An iteration, written once the record holds it (its mark, if recording).
    Iteration(IterationMetrics, Vec<TraceRow>, Option<RecordMark>),
    /// The controller's end; answers once it (and all before it) is written.
    End(Option<String>, SyncSender<()>),
    /// An operator's change, listed in the summary.
    Change(Box<Change>),
}

/// The run files of a logger's session, written off its loop.
pub struct RunFiles {
    tx: Option<SyncSender<Op>>,
    thread: Option<JoinHandle<()>>,
    fault: FirstError,
}

impl std::fmt::Debug for RunFiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunFiles")
            .field("fault", &self.fault)
            .finish_non_exhaustive()
    }
}

fn serve(dir: &Path, rx: &Receiver<Op>, fault: &FirstError) {
    let mut writer: Option<RunWriter> = None;
    for op in rx {
        let r = match op {
            Op::Begin { header, name, kind } => {
                let created = match writer.as_mut() {
                    Some(w) => Ok(w),
                    None => RunWriter::create(dir, header).map(|w| writer.insert(w)),
                };
                created.and_then(|w| w.begin_controller(&name, &kind))
            }
            Op::Iteration(m, rows, mark) => {
                // run.mcap first: the CSVs never hold an iteration it lacks.
                if let Some(mark) = mark {
                    mark.wait();
                }
                match writer.as_mut() {
                    Some(w) => w.iteration(&m, &rows),
                    None => Ok(()),
                }
            }
            Op::Change(c) => match writer.as_mut() {
                Some(w) => w.change(*c),
                None => Ok(()),
            },
            Op::End(failure, done) => {
                let r = writer
                    .as_mut()
                    .map_or(Ok(()), |w| w.end_controller(failure));
                if let Err(e) = &r {
                    fault.keep(e);
                }
                let _ = done.send(());
                continue;
            }
        };
        if let Err(e) = r {
            fault.keep(&e);
        }
    }
    if let Some(w) = writer
        && let Err(e) = w.finish()
    {
        fault.keep(&e);
    }
}

impl RunFiles {
    /// Starts the thread that writes into `dir` (the files are created with the
    /// first controller).
    ///
    /// # Errors
    /// The thread cannot be started.
    pub fn start(dir: PathBuf) -> io::Result<Self> {
        let (tx, rx) = sync_channel(QUEUE);
        let fault = FirstError::default();
        let f = fault.clone();
        let thread = std::thread::Builder::new()
            .name("run files".into())
            .spawn(move || serve(&dir, &rx, &f))?;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            fault,
        })
    }

    fn send(&self, op: Op) {
        if let Some(tx) = &self.tx {
            // A thread that is gone has said why in `fault`.
            let _ = tx.send(op);
        }
    }

    /// The first error writing the files so far.
    ///
    /// # Errors
    /// That error (it names the file).
    pub fn check(&self) -> io::Result<()> {
        self.fault.check()
    }

    /// A controller's run begins (the first creates the files, with `header`).
    ///
    /// # Errors
    /// The first error so far.
    pub fn begin_controller(&self, header: RunHeader, name: &str, kind: &str) -> io::Result<()> {
        self.check()?;
        self.send(Op::Begin {
            header,
            name: name.into(),
            kind: kind.into(),
        });
        Ok(())
    }

    /// An iteration is complete: its metrics and traced rows, committed once
    /// the record reaches `mark` (the record's end of that iteration).
    ///
    /// # Errors
    /// The first error so far.
    pub fn iteration(
        &self,
        m: &IterationMetrics,
        rows: &[TraceRow],
        mark: Option<RecordMark>,
    ) -> io::Result<()> {
        self.check()?;
        self.send(Op::Iteration(*m, rows.to_vec(), mark));
        Ok(())
    }

    /// An operator's change: into `summary.json` (after the iterations before it).
    ///
    /// # Errors
    /// The first error so far.
    pub fn change(&self, change: Change) -> io::Result<()> {
        self.check()?;
        self.send(Op::Change(Box::new(change)));
        Ok(())
    }

    /// The controller's run ends (`failure`: why, if early); returns once every
    /// file holds it.
    ///
    /// # Errors
    /// The first error writing the files.
    pub fn end_controller(&self, failure: Option<String>) -> io::Result<()> {
        let (tx, rx) = sync_channel(1);
        self.send(Op::End(failure, tx));
        let _ = rx.recv();
        self.check()
    }

    /// Closes the files (the summary's last form) and stops the thread.
    ///
    /// # Errors
    /// The first error writing the files.
    pub fn finish(mut self) -> io::Result<()> {
        drop(self.tx.take());
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            return Err(io::Error::other("the run files' thread panicked"));
        }
        self.check()
    }
}
