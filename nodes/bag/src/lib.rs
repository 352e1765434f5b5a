//! rosbag2-compatible bags for HEAD: record, play, info and reindex over MCAP.
//!
//! A bag is a folder with `metadata.yaml` (rosbag2's `rosbag2_bagfile_information`, version 9 as Jazzy
//! writes it) and MCAP files (`ros2` profile, `ros2msg` schemas, `cdr` messages, channel metadata
//! `offered_qos_profiles` and `topic_type_hash`), chunked and indexed with a summary section, so
//! `ros2 bag`, Foxglove, `rosbags` and `mcap-ros2-support` read it. See README.md.
//!
//! - [`writer::BagWriter`]: write a bag (splitting by duration, chunks closed by size and age).
//! - [`reader::scan_file`]: read messages of a file; a damaged chunk costs that chunk only, a truncated
//!   tail is reported; every length in the file is bounded before it is used ([`mcap_parse`]).
//! - [`bagdir`]: a bag folder as a whole: `info` text, `reindex`.
//! - [`recorder::record`] and [`player::play`]: the DDS side (RustDDS, raw CDR bytes); the recorder's
//!   readers hand samples to its writer thread through a bounded [`queue`] that counts what it drops.
//! - [`cli`]: the verbs as a clap subcommand, for `headctl bag`.

pub mod bagdir;
pub mod cli;
pub mod mcap_parse;
pub mod metadata;
pub mod player;
pub mod qos;
pub mod queue;
pub mod raw;
pub mod reader;
pub mod recorder;
pub mod types;
pub mod writer;
