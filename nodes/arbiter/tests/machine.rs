//! The delivery state machine and mux without DDS: phases, effects, results, hold and hand-over.

use arbiter::machine::{Effect, EndStatus, DISTANCE_UNKNOWN_M};
use arbiter::{Arbiter, Params, Phase, Source, SuccessCheck, Transferred};
use msgs::builtin_interfaces::msg::Time;
use msgs::geometry_msgs::msg::{Pose, PoseStamped};
use msgs::head_msgs::action::DeliverGoal;
use msgs::head_msgs::msg::{HandEyeTargets, TrackedPoint};
use msgs::sensor_msgs::msg::{CameraInfo, Image};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

const W: u32 = 64;
const H: u32 = 48;
const DEPTH_M: f32 = 0.5;
const DT: f64 = 0.02;

fn stamp(s: f64) -> Time {
    Time::from_secs_f64(s)
}

fn pose(x: f64, y: f64, z: f64) -> Pose {
    let mut p = Pose::default();
    p.position.x = x;
    p.position.y = y;
    p.position.z = z;
    p.orientation.w = 1.0;
    p
}

fn targets(head_y: f64, left: (f64, f64, f64)) -> HandEyeTargets {
    HandEyeTargets {
        head: pose(0.0, head_y, 1.2),
        left_hand: pose(left.0, left.1, left.2),
        right_hand: pose(0.2, -0.15, 0.7),
        ..HandEyeTargets::default()
    }
}

fn image(encoding: &str, t: f64) -> Image {
    depth_image(encoding, t, DEPTH_M)
}

fn depth_image(encoding: &str, t: f64, depth_m: f32) -> Image {
    let bytes = if encoding == "32FC1" { 4 } else { 3 };
    let data = if encoding == "32FC1" {
        std::iter::repeat_n(depth_m.to_le_bytes(), (W * H) as usize)
            .flatten()
            .collect()
    } else {
        vec![128; (W * H * 3) as usize]
    };
    let mut m = Image {
        width: W,
        height: H,
        encoding: encoding.into(),
        step: W * bytes,
        data,
        ..Image::default()
    };
    m.header.stamp = stamp(t);
    m
}

fn camera_in_head() -> Isometry3<f64> {
    // Looking straight forward along head x (optical z = head x).
    Isometry3::from_parts(
        Translation3::new(0.1, 0.0, 0.0),
        UnitQuaternion::from_basis_unchecked(&[-Vector3::y(), -Vector3::z(), Vector3::x()]),
    )
}

fn params() -> Params {
    Params {
        success_check: SuccessCheck::Commanded,
        transfer_period_s: 0.1,
        // The fixtures' reach camera looks level from 1.2 m, so their goals are 1.2 m high: not
        // "high" goals unless a test makes them so.
        high_goal_min_z_m: 1.3,
        // The fixtures' head never moves, so it would always count as stalled; the tests of
        // stalled_reach_distance_m turn it on.
        stalled_reach_distance_m: 0.0,
        ..Params::default()
    }
}

fn goal(t: f64) -> DeliverGoal {
    let mut g = DeliverGoal::default();
    g.pixel.header.stamp = stamp(t);
    g.pixel.point.x = 20.0;
    g.pixel.point.y = 30.0;
    g
}

/// An arbiter with camera, head pose and a navigation image at t = 1.0.
fn ready(params: Params) -> Arbiter {
    let mut a = Arbiter::new(params, camera_in_head(), Isometry3::identity());
    a.on_nav_image(image("rgb8", 1.0)).unwrap();
    let mut info = CameraInfo {
        width: W,
        height: H,
        ..CameraInfo::default()
    };
    info.k = [50.0, 0.0, 31.5, 0.0, 50.0, 23.5, 0.0, 0.0, 1.0];
    a.on_camera_info(&info).unwrap();
    // The head pose when the navigation image was taken (the transfer needs it).
    let mut head = PoseStamped::default();
    head.header.frame_id = "world".into();
    head.header.stamp = stamp(1.0);
    head.pose = pose(0.0, 0.0, 1.2);
    a.on_head_pose(&head, 1.0).unwrap();
    a
}

/// localization/head_pose stamped and received at `t`: the head 1.2 m above the origin.
fn head_pose_at(a: &mut Arbiter, t: f64) {
    let mut head = PoseStamped::default();
    head.header.frame_id = "world".into();
    head.header.stamp = stamp(t);
    head.pose = pose(0.0, 0.0, 1.2);
    a.on_head_pose(&head, t).unwrap();
}

fn feed_sensors(a: &mut Arbiter, now: f64) {
    head_pose_at(a, now);
    a.on_reach_color(image("rgb8", now), now).unwrap();
    a.on_reach_depth(image("32FC1", now), now).unwrap();
}

/// A transfer due at `now` that placed the goal at `pixel` of the reach image.
fn transfer_ok(a: &mut Arbiter, pixel: (f64, f64), now: f64) {
    let job = a.transfer_job(now).unwrap();
    a.on_transfer_result(
        job.id,
        Ok(Transferred {
            pixel,
            inliers: 20,
            matches: 30,
        }),
        0.01,
        now,
    );
}

fn track(a: &mut Arbiter, visible: bool, now: f64) {
    let m = TrackedPoint {
        x: 20.0,
        y: 30.0,
        visible,
        confidence: 0.9,
        query_id: 1,
        ..TrackedPoint::default()
    };
    let mut m = m;
    m.header.stamp = stamp(1.0);
    a.on_track(&m, now).unwrap();
}

#[test]
fn a_delivery_goes_through_every_phase_with_one_source_each_and_a_continuous_head() {
    let mut a = ready(params());
    assert!(
        a.tick(1.0, stamp(1.0)).is_none(),
        "nothing to hold before any target"
    );
    a.on_goal(&goal(1.0), 1.0).unwrap();
    assert_eq!(a.phase(), Phase::Navigating);
    let effects = a.drain_effects();
    assert!(
        matches!(&effects[..], [Effect::Query(q)] if q.point.x == 20.0 && q.header.stamp == stamp(1.0)),
        "{effects:?}"
    );
    let mut now = 1.0;
    let mut heads: Vec<(Phase, u8, Vector3<f64>)> = Vec::new();
    let mut sent_goal = None;
    for _ in 0..400 {
        now += DT;
        feed_sensors(&mut a, now);
        track(&mut a, true, now);
        // Navigation walks the head forward in y; reaching starts 0.25 m away from it.
        a.on_targets(
            Source::Navigation,
            &targets(0.1 * (now - 1.0), (0.3, 0.15, 0.8)),
            now,
        )
        .unwrap();
        if sent_goal.is_some() {
            let goal = a.goal_world().unwrap();
            let progress = ((now - 3.0) / 1.0).clamp(0.0, 1.0);
            let left =
                Point3::new(0.3, 0.15, 0.8) + (goal - Point3::new(0.3, 0.15, 0.8)) * progress;
            a.on_targets(
                Source::Reaching,
                &targets(0.4, (left.x, left.y, left.z)),
                now,
            )
            .unwrap();
        }
        if let Some(job) = a.transfer_job(now) {
            assert_eq!((job.nav.width, job.reach.height), (W, H));
            // The centre pixel of the reach image: the goal 0.5 m ahead of the camera.
            // The goal enters the reach view after 1 s of walking.
            let t = if now < 2.0 {
                Err(arbiter::TransferError::TooFewMatches(3, 8))
            } else {
                Ok(Transferred {
                    pixel: (31.5, 23.5),
                    inliers: 20,
                    matches: 30,
                })
            };
            a.on_transfer_result(job.id, t, 0.01, now);
        }
        for e in a.drain_effects() {
            match e {
                Effect::ReachingGoal(g) => {
                    assert_eq!(g.header.frame_id, "reach_camera_color_optical_frame");
                    assert_eq!(
                        g.header.stamp,
                        stamp(now),
                        "stamped with the reach image it refers to"
                    );
                    sent_goal = Some(now);
                }
                Effect::Finished(o) => {
                    assert_eq!(o.status, EndStatus::Succeeded);
                    assert!(o.success && o.hand_error_m <= 0.10, "{o:?}");
                }
                Effect::Query(_) => panic!("a second query"),
            }
        }
        if let Some(m) = a.tick(now, stamp(now)) {
            let p = m.head.position;
            heads.push((a.phase(), m.source, Vector3::new(p.x, p.y, p.z)));
        }
        if a.phase() == Phase::Succeeded {
            break;
        }
    }
    assert_eq!(a.phase(), Phase::Succeeded, "{}", a.detail());
    let goal = a.goal_world().unwrap();
    // 0.5 m along the camera axis = head x, 0.1 m in front of the head.
    assert!((goal - Point3::new(0.6, 0.0, 1.2)).norm() < 1e-6, "{goal}");
    let phases: Vec<Phase> = heads.iter().map(|h| h.0).fold(Vec::new(), |mut v, p| {
        if v.last() != Some(&p) {
            v.push(p);
        }
        v
    });
    assert_eq!(
        phases,
        [
            Phase::Navigating,
            Phase::Transition,
            Phase::Reaching,
            Phase::Succeeded
        ]
    );
    for (phase, source, _) in &heads {
        let allowed: &[u8] = match phase {
            Phase::Navigating => &[HandEyeTargets::SOURCE_NAVIGATION],
            Phase::Transition | Phase::Succeeded => &[HandEyeTargets::SOURCE_HOLD],
            Phase::Reaching => &[HandEyeTargets::SOURCE_REACHING],
            _ => &[],
        };
        assert!(
            allowed.contains(source),
            "{phase:?} forwarded source {source}"
        );
    }
    let max_step = heads
        .windows(2)
        .map(|w| (w[1].2 - w[0].2).norm())
        .fold(0.0, f64::max);
    assert!(max_step <= a.params().max_head_step_m, "{max_step}");
    assert_eq!(
        a.mux().head_steps_clamped(),
        0,
        "the blend, not the guard, kept the head continuous"
    );
    // Held after success.
    let held = a.tick(now + 1.0, stamp(now + 1.0)).unwrap();
    assert_eq!(held.source, HandEyeTargets::SOURCE_HOLD);
}

#[test]
fn a_goal_out_of_reach_keeps_navigating_and_reports_its_distance() {
    let mut a = ready(Params {
        reach_distance_m: 0.3,
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    assert_eq!(a.distance_m(), DISTANCE_UNKNOWN_M);
    let now = 1.1;
    feed_sensors(&mut a, now);
    transfer_ok(&mut a, (31.5, 23.5), now);
    assert_eq!(a.phase(), Phase::Navigating);
    assert!((a.distance_m() - 0.6).abs() < 1e-5, "{}", a.distance_m());
    assert!(a
        .drain_effects()
        .iter()
        .all(|e| !matches!(e, Effect::ReachingGoal(_))));
}

#[test]
fn losing_the_track_stops_with_the_reason_and_holds() {
    let mut a = ready(params());
    a.on_goal(&goal(1.0), 1.0).unwrap();
    a.drain_effects();
    a.on_targets(Source::Navigation, &targets(0.0, (0.3, 0.15, 0.8)), 1.0)
        .unwrap();
    track(&mut a, true, 1.0);
    a.tick(1.0, stamp(1.0)).unwrap();
    let mut now = 1.0;
    while a.phase() == Phase::Navigating && now < 5.0 {
        now += DT;
        track(&mut a, false, now);
        a.on_targets(Source::Navigation, &targets(0.0, (0.3, 0.15, 0.8)), now)
            .unwrap();
        a.tick(now, stamp(now));
    }
    assert_eq!(a.phase(), Phase::Stopped);
    assert!(
        (now - 1.0 - a.params().lost_timeout_s).abs() < 2.0 * DT,
        "{now}"
    );
    assert!(
        a.detail().starts_with("track lost for 2.0"),
        "{}",
        a.detail()
    );
    let effects = a.drain_effects();
    assert!(
        matches!(&effects[..], [Effect::Finished(o)] if !o.success && o.reason.starts_with("track lost for")),
        "{effects:?}"
    );
    assert_eq!(
        a.tick(now + DT, stamp(now)).unwrap().source,
        HandEyeTargets::SOURCE_HOLD
    );
}

#[test]
fn the_time_budget_fails_the_goal_and_estop_stops_at_once() {
    let mut a = ready(params());
    let mut g = goal(1.0);
    g.timeout_s = 0.5;
    a.on_goal(&g, 1.0).unwrap();
    a.drain_effects();
    track(&mut a, true, 1.4);
    a.tick(1.4, stamp(1.4));
    assert_eq!(a.phase(), Phase::Navigating);
    a.tick(1.6, stamp(1.6));
    assert_eq!(a.phase(), Phase::Failed);
    assert!(
        a.detail()
            .starts_with("time budget of 0.5 s exceeded while navigating"),
        "{}",
        a.detail()
    );

    a.on_goal(&goal(1.0), 2.0).unwrap();
    a.drain_effects();
    a.on_estop(true);
    assert_eq!(a.phase(), Phase::Stopped);
    assert_eq!(a.detail(), "estop");
    let effects = a.drain_effects();
    assert!(matches!(&effects[..], [Effect::Finished(o)] if o.reason == "estop"));
    assert!(a.on_goal(&goal(1.0), 2.1).unwrap_err().contains("estop"));
    a.on_estop(false);
    assert!(a.on_goal(&goal(1.0), 2.2).is_ok());
}

#[test]
fn a_fall_fails_the_delivery_and_no_goal_is_taken_until_the_robot_stands_again() {
    let mut a = ready(params());
    a.on_goal(&goal(1.0), 1.0).unwrap();
    a.drain_effects();
    track(&mut a, true, 1.2);
    a.tick(1.2, stamp(1.2));
    assert_eq!(a.phase(), Phase::Navigating);
    a.on_fallen(true);
    assert_eq!(a.phase(), Phase::Failed);
    assert_eq!(a.detail(), "fell");
    let effects = a.drain_effects();
    assert!(
        matches!(&effects[..], [Effect::Finished(o)] if !o.success && o.reason == "fell"),
        "{effects:?}"
    );
    let refused = a.on_goal(&goal(1.0), 2.0).unwrap_err();
    assert!(refused.contains("fallen"), "{refused}");
    a.on_fallen(false);
    assert!(a.on_goal(&goal(1.0), 2.1).is_ok());
    // A fall report while idle ends nothing but still refuses the next goal.
    let mut idle = ready(params());
    idle.on_fallen(true);
    assert_eq!(idle.phase(), Phase::Idle);
    assert!(idle.on_goal(&goal(1.0), 1.0).is_err());
}

#[test]
fn cancel_holds_the_pose_and_teleop_overrides_but_not_under_estop() {
    let mut a = ready(params());
    a.on_goal(&goal(1.0), 1.0).unwrap();
    a.on_targets(Source::Navigation, &targets(0.3, (0.3, 0.15, 0.8)), 1.0)
        .unwrap();
    track(&mut a, true, 1.0);
    let navigating = a.tick(1.0, stamp(1.0)).unwrap();
    assert_eq!(navigating.source, HandEyeTargets::SOURCE_NAVIGATION);
    assert!(a.on_cancel());
    let effects = a.drain_effects();
    assert!(effects
        .iter()
        .any(|e| matches!(e, Effect::Finished(o) if o.status == EndStatus::Canceled)));
    assert_eq!(a.phase(), Phase::Stopped);
    // Navigation keeps publishing: not forwarded any more.
    a.on_targets(Source::Navigation, &targets(0.5, (0.3, 0.15, 0.8)), 1.02)
        .unwrap();
    let held = a.tick(1.02, stamp(1.02)).unwrap();
    assert_eq!(held.source, HandEyeTargets::SOURCE_HOLD);
    assert_eq!(held.head, navigating.head);
    // Teleop above all while fresh.
    a.on_targets(Source::Teleop, &targets(0.31, (0.3, 0.15, 0.8)), 1.04)
        .unwrap();
    assert_eq!(
        a.tick(1.04, stamp(1.04)).unwrap().source,
        HandEyeTargets::SOURCE_TELEOP
    );
    a.on_estop(true);
    assert_eq!(
        a.tick(1.06, stamp(1.06)).unwrap().source,
        HandEyeTargets::SOURCE_HOLD
    );
}

#[test]
fn bad_goals_and_messages_are_refused() {
    let mut a = ready(params());
    let mut g = goal(1.0);
    g.pixel.point.x = 1000.0;
    assert!(a
        .on_goal(&g, 1.0)
        .unwrap_err()
        .contains("outside the 64x48"));
    g.pixel.point.x = f64::NAN;
    assert!(a.on_goal(&g, 1.0).is_err());
    let mut g = goal(1.0);
    g.timeout_s = -1.0;
    assert!(a.on_goal(&g, 1.0).is_err());
    assert_eq!(a.counters().rejected, 3);
    let mut t = targets(0.0, (0.3, 0.15, 0.8));
    t.header.frame_id = "odom".into();
    assert!(a.on_targets(Source::Navigation, &t, 1.0).is_err());
    let mut t = targets(0.0, (0.3, 0.15, 0.8));
    t.head.orientation.w = 2.0;
    assert!(a.on_targets(Source::Navigation, &t, 1.0).is_err());
    // A preempted goal ends with its own result.
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let preempted = a.on_goal(&goal(1.0), 1.1).unwrap().unwrap();
    assert_eq!(preempted.status, EndStatus::Aborted);
    assert_eq!(preempted.reason, "preempted by a new goal");
}

#[test]
fn a_goal_placed_in_3d_survives_losing_the_track_and_is_reached_by_projection() {
    let mut a = ready(Params {
        reach_distance_m: 0.3,
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    a.drain_effects();
    let now = 1.1;
    feed_sensors(&mut a, now);
    transfer_ok(&mut a, (31.5, 23.5), now);
    assert_eq!(a.phase(), Phase::Navigating);
    // The navigation view loses the goal for longer than lost_timeout_s: still navigating.
    let mut t = now;
    for _ in 0..150 {
        t += DT;
        track(&mut a, false, t);
        feed_sensors(&mut a, t);
        a.tick(t, stamp(t));
    }
    assert_eq!(a.phase(), Phase::Navigating, "{}", a.detail());
    // The head walks 0.35 m towards it; the reach depth now sees the goal 0.15 m away.
    let mut head = PoseStamped::default();
    head.header.frame_id = "world".into();
    head.pose = pose(0.35, 0.0, 1.2);
    t += 2.0 * a.params().transfer_period_s; // the next projection is due
    a.on_head_pose(&head, t).unwrap();
    a.on_reach_color(image("rgb8", t), t).unwrap();
    a.on_reach_depth(depth_image("32FC1", t, 0.15), t).unwrap();
    a.tick(t, stamp(t));
    assert_eq!(a.phase(), Phase::Transition, "{}", a.detail());
    assert!((a.distance_m() - 0.25).abs() < 1e-5, "{}", a.distance_m());
    let effects = a.drain_effects();
    match &effects[..] {
        [Effect::ReachingGoal(g)] => {
            assert!(
                (g.point.x - 31.5).abs() < 1e-6 && (g.point.y - 23.5).abs() < 1e-6,
                "{g:?}"
            );
            assert_eq!(g.header.stamp, stamp(t));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn measured_success_needs_a_fresh_hand_measurement_near_the_goal() {
    let mut a = ready(Params {
        success_check: SuccessCheck::Measured,
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let now = 1.1;
    feed_sensors(&mut a, now);
    a.on_targets(Source::Navigation, &targets(0.0, (0.3, 0.15, 0.8)), now)
        .unwrap();
    transfer_ok(&mut a, (31.5, 23.5), now);
    assert_eq!(a.phase(), Phase::Transition);
    let goal = a.goal_world().unwrap();
    // Reaching commands the hand onto the goal: not enough, the measured hand is elsewhere.
    let mut t = now;
    for _ in 0..10 {
        t += DT;
        a.on_targets(Source::Reaching, &targets(0.0, (goal.x, goal.y, goal.z)), t)
            .unwrap();
        a.on_hands(Point3::new(0.3, 0.15, 0.8), Point3::new(0.3, -0.15, 0.8), t);
        a.tick(t, stamp(t));
    }
    assert_eq!(a.phase(), Phase::Reaching);
    assert!((f64::from(a.distance_m()) - (goal - Point3::new(0.3, 0.15, 0.8)).norm()).abs() < 1e-5);
    // A stale measurement near the goal does not count either.
    a.on_hands(
        goal + Vector3::new(0.0, 0.0, 0.05),
        Point3::new(0.3, -0.15, 0.8),
        t - 1.0,
    );
    t += DT;
    a.on_targets(Source::Reaching, &targets(0.0, (goal.x, goal.y, goal.z)), t)
        .unwrap();
    a.tick(t, stamp(t));
    assert_eq!(a.phase(), Phase::Reaching);
    // The measured right hand 5 cm from the goal: success with that error.
    a.on_hands(
        Point3::new(0.3, 0.15, 0.8),
        goal + Vector3::new(0.0, 0.0, 0.05),
        t,
    );
    t += DT;
    a.on_targets(Source::Reaching, &targets(0.0, (goal.x, goal.y, goal.z)), t)
        .unwrap();
    a.tick(t, stamp(t));
    assert_eq!(a.phase(), Phase::Succeeded, "{}", a.detail());
    let effects = a.drain_effects();
    let outcome = effects.iter().find_map(|e| match e {
        Effect::Finished(o) => Some(o.clone()),
        _ => None,
    });
    let outcome = outcome.expect("a result");
    assert!(
        outcome.success && (outcome.hand_error_m - 0.05).abs() < 1e-5,
        "{outcome:?}"
    );
}

#[test]
fn a_placed_goal_within_reach_but_out_of_view_goes_to_reaching_as_a_world_point() {
    let mut a = ready(Params {
        reach_distance_m: 0.3,
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    a.drain_effects();
    let now = 1.1;
    feed_sensors(&mut a, now);
    transfer_ok(&mut a, (31.5, 23.5), now);
    let placed = a.goal_world().unwrap();
    // Within reach; the depth there disagrees (something nearer hides the goal).
    let mut head = PoseStamped::default();
    head.header.frame_id = "world".into();
    head.pose = pose(0.35, 0.0, 1.2);
    let t = now + 1.0;
    a.on_head_pose(&head, t).unwrap();
    a.on_reach_color(image("rgb8", t), t).unwrap();
    a.on_reach_depth(depth_image("32FC1", t, 0.12), t).unwrap();
    track(&mut a, true, t);
    a.tick(t, stamp(t));
    assert_eq!(a.phase(), Phase::Transition, "{}", a.detail());
    match &a.drain_effects()[..] {
        [Effect::ReachingGoal(g)] => {
            assert_eq!(g.header.frame_id, "world");
            assert!(
                (g.point.x - placed.x).abs() < 1e-9 && (g.point.z - placed.z).abs() < 1e-9,
                "{g:?}"
            );
        }
        other => panic!("{other:?}"),
    }
    // Without the fallback it keeps navigating.
    let mut b = ready(Params {
        reach_distance_m: 0.3,
        world_goal_when_unseen: false,
        ..params()
    });
    b.on_goal(&goal(1.0), 1.0).unwrap();
    feed_sensors(&mut b, now);
    transfer_ok(&mut b, (31.5, 23.5), now);
    b.on_head_pose(&head, t).unwrap();
    b.on_reach_color(image("rgb8", t), t).unwrap();
    b.on_reach_depth(depth_image("32FC1", t, 0.12), t).unwrap();
    track(&mut b, true, t);
    b.tick(t, stamp(t));
    assert_eq!(b.phase(), Phase::Navigating, "{}", b.detail());
}

/// One step of a navigating arbiter: a new navigation image with the goal tracked in it (the
/// transfer needs the head pose at the image's stamp), fresh sensors, a transfer that places the
/// goal 0.6 m away. Whether it sent reaching a goal.
fn step_placing_the_goal_0_6_m_away(a: &mut Arbiter, t: f64) -> bool {
    feed_sensors(a, t);
    a.on_nav_image(image("rgb8", t)).unwrap();
    let mut seen = TrackedPoint {
        x: 20.0,
        y: 30.0,
        visible: true,
        confidence: 0.9,
        query_id: 1,
        ..TrackedPoint::default()
    };
    seen.header.stamp = stamp(t);
    a.on_track(&seen, t).unwrap();
    transfer_ok(a, (31.5, 23.5), t);
    a.drain_effects()
        .iter()
        .any(|e| matches!(e, Effect::ReachingGoal(_)))
}

#[test]
fn standing_still_before_the_goal_came_is_not_a_stall() {
    // The robot stood 5 s (more than stalled_s) where it was when the goal came: it has not
    // stalled while navigating, so a goal beyond reach_distance_m keeps it navigating until it
    // has stood stalled_s since the goal.
    let mut a = ready(Params {
        reach_distance_m: 0.3,
        stalled_reach_distance_m: 0.7,
        stalled_s: 2.0,
        stalled_tolerance_m: 0.03,
        ..params()
    });
    for k in 0..50 {
        head_pose_at(&mut a, 1.0 + 0.1 * f64::from(k));
    }
    let goal_s = 6.0;
    a.on_goal(&goal(goal_s), goal_s).unwrap();
    let at = |k: u32| goal_s + 0.12 * f64::from(k);
    for k in 1..=16 {
        assert!(
            !step_placing_the_goal_0_6_m_away(&mut a, at(k)),
            "at {}: {}",
            at(k),
            a.detail()
        );
        assert_eq!(a.phase(), Phase::Navigating);
    }
    assert!(
        step_placing_the_goal_0_6_m_away(&mut a, at(17)),
        "{}",
        a.detail()
    );
    assert_eq!(a.phase(), Phase::Transition, "{}", a.detail());
}

#[test]
fn a_goal_just_beyond_reach_is_reached_once_the_robot_has_stood_still() {
    // Navigation stops where it can stand (a chair before the table), 0.6 m from the goal:
    // beyond reach_distance_m (0.3 m here) but within stalled_reach_distance_m. While the head
    // has not stood still for stalled_s it keeps navigating; once it has, the transition starts.
    let mut a = ready(Params {
        reach_distance_m: 0.3,
        stalled_reach_distance_m: 0.7,
        stalled_s: 2.0,
        stalled_tolerance_m: 0.03,
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let step = step_placing_the_goal_0_6_m_away;
    let at = |k: u32| 1.0 + 0.12 * f64::from(k);
    // Still since t = 1.0, but not for 2 s yet (the last step is at t = 2.92).
    for k in 1..=16 {
        assert!(!step(&mut a, at(k)), "at {}: {}", at(k), a.detail());
        assert_eq!(a.phase(), Phase::Navigating);
    }
    // A step of 0.1 m at t = 2.95 and back at t = 3.04: the robot was walking, the clock
    // restarts. Still again for less than 2 s until t = 4.96, then for more.
    let mut moved = PoseStamped::default();
    moved.header.frame_id = "world".into();
    moved.header.stamp = stamp(2.95);
    moved.pose = pose(0.1, 0.0, 1.2);
    a.on_head_pose(&moved, 2.95).unwrap();
    for k in 17..=33 {
        assert!(!step(&mut a, at(k)), "at {}: {}", at(k), a.detail());
        assert_eq!(a.phase(), Phase::Navigating);
    }
    assert!(step(&mut a, at(34)), "{}", a.detail());
    assert_eq!(a.phase(), Phase::Transition, "{}", a.detail());
    // Reaching gives no targets (its IK cannot reach the goal from here): after
    // transition_timeout_s the delivery navigates on instead of failing, and tries again only
    // after standing still for another stalled_s.
    let timeout_s = a.params().transition_timeout_s;
    let mut k = 35;
    while at(k) <= at(34) + timeout_s {
        a.tick(at(k), stamp(at(k)));
        assert_eq!(a.phase(), Phase::Transition, "at {}: {}", at(k), a.detail());
        k += 1;
    }
    a.tick(at(k), stamp(at(k)));
    assert_eq!(a.phase(), Phase::Navigating, "{}", a.detail());
    assert!(
        a.detail().contains("reaching gave no targets"),
        "{}",
        a.detail()
    );
    let retry_from = at(k);
    let mut retried = None;
    for k in k + 1..k + 40 {
        if step(&mut a, at(k)) {
            retried = Some(at(k));
            break;
        }
    }
    let retried = retried.expect("a second try after standing still again");
    assert!(retried - retry_from >= 2.0, "{retry_from} {retried}");
    // The try's time does not count as the goal going unseen (neither the track nor the reach
    // camera is followed during a transition): with placed_goal_memory_s shorter than
    // transition_timeout_s, a refused try navigates on instead of stopping for a lost track.
    let mut short = ready(Params {
        reach_distance_m: 0.3,
        stalled_reach_distance_m: 0.7,
        stalled_s: 2.0,
        placed_goal_memory_s: 3.0,
        ..params()
    });
    assert!(short.params().transition_timeout_s > 3.0);
    short.on_goal(&goal(1.0), 1.0).unwrap();
    let mut k = 1;
    while !step(&mut short, at(k)) {
        k += 1;
        assert!(k < 100, "{}", short.detail());
    }
    while short.phase() == Phase::Transition {
        k += 1;
        short.tick(at(k), stamp(at(k)));
    }
    assert_eq!(short.phase(), Phase::Navigating, "{}", short.detail());
    let later = at(k) + 0.5;
    short.tick(later, stamp(later));
    assert_eq!(short.phase(), Phase::Navigating, "{}", short.detail());
    // A transition within reach_distance_m that reaching does not answer still fails.
    let mut near = ready(Params {
        reach_distance_m: 0.7,
        ..params()
    });
    near.on_goal(&goal(1.0), 1.0).unwrap();
    assert!(step(&mut near, at(1)));
    let mut k = 2;
    while near.phase() == Phase::Transition && k < 200 {
        near.tick(at(k), stamp(at(k)));
        k += 1;
    }
    assert_eq!(near.phase(), Phase::Failed, "{}", near.detail());

    // Off (stalled_reach_distance_m at most reach_distance_m): it waits for navigation.
    let mut off = ready(Params {
        reach_distance_m: 0.3,
        stalled_reach_distance_m: 0.0,
        ..params()
    });
    off.on_goal(&goal(1.0), 1.0).unwrap();
    for k in 1..=50 {
        assert!(!step(&mut off, at(k)));
    }
    assert_eq!(off.phase(), Phase::Navigating);
}

fn navigation_goal(x: f64, y: f64, z: f64) -> msgs::geometry_msgs::msg::PointStamped {
    let mut g = msgs::geometry_msgs::msg::PointStamped::default();
    g.header.frame_id = "world".into();
    g.point.x = x;
    g.point.y = y;
    g.point.z = z;
    g
}

/// One tick at `t` with navigation's goal at `point`, fresh sensors and a visible track.
fn navigation_step(a: &mut Arbiter, (x, y, z): (f64, f64, f64), t: f64) {
    a.on_navigation_goal(&navigation_goal(x, y, z), t).unwrap();
    feed_sensors(a, t);
    track(a, true, t);
    a.tick(t, stamp(t));
}

#[test]
fn navigation_goal_places_a_goal_the_reach_camera_never_sees() {
    // A high shelf: the reach camera (looking down) never sees the goal, no transfer places it;
    // navigation's 3D point does, and within reach it goes to reaching as a world point.
    let mut a = ready(Params {
        reach_distance_m: 0.6,
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    a.drain_effects();
    // Before the tracker answered this goal, a point is from an earlier query: ignored.
    a.on_navigation_goal(&navigation_goal(5.0, 0.0, 1.4), 1.0)
        .unwrap();
    let mut t = 1.05;
    feed_sensors(&mut a, t);
    a.tick(t, stamp(t));
    assert_eq!(a.goal_world(), None);
    track(&mut a, true, t);
    // Far away: placed, still navigating.
    t += 0.05;
    a.on_navigation_goal(&navigation_goal(1.5, 0.0, 1.4), t)
        .unwrap();
    feed_sensors(&mut a, t);
    a.tick(t, stamp(t));
    assert_eq!(a.phase(), Phase::Navigating, "{}", a.detail());
    assert_eq!(a.goal_world(), Some(Point3::new(1.5, 0.0, 1.4)));
    // Within reach_distance_m (0.6 m), but 1.4 m high: the raised arm reaches only
    // high_goal_reach_distance_m (0.4 m) far, so it walks on.
    t += 0.2;
    navigation_step(&mut a, (0.5, 0.1, 1.4), t);
    assert_eq!(a.phase(), Phase::Navigating, "{}", a.detail());
    // A goal as far but at table height is within reach.
    let mut low = ready(Params {
        reach_distance_m: 0.6,
        ..params()
    });
    low.on_goal(&goal(1.0), 1.0).unwrap();
    feed_sensors(&mut low, 1.05);
    low.tick(1.05, stamp(1.05));
    track(&mut low, true, 1.05);
    navigation_step(&mut low, (0.5, 0.1, 0.8), t);
    assert_eq!(low.phase(), Phase::Transition, "{}", low.detail());
    // Closer, refined by navigation: within reach, out of view -> reaching in world.
    t += 0.2;
    navigation_step(&mut a, (0.35, 0.1, 1.4), t);
    assert_eq!(a.phase(), Phase::Transition, "{}", a.detail());
    match &a.drain_effects()[..] {
        [Effect::ReachingGoal(g)] => {
            assert_eq!(g.header.frame_id, "world");
            assert_eq!((g.point.x, g.point.y, g.point.z), (0.35, 0.1, 1.4));
        }
        other => panic!("{other:?}"),
    }
    // A point in another frame is dropped with its reason.
    let mut bad = navigation_goal(0.5, 0.1, 1.4);
    bad.header.frame_id = "odom".into();
    assert!(a.on_navigation_goal(&bad, t).is_err());
    let nan = navigation_goal(f64::NAN, 0.1, 1.4);
    assert!(a.on_navigation_goal(&nan, t).is_err());
}

#[test]
fn the_transfer_puts_each_camera_where_it_was_when_its_image_was_taken() {
    // The track's image is older than the reach image and the robot walked 0.2 m between them:
    // the navigation camera's pose in the reach camera's frame carries that motion.
    let mut a = ready(params());
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let t = 1.3;
    let mut head = PoseStamped::default();
    head.header.frame_id = "world".into();
    head.header.stamp = stamp(t);
    head.pose = pose(0.2, 0.0, 1.2);
    a.on_head_pose(&head, t).unwrap();
    a.on_reach_color(image("rgb8", t), t).unwrap();
    a.on_reach_depth(image("32FC1", t), t).unwrap();
    let job = a.transfer_job(t).expect("a transfer is due");
    // The reach camera looks along head x (optical z); it moved 0.2 m forward, so the nav camera
    // of the older image is 0.2 m behind it: optical z = -0.2.
    let offset = job.nav_in_reach.translation.vector;
    assert!(
        (offset - Vector3::new(0.0, 0.0, -0.2)).norm() < 1e-9,
        "{offset}"
    );
}

#[test]
fn a_placed_goal_out_of_view_survives_a_lost_track_for_placed_goal_memory_s() {
    let mut a = ready(Params {
        reach_distance_m: 0.3,
        placed_goal_memory_s: 4.0,
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let mut now = 1.05;
    track(&mut a, true, now);
    a.on_navigation_goal(&navigation_goal(2.0, 0.0, 1.4), now + 0.01)
        .unwrap();
    feed_sensors(&mut a, now);
    a.tick(now, stamp(now));
    assert_eq!(a.goal_world(), Some(Point3::new(2.0, 0.0, 1.4)));
    let lost_from = now;
    while a.phase() == Phase::Navigating && now < 10.0 {
        now += DT;
        track(&mut a, false, now);
        feed_sensors(&mut a, now);
        a.tick(now, stamp(now));
    }
    assert_eq!(a.phase(), Phase::Stopped, "{}", a.detail());
    let lost_s = now - lost_from;
    assert!(
        (lost_s - 4.0).abs() < 2.0 * DT,
        "stopped after {lost_s} s, not after placed_goal_memory_s"
    );
    assert!(a.detail().starts_with("track lost for"), "{}", a.detail());
}

#[test]
fn a_track_older_than_the_head_history_is_not_transferred_while_walking() {
    // The tracker lost the goal long ago: its last image's camera pose is unknown, and the ray
    // placed from the current pose would hit the wrong surface.
    let mut a = ready(params());
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let mut now = 1.0;
    let mut head = PoseStamped::default();
    head.header.frame_id = "world".into();
    while now < 5.0 {
        now += 0.05;
        head.header.stamp = stamp(now);
        head.pose = pose(0.1 * (now - 1.0), 0.0, 1.2);
        a.on_head_pose(&head, now).unwrap();
    }
    a.on_reach_color(image("rgb8", now), now).unwrap();
    a.on_reach_depth(image("32FC1", now), now).unwrap();
    assert!(a.transfer_job(now).is_none());
    // Standing still the whole time, the old image's pose is the current one.
    let mut b = ready(params());
    b.on_goal(&goal(1.0), 1.0).unwrap();
    let mut now = 1.0;
    while now < 5.0 {
        now += 0.05;
        head.header.stamp = stamp(now);
        head.pose = pose(0.0, 0.0, 1.2);
        b.on_head_pose(&head, now).unwrap();
    }
    b.on_reach_color(image("rgb8", now), now).unwrap();
    b.on_reach_depth(image("32FC1", now), now).unwrap();
    assert!(b.transfer_job(now).is_some());
}

#[test]
fn a_transfer_half_a_pixel_outside_the_reach_image_is_sent_on_its_border_pixel() {
    // depth_ray put a goal at the reach image's edge at -0.03 (inside the border pixel, whose
    // centre is 0); reaching takes pixels from 0 up and dropped it, and the delivery failed.
    let mut a = ready(Params {
        reach_distance_m: 1.0, // the fixture's edge pixel is 0.68 m away
        ..params()
    });
    a.on_goal(&goal(1.0), 1.0).unwrap();
    a.drain_effects();
    let now = 1.1;
    feed_sensors(&mut a, now);
    transfer_ok(&mut a, (-0.03, 23.5), now);
    assert_eq!(a.phase(), Phase::Transition, "{}", a.detail());
    match &a.drain_effects()[..] {
        [Effect::ReachingGoal(g)] => {
            assert_eq!((g.point.x, g.point.y), (0.0, 23.5));
            assert!(node_runtime::drops::check_pixel(g.point.x, g.point.y, W, H).is_ok());
        }
        other => panic!("{other:?}"),
    }
    // A transfer further outside is not in the image: nothing is placed or sent.
    let mut b = ready(Params {
        reach_distance_m: 1.0,
        ..params()
    });
    b.on_goal(&goal(1.0), 1.0).unwrap();
    b.drain_effects();
    feed_sensors(&mut b, now);
    transfer_ok(&mut b, (-20.0, 23.5), now);
    assert_eq!(b.phase(), Phase::Navigating, "{}", b.detail());
    assert_eq!(b.goal_world(), None);
    assert!(b.drain_effects().is_empty());
}

#[test]
fn a_transfer_pairs_the_reach_color_with_the_depth_of_its_own_frame() {
    // Color and depth arrive one after the other: the newest color's depth may not be here
    // yet, and the newest depth may be a frame older. The transfer takes one frame.
    let mut a = ready(params());
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let now = 1.5;
    for t in [1.4, 1.45, 1.5] {
        head_pose_at(&mut a, t);
    }
    track(&mut a, true, now);
    a.on_reach_depth(depth_image("32FC1", 1.4, 0.9), 1.4)
        .unwrap();
    a.on_reach_color(image("rgb8", 1.45), 1.45).unwrap();
    a.on_reach_depth(depth_image("32FC1", 1.45, 0.5), 1.46)
        .unwrap();
    a.on_reach_color(image("rgb8", 1.5), 1.5).unwrap(); // its depth is still on the way
    let job = a.transfer_job(now).expect("a transfer of the 1.45 s frame");
    assert!(
        job.depth.metres.iter().all(|&d| d == 0.5),
        "the depth of the color's frame"
    );
    a.on_transfer_result(
        job.id,
        Ok(Transferred {
            pixel: (31.5, 23.5),
            inliers: 20,
            matches: 30,
        }),
        0.01,
        now,
    );
    let effects = a.drain_effects();
    assert!(
        effects
            .iter()
            .any(|e| matches!(e, Effect::ReachingGoal(g) if g.header.stamp == stamp(1.45))),
        "reaching/goal refers to the paired frame: {effects:?}"
    );

    // A color whose depth never comes (stamps 20 ms apart, tolerance 5 ms): no transfer from it.
    let mut b = ready(params());
    b.on_goal(&goal(1.0), 1.0).unwrap();
    head_pose_at(&mut b, now);
    track(&mut b, true, now);
    b.on_reach_color(image("rgb8", 1.5), 1.5).unwrap();
    b.on_reach_depth(depth_image("32FC1", 1.48, 0.5), 1.5)
        .unwrap();
    assert!(b.transfer_job(now).is_none());
}

#[test]
fn a_transfer_that_jumps_away_from_the_placed_goal_is_believed_only_once_it_has_held() {
    // The ray through a small goal missed it and met the floor behind: one transfer's placement
    // jumps by more than placement_max_jump_m. It neither moves the goal nor starts a transition
    // until placements there have agreed for placement_jump_confirm_s.
    let p = params();
    let confirm_s = p.placement_jump_confirm_s;
    let mut a = ready(p);
    a.on_goal(&goal(1.0), 1.0).unwrap();
    let far_depth_m = 1.5;
    let see = |a: &mut Arbiter, pixel: (f64, f64), now: f64| {
        head_pose_at(a, now);
        track(a, true, now);
        a.on_reach_color(image("rgb8", now), now).unwrap();
        a.on_reach_depth(depth_image("32FC1", now, far_depth_m), now)
            .unwrap();
        transfer_ok(a, pixel, now);
        a.tick(now, stamp(now));
    };
    // The centre pixel at 1.5 m: placed 1.6 m ahead of the head, out of reach.
    see(&mut a, (31.5, 23.5), 1.2);
    let placed = a.goal_world().unwrap();
    assert!(
        (placed - Point3::new(1.6, 0.0, 1.2)).norm() < 1e-6,
        "{placed}"
    );
    // The bottom row at the same depth: 0.7 m lower.
    let jumped = (31.5, 47.0);
    see(&mut a, jumped, 1.4);
    assert_eq!(a.phase(), Phase::Navigating);
    assert_eq!(a.goal_world(), Some(placed), "{}", a.detail());
    assert!(a.detail().contains("not believed"), "{}", a.detail());
    assert_eq!(a.counters().placements_refused, 1);
    see(&mut a, jumped, 1.4 + confirm_s / 2.0);
    assert_eq!(a.goal_world(), Some(placed));
    see(&mut a, jumped, 1.4 + confirm_s + 0.1);
    let moved = a.goal_world().unwrap();
    assert!((moved - placed).norm() > 0.6, "held for confirm_s: {moved}");
    assert_eq!(a.counters().placements_refused, 2);
}
