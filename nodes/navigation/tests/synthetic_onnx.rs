//! The `onnx` backend and the open-loop evaluation on the synthetic model of
//! `tests/navigation/make_synthetic_nav_model.py` (checked in as `synthetic_nav.onnx`), whose output
//! is a closed-form function of the mean image colour and the goal. Needs ONNX Runtime
//! (`ORT_DYLIB_PATH`, set by `.venv/head.env`); without it the tests say so and pass.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use navigation::eval::{evaluate, Dataset, SUCCESS_RADIUS_M};
use navigation::frames::optical_in_body;
use navigation::onnx_model::{compose, OnnxNavigator, IMAGENET_MEAN, IMAGENET_STD};

// The synthetic model's constants (make_synthetic_nav_model.py).
const SPEED_BASE_M: f64 = 0.25;
const SPEED_WEIGHTS: [f64; 3] = [0.04, 0.0, -0.03];
const YAW_GAIN: f64 = 0.12;
const CLIMB_GAIN: f64 = 0.01;
const STEP_DECAY: f64 = 0.04;

fn model_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/navigation/synthetic_nav.onnx")
}

fn load() -> Option<OnnxNavigator> {
    if std::env::var_os("ORT_DYLIB_PATH").is_none() {
        eprintln!("ORT_DYLIB_PATH not set (source .venv/head.env): ONNX tests not run");
        return None;
    }
    Some(OnnxNavigator::load(&model_path(), 1, None).expect("synthetic model loads"))
}

/// The model's output for a uniform rgb image and a normalised goal.
fn expected_rows(rgb: [u8; 3], goal: [f64; 2]) -> Vec<[f64; 9]> {
    let m: Vec<f64> = (0..3)
        .map(|c| {
            (f64::from(rgb[c]) / 255.0 - f64::from(IMAGENET_MEAN[c])) / f64::from(IMAGENET_STD[c])
        })
        .collect();
    let speed = SPEED_BASE_M + (0..3).map(|c| SPEED_WEIGHTS[c] * m[c]).sum::<f64>();
    let yaw = -YAW_GAIN * goal[0];
    let tz = -CLIMB_GAIN * goal[1];
    let (c, s) = (yaw.cos(), yaw.sin());
    (0..10)
        .map(|k| {
            let f = 1.0 - STEP_DECAY * k as f64;
            [f * speed * c, f * speed * s, f * tz, c, s, 0.0, -s, c, 0.0]
        })
        .collect()
}

fn uniform(rgb: [u8; 3], w: u32, h: u32) -> Vec<u8> {
    (0..w * h).flat_map(|_| rgb).collect()
}

#[test]
fn predictions_follow_the_contract_on_the_synthetic_model() {
    let Some(mut model) = load() else { return };
    for (rgb, (u, v), (w, h)) in [
        ([200u8, 120, 40], (480.0, 120.0), (640u32, 480u32)),
        ([10, 200, 250], (10.0, 470.0), (640, 480)),
        ([128, 128, 128], (50.0, 30.0), (160, 120)),
    ] {
        let p = model.predict(&uniform(rgb, w, h), w, h, (u, v)).unwrap();
        let goal = [2.0 * u / f64::from(w) - 1.0, 2.0 * v / f64::from(h) - 1.0];
        let expected = expected_rows(rgb, goal);
        for (row, exp) in p.raw.iter().zip(&expected) {
            for (a, b) in row.iter().zip(exp) {
                assert!((f64::from(*a) - b).abs() < 1e-5, "{row:?} vs {exp:?}");
            }
        }
        // Rolled out: a goal right of centre (gx > 0) curves the path to the right (y < 0).
        let last = p.poses[9].translation.vector;
        assert!(last.x > 0.5, "{last:?}");
        assert_eq!(last.y < 0.0, goal[0] > 0.0, "{last:?}");
        let yaw = {
            let x = p.poses[9].rotation * Vector3::x();
            x.y.atan2(x.x)
        };
        assert!((yaw - 10.0 * -YAW_GAIN * goal[0]).abs() < 1e-5);
    }
    assert!(model.predict(&[0; 10], 640, 480, (1.0, 1.0)).is_err());
    assert!(model
        .predict(&uniform([0; 3], 64, 48), 64, 48, (f64::NAN, 1.0))
        .is_err());
}

/// Ground truth in the dataset's convention: optical frame, each pose relative to the previous one.
fn to_dataset_future(link_poses: &[Isometry3<f64>]) -> Vec<[f64; 7]> {
    let o = optical_in_body();
    let mut previous = o; // the current camera's optical frame in the current link frame
    link_poses
        .iter()
        .map(|p| {
            let optical = p * o;
            let d = previous.inv_mul(&optical);
            previous = optical;
            let q = d.rotation.quaternion();
            let t = d.translation.vector;
            [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
        })
        .collect()
}

#[test]
fn open_loop_evaluation_scores_a_dataset_with_known_errors() {
    let Some(mut model) = load() else { return };
    let dir = std::env::temp_dir().join(format!("nav_eval_{}", std::process::id()));
    std::fs::create_dir_all(dir.join("images/c")).unwrap();
    let (w, h) = (64u32, 48u32);
    // Per clip: lateral offset of the ground truth at step k (m per step): 0 exact, 0.05 k (final
    // 0.5 m: success), 0.1 k (final 1.0 m: a miss).
    let clips = [("exact", 0.0), ("near", 0.05), ("far", 0.1)];
    let mut lines = String::new();
    let mut expected_mean = Vec::new();
    for (ci, (clip, offset)) in clips.iter().enumerate() {
        for frame in 0..3 {
            let rgb = [(40 * frame + 20) as u8, 100, (200 - 50 * ci) as u8];
            let goal_px = [8.0 + 20.0 * frame as f64, 30.0];
            let image = format!("images/c/{clip}_{frame}.png");
            let mat = opencv::core::Mat::new_rows_cols_with_default(
                h as i32,
                w as i32,
                opencv::core::CV_8UC3,
                // BGR on disk.
                opencv::core::Scalar::new(
                    f64::from(rgb[2]),
                    f64::from(rgb[1]),
                    f64::from(rgb[0]),
                    0.0,
                ),
            )
            .unwrap();
            assert!(
                opencv::imgcodecs::imwrite_def(dir.join(&image).to_str().unwrap(), &mat).unwrap()
            );
            let goal = [
                2.0 * goal_px[0] / f64::from(w) - 1.0,
                2.0 * goal_px[1] / f64::from(h) - 1.0,
            ];
            let rows = expected_rows(rgb, goal);
            let relative: Vec<_> = rows
                .iter()
                .map(|r| navigation::onnx_model::pose_from_row(&r.map(|x| x as f32)).unwrap())
                .collect();
            let predicted = compose(&Isometry3::identity(), &relative);
            let truth: Vec<_> = predicted
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    Isometry3::from_parts(
                        Translation3::from(
                            p.translation.vector + Vector3::new(0.0, offset * (k + 1) as f64, 0.0),
                        ),
                        p.rotation * UnitQuaternion::identity(),
                    )
                })
                .collect();
            let sample = serde_json::json!({
                "clip": clip, "frame": frame, "timestamp_ns": frame * 100_000_000,
                "image": image, "goal_px": goal_px, "goal_world": [0.0, 0.0, 0.0],
                "future": to_dataset_future(&truth), "camera_elevation_rad": 0.0,
            });
            lines += &format!("{sample}\n");
            expected_mean.push(offset * 5.5);
        }
    }
    // One sample converted without images: skipped and counted.
    lines += &format!(
        "{}\n",
        serde_json::json!({"clip": "exact", "frame": 9, "image": null, "goal_px": [1.0, 1.0],
                           "future": vec![[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]; 10]})
    );
    std::fs::write(dir.join("samples.jsonl"), lines).unwrap();
    std::fs::write(
        dir.join("manifest.json"),
        r#"{"format": "head-nav-samples/1", "config": {"horizon": 10, "future_step_s": 0.1}, "table": "samples.jsonl"}"#,
    )
    .unwrap();
    let dataset = Dataset::load(&dir).unwrap();
    let report = evaluate(&dataset, &mut model).unwrap();
    assert_eq!(report.skipped_without_image, 1);
    assert_eq!(report.overall.samples, 9);
    assert!((report.overall.success_rate - 6.0 / 9.0).abs() < 1e-12);
    let mean = expected_mean.iter().sum::<f64>() / 9.0;
    assert!(
        (report.overall.mean_error_m - mean).abs() < 1e-4,
        "{} vs {mean}",
        report.overall.mean_error_m
    );
    let by_name = |n: &str| report.clips.iter().find(|c| c.name == n).unwrap().clone();
    assert!(by_name("exact").mean_error_m < 1e-4 && by_name("exact").success_rate == 1.0);
    assert!((by_name("near").mean_final_error_m - 0.5).abs() < 1e-4);
    assert!(0.5 < SUCCESS_RADIUS_M && by_name("near").success_rate == 1.0);
    assert!(
        (by_name("far").mean_error_m - 0.55).abs() < 1e-4 && by_name("far").success_rate == 0.0
    );
    let table = report.table();
    assert!(table.contains("far") && table.contains("all"), "{table}");
    // A dataset of another horizon is refused.
    std::fs::write(
        dir.join("manifest.json"),
        r#"{"format": "head-nav-samples/1", "config": {"horizon": 8}}"#,
    )
    .unwrap();
    assert!(Dataset::load(&dir)
        .unwrap_err()
        .to_string()
        .contains("horizon 8"));
    std::fs::remove_dir_all(&dir).ok();
}
