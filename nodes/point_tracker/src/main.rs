//! `point_tracker`: tracks the operator's query pixel over `nav_camera/image_raw`.
//! Topics, parameters and behaviour: README.md.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context as _, Result};
use futures::{FutureExt, StreamExt};
use msgs::geometry_msgs::msg::PointStamped;
use msgs::head_msgs::msg::TrackedPoint;
use msgs::sensor_msgs::msg::Image;
use msgs::std_srvs::srv::{TriggerRequest, TriggerResponse};
use point_tracker::ros::{self, RosArgs, Wire};
use point_tracker::{Params, TrackerCore};
use ros2_client::{Name, NodeName, NodeOptions, ServiceMapping, ServiceTypeName};

const NODE_NAME: &str = "point_tracker";
/// How often the loop looks at the shutdown flag when no message arrives.
const SHUTDOWN_POLL: Duration = Duration::from_millis(50);

fn main() {
    let argv: Vec<String> = std::env::args().collect();
    let mut args = match RosArgs::parse(&argv, NODE_NAME) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("[FATAL] [{NODE_NAME}]: {e}");
            std::process::exit(2);
        }
    };
    let name = args.node_name.clone().unwrap_or_else(|| NODE_NAME.into());
    ros::init_logging(&name);
    let params = match Params::from_ros_args(&mut args) {
        Ok(p) => p,
        Err(e) => {
            log::error!("{e}");
            std::process::exit(2);
        }
    };
    if let Err(e) = run(&args, &name, params) {
        log::error!("{e:#}");
        std::process::exit(1);
    }
}

fn topic_name(args: &RosArgs, relative: &str) -> Result<Name> {
    let resolved = args.resolve(relative);
    Name::parse(&resolved).map_err(|e| anyhow::anyhow!("topic name `{resolved}`: {e:?}"))
}

fn run(args: &RosArgs, name: &str, params: Params) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).context("installing signal handlers")?;
    }
    let mut core = match TrackerCore::new(&params) {
        Ok(c) => c,
        Err(e) => {
            log::error!("{e}");
            std::process::exit(2);
        }
    };
    ros::check_receive_buffer();

    let context = node_runtime::context_from_env()?;
    let namespace = args.namespace.clone().unwrap_or_else(|| "/".into());
    let mut node = context
        .new_node(
            NodeName::new(&namespace, name).map_err(|e| anyhow::anyhow!("node name {namespace}/{name}: {e:?}"))?,
            NodeOptions::new().enable_rosout(true),
        )
        .context("creating the node")?;
    smol::spawn(node.spinner().context("node spinner")?.spin()).detach();

    let image_qos = node_runtime::qos::sensor(params.image_queue_depth);
    let image_topic = node.create_topic(
        &topic_name(args, "nav_camera/image_raw")?,
        node_runtime::topic_type::<Image>(),
        &image_qos,
    )?;
    let images = node.create_subscription::<Image>(&image_topic, Some(image_qos))?;
    let query_qos = node_runtime::qos::reliable();
    let query_topic = node.create_topic(
        &topic_name(args, "point_tracker/query")?,
        node_runtime::topic_type::<PointStamped>(),
        &query_qos,
    )?;
    let queries = node.create_subscription::<PointStamped>(&query_topic, Some(query_qos))?;
    // Tracks follow every image: best effort like the image stream they annotate.
    let track_qos = node_runtime::qos::sensor(node_runtime::qos::SENSOR_DEFAULT_DEPTH);
    let track_topic = node.create_topic(
        &topic_name(args, "point_tracker/track")?,
        node_runtime::topic_type::<TrackedPoint>(),
        &track_qos,
    )?;
    let tracks = node.create_publisher::<TrackedPoint>(&track_topic, Some(track_qos))?;
    let service_qos = node_runtime::qos::reliable().history(ros2_client::qos::History::KeepLast { depth: 10 });
    let reset = node.create_server::<Wire<TriggerRequest>, Wire<TriggerResponse>>(
        ServiceMapping::Enhanced,
        &topic_name(args, "point_tracker/reset")?,
        &ServiceTypeName::new("std_srvs", "Trigger"),
        service_qos.clone(),
        service_qos,
    )?;
    log::info!(
        "tracking with backend {} over {} images of history; waiting for images and queries",
        core.backend_name(),
        params.history_length
    );

    smol::block_on(async {
        let image_stream = images.async_stream();
        let query_stream = queries.async_stream();
        let reset_stream = reset.receive_request_stream();
        futures::pin_mut!(image_stream, query_stream, reset_stream);
        while !stop.load(Ordering::Relaxed) {
            let mut tick = FutureExt::fuse(smol::Timer::after(SHUTDOWN_POLL));
            futures::select! {
                r = image_stream.select_next_some() => match r {
                    Ok((image, _)) => {
                        if let Some(track) = core.on_image(&image) {
                            if let Err(e) = tracks.publish(track) {
                                log::warn!("publishing a track failed: {e:?}");
                            }
                        }
                    }
                    Err(e) => log::warn!("image not received: {e:?}"),
                },
                r = query_stream.select_next_some() => match r {
                    Ok((query, _)) => {
                        if let Some(track) = core.on_query(&query) {
                            if let Err(e) = tracks.publish(track) {
                                log::warn!("publishing a track failed: {e:?}");
                            }
                        }
                    }
                    Err(e) => log::warn!("query not received: {e:?}"),
                },
                r = reset_stream.select_next_some() => match r {
                    Ok((id, _)) => {
                        let message = core.reset();
                        log::info!("reset: {message}");
                        let response = Wire(TriggerResponse { success: true, message });
                        if let Err(e) = reset.async_send_response(id, response).await {
                            log::warn!("reset response not sent: {e:?}");
                        }
                    }
                    Err(e) => log::warn!("reset request not received: {e:?}"),
                },
                _ = tick => {}
            }
        }
    });
    let c = core.counters();
    log::info!(
        "shutting down: {} images, {} tracks, {} queries ({} rejected), dropped: {} bad encoding, {} malformed, {} non-finite queries, {} tracker errors",
        c.images,
        c.tracks_published,
        c.queries,
        c.queries_rejected,
        c.dropped_unsupported_encoding,
        c.dropped_malformed_image,
        c.dropped_non_finite_query,
        c.tracker_errors
    );
    Ok(())
}
