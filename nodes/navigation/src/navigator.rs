//! The `navigation` node's logic on message types, without DDS: messages in (validated, dropped
//! with a reason when unusable), plans and hand-eye targets out. `main.rs` wires it to topics.
//!
//! Behaviour (README.md, "Behaviour"):
//! - **Waiting** until a usable track, head pose and camera_info (and, for `onnx`, an image) have
//!   arrived: nothing is published.
//! - **Navigating**: every `replan_period_s` (onnx: on each new image, as fast as inference allows)
//!   a plan of T eye poses is made from the eye pose being commanded (the measured one at first),
//!   towards the goal as seen from the measured one; the head target follows it in time (a new plan
//!   never makes the targets jump), at most `max_lead_m` ahead of the measured eye (the plan pauses
//!   while the robot catches up), the hands carried with the head.
//! - **Holding**: when the track is lost (not visible, below `min_confidence`) or stale, or the head
//!   pose (or, for onnx, the image) goes stale, the targets being commanded at that moment are frozen
//!   and re-published with `source = SOURCE_HOLD` until the inputs are usable again; navigation then
//!   resumes from the frozen pose.

use std::collections::VecDeque;
use vision_geometry::gate::JumpGate;

use msgs::geometry_msgs::msg::PoseStamped;
use msgs::head_msgs::msg::{HandEyeTargets, TrackedPoint};
use msgs::sensor_msgs::msg::{CameraInfo, Image};
use nalgebra::{Isometry3, UnitQuaternion, Vector2};
use node_runtime::drops::{check_finite, check_pose};
use node_runtime::{DropReason, Invalid};

use crate::depth::{camera_for, distance_along_ray, DepthImage, RayMarch};
use crate::frames::HeadFrames;
use crate::goal::{GoalEstimator, GoalEstimatorConfig};
use crate::obstacles::{ObstacleConfig, ObstacleMap};
use crate::onnx_model::Prediction;
use crate::planner::{GeometricPlanner, GoalInfo, PlanStatus, PlannerConfig};
use crate::targets::{CarryPose, HandEye, PlanFollower};
use vision_geometry::camera::{PinholeCamera, Ray};

/// Head poses kept for matching a track or image to the pose at its stamp (s).
const POSE_HISTORY_S: f64 = 2.0;
/// A ray whose horizontal part is shorter than this has no bearing (the goal straight below).
const MIN_HORIZONTAL_RAY: f64 = 1e-3;

fn invalid(reason: DropReason, detail: impl Into<String>) -> Invalid {
    Invalid {
        reason,
        detail: detail.into(),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendKind {
    Geometric,
    Onnx,
}

impl BackendKind {
    pub fn as_str(self) -> &'static str {
        match self {
            BackendKind::Geometric => "geometric",
            BackendKind::Onnx => "onnx",
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct NavigatorConfig {
    pub backend: BackendKind,
    pub world_frame: String,
    /// Planner settings; `planner.step_s` is the plan's time step for both backends.
    pub planner: PlannerConfig,
    pub obstacles: ObstacleConfig,
    pub goal: GoalEstimatorConfig,
    pub ray_march: RayMarch,
    /// Use the reach camera's depth (obstacles, goal distance).
    pub use_depth: bool,
    pub track_timeout_s: f64,
    pub head_pose_timeout_s: f64,
    pub image_timeout_s: f64,
    pub depth_timeout_s: f64,
    /// A visible track below this confidence counts as lost.
    pub min_confidence: f64,
    /// Shortest time between two plans (s).
    pub replan_period_s: f64,
    /// The commanded eye never runs further ahead of the measured one than this: the plan pauses
    /// until the robot catches up (m).
    pub max_lead_m: f64,
    /// A new plan starts from the measured eye instead of the commanded one when they are further
    /// apart (the robot was moved while holding, a simulator reset): a deliberate jump (m).
    pub restart_distance_m: f64,
    /// geometric: after the track is lost (not visible, low confidence), keep walking to the goal's
    /// last 3D position (from depth or triangulation) for this long (s); 0 holds at once. A goal
    /// near the robot leaves the head camera's view (a low stool below it), the tracker drops small
    /// goals for a while when walking: the walk must not stop short for that.
    pub goal_memory_s: f64,
    /// A measured 3D goal farther than this from the one believed so far is not believed until
    /// measurements there have agreed for `goal_jump_confirm_s` (m; 0 believes every one): the ray
    /// through a small goal near the image's edge can miss it and meet the floor behind.
    pub goal_max_jump_m: f64,
    pub goal_jump_confirm_s: f64,
    pub carry: CarryPose,
}

impl Default for NavigatorConfig {
    fn default() -> Self {
        NavigatorConfig {
            backend: BackendKind::Geometric,
            world_frame: "world".into(),
            planner: PlannerConfig {
                step_s: 0.5,
                ..PlannerConfig::default()
            },
            obstacles: ObstacleConfig::default(),
            goal: GoalEstimatorConfig::default(),
            ray_march: RayMarch::default(),
            use_depth: true,
            track_timeout_s: 0.5,
            head_pose_timeout_s: 0.5,
            image_timeout_s: 1.0,
            depth_timeout_s: 1.0,
            min_confidence: 0.0,
            replan_period_s: 0.2,
            max_lead_m: 0.3,
            restart_distance_m: 1.0,
            goal_memory_s: 10.0,
            goal_max_jump_m: 0.4,
            goal_jump_confirm_s: 2.0,
            carry: CarryPose::default(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Track {
    x: f64,
    y: f64,
    visible: bool,
    confidence: f64,
    query_id: u32,
    stamp_s: f64,
    received_s: f64,
}

struct LatestImage {
    rgb: Vec<u8>,
    width: u32,
    height: u32,
    stamp_s: f64,
    received_s: f64,
    seq: u64,
}

/// Where the goal distance of a geometric plan came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DistanceSource {
    /// Where the goal ray meets the reach camera's depth.
    Depth,
    /// Rays from several poses.
    Triangulated,
    /// Only the bearing is known: walking at the speed limit.
    Unknown,
    /// The track is lost: the last 3D goal position (from depth or triangulation), within
    /// `goal_memory_s`.
    Remembered,
}

impl DistanceSource {
    pub fn as_str(self) -> &'static str {
        match self {
            DistanceSource::Depth => "depth",
            DistanceSource::Triangulated => "triangulated",
            DistanceSource::Unknown => "unknown",
            DistanceSource::Remembered => "remembered",
        }
    }
}

/// The navigation state, for logs and diagnostics.
#[derive(Debug, Clone, PartialEq)]
pub enum Mode {
    Waiting(String),
    Navigating,
    Holding(String),
}

/// A plan in world, as published on `navigation/plan`.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanRecord {
    pub made_s: f64,
    pub step_s: f64,
    /// `nav_camera_link` poses in world, `step_s` apart after `made_s`.
    pub eye_poses: Vec<Isometry3<f64>>,
    /// Geometric only.
    pub status: Option<PlanStatus>,
    pub distance_m: Option<f64>,
    pub distance_source: Option<DistanceSource>,
    /// Geometric: the goal's 3D position in world this plan measured (depth or triangulation;
    /// not a remembered one), for `navigation/goal`.
    pub goal_point: Option<nalgebra::Point3<f64>>,
    /// Geometric on a route: the whole route from the eye to where it stands to reach (world, at the
    /// eye's height), for `navigation/route`; empty otherwise.
    pub route: Vec<nalgebra::Point3<f64>>,
}

/// What the ONNX worker must run: the image, the goal in it and the camera pose at its stamp.
#[derive(Debug, Clone)]
pub struct OnnxRequest {
    pub rgb: Vec<u8>,
    pub width: u32,
    pub height: u32,
    pub goal_px: (f64, f64),
    pub camera_in_world: Isometry3<f64>,
    pub image_seq: u64,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counters {
    pub plans: u64,
    pub holds: u64,
    pub plan_failures: u64,
    /// Ticks on which the plan paused because the commanded eye was `max_lead_m` ahead.
    pub lead_pauses: u64,
    /// 3D goal measurements not believed (a jump away from the goal believed so far).
    pub goal_jumps_refused: u64,
    /// Track rays that missed the settled triangulation of their goal (`goal.max_ray_miss_m`).
    pub goal_rays_refused: u64,
    /// Time of the last plan's computation (s): the geometric planner, or ONNX preprocessing + inference.
    pub last_plan_compute_s: f64,
    pub max_plan_compute_s: f64,
    pub total_plan_compute_s: f64,
}

/// The targets of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickTargets {
    pub targets: HandEye,
    /// `HandEyeTargets::SOURCE_NAVIGATION` or `SOURCE_HOLD`.
    pub source: u8,
}

pub struct Navigator {
    config: NavigatorConfig,
    frames: HeadFrames,
    planner: GeometricPlanner,
    nav_camera: Option<PinholeCamera>,
    reach_camera: Option<PinholeCamera>,
    /// (stamp_s, received_s, head_link in world), oldest first.
    head_poses: VecDeque<(f64, f64, Isometry3<f64>)>,
    track: Option<Track>,
    image: Option<LatestImage>,
    image_seq: u64,
    depth: Option<(DepthImage, f64)>,
    obstacles: ObstacleMap,
    goal: GoalEstimator,
    /// The goal's last 3D position in world while the track was usable: (query_id, point, when).
    remembered_goal: Option<(u32, nalgebra::Point3<f64>, f64)>,
    /// The newest track's ray missed the settled triangulation of its goal (`goal.max_ray_miss_m`):
    /// the tracker's point has slid off the goal.
    track_ray_refused: bool,
    /// Refuses measured goals that jump away from the believed one (`goal_max_jump_m`).
    goal_gate: JumpGate,
    follower: Option<PlanFollower>,
    held: Option<HandEye>,
    /// The eye pose last commanded (through the published head target).
    commanded_eye: Option<Isometry3<f64>>,
    last_plan_s: f64,
    last_tick_s: Option<f64>,
    /// The image of the last ONNX request (a new plan needs a newer image).
    requested_seq: u64,
    onnx_busy: bool,
    plan: Option<PlanRecord>,
    new_plan: bool,
    mode: Mode,
    counters: Counters,
}

fn stamp_secs(t: &msgs::builtin_interfaces::msg::Time) -> f64 {
    t.as_secs_f64()
}

impl Navigator {
    pub fn new(config: NavigatorConfig, frames: HeadFrames) -> Self {
        // The carried hands relative to the eye, for the route to keep them off obstacles.
        let eye_to_track = frames.eye_to_head_track();
        let in_eye = |hand: &Isometry3<f64>| {
            (eye_to_track * nalgebra::Point3::from(hand.translation.vector)).coords
        };
        let hands = [
            in_eye(&config.carry.left_hand),
            in_eye(&config.carry.right_hand),
        ];
        Navigator {
            planner: GeometricPlanner::new(config.planner.clone()).with_carried_hands(hands),
            obstacles: ObstacleMap::new(config.obstacles.clone()),
            goal: GoalEstimator::new(config.goal.clone()),
            remembered_goal: None,
            goal_gate: JumpGate::new(config.goal_max_jump_m, config.goal_jump_confirm_s),
            track_ray_refused: false,
            config,
            frames,
            nav_camera: None,
            reach_camera: None,
            head_poses: VecDeque::new(),
            track: None,
            image: None,
            image_seq: 0,
            depth: None,
            follower: None,
            held: None,
            commanded_eye: None,
            last_plan_s: f64::NEG_INFINITY,
            last_tick_s: None,
            requested_seq: 0,
            onnx_busy: false,
            plan: None,
            new_plan: false,
            mode: Mode::Waiting("no track yet".into()),
            counters: Counters::default(),
        }
    }

    pub fn config(&self) -> &NavigatorConfig {
        &self.config
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    pub fn mode(&self) -> &Mode {
        &self.mode
    }

    pub fn plan(&self) -> Option<&PlanRecord> {
        self.plan.as_ref()
    }

    pub fn obstacle_cells(&self) -> usize {
        self.obstacles.len()
    }

    /// The obstacle map the geometric planner walks on (for `navigation/obstacles`).
    pub fn obstacles(&self) -> &ObstacleMap {
        &self.obstacles
    }

    /// A plan made since the last call (for `navigation/plan`).
    pub fn take_new_plan(&mut self) -> Option<PlanRecord> {
        if std::mem::take(&mut self.new_plan) {
            self.plan.clone()
        } else {
            None
        }
    }

    // ---- inputs -------------------------------------------------------------------------

    pub fn on_nav_camera_info(&mut self, info: &CameraInfo) -> Result<(), Invalid> {
        self.nav_camera = Some(camera_from_info(info)?);
        Ok(())
    }

    pub fn on_reach_camera_info(&mut self, info: &CameraInfo) -> Result<(), Invalid> {
        self.reach_camera = Some(camera_from_info(info)?);
        Ok(())
    }

    pub fn on_head_pose(&mut self, msg: &PoseStamped, now_s: f64) -> Result<(), Invalid> {
        if !msg.header.frame_id.is_empty() && msg.header.frame_id != self.config.world_frame {
            return Err(invalid(
                DropReason::BadFrame,
                format!(
                    "head pose in '{}', expected '{}'",
                    msg.header.frame_id, self.config.world_frame
                ),
            ));
        }
        check_pose("pose", &msg.pose)?;
        let pose = msg
            .pose
            .to_isometry()
            .map_err(|e| invalid(DropReason::NonFinite, e.to_string()))?;
        let stamp = stamp_secs(&msg.header.stamp);
        let stamp = if msg.header.stamp.is_zero() {
            now_s
        } else {
            stamp
        };
        self.head_poses.push_back((stamp, now_s, pose));
        while self
            .head_poses
            .front()
            .is_some_and(|(_, received, _)| now_s - received > POSE_HISTORY_S)
            && self.head_poses.len() > 1
        {
            self.head_poses.pop_front();
        }
        Ok(())
    }

    /// The navigation image: kept (as rgb8) only for the onnx backend.
    pub fn on_image(&mut self, msg: &Image, now_s: f64) -> Result<(), Invalid> {
        let channels_bgr = match msg.encoding.as_str() {
            "rgb8" => false,
            "bgr8" => true,
            other => {
                return Err(invalid(
                    DropReason::Malformed,
                    format!("encoding '{other}' is neither rgb8 nor bgr8"),
                ))
            }
        };
        let row = msg.width as usize * 3;
        let h = msg.height as usize;
        if msg.width == 0
            || h == 0
            || (msg.step as usize) < row
            || msg.data.len() < msg.step as usize * (h - 1) + row
        {
            return Err(invalid(
                DropReason::WrongLength,
                format!(
                    "{}x{} image with step {} has {} bytes",
                    msg.width,
                    msg.height,
                    msg.step,
                    msg.data.len()
                ),
            ));
        }
        if let Some(cam) = &self.nav_camera {
            if cam.width != msg.width || cam.height != msg.height {
                return Err(invalid(
                    DropReason::WrongLength,
                    format!(
                        "image is {}x{}, camera_info says {}x{}",
                        msg.width, msg.height, cam.width, cam.height
                    ),
                ));
            }
        }
        if self.config.backend != BackendKind::Onnx {
            return Ok(());
        }
        let mut rgb = Vec::with_capacity(row * h);
        for v in 0..h {
            let r = &msg.data[v * msg.step as usize..v * msg.step as usize + row];
            if channels_bgr {
                rgb.extend(r.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]));
            } else {
                rgb.extend_from_slice(r);
            }
        }
        self.image_seq += 1;
        self.image = Some(LatestImage {
            rgb,
            width: msg.width,
            height: msg.height,
            stamp_s: if msg.header.stamp.is_zero() {
                now_s
            } else {
                stamp_secs(&msg.header.stamp)
            },
            received_s: now_s,
            seq: self.image_seq,
        });
        Ok(())
    }

    pub fn on_track(&mut self, msg: &TrackedPoint, now_s: f64) -> Result<(), Invalid> {
        check_finite("track pixel", &[msg.x, msg.y])?;
        if !msg.confidence.is_finite() {
            return Err(invalid(DropReason::NonFinite, "confidence is not finite"));
        }
        if msg.visible {
            if let Some(cam) = &self.nav_camera {
                if !cam.contains(msg.x, msg.y) {
                    return Err(invalid(
                        DropReason::OutsideImage,
                        format!(
                            "visible track ({}, {}) outside the {}x{} image",
                            msg.x, msg.y, cam.width, cam.height
                        ),
                    ));
                }
            }
        }
        let stamp_s = if msg.header.stamp.is_zero() {
            now_s
        } else {
            stamp_secs(&msg.header.stamp)
        };
        if self.track.is_some_and(|t| t.query_id != msg.query_id) {
            // A new operator query: the rays of the old goal say nothing about the new one.
            self.goal.clear();
            self.remembered_goal = None;
            self.goal_gate.reset();
            self.track_ray_refused = false;
        }
        let track = Track {
            x: msg.x,
            y: msg.y,
            visible: msg.visible,
            confidence: f64::from(msg.confidence),
            query_id: msg.query_id,
            stamp_s,
            received_s: now_s,
        };
        self.track = Some(track);
        if self.track_usable(&track) {
            if let (Some(cam), Some(head)) = (self.nav_camera, self.head_pose_at(stamp_s)) {
                let optical = head * self.frames.nav_optical_in_head;
                self.track_ray_refused = !self
                    .goal
                    .add(Ray::through_pixel(&cam, &optical, msg.x, msg.y));
                if self.track_ray_refused {
                    self.counters.goal_rays_refused += 1;
                }
            }
        }
        Ok(())
    }

    pub fn on_depth(&mut self, msg: &Image, now_s: f64) -> Result<(), Invalid> {
        let depth = DepthImage::decode(
            &msg.encoding,
            msg.width,
            msg.height,
            msg.step,
            msg.is_bigendian != 0,
            &msg.data,
        )
        .map_err(|e| {
            let reason = match e {
                crate::depth::DepthError::Encoding(_) => DropReason::Malformed,
                crate::depth::DepthError::Size { .. } => DropReason::WrongLength,
            };
            invalid(reason, e.to_string())
        })?;
        if !self.config.use_depth {
            return Ok(());
        }
        let stamp_s = if msg.header.stamp.is_zero() {
            now_s
        } else {
            stamp_secs(&msg.header.stamp)
        };
        if let (Some(info), Some(head)) = (self.reach_camera, self.head_pose_at(stamp_s)) {
            let camera = camera_for(&info, &depth);
            let optical = head * self.frames.reach_optical_in_head;
            let robot_xy = nalgebra::Point2::new(head.translation.x, head.translation.y);
            self.obstacles.add_depth_around(
                &camera,
                &optical,
                &depth.depth_m,
                now_s,
                Some(robot_xy),
            );
        }
        self.depth = Some((depth, now_s));
        Ok(())
    }

    // ---- state --------------------------------------------------------------------------

    fn track_usable(&self, t: &Track) -> bool {
        t.visible && t.confidence >= self.config.min_confidence
    }

    /// The head pose nearest `stamp_s` among the recent ones.
    fn head_pose_at(&self, stamp_s: f64) -> Option<Isometry3<f64>> {
        self.head_poses
            .iter()
            .min_by(|a, b| {
                (a.0 - stamp_s)
                    .abs()
                    .partial_cmp(&(b.0 - stamp_s).abs())
                    .unwrap_or(std::cmp::Ordering::Equal)
            })
            .map(|(_, _, p)| *p)
    }

    fn latest_head_pose(&self) -> Option<(Isometry3<f64>, f64)> {
        self.head_poses.back().map(|(_, r, p)| (*p, *r))
    }

    /// Why navigation cannot go on now, or `None` when every input is usable.
    fn blocker(&self, now_s: f64) -> Option<String> {
        let c = &self.config;
        if self.nav_camera.is_none() {
            return Some("no nav_camera/camera_info yet".into());
        }
        let Some(track) = &self.track else {
            return Some("no track yet".into());
        };
        if now_s - track.received_s > c.track_timeout_s {
            return Some(format!(
                "track stale ({:.2} s old, track_timeout_s {})",
                now_s - track.received_s,
                c.track_timeout_s
            ));
        }
        let remembered = self.remembered_goal_at(now_s).is_some();
        if !track.visible && !remembered {
            return Some("track lost (not visible)".into());
        }
        if track.confidence < c.min_confidence && !remembered {
            return Some(format!(
                "track confidence {:.2} below min_confidence {}",
                track.confidence, c.min_confidence
            ));
        }
        let Some((_, received)) = self.latest_head_pose() else {
            return Some("no head pose yet".into());
        };
        if now_s - received > c.head_pose_timeout_s {
            return Some(format!(
                "head pose stale ({:.2} s old, head_pose_timeout_s {})",
                now_s - received,
                c.head_pose_timeout_s
            ));
        }
        if c.backend == BackendKind::Onnx {
            match &self.image {
                None => return Some("no navigation image yet".into()),
                Some(img) if now_s - img.received_s > c.image_timeout_s => {
                    return Some(format!(
                        "navigation image stale ({:.2} s old, image_timeout_s {})",
                        now_s - img.received_s,
                        c.image_timeout_s
                    ))
                }
                Some(_) => {}
            }
        }
        None
    }

    /// The remembered 3D goal, when the track is not usable now and the memory may stand in for it
    /// (geometric only: the onnx model needs a pixel).
    fn remembered_goal_at(&self, now_s: f64) -> Option<nalgebra::Point3<f64>> {
        let track = self.track?;
        if self.config.backend != BackendKind::Geometric || self.track_usable(&track) {
            return None;
        }
        let (query_id, point, when_s) = self.remembered_goal?;
        (query_id == track.query_id && now_s - when_s <= self.config.goal_memory_s).then_some(point)
    }

    /// True while navigation walks on the remembered goal (the track lost).
    pub fn on_remembered_goal(&self, now_s: f64) -> bool {
        self.remembered_goal_at(now_s).is_some()
    }

    /// The eye pose the next plan starts from: the one being commanded (no jump in the targets),
    /// unless it is more than `restart_distance_m` from the measured one (the robot was moved while
    /// holding, a simulator reset): then the measured one.
    fn start_eye(&self, measured_eye: &Isometry3<f64>) -> Isometry3<f64> {
        match self.commanded_eye {
            Some(c)
                if (c.translation.vector - measured_eye.translation.vector).norm()
                    <= self.config.restart_distance_m =>
            {
                c
            }
            _ => *measured_eye,
        }
    }

    /// The goal's bearing and distance from `eye`, where the distance came from and, when measured
    /// now, the goal's 3D point.
    fn goal_info(
        &mut self,
        eye: &Isometry3<f64>,
        now_s: f64,
    ) -> Option<(GoalInfo, DistanceSource, Option<nalgebra::Point3<f64>>)> {
        let eye_xy = Vector2::new(eye.translation.x, eye.translation.y);
        if let Some(point) = self.remembered_goal_at(now_s) {
            return remembered_goal_info(eye_xy, &point, || eye_forward(eye));
        }
        let track = self.track?;
        let cam = self.nav_camera?;
        let head = self.head_pose_at(track.stamp_s)?;
        let optical = head * self.frames.nav_optical_in_head;
        let ray = Ray::through_pixel(&cam, &optical, track.x, track.y);
        let d = ray.direction.into_inner();
        let horizontal = Vector2::new(d.x, d.y);
        let horizontal_norm = horizontal.norm();
        let bearing = if horizontal_norm > MIN_HORIZONTAL_RAY {
            horizontal / horizontal_norm
        } else {
            eye_forward(eye)?
        };
        // The track's pixel has slid off the goal its earlier rays agree on: neither its ray's
        // depth nor its bearing is the goal's; the rays' meeting point is.
        let slid_off = self.track_ray_refused;
        // Distances are horizontal, from the current eye.
        let from_depth = self.depth.as_ref().and_then(|(depth, received)| {
            if slid_off || !self.config.use_depth || now_s - received > self.config.depth_timeout_s
            {
                return None;
            }
            let info = self.reach_camera?;
            let (head_now, _) = self.latest_head_pose()?;
            let reach = head_now * self.frames.reach_optical_in_head;
            let s = distance_along_ray(
                &ray,
                &camera_for(&info, depth),
                &reach,
                depth,
                &self.config.ray_march,
            )?;
            Some(ray.at(s))
        });
        let (point, source) = match from_depth {
            Some(hit) => (Some(hit), DistanceSource::Depth),
            None => match self.goal.estimate() {
                Some(e) => (Some(e.position), DistanceSource::Triangulated),
                None => (None, DistanceSource::Unknown),
            },
        };
        if let Some(p) = point {
            if !self.goal_gate.check(p, now_s) {
                // Not believed: walk on to the goal believed so far, as if the track were lost.
                self.counters.goal_jumps_refused += 1;
                let believed = self.goal_gate.accepted()?;
                return remembered_goal_info(eye_xy, &believed, || Some(bearing));
            }
            self.remembered_goal = Some((track.query_id, p, now_s));
        }
        let distance_m = point.map(|p| (Vector2::new(p.x, p.y) - eye_xy).norm());
        let bearing = match point {
            Some(p) if slid_off => horizontal_bearing(eye_xy, &p).unwrap_or(bearing),
            _ => bearing,
        };
        Some((
            GoalInfo {
                bearing,
                distance_m,
                height_m: point.map(|p| p.z),
            },
            source,
            point,
        ))
    }

    fn install_plan(&mut self, record: PlanRecord, measured_eye: &Isometry3<f64>, compute_s: f64) {
        let start = self.start_eye(measured_eye);
        self.follower = Some(PlanFollower::new(
            record.made_s,
            record.step_s,
            start,
            record.eye_poses.clone(),
            self.frames.eye_to_head_track(),
            self.config.carry,
        ));
        self.held = None;
        self.plan = Some(record);
        self.new_plan = true;
        let c = &mut self.counters;
        c.plans += 1;
        c.last_plan_compute_s = compute_s;
        c.max_plan_compute_s = c.max_plan_compute_s.max(compute_s);
        c.total_plan_compute_s += compute_s;
    }

    fn plan_geometric(&mut self, now_s: f64) {
        let Some((head, _)) = self.latest_head_pose() else {
            return;
        };
        let eye = head * self.frames.nav_camera_in_head;
        let started = std::time::Instant::now();
        let Some((measured_goal, source, goal_point)) = self.goal_info(&eye, now_s) else {
            self.counters.plan_failures += 1;
            return;
        };
        // The walk goes on from the eye being commanded (the robot follows it, up to max_lead_m
        // behind), towards the goal as seen from the measured eye.
        let start = self.start_eye(&eye);
        let goal = match measured_goal.distance_m {
            Some(d) => {
                let eye_xy = Vector2::new(eye.translation.x, eye.translation.y);
                let start_xy = Vector2::new(start.translation.x, start.translation.y);
                let to_goal = eye_xy + measured_goal.bearing * d - start_xy;
                match to_goal.try_normalize(1e-6) {
                    Some(bearing) => GoalInfo {
                        bearing,
                        distance_m: Some(to_goal.norm()),
                        height_m: measured_goal.height_m,
                    },
                    None => GoalInfo {
                        distance_m: Some(0.0),
                        ..measured_goal
                    },
                }
            }
            None => measured_goal,
        };
        let plan = self.planner.plan(&start, &goal, &self.obstacles);
        let compute_s = started.elapsed().as_secs_f64();
        let record = PlanRecord {
            made_s: now_s,
            step_s: self.config.planner.step_s,
            route: plan
                .route
                .iter()
                .map(|p| nalgebra::Point3::new(p.x, p.y, start.translation.z))
                .collect(),
            eye_poses: plan.poses,
            status: Some(plan.status),
            distance_m: goal.distance_m,
            distance_source: Some(source),
            goal_point,
        };
        self.install_plan(record, &eye, compute_s);
    }

    /// For the onnx backend: the next inference to run, when one is due and none is running.
    pub fn onnx_request(&mut self, now_s: f64) -> Option<OnnxRequest> {
        if self.config.backend != BackendKind::Onnx
            || self.onnx_busy
            || self.blocker(now_s).is_some()
            || now_s - self.last_plan_s < self.config.replan_period_s
        {
            return None;
        }
        let image = self.image.as_ref()?;
        if image.seq <= self.requested_seq {
            return None;
        }
        let track = self.track?;
        let head = self.head_pose_at(image.stamp_s)?;
        let request = OnnxRequest {
            rgb: image.rgb.clone(),
            width: image.width,
            height: image.height,
            goal_px: (track.x, track.y),
            camera_in_world: head * self.frames.nav_camera_in_head,
            image_seq: image.seq,
        };
        self.requested_seq = image.seq;
        self.onnx_busy = true;
        self.last_plan_s = now_s;
        Some(request)
    }

    /// The result of an [`OnnxRequest`]; `Err` = the inference failed (counted, the plan kept).
    pub fn on_onnx_result(
        &mut self,
        request: &OnnxRequest,
        result: Result<(Prediction, f64), String>,
        now_s: f64,
    ) -> Result<(), String> {
        self.onnx_busy = false;
        let (prediction, compute_s) = match result {
            Ok(r) => r,
            Err(e) => {
                self.counters.plan_failures += 1;
                return Err(e);
            }
        };
        if self.blocker(now_s).is_some() {
            // The inputs went bad while the model ran: the hold stands.
            return Ok(());
        }
        let limited = limit_steps(
            &prediction.relative,
            self.config.planner.max_speed_m_s * self.config.planner.step_s,
            self.config.planner.max_yaw_rate_rad_s * self.config.planner.step_s,
        );
        // Like the geometric walk (and the original deployment): the predicted motion continues from
        // the eye being commanded, which leads the camera of the image by at most max_lead_m.
        let start = self.start_eye(&request.camera_in_world);
        let eye_poses = crate::onnx_model::compose(&start, &limited);
        let record = PlanRecord {
            made_s: now_s,
            step_s: self.config.planner.step_s,
            eye_poses,
            status: None,
            distance_m: None,
            distance_source: None,
            goal_point: None,
            route: Vec::new(),
        };
        self.install_plan(record, &request.camera_in_world, compute_s);
        Ok(())
    }

    /// One controller tick at `now_s`: re-plans when due (geometric) and returns the targets to
    /// publish, if any.
    pub fn tick(&mut self, now_s: f64) -> Option<TickTargets> {
        let dt_s = self.last_tick_s.map_or(0.0, |t| (now_s - t).max(0.0));
        self.last_tick_s = Some(now_s);
        match self.blocker(now_s) {
            Some(why) => {
                if let Some(f) = self.follower.take() {
                    // Freeze what is being commanded now.
                    self.held = Some(f.targets_at(now_s));
                    self.commanded_eye = Some(f.eye_at(now_s));
                    self.counters.holds += 1;
                }
                if self.held.is_some() {
                    self.mode = Mode::Holding(why);
                } else {
                    self.mode = Mode::Waiting(why);
                }
                self.held.map(|targets| TickTargets {
                    targets,
                    source: HandEyeTargets::SOURCE_HOLD,
                })
            }
            None => {
                if self.config.backend == BackendKind::Geometric
                    && now_s - self.last_plan_s >= self.config.replan_period_s
                {
                    self.last_plan_s = now_s;
                    self.plan_geometric(now_s);
                }
                let measured_eye = self
                    .latest_head_pose()
                    .map(|(h, _)| h * self.frames.nav_camera_in_head);
                let max_lead_m = self.config.max_lead_m;
                match &mut self.follower {
                    Some(f) => {
                        self.mode = Mode::Navigating;
                        if let Some(measured) = measured_eye {
                            let lead = |f: &PlanFollower| {
                                (f.eye_at(now_s).translation.vector - measured.translation.vector)
                                    .norm()
                            };
                            // Running away from a robot that lags: pause the plan rather than
                            // pull the targets further ahead (never a jump back either).
                            if lead(f) > max_lead_m {
                                f.delay(dt_s);
                                self.counters.lead_pauses += 1;
                            }
                        }
                        let targets = f.targets_at(now_s);
                        self.commanded_eye = Some(f.eye_at(now_s));
                        Some(TickTargets {
                            targets,
                            source: HandEyeTargets::SOURCE_NAVIGATION,
                        })
                    }
                    None => {
                        // onnx: the first inference is still running; a hold from before still stands.
                        self.mode = match self.held {
                            Some(_) => Mode::Holding("waiting for the first plan".into()),
                            None => Mode::Waiting("waiting for the first plan".into()),
                        };
                        self.held.map(|targets| TickTargets {
                            targets,
                            source: HandEyeTargets::SOURCE_HOLD,
                        })
                    }
                }
            }
        }
    }
}

/// The eye's heading on the ground plane: the bearing when the goal is straight below or above.
/// The goal info of walking to a goal point not measured now (remembered, or believed over a
/// refused measurement): bearing and distance from the eye, `fallback` bearing when the point is
/// straight above or below it. Not a measurement, so no point to publish.
fn remembered_goal_info(
    eye_xy: Vector2<f64>,
    point: &nalgebra::Point3<f64>,
    fallback: impl FnOnce() -> Option<Vector2<f64>>,
) -> Option<(GoalInfo, DistanceSource, Option<nalgebra::Point3<f64>>)> {
    let bearing = match horizontal_bearing(eye_xy, point) {
        Some(b) => b,
        None => fallback()?,
    };
    Some((
        GoalInfo {
            bearing,
            distance_m: Some((Vector2::new(point.x, point.y) - eye_xy).norm()),
            height_m: Some(point.z),
        },
        DistanceSource::Remembered,
        None,
    ))
}

/// Horizontal unit direction from the eye to `point`; `None` when it lies straight above or below.
fn horizontal_bearing(eye_xy: Vector2<f64>, point: &nalgebra::Point3<f64>) -> Option<Vector2<f64>> {
    (Vector2::new(point.x, point.y) - eye_xy).try_normalize(MIN_HORIZONTAL_RAY)
}

fn eye_forward(eye: &Isometry3<f64>) -> Option<Vector2<f64>> {
    let x = eye.rotation * nalgebra::Vector3::x();
    Vector2::new(x.x, x.y).try_normalize(1e-9)
}

fn camera_from_info(info: &CameraInfo) -> Result<PinholeCamera, Invalid> {
    check_finite("k", &info.k)?;
    PinholeCamera::from_k(&info.k, info.width, info.height)
        .map_err(|e| invalid(DropReason::Malformed, e.to_string()))
}

/// Speed and turn-rate limits on a predicted plan: a step's translation is shortened to
/// `max_step_m` (direction kept) and its rotation to `max_turn_rad` (same axis).
pub fn limit_steps(
    relative: &[Isometry3<f64>],
    max_step_m: f64,
    max_turn_rad: f64,
) -> Vec<Isometry3<f64>> {
    relative
        .iter()
        .map(|d| {
            let mut out = *d;
            let t = d.translation.vector.norm();
            if t > max_step_m && t > 0.0 {
                out.translation.vector *= max_step_m / t;
            }
            let angle = d.rotation.angle();
            if angle > max_turn_rad && angle > 0.0 {
                out.rotation = UnitQuaternion::identity()
                    .try_slerp(&d.rotation, max_turn_rad / angle, 1e-12)
                    .unwrap_or(d.rotation);
            }
            out
        })
        .collect()
}

/// A `HandEyeTargets` message of a tick.
pub fn targets_message(
    t: &TickTargets,
    frame_id: &str,
    stamp: msgs::builtin_interfaces::msg::Time,
) -> HandEyeTargets {
    use msgs::geometry_msgs::msg::Pose;
    HandEyeTargets {
        header: msgs::std_msgs::msg::Header {
            stamp,
            frame_id: frame_id.to_owned(),
        },
        head: Pose::from_isometry(&t.targets.head),
        left_hand: Pose::from_isometry(&t.targets.left_hand),
        right_hand: Pose::from_isometry(&t.targets.right_hand),
        source: t.source,
    }
}

/// The `navigation/plan` message of a plan: `nav_camera_link` poses stamped `step_s` apart.
pub fn path_message(plan: &PlanRecord, frame_id: &str) -> msgs::nav_msgs::msg::Path {
    use msgs::builtin_interfaces::msg::Time;
    use msgs::geometry_msgs::msg::Pose;
    use msgs::std_msgs::msg::Header;
    let header = |t: f64| Header {
        stamp: Time::from_secs_f64(t),
        frame_id: frame_id.to_owned(),
    };
    msgs::nav_msgs::msg::Path {
        header: header(plan.made_s),
        poses: plan
            .eye_poses
            .iter()
            .enumerate()
            .map(|(k, p)| PoseStamped {
                header: header(plan.made_s + (k + 1) as f64 * plan.step_s),
                pose: Pose::from_isometry(p),
            })
            .collect(),
    }
}

/// The `navigation/route` message of a plan: the route's corners, each facing along the next leg
/// (empty when the plan has no route).
pub fn route_message(plan: &PlanRecord, frame_id: &str) -> msgs::nav_msgs::msg::Path {
    use msgs::builtin_interfaces::msg::Time;
    use msgs::geometry_msgs::msg::Pose;
    use msgs::std_msgs::msg::Header;
    let header = Header {
        stamp: Time::from_secs_f64(plan.made_s),
        frame_id: frame_id.to_owned(),
    };
    let points = &plan.route;
    let poses = points
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let leg = match (points.get(k + 1), k.checked_sub(1).map(|j| &points[j])) {
                (Some(next), _) => next - p,
                (None, Some(before)) => p - before,
                (None, None) => nalgebra::Vector3::x(),
            };
            let yaw = leg.y.atan2(leg.x);
            PoseStamped {
                header: header.clone(),
                pose: Pose::from_isometry(&Isometry3::from_parts(
                    nalgebra::Translation3::new(p.x, p.y, p.z),
                    nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw),
                )),
            }
        })
        .collect();
    msgs::nav_msgs::msg::Path { header, poses }
}

#[cfg(test)]
mod tests {
    use super::*;
    use msgs::builtin_interfaces::msg::Time;
    use msgs::geometry_msgs::msg::Pose;
    use msgs::std_msgs::msg::Header;
    use nalgebra::{Translation3, Vector3};

    const FX: f64 = 320.0;

    fn frames() -> HeadFrames {
        HeadFrames::from_urdf("").unwrap()
    }

    fn info(width: u32, height: u32, f: f64) -> CameraInfo {
        CameraInfo {
            width,
            height,
            k: [
                f,
                0.0,
                (f64::from(width) - 1.0) / 2.0,
                0.0,
                f,
                (f64::from(height) - 1.0) / 2.0,
                0.0,
                0.0,
                1.0,
            ],
            ..Default::default()
        }
    }

    fn head_pose(pose: &Isometry3<f64>, t: f64) -> PoseStamped {
        PoseStamped {
            header: Header {
                stamp: Time::from_secs_f64(t),
                frame_id: "world".into(),
            },
            pose: Pose::from_isometry(pose),
        }
    }

    fn track(x: f64, y: f64, visible: bool, t: f64) -> TrackedPoint {
        TrackedPoint {
            header: Header {
                stamp: Time::from_secs_f64(t),
                frame_id: "nav_camera_optical_frame".into(),
            },
            x,
            y,
            visible,
            confidence: 0.9,
            query_id: 1,
        }
    }

    fn head_at(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, y, 0.8),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    }

    fn yaw(v: &Vector3<f64>) -> f64 {
        v.y.atan2(v.x)
    }

    fn started(config: NavigatorConfig) -> Navigator {
        let mut n = Navigator::new(config, frames());
        n.on_nav_camera_info(&info(640, 480, FX)).unwrap();
        n
    }

    #[test]
    fn walks_towards_the_bearing_of_the_tracked_pixel_without_jumps() {
        let mut n = started(NavigatorConfig::default());
        let head = head_at(1.0, 2.0, 0.3);
        // 160 px right of the centre: atan(160/320) = 0.4636 rad right of the head's yaw.
        let bearing = 0.3 - (160.0f64 / FX).atan();
        assert!(n.tick(0.0).is_none(), "nothing before the inputs");
        let mut t = 0.0;
        let mut previous: Option<HandEye> = None;
        let first_head_track = head * frames().head_track_in_head;
        for _ in 0..90 {
            t += 1.0 / 30.0;
            n.on_head_pose(&head_pose(&head, t), t).unwrap();
            n.on_track(&track(479.5, 239.5, true, t), t).unwrap();
            let out = n.tick(t).expect("targets while navigating");
            assert_eq!(out.source, HandEyeTargets::SOURCE_NAVIGATION);
            if let Some(p) = previous {
                let step = (out.targets.head.translation.vector - p.head.translation.vector).norm();
                assert!(step < 0.3 / 30.0 * 1.5, "jump of {step} m");
            } else {
                let d = (out.targets.head.translation.vector - first_head_track.translation.vector)
                    .norm();
                assert!(d < 0.02, "starts at the measured head_track ({d} m)");
            }
            previous = Some(out.targets);
        }
        assert_eq!(n.mode(), &Mode::Navigating);
        let plan = n.plan().unwrap();
        assert_eq!(plan.eye_poses.len(), 10);
        assert_eq!(plan.distance_source, Some(DistanceSource::Unknown));
        let walked = plan.eye_poses[9].translation.vector - plan.eye_poses[0].translation.vector;
        assert!(
            (yaw(&walked) - bearing).abs() < 0.05,
            "walks along the bearing"
        );
        assert!(
            (walked.norm() - 0.3 * 0.5 * 9.0).abs() < 0.02,
            "{}",
            walked.norm()
        );
        // The head target walked towards the goal and waits max_lead_m ahead of the robot, which
        // does not move here.
        let moved = previous.unwrap().head.translation.vector - first_head_track.translation.vector;
        assert!(
            moved.norm() > 0.25 && moved.norm() < 0.3 + 0.03,
            "{}",
            moved.norm()
        );
        assert!((yaw(&moved) - bearing).abs() < 0.3);
        assert!(n.counters().lead_pauses > 0);
        // Hands carried 0.56 m below the head target.
        let hands = previous.unwrap();
        assert!((hands.head.translation.z - hands.left_hand.translation.z - 0.56).abs() < 1e-9);
    }

    #[test]
    fn the_commanded_eye_waits_for_a_robot_that_lags() {
        let config = NavigatorConfig {
            max_lead_m: 0.05,
            ..NavigatorConfig::default()
        };
        let mut n = started(config);
        let head = head_at(0.0, 0.0, 0.0);
        let eye = head * frames().nav_camera_in_head;
        let mut t = 0.0;
        for _ in 0..60 {
            t += 1.0 / 30.0;
            n.on_head_pose(&head_pose(&head, t), t).unwrap();
            n.on_track(&track(320.0, 240.0, true, t), t).unwrap();
            n.tick(t).unwrap();
            let lead =
                (n.commanded_eye.unwrap().translation.vector - eye.translation.vector).norm();
            assert!(lead < 0.05 + 0.3 / 30.0 + 1e-9, "lead {lead}");
        }
        assert!(n.counters().lead_pauses > 10);
    }

    #[test]
    fn a_lost_track_freezes_the_targets_as_hold_and_navigation_resumes_from_them() {
        let mut n = started(NavigatorConfig::default());
        let head = head_at(0.0, 0.0, 0.0);
        let mut t = 0.0;
        let mut last = None;
        for _ in 0..15 {
            t += 1.0 / 30.0;
            n.on_head_pose(&head_pose(&head, t), t).unwrap();
            n.on_track(&track(320.0, 240.0, true, t), t).unwrap();
            last = n.tick(t);
        }
        let navigating = last.unwrap().targets;
        t += 1.0 / 30.0;
        n.on_head_pose(&head_pose(&head, t), t).unwrap();
        n.on_track(&track(320.0, 240.0, false, t), t).unwrap();
        let held = n.tick(t).unwrap();
        assert_eq!(held.source, HandEyeTargets::SOURCE_HOLD);
        assert!(matches!(n.mode(), Mode::Holding(why) if why.contains("lost")));
        let step =
            (held.targets.head.translation.vector - navigating.head.translation.vector).norm();
        assert!(step < 0.02);
        for _ in 0..10 {
            t += 1.0 / 30.0;
            n.on_head_pose(&head_pose(&head, t), t).unwrap();
            let again = n.tick(t).unwrap();
            assert_eq!(again.source, HandEyeTargets::SOURCE_HOLD);
            assert_eq!(again.targets, held.targets, "frozen");
        }
        // Stale track (no message for track_timeout_s) also holds; visible again resumes without a jump.
        t += 1.0 / 30.0;
        n.on_head_pose(&head_pose(&head, t), t).unwrap();
        n.on_track(&track(320.0, 240.0, true, t), t).unwrap();
        let resumed = n.tick(t).unwrap();
        assert_eq!(resumed.source, HandEyeTargets::SOURCE_NAVIGATION);
        let step =
            (resumed.targets.head.translation.vector - held.targets.head.translation.vector).norm();
        assert!(step < 0.02, "{step}");
        t += 1.0; // nothing arrives for a second
        assert_eq!(n.tick(t).unwrap().source, HandEyeTargets::SOURCE_HOLD);
        assert!(matches!(n.mode(), Mode::Holding(why) if why.contains("stale")));
        assert_eq!(n.counters().holds, 2);
    }

    #[test]
    fn bad_messages_are_rejected_with_a_reason() {
        let mut n = started(NavigatorConfig::default());
        let mut nan = head_pose(&head_at(0.0, 0.0, 0.0), 1.0);
        nan.pose.position.x = f64::NAN;
        assert_eq!(
            n.on_head_pose(&nan, 1.0).unwrap_err().reason,
            DropReason::NonFinite
        );
        let mut half = head_pose(&head_at(0.0, 0.0, 0.0), 1.0);
        half.pose.orientation.w = 0.5;
        assert_eq!(
            n.on_head_pose(&half, 1.0).unwrap_err().reason,
            DropReason::NonUnitQuaternion
        );
        let mut map = head_pose(&head_at(0.0, 0.0, 0.0), 1.0);
        map.header.frame_id = "map".into();
        assert_eq!(
            n.on_head_pose(&map, 1.0).unwrap_err().reason,
            DropReason::BadFrame
        );
        assert_eq!(
            n.on_track(&track(700.0, 10.0, true, 1.0), 1.0)
                .unwrap_err()
                .reason,
            DropReason::OutsideImage
        );
        assert_eq!(
            n.on_track(&track(f64::NAN, 10.0, true, 1.0), 1.0)
                .unwrap_err()
                .reason,
            DropReason::NonFinite
        );
        // An invisible track may lie anywhere (the tracker's last guess).
        assert!(n.on_track(&track(700.0, 10.0, false, 1.0), 1.0).is_ok());
        let image = Image {
            width: 640,
            height: 480,
            encoding: "rgb8".into(),
            step: 640 * 3,
            data: vec![0; 100],
            ..Default::default()
        };
        assert_eq!(
            n.on_image(&image, 1.0).unwrap_err().reason,
            DropReason::WrongLength
        );
        let depth = Image {
            width: 4,
            height: 4,
            encoding: "bgr8".into(),
            step: 12,
            data: vec![0; 48],
            ..Default::default()
        };
        assert_eq!(
            n.on_depth(&depth, 1.0).unwrap_err().reason,
            DropReason::Malformed
        );
        let mut k = info(640, 480, 0.0);
        k.k[0] = f64::INFINITY;
        assert!(n.on_nav_camera_info(&k).is_err());
    }

    #[test]
    fn the_reach_depth_gives_the_goal_distance_and_the_robot_stops_before_the_goal() {
        let mut n = started(NavigatorConfig::default());
        let f = frames();
        let head = head_at(0.0, 0.0, 0.0);
        // A goal on the floor 1.0 m ahead of the eye, seen by both cameras.
        let eye = head * f.nav_camera_in_head;
        let goal = nalgebra::Point3::new(eye.translation.x + 2.0, 0.0, 0.0);
        let optical = head * f.nav_optical_in_head;
        let cam = PinholeCamera::from_k(&info(640, 480, FX).k, 640, 480).unwrap();
        let (u, v) = cam.project(&(optical.inverse() * goal)).unwrap();
        // Reach depth: the floor plane z = 0 rendered exactly (depth along the optical axis).
        let (w, h) = (80u32, 60u32);
        let reach_info = info(w, h, 40.0);
        let rcam = PinholeCamera::from_k(&reach_info.k, w, h).unwrap();
        let reach = head * f.reach_optical_in_head;
        let mut data = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let d = reach.rotation * rcam.ray(f64::from(x), f64::from(y)).into_inner();
                let z_opt = rcam.ray(f64::from(x), f64::from(y)).z;
                let s = if d.z < -1e-6 {
                    -reach.translation.z / d.z
                } else {
                    0.0
                };
                data.extend_from_slice(&((s * z_opt) as f32).to_le_bytes());
            }
        }
        let depth = Image {
            width: w,
            height: h,
            encoding: "32FC1".into(),
            step: w * 4,
            data,
            ..Default::default()
        };
        n.on_reach_camera_info(&reach_info).unwrap();
        let t = 1.0;
        n.on_head_pose(&head_pose(&head, t), t).unwrap();
        n.on_depth(&depth, t).unwrap();
        n.on_track(&track(u, v, true, t), t).unwrap();
        n.tick(t).unwrap();
        let plan = n.plan().unwrap();
        assert_eq!(plan.distance_source, Some(DistanceSource::Depth));
        let d = plan.distance_m.unwrap();
        assert!((d - 2.0).abs() < 0.05, "goal distance {d}");
        assert_eq!(plan.status, Some(PlanStatus::Moving));
        let last = plan.eye_poses[9].translation.vector;
        assert!(
            last.x - eye.translation.x <= 2.0 - 0.45 + 0.03,
            "stops before the goal"
        );
        assert!(last.x - eye.translation.x > 1.0, "walks most of the way");
        // The route (navigation/route) runs from the eye to floor the reach camera saw within the
        // stopping distance, before the goal, at eye height, each pose facing along its leg.
        let route = &plan.route;
        assert!(
            route.len() >= 2,
            "a known distance walks a route: {route:?}"
        );
        let (first, end) = (route[0], route[route.len() - 1]);
        assert!((first.coords - eye.translation.vector).norm() < 1e-9);
        let end_to_goal = nalgebra::Vector2::new(goal.x - end.x, goal.y - end.y);
        assert!(
            end_to_goal.norm() <= 0.45 + 0.03 && end_to_goal.x > 0.2,
            "{end}"
        );
        assert!(route.iter().all(|p| (p.z - eye.translation.z).abs() < 1e-9));
        let message = route_message(plan, "world");
        assert_eq!(message.poses.len(), route.len());
        assert_eq!(message.header.frame_id, "world");
        for pose in &message.poses {
            let facing = pose.pose.to_isometry().unwrap().rotation * nalgebra::Vector3::x();
            assert!(facing.x > 0.5, "walks towards the goal: {facing}");
        }
        assert_eq!(n.obstacle_cells(), 0, "the floor is no obstacle");
        let measured = plan.goal_point.expect("a measured goal point");
        assert!((measured - goal).norm() < 0.05, "goal point {measured}");

        // The goal leaves the head camera's view (it is below it when close): the walk goes on
        // to the goal's remembered 3D point, and holds once the memory is older than goal_memory_s.
        let memory_s = n.config().goal_memory_s;
        let t_lost = t + 0.5;
        n.on_head_pose(&head_pose(&head, t_lost), t_lost).unwrap();
        n.on_track(&track(u, v, false, t_lost), t_lost).unwrap();
        let out = n.tick(t_lost).unwrap();
        assert_eq!(out.source, HandEyeTargets::SOURCE_NAVIGATION);
        assert!(n.on_remembered_goal(t_lost));
        let plan = n.plan().unwrap();
        assert_eq!(plan.distance_source, Some(DistanceSource::Remembered));
        assert!((plan.distance_m.unwrap() - 2.0).abs() < 0.05);
        assert_eq!(
            plan.goal_point, None,
            "a remembered point is not a new measurement"
        );
        let t_old = t + memory_s + 0.1;
        n.on_head_pose(&head_pose(&head, t_old), t_old).unwrap();
        n.on_track(&track(u, v, false, t_old), t_old).unwrap();
        assert_eq!(n.tick(t_old).unwrap().source, HandEyeTargets::SOURCE_HOLD);
        assert!(matches!(n.mode(), Mode::Holding(_)));

        // The goal seen again, then its pixel's ray misses it and meets the floor 1 m behind (a
        // small goal at the image's edge): not believed, the walk goes on to the goal believed so
        // far, until measurements there have agreed for goal_jump_confirm_s.
        let behind = nalgebra::Point3::new(goal.x + 1.0, 0.0, 0.0);
        let (bu, bv) = cam.project(&(optical.inverse() * behind)).unwrap();
        let confirm_s = n.config().goal_jump_confirm_s;
        let see = |n: &mut Navigator, (u, v): (f64, f64), t: f64| {
            n.on_head_pose(&head_pose(&head, t), t).unwrap();
            n.on_depth(&depth, t).unwrap();
            n.on_track(&track(u, v, true, t), t).unwrap();
            n.tick(t).unwrap();
            let plan = n.plan().unwrap();
            (
                plan.distance_source,
                plan.distance_m.unwrap(),
                plan.goal_point,
            )
        };
        let t_seen = t_old + 0.5;
        let (source, d, _) = see(&mut n, (u, v), t_seen);
        assert_eq!(source, Some(DistanceSource::Depth));
        assert!((d - 2.0).abs() < 0.05, "{d}");
        let (source, d, point) = see(&mut n, (bu, bv), t_seen + 0.3);
        assert_eq!(source, Some(DistanceSource::Remembered));
        assert!((d - 2.0).abs() < 0.05, "the jump is not believed: {d}");
        assert_eq!(point, None, "nor published as a measurement");
        assert_eq!(n.counters().goal_jumps_refused, 1);
        let (source, d, point) = see(&mut n, (bu, bv), t_seen + 0.3 + confirm_s + 0.1);
        assert_eq!(source, Some(DistanceSource::Depth));
        assert!((d - 3.0).abs() < 0.05, "held for goal_jump_confirm_s: {d}");
        assert!(point.is_some());
    }

    #[test]
    fn onnx_plans_are_the_prediction_moved_to_the_camera_pose_within_the_limits() {
        let config = NavigatorConfig {
            backend: BackendKind::Onnx,
            ..NavigatorConfig::default()
        };
        let mut n = started(config);
        let head = head_at(2.0, -1.0, 1.0);
        let t = 5.0;
        n.on_head_pose(&head_pose(&head, t), t).unwrap();
        n.on_track(&track(320.0, 240.0, true, t), t).unwrap();
        assert!(n.onnx_request(t).is_none(), "no image yet");
        let image = Image {
            header: Header {
                stamp: Time::from_secs_f64(t),
                frame_id: String::new(),
            },
            width: 640,
            height: 480,
            encoding: "bgr8".into(),
            step: 640 * 3,
            data: (0..640 * 480).flat_map(|_| [1u8, 2, 3]).collect(),
            ..Default::default()
        };
        n.on_image(&image, t).unwrap();
        let request = n.onnx_request(t).unwrap();
        assert_eq!(&request.rgb[..3], &[3, 2, 1], "bgr8 becomes rgb8");
        assert!(n.onnx_request(t).is_none(), "one inference at a time");
        // 0.1 m forward and a 0.05 rad left turn per step; one step far too long (2 m).
        let step = Isometry3::from_parts(
            Translation3::new(0.1, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.05),
        );
        let mut relative = vec![step; 10];
        relative[3].translation.vector.x = 2.0;
        let prediction = Prediction {
            raw: vec![[0.0; 9]; 10],
            poses: crate::onnx_model::compose(&Isometry3::identity(), &relative),
            relative,
        };
        n.on_onnx_result(&request, Ok((prediction, 0.01)), t + 0.05)
            .unwrap();
        let plan = n.plan().unwrap();
        let camera = head * frames().nav_camera_in_head;
        let first = camera * step;
        assert!((plan.eye_poses[0].translation.vector - first.translation.vector).norm() < 1e-9);
        assert!(plan.eye_poses[0].rotation.angle_to(&first.rotation) < 1e-9);
        let long =
            (plan.eye_poses[3].translation.vector - plan.eye_poses[2].translation.vector).norm();
        assert!(
            (long - 0.3 * 0.5).abs() < 1e-9,
            "limited to max_speed_m_s * step_s: {long}"
        );
        assert_eq!(
            n.tick(t + 0.05).unwrap().source,
            HandEyeTargets::SOURCE_NAVIGATION
        );
        assert!(n.take_new_plan().is_some() && n.take_new_plan().is_none());
    }
}
