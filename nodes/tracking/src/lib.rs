//! Online point tracking over a short image history.
//!
//! A query is a pixel in one image of the history (possibly an older one). The tracker follows it
//! forward through the kept frames to the newest one, then onto every new image, reporting the
//! position, an honest visibility flag and a confidence in [0, 1].
//!
//! Backends implement [`Backend`]: [`lk::LkBackend`] (pyramidal Lucas–Kanade with forward–backward
//! consistency, template appearance check and template-matching re-detection) and
//! [`onnx::OnnxBackend`] (a CoTracker3-online-style sliding-window network, I/O contract in README).

pub mod image;
pub mod lk;
pub mod metrics;
pub mod onnx;
pub mod synth;

use std::collections::VecDeque;

use opencv::core::Mat;
use opencv::prelude::*;

pub use image::PixelFormat;

/// Errors of the tracking library.
#[derive(Debug, thiserror::Error)]
pub enum TrackError {
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error("ONNX Runtime: {0}")]
    Onnx(String),
    #[error("bad image: {0}")]
    BadImage(String),
    #[error("bad model: {0}")]
    BadModel(String),
}

/// Why a query was refused. The caller reports a `visible = false` track for it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryRejection {
    #[error(
        "query pixel ({x:.1}, {y:.1}) is not a finite pixel inside the {width}x{height} image"
    )]
    OutsideImage {
        x: f64,
        y: f64,
        width: i32,
        height: i32,
    },
    #[error(
        "no image with stamp {stamp_ns} ns in the history (it holds {len} images, stamps {oldest_ns}..={newest_ns} ns)"
    )]
    NotInHistory {
        stamp_ns: i64,
        len: usize,
        oldest_ns: i64,
        newest_ns: i64,
    },
    #[error("the history is empty: no image received yet")]
    EmptyHistory,
    #[error("tracking failed: {0}")]
    Backend(String),
}

/// A pixel position, x right, y down, the centre of the top-left pixel at (0, 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelPoint {
    pub x: f64,
    pub y: f64,
}

impl PixelPoint {
    pub fn new(x: f64, y: f64) -> Self {
        Self { x, y }
    }
    pub fn distance(&self, other: &PixelPoint) -> f64 {
        ((self.x - other.x).powi(2) + (self.y - other.y).powi(2)).sqrt()
    }
}

/// The tracker's answer for one image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub point: PixelPoint,
    pub visible: bool,
    /// In [0, 1]; 0 when not visible.
    pub confidence: f32,
}

/// One kept image.
pub struct Frame {
    /// Increments by one for every image pushed (never reused, survives history trimming).
    pub seq: u64,
    pub stamp_ns: i64,
    /// CV_8UC1.
    pub gray: Mat,
    /// CV_8UC3 in RGB order; empty unless the backend asked for colour.
    pub rgb: Mat,
}

impl Frame {
    pub fn width(&self) -> i32 {
        self.gray.cols()
    }
    pub fn height(&self) -> i32 {
        self.gray.rows()
    }
    pub fn contains(&self, p: &PixelPoint) -> bool {
        p.x.is_finite()
            && p.y.is_finite()
            && p.x >= 0.0
            && p.y >= 0.0
            && p.x <= f64::from(self.width() - 1)
            && p.y <= f64::from(self.height() - 1)
    }
}

/// The bounded image history, oldest first.
pub struct History {
    frames: VecDeque<Frame>,
    capacity: usize,
    next_seq: u64,
}

impl History {
    pub fn new(capacity: usize) -> Self {
        Self {
            frames: VecDeque::with_capacity(capacity + 1),
            capacity: capacity.max(1),
            next_seq: 0,
        }
    }
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
    pub fn capacity(&self) -> usize {
        self.capacity
    }
    pub fn get(&self, index: usize) -> Option<&Frame> {
        self.frames.get(index)
    }
    pub fn newest(&self) -> Option<&Frame> {
        self.frames.back()
    }
    pub fn newest_index(&self) -> Option<usize> {
        self.frames.len().checked_sub(1)
    }
    /// Index of the frame whose stamp is within `tolerance_ns` of `stamp_ns` (closest wins).
    pub fn index_of_stamp(&self, stamp_ns: i64, tolerance_ns: i64) -> Option<usize> {
        self.frames
            .iter()
            .enumerate()
            .map(|(i, f)| (i, (f.stamp_ns - stamp_ns).abs()))
            .filter(|(_, d)| *d <= tolerance_ns)
            .min_by_key(|(_, d)| *d)
            .map(|(i, _)| i)
    }
    pub fn index_of_seq(&self, seq: u64) -> Option<usize> {
        let first = self.frames.front()?.seq;
        let idx = seq.checked_sub(first)? as usize;
        (idx < self.frames.len()).then_some(idx)
    }
    fn push(&mut self, stamp_ns: i64, gray: Mat, rgb: Mat) {
        let frame = Frame {
            seq: self.next_seq,
            stamp_ns,
            gray,
            rgb,
        };
        self.next_seq += 1;
        self.frames.push_back(frame);
        while self.frames.len() > self.capacity {
            self.frames.pop_front();
        }
    }
    fn clear(&mut self) {
        self.frames.clear();
    }
}

/// A tracking method. The tracker owns the history; a backend keeps only its own track state.
pub trait Backend: Send {
    fn name(&self) -> &'static str;
    /// Whether frames must carry an RGB copy (`Frame::rgb`).
    fn needs_color(&self) -> bool {
        false
    }
    /// Starts a track at `point` in `history[query_index]` and follows it to the newest frame.
    /// Returns one estimate per frame after `query_index`, oldest first (the last is the newest).
    fn start(
        &mut self,
        history: &History,
        query_index: usize,
        point: PixelPoint,
    ) -> Result<Vec<Estimate>, TrackError>;
    /// Follows the active track onto the newest frame, just pushed.
    fn advance(&mut self, history: &History) -> Result<Estimate, TrackError>;
    /// Forgets the track.
    fn reset(&mut self);
}

/// A track estimate for one image, tagged with its query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackUpdate {
    pub stamp_ns: i64,
    pub query_id: u32,
    pub estimate: Estimate,
}

enum QueryState {
    Idle,
    Tracking {
        query_id: u32,
    },
    /// A refused query keeps answering `visible = false` at its pixel until the next query or reset.
    Rejected {
        query_id: u32,
        point: PixelPoint,
    },
}

/// The online tracker: history + backend + the active query.
pub struct PointTracker {
    history: History,
    backend: Box<dyn Backend>,
    state: QueryState,
    last_query_id: u32,
    stamp_tolerance_ns: i64,
}

impl PointTracker {
    /// `history_len` images are kept; a query's stamp matches an image within `stamp_tolerance_ns`.
    pub fn new(backend: Box<dyn Backend>, history_len: usize, stamp_tolerance_ns: i64) -> Self {
        Self {
            history: History::new(history_len),
            backend,
            state: QueryState::Idle,
            last_query_id: 0,
            stamp_tolerance_ns,
        }
    }

    pub fn history(&self) -> &History {
        &self.history
    }

    pub fn backend_name(&self) -> &'static str {
        self.backend.name()
    }

    /// Adds an image (8-bit, layout given by `format`) and, with an active query, tracks onto it.
    pub fn push_image(
        &mut self,
        stamp_ns: i64,
        image: &impl image::ImageView,
        format: PixelFormat,
    ) -> Result<Option<TrackUpdate>, TrackError> {
        let gray = image::to_gray(image, format)?;
        let rgb = if self.backend.needs_color() {
            image::to_rgb(image, format)?
        } else {
            Mat::default()
        };
        if let Some(newest) = self.history.newest() {
            if newest.width() != gray.cols() || newest.height() != gray.rows() {
                // A new image size invalidates every kept frame and the track.
                log::warn!(
                    "image size changed from {}x{} to {}x{}: history and track cleared",
                    newest.width(),
                    newest.height(),
                    gray.cols(),
                    gray.rows()
                );
                self.history.clear();
                self.backend.reset();
                if let QueryState::Tracking { query_id } = self.state {
                    self.state = QueryState::Rejected {
                        query_id,
                        point: PixelPoint::new(f64::NAN, f64::NAN),
                    };
                }
            }
        }
        self.history.push(stamp_ns, gray, rgb);
        match self.state {
            QueryState::Idle => Ok(None),
            QueryState::Rejected { query_id, point } => Ok(Some(TrackUpdate {
                stamp_ns,
                query_id,
                estimate: Estimate {
                    point,
                    visible: false,
                    confidence: 0.0,
                },
            })),
            QueryState::Tracking { query_id } => {
                let estimate = self.backend.advance(&self.history)?;
                Ok(Some(TrackUpdate {
                    stamp_ns,
                    query_id,
                    estimate,
                }))
            }
        }
    }

    /// Starts tracking `point` in the image stamped `stamp_ns`. Every query gets a new id, also a
    /// refused one; a refusal replaces the previous track (the operator asked for another point).
    /// On success, returns the estimates for every kept image after the query's (the last is the
    /// newest image).
    pub fn query(
        &mut self,
        stamp_ns: i64,
        point: PixelPoint,
    ) -> Result<(u32, Vec<TrackUpdate>), (u32, QueryRejection)> {
        self.last_query_id = self.last_query_id.wrapping_add(1);
        let query_id = self.last_query_id;
        self.backend.reset();
        match self.try_query(stamp_ns, point, query_id) {
            Ok(updates) => {
                self.state = QueryState::Tracking { query_id };
                Ok((query_id, updates))
            }
            Err(why) => {
                self.backend.reset();
                self.state = QueryState::Rejected { query_id, point };
                Err((query_id, why))
            }
        }
    }

    fn try_query(
        &mut self,
        stamp_ns: i64,
        point: PixelPoint,
        query_id: u32,
    ) -> Result<Vec<TrackUpdate>, QueryRejection> {
        let (oldest, newest) = match (self.history.get(0), self.history.newest()) {
            (Some(o), Some(n)) => (o.stamp_ns, n.stamp_ns),
            _ => return Err(QueryRejection::EmptyHistory),
        };
        let index = self
            .history
            .index_of_stamp(stamp_ns, self.stamp_tolerance_ns)
            .ok_or(QueryRejection::NotInHistory {
                stamp_ns,
                len: self.history.len(),
                oldest_ns: oldest,
                newest_ns: newest,
            })?;
        let frame = &self.history.get(index).expect("index from index_of_stamp");
        if !frame.contains(&point) {
            return Err(QueryRejection::OutsideImage {
                x: point.x,
                y: point.y,
                width: frame.width(),
                height: frame.height(),
            });
        }
        let estimates = self
            .backend
            .start(&self.history, index, point)
            .map_err(|e| QueryRejection::Backend(e.to_string()))?;
        // The query image itself is answered with the query pixel (exact by definition).
        let mut updates = Vec::with_capacity(estimates.len() + 1);
        updates.push(TrackUpdate {
            stamp_ns: self
                .history
                .get(index)
                .map(|f| f.stamp_ns)
                .unwrap_or(stamp_ns),
            query_id,
            estimate: Estimate {
                point,
                visible: true,
                confidence: 1.0,
            },
        });
        for (k, estimate) in estimates.into_iter().enumerate() {
            let stamp = self
                .history
                .get(index + 1 + k)
                .map(|f| f.stamp_ns)
                .unwrap_or_default();
            updates.push(TrackUpdate {
                stamp_ns: stamp,
                query_id,
                estimate,
            });
        }
        Ok(updates)
    }

    /// Forgets the query and every kept image.
    pub fn reset(&mut self) {
        self.backend.reset();
        self.history.clear();
        self.state = QueryState::Idle;
    }

    /// The id of the query currently answered (active or refused), if any.
    pub fn current_query_id(&self) -> Option<u32> {
        match self.state {
            QueryState::Idle => None,
            QueryState::Tracking { query_id } | QueryState::Rejected { query_id, .. } => {
                Some(query_id)
            }
        }
    }
}
