//! Open-loop evaluation of a navigation model, the paper's Table 3 metric: at every frame of a
//! clip the model predicts T = 10 future camera poses; they are rolled out (composed) from the
//! current camera and compared with the ground-truth future of the dataset. A frame's error is the
//! mean position error over the T poses; it is a success when the error of the last pose is below
//! [`SUCCESS_RADIUS_M`] (about the humanoid's manipulation range).
//!
//! Datasets are `headctl data aria` output (`nodes/aria_data`): `manifest.json` (format
//! `head-nav-samples/1`, `config.horizon`), `samples.jsonl` (one sample a line: `clip`, `frame`,
//! `image`, `goal_px`, `future` = T × `[tx, ty, tz, qx, qy, qz, qw]`, each relative to the previous
//! pose, in the camera's optical frame) and the images.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use crate::frames::optical_in_body;
use crate::onnx_model::{compose, read_rgb8, OnnxNavigator, HORIZON};

/// A prediction succeeds when its last pose is this close to the ground truth (m).
pub const SUCCESS_RADIUS_M: f64 = 0.6;
/// The dataset format this reads.
pub const DATASET_FORMAT: &str = "head-nav-samples/1";
/// Largest |q| − 1 of a ground-truth quaternion.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// One row of `samples.jsonl` (the fields the evaluation needs; others are ignored).
#[derive(Debug, Clone, Deserialize)]
pub struct DatasetSample {
    pub clip: String,
    pub frame: usize,
    pub image: Option<String>,
    pub goal_px: [f64; 2],
    pub future: Vec<[f64; 7]>,
}

#[derive(Debug, Clone)]
pub struct Dataset {
    pub root: PathBuf,
    pub horizon: usize,
    pub samples: Vec<DatasetSample>,
}

impl Dataset {
    pub fn load(root: &Path) -> anyhow::Result<Dataset> {
        let manifest_path = root.join("manifest.json");
        let manifest: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&manifest_path)
                .with_context(|| format!("cannot read {}", manifest_path.display()))?,
        )
        .with_context(|| format!("{}: not JSON", manifest_path.display()))?;
        let format = manifest["format"].as_str().unwrap_or("");
        if format != DATASET_FORMAT {
            bail!(
                "{}: format {format:?}, expected {DATASET_FORMAT:?}",
                manifest_path.display()
            );
        }
        let horizon = manifest["config"]["horizon"]
            .as_u64()
            .with_context(|| format!("{}: no config.horizon", manifest_path.display()))?
            as usize;
        if horizon != HORIZON {
            bail!(
                "{}: horizon {horizon}, the navigation contract predicts {HORIZON} poses",
                manifest_path.display()
            );
        }
        let table = manifest["table"].as_str().unwrap_or("samples.jsonl");
        let table_path = root.join(table);
        let text = std::fs::read_to_string(&table_path)
            .with_context(|| format!("cannot read {}", table_path.display()))?;
        let mut samples = Vec::new();
        for (i, line) in text.lines().enumerate() {
            if line.trim().is_empty() {
                continue;
            }
            let sample: DatasetSample = serde_json::from_str(line)
                .with_context(|| format!("{}:{}: bad sample", table_path.display(), i + 1))?;
            if sample.future.len() != horizon {
                bail!(
                    "{}:{}: {} future poses, horizon is {horizon}",
                    table_path.display(),
                    i + 1,
                    sample.future.len()
                );
            }
            samples.push(sample);
        }
        Ok(Dataset {
            root: root.to_path_buf(),
            horizon,
            samples,
        })
    }
}

/// The dataset's future (optical frame, each relative to the previous) → poses of `nav_camera_link`
/// relative to the current one, as the model predicts them: D_link = O · D_opt · O⁻¹.
pub fn ground_truth_poses(future: &[[f64; 7]]) -> anyhow::Result<Vec<Isometry3<f64>>> {
    let o = optical_in_body();
    let relative = future
        .iter()
        .enumerate()
        .map(|(k, f)| {
            if f.iter().any(|x| !x.is_finite()) {
                bail!("future pose {k} is not finite");
            }
            let q = Quaternion::new(f[6], f[3], f[4], f[5]);
            if (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
                bail!("future pose {k}: quaternion norm {}", q.norm());
            }
            let d = Isometry3::from_parts(
                Translation3::new(f[0], f[1], f[2]),
                UnitQuaternion::from_quaternion(q),
            );
            Ok(o * d * o.inverse())
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(compose(&Isometry3::identity(), &relative))
}

/// Position errors of a rolled-out prediction against the ground truth, one per step (m).
pub fn position_errors(predicted: &[Isometry3<f64>], truth: &[Isometry3<f64>]) -> Vec<f64> {
    predicted
        .iter()
        .zip(truth)
        .map(|(p, t)| (p.translation.vector - t.translation.vector).norm())
        .collect()
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SampleScore {
    pub clip: String,
    pub frame: usize,
    pub mean_error_m: f64,
    pub final_error_m: f64,
    pub success: bool,
}

impl SampleScore {
    pub fn new(clip: &str, frame: usize, errors: &[f64]) -> Self {
        let mean = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
        let last = errors.last().copied().unwrap_or(f64::INFINITY);
        SampleScore {
            clip: clip.to_owned(),
            frame,
            mean_error_m: mean,
            final_error_m: last,
            success: last < SUCCESS_RADIUS_M,
        }
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GroupScore {
    pub name: String,
    pub samples: usize,
    /// Fraction of predictions whose last pose is within [`SUCCESS_RADIUS_M`].
    pub success_rate: f64,
    /// Mean over predictions of the mean position error over the T poses (the paper's "Error").
    pub mean_error_m: f64,
    pub mean_final_error_m: f64,
}

impl GroupScore {
    pub fn of<'a>(name: &str, scores: impl Iterator<Item = &'a SampleScore>) -> Self {
        let (mut n, mut ok, mut mean, mut last) = (0usize, 0usize, 0.0, 0.0);
        for s in scores {
            n += 1;
            ok += usize::from(s.success);
            mean += s.mean_error_m;
            last += s.final_error_m;
        }
        let d = n.max(1) as f64;
        GroupScore {
            name: name.to_owned(),
            samples: n,
            success_rate: ok as f64 / d,
            mean_error_m: mean / d,
            mean_final_error_m: last / d,
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub dataset: String,
    pub model: String,
    pub success_radius_m: f64,
    pub horizon: usize,
    /// Samples without an image (converted with `--no-images`): not evaluated.
    pub skipped_without_image: usize,
    pub overall: GroupScore,
    pub clips: Vec<GroupScore>,
    /// Mean time of one prediction (image read excluded: preprocessing + inference) (ms).
    pub inference_ms_mean: f64,
    pub samples: Vec<SampleScore>,
}

impl Report {
    pub fn from_scores(
        dataset: &Path,
        model: &Path,
        horizon: usize,
        skipped: usize,
        scores: Vec<SampleScore>,
        inference_ms_mean: f64,
    ) -> Self {
        let mut clip_names: BTreeMap<&str, ()> = BTreeMap::new();
        for s in &scores {
            clip_names.insert(&s.clip, ());
        }
        let clips = clip_names
            .keys()
            .map(|c| GroupScore::of(c, scores.iter().filter(|s| s.clip == *c)))
            .collect();
        Report {
            dataset: dataset.display().to_string(),
            model: model.display().to_string(),
            success_radius_m: SUCCESS_RADIUS_M,
            horizon,
            skipped_without_image: skipped,
            overall: GroupScore::of("all", scores.iter()),
            clips,
            inference_ms_mean,
            samples: scores,
        }
    }

    /// The table of the paper (SR and Error), one row per clip and the total.
    pub fn table(&self) -> String {
        let mut out = format!(
            "open-loop navigation: {} predictions of {} poses, success = final error < {:.2} m\n\
             model {}\ndataset {}\n\n{:<28} {:>8} {:>6} {:>10} {:>10}\n",
            self.overall.samples,
            self.horizon,
            self.success_radius_m,
            self.model,
            self.dataset,
            "clip",
            "samples",
            "SR",
            "Error (m)",
            "Final (m)"
        );
        let row = |g: &GroupScore| {
            format!(
                "{:<28} {:>8} {:>6.2} {:>10.3} {:>10.3}\n",
                g.name, g.samples, g.success_rate, g.mean_error_m, g.mean_final_error_m
            )
        };
        for c in &self.clips {
            out += &row(c);
        }
        out += &format!("{}\n", "-".repeat(66));
        out += &row(&self.overall);
        out += &format!(
            "\ninference {:.2} ms per frame (preprocessing + model){}",
            self.inference_ms_mean,
            if self.skipped_without_image > 0 {
                format!(
                    "; {} samples without an image skipped",
                    self.skipped_without_image
                )
            } else {
                String::new()
            }
        );
        out
    }
}

/// Evaluates `model` on every sample of `dataset` that has an image.
pub fn evaluate(dataset: &Dataset, model: &mut OnnxNavigator) -> anyhow::Result<Report> {
    let mut scores = Vec::with_capacity(dataset.samples.len());
    let mut skipped = 0;
    let mut inference_s = 0.0;
    for sample in &dataset.samples {
        let Some(image) = &sample.image else {
            skipped += 1;
            continue;
        };
        let path = dataset.root.join(image);
        let (rgb, w, h) = read_rgb8(&path).with_context(|| format!("sample {image}"))?;
        let truth = ground_truth_poses(&sample.future)
            .with_context(|| format!("{} frame {}", sample.clip, sample.frame))?;
        let started = std::time::Instant::now();
        let prediction = model
            .predict(&rgb, w, h, (sample.goal_px[0], sample.goal_px[1]))
            .with_context(|| format!("predicting {image}"))?;
        inference_s += started.elapsed().as_secs_f64();
        let errors = position_errors(&prediction.poses, &truth);
        scores.push(SampleScore::new(&sample.clip, sample.frame, &errors));
    }
    if scores.is_empty() {
        bail!(
            "{}: no sample with an image to evaluate",
            dataset.root.display()
        );
    }
    let inference_ms_mean = inference_s * 1e3 / scores.len() as f64;
    Ok(Report::from_scores(
        &dataset.root,
        model.path(),
        dataset.horizon,
        skipped,
        scores,
        inference_ms_mean,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn optical_frame_ground_truth_becomes_camera_link_poses() {
        // Optical frame: z forward. One metre along optical z each step = one metre along link x.
        let step = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let poses = ground_truth_poses(&[step; 10]).unwrap();
        assert!((poses[9].translation.vector - Vector3::new(10.0, 0.0, 0.0)).norm() < 1e-12);
        // A turn about optical −y (up) is a left turn (about link +z).
        let a = 0.1f64;
        let turn = UnitQuaternion::from_axis_angle(&-Vector3::y_axis(), a);
        let q = turn.quaternion();
        let poses = ground_truth_poses(&[[0.0, 0.0, 0.0, q.i, q.j, q.k, q.w]; 10]).unwrap();
        let yaw = poses[9].rotation * Vector3::x();
        assert!((yaw.y.atan2(yaw.x) - 10.0 * a).abs() < 1e-9);
        assert!(ground_truth_poses(&[[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0]]).is_err());
    }

    #[test]
    fn scores_follow_the_paper_metric() {
        let errors: Vec<f64> = (1..=10).map(|k| 0.1 * k as f64).collect();
        let s = SampleScore::new("c", 0, &errors);
        assert!((s.mean_error_m - 0.55).abs() < 1e-12);
        assert!((s.final_error_m - 1.0).abs() < 1e-12 && !s.success);
        let good = SampleScore::new("c", 1, &[0.59; 10]);
        assert!(good.success);
        let g = GroupScore::of("all", [s, good].iter());
        assert_eq!(g.samples, 2);
        assert!((g.success_rate - 0.5).abs() < 1e-12);
        assert!((g.mean_error_m - (0.55 + 0.59) / 2.0).abs() < 1e-12);
    }
}
