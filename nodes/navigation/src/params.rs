//! The `navigation` node's parameters: declarations (type, range, description), reading them from a
//! started node, and the rules between them. A bad value stops the node with one line naming the
//! parameter (exit code 2).

use node_runtime::{Declarations, RosNode};

use crate::depth::RayMarch;
use crate::goal::GoalEstimatorConfig;
use crate::navigator::{BackendKind, NavigatorConfig};
use crate::obstacles::ObstacleConfig;
use crate::planner::PlannerConfig;
use crate::route::RouteConfig;
use crate::targets::CarryPose;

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

#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    pub navigator: NavigatorConfig,
    pub model_path: String,
    pub onnx_threads: usize,
    /// libonnxruntime.so; empty: `ORT_DYLIB_PATH`.
    pub ort_library: String,
    pub urdf_path: String,
    pub rate_hz: f64,
    pub image_queue_depth: usize,
    /// Period of `navigation/obstacles` (s); 0: not published.
    pub obstacle_map_period_s: f64,
}

impl Params {
    pub fn declare(d: &mut Declarations) {
        let n = NavigatorConfig::default();
        let p = &n.planner;
        let o = &n.obstacles;
        let g = &n.goal;
        d.string("backend", "auto")
            .choices(&["auto", "geometric", "onnx"])
            .description("planner: auto = onnx when model_path is set, else geometric");
        d.string("model_path", "")
            .description("ONNX navigation model (contract v1, see README)");
        d.int("onnx_threads", 1)
            .range(1.0, 64.0)
            .description("ONNX Runtime intra-op threads");
        d.string("ort_library", "")
            .description("libonnxruntime.so (empty: the ORT_DYLIB_PATH environment variable)");
        d.string("urdf_path", "")
            .description("robot description (empty: urdf/g1_29dof.urdf of this repository)");
        d.string("world_frame", &n.world_frame)
            .description("frame of localization/head_pose, the plan and the targets");
        d.double("rate_hz", 30.0)
            .range(1.0, 1000.0)
            .description("publish rate of navigation/targets (the controller's rate)");
        d.double("step_s", p.step_s)
            .range(0.01, 10.0)
            .description("time between plan poses (robot time; the onnx model's step)");
        d.int("horizon", p.horizon as i64)
            .range(1.0, 100.0)
            .description("poses per geometric plan (onnx: always the model's 10)");
        d.double("replan_period_s", n.replan_period_s)
            .range(0.0, 60.0)
            .description("shortest time between plans");
        d.double("max_speed_m_s", p.max_speed_m_s)
            .range(0.0, 3.0)
            .description("walking speed limit (the G1 walks about 7x slower than a person)");
        d.double("max_yaw_rate_rad_s", p.max_yaw_rate_rad_s)
            .range(0.0, 10.0)
            .description("turning rate limit of the eye");
        d.double("stop_distance_m", p.stop_distance_m)
            .range(0.0, 10.0)
            .description("horizontal distance from the goal where walking stops (geometric)");
        d.double("high_goal_min_z_m", p.high_goal_min_z_m)
            .range(-10.0, 10.0)
            .description(
                "goals at least this high (world z, floor at 0) stop at high_goal_stop_distance_m",
            );
        d.double("high_goal_stop_distance_m", p.high_goal_stop_distance_m)
            .range(0.0, 10.0)
            .description("horizontal distance from a high goal where walking stops (the raised arm reaches less far)");
        d.double("slow_down_distance_m", p.slow_down_distance_m)
            .range(0.001, 20.0)
            .description("distance over which the speed ramps down before stop_distance_m");
        d.double("robot_radius_m", p.robot_radius_m)
            .range(0.0, 2.0)
            .description("footprint radius kept clear of obstacles");
        d.double("comfort_clearance_m", p.comfort_clearance_m)
            .range(0.0, 5.0)
            .description("extra clearance scored as uncomfortable");
        d.int("candidates", p.candidates as i64)
            .range(1.0, 1001.0)
            .description("walking directions tried around the goal bearing");
        d.double("max_deviation_rad", p.max_deviation_rad)
            .range(0.0, std::f64::consts::PI)
            .description("largest walking direction away from the bearing");
        d.double("goal_support_radius_m", p.goal_support_radius_m)
            .range(0.0, 5.0)
            .description("obstacles this close to the goal hold it and are not avoided");
        d.double("support_clearance_m", p.support_clearance_m)
            .range(0.0, 5.0)
            .description("the eye stops this far from the goal's support when that comes before stop_distance_m");
        d.double("deviation_weight", p.deviation_weight)
            .range(0.0, 1e6);
        d.double("clearance_weight", p.clearance_weight)
            .range(0.0, 1e6);
        let r = &p.route;
        d.bool("route.enabled", r.enabled).description(
            "walk a route searched on the obstacle map when the goal's position is known",
        );
        d.double("route.cell_m", r.cell_m)
            .range(0.01, 1.0)
            .description("resolution of the route's grid");
        d.double("route.margin_m", r.margin_m)
            .range(0.0, 20.0)
            .description("the route's grid: the box around the eye and the goal plus this margin");
        d.double("route.clearance_weight", r.clearance_weight)
            .range(0.0, 1e6)
            .description(
                "route cost per metre walked and per metre closer to an obstacle than comfortable",
            );
        d.double(
            "route.approach_clearance_weight",
            r.approach_clearance_weight,
        )
        .range(0.0, 1e6)
        .description(
            "route cost (m) per metre the approach point is closer to an obstacle than comfortable",
        );
        d.double("route.unseen_cost_factor", r.unseen_cost_factor)
            .range(0.0, 1e6)
            .description(
                "a route over ground the depth camera has not seen costs (1 + this) per metre",
            );
        d.double("route.unseen_approach_cost_m", r.unseen_approach_cost_m)
            .range(0.0, 1e6)
            .description(
                "route cost (m) of standing to reach on ground the depth camera has not seen",
            );
        d.double("route.seen_approach_extra_m", r.seen_approach_extra_m)
            .range(0.0, 10.0)
            .description(
                "with no seen ground to stand on within stop_distance_m, seen ground up to this much further out is a place to stand too (m)",
            );
        d.double("route.support_front_half_angle_rad", r.support_front_half_angle_rad)
            .range(0.0, std::f64::consts::PI)
            .description("the goal's support may come support_clearance_m close only within this angle of the goal's direction");
        d.double("route.hand_clearance_m", r.hand_clearance_m)
            .range(0.0, 1.0)
            .description("the carried hands keep this far from obstacles other than the goal's support (m); 0 turns the check off");
        d.double("route.hand_support_radius_m", r.hand_support_radius_m)
            .range(0.0, 10.0)
            .description("only the goal's support within this of the goal may come closer to the carried hands than route.hand_clearance_m (m)");
        d.double("arrive_tolerance_m", p.arrive_tolerance_m)
            .range(0.0, 10.0)
            .description(
                "on a route: arrived within stop_distance_m and this far from the route's end",
            );
        d.double("track_timeout_s", n.track_timeout_s)
            .range(0.001, 3600.0)
            .description("an older track counts as lost: hold");
        d.double("head_pose_timeout_s", n.head_pose_timeout_s)
            .range(0.001, 3600.0)
            .description("an older head pose cannot be planned from: hold");
        d.double("image_timeout_s", n.image_timeout_s)
            .range(0.001, 3600.0)
            .description("onnx: an older image cannot be planned from: hold");
        d.double("depth_timeout_s", n.depth_timeout_s)
            .range(0.001, 3600.0)
            .description("an older reach depth image gives no goal distance");
        d.double("min_confidence", n.min_confidence)
            .range(0.0, 1.0)
            .description("a visible track below this confidence counts as lost");
        d.double("max_lead_m", n.max_lead_m)
            .range(0.01, 100.0)
            .description("the commanded eye waits when it is this far ahead of the measured one");
        d.double("restart_distance_m", n.restart_distance_m)
            .range(0.0, 100.0)
            .description(
                "a plan starts from the measured eye when the commanded one is further away",
            );
        d.double("goal_memory_s", n.goal_memory_s)
            .range(0.0, 3600.0)
            .description(
                "geometric: walk on to the goal's last 3D position this long after the track is lost",
            );
        d.bool("use_depth", n.use_depth)
            .description("use reach_camera depth for obstacles and the goal distance");
        d.double("obstacles.floor_z_m", o.floor_z_m)
            .range(-100.0, 100.0);
        d.double("obstacles.min_height_m", o.min_height_m)
            .range(0.0, 10.0)
            .description("lower points are floor");
        d.double("obstacles.max_height_m", o.max_height_m)
            .range(0.0, 10.0)
            .description("higher points are overhead");
        d.double("obstacles.max_range_m", o.max_range_m)
            .range(0.01, 100.0);
        d.int("obstacles.pixel_stride", o.pixel_stride as i64)
            .range(1.0, 64.0);
        d.double("obstacles.cell_m", o.cell_m).range(0.005, 1.0);
        d.double("obstacles.look_past_margin_m", o.look_past_margin_m)
            .range(0.0, 10.0)
            .description(
                "a remembered cell ages (obstacles.memory_s) only while the depth at its pixel lies this much beyond it (m)",
            );
        d.double("obstacles.self_radius_m", o.self_radius_m)
            .range(0.0, 5.0)
            .description(
                "depth points this close to the robot's axis are its own body (hands, arms)",
            );
        d.double("obstacles.memory_s", o.memory_s)
            .range(0.0, 3600.0)
            .description(
                "a remembered cell is forgotten this long after the camera first looked past it",
            );
        d.int("goal.max_rays", g.max_rays as i64)
            .range(2.0, 100000.0);
        d.double("goal.min_baseline_m", g.min_baseline_m)
            .range(0.0, 100.0);
        d.double("goal.min_parallax_rad", g.min_parallax_rad)
            .range(0.0, 3.0);
        d.double("goal.min_ray_spacing_m", g.min_ray_spacing_m)
            .range(0.0, 10.0)
            .description("a ray from closer to the newest one replaces it (keeps the baseline)");
        d.double("goal.max_residual_m", g.max_residual_m)
            .range(0.0, 100.0);
        d.double("goal.max_ray_miss_m", g.max_ray_miss_m)
            .range(0.0, 100.0)
            .description("once settled, a track ray passing farther than this from the rays' meeting point is the tracker sliding off the goal: refused (m; 0: off)");
        d.double("goal.settled_baseline_m", g.settled_baseline_m)
            .range(0.0, 100.0)
            .description("the rays' meeting point is settled once they span this baseline (m)");
        d.int("goal.settled_min_rays", g.settled_min_rays as i64)
            .range(2.0, 100000.0)
            .description(
                "the rays' meeting point is settled only with at least this many rays kept",
            );
        d.double("goal.max_jump_m", n.goal_max_jump_m)
            .range(0.0, 100.0)
            .description("a measured goal this far from the believed one is refused (0: off)");
        d.double("goal.jump_confirm_s", n.goal_jump_confirm_s)
            .range(0.0, 3600.0)
            .description("... until measurements there have agreed this long");
        d.int("image_queue_depth", 2)
            .range(1.0, 100.0)
            .description("best-effort keep-last depth of the image subscriptions");
        d.double("obstacle_map_period_s", 0.5)
            .range(0.0, 3600.0)
            .description("period of navigation/obstacles (nav_msgs/OccupancyGrid), 0: off");
    }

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
        let b = |n: &str| {
            node.param::<bool>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let model_path = s("model_path")?;
        let backend = match s("backend")?.as_str() {
            "auto" if model_path.is_empty() => BackendKind::Geometric,
            "auto" | "onnx" => BackendKind::Onnx,
            "geometric" => BackendKind::Geometric,
            other => {
                return Err(param_err(
                    "backend",
                    format!("'{other}' is not auto, geometric or onnx"),
                ))
            }
        };
        let params = Params {
            navigator: NavigatorConfig {
                backend,
                world_frame: s("world_frame")?,
                planner: PlannerConfig {
                    horizon: i("horizon")? as usize,
                    step_s: f("step_s")?,
                    max_speed_m_s: f("max_speed_m_s")?,
                    max_yaw_rate_rad_s: f("max_yaw_rate_rad_s")?,
                    stop_distance_m: f("stop_distance_m")?,
                    high_goal_min_z_m: f("high_goal_min_z_m")?,
                    high_goal_stop_distance_m: f("high_goal_stop_distance_m")?,
                    slow_down_distance_m: f("slow_down_distance_m")?,
                    robot_radius_m: f("robot_radius_m")?,
                    comfort_clearance_m: f("comfort_clearance_m")?,
                    candidates: i("candidates")? as usize,
                    max_deviation_rad: f("max_deviation_rad")?,
                    goal_support_radius_m: f("goal_support_radius_m")?,
                    support_clearance_m: f("support_clearance_m")?,
                    deviation_weight: f("deviation_weight")?,
                    clearance_weight: f("clearance_weight")?,
                    route: RouteConfig {
                        enabled: b("route.enabled")?,
                        cell_m: f("route.cell_m")?,
                        margin_m: f("route.margin_m")?,
                        clearance_weight: f("route.clearance_weight")?,
                        approach_clearance_weight: f("route.approach_clearance_weight")?,
                        unseen_cost_factor: f("route.unseen_cost_factor")?,
                        unseen_approach_cost_m: f("route.unseen_approach_cost_m")?,
                        seen_approach_extra_m: f("route.seen_approach_extra_m")?,
                        support_front_half_angle_rad: f("route.support_front_half_angle_rad")?,
                        hand_clearance_m: f("route.hand_clearance_m")?,
                        hand_support_radius_m: f("route.hand_support_radius_m")?,
                    },
                    arrive_tolerance_m: f("arrive_tolerance_m")?,
                },
                obstacles: ObstacleConfig {
                    floor_z_m: f("obstacles.floor_z_m")?,
                    min_height_m: f("obstacles.min_height_m")?,
                    max_height_m: f("obstacles.max_height_m")?,
                    max_range_m: f("obstacles.max_range_m")?,
                    pixel_stride: i("obstacles.pixel_stride")? as usize,
                    cell_m: f("obstacles.cell_m")?,
                    memory_s: f("obstacles.memory_s")?,
                    self_radius_m: f("obstacles.self_radius_m")?,
                    look_past_margin_m: f("obstacles.look_past_margin_m")?,
                },
                goal: GoalEstimatorConfig {
                    max_rays: i("goal.max_rays")? as usize,
                    min_baseline_m: f("goal.min_baseline_m")?,
                    min_parallax_rad: f("goal.min_parallax_rad")?,
                    max_residual_m: f("goal.max_residual_m")?,
                    min_ray_spacing_m: f("goal.min_ray_spacing_m")?,
                    max_ray_miss_m: f("goal.max_ray_miss_m")?,
                    settled_baseline_m: f("goal.settled_baseline_m")?,
                    settled_min_rays: i("goal.settled_min_rays")? as usize,
                },
                ray_march: RayMarch {
                    max_m: f("obstacles.max_range_m")?,
                    ..RayMarch::default()
                },
                use_depth: b("use_depth")?,
                track_timeout_s: f("track_timeout_s")?,
                head_pose_timeout_s: f("head_pose_timeout_s")?,
                image_timeout_s: f("image_timeout_s")?,
                depth_timeout_s: f("depth_timeout_s")?,
                min_confidence: f("min_confidence")?,
                replan_period_s: f("replan_period_s")?,
                max_lead_m: f("max_lead_m")?,
                restart_distance_m: f("restart_distance_m")?,
                goal_memory_s: f("goal_memory_s")?,
                goal_max_jump_m: f("goal.max_jump_m")?,
                goal_jump_confirm_s: f("goal.jump_confirm_s")?,
                carry: CarryPose::default(),
            },
            model_path,
            onnx_threads: i("onnx_threads")? as usize,
            ort_library: s("ort_library")?,
            urdf_path: s("urdf_path")?,
            rate_hz: f("rate_hz")?,
            image_queue_depth: i("image_queue_depth")? as usize,
            obstacle_map_period_s: f("obstacle_map_period_s")?,
        };
        params.validate()?;
        Ok(params)
    }

    /// The rules between parameters.
    pub fn validate(&self) -> Result<(), ParamError> {
        let n = &self.navigator;
        if n.backend == BackendKind::Onnx && self.model_path.is_empty() {
            return Err(param_err(
                "model_path",
                "backend onnx needs a model (an ONNX file of the navigation contract v1)",
            ));
        }
        if !self.model_path.is_empty() && !std::path::Path::new(&self.model_path).is_file() {
            return Err(param_err(
                "model_path",
                format!("{} does not exist", self.model_path),
            ));
        }
        if n.obstacles.min_height_m >= n.obstacles.max_height_m {
            return Err(param_err(
                "obstacles.min_height_m",
                format!(
                    "{} must be below obstacles.max_height_m {}",
                    n.obstacles.min_height_m, n.obstacles.max_height_m
                ),
            ));
        }
        if n.restart_distance_m <= n.max_lead_m {
            return Err(param_err(
                "restart_distance_m",
                format!(
                    "{} must exceed max_lead_m {} (a lead within the cap is no reason to restart)",
                    n.restart_distance_m, n.max_lead_m
                ),
            ));
        }
        if n.world_frame.is_empty() {
            return Err(param_err("world_frame", "must not be empty"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Params {
        Params {
            navigator: NavigatorConfig::default(),
            model_path: String::new(),
            onnx_threads: 1,
            ort_library: String::new(),
            urdf_path: String::new(),
            rate_hz: 30.0,
            image_queue_depth: 2,
            obstacle_map_period_s: 0.5,
        }
    }

    #[test]
    fn the_rules_between_parameters_name_the_parameter() {
        assert!(params().validate().is_ok());
        let mut p = params();
        p.navigator.backend = BackendKind::Onnx;
        assert_eq!(p.validate().unwrap_err().name, "model_path");
        p.model_path = "/nonexistent/model.onnx".into();
        let e = p.validate().unwrap_err();
        assert_eq!(e.name, "model_path");
        assert!(e.to_string().starts_with("parameter 'model_path': "), "{e}");
        let mut p = params();
        p.navigator.obstacles.min_height_m = 2.0;
        assert_eq!(p.validate().unwrap_err().name, "obstacles.min_height_m");
        let mut p = params();
        p.navigator.world_frame.clear();
        assert_eq!(p.validate().unwrap_err().name, "world_frame");
    }
}
