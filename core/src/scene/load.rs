//! Loading a scene file with errors that point at the file, line, column and key.
//!
//! The document is parsed once into spanned tables (`toml::de::DeTable`). The core keys are
//! deserialised from it directly, so serde's errors keep their spans; each `[[fields]]` and
//! `[[couplers]]` table is handed, without its `type` and `name` keys, to the parser its type
//! registered (see `registry`), which deserialises it straight into the plugin's struct: a
//! misspelled key inside a field is reported at its own line with the closest valid key.

use super::errors::{SceneError, closest, expected_in_message, first_quoted};
use super::registry::{self, BuildCtx, ConfigKind, CouplerConfig, FieldConfig, Parsed};
use super::spec::SceneSpec;
use serde::Deserialize;
use serde::de::IntoDeserializer;
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// A field of the scene with its instance name.
#[derive(Debug)]
pub struct NamedField {
    /// Instance name (the `name` key, or the type name).
    pub name: String,
    /// The config.
    pub config: Box<dyn FieldConfig>,
}

/// A coupler of the scene with its instance name.
#[derive(Debug)]
pub struct NamedCoupler {
    /// Instance name.
    pub name: String,
    /// The config.
    pub config: Box<dyn CouplerConfig>,
}

/// A loaded scene.
#[derive(Debug)]
pub struct Scene {
    /// The file it came from (for messages and relative paths).
    pub file: PathBuf,
    /// Its text.
    pub text: Arc<str>,
    /// The core keys.
    pub spec: SceneSpec,
    /// Fields, in declaration order.
    pub fields: Vec<NamedField>,
    /// Couplers, in declaration order.
    pub couplers: Vec<NamedCoupler>,
    /// Key path -> (key span, value span).
    spans: BTreeMap<String, (Range<usize>, Range<usize>)>,
    /// What is suspicious but allowed (`file:line: key ...`), for `pfem check` and `pfem run`.
    pub warnings: Vec<String>,
}

/// Walks the spanned document, recording the span of every key path.
fn index_spans(prefix: &str, v: &Spanned<DeValue<'_>>, out: &mut BTreeMap<String, (Range<usize>, Range<usize>)>) {
    match v.get_ref() {
        DeValue::Table(t) => {
            for (k, val) in t.iter() {
                let path =
                    if prefix.is_empty() { k.get_ref().to_string() } else { format!("{prefix}.{}", k.get_ref()) };
                out.insert(path.clone(), (k.span(), val.span()));
                index_spans(&path, val, out);
            }
        }
        DeValue::Array(a) => {
            for (i, val) in a.iter().enumerate() {
                let path = format!("{prefix}[{i}]");
                out.insert(path.clone(), (val.span(), val.span()));
                index_spans(&path, val, out);
            }
        }
        _ => {}
    }
}

impl Scene {
    /// Loads and checks a scene file.
    pub fn load(path: &Path) -> Result<Self, SceneError> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            SceneError::at(
                &path.display().to_string(),
                &Arc::from(""),
                0..0,
                "(file)",
                format!("cannot read the scene file: {e}"),
            )
        })?;
        Self::parse(path, &text)
    }

    /// Parses and checks scene text (`file` names it in messages and anchors relative paths).
    pub fn parse(file: &Path, text: &str) -> Result<Self, SceneError> {
        let text: Arc<str> = Arc::from(text);
        let fname = file.display().to_string();
        let doc = DeTable::parse(&text).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            SceneError::at(&fname, &text, span, "(document)", format!("not valid TOML: {}", e.message().trim()))
        })?;
        let mut spans = BTreeMap::new();
        let whole = Spanned::new(doc.span(), DeValue::Table(doc.get_ref().clone()));
        index_spans("", &whole, &mut spans);
        let mut scene = Scene {
            file: file.to_path_buf(),
            text: text.clone(),
            spec: dummy_spec(),
            fields: Vec::new(),
            couplers: Vec::new(),
            spans,
            warnings: Vec::new(),
        };
        let mut table = doc.into_inner();
        let fields = table.remove("fields");
        let couplers = table.remove("couplers");
        // The core keys.
        let root = Spanned::new(0..text.len(), DeValue::Table(table));
        scene.spec = SceneSpec::deserialize(root.into_deserializer()).map_err(|e| scene.serde_error(&e, ""))?;
        scene.resolve_fluids()?;
        // Plugins.
        let mut names = BTreeMap::new();
        for (kind, list, key) in [(ConfigKind::Field, fields, "fields"), (ConfigKind::Coupler, couplers, "couplers")] {
            let Some(list) = list else { continue };
            let span = list.span();
            let DeValue::Array(items) = list.into_inner() else {
                return Err(scene.error_span(
                    span,
                    key,
                    format!("`{key}` must be an array of tables: write `[[{key}]]`"),
                ));
            };
            for (i, item) in items.into_iter().enumerate() {
                let path = format!("{key}[{i}]");
                let (name, parsed) = scene.parse_plugin(kind, &path, item)?;
                if let Some(prev) = names.insert(name.clone(), path.clone()) {
                    let at = scene.key_span(&format!("{path}.name")).unwrap_or_else(|| scene.value_span(&path));
                    return Err(scene.error_span(
                        at,
                        &format!("{path}.name"),
                        format!(
                            "the name `{name}` is already used by {prev}; give each field and coupler its own `name`"
                        ),
                    ));
                }
                match parsed {
                    Parsed::Field(config) => scene.fields.push(NamedField { name, config }),
                    Parsed::Coupler(config) => scene.couplers.push(NamedCoupler { name, config }),
                }
            }
        }
        scene.check()?;
        Ok(scene)
    }

    fn parse_plugin(
        &self,
        kind: ConfigKind,
        path: &str,
        item: Spanned<DeValue<'_>>,
    ) -> Result<(String, Parsed), SceneError> {
        let span = item.span();
        let DeValue::Table(mut t) = item.into_inner() else {
            return Err(self.error_span(span, path, "expected a table"));
        };
        let known: Vec<&'static str> =
            registry::registered().into_iter().filter(|r| r.kind == kind).map(|r| r.name).collect();
        let Some(ty) = t.remove("type") else {
            return Err(self.error_span(
                span,
                &format!("{path}.type"),
                format!("missing `type` (one of: {})", known.join(", ")),
            ));
        };
        let ty_span = ty.span();
        let DeValue::String(ty_name) = ty.get_ref() else {
            return Err(self.error_span(ty_span, &format!("{path}.type"), "`type` must be a string"));
        };
        let ty_name = ty_name.to_string();
        let Some(reg) = registry::lookup(kind, &ty_name) else {
            let what = if kind == ConfigKind::Field { "field" } else { "coupler" };
            return Err(self
                .error_span(
                    ty_span,
                    &format!("{path}.type"),
                    format!("no {what} type `{ty_name}` is registered (registered: {})", known.join(", ")),
                )
                .suggest(closest(&ty_name, known.iter().copied())));
        };
        let name = match t.remove("name") {
            None => ty_name.clone(),
            Some(n) => match n.get_ref() {
                DeValue::String(s) if !s.is_empty() && !s.contains('.') => s.to_string(),
                _ => {
                    return Err(self.error_span(
                        n.span(),
                        &format!("{path}.name"),
                        "`name` must be a non-empty string without dots (figure probes name `<field>.<key>`)",
                    ));
                }
            },
        };
        let parsed = (reg.parse)(Spanned::new(span, DeValue::Table(t))).map_err(|e| self.serde_error(&e, path))?;
        Ok((name, parsed))
    }

    /// Turns a serde error with a span into a scene error with the key path and a suggestion.
    fn serde_error(&self, e: &toml::de::Error, within: &str) -> SceneError {
        let msg = e.message().trim().to_string();
        let span = e.span().unwrap_or(0..0);
        let mut key = self.path_at(span.start, within);
        let mut suggestion = None;
        if msg.starts_with("unknown field") || msg.starts_with("unknown variant") {
            if let Some(word) = first_quoted(&msg) {
                let exp = expected_in_message(&msg);
                suggestion = closest(&word, exp.iter().map(String::as_str));
                if msg.starts_with("unknown field") {
                    key = if key.is_empty() || key == within { join(within, &word) } else { key };
                }
            }
        } else if msg.starts_with("missing field") {
            if let Some(word) = first_quoted(&msg) {
                key = join(&key, &word);
            }
        }
        let key = if key.is_empty() { "(document)".to_string() } else { key };
        SceneError::at(&self.file.display().to_string(), &self.text, span, key, msg).suggest(suggestion)
    }

    /// The deepest key path whose key or value span contains `pos`, among paths under `within`.
    fn path_at(&self, pos: usize, within: &str) -> String {
        let mut best: Option<(&String, usize)> = None;
        for (path, (ks, vs)) in &self.spans {
            if !within.is_empty() && !path.starts_with(within) {
                continue;
            }
            let hit = (ks.start <= pos && pos < ks.end.max(ks.start + 1))
                || (vs.start <= pos && pos < vs.end.max(vs.start + 1));
            if hit {
                let depth = path.matches(['.', '[']).count();
                if best.is_none_or(|(_, d)| depth >= d) {
                    best = Some((path, depth));
                }
            }
        }
        best.map(|(p, _)| p.clone()).unwrap_or_else(|| within.to_string())
    }

    /// Span of a key path's value (or of the whole document when unknown).
    pub fn value_span(&self, path: &str) -> Range<usize> {
        self.spans.get(path).map(|s| s.1.clone()).unwrap_or(0..0)
    }

    /// Span of a key path's key.
    pub fn key_span(&self, path: &str) -> Option<Range<usize>> {
        self.spans.get(path).map(|s| s.0.clone())
    }

    /// An error at a byte span.
    pub fn error_span(&self, span: Range<usize>, key: &str, reason: impl Into<String>) -> SceneError {
        SceneError::at(&self.file.display().to_string(), &self.text, span, key, reason)
    }

    /// An error about the value at `path` (falling back to its nearest existing parent).
    pub fn error(&self, path: &str, reason: impl Into<String>) -> SceneError {
        let mut p = path.to_string();
        let span = loop {
            if let Some(s) = self.spans.get(&p) {
                break s.1.clone();
            }
            match p.rfind(['.', '[']) {
                Some(i) => p.truncate(i),
                None => break 0..0,
            }
        };
        self.error_span(span, path, reason)
    }

    /// The line (1-based) of the value at `path`, or of its nearest existing parent.
    pub fn line_of(&self, path: &str) -> usize {
        let mut p = path.to_string();
        loop {
            if let Some(s) = self.spans.get(&p) {
                return self.text[..s.1.start.min(self.text.len())].matches('\n').count() + 1;
            }
            match p.rfind(['.', '[']) {
                Some(i) => p.truncate(i),
                None => return 1,
            }
        }
    }

    /// Directory relative paths in the scene refer to.
    pub fn base_dir(&self) -> PathBuf {
        self.file.parent().map(Path::to_path_buf).unwrap_or_default()
    }

    /// The build context for plugins.
    pub fn build_ctx(&self) -> BuildCtx {
        BuildCtx {
            dim: self.spec.dim as usize,
            h: self.spec.h,
            materials: self.spec.materials.keys().cloned().collect(),
            properties: self.spec.materials.values().cloned().collect(),
            fluid_materials: {
                let mut m: Vec<String> = self
                    .spec
                    .bodies
                    .iter()
                    .filter(|b| b.kind == super::spec::BodyKind::Fluid)
                    .filter_map(|b| b.material.clone())
                    .collect();
                m.sort();
                m.dedup();
                m
            },
            gravity: self.spec.gravity.clone().unwrap_or_else(|| vec![0.0; self.spec.dim as usize]),
        }
    }

    /// The scene with every default filled in, as TOML.
    pub fn resolved_toml(&self) -> String {
        let mut v = serde_json::to_value(&self.spec).unwrap_or_default();
        let plugin = |name: &str, c: serde_json::Value| {
            let mut c = c;
            if let serde_json::Value::Object(m) = &mut c {
                m.insert("name".into(), serde_json::Value::String(name.to_string()));
            }
            c
        };
        if let serde_json::Value::Object(m) = &mut v {
            let fields: Vec<serde_json::Value> = self
                .fields
                .iter()
                .map(|f| plugin(&f.name, serde_json::to_value(&f.config).unwrap_or_default()))
                .collect();
            let couplers: Vec<serde_json::Value> = self
                .couplers
                .iter()
                .map(|c| plugin(&c.name, serde_json::to_value(&c.config).unwrap_or_default()))
                .collect();
            if !fields.is_empty() {
                m.insert("fields".into(), serde_json::Value::Array(fields));
            }
            if !couplers.is_empty() {
                m.insert("couplers".into(), serde_json::Value::Array(couplers));
            }
        }
        strip_nulls(&mut v);
        toml::to_string_pretty(&v).unwrap_or_else(|e| format!("# cannot print the scene: {e}\n"))
    }
}

fn join(a: &str, b: &str) -> String {
    if a.is_empty() { b.to_string() } else { format!("{a}.{b}") }
}

fn strip_nulls(v: &mut serde_json::Value) {
    match v {
        serde_json::Value::Object(m) => {
            m.retain(|_, x| !x.is_null());
            m.values_mut().for_each(strip_nulls);
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(strip_nulls),
        _ => {}
    }
}

fn dummy_spec() -> SceneSpec {
    SceneSpec {
        dim: 2,
        h: 1.0,
        gravity: None,
        mesh: true,
        time: super::spec::TimeSpec { end: 0.0, dt: None, adaptive: None, max_steps: None },
        output: Default::default(),
        remesh: None,
        materials: BTreeMap::new(),
        bodies: Vec::new(),
        regions: Vec::new(),
        inlets: Vec::new(),
        domain: None,
        probes: Vec::new(),
    }
}
