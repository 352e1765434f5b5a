//! `arbiter`: the `deliver` action, the delivery state machine and the mux to `wbc/targets`.
//! Topics, parameters and behaviour: README.md.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use anyhow::Context;
use arbiter::machine::{Effect, EndStatus, Outcome};
use arbiter::robot::Robot;
use arbiter::{make_matcher, Arbiter, Matcher, Params, Phase, Source, SuccessCheck};
use futures::stream::FuturesUnordered;
use futures::{FutureExt, StreamExt};
use msgs::diagnostic_msgs::msg::{DiagnosticArray, DiagnosticStatus, KeyValue};
use msgs::geometry_msgs::msg::{PointStamped, PoseStamped};
use msgs::head_msgs::action::{DeliverFeedback, DeliverGoal, DeliverResult};
use msgs::head_msgs::msg::{DeliveryStatus, HandEyeTargets, TrackedPoint};
use msgs::sensor_msgs::msg::{CameraInfo, Image, JointState};
use msgs::std_msgs::msg::{Bool, Header};
use node_runtime::action::{ActionRequest, GoalServer};
use node_runtime::ros2_client::action::GoalId;
use node_runtime::{qos, GoalEnd, RosNode};

const NODE_NAME: &str = "arbiter";
/// Period of `arbiter/diagnostics` (s).
const DIAGNOSTICS_PERIOD_S: f64 = 1.0;

fn main() {
    let mut node = RosNode::init(NODE_NAME, Params::declare);
    let setup = Params::from_node(&node)
        .map_err(anyhow::Error::from)
        .and_then(|params| {
            let robot = Robot::load(
                &params.urdf_path,
                &params.head_frame,
                &params.camera_frame,
                &params.nav_camera_frame,
            )?;
            let matcher = make_matcher(&params.transfer).map_err(|e| {
                // Name the parameter that has to change: the runtime library, the model, or the backend.
                let name = match (&e, params.transfer.matcher) {
                    (arbiter::TransferError::Onnx(_), arbiter::MatcherKind::Onnx) => {
                        "transfer.onnx.runtime_library"
                    }
                    (_, arbiter::MatcherKind::Onnx) => "transfer.onnx.model_path",
                    _ => "transfer.matcher",
                };
                anyhow::anyhow!("parameter '{name}': {e}")
            })?;
            Ok((params, robot, matcher))
        });
    let (params, robot, matcher) = match setup {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(node_runtime::node::EXIT_USAGE);
        }
    };
    let mut arbiter = Arbiter::new(params, robot.camera_in_head(), robot.nav_in_reach());
    if let Err(e) = run(&mut node, &mut arbiter, robot, matcher) {
        log::error!("{e:#}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
    let c = arbiter.counters();
    log::info!(
        "stopped: {} goals ({} succeeded, {} failed, {} stopped, {} rejected), {} messages dropped",
        c.goals,
        c.succeeded,
        c.failed,
        c.stopped,
        c.rejected,
        node.drops().total_dropped()
    );
}

fn end_status(s: EndStatus) -> GoalEnd {
    match s {
        EndStatus::Succeeded => GoalEnd::Succeeded,
        EndStatus::Aborted => GoalEnd::Aborted,
        EndStatus::Canceled => GoalEnd::Canceled,
    }
}

fn result_of(o: &Outcome) -> DeliverResult {
    DeliverResult {
        success: o.success,
        reason: o.reason.clone(),
        hand_error_m: o.hand_error_m,
    }
}

fn run(
    node: &mut RosNode,
    arbiter: &mut Arbiter,
    mut robot: Robot,
    matcher: Option<Box<dyn Matcher>>,
) -> anyhow::Result<()> {
    let p = arbiter.params().clone();
    let depth_q = p.image_queue_depth;
    let (nav_images, nav_drops) =
        node.create_checked_subscription::<Image>("nav_camera/image_raw", qos::sensor(depth_q))?;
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
    let (nav_infos, nav_info_drops) = node.create_checked_subscription::<CameraInfo>(
        "nav_camera/camera_info",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let (tracks, track_drops) = node.create_checked_subscription::<TrackedPoint>(
        "point_tracker/track",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let (nav_targets, nav_target_drops) =
        node.create_checked_subscription::<HandEyeTargets>("navigation/targets", qos::reliable())?;
    let (reach_targets, reach_target_drops) =
        node.create_checked_subscription::<HandEyeTargets>("reaching/targets", qos::reliable())?;
    let (teleop_targets, teleop_drops) =
        node.create_checked_subscription::<HandEyeTargets>("teleop/targets", qos::reliable())?;
    let (estops, _estop_drops) =
        node.create_checked_subscription::<Bool>("estop", qos::latched())?;
    let (falls, _fall_drops) =
        node.create_checked_subscription::<Bool>("wbc/fallen", qos::latched())?;
    let (heads, head_drops) = node.create_checked_subscription::<PoseStamped>(
        "localization/head_pose",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let (nav_goals, nav_goal_drops) =
        node.create_checked_subscription::<PointStamped>("navigation/goal", qos::reliable())?;
    let (joints, joint_drops) = node.create_checked_subscription::<JointState>(
        "joint_states",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    // In lockstep a decision tick sees every image, track and target sent before it (the
    // simulator waits for the receipts).
    let receipt = |topic: &str| node.lockstep_receipt(topic);
    let (nav_image_receipt, color_receipt, depth_receipt, track_receipt) = (
        receipt("nav_camera/image_raw")?,
        receipt("reach_camera/color/image_raw")?,
        receipt("reach_camera/depth/image_raw")?,
        receipt("point_tracker/track")?,
    );
    let (nav_target_receipt, reach_target_receipt, nav_goal_receipt) = (
        receipt("navigation/targets")?,
        receipt("reaching/targets")?,
        receipt("navigation/goal")?,
    );
    let (head_receipt, joint_receipt) =
        (receipt("localization/head_pose")?, receipt("joint_states")?);
    let wbc = node.create_publisher::<HandEyeTargets>("wbc/targets", qos::reliable())?;
    let status_pub = node.create_publisher::<DeliveryStatus>("arbiter/status", qos::reliable())?;
    let reaching_goal = node.create_publisher::<PointStamped>("reaching/goal", qos::reliable())?;
    let query = node.create_publisher::<PointStamped>("point_tracker/query", qos::reliable())?;
    let diagnostics =
        node.create_publisher::<DiagnosticArray>("arbiter/diagnostics", qos::reliable())?;
    let server = node
        .create_goal_server::<DeliverGoal, DeliverResult, DeliverFeedback>("deliver")
        .context("creating the deliver action server")?;
    let matcher: Arc<Mutex<Option<Box<dyn Matcher>>>> = Arc::new(Mutex::new(matcher));
    let clock = node.clock().clone();
    let mut rate = node.named_rate("decide", p.rate_hz);
    let in_lockstep = node.lockstep().is_some();
    let status_period_s = 1.0 / p.status_rate_hz;
    let mut last_status_s = f64::NEG_INFINITY;
    let mut last_diagnostics_s = f64::NEG_INFINITY;
    let mut latest_joints: Option<(JointState, f64)> = None;
    log::info!(
        "arbiter ready: deliver action, {} transfer, {} Hz to wbc/targets; waiting for a goal",
        p.transfer.matcher.as_str(),
        p.rate_hz
    );
    let server = &server;
    node.run(async {
        let nav_images = nav_images.async_stream();
        let colors = colors.async_stream();
        let depths = depths.async_stream();
        let infos = infos.async_stream();
        let nav_infos = nav_infos.async_stream();
        let tracks = tracks.async_stream();
        let nav_targets = nav_targets.async_stream();
        let reach_targets = reach_targets.async_stream();
        let teleop_targets = teleop_targets.async_stream();
        let estops = estops.async_stream();
        let falls = falls.async_stream();
        let heads = heads.async_stream();
        let joints = joints.async_stream();
        let nav_goals = nav_goals.async_stream();
        futures::pin_mut!(nav_images, colors, depths, infos, nav_infos, tracks, nav_targets, reach_targets, teleop_targets, estops, falls, heads, joints, nav_goals);
        let mut active: Option<GoalId> = None;
        // The stamp of this iteration's wbc/targets: a phase change made by the tick is stamped
        // the same on arbiter/status, so a listener can tell which phase every target is from.
        let mut tick_stamp = None;
        let mut transfers = FuturesUnordered::new();
        loop {
            let tick = rate.sleep().fuse();
            let request = server.next().fuse();
            futures::pin_mut!(tick, request);
            let now_s = clock.now_secs();
            futures::select! {
                r = nav_images.select_next_some() => if let Ok((m, _)) = r {
                    nav_image_receipt.took(&m);
                    match arbiter.on_nav_image(m) { Ok(()) => nav_drops.accept(), Err(why) => nav_drops.drop_message(&why) }
                },
                r = colors.select_next_some() => if let Ok((m, _)) = r {
                    color_receipt.took(&m);
                    let now_s = color_receipt.arrival_secs(&m, now_s);
                    match arbiter.on_reach_color(m, now_s) { Ok(()) => color_drops.accept(), Err(why) => color_drops.drop_message(&why) }
                },
                r = depths.select_next_some() => if let Ok((m, _)) = r {
                    depth_receipt.took(&m);
                    let now_s = depth_receipt.arrival_secs(&m, now_s);
                    match arbiter.on_reach_depth(m, now_s) { Ok(()) => depth_drops.accept(), Err(why) => depth_drops.drop_message(&why) }
                },
                r = infos.select_next_some() => if let Ok((m, _)) = r {
                    match arbiter.on_camera_info(&m) { Ok(()) => info_drops.accept(), Err(why) => info_drops.drop_message(&why) }
                },
                r = nav_infos.select_next_some() => if let Ok((m, _)) = r {
                    match arbiter.on_nav_camera_info(&m) { Ok(()) => nav_info_drops.accept(), Err(why) => nav_info_drops.drop_message(&why) }
                },
                r = tracks.select_next_some() => if let Ok((m, _)) = r {
                    match arbiter.on_track(&m, track_receipt.arrival_secs(&m, now_s)) { Ok(()) => track_drops.accept(), Err(why) => track_drops.drop_message(&why) }
                    track_receipt.took(&m);
                },
                r = nav_targets.select_next_some() => if let Ok((m, _)) = r {
                    match arbiter.on_targets(Source::Navigation, &m, nav_target_receipt.arrival_secs(&m, now_s)) { Ok(()) => nav_target_drops.accept(), Err(why) => nav_target_drops.drop_message(&why) }
                    nav_target_receipt.took(&m);
                },
                r = reach_targets.select_next_some() => if let Ok((m, _)) = r {
                    match arbiter.on_targets(Source::Reaching, &m, reach_target_receipt.arrival_secs(&m, now_s)) { Ok(()) => reach_target_drops.accept(), Err(why) => reach_target_drops.drop_message(&why) }
                    reach_target_receipt.took(&m);
                },
                r = teleop_targets.select_next_some() => if let Ok((m, _)) = r {
                    match arbiter.on_targets(Source::Teleop, &m, now_s) { Ok(()) => teleop_drops.accept(), Err(why) => teleop_drops.drop_message(&why) }
                },
                r = falls.select_next_some() => if let Ok((m, _)) = r {
                    arbiter.on_fallen(m.data);
                },
                r = estops.select_next_some() => if let Ok((m, _)) = r {
                    arbiter.on_estop(m.data);
                },
                r = nav_goals.select_next_some() => if let Ok((m, _)) = r {
                    match arbiter.on_navigation_goal(&m, nav_goal_receipt.arrival_secs(&m, now_s)) { Ok(()) => nav_goal_drops.accept(), Err(why) => nav_goal_drops.drop_message(&why) }
                    nav_goal_receipt.took(&m);
                },
                r = heads.select_next_some() => if let Ok((m, _)) = r {
                    head_receipt.took(&m);
                    match arbiter.on_head_pose(&m, head_receipt.arrival_secs(&m, now_s)) { Ok(()) => head_drops.accept(), Err(why) => head_drops.drop_message(&why) }
                },
                r = joints.select_next_some() => if let Ok((m, _)) = r {
                    joint_receipt.took(&m);
                    if m.name.len() == m.position.len() {
                        joint_drops.accept();
                        let arrived_s = joint_receipt.arrival_secs(&m, now_s);
                        latest_joints = Some((m, arrived_s));
                    } else {
                        joint_drops.drop_message(&node_runtime::Invalid {
                            reason: node_runtime::DropReason::WrongLength,
                            detail: format!("{} names, {} positions", m.name.len(), m.position.len()),
                        });
                    }
                },
                r = request => match r {
                    Ok(ActionRequest::Goal(goal)) => match arbiter.on_goal(&goal.goal, now_s) {
                        Err(why) => {
                            log::warn!("goal rejected: {why}");
                            if let Err(e) = server.reject(goal) {
                                log::warn!("rejecting a goal failed: {e:#}");
                            }
                        }
                        Ok(preempted) => {
                            if let (Some(outcome), Some(old)) = (preempted, active.take()) {
                                finish(server, old, &outcome);
                            }
                            match server.accept(goal) {
                                Ok(id) => active = Some(id),
                                Err(e) => log::warn!("accepting a goal failed: {e:#}"),
                            }
                        }
                    },
                    Ok(ActionRequest::Cancel(request)) => {
                        let ours: Vec<GoalId> = request.goals.iter().copied().filter(|id| active == Some(*id)).collect();
                        if let Err(e) = server.answer_cancel(request, &ours) {
                            log::warn!("answering a cancel request failed: {e:#}");
                        }
                        if !ours.is_empty() {
                            arbiter.on_cancel();
                        }
                    }
                    Err(e) => log::warn!("action request not received: {e:#}"),
                },
                r = transfers.select_next_some() => {
                    let (id, result, took_s) = r;
                    if let Err(e) = &result {
                        log::debug!("transfer {id}: {e}");
                    }
                    arbiter.on_transfer_result(id, result, took_s, clock.now_secs());
                },
                ok = tick => {
                    if !ok {
                        return Ok(());
                    }
                    if arbiter.phase() == Phase::Reaching && p.success_check == SuccessCheck::Measured {
                        if let (Some((j, t)), Some(head)) = (latest_joints.as_ref(), arbiter.head_pose(now_s)) {
                            if now_s - t <= p.state_timeout_s {
                                match robot.hand_positions(j, &head) {
                                    Ok((l, r)) => arbiter.on_hands(l, r, *t),
                                    Err(why) => joint_drops.drop_message(&why),
                                }
                            }
                        }
                    }
                    let stamp = clock.now();
                    let now_s = stamp.as_secs_f64();
                    tick_stamp = Some(stamp.clone());
                    if let Some(msg) = arbiter.tick(now_s, stamp) {
                        if let Err(e) = wbc.publish(msg) {
                            log::warn!("publishing wbc/targets failed: {e:?}");
                        }
                    }
                    if let Some(job) = arbiter.transfer_job(now_s) {
                        let matcher = matcher.clone();
                        let params = p.clone();
                        let run = move || {
                            let started = Instant::now();
                            let mut m = matcher.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                            let r = job.run(m.as_mut().map(|b| b.as_mut() as &mut dyn Matcher), &params);
                            (job.id, r, started.elapsed().as_secs_f64())
                        };
                        if in_lockstep {
                            // In lockstep the match is part of this tick's work (the tick's acknowledgement
                            // waits for it): its result lands at the tick's own sim time in every run, not
                            // whenever a thread of a busy machine finishes.
                            let (id, result, took_s) = run();
                            if let Err(e) = &result {
                                log::debug!("transfer {id}: {e}");
                            }
                            arbiter.on_transfer_result(id, result, took_s, now_s);
                        } else {
                            transfers.push(smol::unblock(run));
                        }
                    }
                    if now_s - last_diagnostics_s >= DIAGNOSTICS_PERIOD_S {
                        last_diagnostics_s = now_s;
                        let array = DiagnosticArray {
                            header: Header { stamp: clock.now(), frame_id: String::new() },
                            status: vec![status(node, arbiter), node.drop_status()],
                        };
                        if let Err(e) = diagnostics.publish(array) {
                            log::warn!("publishing diagnostics failed: {e:?}");
                        }
                    }
                },
            }
            // Effects of whatever happened: queries, reaching goals, results.
            for effect in arbiter.drain_effects() {
                match effect {
                    Effect::Query(q) => {
                        if let Err(e) = query.publish(q) {
                            log::warn!("publishing point_tracker/query failed: {e:?}");
                        }
                    }
                    Effect::ReachingGoal(g) => {
                        log::info!("reaching/goal: pixel ({:.1}, {:.1}) of the reach image", g.point.x, g.point.y);
                        if let Err(e) = reaching_goal.publish(g) {
                            log::warn!("publishing reaching/goal failed: {e:?}");
                        }
                    }
                    Effect::Finished(outcome) => {
                        log::info!("goal ended: {} ({})", if outcome.success { "succeeded" } else { "not succeeded" }, outcome.reason);
                        if let Some(id) = active.take() {
                            finish(server, id, &outcome);
                        }
                    }
                }
            }
            let stamp = tick_stamp.take().unwrap_or_else(|| clock.now());
            let now_s = stamp.as_secs_f64();
            let changed = arbiter.take_changed();
            if changed || now_s - last_status_s >= status_period_s {
                last_status_s = now_s;
                if let Err(e) = status_pub.publish(arbiter.status_message(stamp)) {
                    log::warn!("publishing arbiter/status failed: {e:?}");
                }
                if let Some(id) = active {
                    let feedback = DeliverFeedback { phase: arbiter.phase().wire(), distance_m: arbiter.distance_m() };
                    if let Err(e) = server.feedback(id, feedback) {
                        log::warn!("{e:#}");
                    }
                }
            }
        }
    })
}

/// Ends the action goal: its result goes to every result request, now and later.
fn finish(
    server: &GoalServer<DeliverGoal, DeliverResult, DeliverFeedback>,
    id: GoalId,
    outcome: &Outcome,
) {
    if let Err(e) = server.finish(id, end_status(outcome.status), result_of(outcome)) {
        log::warn!("sending a goal result failed: {e:#}");
    }
}

/// The arbiter's state for arbiter/diagnostics.
fn status(node: &RosNode, arbiter: &Arbiter) -> DiagnosticStatus {
    let c = arbiter.counters();
    let kv = |key: &str, value: String| KeyValue {
        key: key.into(),
        value,
    };
    let forwarded = arbiter.mux().forwarded_counts();
    let mean_transfer_ms = if c.transfers > 0 {
        c.transfer_time_s_total / c.transfers as f64 * 1e3
    } else {
        0.0
    };
    let values = vec![
        kv("phase", arbiter.phase().as_str().into()),
        kv("detail", arbiter.detail().into()),
        kv("estop", arbiter.estop().to_string()),
        kv("goals", c.goals.to_string()),
        kv("rejected", c.rejected.to_string()),
        kv("succeeded", c.succeeded.to_string()),
        kv("failed", c.failed.to_string()),
        kv("stopped", c.stopped.to_string()),
        kv("transfers", c.transfers.to_string()),
        kv("transfers_ok", c.transfers_ok.to_string()),
        kv(
            "tentative_transitions_refused",
            c.tentative_transitions_refused.to_string(),
        ),
        kv("placements_refused", c.placements_refused.to_string()),
        kv("transfer_mean_ms", format!("{mean_transfer_ms:.1}")),
        kv("forwarded_navigation", forwarded[0].to_string()),
        kv("forwarded_reaching", forwarded[1].to_string()),
        kv("forwarded_teleop", forwarded[2].to_string()),
        kv("holds", forwarded[3].to_string()),
        kv(
            "head_steps_clamped",
            arbiter.mux().head_steps_clamped().to_string(),
        ),
    ];
    DiagnosticStatus {
        level: if arbiter.estop() {
            DiagnosticStatus::WARN
        } else {
            DiagnosticStatus::OK
        },
        name: format!("{}: arbiter", node.fully_qualified_name()),
        message: format!("{}: {}", arbiter.phase().as_str(), arbiter.detail()),
        hardware_id: node.fully_qualified_name(),
        values,
    }
}
