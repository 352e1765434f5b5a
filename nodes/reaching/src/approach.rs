//! The smooth approach from the measured poses to the IK solution.

use nalgebra::Isometry3;

/// Targets for `head_track`, `left_hand_track`, `right_hand_track`, in that order.
pub type TargetPoses = [Isometry3<f64>; 3];

/// Minimum-jerk interpolation of three poses over `duration_s` from `start_s`: positions
/// along straight lines, orientations by slerp, both with the 10s³ − 15s⁴ + 6s⁵ profile, so
/// the commanded velocity starts and ends at zero (no jump for the controller to chase).
#[derive(Debug, Clone)]
pub struct Approach {
    pub from: TargetPoses,
    pub to: TargetPoses,
    pub start_s: f64,
    pub duration_s: f64,
}

/// The minimum-jerk progress for a phase in [0, 1].
pub fn min_jerk(phase: f64) -> f64 {
    let s = phase.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

impl Approach {
    /// Progress in [0, 1] at `now_s`.
    pub fn progress(&self, now_s: f64) -> f64 {
        if self.duration_s <= 0.0 {
            return 1.0;
        }
        min_jerk((now_s - self.start_s) / self.duration_s)
    }

    pub fn finished(&self, now_s: f64) -> bool {
        now_s >= self.start_s + self.duration_s
    }

    /// The interpolated targets at `now_s` (the end poses once finished).
    pub fn at(&self, now_s: f64) -> TargetPoses {
        let s = self.progress(now_s);
        // Exact end points (slerp at 0 or 1 rounds off the last bit).
        if s <= 0.0 {
            return self.from;
        }
        if s >= 1.0 {
            return self.to;
        }
        std::array::from_fn(|i| self.from[i].lerp_slerp(&self.to[i], s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn starts_at_the_start_ends_at_the_end_and_moves_monotonically() {
        let a = Isometry3::identity();
        let b = Isometry3::from_parts(
            Translation3::new(0.3, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0),
        );
        let approach = Approach {
            from: [a; 3],
            to: [b; 3],
            start_s: 10.0,
            duration_s: 2.0,
        };
        assert_eq!(approach.at(9.0)[0], a);
        assert!((approach.at(12.0)[1].translation.vector - b.translation.vector).norm() < 1e-12);
        assert!((approach.at(11.0)[2].translation.x - 0.15).abs() < 1e-12);
        let mut last = -1.0;
        for i in 0..=20 {
            let x = approach.at(10.0 + 0.1 * f64::from(i))[0].translation.x;
            assert!(x >= last);
            last = x;
        }
        // Zero start velocity: the first 1 % of the time covers far less than 1 % of the way.
        assert!(approach.at(10.02)[0].translation.x < 0.3 * 1e-4);
        assert!(approach.finished(12.0) && !approach.finished(11.9));
    }
}
