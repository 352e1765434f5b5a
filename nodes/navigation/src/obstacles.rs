//! Obstacles in the horizontal plane, from a depth camera (the reach camera looks down in front of the
//! robot). Points between `min_height_m` and `max_height_m` above the floor are obstacles; they are kept
//! on a coarse grid in world coordinates, so what left the view is still avoided. A remembered cell
//! (obstacle or seen ground) is forgotten `memory_s` after the camera last saw it, counting only the
//! time the camera looked past it (a depth reading beyond it at its pixel): out of view, occluded or
//! still there it is kept. A robot standing at a counter cannot see the floor under its own feet;
//! forgetting that floor after `memory_s` made the place it stands look unknown and sent it walking
//! again (kitchen_l1_island_mid).

use nalgebra::{Isometry3, Point2, Point3};
use std::collections::HashMap;
use vision_geometry::camera::PinholeCamera;

#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleConfig {
    pub floor_z_m: f64,
    pub min_height_m: f64,
    pub max_height_m: f64,
    pub max_range_m: f64,
    /// Use every n-th pixel in both directions.
    pub pixel_stride: usize,
    pub cell_m: f64,
    pub memory_s: f64,
    /// Depth points closer than this (horizontally) to the robot's axis are its own body — the
    /// carried hands and arms are in the reach camera's view — not obstacles (m).
    pub self_radius_m: f64,
    /// A remembered cell ages only while the depth at its pixel lies this much beyond it (m): the
    /// camera looks past it, so what was there is gone.
    pub look_past_margin_m: f64,
}

impl Default for ObstacleConfig {
    fn default() -> Self {
        ObstacleConfig {
            floor_z_m: 0.0,
            min_height_m: 0.06,
            max_height_m: 1.9,
            max_range_m: 4.0,
            pixel_stride: 4,
            cell_m: 0.05,
            memory_s: 20.0,
            self_radius_m: 0.45,
            look_past_margin_m: 0.1,
        }
    }
}

/// Occupancy values of [`Occupancy::data`] (those of nav_msgs/OccupancyGrid).
pub const OCCUPIED: i8 = 100;
pub const FREE: i8 = 0;
pub const UNKNOWN: i8 = -1;

/// An occupancy grid in world: cell (0, 0) has its corner at `origin`, rows along +x.
#[derive(Debug, Clone, PartialEq)]
pub struct Occupancy {
    pub origin: Point2<f64>,
    pub cell_m: f64,
    pub width: u32,
    pub height: u32,
    /// Row-major from cell (0, 0).
    pub data: Vec<i8>,
}

/// One obstacle cell of the map.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ObstacleCell {
    /// When a depth point last fell in it (s).
    seen_s: f64,
    /// The highest obstacle point seen in it while remembered (world z, m): the carried hands pass
    /// over what stays well below them (a chair's seat), not over a table's top.
    top_z_m: f64,
}

/// Records an obstacle point at world height `z_m` in cell `key`.
fn insert_cell(
    cells: &mut HashMap<(i32, i32), ObstacleCell>,
    key: (i32, i32),
    z_m: f64,
    now_s: f64,
) {
    cells
        .entry(key)
        .and_modify(|cell| {
            cell.seen_s = now_s;
            cell.top_z_m = cell.top_z_m.max(z_m);
        })
        .or_insert(ObstacleCell {
            seen_s: now_s,
            top_z_m: z_m,
        });
}

#[derive(Debug, Clone)]
pub struct ObstacleMap {
    config: ObstacleConfig,
    cells: HashMap<(i32, i32), ObstacleCell>,
    /// Cells the depth camera saw (floor or obstacle), with when: a route prefers ground it knows
    /// over ground it assumes free.
    seen: HashMap<(i32, i32), f64>,
}

impl ObstacleMap {
    pub fn new(config: ObstacleConfig) -> Self {
        ObstacleMap {
            config,
            cells: HashMap::new(),
            seen: HashMap::new(),
        }
    }

    pub fn clear(&mut self) {
        self.cells.clear();
        self.seen.clear();
    }

    fn key(&self, p: &Point2<f64>) -> (i32, i32) {
        let c = self.config.cell_m;
        ((p.x / c).floor() as i32, (p.y / c).floor() as i32)
    }

    /// Adds a depth image (row-major, metres along the optical axis; 0, NaN or inf = no reading).
    pub fn add_depth(
        &mut self,
        camera: &PinholeCamera,
        optical_in_world: &Isometry3<f64>,
        depth_m: &[f32],
        now_s: f64,
    ) {
        self.add_depth_around(camera, optical_in_world, depth_m, now_s, None);
    }

    /// [`Self::add_depth`], ignoring points within `self_radius_m` of `robot_xy` (the robot's body).
    pub fn add_depth_around(
        &mut self,
        camera: &PinholeCamera,
        optical_in_world: &Isometry3<f64>,
        depth_m: &[f32],
        now_s: f64,
        robot_xy: Option<Point2<f64>>,
    ) {
        let (w, h) = (camera.width as usize, camera.height as usize);
        assert_eq!(depth_m.len(), w * h, "depth image size");
        let c = &self.config;
        let stride = c.pixel_stride.max(1);
        for v in (0..h).step_by(stride) {
            for u in (0..w).step_by(stride) {
                let z = depth_m[v * w + u] as f64;
                if !(z.is_finite() && z > 0.0 && z <= c.max_range_m) {
                    continue;
                }
                let p = optical_in_world * camera.deproject(u as f64, v as f64, z);
                let height = p.z - c.floor_z_m;
                let key = (
                    (p.x / c.cell_m).floor() as i32,
                    (p.y / c.cell_m).floor() as i32,
                );
                self.seen.insert(key, now_s);
                if height < c.min_height_m || height > c.max_height_m {
                    continue;
                }
                if robot_xy.is_some_and(|r| (Point2::new(p.x, p.y) - r).norm() < c.self_radius_m) {
                    continue;
                }
                insert_cell(&mut self.cells, key, p.z, now_s);
            }
        }
        // Cells this image did not hit: fresh again unless the camera looked past them.
        let world_to_optical = optical_in_world.inverse();
        let cell_m = c.cell_m;
        let floor_z_m = c.floor_z_m;
        let looked_past = |key: (i32, i32), z_m: f64| {
            let centre = Point3::new(
                (key.0 as f64 + 0.5) * cell_m,
                (key.1 as f64 + 0.5) * cell_m,
                z_m,
            );
            let q = world_to_optical * centre;
            let Some((u, v)) = camera.project(&q) else {
                return false;
            };
            let (u, v) = (u.round(), v.round());
            if !(u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64) {
                return false;
            }
            let measured = depth_m[v as usize * w + u as usize] as f64;
            measured.is_finite() && measured > 0.0 && measured > q.z + c.look_past_margin_m
        };
        for (&key, cell) in self.cells.iter_mut() {
            if cell.seen_s < now_s && !looked_past(key, cell.top_z_m) {
                cell.seen_s = now_s;
            }
        }
        for (&key, seen_s) in self.seen.iter_mut() {
            if *seen_s < now_s && !looked_past(key, floor_z_m) {
                *seen_s = now_s;
            }
        }
        let memory = c.memory_s;
        self.cells.retain(|_, cell| now_s - cell.seen_s <= memory);
        self.seen.retain(|_, seen| now_s - *seen <= memory);
    }

    /// Whether the depth camera saw the cell of `p` (floor or obstacle) within `memory_s`.
    pub fn is_seen(&self, p: &Point2<f64>) -> bool {
        self.seen.contains_key(&self.key(p))
    }

    /// Marks the cell of `p` as seen (for tests and for other sensors).
    pub fn mark_seen(&mut self, p: Point2<f64>, now_s: f64) {
        let key = self.key(&p);
        self.seen.insert(key, now_s);
    }

    /// Adds one obstacle point of unknown height, taken as tall as anything (for tests and for other
    /// sensors).
    pub fn add_point(&mut self, p: Point2<f64>, now_s: f64) {
        self.add_point_with_top(p, f64::INFINITY, now_s);
    }

    /// Adds one obstacle point whose top is at world height `top_z_m`.
    pub fn add_point_with_top(&mut self, p: Point2<f64>, top_z_m: f64, now_s: f64) {
        let key = self.key(&p);
        insert_cell(&mut self.cells, key, top_z_m, now_s);
        self.seen.insert(key, now_s);
    }

    fn centre(&self, (i, j): (i32, i32)) -> Point2<f64> {
        let c = self.config.cell_m;
        Point2::new((i as f64 + 0.5) * c, (j as f64 + 0.5) * c)
    }

    /// Obstacle cell centres.
    pub fn points(&self) -> impl Iterator<Item = Point2<f64>> + '_ {
        self.cells.keys().map(|&key| self.centre(key))
    }

    /// Obstacle cell centres with the highest point seen in each (world z, m).
    pub fn points_with_tops(&self) -> impl Iterator<Item = (Point2<f64>, f64)> + '_ {
        self.cells
            .iter()
            .map(|(&key, cell)| (self.centre(key), cell.top_z_m))
    }

    /// The map as an occupancy grid over the box of the cells it knows (`navigation/obstacles`, what
    /// RViz and Foxglove draw): [`OCCUPIED`] for an obstacle, [`FREE`] for ground the camera saw,
    /// [`UNKNOWN`] for the rest. `None` while the map knows no cell.
    pub fn occupancy(&self) -> Option<Occupancy> {
        let keys = self.cells.keys().chain(self.seen.keys());
        let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
        for &(i, j) in keys {
            lo = (lo.0.min(i), lo.1.min(j));
            hi = (hi.0.max(i), hi.1.max(j));
        }
        if lo.0 > hi.0 {
            return None;
        }
        let width = (hi.0 - lo.0 + 1) as u32;
        let height = (hi.1 - lo.1 + 1) as u32;
        let mut data = vec![UNKNOWN; (width * height) as usize];
        let index = |(i, j): (i32, i32)| ((j - lo.1) as u32 * width + (i - lo.0) as u32) as usize;
        for &key in self.seen.keys() {
            data[index(key)] = FREE;
        }
        for &key in self.cells.keys() {
            data[index(key)] = OCCUPIED;
        }
        let c = self.config.cell_m;
        Some(Occupancy {
            origin: Point2::new(lo.0 as f64 * c, lo.1 as f64 * c),
            cell_m: c,
            width,
            height,
            data,
        })
    }

    pub fn len(&self) -> usize {
        self.cells.len()
    }

    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Distance from `p` to the nearest obstacle that is not within `ignore_radius_m` of `ignore_around`.
    pub fn clearance(&self, p: &Point2<f64>, ignore_around: Option<(&Point2<f64>, f64)>) -> f64 {
        self.points()
            .filter(|o| {
                ignore_around
                    .map(|(g, r)| (o - g).norm() > r)
                    .unwrap_or(true)
            })
            .map(|o| (o - p).norm())
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    #[test]
    fn the_occupancy_grid_tells_obstacles_from_seen_and_unknown_ground() {
        let mut map = ObstacleMap::new(ObstacleConfig::default());
        assert_eq!(map.occupancy(), None);
        // Cells of 0.05 m: an obstacle at cell (2, -1), ground seen at cells (0, 0) and (-1, 1).
        map.add_point(Point2::new(0.12, -0.03), 0.0);
        map.mark_seen(Point2::new(0.01, 0.01), 0.0);
        map.mark_seen(Point2::new(-0.04, 0.06), 0.0);
        let grid = map.occupancy().unwrap();
        assert_eq!((grid.width, grid.height), (4, 3));
        assert!((grid.origin - Point2::new(-0.05, -0.05)).norm() < 1e-12);
        let at = |i: u32, j: u32| grid.data[(j * grid.width + i) as usize];
        assert_eq!(at(3, 0), OCCUPIED);
        assert_eq!(at(1, 1), FREE);
        assert_eq!(at(0, 2), FREE);
        assert_eq!(at(0, 0), UNKNOWN);
        assert_eq!(grid.data.iter().filter(|&&v| v == UNKNOWN).count(), 9);
    }

    #[test]
    fn a_box_in_front_is_seen_and_the_floor_is_not() {
        // A camera 1 m up, looking straight down the world x axis (optical z = world x).
        let cam =
            PinholeCamera::from_k(&[100.0, 0.0, 31.5, 0.0, 100.0, 23.5, 0.0, 0.0, 1.0], 64, 48)
                .unwrap();
        let rot = UnitQuaternion::from_matrix(&nalgebra::Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]));
        let pose = Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), rot);
        // Upper half of the image: a wall 2 m ahead; lower half: rays that hit the floor.
        let mut depth = vec![0f32; 64 * 48];
        for v in 0..48 {
            for u in 0..64 {
                let dy = (v as f64 - 23.5) / 100.0; // downward slope per metre ahead
                depth[v * 64 + u] = if dy <= 0.2 { 2.0 } else { (1.0 / dy) as f32 };
            }
        }
        let mut map = ObstacleMap::new(ObstacleConfig {
            pixel_stride: 1,
            self_radius_m: 0.7, // the wall spans |y| <= 0.64 m
            ..Default::default()
        });
        map.add_depth(&cam, &pose, &depth, 0.0);
        assert!(!map.is_empty());
        // What it saw is known ground; behind the camera nothing was seen.
        assert!(map.is_seen(&Point2::new(2.02, 0.0)));
        assert!(!map.is_seen(&Point2::new(-1.0, 0.0)));
        assert!(
            map.points().all(|p| (p.x - 2.0).abs() < 0.06),
            "only the wall"
        );
        // Each wall cell keeps the highest point seen in it (the top row, 1 + 0.235 * 2 m), not
        // the last one written (the rows run downwards to 0.61 m).
        assert!(
            map.points_with_tops()
                .all(|(_, top)| (top - 1.47).abs() < 1e-6),
            "{:?}",
            map.points_with_tops().map(|(_, t)| t).collect::<Vec<_>>()
        );
        // Turned away (no reading anywhere) it remembers the wall past memory_s; looking past it
        // (the wall gone, readings 3 m away) for memory_s, it forgets it.
        map.add_depth(&cam, &pose, &vec![0.0; 64 * 48], 30.0);
        assert!(!map.is_empty(), "kept while out of sight");
        map.add_depth(&cam, &pose, &vec![3.0; 64 * 48], 31.0);
        assert!(
            !map.is_empty(),
            "kept for memory_s after the camera looked past it"
        );
        map.add_depth(&cam, &pose, &vec![3.0; 64 * 48], 52.0);
        assert!(
            map.points().all(|p| (p.x - 2.0).abs() > 0.06),
            "forgotten memory_s after the camera first looked past it"
        );
        // Seen from a robot standing 1.8 m from the wall the wall
        // stays; from one standing at the wall, it is the robot's own body (0.7 m self radius here).
        map.clear();
        map.add_depth_around(&cam, &pose, &depth, 31.0, Some(Point2::new(0.2, 0.0)));
        assert!(!map.is_empty());
        map.clear();
        map.add_depth_around(&cam, &pose, &depth, 31.0, Some(Point2::new(2.0, 0.0)));
        assert!(map.is_empty(), "{} cells", map.len());
    }
}
