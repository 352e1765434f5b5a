//! Conversions between `builtin_interfaces` times and seconds.

use crate::builtin_interfaces::msg::{Duration, Time};

impl Time {
    /// A time from seconds since the epoch (or since simulation start). Negative values saturate at 0.
    pub fn from_secs_f64(secs: f64) -> Self {
        let secs = secs.max(0.0);
        let whole = secs.floor();
        let mut nanosec = ((secs - whole) * 1e9).round() as u64;
        let mut sec = whole as i64;
        if nanosec >= 1_000_000_000 {
            nanosec -= 1_000_000_000;
            sec += 1;
        }
        Time {
            sec: sec.min(i32::MAX as i64) as i32,
            nanosec: nanosec as u32,
        }
    }

    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    pub fn as_nanos(&self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nanosec as i64
    }

    pub fn from_nanos(nanos: i64) -> Self {
        let nanos = nanos.max(0);
        Time {
            sec: (nanos / 1_000_000_000).min(i32::MAX as i64) as i32,
            nanosec: (nanos % 1_000_000_000) as u32,
        }
    }

    /// True for the all-zero stamp, which ROS uses for "no time given".
    pub fn is_zero(&self) -> bool {
        self.sec == 0 && self.nanosec == 0
    }
}

impl Duration {
    pub fn from_secs_f64(secs: f64) -> Self {
        let whole = secs.floor();
        Duration {
            sec: whole as i32,
            nanosec: ((secs - whole) * 1e9).round().min(999_999_999.0) as u32,
        }
    }

    pub fn as_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_round_trip() {
        for s in [0.0, 1.5, 12345.000000001, 1.999_999_999_9] {
            let t = Time::from_secs_f64(s);
            assert!(t.nanosec < 1_000_000_000);
            assert!((t.as_secs_f64() - s).abs() < 2e-9, "{s} -> {t:?}");
        }
        assert_eq!(
            Time::from_nanos(Time { sec: 3, nanosec: 7 }.as_nanos()),
            Time { sec: 3, nanosec: 7 }
        );
    }
}
