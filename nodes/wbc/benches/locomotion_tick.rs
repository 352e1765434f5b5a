//! One tick of the `locomotion` backend on one thread: head follower → walking-policy observation and
//! inference (the fetched PPO policy) → arm QP IK with gravity feed-forward → motor targets. Standing ticks
//! (the IK runs) and walking ticks (the policy's arms) are timed apart, and the IK alone. Goal (issue #18):
//! whole tick p99 < 2 ms on one core.
//!
//! `cargo bench -p wbc --bench locomotion_tick` (needs scripts/setup: .venv's onnxruntime, .cache/g1_policy).

mod common;

use common::{percentile, workspace};
use ik::kinematics::Model;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use std::sync::Arc;
use std::time::Instant;
use wbc::g1::{JOINT_NAMES, NUM_JOINTS};
use wbc::locomotion::{ProprioState, HOLOSOMA_G1_29DOF};
use wbc::locomotion_controller::{LocomotionConfig, LocomotionController, LocomotionInput, Mode};
use wbc::observation::SiteTargets;

const TICKS: usize = 3000;
const DT_S: f64 = 0.02;
const GOAL_P99_MS: f64 = 2.0;

fn report(what: &str, mut ms: Vec<f64>) -> f64 {
    ms.sort_by(f64::total_cmp);
    let p99 = percentile(&ms, 0.99);
    println!(
        "{what:<34} n {:>5}  p50 {:>7.3} ms  p99 {:>7.3} ms  max {:>7.3} ms",
        ms.len(),
        percentile(&ms, 0.5),
        p99,
        ms[ms.len() - 1]
    );
    p99
}

fn main() {
    let ws = workspace();
    common::ensure_ort_dylib_path(&ws);
    let model = Arc::new(
        Model::from_urdf_file(ws.join("urdf/g1_29dof.urdf"))
            .unwrap()
            .with_joint_order(&JOINT_NAMES)
            .unwrap(),
    );
    let policy = ws.join(".cache/g1_policy/ppo_g1_29dof.onnx");
    let mut controller = LocomotionController::load(
        &policy,
        HOLOSOMA_G1_29DOF,
        model.clone(),
        LocomotionConfig::default(),
    )
    .expect("the fetched policy (scripts/setup)");
    let mut rng = rand::rngs::StdRng::seed_from_u64(18);
    let pelvis = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.76),
        UnitQuaternion::identity(),
    );
    let head = pelvis * Isometry3::translation(0.0, 0.0, 0.44);
    let measured = SiteTargets {
        head,
        left_hand: head * Isometry3::translation(0.25, 0.2, -0.35),
        right_hand: head * Isometry3::translation(0.25, -0.2, -0.35),
    };
    let (mut standing, mut walking) = (Vec::new(), Vec::new());
    for tick in 0..TICKS {
        // Alternate 1 s standing (targets where the robot is, hands reaching) and 1 s walking (head target ahead).
        let walk = (tick / 50) % 2 == 1;
        let ahead = if walk { 1.0 } else { 0.0 };
        let reach: Vector3<f64> = Vector3::new(
            rng.gen_range(0.2..0.45),
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-0.4..-0.1),
        );
        let target = SiteTargets {
            head: head * Isometry3::translation(ahead, 0.0, 0.0),
            left_hand: head * Isometry3::translation(reach.x, reach.y.abs(), reach.z),
            right_hand: head * Isometry3::translation(reach.x, -reach.y.abs(), reach.z),
        };
        let q: [f64; NUM_JOINTS] =
            std::array::from_fn(|i| HOLOSOMA_G1_29DOF.default_q[i] + rng.gen_range(-0.05..0.05));
        let state = ProprioState {
            imu_quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
            gyroscope_rad_s: [rng.gen_range(-0.2..0.2), rng.gen_range(-0.2..0.2), 0.0],
            joint_position_rad: q,
            joint_velocity_rad_s: std::array::from_fn(|_| rng.gen_range(-1.0..1.0)),
        };
        let input = LocomotionInput {
            state: &state,
            pelvis,
            measured: &measured,
            target: &target,
            hardware_active: true,
        };
        let t0 = Instant::now();
        let out = controller.tick(&input, DT_S).unwrap();
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        assert_eq!(out.mode, Mode::Walking, "engaged");
        if tick >= 50 {
            if walk {
                walking.push(ms)
            } else {
                standing.push(ms)
            }
        }
    }
    println!("locomotion tick, one thread, {TICKS} ticks back to back (fetched PPO policy):");
    let p99_stand = report("standing ticks (policy + arm IK)", standing);
    let p99_walk = report("walking ticks (policy, its own arms)", walking);
    // The upper-body IK alone, every tick a new reach (the worst case: no warm start near the answer).
    let mut arms = wbc::arm_reach::ArmReach::new(
        model.clone(),
        HOLOSOMA_G1_29DOF.default_q,
        wbc::arm_reach::ArmCosts::default(),
    )
    .unwrap();
    let lean = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.2);
    let mut ik = Vec::new();
    for _ in 0..TICKS {
        let reach: Vector3<f64> = Vector3::new(
            rng.gen_range(0.2..0.6),
            rng.gen_range(0.0..0.4),
            rng.gen_range(-0.5..0.0),
        );
        let left = head * Isometry3::translation(reach.x, reach.y, reach.z);
        let right = head * Isometry3::translation(reach.x, -reach.y, reach.z);
        let t0 = Instant::now();
        arms.step(
            &pelvis,
            &HOLOSOMA_G1_29DOF.default_q,
            Some(&left),
            Some(&right),
            Some(&lean),
            DT_S,
        )
        .unwrap();
        ik.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let p99_ik = report("upper-body IK step alone", ik);
    // A standing tick is at most the policy tick plus the IK step.
    let worst = p99_stand.max(p99_walk).max(p99_walk + p99_ik);
    println!(
        "worst p99 (walking tick + IK step) {worst:.3} ms; / goal ({GOAL_P99_MS} ms): {:.2}",
        worst / GOAL_P99_MS
    );
}
