//! The LoFTR-style ONNX correspondence backend. I/O contract (README.md):
//! inputs `image0` (navigation) and `image1` (reach), float32 `[1, 1, H, W]`, grey in [0, 1]
//! (both resized to the model's H x W, or `transfer.onnx.input_width/height` when dynamic);
//! outputs `keypoints0` and `keypoints1` float32 `[N, 2]` (x, y in model-input pixels of each
//! image) and `confidence` float32 `[N]` in [0, 1]. A leading batch axis of 1 is accepted too.

use std::path::{Path, PathBuf};

use ndarray::{Array4, ArrayViewD};
use opencv::core::{Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;
use ort::session::Session;
use ort::value::{Tensor, TensorElementType, ValueType};

use crate::params::TransferParams;
use crate::transfer::{Correspondence, GreyImage, Matcher, TransferError};

pub const INPUT_NAV: &str = "image0";
pub const INPUT_REACH: &str = "image1";
pub const OUTPUT_NAV_POINTS: &str = "keypoints0";
pub const OUTPUT_REACH_POINTS: &str = "keypoints1";
pub const OUTPUT_CONFIDENCE: &str = "confidence";

fn ort_err(e: impl std::fmt::Display) -> TransferError {
    TransferError::Onnx(e.to_string())
}

/// Loads ONNX Runtime once per process (one environment per process).
fn load_runtime(library: Option<&Path>) -> Result<ort::environment::Environment, TransferError> {
    static LOADED: std::sync::OnceLock<Result<ort::environment::Environment, String>> =
        std::sync::OnceLock::new();
    LOADED
        .get_or_init(|| {
            let path = match library {
                Some(p) => p.to_path_buf(),
                None => std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).ok_or_else(|| {
                    "no ONNX Runtime library: set transfer.onnx.runtime_library or ORT_DYLIB_PATH".to_string()
                })?,
            };
            if !path.is_file() {
                return Err(format!("ONNX Runtime library {} does not exist", path.display()));
            }
            let builder = ort::init_from(&path).map_err(|e| format!("loading {}: {e}", path.display()))?;
            builder.with_name("arbiter").build().map_err(|e| format!("ONNX Runtime environment: {e}"))
        })
        .clone()
        .map_err(TransferError::Onnx)
}

pub struct OnnxMatcher {
    session: Session,
    width: i32,
    height: i32,
    min_confidence: f32,
}

impl OnnxMatcher {
    pub fn new(params: &TransferParams) -> Result<Self, TransferError> {
        let library = (!params.onnx_runtime_library.is_empty())
            .then(|| PathBuf::from(&params.onnx_runtime_library));
        let environment = load_runtime(library.as_deref())?;
        let model = Path::new(&params.onnx_model_path);
        if !model.is_file() {
            return Err(TransferError::BadModel(format!(
                "model {} does not exist",
                model.display()
            )));
        }
        let session = Session::builder(&environment)
            .map_err(ort_err)?
            .with_intra_threads(params.onnx_threads.max(1) as usize)
            .map_err(ort_err)?
            .commit_from_file(model)
            .map_err(|e| TransferError::BadModel(format!("{}: {e}", model.display())))?;
        let mut size: Option<(i64, i64)> = None;
        for name in [INPUT_NAV, INPUT_REACH] {
            let outlet = session
                .inputs()
                .iter()
                .find(|o| o.name() == name)
                .ok_or_else(|| TransferError::BadModel(format!("model has no input `{name}`")))?;
            let shape = match outlet.dtype() {
                ValueType::Tensor {
                    ty: TensorElementType::Float32,
                    shape,
                    ..
                } => shape.to_vec(),
                other => {
                    return Err(TransferError::BadModel(format!(
                        "input `{name}` must be a float32 tensor, is {other:?}"
                    )))
                }
            };
            if shape.len() != 4 || (shape[1] != 1 && shape[1] != -1) {
                return Err(TransferError::BadModel(format!(
                    "input `{name}` must be [1, 1, H, W], is {shape:?}"
                )));
            }
            let this = (shape[3], shape[2]);
            if let Some(other) = size {
                if other != this {
                    return Err(TransferError::BadModel(
                        "inputs image0 and image1 differ in size".into(),
                    ));
                }
            }
            size = Some(this);
        }
        for name in [OUTPUT_NAV_POINTS, OUTPUT_REACH_POINTS, OUTPUT_CONFIDENCE] {
            if !session.outputs().iter().any(|o| o.name() == name) {
                return Err(TransferError::BadModel(format!(
                    "model has no output `{name}`"
                )));
            }
        }
        let (w, h) = size.unwrap_or((-1, -1));
        let width = if w > 0 {
            w as i32
        } else {
            params.onnx_input_width as i32
        };
        let height = if h > 0 {
            h as i32
        } else {
            params.onnx_input_height as i32
        };
        Ok(OnnxMatcher {
            session,
            width,
            height,
            min_confidence: params.onnx_min_confidence as f32,
        })
    }

    /// The image resized to the model input, as [1, 1, H, W] in [0, 1], and the scale (model / image).
    fn input(&self, image: &GreyImage) -> Result<(Array4<f32>, f64, f64), TransferError> {
        let src = image.to_mat()?;
        let mut resized = Mat::default();
        imgproc::resize(
            &src,
            &mut resized,
            Size::new(self.width, self.height),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        let bytes = resized.data_bytes()?;
        let data: Vec<f32> = bytes.iter().map(|&b| f32::from(b) / 255.0).collect();
        let array = Array4::from_shape_vec((1, 1, self.height as usize, self.width as usize), data)
            .map_err(ort_err)?;
        Ok((
            array,
            f64::from(self.width) / f64::from(image.width),
            f64::from(self.height) / f64::from(image.height),
        ))
    }
}

/// The rows of an `[N, 2]` (or `[1, N, 2]`) array.
fn points(a: &ArrayViewD<f32>, name: &str) -> Result<Vec<(f64, f64)>, TransferError> {
    let shape = a.shape();
    let n = match shape {
        [n, 2] | [1, n, 2] => *n,
        _ => {
            return Err(TransferError::BadModel(format!(
                "output `{name}` must be [N, 2], is {shape:?}"
            )))
        }
    };
    let flat: Vec<f32> = a.iter().copied().collect();
    Ok((0..n)
        .map(|i| (f64::from(flat[2 * i]), f64::from(flat[2 * i + 1])))
        .collect())
}

impl Matcher for OnnxMatcher {
    fn name(&self) -> &'static str {
        "onnx"
    }

    fn correspondences(
        &mut self,
        nav: &GreyImage,
        _near: (f64, f64),
        _radius_px: f64,
        reach: &GreyImage,
    ) -> Result<Vec<Correspondence>, TransferError> {
        let (a, sx0, sy0) = self.input(nav)?;
        let (b, sx1, sy1) = self.input(reach)?;
        let outputs = self
            .session
            .run(ort::inputs![
                INPUT_NAV => Tensor::from_array(a).map_err(ort_err)?,
                INPUT_REACH => Tensor::from_array(b).map_err(ort_err)?
            ])
            .map_err(ort_err)?;
        let k0 = outputs[OUTPUT_NAV_POINTS]
            .try_extract_array::<f32>()
            .map_err(ort_err)?;
        let k1 = outputs[OUTPUT_REACH_POINTS]
            .try_extract_array::<f32>()
            .map_err(ort_err)?;
        let conf = outputs[OUTPUT_CONFIDENCE]
            .try_extract_array::<f32>()
            .map_err(ort_err)?;
        let (p0, p1) = (
            points(&k0, OUTPUT_NAV_POINTS)?,
            points(&k1, OUTPUT_REACH_POINTS)?,
        );
        let c: Vec<f32> = conf.iter().copied().collect();
        if p0.len() != p1.len() || c.len() != p0.len() {
            return Err(TransferError::BadModel(format!(
                "keypoints0 ({}), keypoints1 ({}) and confidence ({}) differ in length",
                p0.len(),
                p1.len(),
                c.len()
            )));
        }
        // Half-pixel-centre mapping back to image pixels, the convention of cv::resize.
        let back =
            |p: (f64, f64), sx: f64, sy: f64| ((p.0 + 0.5) / sx - 0.5, (p.1 + 0.5) / sy - 0.5);
        Ok(p0
            .into_iter()
            .zip(p1)
            .zip(c)
            .filter(|((a, b), c)| {
                c.is_finite()
                    && *c >= self.min_confidence
                    && a.0.is_finite()
                    && a.1.is_finite()
                    && b.0.is_finite()
                    && b.1.is_finite()
            })
            .map(|((a, b), c)| Correspondence {
                nav: back(a, sx0, sy0),
                reach: back(b, sx1, sy1),
                confidence: c.clamp(0.0, 1.0),
            })
            .collect())
    }
}
