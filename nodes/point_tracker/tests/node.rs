//! The `point_tracker` executable over DDS, in a private network namespace (the test re-runs
//! itself under `unshare -n` with loopback multicast), with its own ROS_DOMAIN_ID.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use msgs::builtin_interfaces::msg::Time;
use msgs::geometry_msgs::msg::{Point, PointStamped};
use msgs::head_msgs::msg::TrackedPoint;
use msgs::sensor_msgs::msg::Image;
use msgs::std_msgs::msg::Header;
use msgs::std_srvs::srv::{TriggerRequest, TriggerResponse};
use node_runtime::{InitOptions, NetworkConfig, RosNode, Wire};
use opencv::core::{Mat, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use rand::SeedableRng;

const IN_NETNS: &str = "POINT_TRACKER_TEST_IN_NETNS";
const PERIOD_NS: i64 = 33_333_333;
const SHIFT_PX: (f64, f64) = (1.5, -1.0);

/// Re-runs this test inside a fresh network namespace; returns false when already inside.
fn reexec_in_netns(test: &str) -> bool {
    if std::env::var_os(IN_NETNS).is_some() {
        return false;
    }
    let exe = std::env::current_exe().unwrap();
    let status = Command::new("unshare")
        .args(["-n", "sh", "-c", "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && exec \"$0\" \"$@\""])
        .arg(exe)
        .args(["--exact", test, "--nocapture", "--test-threads=1"])
        .env(IN_NETNS, "1")
        .status()
        .expect("unshare (util-linux) must be available");
    assert!(
        status.success(),
        "{test} failed inside the network namespace"
    );
    true
}

struct Node(Child);
impl Drop for Node {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn_node(domain: u16, extra: &[&str]) -> Node {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_point_tracker"));
    cmd.args(["--ros-args", "-p", "history_length:=20"])
        .args(extra);
    cmd.env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_LOCALHOST_ONLY", "1")
        .stdout(Stdio::null());
    Node(cmd.spawn().expect("point_tracker binary"))
}

fn texture() -> Mat {
    let mut rng = rand::rngs::StdRng::seed_from_u64(21);
    let rgb = tracking::synth::texture(&mut rng, 700, 500).unwrap();
    let mut gray = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut gray, imgproc::COLOR_RGB2GRAY).unwrap();
    gray
}

/// Frame k: the texture moved by k * SHIFT_PX, 320×240 mono8 (small, so best effort loses none).
fn frame(texture: &Mat, k: i64) -> Image {
    let (dx, dy) = (SHIFT_PX.0 * k as f64, SHIFT_PX.1 * k as f64);
    let m = Mat::from_slice_2d(&[[1.0, 0.0, dx - 150.0], [0.0, 1.0, dy - 150.0]]).unwrap();
    let mut out = Mat::default();
    imgproc::warp_affine(
        texture,
        &mut out,
        &m,
        Size::new(320, 240),
        imgproc::INTER_LINEAR,
        opencv::core::BORDER_REFLECT,
        Scalar::all(0.0),
    )
    .unwrap();
    Image {
        header: Header {
            stamp: Time::from_nanos(1_000_000_000 + k * PERIOD_NS),
            frame_id: "nav_camera_optical_frame".into(),
        },
        height: 240,
        width: 320,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: 320,
        data: out.data_bytes().unwrap().to_vec(),
    }
}

fn query(stamp: Time, x: f64, y: f64) -> PointStamped {
    PointStamped {
        header: Header {
            stamp,
            frame_id: String::new(),
        },
        point: Point { x, y, z: 0.0 },
    }
}

#[test]
fn queries_over_dds() {
    if reexec_in_netns("queries_over_dds") {
        return;
    }
    let domain = 15;
    let _node = spawn_node(domain, &[]);

    let mut me = RosNode::try_init_with(
        InitOptions {
            name: "point_tracker_test".into(),
            namespace: "/".into(),
            args: vec![],
            network: NetworkConfig {
                domain_id: domain,
                localhost_only: true,
            },
            handle_signals: false,
            install_logger: false,
        },
        |_| {},
    )
    .unwrap();
    let sensor = node_runtime::qos::sensor(5);
    let images = me
        .create_publisher::<Image>("nav_camera/image_raw", sensor.clone())
        .unwrap();
    let queries = me
        .create_publisher::<PointStamped>("point_tracker/query", node_runtime::qos::reliable())
        .unwrap();
    let tracks = me
        .create_subscription::<TrackedPoint>("point_tracker/track", sensor)
        .unwrap();
    let reset = me
        .create_client::<TriggerRequest, TriggerResponse>("point_tracker/reset")
        .unwrap();

    let tex = texture();
    let drain = |received: &mut Vec<TrackedPoint>| {
        while let Ok(Some((t, _))) = tracks.take() {
            received.push(t);
        }
    };
    let mut received: Vec<TrackedPoint> = Vec::new();

    // Warm-up: images at 30 Hz and a query about the newest until a track comes back, which
    // proves discovery both ways (bounded: 15 s).
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut k: i64 = 0;
    while received.is_empty() {
        assert!(
            Instant::now() < deadline,
            "no track from point_tracker within 15 s"
        );
        images.publish(frame(&tex, k)).unwrap();
        std::thread::sleep(Duration::from_millis(33));
        if k % 10 == 5 {
            queries
                .publish(query(frame(&tex, k).header.stamp, 160.0, 120.0))
                .unwrap();
        }
        drain(&mut received);
        k += 1;
    }

    // Stream 15 more images; the tracks' stamps tell which images the node holds.
    received.clear();
    for _ in 0..15 {
        images.publish(frame(&tex, k)).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(33));
        drain(&mut received);
    }
    std::thread::sleep(Duration::from_millis(200));
    drain(&mut received);
    let held: Vec<i64> = received.iter().map(|t| t.header.stamp.as_nanos()).collect();
    assert!(
        held.len() >= 11,
        "only {} of 15 images answered",
        held.len()
    );
    let newest_ns = *held.last().unwrap();
    let old_ns = held[held.len() - 11]; // 10 images before the newest
    let frames_between = (newest_ns - old_ns) / PERIOD_NS;
    let last_id = received.last().unwrap().query_id;

    // A query about the image 10 frames old lands on the right point in the newest image.
    let (qx, qy) = (150.0, 110.0);
    queries
        .publish(query(Time::from_nanos(old_ns), qx, qy))
        .unwrap();
    let answer = wait_for(&tracks, |t| t.query_id > last_id);
    assert_eq!(
        answer.header.stamp.as_nanos(),
        newest_ns,
        "answered on the newest image"
    );
    let truth = (
        qx + SHIFT_PX.0 * frames_between as f64,
        qy + SHIFT_PX.1 * frames_between as f64,
    );
    let err = ((answer.x - truth.0).powi(2) + (answer.y - truth.1).powi(2)).sqrt();
    assert!(
        answer.visible && err < 1.0,
        "track {answer:?} is {err:.2} px from {truth:?} ({frames_between} frames later)"
    );
    let good_id = answer.query_id;

    // A pixel outside the image: refused with a visible = false track.
    queries
        .publish(query(Time::from_nanos(newest_ns), 320.0, 50.0))
        .unwrap();
    let refused = wait_for(&tracks, |t| t.query_id > good_id);
    assert!(!refused.visible, "{refused:?}");
    assert_eq!((refused.x, refused.y), (320.0, 50.0));

    // An image no longer in the history (20 kept): refused the same way.
    queries
        .publish(query(Time::from_nanos(1_000_000_000), 100.0, 100.0))
        .unwrap();
    let old = wait_for(&tracks, |t| t.query_id > refused.query_id);
    assert!(!old.visible && old.confidence == 0.0, "{old:?}");

    // reset: no more tracks until the next query.
    let response = smol::block_on(async {
        let call = reset.async_call_service(Wire(TriggerRequest::default()));
        futures::select! {
            r = futures::FutureExt::fuse(call) => r.ok(),
            _ = futures::FutureExt::fuse(smol::Timer::after(Duration::from_secs(10))) => None,
        }
    })
    .expect("reset answered within 10 s");
    assert!(response.0.success);
    std::thread::sleep(Duration::from_millis(100));
    drain(&mut Vec::new());
    for _ in 0..5 {
        images.publish(frame(&tex, k)).unwrap();
        k += 1;
        std::thread::sleep(Duration::from_millis(33));
    }
    std::thread::sleep(Duration::from_millis(200));
    let mut after = Vec::new();
    drain(&mut after);
    assert!(after.is_empty(), "tracks after reset: {after:?}");
}

/// The first received track matching `pred` (bounded: 5 s).
fn wait_for(
    tracks: &ros2_client::Subscription<TrackedPoint>,
    pred: impl Fn(&TrackedPoint) -> bool,
) -> TrackedPoint {
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        while let Ok(Some((t, _))) = tracks.take() {
            if pred(&t) {
                return t;
            }
        }
        assert!(Instant::now() < deadline, "no matching track within 5 s");
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_bad_parameter_stops_the_node_with_exit_code_2() {
    // In the namespace too, so a node that wrongly starts cannot reach the network.
    if reexec_in_netns("a_bad_parameter_stops_the_node_with_exit_code_2") {
        return;
    }
    for (arg, name) in [
        ("history_length:=1", "history_length"),
        ("backend:=magic", "backend"),
        ("lk.window_px:=4", "lk.window_px"),
        ("lk.window_px:=6", "lk.window_px"),
        ("onnx.threads:=0", "onnx.threads"),
        ("history_length:=lots", "history_length"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_point_tracker"))
            .args(["--ros-args", "-p", arg])
            .env("ROS_DOMAIN_ID", "231")
            .env("ROS_LOCALHOST_ONLY", "1")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{arg}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(name) && err.lines().count() == 1,
            "{arg}: {err}"
        );
    }
}
