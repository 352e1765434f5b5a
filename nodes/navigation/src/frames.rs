//! The fixed frames of the G1's head that navigation needs, from the robot description.
//!
//! `localization/head_pose` gives URDF `head_link` in world. The navigation camera, the reach camera
//! and the `head_track` target frame are fixed to the torso, as is `head_link`, so each is a constant
//! transform from `head_link`; [`HeadFrames::from_model`] reads them by forward kinematics and checks
//! that they really do not move with the joints.

use kinematics::{Data, Model};
use nalgebra::{Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};

/// The frame of `localization/head_pose`.
pub const HEAD_POSE_FRAME: &str = "head_link";
/// The navigation camera body frame (REP-103: x forward, y left, z up); plans are poses of it.
pub const NAV_CAMERA_FRAME: &str = "nav_camera_link";
/// The navigation camera's optical frame (z forward, x right, y down); pixels live here.
pub const NAV_OPTICAL_FRAME: &str = "nav_camera_optical_frame";
/// The frame the head target is for.
pub const HEAD_TRACK_FRAME: &str = "head_track";
/// The reach camera's optical frame (its depth image is registered to the color image).
pub const REACH_OPTICAL_FRAME: &str = "reach_camera_color_optical_frame";

/// The URDF of this repository, used when `urdf_path` is empty.
pub const DEFAULT_URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");

/// Largest motion of a "fixed" frame between two joint configurations (m or rad).
const FIXED_FRAME_TOLERANCE: f64 = 1e-9;

/// A camera's optical frame in its body frame (REP-103): optical z = body x, optical x = −body y,
/// optical y = −body z. The URDF's `nav_camera_optical_frame_joint` is exactly this.
pub fn optical_in_body() -> Isometry3<f64> {
    let m = Matrix3::from_columns(&[
        Vector3::new(0.0, -1.0, 0.0),
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(1.0, 0.0, 0.0),
    ]);
    Isometry3::from_parts(
        Vector3::zeros().into(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    )
}

#[derive(Debug, Clone, PartialEq)]
pub struct HeadFrames {
    pub nav_camera_in_head: Isometry3<f64>,
    pub nav_optical_in_head: Isometry3<f64>,
    pub head_track_in_head: Isometry3<f64>,
    pub reach_optical_in_head: Isometry3<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum FramesError {
    #[error("cannot load the robot description {path}: {reason}")]
    Load { path: String, reason: String },
    #[error("the robot description has no frame '{0}'")]
    MissingFrame(String),
    #[error("frame '{0}' moves relative to head_link with the joints; navigation needs it fixed")]
    NotFixed(String),
    #[error("forward kinematics failed: {0}")]
    Kinematics(String),
}

impl HeadFrames {
    /// Loads `urdf_path` (empty: [`DEFAULT_URDF`]).
    pub fn from_urdf(urdf_path: &str) -> Result<Self, FramesError> {
        let path = if urdf_path.is_empty() {
            DEFAULT_URDF
        } else {
            urdf_path
        };
        let model = Model::from_urdf_file(path).map_err(|e| FramesError::Load {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        Self::from_model(&model)
    }

    pub fn from_model(model: &Model) -> Result<Self, FramesError> {
        let link = |name: &str| {
            model
                .link_index(name)
                .ok_or_else(|| FramesError::MissingFrame(name.to_owned()))
        };
        let head = link(HEAD_POSE_FRAME)?;
        let names = [
            NAV_CAMERA_FRAME,
            NAV_OPTICAL_FRAME,
            HEAD_TRACK_FRAME,
            REACH_OPTICAL_FRAME,
        ];
        let links = names
            .iter()
            .map(|n| link(n))
            .collect::<Result<Vec<_>, _>>()?;
        let mut data = Data::new(model);
        let in_head_at = |data: &mut Data, q: &[f64]| -> Result<Vec<Isometry3<f64>>, FramesError> {
            data.forward(model, &Isometry3::identity(), q)
                .map_err(|e| FramesError::Kinematics(e.to_string()))?;
            let head_pose = *data.link_pose(head);
            Ok(links
                .iter()
                .map(|&l| head_pose.inv_mul(data.link_pose(l)))
                .collect())
        };
        let n = model.dof_count();
        let at_zero = in_head_at(&mut data, &vec![0.0; n])?;
        // Any joint between head_link and these frames would move them: compare with a bent pose.
        let bent: Vec<f64> = (0..n).map(|i| 0.3 + 0.01 * i as f64).collect();
        let at_bent = in_head_at(&mut data, &bent)?;
        for ((a, b), name) in at_zero.iter().zip(&at_bent).zip(names) {
            let moved = (a.translation.vector - b.translation.vector).norm()
                + a.rotation.angle_to(&b.rotation);
            if moved > FIXED_FRAME_TOLERANCE {
                return Err(FramesError::NotFixed(name.to_owned()));
            }
        }
        Ok(HeadFrames {
            nav_camera_in_head: at_zero[0],
            nav_optical_in_head: at_zero[1],
            head_track_in_head: at_zero[2],
            reach_optical_in_head: at_zero[3],
        })
    }

    /// `nav_camera_link` → `head_track` (the fixed eye → head-target transform of the plan follower).
    pub fn eye_to_head_track(&self) -> Isometry3<f64> {
        self.nav_camera_in_head.inv_mul(&self.head_track_in_head)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_g1_head_frames_are_fixed_and_the_optical_frame_follows_rep_103() {
        let f = HeadFrames::from_urdf("").unwrap();
        // nav_camera_link_joint: xyz 0.06 0 0.444 from head_link, no rotation.
        assert!(
            (f.nav_camera_in_head.translation.vector - Vector3::new(0.06, 0.0, 0.444)).norm()
                < 1e-12
        );
        let optical = f.nav_camera_in_head.inv_mul(&f.nav_optical_in_head);
        let expected = optical_in_body();
        assert!(optical.rotation.angle_to(&expected.rotation) < 1e-9);
        assert!(optical.translation.vector.norm() < 1e-12);
        // head_track is 0.4 m above torso_link, head_link 0.044 m below it: the eye is 6 cm ahead of head_track.
        assert!((f.head_track_in_head.translation.z - 0.444).abs() < 1e-9);
        let eye_to_track = f.eye_to_head_track();
        assert!((eye_to_track.translation.vector - Vector3::new(-0.06, 0.0, 0.0)).norm() < 1e-9);
        // The reach camera looks down (pitched 0.83 + 0.035 rad): its optical z points below the horizon.
        let z = f.reach_optical_in_head.rotation * Vector3::z();
        assert!(z.z < -0.7 && z.x > 0.5, "{z:?}");
    }
}
