//! The `onnx` backend: the paper's navigation model (image features, goal, transformer decoder)
//! exported to the navigation ONNX contract v1 (README.md, "ONNX contract").
//!
//! - [`preprocess_image`]: rgb8 of any size → `image` [1, 3, 168, 224] (OpenCV INTER_LINEAR on the
//!   8-bit image, then /255 and ImageNet mean/std, NCHW).
//! - [`normalize_goal`]: the goal pixel of the original image → `goal` [1, 2] in [-1, 1].
//! - [`pose_from_row`]: one output row [tx, ty, tz, r00, r10, r20, r01, r11, r21] → an isometry
//!   (6D rotation orthonormalised by Gram–Schmidt).
//! - [`compose`]: C_{t+k} = C_t · D_1 ⋯ D_k.
//! - [`OnnxNavigator`]: loads a model, checks its I/O against the contract and predicts.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Size, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;
use ort::session::Session;
use ort::value::{Tensor, ValueType};

/// Version of the contract this module implements (ONNX metadata `head_nav_contract`).
pub const CONTRACT_VERSION: &str = "1";
pub const METADATA_KEY: &str = "head_nav_contract";
pub const INPUT_IMAGE: &str = "image";
pub const INPUT_GOAL: &str = "goal";
pub const OUTPUT_POSES: &str = "relative_poses";
/// Model input size: 16 × 12 patches of 14 px (DINOv2 ViT-S/14), 4:3.
pub const INPUT_WIDTH: i32 = 224;
pub const INPUT_HEIGHT: i32 = 168;
/// Future poses per prediction (T).
pub const HORIZON: usize = 10;
/// Numbers per pose: translation (3) and the first two rotation columns (6).
pub const POSE_DIM: usize = 9;
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// A 6D rotation whose columns are shorter than this (or parallel) is not a rotation.
const MIN_COLUMN_NORM: f64 = 1e-6;

#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    #[error("ONNX Runtime: {0}")]
    Runtime(String),
    #[error("model {path}: {reason}")]
    BadModel { path: String, reason: String },
    #[error("image: {0}")]
    BadImage(String),
    #[error("goal pixel ({0}, {1}) is not finite")]
    BadGoal(f64, f64),
    #[error("output row {step} is not a pose: {reason}")]
    BadOutput { step: usize, reason: String },
}

impl From<opencv::Error> for OnnxError {
    fn from(e: opencv::Error) -> Self {
        OnnxError::BadImage(e.to_string())
    }
}

/// rgb8 pixels (`width` × `height`, rows of `width * 3` bytes) → the contract's `image` tensor data,
/// CHW float32, 3 × 168 × 224.
pub fn preprocess_image(rgb: &[u8], width: u32, height: u32) -> Result<Vec<f32>, OnnxError> {
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 || rgb.len() != w * h * 3 {
        return Err(OnnxError::BadImage(format!(
            "{} bytes for a {width}x{height} rgb8 image (expected {})",
            rgb.len(),
            w * h * 3
        )));
    }
    // A view of the caller's buffer (no copy): h rows of w·3 bytes, seen as 3 channels.
    let flat = Mat::new_rows_cols_with_data(h as i32, (w * 3) as i32, rgb)?;
    let src = flat.reshape(3, h as i32)?;
    debug_assert_eq!(src.typ(), CV_8UC3);
    let mut small = Mat::default();
    imgproc::resize(
        &src,
        &mut small,
        Size::new(INPUT_WIDTH, INPUT_HEIGHT),
        0.0,
        0.0,
        imgproc::INTER_LINEAR,
    )?;
    let bytes = small.data_bytes()?;
    let plane = (INPUT_WIDTH * INPUT_HEIGHT) as usize;
    let mut chw = vec![0.0f32; 3 * plane];
    for (i, px) in bytes.chunks_exact(3).enumerate() {
        for c in 0..3 {
            chw[c * plane + i] = (f32::from(px[c]) / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        }
    }
    Ok(chw)
}

/// The goal pixel (u right, v down, in the original image) → [-1, 1]²: gx = 2u/w − 1, gy = 2v/h − 1.
pub fn normalize_goal(u: f64, v: f64, width: u32, height: u32) -> [f32; 2] {
    [
        (2.0 * u / f64::from(width) - 1.0) as f32,
        (2.0 * v / f64::from(height) - 1.0) as f32,
    ]
}

/// One output row → the pose of step k in step k−1's `nav_camera_link` frame.
pub fn pose_from_row(row: &[f32; POSE_DIM]) -> Result<Isometry3<f64>, String> {
    let v: Vec<f64> = row.iter().map(|&x| f64::from(x)).collect();
    if v.iter().any(|x| !x.is_finite()) {
        return Err("non-finite value".into());
    }
    let a1 = Vector3::new(v[3], v[4], v[5]);
    let a2 = Vector3::new(v[6], v[7], v[8]);
    if a1.norm() < MIN_COLUMN_NORM {
        return Err("first rotation column is zero".into());
    }
    let c1 = a1.normalize();
    let ortho = a2 - c1 * c1.dot(&a2);
    if ortho.norm() < MIN_COLUMN_NORM {
        return Err("rotation columns are parallel".into());
    }
    let c2 = ortho.normalize();
    let c3 = c1.cross(&c2);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[c1, c2, c3]));
    Ok(Isometry3::from_parts(
        Translation3::new(v[0], v[1], v[2]),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// C_{t+k} = C_t · D_1 ⋯ D_k for k = 1..T.
pub fn compose(current: &Isometry3<f64>, relative: &[Isometry3<f64>]) -> Vec<Isometry3<f64>> {
    let mut pose = *current;
    relative
        .iter()
        .map(|d| {
            pose *= d;
            pose
        })
        .collect()
}

/// One prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct Prediction {
    /// The model's output as it came, T × 9.
    pub raw: Vec<[f32; POSE_DIM]>,
    /// Each pose relative to the previous one (`nav_camera_link`).
    pub relative: Vec<Isometry3<f64>>,
    /// The poses composed from the current camera (identity): C_t⁻¹ C_{t+k}.
    pub poses: Vec<Isometry3<f64>>,
}

impl Prediction {
    /// The future camera poses in world for the current camera pose `camera_in_world`.
    pub fn in_world(&self, camera_in_world: &Isometry3<f64>) -> Vec<Isometry3<f64>> {
        self.poses.iter().map(|p| camera_in_world * p).collect()
    }
}

/// Loads ONNX Runtime once per process (ort allows one environment per process).
fn load_runtime(library: Option<&Path>) -> Result<ort::environment::Environment, OnnxError> {
    static LOADED: std::sync::OnceLock<Result<ort::environment::Environment, String>> =
        std::sync::OnceLock::new();
    LOADED
        .get_or_init(|| {
            let path = match library {
                Some(p) => p.to_path_buf(),
                None => std::env::var_os("ORT_DYLIB_PATH")
                    .map(PathBuf::from)
                    .ok_or_else(|| {
                        "no ONNX Runtime library: set ort_library or ORT_DYLIB_PATH (source .venv/head.env)"
                            .to_string()
                    })?,
            };
            if !path.is_file() {
                return Err(format!(
                    "ONNX Runtime library {} does not exist",
                    path.display()
                ));
            }
            let builder =
                ort::init_from(&path).map_err(|e| format!("loading {}: {e}", path.display()))?;
            builder
                .with_name("navigation")
                .build()
                .map_err(|e| format!("ONNX Runtime environment: {e}"))
        })
        .clone()
        .map_err(OnnxError::Runtime)
}

/// The navigation model behind the contract.
pub struct OnnxNavigator {
    session: Session,
    path: PathBuf,
}

impl OnnxNavigator {
    /// Loads `path` with `threads` intra-op threads and checks its inputs and outputs.
    /// `runtime_library`: libonnxruntime.so, `None` = `ORT_DYLIB_PATH`.
    pub fn load(
        path: &Path,
        threads: usize,
        runtime_library: Option<&Path>,
    ) -> Result<Self, OnnxError> {
        let bad = |reason: String| OnnxError::BadModel {
            path: path.display().to_string(),
            reason,
        };
        if !path.is_file() {
            return Err(bad("does not exist".into()));
        }
        let environment = load_runtime(runtime_library)?;
        let session = Session::builder(&environment)
            .map_err(|e| OnnxError::Runtime(e.to_string()))?
            .with_intra_threads(threads.max(1))
            .map_err(|e| OnnxError::Runtime(e.to_string()))?
            .commit_from_file(path)
            .map_err(|e| bad(e.to_string()))?;
        let float_shape = |name: &str, inputs: bool| -> Result<Vec<i64>, OnnxError> {
            let outlets = if inputs {
                session.inputs()
            } else {
                session.outputs()
            };
            let outlet = outlets.iter().find(|o| o.name() == name).ok_or_else(|| {
                bad(format!(
                    "has no {} `{name}` (contract v{CONTRACT_VERSION})",
                    if inputs { "input" } else { "output" }
                ))
            })?;
            match outlet.dtype() {
                ValueType::Tensor {
                    ty: ort::value::TensorElementType::Float32,
                    shape,
                    ..
                } => Ok(shape.to_vec()),
                other => Err(bad(format!(
                    "`{name}` must be a float32 tensor, is {other:?}"
                ))),
            }
        };
        // A dimension matches when it is the contract's size or dynamic (-1).
        let matches = |shape: &[i64], expected: &[i64]| {
            shape.len() == expected.len()
                && shape.iter().zip(expected).all(|(&d, &e)| d == e || d < 0)
        };
        let image = float_shape(INPUT_IMAGE, true)?;
        let image_expected = [1, 3, i64::from(INPUT_HEIGHT), i64::from(INPUT_WIDTH)];
        if !matches(&image, &image_expected) {
            return Err(bad(format!(
                "input `image` must be {image_expected:?}, is {image:?}"
            )));
        }
        let goal = float_shape(INPUT_GOAL, true)?;
        if !matches(&goal, &[1, 2]) {
            return Err(bad(format!("input `goal` must be [1, 2], is {goal:?}")));
        }
        let out = float_shape(OUTPUT_POSES, false)?;
        let out_expected = [1, HORIZON as i64, POSE_DIM as i64];
        if !matches(&out, &out_expected) {
            return Err(bad(format!(
                "output `relative_poses` must be {out_expected:?}, is {out:?}"
            )));
        }
        if let Ok(metadata) = session.metadata() {
            if let Some(version) = metadata.custom(METADATA_KEY) {
                if version != CONTRACT_VERSION {
                    return Err(bad(format!(
                        "metadata {METADATA_KEY} = {version:?}, this node implements {CONTRACT_VERSION:?}"
                    )));
                }
            }
        }
        Ok(OnnxNavigator {
            session,
            path: path.to_path_buf(),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs the model on already preprocessed inputs; returns the raw T × 9 output.
    pub fn run(
        &mut self,
        image_chw: Vec<f32>,
        goal: [f32; 2],
    ) -> Result<Vec<[f32; POSE_DIM]>, OnnxError> {
        let rt = |e: ort::Error| OnnxError::Runtime(e.to_string());
        let shape = [1usize, 3, INPUT_HEIGHT as usize, INPUT_WIDTH as usize];
        let image = Tensor::from_array((shape, image_chw)).map_err(rt)?;
        let goal = Tensor::from_array(([1usize, 2], goal.to_vec())).map_err(rt)?;
        let outputs = self
            .session
            .run(ort::inputs![INPUT_IMAGE => image, INPUT_GOAL => goal])
            .map_err(rt)?;
        let out = outputs[OUTPUT_POSES]
            .try_extract_array::<f32>()
            .map_err(rt)?;
        if out.shape() != [1, HORIZON, POSE_DIM] {
            return Err(OnnxError::BadModel {
                path: self.path.display().to_string(),
                reason: format!(
                    "output `relative_poses` came as {:?}, expected [1, {HORIZON}, {POSE_DIM}]",
                    out.shape()
                ),
            });
        }
        Ok((0..HORIZON)
            .map(|k| std::array::from_fn(|j| out[[0, k, j]]))
            .collect())
    }

    /// Predicts the T future camera poses for an rgb8 image and the goal pixel in it.
    pub fn predict(
        &mut self,
        rgb: &[u8],
        width: u32,
        height: u32,
        goal_px: (f64, f64),
    ) -> Result<Prediction, OnnxError> {
        if !(goal_px.0.is_finite() && goal_px.1.is_finite()) {
            return Err(OnnxError::BadGoal(goal_px.0, goal_px.1));
        }
        let image = preprocess_image(rgb, width, height)?;
        let goal = normalize_goal(goal_px.0, goal_px.1, width, height);
        let raw = self.run(image, goal)?;
        prediction_from_raw(raw)
    }
}

/// Orthonormalises and composes a raw T × 9 output.
pub fn prediction_from_raw(raw: Vec<[f32; POSE_DIM]>) -> Result<Prediction, OnnxError> {
    let relative = raw
        .iter()
        .enumerate()
        .map(|(step, row)| {
            pose_from_row(row).map_err(|reason| OnnxError::BadOutput { step, reason })
        })
        .collect::<Result<Vec<_>, _>>()?;
    let poses = compose(&Isometry3::identity(), &relative);
    Ok(Prediction {
        raw,
        relative,
        poses,
    })
}

/// Reads an image file (PNG, JPEG, ...) as rgb8: (pixels, width, height).
pub fn read_rgb8(path: &Path) -> Result<(Vec<u8>, u32, u32), OnnxError> {
    let bgr = opencv::imgcodecs::imread(path, opencv::imgcodecs::IMREAD_COLOR)?;
    if bgr.empty() {
        return Err(OnnxError::BadImage(format!(
            "cannot read {}",
            path.display()
        )));
    }
    let mut rgb = Mat::default();
    imgproc::cvt_color_def(&bgr, &mut rgb, imgproc::COLOR_BGR2RGB)?;
    let (w, h) = (rgb.cols() as u32, rgb.rows() as u32);
    let data = if rgb.is_continuous() {
        rgb.data_bytes()?.to_vec()
    } else {
        rgb.try_clone()?.data_bytes()?.to_vec()
    };
    Ok((data, w, h))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row_of(pose: &Isometry3<f64>) -> [f32; POSE_DIM] {
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = pose.translation.vector;
        [
            t.x as f32,
            t.y as f32,
            t.z as f32,
            m[(0, 0)] as f32,
            m[(1, 0)] as f32,
            m[(2, 0)] as f32,
            m[(0, 1)] as f32,
            m[(1, 1)] as f32,
            m[(2, 1)] as f32,
        ]
    }

    #[test]
    fn six_d_rows_round_trip_and_are_orthonormalised() {
        let pose = Isometry3::from_parts(
            Translation3::new(0.2, -0.05, 0.01),
            UnitQuaternion::from_euler_angles(0.05, -0.1, 0.3),
        );
        let back = pose_from_row(&row_of(&pose)).unwrap();
        assert!((back.translation.vector - pose.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&pose.rotation) < 1e-6);
        // Scaled, non-orthogonal columns: c1 keeps a1's direction, c2 lies in the a1-a2 plane.
        let skewed = [0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 1.0, 3.0, 0.0];
        let r = pose_from_row(&skewed).unwrap().rotation;
        assert!((r * Vector3::x() - Vector3::x()).norm() < 1e-9);
        assert!((r * Vector3::y() - Vector3::y()).norm() < 1e-9);
        assert!((r * Vector3::z() - Vector3::z()).norm() < 1e-9);
        assert!(pose_from_row(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 2.0, 0.0, 0.0]).is_err());
        assert!(pose_from_row(&[f32::NAN, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).is_err());
    }

    #[test]
    fn composition_right_multiplies_in_the_previous_frame() {
        // Each step: 1 m forward, then turn 90° left. Four steps close a square.
        let d = Isometry3::from_parts(
            Translation3::new(1.0, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let poses = compose(&Isometry3::identity(), &[d; 4]);
        let p: Vec<_> = poses.iter().map(|q| q.translation.vector).collect();
        assert!((p[0] - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        assert!((p[1] - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((p[2] - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!(p[3].norm() < 1e-12);
    }

    #[test]
    fn preprocessing_resizes_normalises_and_keeps_rgb_order() {
        // A uniform colour stays uniform through any resize: check values and channel order.
        let (w, h) = (64u32, 48u32);
        let rgb: Vec<u8> = (0..w * h).flat_map(|_| [255u8, 0, 128]).collect();
        let chw = preprocess_image(&rgb, w, h).unwrap();
        let plane = (INPUT_WIDTH * INPUT_HEIGHT) as usize;
        assert_eq!(chw.len(), 3 * plane);
        let expect = |c: usize, v: f32| (v / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
        assert!((chw[0] - expect(0, 255.0)).abs() < 1e-6);
        assert!((chw[plane + 100] - expect(1, 0.0)).abs() < 1e-6);
        assert!((chw[2 * plane + plane - 1] - expect(2, 128.0)).abs() < 1e-6);
        // Left half white, right half black: the model's left columns are white (no transposition).
        let split: Vec<u8> = (0..h)
            .flat_map(|_| (0..w).flat_map(|u| if u < w / 2 { [255u8; 3] } else { [0u8; 3] }))
            .collect();
        let chw = preprocess_image(&split, w, h).unwrap();
        let (iw, ih) = (INPUT_WIDTH as usize, INPUT_HEIGHT as usize);
        assert!((chw[(ih / 2) * iw + 10] - expect(0, 255.0)).abs() < 1e-6);
        assert!((chw[(ih / 2) * iw + iw - 10] - expect(0, 0.0)).abs() < 1e-6);
        assert!(preprocess_image(&rgb[1..], w, h).is_err());
        assert_eq!(normalize_goal(0.0, 480.0, 640, 480), [-1.0, 1.0]);
        assert_eq!(normalize_goal(320.0, 240.0, 640, 480), [0.0, 0.0]);
    }
}
