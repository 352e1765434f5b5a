//! Whole-body control logic of HEAD, free of DDS: the learned three-point tracking policy's exact
//! observation and action (fact sheet §2), its ONNX backend, and target interpolation.

pub mod fk;
pub mod g1;
pub mod kinematic_tracker;
pub mod observation;
#[cfg(feature = "onnx")]
pub mod policy;
pub mod targets;
