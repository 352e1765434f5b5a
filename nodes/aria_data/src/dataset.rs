//! The dataset format both converters write (`aria` for human recordings, `robot` for bags of this system),
//! so that the trainer reads human and robot data alike, as the paper co-trains on both.
//!
//! A dataset folder holds `samples.jsonl` (one [`Sample`] a line), `images/<clip>/*.png`,
//! `previews/<clip>.png` and `manifest.json` ([`Manifest`]: the same top-level keys for both embodiments;
//! what only one source has lives under `config` and `source_camera`).

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Vector2};
use serde::{Deserialize, Serialize};

use crate::camera::Pinhole;
use crate::error::DataError;
use crate::goal;

/// Value of the manifest's `format` key.
pub const DATASET_FORMAT: &str = "head-nav-samples/1";
/// File name of the sample table inside a dataset folder.
pub const TABLE_FILE: &str = "samples.jsonl";
/// File name of the manifest inside a dataset folder.
pub const MANIFEST_FILE: &str = "manifest.json";
/// How `Sample::future` is laid out (written to the manifest for readers).
pub const POSE_FORMAT: &str =
    "[tx, ty, tz, qx, qy, qz, qw] of each future camera pose relative to the previous one (metres)";
/// The frame the future poses are expressed in (written to the manifest for readers).
pub const POSE_FRAME: &str = "camera optical frame (z forward, x right, y down) of the image";

/// Which body recorded the data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Embodiment {
    Human,
    Robot,
}

/// One clip mark: seconds from the first frame of the recording.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ClipMark {
    pub name: String,
    pub start_s: f64,
    pub end_s: f64,
}

/// One sample row of `samples.jsonl` (I_t, C_{t:t+T}, g_t).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Sample {
    pub clip: String,
    /// Index of the frame in the recording's frame order.
    pub frame: usize,
    pub timestamp_ns: i64,
    /// Image, relative to the dataset folder (absent when images are not written).
    pub image: Option<String>,
    /// Goal pixel in the image (pixel centres at integers, x right, y down).
    pub goal_px: [f64; 2],
    /// Goal point in the world frame, where known (a tracked goal pixel has none).
    pub goal_world: Option<[f64; 3]>,
    /// Future camera poses relative to the previous one: `[tx, ty, tz, qx, qy, qz, qw]` × T (m, ROS order).
    pub future: Vec<[f64; 7]>,
    /// Elevation of the camera's optical axis above the horizon at t (rad).
    pub camera_elevation_rad: f64,
}

/// Counts of a conversion, for the manifest and the log.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct ConversionCounts {
    pub frames: usize,
    pub clips: usize,
    pub samples: usize,
    /// Aria only: semi-dense points kept and filtered out by confidence.
    #[serde(default)]
    pub semidense_points: usize,
    #[serde(default)]
    pub semidense_points_filtered: usize,
    /// Dropped samples (or clips, `clip_*`) by reason.
    pub dropped: BTreeMap<String, usize>,
}

impl ConversionCounts {
    pub fn drop(&mut self, reason: &str) {
        *self.dropped.entry(reason.to_string()).or_default() += 1;
    }
}

/// Pinhole intrinsics with the image size, as the manifest writes them.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PinholeManifest {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl From<Pinhole> for PinholeManifest {
    fn from(p: Pinhole) -> Self {
        Self {
            fx: p.fx,
            fy: p.fy,
            cx: p.cx,
            cy: p.cy,
            width: p.width,
            height: p.height,
        }
    }
}

/// `manifest.json`: the same keys for human and robot datasets.
#[derive(Debug, Serialize)]
pub struct Manifest<'a, C: Serialize, S: Serialize> {
    pub format: &'static str,
    pub embodiment: Embodiment,
    /// Number of future poses T.
    pub horizon: usize,
    /// Time between future poses in this recording's own time (s).
    pub future_step_s: f64,
    /// The robot walks this many times slower than a person: robot future steps are
    /// `human future_step_s × robot_speed_ratio` (the paper's 7×).
    pub robot_speed_ratio: f64,
    pub pose_format: &'static str,
    pub pose_frame: &'static str,
    /// Intrinsics of the images in the table (K_r; `goal_px` is in these pixels).
    pub robot_camera: PinholeManifest,
    /// The camera that recorded the raw frames (Aria's Fisheye624, the robot's `camera_info`).
    pub source_camera: S,
    /// Where the inputs came from.
    pub source: BTreeMap<&'static str, String>,
    /// All conversion parameters of the converter.
    pub config: &'a C,
    pub clips: &'a [ClipMark],
    pub counts: &'a ConversionCounts,
    pub table: &'static str,
}

impl<C: Serialize, S: Serialize> Manifest<'_, C, S> {
    pub fn write(&self, out: &Path) -> anyhow::Result<()> {
        let path = out.join(MANIFEST_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(self)?)
            .map_err(|e| DataError::io(&path, e))?;
        Ok(())
    }
}

/// `[tx, ty, tz, qx, qy, qz, qw]` of a pose.
pub fn xyz_qxyzw(pose: &Isometry3<f64>) -> [f64; 7] {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

pub fn read_image(path: &Path) -> Result<opencv::core::Mat, DataError> {
    use opencv::prelude::*;
    let image = opencv::imgcodecs::imread(path, opencv::imgcodecs::IMREAD_COLOR)?;
    if image.empty() {
        return Err(DataError::Image(format!(
            "{}: cannot read image",
            path.display()
        )));
    }
    Ok(image)
}

pub fn write_image(path: &Path, image: &opencv::core::Mat) -> Result<(), DataError> {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(|e| DataError::io(parent, e))?;
    }
    let written = opencv::imgcodecs::imwrite(path, image, &opencv::core::Vector::new())?;
    if written {
        Ok(())
    } else {
        Err(DataError::Image(format!(
            "{}: cannot write image",
            path.display()
        )))
    }
}

/// The image with the goal (red circle) and the future camera path, lowered by `path_drop_m` so that it
/// shows in front of the camera (polyline). `project` maps camera-frame points to pixels.
pub fn draw_preview(
    image: &opencv::core::Mat,
    project: impl Fn(&nalgebra::Vector3<f64>) -> Option<Vector2<f64>>,
    goal_px: &Vector2<f64>,
    current: &Isometry3<f64>,
    future: &[Isometry3<f64>],
    path_drop_m: f64,
) -> Result<opencv::core::Mat, DataError> {
    use opencv::core::{Point, Scalar};
    use opencv::imgproc;
    const PATH_BGR: (f64, f64, f64) = (255.0, 200.0, 0.0);
    const GOAL_BGR: (f64, f64, f64) = (0.0, 0.0, 255.0);
    const GOAL_RING_RADIUS_PX: i32 = 10;
    let path_colour = Scalar::new(PATH_BGR.0, PATH_BGR.1, PATH_BGR.2, 0.0);
    let goal_colour = Scalar::new(GOAL_BGR.0, GOAL_BGR.1, GOAL_BGR.2, 0.0);
    let mut canvas = image.clone();
    let floor_drop = goal::world_up() * path_drop_m;
    let mut previous: Option<Point> = None;
    for pose in future {
        let foot = pose.translation.vector - floor_drop;
        let p = current.inverse_transform_point(&foot.into());
        if let Some(px) = project(&p.coords) {
            let point = Point::new(px.x.round() as i32, px.y.round() as i32);
            if let Some(prev) = previous {
                imgproc::line(
                    &mut canvas,
                    prev,
                    point,
                    path_colour,
                    2,
                    imgproc::LINE_AA,
                    0,
                )?;
            }
            imgproc::circle(&mut canvas, point, 3, path_colour, -1, imgproc::LINE_AA, 0)?;
            previous = Some(point);
        }
    }
    let goal = Point::new(goal_px.x.round() as i32, goal_px.y.round() as i32);
    imgproc::circle(
        &mut canvas,
        goal,
        GOAL_RING_RADIUS_PX,
        goal_colour,
        2,
        imgproc::LINE_AA,
        0,
    )?;
    imgproc::circle(&mut canvas, goal, 2, goal_colour, -1, imgproc::LINE_AA, 0)?;
    Ok(canvas)
}
