//! Damaged bags: a flipped byte in a chunk costs that chunk only (library, `info` and `reindex`, also
//! through the `head-bag` binary); a broken record length is resynchronised; a crafted chunk size makes
//! the CLI exit with code 2 and one line naming the file and the problem.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use bag::bagdir;
use bag::reader::{self, Flow, ScanReport};
use bag::writer::{BagWriter, Compression, TopicSpec, WriterOptions};

const T0: u64 = 1_700_000_000_000_000_000;
const CHUNKS: u64 = 10;
const PER_CHUNK: u64 = 10;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("bag-damage-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn time_of(i: u64) -> u64 {
    T0 + i * 1_000_000
}

/// A bag of 100 messages in exactly 10 chunks of 10. Chunks are closed by hand (the age limit is an
/// hour), so the layout does not depend on timing.
fn ten_chunk_bag(dir: &Path, compression: Compression) -> PathBuf {
    let opts = WriterOptions {
        compression,
        max_chunk_age: Duration::from_secs(3600),
        ..WriterOptions::default()
    };
    let mut w = BagWriter::create(dir, opts).unwrap();
    let t = w.add_topic(TopicSpec::new(
        "/chatter",
        "std_msgs/msg/String",
        Vec::new(),
        "",
    ));
    for c in 0..CHUNKS {
        for k in 0..PER_CHUNK {
            let i = c * PER_CHUNK + k;
            let bytes = msgs::cdr::to_bytes(&msgs::std_msgs::msg::String {
                data: format!("message {i} of the ten-chunk bag, with some text to compress"),
            })
            .unwrap();
            w.write(t, time_of(i), time_of(i), &bytes).unwrap();
        }
        w.flush().unwrap();
    }
    let info = w.finish().unwrap();
    dir.join(&info.relative_file_paths[0])
}

/// The chunk indexes of an intact file, in file order (read with the `mcap` crate, independently of
/// this crate's reader).
fn chunk_indexes(path: &Path) -> Vec<mcap::records::ChunkIndex> {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let mut v = summary.chunk_indexes.clone();
    v.sort_by_key(|c| c.chunk_start_offset);
    v
}

fn patch(path: &Path, f: impl FnOnce(&mut Vec<u8>)) {
    let mut data = std::fs::read(path).unwrap();
    f(&mut data);
    std::fs::write(path, data).unwrap();
}

/// Flips one byte in the middle of chunk `k`'s (0-based) compressed records.
fn flip_in_chunk(path: &Path, k: usize) -> mcap::records::ChunkIndex {
    let ci = chunk_indexes(path)[k].clone();
    let at = (ci.compressed_data_offset().unwrap() + ci.compressed_size / 2) as usize;
    patch(path, |d| d[at] ^= 0x5A);
    ci
}

fn scan(path: &Path) -> (ScanReport, Vec<u64>) {
    let mut times = Vec::new();
    let r = reader::scan_file(path, |_, m| {
        times.push(m.log_time_ns);
        Ok(Flow::Continue)
    })
    .unwrap();
    (r, times)
}

/// Log times of every message except those of the 0-based chunks in `lost`.
fn all_but(lost: &[u64]) -> Vec<u64> {
    (0..CHUNKS * PER_CHUNK)
        .filter(|i| !lost.contains(&(i / PER_CHUNK)))
        .map(time_of)
        .collect()
}

fn head_bag(args: &[&std::ffi::OsStr]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_head-bag"))
        .args(args)
        .output()
        .expect("running head-bag")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn a_flipped_byte_costs_its_chunk_only_in_info_and_reindex() {
    for (name, compression) in [("plain", Compression::None), ("zstd", Compression::Zstd)] {
        let dir = temp_dir(&format!("flip-{name}"));
        let path = ten_chunk_bag(&dir, compression);
        assert_eq!(chunk_indexes(&path).len(), CHUNKS as usize);
        let intact = reader::summarize_file(&path).unwrap();
        assert!(intact.from_summary && intact.messages == 100);

        let third = flip_in_chunk(&path, 2);
        let expected = all_but(&[2]);

        // The reader: 9 of 10 chunks, exactly their messages, and the damaged one named.
        let (r, times) = scan(&path);
        assert_eq!(times, expected, "{name}");
        assert!(r.complete && r.problem.is_none(), "{name}: {r:?}");
        assert_eq!((r.chunks, r.messages), (9, 90), "{name}");
        assert_eq!(r.damaged.len(), 1, "{name}: {:?}", r.damaged);
        let d = &r.damaged[0];
        assert_eq!(d.record, "chunk");
        assert_eq!(d.chunk_number, Some(3));
        assert_eq!(d.lost_messages, Some(PER_CHUNK));
        assert_eq!(d.start, third.chunk_start_offset);
        assert_eq!(d.resumed_at, third.chunk_start_offset + third.chunk_length);
        assert_eq!(d.log_times, Some((time_of(20), time_of(29))));
        assert!(r.is_damaged());

        // `info` (library): the summary section says 100, but the data CRC fails and the scan counts 90.
        let s = bagdir::summarize(&dir).unwrap();
        assert_eq!(s.message_count, 90, "{name}");
        assert_eq!(s.topics[0].1, 90);
        let info = bagdir::info_text(&s);
        assert!(info.contains("Messages:          90\n"), "{info}");
        assert!(
            info.contains("chunk 3 at bytes")
                && info.contains("its 10 message(s) are lost")
                && info.contains(
                    "kept 9 intact chunk(s) with 90 message(s) of the 100 its summary counts"
                )
                && info.contains("reindex"),
            "{info}"
        );

        // `info` through the binary.
        let out = head_bag(&["info".as_ref(), dir.as_os_str()]);
        let stdout = text(&out.stdout);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(stdout.contains("Messages:          90\n"), "{stdout}");
        assert!(stdout.contains("WARNING: "), "{stdout}");
        for line in stdout.lines().filter(|l| l.starts_with("WARNING")) {
            eprintln!("[{name}] info: {line}");
        }

        // `reindex` through the binary: the file is rewritten from its 9 intact chunks.
        let out = head_bag(&["reindex".as_ref(), dir.as_os_str()]);
        let stdout = text(&out.stdout);
        assert!(out.status.success(), "{}", text(&out.stderr));
        assert!(
            stdout.contains("chunk 3 at bytes") && stdout.contains("rewrote"),
            "{stdout}"
        );
        for line in stdout.lines() {
            eprintln!("[{name}] reindex: {line}");
        }
        let backup = path.with_extension("mcap.damaged");
        assert!(backup.exists(), "the damaged original is kept");
        let (r, times) = scan(&path);
        assert_eq!(times, expected);
        assert!(r.complete && r.damaged.is_empty() && !r.is_damaged());
        let meta = bag::metadata::BagInformation::read(&dir).unwrap();
        assert_eq!(meta.message_count, 90);
        assert_eq!(meta.topics_with_message_count[0].message_count, 90);
        let s = bagdir::summarize(&dir).unwrap();
        assert!(s.files[0].from_summary);
        assert!(!bagdir::info_text(&s).contains("WARNING"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn a_damaged_first_chunk_keeps_its_channel_from_the_summary() {
    let dir = temp_dir("first");
    let path = ten_chunk_bag(&dir, Compression::None);
    // The schema and channel records are in chunk 1, where the topic's first message is.
    flip_in_chunk(&path, 0);
    let (r, times) = scan(&path);
    assert_eq!(times, all_but(&[0]));
    assert_eq!(r.orphaned_messages, 0);
    assert_eq!(r.channels.values().next().unwrap().topic, "/chatter");
    let rep = bagdir::reindex(&dir).unwrap();
    assert_eq!(rep.information.message_count, 90);
    assert_eq!(
        rep.information.topics_with_message_count[0]
            .topic_metadata
            .type_name,
        "std_msgs/msg/String"
    );
    let (r, times) = scan(&path);
    assert_eq!(times, all_but(&[0]));
    assert!(!r.is_damaged());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn without_a_summary_a_lost_channel_declaration_is_reported() {
    let dir = temp_dir("orphans");
    let path = ten_chunk_bag(&dir, Compression::None);
    let chunks = chunk_indexes(&path);
    flip_in_chunk(&path, 0);
    // Cut in chunk 5: no footer, no summary to take the channel from.
    let cut = (chunks[4].chunk_start_offset + chunks[4].chunk_length / 2) as usize;
    patch(&path, |d| d.truncate(cut));
    let (r, times) = scan(&path);
    assert!(times.is_empty());
    assert!(!r.complete && r.problem.is_some());
    assert_eq!(
        r.orphaned_messages, 30,
        "chunks 2..4 are intact but their channel is unknown"
    );
    assert!(r
        .damage_lines()
        .iter()
        .any(|l| l.contains("30 message(s) are on channels whose declaration")));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn damage_and_a_truncated_tail_together() {
    let dir = temp_dir("damage-and-cut");
    let path = ten_chunk_bag(&dir, Compression::Zstd);
    let chunks = chunk_indexes(&path);
    flip_in_chunk(&path, 2);
    let cut = (chunks[4].chunk_start_offset + chunks[4].chunk_length / 2) as usize;
    patch(&path, |d| d.truncate(cut));
    let (r, times) = scan(&path);
    // Chunks 1, 2 and 4 survive; 3 is damaged, 5 is cut, the rest is gone.
    assert_eq!(times, all_but(&[2, 4, 5, 6, 7, 8, 9]));
    assert!(!r.complete && r.loss_summary().is_some());
    assert_eq!(r.damaged.len(), 1);
    assert_eq!(r.damaged[0].chunk_number, Some(3));
    let rep = bagdir::reindex(&dir).unwrap();
    assert_eq!(rep.information.message_count, 30);
    assert!(path.with_extension("mcap.truncated").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn broken_record_lengths_are_resynchronised() {
    // (what to do to chunk 3's record, chunks whose messages are lost)
    type Damage = fn(&mut Vec<u8>, &mcap::records::ChunkIndex);
    let cases: [(&str, Damage, &[u64]); 4] = [
        // Record length too long but inside the file: the chunk's own size frames it; nothing lost.
        (
            "longer",
            |d, ci| {
                let at = ci.chunk_start_offset as usize + 1;
                let len = u64::from_le_bytes(d[at..at + 8].try_into().unwrap()) + 1000;
                d[at..at + 8].copy_from_slice(&len.to_le_bytes());
            },
            &[],
        ),
        // Record length past the end of the file: the same.
        (
            "past the end",
            |d, ci| {
                let at = ci.chunk_start_offset as usize + 1;
                d[at..at + 8].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
            },
            &[],
        ),
        // The chunk's compressed size is wrong: the record length frames it; the chunk is lost.
        (
            "compressed size",
            |d, ci| {
                let at = (ci.compressed_data_offset().unwrap() - 8) as usize;
                let len = u64::from_le_bytes(d[at..at + 8].try_into().unwrap()) - 7;
                d[at..at + 8].copy_from_slice(&len.to_le_bytes());
            },
            &[2],
        ),
        // Opcode and length destroyed: resynchronised on the next intact chunk.
        (
            "prefix",
            |d, ci| {
                let at = ci.chunk_start_offset as usize;
                d[at..at + 9].fill(0xFF);
            },
            &[2],
        ),
    ];
    for (name, damage, lost) in cases {
        let dir = temp_dir("reframe");
        let path = ten_chunk_bag(&dir, Compression::None);
        let ci = chunk_indexes(&path)[2].clone();
        patch(&path, |d| damage(d, &ci));
        let (r, times) = scan(&path);
        assert_eq!(times, all_but(lost), "{name}: {:?}", r.damaged);
        assert!(r.complete, "{name}");
        assert_eq!(r.damaged.len(), 1, "{name}: {:?}", r.damaged);
        assert_eq!(r.damaged[0].start, ci.chunk_start_offset, "{name}");
        if lost.is_empty() {
            assert_eq!(r.damaged[0].lost_messages, Some(0), "{name}");
        }
        let rep = bagdir::reindex(&dir).unwrap();
        assert_eq!(rep.information.message_count, times.len() as u64, "{name}");
        let (r, again) = scan(&path);
        assert_eq!(again, times, "{name}");
        assert!(!r.is_damaged(), "{name}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

/// An MCAP file with one chunk of `compression`, written by the `mcap` crate, whose chunk header is
/// then made to announce `uncompressed_size` bytes.
fn crafted_chunk_file(path: &Path, compression: mcap::Compression, uncompressed_size: u64) {
    let f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(compression))
        .create(f)
        .unwrap();
    let schema = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
        .unwrap();
    let ch = w
        .add_channel(schema, "/chatter", "cdr", &Default::default())
        .unwrap();
    for i in 0..5u64 {
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: i as u32,
            log_time: time_of(i),
            publish_time: time_of(i),
        };
        w.write_to_known_channel(&header, b"\0\x01\0\0\x06\0\0\0hello\0")
            .unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let ci = chunk_indexes(path)[0].clone();
    // Chunk body: message start time, message end time, then the uncompressed size.
    let at = ci.chunk_start_offset as usize + 9 + 16;
    patch(path, |d| {
        d[at..at + 8].copy_from_slice(&uncompressed_size.to_le_bytes())
    });
}

#[test]
fn a_crafted_chunk_size_is_refused_with_exit_code_2_and_one_line() {
    for (name, compression) in [
        ("lz4", mcap::Compression::Lz4),
        ("zstd", mcap::Compression::Zstd),
    ] {
        let dir = temp_dir(&format!("crafted-{name}"));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("crafted_0.mcap");
        crafted_chunk_file(&file, compression, 1 << 40);

        let err = reader::summarize_file(&file).unwrap_err();
        assert!(err.downcast_ref::<reader::Refused>().is_some(), "{err:#}");
        assert_eq!(bag::cli::exit_code(&err), 2);

        for verb in ["info", "reindex"] {
            for target in [dir.as_os_str(), file.as_os_str()] {
                let out = head_bag(&[verb.as_ref(), target]);
                let stderr = text(&out.stderr);
                assert_eq!(out.status.code(), Some(2), "{verb} {name}: {stderr}");
                let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
                assert_eq!(lines.len(), 1, "{verb} {name}: one line, got {stderr:?}");
                let line = lines[0];
                assert!(
                    line.contains(&file.display().to_string())
                        && line.contains("1099511627776")
                        && line.contains("MAX_CHUNK_UNCOMPRESSED_BYTES")
                        && !line.contains("panicked"),
                    "{line}"
                );
                eprintln!("[{name}] {verb}: exit {:?}: {line}", out.status.code());
                if verb == "reindex" && target == dir.as_os_str() {
                    // Refused before anything was written.
                    let names: Vec<String> = std::fs::read_dir(&dir)
                        .unwrap()
                        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                        .collect();
                    assert_eq!(names, vec!["crafted_0.mcap".to_string()]);
                }
            }
        }

        // Within the limit the same lie is a damaged chunk (it decompresses to far less), not a refusal.
        crafted_chunk_file(&file, compression, reader::MAX_CHUNK_UNCOMPRESSED_BYTES);
        let (r, times) = scan(&file);
        assert!(times.is_empty() && r.complete);
        assert_eq!(r.damaged.len(), 1);
        assert!(
            r.damaged[0].reason.contains("its header says 1073741824"),
            "{:?}",
            r.damaged
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
