//! Generates the Rust message types from the `.msg`, `.srv` and `.action` files of this crate, so the
//! interface files stay the one source of truth: the ROS 2 packages (`head_msgs/`, `unitree_hg/`) that
//! `colcon build` accepts, the Python test harness and the Rust crate all read the same files.
//!
//! The subset of the ROS 2 interface language handled here is what rosidl accepts for these packages:
//! primitive types, strings (bounded strings become `String`), nested types, fixed arrays `T[N]`,
//! unbounded and bounded sequences `T[]` / `T[<=N]`, constants and scalar default values.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

/// Where the interface files live, relative to the crate root. Each is a folder of ROS packages
/// (`<pkg>/msg/*.msg`, `<pkg>/srv/*.srv`, `<pkg>/action/*.action`).
const INTERFACE_ROOTS: &[&str] = &["interfaces", "."];
const PACKAGES_IN_CRATE_ROOT: &[&str] = &["head_msgs", "unitree_hg"];

#[derive(Clone, Debug)]
enum Container {
    Scalar,
    Fixed(usize),
    Sequence,
}

#[derive(Clone, Debug)]
struct Field {
    base: String,
    container: Container,
    name: String,
    default: Option<String>,
    doc: Vec<String>,
}

#[derive(Clone, Debug)]
struct Constant {
    base: String,
    name: String,
    value: String,
    doc: Vec<String>,
}

#[derive(Clone, Debug)]
struct Struct {
    package: String,
    /// "msg", "srv" or "action".
    kind: String,
    /// ROS name, e.g. `Pose` or `Trigger_Request`.
    ros_name: String,
    /// Rust name, e.g. `Pose` or `TriggerRequest`.
    rust_name: String,
    fields: Vec<Field>,
    constants: Vec<Constant>,
    /// The text of this part of the interface file, used to build the full definition.
    text: String,
    doc: Vec<String>,
}

const PRIMITIVES: &[(&str, &str)] = &[
    ("bool", "bool"),
    ("byte", "u8"),
    ("char", "u8"),
    ("uint8", "u8"),
    ("int8", "i8"),
    ("uint16", "u16"),
    ("int16", "i16"),
    ("uint32", "u32"),
    ("int32", "i32"),
    ("uint64", "u64"),
    ("int64", "i64"),
    ("float32", "f32"),
    ("float64", "f64"),
    ("string", "::std::string::String"),
];

fn primitive(base: &str) -> Option<&'static str> {
    let base = if base.starts_with("string<=") {
        "string"
    } else {
        base
    };
    PRIMITIVES.iter().find(|(r, _)| *r == base).map(|(_, t)| *t)
}

fn rust_keyword_safe(name: &str) -> String {
    const KEYWORDS: &[&str] = &[
        "type", "match", "loop", "move", "ref", "self", "static", "struct", "trait", "use",
        "where", "fn", "impl", "mod", "in", "for", "as", "box", "const", "crate", "dyn", "enum",
        "extern", "let", "mut", "pub", "return", "super", "unsafe", "while", "async", "await",
        "override",
    ];
    if KEYWORDS.contains(&name) {
        format!("r#{name}")
    } else {
        name.to_string()
    }
}

fn resolve_base(package: &str, base: &str) -> String {
    if primitive(base).is_some() {
        return base.to_string();
    }
    if base == "Header" {
        return "std_msgs/Header".to_string();
    }
    if base.contains('/') {
        let parts: Vec<&str> = base.split('/').collect();
        // Accept both `pkg/Type` and `pkg/msg/Type`.
        return format!("{}/{}", parts[0], parts[parts.len() - 1]);
    }
    format!("{package}/{base}")
}

fn parse_part(package: &str, kind: &str, ros_name: &str, rust_name: &str, text: &str) -> Struct {
    let mut fields = Vec::new();
    let mut constants = Vec::new();
    let mut pending_doc: Vec<String> = Vec::new();
    let mut struct_doc: Vec<String> = Vec::new();
    let mut seen_member = false;
    for raw in text.lines() {
        let (code, comment) = match raw.find('#') {
            Some(i) => (&raw[..i], Some(raw[i + 1..].trim().to_string())),
            None => (raw, None),
        };
        let code = code.trim();
        if code.is_empty() {
            if let Some(c) = comment {
                pending_doc.push(c);
            } else if !seen_member && !pending_doc.is_empty() {
                // A comment block followed by a blank line before any member documents the type.
                struct_doc.append(&mut pending_doc);
            } else {
                pending_doc.clear();
            }
            continue;
        }
        seen_member = true;
        let mut doc = std::mem::take(&mut pending_doc);
        if let Some(c) = comment {
            doc.push(c);
        }
        let (type_token, rest) = code
            .split_once(char::is_whitespace)
            .unwrap_or_else(|| panic!("{package}/{ros_name}: cannot parse line `{raw}`"));
        let rest = rest.trim();
        let (base, container) = if let Some(i) = type_token.find('[') {
            let inner = &type_token[i + 1..type_token.len() - 1];
            let container = if inner.is_empty() || inner.starts_with("<=") {
                Container::Sequence
            } else {
                Container::Fixed(inner.parse().expect("array size"))
            };
            (&type_token[..i], container)
        } else {
            (type_token, Container::Scalar)
        };
        let base = resolve_base(package, base);
        if let Some((name, value)) = rest.split_once('=') {
            constants.push(Constant {
                base,
                name: name.trim().to_string(),
                value: value.trim().to_string(),
                doc,
            });
        } else {
            let (name, default) = match rest.split_once(char::is_whitespace) {
                Some((n, d)) => (n.to_string(), Some(d.trim().to_string())),
                None => (rest.to_string(), None),
            };
            fields.push(Field {
                base,
                container,
                name,
                default,
                doc,
            });
        }
    }
    if fields.is_empty() {
        // rosidl gives every empty structure one byte, so the wire form is never empty.
        fields.push(Field {
            base: "uint8".into(),
            container: Container::Scalar,
            name: "structure_needs_at_least_one_member".into(),
            default: None,
            doc: vec![],
        });
    }
    Struct {
        package: package.into(),
        kind: kind.into(),
        ros_name: ros_name.into(),
        rust_name: rust_name.into(),
        fields,
        constants,
        text: text.trim_end().to_string(),
        doc: struct_doc,
    }
}

fn split_parts(text: &str) -> Vec<String> {
    let mut parts = vec![String::new()];
    for line in text.lines() {
        if line.trim() == "---" {
            parts.push(String::new());
        } else {
            let last = parts.last_mut().unwrap();
            last.push_str(line);
            last.push('\n');
        }
    }
    parts
}

fn collect(root: &Path) -> Vec<Struct> {
    let mut out = Vec::new();
    let mut packages: Vec<PathBuf> = Vec::new();
    for r in INTERFACE_ROOTS {
        let dir = root.join(r);
        for entry in fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let name = path.file_name().unwrap().to_string_lossy().to_string();
            let in_root = *r == ".";
            if path.is_dir() && (!in_root || PACKAGES_IN_CRATE_ROOT.contains(&name.as_str())) {
                packages.push(path);
            }
        }
    }
    packages.sort();
    for pkg_dir in packages {
        let package = pkg_dir.file_name().unwrap().to_string_lossy().to_string();
        for kind in ["msg", "srv", "action"] {
            let dir = pkg_dir.join(kind);
            if !dir.is_dir() {
                continue;
            }
            let mut files: Vec<PathBuf> = fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().map(|e| e == kind).unwrap_or(false))
                .collect();
            files.sort();
            for file in files {
                println!("cargo:rerun-if-changed={}", file.display());
                let text = fs::read_to_string(&file).unwrap();
                let stem = file.file_stem().unwrap().to_string_lossy().to_string();
                match kind {
                    "msg" => out.push(parse_part(&package, kind, &stem, &stem, &text)),
                    "srv" => {
                        let parts = split_parts(&text);
                        assert_eq!(
                            parts.len(),
                            2,
                            "{}: a service has two parts",
                            file.display()
                        );
                        for (part, suffix) in parts.iter().zip(["Request", "Response"]) {
                            out.push(parse_part(
                                &package,
                                kind,
                                &format!("{stem}_{suffix}"),
                                &format!("{stem}{suffix}"),
                                part,
                            ));
                        }
                    }
                    _ => {
                        let parts = split_parts(&text);
                        assert_eq!(
                            parts.len(),
                            3,
                            "{}: an action has three parts",
                            file.display()
                        );
                        for (part, suffix) in parts.iter().zip(["Goal", "Result", "Feedback"]) {
                            out.push(parse_part(
                                &package,
                                kind,
                                &format!("{stem}_{suffix}"),
                                &format!("{stem}{suffix}"),
                                part,
                            ));
                        }
                    }
                }
            }
        }
    }
    out
}

fn rust_path(resolved: &str, by_name: &BTreeMap<String, &Struct>) -> String {
    if let Some(p) = primitive(resolved) {
        return p.to_string();
    }
    let s = by_name
        .get(resolved)
        .unwrap_or_else(|| panic!("unknown interface type {resolved}"));
    format!("crate::{}::{}::{}", s.package, s.kind, s.rust_name)
}

fn field_type(f: &Field, by_name: &BTreeMap<String, &Struct>) -> String {
    let t = rust_path(&f.base, by_name);
    match f.container {
        Container::Scalar => t,
        Container::Fixed(n) => format!("[{t}; {n}]"),
        Container::Sequence => format!("Vec<{t}>"),
    }
}

fn literal(base: &str, value: &str) -> String {
    let rust = primitive(base).expect("defaults and constants are primitives");
    match rust {
        "::std::string::String" => {
            let v = value.trim_matches(|c| c == '"' || c == '\'');
            format!("{v:?}")
        }
        "bool" => (value == "true" || value == "True" || value == "1").to_string(),
        "f32" | "f64" if !value.contains('.') && !value.contains('e') => format!("{value}.0"),
        _ => value.to_string(),
    }
}

fn key(s: &Struct) -> String {
    format!("{}/{}", s.package, s.ros_name)
}

/// Full definition in the `ros2msg` form that rosbag2 and MCAP use: the type's own text, then every
/// nested type once, each after a line of 80 `=` and `MSG: pkg/Name`.
fn full_definition(s: &Struct, by_name: &BTreeMap<String, &Struct>) -> String {
    let mut out = s.text.clone();
    let mut seen = BTreeSet::new();
    let mut stack: Vec<String> = s.fields.iter().map(|f| f.base.clone()).collect();
    let mut order = Vec::new();
    while let Some(t) = stack.pop() {
        if primitive(&t).is_some() || !seen.insert(t.clone()) {
            continue;
        }
        let dep = by_name[&t];
        order.push(t.clone());
        for f in dep.fields.iter().rev() {
            stack.push(f.base.clone());
        }
    }
    for t in order {
        let dep = by_name[&t];
        write!(out, "\n{}\nMSG: {}\n{}", "=".repeat(80), t, dep.text).unwrap();
    }
    out.push('\n');
    out
}

fn generate(structs: &[Struct]) -> String {
    let by_name: BTreeMap<String, &Struct> = structs.iter().map(|s| (key(s), s)).collect();
    let mut modules: BTreeMap<(String, String), String> = BTreeMap::new();
    for s in structs {
        let mut code = String::new();
        let doc = if s.doc.is_empty() {
            vec![format!("`{}/{}/{}`", s.package, s.kind, s.ros_name)]
        } else {
            let mut d = vec![format!("`{}/{}/{}`:", s.package, s.kind, s.ros_name)];
            d.extend(s.doc.iter().cloned());
            d
        };
        for line in doc {
            writeln!(code, "/// {line}").unwrap();
        }
        writeln!(
            code,
            "#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]"
        )
        .unwrap();
        writeln!(code, "#[serde(default, deny_unknown_fields)]").unwrap();
        writeln!(code, "pub struct {} {{", s.rust_name).unwrap();
        for f in &s.fields {
            for d in &f.doc {
                writeln!(code, "    /// {d}").unwrap();
            }
            let is_bytes = matches!(f.container, Container::Sequence)
                && matches!(f.base.as_str(), "uint8" | "byte" | "char");
            if is_bytes {
                writeln!(code, "    #[serde(with = \"crate::support::bytes\")]").unwrap();
            } else if matches!(f.container, Container::Fixed(_)) {
                writeln!(code, "    #[serde(with = \"crate::support::array\")]").unwrap();
            }
            writeln!(
                code,
                "    pub {}: {},",
                rust_keyword_safe(&f.name),
                field_type(f, &by_name)
            )
            .unwrap();
        }
        writeln!(code, "}}\n").unwrap();
        if !s.constants.is_empty() {
            writeln!(code, "impl {} {{", s.rust_name).unwrap();
            for c in &s.constants {
                for d in &c.doc {
                    writeln!(code, "    /// {d}").unwrap();
                }
                let t = primitive(&c.base).unwrap();
                let t = if t == "::std::string::String" {
                    "&'static str"
                } else {
                    t
                };
                writeln!(
                    code,
                    "    pub const {}: {} = {};",
                    c.name,
                    t,
                    literal(&c.base, &c.value)
                )
                .unwrap();
            }
            writeln!(code, "}}\n").unwrap();
        }
        writeln!(
            code,
            "#[allow(clippy::derivable_impls)]\nimpl Default for {} {{",
            s.rust_name
        )
        .unwrap();
        writeln!(code, "    fn default() -> Self {{").unwrap();
        writeln!(code, "        Self {{").unwrap();
        for f in &s.fields {
            let value = match (&f.container, &f.default) {
                (Container::Scalar, Some(d)) => {
                    let l = literal(&f.base, d);
                    if primitive(&f.base) == Some("::std::string::String") {
                        format!("{l}.to_string()")
                    } else {
                        l
                    }
                }
                (Container::Fixed(_), _) => {
                    "std::array::from_fn(|_| Default::default())".to_string()
                }
                _ => "Default::default()".to_string(),
            };
            writeln!(code, "            {}: {value},", rust_keyword_safe(&f.name)).unwrap();
        }
        writeln!(code, "        }}\n    }}\n}}\n").unwrap();
        writeln!(code, "impl crate::RosMessage for {} {{", s.rust_name).unwrap();
        writeln!(code, "    const PACKAGE: &'static str = {:?};", s.package).unwrap();
        writeln!(code, "    const KIND: &'static str = {:?};", s.kind).unwrap();
        writeln!(code, "    const NAME: &'static str = {:?};", s.ros_name).unwrap();
        writeln!(
            code,
            "    const TYPE_NAME: &'static str = \"{}/{}/{}\";",
            s.package, s.kind, s.ros_name
        )
        .unwrap();
        writeln!(
            code,
            "    const DEFINITION: &'static str = {:?};",
            full_definition(s, &by_name)
        )
        .unwrap();
        if s.fields.iter().any(|f| {
            f.name == "header"
                && f.base == "std_msgs/Header"
                && matches!(f.container, Container::Scalar)
        }) {
            writeln!(
                code,
                "    fn header_stamp(&self) -> Option<&crate::builtin_interfaces::msg::Time> {{ Some(&self.header.stamp) }}"
            )
            .unwrap();
        }
        writeln!(code, "}}\n").unwrap();
        modules
            .entry((s.package.clone(), s.kind.clone()))
            .or_default()
            .push_str(&code);
    }

    let mut out = String::new();
    let mut by_package: BTreeMap<String, Vec<(String, String)>> = BTreeMap::new();
    for ((pkg, kind), code) in modules {
        by_package.entry(pkg).or_default().push((kind, code));
    }
    for (pkg, kinds) in by_package {
        writeln!(
            out,
            "/// Interfaces of the ROS 2 package `{pkg}`.\npub mod {pkg} {{"
        )
        .unwrap();
        for (kind, code) in kinds {
            writeln!(out, "/// `{pkg}/{kind}/*`\npub mod {kind} {{\n{code}}}").unwrap();
        }
        writeln!(out, "}}\n").unwrap();
    }

    // The registry: every type by its ROS name, for tools that pick a type at run time.
    writeln!(
        out,
        "/// Every interface type of this crate, by ROS name (`pkg/msg/Name`)."
    )
    .unwrap();
    writeln!(out, "pub const ALL_TYPE_NAMES: &[&str] = &[").unwrap();
    for s in structs {
        writeln!(out, "    \"{}/{}/{}\",", s.package, s.kind, s.ros_name).unwrap();
    }
    writeln!(out, "];\n").unwrap();
    writeln!(
        out,
        "/// Calls `visitor` with the Rust type named `type_name` (`pkg/msg/Name` or `pkg/Name`).\n\
         /// Returns `None` for a name this crate does not know.\n\
         pub fn visit_type<V: crate::TypeVisitor>(type_name: &str, visitor: V) -> Option<V::Output> {{\n\
         \x20   match crate::canonical_type_name(type_name).as_deref()? {{"
    )
    .unwrap();
    for s in structs {
        writeln!(
            out,
            "        \"{}/{}/{}\" => Some(visitor.visit::<crate::{}::{}::{}>()),",
            s.package, s.kind, s.ros_name, s.package, s.kind, s.rust_name
        )
        .unwrap();
    }
    writeln!(out, "        _ => None,\n    }}\n}}").unwrap();
    out
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    println!(
        "cargo:rerun-if-changed={}",
        root.join("interfaces").display()
    );
    for p in PACKAGES_IN_CRATE_ROOT {
        println!("cargo:rerun-if-changed={}", root.join(p).display());
    }
    let structs = collect(&root);
    let code = generate(&structs);
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap()).join("interfaces.rs");
    fs::write(out, code).unwrap();
}
