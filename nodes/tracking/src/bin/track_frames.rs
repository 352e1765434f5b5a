//! Tracks one query pixel through a directory of images with the `lk` backend (as the node would)
//! and prints one JSON line per image: `{"frame": i, "x": .., "y": .., "visible": .., "confidence": ..}`.
//! Used by tests/perception/eval_bag_tracking.py to replay the navigation images of recorded runs.
//!
//! `track_frames --frames-dir DIR --query-frame 0 --x 320 --y 240 [--query-delay 0]`

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use opencv::prelude::MatTraitConst;
use tracking::lk::{LkBackend, LkConfig};
use tracking::{PixelFormat, PixelPoint, PointTracker};

#[derive(Parser, Debug)]
#[command(about = "Track one pixel through DIR/*.png with the lk backend; JSON lines on stdout")]
struct Args {
    /// Directory of images (sorted by file name = time order).
    #[arg(long)]
    frames_dir: PathBuf,
    /// Index of the image the query pixel refers to.
    #[arg(long, default_value_t = 0)]
    query_frame: usize,
    #[arg(long)]
    x: f64,
    #[arg(long)]
    y: f64,
    /// The query arrives this many images after the one it refers to (tracked through history).
    #[arg(long, default_value_t = 0)]
    query_delay: usize,
    /// Images kept in the history (the node's default).
    #[arg(long, default_value_t = 30)]
    history: usize,
    /// An lk tunable other than its default, as NAME=VALUE (repeatable): the node's `lk.*`
    /// parameter names without the prefix, e.g. `--lk ncc_threshold=0.6 --lk color_projection=false`.
    #[arg(long = "lk", value_name = "NAME=VALUE")]
    lk: Vec<String>,
}

/// Applies `--lk NAME=VALUE` settings to the defaults.
fn lk_config(settings: &[String]) -> Result<LkConfig> {
    let mut c = LkConfig::default();
    for s in settings {
        let (name, value) = s
            .split_once('=')
            .with_context(|| format!("--lk {s}: expected NAME=VALUE"))?;
        let f = || -> Result<f64> {
            value
                .parse::<f64>()
                .with_context(|| format!("--lk {name}: {value} is not a number"))
        };
        let i = || -> Result<i32> {
            value
                .parse::<i32>()
                .with_context(|| format!("--lk {name}: {value} is not an integer"))
        };
        match name {
            "window_px" => c.window_px = i()?,
            "pyramid_levels" => c.pyramid_levels = i()?,
            "fb_threshold_px" => c.fb_threshold_px = f()?,
            "template_px" => c.template_px = i()?,
            "ncc_threshold" => c.ncc_threshold = f()?,
            "ncc_query_floor" => c.ncc_query_floor = f()?,
            "template_update_threshold" => c.template_update_threshold = f()?,
            "search_radius_px" => c.search_radius_px = i()?,
            "redetect_threshold" => c.redetect_threshold = f()?,
            "redetect_margin" => c.redetect_margin = f()?,
            "velocity_smoothing" => c.velocity_smoothing = f()?,
            "scale_step" => c.scale_step = f()?,
            "refine_radius_px" => c.refine_radius_px = i()?,
            "match_weight_sigma" => c.match_weight_sigma = f()?,
            "normalize_brightness" | "color_projection" => {
                let b = value
                    .parse::<bool>()
                    .with_context(|| format!("--lk {name}: {value} is not true/false"))?;
                if name == "normalize_brightness" {
                    c.normalize_brightness = b;
                } else {
                    c.color_projection = b;
                }
            }
            other => anyhow::bail!("--lk {other}: not an lk tunable this tool sets"),
        }
    }
    Ok(c)
}

/// Nominal image period of the stamps given to the tracker (only their order matters here).
const FRAME_PERIOD_NS: i64 = 100_000_000;

fn main() -> Result<()> {
    let args = Args::parse();
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&args.frames_dir)
        .with_context(|| format!("--frames-dir {}", args.frames_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    paths.sort();
    anyhow::ensure!(
        args.query_frame < paths.len(),
        "--query-frame {} but only {} images",
        args.query_frame,
        paths.len()
    );
    let delay = args.query_delay.min(args.history.saturating_sub(1));
    let mut tracker = PointTracker::new(
        Box::new(LkBackend::new(lk_config(&args.lk)?)?),
        args.history,
        1_000,
    );
    let print = |frame: usize, e: &tracking::Estimate| {
        println!(
            "{}",
            serde_json::json!({"frame": frame, "x": e.point.x, "y": e.point.y,
                               "visible": e.visible, "confidence": e.confidence})
        );
    };
    for (i, path) in paths.iter().enumerate() {
        let bgr = opencv::imgcodecs::imread(
            path.to_str().context("non-UTF-8 path")?,
            opencv::imgcodecs::IMREAD_COLOR,
        )?;
        anyhow::ensure!(!bgr.empty(), "cannot read {}", path.display());
        let mut rgb = opencv::core::Mat::default();
        opencv::imgproc::cvt_color_def(&bgr, &mut rgb, opencv::imgproc::COLOR_BGR2RGB)?;
        let stamp = i as i64 * FRAME_PERIOD_NS;
        if let Some(update) = tracker.push_image(stamp, &rgb, PixelFormat::Rgb8)? {
            print(i, &update.estimate);
        }
        if i == (args.query_frame + delay).min(paths.len() - 1) && i >= args.query_frame {
            let (_, updates) = tracker
                .query(
                    args.query_frame as i64 * FRAME_PERIOD_NS,
                    PixelPoint::new(args.x, args.y),
                )
                .map_err(|(_, e)| anyhow::anyhow!("query refused: {e}"))?;
            let first = i + 1 - updates.len();
            for (k, u) in updates.iter().enumerate() {
                print(first + k, &u.estimate);
            }
        }
    }
    Ok(())
}
