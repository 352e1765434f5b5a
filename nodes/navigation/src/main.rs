//! `navigation`: the tracked goal pixel, the navigation image and the head pose → a plan of future
//! eye poses (`navigation/plan`) and hand-eye targets at the controller's rate
//! (`navigation/targets`). Topics, parameters and behaviour: README.md.

use std::path::Path;
use std::time::Instant;

use futures::StreamExt;
use msgs::builtin_interfaces::msg::Time;
use msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use msgs::geometry_msgs::msg::{Point, PointStamped, Pose, PoseStamped, Quaternion};
use msgs::head_msgs::msg::{HandEyeTargets, TrackedPoint};
use msgs::nav_msgs::msg::{MapMetaData, OccupancyGrid, Path as PathMsg};
use msgs::sensor_msgs::msg::{CameraInfo, Image};
use msgs::std_msgs::msg::Header;
use navigation::frames::HeadFrames;
use navigation::navigator::{
    path_message, route_message, targets_message, BackendKind, Mode, Navigator, OnnxRequest,
};
use navigation::obstacles::Occupancy;
use navigation::onnx_model::{OnnxNavigator, Prediction};
use navigation::params::Params;
use node_runtime::{qos, RosNode, Throttle};

const NODE_NAME: &str = "navigation";
/// Period of `navigation/diagnostics` (s).
const DIAGNOSTICS_PERIOD_S: f64 = 1.0;

/// Wall-clock cost of the node's ticks (targets computed and published).
#[derive(Default)]
struct TickStats {
    count: u64,
    total_s: f64,
    max_s: f64,
}

impl TickStats {
    fn add(&mut self, s: f64) {
        self.count += 1;
        self.total_s += s;
        self.max_s = self.max_s.max(s);
    }
    fn mean_us(&self) -> f64 {
        self.total_s / self.count.max(1) as f64 * 1e6
    }
}

type OnnxResult = (OnnxRequest, Result<(Prediction, f64), String>);

/// One inference and how long it took.
fn predict(model: &mut OnnxNavigator, request: OnnxRequest) -> OnnxResult {
    let started = Instant::now();
    let result = model
        .predict(&request.rgb, request.width, request.height, request.goal_px)
        .map(|p| (p, started.elapsed().as_secs_f64()))
        .map_err(|e| e.to_string());
    (request, result)
}

/// Runs the model off the node's loop, so that targets keep flowing at `rate_hz` while it infers.
fn spawn_onnx_worker(
    mut model: OnnxNavigator,
) -> (
    std::sync::mpsc::Sender<OnnxRequest>,
    futures::channel::mpsc::UnboundedReceiver<OnnxResult>,
) {
    let (request_tx, request_rx) = std::sync::mpsc::channel::<OnnxRequest>();
    let (result_tx, result_rx) = futures::channel::mpsc::unbounded();
    std::thread::Builder::new()
        .name("onnx".into())
        .spawn(move || {
            while let Ok(request) = request_rx.recv() {
                if result_tx
                    .unbounded_send(predict(&mut model, request))
                    .is_err()
                {
                    break;
                }
            }
        })
        .expect("spawning the onnx thread");
    (request_tx, result_rx)
}

fn main() {
    let mut node = RosNode::init(NODE_NAME, Params::declare);
    let setup = Params::from_node(&node)
        .map_err(anyhow::Error::from)
        .and_then(|params| {
            let frames = HeadFrames::from_urdf(&params.urdf_path)
                .map_err(|e| anyhow::anyhow!("parameter 'urdf_path': {e}"))?;
            let model = if params.navigator.backend == BackendKind::Onnx {
                let library = (!params.ort_library.is_empty())
                    .then(|| Path::new(params.ort_library.as_str()));
                Some(
                    OnnxNavigator::load(
                        Path::new(&params.model_path),
                        params.onnx_threads,
                        library,
                    )
                    .map_err(|e| anyhow::anyhow!("parameter 'model_path': {e}"))?,
                )
            } else {
                None
            };
            Ok((params, frames, model))
        });
    let (params, frames, model) = match setup {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(node_runtime::node::EXIT_USAGE);
        }
    };
    let mut navigator = Navigator::new(params.navigator.clone(), frames);
    let mut ticks = TickStats::default();
    if let Err(e) = run(&mut node, &params, &mut navigator, model, &mut ticks) {
        log::error!("{e:#}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
    let c = navigator.counters();
    log::info!(
        "stopped: {} plans, {} holds, {} plan failures, {} dropped; tick mean {:.1} us max {:.1} us over {} ticks",
        c.plans,
        c.holds,
        c.plan_failures,
        node.drops().total_dropped(),
        ticks.mean_us(),
        ticks.max_s * 1e6,
        ticks.count
    );
}

fn run(
    node: &mut RosNode,
    params: &Params,
    navigator: &mut Navigator,
    model: Option<OnnxNavigator>,
    ticks: &mut TickStats,
) -> anyhow::Result<()> {
    let q = params.image_queue_depth;
    let sensor = || qos::sensor(qos::SENSOR_DEFAULT_DEPTH);
    let (images, image_drops) =
        node.create_checked_subscription::<Image>("nav_camera/image_raw", qos::sensor(q))?;
    let (infos, info_drops) =
        node.create_checked_subscription::<CameraInfo>("nav_camera/camera_info", sensor())?;
    let (tracks, track_drops) =
        node.create_checked_subscription::<TrackedPoint>("point_tracker/track", sensor())?;
    let (heads, head_drops) =
        node.create_checked_subscription::<PoseStamped>("localization/head_pose", sensor())?;
    let (depths, depth_drops) =
        node.create_checked_subscription::<Image>("reach_camera/depth/image_raw", qos::sensor(q))?;
    let (reach_infos, reach_info_drops) =
        node.create_checked_subscription::<CameraInfo>("reach_camera/camera_info", sensor())?;
    // In lockstep a plan tick sees every image and track sent before it (the simulator waits for
    // the receipts).
    let image_receipt = node.lockstep_receipt("nav_camera/image_raw")?;
    let track_receipt = node.lockstep_receipt("point_tracker/track")?;
    let depth_receipt = node.lockstep_receipt("reach_camera/depth/image_raw")?;
    let head_receipt = node.lockstep_receipt("localization/head_pose")?;
    let targets = node.create_publisher::<HandEyeTargets>("navigation/targets", qos::reliable())?;
    let plans = node.create_publisher::<PathMsg>("navigation/plan", qos::reliable())?;
    let goals = node.create_publisher::<PointStamped>("navigation/goal", qos::reliable())?;
    let routes = node.create_publisher::<PathMsg>("navigation/route", qos::reliable())?;
    let obstacle_maps =
        node.create_publisher::<OccupancyGrid>("navigation/obstacles", qos::reliable())?;
    let diagnostics =
        node.create_publisher::<DiagnosticArray>("navigation/diagnostics", qos::reliable())?;

    // Free-running, the model infers on its own thread and its plan lands when it is done; in
    // lockstep it infers inside the tick (whose acknowledgement waits for it), so the plan lands at
    // the tick's sim time in every run, however slow the machine.
    let in_lockstep = node.lockstep().is_some();
    let (onnx_tx, onnx_rx, mut inline_model) = match model {
        Some(m) if in_lockstep => (None, None, Some(m)),
        Some(m) => {
            let (tx, rx) = spawn_onnx_worker(m);
            (Some(tx), Some(rx), None)
        }
        None => (None, None, None),
    };
    let clock = node.clock().clone();
    let rate = node.named_rate("plan", params.rate_hz);
    let mut last_diagnostics_s = f64::NEG_INFINITY;
    let mut last_obstacle_map_s = f64::NEG_INFINITY;
    let mut last_mode = std::mem::discriminant(navigator.mode());
    let mut last_remembered = false;
    let world = params.navigator.world_frame.clone();
    let throttle = Throttle::default();
    log::info!(
        "navigation with the {} backend at {} Hz, plan step {} s; waiting for camera_info, track and head pose",
        params.navigator.backend.as_str(),
        params.rate_hz,
        params.navigator.planner.step_s
    );
    node.run(async {
        let images = images.async_stream();
        let infos = infos.async_stream();
        let tracks = tracks.async_stream();
        let heads = heads.async_stream();
        let depths = depths.async_stream();
        let reach_infos = reach_infos.async_stream();
        // Without a model the result stream never yields.
        let mut onnx_results = match onnx_rx {
            Some(rx) => rx.boxed().fuse(),
            None => futures::stream::pending().boxed().fuse(),
        };
        // One sleep that lives across the loop's rounds: a sleep dropped whenever a message arrives
        // first would be re-based on every new one after a /clock jump, starving the ticks.
        let ticks_stream = futures::stream::unfold(rate, |mut rate| async move {
            let ok = rate.sleep().await;
            Some((ok, rate))
        })
        .boxed()
        .fuse();
        futures::pin_mut!(
            images,
            infos,
            tracks,
            heads,
            depths,
            reach_infos,
            ticks_stream
        );
        loop {
            futures::select! {
                r = images.select_next_some() => if let Ok((m, _)) = r {
                    match navigator.on_image(&m, image_receipt.arrival_secs(&m, clock.now_secs())) {
                        Ok(()) => image_drops.accept(),
                        Err(why) => image_drops.drop_message(&why),
                    }
                    image_receipt.took(&m);
                },
                r = infos.select_next_some() => if let Ok((m, _)) = r {
                    match navigator.on_nav_camera_info(&m) {
                        Ok(()) => info_drops.accept(),
                        Err(why) => info_drops.drop_message(&why),
                    }
                },
                r = tracks.select_next_some() => if let Ok((m, _)) = r {
                    match navigator.on_track(&m, track_receipt.arrival_secs(&m, clock.now_secs())) {
                        Ok(()) => track_drops.accept(),
                        Err(why) => track_drops.drop_message(&why),
                    }
                    track_receipt.took(&m);
                },
                r = heads.select_next_some() => if let Ok((m, _)) = r {
                    head_receipt.took(&m);
                    match navigator.on_head_pose(&m, head_receipt.arrival_secs(&m, clock.now_secs())) {
                        Ok(()) => head_drops.accept(),
                        Err(why) => head_drops.drop_message(&why),
                    }
                },
                r = depths.select_next_some() => if let Ok((m, _)) = r {
                    match navigator.on_depth(&m, depth_receipt.arrival_secs(&m, clock.now_secs())) {
                        Ok(()) => depth_drops.accept(),
                        Err(why) => depth_drops.drop_message(&why),
                    }
                    depth_receipt.took(&m);
                },
                r = reach_infos.select_next_some() => if let Ok((m, _)) = r {
                    match navigator.on_reach_camera_info(&m) {
                        Ok(()) => reach_info_drops.accept(),
                        Err(why) => reach_info_drops.drop_message(&why),
                    }
                },
                r = onnx_results.select_next_some() => {
                    let (request, result) = r;
                    if let Err(e) = navigator.on_onnx_result(&request, result, clock.now_secs()) {
                        throttle.log(
                            log::Level::Warn,
                            "onnx",
                            format_args!("onnx prediction failed (plan kept): {e}"),
                        );
                    }
                },
                ok = ticks_stream.select_next_some() => {
                    if !ok {
                        return Ok(());
                    }
                    let started = Instant::now();
                    let now_s = clock.now_secs();
                    let output = navigator.tick(now_s);
                    if let Some(t) = &output {
                        if let Err(e) = targets.publish(targets_message(t, &world, clock.now())) {
                            log::warn!("publishing targets failed: {e:?}");
                        }
                    }
                    if let Some(plan) = navigator.take_new_plan() {
                        if let Err(e) = plans.publish(path_message(&plan, &world)) {
                            log::warn!("publishing the plan failed: {e:?}");
                        }
                        if let Err(e) = routes.publish(route_message(&plan, &world)) {
                            log::warn!("publishing the route failed: {e:?}");
                        }
                        if let Some(p) = plan.goal_point {
                            let goal = PointStamped {
                                header: Header { stamp: clock.now(), frame_id: world.clone() },
                                point: Point { x: p.x, y: p.y, z: p.z },
                            };
                            if let Err(e) = goals.publish(goal) {
                                log::warn!("publishing the goal failed: {e:?}");
                            }
                        }
                    }
                    ticks.add(started.elapsed().as_secs_f64());
                    if onnx_tx.is_some() || inline_model.is_some() {
                        if let Some(request) = navigator.onnx_request(now_s) {
                            if let Some(tx) = &onnx_tx {
                                if tx.send(request).is_err() {
                                    anyhow::bail!("the onnx thread stopped");
                                }
                            } else if let Some(model) = inline_model.as_mut() {
                                let (request, result) = predict(model, request);
                                if let Err(e) = navigator.on_onnx_result(&request, result, now_s) {
                                    throttle.log(
                                        log::Level::Warn,
                                        "onnx",
                                        format_args!("onnx prediction failed (plan kept): {e}"),
                                    );
                                }
                            }
                        }
                    }
                    let remembered = navigator.on_remembered_goal(now_s);
                    if remembered != last_remembered {
                        last_remembered = remembered;
                        if remembered {
                            log::warn!("track lost: walking to the goal's last 3D position (goal_memory_s)");
                        } else {
                            log::info!("walking on the track again");
                        }
                    }
                    let mode = std::mem::discriminant(navigator.mode());
                    if mode != last_mode {
                        last_mode = mode;
                        match navigator.mode() {
                            Mode::Navigating => log::info!("navigating"),
                            Mode::Holding(why) => log::warn!("holding the targets: {why}"),
                            Mode::Waiting(why) => log::info!("waiting: {why}"),
                        }
                    }
                    if params.obstacle_map_period_s > 0.0
                        && now_s - last_obstacle_map_s >= params.obstacle_map_period_s
                    {
                        last_obstacle_map_s = now_s;
                        if let Some(grid) = navigator.obstacles().occupancy() {
                            let message = occupancy_message(&grid, &world, clock.now());
                            if let Err(e) = obstacle_maps.publish(message) {
                                log::warn!("publishing the obstacle map failed: {e:?}");
                            }
                        }
                    }
                    if now_s - last_diagnostics_s >= DIAGNOSTICS_PERIOD_S {
                        last_diagnostics_s = now_s;
                        let array = DiagnosticArray {
                            header: Header { stamp: clock.now(), frame_id: String::new() },
                            status: vec![status(node, navigator, ticks), node.drop_status()],
                        };
                        if let Err(e) = diagnostics.publish(array) {
                            log::warn!("publishing diagnostics failed: {e:?}");
                        }
                    }
                },
            }
        }
    })
}

/// The `navigation/obstacles` message of the obstacle map (the floor at z = 0 of `frame_id`).
fn occupancy_message(grid: &Occupancy, frame_id: &str, stamp: Time) -> OccupancyGrid {
    OccupancyGrid {
        header: Header {
            stamp: stamp.clone(),
            frame_id: frame_id.to_owned(),
        },
        info: MapMetaData {
            map_load_time: stamp,
            resolution: grid.cell_m as f32,
            width: grid.width,
            height: grid.height,
            origin: Pose {
                position: Point {
                    x: grid.origin.x,
                    y: grid.origin.y,
                    z: 0.0,
                },
                orientation: Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.0,
                    w: 1.0,
                },
            },
        },
        data: grid.data.clone(),
    }
}

/// The navigation state for `navigation/diagnostics`.
fn status(node: &RosNode, navigator: &Navigator, ticks: &TickStats) -> DiagnosticStatus {
    let c = navigator.counters();
    let kv = |key: &str, value: String| KeyValue {
        key: key.into(),
        value,
    };
    let (level, mode, message) = match navigator.mode() {
        Mode::Navigating => (DiagnosticStatus::OK, "navigating", "navigating".to_owned()),
        Mode::Holding(why) => (DiagnosticStatus::WARN, "holding", format!("holding: {why}")),
        Mode::Waiting(why) => (DiagnosticStatus::OK, "waiting", format!("waiting: {why}")),
    };
    let mut values = vec![
        kv("backend", navigator.config().backend.as_str().into()),
        kv("mode", mode.into()),
        kv("plans", c.plans.to_string()),
        kv("holds", c.holds.to_string()),
        kv("plan_failures", c.plan_failures.to_string()),
        kv("lead_pauses", c.lead_pauses.to_string()),
        kv("goal_jumps_refused", c.goal_jumps_refused.to_string()),
        kv("goal_rays_refused", c.goal_rays_refused.to_string()),
        kv(
            "plan_compute_ms_last",
            format!("{:.3}", c.last_plan_compute_s * 1e3),
        ),
        kv(
            "plan_compute_ms_mean",
            format!(
                "{:.3}",
                c.total_plan_compute_s / c.plans.max(1) as f64 * 1e3
            ),
        ),
        kv(
            "plan_compute_ms_max",
            format!("{:.3}", c.max_plan_compute_s * 1e3),
        ),
        kv("tick_us_mean", format!("{:.1}", ticks.mean_us())),
        kv("tick_us_max", format!("{:.1}", ticks.max_s * 1e6)),
        kv("obstacle_cells", navigator.obstacle_cells().to_string()),
    ];
    if let Some(plan) = navigator.plan() {
        if let Some(s) = plan.status {
            values.push(kv("plan_status", format!("{s:?}").to_lowercase()));
        }
        if let Some(src) = plan.distance_source {
            values.push(kv("goal_distance_source", src.as_str().into()));
        }
        if let Some(d) = plan.distance_m {
            values.push(kv("goal_distance_m", format!("{d:.3}")));
        }
    }
    DiagnosticStatus {
        level,
        name: format!("{}: navigation", node.fully_qualified_name()),
        message,
        hardware_id: node.fully_qualified_name(),
        values,
    }
}
