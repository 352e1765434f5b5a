//! Fisheye → pinhole undistortion through a precomputed OpenCV remap, and the pitch homography warp.

use nalgebra::{Matrix3, Rotation3, Vector2};
use opencv::core::{Mat, Scalar, Size, BORDER_CONSTANT, CV_32FC1};
use opencv::imgproc;
use opencv::prelude::*;

use crate::camera::{Fisheye624, Pinhole};
use crate::error::DataError;

/// Map value OpenCV reads as "outside the source" (gives the border colour, black).
const OUTSIDE_SOURCE_PX: f32 = -1.0;

/// Precomputed remap from a Fisheye624 image to a pinhole view sharing its optical centre.
pub struct Undistorter {
    pub source: Fisheye624,
    pub source_size: (u32, u32),
    pub target: Pinhole,
    map_x: Mat,
    map_y: Mat,
}

impl Undistorter {
    /// `r_source_target` takes target-camera ray directions into the source camera frame (identity for a
    /// plain undistortion; Aria's 90° turn for an upright view).
    pub fn new(
        source: &Fisheye624,
        source_size: (u32, u32),
        target: &Pinhole,
        r_source_target: &Rotation3<f64>,
    ) -> Result<Self, DataError> {
        let (rows, cols) = (target.height as i32, target.width as i32);
        let mut map_x = Mat::new_rows_cols_with_default(rows, cols, CV_32FC1, Scalar::all(0.0))?;
        let mut map_y = Mat::new_rows_cols_with_default(rows, cols, CV_32FC1, Scalar::all(0.0))?;
        {
            let xs = map_x.data_typed_mut::<f32>()?;
            let ys = map_y.data_typed_mut::<f32>()?;
            for v in 0..target.height {
                for u in 0..target.width {
                    let index = (v * target.width + u) as usize;
                    let ray = r_source_target * target.unproject(&Vector2::new(u as f64, v as f64));
                    let pixel = source.project(&ray).filter(|p| {
                        p.x >= 0.0
                            && p.y >= 0.0
                            && p.x <= (source_size.0 - 1) as f64
                            && p.y <= (source_size.1 - 1) as f64
                    });
                    let (x, y) = pixel
                        .map(|p| (p.x as f32, p.y as f32))
                        .unwrap_or((OUTSIDE_SOURCE_PX, OUTSIDE_SOURCE_PX));
                    xs[index] = x;
                    ys[index] = y;
                }
            }
        }
        Ok(Self {
            source: source.clone(),
            source_size,
            target: *target,
            map_x,
            map_y,
        })
    }

    /// Undistorts one image (any channel count; bilinear).
    pub fn apply(&self, image: &Mat) -> Result<Mat, DataError> {
        let size = image.size()?;
        if (size.width as u32, size.height as u32) != self.source_size {
            return Err(DataError::Image(format!(
                "image is {}x{}, the calibration is for {}x{}",
                size.width, size.height, self.source_size.0, self.source_size.1
            )));
        }
        let mut out = Mat::default();
        imgproc::remap(
            image,
            &mut out,
            &self.map_x,
            &self.map_y,
            imgproc::INTER_LINEAR,
            BORDER_CONSTANT,
            Scalar::all(0.0),
        )?;
        Ok(out)
    }
}

/// Warps an image by the homography `h` (source pixel → destination pixel) into `size`.
pub fn warp_homography(
    image: &Mat,
    h: &Matrix3<f64>,
    width: u32,
    height: u32,
) -> Result<Mat, DataError> {
    let mut m = Mat::new_rows_cols_with_default(3, 3, opencv::core::CV_64FC1, Scalar::all(0.0))?;
    for r in 0..3 {
        for c in 0..3 {
            *m.at_2d_mut::<f64>(r, c)? = h[(r as usize, c as usize)];
        }
    }
    let mut out = Mat::default();
    imgproc::warp_perspective(
        image,
        &mut out,
        &m,
        Size::new(width as i32, height as i32),
        imgproc::INTER_LINEAR,
        BORDER_CONSTANT,
        Scalar::all(0.0),
    )?;
    Ok(out)
}
