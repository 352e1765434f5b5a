//! Typed parameter declarations, ROS 2 parameter files and the resolution of a node's
//! parameters at start (default < params file wildcard < params file by name < `-p`).

use std::{collections::BTreeMap, fmt, path::Path};

use ros2_client::ParameterValue;
use thiserror::Error;

use crate::args::ParamOverride;

/// The parameter type a node declares. Arrays are homogeneous, as in ROS 2.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    Bool,
    Int,
    Double,
    String,
    BoolArray,
    IntArray,
    DoubleArray,
    StringArray,
    ByteArray,
}

impl ParamType {
    /// The name `ros2 param describe` prints.
    pub fn ros_name(self) -> &'static str {
        match self {
            Self::Bool => "bool",
            Self::Int => "integer",
            Self::Double => "double",
            Self::String => "string",
            Self::BoolArray => "bool array",
            Self::IntArray => "integer array",
            Self::DoubleArray => "double array",
            Self::StringArray => "string array",
            Self::ByteArray => "byte array",
        }
    }

    /// The type of a value, `None` for `NotSet`.
    pub fn of(value: &ParameterValue) -> Option<Self> {
        Some(match value {
            ParameterValue::NotSet => return None,
            ParameterValue::Boolean(_) => Self::Bool,
            ParameterValue::Integer(_) => Self::Int,
            ParameterValue::Double(_) => Self::Double,
            ParameterValue::String(_) => Self::String,
            ParameterValue::ByteArray(_) => Self::ByteArray,
            ParameterValue::BooleanArray(_) => Self::BoolArray,
            ParameterValue::IntegerArray(_) => Self::IntArray,
            ParameterValue::DoubleArray(_) => Self::DoubleArray,
            ParameterValue::StringArray(_) => Self::StringArray,
        })
    }
}

/// What values a parameter accepts besides its type.
#[derive(Debug, Clone, PartialEq)]
pub enum Constraint {
    None,
    /// Inclusive integer range (also applied to each element of an integer array).
    IntRange {
        min: i64,
        max: i64,
    },
    /// Inclusive floating-point range (also applied to each element of a double array).
    DoubleRange {
        min: f64,
        max: f64,
    },
    /// The string (or each string of a string array) must be one of these.
    Choices(Vec<String>),
}

/// One declared parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDecl {
    pub name: String,
    pub ty: ParamType,
    /// `None`: the parameter must be given (params file or `-p`).
    pub default: Option<ParameterValue>,
    pub description: String,
    pub constraint: Constraint,
    pub read_only: bool,
}

impl ParamDecl {
    /// Inclusive numeric range; for an int parameter the bounds are rounded towards the inside.
    pub fn range(&mut self, min: f64, max: f64) -> &mut Self {
        self.constraint = match self.ty {
            ParamType::Int | ParamType::IntArray => Constraint::IntRange {
                min: min.ceil() as i64,
                max: max.floor() as i64,
            },
            _ => Constraint::DoubleRange { min, max },
        };
        self
    }
    /// The allowed strings.
    pub fn choices<S: AsRef<str>>(&mut self, choices: &[S]) -> &mut Self {
        self.constraint =
            Constraint::Choices(choices.iter().map(|c| c.as_ref().to_owned()).collect());
        self
    }
    /// Shown by `ros2 param describe`.
    pub fn description(&mut self, text: &str) -> &mut Self {
        self.description = text.to_owned();
        self
    }
    /// Fixed after start: `ros2 param set` is refused.
    pub fn read_only(&mut self) -> &mut Self {
        self.read_only = true;
        self
    }
    /// No default: the node does not start unless the value is given.
    pub fn required(&mut self) -> &mut Self {
        self.default = None;
        self
    }

    /// The `additional_constraints` text of the descriptor.
    pub fn constraint_text(&self) -> String {
        match &self.constraint {
            Constraint::None => String::new(),
            Constraint::IntRange { min, max } => format!("range [{min}, {max}]"),
            Constraint::DoubleRange { min, max } => format!("range [{min}, {max}]"),
            Constraint::Choices(c) => format!("one of {}", fmt_choices(c)),
        }
    }

    /// Check a value that already has the declared type against the constraint.
    pub fn check(&self, value: &ParameterValue) -> Result<(), ParamError> {
        let out_of_range = || ParamError::OutOfRange {
            name: self.name.clone(),
            value: DisplayValue(value.clone()).to_string(),
            allowed: self.constraint_text(),
        };
        match (&self.constraint, value) {
            (Constraint::None, _) => Ok(()),
            (Constraint::IntRange { min, max }, ParameterValue::Integer(v)) => (min..=max)
                .contains(&v)
                .then_some(())
                .ok_or_else(out_of_range),
            (Constraint::IntRange { min, max }, ParameterValue::IntegerArray(vs)) => vs
                .iter()
                .all(|v| (min..=max).contains(&v))
                .then_some(())
                .ok_or_else(out_of_range),
            (Constraint::DoubleRange { min, max }, ParameterValue::Double(v)) => (*min..=*max)
                .contains(v)
                .then_some(())
                .ok_or_else(out_of_range),
            (Constraint::DoubleRange { min, max }, ParameterValue::DoubleArray(vs)) => vs
                .iter()
                .all(|v| (*min..=*max).contains(v))
                .then_some(())
                .ok_or_else(out_of_range),
            (Constraint::Choices(c), ParameterValue::String(s)) => c
                .contains(s)
                .then_some(())
                .ok_or_else(|| self.not_a_choice(value)),
            (Constraint::Choices(c), ParameterValue::StringArray(ss)) => ss
                .iter()
                .all(|s| c.contains(s))
                .then_some(())
                .ok_or_else(|| self.not_a_choice(value)),
            _ => Ok(()),
        }
    }

    fn not_a_choice(&self, value: &ParameterValue) -> ParamError {
        ParamError::NotAChoice {
            name: self.name.clone(),
            value: DisplayValue(value.clone()).to_string(),
            allowed: match &self.constraint {
                Constraint::Choices(c) => fmt_choices(c),
                _ => String::new(),
            },
        }
    }

    /// Bring `value` to the declared type (an int is accepted for a double, an empty list
    /// for any array type), or say why it cannot be.
    pub fn coerce(&self, value: ParameterValue) -> Result<ParameterValue, ParamError> {
        use ParameterValue as V;
        let coerced = match (self.ty, value) {
            (ParamType::Double, V::Integer(i)) => V::Double(i as f64),
            (ParamType::DoubleArray, V::IntegerArray(is)) => {
                V::DoubleArray(is.into_iter().map(|i| i as f64).collect())
            }
            (ParamType::ByteArray, V::IntegerArray(is)) => {
                match is.iter().map(|i| u8::try_from(*i)).collect() {
                    Ok(bytes) => V::ByteArray(bytes),
                    Err(_) => {
                        return Err(ParamError::WrongType {
                            name: self.name.clone(),
                            value: DisplayValue(V::IntegerArray(is)).to_string(),
                            got: "integer array with values outside [0, 255]".into(),
                            expected: self.ty.ros_name().into(),
                        })
                    }
                }
            }
            (ty, v) if is_empty_array(&v) && is_array_type(ty) => empty_array(ty),
            (ty, v) if ParamType::of(&v) == Some(ty) => v,
            (ty, v) => {
                return Err(ParamError::WrongType {
                    name: self.name.clone(),
                    got: ParamType::of(&v)
                        .map_or("not set", ParamType::ros_name)
                        .into(),
                    value: DisplayValue(v).to_string(),
                    expected: ty.ros_name().into(),
                })
            }
        };
        Ok(coerced)
    }
}

fn is_array_type(ty: ParamType) -> bool {
    !matches!(
        ty,
        ParamType::Bool | ParamType::Int | ParamType::Double | ParamType::String
    )
}

fn is_empty_array(v: &ParameterValue) -> bool {
    use ParameterValue as V;
    match v {
        V::ByteArray(a) => a.is_empty(),
        V::BooleanArray(a) => a.is_empty(),
        V::IntegerArray(a) => a.is_empty(),
        V::DoubleArray(a) => a.is_empty(),
        V::StringArray(a) => a.is_empty(),
        _ => false,
    }
}

fn empty_array(ty: ParamType) -> ParameterValue {
    use ParameterValue as V;
    match ty {
        ParamType::BoolArray => V::BooleanArray(vec![]),
        ParamType::IntArray => V::IntegerArray(vec![]),
        ParamType::DoubleArray => V::DoubleArray(vec![]),
        ParamType::ByteArray => V::ByteArray(vec![]),
        _ => V::StringArray(vec![]),
    }
}

fn fmt_choices(c: &[String]) -> String {
    let quoted: Vec<String> = c.iter().map(|s| format!("\"{s}\"")).collect();
    format!("[{}]", quoted.join(", "))
}

/// A parameter value written like ROS 2 tools print it (`-3`, `1.5`, `"text"`, `[1, 2]`).
pub struct DisplayValue(pub ParameterValue);

impl fmt::Display for DisplayValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        use ParameterValue as V;
        fn list<T>(
            f: &mut fmt::Formatter<'_>,
            items: &[T],
            one: impl Fn(&T) -> String,
        ) -> fmt::Result {
            let parts: Vec<String> = items.iter().map(one).collect();
            write!(f, "[{}]", parts.join(", "))
        }
        match &self.0 {
            V::NotSet => write!(f, "(not set)"),
            V::Boolean(b) => write!(f, "{b}"),
            V::Integer(i) => write!(f, "{i}"),
            V::Double(d) => write!(f, "{d}"),
            V::String(s) => write!(f, "\"{s}\""),
            V::ByteArray(a) => list(f, a, |x| x.to_string()),
            V::BooleanArray(a) => list(f, a, |x| x.to_string()),
            V::IntegerArray(a) => list(f, a, |x| x.to_string()),
            V::DoubleArray(a) => list(f, a, |x| x.to_string()),
            V::StringArray(a) => list(f, a, |x| format!("\"{x}\"")),
        }
    }
}

/// A parameter problem. `Display` is the one line a node prints before exiting with code 2.
#[derive(Debug, Error, PartialEq)]
pub enum ParamError {
    #[error("parameter '{name}' = {value} is out of range {allowed}", allowed = .allowed.trim_start_matches("range "))]
    OutOfRange {
        name: String,
        value: String,
        allowed: String,
    },
    #[error("parameter '{name}' = {value} is not one of {allowed}")]
    NotAChoice {
        name: String,
        value: String,
        allowed: String,
    },
    #[error("parameter '{name}' = {value} has type {got}, expected {expected}")]
    WrongType {
        name: String,
        value: String,
        got: String,
        expected: String,
    },
    #[error("parameter '{name}' ({ty}) is required and was not given (use -p {name}:=VALUE or a params file)")]
    Missing { name: String, ty: &'static str },
    #[error("parameter '{name}' is read-only")]
    ReadOnly { name: String },
    #[error("parameter '{0}' is declared twice")]
    Duplicate(String),
    #[error("parameter '{name}': {reason}")]
    Invalid { name: String, reason: String },
    #[error("params file {file}: {reason}")]
    File { file: String, reason: String },
}

/// Collects a node's declarations (the closure given to `RosNode::init`).
#[derive(Debug, Default, Clone)]
pub struct Declarations {
    pub(crate) decls: Vec<ParamDecl>,
}

impl Declarations {
    fn push(&mut self, name: &str, ty: ParamType, default: ParameterValue) -> &mut ParamDecl {
        self.decls.push(ParamDecl {
            name: name.to_owned(),
            ty,
            default: Some(default),
            description: String::new(),
            constraint: Constraint::None,
            read_only: false,
        });
        self.decls.last_mut().expect("just pushed")
    }
    pub fn bool(&mut self, name: &str, default: bool) -> &mut ParamDecl {
        self.push(name, ParamType::Bool, ParameterValue::Boolean(default))
    }
    pub fn int(&mut self, name: &str, default: i64) -> &mut ParamDecl {
        self.push(name, ParamType::Int, ParameterValue::Integer(default))
    }
    pub fn double(&mut self, name: &str, default: f64) -> &mut ParamDecl {
        self.push(name, ParamType::Double, ParameterValue::Double(default))
    }
    pub fn string(&mut self, name: &str, default: &str) -> &mut ParamDecl {
        self.push(
            name,
            ParamType::String,
            ParameterValue::String(default.into()),
        )
    }
    pub fn bool_array(&mut self, name: &str, default: &[bool]) -> &mut ParamDecl {
        self.push(
            name,
            ParamType::BoolArray,
            ParameterValue::BooleanArray(default.to_vec()),
        )
    }
    pub fn int_array(&mut self, name: &str, default: &[i64]) -> &mut ParamDecl {
        self.push(
            name,
            ParamType::IntArray,
            ParameterValue::IntegerArray(default.to_vec()),
        )
    }
    pub fn double_array(&mut self, name: &str, default: &[f64]) -> &mut ParamDecl {
        self.push(
            name,
            ParamType::DoubleArray,
            ParameterValue::DoubleArray(default.to_vec()),
        )
    }
    pub fn string_array<S: AsRef<str>>(&mut self, name: &str, default: &[S]) -> &mut ParamDecl {
        let v = default.iter().map(|s| s.as_ref().to_owned()).collect();
        self.push(name, ParamType::StringArray, ParameterValue::StringArray(v))
    }
    /// The declarations so far.
    pub fn list(&self) -> &[ParamDecl] {
        &self.decls
    }
}

/// Convert a YAML value to a ROS parameter value as rcl's YAML parser types it.
pub fn yaml_to_parameter_value(y: &serde_yaml::Value) -> Result<ParameterValue, String> {
    use serde_yaml::Value as Y;
    use ParameterValue as V;
    Ok(match y {
        Y::Bool(b) => V::Boolean(*b),
        Y::Number(n) => match n.as_i64() {
            Some(i) => V::Integer(i),
            None => V::Double(n.as_f64().ok_or("number out of range")?),
        },
        Y::String(s) => V::String(s.clone()),
        Y::Sequence(items) => {
            let values: Vec<V> = items
                .iter()
                .map(yaml_to_parameter_value)
                .collect::<Result<_, _>>()?;
            if values.is_empty() {
                return Ok(V::StringArray(vec![]));
            }
            if values.iter().all(|v| matches!(v, V::Boolean(_))) {
                V::BooleanArray(
                    values
                        .iter()
                        .map(|v| matches!(v, V::Boolean(true)))
                        .collect(),
                )
            } else if values.iter().all(|v| matches!(v, V::Integer(_))) {
                V::IntegerArray(
                    values
                        .iter()
                        .filter_map(|v| {
                            if let V::Integer(i) = v {
                                Some(*i)
                            } else {
                                None
                            }
                        })
                        .collect(),
                )
            } else if values
                .iter()
                .all(|v| matches!(v, V::Integer(_) | V::Double(_)))
            {
                // [1, 2.5] is a double array: promote the ints rather than refuse the list.
                V::DoubleArray(
                    values
                        .iter()
                        .filter_map(|v| match v {
                            V::Integer(i) => Some(*i as f64),
                            V::Double(d) => Some(*d),
                            _ => None,
                        })
                        .collect(),
                )
            } else if values.iter().all(|v| matches!(v, V::String(_))) {
                V::StringArray(
                    values
                        .into_iter()
                        .filter_map(|v| if let V::String(s) = v { Some(s) } else { None })
                        .collect(),
                )
            } else {
                return Err("a list must hold one type (bools, numbers or strings)".into());
            }
        }
        Y::Null => return Err("no value (null)".into()),
        Y::Mapping(_) => return Err("a mapping is not a parameter value".into()),
        Y::Tagged(t) => return yaml_to_parameter_value(&t.value),
    })
}

/// Parameters of one node-name pattern in a params file.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamsFileSection {
    /// Node pattern with a leading `/` (`/talker`, `/robot/talker`, `/**`, `/robot/*`).
    pub pattern: String,
    /// Flattened names (`nested.key`) and values, in file order.
    pub params: Vec<(String, ParameterValue)>,
}

impl ParamsFileSection {
    pub fn is_wildcard(&self) -> bool {
        self.pattern.contains('*')
    }
}

/// A ROS 2 parameter YAML file.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamsFile {
    pub path: String,
    pub sections: Vec<ParamsFileSection>,
}

const ROS_PARAMETERS_KEY: &str = "ros__parameters";

impl ParamsFile {
    pub fn load(path: &Path) -> Result<Self, ParamError> {
        let text = std::fs::read_to_string(path).map_err(|e| ParamError::File {
            file: path.display().to_string(),
            reason: e.to_string(),
        })?;
        Self::parse(&path.display().to_string(), &text)
    }

    pub fn parse(path: &str, text: &str) -> Result<Self, ParamError> {
        let err = |reason: String| ParamError::File {
            file: path.to_owned(),
            reason,
        };
        let root: serde_yaml::Value =
            bounded_yaml::value_from_str(text).map_err(|e| err(e.to_string()))?;
        let mut sections = Vec::new();
        let serde_yaml::Value::Mapping(map) = root else {
            return Err(err(
                "the top level must map node names to {ros__parameters: ...}".into(),
            ));
        };
        collect_sections(&map, "", &mut sections).map_err(err)?;
        Ok(Self {
            path: path.to_owned(),
            sections,
        })
    }
}

fn key_str(k: &serde_yaml::Value) -> Result<String, String> {
    match k {
        serde_yaml::Value::String(s) => Ok(s.clone()),
        serde_yaml::Value::Number(n) => Ok(n.to_string()),
        serde_yaml::Value::Bool(b) => Ok(b.to_string()),
        other => Err(format!("key {other:?} is not a name")),
    }
}

/// Walk `node: {ros__parameters: {...}}` allowing namespaces as nested keys
/// (`robot: {talker: {ros__parameters: ...}}` is `/robot/talker`).
fn collect_sections(
    map: &serde_yaml::Mapping,
    prefix: &str,
    out: &mut Vec<ParamsFileSection>,
) -> Result<(), String> {
    for (k, v) in map {
        let key = key_str(k)?;
        if key == ROS_PARAMETERS_KEY {
            let serde_yaml::Value::Mapping(params_map) = v else {
                return Err(format!("'{prefix}/{ROS_PARAMETERS_KEY}' must be a mapping"));
            };
            let mut params = Vec::new();
            flatten_params(params_map, "", &mut params)
                .map_err(|e| format!("node '{prefix}': {e}"))?;
            let pattern = if prefix.is_empty() {
                "/".into()
            } else {
                prefix.to_owned()
            };
            out.push(ParamsFileSection { pattern, params });
            continue;
        }
        let segment = key.trim_matches('/');
        let path = format!("{prefix}/{segment}");
        match v {
            serde_yaml::Value::Mapping(inner) => collect_sections(inner, &path, out)?,
            _ => {
                return Err(format!(
                    "'{path}' is not a node: expected {path}: {{{ROS_PARAMETERS_KEY}: {{...}}}}"
                ))
            }
        }
    }
    Ok(())
}

fn flatten_params(
    map: &serde_yaml::Mapping,
    prefix: &str,
    out: &mut Vec<(String, ParameterValue)>,
) -> Result<(), String> {
    for (k, v) in map {
        let key = key_str(k)?;
        let name = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        match v {
            serde_yaml::Value::Mapping(inner) => flatten_params(inner, &name, out)?,
            other => {
                let value = yaml_to_parameter_value(other)
                    .map_err(|e| format!("parameter '{name}': {e}"))?;
                out.push((name, value));
            }
        }
    }
    Ok(())
}

/// Does a params-file node pattern match a node's fully qualified name?
/// `*` matches one token (or part of one), `**` any number of tokens, as in rcl.
pub fn node_pattern_matches(pattern: &str, node_fqn: &str) -> bool {
    let pattern = if pattern.starts_with('/') {
        pattern.to_owned()
    } else {
        format!("/{pattern}")
    };
    let pat: Vec<&str> = pattern.trim_start_matches('/').split('/').collect();
    let name: Vec<&str> = node_fqn.trim_start_matches('/').split('/').collect();
    match_tokens(&pat, &name)
}

fn match_tokens(pat: &[&str], name: &[&str]) -> bool {
    match pat.split_first() {
        None => name.is_empty(),
        Some((&"**", rest)) => (0..=name.len()).any(|skip| match_tokens(rest, &name[skip..])),
        Some((p, rest)) => match name.split_first() {
            Some((n, name_rest)) => glob_token(p, n) && match_tokens(rest, name_rest),
            None => false,
        },
    }
}

fn glob_token(pat: &str, s: &str) -> bool {
    match pat.split_once('*') {
        None => pat == s,
        Some((head, tail)) => {
            s.starts_with(head) && (head.len()..=s.len()).any(|i| glob_token(tail, &s[i..]))
        }
    }
}

/// The outcome of resolving a node's parameters at start.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedParams {
    /// Every declared parameter with its final, validated value, by name.
    pub values: BTreeMap<String, ParameterValue>,
    /// Lines to log as warnings (parameters addressed to this node that it does not declare).
    pub warnings: Vec<String>,
}

/// Resolve and validate every declared parameter.
/// Precedence: default < params file wildcard sections < params file sections naming this
/// node < `-p` rules; within one level, later files and later rules win.
pub fn resolve(
    decls: &[ParamDecl],
    files: &[ParamsFile],
    overrides: &[ParamOverride],
    node_fqn: &str,
    node_names: &[&str],
) -> Result<ResolvedParams, ParamError> {
    let mut seen = std::collections::BTreeSet::new();
    for d in decls {
        if !seen.insert(d.name.as_str()) {
            return Err(ParamError::Duplicate(d.name.clone()));
        }
    }
    let declared = |name: &str| decls.iter().any(|d| d.name == name);
    // (name, value, where it came from) in increasing precedence.
    let mut given: Vec<(String, ParameterValue)> = Vec::new();
    let mut warnings = Vec::new();
    for wildcard_pass in [true, false] {
        for file in files {
            for section in &file.sections {
                if section.is_wildcard() != wildcard_pass
                    || !node_pattern_matches(&section.pattern, node_fqn)
                {
                    continue;
                }
                for (name, value) in &section.params {
                    if declared(name) {
                        given.push((name.clone(), value.clone()));
                    } else if !wildcard_pass {
                        warnings.push(format!(
                            "params file {} sets parameter '{name}' for {node_fqn}, which does not declare it; ignored",
                            file.path
                        ));
                    }
                }
            }
        }
    }
    for o in overrides {
        if o.node.as_deref().is_some_and(|n| !node_names.contains(&n)) {
            continue;
        }
        if declared(&o.name) {
            given.push((o.name.clone(), o.value.clone()));
        } else {
            warnings.push(format!(
                "-p {}: {node_fqn} does not declare parameter '{}'; ignored",
                o.name, o.name
            ));
        }
    }
    let mut values = BTreeMap::new();
    for d in decls {
        let raw = given
            .iter()
            .rev()
            .find(|(n, _)| *n == d.name)
            .map(|(_, v)| v.clone())
            .or_else(|| d.default.clone())
            .ok_or_else(|| ParamError::Missing {
                name: d.name.clone(),
                ty: d.ty.ros_name(),
            })?;
        let value = d.coerce(raw)?;
        d.check(&value)?;
        values.insert(d.name.clone(), value);
    }
    Ok(ResolvedParams { values, warnings })
}

/// Read a typed value out of a [`ParameterValue`].
pub trait FromParameterValue: Sized {
    const TYPE: ParamType;
    fn from_value(v: &ParameterValue) -> Option<Self>;
}

macro_rules! from_value {
    ($t:ty, $pt:ident, $variant:ident, $conv:expr) => {
        impl FromParameterValue for $t {
            const TYPE: ParamType = ParamType::$pt;
            fn from_value(v: &ParameterValue) -> Option<Self> {
                match v {
                    ParameterValue::$variant(x) => Some($conv(x)),
                    _ => None,
                }
            }
        }
    };
}
from_value!(bool, Bool, Boolean, |x: &bool| *x);
from_value!(i64, Int, Integer, |x: &i64| *x);
from_value!(f64, Double, Double, |x: &f64| *x);
from_value!(String, String, String, |x: &String| x.clone());
from_value!(Vec<bool>, BoolArray, BooleanArray, |x: &Vec<bool>| x
    .clone());
from_value!(Vec<i64>, IntArray, IntegerArray, |x: &Vec<i64>| x.clone());
from_value!(Vec<f64>, DoubleArray, DoubleArray, |x: &Vec<f64>| x.clone());
from_value!(Vec<String>, StringArray, StringArray, |x: &Vec<String>| x
    .clone());
from_value!(Vec<u8>, ByteArray, ByteArray, |x: &Vec<u8>| x.clone());

#[cfg(test)]
mod tests {
    use super::*;
    use crate::args;

    fn decls() -> Vec<ParamDecl> {
        let mut d = Declarations::default();
        d.double("rate_hz", 10.0).range(1.0, 1000.0);
        d.string("prefix", "hello");
        d.string("mode", "normal").choices(&["normal", "shout"]);
        d.int("count", 3).range(0.0, 10.0);
        d.double_array("gains", &[1.0, 2.0]);
        d.bool("nested.flag", false);
        d.decls
    }

    fn overrides(rules: &[&str]) -> Vec<ParamOverride> {
        let mut argv = vec!["--ros-args"];
        for r in rules {
            argv.push("-p");
            argv.push(r);
        }
        args::parse(argv).unwrap().ros.param_overrides
    }

    const FILE: &str = r#"
/**:
  ros__parameters:
    prefix: from_wildcard
    rate_hz: 2
    not_declared_anywhere: 1
talker:
  ros__parameters:
    prefix: from_name
    nested:
      flag: true
    typo_param: 3
robot:
  talker:
    ros__parameters:
      prefix: robot_talker
/robot/*:
  ros__parameters:
    count: 7
"#;

    #[test]
    fn params_file_sections_nesting_and_wildcards() {
        let f = ParamsFile::parse("p.yaml", FILE).unwrap();
        let patterns: Vec<_> = f.sections.iter().map(|s| s.pattern.as_str()).collect();
        assert_eq!(patterns, ["/**", "/talker", "/robot/talker", "/robot/*"]);
        assert!(f.sections[1]
            .params
            .contains(&("nested.flag".into(), ParameterValue::Boolean(true))));
        assert!(node_pattern_matches("/**", "/a/b/c"));
        assert!(node_pattern_matches("talker", "/talker"));
        assert!(!node_pattern_matches("talker", "/robot/talker"));
        assert!(node_pattern_matches("/robot/*", "/robot/talker"));
        assert!(!node_pattern_matches("/robot/*", "/robot/a/talker"));
        assert!(node_pattern_matches("/**/talker", "/robot/a/talker"));
        assert!(node_pattern_matches("/tal*", "/talker"));
    }

    #[test]
    fn precedence_default_wildcard_name_then_p() {
        let f = ParamsFile::parse("p.yaml", FILE).unwrap();
        let files = [f];
        let r = resolve(&decls(), &files, &[], "/talker", &["talker"]).unwrap();
        assert_eq!(
            r.values["prefix"],
            ParameterValue::String("from_name".into())
        );
        assert_eq!(
            r.values["rate_hz"],
            ParameterValue::Double(2.0),
            "int accepted for double"
        );
        assert_eq!(r.values["nested.flag"], ParameterValue::Boolean(true));
        assert_eq!(
            r.values["count"],
            ParameterValue::Integer(3),
            "default kept"
        );
        assert_eq!(r.warnings.len(), 1, "{:?}", r.warnings);
        assert!(r.warnings[0].contains("'typo_param'"));

        let r = resolve(
            &decls(),
            &files,
            &overrides(&["prefix:=from_p"]),
            "/talker",
            &["talker"],
        )
        .unwrap();
        assert_eq!(r.values["prefix"], ParameterValue::String("from_p".into()));

        let r = resolve(&decls(), &files, &[], "/robot/talker", &["talker"]).unwrap();
        assert_eq!(
            r.values["prefix"],
            ParameterValue::String("robot_talker".into())
        );
        assert_eq!(r.values["count"], ParameterValue::Integer(7));

        let r = resolve(&decls(), &files, &[], "/other", &["other"]).unwrap();
        assert_eq!(
            r.values["prefix"],
            ParameterValue::String("from_wildcard".into())
        );
        assert!(
            r.warnings.is_empty(),
            "wildcard extras are ignored silently"
        );
    }

    #[test]
    fn node_targeted_p_and_undeclared_p() {
        let o = overrides(&["other:prefix:=no", "talker:prefix:=yes", "nope:=1"]);
        let r = resolve(&decls(), &[], &o, "/talker", &["talker"]).unwrap();
        assert_eq!(r.values["prefix"], ParameterValue::String("yes".into()));
        assert_eq!(r.warnings.len(), 1);
        assert!(r.warnings[0].contains("'nope'"));
    }

    #[test]
    fn validation_messages_name_the_parameter_and_what_is_allowed() {
        let bad = |rule: &str| {
            resolve(&decls(), &[], &overrides(&[rule]), "/talker", &["talker"])
                .unwrap_err()
                .to_string()
        };
        assert_eq!(
            bad("rate_hz:=-3"),
            "parameter 'rate_hz' = -3 is out of range [1, 1000]"
        );
        assert_eq!(
            bad("mode:=loud"),
            "parameter 'mode' = \"loud\" is not one of [\"normal\", \"shout\"]"
        );
        assert_eq!(
            bad("rate_hz:=fast"),
            "parameter 'rate_hz' = \"fast\" has type string, expected double"
        );
        assert_eq!(
            bad("count:=2.5"),
            "parameter 'count' = 2.5 has type double, expected integer"
        );
        assert_eq!(
            bad("count:=11"),
            "parameter 'count' = 11 is out of range [0, 10]"
        );
        let e = args::parse(["--ros-args", "-p", "gains:=[1, true]"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "parameter rule 'gains:=[1, true]': a list must hold one type (bools, numbers or strings)"
        );
    }

    #[test]
    fn arrays_coerce_and_required_parameters() {
        let r = resolve(&decls(), &[], &overrides(&["gains:=[3, 4]"]), "/t", &["t"]).unwrap();
        assert_eq!(
            r.values["gains"],
            ParameterValue::DoubleArray(vec![3.0, 4.0])
        );
        let r = resolve(&decls(), &[], &overrides(&["gains:=[]"]), "/t", &["t"]).unwrap();
        assert_eq!(r.values["gains"], ParameterValue::DoubleArray(vec![]));
        let mut d = Declarations::default();
        d.string("model_path", "").required();
        let e = resolve(&d.decls, &[], &[], "/t", &["t"]).unwrap_err();
        assert!(matches!(e, ParamError::Missing { .. }));
        assert!(e
            .to_string()
            .starts_with("parameter 'model_path' (string) is required"));
        let mut dup = Declarations::default();
        dup.int("a", 1);
        dup.int("a", 2);
        assert_eq!(
            resolve(&dup.decls, &[], &[], "/t", &["t"]).unwrap_err(),
            ParamError::Duplicate("a".into())
        );
    }

    #[test]
    fn bad_params_files_are_clear_errors() {
        let e = ParamsFile::parse("x.yaml", "talker: 3")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.yaml") && e.contains("/talker"), "{e}");
        let e = ParamsFile::parse("x.yaml", "talker: {ros__parameters: {a: null}}")
            .unwrap_err()
            .to_string();
        assert!(e.contains("'a'"), "{e}");
    }
}
