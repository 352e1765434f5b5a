//! Synthetic image sequences with exact ground truth for tracking tests and the benchmark.
//!
//! A scene is a set of textured planar layers. Each layer has, per frame, the homography from its
//! texture to the image and a depth (for ordering and for "behind the camera"). Planar homography
//! scenes have one layer; 3D scenes have several planes seen by a moving pinhole camera, so points
//! on nearer planes occlude farther ones with parallax. On top come an optional moving occluder
//! (a disc with its own texture), motion blur on some frames and brightness/contrast changes.
//! Ground truth of a point on layer `l` at texture coordinates `q` is `H_l(t) q`; it is visible
//! when it lies in the image, its layer is the front-most one at that pixel and the occluder
//! does not cover it.

use nalgebra::{Matrix3, Rotation3, Vector2, Vector3};
use opencv::core::{Mat, Point, Scalar, Size, CV_32F, CV_8UC1, CV_8UC3};
use opencv::imgproc;
use opencv::prelude::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use crate::TrackError;

pub const WIDTH: i32 = 640;
pub const HEIGHT: i32 = 480;

/// Ground truth for one point in one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    pub x: f64,
    pub y: f64,
    pub visible: bool,
}

/// A rendered sequence: RGB frames and per-point ground truth (`truth[point][frame]`).
pub struct Sequence {
    pub name: String,
    pub frames: Vec<Mat>,
    pub truth: Vec<Vec<GroundTruth>>,
}

/// How a scene moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// One textured plane under a smooth homography: pan (px/frame), rotation amplitude (rad),
    /// scale amplitude, perspective amplitude.
    Homography {
        pan_px: (f64, f64),
        rotation_rad: f64,
        scale: f64,
        perspective: f64,
    },
    /// Several planes at different depths seen by a camera translating (m/frame) and yawing
    /// sinusoidally (amplitude, rad).
    Camera3d {
        velocity_m: (f64, f64, f64),
        yaw_rad: f64,
        pitch_rad: f64,
    },
}

/// Everything that defines a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceSpec {
    pub name: String,
    pub seed: u64,
    pub frames: usize,
    pub points: usize,
    pub motion: Motion,
    /// A disc of this radius (px) crossing the first point's path between these frames.
    pub occluder: Option<(f64, usize, usize)>,
    /// Motion blur of this kernel length (px) on frames in [start, end).
    pub blur: Option<(i32, usize, usize)>,
    /// Peak relative gain change (0.3 = ±30 %) and bias (grey levels), sinusoidal over the sequence.
    pub brightness: Option<(f64, f64)>,
}

impl SequenceSpec {
    pub fn new(name: &str, seed: u64, motion: Motion) -> Self {
        Self {
            name: name.into(),
            seed,
            frames: 48,
            points: 8,
            motion,
            occluder: None,
            blur: None,
            brightness: None,
        }
    }
}

/// Nav-camera-like pinhole intrinsics: 90° horizontal field of view at 640×480, square pixels.
pub fn intrinsics() -> Matrix3<f64> {
    Matrix3::new(320.0, 0.0, 319.5, 0.0, 320.0, 239.5, 0.0, 0.0, 1.0)
}

/// A colour texture with detail at every scale (multi-octave noise plus random shapes).
pub fn texture(rng: &mut StdRng, width: i32, height: i32) -> Result<Mat, TrackError> {
    let mut acc =
        Mat::new_rows_cols_with_default(height, width, opencv::core::CV_32FC3, Scalar::all(0.0))?;
    let mut total_weight = 0.0;
    for octave_px in [4, 8, 16, 32, 64, 128] {
        let (w, h) = ((width / octave_px).max(2), (height / octave_px).max(2));
        let mut small =
            Mat::new_rows_cols_with_default(h, w, opencv::core::CV_32FC3, Scalar::all(0.0))?;
        for v in small.data_typed_mut::<opencv::core::Vec3f>()? {
            *v = opencv::core::Vec3f::from([
                rng.gen_range(0.0..255.0),
                rng.gen_range(0.0..255.0),
                rng.gen_range(0.0..255.0),
            ]);
        }
        let mut big = Mat::default();
        imgproc::resize(
            &small,
            &mut big,
            Size::new(width, height),
            0.0,
            0.0,
            imgproc::INTER_CUBIC,
        )?;
        let weight = (octave_px as f64).sqrt();
        let mut sum = Mat::default();
        opencv::core::add_weighted(&acc, 1.0, &big, weight, 0.0, &mut sum, -1)?;
        acc = sum;
        total_weight += weight;
    }
    let mut tex = Mat::default();
    // Stretch the averaged noise back to a usable contrast around mid-grey.
    acc.convert_to(&mut tex, CV_8UC3, 2.2 / total_weight, -0.6 * 255.0)?;
    let shapes = (width * height / 6000).max(8);
    for _ in 0..shapes {
        let color = Scalar::new(
            rng.gen_range(0.0..255.0),
            rng.gen_range(0.0..255.0),
            rng.gen_range(0.0..255.0),
            0.0,
        );
        let c = Point::new(rng.gen_range(0..width), rng.gen_range(0..height));
        let r = rng.gen_range(3..18);
        if rng.gen_bool(0.5) {
            imgproc::circle(&mut tex, c, r, color, -1, imgproc::LINE_AA, 0)?;
        } else {
            let rect = opencv::core::Rect::new(c.x, c.y, r * 2, rng.gen_range(3..30));
            imgproc::rectangle(&mut tex, rect, color, -1, imgproc::LINE_8, 0)?;
        }
    }
    Ok(tex)
}

fn to_cv(m: &Matrix3<f64>) -> Result<Mat, TrackError> {
    let rows = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    Ok(Mat::from_slice_2d(&rows)?)
}

struct Layer {
    texture: Mat,
    /// Texture → image homography per frame, and depth of the layer's centre (m; planar: 1).
    homographies: Vec<Matrix3<f64>>,
    depths: Vec<f64>,
    /// Whether every corner of the layer is in front of the camera (else it is not drawn).
    in_front: Vec<bool>,
}

fn apply(h: &Matrix3<f64>, q: Vector2<f64>) -> Option<Vector2<f64>> {
    let p = h * Vector3::new(q.x, q.y, 1.0);
    (p.z > 1e-9).then(|| Vector2::new(p.x / p.z, p.y / p.z))
}

fn homography_layers(rng: &mut StdRng, spec: &SequenceSpec) -> Result<Vec<Layer>, TrackError> {
    let Motion::Homography {
        pan_px,
        rotation_rad,
        scale,
        perspective,
    } = spec.motion
    else {
        unreachable!()
    };
    let (tw, th) = (1600, 1200);
    let tex = texture(rng, tw, th)?;
    let phase: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
    let n = spec.frames as f64;
    let mut hs = Vec::new();
    for t in 0..spec.frames {
        let s = t as f64 / n;
        let w = std::f64::consts::TAU * s;
        let theta = rotation_rad * (w + phase).sin();
        let k = 1.0 + scale * (0.7 * w + phase).sin();
        let (c, si) = (theta.cos() * k, theta.sin() * k);
        let tx = pan_px.0 * t as f64;
        let ty = pan_px.1 * t as f64;
        let px = perspective * (w).sin() / 640.0;
        let py = perspective * (w + 1.0).cos() / 480.0;
        let to_tex_centre = Matrix3::new(
            1.0,
            0.0,
            -f64::from(tw) / 2.0,
            0.0,
            1.0,
            -f64::from(th) / 2.0,
            0.0,
            0.0,
            1.0,
        );
        let a = Matrix3::new(c, -si, tx, si, c, ty, px, py, 1.0);
        let to_image_centre = Matrix3::new(1.0, 0.0, 319.5, 0.0, 1.0, 239.5, 0.0, 0.0, 1.0);
        hs.push(to_image_centre * a * to_tex_centre);
    }
    Ok(vec![Layer {
        texture: tex,
        depths: vec![1.0; spec.frames],
        in_front: vec![true; spec.frames],
        homographies: hs,
    }])
}

fn camera3d_layers(rng: &mut StdRng, spec: &SequenceSpec) -> Result<Vec<Layer>, TrackError> {
    let Motion::Camera3d {
        velocity_m,
        yaw_rad,
        pitch_rad,
    } = spec.motion
    else {
        unreachable!()
    };
    let k = intrinsics();
    // Planes: (centre, yaw of the plane's normal, half width, half height, texture px per m).
    let mut planes = vec![(Vector3::new(0.0, 0.0, 7.0), 0.0, 9.0, 7.0, 110.0)];
    for _ in 0..4 {
        let z = rng.gen_range(2.5..5.0);
        let x = rng.gen_range(-1.6..1.6);
        let y = rng.gen_range(-0.9..0.9);
        let yaw = rng.gen_range(-0.5..0.5);
        let hw = rng.gen_range(0.35..0.8);
        let hh = rng.gen_range(0.3..0.7);
        planes.push((Vector3::new(x, y, z), yaw, hw, hh, 400.0));
    }
    let phase: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
    let mut layers = Vec::new();
    for (centre, yaw, hw, hh, px_per_m) in planes {
        let tw = (2.0 * hw * px_per_m) as i32;
        let th = (2.0 * hh * px_per_m) as i32;
        let tex = texture(rng, tw, th)?;
        let rot = Rotation3::from_axis_angle(&Vector3::y_axis(), yaw);
        let u = rot * Vector3::x(); // texture x direction (m per m)
        let v = Vector3::y(); // texture y direction (down, like the image)
        let origin = centre - u * hw - v * hh;
        let (mut hs, mut depths, mut fronts) = (Vec::new(), Vec::new(), Vec::new());
        for t in 0..spec.frames {
            let s = t as f64 / spec.frames as f64;
            let w = std::f64::consts::TAU * s;
            let cam_c = Vector3::new(velocity_m.0, velocity_m.1, velocity_m.2) * t as f64;
            let r_wc = Rotation3::from_euler_angles(
                pitch_rad * (w + phase).cos(),
                yaw_rad * (w + phase).sin(),
                0.0,
            );
            let r_cw = r_wc.inverse();
            let to_cam = |x: Vector3<f64>| r_cw * (x - cam_c);
            let su = r_cw * (u / px_per_m);
            let sv = r_cw * (v / px_per_m);
            let o = to_cam(origin);
            let m = Matrix3::from_columns(&[su, sv, o]);
            hs.push(k * m);
            depths.push(to_cam(centre).z);
            let corners = [
                origin,
                origin + u * 2.0 * hw,
                origin + v * 2.0 * hh,
                origin + u * 2.0 * hw + v * 2.0 * hh,
            ];
            fronts.push(corners.iter().all(|c| to_cam(*c).z > 0.2));
        }
        layers.push(Layer {
            texture: tex,
            homographies: hs,
            depths,
            in_front: fronts,
        });
    }
    Ok(layers)
}

/// Renders the sequence and its ground truth.
pub fn render(spec: &SequenceSpec) -> Result<Sequence, TrackError> {
    let mut rng = StdRng::seed_from_u64(spec.seed);
    let layers = match spec.motion {
        Motion::Homography { .. } => homography_layers(&mut rng, spec)?,
        Motion::Camera3d { .. } => camera3d_layers(&mut rng, spec)?,
    };
    let size = Size::new(WIDTH, HEIGHT);
    let mut frames = Vec::with_capacity(spec.frames);
    let mut labels = Vec::with_capacity(spec.frames);
    for t in 0..spec.frames {
        let mut canvas = Mat::new_rows_cols_with_default(HEIGHT, WIDTH, CV_8UC3, Scalar::all(0.0))?;
        let mut label =
            Mat::new_rows_cols_with_default(HEIGHT, WIDTH, CV_8UC1, Scalar::all(255.0))?;
        let mut order: Vec<usize> = (0..layers.len())
            .filter(|l| layers[*l].in_front[t])
            .collect();
        order.sort_by(|a, b| layers[*b].depths[t].total_cmp(&layers[*a].depths[t]));
        for l in order {
            let layer = &layers[l];
            let h = to_cv(&layer.homographies[t])?;
            let mut warped = Mat::default();
            imgproc::warp_perspective(
                &layer.texture,
                &mut warped,
                &h,
                size,
                imgproc::INTER_LINEAR,
                opencv::core::BORDER_CONSTANT,
                Scalar::all(0.0),
            )?;
            let ones = Mat::new_rows_cols_with_default(
                layer.texture.rows(),
                layer.texture.cols(),
                CV_8UC1,
                Scalar::all(255.0),
            )?;
            let mut mask = Mat::default();
            imgproc::warp_perspective(
                &ones,
                &mut mask,
                &h,
                size,
                imgproc::INTER_NEAREST,
                opencv::core::BORDER_CONSTANT,
                Scalar::all(0.0),
            )?;
            warped.copy_to_masked(&mut canvas, &mask)?;
            label.set_to(&Scalar::all(l as f64), &mask)?;
        }
        frames.push(canvas);
        labels.push(label);
    }

    // Query points: random pixels of frame 0 away from the border and from layer edges.
    let margin = 24;
    let mut points: Vec<(usize, Vector2<f64>)> = Vec::new();
    let mut attempts = 0;
    while points.len() < spec.points && attempts < 10_000 {
        attempts += 1;
        let x = rng.gen_range(margin..WIDTH - margin);
        let y = rng.gen_range(margin..HEIGHT - margin);
        let l = *labels[0].at_2d::<u8>(y, x)? as usize;
        if l >= layers.len() {
            continue;
        }
        let edge = 6;
        let mut uniform = true;
        for (dx, dy) in [(-edge, 0), (edge, 0), (0, -edge), (0, edge)] {
            if *labels[0].at_2d::<u8>(y + dy, x + dx)? as usize != l {
                uniform = false;
            }
        }
        if !uniform {
            continue;
        }
        let h_inv = layers[l].homographies[0]
            .try_inverse()
            .expect("homography is invertible");
        let q = apply(&h_inv, Vector2::new(f64::from(x), f64::from(y))).expect("in front");
        points.push((l, q));
    }

    let mut truth: Vec<Vec<GroundTruth>> = points
        .iter()
        .map(|(l, q)| {
            (0..spec.frames)
                .map(|t| {
                    let layer = &layers[*l];
                    match apply(&layer.homographies[t], *q).filter(|_| layer.in_front[t]) {
                        Some(p) => {
                            let inside = p.x >= 0.0
                                && p.y >= 0.0
                                && p.x <= f64::from(WIDTH - 1)
                                && p.y <= f64::from(HEIGHT - 1);
                            let front = inside
                                && labels[t]
                                    .at_2d::<u8>(p.y.round() as i32, p.x.round() as i32)
                                    .map(|v| *v as usize == *l)
                                    .unwrap_or(false);
                            GroundTruth {
                                x: p.x,
                                y: p.y,
                                visible: front,
                            }
                        }
                        None => GroundTruth {
                            x: f64::NAN,
                            y: f64::NAN,
                            visible: false,
                        },
                    }
                })
                .collect()
        })
        .collect();

    if let Some((radius, start, end)) = spec.occluder {
        // The disc crosses the first point's track at the middle of [start, end).
        let occ_tex = texture(
            &mut rng,
            (radius * 2.0) as i32 + 2,
            (radius * 2.0) as i32 + 2,
        )?;
        let mid = (start + end) / 2;
        let target = truth
            .first()
            .map(|g| g[mid.min(spec.frames - 1)])
            .unwrap_or(GroundTruth {
                x: 320.0,
                y: 240.0,
                visible: true,
            });
        let span = (end - start).max(1) as f64;
        let dir: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
        let travel = 4.0 * radius;
        for t in start..end.min(spec.frames) {
            let s = (t as f64 - start as f64) / span - 0.5;
            let cx = target.x + dir.cos() * travel * s;
            let cy = target.y + dir.sin() * travel * s;
            let mut disc =
                Mat::new_rows_cols_with_default(HEIGHT, WIDTH, CV_8UC1, Scalar::all(0.0))?;
            imgproc::circle(
                &mut disc,
                Point::new(cx.round() as i32, cy.round() as i32),
                radius as i32,
                Scalar::all(255.0),
                -1,
                imgproc::LINE_8,
                0,
            )?;
            let shift = Matrix3::new(
                1.0,
                0.0,
                cx - radius - 1.0,
                0.0,
                1.0,
                cy - radius - 1.0,
                0.0,
                0.0,
                1.0,
            );
            let mut warped = Mat::default();
            imgproc::warp_perspective(
                &occ_tex,
                &mut warped,
                &to_cv(&shift)?,
                size,
                imgproc::INTER_LINEAR,
                opencv::core::BORDER_REFLECT,
                Scalar::all(0.0),
            )?;
            warped.copy_to_masked(&mut frames[t], &disc)?;
            for g in truth.iter_mut() {
                let p = &mut g[t];
                if p.visible && ((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt() <= radius + 1.0 {
                    p.visible = false;
                }
            }
        }
    }

    if let Some((length, start, end)) = spec.blur {
        let mut kernel = Mat::new_rows_cols_with_default(length, length, CV_32F, Scalar::all(0.0))?;
        let angle: f64 = rng.gen_range(0.0..std::f64::consts::PI);
        let c = f64::from(length - 1) / 2.0;
        imgproc::line(
            &mut kernel,
            Point::new(
                (c - angle.cos() * c).round() as i32,
                (c - angle.sin() * c).round() as i32,
            ),
            Point::new(
                (c + angle.cos() * c).round() as i32,
                (c + angle.sin() * c).round() as i32,
            ),
            Scalar::all(1.0),
            1,
            imgproc::LINE_AA,
            0,
        )?;
        let sum = opencv::core::sum_elems(&kernel)?[0];
        let mut kernel_n = Mat::default();
        kernel.convert_to(&mut kernel_n, CV_32F, 1.0 / sum, 0.0)?;
        for frame in frames.iter_mut().take(end.min(spec.frames)).skip(start) {
            let mut out = Mat::default();
            imgproc::filter_2d(
                frame,
                &mut out,
                -1,
                &kernel_n,
                Point::new(-1, -1),
                0.0,
                opencv::core::BORDER_REFLECT,
            )?;
            *frame = out;
        }
    }

    if let Some((gain, bias)) = spec.brightness {
        for (t, frame) in frames.iter_mut().enumerate() {
            let w = std::f64::consts::TAU * t as f64 / spec.frames as f64;
            let mut out = Mat::default();
            frame.convert_to(&mut out, -1, 1.0 + gain * w.sin(), bias * (1.5 * w).sin())?;
            *frame = out;
        }
    }

    // OpenCV draws in BGR order; the frames are handed out as RGB.
    for frame in frames.iter_mut() {
        let mut rgb = Mat::default();
        imgproc::cvt_color_def(frame, &mut rgb, imgproc::COLOR_BGR2RGB)?;
        *frame = rgb;
    }
    Ok(Sequence {
        name: spec.name.clone(),
        frames,
        truth,
    })
}

/// The benchmark's sequences: (tuning set, held-out set). Held-out sequences use other seeds and
/// other combinations of effects, and were not looked at while choosing the LK defaults.
pub fn benchmark_specs() -> (Vec<SequenceSpec>, Vec<SequenceSpec>) {
    let h = |pan: (f64, f64), rot: f64, scale: f64, persp: f64| Motion::Homography {
        pan_px: pan,
        rotation_rad: rot,
        scale,
        perspective: persp,
    };
    let c3 = |v: (f64, f64, f64), yaw: f64, pitch: f64| Motion::Camera3d {
        velocity_m: v,
        yaw_rad: yaw,
        pitch_rad: pitch,
    };
    let mut tuning = vec![
        SequenceSpec::new("h-pan", 11, h((3.0, 1.5), 0.05, 0.05, 0.0)),
        SequenceSpec::new("h-rot-zoom", 12, h((1.0, -1.0), 0.25, 0.2, 0.1)),
        SequenceSpec::new("h-perspective", 13, h((-2.0, 1.0), 0.1, 0.1, 0.35)),
        SequenceSpec::new("3d-strafe", 14, c3((0.02, 0.0, 0.01), 0.05, 0.02)),
        SequenceSpec::new("3d-forward-yaw", 15, c3((0.0, 0.005, 0.03), 0.15, 0.03)),
    ];
    let mut occluded = SequenceSpec::new("h-occluder", 16, h((2.0, 0.5), 0.05, 0.05, 0.05));
    occluded.occluder = Some((30.0, 14, 30));
    tuning.push(occluded);
    let mut blurred = SequenceSpec::new("h-blur", 17, h((2.0, 2.0), 0.08, 0.05, 0.0));
    blurred.blur = Some((11, 18, 24));
    tuning.push(blurred);
    let mut bright = SequenceSpec::new("h-brightness", 18, h((1.5, -1.0), 0.05, 0.1, 0.05));
    bright.brightness = Some((0.35, 25.0));
    tuning.push(bright);

    let mut held_out = Vec::new();
    let mut a = SequenceSpec::new(
        "ho-3d-occluder-blur",
        101,
        c3((-0.015, 0.003, 0.02), 0.1, 0.04),
    );
    a.occluder = Some((36.0, 10, 24));
    a.blur = Some((9, 30, 34));
    held_out.push(a);
    let mut b = SequenceSpec::new("ho-h-fast-brightness", 102, h((5.0, -3.0), 0.15, 0.15, 0.2));
    b.brightness = Some((0.3, -20.0));
    held_out.push(b);
    let mut c = SequenceSpec::new(
        "ho-3d-orbit-brightness",
        103,
        c3((0.025, -0.004, 0.0), 0.2, 0.05),
    );
    c.brightness = Some((0.25, 15.0));
    held_out.push(c);
    let mut d = SequenceSpec::new("ho-h-occluder-zoom", 104, h((0.5, 1.0), 0.2, 0.25, 0.15));
    d.occluder = Some((40.0, 20, 36));
    held_out.push(d);
    (tuning, held_out)
}
