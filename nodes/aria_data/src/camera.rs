//! Camera models: Project Aria's Fisheye624 ("FisheyeRadTanThinPrism") and a plain pinhole, plus the
//! calibration JSON readers (device calibration and MPS `online_calibration.jsonl`).
//!
//! Pixel convention (as projectaria-tools): the centre of the top-left pixel is (0, 0).
//! Camera frame: z forward (optical axis), x right, y down.

use std::path::Path;

use nalgebra::{
    Isometry3, Matrix2, Matrix3, Quaternion, Translation3, UnitQuaternion, Vector2, Vector3,
};
use serde::Deserialize;

use crate::error::DataError;

/// Number of radial coefficients k0..k5 (theta^3 .. theta^13).
pub const NUM_RADIAL: usize = 6;
/// Number of tangential coefficients p0, p1.
pub const NUM_TANGENTIAL: usize = 2;
/// Number of thin-prism coefficients s0..s3.
pub const NUM_THIN_PRISM: usize = 4;
/// Parameter count with one focal length (Aria's calibration files): f, cx, cy, k0..k5, p0, p1, s0..s3.
pub const NUM_PARAMS_ONE_FOCAL: usize = 3 + NUM_RADIAL + NUM_TANGENTIAL + NUM_THIN_PRISM;
/// Parameter count with two focal lengths: fx, fy, cx, cy, then the same distortion coefficients.
pub const NUM_PARAMS_TWO_FOCAL: usize = NUM_PARAMS_ONE_FOCAL + 1;
/// The projection model name Aria's calibration JSON uses for Fisheye624.
pub const FISHEYE624_MODEL_NAME: &str = "FisheyeRadTanThinPrism";

/// Newton iterations stop when the update is below this (normalised image units, i.e. ~1e-12 px at f ≈ 600).
const NEWTON_STEP_TOLERANCE: f64 = 1e-15;
/// A Newton loop that ends with a step below this has converged (rounding noise aside).
const NEWTON_ACCEPT_TOLERANCE: f64 = 1e-10;
/// Upper bound on Newton iterations; convergence is quadratic, so a dozen is ample inside the field of view.
const NEWTON_MAX_ITERATIONS: usize = 50;
/// Samples of [0, pi/2] used to bracket the radial inverse when plain Newton fails.
const RADIAL_BRACKET_SAMPLES: usize = 200;
/// Below this radius (normalised units) the radial scale is taken as its limit, 1.
const SMALL_RADIUS: f64 = 1e-12;
/// Points closer to the image plane than this (metres along z) cannot be projected.
const MIN_DEPTH_M: f64 = 1e-9;

/// Project Aria's Fisheye624 camera model: equidistant-like fisheye with 6 radial, 2 tangential
/// and 4 thin-prism coefficients.
#[derive(Debug, Clone, PartialEq)]
pub struct Fisheye624 {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub radial: [f64; NUM_RADIAL],
    pub tangential: [f64; NUM_TANGENTIAL],
    pub thin_prism: [f64; NUM_THIN_PRISM],
}

impl Fisheye624 {
    /// From Aria's parameter vector: 15 values (one focal) or 16 (fx, fy).
    pub fn from_params(params: &[f64]) -> Result<Self, DataError> {
        let (fx, fy, rest) = match params.len() {
            NUM_PARAMS_ONE_FOCAL => (params[0], params[0], &params[1..]),
            NUM_PARAMS_TWO_FOCAL => (params[0], params[1], &params[2..]),
            n => {
                return Err(DataError::Calibration(format!(
                    "Fisheye624 needs {NUM_PARAMS_ONE_FOCAL} or {NUM_PARAMS_TWO_FOCAL} parameters, got {n}"
                )))
            }
        };
        if let Some(bad) = params.iter().find(|v| !v.is_finite()) {
            return Err(DataError::Calibration(format!(
                "Fisheye624 parameter is not finite: {bad}"
            )));
        }
        if fx <= 0.0 || fy <= 0.0 {
            return Err(DataError::Calibration(format!(
                "Fisheye624 focal lengths must be positive: fx {fx}, fy {fy}"
            )));
        }
        let mut radial = [0.0; NUM_RADIAL];
        radial.copy_from_slice(&rest[2..2 + NUM_RADIAL]);
        let mut tangential = [0.0; NUM_TANGENTIAL];
        tangential.copy_from_slice(&rest[2 + NUM_RADIAL..2 + NUM_RADIAL + NUM_TANGENTIAL]);
        let mut thin_prism = [0.0; NUM_THIN_PRISM];
        thin_prism.copy_from_slice(&rest[2 + NUM_RADIAL + NUM_TANGENTIAL..]);
        Ok(Self {
            fx,
            fy,
            cx: rest[0],
            cy: rest[1],
            radial,
            tangential,
            thin_prism,
        })
    }

    /// The parameter vector in Aria's order (one focal when fx == fy).
    pub fn params(&self) -> Vec<f64> {
        let mut out = if self.fx == self.fy {
            vec![self.fx]
        } else {
            vec![self.fx, self.fy]
        };
        out.extend([self.cx, self.cy]);
        out.extend(self.radial);
        out.extend(self.tangential);
        out.extend(self.thin_prism);
        out
    }

    /// The same camera for images cropped by `crop_px` on every side, then scaled by `scale` (pixel-centre
    /// convention: the centre of pixel 0 is at 0).
    pub fn cropped_and_scaled(&self, crop_px: f64, scale: f64) -> Self {
        Self {
            fx: self.fx * scale,
            fy: self.fy * scale,
            cx: (self.cx - crop_px + 0.5) * scale - 0.5,
            cy: (self.cy - crop_px + 0.5) * scale - 0.5,
            ..self.clone()
        }
    }

    /// theta_d = theta (1 + k0 theta^2 + ... + k5 theta^12) and its derivative d theta_d / d theta.
    fn radial_distortion(&self, theta: f64) -> (f64, f64) {
        let theta2 = theta * theta;
        let mut power = theta2; // theta^(2i+2)
        let mut value = 1.0;
        let mut derivative = 1.0;
        for (i, k) in self.radial.iter().enumerate() {
            value += k * power;
            derivative += (2 * i + 3) as f64 * k * power;
            power *= theta2;
        }
        (theta * value, derivative)
    }

    /// Tangential and thin-prism distortion of a radially distorted point, with its 2×2 Jacobian.
    fn tangential_prism(&self, uv: &Vector2<f64>) -> (Vector2<f64>, Matrix2<f64>) {
        let (x, y) = (uv.x, uv.y);
        let [p0, p1] = self.tangential;
        let [s0, s1, s2, s3] = self.thin_prism;
        let r2 = x * x + y * y;
        let r4 = r2 * r2;
        let dx = x + (2.0 * x * x + r2) * p0 + 2.0 * x * y * p1 + s0 * r2 + s1 * r4;
        let dy = y + (2.0 * y * y + r2) * p1 + 2.0 * x * y * p0 + s2 * r2 + s3 * r4;
        let jacobian = Matrix2::new(
            1.0 + 6.0 * x * p0 + 2.0 * y * p1 + 2.0 * x * s0 + 4.0 * x * r2 * s1,
            2.0 * y * p0 + 2.0 * x * p1 + 2.0 * y * s0 + 4.0 * y * r2 * s1,
            2.0 * x * p1 + 2.0 * y * p0 + 2.0 * x * s2 + 4.0 * x * r2 * s3,
            1.0 + 6.0 * y * p1 + 2.0 * x * p0 + 2.0 * y * s2 + 4.0 * y * r2 * s3,
        );
        (Vector2::new(dx, dy), jacobian)
    }

    /// theta with theta_d(theta) = `theta_d`: Newton from theta = theta_d (as projectaria-tools), and where that
    /// fails (the polynomial flattens near the edge of the field of view) Newton safeguarded by bisection
    /// on the bracket [0, first theta whose theta_d reaches the target].
    fn invert_radial(&self, theta_d: f64) -> Option<f64> {
        let max_theta = std::f64::consts::FRAC_PI_2;
        let mut theta = theta_d;
        for _ in 0..NEWTON_MAX_ITERATIONS {
            let (value, derivative) = self.radial_distortion(theta);
            if derivative <= 0.0 {
                break;
            }
            let step = (theta_d - value) / derivative;
            theta += step;
            if !(0.0..max_theta).contains(&theta) {
                break;
            }
            if step.abs() < NEWTON_STEP_TOLERANCE {
                if self.radial_distortion(theta).1 > 0.0 {
                    return Some(theta);
                }
                break;
            }
        }
        let (mut lo, mut hi) = (0.0, None);
        for i in 1..=RADIAL_BRACKET_SAMPLES {
            let candidate = max_theta * i as f64 / RADIAL_BRACKET_SAMPLES as f64;
            if self.radial_distortion(candidate).0 >= theta_d {
                hi = Some(candidate);
                break;
            }
            lo = candidate;
        }
        let mut hi = hi?;
        let mut theta = 0.5 * (lo + hi);
        for _ in 0..4 * NEWTON_MAX_ITERATIONS {
            let (value, derivative) = self.radial_distortion(theta);
            if value < theta_d {
                lo = theta;
            } else {
                hi = theta;
            }
            let newton = theta + (theta_d - value) / derivative;
            let next = if derivative > 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if (next - theta).abs() < NEWTON_STEP_TOLERANCE || hi - lo < NEWTON_STEP_TOLERANCE {
                return Some(next);
            }
            theta = next;
        }
        None
    }

    /// Pixel of a point in the camera frame; `None` when the point is not in front of the camera.
    pub fn project(&self, point: &Vector3<f64>) -> Option<Vector2<f64>> {
        if point.z <= MIN_DEPTH_M || !point.iter().all(|v| v.is_finite()) {
            return None;
        }
        let ab = Vector2::new(point.x / point.z, point.y / point.z);
        let r = ab.norm();
        let theta = r.atan();
        let (theta_d, _) = self.radial_distortion(theta);
        let scale = if r < SMALL_RADIUS { 1.0 } else { theta_d / r };
        let (uv, _) = self.tangential_prism(&(ab * scale));
        Some(Vector2::new(
            self.fx * uv.x + self.cx,
            self.fy * uv.y + self.cy,
        ))
    }

    /// Ray through a pixel, scaled to z = 1 (as projectaria-tools' `unproject_no_checks`).
    /// Inverts the tangential/thin-prism part with 2-D Newton and the radial part with 1-D Newton.
    /// `None` when Newton does not converge (far outside the calibrated field of view).
    pub fn unproject(&self, pixel: &Vector2<f64>) -> Option<Vector3<f64>> {
        let target = Vector2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        let mut uv_radial = target;
        let mut last_step = f64::INFINITY;
        for _ in 0..NEWTON_MAX_ITERATIONS {
            let (distorted, jacobian) = self.tangential_prism(&uv_radial);
            let step = jacobian.lu().solve(&(target - distorted))?;
            uv_radial += step;
            last_step = step.norm();
            if last_step < NEWTON_STEP_TOLERANCE {
                break;
            }
        }
        // Rounding can keep the last step just above the tolerance; anything this small has converged.
        if last_step.is_nan() || last_step >= NEWTON_ACCEPT_TOLERANCE {
            return None;
        }
        let theta_d = uv_radial.norm();
        let theta = self.invert_radial(theta_d)?;
        let scale = if theta_d < SMALL_RADIUS {
            1.0
        } else {
            theta.tan() / theta_d
        };
        Some(Vector3::new(uv_radial.x * scale, uv_radial.y * scale, 1.0))
    }
}

/// A distortion-free pinhole camera with an image size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub width: u32,
    pub height: u32,
}

impl Pinhole {
    /// Square pixels, principal point at the image centre ((w − 1)/2, (h − 1)/2), as projectaria-tools'
    /// `get_linear_camera_calibration` and the simulator's `camera_info`.
    pub fn centered(width: u32, height: u32, focal_px: f64) -> Self {
        Self {
            fx: focal_px,
            fy: focal_px,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            width,
            height,
        }
    }

    /// Square pixels with the given horizontal field of view.
    pub fn from_horizontal_fov(width: u32, height: u32, horizontal_fov_rad: f64) -> Self {
        Self::centered(
            width,
            height,
            width as f64 / 2.0 / (horizontal_fov_rad / 2.0).tan(),
        )
    }

    /// The intrinsic matrix K.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    pub fn project(&self, point: &Vector3<f64>) -> Option<Vector2<f64>> {
        if point.z <= MIN_DEPTH_M {
            return None;
        }
        Some(Vector2::new(
            self.fx * point.x / point.z + self.cx,
            self.fy * point.y / point.z + self.cy,
        ))
    }

    /// Ray through a pixel, z = 1.
    pub fn unproject(&self, pixel: &Vector2<f64>) -> Vector3<f64> {
        Vector3::new(
            (pixel.x - self.cx) / self.fx,
            (pixel.y - self.cy) / self.fy,
            1.0,
        )
    }

    /// Whether a pixel lies on the image (pixel centres run from 0 to size − 1; the border is half a pixel out).
    pub fn contains(&self, pixel: &Vector2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < self.width as f64 - 0.5
            && pixel.y < self.height as f64 - 0.5
    }
}

/// One camera of an Aria calibration: model, image size and the extrinsics T_Device_Camera.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraCalibration {
    pub label: String,
    pub model: Fisheye624,
    pub width: u32,
    pub height: u32,
    /// Pose of the camera in the device frame (maps camera coordinates to device coordinates).
    pub t_device_camera: Isometry3<f64>,
}

impl CameraCalibration {
    /// The same calibration for frames of `width` × `height`. Aria Gen1 records RGB at 2880², or at 1408² /
    /// 704², which are the central 2816² binned by 2 / 4: a 32 px border is cropped first, exactly as
    /// projectaria-tools' `rescale_camera_calibration`. Other sizes are a plain scaling.
    pub fn rescaled_to(&self, width: u32, height: u32) -> Result<Self, DataError> {
        if (width, height) == (self.width, self.height) {
            return Ok(self.clone());
        }
        let binned_rgb = self.label == "camera-rgb"
            && (self.width, self.height) == (ARIA_RGB_FULL_PX, ARIA_RGB_FULL_PX)
            && width == height
            && ARIA_RGB_BINNED_PX.contains(&width);
        let (crop_px, source_px) = if binned_rgb {
            (
                ARIA_RGB_CROP_PX as f64,
                (ARIA_RGB_FULL_PX - 2 * ARIA_RGB_CROP_PX) as f64,
            )
        } else {
            (0.0, self.width as f64)
        };
        let scale = width as f64 / source_px;
        let scale_y = height as f64 / (self.height as f64 - 2.0 * crop_px);
        if (scale - scale_y).abs() > 1e-9 {
            return Err(DataError::Calibration(format!(
                "cannot rescale {} calibration from {}x{} to {width}x{height}: aspect ratio differs",
                self.label, self.width, self.height
            )));
        }
        Ok(Self {
            model: self.model.cropped_and_scaled(crop_px, scale),
            width,
            height,
            ..self.clone()
        })
    }

    /// Whether a pixel lies on the image.
    pub fn contains(&self, pixel: &Vector2<f64>) -> bool {
        pixel.x >= -0.5
            && pixel.y >= -0.5
            && pixel.x < self.width as f64 - 0.5
            && pixel.y < self.height as f64 - 0.5
    }
}

/// Full RGB sensor size of Aria Gen1 (px).
const ARIA_RGB_FULL_PX: u32 = 2880;
/// Border cropped before binning to 1408 / 704 px.
const ARIA_RGB_CROP_PX: u32 = 32;
/// Binned RGB recording sizes.
const ARIA_RGB_BINNED_PX: [u32; 2] = [1408, 704];

/// Factory image size of Aria cameras by label; the calibration JSON does not carry it.
pub fn default_image_size(label: &str) -> Option<(u32, u32)> {
    match label {
        "camera-rgb" => Some((2880, 2880)),
        "camera-slam-left" | "camera-slam-right" => Some((640, 480)),
        "camera-et-left" | "camera-et-right" => Some((320, 240)),
        _ => None,
    }
}

#[derive(Debug, Deserialize)]
struct JsonProjection {
    #[serde(rename = "Name")]
    name: String,
    #[serde(rename = "Params")]
    params: Vec<f64>,
}

#[derive(Debug, Deserialize)]
struct JsonPose {
    #[serde(rename = "Translation")]
    translation: [f64; 3],
    /// Aria writes `[w, [x, y, z]]`.
    #[serde(rename = "UnitQuaternion")]
    unit_quaternion: (f64, [f64; 3]),
}

#[derive(Debug, Deserialize)]
struct JsonCamera {
    #[serde(rename = "Label")]
    label: String,
    #[serde(rename = "Projection")]
    projection: JsonProjection,
    #[serde(rename = "T_Device_Camera")]
    t_device_camera: JsonPose,
}

#[derive(Debug, Deserialize)]
struct JsonDeviceCalibration {
    #[serde(rename = "CameraCalibrations")]
    cameras: Vec<JsonCamera>,
}

fn pose_from_json(pose: &JsonPose) -> Result<Isometry3<f64>, DataError> {
    let (w, [x, y, z]) = pose.unit_quaternion;
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
        return Err(DataError::Calibration(format!(
            "T_Device_Camera quaternion is not unit (norm {norm})"
        )));
    }
    let [tx, ty, tz] = pose.translation;
    Ok(Isometry3::from_parts(
        Translation3::new(tx, ty, tz),
        UnitQuaternion::from_quaternion(q),
    ))
}

/// Finds camera `label` in one calibration JSON object (device calibration or one line of
/// `online_calibration.jsonl`); the image size defaults to the camera's factory size.
pub fn camera_from_json_str(json: &str, label: &str) -> Result<CameraCalibration, DataError> {
    let device: JsonDeviceCalibration = serde_json::from_str(json)
        .map_err(|e| DataError::Calibration(format!("calibration JSON: {e}")))?;
    let camera = device
        .cameras
        .iter()
        .find(|c| c.label == label)
        .ok_or_else(|| {
            let labels: Vec<&str> = device.cameras.iter().map(|c| c.label.as_str()).collect();
            DataError::Calibration(format!(
                "no camera '{label}' in calibration (has {labels:?})"
            ))
        })?;
    if camera.projection.name != FISHEYE624_MODEL_NAME {
        return Err(DataError::Calibration(format!(
            "camera '{label}' uses projection '{}', only {FISHEYE624_MODEL_NAME} is supported",
            camera.projection.name
        )));
    }
    let (width, height) = default_image_size(label).ok_or_else(|| {
        DataError::Calibration(format!(
            "unknown image size for camera '{label}'; rescale with an explicit size"
        ))
    })?;
    Ok(CameraCalibration {
        label: label.to_string(),
        model: Fisheye624::from_params(&camera.projection.params)?,
        width,
        height,
        t_device_camera: pose_from_json(&camera.t_device_camera)?,
    })
}

/// Reads camera `label` from a device calibration JSON file, or from the first line of an MPS
/// `online_calibration.jsonl` (a `.jsonl` file: one calibration per line; the first is used).
pub fn read_camera_calibration(path: &Path, label: &str) -> Result<CameraCalibration, DataError> {
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let is_lines = path.extension().is_some_and(|e| e == "jsonl");
    let json = if is_lines {
        text.lines()
            .find(|l| !l.trim().is_empty())
            .ok_or_else(|| DataError::Parse {
                file: path.to_path_buf(),
                line: 1,
                column: None,
                message: "empty calibration file".into(),
            })?
    } else {
        text.as_str()
    };
    camera_from_json_str(json, label).map_err(|e| DataError::Parse {
        file: path.to_path_buf(),
        line: 1,
        column: None,
        message: e.to_string(),
    })
}

/// Reads `T_Device_CPF` (pose of the central pupil frame, in which MPS writes eye gaze) from a calibration
/// JSON: a top-level `"T_Device_CPF": {"Translation": [...], "UnitQuaternion": [w, [x, y, z]]}`, as the
/// frame-decoding helper writes it from projectaria-tools' `get_transform_device_cpf()`.
pub fn read_t_device_cpf(path: &Path) -> Result<Isometry3<f64>, DataError> {
    #[derive(Deserialize)]
    struct WithCpf {
        #[serde(rename = "T_Device_CPF")]
        t_device_cpf: Option<JsonPose>,
    }
    let text = std::fs::read_to_string(path).map_err(|e| DataError::io(path, e))?;
    let json = text
        .lines()
        .find(|l| !l.trim().is_empty())
        .filter(|_| path.extension().is_some_and(|e| e == "jsonl"))
        .unwrap_or(&text);
    let parsed: WithCpf =
        serde_json::from_str(json).map_err(|e| DataError::parse(path, 1, None, e.to_string()))?;
    let pose = parsed.t_device_cpf.ok_or_else(|| {
        DataError::parse(
            path,
            1,
            Some("T_Device_CPF"),
            "missing; the decode helper writes it (projectaria-tools get_transform_device_cpf)",
        )
    })?;
    pose_from_json(&pose)
        .map_err(|e| DataError::parse(path, 1, Some("T_Device_CPF"), e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A calibration of the shape of an Aria RGB camera at 1408 px (values of the usual magnitude).
    pub(crate) fn sample_model() -> Fisheye624 {
        Fisheye624::from_params(&[
            610.9, 715.1, 716.6, 0.3958, -0.3556, -0.2226, 1.4507, -1.6972, 0.6125, 5.6e-4,
            -2.2e-4, -3.9e-4, 2.5e-4, 6.0e-4, -1.0e-4,
        ])
        .unwrap()
    }

    #[test]
    fn unproject_inverts_project_across_the_field_of_view() {
        let model = sample_model();
        let max_angle = 55f64.to_radians();
        for i in 0..50 {
            for j in 0..50 {
                let polar = max_angle * i as f64 / 49.0;
                let azimuth = std::f64::consts::TAU * j as f64 / 50.0;
                let ray = Vector3::new(
                    polar.sin() * azimuth.cos(),
                    polar.sin() * azimuth.sin(),
                    polar.cos(),
                );
                let pixel = model.project(&(ray * 3.0)).unwrap();
                let back = model.unproject(&pixel).unwrap();
                let error = (back.normalize() - ray).norm();
                assert!(error < 1e-12, "ray error {error} at polar {polar}");
            }
        }
    }

    #[test]
    fn project_rejects_points_behind() {
        assert!(sample_model()
            .project(&Vector3::new(0.1, 0.0, -1.0))
            .is_none());
    }

    #[test]
    fn params_round_trip_and_bad_counts_are_refused() {
        let model = sample_model();
        assert_eq!(Fisheye624::from_params(&model.params()).unwrap(), model);
        let err = Fisheye624::from_params(&[1.0; 14]).unwrap_err().to_string();
        assert!(err.contains("got 14"), "{err}");
    }

    #[test]
    fn reads_device_calibration_json() {
        let json = r#"{"CameraCalibrations":[{"Label":"camera-rgb","Projection":{"Name":"FisheyeRadTanThinPrism",
            "Params":[1221.8,1430.2,1433.2,0.3958,-0.3556,-0.2226,1.4507,-1.6972,0.6125,5.6e-4,-2.2e-4,-3.9e-4,2.5e-4,6.0e-4,-1.0e-4]},
            "T_Device_Camera":{"Translation":[-0.004,-0.012,-0.005],"UnitQuaternion":[0.94,[0.33,0.02,0.01]]}}]}"#;
        let err = camera_from_json_str(json, "camera-rgb")
            .unwrap_err()
            .to_string();
        assert!(err.contains("not unit"), "{err}");
        let json = json.replace("[0.94,[0.33,0.02,0.01]]", "[0.9426,[0.3336,0.0121,0.0054]]");
        let cam = camera_from_json_str(&json, "camera-rgb").unwrap();
        assert_eq!((cam.width, cam.height), (2880, 2880));
        let small = cam.rescaled_to(1408, 1408).unwrap();
        assert!((small.model.fx - 1221.8 * 1408.0 / 2816.0).abs() < 1e-9);
        assert!((small.model.cx - ((1430.2 - 32.0 + 0.5) * 0.5 - 0.5)).abs() < 1e-9);
        assert!(camera_from_json_str(&json, "camera-slam-left")
            .unwrap_err()
            .to_string()
            .contains("no camera"));
    }
}
