//! FK and Jacobian timing on the G1 (see README). Run: cargo bench -p kinematics --bench fk_jacobian
use std::time::Instant;

use kinematics::{Base, Data, Model, ReferenceFrame, G1_MOTOR_JOINT_NAMES};
use nalgebra::{DMatrix, Isometry3};
use rand::{Rng, SeedableRng};

const CONFIGURATIONS: usize = 1000;
const REPEATS: usize = 20;

fn main() {
    let urdf = std::env::args()
        .skip(1)
        .find(|a| !a.starts_with('-'))
        .unwrap_or_else(|| {
            concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf").to_string()
        });
    let model = Model::from_urdf_file(&urdf)
        .and_then(|m| m.with_joint_order(&G1_MOTOR_JOINT_NAMES))
        .expect("load the G1 URDF");
    let mut data = Data::new(&model);
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let configurations: Vec<Vec<f64>> = (0..CONFIGURATIONS)
        .map(|_| {
            (0..model.dof_count())
                .map(|d| {
                    let l = model.dof_joint(d).limits.expect("G1 joints are limited");
                    rng.gen_range(l.lower..=l.upper)
                })
                .collect()
        })
        .collect();
    let base = Isometry3::identity();
    let hand = model.link("left_hand_track").expect("frame");
    let mut jacobian = DMatrix::zeros(6, 6 + model.dof_count());

    let mut fk_s = f64::INFINITY;
    let mut jac_s = f64::INFINITY;
    let mut checksum = 0.0;
    for _ in 0..REPEATS {
        let start = Instant::now();
        for q in &configurations {
            data.forward(&model, &base, q).expect("forward");
            checksum += data.link_pose(hand).translation.x;
        }
        fk_s = fk_s.min(start.elapsed().as_secs_f64() / CONFIGURATIONS as f64);
        let start = Instant::now();
        for q in &configurations {
            data.forward(&model, &base, q).expect("forward");
            data.frame_jacobian(
                &model,
                hand,
                ReferenceFrame::WorldAligned,
                Base::Floating,
                &mut jacobian,
            )
            .expect("jacobian");
            checksum += jacobian[(0, 10)];
        }
        jac_s = jac_s.min(start.elapsed().as_secs_f64() / CONFIGURATIONS as f64);
    }
    // Machine-readable line for tests/kinematics/bench_fk_vs_pinocchio.py.
    println!(
        "{{\"links\": {}, \"fk_us\": {:.4}, \"fk_plus_frame_jacobian_us\": {:.4}, \"checksum\": {:.6}}}",
        model.links().len(),
        fk_s * 1e6,
        jac_s * 1e6,
        checksum
    );
}
