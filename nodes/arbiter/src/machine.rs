//! The delivery state machine: IDLE → NAVIGATING → TRANSITION → REACHING → SUCCEEDED / FAILED /
//! STOPPED, driven by messages and a periodic tick, with no DDS in it (the node wires it up).

use std::collections::VecDeque;

use msgs::builtin_interfaces::msg::Time;
use msgs::geometry_msgs::msg::{Point, PointStamped, PoseStamped};
use msgs::head_msgs::action::DeliverGoal;
use msgs::head_msgs::msg::{DeliveryStatus, HandEyeTargets, TrackedPoint};
use msgs::sensor_msgs::msg::{CameraInfo, Image};
use msgs::std_msgs::msg::Header;
use nalgebra::{Isometry3, Point3};
use node_runtime::drops::{check_finite, check_pose_stamped, DropReason, Invalid};
use vision_geometry::gate::JumpGate;

use crate::params::{Params, SuccessCheck};
use crate::robot::{camera_from_info, DepthImage};
use crate::targets::{
    isometry_to_pose, pose_to_isometry, Forwarded, Mux, MuxParams, Source, Targets,
};
use crate::transfer::{
    transfer, transfer_by_depth, GreyImage, Matcher, RayScene, TransferError, Transferred,
};
use vision_geometry::camera::PinholeCamera;

/// A navigation image and a track refer to the same image when their stamps agree this closely.
pub const STAMP_MATCH_S: f64 = 1e-3;
/// Reach color and depth images kept for pairing them by stamp: the two arrive one after the
/// other (each is serialised on its own), so the newest of each is often not one frame.
const REACH_HISTORY: usize = 3;
/// Head poses kept for matching images to the pose at their stamps (s).
const HEAD_HISTORY_S: f64 = 3.0;
/// An image whose stamp has no head pose this close is not used for a transfer (s): the head
/// pose arrives at 30 Hz or faster.
const HEAD_STAMP_TOLERANCE_S: f64 = 0.1;
/// Head motion over the whole history below which the robot counts as standing still (m, rad).
const STILL_M: f64 = 0.005;
const STILL_RAD: f64 = 0.005;
/// Feedback `distance_m` while the goal's distance is not known yet.
pub const DISTANCE_UNKNOWN_M: f32 = -1.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Idle,
    Navigating,
    Transition,
    Reaching,
    Succeeded,
    Failed,
    Stopped,
}

impl Phase {
    pub fn wire(self) -> u8 {
        match self {
            Phase::Idle => DeliveryStatus::PHASE_IDLE,
            Phase::Navigating => DeliveryStatus::PHASE_NAVIGATING,
            Phase::Transition => DeliveryStatus::PHASE_TRANSITION,
            Phase::Reaching => DeliveryStatus::PHASE_REACHING,
            Phase::Succeeded => DeliveryStatus::PHASE_SUCCEEDED,
            Phase::Failed => DeliveryStatus::PHASE_FAILED,
            Phase::Stopped => DeliveryStatus::PHASE_STOPPED,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Idle => "IDLE",
            Phase::Navigating => "NAVIGATING",
            Phase::Transition => "TRANSITION",
            Phase::Reaching => "REACHING",
            Phase::Succeeded => "SUCCEEDED",
            Phase::Failed => "FAILED",
            Phase::Stopped => "STOPPED",
        }
    }

    /// A delivery is under way.
    pub fn is_active(self) -> bool {
        matches!(
            self,
            Phase::Navigating | Phase::Transition | Phase::Reaching
        )
    }

    /// The source this phase forwards (None: hold).
    pub fn source(self) -> Option<Source> {
        match self {
            Phase::Navigating => Some(Source::Navigation),
            Phase::Reaching => Some(Source::Reaching),
            _ => None,
        }
    }
}

/// How an action goal ended (maps to GoalEndStatus).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndStatus {
    Succeeded,
    Aborted,
    Canceled,
}

/// The result of a goal.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    pub status: EndStatus,
    pub success: bool,
    pub reason: String,
    /// Last known hand-goal distance (m); -1 when never known.
    pub hand_error_m: f32,
}

/// Messages the node must send after a call.
#[derive(Debug, Clone, PartialEq)]
pub enum Effect {
    /// To point_tracker/query.
    Query(PointStamped),
    /// To reaching/goal.
    ReachingGoal(PointStamped),
    /// The active goal ended: send its action result.
    Finished(Outcome),
}

/// A transfer for the node to run off the control loop ([`crate::transfer::transfer`]), then
/// hand back with [`Arbiter::on_transfer_result`].
#[derive(Debug, Clone)]
pub struct TransferJob {
    pub id: u64,
    pub nav: GreyImage,
    pub goal_px: (f64, f64),
    pub reach: GreyImage,
    /// For the depth_ray backend: the reach depth, both cameras and nav-in-reach.
    pub depth: DepthImage,
    pub nav_camera: Option<PinholeCamera>,
    pub reach_camera: PinholeCamera,
    pub nav_in_reach: Isometry3<f64>,
}

impl TransferJob {
    /// Runs the transfer: with `matcher` by feature correspondence, without it along the ray.
    pub fn run(
        &self,
        matcher: Option<&mut dyn Matcher>,
        params: &Params,
    ) -> Result<Transferred, TransferError> {
        match matcher {
            Some(m) => transfer(m, &self.nav, self.goal_px, &self.reach, &params.transfer),
            None => {
                let nav_camera = self.nav_camera.as_ref().ok_or_else(|| {
                    TransferError::NoSurface("no nav_camera/camera_info yet".into())
                })?;
                let scene = RayScene {
                    nav_camera,
                    reach_camera: &self.reach_camera,
                    nav_in_reach: &self.nav_in_reach,
                    depth: &self.depth,
                    depth_range_m: (params.depth_min_m, params.depth_max_m),
                };
                transfer_by_depth(self.goal_px, &scene, &params.transfer)
            }
        }
    }
}

/// What the arbiter keeps of a job it handed out, to place the transferred pixel in 3D.
struct PendingTransfer {
    id: u64,
    reach_stamp: Time,
    reach_size: (u32, u32),
    depth: DepthImage,
    camera: PinholeCamera,
    camera_world: Isometry3<f64>,
    head_world: Isometry3<f64>,
}

struct ActiveGoal {
    start_s: f64,
    budget_s: f64,
    /// Tracks with this query id answer an earlier query.
    ignore_query_id: Option<u32>,
    last_visible_s: f64,
    /// The newest visible track point and the stamp of its image.
    track: Option<((f64, f64), Time)>,
    goal_world: Option<Point3<f64>>,
    distance_m: f32,
    reaching_goal_sent_s: Option<f64>,
    /// The transition started only because the robot stood still (`stalled_reach_distance_m`):
    /// when reaching refuses the goal from there, navigation goes on instead of failing.
    tentative_transition: bool,
    last_transfer_error: Option<String>,
    /// When the reach camera last saw the goal (a transfer, or the depth agreeing with the
    /// placed goal's predicted pixel).
    seen_by_reach_s: f64,
    /// `goal_world` came from a transfer into the reach image (not from navigation/goal).
    placed_by_transfer: bool,
    /// Refuses transfers that jump away from the place believed so far.
    placement_gate: JumpGate,
    /// When the tracker first answered this goal's query (navigation/goal points are this
    /// goal's from then on).
    tracker_answered_s: Option<f64>,
}

/// Counts for diagnostics.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counters {
    pub goals: u64,
    pub rejected: u64,
    pub succeeded: u64,
    pub failed: u64,
    pub stopped: u64,
    pub transfers: u64,
    pub transfers_ok: u64,
    pub transfer_time_s_total: f64,
    /// Transitions tried because the robot stood still that reaching refused.
    pub tentative_transitions_refused: u64,
    /// Transfers not believed: they placed the goal far from where transfers had placed it.
    pub placements_refused: u64,
}

/// Left and right hand positions in world.
type Hands = (Point3<f64>, Point3<f64>);

pub struct Arbiter {
    params: Params,
    camera_in_head: Isometry3<f64>,
    nav_in_reach: Isometry3<f64>,
    nav_camera: Option<PinholeCamera>,
    phase: Phase,
    detail: String,
    changed: bool,
    goal: Option<ActiveGoal>,
    mux: Mux,
    estop: bool,
    fallen: bool,
    head: Option<(Isometry3<f64>, f64)>,
    /// Recent head poses by their stamps (oldest first): the transfer needs both cameras' poses
    /// at their own images' times, which differ by the tracker's latency while walking.
    head_history: VecDeque<(f64, Isometry3<f64>)>,
    /// Where the head has stood (within `stalled_tolerance_m`) since when (stamp, s).
    still_since: Option<(f64, Isometry3<f64>)>,
    /// Left and right hand (FK) and when the joint state was received.
    hands: Option<(Hands, f64)>,
    nav_images: VecDeque<Image>,
    nav_size: Option<(u32, u32)>,
    /// Recent reach color and depth images with their arrival times (oldest first).
    reach_colors: VecDeque<(Image, f64)>,
    reach_depths: VecDeque<(Image, f64)>,
    camera: Option<PinholeCamera>,
    newest_query_id: Option<u32>,
    next_transfer_id: u64,
    pending: Option<PendingTransfer>,
    last_transfer_try_s: f64,
    last_projection_s: f64,
    /// The newest navigation/goal point and when it was received.
    navigation_goal: Option<(Point3<f64>, f64)>,
    /// The stamp of the current tick (for messages the phase rules send).
    tick_stamp: Time,
    counters: Counters,
    effects: Vec<Effect>,
}

/// A pixel (integer coordinates at pixel centres) moved into `[0, width - 1] x [0, height - 1]`: a
/// point up to half a pixel outside those centres is still on the image's border pixel, and
/// reaching (like `node_runtime::drops::check_pixel`) takes only coordinates from 0 up (a
/// transfer at v = -0.03 was dropped as outside the image and the delivery failed).
/// A pixel further outside is left as it is (it is not in the image).
fn into_image((u, v): (f64, f64), (width, height): (u32, u32)) -> (f64, f64) {
    let onto_border = |x: f64, size: u32| {
        let last = f64::from(size.max(1) - 1);
        if (-0.5..0.0).contains(&x) {
            0.0
        } else if x > last && x < last + 0.5 {
            last
        } else {
            x
        }
    };
    (onto_border(u, width), onto_border(v, height))
}

fn stamp_s(t: &Time) -> f64 {
    f64::from(t.sec) + f64::from(t.nanosec) * 1e-9
}

fn other(detail: impl Into<String>) -> Invalid {
    Invalid {
        reason: DropReason::Other,
        detail: detail.into(),
    }
}

impl Arbiter {
    /// `camera_in_head`: the reach camera's optical frame in the head frame; `nav_in_reach`: the
    /// navigation camera's optical frame in the reach camera's (both from the URDF).
    pub fn new(
        params: Params,
        camera_in_head: Isometry3<f64>,
        nav_in_reach: Isometry3<f64>,
    ) -> Self {
        let mux = Mux::new(MuxParams {
            source_timeout_s: params.source_timeout_s,
            teleop_timeout_s: params.teleop_timeout_s,
            handover_s: params.handover_s,
            max_head_step_m: params.max_head_step_m,
        });
        Arbiter {
            params,
            camera_in_head,
            nav_in_reach,
            nav_camera: None,
            phase: Phase::Idle,
            detail: "waiting for a goal".into(),
            changed: true,
            goal: None,
            mux,
            estop: false,
            fallen: false,
            head: None,
            head_history: VecDeque::new(),
            still_since: None,
            hands: None,
            nav_images: VecDeque::new(),
            nav_size: None,
            reach_colors: VecDeque::new(),
            reach_depths: VecDeque::new(),
            camera: None,
            newest_query_id: None,
            next_transfer_id: 1,
            pending: None,
            last_transfer_try_s: f64::NEG_INFINITY,
            last_projection_s: f64::NEG_INFINITY,
            navigation_goal: None,
            tick_stamp: Time::default(),
            counters: Counters::default(),
            effects: Vec::new(),
        }
    }

    pub fn params(&self) -> &Params {
        &self.params
    }
    pub fn phase(&self) -> Phase {
        self.phase
    }
    pub fn detail(&self) -> &str {
        &self.detail
    }
    pub fn counters(&self) -> &Counters {
        &self.counters
    }
    pub fn mux(&self) -> &Mux {
        &self.mux
    }
    pub fn estop(&self) -> bool {
        self.estop
    }
    /// The goal point in world, once the reach camera has placed it.
    pub fn goal_world(&self) -> Option<Point3<f64>> {
        self.goal.as_ref().and_then(|g| g.goal_world)
    }
    pub fn distance_m(&self) -> f32 {
        self.goal
            .as_ref()
            .map_or(DISTANCE_UNKNOWN_M, |g| g.distance_m)
    }

    /// The effects of the calls since the last drain, in order.
    pub fn drain_effects(&mut self) -> Vec<Effect> {
        std::mem::take(&mut self.effects)
    }

    /// True once after every phase or detail change (publish arbiter/status and feedback now).
    pub fn take_changed(&mut self) -> bool {
        std::mem::replace(&mut self.changed, false)
    }

    pub fn status_message(&self, stamp: Time) -> DeliveryStatus {
        DeliveryStatus {
            header: Header {
                stamp,
                frame_id: self.params.world_frame.clone(),
            },
            phase: self.phase.wire(),
            detail: self.detail.clone(),
            distance_m: self.distance_m(),
        }
    }

    fn set_phase(&mut self, phase: Phase, detail: impl Into<String>) {
        let detail = detail.into();
        if phase != self.phase || detail != self.detail {
            if phase != self.phase {
                log::info!("{} -> {}: {detail}", self.phase.as_str(), phase.as_str());
            }
            self.phase = phase;
            self.detail = detail;
            self.changed = true;
        }
    }

    /// Ends the active goal in a terminal phase and emits its result.
    fn finish(
        &mut self,
        phase: Phase,
        status: EndStatus,
        reason: String,
        hand_error_m: Option<f64>,
    ) {
        let hand_error_m = hand_error_m.map_or(DISTANCE_UNKNOWN_M, |e| e as f32);
        match phase {
            Phase::Succeeded => self.counters.succeeded += 1,
            Phase::Failed => self.counters.failed += 1,
            _ => self.counters.stopped += 1,
        }
        self.pending = None;
        self.set_phase(phase, reason.clone());
        self.effects.push(Effect::Finished(Outcome {
            status,
            success: status == EndStatus::Succeeded,
            reason,
            hand_error_m,
        }));
    }

    /// A new goal. Err: rejected with this reason (nothing changes). Ok(Some): the goal it
    /// preempted, whose result the node must send before taking the new one.
    pub fn on_goal(&mut self, goal: &DeliverGoal, now_s: f64) -> Result<Option<Outcome>, String> {
        let (x, y) = (goal.pixel.point.x, goal.pixel.point.y);
        let refuse = |this: &mut Self, why: String| {
            this.counters.rejected += 1;
            Err(why)
        };
        if self.estop {
            return refuse(self, "estop is active".into());
        }
        if self.fallen {
            return refuse(
                self,
                "the robot has fallen (wbc/fallen): re-enable the controller first".into(),
            );
        }
        if !x.is_finite() || !y.is_finite() {
            return refuse(self, format!("goal pixel ({x}, {y}) is not finite"));
        }
        if let Some((w, h)) = self.nav_size {
            if !(x >= -0.5 && y >= -0.5 && x < f64::from(w) - 0.5 && y < f64::from(h) - 0.5) {
                return refuse(
                    self,
                    format!("goal pixel ({x:.1}, {y:.1}) is outside the {w}x{h} navigation image"),
                );
            }
        }
        let timeout_s = f64::from(goal.timeout_s);
        if !timeout_s.is_finite() || timeout_s < 0.0 {
            return refuse(
                self,
                format!("timeout_s {timeout_s} must be >= 0 (0: the default)"),
            );
        }
        let preempted = if self.phase.is_active() {
            let hand_error = self.hand_error();
            self.finish(
                Phase::Stopped,
                EndStatus::Aborted,
                "preempted by a new goal".into(),
                hand_error,
            );
            match self.effects.pop() {
                Some(Effect::Finished(o)) => Some(o),
                _ => None,
            }
        } else {
            None
        };
        self.counters.goals += 1;
        let budget_s = if timeout_s > 0.0 {
            timeout_s
        } else {
            self.params.default_timeout_s
        };
        self.goal = Some(ActiveGoal {
            start_s: now_s,
            budget_s,
            ignore_query_id: self.newest_query_id,
            last_visible_s: now_s,
            // The goal pixel itself, on the image it names, until the tracker answers.
            track: Some(((x, y), goal.pixel.header.stamp.clone())),
            goal_world: None,
            distance_m: DISTANCE_UNKNOWN_M,
            reaching_goal_sent_s: None,
            tentative_transition: false,
            last_transfer_error: None,
            seen_by_reach_s: f64::NEG_INFINITY,
            placed_by_transfer: false,
            placement_gate: JumpGate::new(
                self.params.placement_max_jump_m,
                self.params.placement_jump_confirm_s,
            ),
            tracker_answered_s: None,
        });
        self.pending = None;
        self.last_transfer_try_s = f64::NEG_INFINITY;
        self.last_projection_s = f64::NEG_INFINITY;
        self.effects.push(Effect::Query(PointStamped {
            header: goal.pixel.header.clone(),
            point: Point { x, y, z: 0.0 },
        }));
        self.set_phase(
            Phase::Navigating,
            format!("navigating to pixel ({x:.1}, {y:.1}) of the navigation image"),
        );
        Ok(preempted)
    }

    /// The client cancelled the active goal: STOPPED, holding the pose.
    pub fn on_cancel(&mut self) -> bool {
        if !self.phase.is_active() {
            return false;
        }
        let hand_error = self.hand_error();
        self.finish(
            Phase::Stopped,
            EndStatus::Canceled,
            "canceled by the client".into(),
            hand_error,
        );
        true
    }

    pub fn on_estop(&mut self, on: bool) {
        if on && !self.estop {
            log::warn!("estop: holding the targets");
        }
        self.estop = on;
        if on && self.phase.is_active() {
            let hand_error = self.hand_error();
            self.finish(
                Phase::Stopped,
                EndStatus::Aborted,
                "estop".into(),
                hand_error,
            );
        }
    }

    /// The whole-body controller's fall detector fired (`wbc/fallen` true): an active delivery ends FAILED
    /// "fell" (the controller already damps the motors). A robot that has fallen refuses new goals until
    /// the controller reports it standing again.
    pub fn on_fallen(&mut self, fallen: bool) {
        if fallen && !self.fallen {
            log::error!("the robot fell");
        }
        self.fallen = fallen;
        if fallen && self.phase.is_active() {
            let hand_error = self.hand_error();
            self.finish(Phase::Failed, EndStatus::Aborted, "fell".into(), hand_error);
        }
    }

    pub fn fallen(&self) -> bool {
        self.fallen
    }

    pub fn on_targets(
        &mut self,
        source: Source,
        msg: &HandEyeTargets,
        now_s: f64,
    ) -> Result<(), Invalid> {
        self.check_world_frame(&msg.header.frame_id)?;
        let targets = Targets::from_message(msg)?;
        self.mux.on_sample(source, targets, now_s);
        Ok(())
    }

    pub fn on_track(&mut self, msg: &TrackedPoint, now_s: f64) -> Result<(), Invalid> {
        if msg.visible {
            check_finite("track", &[msg.x, msg.y])?;
        }
        self.newest_query_id = Some(msg.query_id);
        if let Some(goal) = self.goal.as_mut() {
            if Some(msg.query_id) == goal.ignore_query_id {
                return Ok(());
            }
            if msg.visible {
                goal.tracker_answered_s.get_or_insert(now_s);
                goal.last_visible_s = now_s;
                goal.track = Some(((msg.x, msg.y), msg.header.stamp.clone()));
            }
        }
        Ok(())
    }

    pub fn on_head_pose(&mut self, msg: &PoseStamped, now_s: f64) -> Result<(), Invalid> {
        check_pose_stamped(msg)?;
        self.check_world_frame(&msg.header.frame_id)?;
        let pose = pose_to_isometry(&msg.pose);
        self.head = Some((pose, now_s));
        let stamp = if msg.header.stamp.is_zero() {
            now_s
        } else {
            stamp_s(&msg.header.stamp)
        };
        if self.head_history.back().is_some_and(|(t, _)| stamp < *t) {
            // Time went back (a simulator reset, a bag looped): the old poses are of another run.
            self.head_history.clear();
            self.still_since = None;
        }
        let moved = self.still_since.is_none_or(|(_, anchor)| {
            (pose.translation.vector - anchor.translation.vector).norm()
                > self.params.stalled_tolerance_m
        });
        if moved {
            self.still_since = Some((stamp, pose));
        }
        self.head_history.push_back((stamp, pose));
        while self
            .head_history
            .front()
            .is_some_and(|(t, _)| stamp - t > HEAD_HISTORY_S)
        {
            self.head_history.pop_front();
        }
        Ok(())
    }

    /// The head pose nearest `stamp` among the recent ones, when one is within
    /// `HEAD_STAMP_TOLERANCE_S`.
    /// An image older than the history is still usable when the robot has not moved over the
    /// whole history (a still camera re-publishing one image).
    fn head_pose_at(&self, stamp: f64) -> Option<Isometry3<f64>> {
        let (t, pose) = self
            .head_history
            .iter()
            .min_by(|a, b| (a.0 - stamp).abs().total_cmp(&(b.0 - stamp).abs()))?;
        if (t - stamp).abs() <= HEAD_STAMP_TOLERANCE_S {
            return Some(*pose);
        }
        let (oldest_t, oldest) = self.head_history.front()?;
        let still = self.head_history.iter().all(|(_, p)| {
            (p.translation.vector - oldest.translation.vector).norm() <= STILL_M
                && p.rotation.angle_to(&oldest.rotation) <= STILL_RAD
        });
        (stamp < *oldest_t && still).then_some(*oldest)
    }

    /// Whether the head has stood still (within `stalled_tolerance_m` of where it stopped) for
    /// `stalled_s` of head pose stamps while navigating: navigation stopped where it could, or
    /// holds. Standing before the goal came counts for nothing: a robot given a goal where it
    /// stands has not stalled.
    fn stalled(&self) -> bool {
        let Some(goal) = self.goal.as_ref() else {
            return false;
        };
        match (self.still_since, self.head_history.back()) {
            (Some((since, _)), Some((newest, _))) => {
                newest - since.max(goal.start_s) >= self.params.stalled_s
            }
            _ => false,
        }
    }

    /// Messages in world carry `world_frame` or an empty frame id.
    fn check_world_frame(&self, frame_id: &str) -> Result<(), Invalid> {
        if frame_id.is_empty() || frame_id == self.params.world_frame {
            return Ok(());
        }
        Err(Invalid {
            reason: DropReason::BadFrame,
            detail: format!("frame {frame_id} (expected {})", self.params.world_frame),
        })
    }

    /// navigation/goal: the goal's 3D point as navigation measured it (depth or triangulation).
    /// Places the goal while no transfer into the reach image has (a high shelf the reach camera
    /// never sees), when `use_navigation_goal` is set.
    pub fn on_navigation_goal(&mut self, msg: &PointStamped, now_s: f64) -> Result<(), Invalid> {
        check_finite("navigation goal", &[msg.point.x, msg.point.y, msg.point.z])?;
        self.check_world_frame(&msg.header.frame_id)?;
        let answered = self
            .goal
            .as_ref()
            .and_then(|g| g.tracker_answered_s)
            .is_some_and(|t| now_s > t);
        if answered {
            let p = &msg.point;
            self.navigation_goal = Some((Point3::new(p.x, p.y, p.z), now_s));
        }
        Ok(())
    }

    /// The newest head pose, when fresh.
    pub fn head_pose(&self, now_s: f64) -> Option<Isometry3<f64>> {
        self.head
            .filter(|(_, t)| now_s - t <= self.params.state_timeout_s)
            .map(|(p, _)| p)
    }

    /// Hand positions by forward kinematics (the node computes them from joint_states).
    pub fn on_hands(&mut self, left: Point3<f64>, right: Point3<f64>, now_s: f64) {
        self.hands = Some(((left, right), now_s));
    }

    pub fn on_nav_image(&mut self, msg: Image) -> Result<(), Invalid> {
        if msg.width == 0 || msg.height == 0 {
            return Err(Invalid {
                reason: DropReason::WrongLength,
                detail: "empty image".into(),
            });
        }
        self.nav_size = Some((msg.width, msg.height));
        push_bounded(&mut self.nav_images, msg, self.params.nav_history);
        Ok(())
    }

    pub fn on_reach_color(&mut self, msg: Image, now_s: f64) -> Result<(), Invalid> {
        if msg.width == 0 || msg.height == 0 {
            return Err(Invalid {
                reason: DropReason::WrongLength,
                detail: "empty image".into(),
            });
        }
        push_bounded(&mut self.reach_colors, (msg, now_s), REACH_HISTORY);
        Ok(())
    }

    pub fn on_reach_depth(&mut self, msg: Image, now_s: f64) -> Result<(), Invalid> {
        if !matches!(msg.encoding.as_str(), "32FC1" | "16UC1" | "mono16") {
            return Err(Invalid {
                reason: DropReason::Malformed,
                detail: format!("depth encoding {}", msg.encoding),
            });
        }
        push_bounded(&mut self.reach_depths, (msg, now_s), REACH_HISTORY);
        Ok(())
    }

    pub fn on_camera_info(&mut self, msg: &CameraInfo) -> Result<(), Invalid> {
        self.camera = Some(camera_from_info(msg)?);
        Ok(())
    }

    /// nav_camera/camera_info (used by the depth_ray transfer).
    pub fn on_nav_camera_info(&mut self, msg: &CameraInfo) -> Result<(), Invalid> {
        self.nav_camera = Some(camera_from_info(msg)?);
        Ok(())
    }

    /// The next transfer to run, when one is due: navigating, none pending, the period since
    /// the last try elapsed, and a track, its navigation image, a fresh reach color + depth
    /// pair, camera_info and the head pose are all there.
    pub fn transfer_job(&mut self, now_s: f64) -> Option<TransferJob> {
        if self.phase != Phase::Navigating || self.pending.is_some() {
            return None;
        }
        if now_s - self.last_transfer_try_s < self.params.transfer_period_s {
            return None;
        }
        let goal = self.goal.as_ref()?;
        let ((gx, gy), stamp) = goal.track.clone()?;
        let nav = self
            .nav_images
            .iter()
            .rev()
            .find(|m| (stamp_s(&m.header.stamp) - stamp_s(&stamp)).abs() <= STAMP_MATCH_S)?;
        let (color, depth) = reach_frame(
            &self.reach_colors,
            &self.reach_depths,
            self.params.reach_sync_tolerance_s,
            |t| now_s - t <= self.params.state_timeout_s,
        )?;
        let camera = self.camera?;
        self.head_pose(now_s)?;
        // Both cameras where they were when their images were taken: the track's image is
        // older than the reach image by the tracker's latency, and the robot walks meanwhile.
        let head_world = self.head_pose_at(stamp_s(&color.header.stamp))?;
        let head_at_nav = self.head_pose_at(stamp_s(&stamp))?;
        let reach_world = head_world * self.camera_in_head;
        let nav_in_reach =
            reach_world.inverse() * head_at_nav * self.camera_in_head * self.nav_in_reach;
        self.last_transfer_try_s = now_s;
        let result = (|| -> Result<TransferJob, Invalid> {
            let nav = GreyImage::from_image(nav)?;
            let reach = GreyImage::from_image(color)?;
            let depth = DepthImage::from_image(depth)?;
            if (camera.width, camera.height) != (reach.width, reach.height) {
                return Err(other(format!(
                    "camera_info {}x{} does not match the color image {}x{}",
                    camera.width, camera.height, reach.width, reach.height
                )));
            }
            let id = self.next_transfer_id;
            self.next_transfer_id += 1;
            self.pending = Some(PendingTransfer {
                id,
                reach_stamp: color.header.stamp.clone(),
                reach_size: (reach.width, reach.height),
                depth: depth.clone(),
                camera,
                camera_world: reach_world,
                head_world,
            });
            Ok(TransferJob {
                id,
                nav,
                goal_px: (gx, gy),
                reach,
                depth,
                nav_camera: self.nav_camera,
                reach_camera: camera,
                nav_in_reach,
            })
        })();
        match result {
            Ok(job) => Some(job),
            Err(why) => {
                if let Some(goal) = self.goal.as_mut() {
                    goal.last_transfer_error = Some(why.to_string());
                }
                None
            }
        }
    }

    /// The outcome of a [`TransferJob`]: a pixel with valid depth within `reach_distance_m` of
    /// the head starts the transition (reaching/goal is sent).
    pub fn on_transfer_result(
        &mut self,
        id: u64,
        result: Result<Transferred, TransferError>,
        took_s: f64,
        now_s: f64,
    ) {
        let Some(pending) = self.pending.take_if(|p| p.id == id) else {
            return;
        };
        self.counters.transfers += 1;
        self.counters.transfer_time_s_total += took_s;
        if self.phase != Phase::Navigating {
            return;
        }
        let p = &self.params;
        let outcome = result.map_err(|e| e.to_string()).and_then(|mut t| {
            t.pixel = into_image(t.pixel, pending.reach_size);
            let (u, v) = t.pixel;
            let z = pending
                .depth
                .median_at(
                    u,
                    v,
                    pending.reach_size,
                    p.depth_window_px,
                    (p.depth_min_m, p.depth_max_m),
                )
                .ok_or_else(|| format!("no valid depth at ({u:.1}, {v:.1})"))?;
            let world = pending.camera_world * pending.camera.deproject(u, v, z);
            let head = pending.head_world.translation.vector;
            let horizontal = ((world.x - head.x).powi(2) + (world.y - head.y).powi(2)).sqrt();
            Ok((t, world, horizontal))
        });
        let stalled = self.stalled();
        let Some(goal) = self.goal.as_mut() else {
            return;
        };
        match outcome {
            Err(why) => {
                let detail = format!("navigating; goal not placed in the reach image: {why}");
                goal.last_transfer_error = Some(why);
                self.set_phase(Phase::Navigating, detail);
            }
            Ok((_, world, _)) if !goal.placement_gate.check(world, now_s) => {
                self.counters.placements_refused += 1;
                let believed = goal.placement_gate.accepted().unwrap_or(world);
                let detail = format!(
                    "navigating; a transfer placed the goal {:.2} m from where it was placed before: not believed yet",
                    (world - believed).norm()
                );
                self.set_phase(Phase::Navigating, detail);
            }
            Ok((t, world, horizontal)) => {
                self.counters.transfers_ok += 1;
                goal.goal_world = Some(world);
                goal.placed_by_transfer = true;
                goal.seen_by_reach_s = now_s;
                goal.distance_m = horizontal as f32;
                goal.last_transfer_error = None;
                let reach_distance_m = self.params.reach_distance_for(&world, stalled);
                if horizontal > reach_distance_m {
                    let detail = format!(
                        "navigating; goal seen by the reach camera {horizontal:.2} m away (reach within {reach_distance_m:.2} m)"
                    );
                    self.set_phase(Phase::Navigating, detail);
                } else {
                    goal.reaching_goal_sent_s = Some(now_s);
                    goal.tentative_transition =
                        horizontal > self.params.reach_distance_for(&world, false);
                    self.effects.push(Effect::ReachingGoal(PointStamped {
                        header: Header {
                            stamp: pending.reach_stamp,
                            frame_id: self.params.camera_frame.clone(),
                        },
                        point: Point {
                            x: t.pixel.0,
                            y: t.pixel.1,
                            z: 0.0,
                        },
                    }));
                    self.set_phase(
                        Phase::Transition,
                        format!(
                            "goal at ({:.1}, {:.1}) in the reach image ({} matches, {} inliers), {horizontal:.2} m away: reaching/goal sent",
                            t.pixel.0, t.pixel.1, t.matches, t.inliers
                        ),
                    );
                }
            }
        }
    }

    /// With the goal's world point known: its distance from the head, and, every
    /// `transfer_period_s`, its predicted pixel in the newest reach image (head pose + URDF); when
    /// the depth there agrees with the prediction (in view, not occluded) and the goal is within
    /// `reach_distance_m`, the transition starts with that pixel.
    fn navigate_to_placed_goal(&mut self, now_s: f64) {
        let Some(head) = self.head_pose(now_s) else {
            return;
        };
        let Some(goal_world) = self.goal.as_ref().and_then(|g| g.goal_world) else {
            return;
        };
        let h = head.translation.vector;
        let horizontal = ((goal_world.x - h.x).powi(2) + (goal_world.y - h.y).powi(2)).sqrt();
        let reach_distance_m = self.params.reach_distance_for(&goal_world, self.stalled());
        if let Some(goal) = self.goal.as_mut() {
            goal.distance_m = horizontal as f32;
        }
        if now_s - self.last_projection_s < self.params.transfer_period_s {
            return;
        }
        self.last_projection_s = now_s;
        let frame = reach_frame(
            &self.reach_colors,
            &self.reach_depths,
            self.params.reach_sync_tolerance_s,
            |t| now_s - t <= self.params.state_timeout_s,
        );
        let (Some(camera), Some((color, depth))) = (self.camera, frame) else {
            return;
        };
        let p = (head * self.camera_in_head).inverse() * goal_world;
        let seen = camera
            .project(&p)
            .filter(|&(u, v)| camera.contains(u, v))
            .and_then(|(u, v)| {
                let d = DepthImage::from_image(depth).ok()?;
                let z = d.median_at(
                    u,
                    v,
                    (camera.width, camera.height),
                    self.params.depth_window_px,
                    (self.params.depth_min_m, self.params.depth_max_m),
                )?;
                ((z - p.z).abs() <= self.params.transfer.ray_surface_tolerance_m).then_some((u, v))
            })
            .map(|uv| into_image(uv, (camera.width, camera.height)));
        let Some((u, v)) = seen else {
            if horizontal <= reach_distance_m && self.params.world_goal_when_unseen {
                // Within reach but out of the reach view now (a table edge hides it, or it is
                // below the view): reaching takes the placed point itself, in world.
                let tentative = horizontal > self.params.reach_distance_for(&goal_world, false);
                if let Some(goal) = self.goal.as_mut() {
                    goal.reaching_goal_sent_s = Some(now_s);
                    goal.tentative_transition = tentative;
                }
                self.effects.push(Effect::ReachingGoal(PointStamped {
                    header: Header {
                        stamp: self.tick_stamp.clone(),
                        frame_id: self.params.world_frame.clone(),
                    },
                    point: Point {
                        x: goal_world.x,
                        y: goal_world.y,
                        z: goal_world.z,
                    },
                }));
                self.set_phase(
                    Phase::Transition,
                    format!(
                        "goal placed at ({:.3}, {:.3}, {:.3}) m in world, {horizontal:.2} m away, out of the reach view: reaching/goal sent in {}",
                        goal_world.x, goal_world.y, goal_world.z, self.params.world_frame
                    ),
                );
                return;
            }
            self.set_phase(Phase::Navigating, format!("navigating; goal placed {horizontal:.2} m away, not in the reach camera's view"));
            return;
        };
        if let Some(goal) = self.goal.as_mut() {
            goal.seen_by_reach_s = now_s;
        }
        if horizontal > reach_distance_m {
            return;
        }
        let stamp = color.header.stamp.clone();
        let tentative = horizontal > self.params.reach_distance_for(&goal_world, false);
        if let Some(goal) = self.goal.as_mut() {
            goal.reaching_goal_sent_s = Some(now_s);
            goal.tentative_transition = tentative;
        }
        self.effects.push(Effect::ReachingGoal(PointStamped {
            header: Header {
                stamp,
                frame_id: self.params.camera_frame.clone(),
            },
            point: Point { x: u, y: v, z: 0.0 },
        }));
        self.set_phase(
            Phase::Transition,
            format!("goal at ({u:.1}, {v:.1}) in the reach image (placed in 3D), {horizontal:.2} m away: reaching/goal sent"),
        );
    }

    /// Distance from the hand closest to the goal, by `success_check`.
    fn hand_error(&self) -> Option<f64> {
        let goal = self.goal.as_ref()?.goal_world?;
        let hands = match self.params.success_check {
            SuccessCheck::Measured => self.hands.map(|(h, _)| h)?,
            SuccessCheck::Commanded => {
                let last = self.mux.last()?;
                if last.forwarded != Forwarded::Source(Source::Reaching) {
                    return None;
                }
                let p = |t: &Isometry3<f64>| Point3::from(t.translation.vector);
                (p(&last.targets.left_hand), p(&last.targets.right_hand))
            }
        };
        Some((hands.0 - goal).norm().min((hands.1 - goal).norm()))
    }

    /// One control period: phase rules, then the mux. Returns the wbc/targets message to send.
    pub fn tick(&mut self, now_s: f64, stamp: Time) -> Option<HandEyeTargets> {
        self.tick_stamp = stamp.clone();
        self.step_phase(now_s);
        // The phase is settled before the output: every message carries its phase's source.
        let output = self.mux.tick(self.phase.source(), !self.estop, now_s)?;
        Some(HandEyeTargets {
            header: Header {
                stamp,
                frame_id: self.params.world_frame.clone(),
            },
            head: isometry_to_pose(&output.targets.head),
            left_hand: isometry_to_pose(&output.targets.left_hand),
            right_hand: isometry_to_pose(&output.targets.right_hand),
            source: output.forwarded.wire(),
        })
    }

    fn step_phase(&mut self, now_s: f64) {
        if !self.phase.is_active() {
            return;
        }
        if self.phase == Phase::Navigating && self.params.use_navigation_goal {
            let fresh = self
                .navigation_goal
                .filter(|(_, t)| now_s - t <= self.params.navigation_goal_timeout_s);
            if let (Some(goal), Some((point, _))) = (self.goal.as_mut(), fresh) {
                if !goal.placed_by_transfer {
                    goal.goal_world = Some(point);
                }
            }
        }
        let Some(goal) = self.goal.as_ref() else {
            return;
        };
        let elapsed_s = now_s - goal.start_s;
        if elapsed_s > goal.budget_s {
            let mut reason = format!(
                "time budget of {:.1} s exceeded while {}",
                goal.budget_s,
                self.phase.as_str().to_lowercase()
            );
            if let Some(e) = &goal.last_transfer_error {
                reason.push_str(&format!(" (last transfer: {e})"));
            }
            let hand_error = self.hand_error();
            self.finish(Phase::Failed, EndStatus::Aborted, reason, hand_error);
            return;
        }
        match self.phase {
            Phase::Navigating => {
                let placed = goal.goal_world.is_some();
                let lost_s = now_s - goal.last_visible_s;
                // A goal placed in 3D and seen by the reach camera lately survives the navigation
                // view losing it (a low goal near the robot leaves that view).
                let kept = placed
                    && (now_s - goal.seen_by_reach_s <= self.params.lost_timeout_s
                        || lost_s <= self.params.placed_goal_memory_s);
                if placed {
                    self.navigate_to_placed_goal(now_s);
                    if self.phase != Phase::Navigating {
                        return;
                    }
                }
                if lost_s > self.params.lost_timeout_s && !kept {
                    let reason = format!("track lost for {lost_s:.1} s");
                    self.finish(Phase::Stopped, EndStatus::Aborted, reason, None);
                }
            }
            Phase::Transition => {
                let sent_s = goal.reaching_goal_sent_s.unwrap_or(goal.start_s);
                let answered = self
                    .mux
                    .received_s(Source::Reaching)
                    .is_some_and(|t| t >= sent_s)
                    && self.mux.fresh(Source::Reaching, now_s).is_some();
                if answered {
                    self.set_phase(Phase::Reaching, "reaching: handing over from navigation");
                } else if now_s - sent_s > self.params.transition_timeout_s {
                    if goal.tentative_transition {
                        // Reaching refused the goal from where navigation stopped: walking on
                        // (or standing) is no worse than before the try. Another try needs
                        // another stalled_s of standing still.
                        let detail = format!(
                            "navigating; reaching gave no targets from {:.2} m (where the robot stopped)",
                            goal.distance_m
                        );
                        if let Some(goal) = self.goal.as_mut() {
                            goal.tentative_transition = false;
                            // The try does not count as time the goal went unseen: the track
                            // and the reach camera are not followed during the transition.
                            let tried_s = now_s - sent_s;
                            goal.last_visible_s = (goal.last_visible_s + tried_s).min(now_s);
                            goal.seen_by_reach_s = (goal.seen_by_reach_s + tried_s).min(now_s);
                        }
                        self.still_since = None;
                        self.counters.tentative_transitions_refused += 1;
                        self.set_phase(Phase::Navigating, detail);
                    } else {
                        let reason = format!(
                            "reaching gave no targets within {:.1} s of reaching/goal",
                            self.params.transition_timeout_s
                        );
                        self.finish(Phase::Failed, EndStatus::Aborted, reason, None);
                    }
                }
            }
            Phase::Reaching => {
                // On the targets forwarded last (commanded) or the newest measurement.
                if self.check_success(now_s) {
                    return;
                }
                let stale_s = self
                    .mux
                    .received_s(Source::Reaching)
                    .map_or(f64::INFINITY, |t| now_s - t);
                if stale_s > self.params.transition_timeout_s {
                    let reason = format!("reaching targets stale for {stale_s:.1} s");
                    let hand_error = self.hand_error();
                    self.finish(Phase::Failed, EndStatus::Aborted, reason, hand_error);
                }
            }
            _ => {}
        }
    }

    /// True when the goal succeeded now.
    fn check_success(&mut self, now_s: f64) -> bool {
        if self.params.success_check == SuccessCheck::Measured
            && self
                .hands
                .is_none_or(|(_, t)| now_s - t > self.params.state_timeout_s)
        {
            return false;
        }
        let Some(error) = self.hand_error() else {
            return false;
        };
        if let Some(goal) = self.goal.as_mut() {
            goal.distance_m = error as f32;
        }
        if error <= self.params.success_radius_m {
            let reason = format!("hand within {:.3} m of the goal", error);
            self.finish(Phase::Succeeded, EndStatus::Succeeded, reason, Some(error));
            return true;
        }
        false
    }
}

/// The newest reach color image whose depth image has arrived (stamps within `tolerance_s`),
/// both arrived within `fresh`: one frame of the RGB-D camera.
fn reach_frame<'a>(
    colors: &'a VecDeque<(Image, f64)>,
    depths: &'a VecDeque<(Image, f64)>,
    tolerance_s: f64,
    fresh: impl Fn(f64) -> bool,
) -> Option<(&'a Image, &'a Image)> {
    colors
        .iter()
        .rev()
        .filter(|(_, t)| fresh(*t))
        .find_map(|(color, _)| {
            let stamp = stamp_s(&color.header.stamp);
            depths
                .iter()
                .rev()
                .filter(|(_, t)| fresh(*t))
                .find(|(d, _)| (stamp_s(&d.header.stamp) - stamp).abs() <= tolerance_s + 1e-9)
                .map(|(depth, _)| (color, depth))
        })
}

/// Appends `item`, dropping the oldest beyond `max_len`.
fn push_bounded<T>(queue: &mut VecDeque<T>, item: T, max_len: usize) {
    queue.push_back(item);
    while queue.len() > max_len {
        queue.pop_front();
    }
}
