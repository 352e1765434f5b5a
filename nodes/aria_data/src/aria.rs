//! `aria`: one Aria recording → one dataset folder of goal-conditioned samples (I_t, C_{t:t+T}, g_t).
//!
//! Input folder layout (the decode helper `tests/data/decode_vrs.py` writes `frames/` and `calibration.json`;
//! MPS writes `mps/`, in its own `slam/` and `eye_gaze/` subfolders or flat):
//! `calibration.json`, `frames/frames.csv` (`timestamp_ns,file`) + images, `mps/[slam/]closed_loop_trajectory.csv`,
//! `mps/[slam/]semidense_points.csv.gz`, `mps/[eye_gaze/]general_eye_gaze.csv`, `clips.yaml`
//! (`clips: [{name, start_s, end_s}]`, seconds from the first frame).
//!
//! Per clip: the goal is the semi-dense point closest to the gaze ray at the clip's end (where the person
//! has arrived and looks at the target), or at each sample's horizon end; for each frame whose T future
//! poses lie inside the clip, the goal is projected into the augmented (robot-like) view through the
//! current pose, and the future virtual-camera poses are written relative to the previous one.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use opencv::prelude::*;

use crate::camera::{read_camera_calibration, read_t_device_cpf, CameraCalibration, Pinhole};
use crate::dataset::{
    draw_preview, read_image, write_image, xyz_qxyzw, Embodiment, Manifest, DATASET_FORMAT,
    TABLE_FILE,
};
pub use crate::dataset::{ClipMark, ConversionCounts, Sample};
use crate::error::DataError;
use crate::goal::{self, GoalRejection};
use crate::mps::{self, EyeGaze, TrajectoryPose};
use crate::undistort::{warp_homography, Undistorter};

/// Automatic clips: walking means at least this horizontal speed (m/s) ...
pub const AUTO_CLIP_MIN_SPEED_MPS: f64 = 0.4;
/// ... for at least this long (s) ...
pub const AUTO_CLIP_MIN_DURATION_S: f64 = 2.0;
/// ... cut into clips of at most this length (s), the paper's ~4 s human clips.
pub const AUTO_CLIP_MAX_DURATION_S: f64 = 4.0;

/// Which gaze defines the goal of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum GoalGaze {
    /// The gaze at the clip's end: one goal per clip (the target the person walked to).
    ClipEnd,
    /// The gaze at each sample's last future pose (t + T·step).
    HorizonEnd,
}

/// Conversion parameters (all written to the manifest).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AriaConfig {
    /// Number of future poses T.
    pub horizon: usize,
    /// Time between future poses of human data (s).
    pub future_step_s: f64,
    /// Use every n-th frame of a clip as a sample.
    pub frame_stride: usize,
    /// The robot walks this many times slower than a person: robot clips are subsampled with
    /// `future_step_s × robot_speed_ratio` (recorded here for the robot converter and the trainer).
    pub robot_speed_ratio: f64,
    pub robot_width: u32,
    pub robot_height: u32,
    pub robot_hfov_deg: f64,
    /// Elevation of the robot navigation camera's optical axis (deg; negative looks down).
    pub robot_elevation_deg: f64,
    /// Turn Aria's sideways RGB frames upright (90° clockwise), as Aria's viewers show them.
    pub rotate_cw90: bool,
    pub goal_gaze: GoalGaze,
    /// A gaze sample further than this from the wanted time is not used (s).
    pub max_gaze_gap_s: f64,
    /// Semi-dense points nearer the eye than this along the gaze are ignored (m).
    pub min_goal_depth_m: f64,
    /// A goal point must lie within this distance of the gaze ray (m).
    pub max_ray_distance_m: f64,
    pub max_inv_dist_std: f64,
    pub max_dist_std_m: f64,
    /// Write the augmented images (off: table only, for fast goal checks).
    pub write_images: bool,
    /// Previews draw the future eye path this far below the eye, so that it shows in front of the camera
    /// (the path itself is at eye height, on the horizon line) (m).
    pub preview_path_drop_m: f64,
}

impl Default for AriaConfig {
    fn default() -> Self {
        Self {
            horizon: 10,
            future_step_s: 0.1,
            frame_stride: 1,
            robot_speed_ratio: 7.0,
            robot_width: 640,
            robot_height: 480,
            robot_hfov_deg: 90.0,
            robot_elevation_deg: 0.0,
            rotate_cw90: true,
            goal_gaze: GoalGaze::ClipEnd,
            max_gaze_gap_s: 0.1,
            min_goal_depth_m: 0.3,
            max_ray_distance_m: 0.1,
            max_inv_dist_std: mps::DEFAULT_MAX_INV_DIST_STD,
            max_dist_std_m: mps::DEFAULT_MAX_DIST_STD_M,
            write_images: true,
            preview_path_drop_m: 0.3,
        }
    }
}

impl AriaConfig {
    /// Checks the parameters; the error names the bad one.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("future_step_s", self.future_step_s),
            ("robot_speed_ratio", self.robot_speed_ratio),
            ("robot_hfov_deg", self.robot_hfov_deg),
            ("max_gaze_gap_s", self.max_gaze_gap_s),
            ("max_ray_distance_m", self.max_ray_distance_m),
        ];
        for (name, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "parameter {name} must be positive and finite, got {value}"
                ));
            }
        }
        if self.horizon == 0
            || self.frame_stride == 0
            || self.robot_width == 0
            || self.robot_height == 0
        {
            return Err(
                "parameters horizon, frame_stride, robot_width, robot_height must be at least 1"
                    .into(),
            );
        }
        if self.robot_hfov_deg >= 180.0 {
            return Err(format!(
                "parameter robot_hfov_deg must be below 180, got {}",
                self.robot_hfov_deg
            ));
        }
        Ok(())
    }

    pub fn robot_camera(&self) -> Pinhole {
        Pinhole::from_horizontal_fov(
            self.robot_width,
            self.robot_height,
            self.robot_hfov_deg.to_radians(),
        )
    }
}

#[derive(Debug, Deserialize)]
struct ClipsFile {
    clips: Vec<ClipMark>,
}

/// Reads `clips.yaml`.
pub fn read_clips(path: &Path) -> Result<Vec<ClipMark>, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let clips: ClipsFile = serde_yaml::from_str(&text).map_err(|e| {
        DataError::parse(
            path,
            e.location().map(|l| l.line()).unwrap_or(0),
            None,
            e.to_string(),
        )
    })?;
    for (i, c) in clips.clips.iter().enumerate() {
        if !(c.start_s.is_finite() && c.end_s.is_finite() && c.end_s > c.start_s) {
            return Err(DataError::parse(
                path,
                0,
                Some("end_s"),
                format!("clip {i} ('{}'): end_s must follow start_s", c.name),
            ));
        }
    }
    Ok(clips.clips)
}

/// Automatic clip marks where the device walks: horizontal speed (over `window_s`) at least
/// `min_speed_mps` for at least `min_duration_s`; long walks are cut into clips of `max_duration_s`
/// (the paper's human clips last about 4 s). Times are seconds from `t0_us`.
pub fn split_on_walking(
    poses: &[TrajectoryPose],
    t0_us: i64,
    min_speed_mps: f64,
    min_duration_s: f64,
    max_duration_s: f64,
) -> Vec<ClipMark> {
    const WINDOW_US: i64 = 200_000;
    let (Some(first), Some(last)) = (poses.first(), poses.last()) else {
        return Vec::new();
    };
    let horizontal = |t_us: i64| {
        mps::interpolate_pose(poses, t_us).map(|p| {
            let v = p.translation.vector;
            Vector2::new(v.x, v.y)
        })
    };
    let mut runs: Vec<(i64, i64)> = Vec::new();
    let mut run_start: Option<i64> = None;
    let mut t = first.tracking_timestamp_us;
    while t + WINDOW_US <= last.tracking_timestamp_us {
        let speed = match (horizontal(t), horizontal(t + WINDOW_US)) {
            (Some(a), Some(b)) => (b - a).norm() / (WINDOW_US as f64 * 1e-6),
            _ => 0.0,
        };
        match (speed >= min_speed_mps, run_start) {
            (true, None) => run_start = Some(t),
            (false, Some(s)) => {
                runs.push((s, t));
                run_start = None;
            }
            _ => {}
        }
        t += WINDOW_US;
    }
    if let Some(s) = run_start {
        runs.push((s, t));
    }
    let mut clips = Vec::new();
    let max_us = (max_duration_s * 1e6) as i64;
    let min_us = (min_duration_s * 1e6) as i64;
    for (start, end) in runs {
        let mut s = start;
        while end - s >= min_us {
            let e = (s + max_us).min(end);
            clips.push(ClipMark {
                name: format!("auto_{:03}", clips.len()),
                start_s: (s - t0_us) as f64 * 1e-6,
                end_s: (e - t0_us) as f64 * 1e-6,
            });
            s = e;
        }
    }
    clips
}

/// One RGB frame: device capture time and image file.
#[derive(Debug, Clone)]
pub struct Frame {
    pub timestamp_ns: i64,
    pub file: PathBuf,
}

/// Reads `frames.csv` (`timestamp_ns,file`, file relative to the csv's folder), sorted by time.
pub fn read_frames(path: &Path) -> Result<Vec<Frame>, DataError> {
    let folder = path.parent().unwrap_or(Path::new("."));
    let mut reader =
        csv::Reader::from_path(path).map_err(|e| DataError::parse(path, 0, None, e.to_string()))?;
    let header = reader
        .headers()
        .map_err(|e| DataError::parse(path, 1, None, e.to_string()))?
        .clone();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| DataError::parse(path, 1, Some(name), "missing column"))
    };
    let (t_col, f_col) = (column("timestamp_ns")?, column("file")?);
    let mut frames = Vec::new();
    for record in reader.records() {
        let record = record.map_err(|e| DataError::parse(path, 0, None, e.to_string()))?;
        let line = record.position().map(|p| p.line() as usize).unwrap_or(0);
        let t = record.get(t_col).unwrap_or("");
        let timestamp_ns = t.parse().map_err(|e| {
            DataError::parse(path, line, Some("timestamp_ns"), format!("'{t}': {e}"))
        })?;
        frames.push(Frame {
            timestamp_ns,
            file: folder.join(record.get(f_col).unwrap_or("")),
        });
    }
    frames.sort_by_key(|f| f.timestamp_ns);
    Ok(frames)
}

/// Where a recording's files are.
#[derive(Debug, Clone)]
pub struct RecordingPaths {
    pub calibration: PathBuf,
    pub frames_csv: PathBuf,
    pub trajectory: PathBuf,
    pub semidense_points: PathBuf,
    pub eye_gaze: PathBuf,
    /// Clip marks; `None`: split automatically on walking motion.
    pub clips: Option<PathBuf>,
}

impl RecordingPaths {
    /// The standard layout under `root` (MPS files in `mps/slam`, `mps/eye_gaze` or flat in `mps/`).
    pub fn in_folder(root: &Path) -> Self {
        let first = |candidates: &[&str]| {
            candidates
                .iter()
                .map(|c| root.join(c))
                .find(|p| p.exists())
                .unwrap_or_else(|| root.join(candidates[0]))
        };
        Self {
            calibration: first(&["calibration.json", "mps/slam/online_calibration.jsonl"]),
            frames_csv: root.join("frames/frames.csv"),
            trajectory: first(&[
                "mps/slam/closed_loop_trajectory.csv",
                "mps/closed_loop_trajectory.csv",
            ]),
            semidense_points: first(&[
                "mps/slam/semidense_points.csv.gz",
                "mps/semidense_points.csv.gz",
                "mps/slam/semidense_points.csv",
                "mps/semidense_points.csv",
            ]),
            eye_gaze: first(&[
                "mps/eye_gaze/general_eye_gaze.csv",
                "mps/general_eye_gaze.csv",
            ]),
            clips: Some(root.join("clips.yaml")).filter(|p| p.exists()),
        }
    }
}

/// What a conversion did, with the time spent per stage (s).
#[derive(Debug, Clone, Default)]
pub struct ConversionReport {
    pub counts: ConversionCounts,
    pub seconds: f64,
    /// Reading the MPS files, calibration and frame list.
    pub load_s: f64,
    pub image_read_s: f64,
    /// Undistortion remap and homography warp.
    pub image_warp_s: f64,
    pub image_write_s: f64,
}

fn us(timestamp_ns: i64) -> i64 {
    timestamp_ns.div_euclid(1000)
}

/// Everything a conversion needs in memory.
struct Recording {
    calibration: CameraCalibration,
    t_device_cpf: Isometry3<f64>,
    frames: Vec<Frame>,
    poses: Vec<TrajectoryPose>,
    gazes: Vec<EyeGaze>,
    points: Vec<Vector3<f64>>,
}

/// Converts one recording into `out` (created; existing sample files are overwritten).
pub fn convert(
    paths: &RecordingPaths,
    config: &AriaConfig,
    out: &Path,
) -> anyhow::Result<ConversionReport> {
    use anyhow::Context;
    config.validate().map_err(anyhow::Error::msg)?;
    let started = Instant::now();
    let mut counts = ConversionCounts::default();
    let mut report = ConversionReport::default();
    let frames = read_frames(&paths.frames_csv)?;
    anyhow::ensure!(
        !frames.is_empty(),
        "{}: no frames",
        paths.frames_csv.display()
    );
    let factory = read_camera_calibration(&paths.calibration, "camera-rgb")?;
    let first_image = read_image(&frames[0].file)?;
    let size = first_image.size()?;
    let calibration = factory.rescaled_to(size.width as u32, size.height as u32)?;
    let (points, filtered) = mps::read_semidense_points(
        &paths.semidense_points,
        config.max_inv_dist_std,
        config.max_dist_std_m,
    )?;
    counts.semidense_points = points.len();
    counts.semidense_points_filtered = filtered;
    let recording = Recording {
        t_device_cpf: read_t_device_cpf(&paths.calibration)?,
        calibration,
        poses: mps::read_closed_loop_trajectory(&paths.trajectory)?,
        gazes: mps::read_eye_gaze(&paths.eye_gaze)?,
        points: points.into_iter().map(|p| p.position_world).collect(),
        frames,
    };
    counts.frames = recording.frames.len();
    report.load_s = started.elapsed().as_secs_f64();
    let clips = match &paths.clips {
        Some(file) => read_clips(file)?,
        None => split_on_walking(
            &recording.poses,
            us(recording.frames[0].timestamp_ns),
            AUTO_CLIP_MIN_SPEED_MPS,
            AUTO_CLIP_MIN_DURATION_S,
            AUTO_CLIP_MAX_DURATION_S,
        ),
    };
    counts.clips = clips.len();

    std::fs::create_dir_all(out.join("images")).with_context(|| out.display().to_string())?;
    std::fs::create_dir_all(out.join("previews")).with_context(|| out.display().to_string())?;
    let robot = config.robot_camera();
    let undistorted_view = robot; // K_u: the robot camera's field of view, as the paper's I_u
    let undistorter = if config.write_images {
        let r_camera_upright = goal::r_upright_camera(config.rotate_cw90).inverse();
        Some(Undistorter::new(
            &recording.calibration.model,
            (recording.calibration.width, recording.calibration.height),
            &undistorted_view,
            &r_camera_upright,
        )?)
    } else {
        None
    };

    let table_path = out.join(TABLE_FILE);
    let mut table = std::io::BufWriter::new(
        std::fs::File::create(&table_path).with_context(|| table_path.display().to_string())?,
    );
    let t0_ns = recording.frames[0].timestamp_ns;
    let robot_elevation_rad = config.robot_elevation_deg.to_radians();
    let step_us = (config.future_step_s * 1e6).round() as i64;
    for clip in &clips {
        let start_us = us(t0_ns) + (clip.start_s * 1e6).round() as i64;
        let end_us = us(t0_ns) + (clip.end_s * 1e6).round() as i64;
        let clip_goal = match config.goal_gaze {
            GoalGaze::ClipEnd => match goal_at(&recording, config, end_us) {
                Ok(g) => Some(g),
                Err(reason) => {
                    log::warn!(
                        "clip '{}': no goal at its end ({reason}); clip dropped",
                        clip.name
                    );
                    counts.drop(&format!("clip_{reason}"));
                    continue;
                }
            },
            GoalGaze::HorizonEnd => None,
        };
        let mut clip_samples: Vec<Sample> = Vec::new();
        let mut preview: Option<opencv::core::Mat> = None;
        let in_clip: Vec<usize> = (0..recording.frames.len())
            .filter(|&i| {
                let t = us(recording.frames[i].timestamp_ns);
                t >= start_us && t + config.horizon as i64 * step_us <= end_us
            })
            .collect();
        for &index in in_clip.iter().step_by(config.frame_stride) {
            let frame = &recording.frames[index];
            let t_us = us(frame.timestamp_ns);
            let goal_world = match clip_goal {
                Some(g) => g,
                None => match goal_at(&recording, config, t_us + config.horizon as i64 * step_us) {
                    Ok(g) => g,
                    Err(reason) => {
                        counts.drop(reason);
                        continue;
                    }
                },
            };
            let virtual_at = |time_us: i64| {
                mps::interpolate_pose(&recording.poses, time_us).map(|t_world_device| {
                    let upright = goal::t_world_upright(
                        &t_world_device,
                        &recording.calibration.t_device_camera,
                        config.rotate_cw90,
                    );
                    (
                        goal::elevation_rad(&upright.rotation),
                        goal::t_world_virtual(&upright, robot_elevation_rad),
                    )
                })
            };
            let Some((elevation, current)) = virtual_at(t_us) else {
                counts.drop("no_pose");
                continue;
            };
            let future: Option<Vec<Isometry3<f64>>> = (1..=config.horizon)
                .map(|k| virtual_at(t_us + k as i64 * step_us).map(|(_, p)| p))
                .collect();
            let Some(future) = future else {
                counts.drop("no_pose");
                continue;
            };
            let goal_px = match goal::project_goal(&current, &robot, &goal_world) {
                Ok(px) => px,
                Err(GoalRejection::BehindCamera) => {
                    counts.drop("behind_camera");
                    continue;
                }
                Err(GoalRejection::OutsideImage) => {
                    counts.drop("outside_image");
                    continue;
                }
            };
            let relative = goal::relative_to_previous(&current, &future);
            let image_rel = format!("images/{}/{index:06}.png", clip.name);
            let image = match &undistorter {
                Some(undistorter) => {
                    let stage = Instant::now();
                    let fisheye = read_image(&frame.file)?;
                    report.image_read_s += stage.elapsed().as_secs_f64();
                    let stage = Instant::now();
                    let upright_view = undistorter.apply(&fisheye)?;
                    let h = goal::pitch_homography(
                        &undistorted_view,
                        &robot,
                        elevation,
                        robot_elevation_rad,
                    );
                    let augmented = warp_homography(&upright_view, &h, robot.width, robot.height)?;
                    report.image_warp_s += stage.elapsed().as_secs_f64();
                    let stage = Instant::now();
                    write_image(&out.join(&image_rel), &augmented)?;
                    report.image_write_s += stage.elapsed().as_secs_f64();
                    if preview.is_none() {
                        preview = Some(draw_preview(
                            &augmented,
                            |p| robot.project(p),
                            &goal_px,
                            &current,
                            &future,
                            config.preview_path_drop_m,
                        )?);
                    }
                    Some(image_rel)
                }
                None => None,
            };
            clip_samples.push(Sample {
                clip: clip.name.clone(),
                frame: index,
                timestamp_ns: frame.timestamp_ns,
                image,
                goal_px: [goal_px.x, goal_px.y],
                goal_world: Some([goal_world.x, goal_world.y, goal_world.z]),
                future: relative.iter().map(xyz_qxyzw).collect(),
                camera_elevation_rad: elevation,
            });
        }
        for sample in &clip_samples {
            serde_json::to_writer(&mut table, sample)?;
            table.write_all(b"\n")?;
        }
        counts.samples += clip_samples.len();
        if let Some(preview) = preview {
            write_image(&out.join(format!("previews/{}.png", clip.name)), &preview)?;
        }
    }
    table.flush()?;
    write_manifest(out, paths, config, &recording.calibration, &clips, &counts)?;
    report.seconds = started.elapsed().as_secs_f64();
    report.counts = counts;
    Ok(report)
}

/// The goal point in the world for the gaze at `time_us`, or the reason there is none.
fn goal_at(
    recording: &Recording,
    config: &AriaConfig,
    time_us: i64,
) -> Result<Vector3<f64>, &'static str> {
    let max_gap_us = (config.max_gaze_gap_s * 1e6).round() as i64;
    let gaze = mps::nearest_gaze(&recording.gazes, time_us, max_gap_us).ok_or("no_gaze")?;
    let t_world_device =
        mps::interpolate_pose(&recording.poses, gaze.tracking_timestamp_us).ok_or("no_pose")?;
    let t_world_cpf = t_world_device * recording.t_device_cpf;
    let direction = t_world_cpf.rotation * gaze.direction_cpf();
    goal::closest_point_on_ray(
        &t_world_cpf.translation.vector,
        &direction,
        recording.points.iter(),
        config.min_goal_depth_m,
        config.max_ray_distance_m,
    )
    .map(|hit| hit.point_world)
    .ok_or("no_point_near_gaze")
}

fn write_manifest(
    out: &Path,
    paths: &RecordingPaths,
    config: &AriaConfig,
    calibration: &CameraCalibration,
    clips: &[ClipMark],
    counts: &ConversionCounts,
) -> anyhow::Result<()> {
    let source = BTreeMap::from([
        ("calibration", paths.calibration.display().to_string()),
        ("frames", paths.frames_csv.display().to_string()),
        ("trajectory", paths.trajectory.display().to_string()),
        (
            "semidense_points",
            paths.semidense_points.display().to_string(),
        ),
        ("eye_gaze", paths.eye_gaze.display().to_string()),
        (
            "clips",
            paths
                .clips
                .as_ref()
                .map_or("automatic (walking motion)".into(), |c| {
                    c.display().to_string()
                }),
        ),
    ]);
    /// The Aria camera that recorded the frames, and K_u of the undistorted view.
    #[derive(Serialize)]
    struct AriaSourceCamera {
        model: &'static str,
        params: Vec<f64>,
        width: u32,
        height: u32,
        t_device_camera_xyz_qxyzw: [f64; 7],
        /// K_u of the undistorted view I_u (here the robot camera's field of view).
        undistorted_camera: crate::dataset::PinholeManifest,
    }
    Manifest {
        format: DATASET_FORMAT,
        embodiment: Embodiment::Human,
        horizon: config.horizon,
        future_step_s: config.future_step_s,
        robot_speed_ratio: config.robot_speed_ratio,
        pose_format: crate::dataset::POSE_FORMAT,
        pose_frame: crate::dataset::POSE_FRAME,
        robot_camera: config.robot_camera().into(),
        source_camera: AriaSourceCamera {
            model: crate::camera::FISHEYE624_MODEL_NAME,
            params: calibration.model.params(),
            width: calibration.width,
            height: calibration.height,
            t_device_camera_xyz_qxyzw: xyz_qxyzw(&calibration.t_device_camera),
            undistorted_camera: config.robot_camera().into(),
        },
        source,
        config,
        clips,
        counts,
        table: TABLE_FILE,
    }
    .write(out)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    #[test]
    fn walking_is_split_into_clips_and_standing_is_not() {
        // 1 s standing, 6 s walking at 1 m/s, 2 s standing; 100 Hz
        let poses: Vec<TrajectoryPose> = (0..=900)
            .map(|i| {
                let t_s = i as f64 * 0.01;
                let x = (t_s - 1.0).clamp(0.0, 6.0);
                TrajectoryPose {
                    tracking_timestamp_us: i * 10_000,
                    t_world_device: Isometry3::from_parts(
                        Translation3::new(x, 0.0, 1.6),
                        UnitQuaternion::identity(),
                    ),
                }
            })
            .collect();
        let clips = split_on_walking(&poses, 0, 0.4, 2.0, 4.0);
        assert_eq!(clips.len(), 2, "{clips:?}");
        assert!(
            (clips[0].start_s - 1.0).abs() < 0.21
                && (clips[0].end_s - clips[0].start_s - 4.0).abs() < 1e-9
        );
        assert!((clips[1].end_s - 7.0).abs() < 0.21);
    }
}
