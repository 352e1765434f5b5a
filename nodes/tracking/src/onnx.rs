//! CoTracker3-online-style ONNX backend: a sliding window of frames plus query points in, tracks
//! and visibility out. The I/O contract (names, shapes, dtypes, normalisation) is in README.md.
//!
//! Online use: on every new frame the model sees the last `window_len` kept frames (the newest
//! last) and one query `(t, x, y)` at the track's anchor frame inside the window; its output for the
//! last time step is the estimate for the new frame. When the anchor frame would slide out of the
//! window, the anchor moves to the oldest frame in the window where the track was visible (or the
//! oldest frame at its last estimate when it was never visible there).

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};

use ndarray::{Array, ArrayViewD, Ix5};
use opencv::core::{Mat, Size, CV_32F};
use opencv::imgproc;
use opencv::prelude::*;
use ort::session::Session;
use ort::value::{Tensor, ValueType};

use crate::{Backend, Estimate, History, PixelPoint, TrackError};

/// Input and output names of the contract.
pub const INPUT_VIDEO: &str = "video";
pub const INPUT_QUERIES: &str = "queries";
pub const OUTPUT_TRACKS: &str = "tracks";
pub const OUTPUT_VISIBILITY: &str = "visibility";
pub const OUTPUT_CONFIDENCE: &str = "confidence";

/// Settings of the ONNX backend.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxConfig {
    pub model_path: PathBuf,
    /// libonnxruntime.so; `None` = the `ORT_DYLIB_PATH` environment variable.
    pub runtime_library: Option<PathBuf>,
    /// Frames per window when the model's time axis is dynamic (a static one wins).
    pub window_len: usize,
    /// Model input size (width, height) when the model's spatial axes are dynamic.
    pub input_size: (i32, i32),
    /// Visibility probability at or above which a point is reported visible.
    pub visibility_threshold: f32,
    /// ONNX Runtime intra-op threads.
    pub threads: usize,
}

impl Default for OnnxConfig {
    fn default() -> Self {
        Self {
            model_path: PathBuf::new(),
            runtime_library: None,
            window_len: 16,
            input_size: (512, 384),
            visibility_threshold: 0.5,
            threads: 1,
        }
    }
}

fn ort_err(e: impl std::fmt::Display) -> TrackError {
    TrackError::Onnx(e.to_string())
}

struct Anchor {
    seq: u64,
    point: PixelPoint,
}

/// The ONNX backend.
pub struct OnnxBackend {
    session: Session,
    config: OnnxConfig,
    /// Model-side time steps (static) or `None` (dynamic: up to `window_len`).
    static_window: Option<usize>,
    model_w: i32,
    model_h: i32,
    has_confidence: bool,
    anchor: Option<Anchor>,
    estimates: HashMap<u64, Estimate>,
    /// Resized float CHW copies of frames, keyed by seq.
    resized: VecDeque<(u64, Vec<f32>)>,
}

/// Loads ONNX Runtime once per process (one environment is allowed per process).
fn load_runtime(library: Option<&Path>) -> Result<ort::environment::Environment, TrackError> {
    static LOADED: std::sync::OnceLock<Result<ort::environment::Environment, String>> =
        std::sync::OnceLock::new();
    LOADED
        .get_or_init(|| {
            let path = match library {
                Some(p) => p.to_path_buf(),
                None => std::env::var_os("ORT_DYLIB_PATH").map(PathBuf::from).ok_or_else(|| {
                    "no ONNX Runtime library: set the runtime library parameter or ORT_DYLIB_PATH".to_string()
                })?,
            };
            if !path.is_file() {
                return Err(format!("ONNX Runtime library {} does not exist", path.display()));
            }
            let builder = ort::init_from(&path).map_err(|e| format!("loading {}: {e}", path.display()))?;
            builder.with_name("tracking").build().map_err(|e| format!("ONNX Runtime environment: {e}"))
        })
        .clone()
        .map_err(TrackError::Onnx)
}

impl OnnxBackend {
    /// Loads the model and checks its inputs and outputs against the contract.
    pub fn new(config: OnnxConfig) -> Result<Self, TrackError> {
        if config.window_len < 2 {
            return Err(TrackError::BadModel(format!(
                "window_len must be >= 2, got {}",
                config.window_len
            )));
        }
        if !(0.0..=1.0).contains(&config.visibility_threshold) {
            return Err(TrackError::BadModel(
                "visibility_threshold must be in [0, 1]".into(),
            ));
        }
        let environment = load_runtime(config.runtime_library.as_deref())?;
        if !config.model_path.is_file() {
            return Err(TrackError::BadModel(format!(
                "model {} does not exist",
                config.model_path.display()
            )));
        }
        let session = Session::builder(&environment)
            .map_err(ort_err)?
            .with_intra_threads(config.threads.max(1))
            .map_err(ort_err)?
            .commit_from_file(&config.model_path)
            .map_err(|e| TrackError::BadModel(format!("{}: {e}", config.model_path.display())))?;

        let input_shape = |name: &str| -> Result<Vec<i64>, TrackError> {
            let outlet = session
                .inputs()
                .iter()
                .find(|o| o.name() == name)
                .ok_or_else(|| TrackError::BadModel(format!("model has no input `{name}`")))?;
            match outlet.dtype() {
                ValueType::Tensor {
                    ty: ort::value::TensorElementType::Float32,
                    shape,
                    ..
                } => Ok(shape.to_vec()),
                other => Err(TrackError::BadModel(format!(
                    "input `{name}` must be a float32 tensor, is {other:?}"
                ))),
            }
        };
        let video = input_shape(INPUT_VIDEO)?;
        let queries = input_shape(INPUT_QUERIES)?;
        if video.len() != 5 || (video[2] != 3 && video[2] != -1) {
            return Err(TrackError::BadModel(format!(
                "input `video` must be [B, T, 3, H, W], is {video:?}"
            )));
        }
        if queries.len() != 3 || (queries[2] != 3 && queries[2] != -1) {
            return Err(TrackError::BadModel(format!(
                "input `queries` must be [B, N, 3], is {queries:?}"
            )));
        }
        for name in [OUTPUT_TRACKS, OUTPUT_VISIBILITY] {
            if !session.outputs().iter().any(|o| o.name() == name) {
                return Err(TrackError::BadModel(format!(
                    "model has no output `{name}`"
                )));
            }
        }
        let has_confidence = session
            .outputs()
            .iter()
            .any(|o| o.name() == OUTPUT_CONFIDENCE);
        let static_window = (video[1] > 0).then_some(video[1] as usize);
        let model_h = if video[3] > 0 {
            video[3] as i32
        } else {
            config.input_size.1
        };
        let model_w = if video[4] > 0 {
            video[4] as i32
        } else {
            config.input_size.0
        };
        if model_w < 8 || model_h < 8 {
            return Err(TrackError::BadModel(format!(
                "model input size {model_w}x{model_h} is too small"
            )));
        }
        Ok(Self {
            session,
            config,
            static_window,
            model_w,
            model_h,
            has_confidence,
            anchor: None,
            estimates: HashMap::new(),
            resized: VecDeque::new(),
        })
    }

    pub fn window_len(&self) -> usize {
        self.static_window.unwrap_or(self.config.window_len)
    }

    /// The model's input size (width, height).
    pub fn input_size(&self) -> (i32, i32) {
        (self.model_w, self.model_h)
    }

    fn resized(&mut self, seq: u64, rgb: &Mat) -> Result<Vec<f32>, TrackError> {
        if let Some((_, data)) = self.resized.iter().find(|(s, _)| *s == seq) {
            return Ok(data.clone());
        }
        let mut small = Mat::default();
        imgproc::resize(
            rgb,
            &mut small,
            Size::new(self.model_w, self.model_h),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        let mut small_f = Mat::default();
        small.convert_to(&mut small_f, CV_32F, 1.0, 0.0)?;
        let hwc = small_f.data_typed::<opencv::core::Vec3f>()?;
        let plane = (self.model_w * self.model_h) as usize;
        let mut chw = vec![0.0f32; 3 * plane];
        for (i, px) in hwc.iter().enumerate() {
            chw[i] = px[0];
            chw[plane + i] = px[1];
            chw[2 * plane + i] = px[2];
        }
        self.resized.push_back((seq, chw.clone()));
        while self.resized.len() > self.window_len() + 1 {
            self.resized.pop_front();
        }
        Ok(chw)
    }

    /// Runs the model on the window ending at `history[index]`; returns the estimate there.
    fn step(&mut self, history: &History, index: usize) -> Result<Estimate, TrackError> {
        let window = self.window_len();
        let first = (index + 1).saturating_sub(window);
        let newest = history.get(index).expect("index in range");
        let (w, h) = (newest.width(), newest.height());

        // Re-anchor when the anchor frame is no longer inside the window.
        let anchor = self
            .anchor
            .as_ref()
            .ok_or_else(|| TrackError::BadModel("no active track".into()))?;
        let anchor_index = match history
            .index_of_seq(anchor.seq)
            .filter(|i| *i >= first && *i < index)
        {
            Some(i) => i,
            None => {
                let candidates: Vec<usize> = (first..index).collect();
                let seqs = |i: usize| history.get(i).expect("index in range").seq;
                let pick = candidates
                    .iter()
                    .copied()
                    .find(|i| self.estimates.get(&seqs(*i)).is_some_and(|e| e.visible))
                    .or_else(|| {
                        candidates
                            .iter()
                            .copied()
                            .find(|i| self.estimates.contains_key(&seqs(*i)))
                    })
                    .ok_or_else(|| {
                        TrackError::BadModel(
                            "track history lost: no estimate inside the window".into(),
                        )
                    })?;
                let seq = seqs(pick);
                let point = self.estimates[&seq].point;
                self.anchor = Some(Anchor { seq, point });
                pick
            }
        };
        let anchor_point = self.anchor.as_ref().expect("anchor set").point;

        // Frames of the window; a static window shorter history pads by repeating the oldest frame.
        let mut frame_indices: Vec<usize> = (first..=index).collect();
        let pad = window.saturating_sub(frame_indices.len());
        if self.static_window.is_some() {
            for _ in 0..pad {
                frame_indices.insert(0, first);
            }
        }
        let t_len = frame_indices.len();
        let plane = (self.model_w * self.model_h) as usize;
        let mut video = Vec::with_capacity(t_len * 3 * plane);
        for &i in &frame_indices {
            let frame = history.get(i).expect("index in range");
            if frame.rgb.empty() {
                return Err(TrackError::BadImage("frame without an RGB copy".into()));
            }
            let data = self.resized(frame.seq, &frame.rgb)?;
            video.extend_from_slice(&data);
        }
        let video = Array::from_shape_vec(
            (1, t_len, 3, self.model_h as usize, self.model_w as usize),
            video,
        )
        .map_err(ort_err)?
        .into_dimensionality::<Ix5>()
        .map_err(ort_err)?;
        let (sx, sy) = (
            f64::from(self.model_w) / f64::from(w),
            f64::from(self.model_h) / f64::from(h),
        );
        let query_t =
            (anchor_index - first + if self.static_window.is_some() { pad } else { 0 }) as f32;
        // Half-pixel-centre mapping, the same convention as cv::resize.
        let qx = ((anchor_point.x + 0.5) * sx - 0.5) as f32;
        let qy = ((anchor_point.y + 0.5) * sy - 0.5) as f32;
        let queries = Array::from_shape_vec((1, 1, 3), vec![query_t, qx, qy]).map_err(ort_err)?;

        let video_t = Tensor::from_array(video).map_err(ort_err)?;
        let queries_t = Tensor::from_array(queries).map_err(ort_err)?;
        let has_conf = self.has_confidence;
        let outputs = self
            .session
            .run(ort::inputs![INPUT_VIDEO => video_t, INPUT_QUERIES => queries_t])
            .map_err(ort_err)?;
        let tracks: ArrayViewD<f32> = outputs[OUTPUT_TRACKS]
            .try_extract_array::<f32>()
            .map_err(ort_err)?;
        let vis: ArrayViewD<f32> = outputs[OUTPUT_VISIBILITY]
            .try_extract_array::<f32>()
            .map_err(ort_err)?;
        if tracks.shape() != [1, t_len, 1, 2] || vis.shape() != [1, t_len, 1] {
            return Err(TrackError::BadModel(format!(
                "outputs must be tracks [1, {t_len}, 1, 2] and visibility [1, {t_len}, 1], got {:?} and {:?}",
                tracks.shape(),
                vis.shape()
            )));
        }
        let last = t_len - 1;
        let mx = f64::from(tracks[[0, last, 0, 0]]);
        let my = f64::from(tracks[[0, last, 0, 1]]);
        let p_vis = vis[[0, last, 0]];
        let p_conf = if has_conf {
            let c: ArrayViewD<f32> = outputs[OUTPUT_CONFIDENCE]
                .try_extract_array::<f32>()
                .map_err(ort_err)?;
            c.get([0, last, 0]).copied().unwrap_or(p_vis)
        } else {
            p_vis
        };
        let point = PixelPoint::new((mx + 0.5) / sx - 0.5, (my + 0.5) / sy - 0.5);
        let finite = point.x.is_finite() && point.y.is_finite() && p_vis.is_finite();
        let visible =
            finite && p_vis >= self.config.visibility_threshold && newest.contains(&point);
        let estimate = Estimate {
            point,
            visible,
            confidence: if visible { p_conf.clamp(0.0, 1.0) } else { 0.0 },
        };
        self.estimates.insert(newest.seq, estimate);
        let oldest_kept = history.get(0).map(|f| f.seq).unwrap_or(0);
        self.estimates.retain(|seq, _| *seq >= oldest_kept);
        Ok(estimate)
    }
}

impl Backend for OnnxBackend {
    fn name(&self) -> &'static str {
        "onnx"
    }

    fn needs_color(&self) -> bool {
        true
    }

    fn start(
        &mut self,
        history: &History,
        query_index: usize,
        point: PixelPoint,
    ) -> Result<Vec<Estimate>, TrackError> {
        let frame = history
            .get(query_index)
            .ok_or_else(|| TrackError::BadImage("query frame not in history".into()))?;
        self.estimates.clear();
        self.anchor = Some(Anchor {
            seq: frame.seq,
            point,
        });
        self.estimates.insert(
            frame.seq,
            Estimate {
                point,
                visible: true,
                confidence: 1.0,
            },
        );
        let mut out = Vec::new();
        for i in query_index + 1..history.len() {
            out.push(self.step(history, i)?);
        }
        Ok(out)
    }

    fn advance(&mut self, history: &History) -> Result<Estimate, TrackError> {
        let index = history
            .newest_index()
            .ok_or_else(|| TrackError::BadImage("empty history".into()))?;
        self.step(history, index)
    }

    fn reset(&mut self) {
        self.anchor = None;
        self.estimates.clear();
    }
}
