//! QP inverse kinematics in the shape of mink, on top of the `kinematics` crate.
//!
//! A [`Configuration`] (root pose + joints) is driven by [`Task`]s (each an error and its
//! Jacobian: [`FrameTask`], [`OrientationTask`], [`PostureTask`], [`ComTask`], [`DampingTask`])
//! under [`Limit`]s (each rows of G·Δq ≤ h: [`ConfigurationLimit`], [`VelocityLimit`],
//! [`CollisionAvoidanceLimit`]). [`solve_ik`] stacks them into one QP solved by clarabel and
//! returns a velocity; [`Configuration::integrate_inplace`] applies it; [`solve_to_tolerance`]
//! iterates until the goals are met and reports [`IkStatus`].

pub mod box_qp;
pub mod cli;
mod configuration;
pub mod g1;
mod limits;
mod solve;
mod tasks;

pub use configuration::Configuration;
pub use limits::{
    closest_points_between_segments, Capsule, CollisionAvoidanceLimit, ConfigurationLimit,
    Inequalities, JointRangeLimit, Limit, VelocityLimit, DEFAULT_COLLISION_GAIN,
    DEFAULT_CONFIGURATION_LIMIT_GAIN,
};
pub use solve::{
    goals_out_of_reach, solve_ik, solve_ik_with_clarabel, solve_to_tolerance,
    solve_to_tolerance_with_primary, solver_statistics, IkSolution, IkStatus, SolveOptions,
    SolverStatistics,
};
pub use tasks::{
    orientation_error, ComTask, DampingTask, FrameTask, OrientationTask, PostureTask, Task,
};

pub use kinematics;

/// Errors of the IK crate.
#[derive(Debug, thiserror::Error)]
pub enum IkError {
    #[error(transparent)]
    Kinematics(#[from] kinematics::KinematicsError),
    #[error("invalid input: {0}")]
    Input(String),
    #[error("QP solver failed: {0}")]
    Solver(String),
}
