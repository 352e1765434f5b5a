//! `headctl topic pub TOPIC TYPE 'YAML'`, like `ros2 topic pub`: once, N times or at a rate.
//!
//! Built for scripts: a YAML that does not fit the type exits 2 before anything touches the network;
//! with `--once`/`--times` it waits for a matching subscription first (bounded), and before exiting it
//! waits until every matched reliable subscriber acknowledged the messages (bounded by --keep-alive).

use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use clap::Args;
use msgs::RosMessage;
use ros2_client::dds::rustdds;
use ros2_client::MessageTypeName;

use super::dds::{self, QosArgs};
use crate::types::FieldError;

/// Default publishing rate, as ros2 topic pub.
const DEFAULT_RATE_HZ: f64 = 1.0;
/// Default bound on the wait for matching subscriptions (ros2 waits forever; a script wants an end).
const DEFAULT_MAX_WAIT_S: f64 = 30.0;
/// Default bound on waiting for acknowledgements after the last message.
const DEFAULT_KEEP_ALIVE_S: f64 = 5.0;
/// After the last best-effort message nothing can be confirmed: give the DDS thread time to send it.
const BEST_EFFORT_LINGER: Duration = Duration::from_millis(200);
/// Pause between seeing the subscriptions match and the first message. RustDDS reports the match on the
/// writer's side before the reader's side has matched the writer; a sample written in between is
/// acknowledged by a volatile reader but never delivered (2 of 6 `--once` round trips lost it without).
const MATCH_SETTLE: Duration = Duration::from_millis(300);
/// Exit status for a value that does not fit the type (a usage error).
pub const EXIT_BAD_VALUE: i32 = 2;

#[derive(Debug, Args)]
pub struct PubArgs {
    /// Topic, e.g. /teleop/targets.
    pub topic: String,
    /// Message type, e.g. head_msgs/msg/HandEyeTargets or head_msgs/HandEyeTargets.
    pub type_name: String,
    /// The message as YAML (omitted fields take their defaults; `stamp: now` is the current time).
    #[arg(default_value = "{}")]
    pub values: String,
    /// Publishing rate in Hz.
    #[arg(long, short = 'r', default_value_t = DEFAULT_RATE_HZ)]
    pub rate: f64,
    /// Publish one message and exit.
    #[arg(long, short = '1', conflicts_with = "times")]
    pub once: bool,
    /// Publish this many messages and exit.
    #[arg(long, short = 't')]
    pub times: Option<u64>,
    #[command(flatten)]
    pub qos: QosArgs,
    /// Wait for this many matching subscriptions before the first message (default 1 with
    /// --once/--times, 0 otherwise).
    #[arg(long, short = 'w')]
    pub wait_matching_subscriptions: Option<usize>,
    /// Give up (exit 1) when the subscriptions did not match within this many seconds.
    #[arg(long, default_value_t = DEFAULT_MAX_WAIT_S)]
    pub max_wait_time_secs: f64,
    /// After the last message, wait up to this many seconds for every reliable subscriber to acknowledge it.
    #[arg(long, default_value_t = DEFAULT_KEEP_ALIVE_S)]
    pub keep_alive: f64,
    /// Print nothing but errors.
    #[arg(long, short = 'q')]
    pub quiet: bool,
}

pub fn run(a: PubArgs) -> Result<i32> {
    let ty = match crate::types::lookup(&a.type_name) {
        Ok(ty) => ty,
        Err(e) => {
            eprintln!("headctl: {e}");
            return Ok(EXIT_BAD_VALUE);
        }
    };
    if !(a.rate.is_finite() && a.rate > 0.0) {
        anyhow::bail!("--rate must be a positive number of Hz, got {}", a.rate);
    }
    let max_wait = super::seconds(a.max_wait_time_secs, "--max-wait-time-secs")?;
    let keep_alive = super::seconds(a.keep_alive, "--keep-alive")?;
    let topic = dds::absolute_topic(&a.topic)?;
    let count = if a.once { Some(1) } else { a.times };
    let wait_for = a
        .wait_matching_subscriptions
        .unwrap_or(if count.is_some() { 1 } else { 0 });
    // Transient local (depth 1), so a subscriber asking for it gets the message even when its side of
    // the match completes after the write; volatile subscribers match it too.
    let qos = a.qos.apply(node_runtime::qos::latched());
    let job = Publish {
        topic,
        values: a.values,
        period: Duration::from_secs_f64(1.0 / a.rate),
        count,
        wait_for,
        max_wait,
        keep_alive,
        qos,
        quiet: a.quiet,
    };
    msgs::visit_type(ty.type_name(), job).expect("type came from the msgs crate")
}

struct Publish {
    topic: String,
    values: String,
    period: Duration,
    count: Option<u64>,
    wait_for: usize,
    max_wait: Duration,
    keep_alive: Duration,
    qos: ros2_client::QosProfile,
    quiet: bool,
}

/// Parses the `topic pub` YAML: `stamp: now` anywhere becomes the current time, then the value must fit `T`.
pub fn parse_values<T: RosMessage>(text: &str) -> Result<T, FieldError> {
    let mut value: serde_yaml::Value = if text.trim().is_empty() {
        serde_yaml::Value::Mapping(Default::default())
    } else {
        serde_yaml::from_str(text).map_err(|e| FieldError {
            path: String::new(),
            message: format!("not YAML: {e}"),
        })?
    };
    if value.is_null() {
        value = serde_yaml::Value::Mapping(Default::default());
    }
    stamp_now(&mut value);
    serde_path_to_error::deserialize(value).map_err(|e| FieldError {
        path: e.path().to_string(),
        message: e.into_inner().to_string(),
    })
}

fn stamp_now(v: &mut serde_yaml::Value) {
    use serde_yaml::Value;
    match v {
        Value::Mapping(m) => {
            for (k, v) in m.iter_mut() {
                if k.as_str() == Some("stamp") && v.as_str() == Some("now") {
                    let now = std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .unwrap_or_default();
                    let mut t = serde_yaml::Mapping::new();
                    t.insert("sec".into(), Value::from(now.as_secs() as i64));
                    t.insert("nanosec".into(), Value::from(now.subsec_nanos()));
                    *v = Value::Mapping(t);
                } else {
                    stamp_now(v);
                }
            }
        }
        Value::Sequence(items) => items.iter_mut().for_each(stamp_now),
        _ => {}
    }
}

impl msgs::TypeVisitor for Publish {
    type Output = Result<i32>;
    fn visit<T: RosMessage>(self) -> Result<i32> {
        let msg: T = match parse_values(&self.values) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("headctl: the values do not fit {}: {e}", T::TYPE_NAME);
                return Ok(EXIT_BAD_VALUE);
            }
        };
        let context = dds::context()?;
        let dds_name = dds::dds_topic_name(&self.topic)?;
        let topic = context
            .create_topic(
                dds_name,
                MessageTypeName::new(T::PACKAGE, T::NAME),
                &self.qos,
            )
            .context("creating the topic")?;
        let policies = dds::dds_policies(&self.qos);
        // A plain DDS writer rather than ros2-client's Publisher: only the writer itself can wait for
        // acknowledgements, which is what makes `--once` dependable in scripts.
        let writer = context
            .domain_participant()
            .create_publisher(&policies)
            .context("creating the DDS publisher")?
            .create_datawriter_no_key_cdr::<T>(&topic, Some(policies))
            .context("creating the DDS writer")?;
        let stop = super::stop_flag()?;
        let stopped = || stop.load(std::sync::atomic::Ordering::SeqCst);

        let mut matched = MatchCount::default();
        if self.wait_for > 0 {
            if !self.quiet {
                println!(
                    "Waiting for at least {} matching subscription(s)...",
                    self.wait_for
                );
            }
            let deadline = Instant::now() + self.max_wait;
            while matched.update(&writer, &self.topic) < self.wait_for {
                if stopped() {
                    return Ok(0);
                }
                if Instant::now() >= deadline {
                    eprintln!(
                        "headctl: {} matching subscription(s) on {} after {:.1} s, {} wanted",
                        matched.current,
                        self.topic,
                        self.max_wait.as_secs_f64(),
                        self.wait_for
                    );
                    return Ok(1);
                }
                std::thread::sleep(dds::DISCOVERY_POLL);
            }
            std::thread::sleep(MATCH_SETTLE);
        }
        if !self.quiet {
            println!("publisher: beginning loop");
        }
        let shown = serde_json::to_string(&msg).unwrap_or_default();
        let mut sent = 0u64;
        let mut next = Instant::now();
        while !stopped() && self.count.is_none_or(|n| sent < n) {
            writer
                .write(msg.clone(), None)
                .map_err(|e| anyhow::anyhow!("publishing on {}: {e:?}", self.topic))?;
            sent += 1;
            if !self.quiet {
                println!("publishing #{sent}: {} {shown}", T::TYPE_NAME);
            }
            if self.count.is_some_and(|n| sent >= n) {
                break;
            }
            next += self.period;
            while !stopped() && Instant::now() < next {
                std::thread::sleep((next - Instant::now()).min(dds::DISCOVERY_POLL));
            }
        }
        if matches!(
            self.qos.reliability,
            ros2_client::qos::Reliability::Reliable { .. }
        ) {
            match writer.wait_for_acknowledgments(self.keep_alive) {
                Ok(true) => {}
                _ => eprintln!(
                    "headctl: not every subscriber acknowledged the messages on {} within {:.1} s",
                    self.topic,
                    self.keep_alive.as_secs_f64()
                ),
            }
        } else {
            std::thread::sleep(BEST_EFFORT_LINGER.min(self.keep_alive));
        }
        Ok(0)
    }
}

/// Matched subscriptions of a writer, followed through its status events (RustDDS has no query for
/// the count itself).
#[derive(Default)]
struct MatchCount {
    current: usize,
    incompatible_reported: bool,
}

impl MatchCount {
    fn update<D, SA>(&mut self, writer: &rustdds::no_key::DataWriter<D, SA>, topic: &str) -> usize
    where
        SA: rustdds::no_key::SerializerAdapter<D>,
    {
        use rustdds::{DataWriterStatus, StatusEvented};
        while let Some(status) = writer.try_recv_status() {
            match status {
                DataWriterStatus::PublicationMatched { current, .. } => {
                    self.current = current.count().max(0) as usize
                }
                DataWriterStatus::OfferedIncompatibleQos { last_policy_id, .. }
                    if !self.incompatible_reported =>
                {
                    self.incompatible_reported = true;
                    eprintln!("headctl: a subscriber on {topic} asks for an incompatible QoS ({last_policy_id:?}); see --qos-*");
                }
                _ => {}
            }
        }
        self.current
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msgs::head_msgs::msg::HandEyeTargets;

    #[test]
    fn values_fill_the_message_and_default_the_rest() {
        let m: HandEyeTargets =
            parse_values("{header: {frame_id: world}, head: {position: {z: 1.2}}, source: 2}")
                .unwrap();
        assert_eq!(m.header.frame_id, "world");
        assert_eq!(m.head.position.z, 1.2);
        assert_eq!(m.left_hand.orientation.w, 1.0);
        assert_eq!(m.source, HandEyeTargets::SOURCE_TELEOP);
        assert_eq!(
            parse_values::<HandEyeTargets>("").unwrap(),
            HandEyeTargets::default()
        );
    }

    #[test]
    fn values_that_do_not_fit_name_the_field() {
        let err = parse_values::<HandEyeTargets>("{left_hand: {position: {x: far}}}").unwrap_err();
        assert_eq!(err.path, "left_hand.position.x");
        assert!(
            err.to_string()
                .starts_with("left_hand.position.x: invalid type: string \"far\", expected f64"),
            "{err}"
        );
        let err = parse_values::<HandEyeTargets>("{head: {pos: {}}}").unwrap_err();
        assert!(
            err.to_string().starts_with("head.pos: unknown field `pos`"),
            "{err}"
        );
        let err = parse_values::<HandEyeTargets>("{head: [").unwrap_err();
        assert!(err.to_string().starts_with("not YAML"), "{err}");
    }

    #[test]
    fn stamp_now_is_the_current_time() {
        let m: msgs::geometry_msgs::msg::PoseStamped =
            parse_values("{header: {stamp: now}}").unwrap();
        let now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs() as i64;
        assert!((i64::from(m.header.stamp.sec) - now).abs() <= 2);
    }
}
