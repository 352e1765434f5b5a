//! The Rust observation equals an independent Python computation of the fact sheet's recipe on MuJoCo's
//! own kinematics of the original deployment's G1 model (tests/wbc/reference_observation.py), to 1e-5,
//! over a seeded sequence of robot states and targets (long enough to fill both histories).

mod common;

use common::{python, workspace};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::process::Command;
use wbc::fk::UrdfBodyKinematics;
use wbc::g1::{JOINT_LOWER, JOINT_UPPER, NUM_JOINTS};
use wbc::observation::{ObservationBuilder, ObservationConfig, RobotState, SiteTargets};

/// The original deployment's G1 MJCF, kinematics only (meshes removed; source and licence in its header).
fn reference_mjcf() -> PathBuf {
    let p = workspace().join("tests/wbc/g1_29dof_rev_1_0_kinematics.xml");
    assert!(p.exists(), "{} is missing", p.display());
    p
}

fn random_pose(rng: &mut impl Rng, centre: Vector3<f64>, spread: f64) -> Isometry3<f64> {
    let t = centre
        + Vector3::new(
            rng.gen_range(-spread..spread),
            rng.gen_range(-spread..spread),
            rng.gen_range(-spread..spread),
        );
    let r = UnitQuaternion::from_euler_angles(
        rng.gen_range(-0.5..0.5),
        rng.gen_range(-0.5..0.5),
        rng.gen_range(-3.0..3.0),
    );
    Isometry3::from_parts(Translation3::from(t), r)
}

#[test]
fn observation_equals_the_mujoco_reference() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(2025);
    let mut kin =
        UrdfBodyKinematics::from_urdf_file(workspace().join("urdf/g1_29dof.urdf")).unwrap();
    let mut builder = ObservationBuilder::new(ObservationConfig::default());
    let mut ticks = Vec::new();
    let mut rust = Vec::new();
    let mut q = [0f64; NUM_JOINTS];
    for tick in 0..32 {
        for (i, qi) in q.iter_mut().enumerate() {
            let span = JOINT_UPPER[i] - JOINT_LOWER[i];
            *qi = (*qi + rng.gen_range(-0.05..0.05) * span).clamp(JOINT_LOWER[i], JOINT_UPPER[i]);
        }
        let imu = UnitQuaternion::from_euler_angles(
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-0.3..0.3),
            rng.gen_range(-3.1..3.1),
        );
        // The exact fallback of the tilt computation (upright IMU) is exercised once.
        let imu = if tick == 5 {
            UnitQuaternion::identity()
        } else {
            imu
        };
        let head = random_pose(&mut rng, Vector3::new(1.0, -0.5, 1.2), 0.3);
        let state = RobotState {
            imu_quaternion_wxyz: [imu.w, imu.i, imu.j, imu.k],
            gyroscope: [0.0; 3],
            joint_position: q,
            joint_velocity: std::array::from_fn(|_| rng.gen_range(-3.0..3.0)),
            head_link_in_world: head,
        };
        let targets = SiteTargets {
            head: random_pose(&mut rng, Vector3::new(1.5, -0.5, 1.3), 0.5),
            left_hand: random_pose(&mut rng, Vector3::new(1.5, -0.2, 0.9), 0.5),
            // Now and then a target beyond the 5 m clamp.
            right_hand: random_pose(
                &mut rng,
                Vector3::new(if tick % 7 == 0 { 9.0 } else { 1.5 }, -0.8, 0.9),
                0.5,
            ),
        };
        let obs = builder.push(&mut kin, &state, &targets);
        let pose7 = |p: &Isometry3<f64>| {
            let r = p.rotation;
            vec![
                p.translation.x,
                p.translation.y,
                p.translation.z,
                r.i,
                r.j,
                r.k,
                r.w,
            ]
        };
        ticks.push(serde_json::json!({
            "imu_wxyz": state.imu_quaternion_wxyz,
            "gyro": state.gyroscope,
            "q": state.joint_position.to_vec(),
            "dq": state.joint_velocity.to_vec(),
            "head_pos": [head.translation.x, head.translation.y, head.translation.z],
            "head_quat_xyzw": [head.rotation.i, head.rotation.j, head.rotation.k, head.rotation.w],
            "targets": [pose7(&targets.head), pose7(&targets.left_hand), pose7(&targets.right_hand)],
        }));
        rust.push(obs);
    }

    let mut child = Command::new(python())
        .arg(workspace().join("tests/wbc/reference_observation.py"))
        .arg(reference_mjcf())
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run the project's python (scripts/setup creates .venv)");
    {
        use std::io::Write;
        let mut stdin = child.stdin.take().unwrap();
        stdin
            .write_all(serde_json::Value::Array(ticks).to_string().as_bytes())
            .unwrap();
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reference: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(reference.len(), rust.len());
    let mut worst = 0f64;
    for (tick, (r, p)) in rust.iter().zip(&reference).enumerate() {
        assert_eq!(
            r.valid_frames as u64,
            p["valid_frames"].as_u64().unwrap(),
            "tick {tick}"
        );
        let pstate = p["state"].as_array().unwrap();
        for (slot, frame) in r.state.iter().enumerate() {
            let pf = pstate[slot].as_array().unwrap();
            for (k, v) in frame.iter().enumerate() {
                let d = (*v as f64 - pf[k].as_f64().unwrap()).abs();
                worst = worst.max(d);
                assert!(
                    d < 1e-5,
                    "tick {tick} slot {slot} feature {k} (body {}, item {}): rust {v} reference {}",
                    k / 7,
                    k % 7,
                    pf[k]
                );
            }
        }
        let pg = p["goal"].as_array().unwrap();
        assert_eq!(pg.len(), r.goal.len());
        for (k, v) in r.goal.iter().enumerate() {
            let d = (*v as f64 - pg[k].as_f64().unwrap()).abs();
            worst = worst.max(d);
            assert!(
                d < 1e-5,
                "tick {tick} goal {k}: rust {v} reference {}",
                pg[k]
            );
        }
    }
    eprintln!("largest difference over {} ticks: {worst:.2e}", rust.len());
}
