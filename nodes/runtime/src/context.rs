//! Creating the DDS participant / ros2-client [`Context`] from the standard ROS 2 environment.

use std::net::{IpAddr, Ipv4Addr};

use anyhow::{bail, Context as _};
use ros2_client::{dds::rustdds::DomainParticipantBuilder, Context};

/// Highest ROS_DOMAIN_ID that ROS 2 accepts on Linux (the RTPS port formula overflows above it).
pub const MAX_DOMAIN_ID: u16 = 232;

/// Network settings that ROS 2 reads from the environment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NetworkConfig {
    /// `ROS_DOMAIN_ID`, default 0.
    pub domain_id: u16,
    /// Discovery and traffic only over loopback (`ROS_LOCALHOST_ONLY=1` or
    /// `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`).
    pub localhost_only: bool,
}

impl NetworkConfig {
    /// Read the settings through `lookup` (so tests need not touch the process environment).
    pub fn from_lookup(lookup: impl Fn(&str) -> Option<String>) -> anyhow::Result<Self> {
        let domain_id = match lookup("ROS_DOMAIN_ID") {
            None => 0,
            Some(raw) if raw.trim().is_empty() => 0,
            Some(raw) => match raw.trim().parse::<u16>() {
                Ok(id) if id <= MAX_DOMAIN_ID => id,
                _ => bail!(
                    "ROS_DOMAIN_ID = '{raw}' is not a domain id: expected an integer in [0, {MAX_DOMAIN_ID}]"
                ),
            },
        };
        let localhost_only_flag = lookup("ROS_LOCALHOST_ONLY").is_some_and(|v| v.trim() == "1");
        let range_localhost = match lookup("ROS_AUTOMATIC_DISCOVERY_RANGE") {
            None => false,
            Some(v) => match v.trim().to_ascii_uppercase().as_str() {
                "LOCALHOST" => true,
                "" | "SUBNET" | "SYSTEM_DEFAULT" => false,
                // OFF means "no automatic discovery": the nearest we can do is keep it on this host.
                "OFF" => true,
                other => bail!(
                    "ROS_AUTOMATIC_DISCOVERY_RANGE = '{other}' is not one of LOCALHOST, SUBNET, OFF, SYSTEM_DEFAULT"
                ),
            },
        };
        Ok(Self {
            domain_id,
            localhost_only: localhost_only_flag || range_localhost,
        })
    }

    /// Read the settings from the process environment.
    pub fn from_env() -> anyhow::Result<Self> {
        Self::from_lookup(|k| std::env::var(k).ok())
    }

    /// Create the ros2-client [`Context`] (one DDS participant) for these settings.
    ///
    /// RustDDS 0.15 now and then fails to set up a participant when several start at the same
    /// moment ("Unable to create discovery DataReader"); a few retries get past it.
    pub fn create_context(&self) -> anyhow::Result<Context> {
        let mut last_error = None;
        for attempt in 1..=PARTICIPANT_ATTEMPTS {
            match self.try_create_context() {
                Ok(c) => return Ok(c),
                Err(e) => {
                    if attempt < PARTICIPANT_ATTEMPTS {
                        log::warn!(
                            "DDS participant start failed (attempt {attempt}): {e:#}; retrying"
                        );
                        std::thread::sleep(PARTICIPANT_RETRY_DELAY);
                    }
                    last_error = Some(e);
                }
            }
        }
        Err(last_error.unwrap_or_else(|| anyhow::anyhow!("no attempt made")))
    }

    fn try_create_context(&self) -> anyhow::Result<Context> {
        let mut builder = DomainParticipantBuilder::new(self.domain_id);
        if self.localhost_only {
            // Only the loopback interface is used for multicast discovery and advertised in
            // locators, so peers on other hosts neither hear nor reach us.
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
        }
        let participant = builder.build().with_context(|| {
            format!(
                "cannot create the DDS participant for ROS_DOMAIN_ID {}",
                self.domain_id
            )
        })?;
        Context::from_domain_participant(participant)
            .context("cannot create the ROS 2 context on the DDS participant")
    }
}

/// How often [`NetworkConfig::create_context`] tries, and how long it waits in between.
const PARTICIPANT_ATTEMPTS: u32 = 3;
const PARTICIPANT_RETRY_DELAY: std::time::Duration = std::time::Duration::from_millis(50);

/// The ros2-client [`Context`] for `ROS_DOMAIN_ID` and the localhost-only settings of the
/// environment. A bad `ROS_DOMAIN_ID` is an error naming the variable and the allowed range.
pub fn context_from_env() -> anyhow::Result<Context> {
    NetworkConfig::from_env()?.create_context()
}

/// Where Linux keeps the largest socket receive buffer a process may ask for.
pub const RMEM_MAX_PATH: &str = "/proc/sys/net/core/rmem_max";

/// Receive buffer that raw 640x480 rgb8 images at 30 Hz need without loss (DESIGN.md: at
/// the stock 212,992 bytes most frames are lost, 4 MiB works).
pub const IMAGE_RECEIVE_BUFFER_BYTES: u64 = 4 * 1024 * 1024;

/// The kernel's `net.core.rmem_max`, `None` where it cannot be read (not Linux).
pub fn receive_buffer_limit() -> Option<u64> {
    std::fs::read_to_string(RMEM_MAX_PATH)
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// For nodes that move images: a warning with the `sysctl` line to fix it when the kernel
/// caps socket receive buffers below `needed_bytes`, `None` when it does not.
pub fn receive_buffer_warning(limit: Option<u64>, needed_bytes: u64) -> Option<String> {
    let limit = limit?;
    (limit < needed_bytes).then(|| {
        format!(
            "net.core.rmem_max is {limit} bytes, below the {needed_bytes} that images need: \
             large messages will be lost. Fix: sudo sysctl -w net.core.rmem_max={needed_bytes}"
        )
    })
}

/// Log [`receive_buffer_warning`] for this machine, if any. Returns whether it warned.
pub fn warn_if_receive_buffer_small(needed_bytes: u64) -> bool {
    match receive_buffer_warning(receive_buffer_limit(), needed_bytes) {
        Some(w) => {
            log::warn!("{w}");
            true
        }
        None => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(vars: &[(&str, &str)]) -> anyhow::Result<NetworkConfig> {
        let vars: Vec<(String, String)> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        NetworkConfig::from_lookup(move |k| {
            vars.iter()
                .find(|(name, _)| name == k)
                .map(|(_, v)| v.clone())
        })
    }

    #[test]
    fn defaults_are_domain_0_on_all_networks() {
        assert_eq!(
            cfg(&[]).unwrap(),
            NetworkConfig {
                domain_id: 0,
                localhost_only: false
            }
        );
    }

    #[test]
    fn domain_id_is_read_and_bounded() {
        assert_eq!(cfg(&[("ROS_DOMAIN_ID", "42")]).unwrap().domain_id, 42);
        assert_eq!(cfg(&[("ROS_DOMAIN_ID", "232")]).unwrap().domain_id, 232);
        for bad in ["233", "-1", "seven", "1.5"] {
            let err = cfg(&[("ROS_DOMAIN_ID", bad)]).unwrap_err().to_string();
            assert!(
                err.contains("ROS_DOMAIN_ID") && err.contains("[0, 232]"),
                "{err}"
            );
        }
    }

    #[test]
    fn receive_buffer_warning_names_the_fix() {
        let w = receive_buffer_warning(Some(212_992), IMAGE_RECEIVE_BUFFER_BYTES).unwrap();
        assert!(
            w.contains("212992") && w.contains("sysctl -w net.core.rmem_max=4194304"),
            "{w}"
        );
        assert!(receive_buffer_warning(Some(8 << 20), IMAGE_RECEIVE_BUFFER_BYTES).is_none());
        assert!(receive_buffer_warning(None, IMAGE_RECEIVE_BUFFER_BYTES).is_none());
    }

    #[test]
    fn localhost_only_from_either_variable() {
        assert!(cfg(&[("ROS_LOCALHOST_ONLY", "1")]).unwrap().localhost_only);
        assert!(!cfg(&[("ROS_LOCALHOST_ONLY", "0")]).unwrap().localhost_only);
        assert!(
            cfg(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "localhost")])
                .unwrap()
                .localhost_only
        );
        assert!(
            !cfg(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")])
                .unwrap()
                .localhost_only
        );
        assert!(cfg(&[("ROS_AUTOMATIC_DISCOVERY_RANGE", "everywhere")]).is_err());
    }
}
