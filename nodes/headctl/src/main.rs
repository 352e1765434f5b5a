//! `headctl`: the operator's command line for HEAD on ROS 2, with `ros2` CLI habits and no ROS 2 install.
//!
//! Each verb lives in its own module with its own clap subcommand enum; adding a verb is one module and
//! one line in [`Verb`] and [`main`].

use clap::{Parser, Subcommand};

/// The launch-file property test measures what a parse holds (`hostile-input`).
#[cfg(test)]
#[global_allocator]
static ALLOCATOR: hostile_input::MeteredAllocator = hostile_input::MeteredAllocator;

mod bag;
mod interface;
mod kinematics;
mod launch;
mod msg;
mod topic;
mod types;

#[derive(Debug, Parser)]
#[command(
    name = "headctl",
    version,
    about = "HEAD on ROS 2 command line (msg, interface, launch, topic)"
)]
struct Cli {
    #[command(subcommand)]
    verb: Verb,
}

#[derive(Debug, Subcommand)]
enum Verb {
    /// Encode and decode messages as CDR bytes.
    #[command(subcommand)]
    Msg(msg::MsgCommand),
    /// List and show interface definitions.
    #[command(subcommand)]
    Interface(interface::InterfaceCommand),
    /// Record, play and inspect rosbag2 (MCAP) bags.
    #[command(subcommand)]
    Bag(bag::BagCommand),
    /// Run a ROS 2 YAML launch file: `headctl launch FILE [name:=value ...]`.
    Launch(launch::LaunchArgs),
    /// Topics over DDS: list, info, echo, pub, hz.
    #[command(subcommand)]
    Topic(topic::TopicCommand),
    /// Forward and inverse kinematics of a URDF over JSON lines.
    #[command(subcommand)]
    Kinematics(kinematics::KinematicsCommand),
    /// Human data: Aria recordings to goal-conditioned navigation samples, camera-model tools.
    #[command(subcommand)]
    Data(Box<aria_data::cli::DataCommand>),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.verb {
        Verb::Msg(cmd) => msg::run(cmd),
        Verb::Interface(cmd) => interface::run(cmd),
        Verb::Launch(args) => launch::run(args),
        Verb::Bag(cmd) => bag::run(cmd),
        Verb::Topic(cmd) => topic::run(cmd),
        Verb::Kinematics(cmd) => kinematics::run(cmd),
        Verb::Data(cmd) => aria_data::cli::run(*cmd),
    };
    match result {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("headctl: {e:#}");
            std::process::exit(1);
        }
    }
}
