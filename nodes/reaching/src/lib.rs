//! The HEAD reaching module as a library: goals (a pixel of the reach camera with its depth,
//! or a 3D point in any frame) become whole-body IK solutions and a smooth approach of
//! hand-eye targets. No DDS here; `main.rs` wires it to topics. See README.md.

pub mod approach;
pub mod depth;
pub mod params;
pub mod reacher;

pub use approach::{min_jerk, Approach, TargetPoses, WaypointPath};
pub use depth::{float_depth_image, DepthImage};
pub use params::{Body, HandChoice, IkParams, ParamError, Params, StandParams};
pub use reacher::{Aim, Counters, GoalOutcome, Hand, Reacher, HEAD_POSE_FRAME};

/// The URDF of this repository, used when `urdf_path` is empty.
pub const DEFAULT_URDF: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../urdf/g1_29dof.urdf");

/// Loads the robot description in the Unitree motor joint order.
pub fn load_model(urdf_path: &str) -> anyhow::Result<kinematics::Model> {
    use anyhow::Context;
    let path = if urdf_path.is_empty() {
        DEFAULT_URDF
    } else {
        urdf_path
    };
    kinematics::Model::from_urdf_file(path)
        .and_then(|m| m.with_joint_order(&kinematics::G1_MOTOR_JOINT_NAMES))
        .with_context(|| format!("parameter 'urdf_path': cannot load {path}"))
}
