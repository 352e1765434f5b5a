//! A route to the goal over the obstacle map, for the `geometric` backend.
//!
//! The local rollout of [`crate::planner`] only bends the straight line to the goal, so it never walks
//! around an island whose far side holds the goal, and it arrives at a shelf at whatever angle it came
//! from, its legs and elbows against the side panel. This module searches the obstacle map instead: a
//! grid over the start, the goal and a margin; a cell is free when the eye there keeps `robot_radius_m`
//! from every obstacle and `support_clearance_m` from the goal's support (the obstacles within
//! `goal_support_radius_m` of the goal, which the robot must come close to); walking costs its length
//! plus a penalty for passing closer than the comfortable clearance. The route ends at an *approach
//! cell*, a free cell within the stopping distance of the goal, whose own discomfort is charged too, so
//! of the places the arm could reach from the search takes the one with the most room around the body
//! (in front of a shelf rather than beside its panel) unless that costs much more walking.
//!
//! The search is A* (the `pathfinding` crate) with one virtual node after every approach cell, so the
//! approach cell's charge is part of the optimum. The grid route is then shortened by line of sight
//! (never passing closer to an obstacle than the grid route did).

use nalgebra::{Point2, Vector2};
use pathfinding::prelude::{astar, bfs_reach};

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RouteConfig {
    /// Search on the map at all; off, the planner only bends the straight line (the rollout).
    pub enabled: bool,
    /// Grid resolution (m).
    pub cell_m: f64,
    /// The grid covers the box around the start and the goal plus this much on every side (m):
    /// room to walk around what lies between them.
    pub margin_m: f64,
    /// Cost of walking past an obstacle closer than comfortable: metres of route per metre walked
    /// and per metre of missing clearance.
    pub clearance_weight: f64,
    /// Cost of an approach cell closer to an obstacle than comfortable: metres of route per metre of
    /// missing clearance. Large: a few extra steps to stand square in front of a shelf are worth it.
    pub approach_clearance_weight: f64,
    /// Walking over ground the depth camera has not seen costs this much more per metre (×(1 +
    /// factor)): the camera looks where the eye looks, at the goal, so a route through unseen ground
    /// may pass an obstacle nobody saw (a counter behind the robot's shoulder).
    pub unseen_cost_factor: f64,
    /// Standing on ground the depth camera never saw costs this much (m of route): beside a goal on
    /// furniture it is as often the support's own top (an island's far half, hidden behind the face
    /// the camera saw) as floor.
    pub unseen_approach_cost_m: f64,
    /// When the camera saw no ground to stand on within the stopping distance, the seen ground
    /// nearest the goal, up to this much further out (m), is a place to stand too (at the unseen
    /// places' `unseen_approach_cost_m`, it usually wins): a goal on an island whose near side the
    /// camera never saw is reached for from the side it did see. Beyond it the walk goes on towards
    /// the goal, whose surroundings come into view on the way. With the stopping distance it stays
    /// within what the arbiter hands over to reaching from (`stalled_reach_distance_m`).
    pub seen_approach_extra_m: f64,
    /// The goal's support may come as close as `support_clearance_m` only within this angle of the
    /// direction to the goal (rad); beside and behind the robot it is kept `robot_radius_m` away like
    /// any obstacle (a shelf's side panel next to the hips, a cabinet's corner at the carried hand).
    pub support_front_half_angle_rad: f64,
    /// The carried hands (`Clearances::carried_hands_in_eye_m`) keep at least this far from the
    /// obstacles that do not hold the goal (m): they ride 0.22 m from the eye, ahead and to the
    /// sides, so the eye's `robot_radius_m` leaves them 0.06 m, less than a mapped cell's offset
    /// from the real edge (up to 0.035 m) plus the wrist's own size; a table's corner passed on
    /// the way touched a wrist.
    pub hand_clearance_m: f64,
    /// Of the goal's support only what lies within this of the goal is exempt from
    /// `hand_clearance_m` (m): the edge the hands end the walk at (0.2–0.25 m before a goal on a
    /// table or counter, the hands ±0.15 m to the sides). Its corners and legs, farther out, are
    /// kept clear like any obstacle.
    pub hand_support_radius_m: f64,
}

impl Default for RouteConfig {
    fn default() -> Self {
        RouteConfig {
            enabled: true,
            cell_m: 0.05,
            margin_m: 1.0,
            clearance_weight: 4.0,
            approach_clearance_weight: 12.0,
            unseen_cost_factor: 2.0,
            unseen_approach_cost_m: 3.0,
            seen_approach_extra_m: 0.3,
            support_front_half_angle_rad: 0.8,
            hand_clearance_m: 0.08,
            hand_support_radius_m: 0.35,
        }
    }
}

/// Clearances the route keeps, from the planner's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearances {
    /// From obstacles that do not hold the goal (m).
    pub robot_radius_m: f64,
    /// From the goal's support (m).
    pub support_clearance_m: f64,
    /// Clearance beyond `robot_radius_m` that still counts as uncomfortable (m).
    pub comfort_clearance_m: f64,
    /// Where the carried hands ride, horizontally, relative to an eye facing the goal (m; x ahead,
    /// y to the left). Zero: no check beyond `robot_radius_m`.
    pub carried_hands_in_eye_m: [Vector2<f64>; 2],
}

/// A route from the start to an approach cell.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// Polyline in world, from the start to the approach point.
    pub points: Vec<Point2<f64>>,
    /// Its length (m).
    pub length_m: f64,
    /// Where it ends: the eye stands there to reach.
    pub approach: Point2<f64>,
    /// The eye at the approach point is this much closer to an obstacle than comfortable (m).
    pub approach_discomfort_m: f64,
}

/// Route costs are integers (A* needs an ordered cost) in units of 0.1 mm.
const COST_PER_M: f64 = 1e4;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Node {
    Cell(i32, i32),
    /// Reached from an approach cell: the end of every route.
    Arrived,
}

/// The search grid with, per cell, the effective clearance of an eye standing there.
struct Grid {
    origin: Point2<f64>,
    cell_m: f64,
    nx: i32,
    ny: i32,
    /// min(distance to non-support, distance to support + (robot radius − support clearance)),
    /// capped: free ⇔ ≥ robot_radius_m.
    clearance: Vec<f64>,
}

impl Grid {
    fn centre(&self, i: i32, j: i32) -> Point2<f64> {
        Point2::new(
            self.origin.x + (i as f64 + 0.5) * self.cell_m,
            self.origin.y + (j as f64 + 0.5) * self.cell_m,
        )
    }

    fn index_of(&self, p: &Point2<f64>) -> Option<(i32, i32)> {
        let i = ((p.x - self.origin.x) / self.cell_m).floor() as i32;
        let j = ((p.y - self.origin.y) / self.cell_m).floor() as i32;
        (i >= 0 && j >= 0 && i < self.nx && j < self.ny).then_some((i, j))
    }

    fn clearance_at(&self, i: i32, j: i32) -> f64 {
        self.clearance[(j * self.nx + i) as usize]
    }

    /// Stamps `points` into the clearance field: each cell within `reach_m` of a point gets
    /// min(its value, distance + `offset(cell centre, point)`).
    fn stamp(
        &mut self,
        points: &[Point2<f64>],
        reach_m: f64,
        offset_m: impl Fn(&Point2<f64>, &Point2<f64>) -> f64,
    ) {
        let r = (reach_m / self.cell_m).ceil() as i32 + 1;
        for p in points {
            let ci = ((p.x - self.origin.x) / self.cell_m).floor() as i32;
            let cj = ((p.y - self.origin.y) / self.cell_m).floor() as i32;
            for j in (cj - r).max(0)..=(cj + r).min(self.ny - 1) {
                for i in (ci - r).max(0)..=(ci + r).min(self.nx - 1) {
                    let centre = self.centre(i, j);
                    let d = (centre - p).norm() + offset_m(&centre, p);
                    let k = (j * self.nx + i) as usize;
                    if d < self.clearance[k] {
                        self.clearance[k] = d;
                    }
                }
            }
        }
    }
}

/// What a route is searched over (world, m).
pub struct RouteMap<'a> {
    /// Obstacles that do not hold the goal.
    pub obstacles: &'a [Point2<f64>],
    /// The goal's support: the obstacles within `goal_support_radius_m` of the goal.
    pub support: &'a [Point2<f64>],
    /// Those of `obstacles` tall enough to meet the carried hands; the rest pass under them (a
    /// chair's seat beside the table the goal is on).
    pub hand_obstacles: &'a [Point2<f64>],
    /// Whether the depth camera saw the ground at a point.
    pub seen: &'a dyn Fn(&Point2<f64>) -> bool,
}

/// [`plan_route_on`] with every obstacle tall enough to meet the carried hands.
#[allow(clippy::too_many_arguments)]
pub fn plan_route(
    config: &RouteConfig,
    clear: &Clearances,
    start: Point2<f64>,
    goal: Point2<f64>,
    stop_distance_m: f64,
    obstacles: &[Point2<f64>],
    support: &[Point2<f64>],
    seen: &dyn Fn(&Point2<f64>) -> bool,
) -> Option<Route> {
    let map = RouteMap {
        obstacles,
        support,
        hand_obstacles: obstacles,
        seen,
    };
    plan_route_on(config, clear, start, goal, stop_distance_m, &map)
}

/// Plans a route for an eye at `start` to a goal at `goal`, standing within `stop_distance_m` of it.
///
/// `obstacles` are avoided by `robot_radius_m`, `support` (what holds the goal) by
/// `support_clearance_m` where it lies ahead (towards the goal), else by `robot_radius_m`. When no
/// free cell lies within `stop_distance_m` (a goal placed behind the front of its counter), the free
/// cells nearest the goal that the start can reach are the approach cells. The carried hands keep
/// `hand_clearance_m` from `hand_obstacles`. `seen` tells ground the camera saw from ground assumed
/// free. `None` when no route exists on the grid: the robot walled
/// in, no free cell within its reach.
pub fn plan_route_on(
    config: &RouteConfig,
    clear: &Clearances,
    start: Point2<f64>,
    goal: Point2<f64>,
    stop_distance_m: f64,
    map: &RouteMap,
) -> Option<Route> {
    let RouteMap {
        obstacles,
        support,
        hand_obstacles,
        seen,
    } = *map;
    let cell_m = config.cell_m.max(1e-3);
    let lo =
        Point2::new(start.x.min(goal.x), start.y.min(goal.y)) - Vector2::repeat(config.margin_m);
    let hi =
        Point2::new(start.x.max(goal.x), start.y.max(goal.y)) + Vector2::repeat(config.margin_m);
    // The goal at a cell's centre: a walk straight along a grid axis ends exactly at the stopping
    // distance.
    let below = |g: f64, l: f64| g - (((g - l) / cell_m).ceil() + 0.5) * cell_m;
    let lo = Point2::new(below(goal.x, lo.x), below(goal.y, lo.y));
    let nx = ((hi.x - lo.x) / cell_m).ceil() as i32;
    let ny = ((hi.y - lo.y) / cell_m).ceil() as i32;
    let comfortable_m = clear.robot_radius_m + clear.comfort_clearance_m;
    let mut grid = Grid {
        origin: lo,
        cell_m,
        nx,
        ny,
        clearance: vec![comfortable_m; (nx * ny) as usize],
    };
    grid.stamp(obstacles, comfortable_m, |_, _| 0.0);
    let support_offset_m = clear.robot_radius_m - clear.support_clearance_m;
    let cos_front = config.support_front_half_angle_rad.cos();
    grid.stamp(
        support,
        comfortable_m + support_offset_m.abs(),
        |centre, p| {
            let ahead = goal - centre;
            let to_support = p - centre;
            let in_front = ahead.norm() < 1e-9
                || to_support.norm() < 1e-9
                || ahead.dot(&to_support) >= cos_front * ahead.norm() * to_support.norm();
            if in_front {
                support_offset_m
            } else {
                0.0
            }
        },
    );
    // The carried hands: a cell where one would come within hand_clearance_m of an obstacle (the
    // eye facing the goal, as the plan turns it) is not free. Its clearance grows with the hand's,
    // so a robot already standing there still finds the ways out.
    let hands: Vec<Vector2<f64>> = clear
        .carried_hands_in_eye_m
        .iter()
        .copied()
        .filter(|h| h.norm() > 0.0)
        .collect();
    if config.hand_clearance_m > 0.0 && !hands.is_empty() {
        // Distance to the nearest obstacle, capped at hand_clearance_m, on the same cells.
        let mut near = Grid {
            origin: grid.origin,
            cell_m,
            nx,
            ny,
            clearance: vec![config.hand_clearance_m; (nx * ny) as usize],
        };
        near.stamp(hand_obstacles, config.hand_clearance_m, |_, _| 0.0);
        for j in 0..ny {
            for i in 0..nx {
                let centre = grid.centre(i, j);
                let Some(ahead) = (goal - centre).try_normalize(1e-9) else {
                    continue;
                };
                let left = Vector2::new(-ahead.y, ahead.x);
                let hand_m = hands
                    .iter()
                    .filter_map(|h| near.index_of(&(centre + ahead * h.x + left * h.y)))
                    .map(|(a, b)| near.clearance_at(a, b))
                    .fold(config.hand_clearance_m, f64::min);
                if hand_m < config.hand_clearance_m {
                    let k = (j * nx + i) as usize;
                    let limit = clear.robot_radius_m - (config.hand_clearance_m - hand_m);
                    grid.clearance[k] = grid.clearance[k].min(limit);
                }
            }
        }
    }
    let unseen: Vec<bool> = (0..ny)
        .flat_map(|j| (0..nx).map(move |i| (i, j)))
        .map(|(i, j)| !seen(&grid.centre(i, j)))
        .collect();

    let free = |i: i32, j: i32| grid.clearance_at(i, j) >= clear.robot_radius_m;
    let discomfort = |i: i32, j: i32| (comfortable_m - grid.clearance_at(i, j)).max(0.0);
    let goal_distance = |i: i32, j: i32| (grid.centre(i, j) - goal).norm();

    const STEPS: [(i32, i32); 8] = [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ];
    // The cells one step from (i, j). From a cell that is not free (the map changed under the
    // robot) only ways out.
    let grid_ref = &grid;
    let neighbours = |i: i32, j: i32| {
        let here = grid_ref.clearance_at(i, j);
        STEPS.iter().filter_map(move |&(di, dj)| {
            let (a, b) = (i + di, j + dj);
            let inside = a >= 0 && b >= 0 && a < nx && b < ny;
            let way = inside && (free(a, b) || grid_ref.clearance_at(a, b) > here);
            way.then_some((a, b, di, dj))
        })
    };
    let start_cell = grid.index_of(&start)?;
    // Approach cells: free, reachable and within the stopping distance, else the reachable free
    // cells nearest the goal. Only reachable ones: a hole the camera left in a table's top reads
    // as a free cell next to the goal, and aiming at it would leave no route at all.
    let is_unseen = |i: i32, j: i32| unseen[(j * nx + i) as usize];
    let reachable_free: Vec<(i32, i32)> = bfs_reach(start_cell, |&(i, j)| {
        neighbours(i, j).map(|(a, b, _, _)| (a, b))
    })
    .filter(|&(i, j)| free(i, j))
    .collect();
    // Distance from the goal to the nearest reachable free cell that `keep` accepts.
    let nearest_free_where = |keep: &dyn Fn(i32, i32) -> bool| {
        reachable_free
            .iter()
            .filter(|&&(i, j)| keep(i, j))
            .map(|&(i, j)| goal_distance(i, j))
            .fold(f64::INFINITY, f64::min)
    };
    let nearest_free_m = nearest_free_where(&|_, _| true);
    if !nearest_free_m.is_finite() {
        return None;
    }
    let nearest_seen_free_m = nearest_free_where(&|i, j| !is_unseen(i, j));
    // (+1 µm: a cell centred exactly on the stopping circle is in.)
    let approach_within_m = stop_distance_m.max(nearest_free_m + 0.5 * cell_m) + 1e-6;
    // Where no seen ground lies within the stopping distance, the seen places nearest the goal
    // are approach cells too. Otherwise unseen ground beside the goal's support (as often the
    // support's hidden top or the floor behind an island the camera never saw) can be the only
    // way to end the walk, and the search pays any walk, round the unseen end of the island, to
    // stand there (kitchen_l1_island_mid walked into the island).
    let seen_approach_within_m =
        if nearest_seen_free_m <= stop_distance_m + config.seen_approach_extra_m {
            nearest_seen_free_m + 0.5 * cell_m + 1e-6
        } else {
            f64::NEG_INFINITY
        };
    let is_approach = |i: i32, j: i32| {
        let d = goal_distance(i, j);
        free(i, j) && (d <= approach_within_m || (!is_unseen(i, j) && d <= seen_approach_within_m))
    };
    // Every route ends within this of the goal.
    let approach_bound_m = approach_within_m.max(seen_approach_within_m);

    // What standing there costs beyond the walk (m): missing comfort, unseen ground.
    let approach_cost_m = |i: i32, j: i32| {
        let mut cost = config.approach_clearance_weight * discomfort(i, j);
        if is_unseen(i, j) {
            cost += config.unseen_approach_cost_m;
        }
        cost
    };

    let to_cost = |m: f64| (m * COST_PER_M).round() as u64;
    let successors = |node: &Node| -> Vec<(Node, u64)> {
        let Node::Cell(i, j) = *node else {
            return Vec::new();
        };
        let mut next = Vec::with_capacity(9);
        if is_approach(i, j) {
            next.push((Node::Arrived, to_cost(approach_cost_m(i, j))));
        }
        for (a, b, di, dj) in neighbours(i, j) {
            let step_m = cell_m * ((di * di + dj * dj) as f64).sqrt();
            let mut penalty = config.clearance_weight * 0.5 * (discomfort(i, j) + discomfort(a, b));
            if is_unseen(a, b) {
                penalty += config.unseen_cost_factor;
            }
            next.push((Node::Cell(a, b), to_cost(step_m * (1.0 + penalty))));
        }
        next
    };
    // Admissible: every route walks at least to the stopping circle.
    let heuristic = |node: &Node| match *node {
        Node::Cell(i, j) => to_cost((goal_distance(i, j) - approach_bound_m).max(0.0)),
        Node::Arrived => 0,
    };
    let (nodes, _) = astar(
        &Node::Cell(start_cell.0, start_cell.1),
        successors,
        heuristic,
        |n| *n == Node::Arrived,
    )?;
    let cells: Vec<(i32, i32)> = nodes
        .iter()
        .filter_map(|n| match n {
            Node::Cell(i, j) => Some((*i, *j)),
            Node::Arrived => None,
        })
        .collect();
    let &(ai, aj) = cells.last()?;
    let mut raw: Vec<Point2<f64>> = cells.iter().map(|&(i, j)| grid.centre(i, j)).collect();
    // The start as it is, not its cell's centre.
    raw[0] = start;
    let points = shorten(&grid, &raw, &cells);
    let length_m = points.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    Some(Route {
        approach: *points.last()?,
        points,
        length_m,
        approach_discomfort_m: discomfort(ai, aj),
    })
}

/// Line-of-sight shortening: from each kept point, the furthest later point reachable in a straight
/// line that never comes closer to an obstacle than the grid route between them does.
fn shorten(grid: &Grid, raw: &[Point2<f64>], cells: &[(i32, i32)]) -> Vec<Point2<f64>> {
    let mut out = vec![raw[0]];
    let mut from = 0;
    while from + 1 < raw.len() {
        let mut best = from + 1;
        let mut floor = f64::INFINITY;
        for to in from + 1..raw.len() {
            let (i, j) = cells[to];
            floor = floor.min(grid.clearance_at(i, j));
            if segment_keeps(grid, &raw[from], &raw[to], floor) {
                best = to;
            }
        }
        out.push(raw[best]);
        from = best;
    }
    out
}

/// Every sample of the segment a→b (every half cell) has a clearance of at least `floor` (cells off
/// the grid count as clear).
fn segment_keeps(grid: &Grid, a: &Point2<f64>, b: &Point2<f64>, floor: f64) -> bool {
    let length = (b - a).norm();
    let samples = (length / (0.5 * grid.cell_m)).ceil().max(1.0) as usize;
    (0..=samples).all(|k| {
        let p = a + (b - a) * (k as f64 / samples as f64);
        grid.index_of(&p)
            .map(|(i, j)| grid.clearance_at(i, j) >= floor - 1e-9)
            .unwrap_or(true)
    })
}

/// The point `distance_m` along `points` (the last one beyond its end).
pub fn point_along(points: &[Point2<f64>], distance_m: f64) -> Point2<f64> {
    let mut left = distance_m.max(0.0);
    for w in points.windows(2) {
        let seg = (w[1] - w[0]).norm();
        if left <= seg && seg > 0.0 {
            return w[0] + (w[1] - w[0]) * (left / seg);
        }
        left -= seg;
    }
    *points.last().expect("a route has points")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_seen(_: &Point2<f64>) -> bool {
        true
    }

    fn clearances() -> Clearances {
        Clearances {
            robot_radius_m: 0.28,
            support_clearance_m: 0.15,
            comfort_clearance_m: 0.25,
            carried_hands_in_eye_m: [Vector2::zeros(); 2],
        }
    }

    /// Cell centres of an axis-aligned box's outline and inside, 0.05 m apart.
    fn solid_box(x0: f64, y0: f64, x1: f64, y1: f64) -> Vec<Point2<f64>> {
        let mut out = Vec::new();
        let mut x = x0;
        while x <= x1 + 1e-9 {
            let mut y = y0;
            while y <= y1 + 1e-9 {
                out.push(Point2::new(x, y));
                y += 0.05;
            }
            x += 0.05;
        }
        out
    }

    /// `n` points on a circle of `radius_m` round `centre`: a ring wall.
    fn ring(centre: Point2<f64>, radius_m: f64, n: usize) -> Vec<Point2<f64>> {
        (0..n)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / n as f64;
                centre + Vector2::new(a.cos(), a.sin()) * radius_m
            })
            .collect()
    }

    fn split(
        points: Vec<Point2<f64>>,
        goal: &Point2<f64>,
        radius_m: f64,
    ) -> (Vec<Point2<f64>>, Vec<Point2<f64>>) {
        points
            .into_iter()
            .partition(|p| (p - goal).norm() > radius_m)
    }

    fn min_clearance(route: &Route, points: &[Point2<f64>]) -> f64 {
        let mut worst = f64::INFINITY;
        for w in route.points.windows(2) {
            for k in 0..=20 {
                let p = w[0] + (w[1] - w[0]) * (k as f64 / 20.0);
                for o in points {
                    worst = worst.min((p - o).norm());
                }
            }
        }
        worst
    }

    #[test]
    fn an_open_floor_gives_the_straight_line_to_the_stopping_circle() {
        let route = plan_route(
            &RouteConfig::default(),
            &clearances(),
            Point2::new(0.0, 0.0),
            Point2::new(3.0, 0.0),
            0.45,
            &[],
            &[],
            &all_seen,
        )
        .unwrap();
        assert!(
            (route.approach - Point2::new(2.55, 0.0)).norm() < 0.06,
            "{:?}",
            route.approach
        );
        assert!((route.length_m - 2.55).abs() < 0.06, "{}", route.length_m);
        assert!(route.points.len() <= 3, "{:?}", route.points);
    }

    #[test]
    fn it_walks_around_an_island_to_a_goal_on_its_far_side() {
        // An island 1.6 × 0.8 m between the robot (north) and the goal's side (south): the goal lies
        // on the island 0.2 m from its south edge, so only the south side is near enough.
        let goal = Point2::new(0.6, -0.1);
        let (obstacles, support) = split(solid_box(-0.6, -0.3, 1.0, 0.5), &goal, 0.45);
        let start = Point2::new(0.3, 1.3);
        let route = plan_route(
            &RouteConfig::default(),
            &clearances(),
            start,
            goal,
            0.45,
            &obstacles,
            &support,
            &all_seen,
        )
        .unwrap();
        assert!((route.approach - goal).norm() <= 0.45 + 1e-9);
        assert!(
            route.approach.y < -0.3,
            "approach {:?} is south of the island",
            route.approach
        );
        assert!(min_clearance(&route, &obstacles) >= 0.28 - 1e-6);
        assert!(min_clearance(&route, &support) >= 0.15 - 1e-6);
        // Around one end (the east end is nearer), not through.
        assert!(
            route.length_m > 2.0 && route.length_m < 4.0,
            "{}",
            route.length_m
        );
    }

    #[test]
    fn a_shelf_is_approached_square_to_its_front_not_beside_its_panel() {
        // A shelf facing +x: boards 0.4 m deep from x = -0.4 to 0, side panels at y = ±0.5; the goal
        // 0.06 m behind the front, 0.3 m from the panel at y = +0.5. The robot comes from the +y side.
        let goal = Point2::new(-0.06, 0.2);
        let mut shelf = solid_box(-0.4, -0.5, -0.35, 0.5); // back
        shelf.extend(solid_box(-0.4, 0.45, 0.0, 0.5)); // panel +y
        shelf.extend(solid_box(-0.4, -0.5, 0.0, -0.45)); // panel -y
        shelf.extend(solid_box(-0.4, -0.5, 0.0, 0.5)); // boards (seen from above)
        let (obstacles, support) = split(shelf, &goal, 0.45);
        let start = Point2::new(0.6, 2.0);
        let stop_m = 0.3;
        let route = plan_route(
            &RouteConfig::default(),
            &clearances(),
            start,
            goal,
            stop_m,
            &obstacles,
            &support,
            &all_seen,
        )
        .unwrap();
        let from_goal = route.approach - goal;
        assert!(from_goal.norm() <= stop_m + 1e-9);
        // In front (+x) and not drawn towards the panel (the bearing within 30° of the shelf's normal).
        let angle = from_goal.y.atan2(from_goal.x).abs();
        assert!(
            angle < 30f64.to_radians(),
            "approach at {:.0}° from the normal",
            angle.to_degrees()
        );
        // Without the approach charge the nearest point of the circle wins: at the panel's side.
        let greedy = plan_route(
            &RouteConfig {
                approach_clearance_weight: 0.0,
                ..RouteConfig::default()
            },
            &clearances(),
            start,
            goal,
            stop_m,
            &obstacles,
            &support,
            &all_seen,
        )
        .unwrap();
        let g = greedy.approach - goal;
        assert!(
            g.y.atan2(g.x) > angle,
            "the charge turns the approach towards the normal"
        );
    }

    #[test]
    fn a_goal_behind_its_counter_front_is_approached_as_near_as_the_clearance_allows() {
        // The goal 0.4 m behind a counter's front (a misplaced goal): the front's middle is its
        // support (kept 0.15 m from), the rest of the counter an obstacle (0.28 m); no free cell lies
        // within 0.45 m of the goal.
        let goal = Point2::new(-0.4, 0.0);
        let (obstacles, support) = split(solid_box(-1.2, -1.0, 0.0, 1.0), &goal, 0.45);
        let route = plan_route(
            &RouteConfig::default(),
            &clearances(),
            Point2::new(2.0, 0.0),
            goal,
            0.45,
            &obstacles,
            &support,
            &all_seen,
        )
        .unwrap();
        let a = route.approach;
        assert!(a.x >= 0.15 - 1e-9 && a.x < 0.3 && a.y.abs() < 0.1, "{a:?}");
    }

    #[test]
    fn a_hole_in_the_tables_top_is_not_taken_for_a_place_to_stand() {
        // A 0.7 m table round the goal whose top the camera saw only as a 0.1 m rim: its unseen
        // middle reads as free cells right at the goal, which no walk reaches. The robot stands at
        // the table's edge instead, as near as its support and sides allow.
        let goal = Point2::new(0.0, 0.0);
        let rim: Vec<Point2<f64>> = solid_box(-0.35, -0.35, 0.35, 0.35)
            .into_iter()
            .filter(|p| p.x.abs().max(p.y.abs()) > 0.25 + 1e-9)
            .collect();
        let (obstacles, support) = split(rim, &goal, 0.45);
        let route = plan_route(
            &RouteConfig::default(),
            &clearances(),
            Point2::new(2.0, 0.1),
            goal,
            0.45,
            &obstacles,
            &support,
            &all_seen,
        )
        .expect("a route to the table's edge");
        let a = route.approach;
        assert!(a.x.abs().max(a.y.abs()) >= 0.35 + 0.15 - 1e-9, "{a:?}");
        assert!((a - goal).norm() < 0.6, "{a:?}");
    }

    #[test]
    fn the_carried_hands_keep_clear_of_a_gap_the_robot_walks_through() {
        // Two walls with a 0.58 m gap, the goal beyond it at an angle: the eye passes the gap's
        // middle at robot_radius_m from both ends, facing the goal, and its right hand (0.16 m
        // ahead, 0.15 m right) swings 0.07 m from the south wall's end. Asked to keep the hands
        // 0.15 m away, the route goes round the south wall instead.
        let goal = Point2::new(1.6, -0.4);
        let mut walls = solid_box(0.95, -0.9, 1.0, 0.0);
        walls.extend(solid_box(0.95, 0.58, 1.0, 2.0));
        let hands = [Vector2::new(0.16, 0.15), Vector2::new(0.16, -0.15)];
        let plan = |config: &RouteConfig| {
            let clear = Clearances {
                carried_hands_in_eye_m: hands,
                ..clearances()
            };
            let route = plan_route(
                config,
                &clear,
                Point2::new(0.0, 0.0),
                goal,
                0.45,
                &walls,
                &[],
                &all_seen,
            )
            .unwrap();
            // The hands' worst clearance along the route, the eye facing the goal.
            let mut worst = f64::INFINITY;
            for w in route.points.windows(2) {
                for k in 0..=40 {
                    let eye = w[0] + (w[1] - w[0]) * (k as f64 / 40.0);
                    let ahead = (goal - eye).normalize();
                    let left = Vector2::new(-ahead.y, ahead.x);
                    for h in &hands {
                        let hand = eye + ahead * h.x + left * h.y;
                        for o in &walls {
                            worst = worst.min((hand - o).norm());
                        }
                    }
                }
            }
            (route, worst)
        };
        let careful = RouteConfig {
            hand_clearance_m: 0.15,
            ..RouteConfig::default()
        };
        let (route, worst) = plan(&careful);
        assert!((route.approach - goal).norm() <= 0.45 + 1e-6, "{route:?}");
        // Within one cell's half diagonal: the check is made at cell centres.
        assert!(
            worst >= careful.hand_clearance_m - 0.036,
            "{worst} {route:?}"
        );
        assert!(route.points.iter().any(|p| p.y < -0.9), "{route:?}");
        let careless = RouteConfig {
            hand_clearance_m: 0.0,
            ..RouteConfig::default()
        };
        let (route, worst) = plan(&careless);
        assert!(
            worst < careful.hand_clearance_m - 0.036,
            "{worst} {route:?}"
        );
    }

    #[test]
    fn a_walled_in_goal_is_approached_as_near_as_the_wall_allows() {
        let goal = Point2::new(3.0, 0.0);
        // A ring wall of radius 0.9 m around the goal (inside the grid), beyond its support radius:
        // the free ground inside is out of reach, the route ends outside the wall.
        let wall = ring(goal, 0.9, 240);
        let route = plan_route(
            &RouteConfig::default(),
            &clearances(),
            Point2::new(0.0, 0.0),
            goal,
            0.45,
            &wall,
            &[],
            &all_seen,
        )
        .expect("a route to the wall");
        let from_goal_m = (route.approach - goal).norm();
        assert!(
            from_goal_m > 0.9 + 0.28 - 1e-9 && from_goal_m < 0.9 + 0.28 + 0.1,
            "{route:?}"
        );
        assert!(min_clearance(&route, &wall) >= 0.28 - 1e-9, "{route:?}");
    }

    #[test]
    fn a_start_walled_in_has_no_route() {
        // The robot inside a ring wall 0.2 m round it, no way out that gains clearance everywhere.
        let start = Point2::new(0.0, 0.0);
        let wall = ring(start, 0.2, 120);
        let route = plan_route(
            &RouteConfig::default(),
            &clearances(),
            start,
            Point2::new(3.0, 0.0),
            0.45,
            &wall,
            &[],
            &all_seen,
        );
        assert!(route.is_none(), "{route:?}");
    }

    #[test]
    fn a_route_prefers_ground_the_camera_saw() {
        // A wall across the way, its north end nearer: with everything seen the route goes north;
        // with only the south side seen (the camera looked that way) it goes south.
        let wall = solid_box(2.0, -0.7, 2.05, 0.4);
        let plan = |seen: &dyn Fn(&Point2<f64>) -> bool| {
            plan_route(
                &RouteConfig::default(),
                &clearances(),
                Point2::new(0.0, 0.0),
                Point2::new(4.0, 0.0),
                0.45,
                &wall,
                &[],
                seen,
            )
            .unwrap()
        };
        let north = plan(&all_seen);
        assert!(north.points.iter().any(|p| p.y > 0.4), "{:?}", north.points);
        let south = plan(&|p: &Point2<f64>| p.y < 0.0);
        assert!(
            south.points.iter().any(|p| p.y < -0.7),
            "{:?}",
            south.points
        );
        assert!(south.length_m > north.length_m);
    }

    #[test]
    fn a_goal_whose_near_ground_nobody_saw_is_reached_for_from_the_seen_side() {
        // kitchen_l1_island_mid: the goal lies on an island 0.2 m from its south edge. The robot
        // came from the north-east and looked at the goal: it saw the floor north and east of the
        // island and the island's eastern part, not its western end nor the floor south of it.
        // The only places within the stopping distance are on that unseen ground; walking there
        // means passing the unseen western end, which really is the island. The seen place east
        // of the island (0.55 m from the goal) is taken instead.
        let goal = Point2::new(0.6, -0.1);
        let (obstacles, support) = split(solid_box(0.0, -0.3, 1.0, 0.5), &goal, 0.45);
        let seen = |p: &Point2<f64>| (p.x > 1.0 && p.y > -0.6) || (p.y > 0.5 && p.x > 0.0);
        let plan = |config: &RouteConfig| {
            plan_route(
                config,
                &clearances(),
                Point2::new(1.68, 1.19),
                goal,
                0.45,
                &obstacles,
                &support,
                &seen,
            )
            .unwrap()
        };
        let route = plan(&RouteConfig::default());
        assert!(seen(&route.approach), "{route:?}");
        assert!(route.approach.x > 1.0, "{route:?}");
        assert!(
            (route.approach - goal).norm() <= 0.45 + 0.3 + 0.025,
            "{route:?}"
        );
        assert!(
            route.points.iter().all(|p| p.x > -0.1),
            "never past the mapped end of the island: {route:?}"
        );
        // Standing on seen ground only within the stopping distance: round the unseen end to the
        // unseen south side.
        let unseen_only = plan(&RouteConfig {
            seen_approach_extra_m: 0.0,
            ..RouteConfig::default()
        });
        assert!(!seen(&unseen_only.approach), "{unseen_only:?}");
        assert!(unseen_only.approach.y < -0.3, "{unseen_only:?}");
    }

    #[test]
    fn a_seen_place_too_far_to_reach_from_is_not_taken_the_walk_goes_round() {
        // kitchen_l3_island_mid: the camera saw the eastern part of the island's top (a band
        // 0.25 m deep) and the floor east of it; the goal lies beyond the band, its near face
        // (west) and the floor there unseen. The seen floor east is the nearest seen place.
        let band = solid_box(-0.5, -1.5, -0.25, 1.5);
        let seen = |p: &Point2<f64>| p.x > -0.25;
        let plan_with = |goal: Point2<f64>, extra: f64| {
            let (obstacles, support) = split(band.clone(), &goal, 0.45);
            plan_route(
                &RouteConfig {
                    seen_approach_extra_m: extra,
                    ..RouteConfig::default()
                },
                &clearances(),
                Point2::new(0.8, 0.98),
                goal,
                0.45,
                &obstacles,
                &support,
                &seen,
            )
            .unwrap()
        };
        let plan =
            |goal: Point2<f64>| plan_with(goal, RouteConfig::default().seen_approach_extra_m);
        let limit_m = 0.45 + RouteConfig::default().seen_approach_extra_m + 0.025;
        // 0.6 m from the nearest seen place (the eye 0.15 m from the band's face, the face within
        // the goal's support radius): reached for from there.
        let near = Point2::new(-0.65, 0.2);
        let route = plan(near);
        assert!(seen(&route.approach), "{route:?}");
        assert!((route.approach - near).norm() <= limit_m, "{route:?}");
        // 0.1 m farther the face is an obstacle like any other and the nearest seen place is
        // 0.83 m away, beyond what the arbiter hands over from: round the band's end to the
        // unseen side, within the stopping distance.
        let far = Point2::new(-0.75, 0.2);
        let route = plan(far);
        assert!(!seen(&route.approach), "{route:?}");
        assert!((route.approach - far).norm() <= 0.45 + 1e-6, "{route:?}");
        // The 0.4 m of an earlier version stood there, out of reach.
        let route = plan_with(far, 0.4);
        assert!(seen(&route.approach), "{route:?}");
        assert!((route.approach - far).norm() > 0.8, "{route:?}");
    }

    #[test]
    fn it_stands_where_the_camera_saw_floor_when_such_a_place_is_within_reach() {
        // Open floor; the camera saw only the ground south of y = -0.2 near the goal. The straight
        // walk would end at (2.55, 0) on unknown ground (as often the top of the goal's own
        // support, out of the camera's sight, as floor); a place on the seen ground within the
        // stopping distance costs a few centimetres more walking and is taken instead. Unseen
        // ground as good as seen (to walk and to stand on) gives the straight walk back.
        let goal = Point2::new(3.0, 0.0);
        let seen = |p: &Point2<f64>| p.y < -0.2 && p.x > 2.0;
        let plan = |config: &RouteConfig| {
            plan_route(
                config,
                &clearances(),
                Point2::new(0.0, 0.0),
                goal,
                0.45,
                &[],
                &[],
                &seen,
            )
            .unwrap()
        };
        let route = plan(&RouteConfig::default());
        assert!(seen(&route.approach), "{route:?}");
        assert!((route.approach - goal).norm() <= 0.45 + 1e-9);
        let careless = plan(&RouteConfig {
            unseen_approach_cost_m: 0.0,
            unseen_cost_factor: 0.0,
            ..RouteConfig::default()
        });
        assert!(!seen(&careless.approach), "{careless:?}");
        assert!(careless.length_m < route.length_m);
    }

    #[test]
    fn the_support_beside_the_robot_is_kept_as_far_as_any_obstacle() {
        // A goal on a board with a panel 0.3 m to its side (y = +0.3), the open side towards +x.
        // Standing 0.3 m in front of the goal the panel is beside the body: no approach cell lies
        // within 0.28 m of it, though the board ahead may come as close as 0.15 m.
        let goal = Point2::new(0.0, 0.0);
        let mut shelf = solid_box(-0.4, -0.5, 0.05, 0.25); // boards up to 0.05 in front of the goal
        shelf.extend(solid_box(-0.4, 0.3, 0.05, 0.35)); // the panel
        let (obstacles, support) = split(shelf, &goal, 0.45);
        // Without the approach charge: the nearest cell of the circle, on the panel's side.
        let route = plan_route(
            &RouteConfig {
                approach_clearance_weight: 0.0,
                ..RouteConfig::default()
            },
            &clearances(),
            Point2::new(1.5, 1.5),
            goal,
            0.3,
            &obstacles,
            &support,
            &all_seen,
        )
        .unwrap();
        let a = route.approach;
        let panel = solid_box(-0.4, 0.3, 0.05, 0.35);
        let to_panel = panel
            .iter()
            .map(|p| (p - a).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(
            to_panel >= 0.28 - 1e-6,
            "approach {a:?} is {to_panel} m from the panel"
        );
        assert!((a - goal).norm() <= 0.3 + 1e-6);
    }

    #[test]
    fn point_along_walks_the_polyline() {
        let pts = [
            Point2::new(0.0, 0.0),
            Point2::new(1.0, 0.0),
            Point2::new(1.0, 1.0),
        ];
        assert!((point_along(&pts, 0.5) - Point2::new(0.5, 0.0)).norm() < 1e-12);
        assert!((point_along(&pts, 1.5) - Point2::new(1.0, 0.5)).norm() < 1e-12);
        assert!((point_along(&pts, 5.0) - Point2::new(1.0, 1.0)).norm() < 1e-12);
    }
}
