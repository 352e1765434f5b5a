//! The `camera` node's parts without DDS: calibration files, image sources (V4L2 device, video
//! file, image directory, RGB-D file pairs), rectification and conversion to sensor_msgs.

use std::path::{Path, PathBuf};

use msgs::sensor_msgs::msg::{CameraInfo, Image};
use msgs::std_msgs::msg::Header;
use opencv::core::{Mat, Size, CV_16UC1, CV_32FC1, CV_8UC1, CV_8UC3};
use opencv::prelude::*;
use opencv::{calib3d, imgcodecs, imgproc, videoio};
use serde::Deserialize;

/// Errors of a source or a calibration file.
#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("{0}")]
    Io(String),
    #[error("calibration {path}: {reason}")]
    Calibration { path: String, reason: String },
    /// The source cannot deliver now (device gone, file removed): worth retrying.
    #[error("source unavailable: {0}")]
    Unavailable(String),
}

// ---------------------------------------------------------------------------------------------
// camera_info from a ROS camera_calibration YAML

#[derive(Debug, Deserialize)]
struct YamlMatrix {
    rows: usize,
    cols: usize,
    data: Vec<f64>,
}

#[derive(Debug, Deserialize)]
struct CalibrationYaml {
    image_width: u32,
    image_height: u32,
    #[serde(default)]
    camera_name: String,
    camera_matrix: YamlMatrix,
    #[serde(default = "default_model")]
    distortion_model: String,
    distortion_coefficients: YamlMatrix,
    rectification_matrix: Option<YamlMatrix>,
    projection_matrix: Option<YamlMatrix>,
}

fn default_model() -> String {
    "plumb_bob".into()
}

/// A camera calibration (the fields of sensor_msgs/CameraInfo it fills).
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub camera_name: String,
    pub width: u32,
    pub height: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
}

impl Calibration {
    /// Reads a camera_calibration YAML (`file://` prefix accepted).
    pub fn load(path: &str) -> Result<Self, CameraError> {
        let path = path.strip_prefix("file://").unwrap_or(path);
        let text = std::fs::read_to_string(path).map_err(|e| CameraError::Calibration {
            path: path.into(),
            reason: e.to_string(),
        })?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &str, text: &str) -> Result<Self, CameraError> {
        let bad = |reason: String| CameraError::Calibration {
            path: path.into(),
            reason,
        };
        let y: CalibrationYaml = serde_yaml::from_str(text).map_err(|e| bad(e.to_string()))?;
        let fixed = |name: &str,
                     m: &YamlMatrix,
                     rows: usize,
                     cols: usize|
         -> Result<Vec<f64>, CameraError> {
            if m.rows != rows || m.cols != cols || m.data.len() != rows * cols {
                return Err(bad(format!(
                    "{name} must be {rows}x{cols} with {} values, is {}x{} with {}",
                    rows * cols,
                    m.rows,
                    m.cols,
                    m.data.len()
                )));
            }
            if m.data.iter().any(|v| !v.is_finite()) {
                return Err(bad(format!("{name} has a non-finite value")));
            }
            Ok(m.data.clone())
        };
        let k = fixed("camera_matrix", &y.camera_matrix, 3, 3)?;
        let dc = &y.distortion_coefficients;
        if dc.data.len() != dc.rows * dc.cols || dc.data.iter().any(|v| !v.is_finite()) {
            return Err(bad(
                "distortion_coefficients: data does not match rows x cols, or is not finite".into(),
            ));
        }
        let expected = match y.distortion_model.as_str() {
            "plumb_bob" => Some(&[5usize][..]),
            "rational_polynomial" => Some(&[8usize][..]),
            "equidistant" => Some(&[4usize][..]),
            _ => None,
        };
        if let Some(lens) = expected {
            if !dc.data.is_empty() && !lens.contains(&dc.data.len()) {
                return Err(bad(format!(
                    "distortion model {} needs {:?} coefficients, got {}",
                    y.distortion_model,
                    lens,
                    dc.data.len()
                )));
            }
        } else {
            return Err(bad(format!(
                "distortion_model `{}` is not plumb_bob, rational_polynomial or equidistant",
                y.distortion_model
            )));
        }
        let r = match &y.rectification_matrix {
            Some(m) => fixed("rectification_matrix", m, 3, 3)?,
            None => vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        };
        let p = match &y.projection_matrix {
            Some(m) => fixed("projection_matrix", m, 3, 4)?,
            None => vec![
                k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
            ],
        };
        if y.image_width == 0 || y.image_height == 0 {
            return Err(bad("image_width and image_height must be > 0".into()));
        }
        Ok(Self {
            camera_name: y.camera_name,
            width: y.image_width,
            height: y.image_height,
            distortion_model: y.distortion_model,
            d: dc.data.clone(),
            k: k.try_into().expect("3x3"),
            r: r.try_into().expect("3x3"),
            p: p.try_into().expect("3x4"),
        })
    }

    /// The camera_info message; `rectified` describes images already undistorted and rectified
    /// (no distortion, identity R, K = the left 3×3 of P), as image_proc does for image_rect.
    pub fn to_msg(&self, header: Header, rectified: bool) -> CameraInfo {
        let mut info = CameraInfo {
            header,
            height: self.height,
            width: self.width,
            distortion_model: self.distortion_model.clone(),
            d: self.d.clone(),
            k: self.k,
            r: self.r,
            p: self.p,
            ..CameraInfo::default()
        };
        if rectified {
            info.d = vec![0.0; self.d.len().max(5)];
            info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
            let p = &self.p;
            info.k = [p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]];
            if info.distortion_model == "equidistant" {
                info.distortion_model = "plumb_bob".into();
            }
        }
        info
    }
}

/// An uncalibrated camera_info (all matrices zero, as ROS drivers publish without a calibration).
pub fn uncalibrated_info(header: Header, width: u32, height: u32) -> CameraInfo {
    CameraInfo {
        header,
        width,
        height,
        distortion_model: "plumb_bob".into(),
        ..CameraInfo::default()
    }
}

/// Undistortion and rectification maps for one calibration (cv::initUndistortRectifyMap).
pub struct Rectifier {
    map1: Mat,
    map2: Mat,
    size: Size,
}

impl Rectifier {
    pub fn new(cal: &Calibration) -> Result<Self, CameraError> {
        let k = Mat::from_slice_2d(&[
            [cal.k[0], cal.k[1], cal.k[2]],
            [cal.k[3], cal.k[4], cal.k[5]],
            [cal.k[6], cal.k[7], cal.k[8]],
        ])?;
        let r = Mat::from_slice_2d(&[
            [cal.r[0], cal.r[1], cal.r[2]],
            [cal.r[3], cal.r[4], cal.r[5]],
            [cal.r[6], cal.r[7], cal.r[8]],
        ])?;
        let p = Mat::from_slice_2d(&[
            [cal.p[0], cal.p[1], cal.p[2], cal.p[3]],
            [cal.p[4], cal.p[5], cal.p[6], cal.p[7]],
            [cal.p[8], cal.p[9], cal.p[10], cal.p[11]],
        ])?;
        let d = Mat::from_slice(&cal.d)?.try_clone()?;
        let size = Size::new(cal.width as i32, cal.height as i32);
        let (mut map1, mut map2) = (Mat::default(), Mat::default());
        if cal.distortion_model == "equidistant" {
            calib3d::fisheye_init_undistort_rectify_map(
                &k,
                &d,
                &r,
                &p,
                size,
                opencv::core::CV_16SC2,
                &mut map1,
                &mut map2,
            )?;
        } else {
            calib3d::init_undistort_rectify_map(
                &k,
                &d,
                &r,
                &p,
                size,
                opencv::core::CV_16SC2,
                &mut map1,
                &mut map2,
            )?;
        }
        Ok(Self { map1, map2, size })
    }

    /// Rectifies an image of the calibrated size (nearest for depth, which must not be blended).
    pub fn apply(&self, image: &Mat, nearest: bool) -> Result<Mat, CameraError> {
        if image.cols() != self.size.width || image.rows() != self.size.height {
            return Err(CameraError::Io(format!(
                "image is {}x{}, the calibration {}x{}",
                image.cols(),
                image.rows(),
                self.size.width,
                self.size.height
            )));
        }
        let mut out = Mat::default();
        let interp = if nearest {
            imgproc::INTER_NEAREST
        } else {
            imgproc::INTER_LINEAR
        };
        imgproc::remap(
            image,
            &mut out,
            &self.map1,
            &self.map2,
            interp,
            opencv::core::BORDER_CONSTANT,
            Default::default(),
        )?;
        Ok(out)
    }
}

// ---------------------------------------------------------------------------------------------
// Sources

/// One capture: a BGR colour image, and a depth image for RGB-D sources (CV_16UC1 millimetres or
/// CV_32FC1 metres).
pub struct Captured {
    pub color: Mat,
    pub depth: Option<Mat>,
    /// When the frame was captured (device: after the grab, before decoding; files: when read).
    pub captured_at: std::time::Instant,
}

/// What a source reports.
pub enum Read {
    Frame(Captured),
    /// A file source reached its end without `loop`.
    End,
}

/// An image source. `read` blocks at most about one frame period (devices) or not at all (files).
pub trait Source: Send {
    fn describe(&self) -> String;
    /// (Re)opens the source; called at start and after it became unavailable.
    fn open(&mut self) -> Result<(), CameraError>;
    fn read(&mut self) -> Result<Read, CameraError>;
    /// Whether the node paces reads at `fps` (files); devices pace themselves.
    fn paced_by_node(&self) -> bool;
}

/// V4L2 device settings.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceSettings {
    /// An index (`0`) or a path (`/dev/video0`, `/dev/v4l/by-id/...`).
    pub device: String,
    /// FOURCC such as `MJPG` or `YUYV`; empty = the driver's default.
    pub pixel_format: String,
    /// 0 = the driver's default.
    pub width: i32,
    pub height: i32,
    pub fps: f64,
}

pub struct V4l2Source {
    settings: DeviceSettings,
    capture: Option<videoio::VideoCapture>,
}

impl V4l2Source {
    pub fn new(settings: DeviceSettings) -> Self {
        Self {
            settings,
            capture: None,
        }
    }
}

impl Source for V4l2Source {
    fn describe(&self) -> String {
        format!("V4L2 device {}", self.settings.device)
    }

    fn open(&mut self) -> Result<(), CameraError> {
        self.capture = None;
        let s = &self.settings;
        let mut cap = match s.device.parse::<i32>() {
            Ok(index) => videoio::VideoCapture::new(index, videoio::CAP_V4L2)?,
            Err(_) => {
                if !Path::new(&s.device).exists() {
                    return Err(CameraError::Unavailable(format!(
                        "{} does not exist",
                        s.device
                    )));
                }
                videoio::VideoCapture::from_file(&s.device, videoio::CAP_V4L2)?
            }
        };
        if !cap.is_opened()? {
            return Err(CameraError::Unavailable(format!(
                "cannot open {}",
                s.device
            )));
        }
        if s.pixel_format.len() == 4 {
            let c: Vec<char> = s.pixel_format.chars().collect();
            let fourcc = videoio::VideoWriter::fourcc(c[0], c[1], c[2], c[3])?;
            cap.set(videoio::CAP_PROP_FOURCC, f64::from(fourcc))?;
        }
        if s.width > 0 && s.height > 0 {
            cap.set(videoio::CAP_PROP_FRAME_WIDTH, f64::from(s.width))?;
            cap.set(videoio::CAP_PROP_FRAME_HEIGHT, f64::from(s.height))?;
        }
        if s.fps > 0.0 {
            cap.set(videoio::CAP_PROP_FPS, s.fps)?;
        }
        // A short driver queue: the newest frame, not a stale one.
        cap.set(videoio::CAP_PROP_BUFFERSIZE, 1.0)?;
        self.capture = Some(cap);
        Ok(())
    }

    fn read(&mut self) -> Result<Read, CameraError> {
        let cap = self
            .capture
            .as_mut()
            .ok_or_else(|| CameraError::Unavailable("device not open".into()))?;
        let mut frame = Mat::default();
        // grab() returns when the frame has arrived; the stamp is taken before decoding it.
        let grabbed = cap.grab().unwrap_or(false);
        let captured_at = std::time::Instant::now();
        if !grabbed || !cap.retrieve(&mut frame, 0).unwrap_or(false) || frame.empty() {
            self.capture = None;
            return Err(CameraError::Unavailable(format!(
                "{} delivered no frame",
                self.settings.device
            )));
        }
        Ok(Read::Frame(Captured {
            color: to_bgr(frame)?,
            depth: None,
            captured_at,
        }))
    }

    fn paced_by_node(&self) -> bool {
        false
    }
}

pub struct VideoFileSource {
    path: PathBuf,
    looped: bool,
    capture: Option<videoio::VideoCapture>,
}

impl VideoFileSource {
    pub fn new(path: PathBuf, looped: bool) -> Self {
        Self {
            path,
            looped,
            capture: None,
        }
    }
}

impl Source for VideoFileSource {
    fn describe(&self) -> String {
        format!("video file {}", self.path.display())
    }

    fn open(&mut self) -> Result<(), CameraError> {
        self.capture = None;
        if !self.path.is_file() {
            return Err(CameraError::Unavailable(format!(
                "{} does not exist",
                self.path.display()
            )));
        }
        let cap = videoio::VideoCapture::from_file(&self.path, videoio::CAP_ANY)?;
        if !cap.is_opened()? {
            return Err(CameraError::Unavailable(format!(
                "cannot decode {}",
                self.path.display()
            )));
        }
        self.capture = Some(cap);
        Ok(())
    }

    fn read(&mut self) -> Result<Read, CameraError> {
        let cap = self
            .capture
            .as_mut()
            .ok_or_else(|| CameraError::Unavailable("video not open".into()))?;
        let mut frame = Mat::default();
        if cap.read(&mut frame)? && !frame.empty() {
            return Ok(Read::Frame(Captured {
                color: to_bgr(frame)?,
                depth: None,
                captured_at: std::time::Instant::now(),
            }));
        }
        if !self.looped {
            return Ok(Read::End);
        }
        // Rewind; a file that vanished meanwhile cannot be reopened: the node retries later.
        self.open()?;
        let cap = self.capture.as_mut().expect("just opened");
        if cap.read(&mut frame)? && !frame.empty() {
            Ok(Read::Frame(Captured {
                color: to_bgr(frame)?,
                depth: None,
                captured_at: std::time::Instant::now(),
            }))
        } else {
            Err(CameraError::Unavailable(format!(
                "{} has no frames",
                self.path.display()
            )))
        }
    }

    fn paced_by_node(&self) -> bool {
        true
    }
}

const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff"];
const DEPTH_EXTENSIONS: [&str; 3] = ["png", "exr", "npy"];

fn list_files(dir: &Path, extensions: &[&str]) -> Result<Vec<PathBuf>, CameraError> {
    let entries = std::fs::read_dir(dir)
        .map_err(|e| CameraError::Unavailable(format!("{}: {e}", dir.display())))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| extensions.contains(&e.to_ascii_lowercase().as_str()))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(CameraError::Unavailable(format!(
            "{} holds no {:?} files",
            dir.display(),
            extensions
        )));
    }
    Ok(files)
}

/// Images of a directory in name order.
pub struct ImageDirSource {
    dir: PathBuf,
    looped: bool,
    files: Vec<PathBuf>,
    next: usize,
}

impl ImageDirSource {
    pub fn new(dir: PathBuf, looped: bool) -> Self {
        Self {
            dir,
            looped,
            files: Vec::new(),
            next: 0,
        }
    }
}

impl Source for ImageDirSource {
    fn describe(&self) -> String {
        format!("image directory {}", self.dir.display())
    }

    fn open(&mut self) -> Result<(), CameraError> {
        self.files = list_files(&self.dir, &IMAGE_EXTENSIONS)?;
        if self.next >= self.files.len() {
            self.next = 0;
        }
        Ok(())
    }

    fn read(&mut self) -> Result<Read, CameraError> {
        if self.next >= self.files.len() {
            if !self.looped {
                return Ok(Read::End);
            }
            self.next = 0;
        }
        let path = &self.files[self.next];
        let image = imgcodecs::imread(path, imgcodecs::IMREAD_COLOR)?;
        if image.empty() {
            return Err(CameraError::Unavailable(format!(
                "cannot read {}",
                path.display()
            )));
        }
        self.next += 1;
        Ok(Read::Frame(Captured {
            color: image,
            depth: None,
            captured_at: std::time::Instant::now(),
        }))
    }

    fn paced_by_node(&self) -> bool {
        true
    }
}

/// Colour and depth files paired by file stem (`000123.png` with `000123.png|exr|npy`).
pub struct RgbdFilesSource {
    color_dir: PathBuf,
    depth_dir: PathBuf,
    looped: bool,
    pairs: Vec<(PathBuf, PathBuf)>,
    next: usize,
}

impl RgbdFilesSource {
    pub fn new(color_dir: PathBuf, depth_dir: PathBuf, looped: bool) -> Self {
        Self {
            color_dir,
            depth_dir,
            looped,
            pairs: Vec::new(),
            next: 0,
        }
    }
}

impl Source for RgbdFilesSource {
    fn describe(&self) -> String {
        format!(
            "RGB-D files {} + {}",
            self.color_dir.display(),
            self.depth_dir.display()
        )
    }

    fn open(&mut self) -> Result<(), CameraError> {
        let colors = list_files(&self.color_dir, &IMAGE_EXTENSIONS)?;
        let depths = list_files(&self.depth_dir, &DEPTH_EXTENSIONS)?;
        let stem = |p: &Path| p.file_stem().map(|s| s.to_os_string());
        self.pairs = colors
            .into_iter()
            .filter_map(|c| {
                depths
                    .iter()
                    .find(|d| stem(d) == stem(&c))
                    .map(|d| (c.clone(), d.clone()))
            })
            .collect();
        if self.pairs.is_empty() {
            return Err(CameraError::Unavailable(format!(
                "no colour file of {} has a depth file of the same name in {}",
                self.color_dir.display(),
                self.depth_dir.display()
            )));
        }
        if self.next >= self.pairs.len() {
            self.next = 0;
        }
        Ok(())
    }

    fn read(&mut self) -> Result<Read, CameraError> {
        if self.next >= self.pairs.len() {
            if !self.looped {
                return Ok(Read::End);
            }
            self.next = 0;
        }
        let (c, d) = &self.pairs[self.next];
        let color = imgcodecs::imread(c, imgcodecs::IMREAD_COLOR)?;
        if color.empty() {
            return Err(CameraError::Unavailable(format!(
                "cannot read {}",
                c.display()
            )));
        }
        let depth = read_depth(d)?;
        if depth.cols() != color.cols() || depth.rows() != color.rows() {
            return Err(CameraError::Io(format!(
                "{} is {}x{} but {} is {}x{}",
                d.display(),
                depth.cols(),
                depth.rows(),
                c.display(),
                color.cols(),
                color.rows()
            )));
        }
        self.next += 1;
        Ok(Read::Frame(Captured {
            color,
            depth: Some(depth),
            captured_at: std::time::Instant::now(),
        }))
    }

    fn paced_by_node(&self) -> bool {
        true
    }
}

/// Reads a depth image: 16-bit PNG (millimetres, CV_16UC1), single-channel EXR or NPY float32
/// (metres, CV_32FC1).
pub fn read_depth(path: &Path) -> Result<Mat, CameraError> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or_default()
        .to_ascii_lowercase();
    let unavailable = |why: String| CameraError::Unavailable(format!("{}: {why}", path.display()));
    match ext.as_str() {
        "npy" => {
            let file = std::fs::File::open(path).map_err(|e| unavailable(e.to_string()))?;
            let array: ndarray::Array2<f32> = ndarray_npy::ReadNpyExt::read_npy(file)
                .map_err(|e| CameraError::Io(format!("{}: {e}", path.display())))?;
            let (rows, cols) = array.dim();
            let data: Vec<f32> = array.iter().copied().collect();
            let m = Mat::from_slice(&data)?
                .reshape(1, rows as i32)?
                .try_clone()?;
            debug_assert_eq!(m.cols(), cols as i32);
            Ok(m)
        }
        _ => {
            let m = imgcodecs::imread(
                path,
                imgcodecs::IMREAD_ANYDEPTH | imgcodecs::IMREAD_GRAYSCALE,
            )?;
            if m.empty() {
                return Err(unavailable("cannot read".into()));
            }
            match m.typ() {
                t if t == CV_16UC1 || t == CV_32FC1 => Ok(m),
                t => Err(CameraError::Io(format!(
                    "{}: depth must be 16-bit (mm) or 32-bit float (m), OpenCV type is {t}",
                    path.display()
                ))),
            }
        }
    }
}

fn to_bgr(frame: Mat) -> Result<Mat, CameraError> {
    match frame.typ() {
        t if t == CV_8UC3 => Ok(frame),
        t if t == CV_8UC1 => {
            let mut out = Mat::default();
            imgproc::cvt_color_def(&frame, &mut out, imgproc::COLOR_GRAY2BGR)?;
            Ok(out)
        }
        t => Err(CameraError::Io(format!("unsupported frame type {t}"))),
    }
}

// ---------------------------------------------------------------------------------------------
// Messages

/// sensor_msgs/Image from a BGR frame, as `rgb8` or `bgr8`.
pub fn color_msg(header: Header, bgr: &Mat, rgb: bool) -> Result<Image, CameraError> {
    let converted;
    let src = if rgb {
        let mut m = Mat::default();
        imgproc::cvt_color_def(bgr, &mut m, imgproc::COLOR_BGR2RGB)?;
        converted = m;
        &converted
    } else {
        bgr
    };
    // data_bytes needs one continuous buffer (a ROI is not).
    let owned;
    let src: &Mat = if src.is_continuous() {
        src
    } else {
        owned = src.try_clone()?;
        &owned
    };
    Ok(Image {
        header,
        height: src.rows() as u32,
        width: src.cols() as u32,
        encoding: if rgb { "rgb8" } else { "bgr8" }.into(),
        is_bigendian: 0,
        step: src.cols() as u32 * 3,
        data: src.data_bytes()?.to_vec(),
    })
}

/// sensor_msgs/Image from a depth image: `16UC1` (mm) or `32FC1` (m), little endian (REP-118).
pub fn depth_msg(header: Header, depth: &Mat) -> Result<Image, CameraError> {
    let (encoding, bytes_per_px) = match depth.typ() {
        t if t == CV_16UC1 => ("16UC1", 2),
        t if t == CV_32FC1 => ("32FC1", 4),
        t => return Err(CameraError::Io(format!("unsupported depth type {t}"))),
    };
    let owned;
    let src: &Mat = if depth.is_continuous() {
        depth
    } else {
        owned = depth.try_clone()?;
        &owned
    };
    Ok(Image {
        header,
        height: src.rows() as u32,
        width: src.cols() as u32,
        encoding: encoding.into(),
        is_bigendian: 0,
        step: src.cols() as u32 * bytes_per_px,
        data: src.data_bytes()?.to_vec(),
    })
}

/// Receive buffer size raw images need (DESIGN.md: at Linux's stock limit most are lost).
pub const MIN_RMEM_MAX_BYTES: u64 = 4 * 1024 * 1024;

/// Warns when `net.core.rmem_max` is below [`MIN_RMEM_MAX_BYTES`], with the line that fixes it.
pub fn check_receive_buffer() {
    match std::fs::read_to_string("/proc/sys/net/core/rmem_max").ok().and_then(|s| s.trim().parse::<u64>().ok()) {
        Some(v) if v < MIN_RMEM_MAX_BYTES => log::warn!(
            "net.core.rmem_max is {v} bytes: subscribers will lose most raw images; fix with `sudo sysctl -w net.core.rmem_max={MIN_RMEM_MAX_BYTES}`"
        ),
        Some(_) => {}
        None => log::warn!("cannot read net.core.rmem_max; raw images need at least {MIN_RMEM_MAX_BYTES} bytes"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "image_width: 640
image_height: 480
camera_name: nav_camera
camera_matrix:
  rows: 3
  cols: 3
  data: [320, 0, 319.5, 0, 320, 239.5, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.01, 0, 0, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [300, 0, 320, 0, 0, 300, 240, 0, 0, 0, 1, 0]
";

    #[test]
    fn calibration_yaml_to_camera_info() {
        let cal = Calibration::parse("t.yaml", YAML).unwrap();
        assert_eq!(
            (cal.width, cal.height, cal.camera_name.as_str()),
            (640, 480, "nav_camera")
        );
        let info = cal.to_msg(Header::default(), false);
        assert_eq!(info.k[0], 320.0);
        assert_eq!(info.d, vec![-0.1, 0.01, 0.0, 0.0, 0.0]);
        assert_eq!(info.p[2], 320.0);
        let rect = cal.to_msg(Header::default(), true);
        assert!(rect.d.iter().all(|v| *v == 0.0));
        assert_eq!((rect.k[0], rect.k[2], rect.k[5]), (300.0, 320.0, 240.0));
    }

    #[test]
    fn bad_calibrations_name_the_field() {
        let e = Calibration::parse(
            "t.yaml",
            &YAML.replace("rows: 3\n  cols: 4", "rows: 3\n  cols: 3"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("projection_matrix"), "{e}");
        let e = Calibration::parse("t.yaml", &YAML.replace("plumb_bob", "fisheye9")).unwrap_err();
        assert!(e.to_string().contains("distortion_model"), "{e}");
        let e = Calibration::parse("t.yaml", "image_width: 3").unwrap_err();
        assert!(e.to_string().contains("t.yaml"), "{e}");
    }

    #[test]
    fn rectification_undistorts_to_the_projection() {
        let cal = Calibration::parse("t.yaml", YAML).unwrap();
        let r = Rectifier::new(&cal).unwrap();
        let img =
            Mat::new_rows_cols_with_default(480, 640, CV_8UC3, opencv::core::Scalar::all(100.0))
                .unwrap();
        let out = r.apply(&img, false).unwrap();
        assert_eq!((out.cols(), out.rows()), (640, 480));
        // The centre maps to the centre; a wrong size is refused.
        assert_eq!(
            *out.at_2d::<opencv::core::Vec3b>(240, 320).unwrap(),
            opencv::core::Vec3b::from([100, 100, 100])
        );
        let small =
            Mat::new_rows_cols_with_default(10, 10, CV_8UC3, opencv::core::Scalar::all(0.0))
                .unwrap();
        assert!(r.apply(&small, false).is_err());
    }

    #[test]
    fn depth_files_in_each_format() {
        let dir = std::env::temp_dir().join(format!("camera-depth-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 16-bit PNG in millimetres.
        let mut mm =
            Mat::new_rows_cols_with_default(4, 6, CV_16UC1, opencv::core::Scalar::all(1234.0))
                .unwrap();
        *mm.at_2d_mut::<u16>(1, 2).unwrap() = 4321;
        let png = dir.join("d.png");
        imgcodecs::imwrite_def(&png, &mm).unwrap();
        let m = read_depth(&png).unwrap();
        assert_eq!(m.typ(), CV_16UC1);
        assert_eq!(*m.at_2d::<u16>(1, 2).unwrap(), 4321);
        let msg = depth_msg(Header::default(), &m).unwrap();
        assert_eq!(
            (msg.encoding.as_str(), msg.step, msg.data.len()),
            ("16UC1", 12, 48)
        );
        assert_eq!(
            u16::from_le_bytes([msg.data[2 * 6 + 2 * 2], msg.data[2 * 6 + 2 * 2 + 1]]),
            4321
        );
        // NPY float32 in metres.
        let a = ndarray::Array2::<f32>::from_shape_fn((3, 5), |(r, c)| r as f32 + c as f32 * 0.5);
        let npy = dir.join("d.npy");
        ndarray_npy::WriteNpyExt::write_npy(&a, std::fs::File::create(&npy).unwrap()).unwrap();
        let m = read_depth(&npy).unwrap();
        assert_eq!((m.typ(), m.rows(), m.cols()), (CV_32FC1, 3, 5));
        assert_eq!(*m.at_2d::<f32>(2, 4).unwrap(), 4.0);
        assert_eq!(depth_msg(Header::default(), &m).unwrap().encoding, "32FC1");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_video_file_removed_mid_run_is_unavailable_not_a_panic() {
        let dir = std::env::temp_dir().join(format!("camera-video-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("clip.avi");
        let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
        let mut writer =
            videoio::VideoWriter::new(&path, fourcc, 10.0, Size::new(64, 48), true).unwrap();
        assert!(
            writer.is_opened().unwrap(),
            "OpenCV cannot write MJPG AVI here"
        );
        for i in 0..3 {
            let m = Mat::new_rows_cols_with_default(
                48,
                64,
                CV_8UC3,
                opencv::core::Scalar::all(60.0 * i as f64),
            )
            .unwrap();
            writer.write(&m).unwrap();
        }
        writer.release().unwrap();

        let mut source = VideoFileSource::new(path.clone(), true);
        source.open().unwrap();
        for _ in 0..3 {
            match source.read().unwrap() {
                Read::Frame(c) => assert_eq!((c.color.cols(), c.color.rows()), (64, 48)),
                Read::End => panic!("looping source ended"),
            }
        }
        // The file disappears while open; at the end the loop cannot rewind: unavailable, no panic.
        std::fs::remove_file(&path).unwrap();
        let mut outcome = None;
        for _ in 0..5 {
            match source.read() {
                Ok(Read::Frame(_)) => continue,
                other => {
                    outcome = Some(other);
                    break;
                }
            }
        }
        assert!(
            matches!(outcome, Some(Err(CameraError::Unavailable(_)))),
            "expected Unavailable"
        );
        assert!(matches!(source.open(), Err(CameraError::Unavailable(_))));
        // Without loop the end is reported as such.
        let mut once = VideoFileSource::new(dir.join("missing.avi"), false);
        assert!(matches!(once.open(), Err(CameraError::Unavailable(_))));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
