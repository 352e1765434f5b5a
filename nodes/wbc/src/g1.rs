//! The G1 29-DoF as the policy sees it: motor order, the action normaliser's joint ranges, the deployed
//! PD gains and the torque limits (fact sheet §1.2). These are the policy's training-time contract, kept
//! beside the policy on purpose: a URDF edit must not silently change what a trained network's outputs mean.

// The ranges are the model file's decimal figures (e.g. 0.5236), not π fractions: keep them as written.
#![allow(clippy::approx_constant)]

/// Number of body motors driven by the policy (Unitree `motor_cmd[0..29]`).
pub const NUM_JOINTS: usize = 29;

/// Joint names in policy action order = Unitree motor index = MJCF actuator order.
pub use kinematics::G1_MOTOR_JOINT_NAMES as JOINT_NAMES;

/// Joint ranges (rad) of the training model, which define the action normaliser.
pub const JOINT_LOWER: [f64; NUM_JOINTS] = [
    -2.5307, -0.5236, -2.7576, -0.087267, -0.87267, -0.2618, //
    -2.5307, -2.9671, -2.7576, -0.087267, -0.87267, -0.2618, //
    -2.618, -0.52, -0.52, //
    -3.0892, -1.5882, -2.618, -1.0472, -1.97222, -1.61443, -1.61443, //
    -3.0892, -2.2515, -2.618, -1.0472, -1.97222, -1.61443, -1.61443,
];
pub const JOINT_UPPER: [f64; NUM_JOINTS] = [
    2.8798, 2.9671, 2.7576, 2.8798, 0.5236, 0.2618, //
    2.8798, 0.5236, 2.7576, 2.8798, 0.5236, 0.2618, //
    2.618, 0.52, 0.52, //
    2.6704, 2.2515, 2.618, 2.0944, 1.97222, 1.61443, 1.61443, //
    2.6704, 1.5882, 2.618, 2.0944, 1.97222, 1.61443, 1.61443,
];

/// Stiffness (N m/rad) the original deployment sent to the real robot (`LOW_KP`).
pub const DEPLOYED_KP: [f64; NUM_JOINTS] = [
    100.0, 100.0, 100.0, 150.0, 40.0, 40.0, //
    100.0, 100.0, 100.0, 150.0, 40.0, 40.0, //
    120.0, 120.0, 120.0, //
    40.0, 40.0, 40.0, 40.0, 20.0, 20.0, 20.0, //
    40.0, 40.0, 40.0, 40.0, 20.0, 20.0, 20.0,
];
/// Damping (N m s/rad) the original deployment sent to the real robot (`LOW_KD`).
pub const DEPLOYED_KD: [f64; NUM_JOINTS] = [
    2.0, 2.0, 2.0, 4.0, 2.0, 2.0, //
    2.0, 2.0, 2.0, 4.0, 2.0, 2.0, //
    8.0, 8.0, 8.0, //
    12.0, 12.0, 12.0, 12.0, 8.0, 8.0, 8.0, //
    12.0, 12.0, 12.0, 12.0, 8.0, 8.0, 8.0,
];
/// Torque limits (N m), MJCF `actuatorfrcrange`.
pub const TORQUE_LIMIT: [f64; NUM_JOINTS] = [
    88.0, 139.0, 88.0, 139.0, 50.0, 50.0, //
    88.0, 139.0, 88.0, 139.0, 50.0, 50.0, //
    88.0, 50.0, 50.0, //
    25.0, 25.0, 25.0, 25.0, 25.0, 5.0, 5.0, //
    25.0, 25.0, 25.0, 25.0, 25.0, 5.0, 5.0,
];

/// Action scale per unit of joint range: the training code multiplies `[2]·n` by `0.8·(hi − lo)`, so an
/// action of ±1 moves the target 1.6 range widths from the middle (far beyond the limits: the bridge clamps).
pub const ACTION_SCALE_PER_RANGE: f64 = 1.6;

/// Joint position target for policy output `mu` of joint `i`: offset + scale·mu (fact sheet §2.6).
pub fn action_to_position(i: usize, mu: f64) -> f64 {
    let offset = 0.5 * (JOINT_LOWER[i] + JOINT_UPPER[i]);
    let scale = ACTION_SCALE_PER_RANGE * (JOINT_UPPER[i] - JOINT_LOWER[i]);
    offset + scale * mu
}

/// Bodies whose poses make up the link-state observation, in the policy's order (`G1_LINKS_NO_FEET`).
/// The three `*_track` entries are the tracking frames (massless bodies in the MJCF, frames in `urdf/`).
pub const OBSERVED_BODIES: [&str; 33] = [
    "pelvis",
    "left_hip_pitch_link",
    "left_hip_roll_link",
    "left_hip_yaw_link",
    "left_knee_link",
    "left_ankle_pitch_link",
    "left_ankle_roll_link",
    "right_hip_pitch_link",
    "right_hip_roll_link",
    "right_hip_yaw_link",
    "right_knee_link",
    "right_ankle_pitch_link",
    "right_ankle_roll_link",
    "waist_yaw_link",
    "waist_roll_link",
    "torso_link",
    "head_track",
    "left_shoulder_pitch_link",
    "left_shoulder_roll_link",
    "left_shoulder_yaw_link",
    "left_elbow_link",
    "left_wrist_roll_link",
    "left_wrist_pitch_link",
    "left_wrist_yaw_link",
    "left_hand_track",
    "right_shoulder_pitch_link",
    "right_shoulder_roll_link",
    "right_shoulder_yaw_link",
    "right_elbow_link",
    "right_wrist_roll_link",
    "right_wrist_pitch_link",
    "right_wrist_yaw_link",
    "right_hand_track",
];

/// Offset of the head tracking frame from the URDF `head_link` origin, in `head_link` axes (m): the
/// policy's head target is this point, while mocap reports `head_link`.
/// The centre of each foot's sole in its `*_ankle_roll_link` frame (m): the centre of the URDF's foot
/// collision box (0.18 × 0.07 × 0.03 m), halfway between the heel's contact spheres (x −0.05) and the toes'
/// (x +0.12). A body balanced over the ankle joints instead stands 5 cm from its heels' edge.
pub const SOLE_CENTRE_IN_ANKLE_ROLL_M: [f64; 3] = [0.035, 0.0, -0.015];

pub const HEAD_LINK_TO_HEAD_TRACK_M: [f64; 3] = [0.0, 0.0, 0.444];

/// The repository's G1 model in motor joint order (for the crate's tests).
#[cfg(test)]
pub(crate) fn test_model() -> std::sync::Arc<ik::kinematics::Model> {
    let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../urdf/g1_29dof.urdf");
    std::sync::Arc::new(
        ik::kinematics::Model::from_urdf_file(urdf)
            .unwrap()
            .with_joint_order(&JOINT_NAMES)
            .unwrap(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_mapping_matches_the_fact_sheet_table() {
        // offset / scale columns of §1.2 for a few joints.
        let check = |i: usize, offset: f64, scale: f64| {
            assert!(
                (action_to_position(i, 0.0) - offset).abs() < 1e-4,
                "offset {i}"
            );
            assert!(
                (action_to_position(i, 1.0) - offset - scale).abs() < 1e-4,
                "scale {i}"
            );
        };
        check(0, 0.17455, 8.65680);
        check(3, 1.39627, 4.74731);
        check(7, -1.22175, 5.58512);
        check(16, 0.33165, 6.14352);
        check(28, 0.0, 5.16618);
    }

    #[test]
    fn the_sole_centre_is_the_centre_of_the_urdf_foot_box() {
        let urdf =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../urdf/g1_29dof.urdf");
        let model = ik::kinematics::Model::from_urdf_file(urdf).unwrap();
        for foot in ["left_ankle_roll_link", "right_ankle_roll_link"] {
            let link = &model.links()[model.link(foot).unwrap()];
            let sole = link
                .collisions
                .iter()
                .find(|c| matches!(c.shape, ik::kinematics::Shape::Box { .. }))
                .unwrap_or_else(|| panic!("{foot} has no collision box"));
            let centre = sole.origin.translation.vector;
            for (k, v) in SOLE_CENTRE_IN_ANKLE_ROLL_M.iter().enumerate() {
                assert!(
                    (centre[k] - v).abs() < 1e-9,
                    "{foot}: box centre {centre:?}"
                );
            }
        }
    }

    #[test]
    fn ranges_are_ordered() {
        for i in 0..NUM_JOINTS {
            assert!(JOINT_LOWER[i] < JOINT_UPPER[i], "{}", JOINT_NAMES[i]);
        }
    }
}
