//! The node runtime every HEAD node is built on (ros2-client 0.12 over RustDDS 0.15).
//!
//! ```no_run
//! use node_runtime::{qos, RosNode};
//! use msgs::std_msgs::msg::String as StringMsg;
//!
//! let mut node = RosNode::init("talker", |p| {
//!     p.double("rate_hz", 10.0).range(1.0, 1000.0).description("publish rate");
//! });
//! let rate_hz: f64 = node.param("rate_hz").unwrap();
//! let publisher = node.create_publisher::<StringMsg>("chatter", qos::reliable()).unwrap();
//! let mut rate = node.rate(rate_hz);
//! node.run(async {
//!     while rate.sleep().await {
//!         publisher.publish(StringMsg { data: "hello".into() })?;
//!     }
//!     Ok(())
//! })
//! .unwrap();
//! ```
//!
//! See README.md for the argument forms, the QoS table, the service mapping and more.

pub mod action;
pub mod args;
pub mod context;
pub mod drops;
pub mod lockstep;
pub mod logging;
pub mod names;
pub mod node;
pub mod param_services;
pub mod params;
pub mod publisher;
pub mod qos;
pub mod shutdown;
pub mod time;

pub use action::{ActionRequest, GoalEnd, GoalServer};
pub use context::{context_from_env, NetworkConfig};
pub use drops::{DropCounters, DropReason, Invalid, SubscriptionDrops};
pub use lockstep::Lockstep;
pub use logging::Throttle;
pub use node::{InitError, InitOptions, RosNode, Wire};
pub use params::{Declarations, ParamError};
pub use publisher::{Publisher, Receipt};
pub use shutdown::Shutdown;
pub use time::{Clock, Rate};

pub use ros2_client;

use ros2_client::MessageTypeName;

/// The ROS 2 topic type of a generated message type, e.g. `geometry_msgs/msg/Pose`, for
/// ros2-client's `create_topic`. Meant for `msg` types (topics never carry `srv` parts).
pub fn topic_type<T: msgs::RosMessage>() -> MessageTypeName {
    MessageTypeName::new(T::PACKAGE, T::NAME)
}

#[cfg(test)]
mod tests {
    #[test]
    fn topic_type_gives_the_dds_type_name() {
        let t = super::topic_type::<msgs::geometry_msgs::msg::PoseStamped>();
        assert_eq!(t.dds_msg_type(), "geometry_msgs::msg::dds_::PoseStamped_");
    }
}
