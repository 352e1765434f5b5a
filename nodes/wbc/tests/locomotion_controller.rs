//! The locomotion controller's arm rules on the fetched walking policy (scripts/setup puts it in
//! .cache/g1_policy): where the policy's swing would move the arms, a carry pose holds them, and the
//! policy reads the arms where it commanded them.

mod common;

use std::sync::Arc;

use common::{ensure_ort_path, workspace};
use ik::kinematics::Model;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use wbc::arm_reach::{ARM_JOINTS, ARM_MIRROR, LEFT_ARM, RIGHT_ARM};
use wbc::g1::{JOINT_NAMES, NUM_JOINTS};
use wbc::locomotion::{ProprioState, HOLOSOMA_G1_29DOF};
use wbc::locomotion_controller::{LocomotionConfig, LocomotionController, LocomotionInput, Mode};
use wbc::observation::SiteTargets;

const CARRY: [f64; ARM_JOINTS] = [0.5, 0.25, 0.0, -1.0, 0.0, 0.0, 0.0];

fn controller(carry: Option<[f64; ARM_JOINTS]>) -> LocomotionController {
    controller_with(LocomotionConfig {
        carry_arm_q: carry,
        ..Default::default()
    })
}

fn controller_with(config: LocomotionConfig) -> LocomotionController {
    ensure_ort_path();
    let model = Arc::new(
        Model::from_urdf_file(workspace().join("urdf/g1_29dof.urdf"))
            .unwrap()
            .with_joint_order(&JOINT_NAMES)
            .unwrap(),
    );
    LocomotionController::load(
        &workspace().join(".cache/g1_policy/ppo_g1_29dof.onnx"),
        HOLOSOMA_G1_29DOF,
        model,
        config,
    )
    .unwrap()
}

fn standing_state() -> ProprioState {
    ProprioState {
        imu_quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
        gyroscope_rad_s: [0.0; 3],
        joint_position_rad: HOLOSOMA_G1_29DOF.default_q,
        joint_velocity_rad_s: [0.0; NUM_JOINTS],
    }
}

/// The pelvis of a G1 standing at the origin and its three tracking frames there.
fn standing_pose() -> (Isometry3<f64>, SiteTargets) {
    let pelvis = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.76),
        UnitQuaternion::identity(),
    );
    let here = SiteTargets {
        head: pelvis * Isometry3::translation(0.0, 0.0, 0.44),
        left_hand: pelvis * Isometry3::translation(0.18, 0.24, -0.1),
        right_hand: pelvis * Isometry3::translation(0.18, -0.24, -0.1),
    };
    (pelvis, here)
}

/// Ticks with the head target 1 m ahead (the robot walks); the arm joint targets of the last tick.
fn walk_ticks(
    c: &mut LocomotionController,
    state: &ProprioState,
    ticks: usize,
) -> [f64; NUM_JOINTS] {
    let (pelvis, here) = standing_pose();
    let ahead = Isometry3::from_parts(Translation3::from(Vector3::x()), UnitQuaternion::identity());
    let target = SiteTargets {
        head: ahead * here.head,
        left_hand: ahead * here.left_hand,
        right_hand: ahead * here.right_hand,
    };
    let mut q = [0.0; NUM_JOINTS];
    for _ in 0..ticks {
        let out = c
            .tick(
                &LocomotionInput {
                    state,
                    pelvis,
                    measured: &here,
                    target: &target,
                    hardware_active: true,
                },
                0.02,
            )
            .unwrap();
        assert_eq!(out.mode, Mode::Walking);
        assert!(out.command.vx_m_s > 0.0, "walks towards the target");
        q = out.motors.q;
    }
    q
}

#[test]
fn walking_with_a_carry_pose_holds_both_arms_in_it_mirrored() {
    let mut c = controller(Some(CARRY));
    let q = walk_ticks(&mut c, &standing_state(), 60);
    for (k, (l, r)) in LEFT_ARM.zip(RIGHT_ARM).enumerate() {
        assert!(
            (q[l] - CARRY[k]).abs() < 1e-9,
            "left arm joint {k}: {}",
            q[l]
        );
        assert!(
            (q[r] - ARM_MIRROR[k] * CARRY[k]).abs() < 1e-9,
            "right arm joint {k}: {}",
            q[r]
        );
    }
}

#[test]
fn the_policy_reads_carried_arms_where_it_commanded_them() {
    // The same ticks from a state whose arms are at the default pose, and from one whose arms are in
    // the carry pose (as the motors put them): the policy must not see the difference, so the legs'
    // targets are the same.
    let mut at_default = controller(Some(CARRY));
    let mut carried = controller(Some(CARRY));
    let mut carried_state = standing_state();
    for (k, (l, r)) in LEFT_ARM.zip(RIGHT_ARM).enumerate() {
        carried_state.joint_position_rad[l] = CARRY[k];
        carried_state.joint_position_rad[r] = ARM_MIRROR[k] * CARRY[k];
    }
    // One tick first: before the policy has commanded anything it reads the measured arms.
    let a = walk_ticks(&mut at_default, &standing_state(), 1);
    let b = walk_ticks(&mut carried, &standing_state(), 1);
    assert_eq!(a, b);
    let a = walk_ticks(&mut at_default, &standing_state(), 10);
    let b = walk_ticks(&mut carried, &carried_state, 10);
    for i in 0..15 {
        assert!(
            (a[i] - b[i]).abs() < 1e-9,
            "leg/waist joint {i}: {} vs {}",
            a[i],
            b[i]
        );
    }
    // Without the carry pose the arms follow the policy's swing, not the carry pose.
    let mut swing = controller(None);
    let q = walk_ticks(&mut swing, &standing_state(), 60);
    let off: f64 = LEFT_ARM.zip(CARRY).map(|(i, c)| (q[i] - c).abs()).sum();
    assert!(
        off > 0.5,
        "the policy's arms are not the carry pose ({off:.3} rad apart)"
    );
}

/// One tick with the robot standing at the default pose under `pelvis`, towards `target`.
fn tick_towards(
    c: &mut LocomotionController,
    pelvis: &Isometry3<f64>,
    here: &SiteTargets,
    target: &SiteTargets,
) -> wbc::locomotion_controller::LocomotionOutput {
    c.tick(
        &LocomotionInput {
            state: &standing_state(),
            pelvis: *pelvis,
            measured: here,
            target,
            hardware_active: true,
        },
        0.02,
    )
    .unwrap()
}

#[test]
fn a_low_head_target_crouches_the_body_on_its_feet_and_a_high_one_hands_it_back_to_the_policy() {
    const LEFT_KNEE: usize = 3;
    let mut c = controller_with(LocomotionConfig {
        carry_arm_q: Some(CARRY),
        crouch: wbc::crouch::CrouchConfig {
            enabled: true,
            ..Default::default()
        },
        ..Default::default()
    });
    let (pelvis, here) = standing_pose();
    // Standing at the target: the policy stands (exact zero command).
    for _ in 0..25 {
        let out = tick_towards(&mut c, &pelvis, &here, &here);
        assert_eq!(out.mode, Mode::Walking);
    }
    // The head target comes down 0.2 m in place (a reach to a low stool): the body crouches.
    let low = SiteTargets {
        head: Isometry3::translation(0.0, 0.0, -0.2) * here.head,
        ..here
    };
    let mut crouched = None;
    for _ in 0..150 {
        let out = tick_towards(&mut c, &pelvis, &here, &low);
        assert_ne!(out.mode, Mode::Fallen);
        crouched = Some(out);
    }
    let crouched = crouched.unwrap();
    assert_eq!(crouched.mode, Mode::Crouching);
    let default_q = HOLOSOMA_G1_29DOF.default_q;
    assert!(
        crouched.motors.q[LEFT_KNEE] > default_q[LEFT_KNEE] + 0.2,
        "the knees bend: {} (standing {})",
        crouched.motors.q[LEFT_KNEE],
        default_q[LEFT_KNEE]
    );
    assert!(
        crouched.motors.tau[LEFT_KNEE] < -5.0,
        "the bent knee carries the body: {} N·m",
        crouched.motors.tau[LEFT_KNEE]
    );
    assert_eq!(crouched.command.vx_m_s, 0.0);
    // The head target back up: the joints return to the default pose, then the policy walks again.
    let mut modes = vec![];
    for _ in 0..150 {
        let out = tick_towards(&mut c, &pelvis, &here, &here);
        if modes.last() != Some(&out.mode) {
            modes.push(out.mode);
        }
    }
    assert_eq!(modes, vec![Mode::Rising, Mode::Walking]);
}
