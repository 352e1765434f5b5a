//! Pinhole cameras as `sensor_msgs/CameraInfo` describes them (rectified images: K only).

use nalgebra::{Isometry3, Point3, Unit, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    #[error("camera_info has a non-positive or non-finite focal length (fx {0}, fy {1})")]
    BadFocal(f64, f64),
    #[error("camera_info has a zero image size")]
    ZeroSize,
}

impl PinholeCamera {
    /// From a row-major 3×3 K as in `CameraInfo.k`.
    pub fn from_k(k: &[f64; 9], width: u32, height: u32) -> Result<Self, CameraError> {
        let (fx, fy) = (k[0], k[4]);
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(CameraError::BadFocal(fx, fy));
        }
        if width == 0 || height == 0 {
            return Err(CameraError::ZeroSize);
        }
        Ok(PinholeCamera {
            fx,
            fy,
            cx: k[2],
            cy: k[5],
            width,
            height,
        })
    }

    pub fn contains(&self, u: f64, v: f64) -> bool {
        u >= -0.5 && v >= -0.5 && u < self.width as f64 - 0.5 && v < self.height as f64 - 0.5
    }

    /// Unit ray through pixel (u, v) in the optical frame (z forward, x right, y down).
    pub fn ray(&self, u: f64, v: f64) -> Unit<Vector3<f64>> {
        Unit::new_normalize(Vector3::new(
            (u - self.cx) / self.fx,
            (v - self.cy) / self.fy,
            1.0,
        ))
    }

    /// The 3D point at depth `z` (along the optical axis) through pixel (u, v).
    pub fn deproject(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        Point3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }

    /// Pixel of an optical-frame point, or `None` behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-9).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }

    /// Half the horizontal field of view (rad).
    pub fn half_fov_x(&self) -> f64 {
        (0.5 * self.width as f64 / self.fx).atan()
    }
}

/// A ray in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub origin: Point3<f64>,
    pub direction: Unit<Vector3<f64>>,
}

impl Ray {
    /// The ray through a pixel of a camera whose optical frame is at `optical_in_world`.
    pub fn through_pixel(
        camera: &PinholeCamera,
        optical_in_world: &Isometry3<f64>,
        u: f64,
        v: f64,
    ) -> Ray {
        Ray {
            origin: optical_in_world.translation.vector.into(),
            direction: Unit::new_normalize(
                optical_in_world.rotation * camera.ray(u, v).into_inner(),
            ),
        }
    }

    pub fn at(&self, t: f64) -> Point3<f64> {
        self.origin + self.direction.into_inner() * t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_inverts_deprojection() {
        let c = PinholeCamera::from_k(
            &[320.0, 0.0, 319.5, 0.0, 320.0, 239.5, 0.0, 0.0, 1.0],
            640,
            480,
        )
        .unwrap();
        let p = c.deproject(100.0, 400.0, 2.5);
        let (u, v) = c.project(&p).unwrap();
        assert!((u - 100.0).abs() < 1e-9 && (v - 400.0).abs() < 1e-9);
        assert!(c.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        assert!((c.half_fov_x().to_degrees() - 45.0).abs() < 0.1);
        assert!(PinholeCamera::from_k(&[0.0; 9], 640, 480).is_err());
    }
}
