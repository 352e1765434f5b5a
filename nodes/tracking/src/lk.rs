//! Pyramidal Lucas–Kanade backend with forward–backward consistency, a template appearance check
//! and template-matching re-detection.
//!
//! Per new frame: LK moves the point from the previous frame (forward) and back again (backward);
//! the step is accepted when both converge, the round trip ends within `fb_threshold_px` of the
//! start, and the patch at the new position matches the query template (or the last confidently
//! accepted patch) by normalised cross-correlation (NCC) at least `ncc_threshold`, never dropping
//! below `ncc_query_floor` against the query template itself (that bounds drift). Otherwise the
//! point is reported `visible = false` and the tracker searches for the templates in a window around
//! the motion-predicted position on every following frame, re-acquiring when the best match scores
//! at least `redetect_threshold`.

use opencv::core::{
    no_array, Mat, Point, Point2f, Rect, Size, TermCriteria, TermCriteria_Type, Vector, CV_32F,
};
use opencv::imgproc;
use opencv::prelude::*;
use opencv::video;

use crate::{Backend, Estimate, Frame, History, PixelPoint, TrackError};

/// Tunables of the LK backend (all exposed as node parameters).
#[derive(Debug, Clone, PartialEq)]
pub struct LkConfig {
    /// LK integration window edge, pixels (odd).
    pub window_px: i32,
    /// Pyramid levels above the full image.
    pub pyramid_levels: i32,
    /// Largest accepted forward–backward round-trip error, pixels.
    pub fb_threshold_px: f64,
    /// Template patch edge, pixels (odd).
    pub template_px: i32,
    /// Smallest NCC (against the query or the recent template) for a step to be accepted.
    pub ncc_threshold: f64,
    /// Smallest NCC against the query template itself for a step to be accepted.
    pub ncc_query_floor: f64,
    /// Appearance score of an LK step above which the recent template is refreshed.
    pub template_update_threshold: f64,
    /// Half-size of the re-detection search window, pixels.
    pub search_radius_px: i32,
    /// Smallest template-match score to re-acquire a lost point.
    pub redetect_threshold: f64,
    /// How much the best match must beat the best one elsewhere in the window (outside one
    /// template of the peak): smooth or repetitive regions match well in many places.
    pub redetect_margin: f64,
    /// LK iteration limit and convergence epsilon (pixels).
    pub max_iterations: i32,
    pub epsilon_px: f64,
    /// Velocity smoothing factor for the motion prediction while lost (0 = no prediction).
    pub velocity_smoothing: f64,
    /// Normalise every frame's global mean and contrast before LK (exposure changes break the
    /// brightness-constancy assumption of LK; NCC and template matching are invariant already).
    pub normalize_brightness: bool,
    /// Relative scale step of the multi-scale template search (the target grows or shrinks in
    /// the image as the camera approaches or backs off; a fixed-size template stops matching).
    pub scale_step: f64,
    /// Largest template scale relative to the query (a ball clicked at 3 m seen from 0.4 m).
    pub max_scale: f64,
    /// Half-size of the window in which every accepted LK step is refined by multi-scale NCC
    /// against the templates, pixels (LK inside a uniform blob slides; the templates hold the
    /// blob's silhouette and do not).
    pub refine_radius_px: i32,
    /// While lost, the re-detection window grows by this much per frame, up to
    /// `max_search_radius_px` (the camera keeps moving while the point is not seen).
    pub search_growth_px: i32,
    pub max_search_radius_px: i32,
    /// Gaussian weighting of template pixels in the multi-scale matching, sigma as a fraction
    /// of the template edge (0 = uniform weights).
    pub match_weight_sigma: f64,
    /// Track on the colour image projected onto the query patch's main colour axis instead of
    /// luma: a yellow ball on a beige shelf differs by ~13 grey levels but by ~120 along the
    /// yellow–beige axis, and a few-pixel target needs that contrast to be tracked and re-found.
    pub color_projection: bool,
}

impl Default for LkConfig {
    fn default() -> Self {
        Self {
            window_px: 21,
            pyramid_levels: 3,
            fb_threshold_px: 1.0,
            template_px: 21,
            ncc_threshold: 0.6,
            ncc_query_floor: 0.4,
            template_update_threshold: 0.8,
            search_radius_px: 48,
            redetect_threshold: 0.8,
            redetect_margin: 0.1,
            max_iterations: 30,
            epsilon_px: 0.01,
            velocity_smoothing: 0.5,
            normalize_brightness: true,
            scale_step: 0.05,
            max_scale: 8.0,
            refine_radius_px: 6,
            search_growth_px: 8,
            max_search_radius_px: 112,
            match_weight_sigma: 0.0,
            color_projection: true,
        }
    }
}

impl LkConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let odd_at_least = |v: i32, min: i32| v >= min && v % 2 == 1;
        if !odd_at_least(self.window_px, 5) {
            return Err(format!(
                "window_px must be odd and >= 5, got {}",
                self.window_px
            ));
        }
        if !(0..=6).contains(&self.pyramid_levels) {
            return Err(format!(
                "pyramid_levels must be in 0..=6, got {}",
                self.pyramid_levels
            ));
        }
        if !(self.fb_threshold_px.is_finite() && self.fb_threshold_px > 0.0) {
            return Err(format!(
                "fb_threshold_px must be > 0, got {}",
                self.fb_threshold_px
            ));
        }
        if !odd_at_least(self.template_px, 5) {
            return Err(format!(
                "template_px must be odd and >= 5, got {}",
                self.template_px
            ));
        }
        for (name, v) in [
            ("ncc_threshold", self.ncc_threshold),
            ("ncc_query_floor", self.ncc_query_floor),
            ("template_update_threshold", self.template_update_threshold),
            ("redetect_threshold", self.redetect_threshold),
            ("redetect_margin", self.redetect_margin),
        ] {
            if !(-1.0..=1.0).contains(&v) {
                return Err(format!("{name} must be in [-1, 1], got {v}"));
            }
        }
        if self.search_radius_px < 1 {
            return Err(format!(
                "search_radius_px must be >= 1, got {}",
                self.search_radius_px
            ));
        }
        if !(self.scale_step.is_finite() && self.scale_step >= 0.0 && self.scale_step < 0.5) {
            return Err(format!(
                "scale_step must be in [0, 0.5), got {}",
                self.scale_step
            ));
        }
        if !(self.max_scale.is_finite() && self.max_scale >= 1.0) {
            return Err(format!("max_scale must be >= 1, got {}", self.max_scale));
        }
        if self.refine_radius_px < 0 || self.search_growth_px < 0 {
            return Err("refine_radius_px and search_growth_px must be >= 0".into());
        }
        if self.max_search_radius_px < self.search_radius_px {
            return Err(format!(
                "max_search_radius_px must be >= search_radius_px, got {}",
                self.max_search_radius_px
            ));
        }
        if !(self.match_weight_sigma.is_finite() && self.match_weight_sigma >= 0.0) {
            return Err(format!(
                "match_weight_sigma must be >= 0, got {}",
                self.match_weight_sigma
            ));
        }
        if self.max_iterations < 1 || self.epsilon_px.is_nan() || self.epsilon_px <= 0.0 {
            return Err("max_iterations must be >= 1 and epsilon_px > 0".into());
        }
        if !(0.0..=1.0).contains(&self.velocity_smoothing) {
            return Err(format!(
                "velocity_smoothing must be in [0, 1], got {}",
                self.velocity_smoothing
            ));
        }
        Ok(())
    }
}

/// Grey level mean and standard deviation frames are normalised to (leaves headroom both ways).
const NORMALIZED_MEAN: f64 = 128.0;
const NORMALIZED_STD: f64 = 48.0;
/// Colour standard deviation (along the main axis, 8-bit levels) below which a query patch has no
/// colour contrast worth projecting on: luma is used.
const MIN_COLOR_STD: f64 = 4.0;

struct Track {
    /// Query template and the most recent confidently accepted patch (CV_32F).
    query_template: Mat,
    recent_template: Mat,
    /// Position in the last processed frame (measured when visible, predicted when lost).
    position: PixelPoint,
    visible: bool,
    velocity: (f64, f64),
    last_seq: u64,
    /// Image size of the target relative to the query image (templates are kept at the query's
    /// scale: patches are sampled over `template_px · scale` pixels and resized down).
    scale: f64,
    /// Consecutive frames lost (widens the re-detection window).
    lost_frames: u32,
}

/// The pyramidal LK backend.
pub struct LkBackend {
    config: LkConfig,
    track: Option<Track>,
    /// Pyramid (with derivatives) of the frame `last_seq`, reused as the next step's start.
    cached_pyramid: Option<(u64, Vector<Mat>)>,
    /// Gaussian weights of template pixels for matching (CV_32F, template size): the clicked
    /// object dominates; background seen next to it shifts by parallax as the camera moves.
    match_weights: Mat,
    /// The active query's colour projection (1×4 CV_64F: weights for R, G, B and an offset),
    /// when `color_projection` is on and the query patch has colour contrast.
    projection: Option<Mat>,
}

impl LkBackend {
    pub fn new(config: LkConfig) -> Result<Self, TrackError> {
        config.validate().map_err(TrackError::BadImage)?;
        let t = config.template_px;
        let match_weights = if config.match_weight_sigma > 0.0 {
            let sigma = f64::from(t) * config.match_weight_sigma;
            let g = imgproc::get_gaussian_kernel(t, sigma, CV_32F)?;
            let mut gt = Mat::default();
            opencv::core::transpose(&g, &mut gt)?;
            (&g * &gt).into_result()?.to_mat()?
        } else {
            Mat::default()
        };
        Ok(Self {
            config,
            track: None,
            cached_pyramid: None,
            match_weights,
            projection: None,
        })
    }

    /// The single channel this backend tracks on: the colour projection of the query, or luma.
    fn channel<'a>(&self, frame: &'a Frame) -> Result<std::borrow::Cow<'a, Mat>, TrackError> {
        match &self.projection {
            Some(m) if !frame.rgb.empty() => {
                let mut out = Mat::default();
                opencv::core::transform(&frame.rgb, &mut out, m)?;
                Ok(std::borrow::Cow::Owned(out))
            }
            _ => Ok(std::borrow::Cow::Borrowed(&frame.gray)),
        }
    }

    /// The principal colour axis of the `template_px` patch around `point` (RGB covariance),
    /// scaled so that Σ|w| = 1 and offset so that the projection spans 0..=255 without
    /// saturating. `None` when the patch has no colour contrast to speak of.
    fn color_axis(&self, frame: &Frame, point: PixelPoint) -> Result<Option<Mat>, TrackError> {
        if frame.rgb.empty() {
            return Ok(None);
        }
        let t = self.config.template_px;
        let mut patch = Mat::default();
        imgproc::get_rect_sub_pix(
            &frame.rgb,
            Size::new(t, t),
            Point2f::new(point.x as f32, point.y as f32),
            &mut patch,
            opencv::core::CV_32FC3,
        )?;
        let n = f64::from(t * t);
        let mut mean = nalgebra::Vector3::zeros();
        let mut second = nalgebra::Matrix3::zeros();
        for y in 0..t {
            for x in 0..t {
                let px = patch.at_2d::<opencv::core::Vec3f>(y, x)?;
                let v =
                    nalgebra::Vector3::new(f64::from(px[0]), f64::from(px[1]), f64::from(px[2]));
                mean += v;
                second += v * v.transpose();
            }
        }
        mean /= n;
        let covariance = second / n - mean * mean.transpose();
        let eigen = covariance.symmetric_eigen();
        let (k, &variance) = eigen
            .eigenvalues
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("three eigenvalues");
        if variance.sqrt() < MIN_COLOR_STD {
            return Ok(None);
        }
        let axis = eigen.eigenvectors.column(k).into_owned();
        let w = axis / axis.abs().sum();
        let offset = -255.0 * w.iter().filter(|c| **c < 0.0).sum::<f64>();
        Ok(Some(Mat::from_slice_2d(&[[w.x, w.y, w.z, offset]])?))
    }

    fn pyramid(&self, frame: &Frame) -> Result<Vector<Mat>, TrackError> {
        let channel = self.channel(frame)?;
        let gray: &Mat = &channel;
        let mut normalized = Mat::default();
        let source = if self.config.normalize_brightness {
            let mut mean = opencv::core::Scalar::default();
            let mut std = opencv::core::Scalar::default();
            opencv::core::mean_std_dev(gray, &mut mean, &mut std, &no_array())?;
            let alpha = if std[0] > 1.0 {
                NORMALIZED_STD / std[0]
            } else {
                1.0
            };
            gray.convert_to(
                &mut normalized,
                -1,
                alpha,
                NORMALIZED_MEAN - alpha * mean[0],
            )?;
            &normalized
        } else {
            gray
        };
        let mut pyr = Vector::<Mat>::new();
        video::build_optical_flow_pyramid(
            source,
            &mut pyr,
            Size::new(self.config.window_px, self.config.window_px),
            self.config.pyramid_levels,
            true,
            opencv::core::BORDER_REFLECT_101,
            opencv::core::BORDER_CONSTANT,
            true,
        )?;
        Ok(pyr)
    }

    fn lk(
        &self,
        from: &Vector<Mat>,
        to: &Vector<Mat>,
        p: Point2f,
        guess: Point2f,
    ) -> Result<Option<Point2f>, TrackError> {
        let prev = Vector::<Point2f>::from_iter([p]);
        let mut next = Vector::<Point2f>::from_iter([guess]);
        let mut status = Vector::<u8>::new();
        let mut err = Vector::<f32>::new();
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            self.config.max_iterations,
            self.config.epsilon_px,
        )?;
        video::calc_optical_flow_pyr_lk(
            from,
            to,
            &prev,
            &mut next,
            &mut status,
            &mut err,
            Size::new(self.config.window_px, self.config.window_px),
            self.config.pyramid_levels,
            criteria,
            video::OPTFLOW_USE_INITIAL_FLOW,
            1e-4,
        )?;
        if status.get(0)? == 0 {
            return Ok(None);
        }
        let q = next.get(0)?;
        Ok((q.x.is_finite() && q.y.is_finite()).then_some(q))
    }

    /// The `template_px`-square patch centred on `p` that covers `template_px · scale` image
    /// pixels (resized down: templates stay at the query's scale).
    fn patch(&self, gray: &Mat, p: PixelPoint, scale: f64) -> Result<Mat, TrackError> {
        let t = self.config.template_px;
        let side = scaled_side(t, scale);
        let mut patch = Mat::default();
        imgproc::get_rect_sub_pix(
            gray,
            Size::new(side, side),
            Point2f::new(p.x as f32, p.y as f32),
            &mut patch,
            CV_32F,
        )?;
        if side == t {
            return Ok(patch);
        }
        let mut resized = Mat::default();
        imgproc::resize(
            &patch,
            &mut resized,
            Size::new(t, t),
            0.0,
            0.0,
            imgproc::INTER_AREA,
        )?;
        Ok(resized)
    }

    /// Scales `scale · (1 + scale_step)^k` for k in `steps`, within [1 / max_scale, max_scale].
    fn scales_around(&self, scale: f64, steps: std::ops::RangeInclusive<i32>) -> Vec<f64> {
        let lo = 1.0 / self.config.max_scale;
        let mut out: Vec<f64> = steps
            .map(|k| {
                (scale * (1.0 + self.config.scale_step).powi(k)).clamp(lo, self.config.max_scale)
            })
            .collect();
        out.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        out
    }

    /// One tracking step from the previous frame (pyramid `prev`) onto `frame`.
    fn step(
        &mut self,
        prev_pyr: &Vector<Mat>,
        next_pyr: &Vector<Mat>,
        frame: &Frame,
    ) -> Result<Estimate, TrackError> {
        let cfg = self.config.clone();
        let channel = self.channel(frame)?;
        let gray: &Mat = &channel;
        let track = self.track.as_ref().expect("step needs a track");
        let p = track.position;
        let scale = track.scale;
        let prediction = PixelPoint::new(p.x + track.velocity.0, p.y + track.velocity.1);
        // (position, appearance score, confidence, scale)
        let mut accepted: Option<(PixelPoint, f64, f64, f64)> = None;

        if track.visible {
            let p32 = Point2f::new(p.x as f32, p.y as f32);
            let guess = Point2f::new(prediction.x as f32, prediction.y as f32);
            if let Some(q) = self.lk(prev_pyr, next_pyr, p32, guess)? {
                if let Some(back) = self.lk(next_pyr, prev_pyr, q, p32)? {
                    let fb_err =
                        f64::from(((back.x - p32.x).powi(2) + (back.y - p32.y).powi(2)).sqrt());
                    let qp = PixelPoint::new(f64::from(q.x), f64::from(q.y));
                    if fb_err <= cfg.fb_threshold_px && frame.contains(&qp) {
                        // Refine position and scale on the templates near the LK answer.
                        let (qp, new_scale) = match self.match_scaled(
                            gray,
                            qp,
                            cfg.refine_radius_px,
                            &self.scales_around(scale, -1..=1),
                            false,
                        )? {
                            Some(m) if m.score >= cfg.ncc_threshold && frame.contains(&m.point) => {
                                (m.point, m.scale)
                            }
                            _ => (qp, scale),
                        };
                        let patch = self.patch(gray, qp, new_scale)?;
                        let track = self.track.as_ref().expect("track");
                        let ncc_query = ncc(&patch, &track.query_template)?;
                        let ncc_recent = ncc(&patch, &track.recent_template)?;
                        let score = ncc_query.max(ncc_recent);
                        if score >= cfg.ncc_threshold && ncc_query >= cfg.ncc_query_floor {
                            let confidence =
                                score.clamp(0.0, 1.0) * (1.0 - 0.5 * fb_err / cfg.fb_threshold_px);
                            accepted = Some((qp, score, confidence, new_scale));
                        }
                    }
                }
            }
        }
        if accepted.is_none() {
            accepted = self.redetect(gray, prediction)?;
        }

        let track = self.track.as_mut().expect("track");
        let estimate = match accepted {
            Some((q, score, confidence, new_scale)) => {
                let v = (q.x - p.x, q.y - p.y);
                let a = cfg.velocity_smoothing;
                track.velocity = if track.visible {
                    (
                        a * v.0 + (1.0 - a) * track.velocity.0,
                        a * v.1 + (1.0 - a) * track.velocity.1,
                    )
                } else {
                    (0.0, 0.0)
                };
                track.position = q;
                track.visible = true;
                track.scale = new_scale;
                track.lost_frames = 0;
                if score >= cfg.template_update_threshold {
                    let patch = self.patch(gray, q, new_scale)?;
                    let track = self.track.as_mut().expect("track");
                    track.recent_template = patch;
                }
                Estimate {
                    point: q,
                    visible: true,
                    confidence: confidence as f32,
                }
            }
            None => {
                // Coast on the damped velocity so the search window follows the motion.
                track.position = prediction;
                track.velocity = (
                    track.velocity.0 * (1.0 - cfg.velocity_smoothing),
                    track.velocity.1 * (1.0 - cfg.velocity_smoothing),
                );
                track.visible = false;
                track.lost_frames = track.lost_frames.saturating_add(1);
                Estimate {
                    point: prediction,
                    visible: false,
                    confidence: 0.0,
                }
            }
        };
        let track = self.track.as_mut().expect("track");
        track.last_seq = frame.seq;
        Ok(estimate)
    }

    /// Best match of either template within `radius_px` of `center` over `scales`: the image
    /// window is resized by 1/scale so the templates keep the query's resolution; `radius_px`
    /// is in template (query-scale) pixels.
    fn match_scaled(
        &self,
        gray: &Mat,
        center: PixelPoint,
        radius_px: i32,
        scales: &[f64],
        with_recent: bool,
    ) -> Result<Option<ScaledMatch>, TrackError> {
        let track = self.track.as_ref().expect("track");
        let t = self.config.template_px;
        let half_t = t / 2;
        let mut best: Option<ScaledMatch> = None;
        for &scale in scales {
            let half = f64::from(radius_px + half_t) * scale;
            let x0 = ((center.x - half).floor() as i32).max(0);
            let y0 = ((center.y - half).floor() as i32).max(0);
            let x1 = ((center.x + half).ceil() as i32 + 1).min(gray.cols());
            let y1 = ((center.y + half).ceil() as i32 + 1).min(gray.rows());
            let (w, h) = (x1 - x0, y1 - y0);
            let (rw, rh) = (
                (f64::from(w) / scale).round() as i32,
                (f64::from(h) / scale).round() as i32,
            );
            if w < 1 || h < 1 || rw < t || rh < t {
                continue;
            }
            let region = Mat::roi(gray, Rect::new(x0, y0, w, h))?;
            let mut region_f = Mat::default();
            region.convert_to(&mut region_f, CV_32F, 1.0, 0.0)?;
            let region_f = if rw == w && rh == h {
                region_f
            } else {
                let mut resized = Mat::default();
                let interpolation = if scale > 1.0 {
                    imgproc::INTER_AREA
                } else {
                    imgproc::INTER_LINEAR
                };
                imgproc::resize(
                    &region_f,
                    &mut resized,
                    Size::new(rw, rh),
                    0.0,
                    0.0,
                    interpolation,
                )?;
                resized
            };
            let (sx, sy) = (f64::from(w) / f64::from(rw), f64::from(h) / f64::from(rh));
            let templates: &[&Mat] = if with_recent {
                &[&track.query_template, &track.recent_template]
            } else {
                &[&track.query_template]
            };
            for template in templates {
                let mut result = Mat::default();
                if self.match_weights.empty() {
                    imgproc::match_template(
                        &region_f,
                        *template,
                        &mut result,
                        imgproc::TM_CCOEFF_NORMED,
                        &no_array(),
                    )?;
                } else {
                    imgproc::match_template(
                        &region_f,
                        *template,
                        &mut result,
                        imgproc::TM_CCOEFF_NORMED,
                        &self.match_weights,
                    )?;
                }
                let mut max_val = 0.0;
                let mut max_loc = Point::default();
                opencv::core::min_max_loc(
                    &result,
                    None,
                    Some(&mut max_val),
                    None,
                    Some(&mut max_loc),
                    &no_array(),
                )?;
                if !max_val.is_finite() || best.as_ref().is_some_and(|b| b.score >= max_val) {
                    continue;
                }
                let (dx, dy) = subpixel_peak(&result, max_loc)?;
                // Distinctiveness: blank the peak's neighbourhood and look for a rival.
                let mut rivals = result.clone();
                let blank = Rect::new(max_loc.x - t / 2, max_loc.y - t / 2, t, t)
                    & Rect::new(0, 0, rivals.cols(), rivals.rows());
                Mat::roi_mut(&mut rivals, blank)?
                    .set_to(&opencv::core::Scalar::all(-1.0), &no_array())?;
                let mut rival = -1.0;
                opencv::core::min_max_loc(
                    &rivals,
                    None,
                    Some(&mut rival),
                    None,
                    None,
                    &no_array(),
                )?;
                best = Some(ScaledMatch {
                    point: PixelPoint::new(
                        f64::from(x0) + (f64::from(max_loc.x + half_t) + dx + 0.5) * sx - 0.5,
                        f64::from(y0) + (f64::from(max_loc.y + half_t) + dy + 0.5) * sy - 0.5,
                    ),
                    scale,
                    score: max_val,
                    rival,
                });
            }
        }
        Ok(best)
    }

    /// Searches both templates around `center` over a range of scales, in a window that widens
    /// while the point stays lost; returns the best location when it scores enough and stands
    /// out from its rivals.
    fn redetect(
        &self,
        gray: &Mat,
        center: PixelPoint,
    ) -> Result<Option<(PixelPoint, f64, f64, f64)>, TrackError> {
        let track = self.track.as_ref().expect("track");
        let radius = (self.config.search_radius_px
            + self.config.search_growth_px * track.lost_frames.min(1000) as i32)
            .min(self.config.max_search_radius_px);
        let scales = self.scales_around(track.scale, REDETECT_SCALE_STEPS);
        Ok(self
            .match_scaled(gray, center, radius, &scales, true)?
            .filter(|m| {
                m.score >= self.config.redetect_threshold
                    && m.score - m.rival >= self.config.redetect_margin
            })
            // Only an LK step's appearance score may refresh the recent template.
            .map(|m| (m.point, 0.0, m.score.clamp(0.0, 1.0), m.scale)))
    }
}

/// Scale steps searched around the last scale when re-detecting (the target may have grown
/// while LK was still following it at a stale scale, or while lost).
const REDETECT_SCALE_STEPS: std::ops::RangeInclusive<i32> = -4..=8;

/// A template match: where, at which scale, its score and the best score elsewhere in the window.
struct ScaledMatch {
    point: PixelPoint,
    scale: f64,
    score: f64,
    rival: f64,
}

/// Odd patch side covering `template_px · scale` pixels.
fn scaled_side(template_px: i32, scale: f64) -> i32 {
    let side = ((f64::from(template_px) * scale).round() as i32).max(5);
    if side % 2 == 0 {
        side + 1
    } else {
        side
    }
}

/// Parabolic sub-pixel offset of a correlation peak (zero at the border of the map).
fn subpixel_peak(result: &Mat, at: Point) -> Result<(f64, f64), TrackError> {
    let v =
        |x: i32, y: i32| -> Result<f64, TrackError> { Ok(f64::from(*result.at_2d::<f32>(y, x)?)) };
    let offset = |a: f64, b: f64, c: f64| {
        let denom = a - 2.0 * b + c;
        if denom.abs() > 1e-9 {
            (0.5 * (a - c) / denom).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    };
    let dx = if at.x > 0 && at.x + 1 < result.cols() {
        offset(v(at.x - 1, at.y)?, v(at.x, at.y)?, v(at.x + 1, at.y)?)
    } else {
        0.0
    };
    let dy = if at.y > 0 && at.y + 1 < result.rows() {
        offset(v(at.x, at.y - 1)?, v(at.x, at.y)?, v(at.x, at.y + 1)?)
    } else {
        0.0
    };
    Ok((dx, dy))
}

/// Zero-mean normalised cross-correlation of two equal-size CV_32F patches (0 for a flat patch).
pub fn ncc(a: &Mat, b: &Mat) -> Result<f64, TrackError> {
    let a = a.data_typed::<f32>()?;
    let b = b.data_typed::<f32>()?;
    if a.len() != b.len() || a.is_empty() {
        return Ok(0.0);
    }
    let n = a.len() as f64;
    let (sa, sb) = a.iter().zip(b).fold((0.0f64, 0.0f64), |(sa, sb), (x, y)| {
        (sa + f64::from(*x), sb + f64::from(*y))
    });
    let (ma, mb) = (sa / n, sb / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        let (dx, dy) = (f64::from(*x) - ma, f64::from(*y) - mb);
        sab += dx * dy;
        saa += dx * dx;
        sbb += dy * dy;
    }
    // A flat patch (std below a tenth of a grey level) carries no appearance information.
    let flat = 0.01 * n;
    if saa < flat || sbb < flat {
        return Ok(0.0);
    }
    Ok(sab / (saa * sbb).sqrt())
}

impl Backend for LkBackend {
    fn name(&self) -> &'static str {
        "lk"
    }

    fn needs_color(&self) -> bool {
        self.config.color_projection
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
        self.projection = if self.config.color_projection {
            self.color_axis(frame, point)?
        } else {
            None
        };
        let template = {
            let channel = self.channel(frame)?;
            self.patch(&channel, point, 1.0)?
        };
        self.track = Some(Track {
            recent_template: template.clone(),
            query_template: template,
            position: point,
            visible: true,
            velocity: (0.0, 0.0),
            last_seq: frame.seq,
            scale: 1.0,
            lost_frames: 0,
        });
        let mut prev_pyr = self.pyramid(frame)?;
        let mut out = Vec::new();
        for i in query_index + 1..history.len() {
            let next = history.get(i).expect("index in range");
            let next_pyr = self.pyramid(next)?;
            out.push(self.step(&prev_pyr, &next_pyr, next)?);
            prev_pyr = next_pyr;
        }
        let last_seq = history
            .get(history.len() - 1)
            .map(|f| f.seq)
            .unwrap_or(frame.seq);
        self.cached_pyramid = Some((last_seq, prev_pyr));
        Ok(out)
    }

    fn advance(&mut self, history: &History) -> Result<Estimate, TrackError> {
        let newest = history
            .newest()
            .ok_or_else(|| TrackError::BadImage("empty history".into()))?;
        let Some(track) = &self.track else {
            return Err(TrackError::BadImage("no active track".into()));
        };
        // The previous frame is the one the track last saw; when it is no longer kept (a gap),
        // fall back to the frame before the newest.
        let prev_index = history
            .index_of_seq(track.last_seq)
            .or_else(|| history.len().checked_sub(2))
            .ok_or_else(|| TrackError::BadImage("need two frames".into()))?;
        let prev = history.get(prev_index).expect("index in range");
        let prev_pyr = match self.cached_pyramid.take() {
            Some((seq, pyr)) if seq == prev.seq => pyr,
            _ => self.pyramid(prev)?,
        };
        let next_pyr = self.pyramid(newest)?;
        let estimate = self.step(&prev_pyr, &next_pyr, newest)?;
        self.cached_pyramid = Some((newest.seq, next_pyr));
        Ok(estimate)
    }

    fn reset(&mut self) {
        self.track = None;
        self.cached_pyramid = None;
        self.projection = None;
    }
}
