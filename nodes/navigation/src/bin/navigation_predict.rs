//! `navigation_predict --model M --image PNG --goal U V`: one prediction of an ONNX navigation model
//! (contract v1, README.md) printed as JSON on stdout:
//! `{"raw": [[9 numbers] × 10], "relative": [...], "poses": [...], ...}` where `raw` is the model's
//! output as it came, `relative` each pose in the previous one's `nav_camera_link` frame after
//! Gram–Schmidt, and `poses` composed from the current camera (identity). Poses are
//! `{"position": [x, y, z], "orientation_xyzw": [x, y, z, w]}`.
//! Exit codes: 0 ok, 2 bad argument (unreadable model or image), 1 inference failed.

use std::path::PathBuf;

use clap::Parser;
use nalgebra::Isometry3;
use navigation::onnx_model::{normalize_goal, read_rgb8, OnnxError, OnnxNavigator};
use serde_json::json;

#[derive(Parser)]
#[command(about = "One prediction of a navigation ONNX model (contract v1), as JSON")]
struct Args {
    /// The ONNX model.
    #[arg(long)]
    model: PathBuf,
    /// The navigation image (PNG, JPEG, ...), any size.
    #[arg(long)]
    image: PathBuf,
    /// The goal pixel in that image: u (right) v (down).
    #[arg(long, num_args = 2, value_names = ["U", "V"], allow_negative_numbers = true)]
    goal: Vec<f64>,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// libonnxruntime.so (default: $ORT_DYLIB_PATH).
    #[arg(long)]
    ort_library: Option<PathBuf>,
}

fn pose_json(p: &Isometry3<f64>) -> serde_json::Value {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    json!({"position": [t.x, t.y, t.z], "orientation_xyzw": [q.i, q.j, q.k, q.w]})
}

fn main() {
    let args = Args::parse();
    let usage = |what: &str, e: &dyn std::fmt::Display| -> ! {
        eprintln!("error: {what}: {e}");
        std::process::exit(2)
    };
    let (u, v) = (args.goal[0], args.goal[1]);
    if !(u.is_finite() && v.is_finite()) {
        usage("--goal", &"must be two finite numbers");
    }
    let (rgb, w, h) = read_rgb8(&args.image).unwrap_or_else(|e| usage("--image", &e));
    let mut model = OnnxNavigator::load(&args.model, args.threads, args.ort_library.as_deref())
        .unwrap_or_else(|e| match e {
            OnnxError::Runtime(_) => usage("--ort-library", &e),
            _ => usage("--model", &e),
        });
    let started = std::time::Instant::now();
    let prediction = match model.predict(&rgb, w, h, (u, v)) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: prediction failed: {e}");
            std::process::exit(1);
        }
    };
    let ms = started.elapsed().as_secs_f64() * 1e3;
    let out = json!({
        "model": args.model.display().to_string(),
        "image": {"path": args.image.display().to_string(), "width": w, "height": h},
        "goal_px": [u, v],
        "goal": normalize_goal(u, v, w, h),
        "raw": prediction.raw,
        "relative": prediction.relative.iter().map(pose_json).collect::<Vec<_>>(),
        "poses": prediction.poses.iter().map(pose_json).collect::<Vec<_>>(),
        "inference_ms": ms,
    });
    println!("{out}");
}
