//! Behaviour of the IK on the G1 of this repository.
use std::sync::Arc;

use ik::*;
use kinematics::{Base, Model, G1_MOTOR_JOINT_NAMES};
use nalgebra::{DVector, Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};

const URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");

fn g1() -> Arc<Model> {
    Arc::new(
        Model::from_urdf_file(URDF)
            .unwrap()
            .with_joint_order(&G1_MOTOR_JOINT_NAMES)
            .unwrap(),
    )
}

fn standing(model: &Arc<Model>, base: Base) -> Configuration {
    let q = g1::stand_posture(model).unwrap();
    Configuration::new(
        model.clone(),
        base,
        Isometry3::translation(0.0, 0.0, g1::STAND_PELVIS_HEIGHT_M),
        q,
    )
    .unwrap()
}

fn holds(configuration: &Configuration) -> Vec<FrameTask> {
    [
        (g1::LEFT_FOOT_FRAME, 10.0, 1.0),
        (g1::RIGHT_FOOT_FRAME, 10.0, 1.0),
        (g1::PELVIS_FRAME, 0.2, 0.5),
    ]
    .iter()
    .map(|&(name, p, o)| {
        let frame = configuration.frame(name).unwrap();
        FrameTask::new(frame, *configuration.frame_pose(frame), p, o).with_lm_damping(0.1)
    })
    .collect()
}

#[test]
fn reachable_hand_targets_converge_and_joints_stay_within_limits() {
    let model = g1();
    let start = standing(&model, Base::Floating);
    let hold = holds(&start);
    let tasks: Vec<&dyn Task> = hold.iter().map(|t| t as &dyn Task).collect();
    let limit = ConfigurationLimit::default();
    let hand = start.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    let mut converged = 0;
    for _ in 0..20 {
        // A target made by a random left-arm configuration: reachable by construction.
        let mut q = start.q().clone();
        for dof in 15..22 {
            let l = model.dof_joint(dof).limits.unwrap();
            q[dof] = rng.gen_range(l.lower..=l.upper);
        }
        let mut reference = start.clone();
        reference.set(*start.base(), &q).unwrap();
        let goal = FrameTask::new(hand, *reference.frame_pose(hand), 1.0, 1.0).with_lm_damping(0.1);
        let solution = solve_to_tolerance(
            &start,
            std::slice::from_ref(&goal),
            &tasks,
            &[&limit],
            &SolveOptions::default(),
        )
        .unwrap();
        assert!(solution.configuration.within_limits());
        if solution.status == IkStatus::Converged {
            converged += 1;
            let (p, o) = goal.residuals(&solution.configuration);
            assert!(
                p <= 1e-3 && o <= 1e-2,
                "converged but residual {p} m, {o} rad"
            );
        }
    }
    assert!(
        converged >= 18,
        "only {converged}/20 reachable targets converged"
    );
}

#[test]
fn a_target_3_m_away_is_reported_unreachable_with_the_best_pose_inside_limits() {
    let model = g1();
    let start = standing(&model, Base::Floating);
    let hold = holds(&start);
    let tasks: Vec<&dyn Task> = hold.iter().map(|t| t as &dyn Task).collect();
    let limit = ConfigurationLimit::default();
    let hand = start.frame(g1::RIGHT_HAND_TRACK_FRAME).unwrap();
    let target = Isometry3::translation(3.0, -0.5, 1.0);
    let goal = FrameTask::new(hand, target, 1.0, 0.0).with_lm_damping(0.1);
    let solution =
        solve_to_tolerance(&start, &[goal], &tasks, &[&limit], &SolveOptions::default()).unwrap();
    match solution.status {
        IkStatus::Unreachable { residual_m, .. } => {
            assert!(residual_m > 1.0, "residual {residual_m}");
            assert!((residual_m - solution.position_residual_m).abs() < 1e-12);
        }
        other => panic!("expected Unreachable, got {other:?}"),
    }
    assert!(solution.configuration.within_limits());
    // The best pose is no worse than the start.
    let start_distance =
        (start.frame_pose(hand).translation.vector - target.translation.vector).norm();
    assert!(solution.position_residual_m < start_distance);
}

/// A floating-base configuration with each joint at its upper limit (less 1 mm) three times in ten,
/// elsewhere in its range: limits are active in the steps from it.
fn near_limits(model: &Arc<Model>, rng: &mut rand::rngs::StdRng) -> Configuration {
    let q = DVector::from_iterator(
        model.dof_count(),
        (0..model.dof_count()).map(|d| {
            let l = model.dof_joint(d).limits.unwrap();
            if rng.gen_bool(0.3) {
                l.upper - 1e-3
            } else {
                rng.gen_range(l.lower..=l.upper)
            }
        }),
    );
    Configuration::new(
        model.clone(),
        Base::Floating,
        Isometry3::translation(0.0, 0.0, 0.8),
        q,
    )
    .unwrap()
}

#[test]
fn fast_qp_paths_give_the_clarabel_solution() {
    let model = g1();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let limit = ConfigurationLimit::default();
    let velocity = VelocityLimit::from_model(&model);
    let collision = g1::hand_thigh_collision_limit(&model).unwrap();
    let mut compared = 0;
    for _ in 0..40 {
        // Joints near their limits and far targets, so that limits are active.
        let configuration = near_limits(&model, &mut rng);
        let hand = configuration.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
        let target = Isometry3::from_parts(
            Translation3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(0.0..1.5),
            ),
            UnitQuaternion::from_euler_angles(
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-1.5..1.5),
                0.0,
            ),
        );
        let goal = FrameTask::new(hand, target, 1.0, 0.5).with_lm_damping(0.1);
        let tasks: Vec<&dyn Task> = vec![&goal];
        let limits: Vec<&dyn Limit> = vec![&limit, &velocity, &collision];
        let dt_s = 0.02;
        let fast = solve_ik(&configuration, &tasks, &limits, dt_s, 1e-3).unwrap();
        let reference =
            solve_ik_with_clarabel(&configuration, &tasks, &limits, dt_s, 1e-3).unwrap();
        // Same optimum: the fast step satisfies every row, is no worse than clarabel's (whose
        // interior-point tolerance leaves it slightly off), and lies next to it.
        let (fast_dq, reference_dq) = (&fast * dt_s, &reference * dt_s);
        let mut hessian =
            nalgebra::DMatrix::identity(configuration.nv(), configuration.nv()) * 1e-3;
        let mut linear = DVector::zeros(configuration.nv());
        goal.add_to_objective(&configuration, &mut hessian, &mut linear)
            .unwrap();
        let objective = |x: &DVector<f64>| 0.5 * x.dot(&(&hessian * x)) + linear.dot(x);
        let mut reference_violation: f64 = 0.0;
        for l in &limits {
            if let Some((g, h)) = l.inequalities(&configuration, dt_s).unwrap() {
                reference_violation = reference_violation.max((g * &reference_dq - h).max());
            }
        }
        assert!(
            // Clarabel's gap tolerance is 1e-7 (relative): closer than that is the same optimum.
            objective(&fast_dq) <= objective(&reference_dq) + 1e-7 * (1.0 + objective(&reference_dq).abs()),
            "fast step is worse than clarabel's: {} vs {}, clarabel violation {reference_violation}",
            objective(&fast_dq),
            objective(&reference_dq)
        );
        for l in &limits {
            if let Some((g, h)) = l.inequalities(&configuration, dt_s).unwrap() {
                assert!(
                    (g * &fast_dq - h).max() <= 1e-9,
                    "fast step violates a limit row"
                );
            }
        }
        let difference = (&fast_dq - &reference_dq).amax();
        assert!(
            difference < 1e-3,
            "step differs from clarabel's by {difference}"
        );
        compared += 1;
    }
    assert_eq!(compared, 40);
    assert!(solver_statistics().clarabel_solves >= 40);
}

#[test]
fn velocity_limits_bound_every_step() {
    let model = g1();
    let configuration = standing(&model, Base::Fixed);
    let hand = configuration.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let goal = FrameTask::new(hand, Isometry3::translation(0.5, 0.6, 1.2), 1.0, 0.0);
    let tasks: Vec<&dyn Task> = vec![&goal];
    let velocity = VelocityLimit::from_model(&model);
    let dt_s = 0.005;
    let v = solve_ik(
        &configuration,
        &tasks,
        &[&ConfigurationLimit::default(), &velocity],
        dt_s,
        1e-3,
    )
    .unwrap();
    assert_eq!(v.len(), 29);
    for dof in 0..29 {
        assert!(
            v[dof].abs() <= velocity.max_velocity[dof] * (1.0 + 1e-6),
            "joint {dof}: {} rad/s",
            v[dof]
        );
    }
    assert!(
        v.amax() > 0.5 * velocity.max_velocity.min(),
        "the step should use the speed it is allowed"
    );
}

#[test]
fn collision_avoidance_keeps_the_hand_off_the_thigh() {
    let model = g1();
    let start = standing(&model, Base::Fixed);
    let collision = g1::hand_thigh_collision_limit(&model).unwrap();
    let thigh = start.frame("left_hip_roll_link").unwrap();
    // Target: the middle of the left thigh capsule.
    let target = start.frame_pose(thigh) * nalgebra::Point3::new(0.02, 0.0, -0.1);
    let hand = start.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let goal = FrameTask::new(
        hand,
        Isometry3::translation(target.x, target.y, target.z),
        1.0,
        0.0,
    );
    let with = solve_to_tolerance(
        &start,
        std::slice::from_ref(&goal),
        &[],
        &[&ConfigurationLimit::default(), &collision],
        &SolveOptions::default(),
    )
    .unwrap();
    let (a, b) = &collision.pairs[0];
    let (distance, ..) = CollisionAvoidanceLimit::pair_distance(&with.configuration, a, b);
    // The constraint lets the gap shrink by a fraction of the margin each step: never below 0 (contact).
    assert!(distance > 0.0, "hand and thigh overlap: {distance} m");
    assert!(!matches!(with.status, IkStatus::Converged));
    let without = solve_to_tolerance(
        &start,
        &[goal],
        &[],
        &[&ConfigurationLimit::default()],
        &SolveOptions::default(),
    )
    .unwrap();
    let (distance_without, ..) =
        CollisionAvoidanceLimit::pair_distance(&without.configuration, a, b);
    assert!(
        distance_without < 0.0,
        "without the limit the hand goes into the thigh"
    );
}

#[test]
fn segment_distance_handles_parallel_crossing_and_degenerate_segments() {
    let z = Vector3::zeros();
    let (p, q) = closest_points_between_segments(
        &z,
        &Vector3::x(),
        &Vector3::new(0.5, 1.0, 0.0),
        &Vector3::new(0.5, 1.0, 1.0),
    );
    assert!(
        (p - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-12
            && (q - Vector3::new(0.5, 1.0, 0.0)).norm() < 1e-12
    );
    let (p, q) = closest_points_between_segments(
        &z,
        &Vector3::x(),
        &Vector3::new(0.0, 1.0, 0.0),
        &Vector3::new(1.0, 1.0, 0.0),
    );
    assert!(((p - q).norm() - 1.0).abs() < 1e-12);
    let (p, q) = closest_points_between_segments(
        &z,
        &z,
        &Vector3::new(2.0, 1.0, 0.0),
        &Vector3::new(3.0, 1.0, 0.0),
    );
    assert!(p == z && (q - Vector3::new(2.0, 1.0, 0.0)).norm() < 1e-12);
}

/// Central differences of each task's error along every velocity direction against its Jacobian.
#[test]
fn task_jacobians_match_finite_differences() {
    let model = g1();
    let mut configuration = standing(&model, Base::Floating);
    let mut q = configuration.q().clone();
    q[17] += 0.4;
    q[19] -= 0.3;
    let base = Isometry3::from_parts(
        Translation3::new(0.1, -0.2, 0.8),
        UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7),
    );
    configuration.set(base, &q).unwrap();
    let hand = configuration.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let torso = configuration.frame("torso_link").unwrap();
    let frame = FrameTask::new(
        hand,
        Isometry3::from_parts(
            Translation3::new(0.3, 0.3, 1.0),
            UnitQuaternion::from_euler_angles(1.0, 0.5, -2.0),
        ),
        1.0,
        1.0,
    );
    let orientation = OrientationTask::new(
        torso,
        UnitQuaternion::from_euler_angles(-0.5, 0.3, 2.5),
        1.0,
    );
    let com = ComTask::new(Vector3::new(0.0, 0.0, 0.5), 1.0);
    let posture = PostureTask::new(g1::stand_posture(&model).unwrap(), 1.0);
    let tasks: Vec<(&str, &dyn Task)> = vec![
        ("frame", &frame),
        ("orientation", &orientation),
        ("com", &com),
        ("posture", &posture),
    ];
    let step = 1e-6;
    for (name, task) in tasks {
        let jacobian = task.jacobian(&configuration).unwrap();
        for k in 0..configuration.nv() {
            let mut v = DVector::zeros(configuration.nv());
            v[k] = 1.0;
            let plus = task
                .error(&configuration.integrate(&v, step).unwrap())
                .unwrap();
            let minus = task
                .error(&configuration.integrate(&v, -step).unwrap())
                .unwrap();
            let numeric = (plus - minus) / (2.0 * step);
            let error = (jacobian.column(k) - numeric).amax();
            assert!(error < 1e-5, "{name} column {k}: {error}");
        }
    }
}

#[test]
fn cli_answers_every_line_and_reports_bad_ones() {
    let input = format!(
        "{}\n{}\nnot json\n{}\n",
        r#"{"id": "ok", "start": {"base": {"position": [0, 0, 0.79]}}, "targets": [{"frame": "left_hand_track", "position": [0.3, 0.25, 0.9]}], "hold": [{"frame": "left_ankle_roll_link", "position_cost": 10}]}"#,
        r#"{"id": "far", "floating_base": false, "targets": [{"frame": "left_hand_track", "position": [3.0, 0.0, 0.0]}]}"#,
        r#"{"targets": [{"frame": "no_such_frame", "position": [0, 0, 0]}]}"#,
    );
    let mut out = Vec::new();
    let summary = cli::run_ik(std::path::Path::new(URDF), input.as_bytes(), &mut out).unwrap();
    assert_eq!(
        summary,
        cli::RunSummary {
            lines: 4,
            errors: 2
        }
    );
    let answers: Vec<serde_json::Value> = String::from_utf8(out)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), 4);
    assert_eq!(answers[0]["status"], "converged");
    assert!(answers[0]["position_residual_m"].as_f64().unwrap() <= 1e-3);
    assert_eq!(answers[0]["within_limits"], true);
    assert_eq!(answers[1]["status"], "unreachable");
    assert!(answers[2]["error"].as_str().unwrap().contains("parsing"));
    assert!(answers[3]["error"]
        .as_str()
        .unwrap()
        .contains("no_such_frame"));
}

#[test]
fn a_joint_range_limit_keeps_a_joint_inside_a_narrower_range_than_the_model() {
    // The left hand pulled 1 m down and forward: the waist would pitch far; limited to ±0.2 rad it
    // stays inside, and a joint started outside the range only moves back towards it.
    let model = g1();
    let start = standing(&model, Base::Fixed);
    let waist_pitch = model.dof_index("waist_pitch_joint").unwrap();
    let hand = start.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let target = Isometry3::from_parts(
        Translation3::from(
            start.frame_pose(hand).translation.vector + Vector3::new(0.6, 0.0, -0.5),
        ),
        start.frame_pose(hand).rotation,
    );
    let goal = FrameTask::new(hand, target, 1.0, 0.0).with_lm_damping(0.1);
    let solve = |start: &Configuration, limits: &[&dyn Limit]| {
        solve_to_tolerance(
            start,
            std::slice::from_ref(&goal),
            &[],
            limits,
            &SolveOptions::default(),
        )
        .unwrap()
        .configuration
    };
    let model_limit = ConfigurationLimit::default();
    let free = solve(&start, &[&model_limit]);
    assert!(
        free.q()[waist_pitch] > 0.25,
        "unlimited, the waist pitches {:.3}",
        free.q()[waist_pitch]
    );
    let range = JointRangeLimit::new(vec![(waist_pitch, -0.2, 0.2)]);
    let limited = solve(&start, &[&model_limit, &range]);
    assert!(
        limited.q()[waist_pitch].abs() <= 0.2 + 1e-6,
        "{:.4}",
        limited.q()[waist_pitch]
    );
    let mut outside = start.clone();
    let mut q = start.q().clone();
    q[waist_pitch] = 0.35;
    outside.set(*start.base(), &q).unwrap();
    let back = solve(&outside, &[&model_limit, &range]);
    assert!(
        back.q()[waist_pitch] <= 0.35 + 1e-6,
        "moved further out: {:.4}",
        back.q()[waist_pitch]
    );
}

/// Fixed-base left-hand targets made by random configurations of the hand's chain (waist and
/// arm), each paired with its witness.
fn witness_targets(
    model: &Arc<Model>,
    start: &Configuration,
    seed: u64,
    count: usize,
) -> Vec<Isometry3<f64>> {
    let hand = start.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let mut q = start.q().clone();
            for dof in 12..22 {
                let l = model.dof_joint(dof).limits.unwrap();
                q[dof] = rng.gen_range(l.lower..=l.upper);
            }
            let mut witness = start.clone();
            witness.set(*start.base(), &q).unwrap();
            *witness.frame_pose(hand)
        })
        .collect()
}

#[test]
fn a_posture_task_does_not_hold_the_goal_off_its_target() {
    // Goal + posture (cost 1e-2) towards the start: their weighted optimum lies about a millimetre
    // off the target, so one weighting throughout cannot meet a 0.1 mm tolerance; goals first near
    // the goal does, with the posture still pulling in what the goal leaves free.
    let model = g1();
    let start = standing(&model, Base::Fixed);
    let hand = start.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let posture = PostureTask::new(start.q().clone(), 1e-2);
    let limit = ConfigurationLimit::default();
    let strict = SolveOptions {
        position_tolerance_m: 1e-4,
        orientation_tolerance_rad: 1e-4,
        ..SolveOptions::default()
    };
    let weighted = SolveOptions {
        goal_priority_within_tolerances: 0.0,
        ..strict.clone()
    };
    let (mut first, mut one_weighting) = (0, 0);
    let targets = witness_targets(&model, &start, 21, 30);
    for target in &targets {
        let goal = FrameTask::new(hand, *target, 1.0, 1.0);
        let solve = |options: &SolveOptions| {
            solve_to_tolerance(
                &start,
                std::slice::from_ref(&goal),
                &[&posture],
                &[&limit],
                options,
            )
            .unwrap()
        };
        let a = solve(&strict);
        if a.status == IkStatus::Converged {
            first += 1;
            let (p, o) = goal.residuals(&a.configuration);
            assert!(p <= 1e-4 && o <= 1e-4, "converged at {p} m, {o} rad");
        }
        one_weighting += usize::from(solve(&weighted).status == IkStatus::Converged);
    }
    assert!(first >= 24, "goals first: {first}/30 converged to 0.1 mm");
    assert!(
        one_weighting + 10 <= first,
        "one weighting converged {one_weighting}/30 to 0.1 mm, goals first {first}/30"
    );
}

#[test]
fn restarts_reach_targets_a_single_start_stalls_short_of() {
    let model = g1();
    let start = standing(&model, Base::Fixed);
    let hand = start.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let posture = PostureTask::new(start.q().clone(), 1e-2);
    let limit = ConfigurationLimit::default();
    let options = SolveOptions {
        orientation_tolerance_rad: 1e-3,
        ..SolveOptions::default()
    };
    let single = SolveOptions {
        restarts: 0,
        ..options.clone()
    };
    let (mut with, mut without, mut rescued) = (0, 0, 0);
    for target in witness_targets(&model, &start, 7, 120) {
        let goal = FrameTask::new(hand, target, 1.0, 1.0);
        let solve = |o: &SolveOptions| {
            solve_to_tolerance(
                &start,
                std::slice::from_ref(&goal),
                &[&posture],
                &[&limit],
                o,
            )
            .unwrap()
        };
        let a = solve(&options);
        let b = solve(&single);
        assert!(a.iterations <= options.max_iterations);
        assert!(a.configuration.within_limits());
        with += usize::from(a.status == IkStatus::Converged);
        without += usize::from(b.status == IkStatus::Converged);
        if a.status == IkStatus::Converged && b.status != IkStatus::Converged {
            rescued += 1;
            assert!(a.restarts > 0);
            assert!(
                matches!(b.status, IkStatus::Unreachable { .. }),
                "{:?}",
                b.status
            );
        }
    }
    assert!(
        rescued > 0,
        "no target needed a restart ({without}/120 from one start)"
    );
    assert!(
        with >= 118,
        "{with}/120 reachable targets converged with restarts"
    );
}

#[test]
fn the_reach_bound_proves_far_goals_out_of_reach_and_skips_restarts() {
    let model = g1();
    let start = standing(&model, Base::Fixed);
    let hand = start.frame(g1::LEFT_HAND_TRACK_FRAME).unwrap();
    let shoulder = start.frame("left_shoulder_pitch_link").unwrap();
    let shoulder_m = start.frame_pose(shoulder).translation.vector;
    let far = FrameTask::new(
        hand,
        Isometry3::translation(shoulder_m.x + 1.5, shoulder_m.y, shoulder_m.z),
        1.0,
        0.0,
    );
    assert!(goals_out_of_reach(&start, std::slice::from_ref(&far), 1e-3));
    for target in witness_targets(&model, &start, 3, 50) {
        let near = FrameTask::new(hand, target, 1.0, 1.0);
        assert!(!goals_out_of_reach(
            &start,
            std::slice::from_ref(&near),
            1e-3
        ));
    }
    let limit = ConfigurationLimit::default();
    let solution =
        solve_to_tolerance(&start, &[far], &[], &[&limit], &SolveOptions::default()).unwrap();
    assert!(
        matches!(solution.status, IkStatus::Unreachable { .. }),
        "{:?}",
        solution.status
    );
    assert_eq!(solution.restarts, 0);
}

#[test]
fn box_limited_steps_are_the_clarabel_optimum() {
    // Only bound-type limits: the box active set solves the step; it must be clarabel's optimum.
    let model = g1();
    let mut rng = rand::rngs::StdRng::seed_from_u64(9);
    let limit = ConfigurationLimit::default();
    let velocity = VelocityLimit::from_model(&model);
    let before = solver_statistics().box_qp_steps;
    for _ in 0..40 {
        let configuration = near_limits(&model, &mut rng);
        let hand = configuration.frame(g1::RIGHT_HAND_TRACK_FRAME).unwrap();
        let target = Isometry3::translation(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(0.0..1.5),
        );
        let goal = FrameTask::new(hand, target, 1.0, 0.5).with_lm_damping(0.1);
        let posture = PostureTask::new(DVector::zeros(model.dof_count()), 0.1);
        let tasks: Vec<&dyn Task> = vec![&goal, &posture];
        let limits: Vec<&dyn Limit> = vec![&limit, &velocity];
        let dt_s = 0.02;
        let fast = solve_ik(&configuration, &tasks, &limits, dt_s, 1e-3).unwrap() * dt_s;
        let reference =
            solve_ik_with_clarabel(&configuration, &tasks, &limits, dt_s, 1e-3).unwrap() * dt_s;
        for l in &limits {
            let (g, h) = l.inequalities(&configuration, dt_s).unwrap().unwrap();
            assert!(
                (g * &fast - h).max() <= 1e-9,
                "box step violates a limit row"
            );
        }
        let difference = (&fast - &reference).amax();
        assert!(
            difference < 1e-4,
            "box step differs from clarabel's by {difference}"
        );
    }
    assert!(solver_statistics().box_qp_steps >= before + 40);
}
