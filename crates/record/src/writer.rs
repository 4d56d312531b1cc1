//! The MCAP writer of a run: one channel per topic, JSON payloads with their JSON
//! Schema, zstd-compressed chunks, the config file as an attachment and the run's
//! description as metadata records.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Seek, Write};
use std::path::Path;

use deltacell_msgs::{Applied, Command, PlantState, Setpoint, Stamp, Status};
use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Compression, McapError, WriteOptions};
use serde::Serialize;
use serde_json::{Value, json};

use crate::payload::{AppliedMsg, CommandMsg, SetpointMsg, StateMsg, StatusMsg, schemas};
use crate::{FILE_NAME, TOPICS, Topic, topic_name};

/// Uncompressed size at which a chunk is closed, compressed and written, if the
/// iteration has not ended before (at 1 kHz an iteration is ~0.7 MB of JSON, at
/// 10 kHz ~7 MB: two chunks).
pub const CHUNK_SIZE: u64 = 4 << 20;

/// Whether [`Recorder::end_iteration`] closes the chunk: then a complete
/// iteration is on disk in `run.mcap` when it is in the other files, and a logger
/// killed mid-run loses only the iteration under way. Chunks of ~5 iterations
/// (4 MiB at 1 kHz) would make Case 1's file 15 % smaller (45.6 MB against 53.9:
/// zstd then finds the previous iteration's references, which repeat).
pub const FLUSH_PER_ITERATION: bool = true;

/// Name of the metadata record that follows each complete iteration's chunk.
pub const ITERATION_MARK: &str = "deltacell.iteration";

/// Where the times of a message come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timeline {
    /// `deltacell sim` (no clock): log time and publish time are the cycle's time
    /// on the schedule, t₀ + n·h (t₀ of a run: the end of the previous run's
    /// planned cycles, the first run's 0).
    Sim,
    /// A lockstep run: log time as [`Timeline::Sim`] (so the messages are those
    /// of `sim`), publish time the sample's own clock (`stamp.time_ns`,
    /// CLOCK_MONOTONIC).
    Lockstep,
    /// A realtime run: log time and publish time the sample's own clock; the
    /// payloads carry the per-cycle timing.
    Realtime,
}

impl Timeline {
    /// The mode's name (`sim`, `lockstep`, `realtime`), as in `summary.json`.
    #[must_use]
    pub fn mode(self) -> &'static str {
        match self {
            Self::Sim => "sim",
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }

    fn realtime(self) -> bool {
        self == Self::Realtime
    }
}

/// What the file says about the session, in its `deltacell` metadata record.
#[derive(Debug, Clone)]
pub struct Header<'a> {
    /// How times are derived (and the mode).
    pub timeline: Timeline,
    /// The cell's name (in every topic).
    pub cell: &'a str,
    /// The config file, as given: named in the metadata and attached.
    pub config: &'a Path,
    /// The seed of the disturbance.
    pub seed: u64,
    /// Control period h (s).
    pub period_s: f64,
    /// Samples (cycles) per iteration, N.
    pub samples_per_iteration: usize,
}

/// A controller run beginning.
#[derive(Debug, Clone, Copy)]
pub struct RunStart<'a> {
    /// Run number of the session (0-based), as in the samples' stamps.
    pub run: u32,
    /// The controller's name in the config.
    pub controller: &'a str,
    /// Its kind (`mbilc`, `pid`, `pdilc`).
    pub kind: &'a str,
    /// Iterations planned.
    pub iterations: u32,
}

/// A controller run ending.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunEnd<'a> {
    /// Cycles recorded (all the cycle topics joined).
    pub cycles_recorded: u64,
    /// Why it stopped early, if it did.
    pub failure: Option<&'a str>,
    /// It ended in safe stop.
    pub safe_stop: bool,
    /// What each role was granted (pid, CPU, SCHED_FIFO, mlockall, timer slack), as
    /// `latency.json` has it; `None` for `sim`.
    pub granted: Option<&'a Value>,
    /// The logger's writer thread: the most samples that waited behind the one
    /// being written during the run (how far it fell behind); `None` for `sim`.
    pub backlog_peak: Option<u64>,
}

/// One iteration's place on the timeline, from its states.
#[derive(Debug, Clone, Copy)]
struct Boundary {
    k: u32,
    first_cycle: u64,
    start_ns: u64,
    end_ns: u64,
    samples: u64,
}

#[derive(Debug)]
struct RunLog {
    run: u32,
    controller: String,
    kind: String,
    iterations: u32,
    start_ns: u64,
    boundaries: Vec<Boundary>,
}

/// Writes `run.mcap` sample by sample.
///
/// The sample calls ([`Recorder::state`] …) do not return errors: the first error
/// is kept (the writer then writes nothing more) and returned by the next call
/// that returns a result ([`Recorder::check`], [`Recorder::end_run`],
/// [`Recorder::finish`]), naming the file: `<dir>/run.mcap: No space left on
/// device (os error 28)`.
///
/// MCAP sequence numbers count the messages of each channel over the file, from
/// 0; each payload has its sample's own (per-run) `seq`.
pub struct Recorder<W: Write + Seek = BufWriter<File>> {
    /// The file, as errors name it.
    name: String,
    writer: Option<mcap::Writer<W>>,
    channels: [u16; 5],
    sequence: [u32; 5],
    timeline: Timeline,
    period_ns: u64,
    samples_per_iteration: u64,
    /// Log time of cycle 0 of the current run (schedule timelines).
    base_ns: u64,
    /// … of the next run.
    next_base_ns: u64,
    /// The latest log time written (a status's, on a schedule timeline).
    last_log_ns: u64,
    buf: Vec<u8>,
    fault: Option<(io::ErrorKind, String)>,
    run: Option<RunLog>,
}

impl<W: Write + Seek> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("name", &self.name)
            .field("timeline", &self.timeline)
            .field("sequence", &self.sequence)
            .field("fault", &self.fault)
            .finish_non_exhaustive()
    }
}

impl Recorder {
    /// Creates `<dir>/run.mcap` and writes its header, schemas, channels, the
    /// config file (attachment) and the session's metadata.
    ///
    /// # Errors
    /// An I/O error naming the file.
    pub fn create(dir: &Path, header: &Header<'_>) -> io::Result<Self> {
        let path = dir.join(FILE_NAME);
        let name = path.display().to_string();
        let file =
            File::create(&path).map_err(|e| io::Error::new(e.kind(), format!("{name}: {e}")))?;
        Self::new(BufWriter::with_capacity(1 << 20, file), name, header)
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// As [`Recorder::create`], into any writer; `name` is what errors call it.
    ///
    /// # Errors
    /// An I/O error, naming `name`.
    pub fn new(out: W, name: String, header: &Header<'_>) -> io::Result<Self> {
        let named = |e: McapError| named_error(&name, e);
        let mut writer = WriteOptions::new()
            .compression(Some(Compression::Zstd))
            .chunk_size(Some(CHUNK_SIZE))
            // Compress in the writer's own thread: no worker threads beside the
            // cell's processes.
            .compression_threads(0)
            // zstd level 1: twice the throughput of the default (3) for the same
            // size here (Case 1: 53.3 MB against 53.9 from `sim`).
            .compression_level(1)
            .profile("")
            .library(format!("deltacell-record {}", env!("CARGO_PKG_VERSION")))
            .create(out)
            .map_err(named)?;
        let mut channels = [0u16; 5];
        for (i, (schema_name, schema)) in schemas().into_iter().enumerate() {
            let data = serde_json::to_vec(&schema).expect("a JSON value serialises");
            let schema_id = writer
                .add_schema(&schema_name, "jsonschema", &data)
                .map_err(named)?;
            channels[i] = writer
                .add_channel(
                    schema_id,
                    &topic_name(header.cell, TOPICS[i]),
                    "json",
                    &BTreeMap::new(),
                )
                .map_err(named)?;
        }
        let period_ns = (header.period_s * 1e9).round() as u64;
        let config = std::fs::read(header.config);
        let mut meta = BTreeMap::from([
            ("mode".to_string(), header.timeline.mode().to_string()),
            ("cell".to_string(), header.cell.to_string()),
            ("config".to_string(), header.config.display().to_string()),
            ("seed".to_string(), header.seed.to_string()),
            ("period_s".to_string(), format!("{:?}", header.period_s)),
            ("period_ns".to_string(), period_ns.to_string()),
            (
                "samples_per_iteration".to_string(),
                header.samples_per_iteration.to_string(),
            ),
            (
                "log_time".to_string(),
                match header.timeline {
                    Timeline::Realtime => "the sample's clock (stamp.time_ns, CLOCK_MONOTONIC); status: the role's clock",
                    _ => "the cycle's time on the schedule, t0 + n·h (ns), t0 of a run the end of the previous runs' planned cycles; status: the latest cycle's",
                }
                .to_string(),
            ),
            (
                "publish_time".to_string(),
                match header.timeline {
                    Timeline::Sim => "as log_time (sim has no clock)",
                    _ => "the sample's clock (stamp.time_ns, CLOCK_MONOTONIC)",
                }
                .to_string(),
            ),
            (
                "deltacell_version".to_string(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
        ]);
        match &config {
            Ok(data) => {
                let file_name = header
                    .config
                    .file_name()
                    .map_or_else(|| "config.toml".into(), |n| n.to_string_lossy());
                writer
                    .attach(&Attachment {
                        log_time: 0,
                        create_time: 0,
                        name: file_name.into_owned(),
                        media_type: "application/toml".into(),
                        data: Cow::Borrowed(data),
                    })
                    .map_err(named)?;
                meta.insert("config_attached".into(), "yes".into());
            }
            Err(e) => {
                meta.insert("config_attached".into(), format!("no: {e}"));
            }
        }
        writer
            .write_metadata(&Metadata {
                name: "deltacell".into(),
                metadata: meta,
            })
            .map_err(named)?;
        // On disk before the first sample: a writer lost in the first iteration
        // still leaves a file that [`crate::recover`] can complete.
        writer.flush().map_err(named)?;
        Ok(Self {
            name,
            writer: Some(writer),
            channels,
            sequence: [0; 5],
            timeline: header.timeline,
            period_ns,
            samples_per_iteration: header.samples_per_iteration as u64,
            base_ns: 0,
            next_base_ns: 0,
            last_log_ns: 0,
            buf: Vec::with_capacity(1024),
            fault: None,
            run: None,
        })
    }

    /// A controller run begins: its cycles' times on a schedule timeline follow
    /// the previous run's planned cycles.
    pub fn begin_run(&mut self, start: &RunStart<'_>) {
        self.base_ns = self.next_base_ns;
        let cycles = u64::from(start.iterations) * self.samples_per_iteration;
        self.next_base_ns = self.base_ns + cycles * self.period_ns;
        self.run = Some(RunLog {
            run: start.run,
            controller: start.controller.to_string(),
            kind: start.kind.to_string(),
            iterations: start.iterations,
            start_ns: self.base_ns,
            boundaries: Vec::new(),
        });
    }

    fn times(&mut self, stamp: &Stamp) -> (u64, u64) {
        let on_schedule = self.base_ns + stamp.cycle * self.period_ns;
        let (log, publish) = match self.timeline {
            Timeline::Sim => (on_schedule, on_schedule),
            Timeline::Lockstep => (on_schedule, stamp.time_ns),
            Timeline::Realtime => (stamp.time_ns, stamp.time_ns),
        };
        self.last_log_ns = self.last_log_ns.max(log);
        (log, publish)
    }

    fn put(&mut self, topic: Topic, log_time: u64, publish_time: u64, payload: &impl Serialize) {
        if self.fault.is_some() {
            return;
        }
        let Some(writer) = self.writer.as_mut() else {
            return;
        };
        let i = topic as usize;
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, payload).expect("a payload serialises");
        let header = MessageHeader {
            channel_id: self.channels[i],
            sequence: self.sequence[i],
            log_time,
            publish_time,
        };
        self.sequence[i] = self.sequence[i].wrapping_add(1);
        if let Err(e) = writer.write_to_known_channel(&header, &self.buf) {
            self.fail(e);
        }
    }

    fn fail(&mut self, e: McapError) {
        let e = named_error(&self.name, e);
        self.fault.get_or_insert((e.kind(), e.to_string()));
    }

    /// Records a `PlantState` sample.
    pub fn state(&mut self, s: &PlantState) {
        let (log, publish) = self.times(&s.stamp);
        if let Some(run) = self.run.as_mut() {
            match run.boundaries.last_mut() {
                Some(b) if b.k == s.stamp.iteration => {
                    b.end_ns = log;
                    b.samples += 1;
                }
                _ => run.boundaries.push(Boundary {
                    k: s.stamp.iteration,
                    first_cycle: s.stamp.cycle,
                    start_ns: log,
                    end_ns: log,
                    samples: 1,
                }),
            }
        }
        let p = StateMsg::of(s, self.timeline.realtime());
        self.put(Topic::State, log, publish, &p);
    }

    /// Records a `Setpoint` sample.
    pub fn setpoint(&mut self, s: &Setpoint) {
        let (log, publish) = self.times(&s.stamp);
        self.put(Topic::Setpoint, log, publish, &SetpointMsg::of(s));
    }

    /// Records a `Command` sample.
    pub fn command(&mut self, s: &Command) {
        let (log, publish) = self.times(&s.stamp);
        let p = CommandMsg::of(s, self.timeline.realtime());
        self.put(Topic::Command, log, publish, &p);
    }

    /// Records an `Applied` sample.
    pub fn applied(&mut self, s: &Applied) {
        let (log, publish) = self.times(&s.stamp);
        let p = AppliedMsg::of(s, self.timeline.realtime());
        self.put(Topic::Applied, log, publish, &p);
    }

    /// Records a `Status` sample (a heartbeat). On a schedule timeline its log
    /// time is the latest cycle's written: where the run was when it came.
    pub fn status(&mut self, s: &Status) {
        let log = match self.timeline {
            Timeline::Realtime => s.time_ns,
            Timeline::Sim | Timeline::Lockstep => self.last_log_ns,
        };
        self.put(Topic::Status, log, s.time_ns, &StatusMsg::of(s));
    }

    /// The first error so far, if any.
    ///
    /// # Errors
    /// That error, naming the file.
    pub fn check(&self) -> io::Result<()> {
        match &self.fault {
            Some((kind, text)) => Err(io::Error::new(*kind, text.clone())),
            None => Ok(()),
        }
    }

    /// Iteration `k` of the run is complete: with `FLUSH_PER_ITERATION` (on),
    /// closes the current chunk, marks the iteration with a
    /// [`ITERATION_MARK`] metadata record (`run`, `controller`, `k`) and flushes
    /// the file, so that a complete iteration is on disk in `run.mcap` as in the
    /// other files, and a file cut short can be completed up to its last mark
    /// ([`crate::recover`]).
    ///
    /// # Errors
    /// The first error so far, or the flush's.
    pub fn end_iteration(&mut self, k: u32) -> io::Result<()> {
        self.check()?;
        if !FLUSH_PER_ITERATION {
            return Ok(());
        }
        let (run, controller) = self
            .run
            .as_ref()
            .map_or((0, String::new()), |r| (r.run, r.controller.clone()));
        if let Some(w) = self.writer.as_mut() {
            let mark = Metadata {
                name: ITERATION_MARK.into(),
                metadata: BTreeMap::from([
                    ("run".to_string(), run.to_string()),
                    ("controller".to_string(), controller),
                    ("k".to_string(), k.to_string()),
                ]),
            };
            if let Err(e) = w.write_metadata(&mark).and_then(|()| w.flush()) {
                self.fail(e);
            }
        }
        self.check()
    }

    /// The run ends: writes its `deltacell.run` metadata record (controller,
    /// iterations, cycles, the iterations' first cycle and log times, failure,
    /// grants).
    ///
    /// # Errors
    /// The first error so far, or this record's.
    pub fn end_run(&mut self, end: &RunEnd<'_>) -> io::Result<()> {
        self.check()?;
        let Some(run) = self.run.take() else {
            return Ok(());
        };
        let cycles = u64::from(run.iterations) * self.samples_per_iteration;
        let boundaries: Vec<Value> = run
            .boundaries
            .iter()
            .map(|b| {
                json!({"k": b.k, "first_cycle": b.first_cycle, "samples": b.samples,
                       "start_log_time_ns": b.start_ns, "end_log_time_ns": b.end_ns})
            })
            .collect();
        let mut meta = BTreeMap::from([
            ("run".to_string(), run.run.to_string()),
            ("controller".to_string(), run.controller),
            ("kind".to_string(), run.kind),
            ("mode".to_string(), self.timeline.mode().to_string()),
            ("iterations".to_string(), run.iterations.to_string()),
            ("cycles_expected".to_string(), cycles.to_string()),
            (
                "cycles_recorded".to_string(),
                end.cycles_recorded.to_string(),
            ),
            (
                "start_log_time_ns".to_string(),
                match self.timeline {
                    Timeline::Realtime => run.boundaries.first().map_or(0, |b| b.start_ns),
                    _ => run.start_ns,
                }
                .to_string(),
            ),
            (
                "iterations_on_timeline".to_string(),
                Value::Array(boundaries).to_string(),
            ),
            ("safe_stop".to_string(), end.safe_stop.to_string()),
            (
                "failure".to_string(),
                end.failure.unwrap_or_default().to_string(),
            ),
        ]);
        if let Some(g) = end.granted {
            meta.insert("granted".into(), g.to_string());
        }
        if let Some(b) = end.backlog_peak {
            meta.insert("writer_backlog_peak".into(), b.to_string());
        }
        let written = match self.writer.as_mut() {
            Some(w) => w.write_metadata(&Metadata {
                name: "deltacell.run".into(),
                metadata: meta,
            }),
            None => Ok(()),
        };
        if let Err(e) = written {
            self.fail(e);
        }
        self.check()
    }

    /// Closes the last chunk and writes the summary (channel and chunk indexes,
    /// statistics) and the footer.
    ///
    /// # Errors
    /// The first error of the file.
    pub fn finish(self) -> io::Result<()> {
        self.close().map(drop)
    }

    /// As [`Recorder::finish`], giving back the writer.
    ///
    /// # Errors
    /// The first error of the file.
    pub fn close(mut self) -> io::Result<W> {
        self.check()?;
        let Some(mut w) = self.writer.take() else {
            return Err(io::Error::other(format!("{}: already closed", self.name)));
        };
        if let Err(e) = w.finish() {
            self.fail(e);
        }
        self.check()?;
        let mut inner = w.into_inner();
        inner
            .flush()
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", self.name)))?;
        Ok(inner)
    }
}

fn named_error(name: &str, e: McapError) -> io::Error {
    match e {
        McapError::Io(e) => io::Error::new(e.kind(), format!("{name}: {e}")),
        e => io::Error::other(format!("{name}: {e}")),
    }
}
