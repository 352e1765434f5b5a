//! Goal extraction and the robot-like virtual view of a human frame.
//!
//! Frames (all right-handed):
//! - `world`: the MPS world frame, gravity along −z (MPS writes `gravity_z_world` ≈ −9.81).
//! - `camera`: the Aria RGB camera as calibrated (its images are stored turned 90° from upright).
//! - `upright` (U): the camera turned about its optical axis so the image is upright (Aria's CW 90° rotation);
//!   the undistorted pinhole view I_u with intrinsics K_u looks along it.
//! - `virtual` (V): U with its pitch replaced by the robot camera's fixed pitch; the augmented image
//!   H·I_u looks along it with the robot intrinsics K_r.
//!
//! The paper's H = K_r · R_pitch · R_θᵀ · K_u⁻¹ is, with rotations acting on ray directions,
//! H = K_r · R_x(φ_robot)ᵀ · R_x(θ) · K_u⁻¹, where θ is the elevation of U's optical axis above the
//! horizon (R_x(θ) levels the ray) and φ_robot the robot camera's elevation (negative: looking down).

use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

use crate::camera::Pinhole;

/// World "up" of the MPS world frame.
pub fn world_up() -> Vector3<f64> {
    Vector3::z()
}

/// Rotation taking `camera` directions to `upright` ones. Aria shows RGB frames turned 90° clockwise:
/// the upright image's right (+x) is the raw image's up (−y), its down (+y) the raw right (+x).
pub fn r_upright_camera(rotate_cw90: bool) -> Rotation3<f64> {
    if rotate_cw90 {
        Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
    } else {
        Rotation3::identity()
    }
}

/// Rotation about the camera x axis (right) by `angle_rad`; positive tilts the optical axis up (y is down).
pub fn r_x(angle_rad: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::x_axis(), angle_rad)
}

/// Elevation (rad) of a camera's optical axis above the horizon, from its world orientation.
pub fn elevation_rad(r_world_cam: &UnitQuaternion<f64>) -> f64 {
    let forward = r_world_cam * Vector3::z();
    forward.dot(&world_up()).clamp(-1.0, 1.0).asin()
}

/// Rotation taking upright-camera directions to virtual-camera directions: R_x(φ_robot)ᵀ · R_x(θ).
pub fn r_virtual_upright(upright_elevation_rad: f64, robot_elevation_rad: f64) -> Rotation3<f64> {
    r_x(robot_elevation_rad).inverse() * r_x(upright_elevation_rad)
}

/// The pitch homography H = K_r · R_x(φ_robot)ᵀ · R_x(θ) · K_u⁻¹ mapping I_u pixels to augmented pixels.
pub fn pitch_homography(
    k_u: &Pinhole,
    k_r: &Pinhole,
    upright_elevation_rad: f64,
    robot_elevation_rad: f64,
) -> Matrix3<f64> {
    let k_u_inv = k_u
        .k()
        .try_inverse()
        .expect("pinhole intrinsics with positive focal lengths are invertible");
    k_r.k() * r_virtual_upright(upright_elevation_rad, robot_elevation_rad).matrix() * k_u_inv
}

/// World pose of the upright camera from the device pose.
pub fn t_world_upright(
    t_world_device: &Isometry3<f64>,
    t_device_camera: &Isometry3<f64>,
    rotate_cw90: bool,
) -> Isometry3<f64> {
    let t_world_camera = t_world_device * t_device_camera;
    let r_camera_upright =
        UnitQuaternion::from_rotation_matrix(&r_upright_camera(rotate_cw90).inverse());
    Isometry3::from_parts(
        t_world_camera.translation,
        t_world_camera.rotation * r_camera_upright,
    )
}

/// World pose of the virtual (robot-pitched) camera, given the upright camera's world pose.
pub fn t_world_virtual(
    t_world_upright: &Isometry3<f64>,
    robot_elevation_rad: f64,
) -> Isometry3<f64> {
    let theta = elevation_rad(&t_world_upright.rotation);
    let r_upright_virtual = UnitQuaternion::from_rotation_matrix(
        &r_virtual_upright(theta, robot_elevation_rad).inverse(),
    );
    Isometry3::from_parts(
        t_world_upright.translation,
        t_world_upright.rotation * r_upright_virtual,
    )
}

/// Outcome of searching the point cloud along a gaze ray.
#[derive(Debug, Clone, PartialEq)]
pub struct GazeHit {
    pub point_world: Vector3<f64>,
    /// Distance of the point from the ray (m).
    pub ray_distance_m: f64,
    /// Depth of the point along the ray (m).
    pub depth_m: f64,
}

/// The point of the cloud closest to the gaze ray (perpendicular distance), among points in front of the
/// eye further than `min_depth_m` and within `max_ray_distance_m` of the ray; `None` if there is none.
pub fn closest_point_on_ray<'a>(
    origin_world: &Vector3<f64>,
    direction_world: &Vector3<f64>,
    points_world: impl IntoIterator<Item = &'a Vector3<f64>>,
    min_depth_m: f64,
    max_ray_distance_m: f64,
) -> Option<GazeHit> {
    let direction = direction_world.normalize();
    let mut best: Option<GazeHit> = None;
    for point in points_world {
        let offset = point - origin_world;
        let depth_m = offset.dot(&direction);
        if depth_m <= min_depth_m {
            continue;
        }
        let ray_distance_m = (offset - direction * depth_m).norm();
        if ray_distance_m <= max_ray_distance_m
            && best
                .as_ref()
                .is_none_or(|b| ray_distance_m < b.ray_distance_m)
        {
            best = Some(GazeHit {
                point_world: *point,
                ray_distance_m,
                depth_m,
            });
        }
    }
    best
}

/// Why a goal could not be placed in an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GoalRejection {
    BehindCamera,
    OutsideImage,
}

/// Pixel of a world point in a pinhole camera at `t_world_cam`.
pub fn project_goal(
    t_world_cam: &Isometry3<f64>,
    camera: &Pinhole,
    goal_world: &Vector3<f64>,
) -> Result<Vector2<f64>, GoalRejection> {
    let p_cam = t_world_cam.inverse_transform_point(&(*goal_world).into());
    let pixel = camera
        .project(&p_cam.coords)
        .ok_or(GoalRejection::BehindCamera)?;
    if camera.contains(&pixel) {
        Ok(pixel)
    } else {
        Err(GoalRejection::OutsideImage)
    }
}

/// Future poses as transforms relative to the previous one: `[T_0⁻¹ T_1, T_1⁻¹ T_2, ...]`.
pub fn relative_to_previous(
    current: &Isometry3<f64>,
    future: &[Isometry3<f64>],
) -> Vec<Isometry3<f64>> {
    let mut previous = *current;
    future
        .iter()
        .map(|pose| {
            let relative = previous.inv_mul(pose);
            previous = *pose;
            relative
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_a_ray_like_the_virtual_camera() {
        let k_u = Pinhole::centered(640, 480, 320.0);
        let k_r = Pinhole::centered(640, 480, 320.0);
        let upright = Isometry3::from_parts(
            Vector3::new(1.0, 2.0, 1.6).into(),
            // looking along +x, pitched 20° down: optical axis z_U, y_U down
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&Matrix3::new(
                0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0,
            ))) * UnitQuaternion::from_rotation_matrix(&r_x(-20f64.to_radians())),
        );
        assert!((elevation_rad(&upright.rotation) + 20f64.to_radians()).abs() < 1e-12);
        let robot_elevation = -10f64.to_radians();
        let virtual_cam = t_world_virtual(&upright, robot_elevation);
        assert!((elevation_rad(&virtual_cam.rotation) - robot_elevation).abs() < 1e-12);
        let h = pitch_homography(
            &k_u,
            &k_r,
            elevation_rad(&upright.rotation),
            robot_elevation,
        );
        let goal = Vector3::new(4.0, 1.5, 0.9);
        let in_u = project_goal(&upright, &k_u, &goal).unwrap();
        let mapped = h * in_u.push(1.0);
        let in_v = project_goal(&virtual_cam, &k_r, &goal).unwrap();
        assert!((mapped.xy() / mapped.z - in_v).norm() < 1e-9);
    }

    #[test]
    fn closest_point_ignores_points_behind_and_far_from_the_ray() {
        let points = [
            Vector3::new(-2.0, 0.0, 0.0),
            Vector3::new(3.0, 0.3, 0.0),
            Vector3::new(5.0, 0.05, 0.0),
        ];
        let hit = closest_point_on_ray(&Vector3::zeros(), &Vector3::x(), points.iter(), 0.1, 0.2)
            .unwrap();
        assert_eq!(hit.point_world, points[2]);
        assert!(closest_point_on_ray(
            &Vector3::zeros(),
            &Vector3::x(),
            points[..2].iter(),
            0.1,
            0.2
        )
        .is_none());
    }

    #[test]
    fn goal_behind_or_outside_is_rejected() {
        let cam = Pinhole::centered(640, 480, 320.0);
        let pose = Isometry3::identity();
        assert_eq!(
            project_goal(&pose, &cam, &Vector3::new(0.0, 0.0, -1.0)),
            Err(GoalRejection::BehindCamera)
        );
        assert_eq!(
            project_goal(&pose, &cam, &Vector3::new(5.0, 0.0, 1.0)),
            Err(GoalRejection::OutsideImage)
        );
        assert!(project_goal(&pose, &cam, &Vector3::new(0.1, 0.0, 1.0)).is_ok());
    }
}
