//! What the wbc benchmarks share: the workspace root, percentiles, and ONNX Runtime from the project's venv.

use std::path::{Path, PathBuf};

pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// The `p` quantile (0..1) of sorted values, nearest rank.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// `ORT_DYLIB_PATH` as `.venv/head.env` sets it, when the bench runs without that file sourced.
#[allow(dead_code)] // each bench compiles this module on its own; the kinematic one needs no ONNX Runtime
pub fn ensure_ort_dylib_path(ws: &Path) {
    if std::env::var_os("ORT_DYLIB_PATH").is_some() {
        return;
    }
    let capi = ws.join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
    let lib = std::fs::read_dir(&capi)
        .expect("the project's .venv (scripts/setup)")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("libonnxruntime.so.1")
        })
        .unwrap();
    std::env::set_var("ORT_DYLIB_PATH", lib);
}
