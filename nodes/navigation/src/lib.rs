//! Navigation logic of HEAD, free of DDS.
//!
//! - [`camera`]: pinhole cameras (`camera_info` intrinsics) — pixel rays and projections.
//! - [`goal`]: the goal's 3D position from the tracked pixel over several head poses (ray triangulation),
//!   or from the reach camera's depth where the goal ray meets it.
//! - [`obstacles`]: obstacles in the horizontal plane from a depth image.
//! - [`planner`]: the `geometric` backend: T future eye poses that walk towards the goal, slow down
//!   near it, keep it in view and steer around obstacles, within the robot's speed limits.
//! - [`targets`]: turns a plan into hand-eye targets at the controller's rate (slerp along the plan,
//!   hands carried with the head in the pose they had).

pub mod camera;
pub mod goal;
pub mod obstacles;
pub mod planner;
pub mod targets;
