//! The hot path (forward kinematics, Jacobians, CoM) must not allocate: counted with a wrapping allocator.
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use kinematics::{Base, Data, Model, ReferenceFrame, G1_MOTOR_JOINT_NAMES};
use nalgebra::{DMatrix, Isometry3, Vector3};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn forward_and_jacobians_do_not_allocate() {
    let urdf = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");
    let model = Model::from_urdf_file(urdf)
        .unwrap()
        .with_joint_order(&G1_MOTOR_JOINT_NAMES)
        .unwrap();
    let mut data = Data::new(&model);
    let q = vec![0.1; model.dof_count()];
    let hand = model.link("left_hand_track").unwrap();
    let mut frame = DMatrix::zeros(6, 6 + model.dof_count());
    let mut point = DMatrix::zeros(3, 6 + model.dof_count());
    let mut com = DMatrix::zeros(3, 6 + model.dof_count());
    let base = Isometry3::translation(0.0, 0.0, 0.8);
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for _ in 0..100 {
        data.forward(&model, &base, &q).unwrap();
        data.frame_jacobian(
            &model,
            hand,
            ReferenceFrame::Local,
            Base::Floating,
            &mut frame,
        )
        .unwrap();
        data.point_jacobian(
            &model,
            hand,
            &Vector3::new(0.3, 0.1, 0.9),
            Base::Floating,
            &mut point,
        )
        .unwrap();
        data.com_jacobian(&model, Base::Floating, &mut com).unwrap();
    }
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst) - before, 0);
}
