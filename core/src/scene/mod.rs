//! Scenes: TOML files describing one simulation, their loading with precise errors, the
//! registry of plugin field and coupler types, and the geometry that fills bodies with
//! particles.
//!
//! Scene errors carry the file's text for a readable excerpt, so they are large; they are made
//! once per failed load, which is why `result_large_err` is allowed here.
#![allow(clippy::result_large_err)]

pub mod build;
mod check;
pub mod docs;
pub mod errors;
mod fluids;
pub mod geometry;
pub mod gmsh;
pub mod load;
pub mod registry;
pub mod spec;

pub use errors::SceneError;
pub use load::{NamedCoupler, NamedField, Scene};
pub use registry::{
    AnyCoupler, AnyField, BuildCtx, ConfigError, ConfigKind, ConfigType, CouplerConfig, CouplerSpec, FieldConfig,
    FieldSpec,
};
pub use spec::SceneSpec;
