//! Bounds-checked parsing of MCAP records from untrusted bytes.
//!
//! The reader does not hand file bytes to a general MCAP parser: every length field here (strings,
//! byte arrays, maps, index arrays) is checked against the bytes that are actually left in its record
//! before anything is read, strings and payloads are borrowed from the record, and names are capped at
//! [`MAX_NAME_BYTES`]. So no allocation made while parsing is larger than the record it comes from, and
//! a record comes from the memory-mapped file or from a chunk whose size is bounded
//! ([`crate::reader::MAX_CHUNK_UNCOMPRESSED_BYTES`]).

use std::collections::BTreeMap;

/// Opcode (1 byte) and record length (8 bytes) before every record body.
pub const RECORD_PREFIX_LEN: usize = 9;

/// Longest schema name, schema encoding, topic, message encoding, compression or metadata name accepted.
///
/// ROS 2 names are short (DDS topic names are limited to 256 characters, type names are
/// `pkg/msg/Name`); 1 KiB leaves room for any of them. The bound matters because a channel's type name
/// and schema encoding are copied into every channel that uses the schema: at most 65,536 channel ids
/// times 2 KiB, whatever a file claims.
pub const MAX_NAME_BYTES: usize = 1024;

/// Why a record could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError(pub String);

impl std::fmt::Display for ParseError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

type Parsed<T> = Result<T, ParseError>;

/// A cursor over one record body; every read is checked against what is left.
struct Fields<'a> {
    body: &'a [u8],
    pos: usize,
    record: &'static str,
}

impl<'a> Fields<'a> {
    fn new(body: &'a [u8], record: &'static str) -> Self {
        Fields {
            body,
            pos: 0,
            record,
        }
    }

    fn left(&self) -> usize {
        self.body.len() - self.pos
    }

    fn take(&mut self, n: usize, field: &str) -> Parsed<&'a [u8]> {
        if n > self.left() {
            return Err(ParseError(format!(
                "{} record: {field} needs {n} bytes at body byte {}, {} left",
                self.record,
                self.pos,
                self.left()
            )));
        }
        let s = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u16(&mut self, field: &str) -> Parsed<u16> {
        Ok(u16::from_le_bytes(
            self.take(2, field)?.try_into().expect("2 bytes"),
        ))
    }

    fn u32(&mut self, field: &str) -> Parsed<u32> {
        Ok(u32::from_le_bytes(
            self.take(4, field)?.try_into().expect("4 bytes"),
        ))
    }

    fn u64(&mut self, field: &str) -> Parsed<u64> {
        Ok(u64::from_le_bytes(
            self.take(8, field)?.try_into().expect("8 bytes"),
        ))
    }

    /// A `uint32` length, checked against the bytes left before anything is read.
    fn len32(&mut self, field: &str) -> Parsed<usize> {
        let at = self.pos;
        let n = self.u32(field)? as usize;
        if n > self.left() {
            return Err(ParseError(format!(
                "{} record: {field} announces {n} bytes at body byte {at}, {} left",
                self.record,
                self.left()
            )));
        }
        Ok(n)
    }

    fn str32(&mut self, field: &str) -> Parsed<&'a str> {
        let n = self.len32(field)?;
        let bytes = self.take(n, field)?;
        std::str::from_utf8(bytes)
            .map_err(|_| ParseError(format!("{} record: {field} is not UTF-8", self.record)))
    }

    /// A string that names something, at most [`MAX_NAME_BYTES`] long.
    fn name32(&mut self, field: &str) -> Parsed<&'a str> {
        let at = self.pos;
        let s = self.str32(field)?;
        if s.len() > MAX_NAME_BYTES {
            return Err(ParseError(format!(
                "{} record: {field} at body byte {at} is {} bytes long, more than the {MAX_NAME_BYTES} \
                 bytes a name may have (MAX_NAME_BYTES)",
                self.record,
                s.len()
            )));
        }
        Ok(s)
    }

    /// `Map<string, string>`: a `uint32` byte length, then key/value strings that must fill it exactly.
    fn string_map(&mut self, field: &str) -> Parsed<BTreeMap<String, String>> {
        let n = self.len32(field)?;
        let mut inner = Fields::new(self.take(n, field)?, self.record);
        let mut map = BTreeMap::new();
        while inner.left() > 0 {
            let k = inner.str32(field)?;
            let v = inner.str32(field)?;
            if map.insert(k.to_string(), v.to_string()).is_some() {
                return Err(ParseError(format!(
                    "{} record: {field} repeats the key {k:?}",
                    self.record
                )));
            }
        }
        Ok(map)
    }

    /// `Map<uint16, uint64>`.
    fn u16_u64_map(&mut self, field: &str) -> Parsed<BTreeMap<u16, u64>> {
        let n = self.len32(field)?;
        if n % 10 != 0 {
            return Err(ParseError(format!(
                "{} record: {field} is {n} bytes, not a whole number of 10-byte entries",
                self.record
            )));
        }
        let mut inner = Fields::new(self.take(n, field)?, self.record);
        let mut map = BTreeMap::new();
        while inner.left() > 0 {
            let k = inner.u16(field)?;
            let v = inner.u64(field)?;
            map.insert(k, v);
        }
        Ok(map)
    }

    fn rest(&mut self) -> &'a [u8] {
        let s = &self.body[self.pos..];
        self.pos = self.body.len();
        s
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schema<'a> {
    pub id: u16,
    pub name: &'a str,
    pub encoding: &'a str,
    pub data: &'a [u8],
}

pub fn schema(body: &[u8]) -> Parsed<Schema<'_>> {
    let mut f = Fields::new(body, "schema");
    let id = f.u16("id")?;
    let name = f.name32("name")?;
    let encoding = f.name32("encoding")?;
    let n = f.len32("data")?;
    let data = f.take(n, "data")?;
    Ok(Schema {
        id,
        name,
        encoding,
        data,
    })
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Channel<'a> {
    pub id: u16,
    pub schema_id: u16,
    pub topic: &'a str,
    pub message_encoding: &'a str,
    pub metadata: BTreeMap<String, String>,
}

pub fn channel(body: &[u8]) -> Parsed<Channel<'_>> {
    let mut f = Fields::new(body, "channel");
    Ok(Channel {
        id: f.u16("id")?,
        schema_id: f.u16("schema id")?,
        topic: f.name32("topic")?,
        message_encoding: f.name32("message encoding")?,
        metadata: f.string_map("metadata")?,
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Message<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

pub fn message(body: &[u8]) -> Parsed<Message<'_>> {
    let mut f = Fields::new(body, "message");
    Ok(Message {
        channel_id: f.u16("channel id")?,
        sequence: f.u32("sequence")?,
        log_time: f.u64("log time")?,
        publish_time: f.u64("publish time")?,
        data: f.rest(),
    })
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Chunk<'a> {
    pub message_start_time: u64,
    pub message_end_time: u64,
    /// As the file says: not trusted until checked against [`crate::reader::MAX_CHUNK_UNCOMPRESSED_BYTES`].
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: &'a str,
    pub records: &'a [u8],
    /// Bytes of the body the chunk's own fields cover (header fields and compressed records): its own
    /// idea of its length, independent of the record length before it.
    pub body_len: usize,
    /// The compressed size fills the body exactly, so the record length and the chunk's own size
    /// field agree (the record length can then be trusted even when the contents are damaged).
    pub exact: bool,
}

pub fn chunk(body: &[u8]) -> Parsed<Chunk<'_>> {
    let mut f = Fields::new(body, "chunk");
    let message_start_time = f.u64("message start time")?;
    let message_end_time = f.u64("message end time")?;
    let uncompressed_size = f.u64("uncompressed size")?;
    let uncompressed_crc = f.u32("uncompressed crc")?;
    let compression = f.name32("compression")?;
    let at = f.pos;
    let compressed_size = f.u64("compressed size")?;
    let left = f.left() as u64;
    if compressed_size > left {
        return Err(ParseError(format!(
            "chunk record: compressed size {compressed_size} at body byte {at} is more than the {left} bytes left"
        )));
    }
    let records = f.take(compressed_size as usize, "records")?;
    Ok(Chunk {
        message_start_time,
        message_end_time,
        uncompressed_size,
        uncompressed_crc,
        compression,
        records,
        body_len: f.pos,
        exact: compressed_size == left,
    })
}

/// A message index record, validated (channel id and whole 16-byte entries); only its size is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageIndex {
    pub channel_id: u16,
    pub entries: u64,
}

pub fn message_index(body: &[u8]) -> Parsed<MessageIndex> {
    let mut f = Fields::new(body, "message index");
    let channel_id = f.u16("channel id")?;
    let n = f.len32("records")?;
    if n % 16 != 0 {
        return Err(ParseError(format!(
            "message index record: records array is {n} bytes, not a whole number of 16-byte entries"
        )));
    }
    f.take(n, "records")?;
    Ok(MessageIndex {
        channel_id,
        entries: (n / 16) as u64,
    })
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Metadata<'a> {
    pub name: &'a str,
    pub metadata: BTreeMap<String, String>,
}

pub fn metadata(body: &[u8]) -> Parsed<Metadata<'_>> {
    let mut f = Fields::new(body, "metadata");
    Ok(Metadata {
        name: f.name32("name")?,
        metadata: f.string_map("metadata")?,
    })
}

/// An attachment record, validated (lengths and, when it has one, its CRC); nothing of it is kept.
pub fn attachment(body: &[u8]) -> Parsed<()> {
    let mut f = Fields::new(body, "attachment");
    f.u64("log time")?;
    f.u64("create time")?;
    f.name32("name")?;
    f.name32("media type")?;
    let at = f.pos;
    let n = f.u64("data length")?;
    if n.saturating_add(4) > f.left() as u64 {
        return Err(ParseError(format!(
            "attachment record: data length {n} at body byte {at} is more than the {} bytes left",
            f.left()
        )));
    }
    f.take(n as usize, "data")?;
    let covered = f.pos;
    let crc = f.u32("crc")?;
    if crc != 0 {
        let actual = crc32fast::hash(&body[..covered]);
        if actual != crc {
            return Err(ParseError(format!(
                "attachment record: CRC is {actual:#010x}, the record says {crc:#010x}"
            )));
        }
    }
    Ok(())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Footer {
    pub summary_start: u64,
    pub summary_offset_start: u64,
    pub summary_crc: u32,
}

pub fn footer(body: &[u8]) -> Parsed<Footer> {
    let mut f = Fields::new(body, "footer");
    Ok(Footer {
        summary_start: f.u64("summary start")?,
        summary_offset_start: f.u64("summary offset start")?,
        summary_crc: f.u32("summary crc")?,
    })
}

pub fn data_end(body: &[u8]) -> Parsed<u32> {
    Fields::new(body, "data end").u32("data section crc")
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Statistics {
    pub message_count: u64,
    pub chunk_count: u32,
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub channel_message_counts: BTreeMap<u16, u64>,
}

pub fn statistics(body: &[u8]) -> Parsed<Statistics> {
    let mut f = Fields::new(body, "statistics");
    let message_count = f.u64("message count")?;
    f.u16("schema count")?;
    f.u32("channel count")?;
    f.u32("attachment count")?;
    f.u32("metadata count")?;
    let chunk_count = f.u32("chunk count")?;
    Ok(Statistics {
        message_count,
        chunk_count,
        message_start_time: f.u64("message start time")?,
        message_end_time: f.u64("message end time")?,
        channel_message_counts: f.u16_u64_map("channel message counts")?,
    })
}

/// One record of a buffer: opcode, body and where the next record starts.
#[derive(Debug, Clone, Copy)]
pub struct RawRecord<'a> {
    pub opcode: u8,
    pub body: &'a [u8],
    pub end: usize,
}

/// Why no record could be read at a position.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Framing {
    /// Fewer than the 9 bytes of opcode and length are left.
    HeaderCut,
    /// The announced length runs past `limit`.
    Overrun {
        opcode: u8,
        announced: u64,
        present: u64,
    },
}

/// The record at `pos` of `buf`, which must end by `limit` (no allocation: the body is borrowed).
pub fn record_at(buf: &[u8], pos: usize, limit: usize) -> Result<RawRecord<'_>, Framing> {
    let limit = limit.min(buf.len());
    if pos >= limit || limit - pos < RECORD_PREFIX_LEN {
        return Err(Framing::HeaderCut);
    }
    let opcode = buf[pos];
    let announced = u64::from_le_bytes(buf[pos + 1..pos + 9].try_into().expect("8 bytes"));
    let body_start = pos + RECORD_PREFIX_LEN;
    let present = (limit - body_start) as u64;
    if announced > present {
        return Err(Framing::Overrun {
            opcode,
            announced,
            present,
        });
    }
    let end = body_start + announced as usize;
    Ok(RawRecord {
        opcode,
        body: &buf[body_start..end],
        end,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn s32(s: &[u8]) -> Vec<u8> {
        let mut v = (s.len() as u32).to_le_bytes().to_vec();
        v.extend_from_slice(s);
        v
    }

    #[test]
    fn lengths_beyond_the_record_are_errors_not_allocations() {
        // Schema whose name claims 4 GiB.
        let mut body = 7u16.to_le_bytes().to_vec();
        body.extend_from_slice(&u32::MAX.to_le_bytes());
        body.extend_from_slice(b"abc");
        let e = schema(&body).unwrap_err().0;
        assert!(e.contains("name announces 4294967295 bytes"), "{e}");

        // Schema data longer than the record.
        let mut body = 7u16.to_le_bytes().to_vec();
        body.extend(s32(b"pkg/msg/T"));
        body.extend(s32(b"ros2msg"));
        body.extend_from_slice(&1000u32.to_le_bytes());
        body.extend_from_slice(b"int32 x");
        assert!(schema(&body).unwrap_err().0.contains("data announces 1000"));

        // Channel metadata map claiming more than is there, and a value inside a map overrunning it.
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend_from_slice(&1u16.to_le_bytes());
        body.extend(s32(b"/t"));
        body.extend(s32(b"cdr"));
        let mut bad = body.clone();
        bad.extend_from_slice(&0xFFFF_FFF0u32.to_le_bytes());
        assert!(channel(&bad).unwrap_err().0.contains("metadata announces"));
        let mut map = s32(b"k");
        map.extend_from_slice(&0x7FFF_FFFFu32.to_le_bytes());
        let mut bad = body.clone();
        bad.extend(s32(&map));
        assert!(channel(&bad).unwrap_err().0.contains("metadata announces"));
        let mut good = body.clone();
        let mut map = s32(b"k");
        map.extend(s32(b"v"));
        good.extend(s32(&map));
        let ch = channel(&good).unwrap();
        assert_eq!(ch.metadata.get("k").map(String::as_str), Some("v"));

        // Message index whose array claims more than the record; one with a partial entry.
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend_from_slice(&0xFFFF_FFFFu32.to_le_bytes());
        assert!(message_index(&body).is_err());
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend(s32(&[0u8; 20]));
        assert!(message_index(&body).unwrap_err().0.contains("16-byte"));
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend(s32(&[0u8; 32]));
        assert_eq!(message_index(&body).unwrap().entries, 2);

        // Metadata record and attachment with huge lengths.
        let mut body = s32(b"rosbag2");
        body.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(metadata(&body).is_err());
        let mut body = vec![0u8; 16];
        body.extend(s32(b"a"));
        body.extend(s32(b"b"));
        body.extend_from_slice(&u64::MAX.to_le_bytes());
        body.extend_from_slice(&[0u8; 4]);
        assert!(attachment(&body).unwrap_err().0.contains("data length"));

        // Chunk whose compressed size is past the record.
        let mut body = vec![0u8; 28];
        body.extend(s32(b"zstd"));
        body.extend_from_slice(&u64::MAX.to_le_bytes());
        assert!(chunk(&body).unwrap_err().0.contains("compressed size"));
    }

    #[test]
    fn names_are_capped() {
        let long = vec![b'a'; MAX_NAME_BYTES + 1];
        let mut body = 1u16.to_le_bytes().to_vec();
        body.extend(s32(&long));
        body.extend(s32(b"ros2msg"));
        body.extend(s32(b""));
        let e = schema(&body).unwrap_err().0;
        assert!(e.contains("MAX_NAME_BYTES"), "{e}");
    }

    #[test]
    fn framing_checks_the_announced_length() {
        let mut buf = vec![0x05u8];
        buf.extend_from_slice(&u64::MAX.to_le_bytes());
        buf.extend_from_slice(&[0u8; 4]);
        assert_eq!(
            record_at(&buf, 0, buf.len()).unwrap_err(),
            Framing::Overrun {
                opcode: 5,
                announced: u64::MAX,
                present: 4
            }
        );
        assert_eq!(
            record_at(&buf, 5, buf.len()).unwrap_err(),
            Framing::HeaderCut
        );
        let mut ok = vec![0x0Fu8];
        ok.extend_from_slice(&4u64.to_le_bytes());
        ok.extend_from_slice(&7u32.to_le_bytes());
        let r = record_at(&ok, 0, ok.len()).unwrap();
        assert_eq!((r.opcode, r.end), (0x0F, 13));
        assert_eq!(data_end(r.body).unwrap(), 7);
    }
}
