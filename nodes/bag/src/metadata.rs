//! `metadata.yaml`, the rosbag2 bag description (`rosbag2_bagfile_information`), version 9 as Jazzy writes it.

use std::path::Path;

use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};

use crate::qos::{self, QosProfile};

/// The metadata version Jazzy's rosbag2 writes.
pub const METADATA_VERSION: u32 = 9;
pub const METADATA_FILE: &str = "metadata.yaml";
pub const STORAGE_IDENTIFIER: &str = "mcap";
pub const SERIALIZATION_FORMAT: &str = "cdr";
pub const ROS_DISTRO: &str = "jazzy";
/// Largest `metadata.yaml` read (16 MiB). The file is untrusted input; a real one is a few hundred bytes
/// per topic and file, so even thousands of topics and files stay far below this.
pub const MAX_METADATA_BYTES: u64 = 16 << 20;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Nanoseconds {
    pub nanoseconds: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct NanosecondsSinceEpoch {
    pub nanoseconds_since_epoch: u64,
}

/// What a bag knows about one topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicMetadata {
    pub name: String,
    /// `pkg/msg/Name`.
    pub type_name: String,
    pub serialization_format: String,
    pub offered_qos_profiles: Vec<QosProfile>,
    /// `RIHS01_<sha256>` as the publisher announced it, or empty when not known.
    pub type_description_hash: String,
}

#[derive(Serialize, Deserialize)]
struct TopicMetadataYaml {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    #[serde(default = "cdr")]
    serialization_format: String,
    #[serde(default)]
    offered_qos_profiles: serde_yaml::Value,
    #[serde(default)]
    type_description_hash: String,
}

fn cdr() -> String {
    SERIALIZATION_FORMAT.to_string()
}

impl Serialize for TopicMetadata {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        TopicMetadataYaml {
            name: self.name.clone(),
            type_name: self.type_name.clone(),
            serialization_format: self.serialization_format.clone(),
            offered_qos_profiles: serde_yaml::to_value(&self.offered_qos_profiles)
                .map_err(serde::ser::Error::custom)?,
            type_description_hash: self.type_description_hash.clone(),
        }
        .serialize(s)
    }
}

impl<'de> Deserialize<'de> for TopicMetadata {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let y = TopicMetadataYaml::deserialize(d)?;
        let offered_qos_profiles =
            qos::profiles_from_yaml_value(&y.offered_qos_profiles).map_err(|e| {
                serde::de::Error::custom(format!("offered_qos_profiles of {}: {e}", y.name))
            })?;
        Ok(TopicMetadata {
            name: y.name,
            type_name: y.type_name,
            serialization_format: y.serialization_format,
            offered_qos_profiles,
            type_description_hash: y.type_description_hash,
        })
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicInformation {
    pub topic_metadata: TopicMetadata,
    pub message_count: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileInformation {
    pub path: String,
    pub starting_time: NanosecondsSinceEpoch,
    pub duration: Nanoseconds,
    pub message_count: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BagInformation {
    pub version: u32,
    pub storage_identifier: String,
    pub duration: Nanoseconds,
    pub starting_time: NanosecondsSinceEpoch,
    pub message_count: u64,
    pub topics_with_message_count: Vec<TopicInformation>,
    #[serde(default)]
    pub compression_format: String,
    #[serde(default)]
    pub compression_mode: String,
    pub relative_file_paths: Vec<String>,
    #[serde(default)]
    pub files: Vec<FileInformation>,
    #[serde(default)]
    pub custom_data: Option<std::collections::BTreeMap<String, String>>,
    #[serde(default)]
    pub ros_distro: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagInformation,
}

impl BagInformation {
    pub fn empty() -> BagInformation {
        BagInformation {
            version: METADATA_VERSION,
            storage_identifier: STORAGE_IDENTIFIER.to_string(),
            duration: Nanoseconds::default(),
            starting_time: NanosecondsSinceEpoch::default(),
            message_count: 0,
            topics_with_message_count: Vec::new(),
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: Vec::new(),
            files: Vec::new(),
            custom_data: None,
            ros_distro: ROS_DISTRO.to_string(),
        }
    }

    /// End of the last message, in ns since the epoch.
    pub fn end_time_ns(&self) -> u64 {
        self.starting_time.nanoseconds_since_epoch + self.duration.nanoseconds
    }

    pub fn to_yaml(&self) -> Result<String> {
        Ok(serde_yaml::to_string(&MetadataFile {
            rosbag2_bagfile_information: self.clone(),
        })?)
    }

    pub fn from_yaml(text: &str) -> Result<BagInformation> {
        let f: MetadataFile = bounded_yaml::from_str(text)?;
        Ok(f.rosbag2_bagfile_information)
    }

    pub fn read(dir: &Path) -> Result<BagInformation> {
        let path = dir.join(METADATA_FILE);
        let mut text = String::new();
        std::fs::File::open(&path)
            .and_then(|f| {
                std::io::Read::read_to_string(
                    &mut std::io::Read::take(f, MAX_METADATA_BYTES + 1),
                    &mut text,
                )
            })
            .with_context(|| format!("reading {}", path.display()))?;
        if text.len() as u64 > MAX_METADATA_BYTES {
            anyhow::bail!(
                "{} is larger than {MAX_METADATA_BYTES} bytes (MAX_METADATA_BYTES); not a rosbag2 metadata file",
                path.display()
            );
        }
        Self::from_yaml(&text).with_context(|| format!("parsing {}", path.display()))
    }

    /// Writes `metadata.yaml` through a temporary file, so a reader never sees half of it; the file
    /// and the folder are synced, so the new metadata is on disk when this returns.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let path = dir.join(METADATA_FILE);
        let tmp = dir.join(format!("{METADATA_FILE}.tmp"));
        let mut f =
            std::fs::File::create(&tmp).with_context(|| format!("writing {}", tmp.display()))?;
        std::io::Write::write_all(&mut f, self.to_yaml()?.as_bytes())
            .and_then(|()| f.sync_all())
            .with_context(|| format!("writing {}", tmp.display()))?;
        drop(f);
        std::fs::rename(&tmp, &path).with_context(|| format!("renaming to {}", path.display()))?;
        sync_dir(dir);
        Ok(())
    }
}

/// Makes a rename in `dir` durable. Best effort: not every file system can sync a folder.
pub(crate) fn sync_dir(dir: &Path) {
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_reads_the_string_qos_form() {
        let mut info = BagInformation::empty();
        info.topics_with_message_count.push(TopicInformation {
            topic_metadata: TopicMetadata {
                name: "/chatter".into(),
                type_name: "std_msgs/msg/String".into(),
                serialization_format: "cdr".into(),
                offered_qos_profiles: vec![QosProfile::default()],
                type_description_hash: "RIHS01_00".into(),
            },
            message_count: 3,
        });
        let text = info.to_yaml().unwrap();
        assert!(text.contains("reliability: reliable"), "{text}");
        assert_eq!(BagInformation::from_yaml(&text).unwrap(), info);

        // Version 8 and older keep the profiles as one YAML string with rmw's integer values.
        let v8 = "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n  duration: {nanoseconds: 5}\n  starting_time: {nanoseconds_since_epoch: 7}\n  message_count: 1\n  topics_with_message_count:\n    - topic_metadata:\n        name: /x\n        type: std_msgs/msg/String\n        serialization_format: cdr\n        offered_qos_profiles: \"- history: 1\\n  depth: 10\\n  reliability: 2\\n  durability: 1\\n  deadline: {sec: 0, nsec: 0}\\n  lifespan: {sec: 0, nsec: 0}\\n  liveliness: 1\\n  liveliness_lease_duration: {sec: 0, nsec: 0}\\n  avoid_ros_namespace_conventions: false\"\n      message_count: 1\n  relative_file_paths: [x_0.mcap]\n";
        let parsed = BagInformation::from_yaml(v8).unwrap();
        let p = &parsed.topics_with_message_count[0]
            .topic_metadata
            .offered_qos_profiles;
        assert_eq!(p.len(), 1);
        assert!(p[0].is_best_effort() && p[0].is_transient_local());
        assert_eq!(parsed.end_time_ns(), 12);
    }

    #[test]
    fn an_oversized_metadata_file_is_refused_unread() {
        let dir = std::env::temp_dir().join(format!("bag-metadata-big-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let f = std::fs::File::create(dir.join(METADATA_FILE)).unwrap();
        f.set_len(MAX_METADATA_BYTES + 1).unwrap();
        let e = format!("{:#}", BagInformation::read(&dir).unwrap_err());
        assert!(e.contains("MAX_METADATA_BYTES"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
