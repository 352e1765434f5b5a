//! Where is the goal? The tracker gives a pixel per image; each pixel and the camera pose of its image
//! give a ray. Rays from poses far enough apart meet near the goal (least-squares closest point); while
//! the baseline is too short, only the bearing is known.

use crate::camera::Ray;
use nalgebra::{Matrix3, Point3, Vector3};
use std::collections::VecDeque;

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
}

impl Default for GoalEstimatorConfig {
    fn default() -> Self {
        GoalEstimatorConfig {
            max_rays: 60,
            min_baseline_m: 0.3,
            min_parallax_rad: 0.02,
            max_residual_m: 0.15,
            min_ray_spacing_m: 0.05,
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

    pub fn clear(&mut self) {
        self.rays.clear();
        self.tail = None;
    }

    pub fn add(&mut self, ray: Ray) {
        if let Some(kept) = self.rays.back() {
            if (kept.origin - ray.origin).norm() < self.config.min_ray_spacing_m {
                // Not far enough from the last kept ray: it stands in as the newest until one is.
                self.tail = Some(ray);
                return;
            }
        }
        self.tail = None;
        self.rays.push_back(ray);
        while self.rays.len() > self.config.max_rays {
            self.rays.pop_front();
        }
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
