//! `headctl topic echo TOPIC [TYPE]`: messages as YAML documents, each followed by `---`, like `ros2 topic echo`.

use std::io::Write;
use std::time::{Duration, Instant};

use anyhow::{Context as _, Result};
use clap::Args;
use msgs::RosMessage;
use ros2_client::{MessageTypeName, Name};

use super::dds::{self, QosArgs};

/// ros2 topic echo's default history depth.
const DEFAULT_DEPTH: usize = 10;
/// How long echo waits for a publisher to learn the type, when neither TYPE nor --timeout is given.
const DEFAULT_TYPE_DISCOVERY_TIMEOUT_S: f64 = 5.0;
/// How often the receive loop looks at the stop flag and the timeout.
const RECEIVE_POLL: Duration = Duration::from_millis(50);
/// After `--once`, stay a moment so the reader can acknowledge the sample: a reliable publisher such as
/// `headctl topic pub --once` waits for that acknowledgement before it exits.
const ONCE_ACK_LINGER: Duration = Duration::from_millis(300);

#[derive(Debug, Args)]
pub struct EchoArgs {
    /// Topic, e.g. /wbc/targets.
    pub topic: String,
    /// Message type, e.g. head_msgs/msg/HandEyeTargets (default: the type its publishers announce).
    pub type_name: Option<String>,
    /// Print the first message and exit.
    #[arg(long)]
    pub once: bool,
    #[command(flatten)]
    pub qos: QosArgs,
    /// Print arrays as their length instead of their elements.
    #[arg(long)]
    pub no_arr: bool,
    /// Give up (exit 1) when no message arrived for this many seconds; also how long to look for a
    /// publisher when TYPE is omitted (default 5 s for that, and wait for messages forever).
    #[arg(long)]
    pub timeout: Option<f64>,
}

pub fn run(a: EchoArgs) -> Result<i32> {
    let topic = dds::absolute_topic(&a.topic)?;
    let timeout = a
        .timeout
        .map(|t| super::seconds(t, "--timeout"))
        .transpose()?;
    let context = dds::context()?;
    let discovery_timeout =
        timeout.unwrap_or(Duration::from_secs_f64(DEFAULT_TYPE_DISCOVERY_TIMEOUT_S));
    let (ty, publishers) =
        super::resolve_type(&context, &topic, a.type_name.as_deref(), discovery_timeout)?;
    let depth = a.qos.qos_depth.unwrap_or(DEFAULT_DEPTH);
    let qos = a
        .qos
        .apply(dds::matching_subscription_qos(&publishers, depth));
    log::info!(
        "subscribing to {topic} [{}] with {}",
        ty.type_name(),
        dds::describe_qos(&qos)
    );
    let job = Echo {
        context,
        topic,
        qos,
        once: a.once,
        no_arr: a.no_arr,
        timeout,
    };
    msgs::visit_type(ty.type_name(), job).expect("type came from the msgs crate")
}

struct Echo {
    context: ros2_client::Context,
    topic: String,
    qos: ros2_client::QosProfile,
    once: bool,
    no_arr: bool,
    timeout: Option<Duration>,
}

impl msgs::TypeVisitor for Echo {
    type Output = Result<i32>;
    fn visit<T: RosMessage>(self) -> Result<i32> {
        let mut node = dds::cli_node(&self.context, "echo")?;
        let name =
            Name::parse(&self.topic).map_err(|e| anyhow::anyhow!("topic {}: {e:?}", self.topic))?;
        let topic = node
            .create_topic(&name, MessageTypeName::new(T::PACKAGE, T::NAME), &self.qos)
            .context("creating the topic")?;
        let subscription = node
            .create_subscription::<T>(&topic, Some(self.qos.clone()))
            .context("creating the subscription")?;
        let stop = super::stop_flag()?;
        let mut last_message = Instant::now();
        let mut dropped = 0u64;
        let mut out = std::io::stdout().lock();
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            if let Some(t) = self.timeout {
                if last_message.elapsed() >= t {
                    eprintln!(
                        "headctl: no message on {} within {:.1} s",
                        self.topic,
                        t.as_secs_f64()
                    );
                    return Ok(1);
                }
            }
            let received = smol::block_on(smol::future::or(
                async { Some(subscription.async_take().await) },
                async {
                    smol::Timer::after(RECEIVE_POLL).await;
                    None
                },
            ));
            match received {
                None => continue,
                Some(Err(e)) => {
                    dropped += 1;
                    eprintln!("headctl: dropped a sample that is not a valid {} ({dropped} so far): {e:?}", T::TYPE_NAME);
                }
                Some(Ok((msg, _info))) => {
                    last_message = Instant::now();
                    writeln!(out, "{}---", to_yaml(&msg, self.no_arr)?)?;
                    out.flush()?;
                    if self.once {
                        std::thread::sleep(ONCE_ACK_LINGER);
                        return Ok(0);
                    }
                }
            }
        }
        Ok(0)
    }
}

/// The message as `ros2 topic echo` prints it: block YAML, fields in definition order.
pub fn to_yaml<T: serde::Serialize>(msg: &T, no_arr: bool) -> Result<String> {
    if !no_arr {
        return Ok(serde_yaml::to_string(msg)?);
    }
    let mut value = serde_yaml::to_value(msg)?;
    hide_arrays(&mut value);
    Ok(serde_yaml::to_string(&value)?)
}

fn hide_arrays(v: &mut serde_yaml::Value) {
    use serde_yaml::Value;
    match v {
        Value::Sequence(items) => *v = Value::String(format!("<sequence length: {}>", items.len())),
        Value::Mapping(m) => m.iter_mut().for_each(|(_, v)| hide_arrays(v)),
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaml_is_block_style_in_field_order() {
        let mut p = msgs::geometry_msgs::msg::PoseStamped::default();
        p.header.frame_id = "world".into();
        p.pose.position.x = 1.5;
        let y = to_yaml(&p, false).unwrap();
        assert!(
            y.starts_with("header:\n  stamp:\n    sec: 0\n    nanosec: 0\n  frame_id: world\npose:\n  position:\n    x: 1.5\n"),
            "{y}"
        );
    }

    #[test]
    fn no_arr_replaces_sequences_by_their_length() {
        let j = msgs::sensor_msgs::msg::JointState {
            position: vec![1.0, 2.0, 3.0],
            ..Default::default()
        };
        let y = to_yaml(&j, true).unwrap();
        assert!(y.contains("position: '<sequence length: 3>'"), "{y}");
        assert!(y.contains("name: '<sequence length: 0>'"), "{y}");
    }
}
