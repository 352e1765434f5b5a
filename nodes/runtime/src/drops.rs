//! Bad-message accounting: validation helpers for common types, per-subscription drop
//! counters by reason, throttled logging of drops, and their diagnostic_msgs form.

use std::{
    collections::BTreeMap,
    sync::{Arc, Mutex},
};

use msgs::{
    builtin_interfaces::msg::Time,
    diagnostic_msgs::msg::{DiagnosticStatus, KeyValue},
    geometry_msgs::msg::{Point, Pose, PoseStamped, Quaternion},
    head_msgs::msg::JointCommand,
};

use crate::logging::Throttle;

/// Why a message could not be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum DropReason {
    NonFinite,
    NonUnitQuaternion,
    WrongLength,
    StaleStamp,
    OutsideImage,
    BadFrame,
    Malformed,
    Other,
}

impl DropReason {
    /// The key used in logs and diagnostics.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::NonFinite => "non_finite",
            Self::NonUnitQuaternion => "non_unit_quaternion",
            Self::WrongLength => "wrong_length",
            Self::StaleStamp => "stale_stamp",
            Self::OutsideImage => "outside_image",
            Self::BadFrame => "bad_frame",
            Self::Malformed => "malformed",
            Self::Other => "other",
        }
    }
}

/// A message failed validation.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub reason: DropReason,
    /// What exactly was wrong (`pose.orientation norm 0.5`), for the log line.
    pub detail: String,
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.reason.as_str(), self.detail)
    }
}

fn invalid(reason: DropReason, detail: impl Into<String>) -> Invalid {
    Invalid {
        reason,
        detail: detail.into(),
    }
}

/// Tolerance on |q| - 1 for a quaternion to count as a rotation. Loose enough for f32
/// round trips and renormalised filters, tight enough to catch a zero or unnormalised one.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Every value finite.
pub fn check_finite(what: &str, values: &[f64]) -> Result<(), Invalid> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(invalid(
            DropReason::NonFinite,
            format!("{what}[{i}] = {}", values[i]),
        )),
    }
}

pub fn check_point(what: &str, p: &Point) -> Result<(), Invalid> {
    check_finite(what, &[p.x, p.y, p.z])
}

/// Finite, and of unit norm within `tolerance`.
pub fn check_quaternion(what: &str, q: &Quaternion, tolerance: f64) -> Result<(), Invalid> {
    check_finite(what, &[q.x, q.y, q.z, q.w])?;
    let norm = (q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w).sqrt();
    if (norm - 1.0).abs() > tolerance {
        return Err(invalid(
            DropReason::NonUnitQuaternion,
            format!("{what} norm {norm:.6} (tolerance {tolerance})"),
        ));
    }
    Ok(())
}

pub fn check_pose(what: &str, pose: &Pose) -> Result<(), Invalid> {
    check_point(&format!("{what}.position"), &pose.position)?;
    check_quaternion(
        &format!("{what}.orientation"),
        &pose.orientation,
        QUATERNION_NORM_TOLERANCE,
    )
}

pub fn check_pose_stamped(msg: &PoseStamped) -> Result<(), Invalid> {
    check_pose("pose", &msg.pose)
}

/// Every array as long as `name` (or empty, meaning "not commanded"), `name` of
/// `expected_joints` entries when given, and every value finite.
pub fn check_joint_command(
    cmd: &JointCommand,
    expected_joints: Option<usize>,
) -> Result<(), Invalid> {
    let n = cmd.name.len();
    if let Some(expected) = expected_joints {
        if n != expected {
            return Err(invalid(
                DropReason::WrongLength,
                format!("name has {n} joints, expected {expected}"),
            ));
        }
    }
    for (field, values) in [
        ("position", &cmd.position),
        ("velocity", &cmd.velocity),
        ("effort", &cmd.effort),
        ("kp", &cmd.kp),
        ("kd", &cmd.kd),
    ] {
        if !values.is_empty() && values.len() != n {
            return Err(invalid(
                DropReason::WrongLength,
                format!("{field} has {} values for {n} joints", values.len()),
            ));
        }
        check_finite(field, values)?;
    }
    Ok(())
}

/// `stamp` no older than `max_age_s` before `now` (and not more than `max_age_s` ahead).
pub fn check_stamp_age(stamp: &Time, now: &Time, max_age_s: f64) -> Result<(), Invalid> {
    let age_s = now.as_secs_f64() - stamp.as_secs_f64();
    if age_s.abs() > max_age_s {
        return Err(invalid(
            DropReason::StaleStamp,
            format!("stamp {:.3} s old (limit {max_age_s} s)", age_s),
        ));
    }
    Ok(())
}

/// A pixel inside a `width` x `height` image (0 <= x < width, 0 <= y < height).
pub fn check_pixel(x: f64, y: f64, width: u32, height: u32) -> Result<(), Invalid> {
    check_finite("pixel", &[x, y])?;
    if x < 0.0 || y < 0.0 || x >= f64::from(width) || y >= f64::from(height) {
        return Err(invalid(
            DropReason::OutsideImage,
            format!("pixel ({x}, {y}) outside {width}x{height}"),
        ));
    }
    Ok(())
}

#[derive(Debug, Default)]
struct TopicCounts {
    accepted: u64,
    dropped: BTreeMap<DropReason, u64>,
}

/// All drop counters of a node. Cheap to clone.
#[derive(Clone, Default)]
pub struct DropCounters {
    topics: Arc<Mutex<BTreeMap<String, TopicCounts>>>,
    throttle: Arc<Throttle>,
}

/// The counter of one subscription.
#[derive(Clone)]
pub struct SubscriptionDrops {
    topic: String,
    counters: DropCounters,
}

impl DropCounters {
    pub fn new() -> Self {
        Self::default()
    }

    /// The counter for `topic` (its resolved name); counts start at zero.
    pub fn for_topic(&self, topic: &str) -> SubscriptionDrops {
        if let Ok(mut t) = self.topics.lock() {
            t.entry(topic.to_owned()).or_default();
        }
        SubscriptionDrops {
            topic: topic.to_owned(),
            counters: self.clone(),
        }
    }

    /// Dropped messages of `topic` for `reason`.
    pub fn dropped(&self, topic: &str, reason: DropReason) -> u64 {
        self.topics
            .lock()
            .ok()
            .and_then(|t| t.get(topic).and_then(|c| c.dropped.get(&reason).copied()))
            .unwrap_or(0)
    }

    pub fn total_dropped(&self) -> u64 {
        self.topics
            .lock()
            .map(|t| t.values().flat_map(|c| c.dropped.values()).sum())
            .unwrap_or(0)
    }

    /// A DiagnosticStatus for the node's `*/diagnostics`: WARN when anything was dropped, one
    /// `<topic>/accepted` and one `<topic>/dropped/<reason>` entry per counter.
    pub fn to_status(&self, name: &str, hardware_id: &str) -> DiagnosticStatus {
        let mut values = Vec::new();
        let mut total = 0;
        if let Ok(t) = self.topics.lock() {
            for (topic, c) in t.iter() {
                values.push(KeyValue {
                    key: format!("{topic}/accepted"),
                    value: c.accepted.to_string(),
                });
                for (reason, n) in &c.dropped {
                    total += n;
                    values.push(KeyValue {
                        key: format!("{topic}/dropped/{}", reason.as_str()),
                        value: n.to_string(),
                    });
                }
            }
        }
        DiagnosticStatus {
            level: if total == 0 {
                DiagnosticStatus::OK
            } else {
                DiagnosticStatus::WARN
            },
            name: name.to_owned(),
            message: if total == 0 {
                "no messages dropped".to_owned()
            } else {
                format!("{total} messages dropped")
            },
            hardware_id: hardware_id.to_owned(),
            values,
        }
    }
}

impl SubscriptionDrops {
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Count a message that was used.
    pub fn accept(&self) {
        if let Ok(mut t) = self.counters.topics.lock() {
            t.entry(self.topic.clone()).or_default().accepted += 1;
        }
    }

    /// Count a dropped message and log it (at most once per second per topic and reason).
    pub fn drop_message(&self, why: &Invalid) {
        if let Ok(mut t) = self.counters.topics.lock() {
            *t.entry(self.topic.clone())
                .or_default()
                .dropped
                .entry(why.reason)
                .or_default() += 1;
        }
        let key = format!("{}/{}", self.topic, why.reason.as_str());
        self.counters.throttle.log(
            log::Level::Warn,
            &key,
            format_args!("dropped a message on {}: {why}", self.topic),
        );
    }

    /// Validate with `check`: count and pass on a good message, count and log a bad one.
    pub fn filter<M>(&self, msg: M, check: impl FnOnce(&M) -> Result<(), Invalid>) -> Option<M> {
        match check(&msg) {
            Ok(()) => {
                self.accept();
                Some(msg)
            }
            Err(why) => {
                self.drop_message(&why);
                None
            }
        }
    }

    pub fn dropped(&self, reason: DropReason) -> u64 {
        self.counters.dropped(&self.topic, reason)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, q: (f64, f64, f64, f64)) -> PoseStamped {
        let mut p = PoseStamped::default();
        p.pose.position.x = x;
        p.pose.orientation = Quaternion {
            x: q.0,
            y: q.1,
            z: q.2,
            w: q.3,
        };
        p
    }

    #[test]
    fn pose_checks() {
        assert!(check_pose_stamped(&pose(1.0, (0.0, 0.0, 0.0, 1.0))).is_ok());
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(check_pose_stamped(&pose(1.0, (0.0, 0.0, h, h))).is_ok());
        assert_eq!(
            check_pose_stamped(&pose(f64::NAN, (0.0, 0.0, 0.0, 1.0)))
                .unwrap_err()
                .reason,
            DropReason::NonFinite
        );
        assert_eq!(
            check_pose_stamped(&pose(0.0, (0.0, 0.0, 0.0, 0.0)))
                .unwrap_err()
                .reason,
            DropReason::NonUnitQuaternion
        );
        assert_eq!(
            check_pose_stamped(&pose(0.0, (0.0, 0.0, f64::INFINITY, 1.0)))
                .unwrap_err()
                .reason,
            DropReason::NonFinite
        );
    }

    #[test]
    fn joint_command_checks() {
        let mut c = JointCommand {
            name: vec!["a".into(), "b".into()],
            position: vec![0.1, 0.2],
            kp: vec![10.0, 10.0],
            ..Default::default()
        };
        assert!(check_joint_command(&c, Some(2)).is_ok());
        assert_eq!(
            check_joint_command(&c, Some(3)).unwrap_err().reason,
            DropReason::WrongLength
        );
        c.kd = vec![1.0];
        let e = check_joint_command(&c, None).unwrap_err();
        assert_eq!(e.reason, DropReason::WrongLength);
        assert!(e.detail.contains("kd"));
        c.kd = vec![1.0, f64::NAN];
        assert_eq!(
            check_joint_command(&c, None).unwrap_err().reason,
            DropReason::NonFinite
        );
    }

    #[test]
    fn stamp_and_pixel_checks() {
        let now = Time::from_secs_f64(100.0);
        assert!(check_stamp_age(&Time::from_secs_f64(99.9), &now, 0.5).is_ok());
        assert_eq!(
            check_stamp_age(&Time::from_secs_f64(90.0), &now, 0.5)
                .unwrap_err()
                .reason,
            DropReason::StaleStamp
        );
        assert!(check_pixel(639.5, 0.0, 640, 480).is_ok());
        assert_eq!(
            check_pixel(640.0, 10.0, 640, 480).unwrap_err().reason,
            DropReason::OutsideImage
        );
        assert_eq!(
            check_pixel(-1.0, 10.0, 640, 480).unwrap_err().reason,
            DropReason::OutsideImage
        );
    }

    #[test]
    fn counters_and_diagnostic_status() {
        let counters = DropCounters::new();
        let sub = counters.for_topic("/pose");
        assert_eq!(
            counters.to_status("n: drops", "hw").level,
            DiagnosticStatus::OK
        );
        assert!(sub
            .filter(pose(1.0, (0.0, 0.0, 0.0, 1.0)), check_pose_stamped)
            .is_some());
        for _ in 0..3 {
            assert!(sub
                .filter(pose(f64::NAN, (0.0, 0.0, 0.0, 1.0)), check_pose_stamped)
                .is_none());
        }
        assert!(sub
            .filter(pose(0.0, (0.0, 0.0, 0.0, 2.0)), check_pose_stamped)
            .is_none());
        assert_eq!(sub.dropped(DropReason::NonFinite), 3);
        assert_eq!(counters.total_dropped(), 4);
        let s = counters.to_status("pose_listener: dropped messages", "");
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert_eq!(s.message, "4 messages dropped");
        let kv: Vec<(String, String)> = s.values.into_iter().map(|k| (k.key, k.value)).collect();
        assert_eq!(
            kv,
            [
                ("/pose/accepted".to_owned(), "1".to_owned()),
                ("/pose/dropped/non_finite".to_owned(), "3".to_owned()),
                (
                    "/pose/dropped/non_unit_quaternion".to_owned(),
                    "1".to_owned()
                ),
            ]
        );
    }
}
