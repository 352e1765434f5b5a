//! Jacobians against central finite differences, on the G1 description of this repository.
use kinematics::{
    integrate_base, Base, Data, KinematicsError, Model, ReferenceFrame, G1_MOTOR_JOINT_NAMES,
};
use nalgebra::{DMatrix, Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

const STEP: f64 = 1e-6;
const TOLERANCE: f64 = 1e-6;
const URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");

fn g1() -> Model {
    Model::from_urdf_file(URDF)
        .unwrap()
        .with_joint_order(&G1_MOTOR_JOINT_NAMES)
        .unwrap()
}

fn random_state(model: &Model, rng: &mut impl Rng) -> (Isometry3<f64>, Vec<f64>) {
    let q = (0..model.dof_count())
        .map(|d| {
            let l = model.dof_joint(d).limits.unwrap();
            rng.gen_range(l.lower..=l.upper)
        })
        .collect();
    let base = Isometry3::from_parts(
        Translation3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(0.5..1.0),
        ),
        UnitQuaternion::from_euler_angles(
            rng.gen_range(-3.0..3.0),
            rng.gen_range(-1.5..1.5),
            rng.gen_range(-3.0..3.0),
        ),
    );
    (base, q)
}

/// Applies velocity column `k` (base first when floating) for `dt` seconds.
fn perturbed(
    base: &Isometry3<f64>,
    q: &[f64],
    floating: Base,
    k: usize,
    dt: f64,
) -> (Isometry3<f64>, Vec<f64>) {
    let mut q = q.to_vec();
    let mut new_base = *base;
    if floating == Base::Floating && k < 6 {
        let mut v = [0.0; 6];
        v[k] = 1.0;
        new_base = integrate_base(base, &v, dt);
    } else {
        q[k - floating.dof_count()] += dt;
    }
    (new_base, q)
}

fn finite_difference_frame(
    model: &Model,
    base: &Isometry3<f64>,
    q: &[f64],
    link: usize,
    floating: Base,
    reference: ReferenceFrame,
) -> DMatrix<f64> {
    let nv = model.dof_count() + floating.dof_count();
    let mut data = Data::new(model);
    data.forward(model, base, q).unwrap();
    let nominal = *data.link_pose(link);
    let mut out = DMatrix::zeros(6, nv);
    for k in 0..nv {
        let (b_plus, q_plus) = perturbed(base, q, floating, k, STEP);
        let (b_minus, q_minus) = perturbed(base, q, floating, k, -STEP);
        data.forward(model, &b_plus, &q_plus).unwrap();
        let plus = *data.link_pose(link);
        data.forward(model, &b_minus, &q_minus).unwrap();
        let minus = *data.link_pose(link);
        let linear = (plus.translation.vector - minus.translation.vector) / (2.0 * STEP);
        let angular = (plus.rotation * minus.rotation.inverse()).scaled_axis() / (2.0 * STEP);
        let (linear, angular) = match reference {
            ReferenceFrame::WorldAligned => (linear, angular),
            ReferenceFrame::Local => (
                nominal.rotation.inverse() * linear,
                nominal.rotation.inverse() * angular,
            ),
        };
        out.fixed_view_mut::<3, 1>(0, k).copy_from(&linear);
        out.fixed_view_mut::<3, 1>(3, k).copy_from(&angular);
    }
    out
}

#[test]
fn frame_jacobians_match_finite_differences() {
    let model = g1();
    let mut rng = rand::rngs::StdRng::seed_from_u64(1);
    let frames = [
        "left_hand_track",
        "right_hand_track",
        "head_track",
        "left_ankle_roll_link",
        "pelvis",
        "reach_camera_color_optical_frame",
    ];
    for _ in 0..5 {
        let (base, q) = random_state(&model, &mut rng);
        let mut data = Data::new(&model);
        data.forward(&model, &base, &q).unwrap();
        for name in frames {
            let link = model.link(name).unwrap();
            for floating in [Base::Fixed, Base::Floating] {
                for reference in [ReferenceFrame::WorldAligned, ReferenceFrame::Local] {
                    let mut analytic = DMatrix::zeros(6, model.dof_count() + floating.dof_count());
                    data.frame_jacobian(&model, link, reference, floating, &mut analytic)
                        .unwrap();
                    let numeric =
                        finite_difference_frame(&model, &base, &q, link, floating, reference);
                    let error = (&analytic - &numeric).abs().max();
                    assert!(
                        error < TOLERANCE,
                        "{name} {floating:?} {reference:?}: max error {error}"
                    );
                }
            }
        }
    }
}

#[test]
fn com_and_point_jacobians_match_finite_differences() {
    let model = g1();
    let mut rng = rand::rngs::StdRng::seed_from_u64(2);
    let hand = model.link("left_wrist_yaw_link").unwrap();
    let local_point = Vector3::new(0.15, 0.02, -0.01);
    for _ in 0..5 {
        let (base, q) = random_state(&model, &mut rng);
        for floating in [Base::Fixed, Base::Floating] {
            let nv = model.dof_count() + floating.dof_count();
            let mut data = Data::new(&model);
            data.forward(&model, &base, &q).unwrap();
            let mut com_jacobian = DMatrix::zeros(3, nv);
            data.com_jacobian(&model, floating, &mut com_jacobian)
                .unwrap();
            let point_world = data.link_pose(hand) * nalgebra::Point3::from(local_point);
            let mut point_jacobian = DMatrix::zeros(3, nv);
            data.point_jacobian(
                &model,
                hand,
                &point_world.coords,
                floating,
                &mut point_jacobian,
            )
            .unwrap();
            for k in 0..nv {
                let (bp, qp) = perturbed(&base, &q, floating, k, STEP);
                let (bm, qm) = perturbed(&base, &q, floating, k, -STEP);
                data.forward(&model, &bp, &qp).unwrap();
                let (com_plus, point_plus) = (
                    data.com(),
                    data.link_pose(hand) * nalgebra::Point3::from(local_point),
                );
                data.forward(&model, &bm, &qm).unwrap();
                let (com_minus, point_minus) = (
                    data.com(),
                    data.link_pose(hand) * nalgebra::Point3::from(local_point),
                );
                let com_numeric = (com_plus - com_minus) / (2.0 * STEP);
                let point_numeric = (point_plus - point_minus) / (2.0 * STEP);
                let com_error = (com_jacobian.fixed_view::<3, 1>(0, k) - com_numeric)
                    .abs()
                    .max();
                let point_error = (point_jacobian.fixed_view::<3, 1>(0, k) - point_numeric)
                    .abs()
                    .max();
                assert!(
                    com_error < TOLERANCE,
                    "CoM column {k} {floating:?}: {com_error}"
                );
                assert!(
                    point_error < TOLERANCE,
                    "point column {k} {floating:?}: {point_error}"
                );
            }
        }
    }
}

#[test]
fn g1_model_has_the_motor_order_the_tracking_sites_and_the_unitree_mass() {
    let model = g1();
    assert_eq!(model.dof_count(), 29);
    let names: Vec<&str> = model.dof_names().collect();
    assert_eq!(names, G1_MOTOR_JOINT_NAMES);
    // The URDF's own joint order is the motor order as well.
    let unordered = Model::from_urdf_file(URDF).unwrap();
    assert_eq!(
        unordered.dof_names().collect::<Vec<_>>(),
        G1_MOTOR_JOINT_NAMES
    );
    let mut data = Data::new(&model);
    let base = Isometry3::translation(0.0, 0.0, 0.793);
    data.forward(&model, &base, &[0.0; 29]).unwrap();
    // Fact sheet §1.4: verified site positions at zero joints with the pelvis at (0, 0, 0.793).
    let head = data
        .link_pose(model.link("head_track").unwrap())
        .translation
        .vector;
    assert!(
        (head - Vector3::new(0.0, 0.0, 1.237)).norm() < 1e-3,
        "{head}"
    );
    let left = data
        .link_pose(model.link("left_hand_track").unwrap())
        .translation
        .vector;
    assert!(
        (left - Vector3::new(0.319, 0.1532, 0.8882)).norm() < 1e-3,
        "{left}"
    );
    let right = data
        .link_pose(model.link("right_hand_track").unwrap())
        .translation
        .vector;
    assert!(
        (right - Vector3::new(0.319, -0.1532, 0.8882)).norm() < 1e-3,
        "{right}"
    );
    let d435 = data
        .link_pose(model.link("reach_camera_link").unwrap())
        .translation
        .vector;
    assert!(
        (d435 - Vector3::new(0.05366, 0.01753, 1.26687)).norm() < 1e-4,
        "{d435}"
    );
    // Optical frame: z forward (+x of the head), x right (-y), y down (-z).
    let optical = data
        .link_pose(model.link("nav_camera_optical_frame").unwrap())
        .rotation;
    assert!((optical * Vector3::z() - Vector3::x()).norm() < 1e-9);
    assert!((optical * Vector3::x() + Vector3::y()).norm() < 1e-9);
    assert!((optical * Vector3::y() + Vector3::z()).norm() < 1e-9);
}

#[test]
fn bad_input_gives_errors_not_panics() {
    let model = g1();
    let mut data = Data::new(&model);
    assert!(matches!(
        data.forward(&model, &Isometry3::identity(), &[0.0; 3]),
        Err(KinematicsError::ConfigurationLength {
            expected: 29,
            got: 3
        })
    ));
    let mut wrong = DMatrix::zeros(6, 29);
    assert!(matches!(
        data.frame_jacobian(&model, 0, ReferenceFrame::Local, Base::Floating, &mut wrong),
        Err(KinematicsError::JacobianShape { .. })
    ));
    assert!(matches!(
        model.link("no_such_frame"),
        Err(KinematicsError::UnknownFrame(_))
    ));
    assert!(Model::from_urdf_file(URDF)
        .unwrap()
        .with_joint_order(&["left_knee_joint"])
        .is_err());
    let two_roots = r#"<robot name="r"><link name="a"/><link name="b"/></robot>"#;
    assert!(matches!(
        Model::from_urdf_str(two_roots),
        Err(KinematicsError::Urdf(_))
    ));
    assert!(Model::from_urdf_str("<robot").is_err());
}

#[test]
fn prismatic_and_continuous_joints_move_as_urdf_says() {
    let urdf = r#"<robot name="r">
      <link name="base"/><link name="slider"/><link name="wheel"/>
      <joint name="slide" type="prismatic"><parent link="base"/><child link="slider"/>
        <origin xyz="1 0 0" rpy="0 0 1.5707963267948966"/><axis xyz="1 0 0"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="spin" type="continuous"><parent link="slider"/><child link="wheel"/>
        <origin xyz="0 0 0.5"/><axis xyz="0 0 1"/></joint>
    </robot>"#;
    let model = Model::from_urdf_str(urdf).unwrap();
    let mut data = Data::new(&model);
    data.forward(&model, &Isometry3::identity(), &[0.25, 10.0])
        .unwrap();
    let slider = data.link_pose(model.link("slider").unwrap());
    // The joint frame is rotated 90° about z, so sliding along its x moves along world y.
    assert!((slider.translation.vector - Vector3::new(1.0, 0.25, 0.0)).norm() < 1e-12);
    let wheel = data.link_pose(model.link("wheel").unwrap());
    assert!(
        (wheel
            .rotation
            .angle_to(&(slider.rotation * UnitQuaternion::from_euler_angles(0.0, 0.0, 10.0))))
        .abs()
            < 1e-12
    );
    assert!(model.joints()[model.joint_index("spin").unwrap()]
        .limits
        .is_none());
}
