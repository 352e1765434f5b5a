//! A bag directory as a whole: its files, `info`, and `reindex` (repair after a crash).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::metadata::{
    BagInformation, FileInformation, Nanoseconds, NanosecondsSinceEpoch, TopicInformation,
    TopicMetadata, METADATA_FILE,
};
use crate::reader::{self, ChannelInfo, Flow, ScanReport};

/// Suffix given to a truncated MCAP file when `reindex` rewrites it (the original is kept, nothing is lost).
pub const TRUNCATED_BACKUP_SUFFIX: &str = "truncated";
/// Suffix given to a file that was closed properly but has damaged chunks, when `reindex` rewrites it.
pub const DAMAGED_BACKUP_SUFFIX: &str = "damaged";

/// The MCAP files of a bag, in recording order: those `metadata.yaml` names, then any others in the folder
/// (a recording killed before it wrote `metadata.yaml` leaves only files).
pub fn bag_files(dir: &Path, info: Option<&BagInformation>) -> Result<Vec<PathBuf>> {
    if !dir.is_dir() {
        if dir.extension().is_some_and(|e| e == "mcap") && dir.is_file() {
            return Ok(vec![dir.to_path_buf()]);
        }
        bail!("{} is not a bag folder", dir.display());
    }
    let mut files: Vec<PathBuf> = Vec::new();
    if let Some(info) = info {
        for rel in &info.relative_file_paths {
            let p = dir.join(rel);
            if p.exists() {
                files.push(p);
            } else {
                log::warn!("{} lists {rel}, which is missing", METADATA_FILE);
            }
        }
    }
    let mut others: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("listing {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap") && !files.contains(p))
        .collect();
    // `<bag>_<index>.mcap`: order by index, not by text ("_10" after "_9").
    others.sort_by_key(|p| {
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let index = stem
            .rsplit('_')
            .next()
            .and_then(|i| i.parse::<u64>().ok())
            .unwrap_or(u64::MAX);
        (index, stem)
    });
    files.extend(others);
    if files.is_empty() {
        bail!("{} holds no MCAP files", dir.display());
    }
    Ok(files)
}

/// `metadata.yaml` if present and readable; a problem with it is reported, not fatal (the files say it all).
pub fn read_metadata(dir: &Path) -> Option<BagInformation> {
    if !dir.join(METADATA_FILE).exists() {
        return None;
    }
    match BagInformation::read(dir) {
        Ok(i) => Some(i),
        Err(e) => {
            log::warn!("ignoring {}: {e:#}", dir.join(METADATA_FILE).display());
            None
        }
    }
}

/// Per-topic totals over a bag's files.
#[derive(Debug, Clone)]
pub struct BagSummary {
    pub dir: PathBuf,
    pub files: Vec<ScanReport>,
    pub metadata: Option<BagInformation>,
    /// (topic, type) → (channel info of the first file that had it, count)
    pub topics: Vec<(ChannelInfo, u64)>,
    pub message_count: u64,
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub size_bytes: u64,
}

impl BagSummary {
    pub fn truncated_files(&self) -> impl Iterator<Item = &ScanReport> {
        self.files.iter().filter(|f| !f.complete)
    }

    /// Files that lost something: truncated, or with damaged records stepped over.
    pub fn damaged_files(&self) -> impl Iterator<Item = &ScanReport> {
        self.files.iter().filter(|f| f.is_damaged())
    }

    /// Every line saying what a file lost (damaged chunks, a truncated tail), file by file.
    pub fn loss_lines(&self) -> Vec<String> {
        let mut lines = Vec::new();
        for f in self.damaged_files() {
            lines.extend(f.damage_lines());
            lines.extend(f.loss_summary());
        }
        lines
    }
}

/// Reads what a bag holds from its files (summary sections where present, full scans of damaged files).
pub fn summarize(dir: &Path) -> Result<BagSummary> {
    let metadata = read_metadata(dir);
    let paths = bag_files(dir, metadata.as_ref())?;
    let mut files = Vec::new();
    for p in &paths {
        files.push(reader::summarize_file(p)?);
    }
    let mut topics: Vec<(ChannelInfo, u64)> = Vec::new();
    let mut index: BTreeMap<(String, String), usize> = BTreeMap::new();
    for f in &files {
        for (id, ch) in &f.channels {
            let key = (ch.topic.clone(), ch.type_name.clone());
            let slot = *index.entry(key).or_insert_with(|| {
                topics.push((ch.clone(), 0));
                topics.len() - 1
            });
            topics[slot].1 += f.counts.get(id).copied().unwrap_or(0);
        }
    }
    let size_bytes = paths
        .iter()
        .filter_map(|p| std::fs::metadata(p).ok())
        .map(|m| m.len())
        .sum();
    Ok(BagSummary {
        dir: dir.to_path_buf(),
        message_count: files.iter().map(|f| f.messages).sum(),
        start_ns: files.iter().filter_map(|f| f.first_log_time_ns).min(),
        end_ns: files.iter().filter_map(|f| f.last_log_time_ns).max(),
        files,
        metadata,
        topics,
        size_bytes,
    })
}

fn human_size(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut v = bytes as f64;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    format!("{v:.1} {}", UNITS[u])
}

fn format_time(ns: u64) -> String {
    let secs = (ns / 1_000_000_000) as i64;
    let nanos = (ns % 1_000_000_000) as u32;
    let when = chrono::DateTime::from_timestamp(secs, nanos)
        .map(|t| t.format("%b %e %Y %H:%M:%S%.9f").to_string())
        .unwrap_or_default();
    format!("{when} ({secs}.{nanos:09})")
}

/// The text `headctl bag info` prints, laid out like `ros2 bag info`.
pub fn info_text(s: &BagSummary) -> String {
    let mut out = String::new();
    let names: Vec<String> = s
        .files
        .iter()
        .map(|f| {
            f.path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        })
        .collect();
    let _ = writeln!(
        out,
        "Files:             {}",
        names.join("\n                   ")
    );
    let _ = writeln!(out, "Bag size:          {}", human_size(s.size_bytes));
    let _ = writeln!(out, "Storage id:        mcap");
    if let Some(m) = &s.metadata {
        if !m.ros_distro.is_empty() {
            let _ = writeln!(out, "ROS Distro:        {}", m.ros_distro);
        }
    }
    let (start, end) = (s.start_ns.unwrap_or(0), s.end_ns.unwrap_or(0));
    let duration = end.saturating_sub(start);
    let _ = writeln!(
        out,
        "Duration:          {}.{:09}s",
        duration / 1_000_000_000,
        duration % 1_000_000_000
    );
    let _ = writeln!(out, "Start:             {}", format_time(start));
    let _ = writeln!(out, "End:               {}", format_time(end));
    let _ = writeln!(out, "Messages:          {}", s.message_count);
    let mut first = true;
    for (ch, count) in &s.topics {
        let label = if first {
            "Topic information: "
        } else {
            "                   "
        };
        first = false;
        let _ = writeln!(
            out,
            "{label}Topic: {} | Type: {} | Count: {} | Serialization Format: {}",
            ch.topic,
            if ch.type_name.is_empty() {
                "(no schema)"
            } else {
                &ch.type_name
            },
            count,
            ch.message_encoding
        );
    }
    if s.topics.is_empty() {
        let _ = writeln!(out, "Topic information: ");
    }
    let _ = writeln!(out, "Service:           0");
    let _ = writeln!(out, "Service information: ");
    for f in s.damaged_files() {
        for line in f.damage_lines() {
            let _ = writeln!(out, "WARNING: {line}");
        }
        if let Some(loss) = f.loss_summary() {
            let _ = writeln!(out, "WARNING: {loss}");
        }
        let _ = writeln!(
            out,
            "WARNING: run `headctl bag reindex {}` to rewrite {} from what is intact (the original is kept).",
            s.dir.display(),
            f.path.display()
        );
    }
    for f in s.files.iter().filter(|f| f.skipped_records > 0) {
        let _ = writeln!(
            out,
            "NOTE: {}: skipped {} record(s) of kinds a rosbag2 data section does not hold.",
            f.path.display(),
            f.skipped_records
        );
    }
    if s.metadata.is_none() {
        let _ = writeln!(
            out,
            "NOTE: {} is missing or unreadable; figures come from the MCAP files.",
            METADATA_FILE
        );
    }
    out
}

/// What `reindex` did.
#[derive(Debug, Clone)]
pub struct ReindexReport {
    pub rewritten: Vec<(PathBuf, PathBuf, ScanReport)>,
    pub information: BagInformation,
}

/// Rebuilds a damaged bag: every truncated MCAP file, and every file with damaged chunks, is rewritten
/// from its intact chunks with a fresh summary section (the original is kept beside it as
/// `<file>.truncated` or `<file>.damaged`), and `metadata.yaml` is regenerated from the files.
pub fn reindex(dir: &Path) -> Result<ReindexReport> {
    let old = read_metadata(dir);
    let paths = bag_files(dir, None)?;
    let mut rewritten = Vec::new();
    let mut files_info = Vec::new();
    let mut topics: Vec<TopicInformation> = Vec::new();
    // Every file is read before any is rewritten, so a file the reader refuses stops the repair before
    // anything was changed.
    let reports = paths
        .iter()
        .map(|p| reader::summarize_file(p))
        .collect::<Result<Vec<_>>>()?;
    for (path, mut report) in paths.iter().zip(reports) {
        if report.is_damaged() {
            let suffix = if report.complete {
                DAMAGED_BACKUP_SUFFIX
            } else {
                TRUNCATED_BACKUP_SUFFIX
            };
            let backup = path.with_extension(format!("mcap.{suffix}"));
            if backup.exists() {
                bail!(
                    "{} exists already; move it away before reindexing again",
                    backup.display()
                );
            }
            let tmp = path.with_extension("mcap.reindex-tmp");
            report = rewrite_complete_part(path, &tmp)?;
            std::fs::rename(path, &backup)
                .with_context(|| format!("keeping the original as {}", backup.display()))?;
            std::fs::rename(&tmp, path)
                .with_context(|| format!("installing {}", path.display()))?;
            if let Some(parent) = path.parent() {
                crate::metadata::sync_dir(parent);
            }
            rewritten.push((path.clone(), backup, report.clone()));
        }
        let start = report.first_log_time_ns.unwrap_or(0);
        files_info.push(FileInformation {
            path: path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            starting_time: NanosecondsSinceEpoch {
                nanoseconds_since_epoch: start,
            },
            duration: Nanoseconds {
                nanoseconds: report.last_log_time_ns.unwrap_or(0).saturating_sub(start),
            },
            message_count: report.messages,
        });
        for (id, ch) in &report.channels {
            let count = report.counts.get(id).copied().unwrap_or(0);
            match topics.iter_mut().find(|t| {
                t.topic_metadata.name == ch.topic && t.topic_metadata.type_name == ch.type_name
            }) {
                Some(t) => t.message_count += count,
                None => topics.push(TopicInformation {
                    topic_metadata: TopicMetadata {
                        name: ch.topic.clone(),
                        type_name: ch.type_name.clone(),
                        serialization_format: ch.message_encoding.clone(),
                        offered_qos_profiles: ch.offered_qos_profiles.clone(),
                        type_description_hash: ch.type_hash.clone(),
                    },
                    message_count: count,
                }),
            }
        }
    }
    let mut info = BagInformation::empty();
    if let Some(old) = &old {
        info.ros_distro = old.ros_distro.clone();
        info.custom_data = old.custom_data.clone();
        // Keep what the old metadata knew that the files cannot say (e.g. a writer's rosbag2-level
        // compression), but every count and time comes from the files.
        info.compression_format = old.compression_format.clone();
        info.compression_mode = old.compression_mode.clone();
    }
    info.topics_with_message_count = topics;
    info.relative_file_paths = files_info.iter().map(|f| f.path.clone()).collect();
    info.message_count = files_info.iter().map(|f| f.message_count).sum();
    let with_msgs: Vec<&FileInformation> =
        files_info.iter().filter(|f| f.message_count > 0).collect();
    if let (Some(s), Some(e)) = (
        with_msgs
            .iter()
            .map(|f| f.starting_time.nanoseconds_since_epoch)
            .min(),
        with_msgs
            .iter()
            .map(|f| f.starting_time.nanoseconds_since_epoch + f.duration.nanoseconds)
            .max(),
    ) {
        info.starting_time.nanoseconds_since_epoch = s;
        info.duration.nanoseconds = e - s;
    }
    info.files = files_info;
    info.write(dir)?;
    Ok(ReindexReport {
        rewritten,
        information: info,
    })
}

/// Copies the complete part of `src` into a new, properly closed MCAP file `dst`.
fn rewrite_complete_part(src: &Path, dst: &Path) -> Result<ScanReport> {
    let f = std::fs::File::create(dst).with_context(|| format!("creating {}", dst.display()))?;
    let mut w = mcap::WriteOptions::new()
        .profile(crate::writer::MCAP_PROFILE)
        .library(concat!("head-bag reindex ", env!("CARGO_PKG_VERSION")))
        .chunk_size(Some(crate::writer::DEFAULT_CHUNK_SIZE_BYTES))
        .create(std::io::BufWriter::with_capacity(1 << 20, f))?;
    let mut channel_map: BTreeMap<u16, u16> = BTreeMap::new();
    let mut schema_map: BTreeMap<(String, String), u16> = BTreeMap::new();
    let report = reader::scan_file(src, |channels, m| {
        let out_channel = match channel_map.get(&m.channel_id) {
            Some(c) => *c,
            None => {
                let ch = channels.get(&m.channel_id).ok_or_else(|| {
                    reader::CallbackError(format!("message on undeclared channel {}", m.channel_id))
                })?;
                let schema_id = if ch.type_name.is_empty() {
                    0
                } else {
                    let key = (ch.type_name.clone(), ch.schema_encoding.clone());
                    match schema_map.get(&key) {
                        Some(s) => *s,
                        None => {
                            let s = w.add_schema(
                                &ch.type_name,
                                &ch.schema_encoding,
                                ch.definition.as_bytes(),
                            )?;
                            schema_map.insert(key, s);
                            s
                        }
                    }
                };
                let mut meta = BTreeMap::new();
                meta.insert(
                    crate::writer::CHANNEL_KEY_QOS.to_string(),
                    crate::qos::profiles_to_yaml_string(&ch.offered_qos_profiles),
                );
                meta.insert(
                    crate::writer::CHANNEL_KEY_TYPE_HASH.to_string(),
                    ch.type_hash.clone(),
                );
                let c = w.add_channel(schema_id, &ch.topic, &ch.message_encoding, &meta)?;
                channel_map.insert(m.channel_id, c);
                c
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: out_channel,
                sequence: m.sequence,
                log_time: m.log_time_ns,
                publish_time: m.publish_time_ns,
            },
            m.data,
        )?;
        Ok(Flow::Continue)
    })?;
    w.finish()
        .with_context(|| format!("finishing {}", dst.display()))?;
    let mut inner = w.into_inner();
    std::io::Write::flush(&mut inner)?;
    inner
        .get_ref()
        .sync_all()
        .with_context(|| format!("syncing {}", dst.display()))?;
    Ok(report)
}
