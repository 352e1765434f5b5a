//! Run-time access to every message type of the `msgs` crate by its ROS name.
//!
//! `msgs::visit_type` turns a name into a generic call; here it builds a `&'static dyn MessageType` so the
//! verbs can hold "a type chosen at run time" as a value (decode here, print there) without generics.

use std::marker::PhantomData;

use anyhow::{anyhow, Context, Result};
use msgs::RosMessage;

/// A message type chosen at run time: conversions between its text forms (JSON, YAML) and CDR bytes.
/// The YAML ↔ CDR pair serves the tests today and the `bag` verbs planned next.
#[allow(dead_code)]
pub trait MessageType: Send + Sync {
    /// `pkg/msg/Name`.
    fn type_name(&self) -> &'static str;
    /// The full ros2msg definition (nested types appended, rosbag2 style).
    fn definition(&self) -> &'static str;
    /// JSON value → CDR bytes with the encapsulation header. Errors name the field path.
    fn json_to_cdr(&self, value: serde_json::Value) -> Result<Vec<u8>, FieldError>;
    /// YAML text → CDR bytes. Errors name the field path.
    fn yaml_to_cdr(&self, yaml: &str) -> Result<Vec<u8>, FieldError>;
    /// CDR bytes (with header) → JSON value.
    fn cdr_to_json(&self, bytes: &[u8]) -> Result<serde_json::Value>;
    /// CDR bytes (with header) → YAML text (block style, as `ros2 topic echo` prints).
    fn cdr_to_yaml(&self, bytes: &[u8]) -> Result<String>;
    /// The default value as YAML (`ros2 interface proto`).
    fn default_yaml(&self) -> String;
}

/// A value that does not fit the type: where (`pose.orientation.w`) and why.
#[derive(Debug, thiserror::Error)]
#[error("{}{message}", if path.is_empty() || path == "." { String::new() } else { format!("{path}: ") })]
pub struct FieldError {
    /// serde_path_to_error's path, `.` for the top level.
    pub path: String,
    pub message: String,
}

struct Typed<T>(PhantomData<fn() -> T>);

impl<T: RosMessage> MessageType for Typed<T> {
    fn type_name(&self) -> &'static str {
        T::TYPE_NAME
    }
    fn definition(&self) -> &'static str {
        T::DEFINITION
    }
    fn json_to_cdr(&self, value: serde_json::Value) -> Result<Vec<u8>, FieldError> {
        let msg: T = serde_path_to_error::deserialize(value).map_err(|e| FieldError {
            path: e.path().to_string(),
            message: e.inner().to_string(),
        })?;
        encode(&msg)
    }
    fn yaml_to_cdr(&self, yaml: &str) -> Result<Vec<u8>, FieldError> {
        let msg = parse_yaml::<T>(yaml)?;
        encode(&msg)
    }
    fn cdr_to_json(&self, bytes: &[u8]) -> Result<serde_json::Value> {
        let msg: T = msgs::cdr::from_bytes(bytes)
            .with_context(|| format!("not a valid {}", T::TYPE_NAME))?;
        Ok(serde_json::to_value(&msg)?)
    }
    fn cdr_to_yaml(&self, bytes: &[u8]) -> Result<String> {
        let msg: T = msgs::cdr::from_bytes(bytes)
            .with_context(|| format!("not a valid {}", T::TYPE_NAME))?;
        Ok(serde_yaml::to_string(&msg)?)
    }
    fn default_yaml(&self) -> String {
        serde_yaml::to_string(&T::default()).unwrap_or_default()
    }
}

fn encode<T: RosMessage>(msg: &T) -> Result<Vec<u8>, FieldError> {
    msgs::cdr::to_bytes(msg).map_err(|e| FieldError {
        path: String::new(),
        message: format!("cannot encode as CDR: {e}"),
    })
}

#[allow(dead_code)] // see MessageType
/// Parses YAML into `T`; an empty document is the default message (`ros2 topic pub /t T ''` does that).
pub fn parse_yaml<T: RosMessage>(yaml: &str) -> Result<T, FieldError> {
    if yaml.trim().is_empty() {
        return Ok(T::default());
    }
    let de = serde_yaml::Deserializer::from_str(yaml);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        // serde_yaml already starts its message with the path; keep one copy (and its line/column).
        let message = e.into_inner().to_string();
        let message = message
            .strip_prefix(&format!("{path}: "))
            .map(str::to_string)
            .unwrap_or(message);
        FieldError { path, message }
    })
}

struct Lookup;

impl msgs::TypeVisitor for Lookup {
    type Output = &'static dyn MessageType;
    fn visit<T: RosMessage>(self) -> Self::Output {
        // One zero-sized value per type, leaked once: types live for the whole program anyway.
        Box::leak(Box::new(Typed::<T>(PhantomData)))
    }
}

/// The type `name` denotes: `pkg/msg/Name`, `pkg/Name` or the DDS form `pkg::msg::dds_::Name_`.
pub fn lookup(name: &str) -> Result<&'static dyn MessageType> {
    msgs::visit_type(name, Lookup).ok_or_else(|| {
        anyhow!(
            "unknown message type '{name}' (`headctl interface list` lists the {} known ones)",
            msgs::ALL_TYPE_NAMES.len()
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_resolves_and_round_trips_its_default() {
        for name in msgs::ALL_TYPE_NAMES {
            let ty = lookup(name).unwrap();
            assert_eq!(ty.type_name(), *name);
            let bytes = ty.yaml_to_cdr(&ty.default_yaml()).unwrap();
            let json = ty.cdr_to_json(&bytes).unwrap();
            assert_eq!(ty.json_to_cdr(json).unwrap(), bytes, "{name}");
        }
    }

    #[test]
    fn short_names_resolve() {
        assert_eq!(
            lookup("head_msgs/HandEyeTargets").unwrap().type_name(),
            "head_msgs/msg/HandEyeTargets"
        );
        let err = lookup("head_msgs/msg/Nope").err().unwrap().to_string();
        assert!(err.contains("head_msgs/msg/Nope"), "{err}");
    }

    #[test]
    fn yaml_errors_name_the_field_path() {
        let ty = lookup("geometry_msgs/msg/PoseStamped").unwrap();
        let err = ty.yaml_to_cdr("{pose: {orientation: {w: a}}}").unwrap_err();
        assert_eq!(err.path, "pose.orientation.w");
        assert!(
            err.to_string()
                .starts_with("pose.orientation.w: invalid type: string \"a\", expected f64"),
            "{err}"
        );
        let err = ty.yaml_to_cdr("{pose: {position: {q: 1}}}").unwrap_err();
        assert!(err.to_string().contains("unknown field `q`"), "{err}");
        assert!(err.to_string().starts_with("pose.position"), "{err}");
    }

    #[test]
    fn yaml_errors_name_sequence_elements() {
        let ty = lookup("sensor_msgs/msg/JointState").unwrap();
        let err = ty
            .yaml_to_cdr("{name: [a, b], position: [1.0, x]}")
            .unwrap_err();
        assert!(err.to_string().starts_with("position[1]: "), "{err}");
    }

    #[test]
    fn json_errors_name_the_field_path() {
        let ty = lookup("geometry_msgs/msg/Pose").unwrap();
        let err = ty
            .json_to_cdr(serde_json::json!({"orientation": {"w": "a"}}))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "orientation.w: invalid type: string \"a\", expected f64"
        );
    }

    #[test]
    fn byte_arrays_are_lists_of_ints_in_yaml() {
        let ty = lookup("sensor_msgs/msg/Image").unwrap();
        let bytes = ty
            .yaml_to_cdr("{height: 1, width: 2, step: 2, data: [1, 255]}")
            .unwrap();
        assert_eq!(&bytes[bytes.len() - 6..], &[2, 0, 0, 0, 1, 255]);
        assert!(ty
            .cdr_to_yaml(&bytes)
            .unwrap()
            .contains("data:\n- 1\n- 255\n"));
        let err = ty.yaml_to_cdr("{data: [1, 256]}").unwrap_err();
        assert!(
            err.to_string()
                .starts_with("data[1]: invalid value: integer `256`"),
            "{err}"
        );
    }

    #[test]
    fn out_of_range_integers_are_refused() {
        let ty = lookup("head_msgs/msg/HandEyeTargets").unwrap();
        let err = ty.yaml_to_cdr("{source: 300}").unwrap_err();
        assert!(err.to_string().starts_with("source: "), "{err}");
    }
}
