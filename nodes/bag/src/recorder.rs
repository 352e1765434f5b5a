//! `record`: subscribe to topics as raw CDR and write them to a bag.
//!
//! Topics are found through DDS discovery (the writers other participants announce): their DDS type,
//! offered QoS and, where the middleware sends one, the type hash (`typehash=RIHS01_…` in the writer's
//! USER_DATA, as Jazzy's rmw layers do). With `-a`, discovery keeps running so topics that appear later
//! are recorded from the moment they are found. Each topic gets a RustDDS reader with a raw-bytes adapter,
//! so any type is recorded, known to `msgs` or not. Samples go from the DDS tasks through a channel to
//! one writer thread; gaps in each writer's sequence numbers are counted as dropped messages.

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
use crate::raw::{RawAdapter, RawMessage};
use crate::types;
use crate::writer::{BagWriter, TopicId, TopicSpec, WriterOptions};

/// How often discovery is checked for new topics (rosbag2's `--polling-interval` default).
pub const DEFAULT_DISCOVERY_PERIOD: Duration = Duration::from_millis(100);
/// How often the stop flag is checked.
const STOP_POLL: Duration = Duration::from_millis(50);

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
}

/// What a recording did, per topic.
#[derive(Debug, Clone, Default)]
pub struct TopicStats {
    pub type_name: String,
    pub recorded: u64,
    /// Messages missing between consecutive samples of one writer (sequence number gaps).
    pub dropped: u64,
}

#[derive(Debug, Clone, Default)]
pub struct RecordSummary {
    pub topics: BTreeMap<String, TopicStats>,
    pub information: Option<crate::metadata::BagInformation>,
}

impl RecordSummary {
    pub fn recorded(&self) -> u64 {
        self.topics.values().map(|t| t.recorded).sum()
    }
    pub fn dropped(&self) -> u64 {
        self.topics.values().map(|t| t.dropped).sum()
    }
}

/// Recorded and dropped counters of one topic, shared with its reader task, and its type name.
type LiveStats = (Arc<AtomicU64>, Arc<AtomicU64>, String);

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

    let mut writer = BagWriter::create(&opts.output, opts.writer.clone())?;
    let (tx, rx) = std::sync::mpsc::channel::<ToWriter>();
    let written_ok = Arc::new(AtomicBool::new(true));
    let writer_thread = {
        let written_ok = written_ok.clone();
        std::thread::Builder::new()
            .name("bag-writer".into())
            .spawn(move || -> Result<crate::metadata::BagInformation> {
                let flush_every = Duration::from_millis(100);
                loop {
                    match rx.recv_timeout(flush_every) {
                        Ok(ToWriter::Topic { id, spec }) => {
                            let got = writer.add_topic(*spec);
                            debug_assert_eq!(got, id);
                        }
                        Ok(ToWriter::ExtraQos { id, profile }) => {
                            writer.add_offered_profile(id, profile)
                        }
                        Ok(ToWriter::Message {
                            id,
                            log_time_ns,
                            publish_time_ns,
                            data,
                        }) => {
                            if let Err(e) = writer.write(id, log_time_ns, publish_time_ns, &data.0)
                            {
                                written_ok.store(false, Ordering::Relaxed);
                                return Err(e.context("writing the bag"));
                            }
                        }
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                            writer.flush_if_older_than(writer_max_age(&writer))?
                        }
                        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
                    }
                }
                writer.finish()
            })?
    };

    let stats: Arc<std::sync::Mutex<BTreeMap<String, LiveStats>>> = Default::default();
    let requested: Vec<String> = opts.topics.iter().map(|t| normalize_topic(t)).collect();
    let mut subscribed: HashMap<String, Subscribed> = HashMap::new();
    let mut warned_waiting = Instant::now();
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
                                let _ = tx.send(ToWriter::ExtraQos { id: s.id, profile: p.clone() });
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
                    let _ = tx.send(ToWriter::Topic { id, spec: Box::new(spec) });
                    let recorded = Arc::new(AtomicU64::new(0));
                    let dropped = Arc::new(AtomicU64::new(0));
                    stats.lock().expect("stats lock").insert(topic.clone(), (recorded.clone(), dropped.clone(), type_name.clone()));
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
                                        recorded.fetch_add(1, Ordering::Relaxed);
                                        if tx.send(ToWriter::Message { id, log_time_ns, publish_time_ns, data: s.into_value() }).is_err() {
                                            break;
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
            smol::Timer::after(STOP_POLL).await;
        }
    }));
    drop(executor); // ends the reader tasks, which hold the remaining senders
    drop(tx);
    let information = match writer_thread.join() {
        Ok(r) => r?,
        Err(_) => anyhow::bail!("the bag writer thread panicked"),
    };
    let mut summary = RecordSummary {
        information: Some(information),
        ..Default::default()
    };
    for (topic, (recorded, dropped, type_name)) in stats.lock().expect("stats lock").iter() {
        summary.topics.insert(
            topic.clone(),
            TopicStats {
                type_name: type_name.clone(),
                recorded: recorded.load(Ordering::Relaxed),
                dropped: dropped.load(Ordering::Relaxed),
            },
        );
    }
    Ok(summary)
}

fn writer_max_age(w: &BagWriter) -> Duration {
    w.options().max_chunk_age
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

    #[test]
    fn rtps_time_converts_to_ns() {
        let t = rustdds::Timestamp::from_ticks((5u64 << 32) | (1u64 << 31));
        assert_eq!(timestamp_ns(t), 5_500_000_000);
    }
}
