//! The node's parameters: defaults, declarations (type, range, description) and the rules
//! between parameters that the declarations cannot express.

use node_runtime::{Declarations, RosNode};

/// A parameter with a bad value: the node prints this one line and exits with code 2.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("parameter '{name}': {reason}")]
pub struct ParamError {
    pub name: String,
    pub reason: String,
}

fn param_err(name: &str, reason: impl Into<String>) -> ParamError {
    ParamError {
        name: name.into(),
        reason: reason.into(),
    }
}

/// Which correspondence backend transfers the goal pixel from the navigation image to the
/// reach color image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatcherKind {
    /// OpenCV ORB features, Hamming k-NN + ratio test.
    Orb,
    /// OpenCV SIFT features, L2 k-NN + ratio test.
    Sift,
    /// A LoFTR-style dense matcher exported to ONNX (contract in README.md).
    Onnx,
    /// No image features: the navigation pixel's ray (fixed camera-to-camera transform of the
    /// URDF) is searched for the surface the reach depth image sees.
    DepthRay,
}

impl MatcherKind {
    pub fn as_str(self) -> &'static str {
        match self {
            MatcherKind::Orb => "orb",
            MatcherKind::Sift => "sift",
            MatcherKind::Onnx => "onnx",
            MatcherKind::DepthRay => "depth_ray",
        }
    }
}

/// When REACHING counts as done.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SuccessCheck {
    /// The hand measured by forward kinematics (joint_states + localization/head_pose).
    Measured,
    /// The hand target forwarded to wbc/targets (the controller's command, not the robot).
    Commanded,
}

/// Settings of the goal pixel transfer (feature correspondence + RANSAC homography).
#[derive(Debug, Clone, PartialEq)]
pub struct TransferParams {
    pub matcher: MatcherKind,
    /// Half edge of the navigation-image neighbourhood around the goal whose features count.
    pub patch_radius_px: u32,
    /// Features detected per image (ORB/SIFT).
    pub max_features: u32,
    /// Lowe's ratio: best match distance below this fraction of the second best.
    pub ratio: f64,
    /// RANSAC reprojection threshold of the homography, reach-image pixels.
    pub ransac_reproj_px: f64,
    /// Fewer RANSAC inliers than this: the transfer is rejected.
    pub min_inliers: u32,
    /// ONNX backend: model file, runtime library (empty: ORT_DYLIB_PATH), input size for
    /// dynamic models, lowest match confidence used, intra-op threads.
    pub onnx_model_path: String,
    pub onnx_runtime_library: String,
    pub onnx_input_width: u32,
    pub onnx_input_height: u32,
    pub onnx_min_confidence: f64,
    pub onnx_threads: u32,
    /// depth_ray: step along the ray, and the largest gap between the ray and the depth surface
    /// that still counts as hitting it (a larger jump is an occlusion edge).
    pub ray_step_m: f64,
    pub ray_surface_tolerance_m: f64,
}

impl Default for TransferParams {
    fn default() -> Self {
        TransferParams {
            // The feature matchers transfer 2 and 0 of 54 simulator pairs, the ray 54 (README.md).
            matcher: MatcherKind::DepthRay,
            patch_radius_px: 96,
            max_features: 2000,
            ratio: 0.8,
            ransac_reproj_px: 4.0,
            min_inliers: 8,
            onnx_model_path: String::new(),
            onnx_runtime_library: String::new(),
            onnx_input_width: 640,
            onnx_input_height: 480,
            onnx_min_confidence: 0.5,
            onnx_threads: 1,
            ray_step_m: 0.005,
            ray_surface_tolerance_m: 0.03,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    pub rate_hz: f64,
    pub status_rate_hz: f64,
    pub world_frame: String,
    /// Empty: `urdf/g1_29dof.urdf` of this repository.
    pub urdf_path: String,
    /// URDF frame of the reach camera's color image (reaching/goal pixels are in it).
    pub camera_frame: String,
    /// URDF frame localization/head_pose gives the pose of.
    pub head_frame: String,
    /// URDF frame of the navigation camera's image (depth_ray transfer).
    pub nav_camera_frame: String,
    pub source_timeout_s: f64,
    pub teleop_timeout_s: f64,
    pub lost_timeout_s: f64,
    /// A goal placed in 3D survives losing the track for this long even when the reach camera
    /// does not see it (navigation walks on to the same remembered point, its `goal_memory_s`).
    pub placed_goal_memory_s: f64,
    pub default_timeout_s: f64,
    pub handover_s: f64,
    pub max_head_step_m: f64,
    pub reach_distance_m: f64,
    /// Goals at least this high (world z, the floor at 0) are reached with the arm raised: the
    /// transition waits until they are within `high_goal_reach_distance_m` (navigation's
    /// `high_goal_stop_distance_m` walks it there).
    pub high_goal_min_z_m: f64,
    pub high_goal_reach_distance_m: f64,
    /// When the robot has stood still for `stalled_s` while navigating (navigation stopped at
    /// the nearest place it could stand, short of its stopping distance: a chair before the
    /// table, or the face of an island 0.4 m short of the goal: 0.79 m away), a goal below
    /// `high_goal_min_z_m` is reached from as far as this (m); reaching still refuses one its
    /// IK cannot reach. At most `reach_distance_m`: off.
    pub stalled_reach_distance_m: f64,
    /// Long enough for the reach camera's placement of the goal to settle: the first placements
    /// of a small low goal can be 0.2 m off (the depth ray past a stool's ball onto the floor).
    pub stalled_s: f64,
    /// The head staying within this of where it stopped counts as standing still (m).
    pub stalled_tolerance_m: f64,
    /// A transfer that places the goal farther than this from where transfers placed it before
    /// is not believed until placements there have agreed for `placement_jump_confirm_s` (m; 0
    /// believes every one): the ray through a small goal can miss it and meet the floor behind.
    pub placement_max_jump_m: f64,
    pub placement_jump_confirm_s: f64,
    /// A goal placed in 3D that is within reach but not in the reach view now is sent to
    /// reaching as a world point.
    pub world_goal_when_unseen: bool,
    /// Place the goal at navigation/goal's point while no transfer has placed it.
    pub use_navigation_goal: bool,
    /// An older navigation/goal point does not place the goal (s).
    pub navigation_goal_timeout_s: f64,
    pub transfer_period_s: f64,
    pub transition_timeout_s: f64,
    pub success_radius_m: f64,
    pub success_check: SuccessCheck,
    pub depth_window_px: u32,
    pub depth_min_m: f64,
    pub depth_max_m: f64,
    pub state_timeout_s: f64,
    pub nav_history: usize,
    /// A reach color image and a depth image are one frame when their stamps differ by at most
    /// this (s); 0 asks for equal stamps (an aligned RGB-D camera stamps both alike).
    pub reach_sync_tolerance_s: f64,
    pub image_queue_depth: usize,
    pub transfer: TransferParams,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            rate_hz: 50.0,
            status_rate_hz: 5.0,
            world_frame: "world".into(),
            urdf_path: String::new(),
            camera_frame: "reach_camera_color_optical_frame".into(),
            head_frame: "head_link".into(),
            nav_camera_frame: "nav_camera_optical_frame".into(),
            source_timeout_s: 0.5,
            teleop_timeout_s: 0.5,
            lost_timeout_s: 2.0,
            placed_goal_memory_s: 10.0,
            default_timeout_s: 180.0,
            handover_s: 1.0,
            max_head_step_m: 0.02,
            reach_distance_m: 0.6,
            high_goal_min_z_m: 1.2,
            high_goal_reach_distance_m: 0.4,
            stalled_reach_distance_m: 0.85,
            stalled_s: 6.0,
            stalled_tolerance_m: 0.03,
            placement_max_jump_m: 0.4,
            placement_jump_confirm_s: 2.0,
            world_goal_when_unseen: true,
            use_navigation_goal: true,
            navigation_goal_timeout_s: 1.0,
            transfer_period_s: 0.5,
            transition_timeout_s: 5.0,
            success_radius_m: 0.10,
            success_check: SuccessCheck::Measured,
            depth_window_px: 5,
            depth_min_m: 0.1,
            depth_max_m: 4.0,
            state_timeout_s: 0.5,
            nav_history: 30,
            reach_sync_tolerance_s: 0.005,
            image_queue_depth: 2,
            transfer: TransferParams::default(),
        }
    }
}

impl Params {
    /// How close (horizontally, from the head) `goal` must be for the transition; `stalled`: the
    /// robot has stood still for `stalled_s` while navigating.
    pub fn reach_distance_for(&self, goal: &nalgebra::Point3<f64>, stalled: bool) -> f64 {
        if goal.z >= self.high_goal_min_z_m {
            self.high_goal_reach_distance_m
        } else if stalled {
            self.reach_distance_m.max(self.stalled_reach_distance_m)
        } else {
            self.reach_distance_m
        }
    }

    pub fn declare(d: &mut Declarations) {
        let p = Params::default();
        let t = &p.transfer;
        d.double("rate_hz", p.rate_hz)
            .range(1.0, 1000.0)
            .description("publish rate of wbc/targets");
        d.double("status_rate_hz", p.status_rate_hz)
            .range(0.1, 100.0)
            .description(
                "steady rate of arbiter/status and action feedback (also sent on every change)",
            );
        d.string("world_frame", &p.world_frame)
            .description("frame of localization/head_pose and of every target");
        d.string("urdf_path", &p.urdf_path)
            .description("robot description (empty: urdf/g1_29dof.urdf of this repository)");
        d.string("camera_frame", &p.camera_frame)
            .description("URDF frame of the reach camera's color image");
        d.string("head_frame", &p.head_frame)
            .description("URDF frame whose pose localization/head_pose gives");
        d.double("source_timeout_s", p.source_timeout_s)
            .range(0.001, 60.0)
            .description("navigation/reaching targets older than this are stale: never forwarded");
        d.double("teleop_timeout_s", p.teleop_timeout_s)
            .range(0.001, 60.0)
            .description("teleop/targets override every other source while newer than this");
        d.double("placed_goal_memory_s", p.placed_goal_memory_s)
            .range(0.0, 3600.0)
            .description("a goal placed in 3D survives a lost track this long, seen by the reach camera or not");
        d.double("lost_timeout_s", p.lost_timeout_s)
            .range(0.0, 600.0)
            .description("goal track invisible or stale this long while navigating: STOPPED");
        d.double("default_timeout_s", p.default_timeout_s)
            .range(0.1, 86400.0)
            .description("time budget of a goal whose timeout_s is 0");
        d.double("handover_s", p.handover_s)
            .range(0.0, 60.0)
            .description("blend time from the last forwarded targets to a newly forwarded source");
        d.double("max_head_step_m", p.max_head_step_m)
            .range(1e-4, 10.0)
            .description("largest head target step between consecutive wbc/targets (guard)");
        d.double("reach_distance_m", p.reach_distance_m)
            .range(0.05, 5.0)
            .description("goal closer than this (horizontally, from the head) and seen by the reach camera: transition");
        d.double("high_goal_min_z_m", p.high_goal_min_z_m)
            .range(-10.0, 10.0)
            .description("goals at least this high (world z, floor at 0) transition within high_goal_reach_distance_m");
        d.double("high_goal_reach_distance_m", p.high_goal_reach_distance_m)
            .range(0.05, 5.0)
            .description("reach_distance_m for a high goal (the raised arm reaches less far)");
        d.double("stalled_reach_distance_m", p.stalled_reach_distance_m)
            .range(0.0, 5.0)
            .description("robot still for stalled_s while navigating: a goal below high_goal_min_z_m transitions within this (at most reach_distance_m: off)");
        d.double("stalled_s", p.stalled_s)
            .range(0.1, 1e6)
            .description(
            "how long the head must stand still while navigating for stalled_reach_distance_m (s)",
        );
        d.double("stalled_tolerance_m", p.stalled_tolerance_m)
            .range(0.0, 1.0)
            .description(
                "the head staying within this of where it stopped counts as standing still (m)",
            );
        d.double("placement_max_jump_m", p.placement_max_jump_m)
            .range(0.0, 100.0)
            .description(
                "a transfer placing the goal this far from its earlier place is refused (0: off)",
            );
        d.double("placement_jump_confirm_s", p.placement_jump_confirm_s)
            .range(0.0, 3600.0)
            .description("... until placements there have agreed this long (s)");
        d.bool("world_goal_when_unseen", p.world_goal_when_unseen).description(
            "a goal placed in 3D, within reach but out of the reach view now: reaching/goal as a world point",
        );
        d.bool("use_navigation_goal", p.use_navigation_goal)
            .description(
                "while no transfer placed the goal, place it at navigation/goal's 3D point",
            );
        d.double("navigation_goal_timeout_s", p.navigation_goal_timeout_s)
            .range(0.01, 60.0)
            .description("an older navigation/goal point does not place the goal");
        d.double("transfer_period_s", p.transfer_period_s)
            .range(0.01, 60.0)
            .description("period of transfer attempts while navigating");
        d.double("transition_timeout_s", p.transition_timeout_s)
            .range(0.1, 600.0)
            .description("reaching targets missing this long after reaching/goal (or stale while reaching): FAILED");
        d.double("success_radius_m", p.success_radius_m)
            .range(0.001, 2.0)
            .description("hand within this distance of the goal point: SUCCEEDED");
        d.string("success_check", "measured")
            .choices(&["measured", "commanded"])
            .description("hand by FK of joint_states + head pose, or the forwarded hand target");
        d.int("depth_window_px", i64::from(p.depth_window_px))
            .range(1.0, 51.0)
            .description("odd edge of the window whose median valid depth is the goal's depth");
        d.double("depth_min_m", p.depth_min_m)
            .range(0.0, 100.0)
            .description("depths below this are invalid");
        d.double("depth_max_m", p.depth_max_m)
            .range(0.0, 100.0)
            .description("depths above this are invalid");
        d.double("state_timeout_s", p.state_timeout_s)
            .range(0.001, 3600.0)
            .description("head pose, joint_states and reach images older than this are not used");
        d.int("nav_history", p.nav_history as i64)
            .range(1.0, 1000.0)
            .description("navigation images kept to find the one a track refers to");
        d.double("reach_sync_tolerance_s", p.reach_sync_tolerance_s)
            .range(0.0, 1.0)
            .description(
                "a reach color and a depth image whose stamps differ by at most this are one frame",
            );
        d.int("image_queue_depth", p.image_queue_depth as i64)
            .range(1.0, 100.0)
            .description("best-effort keep-last depth of the image subscriptions");
        d.string("transfer.matcher", t.matcher.as_str())
            .choices(&["orb", "sift", "onnx", "depth_ray"])
            .description("correspondence backend of the goal pixel transfer");
        d.int("transfer.patch_radius_px", i64::from(t.patch_radius_px))
            .range(8.0, 2000.0)
            .description("half edge of the navigation-image neighbourhood whose matches count");
        d.int("transfer.max_features", i64::from(t.max_features))
            .range(16.0, 100000.0)
            .description("features detected per image (orb, sift)");
        d.double("transfer.ratio", t.ratio)
            .range(0.1, 1.0)
            .description("Lowe ratio test threshold (orb, sift)");
        d.double("transfer.ransac_reproj_px", t.ransac_reproj_px)
            .range(0.1, 100.0)
            .description("RANSAC reprojection threshold of the homography");
        d.int("transfer.min_inliers", i64::from(t.min_inliers))
            .range(4.0, 10000.0)
            .description("fewer homography inliers: the transfer is rejected");
        d.string("transfer.onnx.model_path", &t.onnx_model_path)
            .description("LoFTR-style matcher (onnx backend)");
        d.string("transfer.onnx.runtime_library", &t.onnx_runtime_library)
            .description("libonnxruntime.so (empty: ORT_DYLIB_PATH)");
        d.int("transfer.onnx.input_width", i64::from(t.onnx_input_width))
            .range(16.0, 8192.0)
            .description("model input width when the model's is dynamic");
        d.int("transfer.onnx.input_height", i64::from(t.onnx_input_height))
            .range(16.0, 8192.0)
            .description("model input height when the model's is dynamic");
        d.double("transfer.onnx.min_confidence", t.onnx_min_confidence)
            .range(0.0, 1.0)
            .description("matches below this confidence are not used");
        d.int("transfer.onnx.threads", i64::from(t.onnx_threads))
            .range(1.0, 256.0)
            .description("ONNX Runtime intra-op threads");
        d.double("transfer.ray.step_m", t.ray_step_m)
            .range(1e-4, 0.5)
            .description("depth_ray: sampling step along the navigation pixel's ray");
        d.double(
            "transfer.ray.surface_tolerance_m",
            t.ray_surface_tolerance_m,
        )
        .range(1e-4, 1.0)
        .description("depth_ray: largest ray-to-surface gap that counts as a hit");
        d.string("nav_camera_frame", &p.nav_camera_frame)
            .description("URDF frame of the navigation camera's image (depth_ray)");
    }

    /// Reads the declared parameters of a started node and checks the cross-parameter rules.
    pub fn from_node(node: &RosNode) -> Result<Self, ParamError> {
        let f = |n: &str| {
            node.param::<f64>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let i = |n: &str| {
            node.param::<i64>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let s = |n: &str| {
            node.param::<String>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let success_check = match s("success_check")?.as_str() {
            "measured" => SuccessCheck::Measured,
            "commanded" => SuccessCheck::Commanded,
            other => {
                return Err(param_err(
                    "success_check",
                    format!("'{other}' is not measured or commanded"),
                ))
            }
        };
        let matcher = match s("transfer.matcher")?.as_str() {
            "orb" => MatcherKind::Orb,
            "sift" => MatcherKind::Sift,
            "onnx" => MatcherKind::Onnx,
            "depth_ray" => MatcherKind::DepthRay,
            other => {
                return Err(param_err(
                    "transfer.matcher",
                    format!("'{other}' is not orb, sift, onnx or depth_ray"),
                ))
            }
        };
        let params = Params {
            rate_hz: f("rate_hz")?,
            status_rate_hz: f("status_rate_hz")?,
            world_frame: s("world_frame")?,
            urdf_path: s("urdf_path")?,
            camera_frame: s("camera_frame")?,
            head_frame: s("head_frame")?,
            source_timeout_s: f("source_timeout_s")?,
            teleop_timeout_s: f("teleop_timeout_s")?,
            lost_timeout_s: f("lost_timeout_s")?,
            default_timeout_s: f("default_timeout_s")?,
            handover_s: f("handover_s")?,
            max_head_step_m: f("max_head_step_m")?,
            reach_distance_m: f("reach_distance_m")?,
            high_goal_min_z_m: f("high_goal_min_z_m")?,
            high_goal_reach_distance_m: f("high_goal_reach_distance_m")?,
            stalled_reach_distance_m: f("stalled_reach_distance_m")?,
            stalled_s: f("stalled_s")?,
            stalled_tolerance_m: f("stalled_tolerance_m")?,
            placement_max_jump_m: f("placement_max_jump_m")?,
            placement_jump_confirm_s: f("placement_jump_confirm_s")?,
            world_goal_when_unseen: node
                .param::<bool>("world_goal_when_unseen")
                .map_err(|e| param_err("world_goal_when_unseen", e.to_string()))?,
            use_navigation_goal: node
                .param::<bool>("use_navigation_goal")
                .map_err(|e| param_err("use_navigation_goal", e.to_string()))?,
            navigation_goal_timeout_s: f("navigation_goal_timeout_s")?,
            placed_goal_memory_s: f("placed_goal_memory_s")?,
            transfer_period_s: f("transfer_period_s")?,
            transition_timeout_s: f("transition_timeout_s")?,
            success_radius_m: f("success_radius_m")?,
            success_check,
            depth_window_px: i("depth_window_px")? as u32,
            depth_min_m: f("depth_min_m")?,
            depth_max_m: f("depth_max_m")?,
            state_timeout_s: f("state_timeout_s")?,
            nav_history: i("nav_history")? as usize,
            reach_sync_tolerance_s: f("reach_sync_tolerance_s")?,
            image_queue_depth: i("image_queue_depth")? as usize,
            transfer: TransferParams {
                matcher,
                patch_radius_px: i("transfer.patch_radius_px")? as u32,
                max_features: i("transfer.max_features")? as u32,
                ratio: f("transfer.ratio")?,
                ransac_reproj_px: f("transfer.ransac_reproj_px")?,
                min_inliers: i("transfer.min_inliers")? as u32,
                onnx_model_path: s("transfer.onnx.model_path")?,
                onnx_runtime_library: s("transfer.onnx.runtime_library")?,
                onnx_input_width: i("transfer.onnx.input_width")? as u32,
                onnx_input_height: i("transfer.onnx.input_height")? as u32,
                onnx_min_confidence: f("transfer.onnx.min_confidence")?,
                onnx_threads: i("transfer.onnx.threads")? as u32,
                ray_step_m: f("transfer.ray.step_m")?,
                ray_surface_tolerance_m: f("transfer.ray.surface_tolerance_m")?,
            },
            nav_camera_frame: s("nav_camera_frame")?,
        };
        params.validate()?;
        Ok(params)
    }

    /// The rules between parameters.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.depth_window_px % 2 == 0 {
            return Err(param_err(
                "depth_window_px",
                format!(
                    "{} must be odd (the window is centred on the pixel)",
                    self.depth_window_px
                ),
            ));
        }
        if self.depth_min_m >= self.depth_max_m {
            return Err(param_err(
                "depth_min_m",
                format!(
                    "{} must be below depth_max_m {}",
                    self.depth_min_m, self.depth_max_m
                ),
            ));
        }
        if self.world_frame.is_empty() {
            return Err(param_err("world_frame", "must not be empty"));
        }
        if self.transfer.matcher == MatcherKind::Onnx && self.transfer.onnx_model_path.is_empty() {
            return Err(param_err(
                "transfer.onnx.model_path",
                "must name a model file when transfer.matcher is onnx",
            ));
        }
        // One publish period must be able to cover the blend's largest step, or the guard,
        // not the blend, would shape every hand-over.
        if self.handover_s > 0.0 && self.handover_s * self.rate_hz < 1.0 {
            return Err(param_err(
                "handover_s",
                format!(
                    "{} s is shorter than one publish period at rate_hz {}",
                    self.handover_s, self.rate_hz
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_rules_name_the_parameter() {
        assert!(Params::default().validate().is_ok());
        let p = Params {
            depth_window_px: 4,
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().name, "depth_window_px");
        let p = Params {
            depth_min_m: 5.0,
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().name, "depth_min_m");
        let mut p = Params::default();
        p.transfer.matcher = MatcherKind::Onnx;
        assert_eq!(p.validate().unwrap_err().name, "transfer.onnx.model_path");
        let p = Params {
            handover_s: 0.001,
            ..Params::default()
        };
        assert_eq!(p.validate().unwrap_err().name, "handover_s");
    }
}
