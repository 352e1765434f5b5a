//! `headctl interface list|show|proto`, like `ros2 interface`.

use anyhow::{anyhow, Result};
use clap::Subcommand;

use crate::types;

#[derive(Debug, Subcommand)]
pub enum InterfaceCommand {
    /// Every interface type, grouped as `ros2 interface list` groups them.
    List,
    /// The definition of a type (`pkg/msg/Name`, `pkg/Name`, a service `pkg/srv/Name` or action `pkg/action/Name`).
    Show { type_name: String },
    /// A default value of a message type as YAML, a template for `topic pub`.
    Proto { type_name: String },
}

/// Separator rosbag2 puts between a definition and each nested type.
const NESTED_SEPARATOR: &str =
    "================================================================================\n";

const SERVICE_PARTS: [&str; 2] = ["_Request", "_Response"];
const ACTION_PARTS: [&str; 3] = ["_Goal", "_Result", "_Feedback"];

pub fn run(cmd: InterfaceCommand) -> Result<i32> {
    match cmd {
        InterfaceCommand::List => print!("{}", list()),
        InterfaceCommand::Show { type_name } => print!("{}", show(&type_name)?),
        InterfaceCommand::Proto { type_name } => {
            print!("{}", types::lookup(&type_name)?.default_yaml())
        }
    }
    Ok(0)
}

/// `pkg/kind/Name` → (kind, name without the `_Request`-like suffix of services and actions).
fn interface_of(type_name: &str) -> (&str, String) {
    let kind = type_name.split('/').nth(1).unwrap_or("msg");
    let parts: &[&str] = match kind {
        "srv" => &SERVICE_PARTS,
        "action" => &ACTION_PARTS,
        _ => &[],
    };
    let base = parts
        .iter()
        .find_map(|p| type_name.strip_suffix(p))
        .unwrap_or(type_name);
    (kind, base.to_string())
}

pub fn list() -> String {
    let mut out = String::new();
    for (kind, title) in [
        ("msg", "Messages"),
        ("srv", "Services"),
        ("action", "Actions"),
    ] {
        let mut names: Vec<String> = msgs::ALL_TYPE_NAMES
            .iter()
            .map(|n| interface_of(n))
            .filter(|(k, _)| *k == kind)
            .map(|(_, n)| n)
            .collect();
        names.sort();
        names.dedup();
        if names.is_empty() {
            continue;
        }
        out.push_str(title);
        out.push_str(":\n");
        for n in names {
            out.push_str("    ");
            out.push_str(&n);
            out.push('\n');
        }
    }
    out
}

pub fn show(type_name: &str) -> Result<String> {
    if let Ok(ty) = types::lookup(type_name) {
        return Ok(ty.definition().to_string());
    }
    // A service or action: its parts' own definitions joined by `---`, as in the .srv/.action file.
    let spelled = type_name.trim().trim_end_matches('/');
    for (kind, parts) in [("srv", &SERVICE_PARTS[..]), ("action", &ACTION_PARTS[..])] {
        let full = match spelled.split('/').collect::<Vec<_>>().as_slice() {
            [pkg, k, name] if *k == kind => format!("{pkg}/{kind}/{name}"),
            [pkg, name] => format!("{pkg}/{kind}/{name}"),
            _ => continue,
        };
        let defs: Option<Vec<&str>> = parts
            .iter()
            .map(|p| {
                types::lookup(&format!("{full}{p}"))
                    .ok()
                    .map(|t| own_part(t.definition()))
            })
            .collect();
        if let Some(defs) = defs {
            return Ok(defs.join("---\n"));
        }
    }
    Err(anyhow!(
        "unknown interface '{type_name}' (see `headctl interface list`)"
    ))
}

fn own_part(definition: &str) -> &str {
    definition
        .split(NESTED_SEPARATOR)
        .next()
        .unwrap_or(definition)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn list_groups_services_and_actions() {
        let l = list();
        assert!(l.starts_with("Messages:\n"));
        assert!(l.contains("\n    head_msgs/msg/HandEyeTargets\n"));
        assert!(l.contains("Services:\n"));
        assert!(l.contains("\n    std_srvs/srv/Trigger\n"));
        assert!(!l.contains("Trigger_Request"));
        assert!(l.contains("Actions:\n    head_msgs/action/Deliver\n"));
    }

    #[test]
    fn show_prints_definitions() {
        assert!(show("geometry_msgs/Pose")
            .unwrap()
            .contains("Point position"));
        let srv = show("std_srvs/srv/SetBool").unwrap();
        assert_eq!(srv.matches("---\n").count(), 1, "{srv}");
        assert!(srv.contains("bool data"));
        let action = show("head_msgs/action/Deliver").unwrap();
        assert_eq!(action.matches("---\n").count(), 2, "{action}");
        assert!(show("nope/msg/X").is_err());
    }
}
