//! Property test of the MCAP scanner (issue #19): a bag with bytes flipped, record lengths inflated, pieces
//! cut or inserted is read as far as it can be (`info`, `reindex`, `play` all scan with it), never panics,
//! and never holds more than its documented buffers beyond the file.

use std::path::Path;
use std::time::Duration;

use bag::reader::{self, Flow, CHUNK_PREALLOC_MAX_BYTES};
use bag::writer::{BagWriter, Compression, TopicSpec, WriterOptions};
use hostile_input::{cases, damaged, metered, runner, MeteredAllocator};
use proptest::prelude::*;

#[global_allocator]
static ALLOCATOR: MeteredAllocator = MeteredAllocator;

/// MCAP's record and field lengths are 8 bytes.
const MCAP_LENGTH_BYTES: usize = 8;

/// A three-chunk bag of 15 messages on two topics, as bytes.
fn small_bag(compression: Compression) -> Vec<u8> {
    let dir = std::env::temp_dir().join(format!(
        "bag-properties-{compression:?}-{}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&dir);
    let opts = WriterOptions {
        compression,
        max_chunk_age: Duration::from_secs(3600),
        ..WriterOptions::default()
    };
    let mut w = BagWriter::create(&dir, opts).unwrap();
    let text = w.add_topic(TopicSpec::new(
        "/chatter",
        "std_msgs/msg/String",
        Vec::new(),
        "",
    ));
    let flag = w.add_topic(TopicSpec::new(
        "/estop",
        "std_msgs/msg/Bool",
        Vec::new(),
        "",
    ));
    for chunk in 0..3u64 {
        for k in 0..5u64 {
            let t = 1_700_000_000_000_000_000 + (chunk * 5 + k) * 1_000_000;
            let bytes = msgs::cdr::to_bytes(&msgs::std_msgs::msg::String {
                data: format!("message {k} of chunk {chunk}"),
            })
            .unwrap();
            w.write(text, t, t, &bytes).unwrap();
            let b = msgs::cdr::to_bytes(&msgs::std_msgs::msg::Bool { data: k % 2 == 0 }).unwrap();
            w.write(flag, t, t, &b).unwrap();
        }
        w.flush().unwrap();
    }
    let info = w.finish().unwrap();
    let bytes = std::fs::read(dir.join(&info.relative_file_paths[0])).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    bytes
}

/// What one scan may hold beyond the file: a chunk's preallocated buffer and its decompression, a copy of the
/// file's size for records, and small tables.
fn memory_bound_bytes(n: usize) -> usize {
    2 * CHUNK_PREALLOC_MAX_BYTES + 64 * n + (1 << 20)
}

fn damaged_bags_scan_without_panic(compression: Compression) {
    let valid = small_bag(compression);
    // The intact bag first: every message is read.
    let mut read = 0;
    reader::scan_bytes(Path::new("intact.mcap"), &valid, |_, _| {
        read += 1;
        Ok(Flow::Continue)
    })
    .unwrap();
    assert_eq!(read, 30);
    let mut runner = runner(&format!("mcap scan {compression:?}"), cases());
    runner
        .run(&damaged(valid, MCAP_LENGTH_BYTES), |bytes| {
            let (report, peak) = metered(|| {
                reader::scan_bytes(Path::new("damaged.mcap"), &bytes, |_, m| {
                    // The visitor sees only messages whose bytes lie inside the file.
                    std::hint::black_box(m.data.len());
                    Ok(Flow::Continue)
                })
            });
            let bound = memory_bound_bytes(bytes.len());
            prop_assert!(
                peak <= bound,
                "scanning {} bytes held {peak} (bound {bound})",
                bytes.len()
            );
            // No claim on the count: a chunk whose CRC field is zeroed (MCAP's "not computed") and whose
            // damaged zstd bytes still decode is read as written, and did yield a 31st message here (seed 19,
            // 100 000 cases). The chunk CRC, checked whenever it is set, is what protects a message's content.
            drop(report);
            Ok(())
        })
        .unwrap();
}

#[test]
fn a_damaged_uncompressed_bag_is_scanned_without_panic_or_unbounded_memory() {
    damaged_bags_scan_without_panic(Compression::None);
}

#[test]
fn a_damaged_zstd_bag_is_scanned_without_panic_or_unbounded_memory() {
    damaged_bags_scan_without_panic(Compression::Zstd);
}
