//! Reading `run.mcap` back with the `mcap` crate: channels, every message per
//! topic in file order, metadata records, attachments and the summary's
//! statistics. For tests and tools; it holds the whole file in memory.
//!
//! A file cut short (its logger killed) is read up to its last whole record,
//! chunk by chunk: [`Recording::damaged`] says where it ended.

use std::collections::BTreeMap;
use std::io;
use std::path::Path;

use serde::de::DeserializeOwned;
use serde_json::Value;

use crate::cdr::{self, Layout};

/// A channel and its schema.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Channel id.
    pub id: u16,
    /// Topic (`/deltacell/<cell>/<topic>`).
    pub topic: String,
    /// Message encoding (`cdr`; `json` for `status`).
    pub message_encoding: String,
    /// Schema name (`deltacell/msg/PlantState` …, `deltacell.Status`).
    pub schema_name: String,
    /// Schema encoding (`ros2msg`; `jsonschema` for `status`).
    pub schema_encoding: String,
    /// The schema.
    pub schema: Vec<u8>,
}

impl ChannelInfo {
    fn of(c: &mcap::Channel<'_>) -> Self {
        let schema = c.schema.as_deref();
        Self {
            id: c.id,
            topic: c.topic.clone(),
            message_encoding: c.message_encoding.clone(),
            schema_name: schema.map(|s| s.name.clone()).unwrap_or_default(),
            schema_encoding: schema.map(|s| s.encoding.clone()).unwrap_or_default(),
            schema: schema.map(|s| s.data.to_vec()).unwrap_or_default(),
        }
    }

    /// The channel, with how its payloads are read (worked out once per channel).
    fn with_decoding(c: &mcap::Channel<'_>) -> (Self, Decoding) {
        let info = Self::of(c);
        let decoding = Decoding::of(&info.message_encoding, &info.schema_encoding, &info.schema);
        (info, decoding)
    }
}

/// How a channel's payloads are read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Decoding {
    /// CDR, by the channel's `ros2msg` definition.
    Cdr(Layout),
    /// JSON.
    Json,
    /// Neither, or a definition this reader cannot read: why.
    Unknown(String),
}

impl Decoding {
    fn of(message_encoding: &str, schema_encoding: &str, schema: &[u8]) -> Self {
        match (message_encoding, schema_encoding) {
            (cdr::MESSAGE_ENCODING, cdr::SCHEMA_ENCODING) => {
                match Layout::parse(&String::from_utf8_lossy(schema)) {
                    Ok(l) => Self::Cdr(l),
                    Err(e) => Self::Unknown(e.to_string()),
                }
            }
            ("json", _) => Self::Json,
            (m, s) => Self::Unknown(format!("message encoding {m:?}, schema {s:?}")),
        }
    }
}

/// One message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recorded {
    /// The channel's sequence number.
    pub sequence: u32,
    /// Log time (ns).
    pub log_time: u64,
    /// Publish time (ns).
    pub publish_time: u64,
    /// The payload.
    pub data: Vec<u8>,
    /// How its channel's payloads are read.
    pub decoding: Decoding,
}

fn bad_payload(e: impl std::fmt::Display) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, e.to_string())
}

impl Recorded {
    /// The payload decoded (e.g. into [`crate::payload::StateMsg`]).
    ///
    /// # Errors
    /// Not a payload of that shape in its channel's encoding.
    pub fn decode<T: DeserializeOwned>(&self) -> io::Result<T> {
        match &self.decoding {
            Decoding::Cdr(l) => l.decode_into(&self.data).map_err(bad_payload),
            Decoding::Json => serde_json::from_slice(&self.data).map_err(bad_payload),
            Decoding::Unknown(why) => Err(bad_payload(why)),
        }
    }

    /// The payload as a JSON object, whatever its encoding (a NaN or an infinity
    /// as null).
    ///
    /// # Errors
    /// As [`Recorded::decode`].
    pub fn fields(&self) -> io::Result<Value> {
        match &self.decoding {
            Decoding::Cdr(l) => {
                let fields = l.decode(&self.data).map_err(bad_payload)?;
                Ok(Value::Object(
                    fields.into_iter().map(|(k, v)| (k, v.to_json())).collect(),
                ))
            }
            _ => self.decode(),
        }
    }
}

/// An attachment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AttachmentInfo {
    /// Its name.
    pub name: String,
    /// Its media type.
    pub media_type: String,
    /// Its bytes.
    pub data: Vec<u8>,
}

/// A whole MCAP file, read.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Every channel, by id.
    pub channels: Vec<ChannelInfo>,
    /// Every message, per topic, in file order.
    pub messages: BTreeMap<String, Vec<Recorded>>,
    /// Metadata records in file order: name and map.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Attachments in file order.
    pub attachments: Vec<AttachmentInfo>,
    /// Messages counted in the summary's statistics (`None`: no summary, as in
    /// a file whose writer was killed).
    pub message_count: Option<u64>,
    /// Why reading stopped before the file's end, if it did (a file cut short).
    pub damaged: Option<String>,
}

fn invalid(e: mcap::McapError) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, e.to_string())
}

impl Recording {
    /// Reads the file at `path`.
    ///
    /// # Errors
    /// The file cannot be read, or is not valid MCAP.
    pub fn open(path: &Path) -> io::Result<Self> {
        let bytes = std::fs::read(path)?;
        Self::from_bytes(&bytes)
            .map_err(|e| io::Error::new(e.kind(), format!("{}: {e}", path.display())))
    }

    /// Reads a file's bytes.
    ///
    /// # Errors
    /// Not valid MCAP.
    pub fn from_bytes(bytes: &[u8]) -> io::Result<Self> {
        let mut r = Self::default();
        let mut channels: BTreeMap<u16, (ChannelInfo, Decoding)> = BTreeMap::new();
        let lenient = mcap::read::Options::IgnoreEndMagic.into();
        for m in mcap::MessageStream::new_with_options(bytes, lenient).map_err(invalid)? {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    r.damaged = Some(e.to_string());
                    break;
                }
            };
            let (_, decoding) = channels
                .entry(m.channel.id)
                .or_insert_with(|| ChannelInfo::with_decoding(&m.channel));
            let decoding = decoding.clone();
            r.messages
                .entry(m.channel.topic.clone())
                .or_default()
                .push(Recorded {
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    data: m.data.to_vec(),
                    decoding,
                });
        }
        if let Ok(Some(summary)) = mcap::Summary::read(bytes) {
            r.message_count = summary.stats.as_ref().map(|s| s.message_count);
            for c in summary.channels.values() {
                channels
                    .entry(c.id)
                    .or_insert_with(|| ChannelInfo::with_decoding(c));
            }
        }
        for rec in mcap::read::LinearReader::new_with_options(bytes, lenient).map_err(invalid)? {
            let Ok(rec) = rec else {
                break;
            };
            match rec {
                mcap::records::Record::Metadata(m) => r.metadata.push((m.name, m.metadata)),
                mcap::records::Record::Attachment { header, data, .. } => {
                    r.attachments.push(AttachmentInfo {
                        name: header.name,
                        media_type: header.media_type,
                        data: data.to_vec(),
                    });
                }
                _ => {}
            }
        }
        r.channels = channels.into_values().map(|(c, _)| c).collect();
        Ok(r)
    }

    /// The messages of `topic` (empty if none).
    #[must_use]
    pub fn topic(&self, topic: &str) -> &[Recorded] {
        self.messages.get(topic).map_or(&[], Vec::as_slice)
    }

    /// The metadata records named `name`, in file order.
    #[must_use]
    pub fn metadata_named(&self, name: &str) -> Vec<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .filter(|(n, _)| n == name)
            .map(|(_, m)| m)
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use deltacell_msgs::{Applied, Command, PlantState, Setpoint, Stamp};

    use super::Recording;
    use crate::payload::{AppliedMsg, CommandMsg, StateMsg};
    use crate::{Header, Recorder, RunEnd, RunStart, Timeline};

    const N: u64 = 100;

    /// Two iterations of a made-up run of `timeline`, as bytes.
    fn file(timeline: Timeline) -> Vec<u8> {
        let mut rec = Recorder::new(
            Cursor::new(Vec::new()),
            "test.mcap".into(),
            &Header {
                timeline,
                cell: "c",
                config: std::path::Path::new("/nonexistent.toml"),
                seed: 1,
                period_s: 0.001,
                period_ns: 1_000_000,
                samples_per_iteration: N as usize,
            },
        )
        .unwrap();
        for run in 0..2 {
            rec.begin_run(&RunStart {
                run,
                controller: "pid",
                kind: "pid",
                iterations: 2,
            });
            for n in 0..2 * N {
                let stamp = Stamp {
                    cycle: n,
                    seq: n,
                    time_ns: 5_000_000_000 + n * 1_000_000 + 123,
                    iteration: (n / N) as u32 + 1,
                    sample: (n % N) as u32,
                    run,
                    reserved: 0,
                };
                let x = 0.1 * n as f64 + 1.0 / 3.0;
                rec.state(&PlantState {
                    stamp,
                    q: [x, -x, x * 1e-9],
                    wake_late_ns: 7,
                    ..PlantState::default()
                });
                rec.setpoint(&Setpoint {
                    stamp,
                    ..Setpoint::default()
                });
                rec.command(&Command {
                    stamp,
                    tau: [f64::NAN, 1.0, 2.0],
                    compute_ns: 9,
                });
                rec.applied(&Applied {
                    stamp,
                    tau: [x, 1.0, 2.0],
                    ..Applied::default()
                });
                if (n + 1) % N == 0 {
                    rec.end_iteration((n / N) as u32 + 1).unwrap();
                }
            }
            rec.end_run(&RunEnd {
                cycles_recorded: 2 * N,
                ..RunEnd::default()
            })
            .unwrap();
        }
        rec.close().unwrap().into_inner()
    }

    #[test]
    fn times_on_the_schedule_follow_the_runs_and_realtime_keeps_the_clock() {
        for timeline in [Timeline::Sim, Timeline::Lockstep, Timeline::Realtime] {
            let r = Recording::from_bytes(&file(timeline)).unwrap();
            assert_eq!(r.damaged, None);
            let states = r.topic("/deltacell/c/plant/state");
            assert_eq!(states.len() as u64, 4 * N);
            for (i, m) in states.iter().enumerate() {
                let (run, n) = (i as u64 / (2 * N), i as u64 % (2 * N));
                let clock = 5_000_000_000 + n * 1_000_000 + 123;
                let schedule = (run * 2 * N + n) * 1_000_000;
                let (log, publish) = match timeline {
                    Timeline::Sim => (schedule, schedule),
                    Timeline::Lockstep => (schedule, clock),
                    Timeline::Realtime => (clock, clock),
                };
                assert_eq!(
                    (m.sequence as usize, m.log_time, m.publish_time),
                    (i, log, publish)
                );
                let s: StateMsg = m.decode().unwrap();
                let x = 0.1 * n as f64 + 1.0 / 3.0;
                assert_eq!(s.q.map(f64::to_bits), [x, -x, x * 1e-9].map(f64::to_bits));
                assert_eq!(
                    s.wake_late_ns,
                    (timeline == Timeline::Realtime).then_some(7)
                );
            }
            let a: AppliedMsg = r.topic("/deltacell/c/plant/applied")[0].decode().unwrap();
            assert_eq!(a.link.is_some(), timeline == Timeline::Realtime);
            // A NaN is kept (CDR has it); JSON, which has none, says null.
            let c = &r.topic("/deltacell/c/controller/command")[0];
            assert!(c.decode::<CommandMsg>().unwrap().tau[0].is_nan());
            assert!(c.fields().unwrap()["tau"][0].is_null());
            assert_eq!(c.fields().unwrap()["tau"][1], 1.0);
            assert_eq!(r.metadata_named("deltacell.run").len(), 2);
            assert_eq!(
                r.metadata_named("deltacell")[0]["config_attached"].get(..3),
                Some("no:")
            );
            assert!(r.attachments.is_empty());
            assert_eq!(r.message_count, Some(16 * N));
        }
    }

    #[test]
    fn a_file_cut_short_reads_up_to_its_last_whole_chunk() {
        let whole = file(Timeline::Lockstep);
        let all = Recording::from_bytes(&whole).unwrap();
        // Cut in the middle: one chunk per iteration, 4 iterations.
        let cut = Recording::from_bytes(&whole[..whole.len() / 2]).unwrap();
        assert!(cut.damaged.is_some());
        assert_eq!(cut.message_count, None);
        let n = cut.topic("/deltacell/c/plant/state").len() as u64;
        assert!(n > 0 && n.is_multiple_of(N) && n < 4 * N, "{n}");
        assert_eq!(
            cut.topic("/deltacell/c/plant/state"),
            &all.topic("/deltacell/c/plant/state")[..n as usize]
        );
    }
}
