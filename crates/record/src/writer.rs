//! The MCAP writer of a run: one channel per topic, payloads with their schema
//! ([`crate::payload::channel_schemas`]), zstd-compressed chunks, the config file
//! as an attachment and the run's description as metadata records. An [`Encoder`] makes the chunks and records
//! of the samples; a [`Recorder`] is one with the file it writes them to.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use deltacell_msgs::{Applied, Command, PlantState, Setpoint, Stamp, Status};
use deltacell_run_folder::Fault;
use serde_json::{Value, json};

use crate::cdr::WriteCdr;
use crate::mcap_file::{Chunk, ChunkBuilder, McapFile};
use crate::payload::{
    AppliedMsg, CommandMsg, ParametersMsg, SetpointMsg, StateMsg, StatusMsg, channel_schemas,
};
use crate::{FILE_NAME, ITERATION_MARK, TOPICS, Topic, topic_name};

/// Uncompressed size at which a chunk is closed, compressed and written, if the
/// iteration has not ended before (at 1 kHz an iteration is ~0.4 MB of messages,
/// at 10 kHz ~4.4 MB: two chunks).
pub const CHUNK_SIZE: u64 = 4 << 20;

/// Whether [`Recorder::end_iteration`] closes the chunk: then a complete
/// iteration is on disk in `run.mcap` when it is in the other files, and a logger
/// killed mid-run loses only the iteration under way. Chunks of ~5 iterations
/// (4 MiB at 1 kHz) would make Case 1's file 15 % smaller (45.6 MB against 53.9:
/// zstd then finds the previous iteration's references, which repeat).
pub const FLUSH_PER_ITERATION: bool = true;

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
    /// The same period (ns), as the config converted it.
    pub period_ns: u64,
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
    /// The cycles the run had (a run cut by an operator's change has fewer than
    /// its iterations say; one resumed from a memory starts later); `None`: its
    /// iterations × the samples per iteration.
    pub cycles_expected: Option<u64>,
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

/// What an [`Encoder`] hands the file, in the file's order.
#[derive(Debug)]
pub enum Piece {
    /// A closed chunk (its message indexes with it).
    Chunk(Chunk),
    /// A metadata record: an iteration's mark ([`ITERATION_MARK`]) or a run's
    /// description (`deltacell.run`).
    Metadata(&'static str, BTreeMap<String, String>),
}

/// Turns the samples of a run into `run.mcap`'s pieces: the payloads, their
/// times and sequence numbers, the chunks (compressed here) and the metadata
/// records. It touches no file, so it can run in another thread than the one
/// that writes ([`Recorder::write`]): `deltacell sim` runs one per controller.
///
/// MCAP sequence numbers of the cycle topics are the cycle's place in the
/// session's schedule (the cycles planned for the earlier runs, plus the
/// sample's cycle): contiguous over the file when every cycle is recorded, a gap
/// where one is not, and known to each run's encoder without the others. A
/// status counts its channel's messages. Each payload has its sample's own
/// (per-run) `seq`.
pub struct Encoder {
    timeline: Timeline,
    period_ns: u64,
    samples_per_iteration: u64,
    /// Cycles planned before the current run, and before the next.
    base_cycle: u64,
    next_base_cycle: u64,
    /// The latest log time written (a status's, on a schedule timeline).
    last_log_ns: u64,
    status_sequence: u32,
    change_sequence: u32,
    buf: Vec<u8>,
    chunk: ChunkBuilder,
    pieces: Vec<Piece>,
    fault: Fault,
    run: Option<RunLog>,
}

impl std::fmt::Debug for Encoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Encoder")
            .field("timeline", &self.timeline)
            .field("base_cycle", &self.base_cycle)
            .field("chunk", &self.chunk)
            .finish_non_exhaustive()
    }
}

impl Encoder {
    /// An encoder of the session `header` describes.
    ///
    /// # Errors
    /// zstd cannot set up its context (out of memory).
    pub fn new(header: &Header<'_>) -> io::Result<Self> {
        Ok(Self {
            timeline: header.timeline,
            period_ns: header.period_ns,
            samples_per_iteration: header.samples_per_iteration as u64,
            base_cycle: 0,
            next_base_cycle: 0,
            last_log_ns: 0,
            status_sequence: 0,
            change_sequence: 0,
            buf: Vec::with_capacity(1024),
            chunk: ChunkBuilder::new()?,
            pieces: Vec::new(),
            fault: Fault::default(),
            run: None,
        })
    }

    /// A controller run begins after the runs so far: its cycles' times on a
    /// schedule timeline follow the previous run's planned cycles.
    pub fn begin_run(&mut self, start: &RunStart<'_>) {
        self.begin_run_after(start, self.next_base_cycle);
    }

    /// A controller run begins after `planned_before` cycles of earlier runs
    /// (`sim`: the runs before it in the config, each of `start.iterations`).
    pub fn begin_run_after(&mut self, start: &RunStart<'_>, planned_before: u64) {
        self.base_cycle = planned_before;
        self.next_base_cycle =
            planned_before + u64::from(start.iterations) * self.samples_per_iteration;
        self.run = Some(RunLog {
            run: start.run,
            controller: start.controller.to_string(),
            kind: start.kind.to_string(),
            iterations: start.iterations,
            start_ns: planned_before * self.period_ns,
            boundaries: Vec::new(),
        });
    }

    fn times(&mut self, stamp: &Stamp) -> (u64, u64) {
        let on_schedule = (self.base_cycle + stamp.cycle) * self.period_ns;
        let (log, publish) = match self.timeline {
            Timeline::Sim => (on_schedule, on_schedule),
            Timeline::Lockstep => (on_schedule, stamp.time_ns),
            Timeline::Realtime => (stamp.time_ns, stamp.time_ns),
        };
        self.last_log_ns = self.last_log_ns.max(log);
        (log, publish)
    }

    /// A message of a cycle topic, its sequence number the cycle's place in the
    /// session's schedule (see [`Encoder`]).
    fn put(&mut self, topic: Topic, stamp: &Stamp, times: (u64, u64), payload: &impl WriteCdr) {
        if self.fault.is_set() {
            return;
        }
        let sequence = (self.base_cycle + stamp.cycle) as u32;
        self.chunk
            .message_with(topic as u16, sequence, times.0, times.1, |out| {
                payload.write_cdr(out);
            });
        self.close_if_full();
    }

    /// The message whose payload is in `buf`.
    fn put_buf(&mut self, topic: Topic, sequence: u32, (log_time, publish_time): (u64, u64)) {
        if self.fault.is_set() {
            return;
        }
        self.chunk
            .message(topic as u16, sequence, log_time, publish_time, &self.buf);
        self.close_if_full();
    }

    fn close_if_full(&mut self) {
        if self.chunk.len() as u64 >= CHUNK_SIZE {
            self.close_chunk();
        }
    }

    fn close_chunk(&mut self) {
        if self.chunk.is_empty() {
            return;
        }
        match self.chunk.close() {
            Ok(c) => self.pieces.push(Piece::Chunk(c)),
            Err(e) => self.fault.keep(e.kind(), format!("compressing: {e}")),
        }
    }

    /// Records a `PlantState` sample.
    pub fn state(&mut self, s: &PlantState) {
        let times = self.times(&s.stamp);
        if let Some(run) = self.run.as_mut() {
            match run.boundaries.last_mut() {
                Some(b) if b.k == s.stamp.iteration => {
                    b.end_ns = times.0;
                    b.samples += 1;
                }
                _ => run.boundaries.push(Boundary {
                    k: s.stamp.iteration,
                    first_cycle: s.stamp.cycle,
                    start_ns: times.0,
                    end_ns: times.0,
                    samples: 1,
                }),
            }
        }
        let p = StateMsg::of(s, self.timeline.realtime());
        self.put(Topic::State, &s.stamp, times, &p);
    }

    /// Records a `Setpoint` sample.
    pub fn setpoint(&mut self, s: &Setpoint) {
        let times = self.times(&s.stamp);
        let p = SetpointMsg::of(s);
        self.put(Topic::Setpoint, &s.stamp, times, &p);
    }

    /// Records a `Command` sample.
    pub fn command(&mut self, s: &Command) {
        let times = self.times(&s.stamp);
        let p = CommandMsg::of(s, self.timeline.realtime());
        self.put(Topic::Command, &s.stamp, times, &p);
    }

    /// Records an `Applied` sample.
    pub fn applied(&mut self, s: &Applied) {
        let times = self.times(&s.stamp);
        let p = AppliedMsg::of(s, self.timeline.realtime());
        self.put(Topic::Applied, &s.stamp, times, &p);
    }

    /// An operator's change (see [`Recorder::change`]): on a schedule timeline
    /// logged where the run was, as a status is.
    pub fn change(&mut self, c: &ParametersMsg, time_ns: u64) {
        let log = match self.timeline {
            Timeline::Realtime => time_ns,
            Timeline::Sim | Timeline::Lockstep => self.last_log_ns,
        };
        let sequence = self.change_sequence;
        self.change_sequence = sequence.wrapping_add(1);
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, c).expect("a change serialises");
        self.put_buf(Topic::Parameters, sequence, (log, time_ns));
        self.close_chunk();
        let fields = BTreeMap::from([
            ("revision".to_string(), c.revision.to_string()),
            ("kind".to_string(), c.kind.clone()),
            ("change".to_string(), c.change.clone()),
            ("from_iteration".to_string(), c.from_iteration.to_string()),
            ("controller".to_string(), c.controller.clone()),
            ("unchecked".to_string(), c.unchecked.to_string()),
            ("settings".to_string(), c.settings.join("\n")),
        ]);
        self.pieces
            .push(Piece::Metadata(crate::CHANGE_RECORD, fields));
    }

    /// Records a `Status` sample (a heartbeat). On a schedule timeline its log
    /// time is the latest cycle's written: where the run was when it came.
    pub fn status(&mut self, s: &Status) {
        let log = match self.timeline {
            Timeline::Realtime => s.time_ns,
            Timeline::Sim | Timeline::Lockstep => self.last_log_ns,
        };
        let sequence = self.status_sequence;
        self.status_sequence = sequence.wrapping_add(1);
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, &StatusMsg::of(s)).expect("a status serialises");
        self.put_buf(Topic::Status, sequence, (log, s.time_ns));
    }

    /// Iteration `k` of the run is complete: with `FLUSH_PER_ITERATION` (on),
    /// closes the current chunk and marks the iteration with a
    /// [`ITERATION_MARK`] metadata record (`run`, `controller`, `k`).
    pub fn end_iteration(&mut self, k: u32) {
        if !FLUSH_PER_ITERATION {
            return;
        }
        self.close_chunk();
        let (run, controller) = self
            .run
            .as_ref()
            .map_or((0, String::new()), |r| (r.run, r.controller.clone()));
        self.pieces.push(Piece::Metadata(
            ITERATION_MARK,
            BTreeMap::from([
                ("run".to_string(), run.to_string()),
                ("controller".to_string(), controller),
                ("k".to_string(), k.to_string()),
            ]),
        ));
    }

    /// The run ends: closes its last chunk and describes it in a
    /// `deltacell.run` metadata record (controller, iterations, cycles, the
    /// iterations' first cycle and log times, failure, grants).
    pub fn end_run(&mut self, end: &RunEnd<'_>) {
        self.close_chunk();
        let Some(run) = self.run.take() else {
            return;
        };
        let cycles = end
            .cycles_expected
            .unwrap_or(u64::from(run.iterations) * self.samples_per_iteration);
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
        self.pieces.push(Piece::Metadata("deltacell.run", meta));
    }

    /// The pieces made so far, for the file, in order.
    ///
    /// # Errors
    /// Compressing a chunk failed (out of memory); nothing more is encoded.
    pub fn take(&mut self) -> io::Result<Vec<Piece>> {
        self.fault.check()?;
        Ok(std::mem::take(&mut self.pieces))
    }
}

/// Writes `run.mcap` sample by sample: an [`Encoder`] and the file it feeds.
///
/// The sample calls ([`Recorder::state`] …) do not return errors: the first error
/// is kept (the writer then writes nothing more) and returned by the next call
/// that returns a result ([`Recorder::check`], [`Recorder::end_run`],
/// [`Recorder::finish`]), naming the file: `<dir>/run.mcap: No space left on
/// device (os error 28)`.
pub struct Recorder<W: Write = BufWriter<File>> {
    /// The file, as errors name it.
    name: String,
    file: Option<McapFile<W>>,
    encoder: Encoder,
    fault: Fault,
}

impl<W: Write> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("name", &self.name)
            .field("encoder", &self.encoder)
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

/// The session's description: the `deltacell` metadata record.
fn session_metadata(header: &Header<'_>, config: &io::Result<Vec<u8>>) -> BTreeMap<String, String> {
    let period_ns = header.period_ns;
    BTreeMap::from([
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
        (
            "config_attached".to_string(),
            match config {
                Ok(_) => "yes".to_string(),
                Err(e) => format!("no: {e}"),
            },
        ),
    ])
}

impl<W: Write> Recorder<W> {
    /// As [`Recorder::create`], into any writer; `name` is what errors call it.
    ///
    /// # Errors
    /// An I/O error, naming `name`.
    pub fn new(out: W, name: String, header: &Header<'_>) -> io::Result<Self> {
        let named = |e: io::Error| io::Error::new(e.kind(), format!("{name}: {e}"));
        let library = format!("deltacell-record {}", env!("CARGO_PKG_VERSION"));
        let mut file = McapFile::new(out, &library).map_err(named)?;
        for (i, c) in channel_schemas(header.timeline.realtime())
            .into_iter()
            .enumerate()
        {
            let schema_id = file.schema(&c.name, c.encoding, &c.data).map_err(named)?;
            // A channel's id is its topic's index, as an [`Encoder`] writes it.
            file.channel(
                i as u16,
                schema_id,
                &topic_name(header.cell, TOPICS[i]),
                c.message_encoding,
            )
            .map_err(named)?;
        }
        let config = std::fs::read(header.config);
        if let Ok(data) = &config {
            let file_name = header
                .config
                .file_name()
                .map_or_else(|| "config.toml".into(), |n| n.to_string_lossy());
            file.attachment(&file_name, "application/toml", data)
                .map_err(named)?;
        }
        file.metadata("deltacell", &session_metadata(header, &config))
            .map_err(named)?;
        // On disk before the first sample: a writer lost in the first iteration
        // still leaves a file that [`crate::recover`] can complete.
        file.flush().map_err(named)?;
        let encoder = Encoder::new(header).map_err(named)?;
        Ok(Self {
            name,
            file: Some(file),
            encoder,
            fault: Fault::default(),
        })
    }

    /// A controller run begins: its cycles' times on a schedule timeline follow
    /// the previous run's planned cycles.
    pub fn begin_run(&mut self, start: &RunStart<'_>) {
        self.encoder.begin_run(start);
    }

    /// Writes what the encoder made (a chunk that reached [`CHUNK_SIZE`]).
    fn drain(&mut self) {
        if self.fault.is_set() {
            self.encoder.pieces.clear();
            return;
        }
        match self.encoder.take() {
            // A write that fails keeps its error (named) for the next check.
            Ok(pieces) => drop(self.write(pieces)),
            Err(e) => self.fault.keep(e.kind(), format!("{}: {e}", self.name)),
        }
    }

    /// Writes pieces of another thread's [`Encoder`], in order; the file is
    /// flushed after an iteration's mark (a complete iteration is then on disk,
    /// and a file cut short can be completed up to its last mark,
    /// [`crate::recover`]).
    ///
    /// # Errors
    /// The first error so far, or this write's, naming the file.
    pub fn write(&mut self, pieces: impl IntoIterator<Item = Piece>) -> io::Result<()> {
        self.check()?;
        let Some(file) = self.file.as_mut() else {
            return Err(io::Error::other(format!("{}: already closed", self.name)));
        };
        let r = pieces.into_iter().try_for_each(|p| match p {
            Piece::Chunk(c) => file.chunk(&c),
            Piece::Metadata(name, m) => {
                file.metadata(name, &m)?;
                if name == ITERATION_MARK {
                    file.flush()?;
                }
                Ok(())
            }
        });
        if let Err(e) = r {
            self.fault.keep(e.kind(), format!("{}: {e}", self.name));
        }
        self.check()
    }

    /// One sample into the encoder, and to the file what that closed (a chunk
    /// that reached [`CHUNK_SIZE`]). After the first error nothing more is
    /// encoded: the file takes no more.
    fn sample(&mut self, encode: impl FnOnce(&mut Encoder)) {
        if !self.fault.is_set() {
            encode(&mut self.encoder);
            if !self.encoder.pieces.is_empty() {
                self.drain();
            }
        }
    }

    /// Records a `PlantState` sample.
    pub fn state(&mut self, s: &PlantState) {
        self.sample(|e| e.state(s));
    }

    /// Records a `Setpoint` sample.
    pub fn setpoint(&mut self, s: &Setpoint) {
        self.sample(|e| e.setpoint(s));
    }

    /// Records a `Command` sample.
    pub fn command(&mut self, s: &Command) {
        self.sample(|e| e.command(s));
    }

    /// Records an `Applied` sample.
    pub fn applied(&mut self, s: &Applied) {
        self.sample(|e| e.applied(s));
    }

    /// Records a `Status` sample (a heartbeat).
    pub fn status(&mut self, s: &Status) {
        self.sample(|e| e.status(s));
    }

    /// The first error so far, if any.
    ///
    /// # Errors
    /// That error, naming the file.
    pub fn check(&self) -> io::Result<()> {
        self.fault.check()
    }

    /// Iteration `k` of the run is complete ([`Encoder::end_iteration`]): its
    /// chunk and mark are written and the file flushed.
    ///
    /// # Errors
    /// The first error so far, or the flush's.
    pub fn end_iteration(&mut self, k: u32) -> io::Result<()> {
        self.check()?;
        self.encoder.end_iteration(k);
        self.drain();
        self.check()
    }

    /// An operator's change to the running cell, between the runs it came
    /// between: a message on the parameters channel and a
    /// [`crate::CHANGE_RECORD`] metadata record.
    ///
    /// # Errors
    /// The first error so far, or this record's.
    pub fn change(&mut self, change: &ParametersMsg, time_ns: u64) -> io::Result<()> {
        self.check()?;
        self.encoder.change(change, time_ns);
        self.drain();
        self.check()
    }

    /// The run ends ([`Encoder::end_run`]).
    ///
    /// # Errors
    /// The first error so far, or this record's.
    pub fn end_run(&mut self, end: &RunEnd<'_>) -> io::Result<()> {
        self.check()?;
        self.encoder.end_run(end);
        self.drain();
        self.check()
    }

    /// Writes the last chunk, the summary (channel and chunk indexes,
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
        self.encoder.close_chunk();
        self.drain();
        self.check()?;
        let Some(file) = self.file.take() else {
            return Err(io::Error::other(format!("{}: already closed", self.name)));
        };
        file.finish()
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", self.name)))
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use deltacell_msgs::{Applied, Command, PlantState, Setpoint, Stamp};

    use super::*;
    use crate::Recording;

    const N: u64 = 40;

    fn header() -> Header<'static> {
        Header {
            timeline: Timeline::Sim,
            cell: "c",
            config: Path::new("/nonexistent.toml"),
            seed: 1,
            period_s: 0.001,
            period_ns: 1_000_000,
            samples_per_iteration: N as usize,
        }
    }

    fn start(run: u32) -> RunStart<'static> {
        RunStart {
            run,
            controller: "pid",
            kind: "pid",
            iterations: 2,
        }
    }

    /// Cycle `n` of run `run` into `e`: its four samples (496 bytes of messages:
    /// 372 of CDR, 4 × 31 of message records).
    fn cycle(e: &mut Encoder, run: u32, n: u64) {
        let stamp = Stamp {
            cycle: n,
            seq: n,
            iteration: (n / N) as u32 + 1,
            sample: (n % N) as u32,
            run,
            ..Stamp::default()
        };
        let x = n as f64 / 7.0;
        e.state(&PlantState {
            stamp,
            q: [x, -x, 0.5],
            qd: [x; 3],
            ..PlantState::default()
        });
        e.setpoint(&Setpoint {
            stamp,
            q: [x; 3],
            qd: [x; 3],
            qdd: [x; 3],
            x: [x; 3],
            ..Setpoint::default()
        });
        e.command(&Command {
            stamp,
            tau: [x, 1.0, 2.0],
            compute_ns: 0,
        });
        e.applied(&Applied {
            stamp,
            tau: [x; 3],
            ..Applied::default()
        });
    }

    /// `cycles` cycles of run `run` (2 iterations planned) into `e`.
    fn cycles(e: &mut Encoder, run: u32, cycles: u64) {
        for n in 0..cycles {
            cycle(e, run, n);
            if (n + 1) % N == 0 {
                e.end_iteration((n / N) as u32 + 1);
            }
        }
        e.end_run(&RunEnd {
            cycles_recorded: cycles,
            ..RunEnd::default()
        });
    }

    /// Run 0 stops after 1.5 of its 2 iterations; run 1 runs whole.
    const RUN0: u64 = N + N / 2;

    #[test]
    fn encoders_of_each_run_in_their_own_threads_make_the_file_one_recorder_makes() {
        // One recorder, the runs one after the other (the logger's way).
        let mut one = Recorder::new(Cursor::new(Vec::new()), "one".into(), &header()).unwrap();
        one.begin_run(&start(0));
        cycles(&mut one.encoder, 0, RUN0);
        one.begin_run(&start(1));
        cycles(&mut one.encoder, 1, 2 * N);
        let one = one.close().unwrap().into_inner();
        // An encoder per run, each in a thread, placed by the runs planned before
        // it; their pieces written in run order (`sim`'s way).
        let pieces: Vec<Vec<Piece>> = std::thread::scope(|s| {
            let runs: Vec<_> = [(0, RUN0), (1, 2 * N)]
                .into_iter()
                .map(|(run, n)| {
                    s.spawn(move || {
                        let mut e = Encoder::new(&header()).unwrap();
                        e.begin_run_after(&start(run), u64::from(run) * 2 * N);
                        cycles(&mut e, run, n);
                        e.take().unwrap()
                    })
                })
                .collect();
            runs.into_iter().map(|h| h.join().unwrap()).collect()
        });
        let mut apart = Recorder::new(Cursor::new(Vec::new()), "apart".into(), &header()).unwrap();
        for p in pieces {
            apart.write(p).unwrap();
        }
        let apart = apart.close().unwrap().into_inner();

        let (a, b) = (
            Recording::from_bytes(&one).unwrap(),
            Recording::from_bytes(&apart).unwrap(),
        );
        assert_eq!(a.damaged, None);
        assert_eq!(a.messages, b.messages);
        assert_eq!(a.metadata, b.metadata);
        assert_eq!(a.message_count, Some(4 * (RUN0 + 2 * N)));
        assert_eq!(b.message_count, a.message_count);
        // Sequence numbers: the cycle's place in the schedule. Run 1 starts after
        // run 0's planned cycles: a gap where run 0 stopped short.
        let states = a.topic("/deltacell/c/plant/state");
        let seq: Vec<u64> = states.iter().map(|m| u64::from(m.sequence)).collect();
        let expected: Vec<u64> = (0..RUN0).chain(2 * N..4 * N).collect();
        assert_eq!(seq, expected);
        let log: Vec<u64> = states.iter().map(|m| m.log_time / 1_000_000).collect();
        assert_eq!(log, expected, "log times on the same schedule");
        // Each iteration's mark, and run 0's cut-short half iteration in its own
        // chunk before the run's description.
        assert_eq!(a.metadata_named(ITERATION_MARK).len(), 3);
        let runs = a.metadata_named("deltacell.run");
        assert_eq!(runs[0]["cycles_recorded"], RUN0.to_string());
        assert_eq!(
            runs[1]["start_log_time_ns"],
            (2 * N * 1_000_000).to_string()
        );
    }

    #[test]
    fn a_chunk_is_closed_at_its_size_limit_within_an_iteration() {
        let mut e = Encoder::new(&Header {
            samples_per_iteration: 1 << 20,
            ..header()
        })
        .unwrap();
        e.begin_run(&start(0));
        // 496 bytes a cycle: 4 MiB within 8 457 cycles.
        let mut n = 0;
        while e.pieces.is_empty() {
            cycle(&mut e, 0, n);
            n += 1;
        }
        let Piece::Chunk(c) = &e.take().unwrap()[0] else {
            panic!("a chunk");
        };
        assert_eq!(n, CHUNK_SIZE.div_ceil(496), "{n}");
        // Closed by the message that crossed the limit, within the last cycle.
        assert!((4 * (n - 1) + 1..=4 * n).contains(&c.messages()));
    }
}
