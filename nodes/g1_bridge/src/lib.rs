//! The G1 bridge's logic, free of DDS: the safety chain that turns `joint_command` into sealed
//! `LowCmd`s (see [`safety`]), and the joint-name ↔ motor-index map.

pub mod safety;
