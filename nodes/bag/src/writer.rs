//! Writing a rosbag2 MCAP bag: `metadata.yaml` plus one or more chunked, indexed MCAP files.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use mcap::records::{MessageHeader, Metadata};

use crate::metadata::{
    BagInformation, FileInformation, Nanoseconds, NanosecondsSinceEpoch, TopicInformation,
    TopicMetadata,
};
use crate::qos;

/// MCAP profile, schema and message encodings of rosbag2 bags.
pub const MCAP_PROFILE: &str = "ros2";
pub const SCHEMA_ENCODING_MSG: &str = "ros2msg";
pub const MESSAGE_ENCODING_CDR: &str = "cdr";
/// Channel metadata keys rosbag2 writes.
pub const CHANNEL_KEY_QOS: &str = "offered_qos_profiles";
pub const CHANNEL_KEY_TYPE_HASH: &str = "topic_type_hash";
/// The MCAP metadata record rosbag2 appends at close, holding the bag's metadata YAML.
pub const MCAP_METADATA_NAME: &str = "rosbag2";
pub const MCAP_METADATA_KEY: &str = "serialized_metadata";
const LIBRARY: &str = concat!("head-bag ", env!("CARGO_PKG_VERSION"));

/// Chunk compression, as `--compression` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    #[default]
    None,
    Zstd,
}

impl std::str::FromStr for Compression {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" | "" => Ok(Compression::None),
            "zstd" => Ok(Compression::Zstd),
            other => Err(format!(
                "unknown compression {other:?} (expected zstd or none)"
            )),
        }
    }
}

#[derive(Debug, Clone)]
pub struct WriterOptions {
    pub compression: Compression,
    /// Target uncompressed chunk size; a chunk is closed when it grows past this.
    pub chunk_size_bytes: u64,
    /// A chunk is also closed when it has been open this long, which bounds what a SIGKILL can lose.
    pub max_chunk_age: Duration,
    /// Start a new MCAP file when the current one spans more than this (`--max-bag-duration`); None: never.
    pub max_file_duration: Option<Duration>,
}

/// rosbag2's MCAP plugin default chunk size.
pub const DEFAULT_CHUNK_SIZE_BYTES: u64 = 786_432;
/// Largest `chunk_size_bytes` accepted: half the reader's chunk limit
/// ([`crate::reader::MAX_CHUNK_UNCOMPRESSED_BYTES`]), the other half left for the message that makes a
/// chunk outgrow its target, so every chunk this writer makes is one the reader accepts.
pub const MAX_CHUNK_SIZE_BYTES: u64 = crate::reader::MAX_CHUNK_UNCOMPRESSED_BYTES / 2;
pub const DEFAULT_MAX_CHUNK_AGE: Duration = Duration::from_millis(500);

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            compression: Compression::None,
            chunk_size_bytes: DEFAULT_CHUNK_SIZE_BYTES,
            max_chunk_age: DEFAULT_MAX_CHUNK_AGE,
            max_file_duration: None,
        }
    }
}

/// A topic as the writer knows it, with the message definition for its schema.
#[derive(Debug, Clone)]
pub struct TopicSpec {
    pub metadata: TopicMetadata,
    /// Full `ros2msg` definition; empty when the type is unknown (the schema is then empty).
    pub definition: String,
}

impl TopicSpec {
    /// A topic of a type of the `msgs` crate; for an unknown type the schema stays empty.
    pub fn new(
        name: &str,
        type_name: &str,
        offered_qos_profiles: Vec<qos::QosProfile>,
        type_hash: &str,
    ) -> TopicSpec {
        let canonical = msgs::canonical_type_name(type_name);
        let definition = canonical
            .as_deref()
            .map(crate::types::definition_of)
            .unwrap_or_default();
        TopicSpec {
            metadata: TopicMetadata {
                name: name.to_string(),
                type_name: canonical.unwrap_or_else(|| type_name.to_string()),
                serialization_format: crate::metadata::SERIALIZATION_FORMAT.to_string(),
                offered_qos_profiles,
                type_description_hash: type_hash.to_string(),
            },
            definition,
        }
    }
}

pub type TopicId = usize;

struct TopicState {
    spec: TopicSpec,
    count: u64,
}

struct OpenFile {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// MCAP channel id of each topic added to this file so far.
    channels: BTreeMap<TopicId, u16>,
    schemas: BTreeMap<String, u16>,
    first_log_time_ns: Option<u64>,
    last_log_time_ns: u64,
    message_count: u64,
    chunk_opened: Option<Instant>,
    sequence: u32,
}

/// Writes a bag directory. Messages carry their serialized CDR bytes (with the 4-byte encapsulation header).
pub struct BagWriter {
    dir: PathBuf,
    bag_name: String,
    options: WriterOptions,
    topics: Vec<TopicState>,
    file: Option<OpenFile>,
    finished_files: Vec<FileInformation>,
    next_file_index: usize,
}

impl BagWriter {
    /// Creates `dir` (which must not exist yet, as with `ros2 bag record -o`).
    pub fn create(dir: &Path, options: WriterOptions) -> Result<BagWriter> {
        if dir.exists() {
            bail!("output folder {} already exists", dir.display());
        }
        if options.chunk_size_bytes > MAX_CHUNK_SIZE_BYTES {
            bail!(
                "chunk size {} is more than the {MAX_CHUNK_SIZE_BYTES} bytes a chunk may have",
                options.chunk_size_bytes
            );
        }
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let bag_name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "rosbag2".to_string());
        Ok(BagWriter {
            dir: dir.to_path_buf(),
            bag_name,
            options,
            topics: Vec::new(),
            file: None,
            finished_files: Vec::new(),
            next_file_index: 0,
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    pub fn add_topic(&mut self, spec: TopicSpec) -> TopicId {
        self.topics.push(TopicState { spec, count: 0 });
        self.topics.len() - 1
    }

    /// Records that a later writer of the topic offers another QoS profile (kept in `metadata.yaml`;
    /// channels already written to a file keep the profiles they had).
    pub fn add_offered_profile(&mut self, id: TopicId, profile: qos::QosProfile) {
        if let Some(t) = self.topics.get_mut(id) {
            if !t.spec.metadata.offered_qos_profiles.contains(&profile) {
                t.spec.metadata.offered_qos_profiles.push(profile);
            }
        }
    }

    pub fn options(&self) -> &WriterOptions {
        &self.options
    }

    /// Closes the open chunk if it has been open for `age` or more (called when no messages arrive,
    /// so a quiet topic's last messages also reach the disk in time).
    pub fn flush_if_older_than(&mut self, age: Duration) -> Result<()> {
        let old = self
            .file
            .as_ref()
            .and_then(|f| f.chunk_opened)
            .is_some_and(|t| t.elapsed() >= age);
        if old {
            self.flush()?;
        }
        Ok(())
    }

    pub fn topic(&self, id: TopicId) -> &TopicSpec {
        &self.topics[id].spec
    }

    fn open_file(&mut self) -> Result<OpenFile> {
        let name = format!("{}_{}.mcap", self.bag_name, self.next_file_index);
        self.next_file_index += 1;
        let path = self.dir.join(&name);
        let f = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let opts = mcap::WriteOptions::new()
            .profile(MCAP_PROFILE)
            .library(LIBRARY)
            .compression(match self.options.compression {
                Compression::None => None,
                Compression::Zstd => Some(mcap::Compression::Zstd),
            })
            .chunk_size(Some(self.options.chunk_size_bytes));
        let writer = opts
            .create(BufWriter::with_capacity(1 << 20, f))
            .with_context(|| format!("starting {}", path.display()))?;
        Ok(OpenFile {
            path,
            writer,
            channels: BTreeMap::new(),
            schemas: BTreeMap::new(),
            first_log_time_ns: None,
            last_log_time_ns: 0,
            message_count: 0,
            chunk_opened: None,
            sequence: 0,
        })
    }

    fn channel_for(file: &mut OpenFile, id: TopicId, spec: &TopicSpec) -> Result<u16> {
        if let Some(c) = file.channels.get(&id) {
            return Ok(*c);
        }
        let type_name = &spec.metadata.type_name;
        let schema_id = match file.schemas.get(type_name) {
            Some(s) => *s,
            None => {
                let s = file.writer.add_schema(
                    type_name,
                    SCHEMA_ENCODING_MSG,
                    spec.definition.as_bytes(),
                )?;
                file.schemas.insert(type_name.clone(), s);
                s
            }
        };
        let mut meta = BTreeMap::new();
        meta.insert(
            CHANNEL_KEY_QOS.to_string(),
            qos::profiles_to_yaml_string(&spec.metadata.offered_qos_profiles),
        );
        meta.insert(
            CHANNEL_KEY_TYPE_HASH.to_string(),
            spec.metadata.type_description_hash.clone(),
        );
        let c =
            file.writer
                .add_channel(schema_id, &spec.metadata.name, MESSAGE_ENCODING_CDR, &meta)?;
        file.channels.insert(id, c);
        Ok(c)
    }

    /// Appends one message. `log_time_ns` is the receive time (ns since the epoch), `publish_time_ns` the
    /// writer's source time.
    pub fn write(
        &mut self,
        id: TopicId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<()> {
        if id >= self.topics.len() {
            bail!("topic id {id} was never added");
        }
        if let (Some(limit), Some(file)) = (self.options.max_file_duration, &self.file) {
            if let Some(first) = file.first_log_time_ns {
                if log_time_ns.saturating_sub(first) >= limit.as_nanos() as u64 {
                    self.close_file()?;
                }
            }
        }
        if self.file.is_none() {
            self.file = Some(self.open_file()?);
        }
        let file = self.file.as_mut().expect("opened above");
        let channel_id = Self::channel_for(file, id, &self.topics[id].spec)?;
        file.writer.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence: file.sequence,
                log_time: log_time_ns,
                publish_time: publish_time_ns,
            },
            data,
        )?;
        file.sequence = file.sequence.wrapping_add(1);
        file.first_log_time_ns = Some(
            file.first_log_time_ns
                .map_or(log_time_ns, |t| t.min(log_time_ns)),
        );
        file.last_log_time_ns = file.last_log_time_ns.max(log_time_ns);
        file.message_count += 1;
        self.topics[id].count += 1;
        let opened = *file.chunk_opened.get_or_insert_with(Instant::now);
        if opened.elapsed() >= self.options.max_chunk_age {
            self.flush()?;
        }
        Ok(())
    }

    /// Closes the open chunk and hands it to the OS, so it survives the process being killed.
    pub fn flush(&mut self) -> Result<()> {
        if let Some(file) = self.file.as_mut() {
            file.writer
                .flush()
                .with_context(|| format!("flushing {}", file.path.display()))?;
            file.chunk_opened = None;
        }
        Ok(())
    }

    fn close_file(&mut self) -> Result<()> {
        let Some(mut file) = self.file.take() else {
            return Ok(());
        };
        let info = self.file_info(&file);
        // rosbag2 stores the bag's metadata in each file too, so a lone MCAP file still says what it is.
        let mut snapshot = self.information();
        snapshot.files.push(info.clone());
        snapshot.relative_file_paths.push(info.path.clone());
        let mut md = BTreeMap::new();
        md.insert(MCAP_METADATA_KEY.to_string(), snapshot.to_yaml()?);
        file.writer.write_metadata(&Metadata {
            name: MCAP_METADATA_NAME.to_string(),
            metadata: md,
        })?;
        file.writer
            .finish()
            .with_context(|| format!("finishing {}", file.path.display()))?;
        let mut inner = file.writer.into_inner();
        std::io::Write::flush(&mut inner)?;
        // On disk before the file counts as closed: a power cut after `record` has ended must not lose
        // a bag it reported as written.
        inner
            .get_ref()
            .sync_all()
            .with_context(|| format!("syncing {}", file.path.display()))?;
        self.finished_files.push(info);
        // Keep metadata.yaml current at every split, so a killed recording still describes its closed files.
        self.information().write(&self.dir)?;
        Ok(())
    }

    fn file_info(&self, file: &OpenFile) -> FileInformation {
        let start = file.first_log_time_ns.unwrap_or(0);
        FileInformation {
            path: file
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
            starting_time: NanosecondsSinceEpoch {
                nanoseconds_since_epoch: start,
            },
            duration: Nanoseconds {
                nanoseconds: file.last_log_time_ns.saturating_sub(start),
            },
            message_count: file.message_count,
        }
    }

    /// The bag's metadata as of now (closed files only).
    pub fn information(&self) -> BagInformation {
        let mut info = BagInformation::empty();
        // Chunk compression lives inside MCAP (like rosbag2's storage presets), so the rosbag2-level
        // compression_format/compression_mode stay empty: readers must not decompress messages again.
        info.topics_with_message_count = self
            .topics
            .iter()
            .map(|t| TopicInformation {
                topic_metadata: t.spec.metadata.clone(),
                message_count: t.count,
            })
            .collect();
        info.files = self.finished_files.clone();
        info.relative_file_paths = info.files.iter().map(|f| f.path.clone()).collect();
        let start = info
            .files
            .iter()
            .filter(|f| f.message_count > 0)
            .map(|f| f.starting_time.nanoseconds_since_epoch)
            .min();
        let end = info
            .files
            .iter()
            .filter(|f| f.message_count > 0)
            .map(|f| f.starting_time.nanoseconds_since_epoch + f.duration.nanoseconds)
            .max();
        if let (Some(s), Some(e)) = (start, end) {
            info.starting_time.nanoseconds_since_epoch = s;
            info.duration.nanoseconds = e - s;
        }
        info.message_count = info.files.iter().map(|f| f.message_count).sum();
        info
    }

    pub fn message_count(&self, id: TopicId) -> u64 {
        self.topics[id].count
    }

    /// Closes the last file and writes `metadata.yaml`; returns what was written.
    pub fn finish(mut self) -> Result<BagInformation> {
        self.close_file()?;
        let info = self.information();
        info.write(&self.dir)?;
        Ok(info)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reader::{scan_file, Flow};

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("bag-writer-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn splits_by_duration_and_reads_back() {
        let dir = temp_dir("split");
        let opts = WriterOptions {
            max_file_duration: Some(Duration::from_secs(1)),
            ..WriterOptions::default()
        };
        let mut w = BagWriter::create(&dir, opts).unwrap();
        let t = w.add_topic(TopicSpec::new(
            "/chatter",
            "std_msgs/msg/String",
            vec![qos::QosProfile::default()],
            "",
        ));
        let start = 1_000_000_000_000u64;
        let step = 250_000_000u64;
        for i in 0..10u64 {
            let bytes = msgs::cdr::to_bytes(&msgs::std_msgs::msg::String {
                data: format!("m{i}"),
            })
            .unwrap();
            w.write(t, start + i * step, start + i * step, &bytes)
                .unwrap();
        }
        let info = w.finish().unwrap();
        // 10 messages 0.25 s apart, a new file every second: 4 + 4 + 2.
        assert_eq!(
            info.files
                .iter()
                .map(|f| f.message_count)
                .collect::<Vec<_>>(),
            vec![4, 4, 2]
        );
        assert_eq!(info.message_count, 10);
        assert_eq!(info.duration.nanoseconds, 9 * step);
        assert_eq!(
            info.relative_file_paths[2],
            format!("{}_2.mcap", dir.file_name().unwrap().to_string_lossy())
        );
        let mut seen = Vec::new();
        for f in &info.relative_file_paths {
            let r = scan_file(&dir.join(f), |ch, m| {
                assert_eq!(ch[&m.channel_id].type_name, "std_msgs/msg/String");
                seen.push(m.log_time_ns);
                Ok(Flow::Continue)
            })
            .unwrap();
            assert!(r.complete && r.problem.is_none());
        }
        assert_eq!(seen, (0..10).map(|i| start + i * step).collect::<Vec<_>>());
        assert_eq!(BagInformation::read(&dir).unwrap(), info);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn refuses_a_chunk_size_the_reader_would_refuse() {
        let dir = temp_dir("chunk-size");
        let opts = WriterOptions {
            chunk_size_bytes: MAX_CHUNK_SIZE_BYTES + 1,
            ..WriterOptions::default()
        };
        let err = BagWriter::create(&dir, opts).err().unwrap().to_string();
        assert!(err.contains("chunk size"), "{err}");
        assert!(!dir.exists());
    }

    #[test]
    fn refuses_an_existing_folder() {
        let dir = temp_dir("exists");
        std::fs::create_dir_all(&dir).unwrap();
        let err = BagWriter::create(&dir, WriterOptions::default())
            .err()
            .unwrap()
            .to_string();
        assert!(err.contains("already exists"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
