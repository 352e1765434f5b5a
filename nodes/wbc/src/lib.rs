//! Whole-body control logic of HEAD, free of DDS: the learned three-point tracking policy's exact
//! observation and action (fact sheet §2), its ONNX backend, target interpolation, and the `locomotion`
//! backend's parts: a velocity-commanded walking policy, the head-target follower, the arms' IK and
//! the fall detector.

pub mod arm_reach;
pub mod crouch;
pub mod fk;
pub mod g1;
pub mod kinematic_tracker;
pub mod locomotion;
#[cfg(feature = "onnx")]
pub mod locomotion_controller;
#[cfg(feature = "onnx")]
pub mod locomotion_policy;
pub mod observation;
#[cfg(feature = "onnx")]
pub mod policy;
pub mod targets;
