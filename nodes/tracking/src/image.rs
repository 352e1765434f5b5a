//! Pixel-format conversions between ROS image encodings and what the backends use.

use opencv::core::{Mat, CV_8UC1, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;

use crate::TrackError;

/// The 8-bit encodings the tracker accepts (sensor_msgs/Image `encoding`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PixelFormat {
    Mono8,
    Rgb8,
    Bgr8,
}

impl PixelFormat {
    /// Parses a ROS encoding name (`mono8`, `rgb8`, `bgr8`).
    pub fn from_ros_encoding(encoding: &str) -> Option<Self> {
        match encoding {
            "mono8" | "8UC1" => Some(Self::Mono8),
            "rgb8" => Some(Self::Rgb8),
            "bgr8" | "8UC3" => Some(Self::Bgr8),
            _ => None,
        }
    }
    pub fn channels(self) -> i32 {
        match self {
            Self::Mono8 => 1,
            Self::Rgb8 | Self::Bgr8 => 3,
        }
    }
    pub fn cv_type(self) -> i32 {
        match self {
            Self::Mono8 => CV_8UC1,
            Self::Rgb8 | Self::Bgr8 => CV_8UC3,
        }
    }
}

/// What the conversions accept: an owned Mat or a view of a borrowed buffer.
pub trait ImageView: MatTraitConst + opencv::core::ToInputArray {}
impl<T: MatTraitConst + opencv::core::ToInputArray> ImageView for T {}

fn check(image: &impl ImageView, format: PixelFormat) -> Result<(), TrackError> {
    if image.empty() {
        return Err(TrackError::BadImage("empty image".into()));
    }
    if image.typ() != format.cv_type() {
        return Err(TrackError::BadImage(format!(
            "image type {} does not match the {format:?} encoding",
            image.typ()
        )));
    }
    Ok(())
}

/// A CV_8UC1 copy of the image.
pub fn to_gray(image: &impl ImageView, format: PixelFormat) -> Result<Mat, TrackError> {
    check(image, format)?;
    let mut gray = Mat::default();
    match format {
        PixelFormat::Mono8 => image.copy_to(&mut gray)?,
        PixelFormat::Rgb8 => imgproc::cvt_color_def(image, &mut gray, imgproc::COLOR_RGB2GRAY)?,
        PixelFormat::Bgr8 => imgproc::cvt_color_def(image, &mut gray, imgproc::COLOR_BGR2GRAY)?,
    }
    Ok(gray)
}

/// A CV_8UC3 RGB copy of the image.
pub fn to_rgb(image: &impl ImageView, format: PixelFormat) -> Result<Mat, TrackError> {
    check(image, format)?;
    let mut rgb = Mat::default();
    match format {
        PixelFormat::Mono8 => imgproc::cvt_color_def(image, &mut rgb, imgproc::COLOR_GRAY2RGB)?,
        PixelFormat::Rgb8 => image.copy_to(&mut rgb)?,
        PixelFormat::Bgr8 => imgproc::cvt_color_def(image, &mut rgb, imgproc::COLOR_BGR2RGB)?,
    }
    Ok(rgb)
}

/// Wraps a tightly or loosely packed 8-bit buffer (`step` bytes per row) as an owned Mat.
pub fn mat_from_bytes(
    data: &[u8],
    width: u32,
    height: u32,
    step: u32,
    format: PixelFormat,
) -> Result<Mat, TrackError> {
    let row_bytes = width as usize * format.channels() as usize;
    if width == 0 || height == 0 || (step as usize) < row_bytes {
        return Err(TrackError::BadImage(format!(
            "{width}x{height} with step {step} is not a valid {format:?} image"
        )));
    }
    let needed = step as usize * (height as usize - 1) + row_bytes;
    if data.len() < needed {
        return Err(TrackError::BadImage(format!(
            "{} bytes of data, a {width}x{height} {format:?} image with step {step} needs {needed}",
            data.len()
        )));
    }
    let mut mat =
        Mat::new_rows_cols_with_default(height as i32, width as i32, format.cv_type(), 0.into())?;
    let out = mat.data_bytes_mut()?;
    for row in 0..height as usize {
        out[row * row_bytes..(row + 1) * row_bytes]
            .copy_from_slice(&data[row * step as usize..row * step as usize + row_bytes]);
    }
    Ok(mat)
}
