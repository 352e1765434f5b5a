//! Kinematics of a URDF robot: forward kinematics of every link and frame, 6×n frame
//! Jacobians (world-aligned or local, fixed or floating base), centre of mass and its Jacobian.
//!
//! [`Model`] is built once from a URDF (via `urdf-rs`); [`Data`] is its preallocated
//! workspace, and [`Data::forward`] and the Jacobian functions do not allocate.
//!
//! ```no_run
//! use kinematics::{Base, Data, Model, ReferenceFrame, G1_MOTOR_JOINT_NAMES};
//! let model = Model::from_urdf_file("urdf/g1_29dof.urdf")?.with_joint_order(&G1_MOTOR_JOINT_NAMES)?;
//! let mut data = Data::new(&model);
//! let q = vec![0.0; model.dof_count()];
//! data.forward(&model, &nalgebra::Isometry3::identity(), &q)?;
//! let hand = model.link("left_hand_track")?;
//! let mut jacobian = nalgebra::DMatrix::zeros(6, 6 + model.dof_count());
//! data.frame_jacobian(&model, hand, ReferenceFrame::WorldAligned, Base::Floating, &mut jacobian)?;
//! # Ok::<(), kinematics::KinematicsError>(())
//! ```

mod data;
mod model;

pub use data::{integrate_base, Base, Data, ReferenceFrame};
pub use model::{CollisionShape, Joint, JointKind, JointLimits, Link, Model, Shape};

/// Errors of model loading and kinematic queries.
#[derive(Debug, thiserror::Error)]
pub enum KinematicsError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("invalid URDF: {0}")]
    Urdf(String),
    #[error("invalid joint order: {0}")]
    JointOrder(String),
    #[error("unknown frame '{0}'")]
    UnknownFrame(String),
    #[error("configuration has {got} joint values, the model has {expected} moving joints")]
    ConfigurationLength { expected: usize, got: usize },
    #[error("Jacobian output must be {rows}×{cols}, got {got_rows}×{got_cols}")]
    JacobianShape {
        rows: usize,
        cols: usize,
        got_rows: usize,
        got_cols: usize,
    },
}

/// The 29 G1 joints in Unitree motor order (`LowCmd.motor_cmd[i]`, policy action order,
/// MuJoCo `qpos[7:36]`), from the deployment fact sheet §1.2. For `g1_29dof.urdf` it equals
/// the URDF joint order.
pub const G1_MOTOR_JOINT_NAMES: [&str; 29] = [
    "left_hip_pitch_joint",
    "left_hip_roll_joint",
    "left_hip_yaw_joint",
    "left_knee_joint",
    "left_ankle_pitch_joint",
    "left_ankle_roll_joint",
    "right_hip_pitch_joint",
    "right_hip_roll_joint",
    "right_hip_yaw_joint",
    "right_knee_joint",
    "right_ankle_pitch_joint",
    "right_ankle_roll_joint",
    "waist_yaw_joint",
    "waist_roll_joint",
    "waist_pitch_joint",
    "left_shoulder_pitch_joint",
    "left_shoulder_roll_joint",
    "left_shoulder_yaw_joint",
    "left_elbow_joint",
    "left_wrist_roll_joint",
    "left_wrist_pitch_joint",
    "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint",
    "right_shoulder_roll_joint",
    "right_shoulder_yaw_joint",
    "right_elbow_joint",
    "right_wrist_roll_joint",
    "right_wrist_pitch_joint",
    "right_wrist_yaw_joint",
];
