//! Documentation generated from the code: the scene keys (from the doc comments of the scene
//! structs, through their JSON schemas) and the registered field and coupler types.
//! `pfem fields` prints [`registry_text`]; `cargo xtask scene-docs` writes [`reference_markdown`]
//! to `docs/scene-reference.md`, and a test fails when that file is stale.

use super::registry::{ConfigKind, registered};
use super::spec::SceneSpec;
use serde_json::{Map, Value};

/// One documented key.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDoc {
    /// Key.
    pub key: String,
    /// Type, readable.
    pub ty: String,
    /// Whether it must be given.
    pub required: bool,
    /// Default value, as TOML-ish text.
    pub default: Option<String>,
    /// Doc comment.
    pub description: String,
}

fn def_name(r: &str) -> String {
    r.rsplit('/').next().unwrap_or(r).to_string()
}

/// A readable type of a property schema.
fn type_of(p: &Value) -> (String, bool) {
    if let Some(r) = p.get("$ref").and_then(Value::as_str) {
        return (def_name(r), false);
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(list) = p.get(key).and_then(Value::as_array) {
            let mut nullable = false;
            let mut parts = Vec::new();
            for s in list {
                if s.get("type").and_then(Value::as_str) == Some("null") {
                    nullable = true;
                } else if let Some(c) = s.get("const") {
                    parts.push(format!("`{}`", c.as_str().map(String::from).unwrap_or_else(|| c.to_string())));
                } else if let Some(e) = s.get("enum").and_then(Value::as_array) {
                    parts.extend(e.iter().map(|v| format!("`{}`", v.as_str().unwrap_or(""))));
                } else {
                    parts.push(type_of(s).0);
                }
            }
            return (parts.join(" or "), nullable);
        }
    }
    if let Some(e) = p.get("enum").and_then(Value::as_array) {
        return (
            e.iter()
                .map(|v| format!("`{}`", v.as_str().map(String::from).unwrap_or_else(|| v.to_string())))
                .collect::<Vec<_>>()
                .join(" or "),
            false,
        );
    }
    let base = |t: &str| -> String {
        match t {
            "array" => {
                let item = p
                    .get("items")
                    .map(|i| type_of(i).0)
                    .or_else(|| {
                        p.get("prefixItems").and_then(Value::as_array).and_then(|a| a.first()).map(|i| type_of(i).0)
                    })
                    .unwrap_or_else(|| "value".into());
                format!("array of {item}")
            }
            "object" => match p.get("additionalProperties") {
                Some(a) if a.is_object() => format!("table of {}", type_of(a).0),
                _ => "table".into(),
            },
            "integer" => "integer".into(),
            "number" => "number".into(),
            "boolean" => "boolean".into(),
            "string" => "string".into(),
            other => other.into(),
        }
    };
    match p.get("type") {
        Some(Value::String(t)) => (base(t), false),
        Some(Value::Array(ts)) => {
            let nullable = ts.iter().any(|t| t == "null");
            let ty: Vec<String> = ts.iter().filter_map(Value::as_str).filter(|t| *t != "null").map(base).collect();
            (ty.join(" or "), nullable)
        }
        _ => ("value".into(), false),
    }
}

fn toml_value(v: &Value) -> String {
    match v {
        Value::String(s) => format!("\"{s}\""),
        Value::Null => "none".into(),
        other => other.to_string(),
    }
}

/// The keys of an object schema.
pub fn params(obj: &Map<String, Value>) -> Vec<ParamDoc> {
    let required: Vec<&str> = obj
        .get("required")
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default();
    let defaults = obj.get("default").and_then(Value::as_object);
    let Some(props) = obj.get("properties").and_then(Value::as_object) else { return Vec::new() };
    props
        .iter()
        .map(|(k, p)| {
            let (ty, nullable) = type_of(p);
            let default =
                p.get("default").or_else(|| defaults.and_then(|d| d.get(k))).filter(|d| !d.is_null()).map(toml_value);
            ParamDoc {
                key: k.clone(),
                ty,
                required: required.contains(&k.as_str()) && !nullable && default.is_none(),
                default,
                description: p.get("description").and_then(Value::as_str).unwrap_or("").replace('\n', " "),
            }
        })
        .collect()
}

fn table(out: &mut String, ps: &[ParamDoc]) {
    out.push_str("| key | type | required / default | description |\n|---|---|---|---|\n");
    for p in ps {
        let req = if p.required {
            "required".to_string()
        } else {
            p.default.clone().map_or("optional".into(), |d| format!("default `{d}`"))
        };
        out.push_str(&format!("| `{}` | {} | {} | {} |\n", p.key, p.ty, req, p.description));
    }
}

/// Renders the definitions of a schema (structs as key tables, enums as value lists).
fn render_defs(out: &mut String, defs: &Map<String, Value>, level: &str) {
    for (name, d) in defs {
        out.push_str(&format!("{level} `{name}`\n\n"));
        if let Some(desc) = d.get("description").and_then(Value::as_str) {
            out.push_str(&format!("{}\n\n", desc.replace('\n', " ")));
        }
        if let Some(obj) = d.as_object() {
            if obj.contains_key("properties") {
                table(out, &params(obj));
                out.push('\n');
                continue;
            }
        }
        let variants: Vec<(String, String)> = d
            .get("oneOf")
            .or_else(|| d.get("anyOf"))
            .and_then(Value::as_array)
            .map(|l| {
                l.iter()
                    .map(|v| {
                        let name = v
                            .get("const")
                            .and_then(Value::as_str)
                            .map(String::from)
                            .or_else(|| {
                                v.get("enum")
                                    .and_then(Value::as_array)
                                    .and_then(|e| e.first())
                                    .and_then(Value::as_str)
                                    .map(String::from)
                            })
                            .or_else(|| v.as_object().and_then(tag_of).map(|(k, s)| format!("{k} = \"{s}\"")))
                            .unwrap_or_else(|| type_of(v).0);
                        (name, v.get("description").and_then(Value::as_str).unwrap_or("").replace('\n', " "))
                    })
                    .collect()
            })
            .or_else(|| {
                d.get("enum")
                    .and_then(Value::as_array)
                    .map(|e| e.iter().map(|v| (v.as_str().unwrap_or("").to_string(), String::new())).collect())
            })
            .unwrap_or_default();
        if !variants.is_empty() {
            out.push_str("| value | meaning |\n|---|---|\n");
            for (n, desc) in variants {
                out.push_str(&format!("| `{n}` | {desc} |\n"));
            }
            out.push('\n');
        }
        // Tagged enums with struct variants: list each variant's keys.
        if let Some(l) = d.get("oneOf").and_then(Value::as_array) {
            for v in l {
                if let Some(obj) = v.as_object() {
                    if obj.contains_key("properties")
                        && obj.get("properties").and_then(Value::as_object).is_some_and(|p| p.len() > 1)
                    {
                        let (key, tag) = tag_of(obj).unwrap_or_else(|| ("kind".into(), "?".into()));
                        out.push_str(&format!("Keys with `{key} = \"{tag}\"`:\n\n"));
                        let ps: Vec<ParamDoc> = params(obj).into_iter().filter(|p| p.key != key).collect();
                        table(out, &ps);
                        out.push('\n');
                    }
                }
            }
        }
    }
}

/// The tag of an internally tagged enum's variant: the key whose value is a constant string
/// (`kind`, `shape`, ...) and that string.
fn tag_of(variant: &Map<String, Value>) -> Option<(String, String)> {
    variant.get("properties")?.as_object()?.iter().find_map(|(k, p)| {
        let s = p
            .get("const")
            .and_then(Value::as_str)
            .or_else(|| p.get("enum").and_then(Value::as_array).filter(|e| e.len() == 1).and_then(|e| e[0].as_str()))?;
        Some((k.clone(), s.to_string()))
    })
}

/// The list `pfem fields` prints.
pub fn registry_text() -> String {
    let mut s = String::new();
    for t in registered() {
        let kind = if t.kind == ConfigKind::Field { "field" } else { "coupler" };
        s.push_str(&format!("{kind} `{}`: {}\n", t.name, t.summary));
        let schema = (t.schema)();
        if let Some(obj) = schema.as_object() {
            for p in params(obj) {
                let req = if p.required {
                    "required".to_string()
                } else {
                    p.default.clone().map_or("optional".into(), |d| format!("default {d}"))
                };
                s.push_str(&format!("    {:<22} {:<28} {:<18} {}\n", p.key, p.ty, req, p.description));
            }
        }
        s.push('\n');
    }
    if s.is_empty() {
        s.push_str("no field or coupler types are registered\n");
    }
    s
}

/// `docs/scene-reference.md`.
pub fn reference_markdown() -> String {
    let mut s = String::from(
        "# Scene reference\n\nGenerated from the doc comments in the code by `cargo xtask scene-docs`; a test fails when this file is stale. \
A scene is one TOML file; `pfem check SCENE` prints it with every default filled in.\n\n\
Every table rejects unknown keys. Errors name the file, line, column and key, and suggest the closest valid key.\n\n## Top level\n\n",
    );
    let root = schemars::schema_for!(SceneSpec);
    let root = root.as_object().cloned().unwrap_or_default();
    if let Some(d) = root.get("description").and_then(Value::as_str) {
        s.push_str(&format!("{}\n\n", d.replace('\n', " ")));
    }
    table(&mut s, &params(&root));
    s.push_str("| `fields` | array of field tables | optional | Physics: `[[fields]]` with `type` (below) and an optional `name` (default: the type). |\n");
    s.push_str("| `couplers` | array of coupler tables | optional | Links between fields: `[[couplers]]` with `type` and an optional `name`. |\n\n");
    if let Some(defs) = root.get("$defs").and_then(Value::as_object) {
        s.push_str("## Tables and values\n\n");
        render_defs(&mut s, defs, "###");
    }
    s.push_str("## Field and coupler types\n\nEach `[[fields]]` or `[[couplers]]` table takes `type`, an optional `name`, and the keys below. \
These are the types linked into `pfem`; `pfem fields` lists the same.\n\n");
    for t in registered() {
        let kind = if t.kind == ConfigKind::Field { "field" } else { "coupler" };
        s.push_str(&format!("### {kind} `{}`\n\n{}\n\n", t.name, t.summary));
        let schema = (t.schema)();
        if let Some(obj) = schema.as_object() {
            if let Some(d) = obj.get("description").and_then(Value::as_str) {
                s.push_str(&format!("{}\n\n", d.replace('\n', " ")));
            }
            table(&mut s, &params(obj));
            s.push('\n');
            if let Some(defs) = obj.get("$defs").and_then(Value::as_object) {
                render_defs(&mut s, defs, "####");
            }
        }
    }
    s
}
