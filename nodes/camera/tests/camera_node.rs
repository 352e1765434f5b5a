//! The `camera` executable over DDS, in a private network namespace (each test re-runs itself
//! under `unshare -n` with loopback multicast), with its own ROS_DOMAIN_ID.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use msgs::sensor_msgs::msg::{CameraInfo, Image};
use node_runtime::{InitOptions, NetworkConfig, RosNode};
use opencv::core::{Mat, Scalar, CV_16UC1, CV_8UC3};
use opencv::imgcodecs;

const IN_NETNS: &str = "CAMERA_TEST_IN_NETNS";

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

struct NodeProcess(Child);
impl Drop for NodeProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn_camera(domain: u16, params: &[String], stderr: &Path) -> NodeProcess {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_camera"));
    cmd.arg("--ros-args");
    for p in params {
        cmd.args(["-p", p]);
    }
    cmd.env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_LOCALHOST_ONLY", "1")
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(stderr).unwrap());
    NodeProcess(cmd.spawn().expect("camera binary"))
}

fn test_node(domain: u16, name: &str) -> RosNode {
    RosNode::try_init_with(
        InitOptions {
            name: name.into(),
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
    .unwrap()
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("camera-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Waits up to `timeout` for `n` messages.
fn collect<T: msgs::RosMessage>(
    sub: &ros2_client::Subscription<T>,
    n: usize,
    timeout: Duration,
) -> Vec<T> {
    let deadline = Instant::now() + timeout;
    let mut out = Vec::new();
    while out.len() < n && Instant::now() < deadline {
        while let Ok(Some((m, _))) = sub.take() {
            out.push(m);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    out
}

const CALIBRATION: &str = "image_width: 160
image_height: 120
camera_name: nav_camera
camera_matrix: {rows: 3, cols: 3, data: [80, 0, 79.5, 0, 80, 59.5, 0, 0, 1]}
distortion_model: plumb_bob
distortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}
rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
projection_matrix: {rows: 3, cols: 4, data: [80, 0, 79.5, 0, 0, 80, 59.5, 0, 0, 0, 1, 0]}
";

#[test]
fn image_directory_source_survives_the_directory_vanishing() {
    if reexec_in_netns("image_directory_source_survives_the_directory_vanishing") {
        return;
    }
    let domain = 17;
    let root = temp_dir("dir");
    let images = root.join("frames");
    std::fs::create_dir_all(&images).unwrap();
    for i in 0..4 {
        // BGR on disk: blue 10*i, green 100, red 200.
        let m = Mat::new_rows_cols_with_default(
            120,
            160,
            CV_8UC3,
            Scalar::new(10.0 * i as f64, 100.0, 200.0, 0.0),
        )
        .unwrap();
        imgcodecs::imwrite_def(images.join(format!("{i:03}.png")), &m).unwrap();
    }
    let calibration = root.join("nav.yaml");
    std::fs::write(&calibration, CALIBRATION).unwrap();
    let log = root.join("camera.log");
    let mut camera = spawn_camera(
        domain,
        &[
            "camera_name:=nav_camera".into(),
            "source:=images".into(),
            format!("image_dir:={}", images.display()),
            "fps:=20.0".into(),
            format!("camera_info_url:=file://{}", calibration.display()),
            "reconnect_period_s:=0.2".into(),
        ],
        &log,
    );
    let mut me = test_node(domain, "camera_test");
    let sensor = node_runtime::qos::sensor(10);
    let image_sub = me
        .create_subscription::<Image>("nav_camera/image_raw", sensor.clone())
        .unwrap();
    let info_sub = me
        .create_subscription::<CameraInfo>("nav_camera/camera_info", sensor)
        .unwrap();

    let got = collect(&image_sub, 5, Duration::from_secs(15));
    assert!(got.len() >= 5, "only {} images in 15 s", got.len());
    let img = &got[0];
    assert_eq!(
        (img.width, img.height, img.encoding.as_str(), img.step),
        (160, 120, "rgb8", 480)
    );
    assert_eq!(
        &img.data[0..3],
        &[200, 100, img.data[2]],
        "rgb8 order: red first"
    );
    assert_eq!(img.header.frame_id, "nav_camera_optical_frame");
    let stamps: Vec<f64> = got.iter().map(|m| m.header.stamp.as_secs_f64()).collect();
    assert!(
        stamps.windows(2).all(|w| w[1] > w[0]),
        "stamps increase: {stamps:?}"
    );
    let infos = collect(&info_sub, 1, Duration::from_secs(5));
    let info = infos.first().expect("camera_info published");
    assert_eq!(
        (info.width, info.height, info.k[0], info.k[2], info.p[5]),
        (160, 120, 80.0, 79.5, 80.0)
    );

    // The directory disappears: the node keeps running and stops publishing.
    let moved = root.join("moved");
    std::fs::rename(&images, &moved).unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        camera.0.try_wait().unwrap().is_none(),
        "the camera node exited when its directory vanished"
    );
    let _ = collect(&image_sub, usize::MAX, Duration::from_millis(300)); // drain in-flight frames
    let during = collect(&image_sub, 1, Duration::from_millis(700));
    assert!(
        during.is_empty(),
        "images published from a vanished directory"
    );

    // It comes back: publishing resumes.
    std::fs::rename(&moved, &images).unwrap();
    let after = collect(&image_sub, 3, Duration::from_secs(5));
    assert!(
        after.len() >= 3,
        "publishing did not resume ({} images)",
        after.len()
    );
    assert!(camera.0.try_wait().unwrap().is_none());
    drop(camera);
    let text = std::fs::read_to_string(&log).unwrap();
    let retries = text.lines().filter(|l| l.contains("retrying")).count();
    assert!(
        retries <= 2,
        "the outage must be logged once (lost + unavailable at most), got {retries}:\n{text}"
    );
    assert!(text.contains("is back"), "{text}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn rgbd_pairs_publish_color_depth_and_info() {
    if reexec_in_netns("rgbd_pairs_publish_color_depth_and_info") {
        return;
    }
    let domain = 18;
    let root = temp_dir("rgbd");
    let (color_dir, depth_dir) = (root.join("color"), root.join("depth"));
    std::fs::create_dir_all(&color_dir).unwrap();
    std::fs::create_dir_all(&depth_dir).unwrap();
    for i in 0..2 {
        let c = Mat::new_rows_cols_with_default(120, 160, CV_8UC3, Scalar::all(50.0)).unwrap();
        imgcodecs::imwrite_def(color_dir.join(format!("{i:04}.png")), &c).unwrap();
        let d = Mat::new_rows_cols_with_default(120, 160, CV_16UC1, Scalar::all(1500.0 + i as f64))
            .unwrap();
        imgcodecs::imwrite_def(depth_dir.join(format!("{i:04}.png")), &d).unwrap();
    }
    let log = root.join("camera.log");
    let _camera = spawn_camera(
        domain,
        &[
            "camera_name:=reach_camera".into(),
            "source:=rgbd_files".into(),
            format!("color_dir:={}", color_dir.display()),
            format!("depth_dir:={}", depth_dir.display()),
            "fps:=15.0".into(),
        ],
        &log,
    );
    let mut me = test_node(domain, "camera_rgbd_test");
    let sensor = node_runtime::qos::sensor(10);
    let color = me
        .create_subscription::<Image>("reach_camera/color/image_raw", sensor.clone())
        .unwrap();
    let depth = me
        .create_subscription::<Image>("reach_camera/depth/image_raw", sensor.clone())
        .unwrap();
    let info = me
        .create_subscription::<CameraInfo>("reach_camera/camera_info", sensor)
        .unwrap();
    let d = collect(&depth, 2, Duration::from_secs(15));
    assert!(
        !d.is_empty(),
        "no depth image:\n{}",
        std::fs::read_to_string(&log).unwrap_or_default()
    );
    let m = &d[0];
    assert_eq!(
        (m.encoding.as_str(), m.step, m.width, m.height),
        ("16UC1", 320, 160, 120)
    );
    let mm = u16::from_le_bytes([m.data[0], m.data[1]]);
    assert!(mm == 1500 || mm == 1501, "depth {mm} mm");
    assert_eq!(m.header.frame_id, "reach_camera_color_optical_frame");
    let c = collect(&color, 1, Duration::from_secs(5));
    assert_eq!(c.first().map(|c| c.encoding.as_str()), Some("rgb8"));
    let i = collect(&info, 1, Duration::from_secs(5));
    assert_eq!(
        i.first().map(|i| (i.width, i.height)),
        Some((160, 120)),
        "uncalibrated camera_info carries the size"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn missing_source_settings_stop_the_node_with_exit_code_2() {
    if reexec_in_netns("missing_source_settings_stop_the_node_with_exit_code_2") {
        return;
    }
    for (params, name) in [
        (vec!["source:=images"], "image_dir"),
        (vec!["source:=video"], "video_path"),
        (vec!["source:=v4l2", "pixel_format:=MJPEG"], "pixel_format"),
        (
            vec!["source:=images", "image_dir:=/tmp", "rectify:=true"],
            "rectify",
        ),
        (
            vec![
                "source:=images",
                "image_dir:=/tmp",
                "camera_info_url:=/nonexistent.yaml",
            ],
            "camera_info_url",
        ),
        (vec!["source:=webcam"], "source"),
    ] {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_camera"));
        cmd.arg("--ros-args");
        for p in &params {
            cmd.args(["-p", p]);
        }
        let out = cmd
            .env("ROS_DOMAIN_ID", "230")
            .env("ROS_LOCALHOST_ONLY", "1")
            .stdin(Stdio::null())
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{params:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(name) && err.lines().count() == 1,
            "{params:?}: {err}"
        );
    }
}

#[test]
fn a_vanishing_v4l2_path_does_not_stop_the_node() {
    if reexec_in_netns("a_vanishing_v4l2_path_does_not_stop_the_node") {
        return;
    }
    // No V4L2 device exists here: the node must wait for it (logging once), not crash.
    let root = temp_dir("v4l2");
    let log = root.join("camera.log");
    let mut camera = spawn_camera(
        225,
        &[
            "source:=v4l2".into(),
            format!("device:={}/video0", root.display()),
            "reconnect_period_s:=0.1".into(),
        ],
        &log,
    );
    std::thread::sleep(Duration::from_millis(1500));
    assert!(
        camera.0.try_wait().unwrap().is_none(),
        "camera exited without its device"
    );
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(
        text.lines().filter(|l| l.contains("retrying")).count(),
        1,
        "{text}"
    );
    drop(camera);
    std::fs::remove_dir_all(&root).unwrap();
}
