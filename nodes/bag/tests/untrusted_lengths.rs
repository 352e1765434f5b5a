//! Every length a file announces is bounded before memory is taken for it. This test binary counts the
//! largest single allocation the process asks for (a global allocator that records it) while the reader
//! goes through crafted files whose strings, maps, arrays, schema data, attachment data, summary records
//! and chunk sizes lie; none may make it allocate more than the reader's documented preallocation bound.
//!
//! One test only, so nothing else runs in this process while it measures.

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use bag::reader::{self, Flow};

struct Largest;

static LARGEST: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is passed on unchanged to the system allocator; only the size is recorded.
unsafe impl GlobalAlloc for Largest {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        System.alloc(layout)
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        System.alloc_zeroed(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        LARGEST.fetch_max(new_size, Ordering::Relaxed);
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static ALLOCATOR: Largest = Largest;

const MAGIC: &[u8] = b"\x89MCAP0\r\n";

fn rec(opcode: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![opcode];
    v.extend_from_slice(&(body.len() as u64).to_le_bytes());
    v.extend_from_slice(body);
    v
}

fn s32(s: &[u8]) -> Vec<u8> {
    let mut v = (s.len() as u32).to_le_bytes().to_vec();
    v.extend_from_slice(s);
    v
}

/// A `uint32` length that claims `n` bytes, followed by only a few.
fn lying32(n: u32) -> Vec<u8> {
    let mut v = n.to_le_bytes().to_vec();
    v.extend_from_slice(b"abc");
    v
}

fn header() -> Vec<u8> {
    rec(0x01, &[s32(b"ros2"), s32(b"crafted")].concat())
}

fn schema(id: u16, name: &[u8]) -> Vec<u8> {
    rec(
        0x03,
        &[
            id.to_le_bytes().to_vec(),
            s32(name),
            s32(b"ros2msg"),
            s32(b"string data"),
        ]
        .concat(),
    )
}

fn channel(id: u16, schema_id: u16, topic: &[u8], metadata: Vec<u8>) -> Vec<u8> {
    rec(
        0x04,
        &[
            id.to_le_bytes().to_vec(),
            schema_id.to_le_bytes().to_vec(),
            s32(topic),
            s32(b"cdr"),
            metadata,
        ]
        .concat(),
    )
}

fn message(channel_id: u16, t: u64) -> Vec<u8> {
    rec(
        0x05,
        &[
            channel_id.to_le_bytes().to_vec(),
            0u32.to_le_bytes().to_vec(),
            t.to_le_bytes().to_vec(),
            t.to_le_bytes().to_vec(),
            b"\0\x01\0\0\x02\0\0\0x\0".to_vec(),
        ]
        .concat(),
    )
}

fn chunk(uncompressed_size: u64, compression: &[u8], stored: &[u8]) -> Vec<u8> {
    rec(
        0x06,
        &[
            1u64.to_le_bytes().to_vec(),
            2u64.to_le_bytes().to_vec(),
            uncompressed_size.to_le_bytes().to_vec(),
            0u32.to_le_bytes().to_vec(),
            s32(compression),
            (stored.len() as u64).to_le_bytes().to_vec(),
            stored.to_vec(),
        ]
        .concat(),
    )
}

fn write(dir: &Path, name: &str, parts: &[Vec<u8>]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, [MAGIC.to_vec(), parts.concat()].concat()).unwrap();
    p
}

/// Footer pointing at a summary section of `summary` records that starts right after a data end.
fn with_summary(data: &[Vec<u8>], summary: &[Vec<u8>]) -> Vec<Vec<u8>> {
    let mut parts = data.to_vec();
    parts.push(rec(0x0F, &0u32.to_le_bytes()));
    let summary_start = (MAGIC.len() + parts.concat().len()) as u64;
    parts.extend_from_slice(summary);
    parts.push(rec(
        0x02,
        &[
            summary_start.to_le_bytes().to_vec(),
            0u64.to_le_bytes().to_vec(),
            0u32.to_le_bytes().to_vec(),
        ]
        .concat(),
    ));
    parts.push(MAGIC.to_vec());
    parts
}

fn lz4_frame(data: &[u8]) -> Vec<u8> {
    let mut enc = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
    std::io::Write::write_all(&mut enc, data).unwrap();
    let (out, r) = enc.finish();
    r.unwrap();
    out
}

#[test]
fn crafted_lengths_never_size_an_allocation() {
    let dir = std::env::temp_dir().join(format!("bag-untrusted-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Bound: the reader's chunk preallocation, plus slack for ordinary buffers (file names, test
    // harness). Nothing here may come near the sizes the files announce (up to 1 GiB and more).
    let bound = reader::CHUNK_PREALLOC_MAX_BYTES + (4 << 20);

    let good_schema = schema(1, b"std_msgs/msg/String");
    let good_channel = channel(1, 1, b"/t", s32(b""));
    // (what, file, messages that must still be read, whether the data section is damaged)
    let mut files: Vec<(&str, PathBuf, u64, bool)> = Vec::new();

    // Top-level records that lie about their inner lengths, each followed by intact records: each is
    // stepped over as damaged, the message at the end is still read.
    let mut bad_string_map = Vec::new();
    bad_string_map.extend_from_slice(&12u32.to_le_bytes());
    bad_string_map.extend(s32(b"k"));
    bad_string_map.extend(lying32(0xFFFF_FFF0));
    let records = vec![
        header(),
        // Schema name of 4 GiB.
        rec(
            0x03,
            &[7u16.to_le_bytes().to_vec(), lying32(u32::MAX)].concat(),
        ),
        // Schema data of 4 GiB.
        rec(
            0x03,
            &[
                8u16.to_le_bytes().to_vec(),
                s32(b"a/msg/B"),
                s32(b"ros2msg"),
                lying32(u32::MAX),
            ]
            .concat(),
        ),
        // Channel metadata map of 4 GiB, and a value inside a map that overruns it.
        channel(9, 1, b"/x", lying32(u32::MAX)),
        channel(10, 1, b"/y", bad_string_map),
        // Metadata record map of 4 GiB.
        rec(0x0C, &[s32(b"rosbag2"), lying32(u32::MAX)].concat()),
        // Message index array of 4 GiB.
        rec(
            0x07,
            &[1u16.to_le_bytes().to_vec(), lying32(u32::MAX)].concat(),
        ),
        // Attachment of 2^64 - 1 bytes.
        rec(
            0x09,
            &[
                vec![0u8; 16],
                s32(b"a"),
                s32(b"b"),
                u64::MAX.to_le_bytes().to_vec(),
                vec![0u8; 4],
            ]
            .concat(),
        ),
        good_schema.clone(),
        good_channel.clone(),
        message(1, 42),
    ];
    files.push((
        "inner lengths",
        write(&dir, "inner.mcap", &records),
        1,
        true,
    ));

    // Chunks announcing the largest accepted size while holding a few bytes (lz4, zstd, none).
    let inner = [good_schema.clone(), good_channel.clone(), message(1, 43)].concat();
    let max = reader::MAX_CHUNK_UNCOMPRESSED_BYTES;
    files.push((
        "lz4 chunk lies",
        write(
            &dir,
            "lz4.mcap",
            &[
                header(),
                chunk(max, b"lz4", &lz4_frame(&inner)),
                message(1, 44),
            ],
        ),
        0,
        true,
    ));
    files.push((
        "zstd chunk lies",
        write(
            &dir,
            "zstd.mcap",
            &[
                header(),
                chunk(max, b"zstd", &zstd::bulk::compress(&inner, 3).unwrap()),
            ],
        ),
        0,
        true,
    ));
    files.push((
        "plain chunk lies",
        write(&dir, "plain.mcap", &[header(), chunk(max, b"", &inner)]),
        0,
        true,
    ));
    // A top-level record whose length is 2^64 - 1.
    files.push((
        "record length",
        write(
            &dir,
            "len.mcap",
            &[header(), rec(0x05, &[0u8; 30]), {
                let mut r = vec![0x06u8];
                r.extend_from_slice(&u64::MAX.to_le_bytes());
                r.extend_from_slice(&[0u8; 40]);
                r
            }],
        ),
        0,
        true,
    ));
    // A summary section that lies (statistics map, channel metadata, schema name), after intact data.
    let data = [
        header(),
        good_schema.clone(),
        good_channel.clone(),
        message(1, 45),
    ];
    let summary = [
        rec(
            0x0B,
            &[vec![0u8; 8 + 2 + 4 * 4 + 16], lying32(u32::MAX)].concat(),
        ),
        channel(1, 1, b"/t", lying32(u32::MAX)),
        rec(
            0x03,
            &[1u16.to_le_bytes().to_vec(), lying32(u32::MAX)].concat(),
        ),
    ];
    files.push((
        "summary",
        write(&dir, "summary.mcap", &with_summary(&data, &summary)),
        1,
        false,
    ));

    LARGEST.store(0, Ordering::Relaxed);
    for (name, path, messages, damaged) in &files {
        let r = reader::summarize_file(path).unwrap();
        assert_eq!(r.messages, *messages, "{name}: {r:?}");
        let mut seen = 0;
        let r = reader::scan_file(path, |_, _| {
            seen += 1;
            Ok(Flow::Continue)
        })
        .unwrap();
        assert_eq!(seen, *messages, "{name}");
        assert_eq!(!r.damaged.is_empty(), *damaged, "{name}: {:?}", r.damaged);
        if !damaged {
            assert!(
                r.complete && !r.from_summary,
                "{name}: the lying summary is not used"
            );
        }
        let largest = LARGEST.load(Ordering::Relaxed);
        assert!(
            largest <= bound,
            "{name}: an allocation of {largest} bytes (bound {bound})"
        );
    }
    let scanned_largest = LARGEST.load(Ordering::Relaxed);

    // Beyond the limit: refused, and nothing allocated for it either.
    for (name, compression, stored) in [
        ("lz4", &b"lz4"[..], lz4_frame(&inner)),
        (
            "zstd",
            &b"zstd"[..],
            zstd::bulk::compress(&inner, 3).unwrap(),
        ),
        ("none", &b""[..], inner.clone()),
    ] {
        let p = write(
            &dir,
            &format!("huge-{name}.mcap"),
            &[header(), chunk(1 << 40, compression, &stored)],
        );
        let e = reader::summarize_file(&p).unwrap_err();
        let refused = e.downcast_ref::<reader::Refused>().expect("a refusal");
        assert!(refused.what.contains("1099511627776"), "{}", refused.what);
        assert!(LARGEST.load(Ordering::Relaxed) <= bound, "{name}");
    }
    eprintln!(
        "largest single allocation while reading the crafted files: {} bytes (bound {bound})",
        scanned_largest
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
