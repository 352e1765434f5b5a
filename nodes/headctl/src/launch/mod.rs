//! `headctl launch FILE [name:=value ...]`: ROS 2 YAML launch files (see `file` for the subset).

pub mod file;
mod guardian;
mod procfs;
mod supervisor;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Result};
use clap::Args;

/// ros2 launch's default `sigterm_timeout`.
const DEFAULT_SHUTDOWN_GRACE_S: f64 = 5.0;

#[derive(Debug, Args)]
pub struct LaunchArgs {
    /// The launch file (YAML).
    pub file: PathBuf,
    /// Launch arguments as `name:=value`.
    pub args: Vec<String>,
    /// The grace period, seconds: between SIGINT/SIGTERM to a node's process group and SIGKILL to what
    /// is left of it (on shutdown; after the node's own process exited; after the launcher died).
    #[arg(long, default_value_t = DEFAULT_SHUTDOWN_GRACE_S)]
    pub shutdown_grace_s: f64,
    /// Print the resolved arguments and each node's command line, start nothing.
    #[arg(long)]
    pub print: bool,
    /// Directory for the log files of `output: log|both` nodes (default: $ROS_LOG_DIR, else
    /// $ROS_HOME/log, else ~/.ros/log, plus `headctl-launch-<time>-<pid>`).
    #[arg(long)]
    pub log_dir: Option<PathBuf>,
}

pub fn parse_cli_args(args: &[String]) -> Result<BTreeMap<String, String>> {
    let mut out = BTreeMap::new();
    for a in args {
        match a.split_once(":=") {
            Some((name, value)) if !name.is_empty() => {
                out.insert(name.to_string(), value.to_string());
            }
            _ => bail!("launch argument '{a}' is not of the form name:=value"),
        }
    }
    Ok(out)
}

fn default_log_dir() -> PathBuf {
    let base = std::env::var_os("ROS_LOG_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("ROS_HOME").map(|h| PathBuf::from(h).join("log")))
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".ros").join("log")))
        .unwrap_or_else(std::env::temp_dir);
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    base.join(format!("headctl-launch-{secs}-{}", std::process::id()))
}

pub fn run(a: LaunchArgs) -> Result<i32> {
    if !(a.shutdown_grace_s.is_finite() && a.shutdown_grace_s >= 0.0) {
        bail!(
            "--shutdown-grace-s must be a number of seconds >= 0, got {}",
            a.shutdown_grace_s
        );
    }
    let cli_args = parse_cli_args(&a.args)?;
    let desc = file::load(&a.file, &cli_args)?;
    for name in &desc.undeclared_cli_args {
        eprintln!(
            "[WARNING] [launch]: argument '{name}' is not declared in {}",
            a.file.display()
        );
    }
    if a.print {
        for (k, v) in &desc.args {
            println!("arg {k} = {v}");
        }
        for n in &desc.nodes {
            let program = supervisor::find_executable(&n.exec)
                .map(|p| p.display().to_string())
                .unwrap_or_else(|e| format!("<{e}>"));
            let args: Vec<String> = n
                .command_args()
                .iter()
                .map(|s| supervisor::shell_word(s))
                .collect();
            println!("node {program} {}", args.join(" "));
        }
        return Ok(0);
    }
    let options = supervisor::Options {
        shutdown_grace: Duration::from_secs_f64(a.shutdown_grace_s),
        log_dir: a.log_dir.unwrap_or_else(default_log_dir),
    };
    supervisor::run(desc.nodes, options)
}
