//! The robot side of the bridge: the G1 speaks plain DDS (domain 0 by default) on its own Ethernet
//! interface. `rt/lowcmd` / `rt/lowstate` are the ROS topics `/lowcmd` and `/lowstate` on the wire, so
//! the same entities work on the ROS graph's participant when the robot (or the simulator) shares it.

use anyhow::{bail, Context as _};
use node_runtime::ros2_client::dds::rustdds::DomainParticipantBuilder;
use node_runtime::ros2_client::{Context, Node, NodeName, NodeOptions};
use std::net::IpAddr;

/// The IPv4 addresses of a network interface, for DDS to bind to.
pub fn interface_addresses(interface: &str) -> anyhow::Result<Vec<IpAddr>> {
    let all = if_addrs::get_if_addrs().context("cannot list network interfaces")?;
    let found: Vec<IpAddr> = all
        .iter()
        .filter(|i| i.name == interface && i.ip().is_ipv4())
        .map(|i| i.ip())
        .collect();
    if found.is_empty() {
        let names: std::collections::BTreeSet<&str> = all.iter().map(|i| i.name.as_str()).collect();
        bail!("network interface '{interface}' has no IPv4 address (interfaces: {names:?})");
    }
    Ok(found)
}

/// A separate DDS participant for the robot: its own domain and, when given, only its interface.
pub fn robot_node(domain_id: u16, interface: &str) -> anyhow::Result<(Context, Node)> {
    let mut builder = DomainParticipantBuilder::new(domain_id);
    if !interface.is_empty() {
        builder = builder.with_only_networks(interface_addresses(interface)?);
    }
    let participant = builder.build().with_context(|| {
        format!("cannot create the DDS participant for the robot on domain {domain_id}")
    })?;
    let context = Context::from_domain_participant(participant)
        .context("cannot create a context for the robot link")?;
    let node = context
        .new_node(
            NodeName::new("/", "g1_bridge_robot_link")?,
            NodeOptions::new().enable_rosout(false),
        )
        .context("cannot create the robot link node")?;
    Ok((context, node))
}
