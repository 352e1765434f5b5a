//! A fixed 3D point measured again and again (the goal, placed from a tracked pixel and a depth
//! image): a measurement far from the point accepted so far is an outlier unless the measurements
//! keep agreeing with each other, away from it, for a while.
//!
//! Why: a small goal seen from close by is easy to miss. The navigation camera's ray through a
//! ball near the bottom of its image passed the ball and met the floor 0.8 m behind it in the reach
//! camera's depth (lab_l3_stool_low); taken at face value, that walked the robot past the stool.
//! The goal does not move, so such a jump is not believed at once; a first placement that was
//! wrong (triangulated from far away) is still corrected once the new one has held `confirm_s`.

use nalgebra::Point3;

#[derive(Debug, Clone)]
pub struct JumpGate {
    /// A measurement farther than this from the accepted point is an outlier (m); 0 or less
    /// switches the gate off.
    max_jump_m: f64,
    /// How long measurements must agree with each other away from the accepted point before
    /// they replace it (s).
    confirm_s: f64,
    accepted: Option<Point3<f64>>,
    /// The first outlier of the current run of mutually agreeing outliers, and when it came.
    candidate: Option<(Point3<f64>, f64)>,
    rejected: u64,
}

impl JumpGate {
    pub fn new(max_jump_m: f64, confirm_s: f64) -> Self {
        JumpGate {
            max_jump_m,
            confirm_s,
            accepted: None,
            candidate: None,
            rejected: 0,
        }
    }

    /// Forgets the point (a new goal).
    pub fn reset(&mut self) {
        self.accepted = None;
        self.candidate = None;
    }

    /// Whether `measured` (at `now_s`) is believed; when it is, it becomes the accepted point.
    pub fn check(&mut self, measured: Point3<f64>, now_s: f64) -> bool {
        let near = |a: &Point3<f64>| (a - measured).norm() <= self.max_jump_m;
        let believed = match (&self.accepted, &self.candidate) {
            _ if self.max_jump_m <= 0.0 => true,
            (None, _) => true,
            (Some(a), _) if near(a) => true,
            (Some(_), Some((c, since_s))) if near(c) => now_s - since_s >= self.confirm_s,
            (Some(_), _) => {
                self.candidate = Some((measured, now_s));
                false
            }
        };
        if believed {
            self.accepted = Some(measured);
            self.candidate = None;
        } else {
            self.rejected += 1;
        }
        believed
    }

    /// The point believed so far.
    pub fn accepted(&self) -> Option<Point3<f64>> {
        self.accepted
    }

    /// Measurements not believed since this gate was made.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_jump_is_refused_until_it_has_held_confirm_s() {
        let mut gate = JumpGate::new(0.4, 2.0);
        let goal = Point3::new(3.6, 1.87, 0.53);
        let floor = Point3::new(4.32, 2.33, 0.01);
        assert!(gate.check(goal, 0.0));
        // Small refinements are believed.
        assert!(gate.check(goal + nalgebra::Vector3::new(0.1, 0.0, 0.0), 0.3));
        // The ray met the floor behind the goal: not believed, the goal stays where it was.
        assert!(!gate.check(floor, 0.6));
        assert!(!gate.check(floor, 1.5));
        assert!((gate.accepted().unwrap() - goal).norm() < 0.11);
        // The goal seen again ends the run of outliers: a later floor hit starts a new one.
        assert!(gate.check(goal, 1.8));
        assert!(!gate.check(floor, 2.0));
        assert!(!gate.check(floor, 3.9));
        // Held for confirm_s: the first placement was the wrong one.
        assert!(gate.check(floor, 4.0));
        assert_eq!(gate.accepted(), Some(floor));
        assert!(gate.check(goal + (floor - goal) * 0.9, 4.1));
        assert_eq!(gate.rejected(), 4);
    }

    #[test]
    fn outliers_that_disagree_with_each_other_never_confirm() {
        let mut gate = JumpGate::new(0.4, 1.0);
        assert!(gate.check(Point3::origin(), 0.0));
        for k in 1..20 {
            let far = Point3::new(1.0 + (k % 2) as f64, 0.0, 0.0);
            assert!(!gate.check(far, k as f64), "{k}");
        }
        gate.reset();
        assert!(gate.check(Point3::new(5.0, 0.0, 0.0), 30.0));
    }

    #[test]
    fn a_zero_jump_switches_the_gate_off() {
        let mut gate = JumpGate::new(0.0, 2.0);
        assert!(gate.check(Point3::origin(), 0.0));
        assert!(gate.check(Point3::new(9.0, 0.0, 0.0), 0.1));
        assert_eq!(gate.rejected(), 0);
    }
}
