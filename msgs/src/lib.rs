//! ROS 2 message types of HEAD on ROS 2.
//!
//! Every type is generated at build time from the interface files of this crate (`interfaces/` for the
//! standard ROS 2 types the system uses, `head_msgs/` and `unitree_hg/` for its own), so a `.msg` file is
//! the one place a field is defined. The serde forms are byte-identical on the wire to what rosidl
//! generates (CDR / XCDR1, little endian): fixed arrays carry no length, sequences and strings do,
//! `uint8[]` is written as one byte buffer (which is also what keeps images cheap).
//!
//! ```
//! use msgs::{geometry_msgs::msg::Pose, RosMessage};
//! let bytes = msgs::cdr::to_bytes(&Pose::default()).unwrap();
//! assert_eq!(bytes.len(), 4 + 7 * 8); // encapsulation header, then seven doubles
//! assert_eq!(Pose::TYPE_NAME, "geometry_msgs/msg/Pose");
//! ```

pub mod cdr;
#[cfg(feature = "nalgebra")]
pub mod geometry;
pub mod support;
pub mod time;
pub mod unitree;

include!(concat!(env!("OUT_DIR"), "/interfaces.rs"));

/// What every generated interface type offers: its ROS name and its full `ros2msg` definition.
pub trait RosMessage:
    serde::Serialize
    + serde::de::DeserializeOwned
    + Default
    + Clone
    + std::fmt::Debug
    + PartialEq
    + Send
    + Sync
    + 'static
{
    /// ROS package, e.g. `geometry_msgs`.
    const PACKAGE: &'static str;
    /// `msg`, `srv` or `action`.
    const KIND: &'static str;
    /// ROS type name inside the package, e.g. `Pose` or `Trigger_Request`.
    const NAME: &'static str;
    /// `pkg/kind/Name`, as `ros2 topic` and rosbag2 write it.
    const TYPE_NAME: &'static str;
    /// The message definition with every nested type appended, as rosbag2 stores it in MCAP schemas.
    const DEFINITION: &'static str;

    /// `header.stamp` of a message whose first-level field `header` is a `std_msgs/Header`.
    fn header_stamp(&self) -> Option<&crate::builtin_interfaces::msg::Time> {
        None
    }

    /// The DDS type name that ROS 2 middlewares use, e.g. `geometry_msgs::msg::dds_::Pose_`.
    fn dds_type_name() -> String {
        format!("{}::{}::dds_::{}_", Self::PACKAGE, Self::KIND, Self::NAME)
    }
}

/// A function generic over the message type, called by [`visit_type`] with the type a name denotes.
pub trait TypeVisitor {
    type Output;
    fn visit<T: RosMessage>(self) -> Self::Output;
}

/// `pkg/msg/Name` for `pkg/msg/Name`, `pkg/Name` or the DDS form `pkg::msg::dds_::Name_`;
/// `None` when no type of this crate has that name.
pub fn canonical_type_name(name: &str) -> Option<String> {
    let name = name.trim();
    let parts: Vec<&str> = if name.contains("::") {
        let p: Vec<&str> = name.split("::").filter(|s| *s != "dds_").collect();
        if p.len() != 3 {
            return None;
        }
        vec![p[0], p[1], p[2].strip_suffix('_').unwrap_or(p[2])]
    } else {
        name.split('/').collect()
    };
    let found = match parts.as_slice() {
        [pkg, kind, ty] => ALL_TYPE_NAMES
            .iter()
            .find(|n| **n == format!("{pkg}/{kind}/{ty}")),
        [pkg, ty] => ALL_TYPE_NAMES.iter().find(|n| {
            let mut it = n.split('/');
            it.next() == Some(pkg) && it.nth(1) == Some(ty)
        }),
        _ => None,
    };
    found.map(|s| s.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_in_every_spelling() {
        for spelled in [
            "geometry_msgs/msg/Pose",
            "geometry_msgs/Pose",
            "geometry_msgs::msg::dds_::Pose_",
        ] {
            assert_eq!(
                canonical_type_name(spelled).as_deref(),
                Some("geometry_msgs/msg/Pose")
            );
        }
        assert_eq!(canonical_type_name("geometry_msgs/msg/Nope"), None);
        assert_eq!(
            canonical_type_name("std_srvs/srv/Trigger_Request").as_deref(),
            Some("std_srvs/srv/Trigger_Request")
        );
    }

    #[test]
    fn defaults_follow_the_interface_files() {
        let q = geometry_msgs::msg::Quaternion::default();
        assert_eq!((q.x, q.y, q.z, q.w), (0.0, 0.0, 0.0, 1.0));
        assert_eq!(head_msgs::msg::HandEyeTargets::SOURCE_TELEOP, 2);
        assert_eq!(unitree_hg::msg::LowCmd::default().motor_cmd.len(), 35);
    }

    #[test]
    fn definitions_include_nested_types_once() {
        let d = head_msgs::msg::HandEyeTargets::DEFINITION;
        assert_eq!(d.matches("MSG: geometry_msgs/Pose\n").count(), 1);
        assert_eq!(d.matches("MSG: builtin_interfaces/Time\n").count(), 1);
        assert!(d.starts_with("# 6D targets"));
    }

    #[test]
    fn yaml_names_the_wrong_field() {
        let err =
            serde_yaml::from_str::<geometry_msgs::msg::Point>("{x: 1.0, q: 2.0}").unwrap_err();
        assert!(err.to_string().contains("unknown field `q`"), "{err}");
        let p: geometry_msgs::msg::Point = serde_yaml::from_str("{y: 2}").unwrap();
        assert_eq!((p.x, p.y), (0.0, 2.0));
    }
}
