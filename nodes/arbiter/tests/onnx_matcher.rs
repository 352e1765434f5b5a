//! The `onnx` backend against tests/arbiter/synthetic_matcher.onnx (built by
//! tests/arbiter/make_synthetic_matcher.py): model input 64x48, so 640x480 images are scaled by
//! 1/10; for two images that differ by a translation every confident inlier says that
//! translation, three confident outliers must be rejected by RANSAC and three low-confidence
//! ones by the confidence floor.

use std::path::PathBuf;

use arbiter::onnx::OnnxMatcher;
use arbiter::{transfer, GreyImage, Matcher, MatcherKind, TransferParams};

fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// ORT_DYLIB_PATH, else the onnxruntime wheel of the repository's venv.
fn runtime_library() -> String {
    if let Some(p) = std::env::var_os("ORT_DYLIB_PATH") {
        return p.to_string_lossy().into_owned();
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
        .to_string_lossy()
        .into_owned()
}

fn params() -> TransferParams {
    TransferParams {
        matcher: MatcherKind::Onnx,
        onnx_model_path: repo_root()
            .join("tests/arbiter/synthetic_matcher.onnx")
            .to_string_lossy()
            .into_owned(),
        onnx_runtime_library: runtime_library(),
        // The synthetic grid spans the whole image: let every point count.
        patch_radius_px: 1000,
        ..TransferParams::default()
    }
}

/// A black 640x480 image with a white 100x80 block at (x, y).
fn block(x: usize, y: usize) -> GreyImage {
    let mut data = vec![0u8; 640 * 480];
    for row in y..y + 80 {
        data[row * 640 + x..row * 640 + x + 100].fill(255);
    }
    GreyImage {
        width: 640,
        height: 480,
        data,
    }
}

#[test]
fn correspondences_come_back_in_image_pixels_above_the_confidence_floor() {
    let p = params();
    let mut m = OnnxMatcher::new(&p).unwrap();
    let c = m
        .correspondences(&block(200, 150), (0.0, 0.0), 1000.0, &block(250, 180))
        .unwrap();
    // 48 grid points, 3 below the 0.5 floor.
    assert_eq!(c.len(), 45);
    // Grid point (6, 6) of the model is image pixel (6.5 * 10 - 0.5) = 64.5.
    assert!(
        (c[0].nav.0 - 64.5).abs() < 1e-4 && (c[0].nav.1 - 64.5).abs() < 1e-4,
        "{:?}",
        c[0]
    );
    assert!(
        (c[0].reach.0 - c[0].nav.0 - 50.0).abs() < 1e-3
            && (c[0].reach.1 - c[0].nav.1 - 30.0).abs() < 1e-3,
        "{:?}",
        c[0]
    );
}

#[test]
fn transfer_with_the_onnx_backend_rejects_outliers_and_maps_the_goal() {
    let p = params();
    let mut m = OnnxMatcher::new(&p).unwrap();
    let t = transfer(
        &mut m,
        &block(200, 150),
        (240.0, 190.0),
        &block(250, 180),
        &p,
    )
    .unwrap();
    assert!(
        (t.pixel.0 - 290.0).abs() < 0.05 && (t.pixel.1 - 220.0).abs() < 0.05,
        "{:?}",
        t.pixel
    );
    // 45 confident matches, 3 of them outliers.
    assert_eq!((t.matches, t.inliers), (45, 42));
}

#[test]
fn a_model_without_the_contract_is_refused_with_its_name() {
    let mut p = params();
    p.onnx_model_path = repo_root()
        .join("tests/arbiter/no_such_model.onnx")
        .to_string_lossy()
        .into_owned();
    let e = OnnxMatcher::new(&p).err().expect("missing model accepted");
    assert!(e.to_string().contains("does not exist"), "{e}");
}
