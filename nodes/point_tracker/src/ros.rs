//! The small pieces of ROS plumbing this node needs beyond what `node_runtime` offered when it
//! was written: the `--ros-args` forms, a stderr logger and the receive-buffer check.
//! (To be replaced by `node_runtime`'s equivalents once they land.)

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// A message wrapper that ros2-client's services accept (`ros2_client::Message`), serialising
/// exactly as the wrapped generated type.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Wire<T>(pub T);

impl<T: Serialize + serde::de::DeserializeOwned> ros2_client::Message for Wire<T> {}

/// Parsed `--ros-args`: node name, namespace, remaps and parameters (as YAML scalars).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RosArgs {
    pub node_name: Option<String>,
    pub namespace: Option<String>,
    pub remaps: Vec<(String, String)>,
    pub params: BTreeMap<String, serde_yaml::Value>,
}

/// A bad argument or parameter file.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ArgError(pub String);

impl RosArgs {
    /// Parses `--ros-args -r a:=b -p name:=value --params-file FILE` (arguments before
    /// `--ros-args` are ignored; `--` ends the ROS section). Parameters for `node_name` or `/**`
    /// are taken from files; `-p` wins over files.
    pub fn parse(args: &[String], default_node_name: &str) -> Result<Self, ArgError> {
        let mut out = RosArgs::default();
        let mut files = Vec::new();
        let mut cli_params = Vec::new();
        let mut in_ros = false;
        let mut it = args.iter().skip(1);
        while let Some(a) = it.next() {
            match a.as_str() {
                "--ros-args" => in_ros = true,
                "--" => in_ros = false,
                _ if !in_ros => {}
                "-r" | "--remap" => {
                    let v = it.next().ok_or_else(|| ArgError(format!("{a} needs FROM:=TO")))?;
                    let (from, to) = v.split_once(":=").ok_or_else(|| ArgError(format!("remap `{v}` is not FROM:=TO")))?;
                    match from {
                        "__node" | "__name" => out.node_name = Some(to.into()),
                        "__ns" => out.namespace = Some(to.into()),
                        _ => out.remaps.push((from.into(), to.into())),
                    }
                }
                "-p" | "--param" => {
                    let v = it.next().ok_or_else(|| ArgError(format!("{a} needs NAME:=VALUE")))?;
                    let (name, value) =
                        v.split_once(":=").ok_or_else(|| ArgError(format!("parameter `{v}` is not NAME:=VALUE")))?;
                    let value: serde_yaml::Value = serde_yaml::from_str(value)
                        .map_err(|e| ArgError(format!("parameter `{name}`: value `{value}` is not YAML: {e}")))?;
                    cli_params.push((name.to_string(), value));
                }
                "--params-file" => {
                    files.push(it.next().ok_or_else(|| ArgError("--params-file needs a FILE".into()))?.clone())
                }
                "--log-level" | "-e" | "--enclave" => {
                    it.next();
                }
                other => return Err(ArgError(format!("unknown ROS argument `{other}`"))),
            }
        }
        let node = out.node_name.clone().unwrap_or_else(|| default_node_name.to_string());
        for file in files {
            let text = std::fs::read_to_string(&file).map_err(|e| ArgError(format!("--params-file {file}: {e}")))?;
            let doc: serde_yaml::Value =
                serde_yaml::from_str(&text).map_err(|e| ArgError(format!("--params-file {file}: {e}")))?;
            let Some(map) = doc.as_mapping() else { continue };
            for (key, section) in map {
                let key = key.as_str().unwrap_or_default();
                let matches = key == "/**" || key == node || key.trim_start_matches('/').ends_with(&node);
                let Some(params) = section.get("ros__parameters").and_then(|p| p.as_mapping()) else { continue };
                if matches {
                    flatten("", params, &mut out.params);
                }
            }
        }
        for (name, value) in cli_params {
            out.params.insert(name, value);
        }
        Ok(out)
    }

    /// Applies the remaps to a relative topic name.
    pub fn resolve(&self, topic: &str) -> String {
        self.remaps.iter().find(|(from, _)| from == topic).map(|(_, to)| to.clone()).unwrap_or_else(|| topic.to_string())
    }

    /// Takes a parameter as `T` (YAML-typed), `Ok(None)` when absent; the error names it.
    pub fn take<T: serde::de::DeserializeOwned>(&mut self, name: &str) -> Result<Option<T>, ArgError> {
        match self.params.remove(name) {
            None => Ok(None),
            Some(v) => serde_yaml::from_value(v.clone())
                .map(Some)
                .map_err(|e| ArgError(format!("parameter `{name}`: {} is not valid: {e}", serde_yaml::to_string(&v).unwrap_or_default().trim()))),
        }
    }

    /// Parameters given but never taken (a typo must not pass silently).
    pub fn leftover(&self) -> Vec<String> {
        self.params.keys().cloned().collect()
    }
}

fn flatten(prefix: &str, map: &serde_yaml::Mapping, out: &mut BTreeMap<String, serde_yaml::Value>) {
    for (k, v) in map {
        let name = format!("{prefix}{}", k.as_str().unwrap_or_default());
        match v.as_mapping() {
            Some(inner) => flatten(&format!("{name}."), inner, out),
            None => {
                out.insert(name, v.clone());
            }
        }
    }
}

/// Logs to stderr as `[LEVEL] [node]: message`; level from `RUST_LOG` (error..trace, default info).
pub fn init_logging(node_name: &str) {
    struct Stderr {
        node: String,
        level: log::LevelFilter,
    }
    impl log::Log for Stderr {
        fn enabled(&self, m: &log::Metadata) -> bool {
            // The DDS stack warns about routine events (fragmentation, missing ROS_DISTRO): only
            // its errors are shown unless RUST_LOG asks for debug.
            let dds = m.target().starts_with("rustdds") || m.target().starts_with("ros2_client");
            m.level() <= self.level && (!dds || m.level() <= log::Level::Error || self.level >= log::LevelFilter::Debug)
        }
        fn log(&self, r: &log::Record) {
            if self.enabled(r.metadata()) {
                eprintln!("[{}] [{}]: {}", r.level(), self.node, r.args());
            }
        }
        fn flush(&self) {}
    }
    let level = std::env::var("RUST_LOG").ok().and_then(|v| v.parse().ok()).unwrap_or(log::LevelFilter::Info);
    if log::set_boxed_logger(Box::new(Stderr { node: node_name.into(), level })).is_ok() {
        log::set_max_level(level);
    }
}

/// Receive buffer size that raw 640×480 images need (DESIGN.md: below this most are lost).
pub const MIN_RMEM_MAX_BYTES: u64 = 4 * 1024 * 1024;

/// Warns when `net.core.rmem_max` is below [`MIN_RMEM_MAX_BYTES`], with the line that fixes it.
pub fn check_receive_buffer() {
    match std::fs::read_to_string("/proc/sys/net/core/rmem_max").ok().and_then(|s| s.trim().parse::<u64>().ok()) {
        Some(v) if v < MIN_RMEM_MAX_BYTES => log::warn!(
            "net.core.rmem_max is {v} bytes: raw images will mostly be lost; fix with `sudo sysctl -w net.core.rmem_max={MIN_RMEM_MAX_BYTES}`"
        ),
        Some(_) => {}
        None => log::warn!("cannot read net.core.rmem_max; raw images need at least {MIN_RMEM_MAX_BYTES} bytes"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(v: &[&str]) -> Vec<String> {
        std::iter::once("prog").chain(v.iter().copied()).map(String::from).collect()
    }

    #[test]
    fn ros_args_forms() {
        let mut a = RosArgs::parse(
            &args(&["--ros-args", "-r", "__node:=pt", "-r", "__ns:=/robot", "-r", "a/b:=c", "-p", "history_length:=12", "-p", "lk.fb_threshold_px:=0.5"]),
            "point_tracker",
        )
        .unwrap();
        assert_eq!(a.node_name.as_deref(), Some("pt"));
        assert_eq!(a.namespace.as_deref(), Some("/robot"));
        assert_eq!(a.resolve("a/b"), "c");
        assert_eq!(a.take::<usize>("history_length").unwrap(), Some(12));
        assert_eq!(a.take::<f64>("lk.fb_threshold_px").unwrap(), Some(0.5));
        assert!(a.leftover().is_empty());
        let mut bad = RosArgs::parse(&args(&["--ros-args", "-p", "history_length:=many"]), "n").unwrap();
        let e = bad.take::<usize>("history_length").unwrap_err().to_string();
        assert!(e.contains("history_length"), "{e}");
    }
}
