//! `headctl msg` and `headctl interface` as a script sees them (no DDS).

use std::io::Write;
use std::process::{Command, Stdio};

fn headctl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_headctl"))
}

fn encode(input: &str) -> (String, Option<i32>) {
    let mut child = headctl()
        .args(["msg", "encode"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("headctl runs");
    child
        .stdin
        .take()
        .unwrap()
        .write_all(input.as_bytes())
        .unwrap();
    let out = child.wait_with_output().unwrap();
    (String::from_utf8(out.stdout).unwrap(), out.status.code())
}

/// Pose{position (1, 2, 3), orientation (0, 0, 0, 1)}: header 00 01 00 00, then seven little-endian doubles.
const KNOWN_POSE_HEX: &str = concat!(
    "00010000",         // CDR little endian, options 0
    "000000000000f03f", // position.x = 1.0
    "0000000000000040", // position.y = 2.0
    "0000000000000840", // position.z = 3.0
    "0000000000000000", // orientation.x
    "0000000000000000", // orientation.y
    "0000000000000000", // orientation.z
    "000000000000f03f", // orientation.w = 1.0
);

#[test]
fn encode_of_a_known_pose_gives_the_known_bytes() {
    let (out, code) = encode(
        "{\"type\": \"geometry_msgs/msg/Pose\", \"value\": {\"position\": {\"x\": 1, \"y\": 2, \"z\": 3}}}\n",
    );
    assert_eq!(out, format!("{KNOWN_POSE_HEX}\n"));
    assert_eq!(code, Some(0));
}

#[test]
fn encode_answers_every_line_and_names_the_bad_field() {
    let (out, code) = encode(concat!(
        "{\"type\": \"geometry_msgs/msg/PoseStamped\", \"value\": {\"pose\": {\"orientation\": {\"w\": \"a\"}}}}\n",
        "{\"type\": \"geometry_msgs/Pose\", \"value\": {\"position\": {\"x\": 1, \"y\": 2, \"z\": 3}}}\n",
    ));
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(
        lines,
        [
            "error: pose.orientation.w: invalid type: string \"a\", expected f64",
            KNOWN_POSE_HEX
        ]
    );
    assert_eq!(code, Some(1));
}

#[test]
fn decode_prints_the_message_as_json() {
    let out = headctl()
        .args(["msg", "decode", "geometry_msgs/msg/Pose", KNOWN_POSE_HEX])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["position"]["y"], 2.0);
    assert_eq!(v["orientation"]["w"], 1.0);
}

#[test]
fn interface_show_prints_the_definition() {
    let out = headctl()
        .args(["interface", "show", "head_msgs/HandEyeTargets"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("geometry_msgs/Pose head"), "{text}");
    let out = headctl()
        .args(["interface", "show", "head_msgs/msg/Nope"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown interface 'head_msgs/msg/Nope'"));
}
