//! Message types by name: definitions for MCAP schemas and DDS type names, for known and unknown types.

use msgs::{RosMessage, TypeVisitor};

struct Definition;

impl TypeVisitor for Definition {
    type Output = &'static str;
    fn visit<T: RosMessage>(self) -> &'static str {
        T::DEFINITION
    }
}

/// The full `ros2msg` definition of a `msgs` type (`pkg/msg/Name`), or an empty string when unknown.
pub fn definition_of(type_name: &str) -> String {
    match msgs::canonical_type_name(type_name) {
        Some(name) => msgs::visit_type(&name, Definition)
            .map(str::to_string)
            .unwrap_or_default(),
        None => String::new(),
    }
}

/// Whether the `msgs` crate knows the type.
pub fn is_known(type_name: &str) -> bool {
    msgs::canonical_type_name(type_name).is_some()
}

/// `pkg/msg/Name` → `pkg::msg::dds_::Name_`, the DDS type name ROS 2 middlewares use (for any type).
pub fn dds_type_name(type_name: &str) -> String {
    let parts: Vec<&str> = type_name.split('/').collect();
    match parts.as_slice() {
        [pkg, kind, name] => format!("{pkg}::{kind}::dds_::{name}_"),
        [pkg, name] => format!("{pkg}::msg::dds_::{name}_"),
        _ => type_name.to_string(),
    }
}

/// `pkg::msg::dds_::Name_` → `pkg/msg/Name`; None for a DDS type that is not a ROS 2 one.
pub fn ros_type_name(dds_type: &str) -> Option<String> {
    let parts: Vec<&str> = dds_type.split("::").collect();
    match parts.as_slice() {
        [pkg, kind, "dds_", name] => Some(format!(
            "{pkg}/{kind}/{}",
            name.strip_suffix('_').unwrap_or(name)
        )),
        _ => None,
    }
}

/// ROS topic name of a DDS topic (`rt/foo` → `/foo`); None for non-topic DDS names (services, `ros_discovery_info`).
pub fn ros_topic_name(dds_topic: &str) -> Option<String> {
    dds_topic.strip_prefix("rt/").map(|t| format!("/{t}"))
}

/// DDS topic name of a ROS topic (`/foo` → `rt/foo`).
pub fn dds_topic_name(ros_topic: &str) -> String {
    format!("rt/{}", ros_topic.trim_start_matches('/'))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_convert_both_ways() {
        assert_eq!(
            dds_type_name("unitree_hg/msg/LowState"),
            "unitree_hg::msg::dds_::LowState_"
        );
        assert_eq!(
            ros_type_name("unitree_hg::msg::dds_::LowState_").as_deref(),
            Some("unitree_hg/msg/LowState")
        );
        assert_eq!(ros_type_name("DCPSParticipant"), None);
        assert_eq!(ros_topic_name("rt/lowstate").as_deref(), Some("/lowstate"));
        assert_eq!(ros_topic_name("rq/foo/_action/send_goalRequest"), None);
        assert_eq!(
            dds_topic_name("/nav_camera/image_raw"),
            "rt/nav_camera/image_raw"
        );
    }

    #[test]
    fn known_types_have_definitions() {
        assert!(definition_of("sensor_msgs/msg/Image").contains("uint8[] data"));
        assert!(definition_of("nope_msgs/msg/Nope").is_empty());
    }
}
