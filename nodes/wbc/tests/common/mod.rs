//! What the wbc integration tests share: the workspace root, the project's Python, ONNX Runtime from its venv.
#![allow(dead_code)] // each test file uses what it needs

use std::path::{Path, PathBuf};

pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// The project's Python (the setup script creates `.venv`); `HEAD_PYTHON` overrides it.
pub fn python() -> PathBuf {
    std::env::var_os("HEAD_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join(".venv/bin/python"))
}

/// `ORT_DYLIB_PATH` as `.venv/head.env` sets it, when the test runs without that file sourced.
pub fn ensure_ort_path() {
    if std::env::var_os("ORT_DYLIB_PATH").is_some() {
        return;
    }
    let capi = workspace().join(".venv/lib/python3.11/site-packages/onnxruntime/capi");
    let lib = std::fs::read_dir(&capi)
        .unwrap_or_else(|e| panic!("{}: {e} (run scripts/setup)", capi.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("libonnxruntime.so.1")
        })
        .expect("libonnxruntime.so.1.* in the venv");
    std::env::set_var("ORT_DYLIB_PATH", lib);
}
