//! The `locomotion` backend as one tick: walking policy (legs, waist, balance), head follower (head target
//! → velocity command), arm IK (hand targets), fall detector, and the rules that decide which of them
//! commands the motors. No DDS: the node feeds it the measured state and publishes what it returns.
//!
//! Modes, checked in [`LocomotionController::tick`]:
//! - `Holding`: the hardware is not ACTIVE yet (or the body is not near the policy's default pose):
//!   command the default pose with the policy's gains, so the bridge's ramp brings the robot there.
//! - `Walking`: the hardware is ACTIVE and the legs have been within `engage_tolerance_rad` of the
//!   default pose: the policy runs (from a fresh gait clock). It stays engaged while the hardware is.
//! - `Fallen`: tilt or pelvis height past [`FallLimits`]: damping only (kp 0, `fall_damping_kd`), latched
//!   until [`LocomotionController::reset`] (the node calls it on `wbc/enable`).
//!
//! Where the legs walk to: the waist (`head_link`) the head target implies, not the head itself. A reach
//! leans the torso about the waist, which carries the head forward (0.15–0.2 m over a counter); the walking
//! policy cannot lean, and following the head there walked the hips and wrists into the counter. So the
//! follower compares the target's waist with the measured waist, as the kinematic tracker places its feet.
//!
//! Who moves the arms: standing (exactly zero command), the QP IK moves an arm towards its hand target in
//! the world (a reach is made standing) once that target lies `arm_takeover_m` from where the policy's own
//! arm puts the hand (the other arm stays the policy's), optionally with the waist turning the torso to the
//! head target's orientation (`waist_follows_head`, off by default); walking, the policy's own arm actions, as it was trained. Arms held at a
//! world target while the body walked and swayed under them swung against every step, and the policy fell
//! (measured: the G1 walked backwards and went down within 15 s); arms held fixed on the torso let it walk
//! at half the speed and stall 0.2 m short of the target, stepping in place without its arm swing.
//! The hand-over blends the two joint targets over `hand_blend_s`.

use crate::arm_reach::{ArmCosts, ArmReach, ARM_JOINTS, ARM_MIRROR, LEFT_ARM, RIGHT_ARM, WAIST};
use crate::crouch::{
    ankle_stiffness, standing_gravity_torque, CrouchConfig, CrouchRules, Posture, Settling, ANKLES,
};
use crate::g1::NUM_JOINTS;
use crate::kinematic_tracker::KinematicTracker;
use crate::locomotion::{
    Fall, FallLimits, FollowerGains, FollowerOutput, HeadFollower, LocomotionSpec, ProprioState,
    VelocityCommand,
};
use crate::locomotion_policy::{LocomotionPolicy, PolicyMetadata};
use crate::observation::SiteTargets;
use crate::policy::PolicyError;
use ik::kinematics::Model;
use nalgebra::{Isometry3, Translation3};
use std::path::Path;
use std::sync::Arc;

#[derive(Debug, Clone, PartialEq)]
pub struct LocomotionConfig {
    pub follower: FollowerGains,
    pub fall: FallLimits,
    pub arms: ArmCosts,
    /// The arms follow the hand targets (false: they keep the policy's own arm actions).
    pub arms_follow_hands: bool,
    /// Standing, the waist turns the torso to the head target's orientation (a reach's lean).
    pub waist_follows_head: bool,
    /// Add the arms' gravity torque as feed-forward.
    pub arm_gravity_compensation: bool,
    /// Legs and waist within this of the default pose (rad, every joint) engage the policy.
    pub engage_tolerance_rad: f64,
    /// Time to blend the arms between the IK (standing) and the policy's own actions (walking).
    pub hand_blend_s: f64,
    /// Standing, the IK takes an arm only when its hand target is this far from where the policy's own arm
    /// puts the hand: the other arm keeps the policy's (both arms moved by the IK made the policy drift).
    pub arm_takeover_m: f64,
    /// The policy reads an arm the IK holds where it commanded that arm itself.
    pub policy_sees_own_arms: bool,
    /// Wherever the policy's own arm actions would move an arm, it is held in this pose instead (left arm,
    /// motor order: shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw; the right arm mirrored), and
    /// the policy reads the arms where it commanded them. `None`: the policy's arm swing. A carry pose keeps
    /// the forearms above table height while the robot walks up to furniture; the swing puts the wrists
    /// 0.27 m ahead of the waist at 0.65 m.
    pub carry_arm_q: Option<[f64; ARM_JOINTS]>,
    /// Damping gain of every motor once fallen (N·m·s/rad).
    pub fall_damping_kd: f64,
    pub inference_threads: usize,
    /// Standing, a head target lower than the policy stands crouches the body (`crouch` module).
    pub crouch: CrouchConfig,
}

impl Default for LocomotionConfig {
    fn default() -> Self {
        LocomotionConfig {
            follower: FollowerGains::default(),
            fall: FallLimits::default(),
            arms: ArmCosts::default(),
            arms_follow_hands: true,
            waist_follows_head: false,
            arm_gravity_compensation: true,
            engage_tolerance_rad: 0.25,
            hand_blend_s: 0.5,
            arm_takeover_m: 0.12,
            policy_sees_own_arms: true,
            carry_arm_q: None,
            fall_damping_kd: 4.0,
            inference_threads: 1,
            crouch: CrouchConfig::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Holding,
    Walking,
    /// Standing on pinned feet, the whole body on the kinematic tracker (`crouch` module).
    Crouching,
    /// Back from a crouch to the policy's default pose; the policy takes over once there.
    Rising,
    Fallen,
}

impl Mode {
    pub fn as_str(&self) -> &'static str {
        match self {
            Mode::Holding => "holding the default pose",
            Mode::Walking => "walking policy engaged",
            Mode::Crouching => "crouching: whole-body posture on the feet",
            Mode::Rising => "rising to the policy's stance",
            Mode::Fallen => "fallen: damping",
        }
    }

    /// The robot stands on its own (the policy, or a posture the policy hands over to and back).
    pub fn engaged(&self) -> bool {
        matches!(self, Mode::Walking | Mode::Crouching | Mode::Rising)
    }
}

/// A crouch or the rise from it: the tracker that plans the posture, and the blend between the
/// joint targets it started from and where it goes.
struct Posed {
    tracker: KinematicTracker,
    /// Joint targets at the start of this phase (motor order).
    from_q: [f64; NUM_JOINTS],
    elapsed_s: f64,
    /// The joint targets sent last tick.
    last_q: [f64; NUM_JOINTS],
    /// Where the measured head stood from the head target (horizontally) when the crouch began: the
    /// tracker's head target is moved by it. The policy stops anywhere in its stop band (0.1 m from
    /// the target); pulled the rest of the way over pinned feet, the crouched G1 leaned sideways and fell.
    head_offset: Translation3<f64>,
}

/// The motor command of a crouched body at blend share `w` (0: the policy's gains, no feed-forward;
/// 1: fully crouched): gains scaled by `crouch.kp_scale`/`kd_scale` (stiffness at most `crouch.max_kp`,
/// never below the policy's), the ankles at least `ankle_kp`
/// (their damping raised in proportion to √kp, the damping ratio kept), the gravity torque × `w`.
fn crouched_motors(
    kp: &[f64; NUM_JOINTS],
    kd: &[f64; NUM_JOINTS],
    c: &CrouchConfig,
    w: f64,
    ankle_kp: f64,
    q: [f64; NUM_JOINTS],
    gravity: [f64; NUM_JOINTS],
) -> MotorTargets {
    let mut out = MotorTargets {
        q,
        kp: std::array::from_fn(|i| {
            (kp[i] * (1.0 + w * (c.kp_scale - 1.0))).min(kp[i].max(c.max_kp))
        }),
        kd: std::array::from_fn(|i| kd[i] * (1.0 + w * (c.kd_scale - 1.0))),
        tau: std::array::from_fn(|i| w * gravity[i]),
    };
    for i in ANKLES {
        let target = out.kp[i] + w * (ankle_kp - out.kp[i]).max(0.0);
        if target > out.kp[i] {
            out.kd[i] *= (target / out.kp[i]).sqrt();
            out.kp[i] = target;
        }
    }
    out
}

impl Posed {
    /// The motor command for joint targets `q`, which the tracker holds now, at crouch share `w`
    /// (see [`crouched_motors`]): the standing gravity torque and the ankle stiffness of that pose.
    fn command(
        &mut self,
        kp: &[f64; NUM_JOINTS],
        kd: &[f64; NUM_JOINTS],
        c: &CrouchConfig,
        w: f64,
        q: [f64; NUM_JOINTS],
    ) -> Result<MotorTargets, LocomotionError> {
        let configuration = self.tracker.configuration();
        let feet = self.tracker.foot_frames();
        let gravity = standing_gravity_torque(configuration, feet, c.contact_moment_weight_m2)?;
        let ankle_kp = ankle_stiffness(configuration, feet, c.ankle_stiffness_margin, c.max_kp);
        self.last_q = q;
        Ok(crouched_motors(kp, kd, c, w, ankle_kp, q, gravity))
    }
}

/// Minimum-jerk share of a blend `elapsed_s` into `duration_s` (0 to 1, zero velocity at both ends).
fn min_jerk(elapsed_s: f64, duration_s: f64) -> f64 {
    let s = (elapsed_s / duration_s).clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// What the tick reads.
#[derive(Debug, Clone)]
pub struct LocomotionInput<'a> {
    pub state: &'a ProprioState,
    /// Pelvis in world (head pose through FK) and the measured tracking frames.
    pub pelvis: Isometry3<f64>,
    pub measured: &'a SiteTargets,
    pub target: &'a SiteTargets,
    /// The motors follow commands (the bridge is ACTIVE).
    pub hardware_active: bool,
}

/// One command for the motors (motor order).
#[derive(Debug, Clone, PartialEq)]
pub struct MotorTargets {
    pub q: [f64; NUM_JOINTS],
    pub kp: [f64; NUM_JOINTS],
    pub kd: [f64; NUM_JOINTS],
    pub tau: [f64; NUM_JOINTS],
}

#[derive(Debug, Clone, PartialEq)]
pub struct LocomotionOutput {
    pub motors: MotorTargets,
    pub mode: Mode,
    /// Set in the tick the fall was detected (once per fall).
    pub fell: Option<Fall>,
    pub follower: Option<FollowerOutput>,
    pub command: VelocityCommand,
}

pub struct LocomotionController {
    policy: LocomotionPolicy,
    follower: HeadFollower,
    arms: ArmReach,
    config: LocomotionConfig,
    mode: Mode,
    /// `head_link` (the waist) in the head tracking frame: both are fixed on the torso.
    waist_in_head: Isometry3<f64>,
    /// Weight of the policy's own arm actions against the IK's: 0 standing, 1 walking (module doc).
    policy_arms: f64,
    /// Which arms (left, right) the IK has taken while standing.
    ik_arms: [bool; 2],
    /// The policy's own joint targets of the last tick.
    last_policy_targets: Option<[f64; NUM_JOINTS]>,
    model: Arc<Model>,
    /// `head_link` height while the policy stands (the crouch rules' reference).
    standing_waist_z_m: Option<f64>,
    /// Crouching or rising.
    posed: Option<Posed>,
    settling: Settling,
}

#[derive(Debug, thiserror::Error)]
pub enum LocomotionError {
    #[error(transparent)]
    Policy(#[from] PolicyError),
    #[error("arm IK: {0}")]
    Ik(#[from] ik::IkError),
    #[error("{0}")]
    Config(String),
}

impl LocomotionController {
    pub fn load(
        policy_path: &Path,
        spec: LocomotionSpec,
        model: Arc<Model>,
        config: LocomotionConfig,
    ) -> Result<Self, LocomotionError> {
        config
            .follower
            .validate()
            .map_err(LocomotionError::Config)?;
        config.crouch.validate().map_err(LocomotionError::Config)?;
        for (name, v) in [
            ("engage_tolerance_rad", config.engage_tolerance_rad),
            ("fall_damping_kd", config.fall_damping_kd),
            ("fall.max_tilt_rad", config.fall.max_tilt_rad),
            ("hand_blend_s", config.hand_blend_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(LocomotionError::Config(format!(
                    "{name} must be > 0 (got {v})"
                )));
            }
        }
        let policy = LocomotionPolicy::load(policy_path, spec.clone(), config.inference_threads)?;
        let arms = ArmReach::new(model.clone(), spec.default_q, config.arms.clone())?;
        let waist_in_head = arms.rest_offset("head_track", "head_link")?;
        Ok(LocomotionController {
            policy,
            follower: HeadFollower::new(config.follower.clone()),
            arms,
            config,
            mode: Mode::Holding,
            waist_in_head,
            policy_arms: 0.0,
            ik_arms: [false, false],
            last_policy_targets: None,
            model,
            standing_waist_z_m: None,
            posed: None,
            settling: Settling::default(),
        })
    }

    pub fn metadata(&self) -> &PolicyMetadata {
        self.policy.metadata()
    }

    pub fn spec(&self) -> &LocomotionSpec {
        self.policy.spec()
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Back to `Holding` with everything fresh (clears a fall).
    pub fn reset(&mut self) {
        self.mode = Mode::Holding;
        self.policy_arms = 0.0;
        self.ik_arms = [false, false];
        self.last_policy_targets = None;
        self.posed = None;
        self.settling.reset();
        self.policy.reset();
        self.follower.reset();
        self.arms.reset();
    }

    /// The policy takes the body again after a rise, from a fresh gait clock as at its first engagement.
    fn hand_back_to_policy(&mut self) {
        self.reset();
        self.mode = Mode::Walking;
    }

    fn crouch_rules(&self) -> CrouchRules<'_> {
        CrouchRules {
            config: &self.config.crouch,
        }
    }

    /// One tick crouched: the tracker steps towards the three targets on pinned feet; the joints get
    /// its pose (blended in from where the policy left them) with the standing gravity torque.
    fn crouch_tick(
        &mut self,
        input: &LocomotionInput,
        dt_s: f64,
    ) -> Result<LocomotionOutput, LocomotionError> {
        let standing_z = self.standing_waist_z_m.unwrap_or(f64::INFINITY);
        let target_waist = input.target.head * self.waist_in_head;
        let measured_waist = input.measured.head * self.waist_in_head;
        if self.crouch_rules().next(
            Posture::Crouch,
            true,
            standing_z,
            &target_waist,
            &measured_waist,
        ) == Posture::Policy
        {
            let posed = self.posed.as_mut().expect("crouching has a posture");
            posed.from_q = posed.last_q;
            posed.elapsed_s = 0.0;
            self.mode = Mode::Rising;
            return self.rise_tick(input, dt_s);
        }
        let c = self.config.crouch.clone();
        let meta = self.policy.metadata().clone();
        let posed = self.posed.as_mut().expect("crouching has a posture");
        let target = SiteTargets {
            head: posed.head_offset * input.target.head,
            ..*input.target
        };
        posed.tracker.step(&target, dt_s)?;
        posed.elapsed_s += dt_s;
        let w = min_jerk(posed.elapsed_s, c.blend_s);
        let joints = posed.tracker.joints();
        let q: [f64; NUM_JOINTS] =
            std::array::from_fn(|i| (1.0 - w) * posed.from_q[i] + w * joints[i]);
        let motors = posed.command(&meta.kp, &meta.kd, &c, w, q)?;
        Ok(LocomotionOutput {
            motors,
            mode: Mode::Crouching,
            fell: None,
            follower: None,
            command: VelocityCommand::STAND,
        })
    }

    /// One tick of the rise: the joints go back to the policy's default pose (minimum jerk over
    /// `crouch.blend_s`) with the gravity torque of each pose on the way; the policy takes over once
    /// the legs are near its default pose.
    fn rise_tick(
        &mut self,
        input: &LocomotionInput,
        dt_s: f64,
    ) -> Result<LocomotionOutput, LocomotionError> {
        let c = self.config.crouch.clone();
        let meta = self.policy.metadata().clone();
        let default_q = self.policy.spec().default_q;
        let done = {
            let posed = self.posed.as_mut().expect("rising has a posture");
            posed.elapsed_s += dt_s;
            posed.elapsed_s >= c.blend_s
        };
        if done && self.near_default(&input.state.joint_position_rad) {
            self.hand_back_to_policy();
            return Ok(self.holding_mode(Mode::Walking));
        }
        let posed = self.posed.as_mut().expect("rising has a posture");
        let w = min_jerk(posed.elapsed_s, c.blend_s);
        let q: [f64; NUM_JOINTS] =
            std::array::from_fn(|i| (1.0 - w) * posed.from_q[i] + w * default_q[i]);
        posed
            .tracker
            .reset(input.pelvis, &q)
            .map_err(LocomotionError::Ik)?;
        let motors = posed.command(&meta.kp, &meta.kd, &c, 1.0 - w, q)?;
        Ok(LocomotionOutput {
            motors,
            mode: Mode::Rising,
            fell: None,
            follower: None,
            command: VelocityCommand::STAND,
        })
    }

    /// The default pose with the policy's gains, reported as `mode` (the tick the policy takes over
    /// after a rise: it runs from the next tick on).
    fn holding_mode(&self, mode: Mode) -> LocomotionOutput {
        LocomotionOutput {
            mode,
            ..self.holding()
        }
    }

    fn hold_default(&self) -> MotorTargets {
        let meta = self.policy.metadata();
        MotorTargets {
            q: self.policy.spec().default_q,
            kp: meta.kp,
            kd: meta.kd,
            tau: [0.0; NUM_JOINTS],
        }
    }

    fn holding(&self) -> LocomotionOutput {
        LocomotionOutput {
            motors: self.hold_default(),
            mode: Mode::Holding,
            fell: None,
            follower: None,
            command: VelocityCommand::STAND,
        }
    }

    fn damping(&self, measured_q: &[f64; NUM_JOINTS]) -> MotorTargets {
        MotorTargets {
            q: *measured_q,
            kp: [0.0; NUM_JOINTS],
            kd: [self.config.fall_damping_kd; NUM_JOINTS],
            tau: [0.0; NUM_JOINTS],
        }
    }

    fn near_default(&self, q: &[f64; NUM_JOINTS]) -> bool {
        let default = &self.policy.spec().default_q;
        (0..LEFT_ARM.start).all(|i| (q[i] - default[i]).abs() <= self.config.engage_tolerance_rad)
    }

    /// The IK leans the waist only while it holds an arm, and only when asked to.
    fn ik_holds_waist(&self) -> bool {
        self.config.waist_follows_head && self.ik_arms.iter().any(|a| *a)
    }

    /// What the policy reads: the measured state, except that a joint the IK holds reads where the policy
    /// itself commanded it (at rest). Reading a reaching arm it never moved, the policy walked backwards
    /// (measured: 0.4 m/s against a +0.6 m/s command) and fell into what stood behind.
    fn policy_view(&self, state: &ProprioState) -> ProprioState {
        let mut seen = state.clone();
        let Some(own) = &self.last_policy_targets else {
            return seen;
        };
        if !self.config.policy_sees_own_arms {
            return seen;
        }
        let ik_share = 1.0 - self.policy_arms;
        // A carried arm is never where the policy put it: the policy reads its own command always.
        let carried = self.config.carry_arm_q.is_some();
        let held = [
            (self.ik_arms[0] || carried, LEFT_ARM),
            (self.ik_arms[1] || carried, RIGHT_ARM),
            (self.ik_holds_waist(), WAIST),
        ];
        for (is_arm, (_, range)) in [true, true, false]
            .into_iter()
            .zip(held)
            .filter(|(_, (h, _))| *h)
        {
            let share = if is_arm && carried { 1.0 } else { ik_share };
            for i in range {
                seen.joint_position_rad[i] += share * (own[i] - seen.joint_position_rad[i]);
                seen.joint_velocity_rad_s[i] *= 1.0 - share;
            }
        }
        seen
    }

    pub fn tick(
        &mut self,
        input: &LocomotionInput,
        dt_s: f64,
    ) -> Result<LocomotionOutput, LocomotionError> {
        let q = &input.state.joint_position_rad;
        let output = |mode, motors, fell, follower, command| LocomotionOutput {
            motors,
            mode,
            fell,
            follower,
            command,
        };
        if self.mode == Mode::Fallen {
            return Ok(output(
                Mode::Fallen,
                self.damping(q),
                None,
                None,
                VelocityCommand::STAND,
            ));
        }
        // Only a robot that stands on its own can fall; a hanging or held one is `Holding`.
        if self.mode.engaged() {
            if let Some(fall) = self
                .config
                .fall
                .check(&input.state.imu_quaternion_wxyz, input.pelvis.translation.z)
            {
                self.mode = Mode::Fallen;
                return Ok(output(
                    Mode::Fallen,
                    self.damping(q),
                    Some(fall),
                    None,
                    VelocityCommand::STAND,
                ));
            }
        }
        if !input.hardware_active {
            if self.mode.engaged() {
                self.reset();
            }
            return Ok(self.holding());
        }
        match self.mode {
            Mode::Crouching => return self.crouch_tick(input, dt_s),
            Mode::Rising => return self.rise_tick(input, dt_s),
            _ => {}
        }
        if self.mode == Mode::Holding {
            if !self.near_default(q) {
                return Ok(self.holding());
            }
            self.reset();
            self.mode = Mode::Walking;
        }
        let follow = self.follower.update(
            &(input.target.head * self.waist_in_head),
            &(input.measured.head * self.waist_in_head),
            dt_s,
        );
        let seen = self.policy_view(input.state);
        let step = self.policy.step(&seen, &follow.command)?;
        self.last_policy_targets = Some(step.joint_targets);
        // What "the policy's arms" means from here on: its own actions, or the carry pose.
        let mut own_targets = step.joint_targets;
        if let Some(carry) = &self.config.carry_arm_q {
            for (k, (l, r)) in LEFT_ARM.zip(RIGHT_ARM).enumerate() {
                own_targets[l] = carry[k];
                own_targets[r] = ARM_MIRROR[k] * carry[k];
            }
        }
        let meta = self.policy.metadata();
        let mut motors = MotorTargets {
            q: own_targets,
            kp: meta.kp,
            kd: meta.kd,
            tau: [0.0; NUM_JOINTS],
        };
        if self.config.arms_follow_hands {
            // The policy's arm swing only for a walk somewhere new; an arm the IK holds stays held while the
            // robot steps back to a still target (its drift, or its heading: one arm out while stepping holds,
            // and handing the arm back on every correction put the reach on and off).
            let travelling =
                !step.standing && (follow.travelling || !self.ik_arms.iter().any(|a| *a));
            let toward = if travelling { 1.0 } else { -1.0 };
            self.policy_arms =
                (self.policy_arms + toward * dt_s / self.config.hand_blend_s).clamp(0.0, 1.0);
            if self.policy_arms >= 1.0 {
                // Walking: the policy's arms; the IK starts again from the measured arms when it stands.
                self.arms.reset();
                self.ik_arms = [false, false];
            } else {
                let w = self.policy_arms;
                // The IK takes an arm whose hand target lies farther than arm_takeover_m from where the
                // policy's own arm puts that hand, and keeps it while standing; the other arm stays the policy's.
                let mut policy_pose = *q;
                for i in LEFT_ARM.chain(RIGHT_ARM) {
                    policy_pose[i] = own_targets[i];
                }
                let (policy_left, policy_right) =
                    self.arms.hand_poses_at(&input.pelvis, &policy_pose)?;
                let targets = [&input.target.left_hand, &input.target.right_hand];
                for (k, policy_hand) in [policy_left, policy_right].iter().enumerate() {
                    let away =
                        (targets[k].translation.vector - policy_hand.translation.vector).norm();
                    if away > self.config.arm_takeover_m {
                        self.ik_arms[k] = true;
                    }
                }
                let head = self.ik_holds_waist().then_some(&input.target.head.rotation);
                let arms = self.arms.step(
                    &input.pelvis,
                    q,
                    self.ik_arms[0].then_some(targets[0]),
                    self.ik_arms[1].then_some(targets[1]),
                    head,
                    dt_s,
                )?;
                let left = if self.ik_arms[0] { LEFT_ARM } else { 0..0 };
                let right = if self.ik_arms[1] { RIGHT_ARM } else { 0..0 };
                let waist = if head.is_some() { WAIST } else { 0..0 };
                for i in left.chain(right).chain(waist) {
                    motors.q[i] = (1.0 - w) * arms.q[i] + w * own_targets[i];
                    if self.config.arm_gravity_compensation {
                        motors.tau[i] = (1.0 - w) * arms.gravity_torque[i];
                    }
                }
            }
        }
        // Standing still on the policy: remember its waist height, and crouch when the head target
        // asks for a body lower than that (a reach to a low goal).
        let target_waist = input.target.head * self.waist_in_head;
        let measured_waist = input.measured.head * self.waist_in_head;
        let settled = self.settling.update(
            &self.config.crouch,
            step.standing && !follow.travelling,
            &measured_waist,
            dt_s,
        );
        if settled {
            self.standing_waist_z_m = Some(measured_waist.translation.z);
        }
        if let Some(standing_z) = self.standing_waist_z_m {
            let next = self.crouch_rules().next(
                Posture::Policy,
                settled,
                standing_z,
                &target_waist,
                &measured_waist,
            );
            if next == Posture::Crouch {
                let mut tracker = KinematicTracker::new(
                    self.model.clone(),
                    input.pelvis,
                    q,
                    self.config.crouch.tracker.clone(),
                )?;
                tracker.pin_feet();
                let offset =
                    input.measured.head.translation.vector - input.target.head.translation.vector;
                self.posed = Some(Posed {
                    tracker,
                    from_q: motors.q,
                    elapsed_s: 0.0,
                    last_q: motors.q,
                    head_offset: Translation3::new(offset.x, offset.y, 0.0),
                });
                self.mode = Mode::Crouching;
            }
        }
        Ok(output(
            Mode::Walking,
            motors,
            None,
            Some(follow),
            step.command,
        ))
    }
}
