//! Figures of the reaching IK: a grid of world goals in front of the G1 (stand posture), solved
//! from the same state as the node does; prints how many are reached, residuals, iterations,
//! foot drift and solve time. `cargo run --release -p reaching --example reach_grid`

use std::sync::Arc;

use ik::Configuration;
use kinematics::{Base, G1_MOTOR_JOINT_NAMES};
use msgs::geometry_msgs::msg::{Point, PointStamped, Pose, PoseStamped};
use msgs::sensor_msgs::msg::JointState;
use msgs::std_msgs::msg::Header;
use nalgebra::{Isometry3, Point3};
use reaching::{load_model, GoalOutcome, Params, Reacher};

fn percentile(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    values[((values.len() - 1) as f64 * p).round() as usize]
}

fn main() -> anyhow::Result<()> {
    let model = Arc::new(load_model("")?);
    let q = ik::g1::stand_posture(&model)?;
    let pelvis = Isometry3::translation(0.0, 0.0, ik::g1::STAND_PELVIS_HEIGHT_M);
    let robot = Configuration::new(model.clone(), Base::Floating, pelvis, q)?;
    let head = *robot.frame_pose(model.link("head_link")?);
    let joints = JointState {
        name: G1_MOTOR_JOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        position: ik::g1::stand_posture_motor_order().to_vec(),
        ..Default::default()
    };
    let head_pose = PoseStamped {
        header: Header {
            frame_id: "world".into(),
            ..Default::default()
        },
        pose: Pose::from_isometry(&head),
    };
    // Forward 0.2..0.5 m, sideways ±0.35 m, height 0.7..1.2 m (pelvis at 0.79 m).
    let mut goals = Vec::new();
    for ix in 0..4 {
        for iy in 0..8 {
            for iz in 0..6 {
                goals.push(Point3::new(
                    0.2 + 0.1 * f64::from(ix),
                    -0.35 + 0.1 * f64::from(iy),
                    0.7 + 0.1 * f64::from(iz),
                ));
            }
        }
    }
    let (mut times_ms, mut residuals_mm, mut iterations) = (Vec::new(), Vec::new(), Vec::new());
    let mut unreachable = 0;
    for goal in &goals {
        // A fresh reacher per goal: every goal is planned from the measured stand state.
        let mut reacher = Reacher::new(Params::default(), model.clone())?;
        reacher
            .on_joint_state(&joints, 0.0)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        reacher
            .on_head_pose(&head_pose, 0.0)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let message = PointStamped {
            header: Header {
                frame_id: "world".into(),
                ..Default::default()
            },
            point: Point {
                x: goal.x,
                y: goal.y,
                z: goal.z,
            },
        };
        let started = std::time::Instant::now();
        let outcome = reacher.on_goal(&message, 0.0);
        times_ms.push(started.elapsed().as_secs_f64() * 1e3);
        match outcome {
            Ok(GoalOutcome::Planned {
                residual_m,
                iterations: n,
                ..
            }) => {
                residuals_mm.push(residual_m * 1e3);
                iterations.push(n as f64);
            }
            Ok(GoalOutcome::Unreachable { .. }) => unreachable += 1,
            Ok(GoalOutcome::Kept { .. }) => {}
            Err(why) => println!("goal {goal:?} rejected: {why}"),
        }
    }
    println!(
        "{} goals: {} reached, {unreachable} unreachable (reach_tolerance_m {}, max_foot_drift_m {})",
        goals.len(),
        residuals_mm.len(),
        Params::default().reach_tolerance_m,
        Params::default().max_foot_drift_m
    );
    println!(
        "reached: residual median {:.2} mm, p90 {:.2} mm; iterations median {:.0}, p90 {:.0}",
        percentile(&mut residuals_mm, 0.5),
        percentile(&mut residuals_mm, 0.9),
        percentile(&mut iterations, 0.5),
        percentile(&mut iterations, 0.9)
    );
    println!(
        "goal handling (resolve + IK + plan), all goals: median {:.2} ms, p90 {:.2} ms, max {:.2} ms",
        percentile(&mut times_ms, 0.5),
        percentile(&mut times_ms, 0.9),
        percentile(&mut times_ms, 1.0)
    );
    Ok(())
}
