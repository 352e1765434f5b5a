//! Goal-transfer accuracy and run time on image pairs with known ground truth (written by
//! tests/arbiter/bench_transfer.py from simulator renderings): for every pair and matcher, the
//! navigation pixel is transferred into the reach image and compared with the true reach pixel.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use arbiter::robot::DepthImage;
use arbiter::{
    make_matcher, transfer, transfer_by_depth, GreyImage, MatcherKind, RayScene, TransferParams,
};
use clap::Parser;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use opencv::imgcodecs;
use opencv::prelude::*;
use vision_geometry::camera::PinholeCamera;

#[derive(Parser)]
#[command(about = "Goal pixel transfer accuracy on image pairs with ground truth")]
struct Args {
    /// pairs.json: [{name, nav, reach, nav_px: [u, v], reach_px: [u, v]}], image paths relative to it.
    #[arg(long)]
    pairs: PathBuf,
    /// Comma-separated matchers: orb, sift, onnx, depth_ray.
    #[arg(long, default_value = "orb,sift,depth_ray")]
    matchers: String,
    /// ONNX matcher model (for `onnx`).
    #[arg(long, default_value = "")]
    onnx_model: String,
    /// Neighbourhood half edge (px), as the node's transfer.patch_radius_px.
    #[arg(long)]
    patch_radius_px: Option<u32>,
    /// Fewest inliers, as the node's transfer.min_inliers.
    #[arg(long)]
    min_inliers: Option<u32>,
    /// Lowe ratio, as the node's transfer.ratio.
    #[arg(long)]
    ratio: Option<f64>,
    /// Print every pair.
    #[arg(long)]
    verbose: bool,
}

#[derive(serde::Deserialize)]
struct Pair {
    name: String,
    nav: String,
    reach: String,
    nav_px: [f64; 2],
    reach_px: [f64; 2],
    /// Raw little-endian f32 metres, the reach color image's size.
    reach_depth: String,
    /// fx, fy, cx, cy.
    nav_k: [f64; 4],
    reach_k: [f64; 4],
    /// 4x4, rows: the navigation optical frame in the reach optical frame.
    nav_in_reach: [[f64; 4]; 4],
}

fn pinhole(k: &[f64; 4], image: &GreyImage) -> PinholeCamera {
    PinholeCamera {
        width: image.width,
        height: image.height,
        fx: k[0],
        fy: k[1],
        cx: k[2],
        cy: k[3],
    }
}

fn isometry(m: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let r = Matrix3::from_fn(|i, j| m[i][j]);
    Isometry3::from_parts(
        Translation3::new(m[0][3], m[1][3], m[2][3]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

fn load(path: &std::path::Path) -> anyhow::Result<GreyImage> {
    let m = imgcodecs::imread(&*path.to_string_lossy(), imgcodecs::IMREAD_GRAYSCALE)?;
    anyhow::ensure!(!m.empty(), "cannot read {}", path.display());
    Ok(GreyImage {
        width: m.cols() as u32,
        height: m.rows() as u32,
        data: m.data_bytes()?.to_vec(),
    })
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i]
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let text = std::fs::read_to_string(&args.pairs)
        .with_context(|| format!("reading {}", args.pairs.display()))?;
    let pairs: Vec<Pair> = serde_json::from_str(&text).context("parsing pairs.json")?;
    let dir = args.pairs.parent().unwrap_or(std::path::Path::new("."));
    let images: Vec<(GreyImage, GreyImage)> = pairs
        .iter()
        .map(|p| Ok((load(&dir.join(&p.nav))?, load(&dir.join(&p.reach))?)))
        .collect::<anyhow::Result<_>>()?;
    let depths: Vec<DepthImage> = pairs
        .iter()
        .zip(&images)
        .map(|(p, (_, reach))| {
            let bytes = std::fs::read(dir.join(&p.reach_depth))
                .with_context(|| format!("reading {}", p.reach_depth))?;
            let metres: Vec<f32> = bytes
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            anyhow::ensure!(
                metres.len() == (reach.width * reach.height) as usize,
                "{}: wrong size",
                p.reach_depth
            );
            Ok(DepthImage {
                width: reach.width,
                height: reach.height,
                metres,
            })
        })
        .collect::<anyhow::Result<_>>()?;
    println!("{} pairs from {}", pairs.len(), args.pairs.display());
    println!(
        "{:<9} {:>5} {:>11} {:>8} {:>8} {:>8} {:>8} {:>9} {:>9}",
        "match", "pairs", "transferred", "<=5px", "med px", "p90 px", "max px", "med ms", "p90 ms"
    );
    for name in args
        .matchers
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
    {
        let kind = match name {
            "orb" => MatcherKind::Orb,
            "sift" => MatcherKind::Sift,
            "onnx" => MatcherKind::Onnx,
            "depth_ray" => MatcherKind::DepthRay,
            other => anyhow::bail!("unknown matcher {other}"),
        };
        let mut params = TransferParams {
            matcher: kind,
            onnx_model_path: args.onnx_model.clone(),
            ..TransferParams::default()
        };
        if let Some(r) = args.patch_radius_px {
            params.patch_radius_px = r;
        }
        if let Some(n) = args.min_inliers {
            params.min_inliers = n;
        }
        if let Some(r) = args.ratio {
            params.ratio = r;
        }
        let mut matcher = make_matcher(&params).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let mut errors = Vec::new();
        let mut times_ms = Vec::new();
        let mut refusals: std::collections::BTreeMap<String, usize> = Default::default();
        for ((pair, (nav, reach)), depth) in pairs.iter().zip(&images).zip(&depths) {
            let goal = (pair.nav_px[0], pair.nav_px[1]);
            let (nav_camera, reach_camera, nav_in_reach) = (
                pinhole(&pair.nav_k, nav),
                pinhole(&pair.reach_k, reach),
                isometry(&pair.nav_in_reach),
            );
            let started = Instant::now();
            let r = match matcher.as_mut() {
                Some(m) => transfer(m.as_mut(), nav, goal, reach, &params),
                None => {
                    let scene = RayScene {
                        nav_camera: &nav_camera,
                        reach_camera: &reach_camera,
                        nav_in_reach: &nav_in_reach,
                        depth,
                        depth_range_m: (0.1, 4.0),
                    };
                    transfer_by_depth(goal, &scene, &params)
                }
            };
            times_ms.push(started.elapsed().as_secs_f64() * 1e3);
            match r {
                Ok(t) => {
                    let e = ((t.pixel.0 - pair.reach_px[0]).powi(2)
                        + (t.pixel.1 - pair.reach_px[1]).powi(2))
                    .sqrt();
                    if args.verbose {
                        println!("  {name} {}: ({:.1}, {:.1}) vs ({:.1}, {:.1}): {e:.1} px, {} inliers of {}", pair.name, t.pixel.0, t.pixel.1, pair.reach_px[0], pair.reach_px[1], t.inliers, t.matches);
                    }
                    errors.push(e);
                }
                Err(e) => {
                    if args.verbose {
                        println!("  {name} {}: refused: {e}", pair.name);
                    }
                    // The reason without its numbers, so refusals group by kind.
                    let text = e.to_string();
                    let key: String = text
                        .split('(')
                        .next()
                        .unwrap_or("")
                        .chars()
                        .map(|c| {
                            if c.is_ascii_digit() || c == '.' {
                                '#'
                            } else {
                                c
                            }
                        })
                        .collect();
                    let key = key.trim().to_string();
                    *refusals.entry(key).or_default() += 1;
                }
            }
        }
        errors.sort_by(f64::total_cmp);
        times_ms.sort_by(f64::total_cmp);
        let within = errors.iter().filter(|e| **e <= 5.0).count();
        println!(
            "{:<9} {:>5} {:>11} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>9.2} {:>9.2}",
            name,
            pairs.len(),
            errors.len(),
            within,
            percentile(&errors, 0.5),
            percentile(&errors, 0.9),
            errors.last().copied().unwrap_or(f64::NAN),
            percentile(&times_ms, 0.5),
            percentile(&times_ms, 0.9)
        );
        let wrong = errors.iter().filter(|e| **e > 20.0).count();
        if wrong > 0 {
            println!("       {wrong} transferred more than 20 px off");
        }
        for (why, n) in refusals {
            println!("       refused {n}x: {why}");
        }
    }
    Ok(())
}
