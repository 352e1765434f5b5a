//! From a plan of eye poses to hand-eye targets at the controller's rate.
//!
//! The head target follows the plan, interpolated in time (linear positions, slerp rotations), through
//! the fixed eye → `head_track` transform. The hands are carried in a fixed pose relative to the head's
//! *yaw* frame, so they stay level when the head pitches (the original rotated hand positions by the
//! full head rotation and left hand orientations unrotated, fact sheet §7).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CarryPose {
    /// Hand poses relative to the head tracking frame with its pitch and roll removed.
    pub left_hand: Isometry3<f64>,
    pub right_hand: Isometry3<f64>,
}

impl Default for CarryPose {
    /// The canonical stance of the original deployment's reset: head at 1.24 m, hands at
    /// (0.22, ±0.15, 0.68) m with quaternion (0, 0.38, 0, 0.92): relative to the head, 0.56 m below.
    fn default() -> Self {
        let rot = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.92, 0.0, 0.38, 0.0));
        CarryPose {
            left_hand: Isometry3::from_parts(Translation3::new(0.22, 0.15, -0.56), rot),
            right_hand: Isometry3::from_parts(Translation3::new(0.22, -0.15, -0.56), rot),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandEye {
    pub head: Isometry3<f64>,
    pub left_hand: Isometry3<f64>,
    pub right_hand: Isometry3<f64>,
}

fn yaw_frame(pose: &Isometry3<f64>) -> Isometry3<f64> {
    let x = pose.rotation * Vector3::x();
    let yaw = x.y.atan2(x.x);
    Isometry3::from_parts(
        pose.translation,
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

fn blend(a: &Isometry3<f64>, b: &Isometry3<f64>, alpha: f64) -> Isometry3<f64> {
    let t = a.translation.vector.lerp(&b.translation.vector, alpha);
    let r = a
        .rotation
        .try_slerp(&b.rotation, alpha, 1e-9)
        .unwrap_or(b.rotation);
    Isometry3::from_parts(Translation3::from(t), r)
}

/// A plan being followed: eye poses at `step_s` spacing after `start_eye` at `start_s`.
#[derive(Debug, Clone)]
pub struct PlanFollower {
    start_s: f64,
    step_s: f64,
    start_eye: Isometry3<f64>,
    poses: Vec<Isometry3<f64>>,
    eye_to_head_track: Isometry3<f64>,
    carry: CarryPose,
}

impl PlanFollower {
    pub fn new(
        start_s: f64,
        step_s: f64,
        start_eye: Isometry3<f64>,
        poses: Vec<Isometry3<f64>>,
        eye_to_head_track: Isometry3<f64>,
        carry: CarryPose,
    ) -> Self {
        PlanFollower {
            start_s,
            step_s,
            start_eye,
            poses,
            eye_to_head_track,
            carry,
        }
    }

    /// Pauses the plan for `dt_s`: the poses come that much later (the robot lags behind).
    pub fn delay(&mut self, dt_s: f64) {
        self.start_s += dt_s.max(0.0);
    }

    /// The eye pose the plan asks for at `now_s` (held at the last pose past the end).
    pub fn eye_at(&self, now_s: f64) -> Isometry3<f64> {
        let t = ((now_s - self.start_s) / self.step_s).max(0.0);
        let k = t.floor() as usize;
        let alpha = t - k as f64;
        if self.poses.is_empty() {
            return self.start_eye;
        }
        let at = |i: usize| {
            if i == 0 {
                self.start_eye
            } else {
                self.poses[(i - 1).min(self.poses.len() - 1)]
            }
        };
        blend(&at(k), &at(k + 1), alpha)
    }

    /// Targets at `now_s`.
    pub fn targets_at(&self, now_s: f64) -> HandEye {
        let head = self.eye_at(now_s) * self.eye_to_head_track;
        let carrier = yaw_frame(&head);
        HandEye {
            head,
            left_hand: carrier * self.carry.left_hand,
            right_hand: carrier * self.carry.right_hand,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn follows_the_plan_smoothly_and_carries_the_hands_level() {
        let start = Isometry3::translation(0.0, 0.0, 1.3);
        let poses: Vec<_> = (1..=10)
            .map(|k| {
                Isometry3::from_parts(
                    Translation3::new(0.1 * k as f64, 0.0, 1.3),
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05 * k as f64),
                )
            })
            .collect();
        let eye_to_head = Isometry3::translation(-0.06, 0.0, 0.0);
        let f = PlanFollower::new(10.0, 0.3, start, poses, eye_to_head, CarryPose::default());
        let mut prev = f.targets_at(10.0);
        let mut t = 10.0;
        while t < 13.5 {
            t += 1.0 / 30.0;
            let now = f.targets_at(t);
            let step = (now.head.translation.vector - prev.head.translation.vector).norm();
            // Walking 0.1 m per 0.3 s plus the 6 cm eye offset swinging at 0.05 rad per 0.3 s.
            let bound = (0.1 / 0.3 + 0.06 * 0.05 / 0.3) / 30.0;
            assert!(step < bound * 1.01, "no jumps: {step} > {bound}");
            // Hands 0.56 m below the head, level.
            assert!((now.head.translation.z - now.left_hand.translation.z - 0.56).abs() < 1e-9);
            prev = now;
        }
        // Past the end it holds the last pose.
        let end = f.eye_at(100.0);
        assert!((end.translation.x - 1.0).abs() < 1e-12);
        // Half-way between two plan poses.
        let mid = f.eye_at(10.0 + 0.45);
        assert!((mid.translation.x - 0.15).abs() < 1e-12);
    }
}
