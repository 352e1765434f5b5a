//! Reading MCAP files of a bag, tolerant of truncation and of damage in the middle.
//!
//! [`scan_file`] walks the records of one file from the start and hands every message to a callback,
//! chunk by chunk. A record that is damaged (a chunk whose CRC or decompression fails, a record that
//! does not parse) costs that record only: when its length can be trusted (a chunk's record length and
//! its own compressed size agree) the walk goes on after it, otherwise the reader resynchronises on the
//! next record boundary it can prove (a chunk that decompresses and passes its CRC, or the data-end
//! record where the footer says it is). What is left at the end of a file that has no footer (a
//! recorder killed with SIGKILL leaves a half-written chunk and no summary) is the truncated tail. The
//! [`ScanReport`] says what was kept, each damaged region and what was lost.
//!
//! Every length in the file is untrusted: records are parsed by [`crate::mcap_parse`] (each length
//! checked against the bytes present before anything is read or allocated), and a chunk is decompressed
//! only up to [`MAX_CHUNK_UNCOMPRESSED_BYTES`]; a chunk announcing more makes the reader refuse the
//! file with a [`Refused`] error (the CLI's exit code 2).
//!
//! Complete files are read the same way; [`summarize_file`] uses their summary section instead (no
//! decompression) when the data section's CRC proves the data intact.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use mcap::records::op;

use crate::mcap_parse::{self as parse, Framing, RawRecord, RECORD_PREFIX_LEN};
use crate::qos::{self, QosProfile};
use crate::writer::{CHANNEL_KEY_QOS, CHANNEL_KEY_TYPE_HASH};

const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Footer record: opcode, length, summary start, summary offset start, summary CRC.
const FOOTER_RECORD_LEN: usize = RECORD_PREFIX_LEN + 20;
/// Data-end record: opcode, length, data section CRC.
const DATA_END_RECORD_LEN: usize = RECORD_PREFIX_LEN + 4;

/// The largest uncompressed chunk this reader accepts, in bytes (1 GiB).
///
/// A chunk's `uncompressed_size` comes from the file and decides how much memory decompressing it takes,
/// so it must be bounded. Writers close a chunk at a target size (rosbag2 and this crate: 768 KiB by
/// default) and a chunk outgrows that only by its last message, so real chunks are the size of the
/// largest message plus the target: far below 1 GiB for any ROS 2 message a DDS transport carries
/// (a 640×480 rgb8 image is 0.9 MB, a 4K one 25 MB). `record --chunk-size` is capped at the same value,
/// so every bag this crate writes is readable. A chunk that announces more is not one a recorder wrote:
/// the file is refused ([`Refused`]) rather than partly believed.
pub const MAX_CHUNK_UNCOMPRESSED_BYTES: u64 = 1 << 30;

/// At most this much is reserved before decompressing a chunk (16 MiB); beyond it the buffer grows
/// with the bytes that really come out, never past the announced (and bounded) size. So a small chunk
/// that lies about its size costs what it really holds, not what it claims.
pub const CHUNK_PREALLOC_MAX_BYTES: usize = 16 << 20;

/// Largest zstd window accepted (2^27 = 128 MiB, zstd's own default limit for decoding, stated here so
/// it cannot change unnoticed): bounds the decoder's own buffer, which the frame header sizes.
const ZSTD_WINDOW_LOG_MAX: u32 = 27;

/// The reader will not read a file because a size it announces is beyond a documented limit.
#[derive(Debug, thiserror::Error)]
#[error("refusing {}: {what}", path.display())]
pub struct Refused {
    pub path: PathBuf,
    pub what: String,
}

/// A channel of an MCAP file with what rosbag2 keeps about it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// Schema name, `pkg/msg/Name` in rosbag2 files (empty for a schemaless channel).
    pub type_name: String,
    pub schema_encoding: String,
    /// The schema data (shared by every channel of the schema, so channels cost no copy of it).
    pub definition: Arc<str>,
    pub message_encoding: String,
    pub offered_qos_profiles: Vec<QosProfile>,
    pub type_hash: String,
}

/// One message, borrowed from the file (or from its decompressed chunk).
#[derive(Debug, Clone, Copy)]
pub struct MessageRef<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    /// Serialized message, CDR with its encapsulation header.
    pub data: &'a [u8],
}

/// A damaged record (or an unreadable region) the scan stepped over.
#[derive(Debug, Clone, PartialEq)]
pub struct Damage {
    /// Byte where the damaged record or region starts.
    pub start: u64,
    /// Byte where the scan went on (the next record it could trust).
    pub resumed_at: u64,
    /// What was there: `chunk`, `message`, ..., or `region` when the record boundary itself was lost.
    pub record: &'static str,
    /// For a chunk: its number among the file's chunk records (1 = first), when the count is certain.
    pub chunk_number: Option<u64>,
    pub reason: String,
    /// For a chunk: the log-time range its header announces.
    pub log_times: Option<(u64, u64)>,
    /// Messages lost with it, from the message-index records that follow a damaged chunk.
    pub lost_messages: Option<u64>,
}

impl Damage {
    fn describe(&self, path: &Path) -> String {
        let what = match (self.record, self.chunk_number) {
            ("chunk", Some(n)) => format!("chunk {n}"),
            ("chunk", None) => "a chunk".to_string(),
            ("region", _) => "an unreadable region".to_string(),
            (r, _) => format!("a {r} record"),
        };
        let mut s = format!(
            "{}: {what} at bytes {}..{} is damaged ({})",
            path.display(),
            self.start,
            self.resumed_at,
            self.reason
        );
        if let Some((a, b)) = self.log_times {
            s.push_str(&format!(
                "; it held log times {}.{:09}..{}.{:09} s",
                a / 1_000_000_000,
                a % 1_000_000_000,
                b / 1_000_000_000,
                b % 1_000_000_000
            ));
        }
        match self.lost_messages {
            Some(0) if self.record == "chunk" => {
                s.push_str("; the chunk itself is intact and its messages were kept")
            }
            Some(n) => s.push_str(&format!("; its {n} message(s) are lost")),
            None if self.record == "chunk" || self.record == "region" => {
                s.push_str("; the messages in it are lost")
            }
            None => {}
        }
        s.push_str(&format!(
            "; the scan went on at byte {} with the next intact record",
            self.resumed_at
        ));
        s
    }
}

/// What a scan found and, for a damaged file, what it had to give up.
#[derive(Debug, Clone, Default)]
pub struct ScanReport {
    pub path: PathBuf,
    pub file_len: u64,
    /// Footer and closing magic present: the file was closed properly.
    pub complete: bool,
    /// Offset just after the last record that was read whole (everything up to here was used).
    pub valid_until: u64,
    /// Chunks read whole (damaged ones are in `damaged`).
    pub chunks: u64,
    pub messages: u64,
    pub counts: BTreeMap<u16, u64>,
    pub channels: BTreeMap<u16, ChannelInfo>,
    pub first_log_time_ns: Option<u64>,
    pub last_log_time_ns: Option<u64>,
    /// Why the scan stopped before the footer, for a truncated file.
    pub problem: Option<String>,
    /// Damaged records or regions stepped over, in file order.
    pub damaged: Vec<Damage>,
    /// Messages on a channel whose declaration was lost (in a damaged chunk): not delivered, not counted.
    pub orphaned_messages: u64,
    /// Records of opcodes the data section does not hold (reserved, extensions, summary-only), skipped.
    pub skipped_records: u64,
    /// How many messages the file's summary section counts, when it has a readable one.
    pub summary_messages: Option<u64>,
    /// Figures taken from the summary section (the data section's CRC proved it intact), not a scan.
    pub from_summary: bool,
    /// The bag-metadata YAML the writer stored in the file, if any.
    pub stored_metadata: Option<String>,
}

impl ScanReport {
    pub fn lost_bytes(&self) -> u64 {
        if self.complete {
            0
        } else {
            self.file_len.saturating_sub(self.valid_until)
        }
    }

    /// Whether anything of the file was lost: truncated, or damaged records stepped over.
    pub fn is_damaged(&self) -> bool {
        !self.complete || !self.damaged.is_empty() || self.orphaned_messages > 0
    }

    /// One line saying what was lost, for a file that was not closed properly.
    pub fn loss_summary(&self) -> Option<String> {
        if self.complete {
            return None;
        }
        Some(format!(
            "{} is truncated ({}): kept {} complete chunk(s) with {} message(s) up to byte {}; lost the last {} byte(s) \
             (at most one chunk of messages and the summary section)",
            self.path.display(),
            self.problem.as_deref().unwrap_or("no footer"),
            self.chunks,
            self.messages,
            self.valid_until,
            self.lost_bytes(),
        ))
    }

    /// One line per damaged record or region, then one with what the file kept; empty when none.
    pub fn damage_lines(&self) -> Vec<String> {
        let mut lines: Vec<String> = self
            .damaged
            .iter()
            .map(|d| d.describe(&self.path))
            .collect();
        if self.orphaned_messages > 0 {
            lines.push(format!(
                "{}: {} message(s) are on channels whose declaration was in a damaged record; they are left out",
                self.path.display(),
                self.orphaned_messages
            ));
        }
        if !lines.is_empty() {
            let damaged_chunks = self.damaged.iter().filter(|d| d.record == "chunk").count();
            let of = self
                .summary_messages
                .map(|n| format!(" of the {n} its summary counts"))
                .unwrap_or_default();
            lines.push(format!(
                "{}: kept {} intact chunk(s) with {} message(s){of}; {} damaged chunk(s), {} damaged record(s) or region(s) in all",
                self.path.display(),
                self.chunks,
                self.messages,
                damaged_chunks,
                self.damaged.len()
            ));
        }
        lines
    }

    fn note_message(&mut self, m: &MessageRef) {
        self.messages += 1;
        *self.counts.entry(m.channel_id).or_insert(0) += 1;
        self.first_log_time_ns = Some(
            self.first_log_time_ns
                .map_or(m.log_time_ns, |t| t.min(m.log_time_ns)),
        );
        self.last_log_time_ns = Some(
            self.last_log_time_ns
                .map_or(m.log_time_ns, |t| t.max(m.log_time_ns)),
        );
    }
}

/// Whether the callback wants more messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

/// A read-only map of an MCAP file.
pub fn map_file(path: &Path) -> Result<memmap2::Mmap> {
    let f = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    // SAFETY: the map is read-only and bag files are not modified while they are read; a file that is
    // truncated under us would fault, which reading a bag that is still being recorded cannot cause
    // (the recorder only appends).
    unsafe { memmap2::Mmap::map(&f) }.with_context(|| format!("mapping {}", path.display()))
}

#[derive(Debug, Clone, Default)]
struct SchemaInfo {
    name: String,
    encoding: String,
    definition: Arc<str>,
}

fn schema_info(s: &parse::Schema) -> SchemaInfo {
    SchemaInfo {
        name: s.name.to_string(),
        encoding: s.encoding.to_string(),
        definition: Arc::from(String::from_utf8_lossy(s.data)),
    }
}

fn channel_info(ch: &parse::Channel, schemas: &BTreeMap<u16, SchemaInfo>) -> ChannelInfo {
    let schema = schemas.get(&ch.schema_id).cloned().unwrap_or_default();
    let offered_qos_profiles = ch
        .metadata
        .get(CHANNEL_KEY_QOS)
        .map(|s| {
            qos::profiles_from_yaml_string(s).unwrap_or_else(|e| {
                log::warn!(
                    "channel {}: unreadable offered_qos_profiles ({e}); using defaults on replay",
                    ch.topic
                );
                Vec::new()
            })
        })
        .unwrap_or_default();
    ChannelInfo {
        id: ch.id,
        topic: ch.topic.to_string(),
        type_name: schema.name,
        schema_encoding: schema.encoding,
        definition: schema.definition,
        message_encoding: ch.message_encoding.to_string(),
        offered_qos_profiles,
        type_hash: ch
            .metadata
            .get(CHANNEL_KEY_TYPE_HASH)
            .cloned()
            .unwrap_or_default(),
    }
}

/// Why a chunk could not be used.
enum ChunkProblem {
    /// Its announced size is beyond [`MAX_CHUNK_UNCOMPRESSED_BYTES`].
    TooLarge(String),
    Damaged(String),
}

/// Reads a decompressor to exactly `size` bytes; the buffer never grows past what really came out, and
/// never past `size` (which the caller has bounded).
fn read_announced(mut r: impl Read, size: usize, what: &str) -> Result<Vec<u8>, String> {
    let mut out: Vec<u8> = Vec::with_capacity(size.min(CHUNK_PREALLOC_MAX_BYTES));
    let mut filled = 0usize;
    loop {
        if filled == out.len() {
            if filled == size {
                break;
            }
            let target = out.capacity().max(64 << 10).min(size);
            let target = if target <= filled {
                filled.saturating_mul(2).min(size)
            } else {
                target
            };
            out.reserve_exact(target - out.len());
            out.resize(target, 0);
        }
        match r.read(&mut out[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(format!("{what}: {e}")),
        }
    }
    if filled < size {
        return Err(format!(
            "the chunk decompresses to {filled} bytes, its header says {size}"
        ));
    }
    let mut probe = [0u8; 1];
    loop {
        match r.read(&mut probe) {
            Ok(0) => break,
            Ok(_) => {
                return Err(format!(
                    "the chunk decompresses to more than the {size} bytes its header says"
                ))
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(format!("{what}: {e}")),
        }
    }
    out.truncate(filled);
    Ok(out)
}

/// The records of a chunk, decompressed and checked against its size and CRC.
fn open_chunk<'a>(c: &parse::Chunk<'a>) -> Result<Cow<'a, [u8]>, ChunkProblem> {
    if c.uncompressed_size > MAX_CHUNK_UNCOMPRESSED_BYTES {
        return Err(ChunkProblem::TooLarge(format!(
            "announces {} uncompressed bytes ({:?} compression, {} bytes stored), more than the reader's \
             limit of {MAX_CHUNK_UNCOMPRESSED_BYTES} bytes (MAX_CHUNK_UNCOMPRESSED_BYTES)",
            c.uncompressed_size,
            c.compression,
            c.records.len()
        )));
    }
    let size = c.uncompressed_size as usize;
    let data: Cow<'a, [u8]> = match c.compression {
        "" => {
            if c.records.len() != size {
                return Err(ChunkProblem::Damaged(format!(
                    "the uncompressed chunk holds {} bytes, its header says {size}",
                    c.records.len()
                )));
            }
            Cow::Borrowed(c.records)
        }
        "zstd" => {
            let mut d = zstd::stream::read::Decoder::with_buffer(c.records)
                .map_err(|e| ChunkProblem::Damaged(format!("zstd: {e}")))?;
            d.window_log_max(ZSTD_WINDOW_LOG_MAX)
                .map_err(|e| ChunkProblem::Damaged(format!("zstd: {e}")))?;
            Cow::Owned(read_announced(d, size, "zstd").map_err(ChunkProblem::Damaged)?)
        }
        "lz4" => {
            let d = lz4::Decoder::new(c.records)
                .map_err(|e| ChunkProblem::Damaged(format!("lz4: {e}")))?;
            Cow::Owned(read_announced(d, size, "lz4").map_err(ChunkProblem::Damaged)?)
        }
        other => {
            return Err(ChunkProblem::Damaged(format!(
                "unsupported chunk compression {other:?}"
            )))
        }
    };
    if c.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&data);
        if crc != c.uncompressed_crc {
            return Err(ChunkProblem::Damaged(format!(
                "chunk CRC is {crc:#010x}, its header says {:#010x}",
                c.uncompressed_crc
            )));
        }
    }
    Ok(data)
}

/// Positions of the records of a decompressed chunk, every one parsed (so a damaged chunk is found
/// before any of it is used): (opcode, start, end) of schemas and channels, (log time, start, end) of
/// messages.
type ChunkRecords = (Vec<(u8, usize, usize)>, Vec<(u64, usize, usize)>);

fn index_chunk(data: &[u8]) -> Result<ChunkRecords, String> {
    let mut plain = Vec::new();
    let mut messages = Vec::new();
    let mut pos = 0usize;
    while pos < data.len() {
        let rec = parse::record_at(data, pos, data.len()).map_err(|f| match f {
            Framing::HeaderCut => format!("a record header is cut at chunk byte {pos}"),
            Framing::Overrun { .. } => format!("the record at chunk byte {pos} overruns its chunk"),
        })?;
        let start = pos + RECORD_PREFIX_LEN;
        match rec.opcode {
            op::MESSAGE => {
                let m = parse::message(rec.body).map_err(|e| e.0)?;
                messages.push((m.log_time, start, rec.end));
            }
            op::SCHEMA => {
                parse::schema(rec.body).map_err(|e| e.0)?;
                plain.push((rec.opcode, start, rec.end));
            }
            op::CHANNEL => {
                parse::channel(rec.body).map_err(|e| e.0)?;
                plain.push((rec.opcode, start, rec.end));
            }
            _ => {}
        }
        pos = rec.end;
    }
    Ok((plain, messages))
}

/// Schemas, channels and statistics of a file's summary section.
#[derive(Default)]
struct FileSummary {
    schemas: BTreeMap<u16, SchemaInfo>,
    channels: BTreeMap<u16, ChannelInfo>,
    stats: Option<parse::Statistics>,
    chunk_indexes: u64,
    /// Position of the data-end record and the data-section CRC it holds.
    data_end: Option<(usize, u32)>,
}

/// The footer: position of its record, and its fields, when the file ends with footer and magic.
fn find_footer(buf: &[u8]) -> Option<(usize, parse::Footer)> {
    if buf.len() < MCAP_MAGIC.len() * 2 + FOOTER_RECORD_LEN || !buf.ends_with(MCAP_MAGIC) {
        return None;
    }
    let pos = buf.len() - MCAP_MAGIC.len() - FOOTER_RECORD_LEN;
    let rec = parse::record_at(buf, pos, buf.len() - MCAP_MAGIC.len()).ok()?;
    if rec.opcode != op::FOOTER || rec.end != buf.len() - MCAP_MAGIC.len() {
        return None;
    }
    Some((pos, parse::footer(rec.body).ok()?))
}

/// Where the data-end record must start, going by the footer.
fn data_end_target(footer: Option<&(usize, parse::Footer)>) -> Option<usize> {
    let (pos, f) = footer?;
    let end_of_data = if f.summary_start != 0 {
        usize::try_from(f.summary_start).ok()?
    } else {
        *pos
    };
    end_of_data.checked_sub(DATA_END_RECORD_LEN)
}

/// The summary section, if the footer points at one that is whole (and passes its CRC when it has one).
fn read_summary(buf: &[u8], footer: &(usize, parse::Footer)) -> Option<FileSummary> {
    let (footer_pos, f) = footer;
    let start = usize::try_from(f.summary_start).ok()?;
    if start == 0 || start < MCAP_MAGIC.len() + DATA_END_RECORD_LEN || start > *footer_pos {
        return None;
    }
    if f.summary_crc != 0 {
        let covered = &buf[start..footer_pos + RECORD_PREFIX_LEN + 16];
        if crc32fast::hash(covered) != f.summary_crc {
            return None;
        }
    }
    let mut s = FileSummary::default();
    let de_pos = start - DATA_END_RECORD_LEN;
    if let Ok(rec) = parse::record_at(buf, de_pos, start) {
        if rec.opcode == op::DATA_END && rec.end == start {
            s.data_end = Some((de_pos, parse::data_end(rec.body).ok()?));
        }
    }
    let mut pos = start;
    while pos < *footer_pos {
        let rec = parse::record_at(buf, pos, *footer_pos).ok()?;
        match rec.opcode {
            op::SCHEMA => {
                let sc = parse::schema(rec.body).ok()?;
                s.schemas.insert(sc.id, schema_info(&sc));
            }
            op::CHANNEL => {
                let ch = parse::channel(rec.body).ok()?;
                let info = channel_info(&ch, &s.schemas);
                s.channels.insert(ch.id, info);
            }
            op::STATISTICS => s.stats = Some(parse::statistics(rec.body).ok()?),
            op::CHUNK_INDEX => s.chunk_indexes += 1,
            _ => {}
        }
        pos = rec.end;
    }
    Some(s)
}

/// Whether the chunk at `pos` is one the reader can prove is a record boundary: its record length and
/// its compressed size agree, it decompresses to its announced (bounded) size, passes its CRC and every
/// record in it parses.
fn is_intact_chunk(buf: &[u8], pos: usize, limit: usize) -> bool {
    let Ok(rec) = parse::record_at(buf, pos, limit) else {
        return false;
    };
    let Ok(c) = parse::chunk(rec.body) else {
        return false;
    };
    if !c.exact {
        return false;
    }
    match open_chunk(&c) {
        Ok(data) => index_chunk(&data).is_ok(),
        Err(_) => false,
    }
}

/// The first position in `from..limit` where an intact record provably starts, scanning byte by byte:
/// an intact chunk, or the data-end record where the footer says it is.
fn resync(buf: &[u8], from: usize, limit: usize, data_end_at: Option<usize>) -> Option<usize> {
    (from..limit).find(|&q| match buf[q] {
        op::CHUNK => is_intact_chunk(buf, q, limit),
        op::DATA_END => data_end_at == Some(q),
        _ => false,
    })
}

/// Whether a record of a known kind, that fits in the data, starts at `pos`: used to decide if the length
/// of a record that did not parse is right (its inner fields were damaged, not its framing).
fn frames_record(buf: &[u8], pos: usize, limit: usize) -> bool {
    match parse::record_at(buf, pos, limit) {
        Ok(rec) if rec.opcode == op::CHUNK => parse::chunk(rec.body).is_ok_and(|c| c.exact),
        Ok(rec) => (op::HEADER..=op::DATA_END).contains(&rec.opcode),
        Err(_) => false,
    }
}

/// Whether a record that parses starts at `pos` (used to decide which of a chunk's two lengths is right).
fn plausible_record(buf: &[u8], pos: usize, limit: usize) -> bool {
    let Ok(rec) = parse::record_at(buf, pos, limit) else {
        return false;
    };
    match rec.opcode {
        op::CHUNK => parse::chunk(rec.body).is_ok_and(|c| c.exact),
        op::MESSAGE => parse::message(rec.body).is_ok(),
        op::SCHEMA => parse::schema(rec.body).is_ok(),
        op::CHANNEL => parse::channel(rec.body).is_ok(),
        op::MESSAGE_INDEX => parse::message_index(rec.body).is_ok(),
        op::METADATA => parse::metadata(rec.body).is_ok(),
        op::ATTACHMENT => parse::attachment(rec.body).is_ok(),
        op::DATA_END => rec.body.len() == 4,
        _ => false,
    }
}

/// What one top-level record did to the walk.
enum Step {
    Next,
    DataEnd,
    /// An intact chunk whose record length disagrees with its own size: kept, and the walk goes on
    /// where the chunk's own size says it ends.
    Reframed {
        end: usize,
        reason: String,
    },
    Damaged {
        record: &'static str,
        reason: String,
        /// The record's end when its length can be trusted.
        trusted_end: Option<usize>,
        log_times: Option<(u64, u64)>,
    },
}

struct Scanner<'p, F> {
    path: &'p Path,
    schemas: BTreeMap<u16, SchemaInfo>,
    /// Channels of the summary section, for messages whose declaring chunk was damaged.
    summary_channels: BTreeMap<u16, ChannelInfo>,
    report: ScanReport,
    visit: F,
    stopped: bool,
    /// Chunk records met so far (intact or not), and whether that count is exact (no region skipped).
    chunk_records: u64,
    count_certain: bool,
    /// The damaged chunk just before: the message indexes that follow it say what it held.
    after_damaged_chunk: Option<usize>,
}

impl<'p, F: FnMut(&BTreeMap<u16, ChannelInfo>, MessageRef) -> Result<Flow>> Scanner<'p, F> {
    /// Schemas, channels (and, at top level, the rosbag2 metadata record) of a parsed record body.
    fn plain_record(&mut self, opcode: u8, body: &[u8]) -> Result<(), parse::ParseError> {
        match opcode {
            op::SCHEMA => {
                let s = parse::schema(body)?;
                self.schemas.insert(s.id, schema_info(&s));
            }
            op::CHANNEL => {
                let ch = parse::channel(body)?;
                if !self.report.channels.contains_key(&ch.id) {
                    let info = channel_info(&ch, &self.schemas);
                    self.report.channels.insert(ch.id, info);
                }
            }
            op::METADATA => {
                let m = parse::metadata(body)?;
                if m.name == crate::writer::MCAP_METADATA_NAME {
                    self.report.stored_metadata =
                        m.metadata.get(crate::writer::MCAP_METADATA_KEY).cloned();
                }
            }
            _ => {}
        }
        Ok(())
    }

    fn message(&mut self, m: parse::Message) -> Result<()> {
        if self.stopped {
            return Ok(());
        }
        if !self.report.channels.contains_key(&m.channel_id) {
            match self.summary_channels.get(&m.channel_id) {
                Some(ch) => {
                    self.report.channels.insert(m.channel_id, ch.clone());
                }
                None => {
                    self.report.orphaned_messages += 1;
                    return Ok(());
                }
            }
        }
        let m = MessageRef {
            channel_id: m.channel_id,
            sequence: m.sequence,
            log_time_ns: m.log_time,
            publish_time_ns: m.publish_time,
            data: m.data,
        };
        self.report.note_message(&m);
        match (self.visit)(&self.report.channels, m) {
            Ok(Flow::Stop) => self.stopped = true,
            Ok(Flow::Continue) => {}
            Err(e) => return Err(anyhow::Error::new(CallbackError(format!("{e:#}")))),
        }
        Ok(())
    }

    /// Reads a whole chunk; messages go to the callback in log-time order (stable), as players need.
    /// Nothing of a damaged chunk is used.
    fn chunk(&mut self, c: &parse::Chunk, at: usize) -> Result<Result<(), String>> {
        let data = match open_chunk(c) {
            Ok(d) => d,
            Err(ChunkProblem::TooLarge(what)) => {
                return Err(Refused {
                    path: self.path.to_path_buf(),
                    what: format!("the chunk record at byte {at} {what}"),
                }
                .into())
            }
            Err(ChunkProblem::Damaged(reason)) => return Ok(Err(reason)),
        };
        let (plain, mut messages) = match index_chunk(&data) {
            Ok(r) => r,
            Err(reason) => return Ok(Err(reason)),
        };
        for (opcode, s, e) in plain {
            if let Err(e) = self.plain_record(opcode, &data[s..e]) {
                return Ok(Err(e.0));
            }
        }
        messages.sort_by_key(|(t, _, _)| *t);
        for (_, s, e) in messages {
            let m = parse::message(&data[s..e]).expect("parsed by index_chunk");
            self.message(m)?;
        }
        self.report.chunks += 1;
        Ok(Ok(()))
    }

    /// A chunk at `at` framed by its own size fields (`c` parsed from everything up to `limit`), whose
    /// record length (`record_end`, None when it runs past the data) says otherwise. One of the two
    /// lengths is wrong: the one followed by a record that parses is believed.
    fn misframed_chunk(
        &mut self,
        buf: &[u8],
        c: &parse::Chunk,
        at: usize,
        record_end: Option<usize>,
        limit: usize,
    ) -> Result<Step> {
        let own_end = at + RECORD_PREFIX_LEN + c.body_len;
        let log_times = Some((c.message_start_time, c.message_end_time));
        let says = match record_end {
            Some(e) => format!("{} bytes", e - at - RECORD_PREFIX_LEN),
            None => "more bytes than the file holds".to_string(),
        };
        if own_end == limit || plausible_record(buf, own_end, limit) {
            return Ok(match self.chunk(c, at)? {
                Ok(()) => Step::Reframed {
                    end: own_end,
                    reason: format!(
                        "its record length says {says}, its own size fields {}",
                        c.body_len
                    ),
                },
                Err(reason) => Step::Damaged {
                    record: "chunk",
                    reason,
                    trusted_end: Some(own_end),
                    log_times,
                },
            });
        }
        let trusted_end = record_end.filter(|&e| e == limit || plausible_record(buf, e, limit));
        Ok(Step::Damaged {
            record: "chunk",
            reason: format!(
                "its record length says {says}, its own size fields {}, and neither is followed by a record",
                c.body_len
            ),
            trusted_end,
            log_times,
        })
    }

    fn record(&mut self, buf: &[u8], rec: RawRecord, at: usize, limit: usize) -> Result<Step> {
        let after_damaged_chunk = self.after_damaged_chunk.take();
        let trust_end = |buf: &[u8]| {
            (rec.end == limit || frames_record(buf, rec.end, limit)).then_some(rec.end)
        };
        let damaged = |record: &'static str, reason: String| Step::Damaged {
            record,
            reason,
            trusted_end: trust_end(buf),
            log_times: None,
        };
        Ok(match rec.opcode {
            op::HEADER => Step::Next,
            op::CHUNK => {
                self.chunk_records += 1;
                // The chunk's own size fields, read independently of the record length.
                let c = match parse::chunk(&buf[at + RECORD_PREFIX_LEN..limit]) {
                    Ok(c) => c,
                    Err(e) => {
                        return Ok(Step::Damaged {
                            record: "chunk",
                            reason: e.0,
                            trusted_end: None,
                            log_times: None,
                        })
                    }
                };
                if at + RECORD_PREFIX_LEN + c.body_len != rec.end {
                    return self.misframed_chunk(buf, &c, at, Some(rec.end), limit);
                }
                match self.chunk(&c, at)? {
                    Ok(()) => Step::Next,
                    Err(reason) => Step::Damaged {
                        record: "chunk",
                        reason,
                        // Record length and chunk size agree: the next record starts there.
                        trusted_end: Some(rec.end),
                        log_times: Some((c.message_start_time, c.message_end_time)),
                    },
                }
            }
            op::MESSAGE => match parse::message(rec.body) {
                Ok(m) => {
                    self.message(m)?;
                    Step::Next
                }
                Err(e) => damaged("message", e.0),
            },
            op::SCHEMA | op::CHANNEL | op::METADATA => {
                match self.plain_record(rec.opcode, rec.body) {
                    Ok(()) => Step::Next,
                    Err(e) => damaged(record_name(rec.opcode), e.0),
                }
            }
            op::MESSAGE_INDEX => match parse::message_index(rec.body) {
                Ok(ix) => {
                    if let Some(i) = after_damaged_chunk {
                        let d = &mut self.report.damaged[i];
                        d.lost_messages = Some(d.lost_messages.unwrap_or(0) + ix.entries);
                        self.after_damaged_chunk = Some(i);
                    }
                    Step::Next
                }
                Err(e) => damaged("message index", e.0),
            },
            op::ATTACHMENT => match parse::attachment(rec.body) {
                Ok(()) => Step::Next,
                Err(e) => damaged("attachment", e.0),
            },
            op::DATA_END => Step::DataEnd,
            _ => {
                self.report.skipped_records += 1;
                Step::Next
            }
        })
    }
}

/// Reads one MCAP file from the start, calling `visit` for every message (chunk by chunk, each chunk in
/// log-time order). Damaged records are stepped over and listed in the report; the scan stops cleanly at
/// a truncated tail. Errors only when the file cannot be opened, is not MCAP at all, announces a size
/// beyond a documented limit ([`Refused`]), or the callback fails ([`CallbackError`]).
pub fn scan_file<F>(path: &Path, visit: F) -> Result<ScanReport>
where
    F: FnMut(&BTreeMap<u16, ChannelInfo>, MessageRef) -> Result<Flow>,
{
    let map = map_file(path)?;
    scan_bytes(path, &map, visit)
}

/// [`scan_file`] on bytes already in memory; `path` only names them in messages.
pub fn scan_bytes<F>(path: &Path, buf: &[u8], visit: F) -> Result<ScanReport>
where
    F: FnMut(&BTreeMap<u16, ChannelInfo>, MessageRef) -> Result<Flow>,
{
    if buf.len() < MCAP_MAGIC.len() || &buf[..MCAP_MAGIC.len()] != MCAP_MAGIC {
        bail!("{} is not an MCAP file (bad magic)", path.display());
    }
    let footer = find_footer(buf);
    let summary = footer.as_ref().and_then(|f| read_summary(buf, f));
    let data_end_at = data_end_target(footer.as_ref());
    // Records of the data section end where the footer starts (or at the end of a file without one).
    let limit = footer.as_ref().map_or(buf.len(), |(p, _)| *p);
    let mut s = Scanner {
        path,
        schemas: BTreeMap::new(),
        summary_channels: BTreeMap::new(),
        report: ScanReport {
            path: path.to_path_buf(),
            file_len: buf.len() as u64,
            ..Default::default()
        },
        visit,
        stopped: false,
        chunk_records: 0,
        count_certain: true,
        after_damaged_chunk: None,
    };
    if let Some(sum) = summary {
        s.summary_channels = sum.channels;
        s.report.summary_messages = sum.stats.map(|st| st.message_count);
    }
    let mut pos = MCAP_MAGIC.len();
    s.report.valid_until = pos as u64;
    loop {
        if s.stopped {
            break;
        }
        if pos >= limit {
            if footer.is_some() {
                s.report.complete = true;
            } else {
                s.report.problem = Some("the file ends without a footer".into());
            }
            break;
        }
        let step = match parse::record_at(buf, pos, limit) {
            Ok(rec) => s.record(buf, rec, pos, limit)?,
            Err(Framing::Overrun {
                opcode: op::CHUNK, ..
            }) if parse::chunk(&buf[pos + RECORD_PREFIX_LEN..limit]).is_ok() => {
                // The record length runs past the data but the chunk's own size fits: one is wrong.
                s.chunk_records += 1;
                let c = parse::chunk(&buf[pos + RECORD_PREFIX_LEN..limit]).expect("parsed above");
                s.misframed_chunk(buf, &c, pos, None, limit)?
            }
            Err(framing) => {
                let problem = match framing {
                    Framing::HeaderCut => format!("a record header is cut off at byte {pos}"),
                    Framing::Overrun {
                        opcode,
                        announced,
                        present,
                    } => format!(
                        "the {} record at byte {pos} is incomplete ({announced} bytes announced, {present} present)",
                        record_name(opcode),
                    ),
                };
                // A corrupt length in the middle, or the file's truncated tail: an intact record after
                // it (or the footer) tells which.
                match resync(buf, pos + 1, limit, data_end_at) {
                    Some(q) => {
                        s.count_certain = false;
                        s.report.damaged.push(Damage {
                            start: pos as u64,
                            resumed_at: q as u64,
                            record: "region",
                            chunk_number: None,
                            reason: problem,
                            log_times: None,
                            lost_messages: None,
                        });
                        pos = q;
                        continue;
                    }
                    None if footer.is_some() => {
                        s.report.damaged.push(Damage {
                            start: pos as u64,
                            resumed_at: limit as u64,
                            record: "region",
                            chunk_number: None,
                            reason: problem,
                            log_times: None,
                            lost_messages: None,
                        });
                        pos = limit;
                        continue;
                    }
                    None => {
                        s.report.problem = Some(problem);
                        break;
                    }
                }
            }
        };
        let rec_end = parse::record_at(buf, pos, limit).map(|r| r.end);
        match step {
            Step::Next => {
                pos = rec_end.expect("a record was read");
                s.report.valid_until = pos as u64;
            }
            Step::Reframed { end, reason } => {
                let chunk_number = s.count_certain.then_some(s.chunk_records);
                s.report.damaged.push(Damage {
                    start: pos as u64,
                    resumed_at: end as u64,
                    record: "chunk",
                    chunk_number,
                    reason,
                    log_times: None,
                    lost_messages: Some(0),
                });
                pos = end;
                s.report.valid_until = pos as u64;
            }
            Step::DataEnd => {
                s.report.valid_until = rec_end.expect("a record was read") as u64;
                if footer.is_some() {
                    s.report.valid_until = buf.len() as u64;
                    s.report.complete = true;
                } else {
                    s.report.problem =
                        Some("the summary section after the data ends without a footer".into());
                }
                break;
            }
            Step::Damaged {
                record,
                reason,
                trusted_end,
                log_times,
            } => {
                let resumed = trusted_end.or_else(|| resync(buf, pos + 1, limit, data_end_at));
                let resumed = match resumed {
                    Some(q) => q,
                    None if footer.is_some() => limit,
                    None => {
                        s.report.problem = Some(format!("at byte {pos}: {reason}"));
                        break;
                    }
                };
                let chunk_number =
                    (record == "chunk" && s.count_certain).then_some(s.chunk_records);
                if trusted_end.is_none() {
                    s.count_certain = false;
                }
                s.report.damaged.push(Damage {
                    start: pos as u64,
                    resumed_at: resumed as u64,
                    record,
                    chunk_number,
                    reason,
                    log_times,
                    lost_messages: None,
                });
                if record == "chunk" && trusted_end.is_some() {
                    s.after_damaged_chunk = Some(s.report.damaged.len() - 1);
                }
                pos = resumed;
            }
        }
    }
    if s.report.complete {
        s.report.valid_until = buf.len() as u64;
    }
    Ok(s.report)
}

/// Marks an error raised by a scan callback, so it is not mistaken for file damage.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CallbackError(pub String);

fn record_name(opcode: u8) -> &'static str {
    match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::METADATA => "metadata",
        op::DATA_END => "data end",
        op::STATISTICS => "statistics",
        _ => "unknown",
    }
}

/// Counts of a file: from its summary section when the data section's CRC proves the data intact (fast,
/// nothing decompressed), otherwise by a full scan (which finds truncation and damaged chunks).
pub fn summarize_file(path: &Path) -> Result<ScanReport> {
    let map = map_file(path)?;
    let buf: &[u8] = &map;
    if buf.len() < MCAP_MAGIC.len() || &buf[..MCAP_MAGIC.len()] != MCAP_MAGIC {
        bail!("{} is not an MCAP file (bad magic)", path.display());
    }
    if let Some(footer) = find_footer(buf) {
        if let Some(sum) = read_summary(buf, &footer) {
            if let (Some(stats), Some((de_pos, crc))) = (&sum.stats, sum.data_end) {
                if crc != 0 && crc32fast::hash(&buf[..de_pos]) == crc {
                    let mut report = ScanReport {
                        path: path.to_path_buf(),
                        file_len: buf.len() as u64,
                        complete: true,
                        valid_until: buf.len() as u64,
                        chunks: sum.chunk_indexes,
                        messages: stats.message_count,
                        summary_messages: Some(stats.message_count),
                        from_summary: true,
                        channels: sum.channels.clone(),
                        counts: stats.channel_message_counts.clone(),
                        ..Default::default()
                    };
                    if stats.message_count > 0 {
                        report.first_log_time_ns = Some(stats.message_start_time);
                        report.last_log_time_ns = Some(stats.message_end_time);
                    }
                    return Ok(report);
                }
            }
        }
    }
    drop(map);
    scan_file(path, |_, _| Ok(Flow::Continue))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::writer::{BagWriter, TopicSpec, WriterOptions};

    #[test]
    fn truncation_keeps_complete_chunks_only() {
        let dir = std::env::temp_dir().join(format!("bag-reader-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let opts = WriterOptions {
            chunk_size_bytes: 200,
            ..WriterOptions::default()
        };
        let mut w = BagWriter::create(&dir, opts).unwrap();
        let t = w.add_topic(TopicSpec::new("/x", "std_msgs/msg/String", Vec::new(), ""));
        for i in 0..40u64 {
            let bytes = msgs::cdr::to_bytes(&msgs::std_msgs::msg::String {
                data: format!("message number {i}"),
            })
            .unwrap();
            w.write(t, 1_000 + i, 1_000 + i, &bytes).unwrap();
        }
        let info = w.finish().unwrap();
        let path = dir.join(&info.relative_file_paths[0]);
        let whole = scan_file(&path, |_, _| Ok(Flow::Continue)).unwrap();
        assert!(whole.complete && whole.damaged.is_empty() && !whole.is_damaged());
        assert_eq!(whole.messages, 40);
        assert_eq!(whole.summary_messages, Some(40));
        assert!(whole.chunks > 3);
        let fast = summarize_file(&path).unwrap();
        assert!(
            fast.from_summary,
            "an intact file is summarized from its summary section"
        );
        assert_eq!((fast.messages, fast.chunks), (40, whole.chunks));
        let bytes = std::fs::read(&path).unwrap();
        // Cut at every length: never an error, never a message from an incomplete chunk, counts only grow.
        let cut_path = dir.join("cut.mcap");
        let mut last = 0;
        for len in (8..bytes.len()).step_by(37) {
            std::fs::write(&cut_path, &bytes[..len]).unwrap();
            let mut times = Vec::new();
            let r = scan_file(&cut_path, |_, m| {
                times.push(m.log_time_ns);
                Ok(Flow::Continue)
            })
            .unwrap();
            assert!(!r.complete && r.problem.is_some() && r.loss_summary().is_some());
            assert!(r.damaged.is_empty(), "a cut is not damage: {:?}", r.damaged);
            assert!(r.valid_until <= len as u64);
            assert_eq!(
                times,
                (0..r.messages).map(|i| 1_000 + i).collect::<Vec<_>>()
            );
            assert!(r.messages >= last);
            last = r.messages;
        }
        assert!(
            last > 30,
            "most messages survive a cut near the end ({last})"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_lying_decompressor_size_costs_only_what_comes_out() {
        // Announces 1 MiB but holds 10 bytes: an error, after reading only what is there.
        let small = zstd::bulk::compress(&[7u8; 10], 3).unwrap();
        let d = zstd::stream::read::Decoder::with_buffer(&small[..]).unwrap();
        let e = read_announced(d, 1 << 20, "zstd").unwrap_err();
        assert!(e.contains("decompresses to 10 bytes"), "{e}");
        // Announces fewer bytes than it holds.
        let d = zstd::stream::read::Decoder::with_buffer(&small[..]).unwrap();
        let e = read_announced(d, 4, "zstd").unwrap_err();
        assert!(e.contains("more than the 4 bytes"), "{e}");
        let d = zstd::stream::read::Decoder::with_buffer(&small[..]).unwrap();
        assert_eq!(read_announced(d, 10, "zstd").unwrap(), vec![7u8; 10]);
    }
}
