//! `play`: publish a bag's messages with their recorded timing and QoS.
//!
//! Every topic gets a RustDDS writer under its recorded type (as the DDS type name ROS 2 uses) with the
//! first offered QoS profile the bag holds; messages are written as the recorded bytes, so a type the
//! `msgs` crate does not know is replayed the same way (with a warning). Timing follows the log times:
//! message i goes out at `start + (t_i - t_0) / rate`. With `--clock`, `/clock` (rosgraph_msgs/Clock)
//! carries the bag time at the given rate, so nodes with `use_sim_time` follow the replay.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use rustdds::no_key::DataWriter;

use crate::bagdir;
use crate::qos::QosProfile;
use crate::raw::{RawMessage, RawSerializer};
use crate::reader::{self, Flow};
use crate::types;

/// rosbag2's default `/clock` rate for `--clock` without a value.
pub const DEFAULT_CLOCK_HZ: f64 = 40.0;
/// Below this much waiting time the player spins instead of sleeping, for sub-millisecond release times.
const SPIN_WINDOW: Duration = Duration::from_micros(300);
/// How often a long wait wakes to check the stop flag.
const STOP_POLL: Duration = Duration::from_millis(50);
/// How long writers stay after the last message (see the end of [`play`]).
const END_LINGER: Duration = Duration::from_millis(200);
/// Pause between seeing a subscriber and playing, for its side of the match.
const SUBSCRIBER_SETTLE: Duration = Duration::from_millis(200);

#[derive(Debug, Clone)]
pub struct PlayOptions {
    pub bag: PathBuf,
    pub rate: f64,
    pub loop_playback: bool,
    pub clock_hz: Option<f64>,
    /// Only these topics (ROS names); empty: all.
    pub topics: Vec<String>,
    /// `from:=to` topic remappings.
    pub remaps: Vec<(String, String)>,
    pub start_offset_s: f64,
    pub delay_s: f64,
    /// Before the first message, wait up to this long until every played topic has a subscriber
    /// (volatile topics do not repeat what was sent before a reader matched).
    pub wait_for_subscribers_s: f64,
}

impl PlayOptions {
    pub fn validate(&self) -> Result<()> {
        if !(self.rate.is_finite() && self.rate > 0.0) {
            bail!("--rate must be a positive number, got {}", self.rate);
        }
        if let Some(hz) = self.clock_hz {
            if !(hz.is_finite() && hz > 0.0) {
                bail!("--clock must be a positive rate in Hz, got {hz}");
            }
        }
        if !(self.start_offset_s.is_finite() && self.start_offset_s >= 0.0) {
            bail!("--start-offset must be ≥ 0 s, got {}", self.start_offset_s);
        }
        if !(self.delay_s.is_finite() && self.delay_s >= 0.0) {
            bail!("--delay must be ≥ 0 s, got {}", self.delay_s);
        }
        if !(self.wait_for_subscribers_s.is_finite() && self.wait_for_subscribers_s >= 0.0) {
            bail!(
                "--wait-for-subscribers must be ≥ 0 s, got {}",
                self.wait_for_subscribers_s
            );
        }
        Ok(())
    }
}

/// Parses `from:=to`.
pub fn parse_remap(s: &str) -> Result<(String, String), String> {
    match s.split_once(":=") {
        Some((from, to)) if !from.is_empty() && !to.is_empty() => {
            Ok((normalize(from), normalize(to)))
        }
        _ => Err(format!("remapping {s:?} is not of the form from:=to")),
    }
}

fn normalize(t: &str) -> String {
    if t.starts_with('/') {
        t.to_string()
    } else {
        format!("/{t}")
    }
}

#[derive(Debug, Clone, Default)]
pub struct PlaySummary {
    pub published: u64,
    pub skipped: u64,
    /// Largest lateness of a release against its scheduled time.
    pub max_late: Duration,
}

struct Output {
    writer: DataWriter<RawMessage, RawSerializer>,
    dds_topic: String,
}

/// Waits until discovery shows a reader of another participant on every output topic, or `timeout`.
fn wait_for_subscribers(
    participant: &rustdds::DomainParticipant,
    outputs: &BTreeMap<String, Output>,
    timeout: Duration,
    stop: &AtomicBool,
) {
    use rustdds::RTPSEntity;
    let own = participant.guid().prefix;
    let deadline = Instant::now() + timeout;
    loop {
        let readers = participant.discovered_readers();
        let missing: Vec<&str> = outputs
            .values()
            .filter(|o| {
                !readers.iter().any(|r| {
                    r.subscription_topic_data.topic_name() == &o.dds_topic
                        && r.reader_proxy.remote_reader_guid.prefix != own
                })
            })
            .map(|o| o.dds_topic.as_str())
            .collect();
        if missing.is_empty() {
            // Discovery on our side comes a moment before the reader has matched us.
            sleep_until(Instant::now() + SUBSCRIBER_SETTLE, stop);
            return;
        }
        if Instant::now() >= deadline || stop.load(Ordering::Relaxed) {
            log::warn!("no subscriber after {timeout:?} on {missing:?}; playing anyway");
            return;
        }
        std::thread::sleep(STOP_POLL);
    }
}

/// Shared bag time for the clock thread: ns of bag time at the wall instant `anchor`.
struct ClockState {
    anchor: std::sync::Mutex<Option<(Instant, u64)>>,
}

fn sleep_until(deadline: Instant, stop: &AtomicBool) -> bool {
    loop {
        if stop.load(Ordering::Relaxed) {
            return false;
        }
        let now = Instant::now();
        if now >= deadline {
            return true;
        }
        let left = deadline - now;
        if left > SPIN_WINDOW {
            std::thread::sleep((left - SPIN_WINDOW).min(STOP_POLL));
        } else {
            std::hint::spin_loop();
        }
    }
}

/// Plays the bag until it ends (or forever with `--loop`) or `stop` is set.
pub fn play(opts: &PlayOptions, stop: Arc<AtomicBool>) -> Result<PlaySummary> {
    opts.validate()?;
    let summary = bagdir::summarize(&opts.bag)?;
    for line in summary.loss_lines() {
        log::warn!("{line}; playing what is intact");
    }
    let wanted: Vec<String> = opts.topics.iter().map(|t| normalize(t)).collect();
    let remap: BTreeMap<String, String> = opts.remaps.iter().cloned().collect();
    // QoS per topic: metadata.yaml where it says, else the channel metadata of the files.
    let mut qos_of: BTreeMap<String, Vec<QosProfile>> = BTreeMap::new();
    if let Some(m) = &summary.metadata {
        for t in &m.topics_with_message_count {
            qos_of.insert(
                t.topic_metadata.name.clone(),
                t.topic_metadata.offered_qos_profiles.clone(),
            );
        }
    }

    let context = node_runtime::context_from_env()?;
    let participant = context.domain_participant();
    let publisher = participant
        .create_publisher(&rustdds::QosPolicyBuilder::new().build())
        .context("creating the DDS publisher")?;
    // (topic, type) → writer; topics are keyed by recorded name.
    let mut outputs: BTreeMap<String, Output> = BTreeMap::new();
    for (ch, _count) in &summary.topics {
        if !wanted.is_empty() && !wanted.contains(&ch.topic) {
            continue;
        }
        if outputs.contains_key(&ch.topic) {
            log::warn!(
                "{}: recorded with more than one type; playing the first ({})",
                ch.topic,
                ch.type_name
            );
            continue;
        }
        if ch.message_encoding != crate::metadata::SERIALIZATION_FORMAT {
            log::warn!(
                "{}: serialization format {:?} cannot be played; skipped",
                ch.topic,
                ch.message_encoding
            );
            continue;
        }
        if ch.type_name.is_empty() {
            log::warn!(
                "{}: the bag names no type for this topic; skipped",
                ch.topic
            );
            continue;
        }
        if !types::is_known(&ch.type_name) {
            log::warn!(
                "{}: type {} is unknown to this player; publishing the recorded bytes as they are",
                ch.topic,
                ch.type_name
            );
        }
        let profiles = qos_of
            .get(&ch.topic)
            .filter(|p| !p.is_empty())
            .cloned()
            .unwrap_or_else(|| ch.offered_qos_profiles.clone());
        let profile = profiles.first().cloned().unwrap_or_default();
        let out_topic = remap
            .get(&ch.topic)
            .cloned()
            .unwrap_or_else(|| ch.topic.clone());
        let qos = profile.to_writer_qos();
        let topic = participant
            .create_topic(
                types::dds_topic_name(&out_topic),
                types::dds_type_name(&ch.type_name),
                &qos,
                rustdds::TopicKind::NoKey,
            )
            .with_context(|| format!("creating DDS topic {out_topic}"))?;
        let writer = publisher
            .create_datawriter_no_key::<RawMessage, RawSerializer>(&topic, Some(qos))
            .with_context(|| format!("creating the writer of {out_topic}"))?;
        log::info!(
            "playing {} as {out_topic} ({}, {:?}, {:?})",
            ch.topic,
            ch.type_name,
            profile.reliability,
            profile.durability
        );
        outputs.insert(
            ch.topic.clone(),
            Output {
                writer,
                dds_topic: types::dds_topic_name(&out_topic),
            },
        );
    }
    if outputs.is_empty() {
        bail!(
            "nothing to play: no topic of {} matches",
            opts.bag.display()
        );
    }
    let Some(bag_start) = summary.start_ns else {
        bail!("{} holds no messages", opts.bag.display())
    };
    let first_ns = bag_start + (opts.start_offset_s * 1e9) as u64;

    let clock = Arc::new(ClockState {
        anchor: std::sync::Mutex::new(None),
    });
    let clock_thread = match opts.clock_hz {
        Some(hz) => Some(spawn_clock(
            &participant,
            &publisher,
            hz,
            opts.rate,
            clock.clone(),
            stop.clone(),
        )?),
        None => None,
    };

    if opts.wait_for_subscribers_s > 0.0 {
        wait_for_subscribers(
            &participant,
            &outputs,
            Duration::from_secs_f64(opts.wait_for_subscribers_s),
            &stop,
        );
    }
    if opts.delay_s > 0.0 {
        sleep_until(
            Instant::now() + Duration::from_secs_f64(opts.delay_s),
            &stop,
        );
    }
    let files = bagdir::bag_files(&opts.bag, summary.metadata.as_ref())?;
    let mut result = PlaySummary::default();
    let published = AtomicU64::new(0);
    'outer: loop {
        let wall_start = Instant::now();
        *clock.anchor.lock().expect("clock lock") = Some((wall_start, first_ns));
        for file in &files {
            let report = reader::scan_file(file, |channels, m| {
                if stop.load(Ordering::Relaxed) {
                    return Ok(Flow::Stop);
                }
                if m.log_time_ns < first_ns {
                    return Ok(Flow::Continue);
                }
                let Some(ch) = channels.get(&m.channel_id) else {
                    return Ok(Flow::Continue);
                };
                let Some(out) = outputs.get(&ch.topic) else {
                    return Ok(Flow::Continue);
                };
                let due = wall_start
                    + Duration::from_secs_f64((m.log_time_ns - first_ns) as f64 / 1e9 / opts.rate);
                if !sleep_until(due, &stop) {
                    return Ok(Flow::Stop);
                }
                let late = Instant::now().saturating_duration_since(due);
                result.max_late = result.max_late.max(late);
                match RawMessage::for_replay(m.data) {
                    Ok(msg) => match out.writer.write(msg, Some(rustdds::Timestamp::now())) {
                        Ok(()) => {
                            published.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => {
                            log::warn!("{}: write failed: {e:?}", ch.topic);
                            result.skipped += 1;
                        }
                    },
                    Err(e) => {
                        log::warn!("{}: message skipped: {e}", ch.topic);
                        result.skipped += 1;
                    }
                }
                Ok(Flow::Continue)
            })?;
            if stop.load(Ordering::Relaxed) {
                break 'outer;
            }
            let _ = report;
        }
        if !opts.loop_playback || stop.load(Ordering::Relaxed) {
            break;
        }
    }
    // Let reliable readers fetch what is still in the writers' histories before they go, and give the
    // DDS event-loop thread the time to send the last best-effort samples (they are lost if the writer is
    // dropped first).
    for out in outputs.values() {
        let _ = out
            .writer
            .wait_for_acknowledgments(Duration::from_millis(500));
    }
    std::thread::sleep(END_LINGER);
    stop.store(true, Ordering::Relaxed);
    if let Some(t) = clock_thread {
        let _ = t.join();
    }
    result.published = published.load(Ordering::Relaxed);
    Ok(result)
}

fn spawn_clock(
    participant: &rustdds::DomainParticipant,
    publisher: &rustdds::Publisher,
    hz: f64,
    rate: f64,
    clock: Arc<ClockState>,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<()>> {
    use msgs::RosMessage;
    type Clock = msgs::rosgraph_msgs::msg::Clock;
    let qos = QosProfile {
        depth: 1,
        ..QosProfile::default()
    }
    .to_writer_qos();
    let topic = participant.create_topic(
        "rt/clock".to_string(),
        Clock::dds_type_name(),
        &qos,
        rustdds::TopicKind::NoKey,
    )?;
    let writer =
        publisher.create_datawriter_no_key::<RawMessage, RawSerializer>(&topic, Some(qos))?;
    let period = Duration::from_secs_f64(1.0 / hz);
    Ok(std::thread::Builder::new()
        .name("bag-clock".into())
        .spawn(move || {
            let mut next = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                let anchor = *clock.anchor.lock().expect("clock lock");
                if let Some((wall, bag_ns)) = anchor {
                    let now_ns = bag_ns
                        + (Instant::now().saturating_duration_since(wall).as_secs_f64()
                            * rate
                            * 1e9) as u64;
                    let msg = Clock {
                        clock: msgs::builtin_interfaces::msg::Time::from_nanos(now_ns as i64),
                    };
                    match msgs::cdr::to_bytes(&msg) {
                        Ok(bytes) => {
                            if let Err(e) = writer.write(RawMessage(bytes.into()), None) {
                                log::warn!("/clock: write failed: {e:?}");
                            }
                        }
                        Err(e) => log::warn!("/clock: {e}"),
                    }
                }
                next += period;
                sleep_until(next, &stop);
            }
        })?)
}
