//! `record`: subscribe to topics as raw CDR and write them to a bag.
//!
//! Topics are found through DDS discovery (the writers other participants announce): their DDS type,
//! offered QoS and, where the middleware sends one, the type hash (`typehash=RIHS01_…` in the writer's
//! USER_DATA, as Jazzy's rmw layers do). With `-a`, discovery keeps running so topics that appear later
//! are recorded from the moment they are found. Each topic gets a RustDDS reader with a raw-bytes adapter,
//! so any type is recorded, known to `msgs` or not. Samples go from the DDS tasks through a bounded
//! queue ([`crate::queue`]) to one writer thread; gaps in each writer's sequence numbers are counted as
//! messages dropped before the recorder, and messages the full queue refused as dropped by the recorder.
//! At the end every file is closed, fsynced, and the counts are logged and returned.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context as _, Result};
use futures::StreamExt;
use regex::Regex;
use rustdds::{DomainParticipant, RTPSEntity, GUID};

use crate::qos::{self, QosProfile};
use crate::queue::{self, Popped, Pushed, QueueLimits, QueueSender, QueueStats};
use crate::raw::{RawAdapter, RawMessage};
use crate::types;
use crate::writer::{BagWriter, TopicId, TopicSpec, WriterOptions};

/// How often discovery is checked for new topics (rosbag2's `--polling-interval` default).
pub const DEFAULT_DISCOVERY_PERIOD: Duration = Duration::from_millis(100);
/// How often the stop flag is checked.
const STOP_POLL: Duration = Duration::from_millis(50);
/// At most this often a warning says how many messages the full writer queue dropped so far.
const QUEUE_DROP_REPORT_PERIOD: Duration = Duration::from_secs(5);

#[derive(Debug, Clone)]
pub struct RecordOptions {
    pub output: PathBuf,
    /// ROS topic names (`/a/b`); empty with `all` set.
    pub topics: Vec<String>,
    pub all: bool,
    pub exclude: Option<Regex>,
    /// Also record topics with a hidden name component (`_name`), as `--include-hidden-topics`.
    pub include_hidden: bool,
    pub writer: WriterOptions,
    pub discovery_period: Duration,
    /// Capacity of the queue from the DDS readers to the writer thread.
    pub queue: QueueLimits,
}

/// What a recording did, per topic.
#[derive(Debug, Clone, Default)]
pub struct TopicStats {
    pub type_name: String,
    /// Messages handed to the writer (all of them are in the bag once the recording has ended).
    pub recorded: u64,
    /// Messages missing between consecutive samples of one writer (sequence number gaps): lost between
    /// the publisher and the recorder.
    pub dropped: u64,
    /// Messages the recorder received but dropped because its writer queue was full (the disk did not
    /// keep up).
    pub queue_dropped: u64,
}

#[derive(Debug, Clone, Default)]
pub struct RecordSummary {
    pub topics: BTreeMap<String, TopicStats>,
    pub information: Option<crate::metadata::BagInformation>,
    /// The writer queue over the recording: its limits, peak depth and drops.
    pub queue: QueueStats,
}

impl RecordSummary {
    pub fn recorded(&self) -> u64 {
        self.topics.values().map(|t| t.recorded).sum()
    }
    pub fn dropped(&self) -> u64 {
        self.topics.values().map(|t| t.dropped).sum()
    }
    pub fn queue_dropped(&self) -> u64 {
        self.topics.values().map(|t| t.queue_dropped).sum()
    }
}

/// Counters of one topic, shared with its reader task, and its type name.
struct LiveStats {
    recorded: Arc<AtomicU64>,
    dropped: Arc<AtomicU64>,
    queue_dropped: Arc<AtomicU64>,
    type_name: String,
}

enum ToWriter {
    Topic {
        id: TopicId,
        spec: Box<TopicSpec>,
    },
    /// A later writer of a known topic offers another QoS profile.
    ExtraQos {
        id: TopicId,
        profile: QosProfile,
    },
    Message {
        id: TopicId,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: RawMessage,
    },
}

fn is_hidden(topic: &str) -> bool {
    topic.split('/').any(|part| part.starts_with('_'))
}

fn normalize_topic(t: &str) -> String {
    if t.starts_with('/') {
        t.to_string()
    } else {
        format!("/{t}")
    }
}

/// `typehash=RIHS01_…;` from a writer's USER_DATA, as rmw_cyclonedds / rmw_fastrtps announce it.
fn type_hash_from_user_data(user_data: &[u8]) -> String {
    let text = String::from_utf8_lossy(user_data);
    text.split(';')
        .find_map(|kv| kv.trim().strip_prefix("typehash="))
        .map(|s| s.trim_end_matches('\0').to_string())
        .unwrap_or_default()
}

fn timestamp_ns(t: rustdds::Timestamp) -> u64 {
    let ticks = t.to_ticks();
    let secs = ticks >> 32;
    let frac = ticks & 0xFFFF_FFFF;
    secs * 1_000_000_000 + ((frac * 1_000_000_000) >> 32)
}

fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

struct Discovered {
    dds_type: String,
    profiles: Vec<QosProfile>,
    type_hash: String,
    writers: Vec<GUID>,
}

/// Writers of other participants, grouped by ROS topic.
fn discover(participant: &DomainParticipant) -> BTreeMap<String, Discovered> {
    let own = participant.guid().prefix;
    let mut found: BTreeMap<String, Discovered> = BTreeMap::new();
    for w in participant.discovered_writers() {
        let data = &w.publication_topic_data;
        if data.key.prefix == own {
            continue;
        }
        let Some(topic) = types::ros_topic_name(&data.topic_name) else {
            continue;
        };
        let entry = found.entry(topic).or_insert_with(|| Discovered {
            dds_type: data.type_name.clone(),
            profiles: Vec::new(),
            type_hash: String::new(),
            writers: Vec::new(),
        });
        let profile = QosProfile::from_offered(&data.qos());
        if !entry.profiles.contains(&profile) {
            entry.profiles.push(profile);
        }
        if entry.type_hash.is_empty() {
            entry.type_hash = type_hash_from_user_data(&w.user_data);
        }
        entry.writers.push(data.key);
    }
    found
}

struct Subscribed {
    id: TopicId,
    profiles: Vec<QosProfile>,
}

/// Records until `stop` is set (SIGINT/SIGTERM in the CLI), then closes the bag.
pub fn record(opts: &RecordOptions, stop: Arc<AtomicBool>) -> Result<RecordSummary> {
    let context = node_runtime::context_from_env()?;
    let participant = context.domain_participant();
    let subscriber = participant
        .create_subscriber(&rustdds::QosPolicyBuilder::new().build())
        .context("creating the DDS subscriber")?;

    let writer = BagWriter::create(&opts.output, opts.writer.clone())?;
    let (tx, rx) = queue::bounded::<ToWriter>(opts.queue);
    let written_ok = Arc::new(AtomicBool::new(true));
    let writer_thread = {
        let written_ok = written_ok.clone();
        std::thread::Builder::new()
            .name("bag-writer".into())
            .spawn(move || -> Result<crate::metadata::BagInformation> {
                let r = write_from_queue(writer, &rx);
                if r.is_err() {
                    written_ok.store(false, Ordering::Relaxed);
                }
                r
            })?
    };

    let stats: Arc<std::sync::Mutex<BTreeMap<String, LiveStats>>> = Default::default();
    let requested: Vec<String> = opts.topics.iter().map(|t| normalize_topic(t)).collect();
    let mut subscribed: HashMap<String, Subscribed> = HashMap::new();
    let mut warned_waiting = Instant::now();
    let mut queue_drops_reported = (Instant::now(), 0u64);
    let executor = smol::LocalExecutor::new();
    let started = Instant::now();

    smol::block_on(executor.run(async {
        let mut next_id: TopicId = 0;
        let mut last_discovery = Instant::now() - opts.discovery_period;
        while !stop.load(Ordering::Relaxed) && written_ok.load(Ordering::Relaxed) {
            if last_discovery.elapsed() >= opts.discovery_period {
                last_discovery = Instant::now();
                for (topic, d) in discover(&participant) {
                    let wanted = if opts.all {
                        (opts.include_hidden || !is_hidden(&topic))
                            && !opts.exclude.as_ref().is_some_and(|re| re.is_match(&topic))
                    } else {
                        requested.contains(&topic)
                    };
                    if !wanted {
                        continue;
                    }
                    if let Some(s) = subscribed.get_mut(&topic) {
                        for p in &d.profiles {
                            if !s.profiles.contains(p) {
                                s.profiles.push(p.clone());
                                tx.push_control(ToWriter::ExtraQos { id: s.id, profile: p.clone() });
                                if s.profiles.iter().any(|p| p.is_best_effort()) && !s.profiles.iter().all(|p| p.is_best_effort()) {
                                    log::warn!("{topic}: writers offer both reliable and best-effort QoS; the reader stays as created");
                                }
                            }
                        }
                        continue;
                    }
                    let Some(type_name) = types::ros_type_name(&d.dds_type) else {
                        log::warn!("{topic}: DDS type {} is not a ROS 2 type name; not recorded", d.dds_type);
                        continue;
                    };
                    if !types::is_known(&type_name) {
                        log::warn!(
                            "{topic}: type {type_name} is unknown to this build; recording its raw CDR bytes with an empty schema"
                        );
                    }
                    let spec = TopicSpec::new(&topic, &type_name, d.profiles.clone(), &d.type_hash);
                    let dds_topic = match participant.create_topic(
                        types::dds_topic_name(&topic),
                        d.dds_type.clone(),
                        &qos::reader_qos_for(&d.profiles),
                        rustdds::TopicKind::NoKey,
                    ) {
                        Ok(t) => t,
                        Err(e) => {
                            log::error!("{topic}: cannot create the DDS topic: {e}");
                            continue;
                        }
                    };
                    let reader = match subscriber.create_simple_datareader_no_key::<RawMessage, RawAdapter>(
                        &dds_topic,
                        Some(qos::reader_qos_for(&d.profiles)),
                    ) {
                        Ok(r) => r,
                        Err(e) => {
                            log::error!("{topic}: cannot create the DDS reader: {e}");
                            continue;
                        }
                    };
                    let id = next_id;
                    next_id += 1;
                    log::info!(
                        "recording {topic} ({type_name}, {})",
                        if d.profiles.iter().all(|p| p.is_best_effort()) { "best effort" } else { "reliable" }
                    );
                    tx.push_control(ToWriter::Topic { id, spec: Box::new(spec) });
                    let recorded = Arc::new(AtomicU64::new(0));
                    let dropped = Arc::new(AtomicU64::new(0));
                    let queue_dropped = Arc::new(AtomicU64::new(0));
                    stats.lock().expect("stats lock").insert(
                        topic.clone(),
                        LiveStats {
                            recorded: recorded.clone(),
                            dropped: dropped.clone(),
                            queue_dropped: queue_dropped.clone(),
                            type_name: type_name.clone(),
                        },
                    );
                    subscribed.insert(topic.clone(), Subscribed { id, profiles: d.profiles.clone() });
                    let tx = tx.clone();
                    let topic_name = topic.clone();
                    executor
                        .spawn(async move {
                            let mut last_seq: HashMap<GUID, i64> = HashMap::new();
                            let mut stream = std::pin::pin!(reader.as_async_stream());
                            while let Some(sample) = stream.next().await {
                                match sample {
                                    Ok(s) => {
                                        let seq = i64::from(s.sequence_number);
                                        if let Some(prev) = last_seq.insert(s.writer_guid, seq) {
                                            if seq > prev + 1 {
                                                dropped.fetch_add((seq - prev - 1) as u64, Ordering::Relaxed);
                                            }
                                        }
                                        let received = timestamp_ns(s.receive_instant);
                                        let log_time_ns = if received > 0 { received } else { now_ns() };
                                        let publish_time_ns = s.source_timestamp().map(timestamp_ns).unwrap_or(log_time_ns);
                                        match enqueue(&tx, id, log_time_ns, publish_time_ns, s.into_value(), &recorded, &queue_dropped) {
                                            Pushed::Queued => {}
                                            Pushed::Dropped => {
                                                if queue_dropped.load(Ordering::Relaxed) == 1 {
                                                    let l = tx.stats().limits.unwrap_or_default();
                                                    log::warn!(
                                                        "{topic_name}: the writer queue is full ({} messages / {} bytes): dropping \
                                                         messages of this topic until it drains; the summary counts them",
                                                        l.max_messages, l.max_bytes
                                                    );
                                                }
                                            }
                                            Pushed::Closed => break,
                                        }
                                    }
                                    Err(e) => log::warn!("{topic_name}: dropped a sample that could not be read: {e}"),
                                }
                            }
                        })
                        .detach();
                }
                if !opts.all && subscribed.len() < requested.len() && warned_waiting.elapsed() >= Duration::from_secs(5) {
                    warned_waiting = Instant::now();
                    let missing: Vec<&String> = requested.iter().filter(|t| !subscribed.contains_key(*t)).collect();
                    log::warn!("no publisher found yet for {missing:?} after {:.0} s", started.elapsed().as_secs_f64());
                }
            }
            if queue_drops_reported.0.elapsed() >= QUEUE_DROP_REPORT_PERIOD {
                let dropped = tx.stats().dropped;
                if dropped > queue_drops_reported.1 {
                    log::warn!(
                        "the writer queue dropped {} message(s) in the last {:.0} s ({dropped} in all): the disk does not keep up",
                        dropped - queue_drops_reported.1,
                        queue_drops_reported.0.elapsed().as_secs_f64()
                    );
                }
                queue_drops_reported = (Instant::now(), dropped);
            }
            smol::Timer::after(STOP_POLL).await;
        }
    }));
    drop(executor); // ends the reader tasks, which hold the remaining senders
    let queue_stats = tx.stats();
    drop(tx);
    let information = match writer_thread.join() {
        Ok(r) => r?,
        Err(_) => anyhow::bail!("the bag writer thread panicked"),
    };
    let mut summary = RecordSummary {
        information: Some(information),
        queue: queue_stats,
        ..Default::default()
    };
    for (topic, live) in stats.lock().expect("stats lock").iter() {
        summary.topics.insert(
            topic.clone(),
            TopicStats {
                type_name: live.type_name.clone(),
                recorded: live.recorded.load(Ordering::Relaxed),
                dropped: live.dropped.load(Ordering::Relaxed),
                queue_dropped: live.queue_dropped.load(Ordering::Relaxed),
            },
        );
    }
    if summary.queue.dropped > 0 {
        log::warn!(
            "the writer queue was full at times: {} message(s) ({} bytes) dropped by the recorder",
            summary.queue.dropped,
            summary.queue.dropped_bytes
        );
    }
    Ok(summary)
}

/// The writer thread: writes what the queue brings until every sender is gone, closing a chunk that
/// has been open `max_chunk_age` while nothing arrives, then finishes (and fsyncs) the bag.
fn write_from_queue(
    mut writer: BagWriter,
    rx: &queue::QueueReceiver<ToWriter>,
) -> Result<crate::metadata::BagInformation> {
    let flush_every = Duration::from_millis(100);
    loop {
        match rx.pop_timeout(flush_every) {
            Popped::Item(ToWriter::Topic { id, spec }) => {
                let got = writer.add_topic(*spec);
                debug_assert_eq!(got, id);
            }
            Popped::Item(ToWriter::ExtraQos { id, profile }) => {
                writer.add_offered_profile(id, profile)
            }
            Popped::Item(ToWriter::Message {
                id,
                log_time_ns,
                publish_time_ns,
                data,
            }) => writer
                .write(id, log_time_ns, publish_time_ns, &data.0)
                .context("writing the bag")?,
            Popped::Timeout => {
                let age = writer.options().max_chunk_age;
                writer.flush_if_older_than(age)?
            }
            Popped::Closed => break,
        }
    }
    writer.finish()
}

/// Hands one received message to the writer queue (never blocking the DDS side), counting it for its
/// topic as recorded or as dropped by the full queue.
fn enqueue(
    tx: &QueueSender<ToWriter>,
    id: TopicId,
    log_time_ns: u64,
    publish_time_ns: u64,
    data: RawMessage,
    recorded: &AtomicU64,
    queue_dropped: &AtomicU64,
) -> Pushed {
    let bytes = data.0.len();
    let pushed = tx.try_push(
        ToWriter::Message {
            id,
            log_time_ns,
            publish_time_ns,
            data,
        },
        bytes,
    );
    match pushed {
        Pushed::Queued => recorded.fetch_add(1, Ordering::Relaxed),
        Pushed::Dropped => queue_dropped.fetch_add(1, Ordering::Relaxed),
        Pushed::Closed => 0,
    };
    pushed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_hash_is_read_from_user_data() {
        assert_eq!(
            type_hash_from_user_data(b"typehash=RIHS01_abc;"),
            "RIHS01_abc"
        );
        assert_eq!(type_hash_from_user_data(b""), "");
    }

    #[test]
    fn hidden_topics_are_recognized() {
        assert!(is_hidden("/_internal/x"));
        assert!(!is_hidden("/nav_camera/image_raw"));
    }

    /// The queue/writer seam without DDS: a writer that falls behind (here: not started until the
    /// readers are done) makes the bounded queue drop exactly what does not fit, each drop is counted
    /// for its topic, and the bag holds exactly the messages that were queued.
    #[test]
    fn a_full_writer_queue_drops_counts_and_the_bag_holds_the_rest() {
        let dir = std::env::temp_dir().join(format!("bag-recorder-queue-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let writer = BagWriter::create(&dir, WriterOptions::default()).unwrap();
        let (tx, rx) = queue::bounded::<ToWriter>(QueueLimits {
            max_messages: 50,
            max_bytes: 1 << 20,
        });
        // The topic goes through the queue as the discovery loop sends it (control items never drop).
        let spec = TopicSpec::new("/chatter", "std_msgs/msg/String", Vec::new(), "");
        assert!(tx.push_control(ToWriter::Topic {
            id: 0,
            spec: Box::new(spec),
        }));
        let (recorded, queue_dropped) = (AtomicU64::new(0), AtomicU64::new(0));
        let mut outcomes = Vec::new();
        for i in 0..80u64 {
            let bytes = msgs::cdr::to_bytes(&msgs::std_msgs::msg::String {
                data: format!("m{i}"),
            })
            .unwrap();
            let data = RawMessage(bytes::Bytes::from(bytes));
            outcomes.push(enqueue(
                &tx,
                0,
                1_000 + i,
                1_000 + i,
                data,
                &recorded,
                &queue_dropped,
            ));
        }
        assert_eq!(
            outcomes.iter().filter(|p| **p == Pushed::Queued).count(),
            50
        );
        assert!(outcomes[50..].iter().all(|p| *p == Pushed::Dropped));
        assert_eq!(recorded.load(Ordering::Relaxed), 50);
        assert_eq!(queue_dropped.load(Ordering::Relaxed), 30);
        let stats = tx.stats();
        assert_eq!((stats.dropped, stats.peak_messages), (30, 50));
        drop(tx);
        let info = write_from_queue(writer, &rx).unwrap();
        assert_eq!(info.message_count, 50);
        let mut times = Vec::new();
        for f in &info.relative_file_paths {
            crate::reader::scan_file(&dir.join(f), |_, m| {
                times.push(m.log_time_ns);
                Ok(crate::reader::Flow::Continue)
            })
            .unwrap();
        }
        assert_eq!(times, (0..50).map(|i| 1_000 + i).collect::<Vec<_>>());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn rtps_time_converts_to_ns() {
        let t = rustdds::Timestamp::from_ticks((5u64 << 32) | (1u64 << 31));
        assert_eq!(timestamp_ns(t), 5_500_000_000);
    }
}
