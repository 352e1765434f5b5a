//! `talker`: publishes std_msgs/String on `chatter` at `rate_hz`.

use demo_nodes::{talker_text, TALKER_MODES};
use msgs::std_msgs::msg::String as StringMsg;
use node_runtime::{qos, RosNode};

fn main() {
    let mut node = RosNode::init("talker", |p| {
        p.double("rate_hz", 10.0)
            .range(1.0, 1000.0)
            .description("Messages per second");
        p.string("prefix", "hello")
            .description("Text that starts every message");
        p.string("mode", "counter")
            .choices(&TALKER_MODES)
            .description("counter: 'prefix N'; plain: 'prefix'; shout: 'PREFIX N!'");
    });
    if let Err(e) = run(&mut node) {
        log::error!("{e:#}");
        std::process::exit(1);
    }
}

fn run(node: &mut RosNode) -> anyhow::Result<()> {
    let publisher = node.create_publisher::<StringMsg>("chatter", qos::reliable())?;
    let rate_hz: f64 = node.param("rate_hz")?;
    let mut rate = node.rate(rate_hz);
    node.on_shutdown(|| log::info!("talker stopped"));
    log::info!(
        "publishing on {} at {rate_hz} Hz",
        node.resolve_name("chatter")?
    );
    node.run(async {
        let mut count: u64 = 0;
        while rate.sleep().await {
            count += 1;
            // Read each time: `ros2 param set` changes take effect at the next message.
            let text = talker_text(
                &node.param::<String>("mode")?,
                &node.param::<String>("prefix")?,
                count,
            );
            log::debug!("publishing '{text}'");
            if let Err(e) = publisher.publish(StringMsg { data: text }) {
                log::warn!("publish failed: {e:?}");
            }
        }
        Ok(())
    })
}
