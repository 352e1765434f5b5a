//! `reaching`: goals (reach camera pixel + depth, or a 3D point) → whole-body IK →
//! `reaching/targets` approached smoothly. Topics, parameters and behaviour: README.md.

use std::sync::Arc;

use futures::{FutureExt, StreamExt};
use msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use msgs::geometry_msgs::msg::{PointStamped, PoseStamped};
use msgs::head_msgs::msg::HandEyeTargets;
use msgs::sensor_msgs::msg::{CameraInfo, Image, JointState};
use msgs::std_msgs::msg::Header;
use node_runtime::{qos, RosNode, Throttle};
use reaching::{load_model, GoalOutcome, Params, Reacher};

const NODE_NAME: &str = "reaching";
/// Period of `reaching/diagnostics` (s).
const DIAGNOSTICS_PERIOD_S: f64 = 1.0;

fn main() {
    let mut node = RosNode::init(NODE_NAME, Params::declare);
    // Rules the declarations cannot express and the robot description: a bad value stops the
    // node with one line naming the parameter, like the declared checks.
    let reacher = Params::from_node(&node)
        .map_err(anyhow::Error::from)
        .and_then(|params| {
            let model = Arc::new(load_model(&params.urdf_path)?);
            Reacher::new(params, model)
        });
    let mut reacher = match reacher {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(node_runtime::node::EXIT_USAGE);
        }
    };
    if let Err(e) = run(&mut node, &mut reacher) {
        log::error!("{e:#}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
    let c = reacher.counters();
    log::info!(
        "stopped: {} goals ({} planned, {} kept, {} unreachable, {} dropped)",
        c.goals,
        c.planned,
        c.kept,
        c.unreachable,
        node.drops().total_dropped()
    );
}

fn run(node: &mut RosNode, reacher: &mut Reacher) -> anyhow::Result<()> {
    let depth_q = reacher.params().image_queue_depth;
    let (colors, color_drops) = node.create_checked_subscription::<Image>(
        "reach_camera/color/image_raw",
        qos::sensor(depth_q),
    )?;
    let (depths, depth_drops) = node.create_checked_subscription::<Image>(
        "reach_camera/depth/image_raw",
        qos::sensor(depth_q),
    )?;
    let (infos, info_drops) = node.create_checked_subscription::<CameraInfo>(
        "reach_camera/camera_info",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let (goals, goal_drops) =
        node.create_checked_subscription::<PointStamped>("reaching/goal", qos::reliable())?;
    let (joints, joint_drops) = node.create_checked_subscription::<JointState>(
        "joint_states",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let (heads, head_drops) = node.create_checked_subscription::<PoseStamped>(
        "localization/head_pose",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    // In lockstep a reach tick sees every image sent before it (the simulator waits for the receipts).
    let color_receipt = node.lockstep_receipt("reach_camera/color/image_raw")?;
    let depth_receipt = node.lockstep_receipt("reach_camera/depth/image_raw")?;
    let goal_receipt = node.lockstep_receipt("reaching/goal")?;
    let joint_receipt = node.lockstep_receipt("joint_states")?;
    let head_receipt = node.lockstep_receipt("localization/head_pose")?;
    let targets = node.create_publisher::<HandEyeTargets>("reaching/targets", qos::reliable())?;
    let diagnostics =
        node.create_publisher::<DiagnosticArray>("reaching/diagnostics", qos::reliable())?;
    let mut last_diagnostics_s = f64::NEG_INFINITY;
    let clock = node.clock().clone();
    let mut rate = node.named_rate("reach", reacher.params().rate_hz);
    let throttle = Throttle::default();
    let mut announced_finish = false;
    log::info!(
        "reaching with the {} hand, approach {} s; waiting for camera, robot state and goals",
        match reacher.params().hand {
            reaching::HandChoice::Auto => "closest",
            reaching::HandChoice::Left => "left",
            reaching::HandChoice::Right => "right",
        },
        reacher.params().approach_s
    );
    node.run(async {
        let colors = colors.async_stream();
        let depths = depths.async_stream();
        let infos = infos.async_stream();
        let goals = goals.async_stream();
        let joints = joints.async_stream();
        let heads = heads.async_stream();
        futures::pin_mut!(colors, depths, infos, goals, joints, heads);
        loop {
            // A fresh sleep each round: Rate keeps its deadline until a sleep completes.
            let tick = rate.sleep().fuse();
            futures::pin_mut!(tick);
            futures::select! {
                r = colors.select_next_some() => if let Ok((m, _)) = r {
                    color_receipt.took(&m);
                    match reacher.on_color_image(&m) {
                        Ok(()) => color_drops.accept(),
                        Err(why) => color_drops.drop_message(&why),
                    }
                },
                r = depths.select_next_some() => if let Ok((m, _)) = r {
                    depth_receipt.took(&m);
                    let arrived_s = depth_receipt.arrival_secs(&m, clock.now_secs());
                    match reacher.on_depth_image(m, arrived_s) {
                        Ok(()) => depth_drops.accept(),
                        Err(why) => depth_drops.drop_message(&why),
                    }
                },
                r = infos.select_next_some() => if let Ok((m, _)) = r {
                    match reacher.on_camera_info(&m) {
                        Ok(()) => info_drops.accept(),
                        Err(why) => info_drops.drop_message(&why),
                    }
                },
                r = joints.select_next_some() => if let Ok((m, _)) = r {
                    joint_receipt.took(&m);
                    match reacher.on_joint_state(&m, joint_receipt.arrival_secs(&m, clock.now_secs())) {
                        Ok(()) => joint_drops.accept(),
                        Err(why) => joint_drops.drop_message(&why),
                    }
                },
                r = heads.select_next_some() => if let Ok((m, _)) = r {
                    head_receipt.took(&m);
                    match reacher.on_head_pose(&m, head_receipt.arrival_secs(&m, clock.now_secs())) {
                        Ok(()) => head_drops.accept(),
                        Err(why) => head_drops.drop_message(&why),
                    }
                },
                r = goals.select_next_some() => match r {
                    Ok((goal, _)) => match goal_receipt.take(&goal, |arrived_s| reacher.on_goal(&goal, arrived_s), clock.now_secs()) {
                        Ok(outcome) => {
                            goal_drops.accept();
                            match outcome {
                                GoalOutcome::Planned { hand, goal_world: p, residual_m, iterations, solve_time_s } => {
                                    announced_finish = false;
                                    reacher.start_approach_at(clock.now_secs());
                                    log::info!(
                                        "goal ({:.3}, {:.3}, {:.3}) m in world: {} hand, IK residual {:.1} mm \
                                         after {iterations} iterations ({:.2} ms); approaching",
                                        p.x, p.y, p.z, hand.as_str(), residual_m * 1e3, solve_time_s * 1e3
                                    );
                                }
                                GoalOutcome::Kept { .. } => {}
                                GoalOutcome::Unreachable { hand, goal_world: p, residual_m, foot_drift_m } => {
                                    throttle.log(
                                        log::Level::Warn,
                                        "unreachable",
                                        format_args!(
                                            "goal ({:.3}, {:.3}, {:.3}) m in world unreachable, residual {:.2} m \
                                             ({} hand, feet moved {:.3} m); not approached, targets stopped (the controller holds)",
                                            p.x, p.y, p.z, residual_m, hand.as_str(), foot_drift_m
                                        ),
                                    );
                                }
                            }
                        }
                        Err(why) => goal_drops.drop_message(&why),
                    },
                    Err(e) => log::warn!("goal not received: {e:?}"),
                },
                ok = tick => {
                    if !ok {
                        return Ok(());
                    }
                    let now_s = clock.now_secs();
                    if now_s - last_diagnostics_s >= DIAGNOSTICS_PERIOD_S {
                        last_diagnostics_s = now_s;
                        let array = DiagnosticArray {
                            header: Header { stamp: clock.now(), frame_id: String::new() },
                            status: vec![status(node, reacher, now_s), node.drop_status()],
                        };
                        if let Err(e) = diagnostics.publish(array) {
                            log::warn!("publishing diagnostics failed: {e:?}");
                        }
                    }
                    if let Some(message) = reacher.targets_message(now_s, clock.now()) {
                        if let Err(e) = targets.publish(message) {
                            log::warn!("publishing targets failed: {e:?}");
                        }
                        if !announced_finish && reacher.approach_finished(now_s) {
                            announced_finish = true;
                            log::info!("approach finished; holding the reach targets");
                        }
                    }
                },
            }
        }
    })
}

/// The reaching state for `reaching/diagnostics`: goal counts and the goal being approached.
fn status(node: &RosNode, reacher: &Reacher, now_s: f64) -> DiagnosticStatus {
    let c = reacher.counters();
    let kv = |key: &str, value: String| KeyValue {
        key: key.into(),
        value,
    };
    let mut values = vec![
        kv("goals", c.goals.to_string()),
        kv("planned", c.planned.to_string()),
        kv("kept", c.kept.to_string()),
        kv("unreachable", c.unreachable.to_string()),
    ];
    let message = match reacher.active_goal() {
        Some((p, hand)) => {
            values.push(kv(
                "goal_world_m",
                format!("{:.3} {:.3} {:.3}", p.x, p.y, p.z),
            ));
            values.push(kv("hand", hand.as_str().into()));
            if reacher.approach_finished(now_s) {
                "holding the reach targets".to_owned()
            } else {
                "approaching".to_owned()
            }
        }
        None => "no goal".to_owned(),
    };
    DiagnosticStatus {
        level: DiagnosticStatus::OK,
        name: format!("{}: reaching", node.fully_qualified_name()),
        message,
        hardware_id: node.fully_qualified_name(),
        values,
    }
}
