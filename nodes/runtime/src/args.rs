//! Command-line ROS 2 arguments (`--ros-args ... [--]`), parsed like rcl does.
//!
//! Supported inside `--ros-args`: `-r/--remap [node:]from:=to` (including `__node:=`,
//! `__name:=`, `__ns:=`), `-p/--param [node:]name:=value` (value typed as YAML),
//! `--params-file FILE`, `--log-level [logger:=]LEVEL`, `-e/--enclave NAME` (accepted and
//! ignored: there is no DDS security here), `--enable-/--disable-rosout-logs`,
//! `--enable-/--disable-stdout-logs`, `--enable-/--disable-external-lib-logs` and
//! `--log-file-name` (accepted; there are no log files). Everything outside `--ros-args`
//! sections is handed back to the node.

use std::path::PathBuf;

use ros2_client::ParameterValue;
use thiserror::Error;

use crate::{names, params::yaml_to_parameter_value};

/// The argument list is not a valid set of ROS 2 arguments.
#[derive(Debug, Error, PartialEq)]
pub enum ArgsError {
    #[error("ROS argument '{flag}' needs a value")]
    MissingValue { flag: String },
    #[error("unknown ROS argument '{0}' (see `--ros-args` in the README)")]
    Unknown(String),
    #[error("remap rule '{0}' is not of the form [node:]from:=to")]
    BadRemap(String),
    #[error("parameter rule '{0}' is not of the form [node:]name:=value")]
    BadParam(String),
    #[error("parameter rule '{rule}': {reason}")]
    BadParamValue { rule: String, reason: String },
    #[error("log level '{0}' is not one of debug, info, warn, error, fatal")]
    BadLogLevel(String),
    #[error(transparent)]
    Name(#[from] names::NameError),
}

/// One `-r` rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemapRule {
    /// `node:` prefix: the rule only applies to the node of that name.
    pub node: Option<String>,
    pub from: String,
    pub to: String,
}

/// One `-p` rule.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamOverride {
    /// `node:` prefix: the rule only applies to the node of that name.
    pub node: Option<String>,
    pub name: String,
    pub value: ParameterValue,
}

/// Everything that came in `--ros-args` sections.
#[derive(Debug, Clone, PartialEq)]
pub struct RosArgs {
    pub remaps: Vec<RemapRule>,
    pub param_overrides: Vec<ParamOverride>,
    pub params_files: Vec<PathBuf>,
    /// `--log-level LEVEL`: the level of every logger.
    pub log_level: Option<log::LevelFilter>,
    /// `--log-level name:=LEVEL`: a level for one logger (a node name).
    pub logger_levels: Vec<(String, log::LevelFilter)>,
    pub enclave: Option<String>,
    pub rosout_logs: bool,
    pub stdout_logs: bool,
}

impl Default for RosArgs {
    fn default() -> Self {
        Self {
            remaps: Vec::new(),
            param_overrides: Vec::new(),
            params_files: Vec::new(),
            log_level: None,
            logger_levels: Vec::new(),
            enclave: None,
            rosout_logs: true,
            stdout_logs: true,
        }
    }
}

/// The parsed command line: ROS arguments and the rest (for the node itself).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ParsedArgs {
    pub ros: RosArgs,
    /// Arguments outside `--ros-args` sections, in order (program name not included).
    pub app_args: Vec<String>,
}

/// Parse a level name as rcl spells them (case-insensitive; `fatal` maps to `error`).
pub fn parse_log_level(s: &str) -> Result<log::LevelFilter, ArgsError> {
    match s.to_ascii_lowercase().as_str() {
        "debug" => Ok(log::LevelFilter::Debug),
        "info" => Ok(log::LevelFilter::Info),
        "warn" | "warning" => Ok(log::LevelFilter::Warn),
        "error" | "fatal" => Ok(log::LevelFilter::Error),
        "unset" => Ok(log::LevelFilter::Info),
        _ => Err(ArgsError::BadLogLevel(s.to_owned())),
    }
}

/// Split `[node:]lhs:=rhs`. `None` when there is no `:=`.
fn split_rule(rule: &str) -> Option<(Option<&str>, &str, &str)> {
    let (lhs, rhs) = rule.split_once(":=")?;
    match lhs.split_once(':') {
        Some((node, name)) => Some((Some(node), name, rhs)),
        None => Some((None, lhs, rhs)),
    }
}

fn parse_remap(rule: &str) -> Result<RemapRule, ArgsError> {
    let (node, from, to) = split_rule(rule).ok_or_else(|| ArgsError::BadRemap(rule.into()))?;
    if from.is_empty() || to.is_empty() || node.is_some_and(str::is_empty) {
        return Err(ArgsError::BadRemap(rule.into()));
    }
    if let Some(node) = node {
        names::validate_node_name(node)?;
    }
    match from {
        "__node" | "__name" => names::validate_node_name(to)?,
        "__ns" => {
            names::normalize_namespace(to)?;
        }
        _ => {}
    }
    Ok(RemapRule {
        node: node.map(str::to_owned),
        from: if from == "__name" { "__node" } else { from }.to_owned(),
        to: to.to_owned(),
    })
}

fn parse_param(rule: &str) -> Result<ParamOverride, ArgsError> {
    let (node, name, value) = split_rule(rule).ok_or_else(|| ArgsError::BadParam(rule.into()))?;
    if name.is_empty() || node.is_some_and(str::is_empty) {
        return Err(ArgsError::BadParam(rule.into()));
    }
    let yaml: serde_yaml::Value =
        serde_yaml::from_str(value).map_err(|e| ArgsError::BadParamValue {
            rule: rule.into(),
            reason: e.to_string(),
        })?;
    let value = yaml_to_parameter_value(&yaml).map_err(|reason| ArgsError::BadParamValue {
        rule: rule.into(),
        reason,
    })?;
    Ok(ParamOverride {
        node: node.map(str::to_owned),
        name: name.to_owned(),
        value,
    })
}

/// Parse an argument list (without the program name).
pub fn parse<I, S>(args: I) -> Result<ParsedArgs, ArgsError>
where
    I: IntoIterator<Item = S>,
    S: Into<String>,
{
    let mut parsed = ParsedArgs::default();
    let mut iter = args.into_iter().map(Into::into);
    let mut in_ros_args = false;
    while let Some(arg) = iter.next() {
        if arg == "--ros-args" {
            in_ros_args = true;
            continue;
        }
        if !in_ros_args {
            parsed.app_args.push(arg);
            continue;
        }
        let mut value_of = |flag: &str| {
            iter.next().ok_or_else(|| ArgsError::MissingValue {
                flag: flag.to_owned(),
            })
        };
        let ros = &mut parsed.ros;
        match arg.as_str() {
            "--" => in_ros_args = false,
            "-r" | "--remap" => ros.remaps.push(parse_remap(&value_of(&arg)?)?),
            "-p" | "--param" => ros.param_overrides.push(parse_param(&value_of(&arg)?)?),
            "--params-file" => ros.params_files.push(PathBuf::from(value_of(&arg)?)),
            "--log-level" => {
                let v = value_of(&arg)?;
                match v.split_once(":=") {
                    Some((logger, level)) => {
                        ros.logger_levels
                            .push((logger.to_owned(), parse_log_level(level)?));
                    }
                    None => ros.log_level = Some(parse_log_level(&v)?),
                }
            }
            "-e" | "--enclave" => ros.enclave = Some(value_of(&arg)?),
            "--log-file-name" => {
                value_of(&arg)?;
            }
            "--enable-rosout-logs" => ros.rosout_logs = true,
            "--disable-rosout-logs" => ros.rosout_logs = false,
            "--enable-stdout-logs" => ros.stdout_logs = true,
            "--disable-stdout-logs" => ros.stdout_logs = false,
            "--enable-external-lib-logs" | "--disable-external-lib-logs" => {}
            other => return Err(ArgsError::Unknown(other.to_owned())),
        }
    }
    Ok(parsed)
}

/// The node's final name and namespace after `__node` / `__ns` rules.
/// The last matching rule wins, and a node-targeted rule (`camera:__node:=cam2`) applies only
/// to the node that the code named `camera`.
pub fn resolve_node_identity(
    rules: &[RemapRule],
    code_name: &str,
    code_namespace: &str,
) -> Result<(String, String), ArgsError> {
    let applies = |r: &&RemapRule| r.node.as_deref().is_none_or(|n| n == code_name);
    let name = rules
        .iter()
        .filter(applies)
        .rfind(|r| r.from == "__node")
        .map_or(code_name, |r| r.to.as_str())
        .to_owned();
    names::validate_node_name(&name)?;
    let namespace = rules
        .iter()
        .filter(applies)
        .rfind(|r| r.from == "__ns")
        .map_or(code_namespace, |r| r.to.as_str());
    Ok((name, names::normalize_namespace(namespace)?))
}

/// Resolve a topic or service name used by a node: expand it, then apply the first matching
/// remap rule (rules' `from` and `to` are expanded the same way, as rcl does).
/// `node_names` are the names a node-targeted rule may use (the code's and the final name).
pub fn resolve_topic_name(
    rules: &[RemapRule],
    name: &str,
    node_name: &str,
    namespace: &str,
    node_names: &[&str],
) -> Result<String, names::NameError> {
    let expanded = names::expand(name, node_name, namespace)?;
    for rule in rules {
        if rule.from.starts_with("__") {
            continue;
        }
        if let Some(target) = &rule.node {
            if !node_names.contains(&target.as_str()) {
                continue;
            }
        }
        // A rule whose `from` cannot be expanded can never match; skip it like rcl does.
        let Ok(from) = names::expand(&rule.from, node_name, namespace) else {
            continue;
        };
        if from == expanded {
            return names::expand(&rule.to, node_name, namespace);
        }
    }
    Ok(expanded)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(args: &[&str]) -> ParsedArgs {
        parse(args.iter().copied()).unwrap()
    }

    #[test]
    fn non_ros_args_are_passed_back_in_order() {
        let a = p(&[
            "--verbose",
            "--ros-args",
            "-r",
            "a:=b",
            "--",
            "file.txt",
            "--ros-args",
            "-p",
            "x:=1",
        ]);
        assert_eq!(a.app_args, ["--verbose", "file.txt"]);
        assert_eq!(a.ros.remaps.len(), 1);
        assert_eq!(a.ros.param_overrides.len(), 1);
    }

    #[test]
    fn all_remap_forms() {
        let a = p(&[
            "--ros-args",
            "-r",
            "chatter:=/talk",
            "--remap",
            "talker:chatter:=other",
            "-r",
            "__node:=speaker",
            "-r",
            "__ns:=/robot",
            "-r",
            "talker:__ns:=/only_talker",
            "-r",
            "__name:=legacy",
        ]);
        let r = &a.ros.remaps;
        assert_eq!(
            r[0],
            RemapRule {
                node: None,
                from: "chatter".into(),
                to: "/talk".into()
            }
        );
        assert_eq!(r[1].node.as_deref(), Some("talker"));
        assert_eq!(r[2].from, "__node");
        assert_eq!(r[3].from, "__ns");
        assert_eq!(r[4].node.as_deref(), Some("talker"));
        assert_eq!(
            r[5].from, "__node",
            "__name is the older spelling of __node"
        );
    }

    #[test]
    fn bad_rules_are_errors() {
        assert!(matches!(
            parse(["--ros-args", "-r", "nothing"]),
            Err(ArgsError::BadRemap(_))
        ));
        assert!(matches!(
            parse(["--ros-args", "-r"]),
            Err(ArgsError::MissingValue { .. })
        ));
        assert!(matches!(
            parse(["--ros-args", "-r", "__node:=bad name"]),
            Err(ArgsError::Name(_))
        ));
        assert!(matches!(
            parse(["--ros-args", "--frobnicate"]),
            Err(ArgsError::Unknown(_))
        ));
        assert!(matches!(
            parse(["--ros-args", "-p", "x"]),
            Err(ArgsError::BadParam(_))
        ));
        assert!(matches!(
            parse(["--ros-args", "--log-level", "loud"]),
            Err(ArgsError::BadLogLevel(_))
        ));
    }

    #[test]
    fn param_values_are_typed_like_yaml() {
        let a = p(&[
            "--ros-args",
            "-p",
            "i:=1",
            "-p",
            "d:=1.0",
            "-p",
            "b:=true",
            "-p",
            "ints:=[1, 2]",
            "-p",
            "s:=hello world",
            "-p",
            "quoted:='42'",
            "-p",
            "talker:rate_hz:=5.5",
            "-p",
            "url:=http://x:80",
        ]);
        let v: Vec<_> = a.ros.param_overrides.iter().map(|o| &o.value).collect();
        assert_eq!(v[0], &ParameterValue::Integer(1));
        assert_eq!(v[1], &ParameterValue::Double(1.0));
        assert_eq!(v[2], &ParameterValue::Boolean(true));
        assert_eq!(v[3], &ParameterValue::IntegerArray(vec![1, 2]));
        assert_eq!(v[4], &ParameterValue::String("hello world".into()));
        assert_eq!(v[5], &ParameterValue::String("42".into()));
        assert_eq!(a.ros.param_overrides[6].node.as_deref(), Some("talker"));
        assert_eq!(a.ros.param_overrides[6].name, "rate_hz");
        assert_eq!(v[7], &ParameterValue::String("http://x:80".into()));
    }

    #[test]
    fn log_level_and_ignored_flags() {
        let a = p(&[
            "--ros-args",
            "--log-level",
            "DEBUG",
            "--log-level",
            "talker:=warn",
            "-e",
            "/enclave",
            "--disable-rosout-logs",
            "--params-file",
            "/tmp/p.yaml",
        ]);
        assert_eq!(a.ros.log_level, Some(log::LevelFilter::Debug));
        assert_eq!(
            a.ros.logger_levels,
            vec![("talker".to_owned(), log::LevelFilter::Warn)]
        );
        assert_eq!(a.ros.enclave.as_deref(), Some("/enclave"));
        assert!(!a.ros.rosout_logs);
        assert_eq!(a.ros.params_files, vec![PathBuf::from("/tmp/p.yaml")]);
    }

    #[test]
    fn node_identity_from_node_and_ns_rules() {
        let a = p(&[
            "--ros-args",
            "-r",
            "__ns:=/robot",
            "-r",
            "other:__node:=not_me",
            "-r",
            "talker:__node:=speaker",
        ]);
        assert_eq!(
            resolve_node_identity(&a.ros.remaps, "talker", "/").unwrap(),
            ("speaker".to_owned(), "/robot".to_owned())
        );
        assert_eq!(
            resolve_node_identity(&a.ros.remaps, "listener", "/").unwrap(),
            ("listener".to_owned(), "/robot".to_owned())
        );
        let b = p(&["--ros-args", "-r", "__ns:=robot/"]);
        assert_eq!(
            resolve_node_identity(&b.ros.remaps, "n", "/").unwrap().1,
            "/robot"
        );
    }

    #[test]
    fn topic_remaps_apply_to_the_fully_qualified_name() {
        let a = p(&[
            "--ros-args",
            "-r",
            "/robot/chatter:=/remapped",
            "-r",
            "other_node:image:=/never",
            "-r",
            "talker:image:=cam/image",
            "-r",
            "~/diag:=/diagnostics",
        ]);
        let r = |n: &str| {
            resolve_topic_name(&a.ros.remaps, n, "talker", "/robot", &["talker"]).unwrap()
        };
        assert_eq!(
            r("chatter"),
            "/remapped",
            "relative name matched its expansion"
        );
        assert_eq!(r("/robot/chatter"), "/remapped");
        assert_eq!(
            r("image"),
            "/robot/cam/image",
            "node-targeted rule; `to` is expanded"
        );
        assert_eq!(r("~/diag"), "/diagnostics");
        assert_eq!(r("unrelated"), "/robot/unrelated");
        let first_wins = p(&["--ros-args", "-r", "a:=b", "-r", "a:=c"]);
        assert_eq!(
            resolve_topic_name(&first_wins.ros.remaps, "a", "n", "/", &["n"]).unwrap(),
            "/b"
        );
    }
}
