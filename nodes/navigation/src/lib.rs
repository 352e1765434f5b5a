//! Navigation logic of HEAD, free of DDS.
//!
//! - Cameras and the goal's jump gate come from `vision_geometry` (shared with reaching and the arbiter).
//! - [`goal`]: the goal's 3D position from the tracked pixel over several head poses (ray triangulation),
//!   or from the reach camera's depth where the goal ray meets it.
//! - [`obstacles`]: obstacles in the horizontal plane from a depth image.
//! - [`planner`]: the `geometric` backend: T future eye poses that walk towards the goal, slow down
//!   near it, keep it in view and steer around obstacles, within the robot's speed limits.
//! - [`onnx_model`]: the `onnx` backend: a learned model behind the navigation ONNX contract v1.
//! - [`targets`]: turns a plan into hand-eye targets at the controller's rate (slerp along the plan,
//!   hands carried with the head in the pose they had).
//! - [`frames`]: the fixed head frames (cameras, `head_track`) from the robot description.
//! - [`depth`]: REP-118 depth images (32FC1 m, 16UC1 mm).
//! - [`navigator`]: the node's logic on message types (validation, staleness, planning, hold),
//!   which the `navigation` binary wires to DDS.
//! - [`eval`]: the open-loop evaluation of the paper (Table 3) on a navigation dataset.

pub mod depth;
pub mod eval;
pub mod frames;
pub mod goal;
pub mod navigator;
pub mod obstacles;
pub mod onnx_model;
pub mod params;
pub mod planner;
pub mod route;
pub mod targets;
