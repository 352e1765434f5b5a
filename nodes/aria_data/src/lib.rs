//! `aria-data`: turns Project Aria recordings (RGB frames, MPS trajectory, semi-dense points, eye gaze,
//! Fisheye624 calibration) into the goal-conditioned navigation samples (I_t, C_{t:t+T}, g_t) of HEAD.

pub mod aria;
pub mod camera;
pub mod cli;
pub mod dataset;
pub mod error;
pub mod goal;
pub mod mps;
pub mod robot;
pub mod undistort;

pub use error::DataError;
