//! Registered field and coupler types: what a scene's `[[fields]] type = "..."` can name.
//!
//! A plugin implements [`FieldSpec`] (or [`CouplerSpec`]) on its documented config struct and
//! calls [`register_field!`](crate::register_field) (or `register_coupler!`). That makes the
//! struct a typetag trait object ([`FieldConfig`], serialised with its `type` tag, for instance by
//! `pfem check`) and submits a [`ConfigType`] to an inventory: its name, summary, JSON schema
//! (from the struct's doc comments, through schemars) and a parser that deserialises one scene
//! table straight into the struct, so errors keep their position in the file. typetag alone
//! buffers the table and reports only its header line for a misspelled key.
//!
//! Only crates that the binary links are registered: the `pfem` package links every built-in
//! plugin explicitly.

use crate::field::{Coupler, Field};
use crate::math::{D2, D3, Dim};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::fmt::Debug;

/// What a config's `validate` or `build` found wrong: the key inside its table and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{key}`: {reason}")]
pub struct ConfigError {
    /// Key path inside the field's or coupler's table (`decay_rate`, `accelerator.omega`), or
    /// empty for the table itself.
    pub key: String,
    /// Why the value is rejected.
    pub reason: String,
}

impl ConfigError {
    /// An error at `key`.
    pub fn new(key: impl Into<String>, reason: impl Into<String>) -> Self {
        Self { key: key.into(), reason: reason.into() }
    }
}

/// What a config can know about the scene when it is checked and built.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildCtx {
    /// 2 or 3.
    pub dim: usize,
    /// Particle spacing in m.
    pub h: f64,
    /// Material names, by id.
    pub materials: Vec<String>,
    /// Material properties, by id.
    pub properties: Vec<crate::world::Material>,
    /// Materials of the scene's fluid bodies (names).
    pub fluid_materials: Vec<String>,
    /// Gravity, one value per axis (zero when the scene gives none).
    pub gravity: Vec<f64>,
}

/// A field for the scene's dimension.
pub enum AnyField {
    /// 2D.
    D2(Box<dyn Field<D2>>),
    /// 3D.
    D3(Box<dyn Field<D3>>),
}

/// A coupler for the scene's dimension.
pub enum AnyCoupler {
    /// 2D.
    D2(Box<dyn Coupler<D2>>),
    /// 3D.
    D3(Box<dyn Coupler<D3>>),
}

/// Picks the field of one dimension out of an [`AnyField`].
pub trait FromAny<D: Dim>: Sized {
    /// The field, if it has dimension `D`.
    fn field(any: AnyField) -> Option<Box<dyn Field<D>>>;
    /// The coupler, if it has dimension `D`.
    fn coupler(any: AnyCoupler) -> Option<Box<dyn Coupler<D>>>;
}

impl FromAny<D2> for D2 {
    fn field(any: AnyField) -> Option<Box<dyn Field<D2>>> {
        match any {
            AnyField::D2(f) => Some(f),
            AnyField::D3(_) => None,
        }
    }
    fn coupler(any: AnyCoupler) -> Option<Box<dyn Coupler<D2>>> {
        match any {
            AnyCoupler::D2(c) => Some(c),
            AnyCoupler::D3(_) => None,
        }
    }
}

impl FromAny<D3> for D3 {
    fn field(any: AnyField) -> Option<Box<dyn Field<D3>>> {
        match any {
            AnyField::D3(f) => Some(f),
            AnyField::D2(_) => None,
        }
    }
    fn coupler(any: AnyCoupler) -> Option<Box<dyn Coupler<D3>>> {
        match any {
            AnyCoupler::D3(c) => Some(c),
            AnyCoupler::D2(_) => None,
        }
    }
}

/// A scene-facing field config (non-generic, so typetag can (de)serialise it).
#[typetag::serde(tag = "type")]
pub trait FieldConfig: Debug + Send + Sync {
    /// The registered type name.
    fn type_name(&self) -> &'static str;
    /// Checks values that serde cannot (ranges, consistency).
    fn validate(&self, ctx: &BuildCtx) -> Result<(), ConfigError>;
    /// The runtime field for the scene's dimension, named `name`.
    fn build(&self, name: &str, ctx: &BuildCtx) -> Result<AnyField, ConfigError>;
}

/// A scene-facing coupler config.
#[typetag::serde(tag = "type")]
pub trait CouplerConfig: Debug + Send + Sync {
    /// The registered type name.
    fn type_name(&self) -> &'static str;
    /// Checks values that serde cannot.
    fn validate(&self, ctx: &BuildCtx) -> Result<(), ConfigError>;
    /// The runtime coupler for the scene's dimension, named `name`.
    fn build(&self, name: &str, ctx: &BuildCtx) -> Result<AnyCoupler, ConfigError>;
}

/// What a plugin implements for a field config: [`register_field!`](crate::register_field)
/// turns it into a registered [`FieldConfig`].
pub trait FieldSpec: Serialize + DeserializeOwned + schemars::JsonSchema + Debug + Send + Sync + 'static {
    /// Checks values that serde cannot.
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        Ok(())
    }
    /// The runtime field.
    fn build<D: Dim>(&self, name: &str, ctx: &BuildCtx) -> Result<Box<dyn Field<D>>, ConfigError>;
}

/// What a plugin implements for a coupler config.
pub trait CouplerSpec: Serialize + DeserializeOwned + schemars::JsonSchema + Debug + Send + Sync + 'static {
    /// Checks values that serde cannot.
    fn validate(&self, _ctx: &BuildCtx) -> Result<(), ConfigError> {
        Ok(())
    }
    /// The runtime coupler.
    fn build<D: Dim>(&self, name: &str, ctx: &BuildCtx) -> Result<Box<dyn Coupler<D>>, ConfigError>;
}

/// Builds `T`'s field for the context's dimension (used by the registration macro).
pub fn build_field<T: FieldSpec>(t: &T, name: &str, ctx: &BuildCtx) -> Result<AnyField, ConfigError> {
    match ctx.dim {
        2 => Ok(AnyField::D2(t.build::<D2>(name, ctx)?)),
        3 => Ok(AnyField::D3(t.build::<D3>(name, ctx)?)),
        d => Err(ConfigError::new("", format!("dimension {d} is not 2 or 3"))),
    }
}

/// Builds `T`'s coupler for the context's dimension (used by the registration macro).
pub fn build_coupler<T: CouplerSpec>(t: &T, name: &str, ctx: &BuildCtx) -> Result<AnyCoupler, ConfigError> {
    match ctx.dim {
        2 => Ok(AnyCoupler::D2(t.build::<D2>(name, ctx)?)),
        3 => Ok(AnyCoupler::D3(t.build::<D3>(name, ctx)?)),
        d => Err(ConfigError::new("", format!("dimension {d} is not 2 or 3"))),
    }
}

/// Field or coupler.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ConfigKind {
    /// A `[[fields]]` type.
    Field,
    /// A `[[couplers]]` type.
    Coupler,
}

/// A parsed config of either kind.
#[derive(Debug)]
pub enum Parsed {
    /// A field config.
    Field(Box<dyn FieldConfig>),
    /// A coupler config.
    Coupler(Box<dyn CouplerConfig>),
}

/// Parses one scene table (without its `type` and `name` keys) into a config, keeping spans.
pub type ParseFn = fn(toml::Spanned<toml::de::DeValue<'_>>) -> Result<Parsed, toml::de::Error>;

/// A registered config type.
pub struct ConfigType {
    /// Field or coupler.
    pub kind: ConfigKind,
    /// The `type` value that selects it.
    pub name: &'static str,
    /// One line about what it is.
    pub summary: &'static str,
    /// Its JSON schema (keys, types, defaults, doc comments).
    pub schema: fn() -> schemars::Schema,
    /// Span-preserving parser.
    pub parse: ParseFn,
}

inventory::collect!(ConfigType);

/// Every registered type, sorted by kind and name.
pub fn registered() -> Vec<&'static ConfigType> {
    let mut v: Vec<&'static ConfigType> = inventory::iter::<ConfigType>.into_iter().collect();
    v.sort_by(|a, b| (a.kind, a.name).cmp(&(b.kind, b.name)));
    v
}

/// The registered type of this kind and name.
pub fn lookup(kind: ConfigKind, name: &str) -> Option<&'static ConfigType> {
    registered().into_iter().find(|t| t.kind == kind && t.name == name)
}

/// Schema of `T` (used by the registration macros).
pub fn schema_of<T: schemars::JsonSchema>() -> schemars::Schema {
    schemars::schema_for!(T)
}

/// Span-preserving parser of a field config (used by the registration macros).
pub fn parse_field<T: FieldSpec + FieldConfig>(
    v: toml::Spanned<toml::de::DeValue<'_>>,
) -> Result<Parsed, toml::de::Error> {
    use serde::de::IntoDeserializer;
    Ok(Parsed::Field(Box::new(T::deserialize(v.into_deserializer())?)))
}

/// Span-preserving parser of a coupler config (used by the registration macros).
pub fn parse_coupler<T: CouplerSpec + CouplerConfig>(
    v: toml::Spanned<toml::de::DeValue<'_>>,
) -> Result<Parsed, toml::de::Error> {
    use serde::de::IntoDeserializer;
    Ok(Parsed::Coupler(Box::new(T::deserialize(v.into_deserializer())?)))
}

/// Registers a field config type: `register_field!(MyConfig, "my-field", "what it does");`.
/// `MyConfig` implements [`FieldSpec`]; the crate needs `typetag` among its dependencies.
#[macro_export]
macro_rules! register_field {
    ($ty:ty, $name:literal, $summary:literal) => {
        #[::typetag::serde(name = $name)]
        impl $crate::scene::FieldConfig for $ty {
            fn type_name(&self) -> &'static str {
                $name
            }
            fn validate(&self, ctx: &$crate::scene::BuildCtx) -> Result<(), $crate::scene::ConfigError> {
                <$ty as $crate::scene::FieldSpec>::validate(self, ctx)
            }
            fn build(
                &self,
                name: &str,
                ctx: &$crate::scene::BuildCtx,
            ) -> Result<$crate::scene::AnyField, $crate::scene::ConfigError> {
                $crate::scene::registry::build_field(self, name, ctx)
            }
        }
        $crate::inventory::submit! {
            $crate::scene::ConfigType {
                kind: $crate::scene::ConfigKind::Field,
                name: $name,
                summary: $summary,
                schema: $crate::scene::registry::schema_of::<$ty>,
                parse: $crate::scene::registry::parse_field::<$ty>,
            }
        }
    };
}

/// Registers a coupler config type: `register_coupler!(MyConfig, "my-coupler", "what it does");`.
#[macro_export]
macro_rules! register_coupler {
    ($ty:ty, $name:literal, $summary:literal) => {
        #[::typetag::serde(name = $name)]
        impl $crate::scene::CouplerConfig for $ty {
            fn type_name(&self) -> &'static str {
                $name
            }
            fn validate(&self, ctx: &$crate::scene::BuildCtx) -> Result<(), $crate::scene::ConfigError> {
                <$ty as $crate::scene::CouplerSpec>::validate(self, ctx)
            }
            fn build(
                &self,
                name: &str,
                ctx: &$crate::scene::BuildCtx,
            ) -> Result<$crate::scene::AnyCoupler, $crate::scene::ConfigError> {
                $crate::scene::registry::build_coupler(self, name, ctx)
            }
        }
        $crate::inventory::submit! {
            $crate::scene::ConfigType {
                kind: $crate::scene::ConfigKind::Coupler,
                name: $name,
                summary: $summary,
                schema: $crate::scene::registry::schema_of::<$ty>,
                parse: $crate::scene::registry::parse_coupler::<$ty>,
            }
        }
    };
}
