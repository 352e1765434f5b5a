//! Geometry the perception nodes share, written once: the pinhole camera of a
//! `sensor_msgs/CameraInfo` (`camera`) and the gate that refuses a jump of a 3D estimate until it is
//! confirmed (`gate`). Pure Rust on nalgebra: no DDS, OpenCV or ONNX Runtime, so a node that needs
//! one of these concepts does not pull in another node or a vision backend.

pub mod camera;
pub mod gate;
