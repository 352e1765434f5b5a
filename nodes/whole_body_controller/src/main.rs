//! `whole_body_controller`: tracks `wbc/targets` (head and hands) and publishes `joint_command`.
//! Backends: `locomotion` (a trained walking policy for the legs, QP IK for the arms), `onnx` (the learned
//! three-point policy, exact deployment I/O) and `ik` (kinematic QP tracker for the kinematic simulator).
//! Topics, parameters and behaviour: README.md.

use anyhow::{bail, Context as _};
use futures::{Stream, StreamExt};
use kinematics::{Data, Model};
use msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use msgs::geometry_msgs::msg::{Pose, PoseStamped};
use msgs::head_msgs::msg::{HandEyeTargets, JointCommand};
use msgs::sensor_msgs::msg::{Imu, JointState};
use msgs::std_msgs::msg::{Bool, Header, String as StringMsg};
use msgs::std_srvs::srv::{SetBoolRequest, SetBoolResponse};
use nalgebra::Isometry3;
use node_runtime::time::Rate;
use node_runtime::{drops, qos, Declarations, DropReason, Invalid, RosNode, Throttle, Wire};
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};
use wbc::arm_reach::{ArmCosts, ARM_JOINTS};
use wbc::crouch::CrouchConfig;
use wbc::fk::UrdfBodyKinematics;
use wbc::g1::{DEPLOYED_KD, DEPLOYED_KP, JOINT_NAMES, NUM_JOINTS};
use wbc::kinematic_tracker::{KinematicTracker, TrackerCosts};
use wbc::locomotion::{FallLimits, FollowerGains, ProprioState, HOLOSOMA_G1_29DOF};
use wbc::locomotion_controller::{LocomotionConfig, LocomotionController, LocomotionInput};
use wbc::observation::{
    Normalizer, ObservationBuilder, ObservationConfig, RobotState, SiteTargets,
};
use wbc::policy::OnnxPolicy;
use wbc::targets::TargetInterpolator;

const NODE_NAME: &str = "whole_body_controller";
const DEFAULT_URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");
/// Ticks over which lateness percentiles are reported.
const LATENESS_WINDOW: usize = 600;

fn declare(p: &mut Declarations) {
    p.string("backend", "onnx")
        .choices(&["onnx", "ik", "locomotion"])
        .description("locomotion: walking policy + arm IK; onnx: three-point policy; ik: kinematic tracker (simulation only)");
    p.double("rate_hz", 0.0)
        .range(0.0, 500.0)
        .description("control rate (0: the backend's own: 50 Hz locomotion, the policy's training rate; 30 Hz onnx and ik)");
    p.string("urdf_path", "")
        .description("robot description (empty: urdf/g1_29dof.urdf of this repository)");
    p.string("model_path", "")
        .description("onnx: the three-point policy; locomotion: the walking policy (ONNX contracts in nodes/wbc/README.md)");
    p.string("normalizer_path", "")
        .description("onnx: state normaliser {mean, var} (YAML/JSON)");
    p.int("target_history", 5)
        .range(1.0, 20.0)
        .description("onnx: targets in the goal (H)");
    p.int("target_stride", 4)
        .range(1.0, 20.0)
        .description("onnx: ticks between goal targets (S)");
    p.bool("use_angular_velocity", false)
        .description("onnx: the model takes the IMU angular velocity");
    p.int("inference_threads", 1)
        .range(1.0, 16.0)
        .description("onnx: inference threads");
    p.double_array("kp", &DEPLOYED_KP)
        .description("stiffness per motor (motor order), default the deployed gains");
    p.double_array("kd", &DEPLOYED_KD)
        .description("damping per motor (motor order)");
    p.double("target_blend_s", 0.1)
        .range(0.0, 2.0)
        .description("time to blend to a new target");
    p.double("target_timeout_s", 0.5)
        .range(0.01, 60.0)
        .description("targets older than this are stale: hold the last good pose");
    p.double("state_timeout_s", 0.25)
        .range(0.01, 10.0)
        .description("no robot state this long: stop publishing");
    p.bool("start_enabled", true)
        .description("publish from the start (else wait for wbc/enable)");
    p.double("sim_check_timeout_s", 5.0)
        .range(0.1, 60.0)
        .description("ik: wait this long for the kinematic simulator");
    declare_locomotion(p);
}

fn declare_locomotion(p: &mut Declarations) {
    let f = FollowerGains::default();
    let fall = FallLimits::default();
    let c = LocomotionConfig::default();
    p.string("hardware_state_topic", "g1_bridge/state")
        .description("locomotion: std_msgs/String; the policy engages only while it says ACTIVE");
    p.double("engage_tolerance_rad", c.engage_tolerance_rad)
        .range(0.01, 1.0)
        .description(
            "locomotion: legs and waist this close to the policy's default pose engage it",
        );
    p.double("hand_blend_s", c.hand_blend_s)
        .range(0.01, 5.0)
        .description("locomotion: the arms blend this long between the IK (standing) and the policy's own arm actions (walking)");
    p.double("arm_takeover_m", c.arm_takeover_m)
        .range(0.0, 1.0)
        .description("locomotion: standing, the IK takes an arm whose hand target is this far from where the policy's arm puts the hand");
    p.bool("policy_sees_own_arms", c.policy_sees_own_arms)
        .description(
            "locomotion: the policy reads an arm the IK holds where it commanded that arm itself",
        );
    p.double_array("carry_arm_q", &[])
        .description("locomotion: where the policy's arm swing would move the arms, hold them here instead (7 left-arm angles, rad, motor order; the right arm mirrored); empty: the policy's swing");
    p.bool("arms_follow_hands", c.arms_follow_hands)
        .description(
        "locomotion: the arms follow the hand targets by IK (false: the policy's own arm actions)",
    );
    p.bool("waist_follows_head", c.waist_follows_head)
        .description("locomotion: standing, the waist turns the torso to the head target's orientation (a reach's lean)");
    p.bool("arm_gravity_compensation", c.arm_gravity_compensation)
        .description("locomotion: the arms' gravity torque as feed-forward (effort)");
    p.double("arm_max_joint_speed_rad_s", 0.0)
        .range(0.0, 30.0)
        .description("locomotion: the arm and waist joints the IK moves turn no faster than this (rad/s; 0: the motors' limits)");
    p.double("walk.position_gain", f.position_gain)
        .range(0.01, 10.0)
        .description("locomotion: speed per metre of head error (1/s)");
    p.double("walk.yaw_gain", f.yaw_gain)
        .range(0.01, 10.0)
        .description("locomotion: yaw rate per radian of heading error (1/s)");
    p.double("walk.yaw_integral_gain", f.yaw_integral_gain)
        .range(0.0, 10.0)
        .description("locomotion: integral of the heading error (1/s^2)");
    p.double("walk.yaw_integral_limit_rad_s", f.yaw_integral_limit_rad_s)
        .range(0.0, 1.0)
        .description("locomotion: bound of the integral term");
    p.double("walk.max_forward_m_s", f.max_forward_m_s)
        .range(0.01, 1.0)
        .description("locomotion: forward speed command limit");
    p.double("walk.max_backward_m_s", f.max_backward_m_s)
        .range(0.0, 1.0)
        .description("locomotion: backward speed command limit");
    p.double("walk.max_lateral_m_s", f.max_lateral_m_s)
        .range(0.01, 1.0)
        .description("locomotion: sideways speed command limit");
    p.double("walk.max_yaw_rate_rad_s", f.max_yaw_rate_rad_s)
        .range(0.01, 1.0)
        .description("locomotion: yaw rate command limit");
    p.double("walk.stop_distance_m", f.stop_distance_m).range(0.001, 1.0).description("locomotion: head this close to its target (and stop_yaw_rad): stand, command exactly zero");
    p.double("walk.stop_yaw_rad", f.stop_yaw_rad)
        .range(0.001, 1.0)
        .description("locomotion: heading error of the stop band");
    p.double("walk.start_distance_m", f.start_distance_m)
        .range(0.001, 2.0)
        .description("locomotion: standing, walk again once the target has moved this far from where it was at the stand (>= stop_distance_m)");
    p.double("walk.start_yaw_rad", f.start_yaw_rad)
        .range(0.001, 2.0)
        .description("locomotion: the same for the target's heading (>= stop_yaw_rad)");
    p.double("walk.max_standing_drift_m", f.max_standing_drift_m).range(0.001, 2.0).description("locomotion: standing, the robot's own drift beyond this from a still target walks it back");
    p.double("walk.max_standing_drift_rad", f.max_standing_drift_rad)
        .range(0.001, 3.0)
        .description("locomotion: the same for the heading");
    p.double("walk.min_walk_speed_m_s", f.min_walk_speed_m_s)
        .range(0.0, 1.0)
        .description("locomotion: slower walk commands are raised to this");
    p.double("walk.moving_target_m_s", f.moving_target_m_s).range(0.0, 1.0).description("locomotion: a target faster than this keeps the robot walking (no stop-and-go behind a moving target)");
    p.double("walk.target_speed_tau_s", f.target_speed_tau_s)
        .range(0.01, 5.0)
        .description("locomotion: low-pass time constant of the target's speed");
    p.double("walk.velocity_feedforward", f.velocity_feedforward)
        .range(0.0, 2.0)
        .description("locomotion: share of the target's velocity added to the command");
    p.double("fall.max_tilt_rad", fall.max_tilt_rad)
        .range(0.1, 1.5)
        .description("locomotion: pelvis tilt beyond this is a fall");
    p.double("fall.min_pelvis_height_m", fall.min_pelvis_height_m)
        .range(0.0, 1.0)
        .description("locomotion: pelvis lower than this is a fall");
    let cr = &c.crouch;
    p.bool("crouch.enabled", cr.enabled).description("locomotion: standing, a head target lower than the policy stands crouches the body on its pinned feet (whole-body posture, gravity feed-forward)");
    p.double("crouch.enter_drop_m", cr.enter_drop_m)
        .range(0.001, 1.0)
        .description(
            "locomotion: crouch once the head target's waist is this far below the standing waist",
        );
    p.double("crouch.exit_drop_m", cr.exit_drop_m)
        .range(0.0, 1.0)
        .description("locomotion: rise once it is back within this of the standing height (< crouch.enter_drop_m)");
    p.double("crouch.exit_distance_m", cr.exit_distance_m)
        .range(0.01, 2.0)
        .description("locomotion: rise (and walk) once the head target's waist is this far horizontally from the measured waist");
    p.double("crouch.settle_s", cr.settle_s)
        .range(0.01, 10.0)
        .description("locomotion: the policy stands still this long before the body crouches");
    p.double("crouch.settle_speed_m_s", cr.settle_speed_m_s)
        .range(0.001, 1.0)
        .description("locomotion: standing still means the waist moves slower than this");
    p.double("crouch.blend_s", cr.blend_s)
        .range(0.05, 10.0)
        .description(
            "locomotion: blend time into the crouch and back to the policy's default pose",
        );
    p.double("crouch.kp_scale", cr.kp_scale)
        .range(0.1, 5.0)
        .description("locomotion: crouched, the policy's stiffness times this");
    p.double("crouch.kd_scale", cr.kd_scale)
        .range(0.1, 5.0)
        .description("locomotion: crouched, the policy's damping times this");
    p.double("crouch.ankle_stiffness_margin", cr.ankle_stiffness_margin)
        .range(0.1, 10.0)
        .description("locomotion: crouched, each ankle is this many times as stiff as half the body's gravitational stiffness M g h over the feet");
    p.double("crouch.max_kp", cr.max_kp)
        .range(1.0, 1000.0)
        .description(
            "locomotion: crouched, no joint stiffer than this (g1_bridge's kp_max clamps above it)",
        );
    p.double("crouch.com_cost", cr.tracker.com)
        .range(0.0, 100.0)
        .description(
            "locomotion: crouched, the tracker's cost on the centre of mass over the feet",
        );
    p.double("fall.damping_kd", c.fall_damping_kd)
        .range(0.1, 20.0)
        .description("locomotion: damping of every motor once fallen");
}

fn locomotion_config(node: &RosNode) -> anyhow::Result<LocomotionConfig> {
    let d = |name: &str| node.param::<f64>(name);
    let carry: Vec<f64> = node.param("carry_arm_q")?;
    let carry_arm_q = match carry.len() {
        0 => None,
        ARM_JOINTS if carry.iter().all(|v| v.is_finite()) => {
            let mut q = [0.0; ARM_JOINTS];
            q.copy_from_slice(&carry);
            Some(q)
        }
        n => anyhow::bail!(
            "parameter 'carry_arm_q': {n} values, want {ARM_JOINTS} finite left-arm angles or none"
        ),
    };
    let arm_speed = d("arm_max_joint_speed_rad_s")?;
    let arms = ArmCosts {
        max_joint_speed_rad_s: (arm_speed > 0.0).then_some(arm_speed),
        ..ArmCosts::default()
    };
    Ok(LocomotionConfig {
        arms,
        carry_arm_q,
        follower: FollowerGains {
            position_gain: d("walk.position_gain")?,
            yaw_gain: d("walk.yaw_gain")?,
            yaw_integral_gain: d("walk.yaw_integral_gain")?,
            yaw_integral_limit_rad_s: d("walk.yaw_integral_limit_rad_s")?,
            max_forward_m_s: d("walk.max_forward_m_s")?,
            max_backward_m_s: d("walk.max_backward_m_s")?,
            max_lateral_m_s: d("walk.max_lateral_m_s")?,
            max_yaw_rate_rad_s: d("walk.max_yaw_rate_rad_s")?,
            stop_distance_m: d("walk.stop_distance_m")?,
            stop_yaw_rad: d("walk.stop_yaw_rad")?,
            start_distance_m: d("walk.start_distance_m")?,
            start_yaw_rad: d("walk.start_yaw_rad")?,
            max_standing_drift_m: d("walk.max_standing_drift_m")?,
            max_standing_drift_rad: d("walk.max_standing_drift_rad")?,
            min_walk_speed_m_s: d("walk.min_walk_speed_m_s")?,
            moving_target_m_s: d("walk.moving_target_m_s")?,
            target_speed_tau_s: d("walk.target_speed_tau_s")?,
            velocity_feedforward: d("walk.velocity_feedforward")?,
        },
        fall: FallLimits {
            max_tilt_rad: d("fall.max_tilt_rad")?,
            min_pelvis_height_m: d("fall.min_pelvis_height_m")?,
        },
        arms_follow_hands: node.param("arms_follow_hands")?,
        waist_follows_head: node.param("waist_follows_head")?,
        arm_gravity_compensation: node.param("arm_gravity_compensation")?,
        engage_tolerance_rad: d("engage_tolerance_rad")?,
        hand_blend_s: d("hand_blend_s")?,
        arm_takeover_m: d("arm_takeover_m")?,
        policy_sees_own_arms: node.param("policy_sees_own_arms")?,
        fall_damping_kd: d("fall.damping_kd")?,
        inference_threads: node.param::<i64>("inference_threads")? as usize,
        crouch: CrouchConfig {
            enabled: node.param("crouch.enabled")?,
            enter_drop_m: d("crouch.enter_drop_m")?,
            exit_drop_m: d("crouch.exit_drop_m")?,
            exit_distance_m: d("crouch.exit_distance_m")?,
            blend_s: d("crouch.blend_s")?,
            settle_s: d("crouch.settle_s")?,
            settle_speed_m_s: d("crouch.settle_speed_m_s")?,
            kp_scale: d("crouch.kp_scale")?,
            kd_scale: d("crouch.kd_scale")?,
            ankle_stiffness_margin: d("crouch.ankle_stiffness_margin")?,
            max_kp: d("crouch.max_kp")?,
            tracker: TrackerCosts {
                com: d("crouch.com_cost")?,
                ..CrouchConfig::default().tracker
            },
            ..CrouchConfig::default()
        },
    })
}

/// Latest robot state pieces and when they arrived (node clock, s).
#[derive(Default)]
struct StateCache {
    joints: Option<([f64; NUM_JOINTS], [f64; NUM_JOINTS], f64)>,
    imu: Option<([f64; 4], [f64; 3], f64)>,
    head: Option<(Isometry3<f64>, f64)>,
}

// One per process: the size difference between the variants costs nothing.
#[allow(clippy::large_enum_variant)]
enum Backend {
    Onnx {
        policy: Box<OnnxPolicy>,
        builder: ObservationBuilder,
        kin: UrdfBodyKinematics,
    },
    Ik {
        tracker: Option<KinematicTracker>,
        model: Arc<Model>,
    },
    Locomotion {
        controller: Box<LocomotionController>,
    },
}

fn pose_to_isometry(what: &str, p: &Pose) -> Result<Isometry3<f64>, Invalid> {
    drops::check_pose(what, p)?;
    p.to_isometry().map_err(|e| Invalid {
        reason: DropReason::NonFinite,
        detail: format!("{what}: {e}"),
    })
}

fn targets_from_msg(m: &HandEyeTargets) -> Result<SiteTargets, Invalid> {
    if !(m.header.frame_id.is_empty() || m.header.frame_id == "world") {
        return Err(Invalid {
            reason: DropReason::BadFrame,
            detail: format!("frame '{}' (targets must be in world)", m.header.frame_id),
        });
    }
    Ok(SiteTargets {
        head: pose_to_isometry("head", &m.head)?,
        left_hand: pose_to_isometry("left_hand", &m.left_hand)?,
        right_hand: pose_to_isometry("right_hand", &m.right_hand)?,
    })
}

fn joints_in_motor_order(
    m: &JointState,
) -> Result<([f64; NUM_JOINTS], [f64; NUM_JOINTS]), Invalid> {
    let mut q = [0.0; NUM_JOINTS];
    let mut dq = [0.0; NUM_JOINTS];
    for (i, name) in JOINT_NAMES.iter().enumerate() {
        let k = m
            .name
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| Invalid {
                reason: DropReason::WrongLength,
                detail: format!("joint_states has no {name}"),
            })?;
        q[i] = *m.position.get(k).ok_or_else(|| Invalid {
            reason: DropReason::WrongLength,
            detail: "position shorter than name".into(),
        })?;
        dq[i] = m.velocity.get(k).copied().unwrap_or(0.0);
    }
    drops::check_finite("position", &q)?;
    drops::check_finite("velocity", &dq)?;
    Ok((q, dq))
}

/// The control ticks as a stream, polled among the subscriptions in one `select!`.
///
/// Why not `rate.sleep()` inside the `select!`: that future is dropped whenever a message wins the
/// race, and a `Rate` whose sleep has not completed yet (the first one, or after an overrun) computes
/// a fresh deadline, one period from now, on every new call. With the robot state arriving faster than
/// the control period (joint_states, imu and the head pose at 100 Hz each) the first tick then never
/// came and the node published nothing, depending only on whether the publishers matched before the
/// first 33 ms had passed. The stream keeps one sleep in flight until it completes. It ends at shutdown.
fn control_ticks(rate: Rate) -> impl Stream<Item = ()> {
    futures::stream::unfold(rate, |mut rate| async move {
        rate.sleep().await.then_some(((), rate))
    })
}

/// The robot-state inputs the loop is missing, reported when the set changes (so once per episode,
/// naming them), and once more when everything is there.
#[derive(Default)]
struct InputWatch {
    reported: Option<Vec<&'static str>>,
}

impl InputWatch {
    /// `inputs`: (topic, last arrival in node seconds or None when nothing arrived yet).
    fn update(&mut self, inputs: &[(&'static str, Option<f64>)], now_s: f64, timeout_s: f64) {
        let missing: Vec<&'static str> = inputs
            .iter()
            .filter(|(_, t)| t.is_none_or(|t| now_s - t > timeout_s))
            .map(|(name, _)| *name)
            .collect();
        if self.reported.as_ref() == Some(&missing) {
            return;
        }
        if missing.is_empty() {
            if self.reported.is_some() {
                log::info!("robot state complete: publishing joint_command");
            }
        } else {
            let what: Vec<String> = inputs
                .iter()
                .filter(|(name, _)| missing.contains(name))
                .map(|(name, t)| match t {
                    None => format!("{name} (nothing received yet)"),
                    Some(t) => format!("{name} (last {:.2} s ago)", now_s - t),
                })
                .collect();
            log::warn!(
                "waiting for {} (state_timeout_s {timeout_s}): not publishing",
                what.join(", ")
            );
        }
        self.reported = Some(missing);
    }
}

fn percentile(v: &VecDeque<f64>, p: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s: Vec<f64> = v.iter().copied().collect();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let mut node = RosNode::init(NODE_NAME, declare);
    match run(&mut node) {
        Ok(()) => {}
        Err(e) if e.to_string().starts_with("parameter ") => {
            eprintln!("error: {e:#}");
            std::process::exit(node_runtime::node::EXIT_USAGE);
        }
        Err(e) => {
            log::error!("{e:#}");
            std::process::exit(node_runtime::node::EXIT_FAILURE);
        }
    }
}

fn run(node: &mut RosNode) -> anyhow::Result<()> {
    let backend_name: String = node.param("backend")?;
    let rate_hz: f64 = match node.param::<f64>("rate_hz")? {
        r if r > 0.0 => r,
        _ if backend_name == "locomotion" => HOLOSOMA_G1_29DOF.policy_rate_hz,
        _ => 30.0,
    };
    let kp: Vec<f64> = node.param("kp")?;
    let kd: Vec<f64> = node.param("kd")?;
    for (name, v) in [("kp", &kp), ("kd", &kd)] {
        if v.len() != NUM_JOINTS || v.iter().any(|g| !(g.is_finite() && *g >= 0.0)) {
            bail!(
                "parameter '{name}' needs {NUM_JOINTS} non-negative values in motor order, got {}",
                v.len()
            );
        }
    }
    let blend_s: f64 = node.param("target_blend_s")?;
    let target_timeout_s: f64 = node.param("target_timeout_s")?;
    let state_timeout_s: f64 = node.param("state_timeout_s")?;
    let mut enabled: bool = node.param("start_enabled")?;
    let urdf: String = node.param("urdf_path")?;
    let urdf = if urdf.is_empty() {
        DEFAULT_URDF.to_string()
    } else {
        urdf
    };
    let model = Arc::new(
        Model::from_urdf_file(&urdf)
            .and_then(|m| m.with_joint_order(&JOINT_NAMES))
            .with_context(|| {
                format!("parameter 'urdf_path': {urdf} is not a G1 29-DoF description")
            })?,
    );
    let mut fk = Data::new(&model);
    let head_link = model.link("head_link")?;
    let sites = [
        model.link("head_track")?,
        model.link("left_hand_track")?,
        model.link("right_hand_track")?,
    ];

    let mut backend = match backend_name.as_str() {
        "onnx" => {
            let model_path: String = node.param("model_path")?;
            let norm_path: String = node.param("normalizer_path")?;
            if model_path.is_empty() {
                bail!("parameter 'model_path' is required with backend onnx");
            }
            if norm_path.is_empty() {
                bail!("parameter 'normalizer_path' is required with backend onnx");
            }
            let config = ObservationConfig {
                target_history: node.param::<i64>("target_history")? as usize,
                target_stride: node.param::<i64>("target_stride")? as usize,
                use_angular_velocity: node.param("use_angular_velocity")?,
                ..Default::default()
            };
            let normalizer = Normalizer::from_file(std::path::Path::new(&norm_path))
                .map_err(|e| anyhow::anyhow!("parameter 'normalizer_path': {e}"))?;
            let threads = node.param::<i64>("inference_threads")? as usize;
            let policy = OnnxPolicy::load(
                std::path::Path::new(&model_path),
                normalizer,
                config.goal_dim(),
                threads,
            )
            .map_err(|e| anyhow::anyhow!("parameter 'model_path': {e}"))?;
            let kin = UrdfBodyKinematics::new(Model::from_urdf_file(&urdf)?)?;
            log::info!(
                "onnx policy {model_path} loaded (goal {} values)",
                config.goal_dim()
            );
            Backend::Onnx {
                policy: Box::new(policy),
                builder: ObservationBuilder::new(config),
                kin,
            }
        }
        "locomotion" => {
            let model_path: String = node.param("model_path")?;
            if model_path.is_empty() {
                bail!("parameter 'model_path' is required with backend locomotion (scripts/setup fetches the walking policy to .cache/g1_policy/ppo_g1_29dof.onnx)");
            }
            let spec = HOLOSOMA_G1_29DOF;
            if (rate_hz - spec.policy_rate_hz).abs() > 1e-9 {
                bail!(
                    "parameter 'rate_hz' is {rate_hz} but the walking policy was trained at {} Hz (leave it 0)",
                    spec.policy_rate_hz
                );
            }
            let config = locomotion_config(node)?;
            let controller = LocomotionController::load(
                std::path::Path::new(&model_path),
                spec,
                model.clone(),
                config,
            )
            .map_err(|e| match e {
                wbc::locomotion_controller::LocomotionError::Config(m) => {
                    anyhow::anyhow!("parameter 'walk.*': {m}")
                }
                e => anyhow::anyhow!("parameter 'model_path': {e}"),
            })?;
            log::info!(
                "walking policy {model_path} loaded (its own gains: kp {:.1}..{:.1}; the kp/kd parameters are not used)",
                controller.metadata().kp.iter().copied().fold(f64::INFINITY, f64::min),
                controller.metadata().kp.iter().copied().fold(0.0, f64::max)
            );
            Backend::Locomotion {
                controller: Box::new(controller),
            }
        }
        _ => Backend::Ik {
            tracker: None,
            model: model.clone(),
        },
    };

    let commands = node.create_publisher::<JointCommand>("joint_command", qos::reliable())?;
    let diagnostics =
        node.create_publisher::<DiagnosticArray>("wbc/diagnostics", qos::reliable())?;
    let base_command = match backend {
        Backend::Ik { .. } => {
            Some(node.create_publisher::<PoseStamped>("sim/base_pose_command", qos::reliable())?)
        }
        Backend::Onnx { .. } | Backend::Locomotion { .. } => None,
    };
    let (fallen_pub, hardware_sub) = match backend {
        Backend::Locomotion { .. } => {
            let topic: String = node.param("hardware_state_topic")?;
            (
                Some(node.create_publisher::<Bool>("wbc/fallen", qos::latched())?),
                Some(node.create_subscription::<StringMsg>(&topic, qos::latched())?),
            )
        }
        _ => (None, None),
    };
    if let Some(p) = &fallen_pub {
        let _ = p.publish(Bool { data: false });
    }
    let mut hardware_active = false;
    let (targets_sub, target_drops) =
        node.create_checked_subscription::<HandEyeTargets>("wbc/targets", qos::reliable())?;
    // In lockstep a tick sees every target sent before it (the simulator waits for the receipt).
    let target_receipt = node.lockstep_receipt("wbc/targets")?;
    // ... and the robot state measured before it.
    let joint_receipt = node.lockstep_receipt("joint_states")?;
    let imu_receipt = node.lockstep_receipt("imu")?;
    let head_receipt = node.lockstep_receipt("localization/head_pose")?;
    let (joint_sub, joint_drops) = node.create_checked_subscription::<JointState>(
        "joint_states",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let (imu_sub, imu_drops) =
        node.create_checked_subscription::<Imu>("imu", qos::sensor(qos::SENSOR_DEFAULT_DEPTH))?;
    let (head_sub, head_drops) = node.create_checked_subscription::<PoseStamped>(
        "localization/head_pose",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let estop_sub = node.create_subscription::<Bool>("estop", qos::latched())?;
    let enable_srv = node.create_service::<SetBoolRequest, SetBoolResponse>("wbc/enable")?;

    if base_command.is_some() {
        // The ik backend moves the base by decree: only the kinematic simulator accepts that.
        let topic = node.resolve_name("sim/base_pose_command")?;
        let deadline = Instant::now() + Duration::from_secs_f64(node.param("sim_check_timeout_s")?);
        // DDS discovery of readers on the topic (the simulator's), not ROS graph info: no spinner needed.
        while node.ros_node().subscription_count(&topic) == 0 {
            if Instant::now() > deadline || !node.ok() {
                bail!("backend ik drives only the kinematic simulator, and nothing subscribes {topic}: refusing to start (use backend onnx on a robot)");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    let throttle = Throttle::new(node_runtime::logging::DEFAULT_THROTTLE_PERIOD);
    let mut cache = StateCache::default();
    let mut estop = false;
    let mut interpolator: Option<TargetInterpolator> = None;
    // The newest target and when it arrived (node clock, s): the blend starts at its arrival, so the
    // first tick after it already moves towards it (starting at the tick's own time made that tick
    // repeat the old command, one period of latency for nothing).
    let mut pending_target: Option<(SiteTargets, f64)> = None;
    let mut lateness_s: VecDeque<f64> = VecDeque::with_capacity(LATENESS_WINDOW);
    let mut compute_s: VecDeque<f64> = VecDeque::with_capacity(LATENESS_WINDOW);
    let mut last_tick: Option<Instant> = None;
    let mut ticks = 0u64;
    let mut published = 0u64;
    let mut last_diag = Instant::now();
    let mut hold_reason = String::from("waiting for robot state");
    let mut walk_status = None;
    let mut walking_logged: Option<bool> = None;
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let rate = node.named_rate("control", rate_hz);
    let mut inputs = InputWatch::default();
    let mut target_status_logged = false;
    let names: Vec<String> = JOINT_NAMES.iter().map(|s| s.to_string()).collect();
    log::info!(
        "backend {backend_name} at {rate_hz} Hz, {}",
        if enabled {
            "enabled"
        } else {
            "disabled until wbc/enable"
        }
    );

    node.run(async {
        let targets_s = targets_sub.async_stream();
        let joints_s = joint_sub.async_stream();
        let imu_s = imu_sub.async_stream();
        let head_s = head_sub.async_stream();
        let estop_s = estop_sub.async_stream();
        let enable_s = enable_srv.receive_request_stream();
        let tick_s = control_ticks(rate).fuse();
        let hardware_s = match &hardware_sub {
            Some(s) => s.async_stream().left_stream(),
            None => futures::stream::pending().right_stream(),
        };
        futures::pin_mut!(targets_s, joints_s, imu_s, head_s, estop_s, enable_s, tick_s, hardware_s);
        // Read the clock where each event is handled: a time taken before the `select!` is as old as the
        // wait for the event (up to a period), which made ticks sample the targets in the past.
        let clock_s = || node.now().as_secs_f64();
        loop {
            futures::select! {
                r = targets_s.select_next_some() => if let Ok((m, _)) = r {
                    match targets_from_msg(&m) {
                        Ok(t) => { target_drops.accept(); pending_target = Some((t, target_receipt.arrival_secs(&m, clock_s()))); }
                        Err(why) => target_drops.drop_message(&why),
                    }
                    target_receipt.took(&m);
                },
                r = joints_s.select_next_some() => if let Ok((m, _)) = r {
                    joint_receipt.took(&m);
                    match joints_in_motor_order(&m) {
                        Ok((q, dq)) => { joint_drops.accept(); cache.joints = Some((q, dq, joint_receipt.arrival_secs(&m, clock_s()))); }
                        Err(why) => joint_drops.drop_message(&why),
                    }
                },
                r = imu_s.select_next_some() => if let Ok((m, _)) = r {
                    imu_receipt.took(&m);
                    let arrived_s = imu_receipt.arrival_secs(&m, clock_s());
                    let o = &m.orientation;
                    match drops::check_quaternion("orientation", o, drops::QUATERNION_NORM_TOLERANCE)
                        .and_then(|_| drops::check_finite("angular_velocity", &[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z])) {
                        Ok(()) => { imu_drops.accept(); cache.imu = Some(([o.w, o.x, o.y, o.z], [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z], arrived_s)); }
                        Err(why) => imu_drops.drop_message(&why),
                    }
                },
                r = head_s.select_next_some() => if let Ok((m, _)) = r {
                    head_receipt.took(&m);
                    match pose_to_isometry("pose", &m.pose) {
                        Ok(p) => { head_drops.accept(); cache.head = Some((p, head_receipt.arrival_secs(&m, clock_s()))); }
                        Err(why) => head_drops.drop_message(&why),
                    }
                },
                r = hardware_s.select_next_some() => if let Ok((m, _)) = r {
                    // "ACTIVE", or a state with its reason ("DAMPING: estop").
                    let active = m.data.split(':').next() == Some("ACTIVE");
                    if active != hardware_active { log::info!("hardware {}: walking policy {}", m.data, if active { "may engage" } else { "held" }); }
                    hardware_active = active;
                },
                r = estop_s.select_next_some() => if let Ok((m, _)) = r {
                    if m.data && !estop { log::warn!("estop: no more joint commands"); }
                    estop = m.data;
                },
                r = enable_s.select_next_some() => if let Ok((id, Wire(req))) = r {
                    if req.data && !enabled {
                        // Start over from the measured state: no stale history or target.
                        interpolator = None;
                        if let Backend::Onnx { builder, .. } = &mut backend { builder.reset(); }
                        if let Backend::Ik { tracker, .. } = &mut backend { *tracker = None; }
                        if let Backend::Locomotion { controller } = &mut backend {
                            controller.reset();
                            if let Some(p) = &fallen_pub { let _ = p.publish(Bool { data: false }); }
                        }
                    }
                    enabled = req.data;
                    log::info!("{}", if enabled { "enabled" } else { "disabled" });
                    let resp = SetBoolResponse { success: true, message: if enabled { "enabled".into() } else { "disabled".into() } };
                    if let Err(e) = enable_srv.async_send_response(id, Wire(resp)).await { log::warn!("enable response not sent: {e:?}"); }
                },
                tick = tick_s.next() => {
                    if tick.is_none() { break; }
                    let now_s = clock_s();
                    let tick_start = Instant::now();
                    if let Some(prev) = last_tick {
                        let late = (tick_start - prev).saturating_sub(period).as_secs_f64();
                        if lateness_s.len() == LATENESS_WINDOW { lateness_s.pop_front(); }
                        lateness_s.push_back(late);
                    }
                    last_tick = Some(tick_start);
                    ticks += 1;
                    let fresh = |t: f64| now_s - t <= state_timeout_s;
                    let joints = cache.joints.filter(|j| fresh(j.2));
                    let head = cache.head.filter(|h| fresh(h.1));
                    let imu = cache.imu.filter(|i| fresh(i.2));
                    let needs_imu = matches!(backend, Backend::Onnx { .. } | Backend::Locomotion { .. });
                    let mut watched = vec![("joint_states", cache.joints.map(|j| j.2)), ("localization/head_pose", cache.head.map(|h| h.1))];
                    if needs_imu { watched.push(("imu", cache.imu.map(|i| i.2))); }
                    inputs.update(&watched, now_s, state_timeout_s);
                    let (Some((q, dq, _)), Some((head_pose, _))) = (joints, head) else {
                        hold_reason = "robot state (joint_states, localization/head_pose) missing or stale".into();
                        continue;
                    };
                    if needs_imu && imu.is_none() {
                        hold_reason = "imu missing or stale".into();
                        continue;
                    }
                    if !enabled || estop {
                        hold_reason = if estop { "estop".into() } else { "disabled".into() };
                        continue;
                    }
                    // Measured pelvis and tracking frames from the head pose and the joints.
                    if fk.forward(&model, &Isometry3::identity(), &q).is_err() { continue; }
                    let pelvis = head_pose * fk.link_pose(head_link).inverse();
                    let measured = SiteTargets {
                        head: pelvis * fk.link_pose(sites[0]),
                        left_hand: pelvis * fk.link_pose(sites[1]),
                        right_hand: pelvis * fk.link_pose(sites[2]),
                    };
                    let interp = interpolator.get_or_insert_with(|| TargetInterpolator::new(measured, now_s, blend_s, target_timeout_s));
                    if let Some((t, arrived_s)) = pending_target.take() {
                        interp.update(t, arrived_s);
                        target_status_logged = true;
                    } else if !target_status_logged {
                        log::info!("no wbc/targets yet: holding the measured pose");
                        target_status_logged = true;
                    }
                    hold_reason = if interp.is_stale(now_s) { format!("targets stale for {:.2} s: holding", interp.age_s(now_s)) } else { String::new() };
                    let target = interp.sample(now_s);
                    let header = Header { stamp: node.now(), frame_id: String::new() };
                    let mut gains = (kp.clone(), kd.clone());
                    let mut efforts: Vec<f64> = vec![];
                    let positions: Vec<f64> = match &mut backend {
                        Backend::Locomotion { controller } => {
                            let (imu_q, gyro, _) = imu.expect("checked above");
                            let state = ProprioState { imu_quaternion_wxyz: imu_q, gyroscope_rad_s: gyro, joint_position_rad: q, joint_velocity_rad_s: dq };
                            let input = LocomotionInput { state: &state, pelvis, measured: &measured, target: &target, hardware_active };
                            let out = match controller.tick(&input, period.as_secs_f64()) {
                                Ok(o) => o,
                                Err(e) => { throttle.log(log::Level::Error, "locomotion", format_args!("{e}: not publishing")); continue; }
                            };
                            if let Some(fall) = &out.fell {
                                log::error!("fell ({fall}): damping every motor until wbc/enable");
                                if let Some(p) = &fallen_pub { let _ = p.publish(Bool { data: true }); }
                            }
                            if !out.mode.engaged() && hold_reason.is_empty() {
                                hold_reason = out.mode.as_str().into();
                            }
                            if let Some(f) = out.follower {
                                if walking_logged != Some(f.walking) {
                                    log::info!("{} (waist {:.2} m, {:.2} rad from its target)", if f.walking { "walking" } else { "standing" }, f.distance_m, f.yaw_error_rad);
                                    walking_logged = Some(f.walking);
                                }
                            }
                            if walk_status.map(|w: (wbc::locomotion_controller::Mode, _, _)| w.0) != Some(out.mode) {
                                log::info!("locomotion: {}", out.mode.as_str());
                            }
                            walk_status = Some((out.mode, out.command, out.follower));
                            gains = (out.motors.kp.to_vec(), out.motors.kd.to_vec());
                            efforts = out.motors.tau.to_vec();
                            out.motors.q.to_vec()
                        }
                        Backend::Onnx { policy, builder, kin } => {
                            let (imu_q, gyro, _) = imu.expect("checked above");
                            let state = RobotState { imu_quaternion_wxyz: imu_q, gyroscope: gyro, joint_position: q, joint_velocity: dq, head_link_in_world: head_pose };
                            let obs = builder.push(kin, &state, &target);
                            match policy.joint_targets(&obs) {
                                Ok(p) => p.to_vec(),
                                Err(e) => { throttle.log(log::Level::Error, "policy", format_args!("{e}: not publishing")); continue; }
                            }
                        }
                        Backend::Ik { tracker, model } => {
                            if tracker.is_none() {
                                match KinematicTracker::new(model.clone(), pelvis, &q, TrackerCosts::default()) {
                                    Ok(t) => *tracker = Some(t),
                                    Err(e) => { throttle.log(log::Level::Error, "ik", format_args!("{e}")); continue; }
                                }
                            }
                            let t = tracker.as_mut().expect("just set");
                            if let Err(e) = t.step(&target, period.as_secs_f64()) {
                                throttle.log(log::Level::Error, "ik", format_args!("IK step failed: {e}"));
                                continue;
                            }
                            if let Some(p) = &base_command {
                                let _ = p.publish(PoseStamped { header: Header { stamp: header.stamp.clone(), frame_id: "world".into() }, pose: Pose::from_isometry(t.pelvis()) });
                            }
                            t.joints().to_vec()
                        }
                    };
                    let cmd = JointCommand { header, name: names.clone(), position: positions, velocity: vec![], effort: efforts, kp: gains.0, kd: gains.1 };
                    if let Err(e) = commands.publish(cmd) {
                        throttle.log(log::Level::Warn, "publish", format_args!("joint_command not sent: {e:?}"));
                    } else {
                        published += 1;
                    }
                    if compute_s.len() == LATENESS_WINDOW { compute_s.pop_front(); }
                    compute_s.push_back(tick_start.elapsed().as_secs_f64());
                }
            }
            if last_diag.elapsed() >= Duration::from_secs(1) {
                last_diag = Instant::now();
                let kv = |k: &str, v: String| KeyValue { key: k.into(), value: v };
                let level = if hold_reason.is_empty() { DiagnosticStatus::OK } else { DiagnosticStatus::WARN };
                let status = DiagnosticStatus {
                    level,
                    name: format!("{}: control loop", node.fully_qualified_name()),
                    message: if hold_reason.is_empty() { "tracking".into() } else { hold_reason.clone() },
                    hardware_id: backend_name.clone(),
                    values: vec![
                        kv("ticks", ticks.to_string()),
                        kv("commands_published", published.to_string()),
                        kv("lateness_p50_ms", format!("{:.3}", 1e3 * percentile(&lateness_s, 0.5))),
                        kv("lateness_p99_ms", format!("{:.3}", 1e3 * percentile(&lateness_s, 0.99))),
                        kv("lateness_max_ms", format!("{:.3}", 1e3 * lateness_s.iter().copied().fold(0.0, f64::max))),
                        kv("compute_p50_ms", format!("{:.3}", 1e3 * percentile(&compute_s, 0.5))),
                        kv("compute_p99_ms", format!("{:.3}", 1e3 * percentile(&compute_s, 0.99))),
                        kv("enabled", enabled.to_string()),
                        kv("walk_mode", walk_status.map(|w| w.0.as_str().to_string()).unwrap_or_default()),
                        kv("walk_command", walk_status.map(|w| format!("vx {:.3} vy {:.3} yaw {:.3}", w.1.vx_m_s, w.1.vy_m_s, w.1.yaw_rate_rad_s)).unwrap_or_default()),
                        kv("walk_head_error", walk_status.and_then(|w| w.2).map(|f| format!("{:.3} m {:.3} rad", f.distance_m, f.yaw_error_rad)).unwrap_or_default()),
                        kv("estop", estop.to_string()),
                    ],
                };
                let _ = diagnostics.publish(DiagnosticArray { header: Header { stamp: node.now(), frame_id: String::new() }, status: vec![status, node.drop_status()] });
            }
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use node_runtime::shutdown::Shutdown;
    use node_runtime::time::Clock;

    const CONTROL_HZ: f64 = 30.0;
    /// Three 100 Hz state topics, as a robot (or the tests' peer) sends them.
    const STATE_MESSAGES_HZ: f64 = 300.0;

    /// Runs the controller's select pattern for `duration` with state messages arriving at
    /// STATE_MESSAGES_HZ; returns (ticks, messages).
    fn ticks_among_messages(duration: Duration) -> (u32, u32) {
        let shutdown = Shutdown::new();
        let ticks = control_ticks(Rate::new(Clock::system(), shutdown.clone(), CONTROL_HZ)).fuse();
        let messages =
            control_ticks(Rate::new(Clock::system(), shutdown, STATE_MESSAGES_HZ)).fuse();
        futures::pin_mut!(ticks, messages);
        let end = Instant::now() + duration;
        let (mut n_ticks, mut n_messages) = (0, 0);
        futures::executor::block_on(async {
            while Instant::now() < end {
                futures::select! {
                    _ = messages.next() => n_messages += 1,
                    _ = ticks.next() => n_ticks += 1,
                }
            }
        });
        (n_ticks, n_messages)
    }

    #[test]
    fn control_ticks_keep_their_rate_while_state_messages_arrive_faster() {
        let duration = Duration::from_secs(1);
        let (ticks, messages) = ticks_among_messages(duration);
        assert!(messages > 100, "the message stream ran: {messages}");
        // A loaded machine may lose ticks (an overrun re-bases the rate), never all of them: the bug
        // gave zero ticks. The bound is loose on purpose: this is not a timing test.
        let expected = CONTROL_HZ * duration.as_secs_f64();
        assert!(
            f64::from(ticks) >= expected / 3.0,
            "{ticks} ticks in {duration:?} among {messages} messages (expected about {expected})"
        );
    }

    #[test]
    fn control_ticks_end_at_shutdown() {
        let shutdown = Shutdown::new();
        let ticks = control_ticks(Rate::new(Clock::system(), shutdown.clone(), CONTROL_HZ));
        futures::pin_mut!(ticks);
        shutdown.request();
        assert_eq!(futures::executor::block_on(ticks.next()), None);
    }

    #[test]
    fn input_watch_reports_only_when_the_missing_set_changes() {
        let mut watch = InputWatch::default();
        let timeout_s = 0.25;
        watch.update(
            &[("joint_states", None), ("imu", Some(0.0))],
            0.1,
            timeout_s,
        );
        assert_eq!(watch.reported, Some(vec!["joint_states"]));
        watch.update(
            &[("joint_states", Some(0.2)), ("imu", Some(0.0))],
            0.2,
            timeout_s,
        );
        assert_eq!(watch.reported, Some(vec![]));
        // imu goes stale
        watch.update(
            &[("joint_states", Some(0.5)), ("imu", Some(0.0))],
            0.5,
            timeout_s,
        );
        assert_eq!(watch.reported, Some(vec!["imu"]));
    }
}
