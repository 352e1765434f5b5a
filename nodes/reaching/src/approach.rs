//! The smooth approach from the measured poses to the IK solution: the head along a straight
//! line, the reaching hand through waypoints (up, over, down), the other hand tucked early.

use nalgebra::{Isometry3, Point3, Translation3};

/// Targets for `head_track`, `left_hand_track`, `right_hand_track`, in that order.
pub type TargetPoses = [Isometry3<f64>; 3];

/// The minimum-jerk progress for a phase in [0, 1].
pub fn min_jerk(phase: f64) -> f64 {
    let s = phase.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// A position path through waypoints, each segment a minimum-jerk motion (zero velocity and
/// acceleration at every waypoint, so the target has no jump and no velocity step), segment
/// durations proportional to segment lengths (the same peak speed on every segment).
#[derive(Debug, Clone, PartialEq)]
pub struct WaypointPath {
    /// At least one point; the first is the start, the last the end.
    pub points: Vec<Point3<f64>>,
    /// End time of each segment from the path's start (s), `points.len() - 1` entries.
    pub segment_end_s: Vec<f64>,
}

impl WaypointPath {
    /// Through `points` in `duration_s` in all.
    pub fn new(points: Vec<Point3<f64>>, duration_s: f64) -> Self {
        let lengths: Vec<f64> = points.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
        let total: f64 = lengths.iter().sum();
        let mut end_s = 0.0;
        let segment_end_s = lengths
            .iter()
            .map(|l| {
                end_s += if total > 0.0 {
                    duration_s * l / total
                } else {
                    0.0
                };
                end_s
            })
            .collect();
        WaypointPath {
            points,
            segment_end_s,
        }
    }

    /// The position `elapsed_s` after the start (the end point once past the last segment).
    pub fn at(&self, elapsed_s: f64) -> Point3<f64> {
        let mut segment_start_s = 0.0;
        for (i, &end_s) in self.segment_end_s.iter().enumerate() {
            if elapsed_s < end_s {
                let s = min_jerk((elapsed_s - segment_start_s) / (end_s - segment_start_s));
                return self.points[i] + (self.points[i + 1] - self.points[i]) * s;
            }
            segment_start_s = end_s;
        }
        *self.points.last().expect("a path has at least one point")
    }
}

/// The targets over time. Each target moves from `from` to `to` with a minimum-jerk profile
/// over its own duration (orientations by slerp); the reaching hand's position follows
/// `hand_path` instead of the straight line when there is one.
#[derive(Debug, Clone)]
pub struct Approach {
    pub from: TargetPoses,
    pub to: TargetPoses,
    pub start_s: f64,
    /// The whole approach: every target is at `to` after this.
    pub duration_s: f64,
    /// Per target (head, left, right), the seconds it takes (≤ `duration_s`).
    pub target_duration_s: [f64; 3],
    /// The reaching hand (index into [`TargetPoses`]) and its waypoint path.
    pub hand_path: Option<(usize, WaypointPath)>,
}

impl Approach {
    /// Every target on a straight line over `duration_s`.
    pub fn straight(from: TargetPoses, to: TargetPoses, start_s: f64, duration_s: f64) -> Self {
        Approach {
            from,
            to,
            start_s,
            duration_s,
            target_duration_s: [duration_s; 3],
            hand_path: None,
        }
    }

    /// Progress in [0, 1] of the whole approach at `now_s`.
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
        let elapsed_s = now_s - self.start_s;
        if elapsed_s <= 0.0 {
            return self.from;
        }
        if self.finished(now_s) {
            return self.to;
        }
        std::array::from_fn(|i| {
            let duration_s = self.target_duration_s[i];
            let s = if duration_s <= 0.0 {
                1.0
            } else {
                min_jerk(elapsed_s / duration_s)
            };
            // Exact end points (slerp at 0 or 1 rounds off the last bit).
            let mut pose = if s <= 0.0 {
                self.from[i]
            } else if s >= 1.0 {
                self.to[i]
            } else {
                self.from[i].lerp_slerp(&self.to[i], s)
            };
            if let Some((hand, path)) = &self.hand_path {
                if *hand == i {
                    pose.translation = Translation3::from(path.at(elapsed_s).coords);
                }
            }
            pose
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn starts_at_the_start_ends_at_the_end_and_moves_monotonically() {
        let a = Isometry3::identity();
        let b = Isometry3::from_parts(
            Translation3::new(0.3, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0),
        );
        let approach = Approach::straight([a; 3], [b; 3], 10.0, 2.0);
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

    #[test]
    fn a_waypoint_path_passes_every_waypoint_without_a_jump() {
        let points = vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(0.0, 0.0, 0.3),
            Point3::new(0.0, 0.0, 0.3), // a zero-length segment takes no time
            Point3::new(0.6, 0.0, 0.3),
            Point3::new(0.6, 0.0, 0.2),
        ];
        let path = WaypointPath::new(points.clone(), 2.0);
        assert_eq!(path.segment_end_s.len(), 4);
        assert!((path.segment_end_s[0] - 0.6).abs() < 1e-12);
        assert!((path.segment_end_s[1] - 0.6).abs() < 1e-12);
        assert!((path.segment_end_s[3] - 2.0).abs() < 1e-12);
        assert_eq!(path.at(-1.0), points[0]);
        assert!((path.at(0.6) - points[1]).norm() < 1e-12);
        assert!((path.at(1.8) - points[3]).norm() < 1e-12);
        assert_eq!(path.at(5.0), points[4]);
        // No step larger than a min-jerk peak (1.875 x the mean speed) allows.
        let dt = 0.001;
        let mean_speed = 1.0 / 2.0;
        for i in 0..2500 {
            let t = f64::from(i) * dt;
            let step = (path.at(t + dt) - path.at(t)).norm();
            assert!(step <= 1.875 * mean_speed * dt * 1.01, "{step} at {t}");
        }
        // Up first (no forward motion), then over, then down.
        assert_eq!(path.at(0.3).x, 0.0);
        assert!(path.at(1.2).z == 0.3 && path.at(1.2).x > 0.0);
    }
}
