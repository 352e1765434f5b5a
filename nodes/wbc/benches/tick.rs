//! One controller tick on one core: robot state in → observation (FK of 33 bodies, histories) →
//! full-size policy inference → joint targets out. Prints p50/p99 of the whole tick and of the part
//! outside inference. Goals (issue: whole-body controller): p99 < 5 ms, overhead < 100 µs.
//!
//! `cargo bench -p wbc --bench tick` (needs the project's .venv for the model builder and onnxruntime).

mod common;

use common::{percentile, workspace};
use std::process::Command;
use std::time::Instant;
use wbc::fk::UrdfBodyKinematics;
use wbc::g1::NUM_JOINTS;
use wbc::observation::{
    Normalizer, ObservationBuilder, ObservationConfig, RobotState, SiteTargets,
};
use wbc::policy::OnnxPolicy;

fn main() {
    let ws = workspace();
    common::ensure_ort_dylib_path(&ws);
    let dir = std::env::temp_dir().join("wbc-bench");
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("policy_full.onnx");
    let norm = dir.join("normalizer.yaml");
    let status = Command::new(ws.join(".venv/bin/python"))
        .arg(ws.join("tests/wbc/export_policy.py"))
        .args([
            model.to_str().unwrap(),
            "--normalizer",
            norm.to_str().unwrap(),
        ])
        .status()
        .unwrap();
    assert!(status.success());

    let mut kin = UrdfBodyKinematics::from_urdf_file(ws.join("urdf/g1_29dof.urdf")).unwrap();
    let mut builder = ObservationBuilder::new(ObservationConfig::default());
    let mut policy =
        OnnxPolicy::load(&model, Normalizer::from_file(&norm).unwrap(), 134, 1).unwrap();
    let mut state = RobotState {
        imu_quaternion_wxyz: [1.0, 0.0, 0.0, 0.0],
        gyroscope: [0.0; 3],
        joint_position: [0.0; NUM_JOINTS],
        joint_velocity: [0.0; NUM_JOINTS],
        head_link_in_world: nalgebra::Isometry3::translation(0.0, 0.0, 1.2),
    };
    let target = SiteTargets {
        head: nalgebra::Isometry3::translation(0.0, 0.0, 1.24),
        left_hand: nalgebra::Isometry3::translation(0.22, 0.15, 0.68),
        right_hand: nalgebra::Isometry3::translation(0.22, -0.15, 0.68),
    };
    let ticks = 3000;
    let (mut total, mut overhead) = (Vec::with_capacity(ticks), Vec::with_capacity(ticks));
    for k in 0..ticks + 100 {
        state.joint_position[3] = 0.3 + 0.1 * (k as f64 * 0.01).sin();
        let t0 = Instant::now();
        let obs = builder.push(&mut kin, &state, &target);
        let t1 = Instant::now();
        let mu = policy.infer(&obs).unwrap();
        let t2 = Instant::now();
        let targets: [f64; NUM_JOINTS] =
            std::array::from_fn(|i| wbc::g1::action_to_position(i, mu[i] as f64));
        std::hint::black_box(targets);
        let t3 = Instant::now();
        if k >= 100 {
            total.push((t3 - t0).as_secs_f64() * 1e6);
            overhead.push(((t1 - t0) + (t3 - t2)).as_secs_f64() * 1e6);
        }
    }
    total.sort_by(f64::total_cmp);
    overhead.sort_by(f64::total_cmp);
    println!("controller tick, {ticks} ticks, one inference thread, full-size policy (GRU 231→256, MLP 2048-2048-1024-1024)");
    println!(
        "  whole tick      p50 {:8.1} µs   p99 {:8.1} µs   (goal p99 < 5000 µs)",
        percentile(&total, 0.5),
        percentile(&total, 0.99)
    );
    println!(
        "  outside model   p50 {:8.1} µs   p99 {:8.1} µs   (goal < 100 µs)",
        percentile(&overhead, 0.5),
        percentile(&overhead, 0.99)
    );
    println!(
        "  share outside inference at p50: {:.1} %",
        100.0 * percentile(&overhead, 0.5) / percentile(&total, 0.5)
    );
}
