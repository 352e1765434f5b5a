//! The G1 bridge: the safety chain that turns `joint_command` into sealed `LowCmd`s (see [`safety`]),
//! and the robot-side DDS participant ([`robot`]).

pub mod robot;
pub mod safety;
