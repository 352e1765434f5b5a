//! QoS profiles as rosbag2 stores them (`offered_qos_profiles`), and their conversion to and from RustDDS.
//!
//! rosbag2 (Jazzy, metadata version 9) writes each profile as a map with lower-case enum names
//! (`reliability: best_effort`); older bags (version ≤ 8) and some writers use the rmw integer values
//! (`reliability: 2`), and the MCAP channel metadata holds the same list as one YAML string. Both forms are read.

use rustdds::policy::{Durability, History, Liveliness, Reliability};
use rustdds::{Duration as DdsDuration, QosPolicies, QosPolicyBuilder};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// `rmw_time_t` as rosbag2 writes it; `INFINITE` is rmw's "infinite" (`RMW_DURATION_INFINITE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RmwTime {
    pub sec: u64,
    pub nsec: u64,
}

impl RmwTime {
    pub const INFINITE: RmwTime = RmwTime {
        sec: 9_223_372_036,
        nsec: 854_775_807,
    };
    pub const ZERO: RmwTime = RmwTime { sec: 0, nsec: 0 };

    fn is_infinite(&self) -> bool {
        // rmw also uses 0 for "system default", which for deadline/lifespan/lease means infinite.
        *self == Self::INFINITE || *self == Self::ZERO || self.sec >= i32::MAX as u64
    }

    fn from_dds(d: DdsDuration) -> RmwTime {
        if d == DdsDuration::INFINITE {
            return Self::INFINITE;
        }
        let ns = d.to_nanoseconds().max(0) as u64;
        RmwTime {
            sec: ns / 1_000_000_000,
            nsec: ns % 1_000_000_000,
        }
    }

    fn to_dds(self) -> DdsDuration {
        if self.is_infinite() {
            DdsDuration::INFINITE
        } else {
            DdsDuration::from_nanos((self.sec * 1_000_000_000 + self.nsec) as i64)
        }
    }
}

macro_rules! rmw_enum {
    ($(#[$m:meta])* $name:ident { $($variant:ident = $num:expr, $text:expr;)* }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum $name { $($variant),* }

        impl $name {
            pub fn as_str(&self) -> &'static str {
                match self { $(Self::$variant => $text),* }
            }
            pub fn from_number(n: i64) -> Option<Self> {
                match n { $($num => Some(Self::$variant),)* _ => None }
            }
            pub fn from_text(s: &str) -> Option<Self> {
                match s.to_ascii_lowercase().as_str() { $($text => Some(Self::$variant),)* _ => None }
            }
        }

        impl Serialize for $name {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.as_str())
            }
        }

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                #[derive(Deserialize)]
                #[serde(untagged)]
                enum NumberOrText { N(i64), T(String) }
                let v = NumberOrText::deserialize(d)?;
                let parsed = match &v {
                    NumberOrText::N(n) => Self::from_number(*n),
                    NumberOrText::T(t) => Self::from_text(t),
                };
                parsed.ok_or_else(|| serde::de::Error::custom(format!(
                    "{} has no value {}", stringify!($name),
                    match v { NumberOrText::N(n) => n.to_string(), NumberOrText::T(t) => t },
                )))
            }
        }
    };
}

rmw_enum!(
    /// `rmw_qos_history_policy_e`.
    HistoryKind { SystemDefault = 0, "system_default"; KeepLast = 1, "keep_last"; KeepAll = 2, "keep_all"; Unknown = 3, "unknown"; }
);
rmw_enum!(
    /// `rmw_qos_reliability_policy_e`.
    ReliabilityKind { SystemDefault = 0, "system_default"; Reliable = 1, "reliable"; BestEffort = 2, "best_effort"; Unknown = 3, "unknown"; BestAvailable = 4, "best_available"; }
);
rmw_enum!(
    /// `rmw_qos_durability_policy_e`.
    DurabilityKind { SystemDefault = 0, "system_default"; TransientLocal = 1, "transient_local"; Volatile = 2, "volatile"; Unknown = 3, "unknown"; BestAvailable = 4, "best_available"; }
);
rmw_enum!(
    /// `rmw_qos_liveliness_policy_e`.
    LivelinessKind { SystemDefault = 0, "system_default"; Automatic = 1, "automatic"; ManualByNode = 2, "manual_by_node"; ManualByTopic = 3, "manual_by_topic"; Unknown = 4, "unknown"; BestAvailable = 5, "best_available"; }
);

/// One offered QoS profile, field for field as in rosbag2's `metadata.yaml`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct QosProfile {
    pub history: HistoryKind,
    pub depth: u64,
    pub reliability: ReliabilityKind,
    pub durability: DurabilityKind,
    pub deadline: RmwTime,
    pub lifespan: RmwTime,
    pub liveliness: LivelinessKind,
    pub liveliness_lease_duration: RmwTime,
    pub avoid_ros_namespace_conventions: bool,
}

/// Depth used on replay when the bag does not say (discovery does not carry a writer's history).
pub const DEFAULT_PLAY_DEPTH: i32 = 10;

/// Depth of a recorder's reader queue: large enough that a burst (a 500 Hz stream while the
/// writer thread is busy with an image chunk) never overwrites an untaken sample.
pub const RECORDER_READER_DEPTH: i32 = 1000;

impl Default for QosProfile {
    /// rclcpp's default: reliable, volatile, keep last 10.
    fn default() -> Self {
        QosProfile {
            history: HistoryKind::KeepLast,
            depth: 10,
            reliability: ReliabilityKind::Reliable,
            durability: DurabilityKind::Volatile,
            deadline: RmwTime::INFINITE,
            lifespan: RmwTime::INFINITE,
            liveliness: LivelinessKind::Automatic,
            liveliness_lease_duration: RmwTime::INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

impl QosProfile {
    /// The profile a discovered writer offers. Discovery carries no history, so it is recorded as
    /// `unknown` with depth 0, exactly as rosbag2 does.
    pub fn from_offered(q: &QosPolicies) -> QosProfile {
        let mut p = QosProfile {
            history: HistoryKind::Unknown,
            depth: 0,
            ..QosProfile::default()
        };
        // DDS defaults when the writer omits a policy: writers are reliable, volatile.
        p.reliability = match q.reliability() {
            Some(Reliability::BestEffort) => ReliabilityKind::BestEffort,
            _ => ReliabilityKind::Reliable,
        };
        p.durability = match q.durability() {
            Some(Durability::TransientLocal | Durability::Transient | Durability::Persistent) => {
                DurabilityKind::TransientLocal
            }
            _ => DurabilityKind::Volatile,
        };
        if let Some(d) = q.deadline() {
            p.deadline = RmwTime::from_dds(d.0);
        }
        if let Some(l) = q.lifespan() {
            p.lifespan = RmwTime::from_dds(l.duration);
        }
        if let Some(l) = q.liveliness() {
            let (kind, lease) = match l {
                Liveliness::Automatic { lease_duration } => {
                    (LivelinessKind::Automatic, lease_duration)
                }
                Liveliness::ManualByParticipant { lease_duration } => {
                    (LivelinessKind::ManualByNode, lease_duration)
                }
                Liveliness::ManualByTopic { lease_duration } => {
                    (LivelinessKind::ManualByTopic, lease_duration)
                }
            };
            p.liveliness = kind;
            p.liveliness_lease_duration = RmwTime::from_dds(lease);
        }
        if let Some(h) = q.history() {
            match h {
                History::KeepLast { depth } => {
                    p.history = HistoryKind::KeepLast;
                    p.depth = depth.max(0) as u64;
                }
                History::KeepAll => p.history = HistoryKind::KeepAll,
            }
        }
        p
    }

    pub fn is_best_effort(&self) -> bool {
        self.reliability == ReliabilityKind::BestEffort
    }

    pub fn is_transient_local(&self) -> bool {
        self.durability == DurabilityKind::TransientLocal
    }

    /// RustDDS QoS of a writer that offers this profile again (for replay).
    pub fn to_writer_qos(&self) -> QosPolicies {
        let depth = match (self.history, self.depth) {
            (HistoryKind::KeepLast, d) if d > 0 => d.min(i32::MAX as u64) as i32,
            _ => DEFAULT_PLAY_DEPTH,
        };
        let mut b = QosPolicyBuilder::new()
            .history(if self.history == HistoryKind::KeepAll {
                History::KeepAll
            } else {
                History::KeepLast { depth }
            })
            .reliability(if self.is_best_effort() {
                Reliability::BestEffort
            } else {
                Reliability::Reliable {
                    max_blocking_time: DdsDuration::from_millis(100),
                }
            })
            .durability(if self.is_transient_local() {
                Durability::TransientLocal
            } else {
                Durability::Volatile
            });
        if !self.deadline.is_infinite() {
            b = b.deadline(rustdds::policy::Deadline(self.deadline.to_dds()));
        }
        if !self.lifespan.is_infinite() {
            b = b.lifespan(rustdds::policy::Lifespan {
                duration: self.lifespan.to_dds(),
            });
        }
        b.build()
    }
}

/// A reader QoS that matches every one of the offered profiles (what rosbag2 calls adapting to the
/// offered QoS): reliable and transient local only when every writer offers it, since a reliable
/// reader does not match a best-effort writer.
pub fn reader_qos_for(offered: &[QosProfile]) -> QosPolicies {
    let reliable = !offered.is_empty() && offered.iter().all(|p| !p.is_best_effort());
    let transient = !offered.is_empty() && offered.iter().all(|p| p.is_transient_local());
    QosPolicyBuilder::new()
        .history(History::KeepLast {
            depth: RECORDER_READER_DEPTH,
        })
        .reliability(if reliable {
            Reliability::Reliable {
                max_blocking_time: DdsDuration::from_millis(100),
            }
        } else {
            Reliability::BestEffort
        })
        .durability(if transient {
            Durability::TransientLocal
        } else {
            Durability::Volatile
        })
        .build()
}

/// The YAML text of a list of profiles, as the MCAP channel metadata `offered_qos_profiles` holds it.
pub fn profiles_to_yaml_string(profiles: &[QosProfile]) -> String {
    if profiles.is_empty() {
        return String::new();
    }
    serde_yaml::to_string(profiles)
        .map(|s| s.trim_end().to_string())
        .unwrap_or_default()
}

/// Either form of `offered_qos_profiles`: a YAML list, or one YAML string holding that list.
pub fn profiles_from_yaml_value(
    v: &serde_yaml::Value,
) -> Result<Vec<QosProfile>, serde_yaml::Error> {
    match v {
        serde_yaml::Value::String(s) => profiles_from_yaml_string(s),
        serde_yaml::Value::Null => Ok(Vec::new()),
        other => serde_yaml::from_value(other.clone()),
    }
}

pub fn profiles_from_yaml_string(s: &str) -> Result<Vec<QosProfile>, serde_yaml::Error> {
    if s.trim().is_empty() {
        return Ok(Vec::new());
    }
    let v: serde_yaml::Value = bounded_yaml::value_from_str(s)?;
    if v.is_null() {
        return Ok(Vec::new());
    }
    serde_yaml::from_value(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_enum_forms_parse_and_text_form_is_written() {
        let v8 = "- history: 3\n  depth: 0\n  reliability: 2\n  durability: 2\n  deadline: {sec: 9223372036, nsec: 854775807}\n  lifespan: {sec: 9223372036, nsec: 854775807}\n  liveliness: 1\n  liveliness_lease_duration: {sec: 9223372036, nsec: 854775807}\n  avoid_ros_namespace_conventions: false";
        let p = profiles_from_yaml_string(v8).unwrap();
        assert_eq!(p.len(), 1);
        assert!(p[0].is_best_effort());
        assert_eq!(p[0].history, HistoryKind::Unknown);
        let text = profiles_to_yaml_string(&p);
        assert!(text.contains("reliability: best_effort"), "{text}");
        assert_eq!(profiles_from_yaml_string(&text).unwrap(), p);
    }

    #[test]
    fn wrong_enum_value_is_named() {
        let bad = "- history: keep_last\n  depth: 1\n  reliability: sometimes\n  durability: volatile\n  deadline: {sec: 0, nsec: 0}\n  lifespan: {sec: 0, nsec: 0}\n  liveliness: automatic\n  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false";
        let err = profiles_from_yaml_string(bad).unwrap_err().to_string();
        assert!(
            err.contains("ReliabilityKind has no value sometimes"),
            "{err}"
        );
    }

    #[test]
    fn reader_matches_weakest_writer() {
        let be = QosProfile {
            reliability: ReliabilityKind::BestEffort,
            ..Default::default()
        };
        let rel = QosProfile::default();
        assert!(!reader_qos_for(&[rel.clone(), be]).is_reliable());
        assert!(reader_qos_for(&[rel]).is_reliable());
    }
}
