//! `headctl topic list|info|echo|pub|hz`, with the habits of `ros2 topic`.

mod dds;
mod echo;
mod hz;
mod publish;

use std::collections::BTreeMap;
use std::time::Duration;

use anyhow::Result;
use clap::Subcommand;

/// How long `list` and `info` listen to discovery before answering, by default.
const DEFAULT_SPIN_TIME_S: f64 = 1.5;

#[derive(Debug, Subcommand)]
pub enum TopicCommand {
    /// Topics seen through DDS discovery (publishers and subscribers of other processes).
    List {
        /// Show each topic's type.
        #[arg(short = 't', long = "show-types")]
        show_types: bool,
        /// Seconds to listen to discovery before printing.
        #[arg(long, default_value_t = DEFAULT_SPIN_TIME_S)]
        spin_time: f64,
    },
    /// Type and publisher/subscription counts of a topic.
    Info {
        topic: String,
        /// Seconds to listen to discovery before printing.
        #[arg(long, default_value_t = DEFAULT_SPIN_TIME_S)]
        spin_time: f64,
    },
    /// Print the messages of a topic as YAML documents separated by `---`.
    Echo(echo::EchoArgs),
    /// Publish a message given as YAML.
    Pub(publish::PubArgs),
    /// Print the receive rate of a topic every second.
    Hz(hz::HzArgs),
}

pub fn run(cmd: TopicCommand) -> Result<i32> {
    match cmd {
        TopicCommand::List {
            show_types,
            spin_time,
        } => list(show_types, seconds(spin_time, "--spin-time")?),
        TopicCommand::Info { topic, spin_time } => info(&topic, seconds(spin_time, "--spin-time")?),
        TopicCommand::Echo(a) => echo::run(a),
        TopicCommand::Pub(a) => publish::run(a),
        TopicCommand::Hz(a) => hz::run(a),
    }
}

pub(crate) fn seconds(s: f64, option: &str) -> Result<Duration> {
    if s.is_finite() && s >= 0.0 {
        Ok(Duration::from_secs_f64(s))
    } else {
        anyhow::bail!("{option} must be a number of seconds >= 0, got {s}")
    }
}

/// Topic → its types (several when publishers disagree), from discovery.
fn discovered(context: &ros2_client::Context) -> BTreeMap<String, Vec<String>> {
    let mut topics: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for e in dds::publishers(context)
        .into_iter()
        .chain(dds::subscribers(context))
    {
        let types = topics.entry(e.topic).or_default();
        if !types.contains(&e.type_name) {
            types.push(e.type_name);
        }
    }
    topics
}

fn list(show_types: bool, spin_time: Duration) -> Result<i32> {
    let context = dds::context()?;
    std::thread::sleep(spin_time);
    for (topic, types) in discovered(&context) {
        if show_types {
            println!("{topic} [{}]", types.join(", "));
        } else {
            println!("{topic}");
        }
    }
    Ok(0)
}

fn info(topic: &str, spin_time: Duration) -> Result<i32> {
    let topic = dds::absolute_topic(topic)?;
    let context = dds::context()?;
    std::thread::sleep(spin_time);
    let publishers = dds::publishers(&context)
        .into_iter()
        .filter(|e| e.topic == topic)
        .count();
    let subscribers = dds::subscribers(&context)
        .into_iter()
        .filter(|e| e.topic == topic)
        .count();
    match discovered(&context).get(&topic) {
        None => {
            eprintln!("headctl: unknown topic '{topic}' (nothing on it was discovered within {spin_time:?})");
            Ok(1)
        }
        Some(types) => {
            println!("Type: {}", types.join(", "));
            println!("Publisher count: {publishers}");
            println!("Subscription count: {subscribers}");
            Ok(0)
        }
    }
}

/// The `[TYPE]` of echo/hz: given, or found from the publishers of `topic` within `timeout`.
pub(crate) fn resolve_type(
    context: &ros2_client::Context,
    topic: &str,
    given: Option<&str>,
    timeout: Duration,
) -> Result<(&'static dyn crate::types::MessageType, Vec<dds::Endpoint>)> {
    if let Some(name) = given {
        let ty = crate::types::lookup(name)?;
        // A short look for publishers anyway, to match their QoS.
        let pubs = dds::wait_for_publishers(context, topic, timeout.min(Duration::from_secs(1)));
        return Ok((ty, pubs));
    }
    let pubs = dds::wait_for_publishers(context, topic, timeout);
    let Some(first) = pubs.first() else {
        anyhow::bail!(
            "topic '{topic}' not found: no publisher discovered within {:.1} s (give the type to subscribe anyway, or a longer --timeout)",
            timeout.as_secs_f64()
        );
    };
    let ty = crate::types::lookup(&first.type_name).map_err(|_| {
        anyhow::anyhow!(
            "topic '{topic}' has type '{}', which headctl does not know",
            first.type_name
        )
    })?;
    Ok((ty, pubs))
}

/// Shared by the verbs that run until interrupted: SIGINT/SIGTERM set the flag, loops look at it.
pub(crate) fn stop_flag() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, std::sync::Arc::clone(&stop))?;
    }
    Ok(stop)
}
