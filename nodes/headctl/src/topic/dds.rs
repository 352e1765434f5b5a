//! What every `topic` verb shares: the DDS participant (through `node_runtime`), ROS ↔ DDS names,
//! discovery look-ups and the `--qos-*` options.

use std::time::{Duration, Instant};

use anyhow::{bail, Context as _, Result};
use clap::{Args, ValueEnum};
use ros2_client::dds::rustdds::{self, policy};
use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};
use ros2_client::{Context, Node, NodeName, NodeOptions};

/// How often discovery results are looked at while waiting for them.
pub const DISCOVERY_POLL: Duration = Duration::from_millis(50);

/// The DDS topic name ROS 2 uses for a ROS topic: `/x/y` → `rt/x/y`. Names are taken relative to the
/// root namespace (the CLI's own), as `ros2 topic` does.
pub fn dds_topic_name(ros_name: &str) -> Result<String> {
    let name = ros_name.trim();
    let absolute = if name.starts_with('/') {
        name.to_string()
    } else {
        format!("/{name}")
    };
    let valid = absolute.len() > 1
        && !absolute.ends_with('/')
        && !absolute.contains("//")
        && absolute
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        && absolute
            .split('/')
            .skip(1)
            .all(|part| !part.starts_with(|c: char| c.is_ascii_digit()));
    if !valid {
        bail!("'{ros_name}' is not a valid ROS topic name (letters, digits, '_' and '/', no part starting with a digit)");
    }
    Ok(format!("rt{absolute}"))
}

/// `rt/x` → `/x`; `None` for DDS topics that are not ROS topics (services `rq/`, `rr/`, `ros_discovery_info`).
pub fn ros_topic_name(dds_name: &str) -> Option<String> {
    dds_name.strip_prefix("rt/").map(|rest| format!("/{rest}"))
}

/// `pkg::msg::dds_::Name_` → `pkg/msg/Name` (other spellings are returned unchanged).
pub fn ros_type_name(dds_type: &str) -> String {
    let parts: Vec<&str> = dds_type.split("::").collect();
    match parts.as_slice() {
        [pkg, kind, "dds_", name] => {
            format!("{pkg}/{kind}/{}", name.strip_suffix('_').unwrap_or(name))
        }
        _ => dds_type.to_string(),
    }
}

/// A remote writer or reader on a topic as discovery reports it.
#[derive(Debug, Clone)]
pub struct Endpoint {
    pub topic: String,
    pub type_name: String,
    pub reliable: bool,
    pub transient_local: bool,
}

fn endpoint(
    topic: &str,
    type_name: &str,
    rel: Option<&policy::Reliability>,
    dur: Option<&policy::Durability>,
) -> Option<Endpoint> {
    Some(Endpoint {
        topic: ros_topic_name(topic)?,
        type_name: ros_type_name(type_name),
        reliable: matches!(rel, Some(policy::Reliability::Reliable { .. })),
        transient_local: matches!(dur, Some(d) if *d != policy::Durability::Volatile),
    })
}

pub fn publishers(context: &Context) -> Vec<Endpoint> {
    context
        .domain_participant()
        .discovered_writers()
        .iter()
        .filter_map(|w| {
            let t = &w.publication_topic_data;
            endpoint(
                &t.topic_name,
                &t.type_name,
                t.reliability.as_ref(),
                t.durability.as_ref(),
            )
        })
        .collect()
}

pub fn subscribers(context: &Context) -> Vec<Endpoint> {
    context
        .domain_participant()
        .discovered_readers()
        .iter()
        .filter_map(|r| {
            let t = &r.subscription_topic_data;
            let qos = t.qos();
            endpoint(
                t.topic_name(),
                t.type_name(),
                qos.reliability().as_ref(),
                qos.durability().as_ref(),
            )
        })
        .collect()
}

/// Waits up to `timeout` for at least one publisher on `topic` (a ROS name) and returns those found.
pub fn wait_for_publishers(context: &Context, topic: &str, timeout: Duration) -> Vec<Endpoint> {
    let deadline = Instant::now() + timeout;
    loop {
        let found: Vec<Endpoint> = publishers(context)
            .into_iter()
            .filter(|e| e.topic == topic)
            .collect();
        if !found.is_empty() || Instant::now() >= deadline {
            return found;
        }
        std::thread::sleep(DISCOVERY_POLL);
    }
}

/// `/x` for `x`, `/x`, after validation.
pub fn absolute_topic(name: &str) -> Result<String> {
    Ok(ros_topic_name(&dds_topic_name(name)?).expect("dds_topic_name starts with rt/"))
}

/// The participant, from `ROS_DOMAIN_ID` and the localhost-only settings.
pub fn context() -> Result<Context> {
    node_runtime::context_from_env()
}

/// A node for the CLI itself, `headctl_<verb>_<pid>` like ros2cli's `_ros2cli_<pid>`, its spinner running.
pub fn cli_node(context: &Context, verb: &str) -> Result<Node> {
    let name = format!("headctl_{verb}_{}", std::process::id());
    let mut node = context
        .new_node(
            NodeName::new("/", &name).map_err(|e| anyhow::anyhow!("node name {name}: {e:?}"))?,
            NodeOptions::new()
                .enable_rosout(false)
                .start_parameter_services(false),
        )
        .context("creating the CLI node")?;
    smol::spawn(node.spinner().context("node spinner")?.spin()).detach();
    Ok(node)
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum ReliabilityArg {
    Reliable,
    /// Spelled as ros2 topic spells it.
    #[value(name = "best_effort", alias = "best-effort")]
    BestEffort,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
pub enum DurabilityArg {
    Volatile,
    #[value(name = "transient_local", alias = "transient-local")]
    TransientLocal,
}

/// The `--qos-*` options of `ros2 topic`.
#[derive(Debug, Clone, Args)]
pub struct QosArgs {
    /// Reliability (default: echo/hz match the discovered publishers, pub is reliable).
    #[arg(long, value_enum)]
    pub qos_reliability: Option<ReliabilityArg>,
    /// Durability (default: echo/hz match the discovered publishers, pub is transient_local).
    #[arg(long, value_enum)]
    pub qos_durability: Option<DurabilityArg>,
    /// History depth (keep last N).
    #[arg(long)]
    pub qos_depth: Option<usize>,
}

impl QosArgs {
    /// `base` with every option that was given applied.
    pub fn apply(&self, base: QosProfile) -> QosProfile {
        let mut q = base;
        if let Some(r) = self.qos_reliability {
            q = q.reliability(match r {
                ReliabilityArg::BestEffort => Reliability::BestEffort,
                ReliabilityArg::Reliable => Reliability::Reliable {
                    when_full: WhenFull::DEFAULT,
                },
            });
        }
        if let Some(d) = self.qos_durability {
            q = q.durability(match d {
                DurabilityArg::Volatile => Durability::Volatile,
                DurabilityArg::TransientLocal => Durability::TransientLocal,
            });
        }
        if let Some(depth) = self.qos_depth {
            q = q.history(History::KeepLast {
                depth: depth.max(1),
            });
        }
        q
    }
}

/// A subscription profile every discovered publisher can serve (what `ros2 topic echo` picks): best
/// effort if any of them is, transient local only if all of them are, else reliable and volatile.
pub fn matching_subscription_qos(publishers: &[Endpoint], depth: usize) -> QosProfile {
    let reliable = publishers.iter().all(|p| p.reliable);
    let transient_local = !publishers.is_empty() && publishers.iter().all(|p| p.transient_local);
    let mut q = if reliable {
        node_runtime::qos::reliable()
    } else {
        node_runtime::qos::sensor(depth)
    };
    q = q.history(History::KeepLast {
        depth: depth.max(1),
    });
    if transient_local {
        q = q.durability(Durability::TransientLocal);
    }
    q
}

pub fn describe_qos(q: &QosProfile) -> String {
    let r = match q.reliability {
        Reliability::BestEffort => "best_effort",
        Reliability::Reliable { .. } => "reliable",
    };
    let d = match q.durability {
        Durability::Volatile => "volatile",
        Durability::TransientLocal => "transient_local",
    };
    let h = match q.history {
        History::KeepLast { depth } => format!("keep_last {depth}"),
        History::KeepAll => "keep_all".into(),
    };
    format!("{r}, {d}, {h}")
}

/// For DDS writers created directly (topic pub): the rustdds policies of a profile.
pub fn dds_policies(q: &QosProfile) -> rustdds::QosPolicies {
    q.into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_map_between_ros_and_dds() {
        assert_eq!(dds_topic_name("/wbc/targets").unwrap(), "rt/wbc/targets");
        assert_eq!(dds_topic_name("estop").unwrap(), "rt/estop");
        assert!(dds_topic_name("/a//b").is_err());
        assert!(dds_topic_name("/a b").is_err());
        assert!(dds_topic_name("/9lives").is_err());
        assert!(dds_topic_name("/").is_err());
        assert_eq!(ros_topic_name("rt/lowcmd").as_deref(), Some("/lowcmd"));
        assert_eq!(ros_topic_name("rq/reset/_Request"), None);
        assert_eq!(ros_topic_name("ros_discovery_info"), None);
        assert_eq!(
            ros_type_name("unitree_hg::msg::dds_::LowCmd_"),
            "unitree_hg/msg/LowCmd"
        );
        assert_eq!(
            ros_type_name("std_msgs::msg::dds_::String_"),
            "std_msgs/msg/String"
        );
        assert_eq!(ros_type_name("weird"), "weird");
    }

    fn ep(reliable: bool, transient_local: bool) -> Endpoint {
        Endpoint {
            topic: "/t".into(),
            type_name: "std_msgs/msg/Bool".into(),
            reliable,
            transient_local,
        }
    }

    #[test]
    fn subscription_qos_suits_every_publisher() {
        let q = matching_subscription_qos(&[ep(true, true)], 10);
        assert_eq!(describe_qos(&q), "reliable, transient_local, keep_last 10");
        let q = matching_subscription_qos(&[ep(true, true), ep(false, false)], 10);
        assert_eq!(describe_qos(&q), "best_effort, volatile, keep_last 10");
        let q = matching_subscription_qos(&[], 5);
        assert_eq!(describe_qos(&q), "reliable, volatile, keep_last 5");
    }

    #[test]
    fn qos_options_override() {
        let args = QosArgs {
            qos_reliability: Some(ReliabilityArg::BestEffort),
            qos_durability: Some(DurabilityArg::TransientLocal),
            qos_depth: Some(3),
        };
        assert_eq!(
            describe_qos(&args.apply(node_runtime::qos::reliable())),
            "best_effort, transient_local, keep_last 3"
        );
    }
}
