//! Goal pixel transfer from the navigation image to the reach camera's color image by feature
//! correspondence: a [`Matcher`] gives point correspondences between the two images, those whose
//! navigation point lies in the goal's neighbourhood are fitted with a RANSAC homography
//! (`cv::findHomography`), and the goal pixel is mapped through it. Too few inliers, a degenerate
//! homography or a result outside the reach image reject the transfer.

use msgs::sensor_msgs::msg::Image;
use node_runtime::drops::{DropReason, Invalid};
use opencv::calib3d;
use opencv::core::{self, DMatch, KeyPoint, Mat, Point2f, Ptr, Rect, Scalar, Vector};
use opencv::features2d::{BFMatcher, ORB_ScoreType, ORB, SIFT};
use opencv::prelude::*;

use nalgebra::{Isometry3, Point3};

use crate::params::{MatcherKind, TransferParams};
use crate::robot::DepthImage;
use vision_geometry::camera::PinholeCamera;

/// Why a transfer gave no pixel.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TransferError {
    #[error("{0} correspondences near the goal, fewer than the {1} a homography needs")]
    TooFewMatches(usize, usize),
    #[error("{inliers} homography inliers of {matches} matches, fewer than {min}")]
    TooFewInliers {
        inliers: usize,
        matches: usize,
        min: usize,
    },
    #[error("degenerate homography ({0})")]
    Degenerate(String),
    #[error("the goal maps to ({0:.1}, {1:.1}), outside the reach image")]
    OutsideImage(f64, f64),
    #[error("opencv: {0}")]
    OpenCv(String),
    #[error("onnx: {0}")]
    Onnx(String),
    #[error("bad matcher model: {0}")]
    BadModel(String),
    #[error("the navigation pixel's ray meets no surface the reach depth sees ({0})")]
    NoSurface(String),
}

impl From<opencv::Error> for TransferError {
    fn from(e: opencv::Error) -> Self {
        TransferError::OpenCv(e.to_string())
    }
}

/// An 8-bit single-channel image (row-major, no padding).
#[derive(Debug, Clone, PartialEq)]
pub struct GreyImage {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

impl GreyImage {
    /// From a sensor_msgs/Image in rgb8, bgr8, rgba8, bgra8 or mono8 (ITU-R 601 luma).
    pub fn from_image(msg: &Image) -> Result<Self, Invalid> {
        let channels = match msg.encoding.as_str() {
            "mono8" | "8UC1" => 1,
            "rgb8" | "bgr8" => 3,
            "rgba8" | "bgra8" => 4,
            other => {
                return Err(Invalid {
                    reason: DropReason::Malformed,
                    detail: format!(
                        "encoding {other} (expected rgb8, bgr8, rgba8, bgra8 or mono8)"
                    ),
                })
            }
        };
        let (w, h) = (msg.width as usize, msg.height as usize);
        let step = msg.step as usize;
        if w == 0 || h == 0 || step < w * channels || msg.data.len() < step * h {
            return Err(Invalid {
                reason: DropReason::WrongLength,
                detail: format!(
                    "{}x{} {} with step {} needs {} bytes, has {}",
                    msg.width,
                    msg.height,
                    msg.encoding,
                    msg.step,
                    step * h,
                    msg.data.len()
                ),
            });
        }
        // Weights of R, G, B (the order in memory depends on the encoding).
        let (wr, wg, wb) = (0.299f32, 0.587f32, 0.114f32);
        let bgr = msg.encoding.starts_with("bgr");
        let mut data = Vec::with_capacity(w * h);
        for row in msg.data.chunks(step).take(h) {
            if channels == 1 {
                data.extend_from_slice(&row[..w]);
                continue;
            }
            for px in row[..w * channels].chunks_exact(channels) {
                let (r, g, b) = if bgr {
                    (px[2], px[1], px[0])
                } else {
                    (px[0], px[1], px[2])
                };
                let y = wr * f32::from(r) + wg * f32::from(g) + wb * f32::from(b);
                data.push(y.round().clamp(0.0, 255.0) as u8);
            }
        }
        Ok(GreyImage {
            width: msg.width,
            height: msg.height,
            data,
        })
    }

    /// A copy as an OpenCV CV_8UC1 matrix.
    pub fn to_mat(&self) -> Result<Mat, TransferError> {
        let m = Mat::new_rows_cols_with_data(self.height as i32, self.width as i32, &self.data)?;
        Ok(m.try_clone()?)
    }

    pub fn contains(&self, x: f64, y: f64) -> bool {
        // Pixel centres are at integers: the image spans [-0.5, size - 0.5).
        x >= -0.5
            && y >= -0.5
            && x < f64::from(self.width) - 0.5
            && y < f64::from(self.height) - 0.5
    }
}

/// One point correspondence: a navigation-image point, the reach-image point it matches, and
/// the matcher's confidence in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    pub nav: (f64, f64),
    pub reach: (f64, f64),
    pub confidence: f32,
}

/// A correspondence backend. `near` and `radius_px` name the navigation-image neighbourhood
/// the caller uses; a backend may return correspondences elsewhere too (they are filtered).
pub trait Matcher: Send {
    fn name(&self) -> &'static str;
    fn correspondences(
        &mut self,
        nav: &GreyImage,
        near: (f64, f64),
        radius_px: f64,
        reach: &GreyImage,
    ) -> Result<Vec<Correspondence>, TransferError>;
}

/// The detector of a [`FeatureMatcher`].
enum Detector {
    Orb(Ptr<ORB>),
    Sift(Ptr<SIFT>),
}

/// OpenCV keypoints + descriptors (ORB or SIFT), brute-force k-NN (k = 2) with Lowe's ratio test.
pub struct FeatureMatcher {
    detector: Detector,
    ratio: f64,
}

// SAFETY: the OpenCV objects are owned by this value alone and used from one thread at a time
// (the node moves the matcher to a worker thread and back); OpenCV's detectors keep no
// thread-affine state.
unsafe impl Send for FeatureMatcher {}

/// ORB's defaults except the feature count: 8 levels at scale 1.2 cover the reach camera's
/// ~1.9x larger focal length plus the approach.
const ORB_SCALE_FACTOR: f32 = 1.2;
const ORB_LEVELS: i32 = 8;
const ORB_EDGE_THRESHOLD: i32 = 31;
const ORB_PATCH_SIZE: i32 = 31;
/// A lower FAST threshold than ORB's 20: the rendered scenes have little texture.
const ORB_FAST_THRESHOLD: i32 = 7;
/// SIFT: OpenCV's defaults with a lower contrast threshold, for the same reason.
const SIFT_OCTAVE_LAYERS: i32 = 3;
const SIFT_CONTRAST_THRESHOLD: f64 = 0.02;
const SIFT_EDGE_THRESHOLD: f64 = 10.0;
const SIFT_SIGMA: f64 = 1.6;

impl FeatureMatcher {
    pub fn new(kind: MatcherKind, max_features: u32, ratio: f64) -> Result<Self, TransferError> {
        let detector = match kind {
            MatcherKind::Orb => Detector::Orb(ORB::create(
                max_features as i32,
                ORB_SCALE_FACTOR,
                ORB_LEVELS,
                ORB_EDGE_THRESHOLD,
                0,
                2,
                ORB_ScoreType::HARRIS_SCORE,
                ORB_PATCH_SIZE,
                ORB_FAST_THRESHOLD,
            )?),
            MatcherKind::Sift => Detector::Sift(SIFT::create(
                max_features as i32,
                SIFT_OCTAVE_LAYERS,
                SIFT_CONTRAST_THRESHOLD,
                SIFT_EDGE_THRESHOLD,
                SIFT_SIGMA,
            )?),
            MatcherKind::Onnx | MatcherKind::DepthRay => {
                return Err(TransferError::BadModel(format!(
                    "the {} backend is not a FeatureMatcher",
                    kind.as_str()
                )))
            }
        };
        Ok(FeatureMatcher { detector, ratio })
    }

    fn detect(
        &mut self,
        image: &Mat,
        mask: &impl core::ToInputArray,
    ) -> Result<(Vector<KeyPoint>, Mat), TransferError> {
        let mut keypoints = Vector::<KeyPoint>::new();
        let mut descriptors = Mat::default();
        match &mut self.detector {
            Detector::Orb(d) => {
                d.detect_and_compute(image, mask, &mut keypoints, &mut descriptors, false)?
            }
            Detector::Sift(d) => {
                d.detect_and_compute(image, mask, &mut keypoints, &mut descriptors, false)?
            }
        }
        Ok((keypoints, descriptors))
    }

    fn norm(&self) -> i32 {
        match self.detector {
            Detector::Orb(_) => core::NORM_HAMMING,
            Detector::Sift(_) => core::NORM_L2,
        }
    }
}

impl Matcher for FeatureMatcher {
    fn name(&self) -> &'static str {
        match self.detector {
            Detector::Orb(_) => "orb",
            Detector::Sift(_) => "sift",
        }
    }

    fn correspondences(
        &mut self,
        nav: &GreyImage,
        near: (f64, f64),
        radius_px: f64,
        reach: &GreyImage,
    ) -> Result<Vec<Correspondence>, TransferError> {
        let nav_mat = nav.to_mat()?;
        let reach_mat = reach.to_mat()?;
        // Only the goal's neighbourhood of the navigation image is described.
        let mut mask = Mat::new_rows_cols_with_default(
            nav_mat.rows(),
            nav_mat.cols(),
            core::CV_8UC1,
            Scalar::all(0.0),
        )?;
        let (x0, y0) = (
            (near.0 - radius_px).max(0.0) as i32,
            (near.1 - radius_px).max(0.0) as i32,
        );
        let x1 = ((near.0 + radius_px) as i32 + 1).min(nav_mat.cols());
        let y1 = ((near.1 + radius_px) as i32 + 1).min(nav_mat.rows());
        if x1 <= x0 || y1 <= y0 {
            return Ok(Vec::new());
        }
        let mut roi = Mat::roi_mut(&mut mask, Rect::new(x0, y0, x1 - x0, y1 - y0))?;
        roi.set_to(&Scalar::all(255.0), &core::no_array())?;
        let (nav_kp, nav_desc) = self.detect(&nav_mat, &mask)?;
        let (reach_kp, reach_desc) = self.detect(&reach_mat, &core::no_array())?;
        if nav_kp.len() < 2 || reach_kp.len() < 2 {
            return Ok(Vec::new());
        }
        let matcher = BFMatcher::new(self.norm(), false)?;
        let mut knn = Vector::<Vector<DMatch>>::new();
        matcher.knn_train_match(
            &nav_desc,
            &reach_desc,
            &mut knn,
            2,
            &core::no_array(),
            false,
        )?;
        let mut out = Vec::new();
        for pair in knn.iter() {
            if pair.len() < 2 {
                continue;
            }
            let (best, second) = (pair.get(0)?, pair.get(1)?);
            if f64::from(best.distance) >= self.ratio * f64::from(second.distance) {
                continue;
            }
            let a = nav_kp.get(best.query_idx as usize)?.pt();
            let b = reach_kp.get(best.train_idx as usize)?.pt();
            let confidence = if second.distance > 0.0 {
                (1.0 - best.distance / second.distance).clamp(0.0, 1.0)
            } else {
                0.0
            };
            out.push(Correspondence {
                nav: (f64::from(a.x), f64::from(a.y)),
                reach: (f64::from(b.x), f64::from(b.y)),
                confidence,
            });
        }
        Ok(out)
    }
}

/// A transferred goal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transferred {
    /// The goal pixel in the reach color image.
    pub pixel: (f64, f64),
    pub inliers: usize,
    pub matches: usize,
}

/// Minimum point count of a homography.
const HOMOGRAPHY_MIN_POINTS: usize = 4;
/// RANSAC iterations and confidence of `findHomography`.
const RANSAC_MAX_ITERS: i32 = 2000;
const RANSAC_CONFIDENCE: f64 = 0.995;
/// A homography whose upper-left 2x2 determinant is outside this range folds or squashes the
/// neighbourhood: not a view change of a surface.
const DET_RANGE: (f64, f64) = (0.02, 50.0);

/// Transfers `goal` (a navigation-image pixel) into `reach` with `matcher`.
pub fn transfer(
    matcher: &mut dyn Matcher,
    nav: &GreyImage,
    goal: (f64, f64),
    reach: &GreyImage,
    params: &TransferParams,
) -> Result<Transferred, TransferError> {
    let radius = f64::from(params.patch_radius_px);
    let all = matcher.correspondences(nav, goal, radius, reach)?;
    let near: Vec<&Correspondence> = all
        .iter()
        .filter(|c| (c.nav.0 - goal.0).abs() <= radius && (c.nav.1 - goal.1).abs() <= radius)
        .collect();
    let needed = HOMOGRAPHY_MIN_POINTS.max(params.min_inliers as usize);
    if near.len() < needed {
        return Err(TransferError::TooFewMatches(near.len(), needed));
    }
    let src: Vector<Point2f> = near
        .iter()
        .map(|c| Point2f::new(c.nav.0 as f32, c.nav.1 as f32))
        .collect();
    let dst: Vector<Point2f> = near
        .iter()
        .map(|c| Point2f::new(c.reach.0 as f32, c.reach.1 as f32))
        .collect();
    let mut mask = Mat::default();
    let h = calib3d::find_homography_ext(
        &src,
        &dst,
        calib3d::RANSAC,
        params.ransac_reproj_px,
        &mut mask,
        RANSAC_MAX_ITERS,
        RANSAC_CONFIDENCE,
    )?;
    if h.empty() {
        return Err(TransferError::Degenerate("no homography found".into()));
    }
    let inliers = core::count_non_zero(&mask)? as usize;
    if inliers < params.min_inliers as usize {
        return Err(TransferError::TooFewInliers {
            inliers,
            matches: near.len(),
            min: params.min_inliers as usize,
        });
    }
    let at = |r: i32, c: i32| -> Result<f64, TransferError> { Ok(*h.at_2d::<f64>(r, c)?) };
    let det = at(0, 0)? * at(1, 1)? - at(0, 1)? * at(1, 0)?;
    let w = at(2, 0)? * goal.0 + at(2, 1)? * goal.1 + at(2, 2)?;
    if !(DET_RANGE.0..=DET_RANGE.1).contains(&det) || w.abs() < 1e-9 {
        return Err(TransferError::Degenerate(format!(
            "det {det:.3e}, w {w:.3e}"
        )));
    }
    let x = (at(0, 0)? * goal.0 + at(0, 1)? * goal.1 + at(0, 2)?) / w;
    let y = (at(1, 0)? * goal.0 + at(1, 1)? * goal.1 + at(1, 2)?) / w;
    if !x.is_finite() || !y.is_finite() || !reach.contains(x, y) {
        return Err(TransferError::OutsideImage(x, y));
    }
    Ok(Transferred {
        pixel: (x, y),
        inliers,
        matches: near.len(),
    })
}

/// The matcher the parameters name (None: depth_ray, which matches no features).
pub fn make_matcher(params: &TransferParams) -> Result<Option<Box<dyn Matcher>>, TransferError> {
    match params.matcher {
        MatcherKind::Orb | MatcherKind::Sift => Ok(Some(Box::new(FeatureMatcher::new(
            params.matcher,
            params.max_features,
            params.ratio,
        )?))),
        MatcherKind::Onnx => Ok(Some(Box::new(crate::onnx::OnnxMatcher::new(params)?))),
        MatcherKind::DepthRay => Ok(None),
    }
}

/// What a depth-ray transfer needs besides the pixel.
#[derive(Debug, Clone)]
pub struct RayScene<'a> {
    pub nav_camera: &'a PinholeCamera,
    pub reach_camera: &'a PinholeCamera,
    /// The navigation camera's optical frame in the reach camera's.
    pub nav_in_reach: &'a Isometry3<f64>,
    /// Registered to the reach color image.
    pub depth: &'a DepthImage,
    /// Valid reach depths (m).
    pub depth_range_m: (f64, f64),
}

/// Transfers `goal` by walking the navigation pixel's ray and finding where it meets the surface
/// the reach camera's depth image sees: the first sample in front of that surface followed by one
/// behind it, both within `ray_surface_tolerance_m` of it (a larger jump is an occlusion edge),
/// interpolated between the two. Needs no texture, only the fixed camera-to-camera transform.
pub fn transfer_by_depth(
    goal: (f64, f64),
    scene: &RayScene,
    params: &TransferParams,
) -> Result<Transferred, TransferError> {
    let ray = scene.nav_camera.deproject(goal.0, goal.1, 1.0).coords;
    let reach_size = (scene.reach_camera.width, scene.reach_camera.height);
    let (z_min, z_max) = scene.depth_range_m;
    let step = params.ray_step_m;
    let tolerance = params.ray_surface_tolerance_m;
    let mut previous: Option<(f64, f64)> = None;
    let mut seen = false;
    let mut z = z_min;
    while z <= z_max + 1.0 {
        let p = scene.nav_in_reach * Point3::from(ray * z);
        let sample = scene
            .reach_camera
            .project(&p)
            .filter(|&(u, v)| scene.reach_camera.contains(u, v))
            .and_then(|(u, v)| {
                scene
                    .depth
                    .median_at(u, v, reach_size, 1, scene.depth_range_m)
                    .map(|d| p.z - d)
            });
        if let Some(r) = sample {
            seen = true;
            if let Some((z0, r0)) = previous {
                if r0 < 0.0 && r >= 0.0 && -r0 <= tolerance && r <= tolerance {
                    let hit = z0 + (z - z0) * (-r0) / (r - r0);
                    let p = scene.nav_in_reach * Point3::from(ray * hit);
                    // Between two samples in front of the camera, so in front too.
                    if let Some(pixel) = scene.reach_camera.project(&p) {
                        return Ok(Transferred {
                            pixel,
                            inliers: 0,
                            matches: 0,
                        });
                    }
                }
            }
        }
        previous = sample.map(|r| (z, r));
        z += step;
    }
    Err(TransferError::NoSurface(if seen {
        "occluded or out of depth range".into()
    } else {
        "the ray never enters the reach image".into()
    }))
}
