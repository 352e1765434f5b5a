//! `robot`: one rosbag2 (MCAP) bag of this system → one dataset folder in the same format as `aria`
//! (see [`crate::dataset`]), so that human and robot data are co-trained alike.
//!
//! Inputs in the bag (names configurable): `nav_camera/image_raw` (sensor_msgs/Image), `nav_camera/camera_info`,
//! `localization/head_pose` (geometry_msgs/PoseStamped: `head_link` in `world`, from mocap or the simulator),
//! and the goal: `point_tracker/track` (head_msgs/TrackedPoint, stamped with the image it refers to) or a
//! target's ground truth `sim/ground_truth/targets` (tf2_msgs/TFMessage, child frames `target/<name>`),
//! projected into every image through the camera pose. The camera pose is the head pose composed with the
//! fixed `head_link` → camera transform of the URDF. All times are the messages' header stamps (sim time in
//! simulation), not the bag's receive times.
//!
//! The bag is read twice: the first pass keeps everything but image pixels, the second writes the images of
//! the samples chosen, so memory stays small for long bags.

use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use msgs::geometry_msgs::msg::PoseStamped;
use msgs::head_msgs::msg::TrackedPoint;
use msgs::sensor_msgs::msg::{CameraInfo, Image};
use msgs::tf2_msgs::msg::TFMessage;

use crate::aria::{read_clips, split_on_walking};
use crate::camera::Pinhole;
use crate::dataset::{
    draw_preview, write_image, xyz_qxyzw, ClipMark, ConversionCounts, Embodiment, Manifest, Sample,
    DATASET_FORMAT, POSE_FORMAT, POSE_FRAME, TABLE_FILE,
};
use crate::goal;
use crate::mps::TrajectoryPose;

/// A quaternion whose norm differs from 1 by more than this is not a rotation: the message is dropped.
const MAX_QUATERNION_NORM_ERROR: f64 = 1e-3;
/// Child frames of the ground-truth targets message start with this.
const TARGET_FRAME_PREFIX: &str = "target/";
/// Frame of the navigation camera's images when `camera_info` names none.
const DEFAULT_CAMERA_FRAME: &str = "nav_camera_optical_frame";

/// Where the goal of a robot sample comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum GoalSource {
    /// The tracked point when the bag has tracks, else the target ground truth.
    Auto,
    /// `point_tracker/track`, matched to each image by stamp.
    Track,
    /// A target's ground-truth position projected into each image.
    Target,
}

/// Conversion parameters (all written to the manifest).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RobotConfig {
    /// Number of future poses T.
    pub horizon: usize,
    /// Time between future poses of human data (s); robot poses are `robot_speed_ratio` times further apart.
    pub human_future_step_s: f64,
    /// The robot walks this many times slower than a person (the paper's 7×).
    pub robot_speed_ratio: f64,
    /// Use every n-th image of a clip as a sample.
    pub frame_stride: usize,
    pub image_topic: String,
    pub camera_info_topic: String,
    pub pose_topic: String,
    pub track_topic: String,
    pub targets_topic: String,
    pub goal_source: GoalSource,
    /// Target name (`target/<name>` in the ground truth); none: the target nearest the camera at each clip's end.
    pub target: Option<String>,
    /// URDF with the fixed joints from `pose_frame` to the camera frame.
    pub urdf: PathBuf,
    /// Frame of the pose messages' child (the URDF link the head pose is of).
    pub pose_frame: String,
    /// Camera frame in the URDF; none: the `frame_id` of `camera_info`.
    pub camera_frame: Option<String>,
    /// Poses are interpolated only between samples at most this far apart (s).
    pub max_pose_gap_s: f64,
    /// A track is used for an image when their stamps differ by at most this (s).
    pub max_track_gap_s: f64,
    /// Automatic clips: the camera moves at least this fast horizontally (m/s) ...
    pub auto_clip_min_speed_mps: f64,
    /// ... for at least this long (s) ...
    pub auto_clip_min_duration_s: f64,
    /// ... cut into clips of at most this length (s; the paper's robot clips last about 30 s).
    pub auto_clip_max_duration_s: f64,
    /// Write the images (off: table only).
    pub write_images: bool,
    /// Previews draw the future path this far below the camera so that it shows (m).
    pub preview_path_drop_m: f64,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            horizon: 10,
            human_future_step_s: 0.1,
            robot_speed_ratio: 7.0,
            frame_stride: 1,
            image_topic: "/nav_camera/image_raw".into(),
            camera_info_topic: "/nav_camera/camera_info".into(),
            pose_topic: "/localization/head_pose".into(),
            track_topic: "/point_tracker/track".into(),
            targets_topic: "/sim/ground_truth/targets".into(),
            goal_source: GoalSource::Auto,
            target: None,
            urdf: PathBuf::from("urdf/g1_29dof.urdf"),
            pose_frame: "head_link".into(),
            camera_frame: None,
            max_pose_gap_s: 0.05,
            max_track_gap_s: 0.005,
            auto_clip_min_speed_mps: 0.1,
            auto_clip_min_duration_s: 2.0,
            auto_clip_max_duration_s: 30.0,
            write_images: true,
            preview_path_drop_m: 0.3,
        }
    }
}

impl RobotConfig {
    /// Time between the robot's future poses (s): the human step times the speed ratio.
    pub fn future_step_s(&self) -> f64 {
        self.human_future_step_s * self.robot_speed_ratio
    }

    /// Checks the parameters; the error names the bad one.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("human_future_step_s", self.human_future_step_s),
            ("robot_speed_ratio", self.robot_speed_ratio),
            ("max_pose_gap_s", self.max_pose_gap_s),
            ("max_track_gap_s", self.max_track_gap_s),
            ("auto_clip_min_speed_mps", self.auto_clip_min_speed_mps),
            ("auto_clip_min_duration_s", self.auto_clip_min_duration_s),
            ("auto_clip_max_duration_s", self.auto_clip_max_duration_s),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "parameter {name} must be positive and finite, got {value}"
                ));
            }
        }
        if self.horizon == 0 {
            return Err("parameter horizon must be at least 1".into());
        }
        if self.frame_stride == 0 {
            return Err("parameter frame_stride must be at least 1".into());
        }
        if !self.urdf.is_file() {
            return Err(format!(
                "parameter urdf: {} is not a file",
                self.urdf.display()
            ));
        }
        Ok(())
    }
}

/// The image camera from `camera_info`: K and, for `plumb_bob`, the distortion (the images are used raw,
/// as the navigation node sees them, so goals are projected with the same distortion).
#[derive(Debug, Clone, Serialize)]
pub struct RobotCamera {
    pub width: u32,
    pub height: u32,
    pub frame_id: String,
    pub distortion_model: String,
    /// k1, k2, p1, p2, k3 (zeros when the camera has no distortion).
    pub d: [f64; 5],
    pub k: [f64; 9],
}

impl RobotCamera {
    pub fn from_camera_info(info: &CameraInfo) -> Result<Self, String> {
        let mut d = [0.0; 5];
        match info.distortion_model.as_str() {
            "" | "none" => {}
            "plumb_bob" | "rational_polynomial" => {
                // rational_polynomial with its last three coefficients zero is plumb_bob.
                if info.d.len() > 5 && info.d[5..].iter().any(|v| *v != 0.0) {
                    return Err(format!(
                        "camera_info distortion_model '{}' with non-zero k4..k6 is not supported",
                        info.distortion_model
                    ));
                }
                for (slot, value) in d.iter_mut().zip(&info.d) {
                    *slot = *value;
                }
            }
            other => {
                return Err(format!(
                    "camera_info distortion_model '{other}' is not supported"
                ))
            }
        }
        let k = info.k;
        if !(k.iter().all(|v| v.is_finite()) && k[0] > 0.0 && k[4] > 0.0) {
            return Err(format!(
                "camera_info k has no positive focal lengths: {k:?}"
            ));
        }
        if info.width == 0 || info.height == 0 {
            return Err("camera_info has a zero image size".into());
        }
        Ok(Self {
            width: info.width,
            height: info.height,
            frame_id: info.header.frame_id.clone(),
            distortion_model: info.distortion_model.clone(),
            d,
            k,
        })
    }

    pub fn pinhole(&self) -> Pinhole {
        Pinhole {
            fx: self.k[0],
            fy: self.k[4],
            cx: self.k[2],
            cy: self.k[5],
            width: self.width,
            height: self.height,
        }
    }

    /// Pixel of a camera-frame point (optical frame), with the plumb_bob distortion; `None` behind the camera.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        const MIN_DEPTH_M: f64 = 1e-9;
        if p.z <= MIN_DEPTH_M {
            return None;
        }
        let (x, y) = (p.x / p.z, p.y / p.z);
        let [k1, k2, p1, p2, k3] = self.d;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
        let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
        Some(Vector2::new(
            self.k[0] * xd + self.k[1] * yd + self.k[2],
            self.k[4] * yd + self.k[5],
        ))
    }
}

/// The fixed transform from `parent` to `child` through the URDF's fixed joints (child → parent walk).
pub fn fixed_transform(
    robot: &urdf_rs::Robot,
    parent: &str,
    child: &str,
) -> Result<Isometry3<f64>, String> {
    let mut t_child_in_parent = Isometry3::identity();
    let mut link = child.to_string();
    // A chain longer than the joint count would be a cycle.
    for _ in 0..=robot.joints.len() {
        if link == parent {
            return Ok(t_child_in_parent);
        }
        let joint = robot
            .joints
            .iter()
            .find(|j| j.child.link == link)
            .ok_or_else(|| {
                format!(
                    "URDF: no joint has child link '{link}' (looking for '{parent}' → '{child}')"
                )
            })?;
        if !matches!(joint.joint_type, urdf_rs::JointType::Fixed) {
            return Err(format!(
                "URDF: joint '{}' between '{parent}' and '{child}' is not fixed",
                joint.name
            ));
        }
        let (xyz, rpy) = (&joint.origin.xyz, &joint.origin.rpy);
        let origin = Isometry3::from_parts(
            Translation3::new(xyz[0], xyz[1], xyz[2]),
            UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
        );
        t_child_in_parent = origin * t_child_in_parent;
        link = joint.parent.link.clone();
    }
    Err(format!(
        "URDF: the joints from '{child}' never reach '{parent}'"
    ))
}

#[derive(Debug, Clone, Copy)]
struct StampedPose {
    stamp_ns: i64,
    pose: Isometry3<f64>,
}

/// One image of the bag (pixels are read in the second pass).
#[derive(Debug, Clone)]
struct ImageRef {
    stamp_ns: i64,
    file: usize,
    /// Index among the image topic's messages of its file, to find it again.
    ordinal: usize,
}

#[derive(Debug, Clone, Copy)]
struct Track {
    stamp_ns: i64,
    px: Vector2<f64>,
    visible: bool,
}

/// What the first pass keeps.
#[derive(Default)]
struct BagContents {
    images: Vec<ImageRef>,
    camera_info: Option<CameraInfo>,
    poses: Vec<StampedPose>,
    tracks: Vec<Track>,
    /// Target name → stamped positions.
    targets: BTreeMap<String, Vec<(i64, Vector3<f64>)>>,
}

/// What a conversion did, with the time spent per stage (s).
#[derive(Debug, Clone, Default)]
pub struct RobotReport {
    pub counts: ConversionCounts,
    pub seconds: f64,
    /// First pass (everything but pixels).
    pub index_s: f64,
    /// Second pass: decoding the chosen images and writing PNGs and previews.
    pub images_s: f64,
}

fn topic_matches(topic: &str, wanted: &str) -> bool {
    topic.trim_start_matches('/') == wanted.trim_start_matches('/')
}

fn pose_from_msg(p: &msgs::geometry_msgs::msg::Pose) -> Option<Isometry3<f64>> {
    let q = Quaternion::new(
        p.orientation.w,
        p.orientation.x,
        p.orientation.y,
        p.orientation.z,
    );
    let t = Vector3::new(p.position.x, p.position.y, p.position.z);
    if !(q.coords.iter().all(|v| v.is_finite()) && t.iter().all(|v| v.is_finite())) {
        return None;
    }
    if (q.norm() - 1.0).abs() > MAX_QUATERNION_NORM_ERROR {
        return None;
    }
    Some(Isometry3::from_parts(
        t.into(),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// Pose at `stamp_ns`, interpolated (lerp, slerp) between the neighbours if they are at most `max_gap_ns` apart.
fn interpolate(poses: &[StampedPose], stamp_ns: i64, max_gap_ns: i64) -> Option<Isometry3<f64>> {
    let after = poses.partition_point(|p| p.stamp_ns < stamp_ns);
    let b = poses.get(after)?;
    if b.stamp_ns == stamp_ns {
        return Some(b.pose);
    }
    let a = poses.get(after.checked_sub(1)?)?;
    if b.stamp_ns - a.stamp_ns > max_gap_ns {
        return None;
    }
    let alpha = (stamp_ns - a.stamp_ns) as f64 / (b.stamp_ns - a.stamp_ns) as f64;
    let translation = a
        .pose
        .translation
        .vector
        .lerp(&b.pose.translation.vector, alpha);
    Some(Isometry3::from_parts(
        translation.into(),
        a.pose.rotation.slerp(&b.pose.rotation, alpha),
    ))
}

/// First pass over every file of the bag.
fn index_bag(
    files: &[PathBuf],
    config: &RobotConfig,
    counts: &mut ConversionCounts,
) -> anyhow::Result<BagContents> {
    let mut contents = BagContents::default();
    for (file_index, path) in files.iter().enumerate() {
        let mut ordinal = 0usize;
        let report = bag::reader::scan_file(path, |channels, message| {
            let Some(channel) = channels.get(&message.channel_id) else {
                return Ok(bag::reader::Flow::Continue);
            };
            let topic = channel.topic.as_str();
            if topic_matches(topic, &config.image_topic) {
                let this = ordinal;
                ordinal += 1;
                match msgs::cdr::from_bytes::<Image>(message.data) {
                    Ok(image) => contents.images.push(ImageRef {
                        stamp_ns: image.header.stamp.as_nanos(),
                        file: file_index,
                        ordinal: this,
                    }),
                    Err(_) => counts.drop("message_bad_image"),
                }
            } else if topic_matches(topic, &config.camera_info_topic) {
                if contents.camera_info.is_none() {
                    match msgs::cdr::from_bytes::<CameraInfo>(message.data) {
                        Ok(info) => contents.camera_info = Some(info),
                        Err(_) => counts.drop("message_bad_camera_info"),
                    }
                }
            } else if topic_matches(topic, &config.pose_topic) {
                match msgs::cdr::from_bytes::<PoseStamped>(message.data)
                    .ok()
                    .and_then(|m| pose_from_msg(&m.pose).map(|p| (m.header.stamp.as_nanos(), p)))
                {
                    Some((stamp_ns, pose)) => contents.poses.push(StampedPose { stamp_ns, pose }),
                    None => counts.drop("message_bad_pose"),
                }
            } else if topic_matches(topic, &config.track_topic) {
                match msgs::cdr::from_bytes::<TrackedPoint>(message.data) {
                    Ok(t) if t.x.is_finite() && t.y.is_finite() => contents.tracks.push(Track {
                        stamp_ns: t.header.stamp.as_nanos(),
                        px: Vector2::new(t.x, t.y),
                        visible: t.visible,
                    }),
                    _ => counts.drop("message_bad_track"),
                }
            } else if topic_matches(topic, &config.targets_topic) {
                match msgs::cdr::from_bytes::<TFMessage>(message.data) {
                    Ok(tf) => {
                        for t in tf.transforms {
                            let v = &t.transform.translation;
                            let position = Vector3::new(v.x, v.y, v.z);
                            if !position.iter().all(|c| c.is_finite()) {
                                counts.drop("message_bad_target");
                                continue;
                            }
                            let name = t
                                .child_frame_id
                                .strip_prefix(TARGET_FRAME_PREFIX)
                                .unwrap_or(&t.child_frame_id)
                                .to_string();
                            contents
                                .targets
                                .entry(name)
                                .or_default()
                                .push((t.header.stamp.as_nanos(), position));
                        }
                    }
                    Err(_) => counts.drop("message_bad_target"),
                }
            }
            Ok(bag::reader::Flow::Continue)
        })?;
        if let Some(loss) = report.loss_summary() {
            log::warn!("{loss}");
        }
    }
    contents.images.sort_by_key(|i| i.stamp_ns);
    contents.poses.sort_by_key(|p| p.stamp_ns);
    contents.tracks.sort_by_key(|t| t.stamp_ns);
    for positions in contents.targets.values_mut() {
        positions.sort_by_key(|(t, _)| *t);
    }
    Ok(contents)
}

/// The stamped value nearest `stamp_ns` within `max_gap_ns`.
fn nearest<T>(
    items: &[T],
    stamp: impl Fn(&T) -> i64,
    stamp_ns: i64,
    max_gap_ns: i64,
) -> Option<&T> {
    let i = items.partition_point(|x| stamp(x) < stamp_ns);
    [i.checked_sub(1).and_then(|j| items.get(j)), items.get(i)]
        .into_iter()
        .flatten()
        .min_by_key(|x| (stamp(x) - stamp_ns).abs())
        .filter(|x| (stamp(x) - stamp_ns).abs() <= max_gap_ns)
}

/// Position of a target at `stamp_ns`: the latest ground truth at or before it (targets hardly move),
/// else the first one.
fn target_position(positions: &[(i64, Vector3<f64>)], stamp_ns: i64) -> Option<Vector3<f64>> {
    let i = positions.partition_point(|(t, _)| *t <= stamp_ns);
    positions
        .get(i.saturating_sub(1))
        .or(positions.first())
        .map(|(_, p)| *p)
}

/// One sample chosen in the first pass, with what its image and preview need.
struct Planned {
    sample: Sample,
    image: Option<(usize, usize)>,
    preview: Option<(Isometry3<f64>, Vec<Isometry3<f64>>)>,
}

/// Converts one bag (folder or `.mcap` file) into `out`.
pub fn convert(
    bag_path: &Path,
    clips_file: Option<&Path>,
    config: &RobotConfig,
    out: &Path,
) -> anyhow::Result<RobotReport> {
    config.validate().map_err(anyhow::Error::msg)?;
    let started = Instant::now();
    let mut counts = ConversionCounts::default();
    let metadata = if bag_path.is_dir() {
        bag::bagdir::read_metadata(bag_path)
    } else {
        None
    };
    let files = bag::bagdir::bag_files(bag_path, metadata.as_ref())?;
    let contents = index_bag(&files, config, &mut counts)?;
    counts.frames = contents.images.len();
    anyhow::ensure!(
        !contents.images.is_empty(),
        "{}: no images on {}",
        bag_path.display(),
        config.image_topic
    );
    anyhow::ensure!(
        !contents.poses.is_empty(),
        "{}: no poses on {}",
        bag_path.display(),
        config.pose_topic
    );
    let info = contents.camera_info.as_ref().with_context(|| {
        format!(
            "{}: no camera_info on {}",
            bag_path.display(),
            config.camera_info_topic
        )
    })?;
    let camera = RobotCamera::from_camera_info(info).map_err(anyhow::Error::msg)?;
    let pinhole = camera.pinhole();
    let camera_frame = config
        .camera_frame
        .clone()
        .or_else(|| Some(camera.frame_id.clone()).filter(|f| !f.is_empty()))
        .unwrap_or_else(|| DEFAULT_CAMERA_FRAME.to_string());
    let urdf = urdf_rs::read_file(&config.urdf)
        .map_err(|e| anyhow::anyhow!("{}: {e}", config.urdf.display()))?;
    let t_head_camera =
        fixed_transform(&urdf, &config.pose_frame, &camera_frame).map_err(anyhow::Error::msg)?;
    let goal_source = match config.goal_source {
        GoalSource::Auto if !contents.tracks.is_empty() => GoalSource::Track,
        GoalSource::Auto => GoalSource::Target,
        other => other,
    };
    match goal_source {
        GoalSource::Track => anyhow::ensure!(
            !contents.tracks.is_empty(),
            "{}: goal source track, but no messages on {}",
            bag_path.display(),
            config.track_topic
        ),
        _ => anyhow::ensure!(
            !contents.targets.is_empty(),
            "{}: goal source target, but no messages on {}",
            bag_path.display(),
            config.targets_topic
        ),
    }
    if let Some(name) = &config.target {
        anyhow::ensure!(
            contents.targets.contains_key(name),
            "parameter target: '{name}' is not in {} (there: {:?})",
            config.targets_topic,
            contents.targets.keys().collect::<Vec<_>>()
        );
    }
    let index_s = started.elapsed().as_secs_f64();

    let max_pose_gap_ns = (config.max_pose_gap_s * 1e9).round() as i64;
    let camera_at = |stamp_ns: i64| {
        interpolate(&contents.poses, stamp_ns, max_pose_gap_ns).map(|head| head * t_head_camera)
    };
    let t0_ns = contents.images[0].stamp_ns;
    let clips: Vec<ClipMark> = match clips_file {
        Some(file) => read_clips(file)?,
        None => {
            let camera_track: Vec<TrajectoryPose> = contents
                .poses
                .iter()
                .map(|p| TrajectoryPose {
                    tracking_timestamp_us: p.stamp_ns.div_euclid(1000),
                    t_world_device: p.pose * t_head_camera,
                })
                .collect();
            split_on_walking(
                &camera_track,
                t0_ns.div_euclid(1000),
                config.auto_clip_min_speed_mps,
                config.auto_clip_min_duration_s,
                config.auto_clip_max_duration_s,
            )
        }
    };
    counts.clips = clips.len();
    let step_ns = (config.future_step_s() * 1e9).round() as i64;
    let horizon_ns = config.horizon as i64 * step_ns;
    let max_track_gap_ns = (config.max_track_gap_s * 1e9).round() as i64;

    let mut planned: Vec<Planned> = Vec::new();
    for clip in &clips {
        let start_ns = t0_ns + (clip.start_s * 1e9).round() as i64;
        let end_ns = t0_ns + (clip.end_s * 1e9).round() as i64;
        let target_name = match (goal_source, &config.target) {
            (GoalSource::Target, Some(name)) => Some(name.clone()),
            (GoalSource::Target, None) => {
                // The target the robot arrived at: nearest the camera at the clip's end.
                let Some(end_pose) =
                    camera_at(end_ns.min(contents.poses.last().map_or(end_ns, |p| p.stamp_ns)))
                else {
                    counts.drop("clip_no_pose");
                    continue;
                };
                contents
                    .targets
                    .iter()
                    .filter_map(|(name, positions)| {
                        target_position(positions, end_ns)
                            .map(|p| ((p - end_pose.translation.vector).norm(), name))
                    })
                    .min_by(|a, b| a.0.total_cmp(&b.0))
                    .map(|(_, name)| name.clone())
            }
            _ => None,
        };
        let mut first_of_clip = true;
        let in_clip = contents
            .images
            .iter()
            .enumerate()
            .filter(|(_, im)| im.stamp_ns >= start_ns && im.stamp_ns + horizon_ns <= end_ns);
        for (index, image) in in_clip.step_by(config.frame_stride) {
            let Some(current) = camera_at(image.stamp_ns) else {
                counts.drop("no_pose");
                continue;
            };
            let future: Option<Vec<Isometry3<f64>>> = (1..=config.horizon as i64)
                .map(|k| camera_at(image.stamp_ns + k * step_ns))
                .collect();
            let Some(future) = future else {
                counts.drop("no_pose");
                continue;
            };
            let (goal_px, goal_world) = match goal_source {
                GoalSource::Track => {
                    let Some(track) = nearest(
                        &contents.tracks,
                        |t| t.stamp_ns,
                        image.stamp_ns,
                        max_track_gap_ns,
                    ) else {
                        counts.drop("no_track");
                        continue;
                    };
                    if !track.visible {
                        counts.drop("track_not_visible");
                        continue;
                    }
                    (track.px, None)
                }
                _ => {
                    let Some(world) = target_name
                        .as_ref()
                        .and_then(|n| contents.targets.get(n))
                        .and_then(|positions| target_position(positions, image.stamp_ns))
                    else {
                        counts.drop("no_target");
                        continue;
                    };
                    let p = current.inverse_transform_point(&world.into());
                    let Some(px) = camera.project(&p.coords) else {
                        counts.drop("behind_camera");
                        continue;
                    };
                    (px, Some([world.x, world.y, world.z]))
                }
            };
            if !pinhole.contains(&goal_px) {
                counts.drop("outside_image");
                continue;
            }
            let relative = goal::relative_to_previous(&current, &future);
            let image_rel = config
                .write_images
                .then(|| format!("images/{}/{index:06}.png", clip.name));
            planned.push(Planned {
                sample: Sample {
                    clip: clip.name.clone(),
                    frame: index,
                    timestamp_ns: image.stamp_ns,
                    image: image_rel,
                    goal_px: [goal_px.x, goal_px.y],
                    goal_world,
                    future: relative.iter().map(xyz_qxyzw).collect(),
                    camera_elevation_rad: goal::elevation_rad(&current.rotation),
                },
                image: config.write_images.then_some((image.file, image.ordinal)),
                preview: (config.write_images && first_of_clip).then(|| (current, future.clone())),
            });
            first_of_clip = false;
        }
    }
    counts.samples = planned.len();

    let images_started = Instant::now();
    std::fs::create_dir_all(out.join("images")).with_context(|| out.display().to_string())?;
    std::fs::create_dir_all(out.join("previews")).with_context(|| out.display().to_string())?;
    if config.write_images {
        write_images(&files, config, &camera, &planned, out)?;
    }
    let images_s = images_started.elapsed().as_secs_f64();

    let table_path = out.join(TABLE_FILE);
    let mut table = std::io::BufWriter::new(
        std::fs::File::create(&table_path).with_context(|| table_path.display().to_string())?,
    );
    for p in &planned {
        serde_json::to_writer(&mut table, &p.sample)?;
        table.write_all(b"\n")?;
    }
    table.flush()?;

    #[derive(Serialize)]
    struct RobotSourceCamera<'a> {
        camera_info: &'a RobotCamera,
        /// `camera_frame` in `pose_frame` (URDF), `[tx, ty, tz, qx, qy, qz, qw]`.
        t_pose_frame_camera_xyz_qxyzw: [f64; 7],
        camera_frame: &'a str,
        goal_source: GoalSource,
    }
    let source = BTreeMap::from([
        ("bag", bag_path.display().to_string()),
        ("urdf", config.urdf.display().to_string()),
        (
            "clips",
            clips_file.map_or("automatic (walking motion)".into(), |c| {
                c.display().to_string()
            }),
        ),
    ]);
    Manifest {
        format: DATASET_FORMAT,
        embodiment: Embodiment::Robot,
        horizon: config.horizon,
        future_step_s: config.future_step_s(),
        robot_speed_ratio: config.robot_speed_ratio,
        pose_format: POSE_FORMAT,
        pose_frame: POSE_FRAME,
        robot_camera: pinhole.into(),
        source_camera: RobotSourceCamera {
            camera_info: &camera,
            t_pose_frame_camera_xyz_qxyzw: xyz_qxyzw(&t_head_camera),
            camera_frame: &camera_frame,
            goal_source,
        },
        source,
        config,
        clips: &clips,
        counts: &counts,
        table: TABLE_FILE,
    }
    .write(out)?;
    Ok(RobotReport {
        counts,
        seconds: started.elapsed().as_secs_f64(),
        index_s,
        images_s,
    })
}

/// An Image message as a BGR (or grey) OpenCV matrix.
fn image_to_mat(image: &Image) -> anyhow::Result<opencv::core::Mat> {
    use opencv::core::{Mat, Scalar, CV_8UC1, CV_8UC3, CV_8UC4};
    use opencv::prelude::*;
    let (channels, mat_type, to_bgr) = match image.encoding.as_str() {
        "rgb8" => (3, CV_8UC3, Some(opencv::imgproc::COLOR_RGB2BGR)),
        "bgr8" => (3, CV_8UC3, None),
        "rgba8" => (4, CV_8UC4, Some(opencv::imgproc::COLOR_RGBA2BGR)),
        "bgra8" => (4, CV_8UC4, Some(opencv::imgproc::COLOR_BGRA2BGR)),
        "mono8" => (1, CV_8UC1, None),
        other => anyhow::bail!(
            "image encoding '{other}' is not supported (rgb8, bgr8, rgba8, bgra8, mono8)"
        ),
    };
    let (w, h, step) = (
        image.width as usize,
        image.height as usize,
        image.step as usize,
    );
    let row_bytes = w * channels;
    anyhow::ensure!(
        step >= row_bytes && image.data.len() >= step * h.saturating_sub(1) + row_bytes,
        "image {w}x{h} step {step}: {} data bytes are too few",
        image.data.len()
    );
    let mut mat = Mat::new_rows_cols_with_default(h as i32, w as i32, mat_type, Scalar::all(0.0))?;
    {
        let bytes = mat.data_bytes_mut()?;
        for row in 0..h {
            bytes[row * row_bytes..(row + 1) * row_bytes]
                .copy_from_slice(&image.data[row * step..row * step + row_bytes]);
        }
    }
    match to_bgr {
        Some(code) => {
            let mut bgr = Mat::default();
            opencv::imgproc::cvt_color_def(&mat, &mut bgr, code)?;
            Ok(bgr)
        }
        None => Ok(mat),
    }
}

/// Second pass: decode the chosen images and write them (and one preview per clip).
fn write_images(
    files: &[PathBuf],
    config: &RobotConfig,
    camera: &RobotCamera,
    planned: &[Planned],
    out: &Path,
) -> anyhow::Result<()> {
    let mut wanted: HashMap<(usize, usize), Vec<&Planned>> = HashMap::new();
    for p in planned {
        if let Some(key) = p.image {
            wanted.entry(key).or_default().push(p);
        }
    }
    for (file_index, path) in files.iter().enumerate() {
        let mut ordinal = 0usize;
        let mut failure: Option<anyhow::Error> = None;
        bag::reader::scan_file(path, |channels, message| {
            let Some(channel) = channels.get(&message.channel_id) else {
                return Ok(bag::reader::Flow::Continue);
            };
            if !topic_matches(&channel.topic, &config.image_topic) {
                return Ok(bag::reader::Flow::Continue);
            }
            let this = ordinal;
            ordinal += 1;
            let Some(samples) = wanted.get(&(file_index, this)) else {
                return Ok(bag::reader::Flow::Continue);
            };
            let result = (|| -> anyhow::Result<()> {
                let image: Image = msgs::cdr::from_bytes(message.data)?;
                let mat = image_to_mat(&image)?;
                for p in samples {
                    if let Some(rel) = &p.sample.image {
                        write_image(&out.join(rel), &mat)?;
                    }
                    if let Some((current, future)) = &p.preview {
                        let goal_px = Vector2::new(p.sample.goal_px[0], p.sample.goal_px[1]);
                        let preview = draw_preview(
                            &mat,
                            |q| camera.project(q),
                            &goal_px,
                            current,
                            future,
                            config.preview_path_drop_m,
                        )?;
                        write_image(
                            &out.join(format!("previews/{}.png", p.sample.clip)),
                            &preview,
                        )?;
                    }
                }
                Ok(())
            })();
            match result {
                Ok(()) => Ok(bag::reader::Flow::Continue),
                Err(e) => {
                    failure = Some(e.context(format!("{}: image {this}", path.display())));
                    Ok(bag::reader::Flow::Stop)
                }
            }
        })?;
        if let Some(e) = failure {
            return Err(e);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urdf_chain_composes_fixed_joints() {
        let urdf = r#"<robot name="r">
          <link name="head_link"/><link name="cam"/><link name="cam_optical"/>
          <joint name="a" type="fixed"><parent link="head_link"/><child link="cam"/>
            <origin xyz="0.06 0 0.444" rpy="0 0 0"/></joint>
          <joint name="b" type="fixed"><parent link="cam"/><child link="cam_optical"/>
            <origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/></joint>
        </robot>"#;
        let robot = urdf_rs::read_from_string(urdf).unwrap();
        let t = fixed_transform(&robot, "head_link", "cam_optical").unwrap();
        // optical z (forward) is the body x axis, optical x (right) is body −y, optical y (down) is body −z
        let r = t.rotation.to_rotation_matrix();
        assert!((r * Vector3::z() - Vector3::x()).norm() < 1e-12);
        assert!((r * Vector3::x() + Vector3::y()).norm() < 1e-12);
        assert!((t.translation.vector - Vector3::new(0.06, 0.0, 0.444)).norm() < 1e-12);
        assert!(fixed_transform(&robot, "head_link", "nowhere").is_err());
    }

    #[test]
    fn interpolation_refuses_gaps() {
        let poses = [
            StampedPose {
                stamp_ns: 0,
                pose: Isometry3::identity(),
            },
            StampedPose {
                stamp_ns: 10,
                pose: Isometry3::translation(1.0, 0.0, 0.0),
            },
            StampedPose {
                stamp_ns: 1000,
                pose: Isometry3::translation(2.0, 0.0, 0.0),
            },
        ];
        let p = interpolate(&poses, 5, 20).unwrap();
        assert!((p.translation.vector.x - 0.5).abs() < 1e-12);
        assert!(interpolate(&poses, 500, 20).is_none());
        assert!(interpolate(&poses, 1000, 20).is_some());
        assert!(interpolate(&poses, 1001, 20).is_none());
    }

    #[test]
    fn plumb_bob_projection_without_distortion_is_pinhole() {
        let mut info = CameraInfo {
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: [320.0, 0.0, 319.5, 0.0, 320.0, 239.5, 0.0, 0.0, 1.0],
            ..Default::default()
        };
        let cam = RobotCamera::from_camera_info(&info).unwrap();
        let p = Vector3::new(0.3, -0.2, 2.0);
        let a = cam.project(&p).unwrap();
        let b = cam.pinhole().project(&p).unwrap();
        assert!((a - b).norm() < 1e-12);
        info.distortion_model = "equidistant".into();
        assert!(RobotCamera::from_camera_info(&info).is_err());
    }
}
