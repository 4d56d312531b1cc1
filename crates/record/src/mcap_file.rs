//! MCAP, record by record (<https://mcap.dev/spec>): chunks built and compressed
//! apart from the file they go into, and the file that writes them in order
//! and its summary at the end.
//!
//! Why not the `mcap` crate's writer (still used to read): it compresses each
//! chunk as the messages come, in the thread that owns the file, through a zstd
//! stream fed a few bytes per call. Here a [`ChunkBuilder`] frames the messages
//! of a chunk into a buffer and compresses it in one call when it is closed
//! (Case 1: about a third less CPU than the stream), in whatever thread built
//! it: `deltacell sim`'s controller threads each compress their own run's
//! chunks, and one thread writes them to the file.
//!
//! The layout is the one [`crate::recover`] expects: header, schemas, channels,
//! attachment and the session's metadata, then chunks each followed by their
//! message indexes (and the writer's iteration marks), then the data end, the
//! summary (schemas, channels, chunk, attachment and metadata indexes,
//! statistics), the summary offsets and the footer.

use std::collections::BTreeMap;
use std::io::{self, Write};

use mcap::records::op;

/// The file's first and last 8 bytes.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// A record: opcode, body length, body.
pub(crate) fn put(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    put_with(out, opcode, |out| out.extend_from_slice(body));
}

/// A record whose body `write` appends to `out` itself (no copy through a buffer
/// of its own); its length is filled in after.
pub(crate) fn put_with(out: &mut Vec<u8>, opcode: u8, write: impl FnOnce(&mut Vec<u8>)) {
    let start = out.len();
    out.push(opcode);
    out.extend_from_slice(&[0; 8]);
    write(out);
    let length = (out.len() - start - 9) as u64;
    out[start + 1..start + 9].copy_from_slice(&length.to_le_bytes());
}

/// A string: its byte length, then its bytes.
pub(crate) fn put_str(out: &mut Vec<u8>, s: &str) {
    out.extend_from_slice(&(s.len() as u32).to_le_bytes());
    out.extend_from_slice(s.as_bytes());
}

/// A string map: its byte length, then each key and value.
pub(crate) fn put_map(out: &mut Vec<u8>, m: &BTreeMap<String, String>) {
    let mut map = Vec::new();
    for (k, v) in m {
        put_str(&mut map, k);
        put_str(&mut map, v);
    }
    out.extend_from_slice(&(map.len() as u32).to_le_bytes());
    out.extend_from_slice(&map);
}

pub(crate) fn put_metadata(out: &mut Vec<u8>, name: &str, m: &BTreeMap<String, String>) {
    let mut b = Vec::new();
    put_str(&mut b, name);
    put_map(&mut b, m);
    put(out, op::METADATA, &b);
}

pub(crate) fn put_schema(out: &mut Vec<u8>, id: u16, name: &str, encoding: &str, data: &[u8]) {
    let mut b = Vec::new();
    b.extend_from_slice(&id.to_le_bytes());
    put_str(&mut b, name);
    put_str(&mut b, encoding);
    b.extend_from_slice(&(data.len() as u32).to_le_bytes());
    b.extend_from_slice(data);
    put(out, op::SCHEMA, &b);
}

pub(crate) fn put_channel(
    out: &mut Vec<u8>,
    id: u16,
    schema_id: u16,
    topic: &str,
    message_encoding: &str,
    metadata: &BTreeMap<String, String>,
) {
    let mut b = Vec::new();
    b.extend_from_slice(&id.to_le_bytes());
    b.extend_from_slice(&schema_id.to_le_bytes());
    put_str(&mut b, topic);
    put_str(&mut b, message_encoding);
    put_map(&mut b, metadata);
    put(out, op::CHANNEL, &b);
}

/// Where a chunk and its message indexes are in the file: a chunk index record.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct ChunkPlace {
    pub start_time: u64,
    pub end_time: u64,
    /// The chunk record's offset in the file, and its length.
    pub offset: u64,
    pub length: u64,
    /// Channel → offset of its message index record in the file.
    pub indexes: BTreeMap<u16, u64>,
    /// Bytes of the message index records.
    pub indexes_length: u64,
    pub compression: String,
    pub compressed_size: u64,
    pub uncompressed_size: u64,
    /// Channel → messages in the chunk.
    pub messages: BTreeMap<u16, u64>,
}

pub(crate) fn put_chunk_index(out: &mut Vec<u8>, c: &ChunkPlace) {
    let mut b = Vec::new();
    for v in [c.start_time, c.end_time, c.offset, c.length] {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&((c.indexes.len() * 10) as u32).to_le_bytes());
    for (id, at) in &c.indexes {
        b.extend_from_slice(&id.to_le_bytes());
        b.extend_from_slice(&at.to_le_bytes());
    }
    b.extend_from_slice(&c.indexes_length.to_le_bytes());
    put_str(&mut b, &c.compression);
    b.extend_from_slice(&c.compressed_size.to_le_bytes());
    b.extend_from_slice(&c.uncompressed_size.to_le_bytes());
    put(out, op::CHUNK_INDEX, &b);
}

/// What the statistics record counts.
#[derive(Debug, Clone, Default)]
pub(crate) struct Counts {
    pub schemas: u16,
    pub channels: u32,
    pub attachments: u32,
    pub metadata: u32,
    pub chunks: u32,
    /// Channel → messages.
    pub messages: BTreeMap<u16, u64>,
    /// The first and last message's log time (`None`: no message).
    pub times: Option<(u64, u64)>,
}

impl Counts {
    /// Adds a chunk's messages.
    pub(crate) fn chunk(&mut self, c: &ChunkPlace) {
        self.chunks += 1;
        for (id, n) in &c.messages {
            *self.messages.entry(*id).or_default() += n;
        }
        if !c.messages.is_empty() {
            self.times = Some(self.times.map_or((c.start_time, c.end_time), |(s, e)| {
                (s.min(c.start_time), e.max(c.end_time))
            }));
        }
    }
}

pub(crate) fn put_statistics(out: &mut Vec<u8>, c: &Counts) {
    let (start, end) = c.times.unwrap_or((0, 0));
    let mut b = Vec::new();
    b.extend_from_slice(&c.messages.values().sum::<u64>().to_le_bytes());
    b.extend_from_slice(&c.schemas.to_le_bytes());
    b.extend_from_slice(&c.channels.to_le_bytes());
    b.extend_from_slice(&c.attachments.to_le_bytes());
    b.extend_from_slice(&c.metadata.to_le_bytes());
    b.extend_from_slice(&c.chunks.to_le_bytes());
    b.extend_from_slice(&start.to_le_bytes());
    b.extend_from_slice(&end.to_le_bytes());
    b.extend_from_slice(&((c.messages.len() * 10) as u32).to_le_bytes());
    for (id, n) in &c.messages {
        b.extend_from_slice(&id.to_le_bytes());
        b.extend_from_slice(&n.to_le_bytes());
    }
    put(out, op::STATISTICS, &b);
}

/// The footer and the closing magic; `summary_start` 0: no summary.
pub(crate) fn put_footer(out: &mut Vec<u8>, summary_start: u64, summary_offset_start: u64) {
    let mut b = Vec::new();
    b.extend_from_slice(&summary_start.to_le_bytes());
    b.extend_from_slice(&summary_offset_start.to_le_bytes());
    // No summary CRC (0: not checked).
    b.extend_from_slice(&0u32.to_le_bytes());
    put(out, op::FOOTER, &b);
    out.extend_from_slice(MAGIC);
}

/// The messages of one chunk, framed and indexed, not yet compressed. Its
/// buffers are kept from chunk to chunk.
pub struct ChunkBuilder {
    records: Vec<u8>,
    /// Per channel id: (log time, offset in `records`) of each message.
    index: BTreeMap<u16, Vec<(u64, u64)>>,
    times: Option<(u64, u64)>,
    zstd: zstd::bulk::Compressor<'static>,
    /// The last chunk's compressed bytes (kept: no fresh pages per chunk).
    compressed: Vec<u8>,
}

impl std::fmt::Debug for ChunkBuilder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChunkBuilder")
            .field("bytes", &self.records.len())
            .finish_non_exhaustive()
    }
}

/// zstd level 1: twice the throughput of the default (3) for the same size here
/// (Case 1: 53.3 MB against 53.9 from `sim`, when the `mcap` crate wrote it and
/// the payloads were JSON). With CDR payloads, levels −1 and −3 and a 16 KiB hash
/// table were level with it in `sim`'s wall and CPU time (3 rounds, 2026-12-21)
/// and made the file 2–10 % larger.
const ZSTD_LEVEL: i32 = 1;

/// A 128 KiB window (level 1's own is 512 KiB): chosen for JSON, whose cycles
/// repeated the previous cycles' keys and digits (Case 1's 208 MB of chunks: 368
/// ms against 420–451 ms, 40.6 MB against 39.4). For CDR's 107 MB it is level
/// with the default: 201–257 ms against 216 ms, 32.5 MB against 31.7.
const ZSTD_WINDOW_LOG: u32 = 17;

impl ChunkBuilder {
    /// An empty chunk.
    ///
    /// # Errors
    /// zstd cannot set up its context (out of memory).
    pub fn new() -> io::Result<Self> {
        Ok(Self {
            records: Vec::new(),
            index: BTreeMap::new(),
            times: None,
            zstd: {
                let mut z = zstd::bulk::Compressor::new(ZSTD_LEVEL)?;
                z.set_parameter(zstd::zstd_safe::CParameter::WindowLog(ZSTD_WINDOW_LOG))?;
                z
            },
            compressed: Vec::new(),
        })
    }

    /// Appends a message.
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) {
        self.message_with(channel, sequence, log_time, publish_time, |out| {
            out.extend_from_slice(data);
        });
    }

    /// Appends a message whose payload `write` appends to the chunk's buffer
    /// itself (no copy through a buffer of its own).
    pub fn message_with(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        write: impl FnOnce(&mut Vec<u8>),
    ) {
        let offset = self.records.len() as u64;
        self.index
            .entry(channel)
            .or_default()
            .push((log_time, offset));
        self.times = Some(self.times.map_or((log_time, log_time), |(s, e)| {
            (s.min(log_time), e.max(log_time))
        }));
        put_with(&mut self.records, op::MESSAGE, |r| {
            r.extend_from_slice(&channel.to_le_bytes());
            r.extend_from_slice(&sequence.to_le_bytes());
            r.extend_from_slice(&log_time.to_le_bytes());
            r.extend_from_slice(&publish_time.to_le_bytes());
            write(r);
        });
    }

    /// Bytes framed so far (the chunk's uncompressed size).
    #[must_use]
    pub fn len(&self) -> usize {
        self.records.len()
    }

    /// Nothing framed since the last [`ChunkBuilder::close`].
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// Compresses what was framed into a [`Chunk`] (chunk record, then its
    /// message indexes), and starts an empty one.
    ///
    /// # Errors
    /// zstd's (out of memory).
    pub fn close(&mut self) -> io::Result<Chunk> {
        self.compressed.clear();
        self.compressed
            .reserve(zstd::zstd_safe::compress_bound(self.records.len()));
        self.zstd
            .compress_to_buffer(&self.records, &mut self.compressed)?;
        let compressed = &self.compressed;
        let (start_time, end_time) = self.times.take().unwrap_or((0, 0));
        let mut bytes = Vec::with_capacity(compressed.len() + 64 + self.index.len() * 64);
        put_with(&mut bytes, op::CHUNK, |b| {
            b.extend_from_slice(&start_time.to_le_bytes());
            b.extend_from_slice(&end_time.to_le_bytes());
            b.extend_from_slice(&(self.records.len() as u64).to_le_bytes());
            b.extend_from_slice(&crc32fast::hash(&self.records).to_le_bytes());
            put_str(b, "zstd");
            b.extend_from_slice(&(compressed.len() as u64).to_le_bytes());
            b.extend_from_slice(compressed);
        });
        let length = bytes.len() as u64;
        let mut place = ChunkPlace {
            start_time,
            end_time,
            offset: 0,
            length,
            compression: "zstd".into(),
            compressed_size: compressed.len() as u64,
            uncompressed_size: self.records.len() as u64,
            ..ChunkPlace::default()
        };
        for (id, entries) in &mut self.index {
            if entries.is_empty() {
                continue;
            }
            place.indexes.insert(*id, bytes.len() as u64);
            place.messages.insert(*id, entries.len() as u64);
            let mut b = Vec::with_capacity(6 + entries.len() * 16);
            b.extend_from_slice(&id.to_le_bytes());
            b.extend_from_slice(&((entries.len() * 16) as u32).to_le_bytes());
            for (t, at) in entries.drain(..) {
                b.extend_from_slice(&t.to_le_bytes());
                b.extend_from_slice(&at.to_le_bytes());
            }
            put(&mut bytes, op::MESSAGE_INDEX, &b);
        }
        place.indexes_length = bytes.len() as u64 - length;
        self.records.clear();
        Ok(Chunk { bytes, place })
    }
}

/// A closed chunk: its bytes as they go into the file, and where its parts are
/// relative to its start.
#[derive(Debug, Clone)]
pub struct Chunk {
    bytes: Vec<u8>,
    place: ChunkPlace,
}

impl Chunk {
    /// Messages in it.
    #[must_use]
    pub fn messages(&self) -> u64 {
        self.place.messages.values().sum()
    }
}

/// An attachment index.
struct AttachmentAt {
    offset: u64,
    length: u64,
    data_size: u64,
    name: String,
    media_type: String,
}

/// An MCAP file being written: records go out as they come, the summary at
/// [`McapFile::finish`].
pub(crate) struct McapFile<W: Write> {
    out: W,
    /// Bytes written so far: the next record's offset.
    pos: u64,
    /// Schema and channel records, repeated in the summary.
    schemas: Vec<u8>,
    channels: Vec<u8>,
    chunks: Vec<ChunkPlace>,
    attachments: Vec<AttachmentAt>,
    /// (offset, length, name) of each metadata record.
    metadata: Vec<(u64, u64, String)>,
    counts: Counts,
    buf: Vec<u8>,
}

impl<W: Write> McapFile<W> {
    /// Writes the magic and the header (`library`, no profile).
    pub(crate) fn new(out: W, library: &str) -> io::Result<Self> {
        let mut f = Self {
            out,
            pos: 0,
            schemas: Vec::new(),
            channels: Vec::new(),
            chunks: Vec::new(),
            attachments: Vec::new(),
            metadata: Vec::new(),
            counts: Counts::default(),
            buf: MAGIC.to_vec(),
        };
        let mut b = Vec::new();
        put_str(&mut b, "");
        put_str(&mut b, library);
        put(&mut f.buf, op::HEADER, &b);
        f.emit()?;
        Ok(f)
    }

    /// Writes `buf` out.
    fn emit(&mut self) -> io::Result<()> {
        self.out.write_all(&self.buf)?;
        self.pos += self.buf.len() as u64;
        self.buf.clear();
        Ok(())
    }

    /// A schema (ids from 1: 0 is "no schema").
    pub(crate) fn schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        self.counts.schemas += 1;
        let id = self.counts.schemas;
        put_schema(&mut self.buf, id, name, encoding, data);
        self.schemas.extend_from_slice(&self.buf);
        self.emit()?;
        Ok(id)
    }

    /// A channel with id `id`.
    pub(crate) fn channel(
        &mut self,
        id: u16,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
    ) -> io::Result<()> {
        self.counts.channels += 1;
        put_channel(
            &mut self.buf,
            id,
            schema_id,
            topic,
            message_encoding,
            &BTreeMap::new(),
        );
        self.channels.extend_from_slice(&self.buf);
        self.emit()
    }

    /// An attachment (its CRC computed).
    pub(crate) fn attachment(
        &mut self,
        name: &str,
        media_type: &str,
        data: &[u8],
    ) -> io::Result<()> {
        let mut b = Vec::with_capacity(data.len() + 64);
        b.extend_from_slice(&0u64.to_le_bytes());
        b.extend_from_slice(&0u64.to_le_bytes());
        put_str(&mut b, name);
        put_str(&mut b, media_type);
        b.extend_from_slice(&(data.len() as u64).to_le_bytes());
        b.extend_from_slice(data);
        let crc = crc32fast::hash(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        put(&mut self.buf, op::ATTACHMENT, &b);
        self.attachments.push(AttachmentAt {
            offset: self.pos,
            length: self.buf.len() as u64,
            data_size: data.len() as u64,
            name: name.to_string(),
            media_type: media_type.to_string(),
        });
        self.counts.attachments += 1;
        self.emit()
    }

    /// A metadata record.
    pub(crate) fn metadata(&mut self, name: &str, m: &BTreeMap<String, String>) -> io::Result<()> {
        put_metadata(&mut self.buf, name, m);
        self.metadata
            .push((self.pos, self.buf.len() as u64, name.to_string()));
        self.counts.metadata += 1;
        self.emit()
    }

    /// A closed chunk and its message indexes.
    pub(crate) fn chunk(&mut self, c: &Chunk) -> io::Result<()> {
        let mut place = c.place.clone();
        place.offset = self.pos;
        for at in place.indexes.values_mut() {
            *at += self.pos;
        }
        self.out.write_all(&c.bytes)?;
        self.pos += c.bytes.len() as u64;
        self.counts.chunk(&place);
        self.chunks.push(place);
        Ok(())
    }

    /// Flushes what was written to the writer below.
    pub(crate) fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// The data end, the summary, its offsets and the footer; gives the writer back.
    pub(crate) fn finish(mut self) -> io::Result<W> {
        // No data section CRC (0: not checked).
        put(&mut self.buf, op::DATA_END, &0u32.to_le_bytes());
        let summary_start = self.pos + self.buf.len() as u64;
        let mut chunk_indexes = Vec::new();
        for c in &self.chunks {
            put_chunk_index(&mut chunk_indexes, c);
        }
        let mut attachment_indexes = Vec::new();
        for a in &self.attachments {
            let mut r = Vec::new();
            for v in [a.offset, a.length, 0, 0, a.data_size] {
                r.extend_from_slice(&v.to_le_bytes());
            }
            put_str(&mut r, &a.name);
            put_str(&mut r, &a.media_type);
            put(&mut attachment_indexes, op::ATTACHMENT_INDEX, &r);
        }
        let mut metadata_indexes = Vec::new();
        for (offset, length, name) in &self.metadata {
            let mut r = Vec::new();
            r.extend_from_slice(&offset.to_le_bytes());
            r.extend_from_slice(&length.to_le_bytes());
            put_str(&mut r, name);
            put(&mut metadata_indexes, op::METADATA_INDEX, &r);
        }
        let mut statistics = Vec::new();
        put_statistics(&mut statistics, &self.counts);
        // The summary's groups, each named by a summary offset record.
        let mut summary = Vec::new();
        let mut groups = Vec::new();
        for (opcode, group) in [
            (op::SCHEMA, &self.schemas),
            (op::CHANNEL, &self.channels),
            (op::CHUNK_INDEX, &chunk_indexes),
            (op::ATTACHMENT_INDEX, &attachment_indexes),
            (op::METADATA_INDEX, &metadata_indexes),
            (op::STATISTICS, &statistics),
        ] {
            if !group.is_empty() {
                groups.push((opcode, summary.len() as u64, group.len() as u64));
                summary.extend_from_slice(group);
            }
        }
        let summary_offset_start = summary_start + summary.len() as u64;
        for (opcode, start, length) in groups {
            let mut r = vec![opcode];
            r.extend_from_slice(&(summary_start + start).to_le_bytes());
            r.extend_from_slice(&length.to_le_bytes());
            put(&mut summary, op::SUMMARY_OFFSET, &r);
        }
        self.buf.extend_from_slice(&summary);
        put_footer(&mut self.buf, summary_start, summary_offset_start);
        self.emit()?;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mcap::records::Record;

    /// A file of two channels, an attachment, a metadata record and three chunks
    /// (the last with one channel only), as [`McapFile`] writes it.
    fn file() -> Vec<u8> {
        let mut f = McapFile::new(Vec::new(), "test").unwrap();
        let s = f.schema("s", "jsonschema", b"{}").unwrap();
        f.channel(0, s, "/a", "json").unwrap();
        f.channel(1, s, "/b", "json").unwrap();
        f.attachment("c.toml", "application/toml", b"x = 1\n")
            .unwrap();
        f.metadata("m", &BTreeMap::from([("k".into(), "v".into())]))
            .unwrap();
        let mut b = ChunkBuilder::new().unwrap();
        for chunk in 0..3u64 {
            for n in 0..100u64 {
                let t = chunk * 1000 + n * 10;
                b.message(0, n as u32, t, t + 1, format!("{{\"n\":{n}}}").as_bytes());
                if chunk < 2 {
                    b.message(1, n as u32, t + 5, t + 6, b"[]");
                }
            }
            f.chunk(&b.close().unwrap()).unwrap();
        }
        f.metadata("end", &BTreeMap::new()).unwrap();
        f.finish().unwrap()
    }

    #[test]
    fn a_finished_file_reads_linearly_and_by_its_indexes() {
        let bytes = file();
        // Strict linear reading (magic at both ends, every record, chunk CRCs).
        let mut opcodes = Vec::new();
        for r in mcap::read::LinearReader::new(&bytes).unwrap() {
            opcodes.push(match r.unwrap() {
                Record::Chunk { .. } => op::CHUNK,
                Record::MessageIndex(_) => op::MESSAGE_INDEX,
                Record::DataEnd(_) => op::DATA_END,
                Record::SummaryOffset(_) => op::SUMMARY_OFFSET,
                Record::Footer(_) => op::FOOTER,
                _ => 0,
            });
        }
        let count = |o: u8| opcodes.iter().filter(|&&x| x == o).count();
        assert_eq!(count(op::CHUNK), 3);
        assert_eq!(count(op::MESSAGE_INDEX), 5);
        assert_eq!(count(op::DATA_END), 1);
        assert_eq!(count(op::SUMMARY_OFFSET), 6);
        assert_eq!(opcodes.last(), Some(&op::FOOTER));
        let streamed: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                (
                    m.channel.id,
                    m.sequence,
                    m.log_time,
                    m.publish_time,
                    m.data.to_vec(),
                )
            })
            .collect();
        assert_eq!(streamed.len(), 500);
        assert_eq!(
            streamed[2],
            (0, 1, 10, 11, b"{\"n\":1}".to_vec()),
            "in the order written"
        );

        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let stats = summary.stats.as_ref().unwrap();
        assert_eq!(
            (
                stats.message_count,
                stats.schema_count,
                stats.channel_count,
                stats.attachment_count,
                stats.metadata_count,
                stats.chunk_count
            ),
            (500, 1, 2, 1, 2, 3)
        );
        assert_eq!(
            (stats.message_start_time, stats.message_end_time),
            (0, 2990)
        );
        assert_eq!(
            stats.channel_message_counts,
            BTreeMap::from([(0, 300), (1, 200)])
        );
        assert_eq!(summary.channels.len(), 2);
        assert_eq!(summary.chunk_indexes.len(), 3);
        // Every message index entry leads to its message.
        let mut by_index = 0;
        for ci in &summary.chunk_indexes {
            let in_chunk: Vec<_> = summary.stream_chunk(&bytes, ci).unwrap().collect();
            for (channel, entries) in summary.read_message_indexes(&bytes, ci).unwrap() {
                for e in entries {
                    let m = summary.seek_message(&bytes, ci, &e).unwrap();
                    assert_eq!((m.channel.id, m.log_time), (channel.id, e.log_time));
                    by_index += 1;
                }
            }
            assert!(in_chunk.iter().all(Result::is_ok));
            assert!(ci.message_start_time <= ci.message_end_time);
        }
        assert_eq!(by_index, 500);
        let a = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
        assert_eq!((a.name.as_str(), &a.data[..]), ("c.toml", &b"x = 1\n"[..]));
        let names: Vec<String> = summary
            .metadata_indexes
            .iter()
            .map(|i| mcap::read::metadata(&bytes, i).unwrap().name)
            .collect();
        assert_eq!(names, ["m", "end"]);
    }

    #[test]
    fn a_chunk_is_compressed_with_the_crc_of_its_records() {
        let mut b = ChunkBuilder::new().unwrap();
        assert!(b.is_empty());
        for n in 0..1000u32 {
            b.message(3, n, u64::from(n), 0, br#"{"q":[0.1,0.2,0.3]}"#);
        }
        let framed = b.len();
        let c = b.close().unwrap();
        assert!(b.is_empty(), "the builder starts over");
        assert_eq!(c.messages(), 1000);
        assert_eq!(c.place.uncompressed_size, framed as u64);
        assert!(c.place.compressed_size * 10 < c.place.uncompressed_size);
        let Ok(Record::Chunk { header, data }) =
            mcap::parse_record(op::CHUNK, &c.bytes[9..c.place.length as usize])
        else {
            panic!("not a chunk record");
        };
        assert_eq!(header.compression, "zstd");
        let records = zstd::bulk::decompress(&data, framed).unwrap();
        assert_eq!(header.uncompressed_crc, crc32fast::hash(&records));
        assert_eq!(c.place.indexes, BTreeMap::from([(3, c.place.length)]));
    }
}
