//! Depth images as REP-118 defines them: `32FC1` in metres or `16UC1` in millimetres, 0 (or NaN)
//! meaning no reading. Rows may be padded (`step`); big-endian data is accepted.

use nalgebra::{Isometry3, Point3};
use vision_geometry::camera::{PinholeCamera, Ray};

/// Millimetres per metre (16UC1 depth).
const MM_PER_M: f32 = 1000.0;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DepthError {
    #[error("depth encoding '{0}' is neither 32FC1 nor 16UC1")]
    Encoding(String),
    #[error("depth image {width}x{height} with step {step} needs {needed} bytes, has {got}")]
    Size {
        width: u32,
        height: u32,
        step: u32,
        needed: usize,
        got: usize,
    },
}

/// A depth image in metres, row-major, NaN where there is no reading.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    pub depth_m: Vec<f32>,
}

impl DepthImage {
    /// Decodes the pixel buffer of a `sensor_msgs/Image`.
    pub fn decode(
        encoding: &str,
        width: u32,
        height: u32,
        step: u32,
        big_endian: bool,
        data: &[u8],
    ) -> Result<Self, DepthError> {
        let bytes_per_pixel = match encoding {
            "32FC1" => 4,
            "16UC1" | "mono16" => 2,
            other => return Err(DepthError::Encoding(other.to_owned())),
        };
        let row_bytes = width as usize * bytes_per_pixel;
        let needed = if height == 0 {
            0
        } else {
            step as usize * (height as usize - 1) + row_bytes
        };
        if width == 0 || height == 0 || (step as usize) < row_bytes || data.len() < needed {
            return Err(DepthError::Size {
                width,
                height,
                step,
                needed,
                got: data.len(),
            });
        }
        let mut depth_m = Vec::with_capacity(width as usize * height as usize);
        for v in 0..height as usize {
            let row = &data[v * step as usize..v * step as usize + row_bytes];
            if bytes_per_pixel == 4 {
                depth_m.extend(row.chunks_exact(4).map(|b| {
                    let b = [b[0], b[1], b[2], b[3]];
                    let z = if big_endian {
                        f32::from_be_bytes(b)
                    } else {
                        f32::from_le_bytes(b)
                    };
                    if z > 0.0 && z.is_finite() {
                        z
                    } else {
                        f32::NAN
                    }
                }));
            } else {
                depth_m.extend(row.chunks_exact(2).map(|b| {
                    let mm = if big_endian {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    };
                    if mm == 0 {
                        f32::NAN
                    } else {
                        f32::from(mm) / MM_PER_M
                    }
                }));
            }
        }
        Ok(DepthImage {
            width,
            height,
            depth_m,
        })
    }

    /// Depth at pixel (u, v) (nearest pixel), NaN outside the image or without a reading.
    pub fn at(&self, u: f64, v: f64) -> f32 {
        let (iu, iv) = (u.round(), v.round());
        if iu < 0.0 || iv < 0.0 || iu >= f64::from(self.width) || iv >= f64::from(self.height) {
            return f32::NAN;
        }
        self.depth_m[iv as usize * self.width as usize + iu as usize]
    }
}

/// The camera of a depth image whose `camera_info` may be for another resolution (a depth stream
/// registered to the color image but sent smaller): K scaled by the size ratio.
pub fn camera_for(info: &PinholeCamera, depth: &DepthImage) -> PinholeCamera {
    if info.width == depth.width && info.height == depth.height {
        return *info;
    }
    let sx = f64::from(depth.width) / f64::from(info.width);
    let sy = f64::from(depth.height) / f64::from(info.height);
    // Pixel centres at integers: scale about the corner -0.5.
    PinholeCamera {
        fx: info.fx * sx,
        fy: info.fy * sy,
        cx: (info.cx + 0.5) * sx - 0.5,
        cy: (info.cy + 0.5) * sy - 0.5,
        width: depth.width,
        height: depth.height,
    }
}

/// Settings of [`distance_along_ray`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayMarch {
    pub min_m: f64,
    pub max_m: f64,
    pub step_m: f64,
    /// A sample counts as behind the surface when it is this much deeper than the depth reading.
    pub surface_tolerance_m: f64,
}

impl Default for RayMarch {
    fn default() -> Self {
        RayMarch {
            min_m: 0.2,
            max_m: 4.0,
            step_m: 0.02,
            surface_tolerance_m: 0.03,
        }
    }
}

/// Where a world ray (the goal's bearing from the navigation camera) meets the surface that a depth
/// camera sees: the first sample along the ray that lies in the depth camera's view at or behind the
/// measured depth. `None` when the ray never enters the view or passes in front of everything seen.
pub fn distance_along_ray(
    ray: &Ray,
    camera: &PinholeCamera,
    optical_in_world: &Isometry3<f64>,
    depth: &DepthImage,
    march: &RayMarch,
) -> Option<f64> {
    let world_to_optical = optical_in_world.inverse();
    let steps = ((march.max_m - march.min_m) / march.step_m.max(1e-4)).ceil() as usize;
    let mut seen_free = false;
    for k in 0..=steps {
        let s = march.min_m + k as f64 * march.step_m;
        let p: Point3<f64> = world_to_optical * ray.at(s);
        let Some((u, v)) = camera.project(&p) else {
            continue;
        };
        if !camera.contains(u, v) {
            continue;
        }
        let z = depth.at(u, v);
        if !z.is_finite() {
            continue;
        }
        if p.z >= f64::from(z) - march.surface_tolerance_m {
            // Only a crossing counts: a ray that starts behind a surface (seen from the other
            // camera) is an occlusion, not the goal.
            return seen_free.then_some(s);
        }
        seen_free = true;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Unit, UnitQuaternion, Vector3};

    #[test]
    fn decodes_both_encodings_with_padding_and_holes() {
        let mut data = Vec::new();
        for v in 0..2u16 {
            for u in 0..3u16 {
                data.extend_from_slice(
                    &(if u == 1 { 0 } else { 1000 + v * 500 + u }).to_le_bytes(),
                );
            }
            data.extend_from_slice(&[0xAA, 0xBB]); // padding
        }
        let d = DepthImage::decode("16UC1", 3, 2, 8, false, &data).unwrap();
        assert_eq!(d.depth_m[0], 1.0);
        assert!(d.depth_m[1].is_nan());
        assert!((d.depth_m[5] - 1.502).abs() < 1e-6);
        let f: Vec<u8> = [2.5f32, 0.0, f32::INFINITY, -1.0]
            .iter()
            .flat_map(|z| z.to_be_bytes())
            .collect();
        let d = DepthImage::decode("32FC1", 2, 2, 8, true, &f).unwrap();
        assert_eq!(d.depth_m[0], 2.5);
        assert!(d.depth_m[1..].iter().all(|z| z.is_nan()));
        assert!(DepthImage::decode("rgb8", 2, 2, 6, false, &[0; 12]).is_err());
        assert!(DepthImage::decode("32FC1", 2, 2, 8, false, &[0; 12]).is_err());
    }

    #[test]
    fn the_goal_ray_meets_the_wall_the_depth_camera_sees() {
        // Depth camera at the origin 1 m up, looking along world x; a wall at x = 2.5.
        let cam = PinholeCamera::from_k(&[50.0, 0.0, 31.5, 0.0, 50.0, 23.5, 0.0, 0.0, 1.0], 64, 48)
            .unwrap();
        let rot = UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]));
        let pose = Isometry3::from_parts(Vector3::new(0.0, 0.0, 1.0).into(), rot);
        let depth = DepthImage {
            width: 64,
            height: 48,
            depth_m: vec![2.5; 64 * 48],
        };
        // A ray from a camera 0.3 m higher, sloping down 0.1 per metre, towards the wall.
        let ray = Ray {
            origin: Point3::new(0.0, 0.1, 1.3),
            direction: Unit::new_normalize(Vector3::new(1.0, 0.0, -0.1)),
        };
        let s = distance_along_ray(&ray, &cam, &pose, &depth, &RayMarch::default()).unwrap();
        let hit = ray.at(s);
        assert!((hit.x - 2.5).abs() < 0.05, "{hit:?}");
        // Nothing seen (no readings): no distance.
        let empty = DepthImage {
            depth_m: vec![f32::NAN; 64 * 48],
            ..depth.clone()
        };
        assert!(distance_along_ray(&ray, &cam, &pose, &empty, &RayMarch::default()).is_none());
        // A scaled camera_info for a half-size depth image.
        let half = DepthImage {
            width: 32,
            height: 24,
            depth_m: vec![2.5; 32 * 24],
        };
        let c2 = camera_for(&cam, &half);
        assert_eq!((c2.fx, c2.cx), (25.0, 15.5));
    }
}
