//! The node's parameters: defaults, declarations (type, range, description) and the checks
//! the declarations cannot express.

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

/// Which hand reaches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HandChoice {
    /// The hand whose tracking frame is closest to the goal.
    Auto,
    Left,
    Right,
}

/// What the low-level controller can do with the body while the hand reaches; the plan moves
/// only that.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Body {
    /// Feet kept, legs free to crouch and lean (the `ik` and three-point `onnx` controllers
    /// track the whole body).
    WholeBody,
    /// The legs keep their stance, the pelvis its height and orientation, the waist its joints;
    /// the base may step on the ground towards the goal (the `locomotion` controller: a walking
    /// policy moves the legs and only walks; the arms follow IK).
    Standing,
}

/// Where a standing body steps to before it reaches (see `Reacher::stand_point`).
#[derive(Debug, Clone, PartialEq)]
pub struct StandParams {
    /// `head_link` stands this far (horizontally) from where the hand aims, or as close as
    /// `body_clearance_m` allows (m).
    pub reach_m: f64,
    /// `head_link` stays this far (horizontally, along the approach) from the nearest surface
    /// the reach depth sees in the body's corridor: knees, hips and the swinging arms stay off
    /// the furniture the goal stands on (m).
    pub body_clearance_m: f64,
    /// Depth points lower than this (world z) are floor, not obstacles (m).
    pub obstacle_min_z_m: f64,
    /// Half the width of the corridor along the approach whose depth points count (m).
    pub corridor_half_width_m: f64,
    /// The step is at most this long (m); never backwards.
    pub max_step_m: f64,
    /// Depth points this close to a forearm or hand link are the robot's own arm (m).
    pub self_radius_m: f64,
    /// Every `depth_stride_px`-th depth pixel (in u and v) is looked at.
    pub depth_stride_px: u32,
    /// Posture cost of the leg and waist joints: held where they are.
    pub leg_posture_cost: f64,
    /// Holds the pelvis at its height.
    pub pelvis_height_cost: f64,
    /// The waist may pitch (lean the torso forward) this far, rad; 0: held like the legs. Only for a
    /// controller whose waist follows the head target's orientation (`waist_follows_head`).
    pub max_waist_pitch_rad: f64,
    /// Holds `head_link` (horizontally) at the stand point: the step is decided by the
    /// clearance rule, the IK only places the arms (a cost far above the hand's).
    pub head_position_cost: f64,
    /// A goal the standing plan misses by more than `reach_tolerance_m` is planned again with the
    /// whole-body stack from the stand point (feet kept there, legs free to crouch): for a
    /// controller that crouches on its feet when the head target comes down (the `locomotion`
    /// backend's `crouch.*`, off by default, as this is). False: such a goal is unreachable.
    pub crouch: bool,
}

impl Default for StandParams {
    fn default() -> Self {
        StandParams {
            reach_m: 0.3,
            body_clearance_m: 0.3,
            obstacle_min_z_m: 0.1,
            corridor_half_width_m: 0.3,
            max_step_m: 0.5,
            depth_stride_px: 4,
            self_radius_m: 0.12,
            leg_posture_cost: 100.0,
            pelvis_height_cost: 100.0,
            head_position_cost: 100.0,
            max_waist_pitch_rad: 0.0,
            crouch: false,
        }
    }
}

/// Costs and stopping rule of the whole-body IK (mink's names; deployment values where the
/// original had them, see README.md).
#[derive(Debug, Clone, PartialEq)]
pub struct IkParams {
    pub hand_position_cost: f64,
    /// 0: the hand keeps its current orientation as a soft preference only.
    pub hand_orientation_cost: f64,
    pub foot_position_cost: f64,
    pub foot_orientation_cost: f64,
    pub pelvis_orientation_cost: f64,
    /// Keeps the torso (and so the head camera) upright: balance comes from the legs.
    pub torso_orientation_cost: f64,
    /// On the ground projection (x, y) of the centre of mass, which balance depends on.
    pub com_cost: f64,
    /// Towards the measured joint positions.
    pub posture_cost: f64,
    pub lm_damping: f64,
    pub damping: f64,
    pub max_iterations: usize,
    pub position_tolerance_m: f64,
    pub collision_avoidance: bool,
    /// Pulls the non-reaching hand to its tuck pose in the solution (0: the other hand is free).
    pub other_hand_position_cost: f64,
    /// Keeps the head (and so the body) where it stands: the controller follows a head target
    /// that moved by walking, into the furniture the goal stands on. 0: the head is free.
    pub head_position_cost: f64,
}

impl Default for IkParams {
    fn default() -> Self {
        IkParams {
            hand_position_cost: 5.0,
            hand_orientation_cost: 0.0,
            foot_position_cost: 10.0,
            foot_orientation_cost: 1.0,
            pelvis_orientation_cost: 0.5,
            torso_orientation_cost: 0.5,
            com_cost: 1.0,
            posture_cost: 0.1,
            lm_damping: 0.1,
            damping: 1e-3,
            max_iterations: 200,
            position_tolerance_m: 1e-3,
            collision_avoidance: true,
            other_hand_position_cost: 1.0,
            head_position_cost: 2.0,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    pub hand: HandChoice,
    /// Empty: `urdf/g1_29dof.urdf` of this repository.
    pub urdf_path: String,
    pub world_frame: String,
    /// The URDF frame of the color camera; goals in it (or with no frame) are pixels.
    pub camera_frame: String,
    pub depth_window_px: u32,
    pub depth_min_m: f64,
    pub depth_max_m: f64,
    pub approach_s: f64,
    /// The approach lasts at least the reaching hand's path length over this (m/s, an average;
    /// the minimum-jerk profile peaks at ~1.9× it); 0: always `approach_s`.
    pub approach_max_speed_m_s: f64,
    /// The reaching hand rises to the goal's height plus this before it moves forward over
    /// the goal's supporting surface, then comes down onto the goal (m).
    pub approach_clearance_m: f64,
    /// While rising, the reaching hand draws back this far from the goal (horizontally), so
    /// the wrist and forearm clear the surface's near edge (m).
    pub approach_pullback_m: f64,
    /// The hand aims this far above the goal point (m): the point is on the object's visible
    /// surface, and a palm aimed at it puts the wrist into what the object stands on.
    pub touch_offset_z_m: f64,
    /// Goals at least this high (world z, the floor at 0) are above the shoulders: the hand
    /// cannot come down onto them, so it reaches them from the front (m).
    pub high_goal_min_z_m: f64,
    /// A high goal's hand aims this far in front of the goal point (horizontally, towards the
    /// robot): the fingers, ahead of the palm, stay off the back of what holds it (m).
    pub high_goal_standoff_m: f64,
    /// A high goal's hand aims this far above the goal point instead of `touch_offset_z_m`: the
    /// arm reaches up and forward with the hand in line, so the wrist is about 0.1 m below the
    /// palm; at 0.05 m it was on the front edge of the shelf's board in 4 of 6 trials (m).
    pub high_goal_lift_m: f64,
    /// A high goal's hand rises to its aim's height this far in front of it, then moves forward
    /// onto it (m).
    pub high_goal_approach_m: f64,
    /// The non-reaching hand's tuck position in the head's yaw frame (x forward, y towards the
    /// hand's own side, z up, origin at `head_link`), m.
    pub tuck_offset_m: [f64; 3],
    /// How long the non-reaching hand takes to tuck (s; `approach_s` if that is shorter).
    pub tuck_s: f64,
    pub rate_hz: f64,
    pub replan_distance_m: f64,
    pub reach_tolerance_m: f64,
    pub max_foot_drift_m: f64,
    pub state_timeout_s: f64,
    pub depth_timeout_s: f64,
    pub image_queue_depth: usize,
    pub body: Body,
    pub stand: StandParams,
    pub ik: IkParams,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            hand: HandChoice::Auto,
            urdf_path: String::new(),
            world_frame: "world".into(),
            camera_frame: "reach_camera_color_optical_frame".into(),
            depth_window_px: 5,
            depth_min_m: 0.1,
            depth_max_m: 4.0,
            approach_s: 2.5,
            approach_max_speed_m_s: 0.35,
            approach_clearance_m: 0.15,
            approach_pullback_m: 0.08,
            touch_offset_z_m: 0.05,
            high_goal_min_z_m: 1.2,
            high_goal_standoff_m: 0.07,
            high_goal_lift_m: 0.09,
            high_goal_approach_m: 0.2,
            tuck_offset_m: [-0.03, 0.24, -0.15],
            tuck_s: 1.0,
            rate_hz: 30.0,
            replan_distance_m: 0.03,
            reach_tolerance_m: 0.01,
            max_foot_drift_m: 0.02,
            state_timeout_s: 0.5,
            depth_timeout_s: 1.0,
            image_queue_depth: 2,
            body: Body::WholeBody,
            stand: StandParams::default(),
            ik: IkParams::default(),
        }
    }
}

impl Params {
    pub fn declare(d: &mut Declarations) {
        let p = Params::default();
        let ik = &p.ik;
        d.string("hand", "auto")
            .choices(&["auto", "left", "right"])
            .description("hand that reaches: the one closest to the goal, or a fixed one");
        d.string("urdf_path", &p.urdf_path)
            .description("robot description (empty: urdf/g1_29dof.urdf of this repository)");
        d.string("world_frame", &p.world_frame)
            .description("frame of localization/head_pose and of the published targets");
        d.string("camera_frame", &p.camera_frame)
            .description("URDF frame of the reach camera's color image; goals in it are pixels");
        d.int("depth_window_px", i64::from(p.depth_window_px))
            .range(1.0, 51.0)
            .description("edge of the window (odd) whose median valid depth is the goal's depth");
        d.double("depth_min_m", p.depth_min_m)
            .range(0.0, 100.0)
            .description("depths below this are invalid");
        d.double("depth_max_m", p.depth_max_m)
            .range(0.0, 100.0)
            .description("depths above this are invalid");
        d.double("approach_s", p.approach_s)
            .range(0.0, 60.0)
            .description("duration of the approach from the measured poses to the solution");
        d.double("approach_max_speed_m_s", p.approach_max_speed_m_s)
            .range(0.0, 10.0)
            .description(
                "a longer hand path stretches the approach to this average speed (0: off)",
            );
        d.double("approach_clearance_m", p.approach_clearance_m)
            .range(0.0, 1.0)
            .description("the reaching hand rises to the goal's height plus this, moves over the goal, then comes down");
        d.double("touch_offset_z_m", p.touch_offset_z_m)
            .range(-0.5, 0.5)
            .description("the hand aims this far above the goal point (the wrist clears what the object stands on)");
        d.double("high_goal_min_z_m", p.high_goal_min_z_m)
            .range(-10.0, 10.0)
            .description(
                "goals at least this high (world z, floor at 0) are reached from the front",
            );
        d.double("high_goal_standoff_m", p.high_goal_standoff_m)
            .range(0.0, 0.5)
            .description("a high goal's hand aims this far in front of it (towards the robot)");
        d.double("high_goal_lift_m", p.high_goal_lift_m)
            .range(-0.5, 0.5)
            .description("a high goal's hand aims this far above it (instead of touch_offset_z_m)");
        d.double("high_goal_approach_m", p.high_goal_approach_m)
            .range(0.0, 1.0)
            .description("a high goal's hand rises to its aim's height this far in front of it, then moves forward");
        d.double("approach_pullback_m", p.approach_pullback_m)
            .range(0.0, 0.5)
            .description(
                "while rising, the reaching hand draws back this far from the goal (horizontally)",
            );
        d.double("tuck.x_m", p.tuck_offset_m[0])
            .range(-1.0, 1.0)
            .description("non-reaching hand tuck position: forward of head_link in its yaw frame");
        d.double("tuck.y_m", p.tuck_offset_m[1])
            .range(-1.0, 1.0)
            .description("non-reaching hand tuck position: towards the hand's own side");
        d.double("tuck.z_m", p.tuck_offset_m[2])
            .range(-2.0, 1.0)
            .description("non-reaching hand tuck position: above head_link (negative: below)");
        d.double("tuck_s", p.tuck_s).range(0.0, 60.0).description(
            "duration of the non-reaching hand's tuck (approach_s if that is shorter)",
        );
        d.double("rate_hz", p.rate_hz)
            .range(1.0, 500.0)
            .description("publish rate of reaching/targets while a goal is active");
        d.double("replan_distance_m", p.replan_distance_m)
            .range(0.0, 10.0)
            .description("a goal this far from the planned one is planned anew");
        d.double("reach_tolerance_m", p.reach_tolerance_m)
            .range(1e-4, 1.0)
            .description("a solution whose hand misses the goal by more is unreachable");
        d.double("max_foot_drift_m", p.max_foot_drift_m)
            .range(0.0, 1.0)
            .description("a solution that moves a foot further is unreachable");
        d.double("state_timeout_s", p.state_timeout_s)
            .range(0.001, 3600.0)
            .description("joint_states and head pose older than this cannot be planned from");
        d.double("depth_timeout_s", p.depth_timeout_s)
            .range(0.001, 3600.0)
            .description("a depth image older than this cannot resolve a pixel goal");
        d.int("image_queue_depth", p.image_queue_depth as i64)
            .range(1.0, 100.0)
            .description("best-effort keep-last depth of the image subscriptions");
        let st = &p.stand;
        d.string("body", "whole_body")
            .choices(&["whole_body", "standing"])
            .description("what the controller can do with the body: whole_body (feet kept, legs crouch and lean) or standing (a walking policy: the stance is kept, the base steps towards the goal)");
        d.double("stand.reach_m", st.reach_m)
            .range(0.0, 2.0)
            .description(
                "standing body: head_link steps to this far (horizontally) from the hand's aim",
            );
        d.double("stand.body_clearance_m", st.body_clearance_m)
            .range(0.0, 2.0)
            .description("standing body: head_link stays this far from the nearest surface the reach depth sees along the approach");
        d.double("stand.obstacle_min_z_m", st.obstacle_min_z_m)
            .range(-1.0, 3.0)
            .description("standing body: depth points below this height are floor");
        d.double("stand.corridor_half_width_m", st.corridor_half_width_m)
            .range(0.0, 2.0)
            .description("standing body: half width of the approach corridor whose depth points are obstacles");
        d.double("stand.max_step_m", st.max_step_m)
            .range(0.0, 3.0)
            .description("standing body: the longest step towards the goal (never backwards)");
        d.double("stand.self_radius_m", st.self_radius_m)
            .range(0.0, 1.0)
            .description("standing body: depth points this close to a forearm or hand link are the robot's own arm");
        d.int("stand.depth_stride_px", i64::from(st.depth_stride_px))
            .range(1.0, 64.0)
            .description("standing body: every n-th depth pixel is looked at for obstacles");
        d.double("stand.leg_posture_cost", st.leg_posture_cost)
            .range(0.0, 1e6)
            .description("standing body: holds the leg and waist joints");
        d.double("stand.pelvis_height_cost", st.pelvis_height_cost)
            .range(0.0, 1e6)
            .description("standing body: holds the pelvis height");
        d.double("stand.max_waist_pitch_rad", st.max_waist_pitch_rad)
            .range(0.0, 0.5)
            .description("standing body: the waist may lean the torso forward this far (0: held; only with a controller whose waist follows the head target)");
        d.bool("stand.crouch", st.crouch)
            .description("standing body: a goal out of reach standing is planned again crouching at the stand point (feet kept, legs free), for a controller that crouches (locomotion's crouch.enabled)");
        d.double("stand.head_position_cost", st.head_position_cost)
            .range(0.0, 1e6)
            .description(
                "standing body: holds head_link at the stand point (the IK places only the arms)",
            );
        d.double("ik.hand_position_cost", ik.hand_position_cost)
            .range(1e-6, 1e6);
        d.double("ik.hand_orientation_cost", ik.hand_orientation_cost)
            .range(0.0, 1e6)
            .description("0: position-only goal");
        d.double("ik.foot_position_cost", ik.foot_position_cost)
            .range(0.0, 1e6);
        d.double("ik.foot_orientation_cost", ik.foot_orientation_cost)
            .range(0.0, 1e6);
        d.double("ik.pelvis_orientation_cost", ik.pelvis_orientation_cost)
            .range(0.0, 1e6);
        d.double("ik.torso_orientation_cost", ik.torso_orientation_cost)
            .range(0.0, 1e6);
        d.double("ik.com_cost", ik.com_cost)
            .range(0.0, 1e6)
            .description("on the ground projection of the centre of mass");
        d.double("ik.posture_cost", ik.posture_cost)
            .range(0.0, 1e6)
            .description("towards the measured joint positions");
        d.double("ik.lm_damping", ik.lm_damping).range(0.0, 1e6);
        d.double("ik.damping", ik.damping).range(1e-9, 1e3);
        d.int("ik.max_iterations", ik.max_iterations as i64)
            .range(1.0, 10000.0);
        d.double("ik.position_tolerance_m", ik.position_tolerance_m)
            .range(1e-6, 1.0);
        d.bool("ik.collision_avoidance", ik.collision_avoidance)
            .description("hand-thigh capsule limits of the deployment");
        d.double("ik.head_position_cost", ik.head_position_cost)
            .range(0.0, 1e6)
            .description(
                "keeps the head where it stands (the controller walks a head target that moved)",
            );
        d.double("ik.other_hand_position_cost", ik.other_hand_position_cost)
            .range(0.0, 1e6)
            .description("pulls the non-reaching hand to its tuck pose in the solution");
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
        let b = |n: &str| {
            node.param::<bool>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let hand = match s("hand")?.as_str() {
            "auto" => HandChoice::Auto,
            "left" => HandChoice::Left,
            "right" => HandChoice::Right,
            other => {
                return Err(param_err(
                    "hand",
                    format!("'{other}' is not auto, left or right"),
                ))
            }
        };
        let body = match s("body")?.as_str() {
            "whole_body" => Body::WholeBody,
            "standing" => Body::Standing,
            other => {
                return Err(param_err(
                    "body",
                    format!("'{other}' is not whole_body or standing"),
                ))
            }
        };
        let params = Params {
            hand,
            body,
            stand: StandParams {
                reach_m: f("stand.reach_m")?,
                body_clearance_m: f("stand.body_clearance_m")?,
                obstacle_min_z_m: f("stand.obstacle_min_z_m")?,
                corridor_half_width_m: f("stand.corridor_half_width_m")?,
                max_step_m: f("stand.max_step_m")?,
                depth_stride_px: i("stand.depth_stride_px")? as u32,
                self_radius_m: f("stand.self_radius_m")?,
                leg_posture_cost: f("stand.leg_posture_cost")?,
                pelvis_height_cost: f("stand.pelvis_height_cost")?,
                head_position_cost: f("stand.head_position_cost")?,
                max_waist_pitch_rad: f("stand.max_waist_pitch_rad")?,
                crouch: b("stand.crouch")?,
            },
            urdf_path: s("urdf_path")?,
            world_frame: s("world_frame")?,
            camera_frame: s("camera_frame")?,
            depth_window_px: i("depth_window_px")? as u32,
            depth_min_m: f("depth_min_m")?,
            depth_max_m: f("depth_max_m")?,
            approach_s: f("approach_s")?,
            approach_max_speed_m_s: f("approach_max_speed_m_s")?,
            approach_clearance_m: f("approach_clearance_m")?,
            approach_pullback_m: f("approach_pullback_m")?,
            touch_offset_z_m: f("touch_offset_z_m")?,
            high_goal_min_z_m: f("high_goal_min_z_m")?,
            high_goal_standoff_m: f("high_goal_standoff_m")?,
            high_goal_lift_m: f("high_goal_lift_m")?,
            high_goal_approach_m: f("high_goal_approach_m")?,
            tuck_offset_m: [f("tuck.x_m")?, f("tuck.y_m")?, f("tuck.z_m")?],
            tuck_s: f("tuck_s")?,
            rate_hz: f("rate_hz")?,
            replan_distance_m: f("replan_distance_m")?,
            reach_tolerance_m: f("reach_tolerance_m")?,
            max_foot_drift_m: f("max_foot_drift_m")?,
            state_timeout_s: f("state_timeout_s")?,
            depth_timeout_s: f("depth_timeout_s")?,
            image_queue_depth: i("image_queue_depth")? as usize,
            ik: IkParams {
                hand_position_cost: f("ik.hand_position_cost")?,
                hand_orientation_cost: f("ik.hand_orientation_cost")?,
                foot_position_cost: f("ik.foot_position_cost")?,
                foot_orientation_cost: f("ik.foot_orientation_cost")?,
                pelvis_orientation_cost: f("ik.pelvis_orientation_cost")?,
                torso_orientation_cost: f("ik.torso_orientation_cost")?,
                com_cost: f("ik.com_cost")?,
                posture_cost: f("ik.posture_cost")?,
                lm_damping: f("ik.lm_damping")?,
                damping: f("ik.damping")?,
                max_iterations: i("ik.max_iterations")? as usize,
                position_tolerance_m: f("ik.position_tolerance_m")?,
                collision_avoidance: b("ik.collision_avoidance")?,
                other_hand_position_cost: f("ik.other_hand_position_cost")?,
                head_position_cost: f("ik.head_position_cost")?,
            },
        };
        params.validate()?;
        Ok(params)
    }

    /// The rules between parameters.
    pub fn validate(&self) -> Result<(), ParamError> {
        if self.depth_window_px.is_multiple_of(2) {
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
        if self.ik.position_tolerance_m > self.reach_tolerance_m {
            return Err(param_err(
                "ik.position_tolerance_m",
                format!(
                    "{} must not exceed reach_tolerance_m {}",
                    self.ik.position_tolerance_m, self.reach_tolerance_m
                ),
            ));
        }
        if self.world_frame.is_empty() {
            return Err(param_err("world_frame", "must not be empty"));
        }
        Ok(())
    }
}
