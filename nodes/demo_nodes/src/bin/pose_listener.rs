//! `pose_listener`: subscribes geometry_msgs/PoseStamped on `pose`, drops unusable ones
//! (non-finite values, non-unit quaternion) and counts them, echoes the good ones on
//! `~/accepted` and publishes its drop counters on `~/diagnostics` at `diagnostics_hz`.

use futures::StreamExt;
use msgs::{
    diagnostic_msgs::msg::DiagnosticArray, geometry_msgs::msg::PoseStamped, std_msgs::msg::Header,
};
use node_runtime::{drops, qos, RosNode};

/// Depth of the pose subscription: a state stream, keep a few.
const POSE_QUEUE_DEPTH: usize = 10;

fn main() {
    let mut node = RosNode::init("pose_listener", |p| {
        p.double("diagnostics_hz", 1.0)
            .range(0.1, 100.0)
            .description("Rate of ~/diagnostics");
    });
    if let Err(e) = run(&mut node) {
        log::error!("{e:#}");
        std::process::exit(1);
    }
}

fn run(node: &mut RosNode) -> anyhow::Result<()> {
    let (poses, pose_drops) =
        node.create_checked_subscription::<PoseStamped>("pose", qos::sensor(POSE_QUEUE_DEPTH))?;
    let accepted = node.create_publisher::<PoseStamped>("~/accepted", qos::reliable())?;
    let diagnostics = node.create_publisher::<DiagnosticArray>("~/diagnostics", qos::reliable())?;
    let mut rate = node.rate(node.param("diagnostics_hz")?);
    log::info!(
        "listening on {}, echoing to {}",
        node.resolve_name("pose")?,
        node.resolve_name("~/accepted")?
    );
    let node_ref = &*node;
    let echo = async {
        let stream = poses.async_stream();
        futures::pin_mut!(stream);
        while let Some(sample) = stream.next().await {
            match sample {
                Ok((pose, _info)) => {
                    if let Some(good) = pose_drops.filter(pose, drops::check_pose_stamped) {
                        if let Err(e) = accepted.publish(good) {
                            log::warn!("echo failed: {e:?}");
                        }
                    }
                }
                Err(e) => pose_drops.drop_message(&drops::Invalid {
                    reason: drops::DropReason::Malformed,
                    detail: e.to_string(),
                }),
            }
        }
        anyhow::Ok(())
    };
    let report = async {
        while rate.sleep().await {
            let array = DiagnosticArray {
                header: Header {
                    stamp: node_ref.now(),
                    frame_id: String::new(),
                },
                status: vec![node_ref.drop_status()],
            };
            if let Err(e) = diagnostics.publish(array) {
                log::warn!("diagnostics publish failed: {e:?}");
            }
        }
        anyhow::Ok(())
    };
    node_ref.run(async {
        futures::future::try_join(echo, report).await?;
        Ok(())
    })
}
