//! Command-line verbs of the data pipeline, written so `headctl data <verb>` can nest them:
//! `#[command(subcommand)] Data(aria_data::cli::DataCommand)` and `Verb::Data(cmd) => aria_data::cli::run(cmd)`.

use std::io::{BufRead, BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use nalgebra::{Vector2, Vector3};

use opencv::prelude::*;

use crate::aria::{convert, AriaConfig, GoalGaze, RecordingPaths};
use crate::camera::{read_camera_calibration, CameraCalibration, Pinhole};
use crate::robot::{self, GoalSource, RobotConfig};
use crate::undistort::Undistorter;

#[derive(Debug, Subcommand)]
pub enum DataCommand {
    /// Project camera-frame points (CSV rows `x,y,z`) to pixels (`u,v`; `nan,nan` if not projectable).
    Project(CameraIoArgs),
    /// Unproject pixels (CSV rows `u,v`) to rays with z = 1 (`x,y,1`; `nan,nan,nan` if outside the model).
    Unproject(CameraIoArgs),
    /// Undistort one fisheye image to a pinhole view (square pixels, centred principal point).
    Undistort(UndistortArgs),
    /// Convert an Aria recording folder into a dataset folder of navigation samples.
    Aria(AriaArgs),
    /// Convert a bag of this system (rosbag2 MCAP) into a dataset folder of the same format.
    Robot(RobotArgs),
}

#[derive(Debug, Args)]
pub struct UndistortArgs {
    #[command(flatten)]
    pub calibration: CalibrationArgs,
    #[arg(long)]
    pub input: PathBuf,
    #[arg(long)]
    pub output: PathBuf,
    /// Pinhole width (px).
    #[arg(long, default_value_t = 640)]
    pub out_width: u32,
    /// Pinhole height (px).
    #[arg(long, default_value_t = 480)]
    pub out_height: u32,
    /// Pinhole focal length (px); 320 gives 90 degrees horizontally at 640 px.
    #[arg(long, default_value_t = 320.0)]
    pub focal_px: f64,
    /// Turn the view upright (Aria's 90 degree clockwise display rotation).
    #[arg(long)]
    pub rotate_cw90: bool,
}

#[derive(Debug, Args)]
pub struct AriaArgs {
    /// Recording folder (calibration.json, frames/, mps/, clips.yaml).
    pub recording: PathBuf,
    /// Output dataset folder.
    #[arg(long, short = 'o')]
    pub out: PathBuf,
    /// Override the calibration file.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Override the clips file (default: REC/clips.yaml; without one, clips are split on walking motion).
    #[arg(long)]
    pub clips: Option<PathBuf>,
    #[arg(long, default_value_t = AriaConfig::default().horizon)]
    pub horizon: usize,
    #[arg(long, default_value_t = AriaConfig::default().future_step_s)]
    pub future_step_s: f64,
    #[arg(long, default_value_t = AriaConfig::default().frame_stride)]
    pub frame_stride: usize,
    #[arg(long, default_value_t = AriaConfig::default().robot_speed_ratio)]
    pub robot_speed_ratio: f64,
    #[arg(long, default_value_t = AriaConfig::default().robot_width)]
    pub robot_width: u32,
    #[arg(long, default_value_t = AriaConfig::default().robot_height)]
    pub robot_height: u32,
    #[arg(long, default_value_t = AriaConfig::default().robot_hfov_deg)]
    pub robot_hfov_deg: f64,
    #[arg(long, default_value_t = AriaConfig::default().robot_elevation_deg, allow_hyphen_values = true)]
    pub robot_elevation_deg: f64,
    /// Keep Aria's sideways frame orientation (do not turn 90 degrees clockwise).
    #[arg(long)]
    pub no_rotate: bool,
    #[arg(long, value_enum, default_value_t = GoalGaze::ClipEnd)]
    pub goal_gaze: GoalGaze,
    #[arg(long, default_value_t = AriaConfig::default().max_gaze_gap_s)]
    pub max_gaze_gap_s: f64,
    #[arg(long, default_value_t = AriaConfig::default().min_goal_depth_m)]
    pub min_goal_depth_m: f64,
    #[arg(long, default_value_t = AriaConfig::default().max_ray_distance_m)]
    pub max_ray_distance_m: f64,
    /// Write the table only (no images or previews).
    #[arg(long)]
    pub no_images: bool,
}

impl AriaArgs {
    pub fn config(&self) -> AriaConfig {
        AriaConfig {
            horizon: self.horizon,
            future_step_s: self.future_step_s,
            frame_stride: self.frame_stride,
            robot_speed_ratio: self.robot_speed_ratio,
            robot_width: self.robot_width,
            robot_height: self.robot_height,
            robot_hfov_deg: self.robot_hfov_deg,
            robot_elevation_deg: self.robot_elevation_deg,
            rotate_cw90: !self.no_rotate,
            goal_gaze: self.goal_gaze,
            max_gaze_gap_s: self.max_gaze_gap_s,
            min_goal_depth_m: self.min_goal_depth_m,
            max_ray_distance_m: self.max_ray_distance_m,
            write_images: !self.no_images,
            ..AriaConfig::default()
        }
    }
}

/// Exit code of a bad parameter (as the nodes).
pub const EXIT_BAD_PARAMETER: i32 = 2;

/// `aria`: converts and prints one line of figures (frames per second of the whole conversion).
pub fn run_aria(args: &AriaArgs) -> anyhow::Result<i32> {
    let config = args.config();
    if let Err(message) = config.validate() {
        eprintln!("{message}");
        return Ok(EXIT_BAD_PARAMETER);
    }
    let mut paths = RecordingPaths::in_folder(&args.recording);
    if let Some(c) = &args.calibration {
        paths.calibration = c.clone();
    }
    if let Some(c) = &args.clips {
        paths.clips = Some(c.clone());
    }
    let report = convert(&paths, &config, &args.out)?;
    let c = &report.counts;
    println!(
        "{} frames, {} clips -> {} samples in {:.2} s ({:.1} frames/s); dropped {:?}; semi-dense points kept {} filtered {}",
        c.frames,
        c.clips,
        c.samples,
        report.seconds,
        c.samples as f64 / report.seconds.max(1e-9),
        c.dropped,
        c.semidense_points,
        c.semidense_points_filtered
    );
    println!(
        "time: load {:.2} s, image read {:.2} s, undistort+homography {:.2} s, image write {:.2} s",
        report.load_s, report.image_read_s, report.image_warp_s, report.image_write_s
    );
    Ok(0)
}

#[derive(Debug, Args)]
pub struct RobotArgs {
    /// Bag folder (metadata.yaml + MCAP files) or one `.mcap` file.
    pub bag: PathBuf,
    /// Output dataset folder.
    #[arg(long, short = 'o')]
    pub out: PathBuf,
    /// Clips file (`clips: [{name, start_s, end_s}]`, seconds from the first image); without one, clips are
    /// split where the camera moves.
    #[arg(long)]
    pub clips: Option<PathBuf>,
    #[arg(long, default_value_t = RobotConfig::default().horizon)]
    pub horizon: usize,
    /// Time between future poses of human data (s); the robot's are `--robot-speed-ratio` times longer.
    #[arg(long, default_value_t = RobotConfig::default().human_future_step_s)]
    pub human_future_step_s: f64,
    #[arg(long, default_value_t = RobotConfig::default().robot_speed_ratio)]
    pub robot_speed_ratio: f64,
    #[arg(long, default_value_t = RobotConfig::default().frame_stride)]
    pub frame_stride: usize,
    #[arg(long, default_value_t = RobotConfig::default().image_topic)]
    pub image_topic: String,
    #[arg(long, default_value_t = RobotConfig::default().camera_info_topic)]
    pub camera_info_topic: String,
    #[arg(long, default_value_t = RobotConfig::default().pose_topic)]
    pub pose_topic: String,
    #[arg(long, default_value_t = RobotConfig::default().track_topic)]
    pub track_topic: String,
    #[arg(long, default_value_t = RobotConfig::default().targets_topic)]
    pub targets_topic: String,
    #[arg(long, value_enum, default_value_t = GoalSource::Auto)]
    pub goal: GoalSource,
    /// Target name in the ground truth (`target/<name>`); default: the one nearest the camera at each clip's end.
    #[arg(long)]
    pub target: Option<String>,
    /// URDF with the camera mount (fixed joints from --pose-frame to the camera frame).
    #[arg(long, default_value_os_t = RobotConfig::default().urdf)]
    pub urdf: PathBuf,
    #[arg(long, default_value_t = RobotConfig::default().pose_frame)]
    pub pose_frame: String,
    /// Camera frame in the URDF (default: camera_info's frame_id).
    #[arg(long)]
    pub camera_frame: Option<String>,
    #[arg(long, default_value_t = RobotConfig::default().max_pose_gap_s)]
    pub max_pose_gap_s: f64,
    #[arg(long, default_value_t = RobotConfig::default().max_track_gap_s)]
    pub max_track_gap_s: f64,
    #[arg(long, default_value_t = RobotConfig::default().auto_clip_min_speed_mps)]
    pub auto_clip_min_speed_mps: f64,
    #[arg(long, default_value_t = RobotConfig::default().auto_clip_min_duration_s)]
    pub auto_clip_min_duration_s: f64,
    #[arg(long, default_value_t = RobotConfig::default().auto_clip_max_duration_s)]
    pub auto_clip_max_duration_s: f64,
    /// Write the table only (no images or previews).
    #[arg(long)]
    pub no_images: bool,
}

impl RobotArgs {
    pub fn config(&self) -> RobotConfig {
        RobotConfig {
            horizon: self.horizon,
            human_future_step_s: self.human_future_step_s,
            robot_speed_ratio: self.robot_speed_ratio,
            frame_stride: self.frame_stride,
            image_topic: self.image_topic.clone(),
            camera_info_topic: self.camera_info_topic.clone(),
            pose_topic: self.pose_topic.clone(),
            track_topic: self.track_topic.clone(),
            targets_topic: self.targets_topic.clone(),
            goal_source: self.goal,
            target: self.target.clone(),
            urdf: self.urdf.clone(),
            pose_frame: self.pose_frame.clone(),
            camera_frame: self.camera_frame.clone(),
            max_pose_gap_s: self.max_pose_gap_s,
            max_track_gap_s: self.max_track_gap_s,
            auto_clip_min_speed_mps: self.auto_clip_min_speed_mps,
            auto_clip_min_duration_s: self.auto_clip_min_duration_s,
            auto_clip_max_duration_s: self.auto_clip_max_duration_s,
            write_images: !self.no_images,
            ..RobotConfig::default()
        }
    }
}

/// `robot`: converts one bag and prints one line of figures (images per second of the whole conversion).
pub fn run_robot(args: &RobotArgs) -> anyhow::Result<i32> {
    let config = args.config();
    if let Err(message) = config.validate() {
        eprintln!("{message}");
        return Ok(EXIT_BAD_PARAMETER);
    }
    let report = robot::convert(&args.bag, args.clips.as_deref(), &config, &args.out)?;
    let c = &report.counts;
    println!(
        "{} images, {} clips -> {} samples in {:.2} s ({:.1} samples/s, {:.1} bag images/s); dropped {:?}",
        c.frames,
        c.clips,
        c.samples,
        report.seconds,
        c.samples as f64 / report.seconds.max(1e-9),
        c.frames as f64 / report.seconds.max(1e-9),
        c.dropped
    );
    println!(
        "time: index pass {:.2} s, image pass (decode + PNG write) {:.2} s",
        report.index_s, report.images_s
    );
    Ok(0)
}

#[derive(Debug, Args)]
pub struct CalibrationArgs {
    /// Device calibration JSON, or MPS `online_calibration.jsonl` (first line used).
    #[arg(long)]
    pub calibration: PathBuf,
    /// Camera label in the calibration.
    #[arg(long, default_value = "camera-rgb")]
    pub label: String,
    /// Image width the frames have (the calibration is rescaled from the factory size); default: factory size.
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height; default: factory size.
    #[arg(long)]
    pub height: Option<u32>,
}

impl CalibrationArgs {
    pub fn load(&self) -> anyhow::Result<CameraCalibration> {
        let calib = read_camera_calibration(&self.calibration, &self.label)?;
        match (self.width, self.height) {
            (None, None) => Ok(calib),
            (w, h) => Ok(calib.rescaled_to(w.unwrap_or(calib.width), h.unwrap_or(calib.height))?),
        }
    }
}

#[derive(Debug, Args)]
pub struct CameraIoArgs {
    #[command(flatten)]
    pub calibration: CalibrationArgs,
    /// Input CSV (no header).
    #[arg(long)]
    pub input: PathBuf,
    /// Output CSV.
    #[arg(long)]
    pub output: PathBuf,
}

/// Runs one verb; returns the process exit code.
pub fn run(cmd: DataCommand) -> anyhow::Result<i32> {
    match cmd {
        DataCommand::Project(args) => {
            let calib = args.calibration.load()?;
            map_csv(&args.input, &args.output, 3, |v| {
                match calib.model.project(&Vector3::new(v[0], v[1], v[2])) {
                    Some(p) => vec![p.x, p.y],
                    None => vec![f64::NAN; 2],
                }
            })?;
        }
        DataCommand::Unproject(args) => {
            let calib = args.calibration.load()?;
            map_csv(&args.input, &args.output, 2, |v| {
                match calib.model.unproject(&Vector2::new(v[0], v[1])) {
                    Some(r) => vec![r.x, r.y, r.z],
                    None => vec![f64::NAN; 3],
                }
            })?;
        }
        DataCommand::Undistort(args) => {
            let calib = args.calibration.load()?;
            let target = Pinhole::centered(args.out_width, args.out_height, args.focal_px);
            let r = crate::goal::r_upright_camera(args.rotate_cw90).inverse();
            let undistorter =
                Undistorter::new(&calib.model, (calib.width, calib.height), &target, &r)?;
            let image =
                opencv::imgcodecs::imread(&args.input, opencv::imgcodecs::IMREAD_UNCHANGED)?;
            anyhow::ensure!(
                !image.empty(),
                "{}: cannot read image",
                args.input.display()
            );
            let out = undistorter.apply(&image)?;
            anyhow::ensure!(
                opencv::imgcodecs::imwrite(&args.output, &out, &opencv::core::Vector::new())?,
                "{}: cannot write image",
                args.output.display()
            );
        }
        DataCommand::Aria(args) => return run_aria(&args),
        DataCommand::Robot(args) => return run_robot(&args),
    }
    Ok(0)
}

/// Applies `f` to every row of a headerless numeric CSV, writing full-precision (round-trip) values.
fn map_csv(
    input: &Path,
    output: &Path,
    columns: usize,
    f: impl Fn(&[f64]) -> Vec<f64>,
) -> anyhow::Result<()> {
    let reader = std::io::BufReader::new(
        std::fs::File::open(input).with_context(|| input.display().to_string())?,
    );
    let mut writer = BufWriter::new(
        std::fs::File::create(output).with_context(|| output.display().to_string())?,
    );
    for (index, line) in reader.lines().enumerate() {
        let line = line.with_context(|| input.display().to_string())?;
        if line.trim().is_empty() {
            continue;
        }
        let values: Vec<f64> = line
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}:{}: not a number", input.display(), index + 1))?;
        anyhow::ensure!(
            values.len() == columns,
            "{}:{}: expected {columns} values, got {}",
            input.display(),
            index + 1,
            values.len()
        );
        let out: Vec<String> = f(&values).iter().map(|v| format!("{v:?}")).collect();
        writeln!(writer, "{}", out.join(","))?;
    }
    writer.flush()?;
    Ok(())
}
