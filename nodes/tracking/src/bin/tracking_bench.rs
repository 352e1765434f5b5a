//! Tracking benchmark: TAP-Vid-style accuracy on synthetic sequences with exact ground truth
//! (tuning and held-out sets reported separately) and the speed of one point on 640×480.
//!
//! `cargo run --release -p tracking --bin tracking_bench [-- --backend onnx --model M.onnx]`

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use tracking::lk::{LkBackend, LkConfig};
use tracking::metrics::{Counts, Summary, THRESHOLDS_PX};
use tracking::onnx::{OnnxBackend, OnnxConfig};
use tracking::synth::{self, Sequence};
use tracking::{Backend, Estimate, PixelFormat, PointTracker};

#[derive(Parser, Debug)]
#[command(about = "TAP-Vid-style accuracy and speed of the tracking backends")]
struct Args {
    /// Backend: lk or onnx.
    #[arg(long, default_value = "lk")]
    backend: String,
    /// ONNX model for the onnx backend (CoTracker3-online contract, see README).
    #[arg(long)]
    model: Option<PathBuf>,
    /// The query arrives this many frames after the image it refers to (tracked through history).
    #[arg(long, default_value_t = 5)]
    query_delay: usize,
    /// Images kept in the history.
    #[arg(long, default_value_t = 30)]
    history: usize,
    /// Frames timed for the speed figure.
    #[arg(long, default_value_t = 600)]
    speed_frames: usize,
    /// Skip the accuracy table.
    #[arg(long)]
    speed_only: bool,
    /// Skip the speed figure.
    #[arg(long)]
    accuracy_only: bool,
    /// Override LK defaults (for tuning on the tuning set): template update threshold.
    #[arg(long)]
    lk_template_update: Option<f64>,
    /// Override LK defaults: window edge (odd) and template edge (odd).
    #[arg(long)]
    lk_window: Option<i32>,
    #[arg(long)]
    lk_template: Option<i32>,
    /// Also evaluate simulator walks rendered by tests/perception/render_sim_walks.py into DIR.
    #[arg(long)]
    sim_dir: Option<PathBuf>,
}

const FRAME_PERIOD_NS: i64 = 33_333_333;

fn make_backend(args: &Args) -> Result<Box<dyn Backend>> {
    Ok(match args.backend.as_str() {
        "lk" => {
            let mut c = LkConfig::default();
            if let Some(v) = args.lk_template_update {
                c.template_update_threshold = v;
            }
            if let Some(v) = args.lk_window {
                c.window_px = v;
            }
            if let Some(v) = args.lk_template {
                c.template_px = v;
            }
            Box::new(LkBackend::new(c)?)
        }
        "onnx" => {
            let model = args
                .model
                .clone()
                .context("--model is required for the onnx backend")?;
            Box::new(OnnxBackend::new(OnnxConfig {
                model_path: model,
                ..OnnxConfig::default()
            })?)
        }
        other => anyhow::bail!("unknown backend `{other}` (lk, onnx)"),
    })
}

/// Tracks every point of the sequence with a fresh tracker; returns predictions for frames 1..N.
fn run_sequence(args: &Args, seq: &Sequence) -> Result<Counts> {
    let mut counts = Counts::default();
    for truth in &seq.truth {
        let mut tracker = PointTracker::new(make_backend(args)?, args.history, 1_000);
        let delay = args
            .query_delay
            .min(seq.frames.len() - 1)
            .min(args.history - 1);
        let mut predicted: Vec<Estimate> = Vec::new();
        for (t, frame) in seq.frames.iter().enumerate() {
            let stamp = t as i64 * FRAME_PERIOD_NS;
            if let Some(update) = tracker.push_image(stamp, frame, PixelFormat::Rgb8)? {
                predicted.push(update.estimate);
            }
            if t == delay {
                let q = tracking::PixelPoint::new(truth[0].x, truth[0].y);
                let (_, updates) = tracker
                    .query(0, q)
                    .map_err(|(_, e)| anyhow::anyhow!("query refused: {e}"))?;
                predicted.extend(updates.iter().skip(1).map(|u| u.estimate));
            }
        }
        counts.add(&truth[1..], &predicted);
    }
    Ok(counts)
}

fn row(name: &str, s: &Summary) {
    let d: Vec<String> = s
        .delta
        .iter()
        .map(|v| format!("{:6.1}", 100.0 * v))
        .collect();
    println!(
        "{name:<34} {} {:7.1} {:7.1} {:7.1} {:7}",
        d.join(" "),
        100.0 * s.delta_avg,
        100.0 * s.occlusion_accuracy,
        100.0 * s.average_jaccard,
        s.frames
    );
}

/// Sequences rendered along robot walks: DIR/<trial>/NNNN.png + `truth_file` (truth.json or truth_textured.json).
fn load_sim_walks(dir: &std::path::Path, truth_file: &str, suffix: &str) -> Result<Vec<Sequence>> {
    /// One point in one frame: x, y (null when behind the camera), visible.
    type PointFrame = (Option<f64>, Option<f64>, bool);
    #[derive(serde::Deserialize)]
    struct Truth {
        name: String,
        points: Vec<Vec<PointFrame>>,
    }
    let mut out = Vec::new();
    let mut subdirs: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("--sim-dir {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join(truth_file).is_file())
        .collect();
    subdirs.sort();
    for sub in subdirs {
        let text = std::fs::read_to_string(sub.join(truth_file))?;
        let truth: Truth = serde_json::from_str(&text)
            .with_context(|| format!("{}/{truth_file}", sub.display()))?;
        let mut pngs: Vec<PathBuf> = std::fs::read_dir(&sub)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "png"))
            .collect();
        pngs.sort();
        let mut frames = Vec::new();
        for p in &pngs {
            let bgr = opencv::imgcodecs::imread(p, opencv::imgcodecs::IMREAD_COLOR)?;
            let mut rgb = opencv::core::Mat::default();
            opencv::imgproc::cvt_color_def(&bgr, &mut rgb, opencv::imgproc::COLOR_BGR2RGB)?;
            frames.push(rgb);
        }
        let gt = truth
            .points
            .iter()
            .filter(|pt| pt.first().is_some_and(|f| f.2))
            .map(|pt| {
                pt.iter()
                    .take(frames.len())
                    .map(|(x, y, v)| synth::GroundTruth {
                        x: x.unwrap_or(f64::NAN),
                        y: y.unwrap_or(f64::NAN),
                        visible: *v,
                    })
                    .collect()
            })
            .collect();
        out.push(Sequence {
            name: format!("sim-{}{suffix}", truth.name),
            frames,
            truth: gt,
        });
    }
    anyhow::ensure!(
        !out.is_empty(),
        "no rendered walks with {truth_file} in {}",
        dir.display()
    );
    Ok(out)
}

fn report_set(args: &Args, set_name: &str, sequences: Vec<Sequence>) -> Result<()> {
    let mut set_counts = Counts::default();
    let mut per_seq = Vec::new();
    for seq in &sequences {
        let counts = run_sequence(args, seq)?;
        row(&seq.name, &counts.summary());
        per_seq.push(counts.summary());
        set_counts.merge(&counts);
    }
    let mean = |f: fn(&Summary) -> f64| per_seq.iter().map(f).sum::<f64>() / per_seq.len() as f64;
    let mut avg = set_counts.summary();
    for k in 0..5 {
        avg.delta[k] = per_seq.iter().map(|s| s.delta[k]).sum::<f64>() / per_seq.len() as f64;
    }
    avg.delta_avg = mean(|s| s.delta_avg);
    avg.occlusion_accuracy = mean(|s| s.occlusion_accuracy);
    avg.average_jaccard = mean(|s| s.average_jaccard);
    row(&format!("= {set_name} (mean/seq)"), &avg);
    row(&format!("= {set_name} (pooled)"), &set_counts.summary());
    Ok(())
}

fn accuracy(args: &Args) -> Result<()> {
    let (tuning, held_out) = synth::benchmark_specs();
    let header: Vec<String> = THRESHOLDS_PX
        .iter()
        .map(|t| format!("{:>6}", format!("<{t}px")))
        .collect();
    println!(
        "backend {} · 640x480 · query given {} frames late · percentages (TAP-Vid query-first, thresholds in 640x480 px)",
        args.backend, args.query_delay
    );
    println!(
        "{:<34} {} {:>7} {:>7} {:>7} {:>7}",
        "sequence",
        header.join(" "),
        "δ_avg",
        "OA",
        "AJ",
        "frames"
    );
    for (set_name, specs) in [("tuning set", &tuning), ("held-out set", &held_out)] {
        let sequences = specs
            .iter()
            .map(synth::render)
            .collect::<Result<Vec<_>, _>>()?;
        report_set(args, set_name, sequences)?;
    }
    if let Some(dir) = &args.sim_dir {
        // Random query pixels (TAP-Vid's sampling; many on untextured walls in these scenes) and
        // textured ones (what an operator clicks), both held out.
        report_set(
            args,
            "sim walks, random points",
            load_sim_walks(dir, "truth.json", "")?,
        )?;
        if let Ok(textured) = load_sim_walks(dir, "truth_textured.json", "-tex") {
            report_set(args, "sim walks, textured points", textured)?;
        }
    }
    Ok(())
}

fn speed(args: &Args) -> Result<()> {
    // One core: OpenCV's own thread pool off.
    opencv::core::set_num_threads(1)?;
    let spec = synth::SequenceSpec {
        frames: 60,
        points: 1,
        ..synth::benchmark_specs().0[0].clone()
    };
    let seq = synth::render(&spec)?;
    let mut tracker = PointTracker::new(make_backend(args)?, args.history, 1_000);
    let n = seq.frames.len();
    tracker.push_image(0, &seq.frames[0], PixelFormat::Rgb8)?;
    tracker
        .query(
            0,
            tracking::PixelPoint::new(seq.truth[0][0].x, seq.truth[0][0].y),
        )
        .map_err(|(_, e)| anyhow::anyhow!("query refused: {e}"))?;
    let mut per_frame_us = Vec::with_capacity(args.speed_frames);
    let start = Instant::now();
    for i in 0..args.speed_frames {
        // Walk the sequence back and forth so the point keeps moving and stays in view.
        let k = i % (2 * n - 2);
        let idx = if k < n { k } else { 2 * n - 2 - k };
        let t0 = Instant::now();
        tracker.push_image(
            (i as i64 + 1) * FRAME_PERIOD_NS,
            &seq.frames[idx],
            PixelFormat::Rgb8,
        )?;
        per_frame_us.push(t0.elapsed().as_secs_f64() * 1e6);
    }
    let total_s = start.elapsed().as_secs_f64();
    per_frame_us.sort_by(f64::total_cmp);
    let pct = |p: f64| per_frame_us[((per_frame_us.len() - 1) as f64 * p).round() as usize];
    let fps = args.speed_frames as f64 / total_s;
    println!(
        "speed: backend {} · one point · 640x480 rgb8 in (incl. grey conversion) · 1 thread: {:.0} fps \
         (per frame p50 {:.0} µs, p99 {:.0} µs); goal >= 300 fps: ratio {:.2}",
        args.backend,
        fps,
        pct(0.5),
        pct(0.99),
        fps / 300.0
    );
    Ok(())
}

fn main() -> Result<()> {
    let args = Args::parse();
    if !args.speed_only {
        accuracy(&args)?;
    }
    if !args.accuracy_only {
        speed(&args)?;
    }
    Ok(())
}
