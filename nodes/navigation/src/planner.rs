//! The `geometric` navigation backend: T future eye poses towards the goal.
//!
//! Candidate walking directions around the goal bearing are rolled out at the commanded speed; a
//! direction whose path comes closer to an obstacle than the robot radius is infeasible, the rest are
//! scored by how far they deviate from the bearing and how close they pass obstacles. The eye keeps
//! turning towards the goal (yaw-rate limited) whatever the walking direction, so the goal stays in view.
//! Speed is the robot's limit far from the goal and falls linearly to zero at `stop_distance_m`.

use crate::obstacles::ObstacleMap;
use crate::route::{plan_route_on, point_along, Clearances, RouteConfig, RouteMap};
use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector2, Vector3};

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Poses in a plan (T).
    pub horizon: usize,
    /// Time between consecutive plan poses (s).
    pub step_s: f64,
    /// Walking speed limit (m/s). The paper found the G1 about 7× slower than a person walking.
    pub max_speed_m_s: f64,
    /// Turning rate limit of the eye (rad/s).
    pub max_yaw_rate_rad_s: f64,
    /// Horizontal distance from the goal where walking stops (m).
    pub stop_distance_m: f64,
    /// Goals at least this high (world z, the floor at 0) are reached with the arm raised, whose
    /// horizontal reach is short: walking stops at `high_goal_stop_distance_m` instead (m).
    pub high_goal_min_z_m: f64,
    /// Horizontal eye–goal distance where walking stops for a high goal (m). From 0.45 m a high
    /// shelf's ball was 0.05–0.06 m beyond the arm in 3 of 5 simulated trials.
    pub high_goal_stop_distance_m: f64,
    /// Distance over which the speed ramps down before `stop_distance_m` (m).
    pub slow_down_distance_m: f64,
    /// Radius of the robot's footprint (m).
    pub robot_radius_m: f64,
    /// Extra distance to obstacles that is scored as uncomfortable (m).
    pub comfort_clearance_m: f64,
    /// Candidate walking directions, spread over ±`max_deviation_rad` around the bearing.
    pub candidates: usize,
    pub max_deviation_rad: f64,
    /// Obstacles this close to the goal belong to what holds it (a shelf, a stool) and are not avoided (m).
    pub goal_support_radius_m: f64,
    /// The eye never walks closer than this to those support obstacles (m): the walk stops short of
    /// `stop_distance_m` where the support comes first (a table leg at the corner it approaches, the
    /// front of a counter whose goal was placed too far). The toes are about 0.06 m ahead of the eye.
    pub support_clearance_m: f64,
    /// Cost weights.
    pub deviation_weight: f64,
    pub clearance_weight: f64,
    /// With the goal's position known, walk a route searched on the obstacle map (around what lies
    /// between, to the roomiest place within reach) instead of bending the straight line.
    pub route: RouteConfig,
    /// On a route, the walk has arrived when the eye is within the stopping distance and at most
    /// this far from the route's end (m): the end moves a little with every new depth image.
    pub arrive_tolerance_m: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            horizon: 10,
            step_s: 0.3,
            max_speed_m_s: 0.3,
            max_yaw_rate_rad_s: 0.6,
            stop_distance_m: 0.45,
            high_goal_min_z_m: 1.2,
            high_goal_stop_distance_m: 0.3,
            slow_down_distance_m: 0.8,
            robot_radius_m: 0.28,
            comfort_clearance_m: 0.25,
            candidates: 41,
            max_deviation_rad: 1.3,
            goal_support_radius_m: 0.45,
            support_clearance_m: 0.15,
            deviation_weight: 1.0,
            clearance_weight: 4.0,
            route: RouteConfig::default(),
            arrive_tolerance_m: 0.1,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PlanStatus {
    /// Walking towards the goal.
    Moving,
    /// Within `stop_distance_m`: only turning towards the goal.
    Arrived,
    /// No direction is free of obstacles: standing, turning towards the goal.
    Blocked,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Future eye poses (the `nav_camera_link` frame, x forward) in world, one per `step_s`.
    pub poses: Vec<Isometry3<f64>>,
    pub speed_m_s: f64,
    /// Walking direction minus bearing (rad).
    pub deviation_rad: f64,
    pub status: PlanStatus,
    /// The length of the route walked (m); `None` when the plan bends the straight line instead
    /// (the goal's distance unknown, the route search off or without a route).
    pub route_length_m: Option<f64>,
    /// The whole route from the eye to the approach point (world, m); empty without a route.
    pub route: Vec<Point2<f64>>,
}

/// What the planner knows about the goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalInfo {
    /// Unit horizontal direction from the eye to the goal (world).
    pub bearing: Vector2<f64>,
    /// Horizontal distance (m), when known.
    pub distance_m: Option<f64>,
    /// The goal's height (world z, m), when known.
    pub height_m: Option<f64>,
}

fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let x = q * Vector3::x();
    x.y.atan2(x.x)
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// Resolution of the walk's check against the goal's support (m).
const SUPPORT_STEP_M: f64 = 0.02;

pub struct GeometricPlanner {
    pub config: PlannerConfig,
    /// Where the carried hands ride relative to the eye (x ahead, y left; m), kept clear of
    /// obstacles by the route ([`RouteConfig::hand_clearance_m`]).
    pub carried_hands_in_eye_m: [Vector2<f64>; 2],
    /// How far the lower carried hand rides below the eye (m): obstacles whose top stays
    /// [`RouteConfig::hand_clearance_m`] below it pass under the hands.
    pub carried_hands_below_eye_m: f64,
}

impl GeometricPlanner {
    pub fn new(config: PlannerConfig) -> Self {
        GeometricPlanner {
            config,
            carried_hands_in_eye_m: [Vector2::zeros(); 2],
            carried_hands_below_eye_m: 0.0,
        }
    }

    /// Declares where the carried hands ride relative to the eye (x ahead, y left, z up; m).
    pub fn with_carried_hands(mut self, hands_in_eye_m: [Vector3<f64>; 2]) -> Self {
        self.carried_hands_in_eye_m = hands_in_eye_m.map(|h| h.xy());
        self.carried_hands_below_eye_m = hands_in_eye_m
            .iter()
            .map(|h| -h.z)
            .fold(f64::NEG_INFINITY, f64::max);
        self
    }

    /// Where walking stops for `goal`: `stop_distance_m`, or `high_goal_stop_distance_m` for a goal
    /// known to be at least `high_goal_min_z_m` high.
    pub fn stop_distance_for(&self, goal: &GoalInfo) -> f64 {
        let c = &self.config;
        match goal.height_m {
            Some(z) if z >= c.high_goal_min_z_m => c.high_goal_stop_distance_m,
            _ => c.stop_distance_m,
        }
    }

    fn speed_for(&self, goal: &GoalInfo) -> f64 {
        let c = &self.config;
        match goal.distance_m {
            None => c.max_speed_m_s,
            Some(d) => {
                c.max_speed_m_s
                    * ((d - self.stop_distance_for(goal)) / c.slow_down_distance_m.max(1e-6))
                        .clamp(0.0, 1.0)
            }
        }
    }

    /// Plans from the current eye pose: along a route on the obstacle map when the goal's position
    /// is known and a route exists, else by bending the straight line ([`Self::plan_rollout`]).
    pub fn plan(&self, eye: &Isometry3<f64>, goal: &GoalInfo, obstacles: &ObstacleMap) -> Plan {
        self.plan_on_route(eye, goal, obstacles)
            .unwrap_or_else(|| self.plan_rollout(eye, goal, obstacles))
    }

    /// The eye poses of a walk along `path` (from the eye) for `walk_m` at `speed`, turning
    /// towards the goal (its position when known, else the bearing) within the yaw-rate limit.
    fn poses_along(
        &self,
        eye: &Isometry3<f64>,
        path: &[Point2<f64>],
        walk_m: f64,
        speed: f64,
        goal_xy: Option<Point2<f64>>,
        bearing: f64,
    ) -> Vec<Isometry3<f64>> {
        let c = &self.config;
        let height = eye.translation.z;
        let mut poses = Vec::with_capacity(c.horizon);
        let mut yaw = yaw_of(&eye.rotation);
        for s in 1..=c.horizon {
            let walked = (s as f64 * speed * c.step_s).min(walk_m);
            let p = point_along(path, walked);
            let face = match goal_xy {
                Some(g) if (g - p).norm() > 1e-3 => (g.y - p.y).atan2(g.x - p.x),
                _ => bearing,
            };
            let max_turn = c.max_yaw_rate_rad_s * c.step_s;
            yaw = wrap(yaw + wrap(face - yaw).clamp(-max_turn, max_turn));
            poses.push(Isometry3::from_parts(
                Translation3::new(p.x, p.y, height),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            ));
        }
        poses
    }

    /// The walk along a route searched on the obstacle map ([`crate::route`]), or `None` without
    /// the goal's distance or without a route.
    fn plan_on_route(
        &self,
        eye: &Isometry3<f64>,
        goal: &GoalInfo,
        obstacles: &ObstacleMap,
    ) -> Option<Plan> {
        let c = &self.config;
        if !c.route.enabled {
            return None;
        }
        let distance_m = goal.distance_m?;
        let start = Point2::new(eye.translation.x, eye.translation.y);
        let goal_xy = start + goal.bearing * distance_m;
        let stop_distance_m = self.stop_distance_for(goal);
        // The goal's support (obstacles near the goal), the others, and what meets the carried
        // hands: obstacles whose top comes within hand_clearance_m of the lowest hand's height
        // (the rest pass under them), except the support's edge next to the goal, where the hands
        // end the walk, under or over it. Farther out are the support's corners and legs
        // (kitchen_l2_table_mid: a wrist against the corner leg of the goal's table).
        let hand_min_top_z_m =
            eye.translation.z - self.carried_hands_below_eye_m - c.route.hand_clearance_m;
        // Only the support is ever exempt, however large hand_support_radius_m is set.
        let hand_exempt_radius_m = c.route.hand_support_radius_m.min(c.goal_support_radius_m);
        let (mut others, mut support, mut hand_obstacles) = (Vec::new(), Vec::new(), Vec::new());
        for (o, top_z_m) in obstacles.points_with_tops() {
            let from_goal_m = (o - goal_xy).norm();
            if top_z_m >= hand_min_top_z_m && from_goal_m > hand_exempt_radius_m {
                hand_obstacles.push(o);
            }
            if from_goal_m <= c.goal_support_radius_m {
                support.push(o);
            } else {
                others.push(o);
            }
        }
        let route = plan_route_on(
            &c.route,
            &Clearances {
                robot_radius_m: c.robot_radius_m,
                support_clearance_m: c.support_clearance_m,
                comfort_clearance_m: c.comfort_clearance_m,
                carried_hands_in_eye_m: self.carried_hands_in_eye_m,
            },
            start,
            goal_xy,
            stop_distance_m,
            &RouteMap {
                obstacles: &others,
                support: &support,
                hand_obstacles: &hand_obstacles,
                seen: &|p| obstacles.is_seen(p),
            },
        )?;
        let remaining_m = route.length_m;
        let arrived = (distance_m <= stop_distance_m && remaining_m <= c.arrive_tolerance_m)
            || remaining_m < SUPPORT_STEP_M;
        let speed = if arrived {
            0.0
        } else {
            c.max_speed_m_s * (remaining_m / c.slow_down_distance_m.max(1e-6)).clamp(0.0, 1.0)
        };
        let bearing = goal.bearing.y.atan2(goal.bearing.x);
        let first = route
            .points
            .get(1)
            .map(|p| p - start)
            .filter(|v| v.norm() > 1e-9)
            .map(|v| v.y.atan2(v.x))
            .unwrap_or(bearing);
        Some(Plan {
            poses: self.poses_along(
                eye,
                &route.points,
                remaining_m,
                speed,
                Some(goal_xy),
                bearing,
            ),
            speed_m_s: speed,
            deviation_rad: wrap(first - bearing),
            status: if arrived {
                PlanStatus::Arrived
            } else {
                PlanStatus::Moving
            },
            route_length_m: Some(remaining_m),
            route: route.points,
        })
    }

    /// Plans by rolling out directions around the goal's bearing (no route: the goal's distance
    /// unknown, or the map offers none).
    pub fn plan_rollout(
        &self,
        eye: &Isometry3<f64>,
        goal: &GoalInfo,
        obstacles: &ObstacleMap,
    ) -> Plan {
        let c = &self.config;
        let start = Point2::new(eye.translation.x, eye.translation.y);
        let bearing = goal.bearing.y.atan2(goal.bearing.x);
        let goal_xy = goal.distance_m.map(|d| start + goal.bearing * d);
        let ignore = goal_xy.as_ref().map(|g| (g, c.goal_support_radius_m));
        let mut speed = self.speed_for(goal);
        // Never plan to walk past the stopping point.
        let stop_distance_m = self.stop_distance_for(goal);
        let walk_limit = goal
            .distance_m
            .map(|d| (d - stop_distance_m).max(0.0))
            .unwrap_or(f64::INFINITY);

        // Only obstacles that a candidate path can come near matter (and cost): the ones within the
        // walk plus the scored clearance of the start, minus those that hold the goal.
        let reach_m = (speed * c.step_s * c.horizon as f64).min(walk_limit)
            + c.robot_radius_m
            + c.comfort_clearance_m;
        let (near, support): (Vec<Point2<f64>>, Vec<Point2<f64>>) = obstacles
            .points()
            .filter(|o| (o - start).norm() <= reach_m)
            .partition(|o| ignore.map(|(g, r)| (o - g).norm() > r).unwrap_or(true));
        let nearest = |points: &[Point2<f64>], p: &Point2<f64>| {
            points
                .iter()
                .map(|o| (o - p).norm_squared())
                .fold(f64::INFINITY, f64::min)
                .sqrt()
        };
        let clearance = |p: &Point2<f64>| nearest(&near, p);
        // How far the eye may walk along `unit` before it comes within support_clearance_m of
        // the goal's support.
        let support_limit = |unit: &Vector2<f64>| -> f64 {
            if support.is_empty() || !walk_limit.is_finite() {
                return walk_limit;
            }
            let mut walked = 0.0;
            while walked < walk_limit {
                let next = (walked + SUPPORT_STEP_M).min(walk_limit);
                if nearest(&support, &(start + unit * next)) < c.support_clearance_m {
                    return walked;
                }
                walked = next;
            }
            walk_limit
        };
        let mut best: Option<(f64, f64)> = None; // (cost, direction)
        if speed > 0.0 {
            for k in 0..c.candidates.max(1) {
                let f = if c.candidates > 1 {
                    k as f64 / (c.candidates - 1) as f64 * 2.0 - 1.0
                } else {
                    0.0
                };
                let deviation = f * c.max_deviation_rad;
                let dir = bearing + deviation;
                let step = Vector2::new(dir.cos(), dir.sin()) * speed * c.step_s;
                let mut min_clear = f64::INFINITY;
                for s in 1..=c.horizon {
                    let walked = (s as f64 * step.norm()).min(walk_limit);
                    let p = start + step.normalize() * walked;
                    min_clear = min_clear.min(clearance(&p));
                }
                if min_clear < c.robot_radius_m {
                    continue;
                }
                let discomfort = (c.robot_radius_m + c.comfort_clearance_m - min_clear).max(0.0);
                let cost = c.deviation_weight * deviation.abs() + c.clearance_weight * discomfort;
                if best.map(|(b, _)| cost < b).unwrap_or(true) {
                    best = Some((cost, dir));
                }
            }
        }
        let status = match (speed > 0.0, best) {
            (false, _) => PlanStatus::Arrived,
            (true, None) => PlanStatus::Blocked,
            (true, Some(_)) => PlanStatus::Moving,
        };
        let direction = best.map(|(_, d)| d).unwrap_or(bearing);
        let unit = Vector2::new(direction.cos(), direction.sin());
        let walk_limit = support_limit(&unit);
        let status = if status == PlanStatus::Moving && walk_limit < SUPPORT_STEP_M {
            PlanStatus::Arrived
        } else {
            status
        };
        if status != PlanStatus::Moving {
            speed = 0.0;
        }

        let path = [start, start + unit * walk_limit.min(1e6)];
        Plan {
            poses: self.poses_along(eye, &path, walk_limit, speed, goal_xy, bearing),
            speed_m_s: speed,
            deviation_rad: wrap(direction - bearing),
            status,
            route_length_m: None,
            route: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::obstacles::ObstacleConfig;

    fn eye() -> Isometry3<f64> {
        Isometry3::translation(0.0, 0.0, 1.25)
    }

    #[test]
    fn walks_straight_to_a_visible_goal_and_slows_down() {
        let p = GeometricPlanner::new(PlannerConfig::default());
        let map = ObstacleMap::new(ObstacleConfig::default());
        let far = p.plan(
            &eye(),
            &GoalInfo {
                bearing: Vector2::x(),
                distance_m: Some(5.0),
                height_m: None,
            },
            &map,
        );
        assert_eq!(far.status, PlanStatus::Moving);
        assert_eq!(far.poses.len(), 10);
        let last = far.poses.last().unwrap();
        assert!(
            (last.translation.x - 0.3 * 0.3 * 10.0).abs() < 1e-9 && last.translation.y.abs() < 1e-9
        );
        assert!((last.translation.z - 1.25).abs() < 1e-12, "eye height kept");
        let near = p.plan(
            &eye(),
            &GoalInfo {
                bearing: Vector2::x(),
                distance_m: Some(0.85),
                height_m: None,
            },
            &map,
        );
        assert!(near.speed_m_s < far.speed_m_s && near.speed_m_s > 0.0);
        // Never past the stopping point.
        assert!(near
            .poses
            .iter()
            .all(|q| q.translation.x <= 0.85 - 0.45 + 1e-9));
        let there = p.plan(
            &eye(),
            &GoalInfo {
                bearing: Vector2::x(),
                distance_m: Some(0.4),
                height_m: None,
            },
            &map,
        );
        assert_eq!(there.status, PlanStatus::Arrived);
    }

    #[test]
    fn a_high_goal_is_walked_closer_to_than_a_low_one() {
        let p = GeometricPlanner::new(PlannerConfig::default());
        let c = &p.config;
        let map = ObstacleMap::new(ObstacleConfig::default());
        let goal = |height_m: Option<f64>| GoalInfo {
            bearing: Vector2::x(),
            distance_m: Some(0.4),
            height_m,
        };
        // 0.4 m from a table top: there. From a high shelf's board: not yet.
        let low = p.plan(&eye(), &goal(Some(0.8)), &map);
        assert_eq!(low.status, PlanStatus::Arrived);
        let unknown = p.plan(&eye(), &goal(None), &map);
        assert_eq!(unknown.status, PlanStatus::Arrived);
        let high = p.plan(&eye(), &goal(Some(1.45)), &map);
        assert_eq!(high.status, PlanStatus::Moving);
        let last = high.poses.last().unwrap().translation.x;
        assert!(
            (last - (0.4 - c.high_goal_stop_distance_m)).abs() < 1e-9,
            "walks to {} m from the goal, not {last}",
            c.high_goal_stop_distance_m
        );
    }

    #[test]
    fn steers_around_an_obstacle_and_keeps_facing_the_goal() {
        let p = GeometricPlanner::new(PlannerConfig::default());
        let mut map = ObstacleMap::new(ObstacleConfig::default());
        for k in -6..=6 {
            map.add_point(Point2::new(0.6, 0.05 * k as f64), 0.0);
        }
        let goal = GoalInfo {
            bearing: Vector2::x(),
            distance_m: Some(4.0),
            height_m: None,
        };
        let plan = p.plan(&eye(), &goal, &map);
        assert_eq!(plan.status, PlanStatus::Moving);
        assert!(plan.deviation_rad.abs() > 0.2, "{}", plan.deviation_rad);
        for q in &plan.poses {
            assert!(map.clearance(&Point2::new(q.translation.x, q.translation.y), None) >= 0.28);
            // Facing the goal within the yaw-rate limits.
            let g = Point2::new(4.0, 0.0);
            let face = (g.y - q.translation.y).atan2(g.x - q.translation.x);
            assert!(wrap(face - yaw_of(&q.rotation)).abs() < 0.2);
        }
    }

    #[test]
    fn with_the_goal_placed_it_walks_a_route_around_what_lies_between() {
        let p = GeometricPlanner::new(PlannerConfig::default());
        // A counter 1.6 m wide across the straight line, the goal 0.2 m behind its far edge: the
        // rollout would walk into the counter's front and stop; the route goes round its end.
        let mut map = ObstacleMap::new(ObstacleConfig::default());
        for i in 0..16 {
            for k in -10..22 {
                map.add_point(Point2::new(1.0 + 0.05 * i as f64, 0.05 * k as f64), 0.0);
            }
        }
        let goal = GoalInfo {
            bearing: Vector2::x(),
            distance_m: Some(2.0),
            height_m: Some(0.9),
        };
        let plan = p.plan(&eye(), &goal, &map);
        assert_eq!(plan.status, PlanStatus::Moving);
        let route_m = plan.route_length_m.expect("a route");
        assert!(route_m > 2.0, "{route_m}");
        // Round the nearer (south, y < -0.5) end, keeping the robot's radius from the counter.
        assert!(plan.deviation_rad < -0.3, "{}", plan.deviation_rad);
        for q in &plan.poses {
            let xy = Point2::new(q.translation.x, q.translation.y);
            assert!(map.clearance(&xy, None) >= p.config.robot_radius_m - 1e-6);
        }
        // Without the goal's distance there is nothing to route to: the rollout's straight walk.
        let unknown = p.plan(
            &eye(),
            &GoalInfo {
                distance_m: None,
                height_m: None,
                ..goal
            },
            &map,
        );
        assert_eq!(unknown.route_length_m, None);
    }

    #[test]
    fn a_wall_all_around_blocks() {
        let p = GeometricPlanner::new(PlannerConfig::default());
        let mut map = ObstacleMap::new(ObstacleConfig::default());
        for k in 0..72 {
            let a = k as f64 * 5f64.to_radians();
            map.add_point(Point2::new(0.35 * a.cos(), 0.35 * a.sin()), 0.0);
        }
        let plan = p.plan(
            &eye(),
            &GoalInfo {
                bearing: Vector2::y(),
                distance_m: None,
                height_m: None,
            },
            &map,
        );
        assert_eq!(plan.status, PlanStatus::Blocked);
        assert_eq!(plan.speed_m_s, 0.0);
        // Turning towards the goal in place, rate limited.
        let yaw = yaw_of(&plan.poses[0].rotation);
        assert!((yaw - 0.6 * 0.3).abs() < 1e-9);
    }

    #[test]
    fn the_carried_hands_pass_over_low_obstacles_but_not_beside_tall_ones() {
        // Two walls across the way with a 0.65 m gap (cell centres), the goal beyond it at an
        // angle: the eye fits through the gap's middle, but its right hand swings within 0.2 m of
        // the south wall's end. Walls of a low stool's height (0.35 m) pass under the hands (0.6 m
        // below the 1.25 m eye, kept 0.2 m clear): the route goes through the gap. Walls of a
        // counter's height (0.9 m) would come near a hand: it goes round them.
        let planner = GeometricPlanner::new(PlannerConfig {
            route: RouteConfig {
                hand_clearance_m: 0.2,
                ..RouteConfig::default()
            },
            ..PlannerConfig::default()
        })
        .with_carried_hands([
            Vector3::new(0.16, 0.15, -0.6),
            Vector3::new(0.16, -0.15, -0.6),
        ]);
        let goal_xy = Point2::new(1.6, -0.4);
        let goal = GoalInfo {
            bearing: goal_xy.coords.normalize(),
            distance_m: Some(goal_xy.coords.norm()),
            height_m: None,
        };
        let route_with_walls_of = |top_z_m: f64| {
            let mut map = ObstacleMap::new(ObstacleConfig::default());
            for x in [0.975, 1.025] {
                for k in 0..18 {
                    map.add_point_with_top(Point2::new(x, -0.025 - 0.05 * k as f64), top_z_m, 0.0);
                }
                for k in 0..29 {
                    map.add_point_with_top(Point2::new(x, 0.625 + 0.05 * k as f64), top_z_m, 0.0);
                }
            }
            let plan = planner.plan(&eye(), &goal, &map);
            assert!(plan.route_length_m.is_some(), "{top_z_m}: no route");
            plan.route
        };
        let through_the_gap =
            |route: &[Point2<f64>]| route.iter().all(|p| p.y > -0.875 && p.y < 2.0);
        let low = route_with_walls_of(0.35);
        assert!(through_the_gap(&low), "{low:?}");
        let tall = route_with_walls_of(0.9);
        assert!(!through_the_gap(&tall), "{tall:?}");
    }

    #[test]
    fn the_carried_hands_keep_clear_of_the_corners_of_the_goals_table() {
        // kitchen_l2_table_mid: a 0.7 m table (top 0.75 m, above the hands carried 0.56 m below
        // the 1.23 m eye), the goal 0.21 m from its north edge, a stool north of it between the
        // table and the robot. The roomy places to stand are off the table's north-west corner,
        // and standing there put the right wrist against the corner leg. The hands may come to the
        // table's edge next to the goal, not to its corners.
        let hands = [
            Vector3::new(0.22, 0.15, -0.56),
            Vector3::new(0.22, -0.15, -0.56),
        ];
        let planner = |hand_support_radius_m: f64| {
            GeometricPlanner::new(PlannerConfig {
                route: RouteConfig {
                    hand_support_radius_m,
                    ..RouteConfig::default()
                },
                ..PlannerConfig::default()
            })
            .with_carried_hands(hands)
        };
        let mut map = ObstacleMap::new(ObstacleConfig::default());
        let mut table = Vec::new();
        // The cells the camera mapped (kitchen_l2_table_mid's map when the wrist touched).
        for i in 0..15 {
            for j in 0..15 {
                let p = Point2::new(1.925 + 0.05 * i as f64, -0.825 + 0.05 * j as f64);
                map.add_point_with_top(p, 0.75, 0.0);
                table.push(p);
            }
        }
        for i in 0..8 {
            for j in 0..8 {
                let p = Point2::new(2.225 + 0.05 * i as f64, 0.425 + 0.05 * j as f64);
                map.add_point_with_top(p, 0.45, 0.0);
            }
        }
        map.add_point_with_top(Point2::new(2.275, 0.375), 0.45, 0.0);
        let eye = Isometry3::from_parts(
            nalgebra::Translation3::new(2.34, 1.2, 1.23),
            UnitQuaternion::from_euler_angles(0.0, 0.0, -101.5f64.to_radians()),
        );
        let goal_xy = Point2::new(2.26, -0.36);
        let to_goal = goal_xy - Point2::from(eye.translation.vector.xy());
        let goal = GoalInfo {
            bearing: to_goal.normalize(),
            distance_m: Some(to_goal.norm()),
            height_m: Some(0.8),
        };
        // The nearest the carried hands come, facing the goal, to the table's cells farther than
        // 0.35 m from the goal (its corners), anywhere along the route.
        let corner_gap = |radius_m: f64| {
            let plan = planner(radius_m).plan(&eye, &goal, &map);
            assert!(!plan.route.is_empty(), "a route");
            let mut nearest = f64::INFINITY;
            for w in plan.route.windows(2) {
                for k in 0..=10 {
                    let at = w[0] + (w[1] - w[0]) * (k as f64 / 10.0);
                    let ahead = (goal_xy - at).normalize();
                    let left = Vector2::new(-ahead.y, ahead.x);
                    for h in &hands {
                        let hand = at + ahead * h.x + left * h.y;
                        for p in table.iter().filter(|p| (*p - goal_xy).norm() > 0.35) {
                            nearest = nearest.min((p - hand).norm());
                        }
                    }
                }
            }
            nearest
        };
        let kept = corner_gap(0.35);
        assert!(kept >= 0.08 - 1e-6, "{kept}");
        // The whole support exempt: a hand stands at the corner.
        let careless = corner_gap(10.0);
        assert!(careless < 0.06, "{careless}");
    }

    #[test]
    fn the_walk_stops_short_of_the_goal_support_it_would_touch() {
        let p = GeometricPlanner::new(PlannerConfig::default());
        let c = &p.config;
        // The goal 1.0 m ahead, on a support whose near edge (a table leg, a counter front placed
        // too far) is 0.4 m before the goal: within goal_support_radius_m, so not avoided, but the
        // eye stops support_clearance_m before it instead of at stop_distance_m from the goal.
        let goal = GoalInfo {
            bearing: Vector2::x(),
            distance_m: Some(1.0),
            height_m: None,
        };
        let free = p.plan(&eye(), &goal, &ObstacleMap::new(ObstacleConfig::default()));
        let free_walk = free.poses.last().unwrap().translation.x;
        assert!(
            (free_walk - (1.0 - c.stop_distance_m)).abs() < 1e-9,
            "{free_walk}"
        );
        let mut map = ObstacleMap::new(ObstacleConfig::default());
        // A counter whose front (cell centres at x = 0.625) is 0.375 m before the goal, 2.4 m wide:
        // the front's middle is within goal_support_radius_m of the goal.
        for i in 0..18 {
            for k in -24..24 {
                map.add_point(
                    Point2::new(0.61 + 0.05 * i as f64, 0.05 * k as f64 + 0.01),
                    0.0,
                );
            }
        }
        let plan = p.plan(&eye(), &goal, &map);
        let walked = plan.poses.last().unwrap().translation.x;
        assert!(walked < free_walk, "{walked}");
        let gap = 0.625 - walked;
        assert!(
            gap >= c.support_clearance_m - 0.03
                && gap <= c.support_clearance_m + SUPPORT_STEP_M + 0.03,
            "eye {gap} m from the support"
        );
        // Already that close: it stays.
        let closer = Isometry3::translation(0.46, 0.0, 1.25);
        let goal_close = GoalInfo {
            bearing: Vector2::x(),
            distance_m: Some(1.0 - 0.46),
            height_m: None,
        };
        let stay = p.plan(&closer, &goal_close, &map);
        assert_eq!(stay.status, PlanStatus::Arrived);
        assert_eq!(stay.speed_m_s, 0.0);
    }
}
