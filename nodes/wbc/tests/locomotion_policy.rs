//! The Rust walking-policy tick (command clamp, gait clock, observation, inference, action → joint targets)
//! equals the simulator's independent Python implementation of holosoma's recipe
//! (tests/sim/scripts/walk_policy.py, onnxruntime in Python) on both fetched policies, over a seeded sequence
//! of robot states and commands that stops and starts the gait clock.

mod common;

use common::{ensure_ort_path, python, workspace};
use rand::{Rng, SeedableRng};
use std::path::PathBuf;
use std::process::Command;
use wbc::g1::NUM_JOINTS;
use wbc::locomotion::{ProprioState, VelocityCommand, HOLOSOMA_G1_29DOF};
use wbc::locomotion_policy::LocomotionPolicy;

fn policy(name: &str) -> PathBuf {
    let p = workspace().join(".cache/g1_policy").join(name);
    assert!(
        p.exists(),
        "{} is missing: run scripts/setup (tests/sim/fetch_policy.py)",
        p.display()
    );
    p
}

const PY: &str = r#"
import json, sys
sys.path.insert(0, sys.argv[1])
from scripts.walk_policy import LocomotionPolicy
from pathlib import Path
ticks = json.load(open(sys.argv[3]))
p = LocomotionPolicy(Path(sys.argv[2]))
out = []
for t in ticks:
    out.append([float(v) for v in p.step(t["q"], t["dq"], t["quat"], t["gyro"], t["command"])])
print(json.dumps(out))
"#;

fn compare(name: &str) {
    ensure_ort_path();
    let path = policy(name);
    let mut rust = LocomotionPolicy::load(&path, HOLOSOMA_G1_29DOF, 1).expect("policy loads");
    assert_eq!(rust.metadata().kp.len(), NUM_JOINTS);
    let mut rng = rand::rngs::StdRng::seed_from_u64(18);
    let mut ticks = Vec::new();
    let mut expected = Vec::new();
    for tick in 0..80 {
        let q: [f64; NUM_JOINTS] =
            std::array::from_fn(|i| HOLOSOMA_G1_29DOF.default_q[i] + rng.gen_range(-0.2..0.2));
        let dq: [f64; NUM_JOINTS] = std::array::from_fn(|_| rng.gen_range(-2.0..2.0));
        let axis = nalgebra::Vector3::new(
            rng.gen_range(-0.1..0.1),
            rng.gen_range(-0.1..0.1),
            rng.gen_range(-3.0..3.0),
        );
        let r = nalgebra::UnitQuaternion::from_scaled_axis(axis);
        let quat = [r.w, r.i, r.j, r.k];
        let gyro = [
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        ];
        // Walk, stand (exactly zero), walk again, and commands beyond the trained ranges.
        let command = match tick {
            20..=34 => VelocityCommand::STAND,
            50..=55 => VelocityCommand {
                vx_m_s: 1.7,
                vy_m_s: -1.4,
                yaw_rate_rad_s: 2.0,
            },
            _ => VelocityCommand {
                vx_m_s: rng.gen_range(-0.5..0.8),
                vy_m_s: rng.gen_range(-0.3..0.3),
                yaw_rate_rad_s: rng.gen_range(-0.8..0.8),
            },
        };
        let state = ProprioState {
            imu_quaternion_wxyz: quat,
            gyroscope_rad_s: gyro,
            joint_position_rad: q,
            joint_velocity_rad_s: dq,
        };
        let step = rust.step(&state, &command).expect("inference");
        // Python gets the command as the policy saw it (clamped into its ranges by the Rust side) ...
        let c = step.command;
        if (50..=55).contains(&tick) {
            assert_eq!((c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s), (1.0, -1.0, 1.0));
        }
        ticks.push(serde_json::json!({
            "q": q, "dq": dq, "quat": quat, "gyro": gyro,
            "command": [c.vx_m_s, c.vy_m_s, c.yaw_rate_rad_s],
        }));
        expected.push(step.joint_targets);
    }
    let dir = std::env::temp_dir().join(format!("wbc_loco_{}_{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let input = dir.join("ticks.json");
    std::fs::write(&input, serde_json::to_string(&ticks).unwrap()).unwrap();
    let out = Command::new(python())
        .arg("-c")
        .arg(PY)
        .arg(workspace().join("tests/sim"))
        .arg(&path)
        .arg(&input)
        .output()
        .expect("the project's venv python runs (scripts/setup)");
    assert!(
        out.status.success(),
        "python reference failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let python: Vec<Vec<f64>> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(python.len(), expected.len());
    let mut worst = 0f64;
    for (tick, (p, r)) in python.iter().zip(&expected).enumerate() {
        for i in 0..NUM_JOINTS {
            let d = (p[i] - r[i]).abs();
            worst = worst.max(d);
            assert!(
                d < 1e-4,
                "{name} tick {tick} joint {i}: python {} rust {}",
                p[i],
                r[i]
            );
        }
    }
    eprintln!(
        "{name}: worst joint-target difference {worst:.2e} rad over {} ticks",
        expected.len()
    );
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn ppo_policy_tick_equals_the_python_reference() {
    compare("ppo_g1_29dof.onnx");
}

#[test]
fn fastsac_policy_tick_equals_the_python_reference() {
    compare("fastsac_g1_29dof.onnx");
}
