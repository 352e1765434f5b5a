//! The learned locomotion controller's logic, free of DDS and of ONNX Runtime: the training contract of
//! a velocity-commanded G1 29-DoF walking policy (holosoma's `loco-g1-29dof`), its observation, its gait
//! clock, the outer loop that turns a head target into velocity commands, and the fall detector.
//!
//! The policy owns the legs and balance; the arms follow the hand targets through [`crate::arm_reach`];
//! the head target moves the robot through (vx, vy, yaw rate). A reach happens standing: inside the stop
//! band the command is exactly zero, which holds the gait clock in its standing phase.

use crate::g1::NUM_JOINTS;
use nalgebra::{Isometry3, UnitQuaternion, Vector2, Vector3};
use std::f64::consts::PI;

/// Width of the policy's observation vector.
pub const OBSERVATION_DIM: usize = 100;

/// What a walking policy was trained with, besides what its ONNX file says about itself (joint names,
/// gains, command ranges: [`crate::locomotion_policy`] reads and checks those).
#[derive(Debug, Clone, PartialEq)]
pub struct LocomotionSpec {
    /// Joint angles (rad, motor order) that the observation's `dof_pos` and the action are relative to.
    pub default_q: [f64; NUM_JOINTS],
    /// q* = default + action_scale · clip(a, ±action_clip).
    pub action_scale: f64,
    pub action_clip: f64,
    /// Observation scales.
    pub angular_velocity_scale: f64,
    pub joint_velocity_scale: f64,
    /// Gait clock: one full cycle of both feet takes this long.
    pub gait_period_s: f64,
    /// The rate the policy was trained at (one observation, one action per tick).
    pub policy_rate_hz: f64,
    /// Commands whose linear and angular norms are both below this mean "stand" (gait clock held).
    pub standing_command_threshold: f64,
}

/// holosoma-inference 0.1.3 `loco-g1-29dof` (config_values/robot.py `g1_29dof`, task.py, observation.py):
/// the contract of `ppo_g1_29dof.onnx` and `fastsac_g1_29dof.onnx`.
pub const HOLOSOMA_G1_29DOF: LocomotionSpec = LocomotionSpec {
    default_q: [
        -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, // left leg
        -0.312, 0.0, 0.0, 0.669, -0.363, 0.0, // right leg
        0.0, 0.0, 0.0, // waist
        0.2, 0.2, 0.0, 0.6, 0.0, 0.0, 0.0, // left arm
        0.2, -0.2, 0.0, 0.6, 0.0, 0.0, 0.0, // right arm
    ],
    action_scale: 0.25,
    action_clip: 100.0,
    angular_velocity_scale: 0.25,
    joint_velocity_scale: 0.05,
    gait_period_s: 1.0,
    policy_rate_hz: 50.0,
    standing_command_threshold: 0.01,
};

impl LocomotionSpec {
    /// Joint position targets (rad, motor order) for one raw policy output.
    pub fn joint_targets(&self, action: &[f32; NUM_JOINTS]) -> [f64; NUM_JOINTS] {
        std::array::from_fn(|i| {
            self.default_q[i]
                + self.action_scale * (action[i] as f64).clamp(-self.action_clip, self.action_clip)
        })
    }
}

/// A body velocity command: forward and left speed (m/s) in the pelvis' heading frame, yaw rate (rad/s).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VelocityCommand {
    pub vx_m_s: f64,
    pub vy_m_s: f64,
    pub yaw_rate_rad_s: f64,
}

impl VelocityCommand {
    pub const STAND: VelocityCommand = VelocityCommand {
        vx_m_s: 0.0,
        vy_m_s: 0.0,
        yaw_rate_rad_s: 0.0,
    };

    pub fn is_stand(&self, threshold: f64) -> bool {
        self.vx_m_s.hypot(self.vy_m_s) < threshold && self.yaw_rate_rad_s.abs() < threshold
    }
}

/// The gait clock of both feet (rad, in [-π, π)). Standing holds both at π; walking restarts at (0, π).
#[derive(Debug, Clone, PartialEq)]
pub struct GaitPhase {
    phase_rad: [f64; 2],
    standing: bool,
    step_rad: f64,
    threshold: f64,
}

fn wrap_pi(x: f64) -> f64 {
    // fmod(x + π, 2π) − π with C's sign rule (the training code's), not rem_euclid.
    (x + PI) % (2.0 * PI) - PI
}

impl GaitPhase {
    pub fn new(spec: &LocomotionSpec) -> Self {
        GaitPhase {
            phase_rad: [0.0, PI],
            standing: false,
            step_rad: 2.0 * PI / (spec.policy_rate_hz * spec.gait_period_s),
            threshold: spec.standing_command_threshold,
        }
    }

    /// One policy tick under `command` (called before the observation of that tick is built).
    pub fn advance(&mut self, command: &VelocityCommand) {
        for p in &mut self.phase_rad {
            *p = wrap_pi(*p + self.step_rad);
        }
        if command.is_stand(self.threshold) {
            self.phase_rad = [PI, PI];
            self.standing = true;
        } else if self.standing {
            self.phase_rad = [0.0, PI];
            self.standing = false;
        }
    }

    pub fn phase_rad(&self) -> [f64; 2] {
        self.phase_rad
    }

    pub fn standing(&self) -> bool {
        self.standing
    }
}

/// The measured robot state one tick of the policy reads.
#[derive(Debug, Clone, PartialEq)]
pub struct ProprioState {
    /// Pelvis orientation in world (IMU), w x y z.
    pub imu_quaternion_wxyz: [f64; 4],
    /// Pelvis angular velocity in the pelvis frame (IMU gyroscope), rad/s.
    pub gyroscope_rad_s: [f64; 3],
    pub joint_position_rad: [f64; NUM_JOINTS],
    pub joint_velocity_rad_s: [f64; NUM_JOINTS],
}

/// Gravity's direction in the pelvis frame: Rᵀ (0, 0, −1).
pub fn projected_gravity(imu_quaternion_wxyz: &[f64; 4]) -> Vector3<f64> {
    let [w, x, y, z] = *imu_quaternion_wxyz;
    let r = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    r.inverse() * Vector3::new(0.0, 0.0, -1.0)
}

/// The observation: the training code concatenates its terms in alphabetical order of their names
/// (actions, base_ang_vel, command_ang_vel, command_lin_vel, cos_phase, dof_pos, dof_vel,
/// projected_gravity, sin_phase), one frame of history, no clipping.
pub fn observation(
    spec: &LocomotionSpec,
    state: &ProprioState,
    command: &VelocityCommand,
    phase: &GaitPhase,
    last_action: &[f32; NUM_JOINTS],
) -> [f32; OBSERVATION_DIM] {
    let mut obs = [0f32; OBSERVATION_DIM];
    let mut k = 0;
    let mut put = |v: f64| {
        obs[k] = v as f32;
        k += 1;
    };
    for a in last_action {
        put(*a as f64);
    }
    for w in state.gyroscope_rad_s {
        put(w * spec.angular_velocity_scale);
    }
    put(command.yaw_rate_rad_s);
    put(command.vx_m_s);
    put(command.vy_m_s);
    let p = phase.phase_rad();
    put(p[0].cos());
    put(p[1].cos());
    for i in 0..NUM_JOINTS {
        put(state.joint_position_rad[i] - spec.default_q[i]);
    }
    for dq in state.joint_velocity_rad_s {
        put(dq * spec.joint_velocity_scale);
    }
    let g = projected_gravity(&state.imu_quaternion_wxyz);
    put(g.x);
    put(g.y);
    put(g.z);
    put(p[0].sin());
    put(p[1].sin());
    debug_assert_eq!(k, OBSERVATION_DIM);
    obs
}

/// Gains and limits of the loop from the head target to the velocity command.
#[derive(Debug, Clone, PartialEq)]
pub struct FollowerGains {
    /// Speed command per metre of horizontal head error (1/s).
    pub position_gain: f64,
    /// Yaw rate per radian of heading error (1/s), and its integral (1/s²) against drift.
    pub yaw_gain: f64,
    pub yaw_integral_gain: f64,
    /// The integral never contributes more than this (rad/s).
    pub yaw_integral_limit_rad_s: f64,
    pub max_forward_m_s: f64,
    pub max_backward_m_s: f64,
    pub max_lateral_m_s: f64,
    pub max_yaw_rate_rad_s: f64,
    /// Stop band: inside both the command is exactly zero (the robot stands) ...
    pub stop_distance_m: f64,
    pub stop_yaw_rad: f64,
    /// ... and it walks again only when its *target* has moved this far from where it was when the robot
    /// came to a stand (or, before the first stand, when the target is this far from the robot) ...
    pub start_distance_m: f64,
    pub start_yaw_rad: f64,
    /// ... or when the robot itself has drifted this far from a still target. A standing robot that walked
    /// back after every few centimetres of its own drift (the policy drifts while the arms reach) took steps
    /// in the middle of each reach, with its arms out, into the furniture it reached over.
    pub max_standing_drift_m: f64,
    pub max_standing_drift_rad: f64,
    /// A walk slower than this is raised to it (the policy steps in place below about this speed).
    pub min_walk_speed_m_s: f64,
    /// A target moving faster than this (low-passed over `target_speed_tau_s`) keeps the robot walking
    /// inside the stop band and starts it walking: a walk that followed a moving target in stops and
    /// starts shook the camera, and the tracker lost the goal.
    pub moving_target_m_s: f64,
    pub target_speed_tau_s: f64,
    /// Share of the target's own velocity added to the command (feed-forward; the rest is the position loop).
    pub velocity_feedforward: f64,
}

impl Default for FollowerGains {
    fn default() -> Self {
        FollowerGains {
            position_gain: 1.5,
            yaw_gain: 1.5,
            yaw_integral_gain: 0.3,
            yaw_integral_limit_rad_s: 0.3,
            max_forward_m_s: 0.6,
            max_backward_m_s: 0.3,
            max_lateral_m_s: 0.3,
            max_yaw_rate_rad_s: 0.8,
            stop_distance_m: 0.08,
            stop_yaw_rad: 0.08,
            start_distance_m: 0.15,
            start_yaw_rad: 0.2,
            max_standing_drift_m: 0.2,
            max_standing_drift_rad: 0.2,
            min_walk_speed_m_s: 0.1,
            moving_target_m_s: 0.05,
            target_speed_tau_s: 0.3,
            velocity_feedforward: 1.0,
        }
    }
}

impl FollowerGains {
    /// Rules the loop relies on; `Err` names the first one broken.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("position_gain", self.position_gain),
            ("yaw_gain", self.yaw_gain),
            ("max_forward_m_s", self.max_forward_m_s),
            ("max_lateral_m_s", self.max_lateral_m_s),
            ("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s),
            ("stop_distance_m", self.stop_distance_m),
            ("stop_yaw_rad", self.stop_yaw_rad),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be > 0 (got {v})"));
            }
        }
        let non_negative = [
            ("yaw_integral_gain", self.yaw_integral_gain),
            ("yaw_integral_limit_rad_s", self.yaw_integral_limit_rad_s),
            ("max_backward_m_s", self.max_backward_m_s),
            ("min_walk_speed_m_s", self.min_walk_speed_m_s),
            ("moving_target_m_s", self.moving_target_m_s),
            ("velocity_feedforward", self.velocity_feedforward),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be >= 0 (got {v})"));
            }
        }
        if !(self.target_speed_tau_s.is_finite() && self.target_speed_tau_s > 0.0) {
            return Err(format!(
                "target_speed_tau_s must be > 0 (got {})",
                self.target_speed_tau_s
            ));
        }
        if self.start_distance_m < self.stop_distance_m {
            return Err(format!(
                "start_distance_m ({}) must be >= stop_distance_m ({}): the stop band needs hysteresis",
                self.start_distance_m, self.stop_distance_m
            ));
        }
        if self.max_standing_drift_m < self.stop_distance_m
            || self.max_standing_drift_rad < self.stop_yaw_rad
        {
            return Err(format!(
                "max_standing_drift_m/_rad ({}, {}) must be >= stop_distance_m/stop_yaw_rad",
                self.max_standing_drift_m, self.max_standing_drift_rad
            ));
        }
        if self.start_yaw_rad < self.stop_yaw_rad {
            return Err(format!(
                "start_yaw_rad ({}) must be >= stop_yaw_rad ({})",
                self.start_yaw_rad, self.stop_yaw_rad
            ));
        }
        if self.min_walk_speed_m_s > self.max_forward_m_s {
            return Err(format!(
                "min_walk_speed_m_s ({}) must be <= max_forward_m_s ({})",
                self.min_walk_speed_m_s, self.max_forward_m_s
            ));
        }
        Ok(())
    }
}

/// Heading of a pose: the angle of its x axis projected on the floor.
pub fn yaw_of(rotation: &UnitQuaternion<f64>) -> f64 {
    let x = rotation * Vector3::x();
    x.y.atan2(x.x)
}

fn wrap_angle(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// The outer loop: head tracking frame target (world) and measured head tracking frame → velocity
/// command. Position error is taken in the measured heading frame; heading error against the target's
/// heading, with a clamped integral. Inside the stop band it commands exactly [`VelocityCommand::STAND`].
#[derive(Debug, Clone)]
pub struct HeadFollower {
    gains: FollowerGains,
    walking: bool,
    yaw_integral_rad_s: f64,
    /// The target's last horizontal position and its low-passed velocity (world, m/s).
    last_target_xy: Option<Vector2<f64>>,
    target_velocity: Vector2<f64>,
    /// Where the target was (xy, heading) when the robot last came to a stand.
    stood_at_target: Option<(Vector2<f64>, f64)>,
    /// The walk under way goes somewhere new (the target moved), not back to a still target.
    travelling: bool,
}

/// What the follower decided in one tick (for diagnostics).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerOutput {
    pub command: VelocityCommand,
    pub walking: bool,
    /// Horizontal distance from the measured to the target head (m) and heading error (rad).
    pub distance_m: f64,
    pub yaw_error_rad: f64,
    /// The target's own speed (low-passed, m/s).
    pub target_speed_m_s: f64,
    /// Walking because the target moved (true) or to correct the robot's own drift from a still target.
    pub travelling: bool,
}

impl HeadFollower {
    pub fn new(gains: FollowerGains) -> Self {
        HeadFollower {
            gains,
            walking: false,
            yaw_integral_rad_s: 0.0,
            last_target_xy: None,
            target_velocity: Vector2::zeros(),
            stood_at_target: None,
            travelling: false,
        }
    }

    pub fn gains(&self) -> &FollowerGains {
        &self.gains
    }

    /// Back to standing with a clean integral (after an enable, an estop or a fall).
    pub fn reset(&mut self) {
        self.walking = false;
        self.yaw_integral_rad_s = 0.0;
        self.last_target_xy = None;
        self.target_velocity = Vector2::zeros();
        self.stood_at_target = None;
        self.travelling = false;
    }

    pub fn update(
        &mut self,
        target: &Isometry3<f64>,
        measured: &Isometry3<f64>,
        dt_s: f64,
    ) -> FollowerOutput {
        let g = &self.gains;
        let heading = yaw_of(&measured.rotation);
        let error_world = Vector2::new(
            target.translation.x - measured.translation.x,
            target.translation.y - measured.translation.y,
        );
        let (s, c) = heading.sin_cos();
        let error_body = Vector2::new(
            c * error_world.x + s * error_world.y,
            -s * error_world.x + c * error_world.y,
        );
        let distance_m = error_body.norm();
        let yaw_error_rad = wrap_angle(yaw_of(&target.rotation) - heading);
        let target_xy = Vector2::new(target.translation.x, target.translation.y);
        if let (Some(last), true) = (self.last_target_xy, dt_s > 0.0) {
            let alpha = dt_s / (g.target_speed_tau_s + dt_s);
            self.target_velocity += alpha * ((target_xy - last) / dt_s - self.target_velocity);
        }
        self.last_target_xy = Some(target_xy);
        let target_speed_m_s = self.target_velocity.norm();
        let moving = target_speed_m_s > g.moving_target_m_s;
        let target_yaw = yaw_of(&target.rotation);
        if self.walking {
            if !moving && distance_m < g.stop_distance_m && yaw_error_rad.abs() < g.stop_yaw_rad {
                self.walking = false;
                self.stood_at_target = Some((target_xy, target_yaw));
            }
        } else {
            let target_moved = match self.stood_at_target {
                Some((xy, yaw)) => {
                    (target_xy - xy).norm() > g.start_distance_m
                        || wrap_angle(target_yaw - yaw).abs() > g.start_yaw_rad
                }
                None => distance_m > g.start_distance_m || yaw_error_rad.abs() > g.start_yaw_rad,
            };
            let drifted = distance_m > g.max_standing_drift_m
                || yaw_error_rad.abs() > g.max_standing_drift_rad;
            if moving || target_moved || drifted {
                self.walking = true;
                self.travelling = moving || target_moved;
            }
        }
        if self.walking && moving {
            self.travelling = true;
        }
        if !self.walking {
            self.yaw_integral_rad_s = 0.0;
            self.travelling = false;
            return FollowerOutput {
                command: VelocityCommand::STAND,
                walking: false,
                distance_m,
                yaw_error_rad,
                target_speed_m_s,
                travelling: false,
            };
        }
        self.yaw_integral_rad_s = (self.yaw_integral_rad_s
            + g.yaw_integral_gain * yaw_error_rad * dt_s)
            .clamp(-g.yaw_integral_limit_rad_s, g.yaw_integral_limit_rad_s);
        let feedforward = Vector2::new(
            c * self.target_velocity.x + s * self.target_velocity.y,
            -s * self.target_velocity.x + c * self.target_velocity.y,
        ) * g.velocity_feedforward;
        let mut v = error_body * g.position_gain + feedforward;
        v.x = v.x.clamp(-g.max_backward_m_s, g.max_forward_m_s);
        v.y = v.y.clamp(-g.max_lateral_m_s, g.max_lateral_m_s);
        let speed = v.norm();
        if distance_m > g.stop_distance_m && speed > 1e-9 && speed < g.min_walk_speed_m_s {
            v *= g.min_walk_speed_m_s / speed;
        }
        let yaw_rate = (g.yaw_gain * yaw_error_rad + self.yaw_integral_rad_s)
            .clamp(-g.max_yaw_rate_rad_s, g.max_yaw_rate_rad_s);
        FollowerOutput {
            command: VelocityCommand {
                vx_m_s: v.x,
                vy_m_s: v.y,
                yaw_rate_rad_s: yaw_rate,
            },
            walking: true,
            distance_m,
            yaw_error_rad,
            target_speed_m_s,
            travelling: self.travelling,
        }
    }
}

/// Limits past which the robot is taken to have fallen.
#[derive(Debug, Clone, PartialEq)]
pub struct FallLimits {
    /// Angle between the pelvis' z axis and the world's up (rad).
    pub max_tilt_rad: f64,
    /// Pelvis height above the floor (m).
    pub min_pelvis_height_m: f64,
}

impl Default for FallLimits {
    fn default() -> Self {
        FallLimits {
            max_tilt_rad: 0.8,
            min_pelvis_height_m: 0.45,
        }
    }
}

/// Why the fall detector fired.
#[derive(Debug, Clone, PartialEq)]
pub enum Fall {
    Tilt { tilt_rad: f64 },
    Low { pelvis_height_m: f64 },
}

impl std::fmt::Display for Fall {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fall::Tilt { tilt_rad } => write!(f, "pelvis tilted {:.0} deg", tilt_rad.to_degrees()),
            Fall::Low { pelvis_height_m } => {
                write!(f, "pelvis {pelvis_height_m:.2} m above the floor")
            }
        }
    }
}

impl FallLimits {
    /// `Some` when the pelvis (IMU orientation, height from the head pose) is past a limit.
    pub fn check(&self, imu_quaternion_wxyz: &[f64; 4], pelvis_height_m: f64) -> Option<Fall> {
        let g = projected_gravity(imu_quaternion_wxyz);
        let tilt_rad = (-g.z).clamp(-1.0, 1.0).acos();
        if tilt_rad > self.max_tilt_rad {
            return Some(Fall::Tilt { tilt_rad });
        }
        if pelvis_height_m < self.min_pelvis_height_m {
            return Some(Fall::Low { pelvis_height_m });
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    fn pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, 1.2),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    fn level() -> [f64; 4] {
        [1.0, 0.0, 0.0, 0.0]
    }

    #[test]
    fn the_observation_follows_the_alphabetical_term_order_with_the_training_scales() {
        let spec = HOLOSOMA_G1_29DOF;
        let mut q = spec.default_q;
        q[3] += 0.1; // left knee
        let mut dq = [0.0; NUM_JOINTS];
        dq[0] = 2.0;
        let state = ProprioState {
            imu_quaternion_wxyz: level(),
            gyroscope_rad_s: [0.4, -0.8, 1.2],
            joint_position_rad: q,
            joint_velocity_rad_s: dq,
        };
        let command = VelocityCommand {
            vx_m_s: 0.5,
            vy_m_s: -0.2,
            yaw_rate_rad_s: 0.3,
        };
        let mut phase = GaitPhase::new(&spec);
        phase.advance(&command);
        let mut last = [0f32; NUM_JOINTS];
        last[28] = 7.0;
        let o = observation(&spec, &state, &command, &phase, &last);
        assert_eq!(o[28], 7.0, "actions first");
        assert_eq!(&o[29..32], &[0.1, -0.2, 0.3], "gyro x 0.25");
        assert_eq!(o[32], 0.3, "command_ang_vel");
        assert_eq!(&o[33..35], &[0.5, -0.2], "command_lin_vel");
        let step = 2.0 * PI * 0.02;
        assert!(
            (o[35] as f64 - step.cos()).abs() < 1e-6,
            "cos of the left phase"
        );
        assert!((o[36] as f64 - wrap_pi(PI + step).cos()).abs() < 1e-6);
        assert!(
            (o[37 + 3] - 0.1).abs() < 1e-6,
            "dof_pos relative to the default"
        );
        assert_eq!(o[37], 0.0);
        assert!((o[66] - 0.1).abs() < 1e-7, "dof_vel x 0.05");
        assert_eq!(
            &o[95..98],
            &[0.0, 0.0, -1.0],
            "projected gravity of a level pelvis"
        );
        assert!(
            (o[98] as f64 - step.sin()).abs() < 1e-6,
            "sin of the left phase last"
        );
    }

    #[test]
    fn projected_gravity_of_a_pitched_pelvis_points_forward() {
        // Pitched nose-down by 0.3 rad: gravity has a +x component in the pelvis frame.
        let r = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.3);
        let q = r.quaternion();
        let g = projected_gravity(&[q.w, q.i, q.j, q.k]);
        assert!((g.x - 0.3f64.sin()).abs() < 1e-12, "{g}");
        assert!((g.z + 0.3f64.cos()).abs() < 1e-12);
    }

    #[test]
    fn the_gait_clock_holds_while_standing_and_restarts_at_zero_and_pi() {
        let spec = HOLOSOMA_G1_29DOF;
        let mut phase = GaitPhase::new(&spec);
        let walk = VelocityCommand {
            vx_m_s: 0.3,
            ..Default::default()
        };
        for _ in 0..10 {
            phase.advance(&walk);
        }
        let step = 2.0 * PI / 50.0;
        assert!((phase.phase_rad()[0] - 10.0 * step).abs() < 1e-9);
        assert!(!phase.standing());
        for _ in 0..30 {
            phase.advance(&walk);
        }
        // 40 ticks: left at 40 steps = 0.8 cycle → wrapped to 1.6π − 2π.
        assert!((phase.phase_rad()[0] - (40.0 * step - 2.0 * PI)).abs() < 1e-9);
        phase.advance(&VelocityCommand::STAND);
        assert_eq!(phase.phase_rad(), [PI, PI]);
        assert!(phase.standing());
        phase.advance(&VelocityCommand::STAND);
        assert_eq!(phase.phase_rad(), [PI, PI], "held while standing");
        phase.advance(&walk);
        assert_eq!(phase.phase_rad(), [0.0, PI], "walking restarts the clock");
        // A command below the threshold counts as standing.
        phase.advance(&VelocityCommand {
            vx_m_s: 0.005,
            ..Default::default()
        });
        assert!(phase.standing());
    }

    #[test]
    fn actions_are_clipped_and_scaled_about_the_default_pose() {
        let spec = HOLOSOMA_G1_29DOF;
        let mut a = [0f32; NUM_JOINTS];
        a[0] = 1.0;
        a[1] = 500.0;
        let q = spec.joint_targets(&a);
        assert!((q[0] - (-0.312 + 0.25)).abs() < 1e-12);
        assert!((q[1] - 25.0).abs() < 1e-12, "clipped at 100");
        assert_eq!(q[3], 0.669);
    }

    #[test]
    fn the_follower_walks_towards_a_target_ahead_and_stands_exactly_inside_the_stop_band() {
        let mut f = HeadFollower::new(FollowerGains {
            stop_distance_m: 0.06,
            stop_yaw_rad: 0.06,
            start_distance_m: 0.12,
            start_yaw_rad: 0.15,
            // The band alone: these targets jump, they do not move.
            velocity_feedforward: 0.0,
            moving_target_m_s: f64::INFINITY,
            ..Default::default()
        });
        let measured = pose(0.0, 0.0, 0.0);
        let out = f.update(&pose(2.0, 0.0, 0.0), &measured, 0.02);
        assert!(out.walking);
        assert_eq!(out.command.vx_m_s, 0.6, "clamped to max_forward_m_s");
        assert_eq!(out.command.vy_m_s, 0.0);
        // Inside the start band but outside the stop band while walking: keeps walking, at least min speed.
        let out = f.update(&pose(0.08, 0.0, 0.0), &measured, 0.02);
        assert!(out.walking);
        assert!(
            (out.command.vx_m_s - 0.12).abs() < 1e-12,
            "{:?}",
            out.command
        );
        let out = f.update(&pose(0.065, 0.0, 0.0), &measured, 0.02);
        assert!(out.walking);
        assert!(
            (out.command.vx_m_s - 0.1).abs() < 1e-12,
            "raised to min_walk_speed_m_s"
        );
        let out = f.update(&pose(0.03, 0.01, 0.02), &measured, 0.02);
        assert!(!out.walking);
        assert_eq!(out.command, VelocityCommand::STAND, "exactly zero");
        // Hysteresis: a target that creeps 0.1 m away does not start a walk.
        let out = f.update(&pose(0.1, 0.0, 0.0), &measured, 0.02);
        assert_eq!(out.command, VelocityCommand::STAND);
        let out = f.update(&pose(0.2, 0.0, 0.0), &measured, 0.02);
        assert!(out.walking);
    }

    #[test]
    fn a_standing_robot_walks_again_when_its_target_moves_not_when_it_drifts_a_little() {
        let mut f = HeadFollower::new(FollowerGains::default());
        let target = pose(1.0, 0.0, 0.0);
        assert!(f.update(&target, &pose(0.0, 0.0, 0.0), 0.02).walking);
        assert!(
            !f.update(&target, &pose(0.97, 0.0, 0.0), 0.02).walking,
            "stands in the stop band"
        );
        for _ in 0..50 {
            // The robot drifts 0.17 m back while standing (a reach): beyond start_distance_m, within the drift limit.
            assert!(!f.update(&target, &pose(0.83, 0.03, 0.1), 0.02).walking);
        }
        // Drift past max_standing_drift_m walks it back, as a correction (not travelling).
        let back = f.update(&target, &pose(0.75, 0.0, 0.0), 0.02);
        assert!(back.walking && !back.travelling, "{back:?}");
        assert!(!f.update(&target, &pose(1.0, 0.0, 0.0), 0.02).walking);
        // A target that jumps 0.2 m (beyond start_distance_m) starts a walk although the robot is near it.
        let mut jumped = None;
        for _ in 0..50 {
            jumped = Some(f.update(&pose(1.2, 0.0, 0.0), &pose(1.05, 0.0, 0.0), 0.02));
        }
        let jumped = jumped.unwrap();
        assert!(jumped.walking && jumped.travelling, "{jumped:?}");
    }

    #[test]
    fn a_moving_target_keeps_the_robot_walking_with_its_velocity_fed_forward() {
        let mut f = HeadFollower::new(FollowerGains::default());
        let measured = pose(0.0, 0.0, 0.0);
        // The target creeps ahead at 0.3 m/s, never leaving the stop band's distance of the robot.
        let mut out = f.update(&pose(0.0, 0.0, 0.0), &measured, 0.02);
        assert!(!out.walking);
        for k in 1..=100 {
            let x = 0.3 * 0.02 * f64::from(k);
            out = f.update(&pose(x, 0.0, 0.0), &pose(x - 0.03, 0.0, 0.0), 0.02);
        }
        assert!(out.walking, "walking while the target moves: {out:?}");
        assert!((out.target_speed_m_s - 0.3).abs() < 0.01, "{out:?}");
        // 0.3 m/s fed forward plus 1.5/s × 0.03 m.
        assert!(
            (out.command.vx_m_s - 0.345).abs() < 0.01,
            "{:?}",
            out.command
        );
        // The target stops: once its speed has decayed the robot stands.
        for _ in 0..100 {
            out = f.update(&pose(0.6, 0.0, 0.0), &pose(0.58, 0.0, 0.0), 0.02);
        }
        assert!(!out.walking, "{out:?}");
        assert_eq!(out.command, VelocityCommand::STAND);
    }

    #[test]
    fn the_follower_takes_the_error_in_the_robots_heading_frame_and_turns_the_short_way() {
        let mut f = HeadFollower::new(FollowerGains {
            start_distance_m: 0.12,
            velocity_feedforward: 0.0,
            moving_target_m_s: f64::INFINITY,
            ..Default::default()
        });
        // Robot faces +y; a target 0.15 m to world +x is to its right (−y in its frame).
        let measured = pose(0.0, 0.0, PI / 2.0);
        let out = f.update(&pose(0.15, 0.0, PI / 2.0), &measured, 0.02);
        assert!(out.command.vx_m_s.abs() < 1e-12);
        assert!(
            (out.command.vy_m_s + 0.225).abs() < 1e-12,
            "{:?}",
            out.command
        );
        // Heading 170° → −170°: 20° to the left, not 340° to the right.
        let measured = pose(0.0, 0.0, 170f64.to_radians());
        let out = f.update(&pose(0.0, 0.0, -170f64.to_radians()), &measured, 0.02);
        assert!(out.command.yaw_rate_rad_s > 0.0);
        assert!((out.yaw_error_rad - 20f64.to_radians()).abs() < 1e-9);
    }

    #[test]
    fn the_yaw_integral_is_bounded_and_cleared_when_standing() {
        let gains = FollowerGains {
            velocity_feedforward: 0.0,
            moving_target_m_s: f64::INFINITY,
            ..Default::default()
        };
        let mut f = HeadFollower::new(gains.clone());
        let measured = pose(0.0, 0.0, 0.0);
        let target = pose(1.0, 0.0, 0.1);
        let mut last = VelocityCommand::STAND;
        for _ in 0..10_000 {
            last = f.update(&target, &measured, 0.02).command;
        }
        let bound = gains.yaw_gain * 0.1 + gains.yaw_integral_limit_rad_s;
        assert!((last.yaw_rate_rad_s - bound).abs() < 1e-9, "{last:?}");
        f.update(&measured, &measured, 0.02);
        assert_eq!(f.yaw_integral_rad_s, 0.0);
    }

    #[test]
    fn follower_gains_without_hysteresis_are_refused() {
        let gains = FollowerGains {
            start_distance_m: 0.01,
            ..Default::default()
        };
        let err = gains.validate().unwrap_err();
        assert!(err.contains("start_distance_m"), "{err}");
        assert!(FollowerGains::default().validate().is_ok());
    }

    #[test]
    fn the_fall_detector_fires_on_tilt_or_a_low_pelvis_only() {
        let limits = FallLimits::default();
        assert_eq!(limits.check(&level(), 0.78), None);
        let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.5);
        let q = r.quaternion();
        assert_eq!(
            limits.check(&[q.w, q.i, q.j, q.k], 0.78),
            None,
            "0.5 rad is a lean"
        );
        let r = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 1.2);
        let q = r.quaternion();
        match limits.check(&[q.w, q.i, q.j, q.k], 0.78) {
            Some(Fall::Tilt { tilt_rad }) => assert!((tilt_rad - 1.2).abs() < 1e-9),
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            limits.check(&level(), 0.3),
            Some(Fall::Low { .. })
        ));
    }
}
