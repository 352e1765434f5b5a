//! QoS presets of DESIGN.md. Use these rather than building profiles by hand, so every node
//! (and any rclpy/rclcpp replacement that follows the table in the README) matches.

use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};

/// Depth of [`sensor`] when a node has no reason to choose another.
pub const SENSOR_DEFAULT_DEPTH: usize = 5;

/// How long a reliable `publish` waits for room in the send window before it reports
/// `WouldBlock`; commands are small and frequent, a stalled reader must not stall the node.
pub const RELIABLE_MAX_BLOCKING: std::time::Duration = std::time::Duration::from_millis(100);

/// Images and state streams: best effort, keep last `depth`, volatile (like rclcpp's
/// `SensorDataQoS`). A late sample is worth less than a fresh one.
pub fn sensor(depth: usize) -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::BestEffort)
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: depth.max(1),
        })
}

/// Targets, commands and status: reliable, keep last 1, volatile. Only the newest one matters,
/// but it must arrive.
pub fn reliable() -> QosProfile {
    QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(RELIABLE_MAX_BLOCKING),
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 1 })
}

/// `estop` and `robot_description`: reliable, transient local, keep last 1, so a node that
/// starts late still receives the last value (a "latched" topic).
pub fn latched() -> QosProfile {
    reliable().durability(Durability::TransientLocal)
}

/// In a lockstep simulation every best-effort profile becomes reliable (same history and
/// durability): a sample lost on a loaded machine would make that run differ from the next, and
/// the world waits for each sample anyway. The simulator does the same with its own writers and
/// readers, and a best-effort reader (`ros2 topic echo`, a bag) still matches a reliable writer.
/// Never used on the robot (lockstep is off there).
pub fn for_lockstep(qos: QosProfile) -> QosProfile {
    match qos.reliability {
        Reliability::BestEffort => qos.reliability(reliable().reliability),
        Reliability::Reliable { .. } => qos,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_match_the_design_table() {
        let s = sensor(3);
        assert_eq!(s.reliability, Reliability::BestEffort);
        assert_eq!(s.durability, Durability::Volatile);
        assert_eq!(s.history, History::KeepLast { depth: 3 });
        assert_eq!(sensor(0).history, History::KeepLast { depth: 1 });

        let r = reliable();
        assert!(matches!(r.reliability, Reliability::Reliable { .. }));
        assert_eq!(r.durability, Durability::Volatile);
        assert_eq!(r.history, History::KeepLast { depth: 1 });

        let upgraded = for_lockstep(sensor(3));
        assert!(matches!(upgraded.reliability, Reliability::Reliable { .. }));
        assert_eq!(upgraded.history, History::KeepLast { depth: 3 });
        assert_eq!(upgraded.durability, Durability::Volatile);
        assert_eq!(for_lockstep(latched()), latched());

        let l = latched();
        assert!(matches!(l.reliability, Reliability::Reliable { .. }));
        assert_eq!(l.durability, Durability::TransientLocal);
        assert_eq!(l.history, History::KeepLast { depth: 1 });
    }
}
