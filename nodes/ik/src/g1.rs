//! G1 figures the IK uses (deployment fact sheet §1.3, §1.4, §4.3).

use kinematics::Model;
use nalgebra::{DVector, Vector3};

use crate::{Capsule, CollisionAvoidanceLimit, IkError, DEFAULT_COLLISION_GAIN};

/// Frames the whole-body targets address.
pub const HEAD_TRACK_FRAME: &str = "head_track";
pub const LEFT_HAND_TRACK_FRAME: &str = "left_hand_track";
pub const RIGHT_HAND_TRACK_FRAME: &str = "right_hand_track";
pub const LEFT_FOOT_FRAME: &str = "left_ankle_roll_link";
pub const RIGHT_FOOT_FRAME: &str = "right_ankle_roll_link";
pub const PELVIS_FRAME: &str = "pelvis";

/// Pelvis height of the IK keyframe `stand` (m).
pub const STAND_PELVIS_HEIGHT_M: f64 = 0.79;

/// The IK posture keyframe `stand` of the deployment, joints in motor order
/// (legs −0.612, 0, 0, 0.669, −0.363, 0; waist 0, 0, 0.073; arms 0.2, ±0.2, 0, 1.28, 0, 0, 0).
pub fn stand_posture_motor_order() -> [f64; 29] {
    let leg = [-0.612, 0.0, 0.0, 0.669, -0.363, 0.0];
    let mut q = [0.0; 29];
    q[0..6].copy_from_slice(&leg);
    q[6..12].copy_from_slice(&leg);
    q[12..15].copy_from_slice(&[0.0, 0.0, 0.073]);
    q[15..22].copy_from_slice(&[0.2, 0.2, 0.0, 1.28, 0.0, 0.0, 0.0]);
    q[22..29].copy_from_slice(&[0.2, -0.2, 0.0, 1.28, 0.0, 0.0, 0.0]);
    q
}

/// The `stand` posture in `model`'s configuration order (joints matched by name).
pub fn stand_posture(model: &Model) -> Result<DVector<f64>, IkError> {
    let motor = stand_posture_motor_order();
    let mut q = DVector::zeros(model.dof_count());
    for (i, name) in kinematics::G1_MOTOR_JOINT_NAMES.iter().enumerate() {
        let dof = model
            .dof_index(name)
            .ok_or_else(|| IkError::Input(format!("the model has no joint '{name}'")))?;
        q[dof] = motor[i];
    }
    Ok(q)
}

/// Hand ↔ thigh capsule pairs of the deployment's IK (g1_mink.xml): thigh r 0.07 m in the hip
/// roll link from (0.02, 0, 0) to (0.02, 0, −0.2); hand r 0.05 m in the wrist yaw link along x
/// from 0.05 to 0.18 m; minimum distance 0.05 m, detection 0.1 m.
pub fn hand_thigh_collision_limit(model: &Model) -> Result<CollisionAvoidanceLimit, IkError> {
    let mut pairs = Vec::new();
    for side in ["left", "right"] {
        let hand = Capsule {
            frame: model.link(&format!("{side}_wrist_yaw_link"))?,
            start_local_m: Vector3::new(0.05, 0.0, 0.0),
            end_local_m: Vector3::new(0.18, 0.0, 0.0),
            radius_m: 0.05,
        };
        let thigh = Capsule {
            frame: model.link(&format!("{side}_hip_roll_link"))?,
            start_local_m: Vector3::new(0.02, 0.0, 0.0),
            end_local_m: Vector3::new(0.02, 0.0, -0.2),
            radius_m: 0.07,
        };
        pairs.push((hand, thigh));
    }
    Ok(CollisionAvoidanceLimit {
        pairs,
        min_distance_m: 0.05,
        detection_distance_m: 0.1,
        gain: DEFAULT_COLLISION_GAIN,
    })
}
