//! `camera`: publishes a V4L2 device, a video file, an image directory or RGB-D file pairs as
//! sensor_msgs/Image + CameraInfo. Topics, parameters and behaviour: README.md.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use camera::{
    check_receive_buffer, color_msg, depth_msg, uncalibrated_info, Calibration, CameraError,
    DeviceSettings, ImageDirSource, Read, Rectifier, RgbdFilesSource, Source, V4l2Source,
    VideoFileSource,
};
use msgs::builtin_interfaces::msg::Time;
use msgs::sensor_msgs::msg::{CameraInfo, Image};
use msgs::std_msgs::msg::Header;
use node_runtime::params::Declarations;
use node_runtime::{qos, RosNode};
use opencv::prelude::MatTraitConst;

const NODE_NAME: &str = "camera";

fn declare(d: &mut Declarations) {
    d.string("camera_name", "camera")
        .description("topic prefix: <camera_name>/image_raw, <camera_name>/camera_info");
    d.string("source", "v4l2")
        .choices(&["v4l2", "video", "images", "rgbd_files"]);
    d.string("device", "0")
        .description("V4L2 index or path (/dev/video0, /dev/v4l/by-id/...)");
    d.string("pixel_format", "")
        .description("V4L2 FOURCC (MJPG, YUYV); empty: driver default");
    d.int("width", 640)
        .range(0.0, 10000.0)
        .description("V4L2 capture width (0: driver default)");
    d.int("height", 480)
        .range(0.0, 10000.0)
        .description("V4L2 capture height (0: driver default)");
    d.double("fps", 30.0)
        .range(0.1, 1000.0)
        .description("V4L2 rate request; publishing rate of file sources");
    d.string("video_path", "")
        .description("source video: the file");
    d.string("image_dir", "")
        .description("source images: the directory (name order)");
    d.string("color_dir", "")
        .description("source rgbd_files: colour images");
    d.string("depth_dir", "").description(
        "source rgbd_files: depth (16-bit PNG mm, EXR or NPY float32 m), same file stems",
    );
    d.bool("loop", true)
        .description("file sources start again at the end");
    d.string("camera_info_url", "")
        .description("ROS camera_calibration YAML (file:// or a path); empty: uncalibrated");
    d.bool("rectify", false)
        .description("undistort and rectify with the calibration before publishing");
    d.string("frame_id", "").description(
        "empty: <camera_name>_optical_frame (RGB-D: <camera_name>_color_optical_frame)",
    );
    d.string("encoding", "rgb8").choices(&["rgb8", "bgr8"]);
    d.double("reconnect_period_s", 1.0)
        .range(0.05, 60.0)
        .description("retry period while the source is unavailable");
}

struct Config {
    camera_name: String,
    source: Box<dyn Source>,
    rgbd: bool,
    fps: f64,
    calibration: Option<Calibration>,
    rectifier: Option<Rectifier>,
    frame_id: String,
    rgb: bool,
    reconnect_period: Duration,
}

fn config(node: &RosNode) -> Result<Config, String> {
    let s = |n: &str| node.param::<String>(n).map_err(|e| e.to_string());
    let required = |n: &str, source: &str| -> Result<String, String> {
        let v = s(n)?;
        if v.is_empty() {
            Err(format!("parameter '{n}' is required with source {source}"))
        } else {
            Ok(v)
        }
    };
    let looped = node.param::<bool>("loop").map_err(|e| e.to_string())?;
    let fps = node.param::<f64>("fps").map_err(|e| e.to_string())?;
    let camera_name = s("camera_name")?;
    if camera_name.is_empty() || camera_name.starts_with('/') || camera_name.contains("//") {
        return Err(format!(
            "parameter 'camera_name' = {camera_name:?} must be a relative topic prefix"
        ));
    }
    let kind = s("source")?;
    let (source, rgbd): (Box<dyn Source>, bool) = match kind.as_str() {
        "v4l2" => {
            let fourcc = s("pixel_format")?;
            if !fourcc.is_empty() && fourcc.chars().count() != 4 {
                return Err(format!(
                    "parameter 'pixel_format' = {fourcc:?} is not a 4-character FOURCC"
                ));
            }
            let settings = DeviceSettings {
                device: s("device")?,
                pixel_format: fourcc,
                width: node.param::<i64>("width").map_err(|e| e.to_string())? as i32,
                height: node.param::<i64>("height").map_err(|e| e.to_string())? as i32,
                fps,
            };
            (Box::new(V4l2Source::new(settings)), false)
        }
        "video" => (
            Box::new(VideoFileSource::new(
                PathBuf::from(required("video_path", "video")?),
                looped,
            )),
            false,
        ),
        "images" => (
            Box::new(ImageDirSource::new(
                PathBuf::from(required("image_dir", "images")?),
                looped,
            )),
            false,
        ),
        _ => (
            Box::new(RgbdFilesSource::new(
                PathBuf::from(required("color_dir", "rgbd_files")?),
                PathBuf::from(required("depth_dir", "rgbd_files")?),
                looped,
            )),
            true,
        ),
    };
    let url = s("camera_info_url")?;
    let calibration = if url.is_empty() {
        None
    } else {
        Some(Calibration::load(&url).map_err(|e| format!("parameter 'camera_info_url': {e}"))?)
    };
    let rectify = node.param::<bool>("rectify").map_err(|e| e.to_string())?;
    let rectifier = match (&calibration, rectify) {
        (Some(c), true) => {
            Some(Rectifier::new(c).map_err(|e| format!("parameter 'camera_info_url': {e}"))?)
        }
        (None, true) => {
            return Err(
                "parameter 'rectify' = true needs a calibration in 'camera_info_url'".into(),
            )
        }
        _ => None,
    };
    let mut frame_id = s("frame_id")?;
    if frame_id.is_empty() {
        frame_id = if rgbd {
            format!("{camera_name}_color_optical_frame")
        } else {
            format!("{camera_name}_optical_frame")
        };
    }
    Ok(Config {
        camera_name,
        source,
        rgbd,
        fps,
        calibration,
        rectifier,
        frame_id,
        rgb: s("encoding")? == "rgb8",
        reconnect_period: Duration::from_secs_f64(
            node.param::<f64>("reconnect_period_s")
                .map_err(|e| e.to_string())?,
        ),
    })
}

fn main() {
    // OpenCV reads EXR depth only when asked to; set before any OpenCV call or thread starts.
    std::env::set_var("OPENCV_IO_ENABLE_OPENEXR", "1");
    let mut node = RosNode::init(NODE_NAME, declare);
    let cfg = match config(&node) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(node_runtime::node::EXIT_USAGE);
        }
    };
    check_receive_buffer();
    if let Err(e) = run(&mut node, cfg) {
        log::error!("{e:#}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
}

/// The stamp of a capture made at `at` (the node clock, back-dated by the time since).
fn stamp_at(node: &RosNode, at: Instant) -> Time {
    let now = node.now().as_nanos();
    Time::from_nanos(now - at.elapsed().as_nanos() as i64)
}

fn run(node: &mut RosNode, mut cfg: Config) -> anyhow::Result<()> {
    let name = cfg.camera_name.clone();
    let sensor = qos::sensor(qos::SENSOR_DEFAULT_DEPTH);
    let (color_topic, depth_topic) = if cfg.rgbd {
        (
            format!("{name}/color/image_raw"),
            Some(format!("{name}/depth/image_raw")),
        )
    } else {
        (format!("{name}/image_raw"), None)
    };
    let color_pub = node.create_publisher::<Image>(&color_topic, sensor.clone())?;
    let depth_pub = match &depth_topic {
        Some(t) => Some(node.create_publisher::<Image>(t, sensor.clone())?),
        None => None,
    };
    let info_pub = node.create_publisher::<CameraInfo>(&format!("{name}/camera_info"), sensor)?;
    log::info!(
        "publishing {} on {}{} at {}",
        cfg.source.describe(),
        node.resolve_name(&color_topic)?,
        depth_topic
            .as_deref()
            .map(|t| format!(" and {t}"))
            .unwrap_or_default(),
        if cfg.source.paced_by_node() {
            format!("{} Hz", cfg.fps)
        } else {
            "the device's rate".into()
        }
    );
    let mut size_warned = false;
    let node_ref = &*node;
    node_ref.run(async move {
        let mut rate = node_ref.rate(cfg.fps);
        let mut connected = false;
        let mut ever_connected = false;
        let mut lost_logged = false;
        let mut frames: u64 = 0;
        let mut publish_errors: u64 = 0;
        loop {
            if !connected {
                match cfg.source.open() {
                    Ok(()) => {
                        connected = true;
                        if ever_connected {
                            log::info!("{} is back", cfg.source.describe());
                        }
                        ever_connected = true;
                        lost_logged = false;
                    }
                    Err(e) => {
                        if !lost_logged {
                            log::warn!(
                                "{} unavailable ({e}); retrying every {:.2} s (logged once)",
                                cfg.source.describe(),
                                cfg.reconnect_period.as_secs_f64()
                            );
                            lost_logged = true;
                        }
                        smol::Timer::after(cfg.reconnect_period).await;
                        continue;
                    }
                }
            }
            if cfg.source.paced_by_node() && !rate.sleep().await {
                return Ok(());
            }
            let captured = match cfg.source.read() {
                Ok(Read::Frame(c)) => c,
                Ok(Read::End) => {
                    log::info!("end of {} after {frames} frames (loop is false)", cfg.source.describe());
                    return Ok(());
                }
                Err(CameraError::Unavailable(e)) => {
                    log::warn!("{} lost: {e}; retrying every {:.2} s", cfg.source.describe(), cfg.reconnect_period.as_secs_f64());
                    lost_logged = true;
                    connected = false;
                    continue;
                }
                Err(e) => {
                    // A bad frame (corrupt file, size mismatch): skip it, the source goes on.
                    log::warn!("frame skipped: {e}");
                    continue;
                }
            };
            let stamp = stamp_at(node_ref, captured.captured_at);
            let header = Header { stamp, frame_id: cfg.frame_id.clone() };
            let (mut color, mut depth) = (captured.color, captured.depth);
            if let Some(r) = &cfg.rectifier {
                match (r.apply(&color, false), depth.as_ref().map(|d| r.apply(d, true)).transpose()) {
                    (Ok(c), Ok(d)) => {
                        color = c;
                        depth = d;
                    }
                    (Err(e), _) | (_, Err(e)) => {
                        if !size_warned {
                            log::warn!("not rectified: {e}");
                            size_warned = true;
                        }
                    }
                }
            }
            let (w, h) = (color.cols() as u32, color.rows() as u32);
            let info = match &cfg.calibration {
                Some(c) if c.width == w && c.height == h => c.to_msg(header.clone(), cfg.rectifier.is_some()),
                Some(c) => {
                    if !size_warned {
                        log::warn!("images are {w}x{h} but the calibration is {}x{}: camera_info sent uncalibrated", c.width, c.height);
                        size_warned = true;
                    }
                    uncalibrated_info(header.clone(), w, h)
                }
                None => uncalibrated_info(header.clone(), w, h),
            };
            let mut ok = true;
            match color_msg(header.clone(), &color, cfg.rgb) {
                Ok(m) => ok &= color_pub.publish(m).is_ok(),
                Err(e) => log::warn!("frame skipped: {e}"),
            }
            if let (Some(p), Some(d)) = (&depth_pub, &depth) {
                match depth_msg(header.clone(), d) {
                    Ok(m) => ok &= p.publish(m).is_ok(),
                    Err(e) => log::warn!("depth skipped: {e}"),
                }
            }
            ok &= info_pub.publish(info).is_ok();
            if !ok {
                publish_errors += 1;
                if publish_errors.is_power_of_two() {
                    log::warn!("{publish_errors} publish errors so far");
                }
            }
            frames += 1;
        }
    })
}
