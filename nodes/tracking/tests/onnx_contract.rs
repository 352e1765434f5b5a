//! The ONNX backend against tests/perception/synthetic_cotracker.onnx, whose outputs are a known
//! function of its inputs (see tests/perception/make_synthetic_cotracker.py):
//! x = qx + qt + 10 m_R / 255, y = qy + 10 m_B / 255, visibility = m_G / 255, confidence = m_R / 255,
//! with m_c the frame mean of channel c and the model input 64×48.

use std::path::PathBuf;

use opencv::core::{Mat, Scalar, CV_8UC3};
use tracking::onnx::{OnnxBackend, OnnxConfig};
use tracking::{PixelFormat, PixelPoint, PointTracker};

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// ORT_DYLIB_PATH, else the onnxruntime wheel of the repository's venv.
fn runtime_library() -> PathBuf {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return p.into();
    }
    let capi = repo_root().join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
    std::fs::read_dir(&capi)
        .ok()
        .and_then(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .find(|p| p.to_string_lossy().contains("libonnxruntime.so.1"))
        })
        .unwrap_or_else(|| {
            panic!(
                "no ONNX Runtime: set ORT_DYLIB_PATH or install onnxruntime in {}",
                capi.display()
            )
        })
}

fn backend(window_len: usize) -> OnnxBackend {
    OnnxBackend::new(OnnxConfig {
        model_path: repo_root().join("tests/perception/synthetic_cotracker.onnx"),
        runtime_library: Some(runtime_library()),
        window_len,
        ..OnnxConfig::default()
    })
    .unwrap()
}

/// A constant-colour 640×480 image, channel values given in RGB order.
fn solid(r: f64, g: f64, b: f64, format: PixelFormat) -> Mat {
    let s = match format {
        PixelFormat::Bgr8 => Scalar::new(b, g, r, 0.0),
        _ => Scalar::new(r, g, b, 0.0),
    };
    Mat::new_rows_cols_with_default(480, 640, CV_8UC3, s).unwrap()
}

#[test]
fn the_model_is_read_with_its_contract() {
    let b = backend(6);
    assert_eq!(b.input_size(), (64, 48));
    assert_eq!(b.window_len(), 6, "dynamic T takes window_len");
}

#[test]
fn outputs_map_back_to_image_pixels_with_rgb_order_and_query_time() {
    // Model pixels are image pixels / 10 (640 -> 64), half-pixel centred.
    let mut tracker = PointTracker::new(Box::new(backend(6)), 10, 1_000);
    let (r, g, b) = (51.0, 204.0, 102.0);
    for k in 0..3i64 {
        tracker
            .push_image(k, &solid(r, g, b, PixelFormat::Bgr8), PixelFormat::Bgr8)
            .unwrap();
    }
    let q = PixelPoint::new(100.0, 50.0);
    // Query about frame 0: the window is frames 0..=2, query t = 0.
    let (_, updates) = tracker.query(0, q).unwrap();
    assert_eq!(updates.len(), 3);
    let e = updates[2].estimate;
    let expected_x = q.x + 10.0 * (0.0 + 10.0 * r / 255.0);
    let expected_y = q.y + 10.0 * (10.0 * b / 255.0);
    assert!(
        (e.point.x - expected_x).abs() < 1e-3,
        "x {} vs {expected_x}",
        e.point.x
    );
    assert!(
        (e.point.y - expected_y).abs() < 1e-3,
        "y {} vs {expected_y}",
        e.point.y
    );
    assert!(e.visible, "green mean 0.8 >= threshold 0.5");
    assert!((e.confidence - (r / 255.0) as f32).abs() < 1e-5);
}

#[test]
fn the_anchor_moves_when_the_query_frame_leaves_the_window() {
    let window = 4;
    let mut tracker = PointTracker::new(Box::new(backend(window)), 10, 1_000);
    let (r, g, b) = (51.0, 204.0, 0.0); // dx = 2 model px (20 image px), dy = 0
    tracker
        .push_image(0, &solid(r, g, b, PixelFormat::Rgb8), PixelFormat::Rgb8)
        .unwrap();
    let q = PixelPoint::new(200.0, 100.0);
    tracker.query(0, q).unwrap();
    let mut xs = Vec::new();
    for k in 1..=8i64 {
        let u = tracker
            .push_image(k, &solid(r, g, b, PixelFormat::Rgb8), PixelFormat::Rgb8)
            .unwrap()
            .unwrap();
        assert!(u.estimate.visible);
        xs.push(u.estimate.point.x);
    }
    // While frame 0 is in the window (k < window) the anchor is the query: x = q + 20 (qt = 0).
    for x in &xs[..window - 1] {
        assert!((x - (q.x + 20.0)).abs() < 1e-3, "{xs:?}");
    }
    // Then the anchor is the oldest visible estimate in the window (frame k - window + 1, at
    // t = 0), whose own answer was already q + 20: the new answer is q + 40, and so on.
    assert!((xs[window - 1] - (q.x + 40.0)).abs() < 1e-3, "{xs:?}");
}

#[test]
fn low_visibility_is_reported_invisible() {
    let mut tracker = PointTracker::new(Box::new(backend(4)), 10, 1_000);
    tracker
        .push_image(
            0,
            &solid(0.0, 204.0, 0.0, PixelFormat::Rgb8),
            PixelFormat::Rgb8,
        )
        .unwrap();
    tracker.query(0, PixelPoint::new(320.0, 240.0)).unwrap();
    let u = tracker
        .push_image(
            1,
            &solid(0.0, 51.0, 0.0, PixelFormat::Rgb8),
            PixelFormat::Rgb8,
        )
        .unwrap()
        .unwrap();
    assert!(!u.estimate.visible, "green mean 0.2 < 0.5");
    assert_eq!(u.estimate.confidence, 0.0);
}

#[test]
fn a_missing_model_is_a_clear_error() {
    let err = OnnxBackend::new(OnnxConfig {
        model_path: "/nonexistent/model.onnx".into(),
        runtime_library: Some(runtime_library()),
        ..OnnxConfig::default()
    })
    .err()
    .expect("must fail");
    assert!(err.to_string().contains("/nonexistent/model.onnx"), "{err}");
}
