//! The `point_tracker` node's logic without DDS: images and queries in, `TrackedPoint`s out.
//!
//! `main.rs` wires it to topics; tests drive it directly and over DDS.

pub mod ros;

use node_runtime::params::Declarations;
use node_runtime::{DropReason as RuntimeDrop, Invalid, RosNode};

use std::path::PathBuf;

use msgs::geometry_msgs::msg::PointStamped;
use msgs::head_msgs::msg::TrackedPoint;
use msgs::sensor_msgs::msg::Image;
use msgs::std_msgs::msg::Header;
use opencv::core::Mat;
use opencv::prelude::*;
use tracking::lk::{LkBackend, LkConfig};
use tracking::onnx::{OnnxBackend, OnnxConfig};
use tracking::{Backend, PixelFormat, PixelPoint, PointTracker, QueryRejection};

/// The node's parameters (names as declared, see README).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// `backend`: `lk` or `onnx`.
    pub backend: String,
    /// `history_length`: images kept for queries about older images.
    pub history_length: usize,
    /// `stamp_tolerance_s`: a query's stamp matches an image stamped within this.
    pub stamp_tolerance_s: f64,
    /// `image_queue_depth`: best-effort keep-last depth of the image subscription.
    pub image_queue_depth: usize,
    pub lk: LkConfig,
    pub onnx_model_path: String,
    pub onnx_runtime_library: String,
    pub onnx_window_len: usize,
    pub onnx_visibility_threshold: f64,
    pub onnx_threads: usize,
}

impl Default for Params {
    fn default() -> Self {
        let onnx = OnnxConfig::default();
        Self {
            backend: "lk".into(),
            history_length: 30,
            stamp_tolerance_s: 0.001,
            image_queue_depth: 2,
            lk: LkConfig::default(),
            onnx_model_path: String::new(),
            onnx_runtime_library: String::new(),
            onnx_window_len: onnx.window_len,
            onnx_visibility_threshold: f64::from(onnx.visibility_threshold),
            onnx_threads: onnx.threads,
        }
    }
}

/// A parameter that cannot be used: its name and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("parameter '{name}': {reason}")]
pub struct ParamError {
    pub name: String,
    pub reason: String,
}

fn param_err(name: &str, reason: impl Into<String>) -> ParamError {
    ParamError {
        name: name.into(),
        reason: reason.into(),
    }
}

impl Params {
    /// Declares every parameter (type, default, range) on a `node_runtime` node.
    pub fn declare(d: &mut Declarations) {
        let p = Params::default();
        let lk = &p.lk;
        d.string("backend", &p.backend)
            .choices(&["lk", "onnx"])
            .description("tracking backend");
        d.int("history_length", p.history_length as i64)
            .range(2.0, 600.0)
            .description("images kept for queries about older images");
        d.double("stamp_tolerance_s", p.stamp_tolerance_s)
            .range(0.0, 0.999)
            .description("a query's stamp matches an image within this");
        d.int("image_queue_depth", p.image_queue_depth as i64)
            .range(1.0, 100.0)
            .description("best-effort keep-last depth of the image subscription");
        d.int("lk.window_px", i64::from(lk.window_px))
            .range(5.0, 101.0)
            .description("LK window edge (odd)");
        d.int("lk.pyramid_levels", i64::from(lk.pyramid_levels))
            .range(0.0, 6.0);
        d.double("lk.fb_threshold_px", lk.fb_threshold_px)
            .range(0.01, 100.0)
            .description("largest forward-backward error");
        d.int("lk.template_px", i64::from(lk.template_px))
            .range(5.0, 101.0)
            .description("appearance template edge (odd)");
        d.double("lk.ncc_threshold", lk.ncc_threshold)
            .range(-1.0, 1.0);
        d.double("lk.ncc_query_floor", lk.ncc_query_floor)
            .range(-1.0, 1.0);
        d.double("lk.template_update_threshold", lk.template_update_threshold)
            .range(-1.0, 1.0);
        d.int("lk.search_radius_px", i64::from(lk.search_radius_px))
            .range(1.0, 1000.0)
            .description("re-detection window half-size");
        d.double("lk.redetect_threshold", lk.redetect_threshold)
            .range(-1.0, 1.0);
        d.double("lk.redetect_margin", lk.redetect_margin)
            .range(0.0, 2.0);
        d.int("lk.max_iterations", i64::from(lk.max_iterations))
            .range(1.0, 1000.0);
        d.double("lk.epsilon_px", lk.epsilon_px).range(1e-6, 1.0);
        d.double("lk.velocity_smoothing", lk.velocity_smoothing)
            .range(0.0, 1.0);
        d.bool("lk.normalize_brightness", lk.normalize_brightness);
        d.bool("lk.color_projection", lk.color_projection)
            .description("track on the query patch's main colour axis instead of luma");
        d.string("onnx.model_path", &p.onnx_model_path)
            .description("CoTracker3-online-style model (backend onnx)");
        d.string("onnx.runtime_library", &p.onnx_runtime_library)
            .description("libonnxruntime.so; empty: ORT_DYLIB_PATH");
        d.int("onnx.window_len", p.onnx_window_len as i64)
            .range(2.0, 600.0);
        d.double("onnx.visibility_threshold", p.onnx_visibility_threshold)
            .range(0.0, 1.0);
        d.int("onnx.threads", p.onnx_threads as i64)
            .range(1.0, 64.0);
    }

    /// Reads the declared parameters of a started node and checks what the declarations cannot
    /// (odd sizes, cross-parameter rules).
    pub fn from_node(node: &RosNode) -> Result<Self, ParamError> {
        let get_f = |n: &str| {
            node.param::<f64>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let get_i = |n: &str| {
            node.param::<i64>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let get_s = |n: &str| {
            node.param::<String>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let get_b = |n: &str| {
            node.param::<bool>(n)
                .map_err(|e| param_err(n, e.to_string()))
        };
        let p = Params {
            backend: get_s("backend")?,
            history_length: get_i("history_length")? as usize,
            stamp_tolerance_s: get_f("stamp_tolerance_s")?,
            image_queue_depth: get_i("image_queue_depth")? as usize,
            lk: LkConfig {
                window_px: get_i("lk.window_px")? as i32,
                pyramid_levels: get_i("lk.pyramid_levels")? as i32,
                fb_threshold_px: get_f("lk.fb_threshold_px")?,
                template_px: get_i("lk.template_px")? as i32,
                ncc_threshold: get_f("lk.ncc_threshold")?,
                ncc_query_floor: get_f("lk.ncc_query_floor")?,
                template_update_threshold: get_f("lk.template_update_threshold")?,
                search_radius_px: get_i("lk.search_radius_px")? as i32,
                redetect_threshold: get_f("lk.redetect_threshold")?,
                redetect_margin: get_f("lk.redetect_margin")?,
                max_iterations: get_i("lk.max_iterations")? as i32,
                epsilon_px: get_f("lk.epsilon_px")?,
                velocity_smoothing: get_f("lk.velocity_smoothing")?,
                normalize_brightness: get_b("lk.normalize_brightness")?,
                color_projection: get_b("lk.color_projection")?,
                // The multi-scale matching fields keep the library defaults (not parameters yet).
                ..LkConfig::default()
            },
            onnx_model_path: get_s("onnx.model_path")?,
            onnx_runtime_library: get_s("onnx.runtime_library")?,
            onnx_window_len: get_i("onnx.window_len")? as usize,
            onnx_visibility_threshold: get_f("onnx.visibility_threshold")?,
            onnx_threads: get_i("onnx.threads")? as usize,
        };
        p.validate()?;
        Ok(p)
    }

    /// Checks every value; the error names the first bad parameter.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !matches!(self.backend.as_str(), "lk" | "onnx") {
            return Err(param_err(
                "backend",
                format!("must be `lk` or `onnx`, got `{}`", self.backend),
            ));
        }
        if !(2..=600).contains(&self.history_length) {
            return Err(param_err(
                "history_length",
                format!("must be in 2..=600, got {}", self.history_length),
            ));
        }
        if !(self.stamp_tolerance_s.is_finite()
            && self.stamp_tolerance_s >= 0.0
            && self.stamp_tolerance_s < 1.0)
        {
            return Err(param_err(
                "stamp_tolerance_s",
                format!("must be in [0, 1), got {}", self.stamp_tolerance_s),
            ));
        }
        if !(1..=100).contains(&self.image_queue_depth) {
            return Err(param_err(
                "image_queue_depth",
                format!("must be in 1..=100, got {}", self.image_queue_depth),
            ));
        }
        self.lk.validate().map_err(|e| {
            let field = e.split_whitespace().next().unwrap_or("lk").to_string();
            param_err(&format!("lk.{field}"), e)
        })?;
        if self.backend == "onnx" {
            if self.onnx_model_path.is_empty() {
                return Err(param_err("onnx.model_path", "required with backend onnx"));
            }
            if self.onnx_window_len < 2 || self.onnx_window_len > self.history_length {
                return Err(param_err(
                    "onnx.window_len",
                    format!(
                        "must be in 2..=history_length ({}), got {}",
                        self.history_length, self.onnx_window_len
                    ),
                ));
            }
            if !(0.0..=1.0).contains(&self.onnx_visibility_threshold) {
                return Err(param_err("onnx.visibility_threshold", "must be in [0, 1]"));
            }
            if self.onnx_threads < 1 {
                return Err(param_err("onnx.threads", "must be >= 1"));
            }
        }
        Ok(())
    }

    /// Builds the configured backend (loading the model for `onnx`).
    pub fn make_backend(&self) -> Result<Box<dyn Backend>, ParamError> {
        self.validate()?;
        Ok(match self.backend.as_str() {
            "lk" => Box::new(
                LkBackend::new(self.lk.clone()).map_err(|e| param_err("lk", e.to_string()))?,
            ),
            _ => Box::new(
                OnnxBackend::new(OnnxConfig {
                    model_path: PathBuf::from(&self.onnx_model_path),
                    runtime_library: (!self.onnx_runtime_library.is_empty())
                        .then(|| PathBuf::from(&self.onnx_runtime_library)),
                    window_len: self.onnx_window_len,
                    visibility_threshold: self.onnx_visibility_threshold as f32,
                    threads: self.onnx_threads,
                    ..OnnxConfig::default()
                })
                .map_err(|e| param_err("onnx.model_path", e.to_string()))?,
            ),
        })
    }
}

/// Counts of what the core saw, for the shutdown summary and tests (drops are also counted per
/// topic and reason by `node_runtime`'s drop counters in the node).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    pub images: u64,
    pub tracks_published: u64,
    pub queries: u64,
    pub queries_rejected: u64,
    pub images_dropped: u64,
    pub queries_dropped: u64,
}

fn invalid(reason: RuntimeDrop, detail: impl Into<String>) -> Invalid {
    Invalid {
        reason,
        detail: detail.into(),
    }
}

/// Images and queries in, tracks out.
pub struct TrackerCore {
    tracker: PointTracker,
    counters: Counters,
    /// frame_id of the newest image (tracks carry it).
    frame_id: String,
}

impl TrackerCore {
    pub fn new(params: &Params) -> Result<Self, ParamError> {
        let backend = params.make_backend()?;
        let tolerance_ns = (params.stamp_tolerance_s * 1e9).round() as i64;
        Ok(Self {
            tracker: PointTracker::new(backend, params.history_length, tolerance_ns),
            counters: Counters::default(),
            frame_id: String::new(),
        })
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    pub fn backend_name(&self) -> &'static str {
        self.tracker.backend_name()
    }

    /// Handles an image; returns the track for it when a query is active (or was refused), or
    /// why the image could not be used.
    pub fn on_image(&mut self, image: &Image) -> Result<Option<TrackedPoint>, Invalid> {
        self.counters.images += 1;
        let result = self.track_image(image);
        if result.is_err() {
            self.counters.images_dropped += 1;
        }
        result
    }

    fn track_image(&mut self, image: &Image) -> Result<Option<TrackedPoint>, Invalid> {
        let format = PixelFormat::from_ros_encoding(&image.encoding).ok_or_else(|| {
            invalid(
                RuntimeDrop::Malformed,
                format!("encoding `{}` is not rgb8, bgr8 or mono8", image.encoding),
            )
        })?;
        let row_bytes = image.width as usize * format.channels() as usize;
        let stamp_ns = image.header.stamp.as_nanos();
        let pushed = if image.step as usize == row_bytes
            && image.height > 0
            && image.width > 0
            && image.data.len() == row_bytes * image.height as usize
        {
            // Tightly packed (the usual case): track on a view of the message buffer, no copy.
            let malformed = |e: opencv::Error| invalid(RuntimeDrop::Malformed, e.to_string());
            let flat =
                Mat::new_rows_cols_with_data(image.height as i32, row_bytes as i32, &image.data)
                    .map_err(malformed)?;
            let shaped = flat
                .reshape(format.channels(), image.height as i32)
                .map_err(malformed)?;
            self.tracker.push_image(stamp_ns, &shaped, format)
        } else {
            let mat = tracking::image::mat_from_bytes(
                &image.data,
                image.width,
                image.height,
                image.step,
                format,
            )
            .map_err(|e| invalid(RuntimeDrop::Malformed, e.to_string()))?;
            self.tracker.push_image(stamp_ns, &mat, format)
        };
        self.frame_id = image.header.frame_id.clone();
        match pushed {
            Ok(Some(update)) => {
                self.counters.tracks_published += 1;
                Ok(Some(self.track_msg(
                    &image.header,
                    update.query_id,
                    update.estimate,
                )))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(invalid(RuntimeDrop::Other, format!("tracking failed: {e}"))),
        }
    }

    /// Handles a query; returns the track answering it (on the newest image, or `visible = false`
    /// at the query pixel when refused) and, for a refused or unusable query, why. A non-finite
    /// query is dropped without an answer.
    pub fn on_query(&mut self, query: &PointStamped) -> (Option<TrackedPoint>, Option<Invalid>) {
        let (x, y) = (query.point.x, query.point.y);
        if !(x.is_finite() && y.is_finite()) {
            self.counters.queries_dropped += 1;
            return (
                None,
                Some(invalid(
                    RuntimeDrop::NonFinite,
                    format!("query pixel ({x}, {y})"),
                )),
            );
        }
        self.counters.queries += 1;
        let stamp_ns = query.header.stamp.as_nanos();
        match self.tracker.query(stamp_ns, PixelPoint::new(x, y)) {
            Ok((query_id, updates)) => {
                let newest = updates
                    .last()
                    .expect("a query answers at least its own image");
                log::info!(
                    "query {query_id}: pixel ({x:.1}, {y:.1}) at {:.3} s tracked through {} newer image(s): ({:.1}, {:.1}) visible={}",
                    query.header.stamp.as_secs_f64(),
                    updates.len() - 1,
                    newest.estimate.point.x,
                    newest.estimate.point.y,
                    newest.estimate.visible
                );
                let header = Header {
                    stamp: msgs::builtin_interfaces::msg::Time::from_nanos(newest.stamp_ns),
                    frame_id: self.frame_id.clone(),
                };
                self.counters.tracks_published += 1;
                (
                    Some(self.track_msg(&header, query_id, newest.estimate)),
                    None,
                )
            }
            Err((query_id, why)) => {
                self.counters.queries_rejected += 1;
                // The node logs the refusal through its drop counter (with the reason).
                let reason = match why {
                    QueryRejection::OutsideImage { .. } => RuntimeDrop::OutsideImage,
                    QueryRejection::NotInHistory { .. } => RuntimeDrop::StaleStamp,
                    _ => RuntimeDrop::Other,
                };
                let header = Header {
                    stamp: query.header.stamp.clone(),
                    frame_id: if query.header.frame_id.is_empty() {
                        self.frame_id.clone()
                    } else {
                        query.header.frame_id.clone()
                    },
                };
                self.counters.tracks_published += 1;
                let track = TrackedPoint {
                    header,
                    x,
                    y,
                    visible: false,
                    confidence: 0.0,
                    query_id,
                };
                (
                    Some(track),
                    Some(invalid(reason, format!("query {query_id}: {why}"))),
                )
            }
        }
    }

    /// `point_tracker/reset`: forgets the query and the image history.
    pub fn reset(&mut self) -> String {
        let had = self.tracker.current_query_id();
        self.tracker.reset();
        match had {
            Some(id) => format!("query {id} and the image history cleared"),
            None => "image history cleared (no query was active)".into(),
        }
    }

    fn track_msg(&self, header: &Header, query_id: u32, e: tracking::Estimate) -> TrackedPoint {
        TrackedPoint {
            header: header.clone(),
            x: e.point.x,
            y: e.point.y,
            visible: e.visible,
            confidence: e.confidence,
            query_id,
        }
    }
}
