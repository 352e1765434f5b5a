//! Where is the goal? The tracker gives a pixel per image; each pixel and the camera pose of its image
//! give a ray. Rays from poses far enough apart meet near the goal (least-squares closest point); while
//! the baseline is too short, only the bearing is known.

use nalgebra::{Matrix3, Point3, Vector3};
use std::collections::VecDeque;
use vision_geometry::camera::Ray;

#[derive(Debug, Clone, PartialEq)]
pub struct GoalEstimatorConfig {
    /// Rays kept (the oldest is dropped).
    pub max_rays: usize,
    /// Smallest distance between the first and last ray origin for a position estimate (m).
    pub min_baseline_m: f64,
    /// Smallest angle between rays for a position estimate (rad): parallel rays do not meet.
    pub min_parallax_rad: f64,
    /// An estimate whose rays miss it by more than this on average is rejected (m).
    pub max_residual_m: f64,
    /// A ray from within this distance of the last kept one is not kept; it only stands in as the
    /// newest until a ray from far enough comes (m): a robot standing still would otherwise fill
    /// the window with one viewpoint and lose the baseline it walked.
    pub min_ray_spacing_m: f64,
    /// Once the rays kept span `settled_baseline_m` and meet (an estimate), a new ray passing
    /// farther than this from their meeting point is not kept (m; 0: every ray is kept). The goal
    /// does not move: such a ray is the tracker's point sliding off a small goal onto what lies
    /// behind or below it (lab_l1_table_mid: the estimate went 0.3 m from the ball in 4 s of
    /// walking and the robot stopped at the wrong side of the table).
    pub max_ray_miss_m: f64,
    /// Baseline (m) and number of rays kept from which the rays' meeting point is believed over
    /// a ray that misses it.
    pub settled_baseline_m: f64,
    pub settled_min_rays: usize,
}

impl Default for GoalEstimatorConfig {
    fn default() -> Self {
        GoalEstimatorConfig {
            max_rays: 60,
            min_baseline_m: 0.3,
            min_parallax_rad: 0.02,
            max_residual_m: 0.15,
            min_ray_spacing_m: 0.05,
            max_ray_miss_m: 0.1,
            settled_baseline_m: 1.0,
            settled_min_rays: 10,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalEstimate {
    pub position: Point3<f64>,
    /// Mean distance of the rays from the estimate (m).
    pub residual_m: f64,
}

#[derive(Debug, Clone)]
pub struct GoalEstimator {
    config: GoalEstimatorConfig,
    /// Rays at least `min_ray_spacing_m` apart, oldest first.
    rays: VecDeque<Ray>,
    /// The newest ray when it is too close to the last kept one.
    tail: Option<Ray>,
}

impl GoalEstimator {
    pub fn new(config: GoalEstimatorConfig) -> Self {
        GoalEstimator {
            rays: VecDeque::with_capacity(config.max_rays + 1),
            tail: None,
            config,
        }
    }

    /// Whether `ray` passes farther than `max_ray_miss_m` from the settled estimate.
    fn misses_settled_estimate(&self, ray: &Ray) -> bool {
        let c = &self.config;
        if c.max_ray_miss_m <= 0.0 {
            return false;
        }
        let (Some(first), Some(last)) = (self.rays.front(), self.latest()) else {
            return false;
        };
        if self.rays.len() < c.settled_min_rays
            || (last.origin - first.origin).norm() < c.settled_baseline_m
        {
            return false;
        }
        let Some(estimate) = self.estimate() else {
            return false;
        };
        let v = estimate.position - ray.origin;
        let along = v.dot(&ray.direction);
        along <= 0.0 || (v - ray.direction.into_inner() * along).norm() > c.max_ray_miss_m
    }

    pub fn clear(&mut self) {
        self.rays.clear();
        self.tail = None;
    }

    /// Adds a ray; `false` when it is refused for missing the settled estimate.
    pub fn add(&mut self, ray: Ray) -> bool {
        if self.misses_settled_estimate(&ray) {
            return false;
        }
        if let Some(kept) = self.rays.back() {
            if (kept.origin - ray.origin).norm() < self.config.min_ray_spacing_m {
                // Not far enough from the last kept ray: it stands in as the newest until one is.
                self.tail = Some(ray);
                return true;
            }
        }
        self.tail = None;
        self.rays.push_back(ray);
        while self.rays.len() > self.config.max_rays {
            self.rays.pop_front();
        }
        true
    }

    /// The newest ray (its direction is the goal's bearing).
    pub fn latest(&self) -> Option<&Ray> {
        self.tail.as_ref().or(self.rays.back())
    }

    fn all_rays(&self) -> impl Iterator<Item = &Ray> {
        self.rays.iter().chain(self.tail.as_ref())
    }

    /// Least-squares point closest to all rays, if the geometry allows one.
    pub fn estimate(&self) -> Option<GoalEstimate> {
        let (first, last) = (self.rays.front()?, self.latest()?);
        if (last.origin - first.origin).norm() < self.config.min_baseline_m {
            return None;
        }
        let parallax = first.direction.angle(&last.direction);
        if parallax < self.config.min_parallax_rad {
            return None;
        }
        // Σ (I − d dᵀ) x = Σ (I − d dᵀ) o
        let mut a = Matrix3::zeros();
        let mut b = Vector3::zeros();
        for r in self.all_rays() {
            let d = r.direction.into_inner();
            let p = Matrix3::identity() - d * d.transpose();
            a += p;
            b += p * r.origin.coords;
        }
        let x = a.lu().solve(&b)?;
        let position = Point3::from(x);
        let mut residual = 0.0;
        let mut count = 0usize;
        for r in self.all_rays() {
            count += 1;
            let v = position - r.origin;
            let along = v.dot(&r.direction);
            if along <= 0.0 {
                return None; // behind a camera: not a goal any of them saw
            }
            residual += (v - r.direction.into_inner() * along).norm();
        }
        residual /= count as f64;
        (residual <= self.config.max_residual_m).then_some(GoalEstimate {
            position,
            residual_m: residual,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Unit;

    fn ray_to(origin: Point3<f64>, goal: Point3<f64>) -> Ray {
        Ray {
            origin,
            direction: Unit::new_normalize(goal - origin),
        }
    }

    #[test]
    fn walking_towards_the_goal_triangulates_it() {
        let goal = Point3::new(4.0, 1.0, 0.8);
        let mut e = GoalEstimator::new(GoalEstimatorConfig::default());
        e.add(ray_to(Point3::new(0.0, 0.0, 1.3), goal));
        assert!(e.estimate().is_none(), "one ray has no depth");
        for k in 1..20 {
            // Walking diagonally: baseline and parallax grow.
            e.add(ray_to(
                Point3::new(0.1 * k as f64, -0.03 * k as f64, 1.3),
                goal,
            ));
        }
        let est = e.estimate().unwrap();
        assert!((est.position - goal).norm() < 1e-6, "{est:?}");
    }

    #[test]
    fn standing_still_keeps_the_baseline_walked() {
        let goal = Point3::new(3.0, 0.5, 1.4);
        let mut e = GoalEstimator::new(GoalEstimatorConfig::default());
        for k in 0..20 {
            e.add(ray_to(Point3::new(0.1 * k as f64, 0.0, 1.2), goal));
        }
        // Far more rays than max_rays from where the robot stopped.
        for _ in 0..500 {
            e.add(ray_to(Point3::new(1.9, 0.0, 1.2), goal));
        }
        let est = e.estimate().expect("the walked baseline is still there");
        assert!((est.position - goal).norm() < 1e-6, "{est:?}");
    }

    #[test]
    fn walking_in_steps_shorter_than_the_spacing_still_triangulates() {
        // 0.3 m/s at 10 Hz: 3 cm between rays, below min_ray_spacing_m.
        let goal = Point3::new(3.0, 0.6, 0.9);
        let mut e = GoalEstimator::new(GoalEstimatorConfig::default());
        for k in 0..40 {
            e.add(ray_to(Point3::new(0.03 * k as f64, 0.0, 1.6), goal));
        }
        let est = e.estimate().expect("1.2 m walked");
        assert!((est.position - goal).norm() < 1e-6, "{est:?}");
    }

    #[test]
    fn a_ray_that_misses_the_settled_estimate_is_not_kept() {
        // 1.5 m walked towards a ball at (4, 1, 0.8) with the track on it, then the track slides
        // 0.3 m sideways along the table: those rays are refused, the estimate stays on the ball.
        let goal = Point3::new(4.0, 1.0, 0.8);
        let slid = Point3::new(4.1, 1.3, 0.77);
        let walk = |k: usize| Point3::new(0.1 * k as f64, -0.03 * k as f64, 1.3);
        let mut e = GoalEstimator::new(GoalEstimatorConfig::default());
        for k in 0..15 {
            assert!(e.add(ray_to(walk(k), goal)));
        }
        for k in 15..25 {
            assert!(!e.add(ray_to(walk(k), slid)), "ray {k} kept");
        }
        let est = e.estimate().unwrap();
        assert!((est.position - goal).norm() < 1e-6, "{est:?}");
        // Before the baseline settles a ray is kept whatever it says: the first rays, from afar,
        // are the least sure.
        let mut early = GoalEstimator::new(GoalEstimatorConfig::default());
        for k in 0..5 {
            assert!(early.add(ray_to(walk(k), goal)));
        }
        assert!(early.add(ray_to(walk(5), slid)));
        // Off, every ray is kept (and the estimate moves).
        let mut off = GoalEstimator::new(GoalEstimatorConfig {
            max_ray_miss_m: 0.0,
            ..GoalEstimatorConfig::default()
        });
        for k in 0..15 {
            off.add(ray_to(walk(k), goal));
        }
        for k in 15..25 {
            assert!(off.add(ray_to(walk(k), slid)));
        }
        assert!(off
            .estimate()
            .is_none_or(|est| (est.position - goal).norm() > 0.01));
    }

    #[test]
    fn inconsistent_rays_are_rejected() {
        let mut e = GoalEstimator::new(GoalEstimatorConfig::default());
        e.add(ray_to(
            Point3::new(0.0, 0.0, 1.3),
            Point3::new(4.0, 1.0, 0.8),
        ));
        e.add(ray_to(
            Point3::new(1.0, 0.0, 1.3),
            Point3::new(4.0, 3.0, 0.8),
        ));
        e.add(ray_to(
            Point3::new(2.0, 0.0, 1.3),
            Point3::new(4.0, -2.0, 0.8),
        ));
        assert!(e.estimate().is_none());
    }
}
