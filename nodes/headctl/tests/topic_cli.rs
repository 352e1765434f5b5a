//! `headctl topic pub` → `headctl topic echo --once`, type discovery, list and hz, in one private
//! network namespace (each test its own ROS_DOMAIN_ID).

mod common;

use common::*;
use msgs::head_msgs::msg::HandEyeTargets;

const TARGETS_YAML: &str = "{header: {stamp: {sec: 12, nanosec: 500}, frame_id: world}, \
    head: {position: {x: 1.5, y: -0.25, z: 1.2}, orientation: {x: 0.0, y: 0.0, z: 0.3826834323650898, w: 0.9238795325112867}}, \
    left_hand: {position: {x: 0.3, y: 0.2, z: 0.9}}, right_hand: {position: {x: 0.3, y: -0.2, z: 0.1e-3}}, source: 2}";

#[test]
fn pub_once_then_echo_once_round_trips_hand_eye_targets() {
    const DOMAIN: u16 = 20;
    let mut echo = headctl(DOMAIN);
    echo.args([
        "topic",
        "echo",
        "/teleop/targets",
        "head_msgs/msg/HandEyeTargets",
        "--once",
        "--timeout",
        "20",
    ]);
    let echo = spawn_piped(echo);
    let publish = headctl(DOMAIN)
        .args([
            "topic",
            "pub",
            "/teleop/targets",
            "head_msgs/HandEyeTargets",
            TARGETS_YAML,
            "--once",
        ])
        .output()
        .unwrap();
    assert!(
        publish.status.success(),
        "{}",
        String::from_utf8_lossy(&publish.stderr)
    );
    let echoed = echo.wait_with_output().unwrap();
    assert!(
        echoed.status.success(),
        "{}",
        String::from_utf8_lossy(&echoed.stderr)
    );
    let text = String::from_utf8(echoed.stdout).unwrap();
    assert!(text.ends_with("\n---\n"), "{text}");
    let got: HandEyeTargets = serde_yaml::from_str(text.trim_end_matches("---\n")).unwrap();
    let sent: HandEyeTargets = serde_yaml::from_str(TARGETS_YAML).unwrap();
    assert_eq!(got, sent);
    assert_eq!(got.head.orientation.z, 0.3826834323650898);
    assert_eq!(got.right_hand.position.z, 0.1e-3);
}

#[test]
fn echo_finds_the_type_and_qos_of_a_best_effort_publisher() {
    const DOMAIN: u16 = 21;
    let mut publisher = headctl(DOMAIN);
    publisher.args([
        "topic",
        "pub",
        "/joint_states_test",
        "sensor_msgs/msg/JointState",
        "{name: [a, b], position: [0.5, -1.0]}",
    ]);
    publisher.args([
        "--rate",
        "20",
        "--qos-reliability",
        "best_effort",
        "--quiet",
    ]);
    let mut publisher = spawn_piped(publisher);
    let echoed = headctl(DOMAIN)
        .args([
            "topic",
            "echo",
            "/joint_states_test",
            "--once",
            "--timeout",
            "15",
        ])
        .output()
        .unwrap();
    let list = headctl(DOMAIN)
        .args(["topic", "list", "-t"])
        .output()
        .unwrap();
    let _ = publisher.kill();
    let _ = publisher.wait();
    assert!(
        echoed.status.success(),
        "{}",
        String::from_utf8_lossy(&echoed.stderr)
    );
    let text = String::from_utf8(echoed.stdout).unwrap();
    assert!(
        text.contains("name:\n- a\n- b\nposition:\n- 0.5\n- -1.0\n"),
        "{text}"
    );
    let list = String::from_utf8(list.stdout).unwrap();
    assert!(
        list.lines()
            .any(|l| l == "/joint_states_test [sensor_msgs/msg/JointState]"),
        "{list}"
    );
}

#[test]
fn echo_of_a_missing_topic_says_so() {
    let out = headctl(13)
        .args(["topic", "echo", "/nobody_here", "--timeout", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("topic '/nobody_here' not found"), "{err}");
}

#[test]
fn pub_of_values_that_do_not_fit_exits_2_naming_the_field() {
    let out = headctl(14)
        .args([
            "topic",
            "pub",
            "/t",
            "head_msgs/msg/HandEyeTargets",
            "{left_hand: {orientation: {w: high}}}",
            "--once",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("left_hand.orientation.w: invalid type: string \"high\", expected f64"),
        "{err}"
    );
    let out = headctl(14)
        .args(["topic", "pub", "/t", "head_msgs/msg/Nope", "{}"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn hz_reports_the_publishing_rate() {
    const DOMAIN: u16 = 22;
    let mut publisher = headctl(DOMAIN);
    publisher.args([
        "topic",
        "pub",
        "/hz_test",
        "std_msgs/msg/Bool",
        "{data: true}",
        "--rate",
        "20",
        "--quiet",
    ]);
    let mut publisher = spawn_piped(publisher);
    let hz = headctl(DOMAIN)
        .args(["topic", "hz", "/hz_test", "--duration", "4"])
        .output()
        .unwrap();
    let _ = publisher.kill();
    let _ = publisher.wait();
    let text = String::from_utf8(hz.stdout).unwrap();
    let last_rate: f64 = text
        .lines()
        .filter_map(|l| l.strip_prefix("average rate: "))
        .next_back()
        .unwrap_or_else(|| panic!("no rate in {text}"))
        .parse()
        .unwrap();
    assert!((15.0..25.0).contains(&last_rate), "{text}");
}
