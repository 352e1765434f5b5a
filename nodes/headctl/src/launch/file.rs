//! ROS 2 YAML launch files, the subset HEAD uses: a top-level `launch:` list of `arg` and `node` actions.
//!
//! Substitutions (`$(var name)`, `$(env NAME [default])`, `$(optenv NAME [default])`, `$(dirname)`,
//! `$(filename)`) are resolved while the file is deserialized, in file order, exactly as ros2 launch
//! executes actions in order: an `arg` is visible to everything after it. Doing it inside
//! deserialization is what lets every error carry serde_yaml's path and line (`launch[2].node.name ...
//! at line 9 column 11`). The substitution scope travels in a thread-local because serde's derive has no
//! way to hand state to nested `Deserialize` impls; [`parse`] sets it and clears it.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserializer, Visitor};
use serde::Deserialize;

/// What a parsed launch file asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchDescription {
    /// Every declared argument with its final value (command line, else default).
    pub args: BTreeMap<String, String>,
    /// Nodes in file order, conditions (`if`/`unless`) already applied.
    pub nodes: Vec<NodeSpec>,
    /// `name:=value` pairs given on the command line that no `arg` declares (ros2 launch accepts them too).
    pub undeclared_cli_args: Vec<String>,
}

/// One `node` action after substitution.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeSpec {
    /// Informative only: headctl has no ament index (see README, "How `pkg` and `exec` map").
    pub pkg: Option<String>,
    /// Executable name (looked up next to headctl, then on PATH) or a path.
    pub exec: String,
    pub name: Option<String>,
    /// Absolute (`/demo`), or `None` for the root namespace.
    pub namespace: Option<String>,
    pub params: Vec<ParamSource>,
    pub remaps: Vec<(String, String)>,
    pub respawn: bool,
    pub respawn_delay_s: f64,
    pub output: Output,
    /// Extra arguments before `--ros-args`.
    pub args: Vec<String>,
    /// Extra ROS arguments after the generated ones.
    pub ros_args: Vec<String>,
    /// Extra environment variables.
    pub env: Vec<(String, String)>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum ParamSource {
    /// `-p name:=value`, the value in YAML flow syntax.
    Value { name: String, value: String },
    /// `--params-file PATH`.
    File(PathBuf),
}

/// Where a node's stdout and stderr go (`output:` as in ros2 launch).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Output {
    /// Prefixed lines on the launcher's stdout/stderr.
    #[default]
    Screen,
    /// Only to a log file per process.
    Log,
    /// Both.
    Both,
}

impl NodeSpec {
    /// Arguments after the executable: `args`, then the ROS arguments that carry name, namespace,
    /// remaps and parameters, in the order launch_ros writes them.
    pub fn command_args(&self) -> Vec<String> {
        let mut out = self.args.clone();
        let mut ros = Vec::new();
        if let Some(name) = &self.name {
            ros.extend(["-r".to_string(), format!("__node:={name}")]);
        }
        if let Some(ns) = &self.namespace {
            ros.extend(["-r".to_string(), format!("__ns:={ns}")]);
        }
        for p in &self.params {
            match p {
                ParamSource::Value { name, value } => {
                    ros.extend(["-p".to_string(), format!("{name}:={value}")])
                }
                ParamSource::File(path) => {
                    ros.extend(["--params-file".to_string(), path.display().to_string()])
                }
            }
        }
        for (from, to) in &self.remaps {
            ros.extend(["-r".to_string(), format!("{from}:={to}")]);
        }
        ros.extend(self.ros_args.iter().cloned());
        if !ros.is_empty() {
            out.push("--ros-args".to_string());
            out.extend(ros);
        }
        out
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LaunchFileError {
    #[error("{file}: cannot read: {source}")]
    Read {
        file: String,
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Invalid { file: String, message: String },
}

/// Reads and resolves `path` with the command-line arguments `cli_args` (`name` → `value`).
pub fn load(
    path: &Path,
    cli_args: &BTreeMap<String, String>,
) -> Result<LaunchDescription, LaunchFileError> {
    let text = std::fs::read_to_string(path).map_err(|source| LaunchFileError::Read {
        file: path.display().to_string(),
        source,
    })?;
    parse(&text, path, cli_args)
}

/// Resolves launch file `text` as if read from `path` (used for `$(dirname)` and messages).
pub fn parse(
    text: &str,
    path: &Path,
    cli_args: &BTreeMap<String, String>,
) -> Result<LaunchDescription, LaunchFileError> {
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let dir = if dir.as_os_str().is_empty() {
        PathBuf::from(".")
    } else {
        dir
    };
    let dir = std::fs::canonicalize(&dir).unwrap_or(dir);
    SCOPE.with(|s| {
        *s.borrow_mut() = Some(Scope {
            cli_args: cli_args.clone(),
            vars: BTreeMap::new(),
            dir,
            file_name: path
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
        })
    });
    let parsed = bounded_yaml::from_str::<FileTop>(text);
    let scope = SCOPE
        .with(|s| s.borrow_mut().take())
        .expect("scope set above");
    let file = path.display().to_string();
    let top = parsed.map_err(|e| LaunchFileError::Invalid {
        file: file.clone(),
        message: e.to_string(),
    })?;
    let declared: BTreeSet<&String> = scope.vars.keys().collect();
    let undeclared_cli_args = cli_args
        .keys()
        .filter(|k| !declared.contains(k))
        .cloned()
        .collect();
    let nodes = top
        .launch
        .into_iter()
        .filter_map(|a| match a {
            Action::Node(n) => n.0,
            Action::Arg(_) => None,
        })
        .collect();
    Ok(LaunchDescription {
        args: scope.vars,
        nodes,
        undeclared_cli_args,
    })
}

struct Scope {
    cli_args: BTreeMap<String, String>,
    vars: BTreeMap<String, String>,
    dir: PathBuf,
    file_name: String,
}

thread_local! {
    static SCOPE: RefCell<Option<Scope>> = const { RefCell::new(None) };
}

fn with_scope<R>(f: impl FnOnce(&mut Scope) -> R) -> R {
    SCOPE.with(|s| {
        f(s.borrow_mut()
            .as_mut()
            .expect("launch file substitution outside launch::file::parse"))
    })
}

/// Replaces every `$(...)` in `text`.
pub fn substitute(text: &str) -> Result<String, String> {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find("$(") {
        out.push_str(&rest[..start]);
        let after = &rest[start + 2..];
        let end = after
            .find(')')
            .ok_or_else(|| format!("unterminated substitution '{}'", &rest[start..]))?;
        let inner = &after[..end];
        if inner.contains("$(") {
            return Err(format!(
                "nested substitutions are not supported: '$({inner})'"
            ));
        }
        out.push_str(&resolve_one(inner)?);
        rest = &after[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

fn resolve_one(inner: &str) -> Result<String, String> {
    let words: Vec<&str> = inner.split_whitespace().collect();
    match words.as_slice() {
        ["var", name] => with_scope(|s| s.vars.get(*name).cloned()).ok_or_else(|| {
            format!("$(var {name}): no argument '{name}' declared before this point (add `- arg: {{name: {name}}}` above)")
        }),
        ["env", name] => std::env::var(name).map_err(|_| format!("$(env {name}): environment variable '{name}' is not set")),
        ["env", name, default @ ..] | ["optenv", name, default @ ..] => {
            Ok(std::env::var(name).unwrap_or_else(|_| default.join(" ")))
        }
        ["dirname"] => Ok(with_scope(|s| s.dir.display().to_string())),
        ["filename"] => Ok(with_scope(|s| s.file_name.clone())),
        ["find-pkg-share", ..] | ["find-pkg-prefix", ..] | ["find-exec", ..] => Err(format!(
            "$({inner}) is not available: headctl has no ament index; write the path relative to the launch file with $(dirname)"
        )),
        _ => Err(format!(
            "unsupported substitution '$({inner})' (headctl supports var, env, optenv, dirname, filename)"
        )),
    }
}

// ----- the YAML shapes -------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileTop {
    launch: Vec<Action>,
}

enum Action {
    Arg(Arg),
    // Boxed: a node is large, an arg carries nothing (its value went into the scope).
    Node(Box<ConditionalNode>),
}

/// One list entry: a map with exactly one key naming the action, as in ros2 launch's YAML frontend.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAction {
    arg: Option<Arg>,
    node: Option<ConditionalNode>,
}

impl<'de> Deserialize<'de> for Action {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match RawAction::deserialize(d)? {
            RawAction {
                arg: Some(a),
                node: None,
            } => Ok(Action::Arg(a)),
            RawAction {
                arg: None,
                node: Some(n),
            } => Ok(Action::Node(Box::new(n))),
            _ => Err(de::Error::custom(
                "each entry of `launch` is one action: `- arg: {...}` or `- node: {...}`",
            )),
        }
    }
}

/// Deserializes a scalar (YAML `10`, `true` and `"x"` alike) as text, resolves its substitutions and
/// converts it with `convert`, all inside the visitor: an error raised there gets serde_yaml's path and
/// line of this very key.
fn scalar_with<'de, D: Deserializer<'de>, T>(
    d: D,
    convert: fn(String) -> Result<T, String>,
) -> Result<T, D::Error> {
    struct V<T>(fn(String) -> Result<T, String>);
    impl<T> V<T> {
        fn text<E: de::Error>(self, t: String) -> Result<T, E> {
            (self.0)(t).map_err(E::custom)
        }
    }
    impl<T> Visitor<'_> for V<T> {
        type Value = T;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            f.write_str("a string, number or boolean")
        }
        fn visit_str<E: de::Error>(self, v: &str) -> Result<T, E> {
            let t = substitute(v).map_err(E::custom)?;
            self.text(t)
        }
        fn visit_bool<E: de::Error>(self, v: bool) -> Result<T, E> {
            self.text(v.to_string())
        }
        fn visit_i64<E: de::Error>(self, v: i64) -> Result<T, E> {
            self.text(v.to_string())
        }
        fn visit_u64<E: de::Error>(self, v: u64) -> Result<T, E> {
            self.text(v.to_string())
        }
        fn visit_f64<E: de::Error>(self, v: f64) -> Result<T, E> {
            self.text(v.to_string())
        }
    }
    d.deserialize_any(V(convert))
}

macro_rules! scalar_type {
    ($(#[$doc:meta])* $name:ident($inner:ty), $convert:expr) => {
        $(#[$doc])*
        #[derive(Debug, Clone, PartialEq, Default)]
        struct $name($inner);
        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                scalar_with(d, |t| $convert(t).map($name))
            }
        }
    };
}

scalar_type!(
    /// Any scalar as text, substitutions resolved.
    Text(String),
    Ok::<String, String>
);

scalar_type!(
    /// Text that must not be empty (exec, remap ends).
    Required(String),
    |t: String| {
        let t = t.trim().to_string();
        if t.is_empty() {
            Err("must not be empty".to_string())
        } else {
            Ok(t)
        }
    }
);

scalar_type!(
    /// A boolean, possibly from a substitution (`respawn: $(var respawn)`).
    Flag(bool),
    |t: String| match t.trim().to_ascii_lowercase().as_str() {
        "true" => Ok(true),
        "false" => Ok(false),
        _ => Err(format!("expected true or false, got '{t}'")),
    }
);

scalar_type!(
    /// A non-negative duration in seconds.
    Seconds(f64),
    |t: String| match t.trim().parse::<f64>() {
        Ok(s) if s.is_finite() && s >= 0.0 => Ok(s),
        _ => Err(format!("expected a duration in seconds >= 0, got '{t}'")),
    }
);

scalar_type!(
    /// A ROS node name as `__node:=` takes it.
    NodeName(String),
    |t: String| {
        let n = t.trim().to_string();
        let valid = !n.is_empty()
            && n.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !n.starts_with(|c: char| c.is_ascii_digit());
        if valid {
            Ok(n)
        } else {
            Err(format!("'{n}' is not a valid ROS node name (letters, digits, '_', not starting with a digit)"))
        }
    }
);

scalar_type!(
    /// A parameter file that exists.
    ExistingFile(PathBuf),
    |t: String| {
        let p = PathBuf::from(t.trim());
        if p.is_file() {
            Ok(p)
        } else {
            Err(format!("parameter file '{}' does not exist", p.display()))
        }
    }
);

impl<'de> Deserialize<'de> for Output {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        scalar_with(d, |t| match t.trim() {
            "screen" => Ok(Output::Screen),
            "log" => Ok(Output::Log),
            "both" => Ok(Output::Both),
            other => Err(format!("expected screen, log or both, got '{other}'")),
        })
    }
}

/// A parameter value: any YAML, with substitutions in its strings. A string that came from a
/// substitution is read again as YAML (`$(var rate)` with rate 10 is the integer 10), as launch_ros does.
struct ParamValue(serde_yaml::Value);

impl<'de> Deserialize<'de> for ParamValue {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = serde_yaml::Value::deserialize(d)?;
        substitute_value(v)
            .map(ParamValue)
            .map_err(de::Error::custom)
    }
}

fn substitute_value(v: serde_yaml::Value) -> Result<serde_yaml::Value, String> {
    use serde_yaml::Value;
    Ok(match v {
        Value::String(s) if s.contains("$(") => {
            let text = substitute(&s)?;
            match bounded_yaml::value_from_str(&text) {
                Ok(
                    v @ (Value::Bool(_) | Value::Number(_) | Value::String(_) | Value::Sequence(_)),
                ) => v,
                _ => Value::String(text),
            }
        }
        Value::Sequence(items) => Value::Sequence(
            items
                .into_iter()
                .map(substitute_value)
                .collect::<Result<_, _>>()?,
        ),
        Value::Mapping(_) => {
            return Err(
                "a parameter value must be a scalar or a list (nested names use dots: `a.b`)"
                    .into(),
            )
        }
        Value::Tagged(_) => return Err("YAML tags are not allowed in parameter values".into()),
        other => other,
    })
}

/// The value in the flow syntax `-p name:=value` takes (rcl reads it as YAML).
fn flow_yaml(v: &serde_yaml::Value) -> String {
    use serde_yaml::Value;
    match v {
        Value::Sequence(items) => format!(
            "[{}]",
            items.iter().map(flow_yaml).collect::<Vec<_>>().join(", ")
        ),
        // serde_yaml quotes strings that would read back as another type ('10', 'true').
        other => serde_yaml::to_string(other)
            .unwrap_or_default()
            .trim_end()
            .to_string(),
    }
}

struct Arg;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArg {
    name: String,
    default: Option<Text>,
    #[allow(dead_code)] // shown by `headctl launch --show-args`; kept for deny_unknown_fields.
    description: Option<String>,
}

impl<'de> Deserialize<'de> for Arg {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let raw = RawArg::deserialize(d)?;
        let name = raw.name;
        let value = with_scope(|s| s.cli_args.get(&name).cloned()).or(raw.default.map(|t| t.0));
        match value {
            Some(v) => {
                with_scope(|s| s.vars.insert(name, v));
                Ok(Arg)
            }
            None => Err(de::Error::custom(format!(
                "argument '{name}' is required and has no default: pass {name}:=VALUE"
            ))),
        }
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNode {
    pkg: Option<Text>,
    exec: Required,
    name: Option<NodeName>,
    namespace: Option<Text>,
    #[serde(default)]
    param: Vec<RawParam>,
    #[serde(default)]
    remap: Vec<RawRemap>,
    #[serde(default)]
    respawn: Flag,
    #[serde(default)]
    respawn_delay: Seconds,
    #[serde(default)]
    output: Output,
    args: Option<Text>,
    ros_args: Option<Text>,
    #[serde(default)]
    env: Vec<RawEnv>,
    #[serde(rename = "if")]
    if_: Option<Flag>,
    unless: Option<Flag>,
}

/// `{name: n, value: v}` or `{from: params.yaml}`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawParam {
    name: Option<Required>,
    value: Option<ParamValue>,
    from: Option<ExistingFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRemap {
    from: Required,
    to: Required,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEnv {
    name: Required,
    value: Text,
}

/// A node, or `None` when its `if`/`unless` condition leaves it out.
struct ConditionalNode(Option<NodeSpec>);

fn split_words(field: &str, text: &str) -> Result<Vec<String>, String> {
    shlex::split(text).ok_or_else(|| format!("{field}: unbalanced quotes in '{text}'"))
}

impl<'de> Deserialize<'de> for ConditionalNode {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let raw = RawNode::deserialize(d)?;
        build_node(raw)
            .map(ConditionalNode)
            .map_err(de::Error::custom)
    }
}

fn build_node(raw: RawNode) -> Result<Option<NodeSpec>, String> {
    if raw.if_.is_some_and(|f| !f.0) || raw.unless.is_some_and(|f| f.0) {
        return Ok(None);
    }
    let namespace = match raw
        .namespace
        .map(|t| t.0.trim().trim_end_matches('/').to_string())
    {
        None => None,
        Some(ns) if ns.is_empty() => None,
        Some(ns) if ns.starts_with('/') => Some(ns),
        Some(ns) => Some(format!("/{ns}")),
    };
    let mut params = Vec::new();
    for p in raw.param {
        params.push(match p {
            RawParam {
                name: Some(name),
                value: Some(value),
                from: None,
            } => ParamSource::Value {
                name: name.0,
                value: flow_yaml(&value.0),
            },
            RawParam {
                name: None,
                value: None,
                from: Some(from),
            } => ParamSource::File(from.0),
            _ => {
                return Err(
                    "param: each entry is either {name: ..., value: ...} or {from: FILE}".into(),
                )
            }
        });
    }
    Ok(Some(NodeSpec {
        pkg: raw.pkg.map(|t| t.0),
        exec: raw.exec.0,
        name: raw.name.map(|n| n.0),
        namespace,
        params,
        remaps: raw.remap.into_iter().map(|r| (r.from.0, r.to.0)).collect(),
        respawn: raw.respawn.0,
        respawn_delay_s: raw.respawn_delay.0,
        output: raw.output,
        args: raw
            .args
            .map(|t| split_words("args", &t.0))
            .transpose()?
            .unwrap_or_default(),
        ros_args: raw
            .ros_args
            .map(|t| split_words("ros_args", &t.0))
            .transpose()?
            .unwrap_or_default(),
        env: raw.env.into_iter().map(|e| (e.name.0, e.value.0)).collect(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_with(text: &str, cli: &[(&str, &str)]) -> Result<LaunchDescription, String> {
        let cli = cli
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        parse(text, Path::new("/tmp/test_launch.yaml"), &cli).map_err(|e| e.to_string())
    }

    const DEMO: &str = r#"
launch:
- arg: {name: rate, default: "10", description: "talker rate in Hz"}
- arg: {name: ns, default: demo}
- node:
    pkg: demo_nodes
    exec: talker
    name: talker
    namespace: $(var ns)
    param:
    - {name: rate_hz, value: $(var rate)}
    - {name: prefix, value: "10"}
    - {name: ratios, value: [1.5, 2]}
    remap:
    - {from: chatter, to: chat}
    respawn: true
    respawn_delay: 0.5
- node:
    exec: pose_listener
    args: "--flag 'two words'"
    ros_args: "--log-level debug"
"#;

    #[test]
    fn demo_resolves_to_ros_arguments() {
        let d = parse_with(DEMO, &[("rate", "20")]).unwrap();
        assert_eq!(d.args["rate"], "20");
        assert_eq!(d.args["ns"], "demo");
        assert_eq!(d.nodes.len(), 2);
        let talker = &d.nodes[0];
        assert!(talker.respawn);
        assert_eq!(talker.respawn_delay_s, 0.5);
        assert_eq!(
            talker.command_args(),
            [
                "--ros-args",
                "-r",
                "__node:=talker",
                "-r",
                "__ns:=/demo",
                "-p",
                "rate_hz:=20",
                "-p",
                "prefix:='10'",
                "-p",
                "ratios:=[1.5, 2]",
                "-r",
                "chatter:=chat"
            ]
        );
        let listener = &d.nodes[1];
        assert!(!listener.respawn);
        assert_eq!(
            listener.command_args(),
            ["--flag", "two words", "--ros-args", "--log-level", "debug"]
        );
    }

    #[test]
    fn missing_required_arg_names_file_line_and_arg() {
        let text = "launch:\n- arg: {name: robot}\n- node: {exec: x, name: $(var robot)}\n";
        let err = parse_with(text, &[]).unwrap_err();
        assert!(err.starts_with("/tmp/test_launch.yaml: "), "{err}");
        assert!(
            err.contains("argument 'robot' is required and has no default: pass robot:=VALUE"),
            "{err}"
        );
        assert!(err.contains("line 2"), "{err}");
        let d = parse_with(text, &[("robot", "g1")]).unwrap();
        assert_eq!(d.nodes[0].name.as_deref(), Some("g1"));
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let text = "launch:\n- node:\n    exec: talker\n    remaps: []\n";
        let err = parse_with(text, &[]).unwrap_err();
        assert!(err.contains("launch[0].node"), "{err}");
        assert!(err.contains("unknown field `remaps`"), "{err}");
        assert!(err.contains("line 4"), "{err}");
    }

    #[test]
    fn missing_exec_and_unknown_action_are_errors() {
        let err = parse_with("launch:\n- node: {name: a}\n", &[]).unwrap_err();
        assert!(err.contains("missing field `exec`"), "{err}");
        let err = parse_with("launch:\n- include: {file: x.yaml}\n", &[]).unwrap_err();
        assert!(
            err.contains("unknown field `include`, expected `arg` or `node`"),
            "{err}"
        );
        let err = parse_with("nodes: []\n", &[]).unwrap_err();
        assert!(err.contains("unknown field `nodes`"), "{err}");
    }

    #[test]
    fn undefined_variable_points_at_its_use() {
        let text = "launch:\n- node:\n    exec: talker\n    name: $(var who)\n- arg: {name: who, default: a}\n";
        let err = parse_with(text, &[]).unwrap_err();
        assert!(
            err.contains("$(var who): no argument 'who' declared before this point"),
            "{err}"
        );
        assert!(err.contains("launch[0].node.name"), "{err}");
        assert!(err.contains("line 4"), "{err}");
    }

    #[test]
    fn bad_values_name_the_key() {
        let err = parse_with("launch:\n- node: {exec: t, respawn: maybe}\n", &[]).unwrap_err();
        assert!(
            err.contains("launch[0].node.respawn: expected true or false, got 'maybe'"),
            "{err}"
        );
        let err = parse_with("launch:\n- node: {exec: t, respawn_delay: -1}\n", &[]).unwrap_err();
        assert!(
            err.contains("node.respawn_delay: expected a duration in seconds >= 0, got '-1'"),
            "{err}"
        );
        let err = parse_with("launch:\n- node: {exec: t, name: 'bad name'}\n", &[]).unwrap_err();
        assert!(
            err.contains("node.name: 'bad name' is not a valid ROS node name"),
            "{err}"
        );
        let err = parse_with("launch:\n- node: {exec: t, output: loud}\n", &[]).unwrap_err();
        assert!(
            err.contains("node.output: expected screen, log or both"),
            "{err}"
        );
        let err = parse_with(
            "launch:\n- node:\n    exec: t\n    param: [{name: a}]\n",
            &[],
        )
        .unwrap_err();
        assert!(
            err.contains("either {name: ..., value: ...} or {from: FILE}"),
            "{err}"
        );
    }

    #[test]
    fn find_pkg_share_is_refused_clearly() {
        let text =
            "launch:\n- node:\n    exec: t\n    param: [{from: $(find-pkg-share head)/p.yaml}]\n";
        let err = parse_with(text, &[]).unwrap_err();
        assert!(
            err.contains("$(find-pkg-share head) is not available: headctl has no ament index"),
            "{err}"
        );
        assert!(err.contains("line 4"), "{err}");
    }

    #[test]
    fn params_file_must_exist_and_dirname_points_at_the_file() {
        let dir = std::env::temp_dir().join(format!("headctl-launch-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let params = dir.join("p.yaml");
        std::fs::write(&params, "/**:\n  ros__parameters: {a: 1}\n").unwrap();
        let text = "launch:\n- node:\n    exec: t\n    param: [{from: $(dirname)/p.yaml}]\n";
        let cli = BTreeMap::new();
        let d = parse(text, &dir.join("x.yaml"), &cli).unwrap();
        let canonical = std::fs::canonicalize(&dir).unwrap().join("p.yaml");
        assert_eq!(d.nodes[0].params, [ParamSource::File(canonical.clone())]);
        assert_eq!(
            d.nodes[0].command_args(),
            ["--ros-args", "--params-file", canonical.to_str().unwrap()]
        );
        let text = "launch:\n- node:\n    exec: t\n    param: [{from: $(dirname)/missing.yaml}]\n";
        let err = parse(text, &dir.join("x.yaml"), &cli)
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing.yaml' does not exist"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn env_substitution_and_conditions() {
        std::env::set_var("HEADCTL_TEST_ROBOT", "g1");
        let text = r#"
launch:
- arg: {name: sim, default: "true"}
- node: {exec: a, name: "$(env HEADCTL_TEST_ROBOT)_driver", if: $(var sim)}
- node: {exec: b, unless: $(var sim)}
- node: {exec: c, name: "$(optenv HEADCTL_TEST_NOT_SET fallback)"}
"#;
        let d = parse_with(text, &[]).unwrap();
        let names: Vec<_> = d
            .nodes
            .iter()
            .map(|n| n.name.clone().unwrap_or(n.exec.clone()))
            .collect();
        assert_eq!(names, ["g1_driver", "fallback"]);
        let d = parse_with(text, &[("sim", "false")]).unwrap();
        assert_eq!(
            d.nodes.iter().map(|n| n.exec.as_str()).collect::<Vec<_>>(),
            ["b", "c"]
        );
        let err = parse_with(
            "launch:\n- node: {exec: \"$(env HEADCTL_TEST_NOT_SET)\"}\n",
            &[],
        )
        .unwrap_err();
        assert!(
            err.contains("environment variable 'HEADCTL_TEST_NOT_SET' is not set"),
            "{err}"
        );
    }

    #[test]
    fn cli_args_not_declared_are_reported() {
        let d = parse_with(
            "launch:\n- arg: {name: a, default: x}\n",
            &[("a", "y"), ("b", "z")],
        )
        .unwrap();
        assert_eq!(d.args["a"], "y");
        assert_eq!(d.undeclared_cli_args, ["b"]);
    }

    #[test]
    fn substitution_syntax_errors() {
        assert!(SCOPE.with(|s| s.borrow().is_none()));
        let err = parse_with("launch:\n- node: {exec: \"$(var a\"}\n", &[]).unwrap_err();
        assert!(err.contains("unterminated substitution"), "{err}");
        let err = parse_with("launch:\n- node: {exec: \"$(anon x)\"}\n", &[]).unwrap_err();
        assert!(
            err.contains("unsupported substitution '$(anon x)'"),
            "{err}"
        );
    }

    /// Issue #19: the shipped launch files with bytes flipped, pieces cut or inserted parse or fail with a
    /// `LaunchFileError`, never panic, and hold a bounded multiple of the file.
    #[test]
    fn damaged_launch_files_parse_or_fail_cleanly_with_bounded_memory() {
        let files = [
            (
                "sim.yaml",
                include_str!("../../../../launch_configs/sim.yaml"),
            ),
            (
                "g1.yaml",
                include_str!("../../../../launch_configs/g1.yaml"),
            ),
            (
                "demo.yaml",
                include_str!("../../../../launch_configs/demo.yaml"),
            ),
        ];
        // g1.yaml requires the robot's interface and the webcam's calibration.
        let cli = BTreeMap::from([
            ("network_interface".to_string(), "eth0".to_string()),
            (
                "nav_camera_info_url".to_string(),
                "file:///calibration.yaml".to_string(),
            ),
        ]);
        for (name, text) in files {
            let path =
                Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../launch_configs")).join(name);
            if let Err(e) = parse(text, &path, &cli) {
                panic!("{name} itself must parse: {e}");
            }
            hostile_input::check_text_parser(
                &format!("launch {name}"),
                text,
                |t| parse(t, &path, &cli).is_ok(),
                |n| 2 * bounded_yaml::budget_bytes(n),
            );
        }
    }
}
