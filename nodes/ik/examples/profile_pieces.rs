use ik::*;
use kinematics::{Base, Model, ReferenceFrame, G1_MOTOR_JOINT_NAMES};
use nalgebra::{DMatrix, DVector, Isometry3, Translation3, UnitQuaternion};
use std::sync::Arc;
use std::time::Instant;
fn t<F: FnMut()>(name: &str, n: usize, mut f: F) {
    let s = Instant::now();
    for _ in 0..n {
        f()
    }
    println!(
        "{name}: {:.2} us",
        s.elapsed().as_secs_f64() / n as f64 * 1e6
    );
}
fn main() {
    let model = Arc::new(
        Model::from_urdf_file("urdf/g1_29dof.urdf")
            .unwrap()
            .with_joint_order(&G1_MOTOR_JOINT_NAMES)
            .unwrap(),
    );
    let q = g1::stand_posture(&model).unwrap();
    let mut cfg = Configuration::new(
        model.clone(),
        Base::Floating,
        Isometry3::translation(0.0, 0.0, 0.79),
        q,
    )
    .unwrap();
    let hand = model.link("left_hand_track").unwrap();
    let goal = FrameTask::new(
        hand,
        Isometry3::from_parts(Translation3::new(0.3, 0.3, 1.0), UnitQuaternion::identity()),
        1.0,
        1.0,
    )
    .with_lm_damping(0.1);
    let n = 20000;
    t("update", n, || cfg.update().unwrap());
    t("frame_jacobian alloc", n, || {
        let _ = cfg
            .frame_jacobian(hand, ReferenceFrame::WorldAligned)
            .unwrap();
    });
    t("task.jacobian", n, || {
        let _ = goal.jacobian(&cfg).unwrap();
    });
    t("task.error", n, || {
        let _ = goal.error(&cfg).unwrap();
    });
    let mut hh = DMatrix::zeros(35, 35);
    let mut cc = DVector::zeros(35);
    t("add_to_objective", n, || {
        goal.add_to_objective(&cfg, &mut hh, &mut cc).unwrap();
    });
    let a = DMatrix::<f64>::from_fn(6, 35, |i, j| ((i * 7 + j * 3) % 11) as f64 * 0.1);
    t("tr_mul 35x6x35", n, || {
        let _ = a.tr_mul(&a);
    });
    let hm = a.tr_mul(&a) + DMatrix::identity(35, 35);
    t("cholesky 35", n, || {
        let _ = hm.clone().cholesky();
    });
    let k = DMatrix::<f64>::from_fn(40, 40, |i, j| ((i * 5 + j * 3) % 7) as f64 * 0.1)
        + DMatrix::identity(40, 40) * 10.0;
    let r = DVector::<f64>::from_element(40, 1.0);
    t("lu 40", n, || {
        let _ = k.clone().lu().solve(&r);
    });
}
