//! The Rust ONNX backend gives the same action as onnxruntime in Python on the same input, for a policy
//! of the paper's architecture with seeded random weights (built by tests/wbc/export_policy.py).

mod common;

use common::{ensure_ort_path, python, workspace};
use std::process::Command;
use wbc::observation::{Normalizer, Observation, STATE_DIM, STATE_FRAMES};
use wbc::policy::OnnxPolicy;

fn run_python(args: &[&str]) -> String {
    let out = Command::new(python())
        .args(args)
        .output()
        .expect("run the project's python");
    assert!(
        out.status.success(),
        "python {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn rust_inference_equals_onnxruntime_python() {
    ensure_ort_path();
    let dir = std::env::temp_dir().join(format!("wbc-onnx-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("policy.onnx");
    let norm = dir.join("normalizer.yaml");
    let script = workspace().join("tests/wbc/export_policy.py");
    run_python(&[
        script.to_str().unwrap(),
        model.to_str().unwrap(),
        "--normalizer",
        norm.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    let normalizer = Normalizer::from_file(&norm).unwrap();
    let mut policy = OnnxPolicy::load(&model, normalizer.clone(), 134, 1).unwrap();

    for valid_frames in [1usize, 4, 6] {
        let mut state = [[0f32; STATE_DIM]; STATE_FRAMES];
        for (f, frame) in state.iter_mut().enumerate().take(valid_frames) {
            for (k, v) in frame.iter_mut().enumerate() {
                *v = (((f * 7919 + k * 104729) % 1000) as f32 / 500.0) - 1.0;
            }
        }
        let goal: Vec<f32> = (0..134)
            .map(|k| ((k * 31 % 17) as f32 - 8.0) / 10.0)
            .collect();
        let obs = Observation {
            state,
            valid_frames,
            goal: goal.clone(),
        };
        let rust = policy.infer(&obs).unwrap();

        // Python applies the normaliser itself, from the same file, as an independent check of it too.
        let input = serde_json::json!({
            "state": state.iter().map(|f| f.to_vec()).collect::<Vec<_>>(),
            "goal": goal,
            "last_index": valid_frames - 1,
        });
        let input_path = dir.join("input.json");
        std::fs::write(&input_path, input.to_string()).unwrap();
        let code = r#"
import json, sys, numpy as np, onnxruntime as ort, yaml
model, norm, inp = sys.argv[1:4]
n = yaml.safe_load(open(norm)); x = json.load(open(inp))
mean, var = np.array(n["mean"]), np.array(n["var"])
s = np.clip((np.array(x["state"], np.float64) - mean) / np.sqrt(var + 1e-5), -5, 5).astype(np.float32)[None]
out = ort.InferenceSession(model).run(["action"], {"state": s, "goal": np.array([x["goal"]], np.float32),
                                                   "last_index": np.array([x["last_index"]], np.int64)})[0]
print(json.dumps(out[0].tolist()))
"#;
        let printed = run_python(&[
            "-c",
            code,
            model.to_str().unwrap(),
            norm.to_str().unwrap(),
            input_path.to_str().unwrap(),
        ]);
        let python: Vec<f32> = serde_json::from_str(printed.trim()).unwrap();
        assert_eq!(python.len(), 29);
        for (i, (r, p)) in rust.iter().zip(&python).enumerate() {
            assert!(
                (r - p).abs() < 1e-5,
                "joint {i}, {valid_frames} frames: rust {r} python {p}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_model_that_breaks_the_contract_is_refused_at_load() {
    ensure_ort_path();
    let dir = std::env::temp_dir().join(format!("wbc-onnx-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("policy.onnx");
    let script = workspace().join("tests/wbc/export_policy.py");
    run_python(&[
        script.to_str().unwrap(),
        model.to_str().unwrap(),
        "--small",
        "--goal-dim",
        "137",
    ]);
    let err = match OnnxPolicy::load(&model, Normalizer::identity(), 134, 1) {
        Ok(_) => panic!("a 137-wide goal model must not load for a 134-wide goal"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("does not follow the contract"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
