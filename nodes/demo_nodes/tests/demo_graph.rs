//! DDS integration tests: the demo binaries on the node runtime, observed by a ros2-client
//! node in the test. Each test has its own ROS_DOMAIN_ID and uses localhost-only discovery;
//! the project's test command runs them inside a private network namespace.

use std::{
    io::Read,
    process::{Child, Command, ExitStatus, Stdio},
    time::{Duration, Instant},
};

use futures::FutureExt;
use msgs::{
    diagnostic_msgs::msg::DiagnosticArray,
    geometry_msgs::msg::{PoseStamped, Quaternion},
    rcl_interfaces::msg::Log,
    std_msgs::msg::String as StringMsg,
};
use node_runtime::{
    qos,
    ros2_client::{self, Name, NodeName, NodeOptions, Subscription},
    topic_type, NetworkConfig,
};

/// Upper bound for discovery plus the first messages in the tests below.
const DISCOVERY_TIMEOUT: Duration = Duration::from_secs(20);
const POLL: Duration = Duration::from_millis(10);

/// A child process killed when the test ends, however it ends.
struct NodeProcess(Child);

impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(bin: &str, domain: u16, args: &[&str]) -> NodeProcess {
    let child = Command::new(bin)
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_LOCALHOST_ONLY", "1")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {bin}: {e}"));
    NodeProcess(child)
}

struct Observer {
    node: ros2_client::Node,
    _context: ros2_client::Context,
}

fn observer(domain: u16) -> Observer {
    let context = NetworkConfig {
        domain_id: domain,
        localhost_only: true,
    }
    .create_context()
    .expect("observer context");
    let mut node = context
        .new_node(
            NodeName::new("/", "test_observer").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .expect("observer node");
    let spinner = node.spinner().expect("spinner");
    smol::spawn(spinner.spin()).detach();
    Observer {
        node,
        _context: context,
    }
}

impl Observer {
    fn subscribe<T: msgs::RosMessage>(
        &mut self,
        topic: &str,
        qos: ros2_client::QosProfile,
    ) -> Subscription<T> {
        let t = self
            .node
            .create_topic(&Name::parse(topic).unwrap(), topic_type::<T>(), &qos)
            .unwrap();
        self.node.create_subscription(&t, Some(qos)).unwrap()
    }

    fn publisher<T: msgs::RosMessage>(
        &mut self,
        topic: &str,
        qos: ros2_client::QosProfile,
    ) -> ros2_client::Publisher<T> {
        let t = self
            .node
            .create_topic(&Name::parse(topic).unwrap(), topic_type::<T>(), &qos)
            .unwrap();
        self.node.create_publisher(&t, Some(qos)).unwrap()
    }
}

/// The first message on `sub` for which `pred` holds, within `timeout`.
fn wait_for<T>(
    sub: &Subscription<T>,
    timeout: Duration,
    mut pred: impl FnMut(&T) -> bool,
) -> Option<T>
where
    T: 'static + serde::de::DeserializeOwned,
{
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        while let Ok(Some((msg, _))) = sub.take() {
            if pred(&msg) {
                return Some(msg);
            }
        }
        std::thread::sleep(POLL);
    }
    None
}

fn drain<T: 'static + serde::de::DeserializeOwned>(sub: &Subscription<T>) -> Vec<T> {
    let mut out = Vec::new();
    while let Ok(Some((msg, _))) = sub.take() {
        out.push(msg);
    }
    out
}

fn stderr_of(p: &mut NodeProcess) -> String {
    let mut s = String::new();
    if let Some(mut e) = p.0.stderr.take() {
        let _ = e.read_to_string(&mut s);
    }
    s
}

const TALKER: &str = env!("CARGO_BIN_EXE_talker");
const POSE_LISTENER: &str = env!("CARGO_BIN_EXE_pose_listener");

#[test]
fn remap_moves_the_talker_to_the_new_topic() {
    let domain = 5;
    let mut obs = observer(domain);
    let remapped = obs.subscribe::<StringMsg>("/remapped_chatter", qos::reliable());
    let original = obs.subscribe::<StringMsg>("/chatter", qos::reliable());
    let _talker = spawn(
        TALKER,
        domain,
        &[
            "--ros-args",
            "-r",
            "chatter:=/remapped_chatter",
            "-p",
            "rate_hz:=20",
        ],
    );
    let got = wait_for(&remapped, DISCOVERY_TIMEOUT, |m| {
        m.data.starts_with("hello ")
    });
    assert!(got.is_some(), "no message on the remapped topic");
    // More messages keep coming on the remapped topic, and none on the original name.
    assert!(wait_for(&remapped, Duration::from_secs(2), |_| true).is_some());
    assert!(
        drain(&original).is_empty(),
        "talker still publishes on /chatter"
    );
}

#[test]
fn params_file_and_p_override_set_the_text() {
    let domain = 6;
    let dir = std::env::temp_dir().join(format!("demo_nodes_params_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("talker.yaml");
    std::fs::write(
        &file,
        "/**:\n  ros__parameters:\n    prefix: from_wildcard\n    rate_hz: 20\n\
         talker:\n  ros__parameters:\n    prefix: from_file\n    mode: plain\n",
    )
    .unwrap();
    let file = file.to_str().unwrap();
    let mut obs = observer(domain);
    let chatter = obs.subscribe::<StringMsg>("/chatter", qos::reliable());

    let from_file = spawn(TALKER, domain, &["--ros-args", "--params-file", file]);
    let got = wait_for(&chatter, DISCOVERY_TIMEOUT, |_| true).expect("no message");
    assert_eq!(
        got.data, "from_file",
        "by-name section beats the wildcard, mode from file"
    );
    drop(from_file);

    let _overridden = spawn(
        TALKER,
        domain,
        &[
            "--ros-args",
            "--params-file",
            file,
            "-p",
            "prefix:=from_cli",
        ],
    );
    let got = wait_for(&chatter, DISCOVERY_TIMEOUT, |m| m.data != "from_file");
    assert_eq!(
        got.expect("no message from the second talker").data,
        "from_cli"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_parameter_exits_2_with_one_line_naming_it() {
    for (arg, expected) in [
        (
            "rate_hz:=-3",
            "error: parameter 'rate_hz' = -3 is out of range [1, 1000]",
        ),
        (
            "mode:=loud",
            "error: parameter 'mode' = \"loud\" is not one of [\"counter\", \"plain\", \"shout\"]",
        ),
        (
            "rate_hz:=fast",
            "error: parameter 'rate_hz' = \"fast\" has type string, expected double",
        ),
    ] {
        let out = Command::new(TALKER)
            .args(["--ros-args", "-p", arg])
            .env("ROS_DOMAIN_ID", "7")
            .env("ROS_LOCALHOST_ONLY", "1")
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{arg}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(stderr.trim_end(), expected, "{arg}");
    }
}

/// Wait for exit, polling; `None` if still running at `timeout`.
fn wait_exit(p: &mut NodeProcess, timeout: Duration) -> Option<(ExitStatus, Duration)> {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if let Ok(Some(status)) = p.0.try_wait() {
            return Some((status, start.elapsed()));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    None
}

#[test]
fn sigint_and_sigterm_stop_a_node_within_one_second() {
    let domain = 8;
    let mut obs = observer(domain);
    let chatter = obs.subscribe::<StringMsg>("/chatter", qos::reliable());
    for (signal, name) in [(libc::SIGINT, "SIGINT"), (libc::SIGTERM, "SIGTERM")] {
        let mut talker = spawn(TALKER, domain, &["--ros-args", "-p", "rate_hz:=20"]);
        drain(&chatter);
        assert!(
            wait_for(&chatter, DISCOVERY_TIMEOUT, |_| true).is_some(),
            "talker never published"
        );
        // SAFETY: kill(2) on our own child's pid.
        let rc = unsafe { libc::kill(talker.0.id() as libc::pid_t, signal) };
        assert_eq!(rc, 0);
        let (status, took) = wait_exit(&mut talker, Duration::from_secs(5))
            .unwrap_or_else(|| panic!("talker still running 5 s after {name}"));
        eprintln!(
            "{name}: talker exited in {:.1} ms",
            took.as_secs_f64() * 1e3
        );
        assert!(status.success(), "{name}: exit status {status}");
        assert!(took < Duration::from_secs(1), "{name}: took {took:?}");
        let log = stderr_of(&mut talker);
        assert!(
            log.contains("talker stopped"),
            "shutdown action did not run:\n{log}"
        );
    }
}

fn pose(x: f64) -> PoseStamped {
    let mut p = PoseStamped::default();
    p.header.frame_id = "world".into();
    p.pose.position.x = x;
    p.pose.orientation = Quaternion {
        x: 0.0,
        y: 0.0,
        z: 0.0,
        w: 1.0,
    };
    p
}

fn counter(d: &DiagnosticArray, key_suffix: &str) -> Option<u64> {
    d.status
        .iter()
        .flat_map(|s| s.values.iter())
        .find(|kv| kv.key.ends_with(key_suffix))
        .and_then(|kv| kv.value.parse().ok())
}

#[test]
fn nan_pose_is_dropped_and_counted_good_pose_is_echoed() {
    let domain = 9;
    let mut obs = observer(domain);
    let accepted = obs.subscribe::<PoseStamped>("/pose_listener/accepted", qos::reliable());
    let diagnostics =
        obs.subscribe::<DiagnosticArray>("/pose_listener/diagnostics", qos::reliable());
    // Keep a few: a keep-last-1 writer may collapse the three poses of one round into one.
    let poses = obs.publisher::<PoseStamped>(
        "/pose",
        qos::reliable().history(ros2_client::qos::History::KeepLast { depth: 10 }),
    );
    let _listener = spawn(
        POSE_LISTENER,
        domain,
        &["--ros-args", "-p", "diagnostics_hz:=5.0"],
    );

    // Discovery takes a moment: keep sending one bad and one good pose until the good one
    // comes back, then check what came back and what was counted.
    const GOOD_X: f64 = 1.5;
    let mut bad_quaternion = pose(0.0);
    bad_quaternion.pose.orientation.w = 0.5;
    let deadline = Instant::now() + DISCOVERY_TIMEOUT;
    let mut echoed = Vec::new();
    while Instant::now() < deadline && echoed.is_empty() {
        for p in [pose(f64::NAN), bad_quaternion.clone(), pose(GOOD_X)] {
            poses.publish(p).unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
        std::thread::sleep(Duration::from_millis(100));
        echoed = drain(&accepted);
    }
    assert!(!echoed.is_empty(), "good pose never echoed");
    std::thread::sleep(Duration::from_millis(200));
    echoed.extend(drain(&accepted));
    assert!(
        echoed
            .iter()
            .all(|p| p.pose.position.x == GOOD_X && p.pose.orientation.w == 1.0),
        "a bad pose was echoed: {echoed:?}"
    );
    let report = wait_for(&diagnostics, Duration::from_secs(5), |d| {
        counter(d, "/pose/dropped/non_finite").unwrap_or(0) >= 1
            && counter(d, "/pose/dropped/non_unit_quaternion").unwrap_or(0) >= 1
            && counter(d, "/pose/accepted").unwrap_or(0) >= 1
    })
    .expect("diagnostics never counted the drops");
    assert_eq!(
        report.status[0].level,
        msgs::diagnostic_msgs::msg::DiagnosticStatus::WARN
    );
    assert!(
        report.status[0].name.contains("/pose_listener"),
        "{:?}",
        report.status[0]
    );
}

#[test]
fn node_name_and_namespace_appear_in_ros_discovery_info() {
    let domain = 10;
    let obs = observer(domain);
    let events = obs.node.status_receiver().expect("spinner running");
    let _talker = spawn(
        TALKER,
        domain,
        &["--ros-args", "-r", "__node:=speaker", "-r", "__ns:=/demo"],
    );
    let found = smol::block_on(async {
        let deadline = Instant::now() + DISCOVERY_TIMEOUT;
        while Instant::now() < deadline {
            futures::select! {
                ev = events.recv().fuse() => {
                    if let Ok(ros2_client::NodeEvent::ParticipantEntities(info)) = ev {
                        if info.nodes().iter().any(|n| n.name() == "speaker" && n.namespace() == "/demo") {
                            return true;
                        }
                    }
                }
                _ = smol::Timer::after(Duration::from_millis(200)).fuse() => {}
            }
        }
        false
    });
    assert!(
        found,
        "node /demo/speaker not announced in ros_discovery_info"
    );
}

#[test]
fn log_lines_reach_rosout() {
    let domain = 11;
    let mut obs = observer(domain);
    // /rosout is reliable and transient local (depth 1), so a late reader still gets the
    // node's last line.
    let rosout = obs.subscribe::<Log>(
        "/rosout",
        qos::latched().lifespan(Some(Duration::from_secs(10))),
    );
    let _talker = spawn(TALKER, domain, &["--ros-args", "-r", "__ns:=/demo"]);
    let line = wait_for(&rosout, DISCOVERY_TIMEOUT, |l| l.name == "demo.talker")
        .expect("no /rosout line from demo.talker");
    assert_eq!(line.level, Log::INFO);
    assert!(line.msg.contains("publishing on /demo/chatter"), "{line:?}");
}
