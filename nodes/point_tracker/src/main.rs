//! `point_tracker`: tracks the operator's query pixel over `nav_camera/image_raw`.
//! Topics, parameters and behaviour: README.md.

use futures::StreamExt;
use msgs::geometry_msgs::msg::PointStamped;
use msgs::head_msgs::msg::TrackedPoint;
use msgs::sensor_msgs::msg::Image;
use msgs::std_srvs::srv::{TriggerRequest, TriggerResponse};
use node_runtime::{qos, RosNode, Wire};
use point_tracker::{ros, Params, TrackerCore};

const NODE_NAME: &str = "point_tracker";

fn main() {
    let mut node = RosNode::init(NODE_NAME, Params::declare);
    // Rules the declarations cannot express, and loading the backend (model file): a bad value
    // stops the node with one line naming the parameter, like the declared checks.
    let core = Params::from_node(&node)
        .and_then(|params| TrackerCore::new(&params).map(|core| (params, core)));
    let (params, mut core) = match core {
        Ok(pc) => pc,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(node_runtime::node::EXIT_USAGE);
        }
    };
    ros::check_receive_buffer();
    if let Err(e) = run(&mut node, &params, &mut core) {
        log::error!("{e:#}");
        std::process::exit(node_runtime::node::EXIT_FAILURE);
    }
    let c = core.counters();
    log::info!(
        "stopped: {} images ({} dropped), {} tracks, {} queries ({} rejected, {} dropped)",
        c.images,
        c.images_dropped,
        c.tracks_published,
        c.queries,
        c.queries_rejected,
        c.queries_dropped
    );
}

fn run(node: &mut RosNode, params: &Params, core: &mut TrackerCore) -> anyhow::Result<()> {
    let (images, image_drops) = node.create_checked_subscription::<Image>(
        "nav_camera/image_raw",
        qos::sensor(params.image_queue_depth),
    )?;
    let (queries, query_drops) =
        node.create_checked_subscription::<PointStamped>("point_tracker/query", qos::reliable())?;
    // Tracks follow every image: best effort like the image stream they annotate.
    let tracks = node.create_publisher::<TrackedPoint>(
        "point_tracker/track",
        qos::sensor(qos::SENSOR_DEFAULT_DEPTH),
    )?;
    let reset = node.create_service::<TriggerRequest, TriggerResponse>("point_tracker/reset")?;
    log::info!(
        "tracking with backend {} over {} images of history; waiting for images and queries",
        core.backend_name(),
        params.history_length
    );
    // Lockstep: each image is answered (its track published, or it was dropped) before the
    // simulator runs past its stamp; the topic is named as resolved, like the simulator names it.
    let lockstep = node.lockstep();
    // Queries too (the simulator watches point_tracker/query): a new goal's first track is out before
    // the world moves on.
    let image_topic = node.resolve_name("nav_camera/image_raw")?;
    let query_topic = node.resolve_name("point_tracker/query")?;
    let answered = |topic: &str, loop_name: &str, stamp: &msgs::builtin_interfaces::msg::Time| {
        if let Some(l) = &lockstep {
            l.answered(loop_name, topic, stamp.clone());
        }
    };
    let publish = |track: TrackedPoint| {
        if let Err(e) = tracks.publish(track) {
            log::warn!("publishing a track failed: {e:?}");
        }
    };
    node.run(async {
        let image_stream = images.async_stream();
        let query_stream = queries.async_stream();
        let reset_stream = reset.receive_request_stream();
        futures::pin_mut!(image_stream, query_stream, reset_stream);
        loop {
            futures::select! {
                r = image_stream.select_next_some() => match r {
                    Ok((image, _)) => {
                        match core.on_image(&image) {
                            Ok(track) => {
                                image_drops.accept();
                                track.map(publish);
                            }
                            Err(why) => image_drops.drop_message(&why),
                        }
                        answered(&image_topic, "images", &image.header.stamp);
                    }
                    Err(e) => log::warn!("image not received: {e:?}"),
                },
                r = query_stream.select_next_some() => match r {
                    Ok((query, _)) => {
                        let (track, why) = core.on_query(&query);
                        match why {
                            Some(why) => query_drops.drop_message(&why),
                            None => query_drops.accept(),
                        }
                        track.map(publish);
                        answered(&query_topic, "queries", &query.header.stamp);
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
            }
        }
    })
}
