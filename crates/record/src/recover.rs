//! Completing the `run.mcap` of a logger lost mid-run (killed, or dead), so that
//! an indexed reader opens it. The writer closes a chunk after every complete
//! iteration and marks it with an [`ITERATION_MARK`] metadata record, then
//! flushes: whatever the logger's end, the file holds every complete iteration up
//! to its last mark, then perhaps a chunk cut short. [`recover`] cuts the file
//! back to the last mark and appends what the writer's `finish` would have: a
//! data end, the summary (schemas, channels, chunk indexes, statistics) and the
//! footer. It reads the chunks' headers only (and the first chunk, for the
//! schemas and channels): milliseconds for a file of any length.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::{self, BufReader, Read, Seek, SeekFrom, Write};
use std::path::Path;

use mcap::records::{self, Record, op};

use crate::ITERATION_MARK;
use crate::mcap_file::{
    ChunkPlace, Counts, MAGIC, put, put_channel, put_chunk_index, put_footer, put_metadata,
    put_schema, put_statistics,
};

/// Name of the metadata record [`recover`] adds: who completed the file, and
/// where it ends.
pub const RECOVERED_MARK: &str = "deltacell.recovered";

/// What [`recover`] found and did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recovered {
    /// The file was complete already (a footer and the closing magic): untouched.
    pub was_complete: bool,
    /// The iterations the file holds whole, in order: (run, controller, k).
    pub iterations: Vec<(u32, String, u32)>,
    /// Bytes kept of what the lost writer left.
    pub kept_bytes: u64,
    /// Bytes of an unfinished tail cut away.
    pub cut_bytes: u64,
}

/// Completes the MCAP file at `path` up to its last complete iteration (see the
/// module); a complete file is left alone.
///
/// # Errors
/// The file cannot be read or written, or does not begin as an MCAP file.
pub fn recover(path: &Path) -> io::Result<Recovered> {
    let named = |e: io::Error| io::Error::new(e.kind(), format!("{}: {e}", path.display()));
    recover_file(path).map_err(named)
}

fn recover_file(path: &Path) -> io::Result<Recovered> {
    let mut f = BufReader::new(File::open(path)?);
    let len = f.get_ref().metadata()?.len();
    if is_complete(&mut f, len)? {
        return Ok(Recovered {
            was_complete: true,
            iterations: Vec::new(),
            kept_bytes: len,
            cut_bytes: 0,
        });
    }
    let scan = Scan::of(&mut f, len)?;
    drop(f);
    let tail = scan.tail(len);
    let mut out = OpenOptions::new().write(true).open(path)?;
    out.set_len(scan.cut)?;
    out.seek(SeekFrom::Start(scan.cut))?;
    let mut w = io::BufWriter::new(out);
    w.write_all(&tail)?;
    w.flush()?;
    w.get_ref().sync_data()?;
    Ok(Recovered {
        was_complete: false,
        kept_bytes: scan.cut,
        cut_bytes: len - scan.cut,
        iterations: scan.iterations,
    })
}

/// The file begins as an MCAP file (else an error); whether it also ends as one.
fn is_complete(f: &mut BufReader<File>, len: u64) -> io::Result<bool> {
    let mut magic = [0u8; 8];
    f.read_exact(&mut magic)?;
    if &magic != MAGIC {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            "not an MCAP file (no magic)",
        ));
    }
    if len < 16 {
        return Ok(false);
    }
    f.seek(SeekFrom::Start(len - 8))?;
    f.read_exact(&mut magic)?;
    Ok(&magic == MAGIC)
}

/// What one pass over the records of a lost writer's file found, up to where it
/// may be cut.
#[derive(Default)]
struct Scan {
    schemas: BTreeMap<u16, (records::SchemaHeader, Vec<u8>)>,
    channels: BTreeMap<u16, records::Channel>,
    /// The chunks before the cut.
    chunks: Vec<ChunkPlace>,
    /// The complete iterations: (run, controller, k).
    iterations: Vec<(u32, String, u32)>,
    /// Metadata and attachment records before the cut.
    metadata_count: u32,
    attachment_count: u32,
    /// Where the file is cut: after the last iteration mark, else after the
    /// session's first metadata record (the file's description), else after the
    /// header.
    cut: u64,
    /// (chunks, metadata, attachments) before the cut.
    at_cut: (usize, u32, u32),
}

impl Scan {
    /// Reads the records from the header on, until the data end, the footer or a
    /// record cut short.
    fn of(f: &mut BufReader<File>, len: u64) -> io::Result<Self> {
        let mut scan = Self {
            cut: 8,
            ..Self::default()
        };
        let mut pos = 8u64;
        f.seek(SeekFrom::Start(pos))?;
        loop {
            let mut head = [0u8; 9];
            if pos + 9 > len || f.read_exact(&mut head).is_err() {
                break;
            }
            let opcode = head[0];
            let body_len = u64::from_le_bytes(head[1..9].try_into().expect("8 bytes"));
            // A length past the end (or garbage of a record cut short): the end.
            let end = (pos + 9).saturating_add(body_len);
            if end > len {
                break;
            }
            match opcode {
                op::HEADER => scan.cut = end,
                op::CHUNK => scan.chunk(f, pos, end)?,
                op::MESSAGE_INDEX => scan.message_index(f, pos, end)?,
                op::METADATA => scan.metadata(&read_body(f, body_len)?, end),
                op::ATTACHMENT => scan.attachment_count += 1,
                op::SCHEMA | op::CHANNEL => {
                    let body = read_body(f, body_len)?;
                    if let Ok(r) = mcap::parse_record(opcode, &body) {
                        scan.definition(r);
                    }
                }
                // A data end: the summary after it was cut short; keep the data.
                op::DATA_END | op::FOOTER => break,
                _ => {}
            }
            pos = end;
            f.seek(SeekFrom::Start(pos))?;
        }
        let (chunks, metadata, attachments) = scan.at_cut;
        scan.chunks.truncate(chunks);
        scan.metadata_count = metadata;
        scan.attachment_count = attachments;
        Ok(scan)
    }

    /// A schema or channel record.
    fn definition(&mut self, r: Record<'_>) {
        match r {
            Record::Schema { header, data } => {
                self.schemas.insert(header.id, (header, data.into_owned()));
            }
            Record::Channel(c) => {
                self.channels.insert(c.id, c);
            }
            _ => {}
        }
    }

    /// A chunk at `pos`: its header fields (the first chunk's records too, for the
    /// schemas and channels the writer put in it).
    fn chunk(&mut self, f: &mut BufReader<File>, pos: u64, end: u64) -> io::Result<()> {
        let mut fixed = [0u8; 28];
        f.read_exact(&mut fixed)?;
        let compression = read_string(f)?;
        let mut size = [0u8; 8];
        f.read_exact(&mut size)?;
        let at = |i: usize| u64::from_le_bytes(fixed[i..i + 8].try_into().expect("8"));
        let header = records::ChunkHeader {
            message_start_time: at(0),
            message_end_time: at(8),
            uncompressed_size: at(16),
            uncompressed_crc: u32::from_le_bytes(fixed[24..28].try_into().expect("4")),
            compression,
            compressed_size: u64::from_le_bytes(size),
        };
        if self.channels.is_empty() {
            let mut data = vec![0u8; header.compressed_size as usize];
            f.read_exact(&mut data)?;
            let reader =
                mcap::read::ChunkReader::new(header.clone(), &data).map_err(io::Error::other)?;
            for r in reader {
                self.definition(r.map_err(io::Error::other)?);
            }
        }
        self.chunks.push(ChunkPlace {
            start_time: header.message_start_time,
            end_time: header.message_end_time,
            offset: pos,
            length: end - pos,
            compression: header.compression,
            compressed_size: header.compressed_size,
            uncompressed_size: header.uncompressed_size,
            ..ChunkPlace::default()
        });
        Ok(())
    }

    /// A message index at `pos`, of the chunk before it.
    fn message_index(&mut self, f: &mut BufReader<File>, pos: u64, end: u64) -> io::Result<()> {
        let mut id = [0u8; 2];
        f.read_exact(&mut id)?;
        let id = u16::from_le_bytes(id);
        let mut n = [0u8; 4];
        f.read_exact(&mut n)?;
        // Entries of (log time, offset): 16 bytes each.
        let entries = u64::from(u32::from_le_bytes(n)) / 16;
        if let Some(c) = self.chunks.last_mut() {
            c.indexes.insert(id, pos);
            c.indexes_length += end - pos;
            c.messages.insert(id, entries);
        }
        Ok(())
    }

    /// A metadata record ending at `end`; the file may be cut after it if it is
    /// an iteration mark, or a record before the first one (the file's
    /// description).
    fn metadata(&mut self, body: &[u8], end: u64) {
        let Ok(Record::Metadata(m)) = mcap::parse_record(op::METADATA, body) else {
            return;
        };
        self.metadata_count += 1;
        if m.name == ITERATION_MARK {
            let get = |k: &str| m.metadata.get(k).cloned().unwrap_or_default();
            self.iterations.push((
                get("run").parse().unwrap_or(0),
                get("controller"),
                get("k").parse().unwrap_or(0),
            ));
        } else if !self.iterations.is_empty() {
            return;
        }
        self.cut = end;
        self.at_cut = (
            self.chunks.len(),
            self.metadata_count,
            self.attachment_count,
        );
    }

    /// What goes after the cut of a `len`-byte file: the recovered mark, a data
    /// end, the summary (schemas, channels, chunk indexes, statistics) and the
    /// footer.
    fn tail(&self, len: u64) -> Vec<u8> {
        let ends = self.iterations.last().map_or_else(
            || "no iteration complete".to_string(),
            |(_, c, k)| format!("iteration {k} of {c}"),
        );
        let mut tail = Vec::new();
        put_metadata(
            &mut tail,
            RECOVERED_MARK,
            &BTreeMap::from([
                    ("ends".to_string(), ends),
                    (
                        "by".to_string(),
                        "the supervisor, after the logger was lost: cut back to the last complete iteration, index added".to_string(),
                    ),
                ("cut_bytes".to_string(), (len - self.cut).to_string()),
            ]),
        );
        put(&mut tail, op::DATA_END, &0u32.to_le_bytes());
        let summary_start = self.cut + tail.len() as u64;
        for (h, data) in self.schemas.values() {
            put_schema(&mut tail, h.id, &h.name, &h.encoding, data);
        }
        for c in self.channels.values() {
            put_channel(
                &mut tail,
                c.id,
                c.schema_id,
                &c.topic,
                &c.message_encoding,
                &c.metadata,
            );
        }
        let mut counts = Counts {
            schemas: self.schemas.len() as u16,
            channels: self.channels.len() as u32,
            attachments: self.attachment_count,
            // The recovered mark is one more.
            metadata: self.metadata_count + 1,
            ..Counts::default()
        };
        for c in &self.chunks {
            put_chunk_index(&mut tail, c);
            counts.chunk(c);
        }
        put_statistics(&mut tail, &counts);
        put_footer(&mut tail, summary_start, 0);
        tail
    }
}

/// A record's body of `len` bytes.
fn read_body(f: &mut impl Read, len: u64) -> io::Result<Vec<u8>> {
    let mut body = vec![0u8; len as usize];
    f.read_exact(&mut body)?;
    Ok(body)
}

fn read_string(r: &mut impl Read) -> io::Result<String> {
    let mut n = [0u8; 4];
    r.read_exact(&mut n)?;
    let mut s = vec![0u8; u32::from_le_bytes(n) as usize];
    r.read_exact(&mut s)?;
    String::from_utf8(s).map_err(|e| io::Error::new(io::ErrorKind::InvalidData, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Header, Recorder, RunEnd, RunStart, Timeline};
    use deltacell_msgs::{Applied, Command, PlantState, Setpoint, Stamp};

    const N: u64 = 50;

    /// Writes `iterations` complete iterations of N cycles and `extra` cycles of
    /// the next, then leaves the file as a killed writer would: flushed at the
    /// last mark, the rest of the buffer lost or half-written (`garbage` bytes of
    /// a chunk cut short). Returns the file.
    fn lost_writer(dir: &Path, iterations: u32, garbage: usize) -> std::path::PathBuf {
        let config = dir.join("c.toml");
        std::fs::write(&config, "[cell]\n").unwrap();
        let header = Header {
            timeline: Timeline::Sim,
            cell: "t",
            config: &config,
            seed: 1,
            period_s: 0.001,
            period_ns: 1_000_000,
            samples_per_iteration: N as usize,
        };
        let out = dir.join("out");
        std::fs::create_dir_all(&out).unwrap();
        let mut rec = Recorder::create(&out, &header).unwrap();
        rec.begin_run(&RunStart {
            run: 0,
            controller: "mbilc",
            kind: "mbilc",
            iterations: iterations + 1,
        });
        for n in 0..u64::from(iterations) * N {
            let stamp = Stamp {
                cycle: n,
                seq: n,
                iteration: (n / N) as u32 + 1,
                sample: (n % N) as u32,
                ..Stamp::default()
            };
            rec.state(&PlantState {
                stamp,
                ..PlantState::default()
            });
            rec.setpoint(&Setpoint {
                stamp,
                ..Setpoint::default()
            });
            rec.command(&Command {
                stamp,
                ..Command::default()
            });
            rec.applied(&Applied {
                stamp,
                ..Applied::default()
            });
            if (n + 1) % N == 0 {
                rec.end_iteration((n / N) as u32 + 1).unwrap();
            }
        }
        // The writer is killed here: nothing after the last flush reaches the file.
        let path = out.join(crate::FILE_NAME);
        std::mem::forget(rec);
        let mut f = OpenOptions::new().append(true).open(&path).unwrap();
        // A chunk cut short: its opcode, a length past the end (garbage: near
        // u64::MAX), some bytes.
        let mut junk = vec![op::CHUNK];
        junk.extend_from_slice(&(u64::MAX - 3).to_le_bytes());
        junk.resize(garbage.max(9), 0xAB);
        f.write_all(&junk[..garbage.min(junk.len())]).unwrap();
        path
    }

    #[test]
    fn a_file_cut_short_is_completed_to_its_last_iteration_and_reads_indexed() {
        let dir = tempfile::tempdir().unwrap();
        let path = lost_writer(dir.path(), 3, 400);
        let before = std::fs::read(&path).unwrap();
        assert!(
            mcap::Summary::read(&before).is_err()
                || mcap::Summary::read(&before).unwrap().is_none()
        );
        let r = recover(&path).unwrap();
        assert!(!r.was_complete);
        assert_eq!(
            r.iterations,
            (1..=3)
                .map(|k| (0, "mbilc".to_string(), k))
                .collect::<Vec<_>>()
        );
        assert_eq!(r.cut_bytes, 400);
        let bytes = std::fs::read(&path).unwrap();
        // Indexed: the summary names every channel and chunk, and every message
        // of the three iterations is reached through the chunk indexes.
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert_eq!(summary.channels.len(), crate::TOPICS.len());
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(stats.message_count, 3 * N * 4);
        let mut by_index = 0u64;
        for ci in &summary.chunk_indexes {
            for m in summary.stream_chunk(&bytes, ci).unwrap() {
                m.unwrap();
                by_index += 1;
            }
        }
        assert_eq!(by_index, 3 * N * 4);
        // Streaming agrees, and the file ends cleanly (no damage).
        let rec = crate::Recording::from_bytes(&bytes).unwrap();
        assert_eq!(rec.damaged, None);
        let states = rec.topic(&crate::topic_name("t", "plant/state"));
        assert_eq!(states.len() as u64, 3 * N);
        let meta = rec.metadata_named(RECOVERED_MARK);
        assert_eq!(meta[0]["ends"], "iteration 3 of mbilc");
        // A complete file is left alone.
        assert!(recover(&path).unwrap().was_complete);
        assert_eq!(std::fs::read(&path).unwrap(), bytes);
    }

    #[test]
    fn a_file_lost_in_its_first_iteration_keeps_its_description_and_no_message() {
        let dir = tempfile::tempdir().unwrap();
        let path = lost_writer(dir.path(), 0, 30);
        let r = recover(&path).unwrap();
        assert!(r.iterations.is_empty());
        let bytes = std::fs::read(&path).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        assert_eq!(summary.stats.as_ref().unwrap().message_count, 0);
        let rec = crate::Recording::from_bytes(&bytes).unwrap();
        assert_eq!(rec.damaged, None);
        assert_eq!(rec.metadata_named("deltacell").len(), 1);
    }

    #[test]
    fn a_writer_that_finished_leaves_nothing_to_do() {
        let dir = tempfile::tempdir().unwrap();
        let path = lost_writer(dir.path(), 1, 0);
        // As if it had finished: recover once, then again.
        recover(&path).unwrap();
        let r = recover(&path).unwrap();
        assert!(r.was_complete);
        let _ = RunEnd::default();
    }
}
