//! The reaching logic with the real URDF, FK and IK: synthetic camera_info and depth images
//! with known goals, rejected goals, unreachable goals, re-planning.

use std::sync::Arc;

use ik::Configuration;
use kinematics::{Base, G1_MOTOR_JOINT_NAMES};
use msgs::geometry_msgs::msg::{Point, PointStamped, Pose, PoseStamped};
use msgs::sensor_msgs::msg::{CameraInfo, Image, JointState};
use msgs::std_msgs::msg::Header;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use node_runtime::DropReason;
use reaching::{float_depth_image, load_model, GoalOutcome, Hand, HandChoice, Params, Reacher};
use vision_geometry::camera::PinholeCamera;

const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const K: [f64; 9] = [385.0, 0.0, 319.5, 0.0, 385.0, 239.5, 0.0, 0.0, 1.0];
const CAMERA_FRAME: &str = "reach_camera_color_optical_frame";
/// What "the hand target reaches the goal" means in the issue.
const GOAL_TOLERANCE_M: f64 = 0.01;

struct Scene {
    reacher: Reacher,
    /// The robot as the reacher sees it (stand posture, pelvis at the origin, turned).
    robot: Configuration,
    camera: PinholeCamera,
}

fn pelvis_pose() -> Isometry3<f64> {
    // Not at the origin and turned, so a frame mix-up cannot pass.
    Isometry3::from_parts(
        Translation3::new(1.5, -0.7, 0.79),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.6),
    )
}

fn scene_with(params: Params) -> Scene {
    let model = Arc::new(load_model("").unwrap());
    let q = ik::g1::stand_posture(&model).unwrap();
    let robot =
        Configuration::new(model.clone(), Base::Floating, pelvis_pose(), q.clone()).unwrap();
    let mut reacher = Reacher::new(params, model.clone()).unwrap();
    reacher
        .on_camera_info(&CameraInfo {
            width: WIDTH,
            height: HEIGHT,
            k: K,
            ..Default::default()
        })
        .unwrap();
    let motor = ik::g1::stand_posture_motor_order();
    reacher
        .on_joint_state(
            &JointState {
                name: G1_MOTOR_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
                position: motor.to_vec(),
                ..Default::default()
            },
            0.0,
        )
        .unwrap();
    let head = robot.frame_pose(model.link("head_link").unwrap());
    reacher
        .on_head_pose(
            &PoseStamped {
                header: Header {
                    frame_id: "world".into(),
                    ..Default::default()
                },
                pose: Pose::from_isometry(head),
            },
            0.0,
        )
        .unwrap();
    Scene {
        reacher,
        robot,
        camera: PinholeCamera::from_k(&K, WIDTH, HEIGHT).unwrap(),
    }
}

/// The defaults with the hand aimed at the goal point itself: these tests check the reach's
/// geometry; `touch_offset_z_m` has its own test.
fn aimed_at_the_point() -> Params {
    Params {
        touch_offset_z_m: 0.0,
        ..Params::default()
    }
}

fn scene() -> Scene {
    // Time in these tests runs ahead of the state messages; staleness has its own test.
    scene_with(Params {
        state_timeout_s: 100.0,
        depth_timeout_s: 1000.0,
        ..aimed_at_the_point()
    })
}

impl Scene {
    fn frame(&self, name: &str) -> Isometry3<f64> {
        *self.robot.frame_pose(self.robot.frame(name).unwrap())
    }

    /// The integer pixel and depth of a world point in the reach camera.
    fn pixel_of(&self, world: &Point3<f64>) -> (f64, f64, f64) {
        let p = self.frame(CAMERA_FRAME).inverse() * world;
        let (u, v) = self.camera.project(&p).expect("in front of the camera");
        assert!(self.camera.contains(u, v), "({u}, {v}) outside the image");
        (u.round(), v.round(), p.z)
    }

    /// Where the pixel at depth `z` is in world.
    fn deprojected(&self, u: f64, v: f64, z: f64) -> Point3<f64> {
        self.frame(CAMERA_FRAME) * self.camera.deproject(u, v, z)
    }
}

fn pixel_goal(u: f64, v: f64) -> PointStamped {
    PointStamped {
        header: Header {
            frame_id: CAMERA_FRAME.into(),
            ..Default::default()
        },
        point: Point { x: u, y: v, z: 0.0 },
    }
}

fn point_goal(frame: &str, p: &Point3<f64>) -> PointStamped {
    PointStamped {
        header: Header {
            frame_id: frame.into(),
            ..Default::default()
        },
        point: Point {
            x: p.x,
            y: p.y,
            z: p.z,
        },
    }
}

fn distance(pose: &Isometry3<f64>, p: &Point3<f64>) -> f64 {
    (pose.translation.vector - p.coords).norm()
}

/// A point in the pelvis frame, in world.
fn in_world(x: f64, y: f64, z: f64) -> Point3<f64> {
    pelvis_pose() * Point3::new(x, y, z)
}

/// A point in front of the left shoulder, in the reach camera's view, within reach.
fn left_goal(_scene: &Scene) -> Point3<f64> {
    in_world(0.35, 0.15, 0.2)
}

#[test]
fn a_pixel_with_depth_gives_hand_targets_on_the_goal_approached_smoothly() {
    let mut s = scene();
    let (u, v, z) = s.pixel_of(&left_goal(&s));
    let z = f64::from(z as f32); // what a 32FC1 image holds
                                 // A flat surface at the goal's depth, with holes and outliers the median must ignore.
    let depth = float_depth_image(WIDTH, HEIGHT, |x, y| match (x + y) % 7 {
        0 => 0.0,
        3 => f32::NAN,
        5 => 9.0,
        _ => z as f32,
    });
    s.reacher.on_depth_image(depth, 0.0).unwrap();
    let expected = s.deprojected(u, v, z);

    let t0 = 100.0;
    s.reacher.on_joint_state(&stand_joint_state(), t0).unwrap();
    refresh_head(&mut s, t0);
    let outcome = s.reacher.on_goal(&pixel_goal(u, v), t0).unwrap();
    let GoalOutcome::Planned {
        hand,
        goal_world,
        residual_m,
        ..
    } = outcome
    else {
        panic!("not planned: {outcome:?}");
    };
    assert_eq!(hand, Hand::Left);
    assert!(
        (goal_world - expected).norm() < 1e-9,
        "{goal_world} vs {expected}"
    );
    assert!(residual_m <= GOAL_TOLERANCE_M);

    // The approach starts at the measured poses ...
    let start = s.reacher.targets(t0).unwrap();
    let measured = [
        s.frame("head_track"),
        s.frame("left_hand_track"),
        s.frame("right_hand_track"),
    ];
    for (a, b) in start.iter().zip(&measured) {
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
        assert!(a.rotation.angle_to(&b.rotation) < 1e-9);
    }
    // ... moves towards the solution without jumps ...
    let approach_s = s.reacher.approach_duration_s().unwrap();
    let end = s.reacher.targets(t0 + approach_s).unwrap();
    let steps = 60;
    let largest_step_m = (1..=steps)
        .map(|i| {
            let t = t0 + approach_s * f64::from(i) / f64::from(steps);
            let now = s.reacher.targets(t).unwrap();
            let before = s
                .reacher
                .targets(t - approach_s / f64::from(steps))
                .unwrap();
            (now[1].translation.vector - before[1].translation.vector).norm()
        })
        .fold(0.0, f64::max);
    let total_m = distance(&start[1], &expected);
    assert!(total_m > 0.1, "the goal is {total_m} m from the hand");
    // Min-jerk through waypoints (up, over, down): the largest of 60 steps is 1.875/60 of the
    // path (at most twice the straight distance), never the whole way.
    assert!(
        largest_step_m < 0.1 * total_m,
        "step {largest_step_m} of {total_m}"
    );
    // ... and ends with the hand target on the goal, held afterwards.
    assert!(
        distance(&end[1], &expected) <= GOAL_TOLERANCE_M,
        "{}",
        distance(&end[1], &expected)
    );
    let later = s.reacher.targets(t0 + 10.0 * approach_s).unwrap();
    assert_eq!(later, end);
    // The other hand and the head stay near where they were (feet and pelvis are held).
    let other_m = distance(&end[2], &measured[2].translation.vector.into());
    let head_m = distance(&end[0], &measured[0].translation.vector.into());
    eprintln!("other hand moved {other_m:.3} m, head {head_m:.3} m");
    assert!(other_m < 0.1);
    assert!(head_m < 0.1);

    let message = s
        .reacher
        .targets_message(t0 + approach_s, Default::default())
        .unwrap();
    assert_eq!(message.header.frame_id, "world");
    assert_eq!(
        message.source,
        msgs::head_msgs::msg::HandEyeTargets::SOURCE_REACHING
    );
    let left = message.left_hand.to_isometry().unwrap();
    assert!(distance(&left, &expected) <= GOAL_TOLERANCE_M);
}

fn stand_joint_state() -> JointState {
    JointState {
        name: G1_MOTOR_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        position: ik::g1::stand_posture_motor_order().to_vec(),
        ..Default::default()
    }
}

fn refresh_head(s: &mut Scene, now_s: f64) {
    let head = s.frame("head_link");
    s.reacher
        .on_head_pose(
            &PoseStamped {
                header: Header {
                    frame_id: "world".into(),
                    ..Default::default()
                },
                pose: Pose::from_isometry(&head),
            },
            now_s,
        )
        .unwrap();
}

#[test]
fn millimetre_depth_and_a_right_side_goal_pick_the_right_hand() {
    let mut s = scene();
    let goal = in_world(0.32, -0.17, 0.25);
    let (u, v, z) = s.pixel_of(&goal);
    let mm = (z * 1000.0).round() as u16;
    let data = (0..WIDTH * HEIGHT).flat_map(|_| mm.to_le_bytes()).collect();
    s.reacher
        .on_depth_image(
            Image {
                width: WIDTH,
                height: HEIGHT,
                encoding: "16UC1".into(),
                step: WIDTH * 2,
                data,
                ..Default::default()
            },
            0.0,
        )
        .unwrap();
    let expected = s.deprojected(u, v, f64::from(mm) / 1000.0);
    let outcome = s.reacher.on_goal(&pixel_goal(u, v), 0.0).unwrap();
    assert!(
        matches!(
            outcome,
            GoalOutcome::Planned {
                hand: Hand::Right,
                ..
            }
        ),
        "{outcome:?}"
    );
    let end = s.reacher.targets(10.0).unwrap();
    assert!(distance(&end[2], &expected) <= GOAL_TOLERANCE_M);
}

#[test]
fn a_fixed_hand_parameter_overrides_the_closest_hand() {
    let mut s = scene_with(Params {
        hand: HandChoice::Right,
        ..aimed_at_the_point()
    });
    let goal = left_goal(&s);
    let outcome = s.reacher.on_goal(&point_goal("world", &goal), 0.0).unwrap();
    match outcome {
        GoalOutcome::Planned { hand, .. } | GoalOutcome::Unreachable { hand, .. } => {
            assert_eq!(hand, Hand::Right)
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn three_d_goals_in_world_and_robot_frames() {
    let mut s = scene();
    let goal = left_goal(&s);
    let outcome = s.reacher.on_goal(&point_goal("world", &goal), 0.0).unwrap();
    assert!(
        matches!(
            outcome,
            GoalOutcome::Planned {
                hand: Hand::Left,
                ..
            }
        ),
        "{outcome:?}"
    );
    let end = s.reacher.targets(10.0).unwrap();
    assert!(distance(&end[1], &goal) <= GOAL_TOLERANCE_M);

    // The same point given in the pelvis frame: the same goal, so the plan is kept.
    let in_pelvis = pelvis_pose().inverse() * goal;
    let outcome = s
        .reacher
        .on_goal(&point_goal("pelvis", &in_pelvis), 0.0)
        .unwrap();
    let GoalOutcome::Kept { goal_world } = outcome else {
        panic!("{outcome:?}")
    };
    assert!((goal_world - goal).norm() < 1e-9);

    let unknown = s
        .reacher
        .on_goal(&point_goal("map", &goal), 0.0)
        .unwrap_err();
    assert_eq!(unknown.reason, DropReason::BadFrame);
}

#[test]
fn a_moved_goal_is_replanned_from_the_current_targets_without_a_jump() {
    let mut s = scene();
    let first = left_goal(&s);
    s.reacher
        .on_goal(&point_goal("world", &first), 0.0)
        .unwrap();
    let approach_s = s.reacher.params().approach_s;
    // Within replan_distance_m: kept.
    let nudged = first + Vector3::new(0.0, 0.0, 0.01);
    assert!(matches!(
        s.reacher
            .on_goal(&point_goal("world", &nudged), 0.1)
            .unwrap(),
        GoalOutcome::Kept { .. }
    ));
    // Half-way, the goal moves 8 cm: a new plan that starts where the targets are now.
    let t = 0.5 * approach_s;
    let before = s.reacher.targets(t).unwrap();
    let moved = first + pelvis_pose().rotation * Vector3::new(0.0, 0.08, 0.0);
    let outcome = s.reacher.on_goal(&point_goal("world", &moved), t).unwrap();
    assert!(
        matches!(outcome, GoalOutcome::Planned { .. }),
        "{outcome:?}"
    );
    let after = s.reacher.targets(t).unwrap();
    for (a, b) in before.iter().zip(&after) {
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
    }
    let end = s.reacher.targets(t + approach_s).unwrap();
    assert!(distance(&end[1], &moved) <= GOAL_TOLERANCE_M);
}

#[test]
fn unusable_goals_are_rejected_and_give_no_target() {
    let mut s = scene();
    let (u, v, z) = s.pixel_of(&left_goal(&s));
    // Invalid depth around the goal pixel (a hole larger than the median window), valid elsewhere.
    let hole = |x: u32, y: u32| (f64::from(x) - u).abs() <= 4.0 && (f64::from(y) - v).abs() <= 4.0;
    s.reacher
        .on_depth_image(
            float_depth_image(WIDTH, HEIGHT, |x, y| {
                if hole(x, y) {
                    if (x + y) % 2 == 0 {
                        0.0
                    } else {
                        f32::NAN
                    }
                } else {
                    z as f32
                }
            }),
            0.0,
        )
        .unwrap();
    let no_depth = s.reacher.on_goal(&pixel_goal(u, v), 0.0).unwrap_err();
    assert_eq!(no_depth.reason, DropReason::Other);
    assert!(no_depth.detail.contains("no valid depth"), "{no_depth}");

    // Depth beyond depth_max_m is as invalid as none.
    let far = s.reacher.params().depth_max_m as f32 + 1.0;
    s.reacher
        .on_depth_image(float_depth_image(WIDTH, HEIGHT, |_, _| far), 0.0)
        .unwrap();
    assert!(s
        .reacher
        .on_goal(&pixel_goal(u, v), 0.0)
        .unwrap_err()
        .detail
        .contains("no valid depth"));

    let nan = s
        .reacher
        .on_goal(&pixel_goal(f64::NAN, v), 0.0)
        .unwrap_err();
    assert_eq!(nan.reason, DropReason::NonFinite);
    let nan3d = s
        .reacher
        .on_goal(&point_goal("world", &Point3::new(0.5, f64::NAN, 1.0)), 0.0)
        .unwrap_err();
    assert_eq!(nan3d.reason, DropReason::NonFinite);

    let outside = s
        .reacher
        .on_goal(&pixel_goal(f64::from(WIDTH) + 3.0, v), 0.0)
        .unwrap_err();
    assert_eq!(outside.reason, DropReason::OutsideImage);

    let behind = s.frame(CAMERA_FRAME) * Point3::new(0.0, 0.1, -0.4);
    let behind = s
        .reacher
        .on_goal(&point_goal("world", &behind), 0.0)
        .unwrap_err();
    assert!(behind.detail.contains("behind the camera"), "{behind}");

    assert_eq!(s.reacher.targets(0.0), None);
    assert_eq!(s.reacher.counters().planned, 0);
}

#[test]
fn a_rejected_goal_leaves_the_approach_running() {
    let mut s = scene();
    let goal = left_goal(&s);
    s.reacher.on_goal(&point_goal("world", &goal), 0.0).unwrap();
    let before = s.reacher.targets(1.0);
    assert!(s.reacher.on_goal(&pixel_goal(f64::NAN, 1.0), 0.5).is_err());
    assert_eq!(s.reacher.targets(1.0), before);
}

#[test]
fn a_goal_three_metres_away_is_unreachable_and_not_approached() {
    let mut s = scene();
    let pelvis = pelvis_pose();
    let far =
        Point3::from(pelvis.translation.vector + pelvis.rotation * Vector3::new(3.0, 0.2, 0.2));
    let outcome = s.reacher.on_goal(&point_goal("world", &far), 0.0).unwrap();
    let GoalOutcome::Unreachable {
        residual_m,
        goal_world,
        ..
    } = outcome
    else {
        panic!("{outcome:?}")
    };
    assert!((goal_world - far).norm() < 1e-9);
    // The best compromise still misses by metres (how far the body may lean is set by the costs).
    assert!(
        residual_m > 1.0 && residual_m < 3.0,
        "residual {residual_m}"
    );
    assert_eq!(s.reacher.targets(0.0), None);

    // An unreachable goal also ends an approach in progress: nothing new is published.
    s.reacher
        .on_goal(&point_goal("world", &left_goal(&s)), 1.0)
        .unwrap();
    assert!(s.reacher.targets(1.5).is_some());
    assert!(matches!(
        s.reacher.on_goal(&point_goal("world", &far), 2.0).unwrap(),
        GoalOutcome::Unreachable { .. }
    ));
    assert_eq!(s.reacher.targets(2.0), None);
    assert_eq!(s.reacher.counters().unreachable, 2);
}

#[test]
fn goals_need_a_recent_complete_robot_state() {
    let mut s = scene();
    let goal = point_goal("world", &left_goal(&s));
    let timeout_s = s.reacher.params().state_timeout_s;
    let stale = s.reacher.on_goal(&goal, timeout_s + 0.1).unwrap_err();
    assert_eq!(stale.reason, DropReason::StaleStamp);

    let model = Arc::new(load_model("").unwrap());
    let mut fresh = Reacher::new(aimed_at_the_point(), model).unwrap();
    assert!(fresh
        .on_goal(&goal, 0.0)
        .unwrap_err()
        .detail
        .contains("no joint_states"));
    let partial = JointState {
        name: vec!["left_elbow_joint".into()],
        position: vec![0.3],
        ..Default::default()
    };
    fresh.on_joint_state(&partial, 0.0).unwrap();
    fresh
        .on_head_pose(
            &PoseStamped {
                header: Header {
                    frame_id: "world".into(),
                    ..Default::default()
                },
                pose: Pose::from_isometry(&Isometry3::identity()),
            },
            0.0,
        )
        .unwrap();
    assert!(fresh
        .on_goal(&goal, 0.0)
        .unwrap_err()
        .detail
        .contains("never appeared"));
    let bad = JointState {
        name: vec!["left_elbow_joint".into()],
        position: vec![],
        ..Default::default()
    };
    assert_eq!(
        fresh.on_joint_state(&bad, 0.0).unwrap_err().reason,
        DropReason::WrongLength
    );
}

#[test]
fn parameter_rules() {
    assert!(Params::default().validate().is_ok());
    let even = Params {
        depth_window_px: 4,
        ..aimed_at_the_point()
    };
    assert_eq!(even.validate().unwrap_err().name, "depth_window_px");
    let inverted = Params {
        depth_min_m: 5.0,
        depth_max_m: 1.0,
        ..aimed_at_the_point()
    };
    assert_eq!(inverted.validate().unwrap_err().name, "depth_min_m");
}

#[test]
fn a_pixel_goal_needs_a_recent_depth_image() {
    let mut s = scene_with(Params {
        state_timeout_s: 100.0,
        depth_timeout_s: 1.0,
        ..aimed_at_the_point()
    });
    let (u, v, z) = s.pixel_of(&left_goal(&s));
    s.reacher
        .on_depth_image(float_depth_image(WIDTH, HEIGHT, |_, _| z as f32), 0.0)
        .unwrap();
    let stale = s.reacher.on_goal(&pixel_goal(u, v), 2.0).unwrap_err();
    assert_eq!(stale.reason, DropReason::StaleStamp);
    assert!(stale.detail.contains("depth image"), "{stale}");
    assert!(s.reacher.targets(2.0).is_none());
    assert!(matches!(
        s.reacher.on_goal(&pixel_goal(u, v), 0.5).unwrap(),
        GoalOutcome::Planned { .. }
    ));
}

#[test]
fn a_replanned_goal_keeps_its_hand_near_the_midline() {
    let mut s = scene();
    // Slightly left of the midline: the left hand; then slightly right: still the left hand.
    let left = in_world(0.35, 0.03, 0.2);
    let right = in_world(0.35, -0.03, 0.2);
    let first = s.reacher.on_goal(&point_goal("world", &left), 0.0).unwrap();
    assert!(
        matches!(
            first,
            GoalOutcome::Planned {
                hand: Hand::Left,
                ..
            }
        ),
        "{first:?}"
    );
    let second = s
        .reacher
        .on_goal(&point_goal("world", &right), 0.1)
        .unwrap();
    assert!(
        matches!(
            second,
            GoalOutcome::Planned {
                hand: Hand::Left,
                ..
            }
        ),
        "{second:?}"
    );
    // Far on the right: the right hand takes over.
    let far_right = in_world(0.3, -0.3, 0.2);
    let third = s
        .reacher
        .on_goal(&point_goal("world", &far_right), 0.2)
        .unwrap();
    assert!(
        matches!(
            third,
            GoalOutcome::Planned {
                hand: Hand::Right,
                ..
            }
        ),
        "{third:?}"
    );
}

/// A box-shaped counter in the pelvis frame: front face at `face_x`, top at `top_z`.
struct Counter {
    face_x: f64,
    back_x: f64,
    half_width: f64,
    top_z: f64,
}

impl Counter {
    /// Distance along a ray (pelvis frame) to the box's front face or top, if hit.
    fn hit(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> Option<f64> {
        let mut best: Option<f64> = None;
        let mut consider = |t: f64, p: Point3<f64>, on_face: bool| {
            let inside = if on_face {
                p.y.abs() <= self.half_width && p.z <= self.top_z
            } else {
                p.x >= self.face_x && p.x <= self.back_x && p.y.abs() <= self.half_width
            };
            if t > 0.0 && inside && best.is_none_or(|b| t < b) {
                best = Some(t);
            }
        };
        if direction.x.abs() > 1e-12 {
            let t = (self.face_x - origin.x) / direction.x;
            consider(t, origin + direction * t, true);
        }
        if direction.z.abs() > 1e-12 {
            let t = (self.top_z - origin.z) / direction.z;
            consider(t, origin + direction * t, false);
        }
        best
    }
}

#[test]
fn a_goal_on_a_counter_is_reached_over_its_top_with_the_other_hand_tucked_behind() {
    let mut s = scene();
    let to_pelvis = pelvis_pose().inverse();
    let carried = to_pelvis * Point3::from(s.frame("left_hand_track").translation.vector);
    eprintln!(
        "carried hand {carried}, head_link {} in pelvis",
        to_pelvis * Point3::from(s.frame("head_link").translation.vector)
    );
    // The counter's front face just ahead of the carried hand, its top above it (the hand
    // would go through the face on a straight line), the goal on the top near the front.
    let counter = Counter {
        face_x: carried.x + 0.04,
        back_x: carried.x + 0.6,
        half_width: 0.8,
        top_z: carried.z + 0.12,
    };
    let goal_on_top = Point3::new(counter.face_x + 0.12, carried.y + 0.02, counter.top_z);
    // A 160x120 depth image registered to the 640x480 color image (the same field of view).
    let (dw, dh) = (160u32, 120u32);
    let camera_world = s.frame(CAMERA_FRAME);
    let camera_in_pelvis = to_pelvis * camera_world;
    let depth = float_depth_image(dw, dh, |x, y| {
        let u = (f64::from(x) + 0.5) * f64::from(WIDTH) / f64::from(dw) - 0.5;
        let v = (f64::from(y) + 0.5) * f64::from(HEIGHT) / f64::from(dh) - 0.5;
        let ray_camera = s.camera.deproject(u, v, 1.0).coords; // z = 1 in the optical frame
        let origin = Point3::from(camera_in_pelvis.translation.vector);
        let direction = camera_in_pelvis.rotation * ray_camera;
        // t along a ray with optical z = 1 is the depth itself.
        counter.hit(&origin, &direction).map_or(0.0, |t| t as f32)
    });
    s.reacher.on_depth_image(depth, 0.0).unwrap();
    let (u, v, _) = s.pixel_of(&(pelvis_pose() * goal_on_top));
    let outcome = s.reacher.on_goal(&pixel_goal(u, v), 0.0).unwrap();
    let GoalOutcome::Planned {
        hand, goal_world, ..
    } = outcome
    else {
        panic!("not planned: {outcome:?}");
    };
    assert_eq!(hand, Hand::Left);
    let goal = to_pelvis * goal_world;
    assert!(
        (goal.z - counter.top_z).abs() < 0.01 && goal.x > counter.face_x,
        "the goal {goal} is not on the counter top"
    );

    // The head's yaw frame at the start: x forward.
    let head = s.frame("head_link");
    let forward = head.rotation * Vector3::x();
    let head_yaw = Isometry3::from_parts(
        head.translation,
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), forward.y.atan2(forward.x)),
    )
    .inverse();
    let clearance_m = s.reacher.params().approach_clearance_m;
    let approach_s = s.reacher.approach_duration_s().unwrap();
    let steps = 400;
    let mut lowest_over_counter = f64::INFINITY;
    for i in 0..=steps {
        let t = approach_s * f64::from(i) / f64::from(steps);
        let [_, left, right] = s.reacher.targets(t).unwrap();
        let hand = to_pelvis * Point3::from(left.translation.vector);
        let horizontal_to_goal_m = (hand.xy() - goal.xy()).norm();
        // Over the counter (or within a hand's size of its face) and not yet over the goal:
        // above the top by the clearance.
        if hand.x > counter.face_x - 0.02 && horizontal_to_goal_m > 0.01 {
            lowest_over_counter = lowest_over_counter.min(hand.z - counter.top_z);
            assert!(
                hand.z >= counter.top_z + 0.9 * clearance_m,
                "at {t:.2} s the hand target {hand} is {:.3} m above the top",
                hand.z - counter.top_z
            );
        }
        // Never inside the counter.
        assert!(
            !(hand.x > counter.face_x && hand.z < counter.top_z - 0.01),
            "at {t:.2} s the hand target {hand} is inside the counter"
        );
        // The other hand stays behind the reaching hand (head yaw frame) and off the counter.
        let reaching_x = (head_yaw * Point3::from(left.translation.vector)).x;
        let other_x = (head_yaw * Point3::from(right.translation.vector)).x;
        assert!(
            other_x <= reaching_x + 1e-6,
            "at {t:.2} s the other hand ({other_x:.3}) is ahead of the reaching hand ({reaching_x:.3})"
        );
        assert!((to_pelvis * Point3::from(right.translation.vector)).x < counter.face_x);
    }
    assert!(
        lowest_over_counter.is_finite(),
        "the hand never went over the counter"
    );
    let [head_end, left_end, right_end] = s.reacher.targets(approach_s).unwrap();
    let head_track = s.frame("head_track");
    assert!(distance(&left_end, &goal_world) <= GOAL_TOLERANCE_M);
    // Tucked: well behind the reaching hand at the end, near the tuck pose.
    let reaching_x = (head_yaw * Point3::from(left_end.translation.vector)).x;
    let other = head_yaw * Point3::from(right_end.translation.vector);
    let [tx, ty, tz] = s.reacher.params().tuck_offset_m;
    eprintln!(
        "reaching hand x {reaching_x:.3}, other hand {other} (tuck {tx}, {}, {tz}), head moved {:.3} m",
        -ty,
        distance(&head_end, &head_track.translation.vector.into())
    );
    assert!(other.x < reaching_x - 0.1);
    assert!((other - Point3::new(tx, -ty, tz)).norm() < 0.05);
    // The head (and so the body) leans no more than a few centimetres.
    assert!(distance(&head_end, &head_track.translation.vector.into()) < 0.08);
}

#[test]
fn the_hand_aims_touch_offset_z_m_above_the_goal_point() {
    let mut s = scene_with(Params {
        state_timeout_s: 100.0,
        depth_timeout_s: 1000.0,
        ..Params::default()
    });
    let offset = Params::default().touch_offset_z_m;
    assert!(offset > 0.0);
    let goal = left_goal(&s);
    let outcome = s.reacher.on_goal(&point_goal("world", &goal), 0.0).unwrap();
    assert!(
        matches!(
            outcome,
            GoalOutcome::Planned {
                hand: Hand::Left,
                ..
            }
        ),
        "{outcome:?}"
    );
    let end = s.reacher.targets(10.0).unwrap();
    let aimed = Point3::new(goal.x, goal.y, goal.z + offset);
    assert!(distance(&end[1], &aimed) <= GOAL_TOLERANCE_M);
}

#[test]
fn a_goal_above_the_shoulders_is_reached_from_the_front_never_from_above() {
    let params = Params {
        state_timeout_s: 100.0,
        depth_timeout_s: 1000.0,
        reach_tolerance_m: 0.05,
        ..Params::default()
    };
    let (standoff, high_z, before) = (
        params.high_goal_standoff_m,
        params.high_goal_min_z_m,
        params.high_goal_approach_m,
    );
    let mut s = scene_with(params);
    // A ball on a high shelf's board, ahead of the left shoulder (pelvis 0.79 m above the floor).
    let goal = in_world(0.25, 0.15, 0.55);
    assert!(goal.z > high_z, "{}", goal.z);
    let outcome = s.reacher.on_goal(&point_goal("world", &goal), 0.0).unwrap();
    let GoalOutcome::Planned {
        hand, goal_world, ..
    } = outcome
    else {
        panic!("{outcome:?}");
    };
    assert_eq!(hand, Hand::Left);
    // Aimed high_goal_lift_m above the goal and standoff in front of it (towards the robot).
    let head = s.frame("head_link").translation.vector;
    let towards_robot = Vector3::new(head.x - goal.x, head.y - goal.y, 0.0).normalize();
    let above = Vector3::z() * Params::default().high_goal_lift_m;
    assert!((goal_world - (goal + above + towards_robot * standoff)).norm() < 1e-9);
    // The hand comes forward and up to `high_goal_approach_m` in front of the aim, then forward
    // at the aim's height: it is never above the aim by more than a centimetre, and once that
    // close horizontally it is at the aim's height (it does not come down onto the board).
    let mut highest = f64::NEG_INFINITY;
    for k in 0..=100 {
        let hand = s.reacher.targets(k as f64 * 0.05).unwrap()[1]
            .translation
            .vector;
        highest = highest.max(hand.z);
        let horizontal = ((hand.x - goal_world.x).powi(2) + (hand.y - goal_world.y).powi(2)).sqrt();
        if horizontal < before - 0.005 {
            assert!((hand.z - goal_world.z).abs() < 0.01, "{hand:?} at step {k}");
        }
    }
    assert!(highest <= goal_world.z + 0.01, "the hand rose to {highest}");
    let end = s.reacher.targets(10.0).unwrap();
    assert!(distance(&end[1], &goal_world) <= 0.05);
}

#[test]
fn a_long_hand_path_stretches_the_approach_to_approach_max_speed_m_s() {
    let mut s = scene();
    let to_pelvis = pelvis_pose().inverse();
    let head = to_pelvis * Point3::from(s.frame("head_link").translation.vector);
    let params = s.reacher.params().clone();
    // Next to the carried hand: a short path (up by the clearance, over, down), approach_s.
    let carried = s.frame("left_hand_track").translation.vector;
    let beside = Point3::from(carried + pelvis_pose().rotation * Vector3::new(0.05, 0.0, 0.0));
    let outcome = s
        .reacher
        .on_goal(&point_goal("world", &beside), 0.0)
        .unwrap();
    assert!(
        matches!(outcome, GoalOutcome::Planned { .. }),
        "{outcome:?}"
    );
    assert_eq!(s.reacher.approach_duration_s(), Some(params.approach_s));
    // Across a counter, 0.6 m ahead of head_link at shoulder height: up, over, down is more
    // than approach_s covers at approach_max_speed_m_s.
    let far = in_world(head.x + 0.6, 0.12, 0.21);
    let outcome = s.reacher.on_goal(&point_goal("world", &far), 1.0).unwrap();
    assert!(
        matches!(outcome, GoalOutcome::Planned { .. }),
        "{outcome:?}"
    );
    let duration_s = s.reacher.approach_duration_s().unwrap();
    assert!(
        duration_s > params.approach_s + 0.2,
        "{duration_s} s for the long path"
    );
    // The hand arrives at the end of the stretched approach, not at approach_s.
    let [_, at_approach_s, _] = s.reacher.targets(1.0 + params.approach_s).unwrap();
    let [_, at_end, _] = s.reacher.targets(1.0 + duration_s).unwrap();
    assert!(distance(&at_approach_s, &far) > 0.05);
    assert!(distance(&at_end, &far) <= GOAL_TOLERANCE_M);
    assert!(!s.reacher.approach_finished(1.0 + params.approach_s));
    assert!(s.reacher.approach_finished(1.0 + duration_s));

    // Off (0): always approach_s.
    let mut fixed = scene_with(Params {
        state_timeout_s: 100.0,
        approach_max_speed_m_s: 0.0,
        ..aimed_at_the_point()
    });
    fixed
        .reacher
        .on_goal(&point_goal("world", &far), 0.0)
        .unwrap();
    assert_eq!(fixed.reacher.approach_duration_s(), Some(params.approach_s));
}

/// A standing body (the locomotion controller's): a goal on a counter top out of the arm's
/// reach gives a step towards it that stops `body_clearance_m` short of the counter's face the
/// depth sees; the legs, the waist and the pelvis height stay as they are.
#[test]
fn a_standing_body_steps_towards_the_goal_no_closer_to_the_furniture_than_its_clearance() {
    let params = Params {
        body: reaching::Body::Standing,
        reach_tolerance_m: 0.05,
        ..Params::default()
    };
    let st = params.stand.clone();
    let mut s = scene_with(Params {
        state_timeout_s: 100.0,
        depth_timeout_s: 1000.0,
        ..params
    });
    let to_pelvis = pelvis_pose().inverse();
    let head_start = to_pelvis * Point3::from(s.frame("head_link").translation.vector);
    let counter = Counter {
        face_x: head_start.x + 0.5,
        back_x: head_start.x + 1.2,
        half_width: 0.8,
        top_z: 0.1,
    };
    let (dw, dh) = (160u32, 120u32);
    let camera_in_pelvis = to_pelvis * s.frame(CAMERA_FRAME);
    let depth = float_depth_image(dw, dh, |x, y| {
        let u = (f64::from(x) + 0.5) * f64::from(WIDTH) / f64::from(dw) - 0.5;
        let v = (f64::from(y) + 0.5) * f64::from(HEIGHT) / f64::from(dh) - 0.5;
        let direction = camera_in_pelvis.rotation * s.camera.deproject(u, v, 1.0).coords;
        let origin = Point3::from(camera_in_pelvis.translation.vector);
        counter.hit(&origin, &direction).map_or(0.0, |t| t as f32)
    });
    s.reacher.on_depth_image(depth, 0.0).unwrap();
    // On the top, 0.06 m behind the face, in front of the left shoulder.
    let goal = pelvis_pose() * Point3::new(counter.face_x + 0.06, 0.15, counter.top_z);
    let forward = pelvis_pose().rotation * Vector3::x();
    let seen_m = s
        .reacher
        .obstacle_distance_m(&s.robot, &forward)
        .expect("the face is seen");
    assert!(
        (seen_m - 0.5).abs() < 0.03,
        "the counter's face is {seen_m:.3} m ahead of head_link, not 0.5"
    );
    let stand = s.reacher.stand_point(&s.robot, &goal);
    let step = to_pelvis * stand - head_start;
    eprintln!("step {step}");
    // The face limits the step (the goal itself would allow more). Approached at an angle
    // theta, the corridor's edge meets the face first: 0.5 / cos(theta) - w tan(theta) ahead.
    let to_goal = (to_pelvis * goal - head_start).xy();
    let theta = to_goal.y.atan2(to_goal.x).abs();
    let face_m = 0.5 / theta.cos() - st.corridor_half_width_m * theta.tan();
    assert!(
        (step.norm() - (face_m - st.body_clearance_m)).abs() < 0.03,
        "stepped {:.3} m, not {:.3}",
        step.norm(),
        face_m - st.body_clearance_m
    );
    assert!(
        step.xy().normalize().dot(&to_goal.normalize()) > 0.999,
        "towards the goal"
    );
    assert!(step.z.abs() < 1e-9, "the head keeps its height");

    let solution = s
        .reacher
        .solve_standing(&s.robot, Hand::Left, &goal, &stand)
        .unwrap();
    let c = &solution.configuration;
    let hand = c.frame_pose(c.frame("left_hand_track").unwrap());
    assert!(
        distance(hand, &goal) < 0.05,
        "hand {:.3} m off",
        distance(hand, &goal)
    );
    let head = c
        .frame_pose(c.frame("head_link").unwrap())
        .translation
        .vector;
    assert!(
        (head.xy() - stand.coords.xy()).norm() < 0.03,
        "head_link not at the stand point"
    );
    let pelvis_before = s.frame("pelvis");
    let pelvis_after = c.frame_pose(c.frame("pelvis").unwrap());
    assert!((pelvis_after.translation.z - pelvis_before.translation.z).abs() < 0.005);
    assert!(pelvis_after.rotation.angle_to(&pelvis_before.rotation) < 0.02);
    let model = s.robot.model().clone();
    for (i, name) in model.dof_names().enumerate() {
        if ["hip", "knee", "ankle", "waist"]
            .iter()
            .any(|p| name.contains(p))
        {
            let moved = (c.q()[i] - s.robot.q()[i]).abs();
            assert!(moved < 0.02, "{name} moved {moved:.3} rad");
        }
    }

    // Through on_goal: the plan's head target ends at the step.
    let (u, v, _) = s.pixel_of(&goal);
    let outcome = s.reacher.on_goal(&pixel_goal(u, v), 0.0).unwrap();
    assert!(
        matches!(outcome, GoalOutcome::Planned { .. }),
        "{outcome:?}"
    );
    let end = s.reacher.approach_duration_s().unwrap();
    let [head_target, _, _] = s.reacher.targets(end).unwrap();
    let head_track_start = s.frame("head_track").translation.vector;
    let moved = to_pelvis.rotation * (head_target.translation.vector - head_track_start);
    assert!(
        moved.x > 0.1 && moved.z.abs() < 0.01,
        "head target moved {moved}"
    );
}

/// With nothing in the way the step ends `reach_m` short of the aim, at most `max_step_m`.
#[test]
fn a_standing_body_with_a_clear_path_steps_to_reach_m_at_most_max_step_m() {
    let mut s = scene_with(Params {
        body: reaching::Body::Standing,
        ..Params::default()
    });
    let st = s.reacher.params().stand.clone();
    s.reacher
        .on_depth_image(float_depth_image(160, 120, |_, _| 0.0), 0.0)
        .unwrap();
    let to_pelvis = pelvis_pose().inverse();
    let head_start = to_pelvis * Point3::from(s.frame("head_link").translation.vector);
    let near = pelvis_pose() * Point3::new(head_start.x + st.reach_m + 0.2, 0.1, 0.0);
    let step = to_pelvis * s.reacher.stand_point(&s.robot, &near) - head_start;
    let along = (near - pelvis_pose() * head_start).xy().norm();
    assert!((step.norm() - (along - st.reach_m)).abs() < 1e-6);
    let far = pelvis_pose() * Point3::new(head_start.x + 3.0, 0.0, 0.0);
    let step = to_pelvis * s.reacher.stand_point(&s.robot, &far) - head_start;
    assert!((step.norm() - st.max_step_m).abs() < 1e-6);
    // Already closer than reach_m: no step back.
    let close = pelvis_pose() * Point3::new(head_start.x + 0.1, 0.0, 0.0);
    let step = to_pelvis * s.reacher.stand_point(&s.robot, &close) - head_start;
    assert!(step.norm() < 1e-9);
}

/// `stand.max_waist_pitch_rad`: a goal just beyond the upright arm is reached by leaning the waist, never
/// further than the bound; at 0 the waist is held and the hand stays short.
#[test]
fn a_standing_body_leans_its_waist_within_the_bound_and_only_with_one() {
    let goal_of = |s: &Scene| {
        let head = pelvis_pose().inverse() * Point3::from(s.frame("head_link").translation.vector);
        pelvis_pose() * Point3::new(head.x + 0.5, 0.15, 0.05)
    };
    let solve = |max_waist_pitch_rad: f64| {
        let mut params = Params {
            body: reaching::Body::Standing,
            ..Params::default()
        };
        params.stand.max_waist_pitch_rad = max_waist_pitch_rad;
        let s = scene_with(params);
        let goal = goal_of(&s);
        let head = Point3::from(s.frame("head_link").translation.vector);
        let solution = s
            .reacher
            .solve_standing(&s.robot, Hand::Left, &goal, &head)
            .unwrap();
        let c = solution.configuration;
        let i = s.robot.model().dof_index("waist_pitch_joint").unwrap();
        let waist = c.q()[i];
        let moved = waist - s.robot.q()[i];
        let hand = distance(c.frame_pose(c.frame("left_hand_track").unwrap()), &goal);
        (waist, moved, hand)
    };
    let (_, upright_moved, upright_miss) = solve(0.0);
    let (lean_waist, _, lean_miss) = solve(0.25);
    eprintln!("upright: waist moved {upright_moved:.3}, miss {upright_miss:.3}; lean: waist {lean_waist:.3}, miss {lean_miss:.3}");
    assert!(
        upright_moved.abs() < 0.01,
        "held, yet the waist moved {upright_moved:.3}"
    );
    assert!(
        lean_waist > 0.05 && lean_waist <= 0.25 + 1e-6,
        "waist pitch {lean_waist:.3}"
    );
    assert!(
        lean_miss < upright_miss - 0.02,
        "leaning brought the hand no closer"
    );
}

/// `stand.crouch`: a goal low in front (a stool's seat) that the standing stance cannot reach is planned
/// again with the whole-body stack at the stand point: the pelvis comes down, the feet stay where the step
/// put them, and the hand gets there. Without it the plan stays the standing one, short of the goal.
#[test]
fn a_standing_body_out_of_reach_crouches_at_the_stand_point_when_allowed() {
    let solve = |crouch: bool| {
        let mut params = Params {
            body: reaching::Body::Standing,
            reach_tolerance_m: 0.05, // launch_configs/params/sim.yaml
            ..Params::default()
        };
        params.stand.crouch = crouch;
        let mut s = scene_with(params);
        s.reacher
            .on_depth_image(float_depth_image(160, 120, |_, _| 0.0), 0.0)
            .unwrap();
        let head = pelvis_pose().inverse() * Point3::from(s.frame("head_link").translation.vector);
        let goal = pelvis_pose() * Point3::new(head.x + 0.4, 0.15, -0.33);
        let solution = s.reacher.solve(&s.robot, Hand::Left, &goal).unwrap();
        let c = solution.configuration;
        let miss = distance(c.frame_pose(c.frame("left_hand_track").unwrap()), &goal);
        let drop = s.frame("pelvis").translation.z
            - c.frame_pose(c.frame("pelvis").unwrap()).translation.z;
        (miss, drop, s.reacher.params().reach_tolerance_m)
    };
    let (standing_miss, standing_drop, tolerance) = solve(false);
    let (crouched_miss, crouched_drop, _) = solve(true);
    eprintln!("standing: miss {standing_miss:.3} m, pelvis down {standing_drop:.3}; crouched: miss {crouched_miss:.3}, down {crouched_drop:.3}");
    assert!(
        standing_miss > tolerance,
        "the goal was meant to be out of reach standing"
    );
    assert!(standing_drop.abs() < 0.01);
    assert!(
        crouched_miss <= tolerance,
        "crouched, the hand is {crouched_miss:.3} m off"
    );
    assert!(
        crouched_drop > 0.05,
        "the pelvis came down {crouched_drop:.3} m"
    );
}
