//! A node with one service, `~/trigger` (std_srvs/Trigger), that counts its calls: how a
//! service is written on the runtime. Try it with `ros2 service call /trigger_server/trigger
//! std_srvs/srv/Trigger` (Cyclone DDS) or the Python harness.

use futures::StreamExt;
use msgs::std_srvs::srv::{TriggerRequest, TriggerResponse};
use node_runtime::{RosNode, Wire};

fn main() {
    let mut node = RosNode::init("trigger_server", |p| {
        p.string("reply", "triggered")
            .description("Text of every response");
    });
    let server = match node.create_service::<TriggerRequest, TriggerResponse>("~/trigger") {
        Ok(s) => s,
        Err(e) => {
            log::error!("{e:#}");
            std::process::exit(1);
        }
    };
    log::info!(
        "serving {}",
        node.resolve_name("~/trigger").unwrap_or_default()
    );
    let result = node.run(async {
        let requests = server.receive_request_stream();
        futures::pin_mut!(requests);
        let mut calls: u64 = 0;
        while let Some(request) = requests.next().await {
            match request {
                Ok((id, _)) => {
                    calls += 1;
                    let reply: String = node.param("reply")?;
                    let response = TriggerResponse {
                        success: true,
                        message: format!("{reply} {calls}"),
                    };
                    if let Err(e) = server.async_send_response(id, Wire(response)).await {
                        log::warn!("reply failed: {e:?}");
                    }
                }
                Err(e) => log::warn!("bad request: {e:?}"),
            }
        }
        Ok(())
    });
    if let Err(e) = result {
        log::error!("{e:#}");
        std::process::exit(1);
    }
}
