//! The `point_tracker` node's logic without DDS: images and queries in, `TrackedPoint`s out.
//!
//! `main.rs` wires it to topics; tests drive it directly and over DDS.

pub mod ros;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use msgs::geometry_msgs::msg::PointStamped;
use msgs::head_msgs::msg::TrackedPoint;
use msgs::sensor_msgs::msg::Image;
use msgs::std_msgs::msg::Header;
use tracking::lk::{LkBackend, LkConfig};
use tracking::onnx::{OnnxBackend, OnnxConfig};
use tracking::{Backend, PixelFormat, PixelPoint, PointTracker};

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
#[error("parameter `{name}`: {reason}")]
pub struct ParamError {
    pub name: String,
    pub reason: String,
}

fn param_err(name: &str, reason: impl Into<String>) -> ParamError {
    ParamError { name: name.into(), reason: reason.into() }
}

impl Params {
    /// Reads the declared parameters (defaults for absent ones) and validates them; an unknown
    /// parameter name is an error too.
    pub fn from_ros_args(args: &mut ros::RosArgs) -> Result<Self, ParamError> {
        let mut p = Params::default();
        macro_rules! take {
            ($name:expr, $field:expr) => {
                if let Some(v) = args.take($name).map_err(|e| param_err($name, e.to_string()))? {
                    $field = v;
                }
            };
        }
        take!("backend", p.backend);
        take!("history_length", p.history_length);
        take!("stamp_tolerance_s", p.stamp_tolerance_s);
        take!("image_queue_depth", p.image_queue_depth);
        take!("lk.window_px", p.lk.window_px);
        take!("lk.pyramid_levels", p.lk.pyramid_levels);
        take!("lk.fb_threshold_px", p.lk.fb_threshold_px);
        take!("lk.template_px", p.lk.template_px);
        take!("lk.ncc_threshold", p.lk.ncc_threshold);
        take!("lk.ncc_query_floor", p.lk.ncc_query_floor);
        take!("lk.template_update_threshold", p.lk.template_update_threshold);
        take!("lk.search_radius_px", p.lk.search_radius_px);
        take!("lk.redetect_threshold", p.lk.redetect_threshold);
        take!("lk.redetect_margin", p.lk.redetect_margin);
        take!("lk.max_iterations", p.lk.max_iterations);
        take!("lk.epsilon_px", p.lk.epsilon_px);
        take!("lk.velocity_smoothing", p.lk.velocity_smoothing);
        take!("lk.normalize_brightness", p.lk.normalize_brightness);
        take!("onnx.model_path", p.onnx_model_path);
        take!("onnx.runtime_library", p.onnx_runtime_library);
        take!("onnx.window_len", p.onnx_window_len);
        take!("onnx.visibility_threshold", p.onnx_visibility_threshold);
        take!("onnx.threads", p.onnx_threads);
        // ROS-wide parameter every node accepts.
        let _: Option<bool> = args.take("use_sim_time").map_err(|e| param_err("use_sim_time", e.to_string()))?;
        if let Some(name) = args.leftover().first() {
            return Err(param_err(name, "not a parameter of point_tracker"));
        }
        p.validate()?;
        Ok(p)
    }

    /// Checks every value; the error names the first bad parameter.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !matches!(self.backend.as_str(), "lk" | "onnx") {
            return Err(param_err("backend", format!("must be `lk` or `onnx`, got `{}`", self.backend)));
        }
        if !(2..=600).contains(&self.history_length) {
            return Err(param_err("history_length", format!("must be in 2..=600, got {}", self.history_length)));
        }
        if !(self.stamp_tolerance_s.is_finite() && self.stamp_tolerance_s >= 0.0 && self.stamp_tolerance_s < 1.0) {
            return Err(param_err("stamp_tolerance_s", format!("must be in [0, 1), got {}", self.stamp_tolerance_s)));
        }
        if !(1..=100).contains(&self.image_queue_depth) {
            return Err(param_err("image_queue_depth", format!("must be in 1..=100, got {}", self.image_queue_depth)));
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
                    format!("must be in 2..=history_length ({}), got {}", self.history_length, self.onnx_window_len),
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
            "lk" => Box::new(LkBackend::new(self.lk.clone()).map_err(|e| param_err("lk", e.to_string()))?),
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

/// Why an input message was dropped (each kind has its own counter).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DropReason {
    UnsupportedEncoding,
    MalformedImage,
    NonFiniteQuery,
    TrackerError,
}

/// Counts of dropped and refused inputs, for diagnostics and tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Counters {
    pub images: u64,
    pub tracks_published: u64,
    pub queries: u64,
    pub queries_rejected: u64,
    pub dropped_unsupported_encoding: u64,
    pub dropped_malformed_image: u64,
    pub dropped_non_finite_query: u64,
    pub tracker_errors: u64,
}

/// Logs a message at most once per `period` per kind (the rest are counted only).
struct RateLimitedLog {
    last: Vec<(DropReason, Instant)>,
    period: Duration,
}

impl RateLimitedLog {
    fn warn(&mut self, reason: DropReason, message: impl FnOnce() -> String) {
        let now = Instant::now();
        match self.last.iter_mut().find(|(r, _)| *r == reason) {
            Some((_, t)) if now.duration_since(*t) < self.period => {}
            Some((_, t)) => {
                *t = now;
                log::warn!("{}", message());
            }
            None => {
                self.last.push((reason, now));
                log::warn!("{}", message());
            }
        }
    }
}

/// Images and queries in, tracks out.
pub struct TrackerCore {
    tracker: PointTracker,
    counters: Counters,
    log: RateLimitedLog,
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
            log: RateLimitedLog { last: Vec::new(), period: Duration::from_secs(1) },
            frame_id: String::new(),
        })
    }

    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    pub fn backend_name(&self) -> &'static str {
        self.tracker.backend_name()
    }

    /// Handles an image; returns the track for it when a query is active (or was refused).
    pub fn on_image(&mut self, image: &Image) -> Option<TrackedPoint> {
        self.counters.images += 1;
        let Some(format) = PixelFormat::from_ros_encoding(&image.encoding) else {
            self.counters.dropped_unsupported_encoding += 1;
            let enc = image.encoding.clone();
            self.log.warn(DropReason::UnsupportedEncoding, || {
                format!("image dropped: encoding `{enc}` is not rgb8, bgr8 or mono8")
            });
            return None;
        };
        let mat = match tracking::image::mat_from_bytes(&image.data, image.width, image.height, image.step, format) {
            Ok(m) => m,
            Err(e) => {
                self.counters.dropped_malformed_image += 1;
                self.log.warn(DropReason::MalformedImage, || format!("image dropped: {e}"));
                return None;
            }
        };
        self.frame_id = image.header.frame_id.clone();
        let stamp_ns = image.header.stamp.as_nanos();
        match self.tracker.push_image(stamp_ns, &mat, format) {
            Ok(Some(update)) => {
                self.counters.tracks_published += 1;
                Some(self.track_msg(&image.header, update.query_id, update.estimate))
            }
            Ok(None) => None,
            Err(e) => {
                self.counters.tracker_errors += 1;
                self.log.warn(DropReason::TrackerError, || format!("tracking failed on an image: {e}"));
                None
            }
        }
    }

    /// Handles a query; returns the track answering it (on the newest image, or `visible = false`
    /// at the query pixel when refused). A non-finite query is dropped without an answer.
    pub fn on_query(&mut self, query: &PointStamped) -> Option<TrackedPoint> {
        let (x, y) = (query.point.x, query.point.y);
        if !(x.is_finite() && y.is_finite()) {
            self.counters.dropped_non_finite_query += 1;
            self.log.warn(DropReason::NonFiniteQuery, || format!("query dropped: pixel ({x}, {y}) is not finite"));
            return None;
        }
        self.counters.queries += 1;
        let stamp_ns = query.header.stamp.as_nanos();
        match self.tracker.query(stamp_ns, PixelPoint::new(x, y)) {
            Ok((query_id, updates)) => {
                let newest = updates.last().expect("a query answers at least its own image");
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
                Some(self.track_msg(&header, query_id, newest.estimate))
            }
            Err((query_id, why)) => {
                self.counters.queries_rejected += 1;
                // Every refusal is logged: queries are rare operator actions.
                log::warn!("query {query_id} rejected: {why}");
                let header = Header {
                    stamp: query.header.stamp.clone(),
                    frame_id: if query.header.frame_id.is_empty() {
                        self.frame_id.clone()
                    } else {
                        query.header.frame_id.clone()
                    },
                };
                self.counters.tracks_published += 1;
                Some(TrackedPoint { header, x, y, visible: false, confidence: 0.0, query_id })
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
