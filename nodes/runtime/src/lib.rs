//! The node runtime every HEAD node is built on (ros2-client 0.12 over RustDDS 0.15).
//!
//! See README.md for the API, the argument forms, the QoS table and how to write a node.

pub mod args;
pub mod context;
pub mod names;
pub mod params;
pub mod qos;

pub use context::{context_from_env, NetworkConfig};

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
