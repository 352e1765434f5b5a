//! Conversions between geometry messages and nalgebra (feature `nalgebra`), so nodes do their math in
//! nalgebra and never hand-convert quaternion orders: on the wire a quaternion is (x, y, z, w), in
//! nalgebra it is `Quaternion::new(w, x, y, z)`.

use crate::geometry_msgs::msg::{Point, Pose, Quaternion, Transform, Vector3};
use nalgebra as na;

/// Quaternions whose norm is further than this from 1 are not rotations (DESIGN.md: dropped as bad input).
pub const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    #[error("non-finite value")]
    NonFinite,
    #[error("quaternion norm {0:.6} is not 1")]
    NotUnit(f64),
}

impl Quaternion {
    /// The rotation, if the quaternion is finite and of unit norm (within [`UNIT_QUATERNION_TOLERANCE`]);
    /// it is renormalised exactly.
    pub fn to_rotation(&self) -> Result<na::UnitQuaternion<f64>, GeometryError> {
        let q = na::Quaternion::new(self.w, self.x, self.y, self.z);
        if !q.coords.iter().all(|v| v.is_finite()) {
            return Err(GeometryError::NonFinite);
        }
        let n = q.norm();
        if (n - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
            return Err(GeometryError::NotUnit(n));
        }
        Ok(na::UnitQuaternion::new_normalize(q))
    }

    pub fn from_rotation(r: &na::UnitQuaternion<f64>) -> Self {
        Quaternion {
            x: r.i,
            y: r.j,
            z: r.k,
            w: r.w,
        }
    }
}

impl Point {
    pub fn to_point3(&self) -> Result<na::Point3<f64>, GeometryError> {
        let p = na::Point3::new(self.x, self.y, self.z);
        if p.coords.iter().all(|v| v.is_finite()) {
            Ok(p)
        } else {
            Err(GeometryError::NonFinite)
        }
    }

    pub fn from_point3(p: &na::Point3<f64>) -> Self {
        Point {
            x: p.x,
            y: p.y,
            z: p.z,
        }
    }
}

impl Vector3 {
    pub fn to_vector3(&self) -> Result<na::Vector3<f64>, GeometryError> {
        let v = na::Vector3::new(self.x, self.y, self.z);
        if v.iter().all(|c| c.is_finite()) {
            Ok(v)
        } else {
            Err(GeometryError::NonFinite)
        }
    }

    pub fn from_vector3(v: &na::Vector3<f64>) -> Self {
        Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl Pose {
    /// The rigid transform, if position and orientation are valid.
    pub fn to_isometry(&self) -> Result<na::Isometry3<f64>, GeometryError> {
        let p = self.position.to_point3()?;
        let r = self.orientation.to_rotation()?;
        Ok(na::Isometry3::from_parts(
            na::Translation3::from(p.coords),
            r,
        ))
    }

    pub fn from_isometry(t: &na::Isometry3<f64>) -> Self {
        Pose {
            position: Point::from_point3(&t.translation.vector.into()),
            orientation: Quaternion::from_rotation(&t.rotation),
        }
    }
}

impl Transform {
    pub fn to_isometry(&self) -> Result<na::Isometry3<f64>, GeometryError> {
        let t = self.translation.to_vector3()?;
        let r = self.rotation.to_rotation()?;
        Ok(na::Isometry3::from_parts(na::Translation3::from(t), r))
    }

    pub fn from_isometry(t: &na::Isometry3<f64>) -> Self {
        Transform {
            translation: Vector3::from_vector3(&t.translation.vector),
            rotation: Quaternion::from_rotation(&t.rotation),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_round_trips_with_ros_quaternion_order() {
        let iso = na::Isometry3::new(
            na::Vector3::new(1.0, -2.0, 0.5),
            na::Vector3::new(0.1, 0.2, -0.3),
        );
        let pose = Pose::from_isometry(&iso);
        assert!((pose.orientation.w - iso.rotation.w).abs() < 1e-15);
        assert!((pose.orientation.x - iso.rotation.i).abs() < 1e-15);
        let back = pose.to_isometry().unwrap();
        assert!((back.to_homogeneous() - iso.to_homogeneous()).norm() < 1e-12);
    }

    #[test]
    fn bad_quaternions_are_rejected() {
        let mut q = Quaternion {
            w: 0.5,
            ..Quaternion::default()
        };
        assert!(matches!(q.to_rotation(), Err(GeometryError::NotUnit(_))));
        q.w = f64::NAN;
        assert_eq!(q.to_rotation(), Err(GeometryError::NonFinite));
        let mut p = Pose::default();
        p.position.y = f64::INFINITY;
        assert_eq!(p.to_isometry(), Err(GeometryError::NonFinite));
    }
}
