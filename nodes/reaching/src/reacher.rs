//! The reaching logic without DDS: inputs in, hand-eye targets out.

use std::sync::Arc;

use ik::g1::{
    hand_thigh_collision_limit, HEAD_TRACK_FRAME, LEFT_FOOT_FRAME, LEFT_HAND_TRACK_FRAME,
    PELVIS_FRAME, RIGHT_FOOT_FRAME, RIGHT_HAND_TRACK_FRAME,
};
use ik::{
    solve_to_tolerance_with_primary, CollisionAvoidanceLimit, ComTask, Configuration,
    ConfigurationLimit, FrameTask, JointRangeLimit, Limit, OrientationTask, PostureTask,
    SolveOptions, Task,
};
use kinematics::{Base, Model};
use msgs::geometry_msgs::msg::{PointStamped, Pose, PoseStamped};
use msgs::head_msgs::msg::HandEyeTargets;
use msgs::sensor_msgs::msg::{CameraInfo, Image, JointState};
use msgs::std_msgs::msg::Header;
use nalgebra::{DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use node_runtime::drops::{check_finite, check_pixel, check_pose};
use node_runtime::{DropReason, Invalid};
use vision_geometry::camera::PinholeCamera;

use crate::approach::{Approach, TargetPoses, WaypointPath};
use crate::depth::DepthImage;
use crate::params::{Body, HandChoice, Params};

/// The URDF frame whose world pose `localization/head_pose` gives.
pub const HEAD_POSE_FRAME: &str = "head_link";
/// In `hand` = auto, a re-plan switches hands only when the other hand is this much closer (m).
pub const HAND_SWITCH_MARGIN_M: f64 = 0.1;

/// The joint a standing body may lean with (`stand.max_waist_pitch_rad`).
pub const WAIST_PITCH_JOINT: &str = "waist_pitch_joint";

/// The torso link (head and reach camera ride on it).
pub const TORSO_FRAME: &str = "torso_link";
/// The reaching hand draws back no closer than this ahead of the other hand's tuck (m).
pub const TUCK_BEHIND_MARGIN_M: f64 = 0.03;

fn invalid(reason: DropReason, detail: impl Into<String>) -> Invalid {
    Invalid {
        reason,
        detail: detail.into(),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hand {
    Left,
    Right,
}

impl Hand {
    pub fn other(self) -> Hand {
        match self {
            Hand::Left => Hand::Right,
            Hand::Right => Hand::Left,
        }
    }

    /// Index into [`TargetPoses`].
    pub fn target_index(self) -> usize {
        match self {
            Hand::Left => 1,
            Hand::Right => 2,
        }
    }

    /// +1 for the left (the +y side of the robot), -1 for the right.
    fn side_sign(self) -> f64 {
        match self {
            Hand::Left => 1.0,
            Hand::Right => -1.0,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Hand::Left => "left",
            Hand::Right => "right",
        }
    }
}

/// What became of a usable goal.
#[derive(Debug, Clone, PartialEq)]
pub enum GoalOutcome {
    /// A new approach towards the IK solution started.
    Planned {
        hand: Hand,
        goal_world: Point3<f64>,
        residual_m: f64,
        iterations: usize,
        solve_time_s: f64,
    },
    /// Within `replan_distance_m` of the goal being approached: the plan is kept.
    Kept { goal_world: Point3<f64> },
    /// The best whole-body pose misses the goal by more than `reach_tolerance_m`: nothing is
    /// approached (any earlier plan is dropped, so the controller holds the last target).
    Unreachable {
        hand: Hand,
        goal_world: Point3<f64>,
        /// How far the best pose's hand misses the goal.
        residual_m: f64,
        /// How far the best pose moved a foot (over `max_foot_drift_m` also counts as out of reach).
        foot_drift_m: f64,
    },
}

/// Counts for the node's log and diagnostics.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    pub goals: u64,
    pub planned: u64,
    pub kept: u64,
    pub unreachable: u64,
}

/// Where the hand aims for a goal, and how it gets there (see [`Reacher::aim`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aim {
    pub point: Point3<f64>,
    /// Above the shoulders: approached along [`Reacher::front_waypoints`], not from above.
    pub from_front: bool,
}

#[derive(Debug, Clone)]
struct Plan {
    goal_world: Point3<f64>,
    hand: Hand,
    approach: Approach,
}

struct Frames {
    head_link: usize,
    camera: usize,
    head_track: usize,
    left_hand: usize,
    right_hand: usize,
    left_foot: usize,
    right_foot: usize,
    pelvis: usize,
    torso: usize,
}

/// The reaching module: keeps the latest camera, depth and robot state, turns goals into
/// whole-body IK solutions and those into a smooth approach of hand-eye targets.
pub struct Reacher {
    params: Params,
    model: Arc<Model>,
    frames: Frames,
    collision: Option<CollisionAvoidanceLimit>,
    camera: Option<PinholeCamera>,
    color_size: Option<(u32, u32)>,
    depth: Option<(DepthImage, f64)>,
    joints: DVector<f64>,
    joint_seen: Vec<bool>,
    joints_received_s: Option<f64>,
    head_pose: Option<(Isometry3<f64>, f64)>,
    plan: Option<Plan>,
    counters: Counters,
    /// The leg and waist joints (held by a standing body).
    stance_joints: Vec<bool>,
    /// The arm links the reach camera may see (not obstacles).
    arm_links: Vec<usize>,
    /// The waist pitch joint's index in `q`.
    waist_pitch: usize,
}

/// The links of the G1's forearms and hands: the reach camera sees them, and they move with
/// the robot.
fn is_arm_link(name: &str) -> bool {
    ["elbow", "wrist", "hand"]
        .iter()
        .any(|part| name.contains(part))
}

/// Joints a standing body keeps: the legs and the waist (URDF names of the G1).
fn is_stance_joint(name: &str) -> bool {
    ["hip", "knee", "ankle", "waist"]
        .iter()
        .any(|part| name.contains(part))
}

impl Reacher {
    /// `model` must be the G1 (the frames of `ik::g1` and the camera frame of `params`).
    pub fn new(params: Params, model: Arc<Model>) -> anyhow::Result<Self> {
        let link = |name: &str| {
            model
                .link(name)
                .map_err(|e| anyhow::anyhow!("the robot description has no frame '{name}': {e}"))
        };
        let frames = Frames {
            head_link: link(HEAD_POSE_FRAME)?,
            camera: link(&params.camera_frame)?,
            head_track: link(HEAD_TRACK_FRAME)?,
            left_hand: link(LEFT_HAND_TRACK_FRAME)?,
            right_hand: link(RIGHT_HAND_TRACK_FRAME)?,
            left_foot: link(LEFT_FOOT_FRAME)?,
            right_foot: link(RIGHT_FOOT_FRAME)?,
            pelvis: link(PELVIS_FRAME)?,
            torso: link(TORSO_FRAME)?,
        };
        let collision = if params.ik.collision_avoidance {
            Some(hand_thigh_collision_limit(&model)?)
        } else {
            None
        };
        let n = model.dof_count();
        let stance_joints = model.dof_names().map(is_stance_joint).collect();
        let arm_links = (0..model.links().len())
            .filter(|&i| is_arm_link(&model.links()[i].name))
            .collect();
        let waist_pitch = model.dof_index(WAIST_PITCH_JOINT).ok_or_else(|| {
            anyhow::anyhow!("the robot description has no joint '{WAIST_PITCH_JOINT}'")
        })?;
        Ok(Reacher {
            waist_pitch,
            stance_joints,
            arm_links,
            params,
            frames,
            collision,
            camera: None,
            color_size: None,
            depth: None,
            joints: DVector::zeros(n),
            joint_seen: vec![false; n],
            joints_received_s: None,
            head_pose: None,
            plan: None,
            counters: Counters::default(),
            model,
        })
    }

    pub fn params(&self) -> &Params {
        &self.params
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The goal being approached (world) and the hand, if any.
    pub fn active_goal(&self) -> Option<(Point3<f64>, Hand)> {
        self.plan.as_ref().map(|p| (p.goal_world, p.hand))
    }

    pub fn on_camera_info(&mut self, info: &CameraInfo) -> Result<(), Invalid> {
        check_finite("k", &info.k)?;
        let camera = PinholeCamera::from_k(&info.k, info.width, info.height)
            .map_err(|e| invalid(DropReason::Malformed, e.to_string()))?;
        self.camera = Some(camera);
        Ok(())
    }

    /// The color image only sets the pixel frame's size (the depth may be registered to it at
    /// another resolution).
    pub fn on_color_image(&mut self, image: &Image) -> Result<(), Invalid> {
        if image.width == 0 || image.height == 0 {
            return Err(invalid(
                DropReason::WrongLength,
                format!("color image is {}x{}", image.width, image.height),
            ));
        }
        self.color_size = Some((image.width, image.height));
        Ok(())
    }

    /// The latest depth image, received at `now_s`.
    pub fn on_depth_image(&mut self, image: Image, now_s: f64) -> Result<(), Invalid> {
        self.depth = Some((DepthImage::from_image(image)?, now_s));
        Ok(())
    }

    /// Joint positions by name; joints the model lacks (hands, grippers) are ignored.
    pub fn on_joint_state(&mut self, state: &JointState, now_s: f64) -> Result<(), Invalid> {
        if state.name.len() != state.position.len() {
            return Err(invalid(
                DropReason::WrongLength,
                format!(
                    "{} names and {} positions",
                    state.name.len(),
                    state.position.len()
                ),
            ));
        }
        check_finite("position", &state.position)?;
        let mut any = false;
        for (name, &position) in state.name.iter().zip(&state.position) {
            if let Some(dof) = self.model.dof_index(name) {
                self.joints[dof] = position;
                self.joint_seen[dof] = true;
                any = true;
            }
        }
        if !any {
            return Err(invalid(
                DropReason::BadFrame,
                "no joint of the robot description in the message",
            ));
        }
        self.joints_received_s = Some(now_s);
        Ok(())
    }

    pub fn on_head_pose(&mut self, pose: &PoseStamped, now_s: f64) -> Result<(), Invalid> {
        if pose.header.frame_id != self.params.world_frame && !pose.header.frame_id.is_empty() {
            return Err(invalid(
                DropReason::BadFrame,
                format!(
                    "head pose in '{}', expected '{}'",
                    pose.header.frame_id, self.params.world_frame
                ),
            ));
        }
        check_pose("pose", &pose.pose)?;
        let isometry = pose
            .pose
            .to_isometry()
            .map_err(|e| invalid(DropReason::NonFinite, e.to_string()))?;
        self.head_pose = Some((isometry, now_s));
        Ok(())
    }

    /// The measured robot: pelvis in world from the head pose and FK, joints clamped into
    /// their limits (encoders read slightly past them).
    pub fn current_configuration(&self, now_s: f64) -> Result<Configuration, Invalid> {
        let stale = |what: &str, received: Option<f64>| match received {
            None => Err(invalid(
                DropReason::Other,
                format!("no {what} received yet"),
            )),
            Some(t) if now_s - t > self.params.state_timeout_s => Err(invalid(
                DropReason::StaleStamp,
                format!(
                    "latest {what} is {:.3} s old (state_timeout_s {})",
                    now_s - t,
                    self.params.state_timeout_s
                ),
            )),
            Some(_) => Ok(()),
        };
        stale("joint_states", self.joints_received_s)?;
        stale("head pose", self.head_pose.map(|(_, t)| t))?;
        if let Some(dof) = self.joint_seen.iter().position(|seen| !seen) {
            return Err(invalid(
                DropReason::Other,
                format!(
                    "joint '{}' never appeared in joint_states",
                    self.model.dof_joint(dof).name
                ),
            ));
        }
        let head_world = self.head_pose.map(|(p, _)| p).unwrap_or_default();
        let internal = |e: ik::IkError| invalid(DropReason::Other, e.to_string());
        let mut configuration = Configuration::new_clamped(
            self.model.clone(),
            Base::Floating,
            Isometry3::identity(),
            self.joints.clone(),
        )
        .map_err(internal)?;
        let head_in_pelvis = *configuration.frame_pose(self.frames.head_link);
        let q = configuration.q().clone();
        configuration
            .set(head_world * head_in_pelvis.inverse(), &q)
            .map_err(internal)?;
        Ok(configuration)
    }

    /// The goal as a world point: a pixel deprojected with the depth, or a 3D point moved
    /// into world through FK. Rejects NaN goals, pixels outside the image, pixels without a
    /// valid depth and points behind the camera.
    pub fn goal_in_world(
        &self,
        goal: &PointStamped,
        configuration: &Configuration,
        now_s: f64,
    ) -> Result<Point3<f64>, Invalid> {
        let p = &goal.point;
        check_finite("goal point", &[p.x, p.y, p.z])?;
        let camera_world = *configuration.frame_pose(self.frames.camera);
        let frame = goal.header.frame_id.as_str();
        let camera_point = if frame.is_empty() || frame == self.params.camera_frame {
            self.deproject_pixel(p.x, p.y, now_s)?
        } else {
            let frame_world = if frame == self.params.world_frame {
                Isometry3::identity()
            } else {
                let link = self.model.link_index(frame).ok_or_else(|| {
                    invalid(
                        DropReason::BadFrame,
                        format!(
                            "goal frame '{frame}' is neither '{}' nor a robot frame",
                            self.params.world_frame
                        ),
                    )
                })?;
                *configuration.frame_pose(link)
            };
            let world = frame_world * Point3::new(p.x, p.y, p.z);
            camera_world.inverse() * world
        };
        if camera_point.z <= 0.0 {
            return Err(invalid(
                DropReason::Other,
                format!(
                    "goal behind the camera (z {:.3} m in {})",
                    camera_point.z, self.params.camera_frame
                ),
            ));
        }
        Ok(camera_world * camera_point)
    }

    /// A pixel of the color image with the robust depth, in the camera's optical frame.
    fn deproject_pixel(&self, u: f64, v: f64, now_s: f64) -> Result<Point3<f64>, Invalid> {
        let camera = self
            .camera
            .ok_or_else(|| invalid(DropReason::Other, "pixel goal before any camera_info"))?;
        check_pixel(u, v, camera.width, camera.height)?;
        if let Some((w, h)) = self.color_size {
            if (w, h) != (camera.width, camera.height) {
                return Err(invalid(
                    DropReason::Other,
                    format!(
                        "color image {w}x{h} does not match camera_info {}x{}",
                        camera.width, camera.height
                    ),
                ));
            }
        }
        let (depth, received_s) = self
            .depth
            .as_ref()
            .ok_or_else(|| invalid(DropReason::Other, "pixel goal before any depth image"))?;
        if now_s - received_s > self.params.depth_timeout_s {
            return Err(invalid(
                DropReason::StaleStamp,
                format!(
                    "latest depth image is {:.3} s old (depth_timeout_s {})",
                    now_s - received_s,
                    self.params.depth_timeout_s
                ),
            ));
        }
        // Registered depth at another resolution: same field of view, scaled pixel grid.
        let du = (u + 0.5) * f64::from(depth.width) / f64::from(camera.width) - 0.5;
        let dv = (v + 0.5) * f64::from(depth.height) / f64::from(camera.height) - 0.5;
        let (ui, vi) = (
            du.round().clamp(0.0, f64::from(depth.width - 1)) as u32,
            dv.round().clamp(0.0, f64::from(depth.height - 1)) as u32,
        );
        let (z, _samples) = depth
            .robust_depth_m(
                ui,
                vi,
                self.params.depth_window_px,
                self.params.depth_min_m,
                self.params.depth_max_m,
            )
            .ok_or_else(|| {
                invalid(
                    DropReason::Other,
                    format!(
                        "no valid depth ({}..{} m) in the {}x{} window at pixel ({u:.1}, {v:.1})",
                        self.params.depth_min_m,
                        self.params.depth_max_m,
                        self.params.depth_window_px,
                        self.params.depth_window_px
                    ),
                )
            })?;
        Ok(camera.deproject(u, v, z))
    }

    fn hand_frame(&self, hand: Hand) -> usize {
        match hand {
            Hand::Left => self.frames.left_hand,
            Hand::Right => self.frames.right_hand,
        }
    }

    fn measured_targets(&self, configuration: &Configuration) -> TargetPoses {
        [
            *configuration.frame_pose(self.frames.head_track),
            *configuration.frame_pose(self.frames.left_hand),
            *configuration.frame_pose(self.frames.right_hand),
        ]
    }

    /// A goal message: resolve, pick the hand, solve the whole-body IK from the measured
    /// state, and start the approach. `Err` is a rejected goal (count it, log it, publish
    /// nothing new); the plan being approached, if any, stays.
    pub fn on_goal(&mut self, goal: &PointStamped, now_s: f64) -> Result<GoalOutcome, Invalid> {
        self.counters.goals += 1;
        let start = self.current_configuration(now_s)?;
        let aim = self.aim(&self.goal_in_world(goal, &start, now_s)?, &start);
        let goal_world = aim.point;
        if let Some(plan) = &self.plan {
            if (plan.goal_world - goal_world).norm() <= self.params.replan_distance_m {
                self.counters.kept += 1;
                return Ok(GoalOutcome::Kept { goal_world });
            }
        }
        let hand = match self.params.hand {
            HandChoice::Left => Hand::Left,
            HandChoice::Right => Hand::Right,
            HandChoice::Auto => {
                let distance = |frame: usize| {
                    (start.frame_pose(frame).translation.vector - goal_world.coords).norm()
                };
                let (left, right) = (
                    distance(self.frames.left_hand),
                    distance(self.frames.right_hand),
                );
                match self.plan.as_ref().map(|p| p.hand) {
                    // Re-planning a moving goal: the reaching hand stays unless the other is
                    // clearly closer (no flip-flopping near the midline).
                    Some(Hand::Left) if left <= right + HAND_SWITCH_MARGIN_M => Hand::Left,
                    Some(Hand::Right) if right <= left + HAND_SWITCH_MARGIN_M => Hand::Right,
                    _ if left <= right => Hand::Left,
                    _ => Hand::Right,
                }
            }
        };
        let solution = self
            .solve(&start, hand, &goal_world)
            .map_err(|e| invalid(DropReason::Other, format!("IK failed: {e}")))?;
        let residual_m = (solution
            .configuration
            .frame_pose(self.hand_frame(hand))
            .translation
            .vector
            - goal_world.coords)
            .norm();
        // Feet are costs, not constraints: a goal met only by sliding a foot is out of reach.
        let foot_drift_m = [self.frames.left_foot, self.frames.right_foot]
            .iter()
            .map(|&foot| {
                (solution.configuration.frame_pose(foot).translation.vector
                    - start.frame_pose(foot).translation.vector)
                    .norm()
            })
            .fold(0.0, f64::max);
        // A standing body's feet step with its base.
        let feet_slid =
            self.params.body == Body::WholeBody && foot_drift_m > self.params.max_foot_drift_m;
        if residual_m > self.params.reach_tolerance_m || feet_slid {
            self.counters.unreachable += 1;
            self.plan = None;
            return Ok(GoalOutcome::Unreachable {
                hand,
                goal_world,
                residual_m,
                foot_drift_m,
            });
        }
        // From where the targets are now: the interpolated ones mid-approach (no jump for
        // the controller), else the measured poses.
        let from = match &self.plan {
            Some(plan) => plan.approach.at(now_s),
            None => self.measured_targets(&start),
        };
        let to = self.measured_targets(&solution.configuration);
        let approach = self.approach(from, to, hand, &aim, &start, now_s);
        self.plan = Some(Plan {
            goal_world,
            hand,
            approach,
        });
        self.counters.planned += 1;
        Ok(GoalOutcome::Planned {
            hand,
            goal_world,
            residual_m,
            iterations: solution.iterations,
            solve_time_s: solution.solve_time_s,
        })
    }

    /// Where the hand aims for a goal point on an object's visible surface: `touch_offset_z_m`
    /// above it, or for a goal above the shoulders ([`Self::is_high`], reached from the front)
    /// `high_goal_lift_m` above and `high_goal_standoff_m` in front of it, towards `head_link`.
    pub fn aim(&self, goal_world: &Point3<f64>, start: &Configuration) -> Aim {
        if !self.is_high(goal_world) {
            return Aim {
                point: goal_world + Vector3::z() * self.params.touch_offset_z_m,
                from_front: false,
            };
        }
        let above = goal_world + Vector3::z() * self.params.high_goal_lift_m;
        let head = start.frame_pose(self.frames.head_link).translation.vector;
        let towards_robot = Vector3::new(head.x - goal_world.x, head.y - goal_world.y, 0.0);
        let point = match towards_robot.try_normalize(1e-9) {
            Some(u) => above + u * self.params.high_goal_standoff_m,
            None => above,
        };
        Aim {
            point,
            from_front: true,
        }
    }

    /// A goal at least `high_goal_min_z_m` high: above the shoulders, reached from the front
    /// (see [`Self::aim_point`] and [`Self::front_waypoints`]).
    pub fn is_high(&self, goal_world: &Point3<f64>) -> bool {
        goal_world.z >= self.params.high_goal_min_z_m
    }

    /// The whole-body IK of the paper's reaching module: the hand to the goal, feet kept,
    /// pelvis orientation kept, small change of the centre of mass, posture regularisation,
    /// joint limits and hand–thigh collision limits.
    pub fn solve(
        &self,
        start: &Configuration,
        hand: Hand,
        goal_world: &Point3<f64>,
    ) -> Result<ik::IkSolution, ik::IkError> {
        if self.params.body == Body::Standing {
            let stand = self.stand_point(start, goal_world);
            let standing = self.solve_standing(start, hand, goal_world, &stand)?;
            let miss_m = |s: &ik::IkSolution| {
                (s.configuration
                    .frame_pose(self.hand_frame(hand))
                    .translation
                    .vector
                    - goal_world.coords)
                    .norm()
            };
            if !self.params.stand.crouch || miss_m(&standing) <= self.params.reach_tolerance_m {
                return Ok(standing);
            }
            // Out of reach standing: the body steps to the stand point as it would, then crouches there
            // (the whole-body stack from the measured pose moved with the step, its feet kept there). From
            // the standing solution instead (its arm out, the centre of mass held forward with it), the
            // G1 fell at kitchen_l1_stool_low, which this plan reaches.
            let head_now = start.frame_pose(self.frames.head_link).translation.vector;
            let mut stepped = start.clone();
            let mut base = *start.base();
            base.translation.vector +=
                Vector3::new(stand.x - head_now.x, stand.y - head_now.y, 0.0);
            stepped.set(base, start.q())?;
            let crouched = self.solve_whole_body(&stepped, hand, goal_world)?;
            return Ok(if miss_m(&crouched) < miss_m(&standing) {
                crouched
            } else {
                standing
            });
        }
        self.solve_whole_body(start, hand, goal_world)
    }

    /// The whole-body stack: feet kept where they are in `start`, legs free to crouch and lean.
    fn solve_whole_body(
        &self,
        start: &Configuration,
        hand: Hand,
        goal_world: &Point3<f64>,
    ) -> Result<ik::IkSolution, ik::IkError> {
        let c = &self.params.ik;
        let (goals, tuck) = self.hand_tasks(start, hand, goal_world);
        let foot = |frame: usize| {
            FrameTask::new(
                frame,
                *start.frame_pose(frame),
                c.foot_position_cost,
                c.foot_orientation_cost,
            )
            .with_lm_damping(c.lm_damping)
        };
        let left_foot = foot(self.frames.left_foot);
        let right_foot = foot(self.frames.right_foot);
        // Horizontally only: crouching is tracked in place, leaning forward is walked.
        let head = FrameTask::new(
            self.frames.head_link,
            *start.frame_pose(self.frames.head_link),
            c.head_position_cost,
            0.0,
        )
        .with_position_axes(Vector3::new(1.0, 1.0, 0.0))
        .with_lm_damping(c.lm_damping);
        let pelvis = OrientationTask::new(
            self.frames.pelvis,
            start.frame_pose(self.frames.pelvis).rotation,
            c.pelvis_orientation_cost,
        );
        let torso = OrientationTask::new(
            self.frames.torso,
            start.frame_pose(self.frames.torso).rotation,
            c.torso_orientation_cost,
        );
        let mut com = ComTask::new(start.com(), c.com_cost);
        com.cost = Vector3::new(c.com_cost, c.com_cost, 0.0);
        let posture = PostureTask::new(start.q().clone(), c.posture_cost);
        let body: Vec<&dyn Task> =
            vec![&left_foot, &right_foot, &pelvis, &torso, &com, &tuck, &head];
        let configuration_limit = ConfigurationLimit::default();
        let mut limits: Vec<&dyn Limit> = vec![&configuration_limit];
        if let Some(collision) = &self.collision {
            limits.push(collision);
        }
        self.solve_stack(start, &goals, &body, &[&posture], &limits)
    }

    /// The reaching hand's goal task (position to the goal, orientation kept as a soft
    /// preference) and the other hand's tuck (position only, a cost, not a goal the solve must
    /// meet, so the solution's body does not lead with it into the furniture the goal stands on).
    fn hand_tasks(
        &self,
        start: &Configuration,
        hand: Hand,
        goal_world: &Point3<f64>,
    ) -> ([FrameTask; 1], FrameTask) {
        let c = &self.params.ik;
        let hand_frame = self.hand_frame(hand);
        let hand_target = Isometry3::from_parts(
            goal_world.coords.into(),
            start.frame_pose(hand_frame).rotation,
        );
        let goal = FrameTask::new(
            hand_frame,
            hand_target,
            c.hand_position_cost,
            c.hand_orientation_cost,
        )
        .with_lm_damping(c.lm_damping);
        let other = hand.other();
        let tuck = FrameTask::new(
            self.hand_frame(other),
            self.tuck_pose(start, other),
            c.other_hand_position_cost,
            0.0,
        )
        .with_lm_damping(c.lm_damping);
        ([goal], tuck)
    }

    /// One solve of a stack with the node's stopping rule (`ik.damping`, `ik.max_iterations`,
    /// `ik.position_tolerance_m`). The body's tasks keep their weight next to the goal to the
    /// end; the posture gives way near the goal (see `ik::SolveOptions`), so it cannot hold the
    /// hand off the target.
    fn solve_stack(
        &self,
        start: &Configuration,
        goals: &[FrameTask],
        body: &[&dyn Task],
        posture: &[&dyn Task],
        limits: &[&dyn Limit],
    ) -> Result<ik::IkSolution, ik::IkError> {
        let c = &self.params.ik;
        let options = SolveOptions {
            damping: c.damping,
            max_iterations: c.max_iterations,
            position_tolerance_m: c.position_tolerance_m,
            ..SolveOptions::default()
        };
        solve_to_tolerance_with_primary(start, goals, body, posture, limits, &options)
    }

    /// The plan of a standing body: the hand to the goal; the legs and waist held in their
    /// stance (`stand.leg_posture_cost`), the pelvis at its height and orientation, `head_link`
    /// (horizontally) to `stand` (from [`Self::stand_point`]); the other hand tucked.
    pub fn solve_standing(
        &self,
        start: &Configuration,
        hand: Hand,
        goal_world: &Point3<f64>,
        stand: &Point3<f64>,
    ) -> Result<ik::IkSolution, ik::IkError> {
        let c = &self.params.ik;
        let st = &self.params.stand;
        let (goals, tuck) = self.hand_tasks(start, hand, goal_world);
        let head_now = start.frame_pose(self.frames.head_link);
        let head = FrameTask::new(
            self.frames.head_link,
            Isometry3::from_parts(stand.coords.into(), head_now.rotation),
            st.head_position_cost,
            0.0,
        )
        .with_position_axes(Vector3::new(1.0, 1.0, 0.0))
        .with_lm_damping(c.lm_damping);
        let pelvis_height = FrameTask::new(
            self.frames.pelvis,
            *start.frame_pose(self.frames.pelvis),
            st.pelvis_height_cost,
            0.0,
        )
        .with_position_axes(Vector3::new(0.0, 0.0, 1.0))
        .with_lm_damping(c.lm_damping);
        let pelvis = OrientationTask::new(
            self.frames.pelvis,
            start.frame_pose(self.frames.pelvis).rotation,
            st.pelvis_height_cost,
        );
        let torso = OrientationTask::new(
            self.frames.torso,
            start.frame_pose(self.frames.torso).rotation,
            c.torso_orientation_cost,
        );
        let mut posture = PostureTask::new(start.q().clone(), c.posture_cost);
        for (i, stance) in self.stance_joints.iter().enumerate() {
            if *stance {
                posture.cost[i] = st.leg_posture_cost;
            }
        }
        // A lean within ±max_waist_pitch_rad of upright, if the controller can follow one.
        let lean = (st.max_waist_pitch_rad > 0.0).then(|| {
            posture.cost[self.waist_pitch] = c.posture_cost;
            JointRangeLimit::new(vec![(
                self.waist_pitch,
                -st.max_waist_pitch_rad,
                st.max_waist_pitch_rad,
            )])
        });
        let body: Vec<&dyn Task> = vec![&pelvis_height, &pelvis, &torso, &tuck, &head];
        let configuration_limit = ConfigurationLimit::default();
        let mut limits: Vec<&dyn Limit> = vec![&configuration_limit];
        if let Some(lean) = &lean {
            limits.push(lean);
        }
        if let Some(collision) = &self.collision {
            limits.push(collision);
        }
        self.solve_stack(start, &goals, &body, &[&posture], &limits)
    }

    /// Where a standing body's `head_link` steps to (world, its height kept) before the hand
    /// reaches `aim`: along the horizontal line from the head to the aim, to `stand.reach_m`
    /// short of it, but no closer than `stand.body_clearance_m` to the nearest obstacle along
    /// that line ([`Self::obstacle_distance_m`]), at most `stand.max_step_m`, never backwards.
    pub fn stand_point(&self, start: &Configuration, aim: &Point3<f64>) -> Point3<f64> {
        let st = &self.params.stand;
        let head = Point3::from(start.frame_pose(self.frames.head_link).translation.vector);
        let to_aim = Vector3::new(aim.x - head.x, aim.y - head.y, 0.0);
        let Some(direction) = to_aim.try_normalize(1e-9) else {
            return head;
        };
        let obstacle_m = self
            .obstacle_distance_m(start, &direction)
            .unwrap_or(f64::INFINITY);
        let step_m = (to_aim.norm() - st.reach_m)
            .min(obstacle_m - st.body_clearance_m)
            .min(st.max_step_m)
            .max(0.0);
        head + direction * step_m
    }

    /// The distance (horizontal, along `direction` from `head_link`) to the nearest point the
    /// latest depth image sees above `stand.obstacle_min_z_m` within `stand.corridor_half_width_m`
    /// of the line, leaving out the robot's own forearms and hands (`stand.self_radius_m` around
    /// their links); `None` without a depth image or camera, or with nothing ahead.
    pub fn obstacle_distance_m(
        &self,
        start: &Configuration,
        direction: &Vector3<f64>,
    ) -> Option<f64> {
        let st = &self.params.stand;
        let camera = self.camera?;
        let (depth, _) = self.depth.as_ref()?;
        let camera_world = start.frame_pose(self.frames.camera);
        let head = start.frame_pose(self.frames.head_link).translation.vector;
        let lateral = Vector3::new(-direction.y, direction.x, 0.0);
        let arms: Vec<Vector3<f64>> = self
            .arm_links
            .iter()
            .map(|&l| start.frame_pose(l).translation.vector)
            .collect();
        let stride = st.depth_stride_px.max(1) as usize;
        let mut nearest: Option<f64> = None;
        for dv in (0..depth.height).step_by(stride) {
            for du in (0..depth.width).step_by(stride) {
                let Some(z) = depth.depth_m(du, dv) else {
                    continue;
                };
                if z < self.params.depth_min_m || z > self.params.depth_max_m {
                    continue;
                }
                // Registered depth at another resolution: the same field of view.
                let u =
                    (f64::from(du) + 0.5) * f64::from(camera.width) / f64::from(depth.width) - 0.5;
                let v = (f64::from(dv) + 0.5) * f64::from(camera.height) / f64::from(depth.height)
                    - 0.5;
                let world = camera_world * camera.deproject(u, v, z);
                if world.z < st.obstacle_min_z_m {
                    continue;
                }
                let offset = world.coords - head;
                let along = offset.dot(direction);
                if along <= 0.0 || offset.dot(&lateral).abs() > st.corridor_half_width_m {
                    continue;
                }
                if arms
                    .iter()
                    .any(|a| (world.coords - a).norm() < st.self_radius_m)
                {
                    continue;
                }
                nearest = Some(nearest.map_or(along, |n: f64| n.min(along)));
            }
        }
        nearest
    }

    /// The head's yaw frame: origin at `head_link`, x its forward direction on the ground
    /// plane, z up (world).
    pub fn head_yaw_frame(&self, configuration: &Configuration) -> Isometry3<f64> {
        let head = configuration.frame_pose(self.frames.head_link);
        let forward = head.rotation * Vector3::x();
        let yaw = forward.y.atan2(forward.x);
        Isometry3::from_parts(
            head.translation,
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    /// Where the non-reaching `hand` is tucked: `tuck_offset_m` in the head's yaw frame (y
    /// mirrored for the right hand), with the hand's current orientation.
    pub fn tuck_pose(&self, configuration: &Configuration, hand: Hand) -> Isometry3<f64> {
        let [x, y, z] = self.params.tuck_offset_m;
        let position = self.head_yaw_frame(configuration) * Point3::new(x, hand.side_sign() * y, z);
        Isometry3::from_parts(
            Translation3::from(position.coords),
            configuration.frame_pose(self.hand_frame(hand)).rotation,
        )
    }

    /// The reaching hand's waypoints from `start` to `end` (the solution's hand, on the goal):
    /// up to the approach height (goal height + `approach_clearance_m`, or the start's
    /// height if higher) while drawing back `approach_pullback_m` (never forward), horizontally over the goal, then
    /// down onto it. A person's reach onto a counter: the hand never passes below the top
    /// of the surface the goal rests on before it is over the goal.
    pub fn hand_waypoints(
        &self,
        start: &Point3<f64>,
        end: &Point3<f64>,
        goal_world: &Point3<f64>,
        max_pullback_m: f64,
    ) -> Vec<Point3<f64>> {
        let approach_z = (goal_world.z.max(end.z) + self.params.approach_clearance_m).max(start.z);
        // Rising, the hand also draws back towards the body (away from the goal), so the
        // wrist and forearm clear the near edge of the surface.
        let towards_goal = Vector3::new(end.x - start.x, end.y - start.y, 0.0);
        let pullback_m = self
            .params
            .approach_pullback_m
            .min(0.5 * towards_goal.norm())
            .min(max_pullback_m)
            .max(0.0);
        let back = towards_goal
            .try_normalize(1e-9)
            .map_or(Vector3::zeros(), |u| -u * pullback_m);
        vec![
            *start,
            Point3::new(start.x + back.x, start.y + back.y, approach_z),
            Point3::new(end.x, end.y, approach_z),
            *end,
        ]
    }

    /// The reaching hand's waypoints to a goal above the shoulders: up and forward to
    /// `high_goal_approach_m` in front of `end` (the aim), at its height, then forward onto it.
    /// Coming down onto it would ask the hand to rise above it first (out of reach); rising
    /// straight up from the carried pose is a singular pull on a hanging arm (the controller's
    /// hand stayed at the hip); a hand rising close to a shelf's front swept the wrist over its
    /// boards.
    pub fn front_waypoints(&self, start: &Point3<f64>, end: &Point3<f64>) -> Vec<Point3<f64>> {
        let towards_goal = Vector3::new(end.x - start.x, end.y - start.y, 0.0);
        let before = towards_goal
            .try_normalize(1e-9)
            .map_or(Vector3::zeros(), |u| {
                -u * self.params.high_goal_approach_m.min(towards_goal.norm())
            });
        vec![
            *start,
            Point3::new(end.x + before.x, end.y + before.y, end.z),
            *end,
        ]
    }

    /// The approach of the three targets from `from` to `to`: the head over the approach's
    /// duration, the reaching hand along [`Self::hand_waypoints`] (or [`Self::front_waypoints`]
    /// for an aim from the front) over it, the other hand to its end (its tuck) over `tuck_s`.
    /// The duration is `approach_s`, longer where the hand's path is longer than
    /// `approach_max_speed_m_s` covers in it.
    fn approach(
        &self,
        from: TargetPoses,
        to: TargetPoses,
        hand: Hand,
        aim: &Aim,
        start: &Configuration,
        now_s: f64,
    ) -> Approach {
        let i = hand.target_index();
        // Drawing back stops a margin ahead of the other hand's tuck (it stays behind).
        let head_yaw = self.head_yaw_frame(start);
        let start_forward_m = (head_yaw.inverse() * Point3::from(from[i].translation.vector)).x;
        let max_pullback_m = start_forward_m - self.params.tuck_offset_m[0] - TUCK_BEHIND_MARGIN_M;
        let (hand_start, hand_end) = (
            from[i].translation.vector.into(),
            to[i].translation.vector.into(),
        );
        let points = if aim.from_front {
            self.front_waypoints(&hand_start, &hand_end)
        } else {
            self.hand_waypoints(&hand_start, &hand_end, &aim.point, max_pullback_m)
        };
        // A long reach (across a counter) at approach_s's pace outruns the controller: its hand
        // lags on the chord below the path.
        let path_m: f64 = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
        let duration_s = if self.params.approach_max_speed_m_s > 0.0 {
            self.params
                .approach_s
                .max(path_m / self.params.approach_max_speed_m_s)
        } else {
            self.params.approach_s
        };
        let mut target_duration_s = [duration_s; 3];
        target_duration_s[hand.other().target_index()] = self.params.tuck_s.min(duration_s);
        Approach {
            from,
            to,
            start_s: now_s,
            duration_s,
            target_duration_s,
            hand_path: Some((i, WaypointPath::new(points, duration_s))),
        }
    }

    /// The targets to publish at `now_s`: the approach while a goal is active (its end
    /// poses, held, once it is finished), nothing otherwise.
    pub fn targets(&self, now_s: f64) -> Option<TargetPoses> {
        self.plan.as_ref().map(|plan| plan.approach.at(now_s))
    }

    /// [`Self::targets`] as the message (frame `world_frame`, source reaching).
    pub fn targets_message(
        &self,
        now_s: f64,
        stamp: msgs::builtin_interfaces::msg::Time,
    ) -> Option<HandEyeTargets> {
        self.targets(now_s)
            .map(|[head, left, right]| HandEyeTargets {
                header: Header {
                    stamp,
                    frame_id: self.params.world_frame.clone(),
                },
                head: Pose::from_isometry(&head),
                left_hand: Pose::from_isometry(&left),
                right_hand: Pose::from_isometry(&right),
                source: HandEyeTargets::SOURCE_REACHING,
            })
    }

    /// Starts the current approach at `now_s` instead of the goal's arrival: the solve takes
    /// time (milliseconds in release, more in debug builds), and the approach must begin at
    /// its start poses, not part of the way along.
    pub fn start_approach_at(&mut self, now_s: f64) {
        if let Some(plan) = &mut self.plan {
            plan.approach.start_s = now_s;
        }
    }

    /// How long the active approach lasts (s): `approach_s`, or longer for a long hand path.
    pub fn approach_duration_s(&self) -> Option<f64> {
        self.plan.as_ref().map(|plan| plan.approach.duration_s)
    }

    /// Whether the approach has reached its end poses.
    pub fn approach_finished(&self, now_s: f64) -> bool {
        self.plan
            .as_ref()
            .is_some_and(|plan| plan.approach.finished(now_s))
    }
}
