//! `navigation_bench [--model M] [--runs N]`: per-call cost of the navigation node's hot paths,
//! printed as a table: the onnx backend's preprocessing (640×480 rgb8 → 224×168 tensor) and model
//! run, a geometric plan with 0 / 500 / 2000 obstacle cells, and one controller tick (plan
//! following, targets). Median and p99 in microseconds.

use std::path::PathBuf;
use std::time::Instant;

use clap::Parser;
use nalgebra::{Isometry3, Point2, Vector2};
use navigation::frames::HeadFrames;
use navigation::obstacles::{ObstacleConfig, ObstacleMap};
use navigation::onnx_model::{normalize_goal, preprocess_image, OnnxNavigator};
use navigation::planner::{GeometricPlanner, GoalInfo, PlannerConfig};
use navigation::targets::{CarryPose, PlanFollower};

#[derive(Parser)]
#[command(about = "Per-call cost of the navigation node's hot paths")]
struct Args {
    /// An ONNX navigation model to time (contract v1); without it only preprocessing is timed.
    #[arg(long)]
    model: Option<PathBuf>,
    #[arg(long, default_value_t = 200)]
    runs: usize,
    /// ONNX Runtime intra-op threads.
    #[arg(long, default_value_t = 1)]
    threads: usize,
}

fn time_us(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    let p99 = t[((t.len() as f64 * 0.99) as usize).min(t.len() - 1)];
    (t[t.len() / 2], p99)
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let runs = args.runs.max(1);
    let (w, h) = (640u32, 480u32);
    let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i % 251) as u8).collect();
    println!("{:<44} {:>12} {:>12}", "stage", "median (us)", "p99 (us)");
    let row = |name: &str, (m, p): (f64, f64)| println!("{name:<44} {m:>12.1} {p:>12.1}");
    row(
        "onnx preprocessing 640x480 -> 224x168",
        time_us(runs, || {
            std::hint::black_box(preprocess_image(&rgb, w, h).unwrap());
        }),
    );
    if let Some(path) = &args.model {
        let mut model = OnnxNavigator::load(path, args.threads, None)?;
        let image = preprocess_image(&rgb, w, h)?;
        let goal = normalize_goal(400.0, 200.0, w, h);
        model.run(image.clone(), goal)?; // warm-up
        row(
            &format!("onnx model run ({} threads)", args.threads),
            time_us(runs, || {
                std::hint::black_box(model.run(image.clone(), goal).unwrap());
            }),
        );
    }
    let planner = GeometricPlanner::new(PlannerConfig {
        step_s: 0.5,
        ..PlannerConfig::default()
    });
    let eye = Isometry3::translation(0.0, 0.0, 1.24);
    let goal = GoalInfo {
        bearing: Vector2::x(),
        distance_m: Some(4.0),
        height_m: None,
    };
    for cells in [0usize, 500, 2000] {
        let mut map = ObstacleMap::new(ObstacleConfig::default());
        for k in 0..cells {
            // A scatter of obstacle cells 1-4 m around, away from the straight path.
            let a = k as f64 * 2.399;
            let r = 1.0 + 3.0 * (k as f64 / cells.max(1) as f64);
            map.add_point(Point2::new(r * a.cos(), 0.6 + r * a.sin().abs()), 0.0);
        }
        row(
            &format!("geometric plan, {} obstacle cells", map.len()),
            time_us(runs, || {
                std::hint::black_box(planner.plan(&eye, &goal, &map));
            }),
        );
    }
    let frames = HeadFrames::from_urdf("")?;
    let plan = planner.plan(&eye, &goal, &ObstacleMap::new(ObstacleConfig::default()));
    let follower = PlanFollower::new(
        0.0,
        0.5,
        eye,
        plan.poses,
        frames.eye_to_head_track(),
        CarryPose::default(),
    );
    let mut t = 0.0;
    row(
        "plan following: targets of one tick",
        time_us(runs * 10, || {
            t += 1.0 / 30.0;
            std::hint::black_box(follower.targets_at(t));
        }),
    );
    Ok(())
}
