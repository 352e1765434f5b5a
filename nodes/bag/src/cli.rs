//! The `bag` verbs as a clap subcommand, shared by `headctl bag …` and the `head-bag` binary.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context as _, Result};
use clap::{Args, Subcommand};

use crate::player::{self, PlayOptions};
use crate::queue::{self, QueueLimits};
use crate::recorder::{self, RecordOptions};
use crate::writer::{Compression, WriterOptions};
use crate::{bagdir, writer};

/// Record, replay and inspect rosbag2 (MCAP) bags.
#[derive(Debug, Subcommand)]
pub enum BagCommand {
    /// Record topics into a new bag folder (stop with Ctrl-C / SIGTERM).
    Record(RecordArgs),
    /// Publish a bag's messages with the recorded timing and QoS.
    Play(PlayArgs),
    /// Print what a bag holds, like `ros2 bag info`.
    Info(InfoArgs),
    /// Repair a bag whose recorder was killed: rebuild the MCAP summaries and metadata.yaml.
    Reindex(InfoArgs),
}

#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Topics to record (ROS names).
    #[arg(value_name = "TOPIC", conflicts_with = "all")]
    pub topics: Vec<String>,
    /// Record every topic, including those that appear later.
    #[arg(short = 'a', long = "all")]
    pub all: bool,
    /// Output bag folder (must not exist).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    /// With -a: skip topics whose name matches this regular expression.
    #[arg(short = 'x', long = "exclude", value_name = "REGEX")]
    pub exclude: Option<String>,
    /// With -a: also record hidden topics (a name part starting with `_`).
    #[arg(long = "include-hidden-topics")]
    pub include_hidden_topics: bool,
    /// Start a new MCAP file after this many seconds.
    #[arg(short = 'd', long = "max-bag-duration", value_name = "S")]
    pub max_bag_duration: Option<f64>,
    /// Chunk compression inside the MCAP files.
    #[arg(long = "compression", value_name = "zstd|none", default_value = "none")]
    pub compression: Compression,
    /// Uncompressed chunk size in bytes.
    #[arg(long = "chunk-size", default_value_t = writer::DEFAULT_CHUNK_SIZE_BYTES)]
    pub chunk_size: u64,
    /// Longest time a chunk stays open (bounds what a crash can lose), in seconds.
    #[arg(long = "max-chunk-age", value_name = "S", default_value_t = writer::DEFAULT_MAX_CHUNK_AGE.as_secs_f64())]
    pub max_chunk_age: f64,
    /// How often discovery is checked for new topics, in milliseconds.
    #[arg(short = 'p', long = "polling-interval", value_name = "MS", default_value_t = recorder::DEFAULT_DISCOVERY_PERIOD.as_millis() as u64)]
    pub polling_interval_ms: u64,
    /// Most messages waiting for the writer; when full, new messages are dropped and counted.
    #[arg(long = "max-queue-messages", value_name = "N", default_value_t = queue::DEFAULT_QUEUE_MAX_MESSAGES)]
    pub max_queue_messages: usize,
    /// Most payload bytes waiting for the writer; when full, new messages are dropped and counted.
    #[arg(long = "max-queue-bytes", value_name = "BYTES", default_value_t = queue::DEFAULT_QUEUE_MAX_BYTES)]
    pub max_queue_bytes: usize,
}

#[derive(Debug, Args)]
pub struct PlayArgs {
    /// Bag folder (or a single .mcap file).
    pub bag: PathBuf,
    /// Playback rate (2 = twice as fast).
    #[arg(short = 'r', long = "rate", default_value_t = 1.0)]
    pub rate: f64,
    /// Start again from the beginning when the bag ends.
    #[arg(short = 'l', long = "loop")]
    pub loop_playback: bool,
    /// Publish /clock with the bag time, at HZ (default 40).
    #[arg(long = "clock", value_name = "HZ", num_args = 0..=1, default_missing_value = "40")]
    pub clock: Option<f64>,
    /// Only play these topics.
    #[arg(long = "topics", num_args = 1..)]
    pub topics: Vec<String>,
    /// Topic remappings `from:=to`.
    #[arg(long = "remap", short = 'm', num_args = 1.., value_parser = player::parse_remap)]
    pub remap: Vec<(String, String)>,
    /// Skip this many seconds of the bag.
    #[arg(long = "start-offset", value_name = "S", default_value_t = 0.0)]
    pub start_offset: f64,
    /// Wait this long before the first message (lets subscribers discover the player).
    #[arg(short = 'D', long = "delay", value_name = "S", default_value_t = 0.0)]
    pub delay: f64,
    /// Before the first message, wait up to S seconds until every played topic has a subscriber.
    #[arg(long = "wait-for-subscribers", value_name = "S", default_value_t = 0.0)]
    pub wait_for_subscribers: f64,
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// Bag folder.
    pub bag: PathBuf,
}

/// The process exit code of a wrong argument, as every HEAD executable uses; also that of a bag file
/// the reader refuses ([`crate::reader::Refused`]: a size beyond a documented limit).
pub const EXIT_BAD_ARGUMENT: i32 = 2;

/// An argument error: the caller exits with [`EXIT_BAD_ARGUMENT`].
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadArgument(pub String);

fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone()).context("installing the signal handler")?;
    }
    Ok(stop)
}

fn positive_seconds(name: &str, v: f64) -> Result<Duration> {
    if v.is_finite() && v > 0.0 {
        Ok(Duration::from_secs_f64(v))
    } else {
        Err(BadArgument(format!(
            "{name} must be a positive number of seconds, got {v}"
        ))
        .into())
    }
}

/// Runs one verb; errors that are the user's (bad arguments) are [`BadArgument`].
pub fn run(cmd: BagCommand) -> Result<()> {
    match cmd {
        BagCommand::Record(a) => {
            if !a.all && a.topics.is_empty() {
                return Err(BadArgument("record: name topics or use -a".into()).into());
            }
            let exclude = match &a.exclude {
                Some(re) => Some(
                    regex::Regex::new(re).map_err(|e| BadArgument(format!("--exclude: {e}")))?,
                ),
                None => None,
            };
            if a.output.exists() {
                return Err(
                    BadArgument(format!("--output {} already exists", a.output.display())).into(),
                );
            }
            if a.chunk_size > writer::MAX_CHUNK_SIZE_BYTES {
                return Err(BadArgument(format!(
                    "--chunk-size {} is more than {} (half the largest chunk a reader accepts)",
                    a.chunk_size,
                    writer::MAX_CHUNK_SIZE_BYTES
                ))
                .into());
            }
            if a.max_queue_messages == 0 {
                return Err(BadArgument("--max-queue-messages must be at least 1".into()).into());
            }
            let opts = RecordOptions {
                output: a.output.clone(),
                topics: a.topics,
                all: a.all,
                exclude,
                include_hidden: a.include_hidden_topics,
                writer: WriterOptions {
                    compression: a.compression,
                    chunk_size_bytes: a.chunk_size.max(1),
                    max_chunk_age: positive_seconds("--max-chunk-age", a.max_chunk_age)?,
                    max_file_duration: a
                        .max_bag_duration
                        .map(|s| positive_seconds("--max-bag-duration", s))
                        .transpose()?,
                },
                discovery_period: Duration::from_millis(a.polling_interval_ms.max(1)),
                queue: QueueLimits {
                    max_messages: a.max_queue_messages,
                    max_bytes: a.max_queue_bytes,
                },
            };
            let stop = stop_on_signals()?;
            let summary = recorder::record(&opts, stop)?;
            for (topic, t) in &summary.topics {
                eprintln!(
                    "  {topic} ({}): {} recorded, {} dropped, {} dropped by the recorder (writer queue full)",
                    t.type_name, t.recorded, t.dropped, t.queue_dropped
                );
            }
            eprintln!(
                "recorded {} message(s) on {} topic(s) into {}; dropped {}; dropped by the recorder {} \
                 (writer queue: peak {} message(s) / {} bytes)",
                summary.recorded(),
                summary.topics.len(),
                a.output.display(),
                summary.dropped(),
                summary.queue_dropped(),
                summary.queue.peak_messages,
                summary.queue.peak_bytes
            );
            Ok(())
        }
        BagCommand::Play(a) => {
            let opts = PlayOptions {
                bag: a.bag,
                rate: a.rate,
                loop_playback: a.loop_playback,
                clock_hz: a.clock,
                topics: a.topics,
                remaps: a.remap,
                start_offset_s: a.start_offset,
                delay_s: a.delay,
                wait_for_subscribers_s: a.wait_for_subscribers,
            };
            opts.validate().map_err(|e| BadArgument(e.to_string()))?;
            let stop = stop_on_signals()?;
            let s = player::play(&opts, stop)?;
            eprintln!(
                "published {} message(s), skipped {}; latest release {:.3} ms after its time",
                s.published,
                s.skipped,
                s.max_late.as_secs_f64() * 1e3
            );
            Ok(())
        }
        BagCommand::Info(a) => {
            let s = bagdir::summarize(&a.bag)?;
            print!("{}", bagdir::info_text(&s));
            Ok(())
        }
        BagCommand::Reindex(a) => {
            let r = bagdir::reindex(&a.bag)?;
            for (path, backup, report) in &r.rewritten {
                for line in report.damage_lines() {
                    println!("{line}");
                }
                if let Some(loss) = report.loss_summary() {
                    println!("{loss}");
                }
                println!(
                    "rewrote {} from its intact part; the original is kept as {}",
                    path.display(),
                    backup.display()
                );
            }
            println!(
                "wrote {}: {} message(s) in {} file(s)",
                a.bag.join(crate::metadata::METADATA_FILE).display(),
                r.information.message_count,
                r.information.files.len()
            );
            Ok(())
        }
    }
}

/// Exit code for an error returned by [`run`].
pub fn exit_code(e: &anyhow::Error) -> i32 {
    if e.downcast_ref::<BadArgument>().is_some()
        || e.downcast_ref::<crate::reader::Refused>().is_some()
    {
        EXIT_BAD_ARGUMENT
    } else {
        1
    }
}

/// A minimal stderr logger: `info` for this crate, `warn` for the DDS stack (it is chatty), `RUST_LOG=debug`
/// for everything.
pub fn init_logging() {
    struct Stderr {
        verbose: bool,
    }
    impl log::Log for Stderr {
        fn enabled(&self, m: &log::Metadata) -> bool {
            if self.verbose {
                return true;
            }
            let ours = m.target().starts_with("bag")
                || m.target().starts_with("headctl")
                || m.target().starts_with("head_bag");
            m.level()
                <= if ours {
                    log::Level::Info
                } else {
                    log::Level::Warn
                }
        }
        fn log(&self, r: &log::Record) {
            if self.enabled(r.metadata()) {
                eprintln!("[{}] {}: {}", r.level(), r.target(), r.args());
            }
        }
        fn flush(&self) {}
    }
    let verbose =
        std::env::var("RUST_LOG").is_ok_and(|v| v.contains("debug") || v.contains("trace"));
    let logger: &'static Stderr = Box::leak(Box::new(Stderr { verbose }));
    if log::set_logger(logger).is_ok() {
        log::set_max_level(if verbose {
            log::LevelFilter::Trace
        } else {
            log::LevelFilter::Info
        });
    }
}
