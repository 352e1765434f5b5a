//! One tick of the `ik` backend (`KinematicTracker::step`: nine tasks, joint and velocity limits, one QP
//! step) on one thread, following a head that walks and turns while both hands trace circles in front of
//! the chest. Prints the step time (p50/p99/max) and how far the three tracked frames lag their targets
//! (position, p50/p99), the figures of the `ik` controller in nodes/wbc/README.md.
//!
//! `cargo bench -p wbc --bench kinematic_tick`

mod common;

use common::{percentile, workspace};
use ik::kinematics::Model;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::sync::Arc;
use std::time::Instant;
use wbc::g1::JOINT_NAMES;
use wbc::kinematic_tracker::{KinematicTracker, TrackerCosts};
use wbc::observation::SiteTargets;

const TICKS: usize = 6000;
/// The ik backend's control period (50 Hz).
const DT_S: f64 = 0.02;
const WALK_SPEED_M_S: f64 = 0.3;
const TURN_RATE_RAD_S: f64 = 0.2;
const HAND_CIRCLE_RADIUS_M: f64 = 0.08;
const HAND_CIRCLE_PERIOD_S: f64 = 4.0;

fn main() {
    let ws = workspace();
    let model = Arc::new(
        Model::from_urdf_file(ws.join("urdf/g1_29dof.urdf"))
            .unwrap()
            .with_joint_order(&JOINT_NAMES)
            .unwrap(),
    );
    let joints = ik::g1::stand_posture(&model).unwrap();
    let pelvis = Isometry3::translation(0.0, 0.0, ik::g1::STAND_PELVIS_HEIGHT_M);
    let mut tracker =
        KinematicTracker::new(model, pelvis, joints.as_slice(), TrackerCosts::default()).unwrap();
    let rest = tracker.sites();
    let (mut step_ms, mut lag_mm) = (Vec::new(), [Vec::new(), Vec::new(), Vec::new()]);
    for tick in 0..TICKS {
        let t = tick as f64 * DT_S;
        // The body frame walks forward along a slow turn; the hands circle in its y-z plane.
        let heading = TURN_RATE_RAD_S * t;
        let body = Isometry3::from_parts(
            Translation3::new(
                WALK_SPEED_M_S * t * heading.cos(),
                WALK_SPEED_M_S * t * heading.sin(),
                0.0,
            ),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), heading),
        );
        let phase = std::f64::consts::TAU * t / HAND_CIRCLE_PERIOD_S;
        let circle = Vector3::new(0.0, phase.cos(), phase.sin()) * HAND_CIRCLE_RADIUS_M;
        let targets = SiteTargets {
            head: body * rest.head,
            left_hand: body * Isometry3::translation(circle.x, circle.y, circle.z) * rest.left_hand,
            right_hand: body
                * Isometry3::translation(circle.x, -circle.y, circle.z)
                * rest.right_hand,
        };
        let started = Instant::now();
        tracker.step(&targets, DT_S).unwrap();
        step_ms.push(started.elapsed().as_secs_f64() * 1e3);
        let sites = tracker.sites();
        for (lag, (now, target)) in lag_mm.iter_mut().zip([
            (sites.head, targets.head),
            (sites.left_hand, targets.left_hand),
            (sites.right_hand, targets.right_hand),
        ]) {
            lag.push((now.translation.vector - target.translation.vector).norm() * 1e3);
        }
        assert!(tracker.within_limits());
    }
    step_ms.sort_by(f64::total_cmp);
    println!(
        "ik backend step ({TICKS} ticks at {DT_S} s): p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms",
        percentile(&step_ms, 0.5),
        percentile(&step_ms, 0.99),
        step_ms[step_ms.len() - 1]
    );
    for (name, lag) in ["head", "left hand", "right hand"]
        .iter()
        .zip(lag_mm.iter_mut())
    {
        lag.sort_by(f64::total_cmp);
        println!(
            "{name:<10} lag behind its target: p50 {:.2} mm  p99 {:.2} mm",
            percentile(lag, 0.5),
            percentile(lag, 0.99)
        );
    }
    let stats = ik::solver_statistics();
    println!(
        "QP paths: {} steps, {} box active set, {} certified active set, {} clarabel",
        stats.steps, stats.box_qp_steps, stats.certified_active_set_steps, stats.clarabel_solves
    );
}
