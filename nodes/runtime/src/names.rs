//! ROS 2 name resolution as rcl does it: relative names get the node's namespace, `~` the
//! node's private namespace, `{node}` / `{ns}` substitutions, then remap rules on the fully
//! qualified result.

use thiserror::Error;

/// A name that ROS 2 would reject.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("invalid ROS name '{name}': {reason}")]
pub struct NameError {
    pub name: String,
    pub reason: String,
}

fn name_error(name: &str, reason: impl Into<String>) -> NameError {
    NameError {
        name: name.to_owned(),
        reason: reason.into(),
    }
}

/// Check one token (the part between slashes) against the ROS 2 rules.
fn check_token(full: &str, token: &str) -> Result<(), NameError> {
    if token.is_empty() {
        return Err(name_error(full, "empty token (repeated or trailing '/')"));
    }
    if let Some(bad) = token
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
    {
        return Err(name_error(
            full,
            format!("character '{bad}' is not allowed (letters, digits, '_' and '/')"),
        ));
    }
    if token.starts_with(|c: char| c.is_ascii_digit()) {
        return Err(name_error(
            full,
            format!("token '{token}' starts with a digit"),
        ));
    }
    if token.contains("__") {
        return Err(name_error(full, "repeated '_' is reserved"));
    }
    Ok(())
}

/// Validate an absolute name such as `/a/b` (also used for namespaces; `/` alone is valid).
pub fn validate_absolute(name: &str) -> Result<(), NameError> {
    let Some(rest) = name.strip_prefix('/') else {
        return Err(name_error(name, "must start with '/'"));
    };
    if rest.is_empty() {
        return Ok(());
    }
    rest.split('/').try_for_each(|tok| check_token(name, tok))
}

/// Validate a node base name (one token).
pub fn validate_node_name(name: &str) -> Result<(), NameError> {
    if name.contains('/') {
        return Err(name_error(name, "a node name has no '/'"));
    }
    check_token(name, name)
}

/// Normalize a namespace: leading `/` added, trailing `/` removed (except for the root).
pub fn normalize_namespace(ns: &str) -> Result<String, NameError> {
    let trimmed = ns.trim_end_matches('/');
    let absolute = if trimmed.starts_with('/') {
        trimmed.to_owned()
    } else {
        format!("/{trimmed}")
    };
    validate_absolute(&absolute)?;
    Ok(absolute)
}

/// `namespace` + `/` + `base`, without a double slash at the root.
pub fn join(namespace: &str, base: &str) -> String {
    if namespace == "/" {
        format!("/{base}")
    } else {
        format!("{namespace}/{base}")
    }
}

/// Expand `name` to its fully qualified form for a node `node_name` in `namespace`
/// (both already valid), as rcl_expand_topic_name does.
pub fn expand(name: &str, node_name: &str, namespace: &str) -> Result<String, NameError> {
    if name.is_empty() {
        return Err(name_error(name, "empty name"));
    }
    let substituted = name
        .replace("{node}", node_name)
        .replace("{namespace}", namespace.trim_start_matches('/'))
        .replace("{ns}", namespace.trim_start_matches('/'));
    if substituted.contains(['{', '}']) {
        return Err(name_error(
            name,
            "unknown substitution (only {node}, {ns}, {namespace})",
        ));
    }
    let private_ns = join(namespace, node_name);
    let expanded = if substituted == "~" {
        private_ns
    } else if let Some(rest) = substituted.strip_prefix("~/") {
        join(&private_ns, rest)
    } else if substituted.starts_with('~') {
        return Err(name_error(name, "'~' must be followed by '/'"));
    } else if substituted.starts_with('/') {
        substituted
    } else {
        join(namespace, &substituted)
    };
    validate_absolute(&expanded)?;
    if expanded == "/" {
        return Err(name_error(name, "a topic or service name cannot be '/'"));
    }
    Ok(expanded)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_private_and_absolute_names() {
        assert_eq!(expand("chatter", "talker", "/").unwrap(), "/chatter");
        assert_eq!(
            expand("chatter", "talker", "/robot").unwrap(),
            "/robot/chatter"
        );
        assert_eq!(
            expand("~/diagnostics", "talker", "/robot").unwrap(),
            "/robot/talker/diagnostics"
        );
        assert_eq!(expand("~", "talker", "/").unwrap(), "/talker");
        assert_eq!(expand("/abs/x", "talker", "/robot").unwrap(), "/abs/x");
        assert_eq!(
            expand("{node}/state", "bridge", "/g1").unwrap(),
            "/g1/bridge/state"
        );
    }

    #[test]
    fn invalid_names_are_rejected_with_a_reason() {
        for bad in ["", "a//b", "a/", "1abc", "a-b", "~x", "a__b", "{oops}/x"] {
            assert!(expand(bad, "n", "/").is_err(), "{bad} should be rejected");
        }
        assert!(normalize_namespace("robot/").unwrap() == "/robot");
        assert!(normalize_namespace("/").unwrap() == "/");
        assert!(normalize_namespace("/a b").is_err());
        assert!(validate_node_name("cam era").is_err());
        assert!(validate_node_name("camera_1").is_ok());
    }
}
