//! `headctl launch` with the demo nodes: prefixed output, remap and parameters reach the node, respawn,
//! SIGINT stops everything within 2 s, a failing node ends the launch with a failure.
//! Needs the demo nodes next to headctl (`cargo build -p demo-nodes`) and a private network namespace.

mod common;

use std::time::{Duration, Instant};

use common::*;

fn write_launch(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("headctl-launch-it-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

const TWO_NODES: &str = r#"
launch:
- arg: {name: prefix, default: "launch test"}
- node:
    pkg: demo_nodes
    exec: talker
    name: talker
    param:
    - {name: rate_hz, value: 20.0}
    - {name: prefix, value: $(var prefix)}
    remap:
    - {from: chatter, to: launch_test_chatter}
    respawn: true
    respawn_delay: 0.2
- node:
    pkg: demo_nodes
    exec: pose_listener
    name: listener
"#;

#[test]
fn two_nodes_prefixed_remapped_respawned_and_stopped_by_sigint() {
    sibling_binary("talker");
    sibling_binary("pose_listener");
    const DOMAIN: u16 = 16;
    let file = write_launch("two_nodes.yaml", TWO_NODES);
    let mut cmd = headctl(DOMAIN);
    cmd.args(["launch", file.to_str().unwrap(), "prefix:=remapped"]);
    let mut launch = spawn_piped(cmd);
    let out = Output::capture(&mut launch);

    // Both started, and the output of each carries its tag.
    let both_started = out.wait_for(Duration::from_secs(10), |_| {
        out.started_pids("talker-1").len() == 1 && out.started_pids("listener-2").len() == 1
    });
    assert!(both_started.is_some(), "{:#?}", out.snapshot());
    assert!(
        out.wait_for(Duration::from_secs(10), |l| l.starts_with("[talker-1] ")
            && l.contains("launch_test_chatter"))
            .is_some(),
        "talker's own log line (naming the remapped topic) is prefixed: {:#?}",
        out.snapshot()
    );
    assert!(
        out.wait_for(Duration::from_secs(10), |l| l.starts_with("[listener-2] "))
            .is_some(),
        "{:#?}",
        out.snapshot()
    );

    // The remap and the parameter reached the talker: its text arrives on the remapped topic.
    let mut echo = headctl(DOMAIN);
    echo.args([
        "topic",
        "echo",
        "/launch_test_chatter",
        "std_msgs/msg/String",
        "--once",
        "--timeout",
        "10",
    ]);
    let echoed = echo.output().unwrap();
    let text = String::from_utf8_lossy(&echoed.stdout);
    assert!(
        echoed.status.success(),
        "{text} {}",
        String::from_utf8_lossy(&echoed.stderr)
    );
    assert!(text.starts_with("data: remapped "), "{text}");

    // Kill the talker: it comes back with a new pid.
    let first = out.started_pids("talker-1")[0];
    signal(first, SIGKILL);
    let respawned = out.wait_for(Duration::from_secs(5), |_| {
        out.started_pids("talker-1").len() >= 2
    });
    assert!(respawned.is_some(), "no respawn: {:#?}", out.snapshot());
    let second = out.started_pids("talker-1")[1];
    assert_ne!(first, second);
    assert!(out.snapshot().iter().any(
        |l| l.contains("[ERROR] [talker-1]: process has died") && l.contains("signal SIGKILL")
    ));

    // SIGINT stops everything within 2 s.
    std::thread::sleep(Duration::from_millis(500));
    let listener = out.started_pids("listener-2")[0];
    let t0 = Instant::now();
    signal(launch.id() as i32, SIGINT);
    let status = wait_with_timeout(&mut launch, Duration::from_secs(10));
    let stop_time = t0.elapsed();
    assert!(
        stop_time < Duration::from_secs(2),
        "launch took {stop_time:?} to stop"
    );
    assert!(status.success(), "{status:?}");
    assert!(!process_exists(second) && !process_exists(listener));
    let lines = out.snapshot();
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("[INFO] [talker-1]: process has finished cleanly")),
        "{lines:#?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("[INFO] [listener-2]: process has finished cleanly")),
        "{lines:#?}"
    );
}

#[test]
fn a_failing_node_without_respawn_ends_the_launch_with_failure() {
    sibling_binary("talker");
    const DOMAIN: u16 = 19;
    // rate_hz 0 is outside the talker's declared range: it exits 2 at start.
    let file = write_launch(
        "failing.yaml",
        "launch:\n- node: {exec: talker, name: bad_talker, param: [{name: rate_hz, value: 0.0}]}\n- node: {exec: pose_listener, name: listener}\n",
    );
    let mut cmd = headctl(DOMAIN);
    cmd.args(["launch", file.to_str().unwrap()]);
    let mut launch = spawn_piped(cmd);
    let out = Output::capture(&mut launch);
    let status = wait_with_timeout(&mut launch, Duration::from_secs(15));
    let lines = out.snapshot();
    assert_eq!(status.code(), Some(1), "{lines:#?}");
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("[bad_talker-1] ") && l.contains("rate_hz")),
        "{lines:#?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("[ERROR] [bad_talker-1]: process has died")
                && l.contains("exit code 2")),
        "{lines:#?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("bad_talker-1 failed and does not respawn")),
        "{lines:#?}"
    );
}

#[test]
fn launch_file_errors_name_file_line_and_key() {
    let file = write_launch(
        "broken.yaml",
        "launch:\n- arg: {name: robot}\n- node: {exec: talker, name: $(var robot)}\n",
    );
    let out = headctl(12)
        .args(["launch", file.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.yaml: launch[0]: argument 'robot' is required and has no default: pass robot:=VALUE"), "{err}");
    assert!(err.contains("line 2"), "{err}");
}
