//! Depth images as REP-118 defines them (32FC1 metres, 16UC1 millimetres; 0 and NaN invalid)
//! and the robust depth at a pixel: the median of the valid depths in a small window.

use msgs::sensor_msgs::msg::Image;
use node_runtime::{DropReason, Invalid};

/// Millimetres per metre (16UC1 depth).
const MM_PER_M: f64 = 1000.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthEncoding {
    /// 32-bit float metres.
    Float32Metres,
    /// 16-bit unsigned millimetres.
    U16Millimetres,
}

impl DepthEncoding {
    fn bytes_per_pixel(self) -> usize {
        match self {
            Self::Float32Metres => 4,
            Self::U16Millimetres => 2,
        }
    }
}

/// A validated depth image (the message's buffer, read in place).
#[derive(Debug, Clone)]
pub struct DepthImage {
    pub width: u32,
    pub height: u32,
    encoding: DepthEncoding,
    big_endian: bool,
    step: usize,
    data: Vec<u8>,
}

fn invalid(reason: DropReason, detail: String) -> Invalid {
    Invalid { reason, detail }
}

impl DepthImage {
    /// Checks encoding, size and buffer length; keeps the buffer.
    pub fn from_image(image: Image) -> Result<Self, Invalid> {
        let encoding = match image.encoding.as_str() {
            "32FC1" => DepthEncoding::Float32Metres,
            "16UC1" | "mono16" => DepthEncoding::U16Millimetres,
            other => {
                return Err(invalid(
                    DropReason::Malformed,
                    format!("depth encoding '{other}' (expected 32FC1 or 16UC1)"),
                ))
            }
        };
        if image.width == 0 || image.height == 0 {
            return Err(invalid(
                DropReason::WrongLength,
                format!("depth image is {}x{}", image.width, image.height),
            ));
        }
        let row_bytes = image.width as usize * encoding.bytes_per_pixel();
        let step = image.step as usize;
        if step < row_bytes {
            return Err(invalid(
                DropReason::WrongLength,
                format!("depth step {step} < {row_bytes} bytes per row"),
            ));
        }
        let needed = step * (image.height as usize - 1) + row_bytes;
        if image.data.len() < needed {
            return Err(invalid(
                DropReason::WrongLength,
                format!(
                    "depth data has {} bytes, {}x{} {} needs {needed}",
                    image.data.len(),
                    image.width,
                    image.height,
                    image.encoding
                ),
            ));
        }
        Ok(DepthImage {
            width: image.width,
            height: image.height,
            encoding,
            big_endian: image.is_bigendian != 0,
            step,
            data: image.data,
        })
    }

    /// Depth at pixel (u, v) in metres; `None` where the sensor has no value (0, NaN, inf).
    pub fn depth_m(&self, u: u32, v: u32) -> Option<f64> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let at = v as usize * self.step + u as usize * self.encoding.bytes_per_pixel();
        let depth = match self.encoding {
            DepthEncoding::Float32Metres => {
                let b: [u8; 4] = self.data[at..at + 4].try_into().ok()?;
                f64::from(if self.big_endian {
                    f32::from_be_bytes(b)
                } else {
                    f32::from_le_bytes(b)
                })
            }
            DepthEncoding::U16Millimetres => {
                let b: [u8; 2] = self.data[at..at + 2].try_into().ok()?;
                let mm = if self.big_endian {
                    u16::from_be_bytes(b)
                } else {
                    u16::from_le_bytes(b)
                };
                f64::from(mm) / MM_PER_M
            }
        };
        (depth.is_finite() && depth != 0.0).then_some(depth)
    }

    /// Median of the valid depths within `min_m..=max_m` in the `window_px` × `window_px`
    /// window centred on (u, v) (clipped at the borders), with the number of valid samples;
    /// `None` when the window holds none. A median rather than the centre pixel because
    /// stereo depth has holes and flying pixels at edges.
    pub fn robust_depth_m(
        &self,
        u: u32,
        v: u32,
        window_px: u32,
        min_m: f64,
        max_m: f64,
    ) -> Option<(f64, usize)> {
        let half = window_px / 2;
        let mut samples = Vec::with_capacity((window_px * window_px) as usize);
        for y in v.saturating_sub(half)..=(v + half).min(self.height - 1) {
            for x in u.saturating_sub(half)..=(u + half).min(self.width - 1) {
                if let Some(d) = self.depth_m(x, y) {
                    if d >= min_m && d <= max_m {
                        samples.push(d);
                    }
                }
            }
        }
        if samples.is_empty() {
            return None;
        }
        samples.sort_by(f64::total_cmp);
        let n = samples.len();
        let median = if n % 2 == 1 {
            samples[n / 2]
        } else {
            0.5 * (samples[n / 2 - 1] + samples[n / 2])
        };
        Some((median, n))
    }
}

/// A `width` × `height` 32FC1 image filled by `depth_at(u, v)` (tests, simulators).
pub fn float_depth_image(width: u32, height: u32, depth_at: impl Fn(u32, u32) -> f32) -> Image {
    let mut data = Vec::with_capacity((width * height * 4) as usize);
    for v in 0..height {
        for u in 0..width {
            data.extend_from_slice(&depth_at(u, v).to_le_bytes());
        }
    }
    Image {
        height,
        width,
        encoding: "32FC1".into(),
        is_bigendian: 0,
        step: width * 4,
        data,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_ignores_holes_and_out_of_range_values() {
        let image = float_depth_image(10, 10, |u, v| match (u, v) {
            (5, 5) => f32::NAN,
            (4, 5) => 0.0,
            (6, 5) => 50.0,
            (5, 4) => 1.0,
            _ => 1.5,
        });
        let depth = DepthImage::from_image(image).unwrap();
        assert_eq!(depth.depth_m(5, 5), None);
        assert_eq!(depth.depth_m(4, 5), None);
        let (d, n) = depth.robust_depth_m(5, 5, 3, 0.1, 10.0).unwrap();
        assert_eq!(n, 6); // 9 minus NaN, zero and the 50 m outlier
        assert_eq!(d, 1.5);
        // Corner: the window is clipped, not wrapped.
        assert_eq!(depth.robust_depth_m(0, 0, 5, 0.1, 10.0), Some((1.5, 9)));
    }

    #[test]
    fn millimetre_images_and_bad_buffers() {
        let mut image = Image {
            height: 2,
            width: 2,
            encoding: "16UC1".into(),
            step: 4,
            data: [0u16, 1234, 800, 0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
            ..Default::default()
        };
        let depth = DepthImage::from_image(image.clone()).unwrap();
        assert_eq!(depth.depth_m(1, 0), Some(1.234));
        assert_eq!(depth.depth_m(0, 0), None);
        assert_eq!(depth.robust_depth_m(0, 0, 3, 0.1, 10.0), Some((1.017, 2)));
        image.data.pop();
        assert_eq!(
            DepthImage::from_image(image.clone()).unwrap_err().reason,
            DropReason::WrongLength
        );
        image.encoding = "rgb8".into();
        assert_eq!(
            DepthImage::from_image(image).unwrap_err().reason,
            DropReason::Malformed
        );
    }
}
