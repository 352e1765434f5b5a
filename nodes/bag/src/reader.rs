//! Reading MCAP files of a bag, tolerant of truncation.
//!
//! [`scan_file`] walks the records of one file from the start and hands every message to a callback,
//! chunk by chunk. It stops at the first record that is incomplete or damaged (a recorder killed with
//! SIGKILL leaves a half-written chunk and no summary), and says in its [`ScanReport`] how far the
//! file was good and what was lost after that point. Complete files are read the same way; their summary
//! section is used only by [`summarize_file`] to count messages without decompressing.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use mcap::records::{op, Record};

use crate::qos::{self, QosProfile};
use crate::writer::{CHANNEL_KEY_QOS, CHANNEL_KEY_TYPE_HASH};

const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// Opcode (1 byte) and record length (8 bytes) before every record body.
const RECORD_PREFIX_LEN: usize = 9;

/// A channel of an MCAP file with what rosbag2 keeps about it.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// Schema name, `pkg/msg/Name` in rosbag2 files (empty for a schemaless channel).
    pub type_name: String,
    pub schema_encoding: String,
    pub definition: String,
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

/// What a scan found and, for a damaged file, what it had to give up.
#[derive(Debug, Clone, Default)]
pub struct ScanReport {
    pub path: PathBuf,
    pub file_len: u64,
    /// Footer and closing magic present: the file was closed properly.
    pub complete: bool,
    /// Offset just after the last record that was read whole (everything up to here was used).
    pub valid_until: u64,
    pub chunks: u64,
    pub messages: u64,
    pub counts: BTreeMap<u16, u64>,
    pub channels: BTreeMap<u16, ChannelInfo>,
    pub first_log_time_ns: Option<u64>,
    pub last_log_time_ns: Option<u64>,
    /// Why the scan stopped before the footer, for a truncated or damaged file.
    pub problem: Option<String>,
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

fn channel_info(
    ch: &mcap::records::Channel,
    schemas: &BTreeMap<u16, (String, String, String)>,
) -> ChannelInfo {
    let (type_name, schema_encoding, definition) =
        schemas.get(&ch.schema_id).cloned().unwrap_or_default();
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
        topic: ch.topic.clone(),
        type_name,
        schema_encoding,
        definition,
        message_encoding: ch.message_encoding.clone(),
        offered_qos_profiles,
        type_hash: ch
            .metadata
            .get(CHANNEL_KEY_TYPE_HASH)
            .cloned()
            .unwrap_or_default(),
    }
}

fn decompress(compression: &str, data: &[u8], uncompressed_size: u64) -> Result<Vec<u8>> {
    let size = usize::try_from(uncompressed_size).map_err(|_| anyhow!("chunk too large"))?;
    let out = match compression {
        "" => data.to_vec(),
        "zstd" => zstd::bulk::decompress(data, size).map_err(|e| anyhow!("zstd: {e}"))?,
        "lz4" => {
            let mut out = Vec::with_capacity(size);
            lz4::Decoder::new(data)
                .and_then(|mut d| d.read_to_end(&mut out))
                .map_err(|e| anyhow!("lz4: {e}"))?;
            out
        }
        other => bail!("unsupported chunk compression {other:?}"),
    };
    if out.len() != size {
        bail!(
            "chunk decompressed to {} bytes, header says {size}",
            out.len()
        );
    }
    Ok(out)
}

struct Scanner<'f, F> {
    schemas: BTreeMap<u16, (String, String, String)>,
    report: ScanReport,
    visit: F,
    stopped: bool,
    _file: std::marker::PhantomData<&'f ()>,
}

impl<'f, F: FnMut(&BTreeMap<u16, ChannelInfo>, MessageRef) -> Result<Flow>> Scanner<'f, F> {
    /// Handles the records that may appear both at top level and inside chunks.
    fn plain_record(&mut self, rec: Record) -> Result<()> {
        match rec {
            Record::Schema { header, data } => {
                self.schemas.insert(
                    header.id,
                    (
                        header.name.clone(),
                        header.encoding.clone(),
                        String::from_utf8_lossy(&data).into_owned(),
                    ),
                );
            }
            Record::Channel(ch) => {
                let info = channel_info(&ch, &self.schemas);
                self.report.channels.entry(ch.id).or_insert(info);
            }
            Record::Metadata(m) if m.name == crate::writer::MCAP_METADATA_NAME => {
                self.report.stored_metadata =
                    m.metadata.get(crate::writer::MCAP_METADATA_KEY).cloned();
            }
            _ => {}
        }
        Ok(())
    }

    fn message(&mut self, m: MessageRef) -> Result<()> {
        if self.stopped {
            return Ok(());
        }
        self.report.note_message(&m);
        match (self.visit)(&self.report.channels, m) {
            Ok(Flow::Stop) => self.stopped = true,
            Ok(Flow::Continue) => {}
            Err(e) => return Err(anyhow::Error::new(CallbackError(format!("{e:#}")))),
        }
        Ok(())
    }

    /// Reads a whole chunk; messages go to the callback in log-time order (stable), as players need.
    fn chunk(&mut self, header: &mcap::records::ChunkHeader, compressed: &[u8]) -> Result<()> {
        let data = decompress(&header.compression, compressed, header.uncompressed_size)?;
        if header.uncompressed_crc != 0 {
            let crc = crc32fast::hash(&data);
            if crc != header.uncompressed_crc {
                bail!(
                    "chunk CRC is {crc:#010x}, header says {:#010x}",
                    header.uncompressed_crc
                );
            }
        }
        // First pass: validate every inner record and gather schemas, channels and message positions,
        // so a damaged chunk contributes nothing (it is "not complete").
        let mut pos = 0usize;
        let mut messages: Vec<(u64, usize, usize)> = Vec::new();
        let mut plain: Vec<(u8, usize, usize)> = Vec::new();
        while pos < data.len() {
            if pos + RECORD_PREFIX_LEN > data.len() {
                bail!("record header cut at chunk byte {pos}");
            }
            let opcode = data[pos];
            let len =
                u64::from_le_bytes(data[pos + 1..pos + 9].try_into().expect("8 bytes")) as usize;
            let body_start = pos + RECORD_PREFIX_LEN;
            let body_end = body_start
                .checked_add(len)
                .filter(|e| *e <= data.len())
                .ok_or_else(|| anyhow!("record overruns its chunk"))?;
            let body = &data[body_start..body_end];
            if opcode == op::MESSAGE {
                match mcap::parse_record(opcode, body)? {
                    Record::Message { header, .. } => {
                        messages.push((header.log_time, body_start, body_end))
                    }
                    _ => unreachable!("opcode is MESSAGE"),
                }
            } else {
                mcap::parse_record(opcode, body)?;
                plain.push((opcode, body_start, body_end));
            }
            pos = body_end;
        }
        for (opcode, s, e) in plain {
            let rec = mcap::parse_record(opcode, &data[s..e])?;
            self.plain_record(rec)?;
        }
        messages.sort_by_key(|(t, _, _)| *t);
        for (_, s, e) in messages {
            if let Record::Message {
                header,
                data: payload,
            } = mcap::parse_record(op::MESSAGE, &data[s..e])?
            {
                self.message(MessageRef {
                    channel_id: header.channel_id,
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: &payload,
                })?;
            }
        }
        self.report.chunks += 1;
        Ok(())
    }
}

/// Reads one MCAP file from the start, calling `visit` for every message (chunk by chunk, each chunk in
/// log-time order), and stops cleanly at the first incomplete or damaged record. Errors only when the
/// file cannot be opened, is not MCAP at all, or the callback fails.
pub fn scan_file<F>(path: &Path, visit: F) -> Result<ScanReport>
where
    F: FnMut(&BTreeMap<u16, ChannelInfo>, MessageRef) -> Result<Flow>,
{
    let map = map_file(path)?;
    let buf: &[u8] = &map;
    if buf.len() < MCAP_MAGIC.len() || &buf[..MCAP_MAGIC.len()] != MCAP_MAGIC {
        bail!("{} is not an MCAP file (bad magic)", path.display());
    }
    let mut s = Scanner {
        schemas: BTreeMap::new(),
        report: ScanReport {
            path: path.to_path_buf(),
            file_len: buf.len() as u64,
            ..Default::default()
        },
        visit,
        stopped: false,
        _file: std::marker::PhantomData,
    };
    let mut pos = MCAP_MAGIC.len();
    s.report.valid_until = pos as u64;
    let mut in_summary = false;
    loop {
        if s.stopped {
            break;
        }
        if pos == buf.len() {
            s.report.problem = Some("the file ends without a footer".into());
            break;
        }
        if pos + RECORD_PREFIX_LEN > buf.len() {
            s.report.problem = Some(format!("a record header is cut off at byte {pos}"));
            break;
        }
        let opcode = buf[pos];
        let len = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().expect("8 bytes"));
        let body_start = pos + RECORD_PREFIX_LEN;
        let Some(body_end) = usize::try_from(len)
            .ok()
            .and_then(|l| body_start.checked_add(l))
            .filter(|e| *e <= buf.len())
        else {
            s.report.problem = Some(format!(
                "the {} record at byte {pos} is incomplete ({len} bytes announced, {} present)",
                record_name(opcode),
                buf.len() - body_start
            ));
            break;
        };
        let body = &buf[body_start..body_end];
        let outcome: Result<bool> = (|| {
            if opcode == op::FOOTER {
                let tail = &buf[body_end..];
                if tail.len() < MCAP_MAGIC.len() || &tail[..MCAP_MAGIC.len()] != MCAP_MAGIC {
                    bail!("the footer is not followed by the closing magic");
                }
                return Ok(true);
            }
            if opcode == op::DATA_END {
                in_summary = true;
            }
            if in_summary {
                // Summary records repeat what the data section held; only the footer matters here.
                return Ok(false);
            }
            let rec = mcap::parse_record(opcode, body)
                .map_err(|e| anyhow!("{}: {e}", record_name(opcode)))?;
            match rec {
                Record::Chunk { header, data } => {
                    s.chunk(&header, &data).context("damaged chunk")?
                }
                Record::Message { header, data } => s.message(MessageRef {
                    channel_id: header.channel_id,
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: &data,
                })?,
                other => s.plain_record(other)?,
            }
            Ok(false)
        })();
        match outcome {
            Ok(true) => {
                s.report.complete = true;
                s.report.valid_until = buf.len() as u64;
                break;
            }
            Ok(false) => {
                pos = body_end;
                if !in_summary {
                    s.report.valid_until = pos as u64;
                }
            }
            Err(e) => {
                // A callback error is the caller's and is passed on; a bad record ends the usable part.
                if e.downcast_ref::<CallbackError>().is_some() {
                    return Err(e);
                }
                s.report.problem = Some(format!("at byte {pos}: {e:#}"));
                break;
            }
        }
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

/// Counts of a file: from its summary section when it has one (fast), otherwise by a full scan.
pub fn summarize_file(path: &Path) -> Result<ScanReport> {
    let map = map_file(path)?;
    if let Ok(Some(summary)) = mcap::Summary::read(&map) {
        if let Some(stats) = &summary.stats {
            let mut schemas = BTreeMap::new();
            for (id, sc) in &summary.schemas {
                schemas.insert(
                    *id,
                    (
                        sc.name.clone(),
                        sc.encoding.clone(),
                        String::from_utf8_lossy(&sc.data).into_owned(),
                    ),
                );
            }
            let mut report = ScanReport {
                path: path.to_path_buf(),
                file_len: map.len() as u64,
                complete: true,
                valid_until: map.len() as u64,
                chunks: summary.chunk_indexes.len() as u64,
                messages: stats.message_count,
                ..Default::default()
            };
            for (id, ch) in &summary.channels {
                let rec = mcap::records::Channel {
                    id: *id,
                    schema_id: ch.schema.as_ref().map(|s| s.id).unwrap_or(0),
                    topic: ch.topic.clone(),
                    message_encoding: ch.message_encoding.clone(),
                    metadata: ch.metadata.clone(),
                };
                report.channels.insert(*id, channel_info(&rec, &schemas));
            }
            report.counts = stats.channel_message_counts.clone();
            if stats.message_count > 0 {
                report.first_log_time_ns = Some(stats.message_start_time);
                report.last_log_time_ns = Some(stats.message_end_time);
            }
            return Ok(report);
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
        assert!(whole.complete);
        assert_eq!(whole.messages, 40);
        assert!(whole.chunks > 3);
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
}
